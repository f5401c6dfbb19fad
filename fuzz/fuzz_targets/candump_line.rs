//! The candump (`candump -L`) line parser and log reader: no panic, and a parsed line
//! formats back to one that parses to the same frame and time.
#![no_main]

use libfuzzer_sys::fuzz_target;
use ugv_perception::io::can::candump::{self, CandumpReader};

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    for line in text.lines() {
        if let Ok(r) = candump::parse_line(line) {
            let mut out = [0u8; 80]; // candump's line buffer
            let n = candump::format_line(r.micros, r.iface, &r.frame, &mut out);
            if let Ok(back) = std::str::from_utf8(&out[..n]) {
                let again = candump::parse_line(back.trim_end()).expect("formatted line parses");
                assert_eq!((again.micros, again.frame), (r.micros, r.frame));
            }
        }
    }
    let mut reader = CandumpReader::new(std::io::Cursor::new(data));
    let mut n = 0;
    while let Ok(Some(_)) = reader.next_frame() {
        n += 1;
        assert!(n <= data.len());
    }
});
