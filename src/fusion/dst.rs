//! Mass functions over a frame of at most 8 classes and the rules that combine them.
