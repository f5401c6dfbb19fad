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
//! | [`time`] | integer-tick time types |
//! | [`wire`] | byte formats: SICK telegrams, CAN frames |
//! | [`perception`] | grid, ground, morphology, clusters, boxes and features, detection |
//! | [`fusion`] | Dempster–Shafer evidence: mass functions, rules, BPA, effective obstacles, class decision |
//! | [`nn`] | the int8-quantized back-propagation network (inference only) |
//! | [`decide`] | tracking, corridor, brake and steering requests, status |
//!
//! The **std layer** (feature `std`, on by default) holds the thread hand-offs ([`sync`]),
//! the drivers ([`io`]), the test doubles ([`testkit`]) and the host tools behind the
//! command line ([`tools`]). Arrows run one way: tools → io → sync; decide → fusion → nn;
//! perception → wire / point.
#![cfg_attr(not(feature = "std"), no_std)]
#![deny(missing_docs)]
#![deny(unsafe_code)]

pub mod config;
pub mod decide;
pub mod fusion;
pub mod nn;
pub mod perception;
pub mod point;
pub mod time;
pub mod wire;

#[cfg(feature = "std")]
pub mod io;
#[cfg(feature = "std")]
pub mod runtime;
#[cfg(feature = "std")]
pub mod sync;
#[cfg(feature = "std")]
pub mod testkit;
#[cfg(feature = "std")]
pub mod tools;
