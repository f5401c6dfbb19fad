//! The camera path of paper 001 §3 (no_std, no allocation): registration of the camera with
//! the laser, the adaptive Gaussian mixture of the traversable colour, the per-pixel
//! traversable classification with its geometric priors, and camera evidence per obstacle.
//!
//! | module | what |
//! | --- | --- |
//! | [`registration`] | calibration (KITTI files, intrinsics + mount), projection, ground-plane back-projection, horizon, round-trip check |
//! | [`colour`] | colour spaces of the model (RGB, chromaticity + log intensity, HSV cone) |
//! | [`gmm`] | bounded training set, EM, frame-to-frame adaptation of the mixture |
//! | [`traversable`] | train / classify / connect, and the result in the lattice map |
//! | [`evidence`] | saturation/value ratio, grey-level contrast, chain-code curvature per obstacle patch |
//!
//! Buffers are sized by `memory.toml` `[camera_model]`.

pub mod colour;
pub mod evidence;
pub mod gmm;
pub mod registration;
pub mod traversable;
