//! Dempster–Shafer evidence fusion.
//!
//! - [`dst`]: mass functions over a frame of at most 8 classes, Dempster's rule and friends.

pub mod dst;
