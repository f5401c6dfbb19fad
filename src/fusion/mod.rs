//! Dempster–Shafer evidence fusion.
//!
//! - [`dst`]: mass functions over a frame of at most 8 classes, Dempster's rule and friends.
//! - [`bpa`]: paper 001's basic probability assignment by fuzzy interpolation, and feature
//!   evidence (penetration rate, covariance shape) as mass functions.

pub mod bpa;
pub mod dst;
