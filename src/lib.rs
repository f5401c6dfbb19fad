//! ugv-perception: hard-real-time obstacle perception for an autonomous ground vehicle.
//!
//! # Layers
//!
//! The crate is built like firmware. The **algorithm layer** is everything that is not behind
//! the `std` feature: it is `#![no_std]`, links no `alloc`, reads no clock and takes every
//! buffer from a structure sized by the memory budget (`memory.toml`, see [`config::budget`]).
//! `cargo build --lib --no-default-features` builds it alone, which proves it cannot allocate.
//!
//! | module | stage |
//! | --- | --- |
//! | [`config`] | memory budget constants and run-time configuration |
//! | [`point`] | points and the fixed-capacity frame buffer |
//! | [`grid`] | region-of-interest crop and the vehicle-frame voxel grid |
//! | [`ground`] | road / ground segmentation |
//! | [`morph`] | top-view occupancy, depth-adaptive and traditional dilation/erosion |
//! | [`cluster`] | connected components and per-cluster statistics |
//! | [`features`] | oriented box model and the feature vector |
//! | [`fusion`] | Dempster–Shafer evidence: mass functions, rules, BPA, effective obstacles |
//! | [`detect`] | the detection pipeline that ties the stages together |
//! | [`nn`] | the int8-quantized back-propagation network |
//! | [`wire`] | byte formats: SICK telegrams, CAN frames |
//! | [`track`] | Kalman tracking of obstacles |
//! | [`corridor`] | driving corridor, brake request, steering corridor |
//! | [`status`] | status / fault logic behind the CAN heartbeat |
//! | [`time`] | integer-tick time types |
//!
//! The **std layer** (feature `std`, on by default) holds the drivers ([`io`]), the runtime
//! ([`app`]) and the host tools behind the command line ([`tools`]).
#![cfg_attr(not(feature = "std"), no_std)]
#![deny(missing_docs)]
#![deny(unsafe_code)]

pub mod cluster;
pub mod config;
pub mod corridor;
pub mod detect;
pub mod features;
pub mod fusion;
pub mod grid;
pub mod ground;
pub mod morph;
pub mod nn;
pub mod point;
pub mod status;
pub mod time;
pub mod track;
pub mod wire;

#[cfg(feature = "std")]
pub mod app;
#[cfg(feature = "std")]
pub mod io;
#[cfg(feature = "std")]
pub mod tools;
