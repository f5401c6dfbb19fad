//! Byte formats: SICK scanner telegrams and CAN frames.
//!
//! Every format has a view over bytes (`new_unchecked`, `new_checked`, `check_len`) and a
//! `Repr` holding only valid values (`parse`, `emit`, `buffer_len`), in the smoltcp style.
//!
//! | module | format |
//! | --- | --- |
//! | [`framer`] | byte-stream framer on caller storage, shared by the SICK formats |
//! | [`lms2xx`] | SICK LMS2xx binary telegrams (RS-232/RS-422), `B0` scans, requests |
//! | [`cola`] | SICK CoLa-A / CoLa-B framing, `LMDscandata`, `sFA`, requests |
//! | [`scan`] | the fixed-size [`scan::Scan`] record and its conversion to points |
//! | [`can`] | CAN frames (see that module) |
#![deny(unsafe_code)]

pub mod can;
pub mod cola;
pub mod framer;
pub mod lms2xx;
pub mod scan;
