//! The oriented box model and the feature vector of paper 000 §3.2.
