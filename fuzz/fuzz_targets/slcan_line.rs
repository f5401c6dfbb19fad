//! The slcan (Lawicel) line parser and stream reader: no panic, and a parsed data frame
//! encodes back to a line that parses to the same frame.
#![no_main]

use libfuzzer_sys::fuzz_target;
use ugv_perception::io::can::slcan::{self, Slcan, SlcanLine};
use ugv_perception::io::can::CanBackend;

fuzz_target!(|data: &[u8]| {
    for line in data.split(|&b| b == b'\r') {
        if let Ok(SlcanLine::Frame(f)) = slcan::parse_line(line) {
            let mut out = [0u8; slcan::MAX_LINE];
            let n = slcan::encode_frame(&f, &mut out);
            assert_eq!(slcan::parse_line(&out[..n - 1]), Ok(SlcanLine::Frame(f)));
        }
    }
    let mut s = Slcan::new(std::io::Cursor::new(data.to_vec()));
    let mut frames = 0;
    while let Ok(Some(_)) = s.try_recv() {
        frames += 1;
        assert!(frames <= data.len());
    }
});
