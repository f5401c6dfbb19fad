//! Byte formats: SICK scanner telegrams and CAN frames.
//!
//! Every format has a view over bytes (`new_unchecked`, `new_checked`, `check_len`) and a
//! `Repr` holding only valid values (`parse`, `emit`, `buffer_len`), in the smoltcp style.
#![deny(unsafe_code)]

pub mod can;
