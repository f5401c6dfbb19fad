//! CoLa-A stream framer and `LMDscandata` decoder on arbitrary bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;
use ugv_perception::wire::cola::{self, ColaA, Framing};
use ugv_perception::wire::scan::{Scan, MAX_POINTS};

#[path = "common.rs"]
mod common;

fuzz_target!(|data: &[u8]| {
    let mut storage = vec![0u8; cola::MAX_FRAME_LEN];
    let mut scan = Box::new(Scan::new());
    for f in common::check_split::<ColaA>(data, &mut storage) {
        let p = cola::frame_payload(Framing::A, &f).expect("framed CoLa-A frame has markers");
        if let Ok(m) = cola::parse_message(p) {
            if cola::decode_scandata(Framing::A, &m, &mut scan).is_ok() {
                assert!(scan.len() <= MAX_POINTS);
            } else {
                assert!(scan.is_empty());
            }
        }
    }
    // The decoder on the raw input, as if it were one message body.
    let mut body = b"sSN LMDscandata ".to_vec();
    body.extend_from_slice(data);
    if let Ok(m) = cola::parse_message(&body) {
        let _ = cola::decode_scandata(Framing::A, &m, &mut scan);
    }
});
