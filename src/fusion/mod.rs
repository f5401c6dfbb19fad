//! Dempster–Shafer evidence fusion.
//!
//! - [`dst`]: mass functions over a frame of at most 8 classes, Dempster's rule and friends.
//! - [`bpa`]: paper 001's basic probability assignment by fuzzy interpolation, and feature
//!   evidence (penetration rate, covariance shape) as mass functions.
//! - [`classify`]: one obstacle's class decision fusing the int8 network, the feature
//!   evidence and the camera.
//! - [`camera`]: the camera's per-obstacle features (S/V ratio, texture contrast, outline
//!   curvature) as mass functions, and the water-obstacle rule.
//! - [`effective`]: front-view and top-view evidence that a candidate is an effective obstacle.

pub mod bpa;
pub mod camera;
pub mod classify;
pub mod dst;
pub mod effective;
