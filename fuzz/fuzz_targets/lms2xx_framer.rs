//! LMS2xx stream framer and `B0` decoder on arbitrary bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;
use ugv_perception::wire::lms2xx::{self, Lms2xx, ValueMode};
use ugv_perception::wire::scan::Scan;

#[path = "common.rs"]
mod common;

fuzz_target!(|data: &[u8]| {
    let mut storage = vec![0u8; 4 * lms2xx::MAX_FRAME_LEN];
    let mut scan = Box::new(Scan::new());
    for f in common::check_split::<Lms2xx>(data, &mut storage) {
        // The framer only returns frames whose CRC checks.
        let t = lms2xx::TelegramRepr::parse_bytes(&f).expect("framed telegram parses");
        for mode in [
            ValueMode::Range13FieldsDazzle,
            ValueMode::Range13Reflector,
            ValueMode::Range16,
        ] {
            if lms2xx::decode_scan(&t, mode, &mut scan).is_ok() {
                assert!(scan.len() <= 401);
                let _ = scan.point(0, 0);
            }
        }
    }
});
