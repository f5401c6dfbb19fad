//! CoLa-B stream framer, `LMDscandata` decoder and B→A transcoder on arbitrary bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;
use ugv_perception::wire::cola::{self, ColaB, Framing};
use ugv_perception::wire::scan::{Scan, MAX_POINTS};

#[path = "common.rs"]
mod common;

fn header_of(a: &Scan) -> (u32, u16, u16, usize, usize) {
    let h = &a.header;
    (
        h.serial,
        h.scan_counter,
        h.telegram_counter,
        a.len(),
        a.echoes(),
    )
}

fuzz_target!(|data: &[u8]| {
    let mut storage = vec![0u8; cola::MAX_FRAME_LEN];
    let mut scan = Box::new(Scan::new());
    let mut again = Box::new(Scan::new());
    let mut text = vec![0u8; cola::MAX_FRAME_LEN];
    let mut body = b"sSN LMDscandata ".to_vec();
    body.extend_from_slice(data);
    let mut payloads: Vec<Vec<u8>> = vec![body];
    for f in common::check_split::<ColaB>(data, &mut storage) {
        payloads.push(
            cola::frame_payload(Framing::B, &f)
                .expect("framed CoLa-B frame checks")
                .to_vec(),
        );
    }
    for p in &payloads {
        let Ok(m) = cola::parse_message(p) else {
            continue;
        };
        if cola::decode_scandata(Framing::B, &m, &mut scan).is_err() {
            assert!(scan.is_empty());
            continue;
        }
        assert!(scan.len() <= MAX_POINTS);
        // A scan that decodes as CoLa-B transcodes to CoLa-A and decodes to the same scan.
        if let Ok(n) = cola::transcode_scandata_b_to_a(p, &mut text) {
            let ma = cola::parse_message(&text[..n]).expect("transcoded message splits");
            cola::decode_scandata(Framing::A, &ma, &mut again).expect("transcoded scan decodes");
            assert_eq!(header_of(&scan), header_of(&again));
            assert_eq!(scan.ranges_mm(0), again.ranges_mm(0));
        }
    }
});
