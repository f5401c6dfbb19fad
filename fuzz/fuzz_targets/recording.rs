//! The recording containers (pcapng, SICK emulator JSON, telegram text, CoLa records, raw
//! dumps) and everything `scan-dump` does with what they hold: framers, LMS2xx and CoLa
//! decoders. The first byte picks the file name the reader sees.
#![no_main]

use libfuzzer_sys::fuzz_target;
use ugv_perception::tools::{recording, scan_dump};
use ugv_perception::wire::lms2xx::ValueMode;

const NAMES: [&str; 5] = [
    "x.pcapng",
    "x.pcapng.json",
    "x.telegrams.txt",
    "x.cola.bin",
    "serial.bin",
];

fuzz_target!(|data: &[u8]| {
    let Some((&pick, bytes)) = data.split_first() else {
        return;
    };
    let name = NAMES[usize::from(pick) % NAMES.len()];
    let Ok(rec) = recording::parse(bytes, name) else {
        return;
    };
    let s = scan_dump::process_following_config(&rec, ValueMode::Range13FieldsDazzle, |_| {});
    // Every device frame is a scan, a duplicate, another message, a device error or an error.
    assert!(s.scans + s.duplicates + s.other_messages + s.device_errors <= s.frames);
    let bytes_in: u64 = rec.chunks.iter().map(|c| c.bytes.len() as u64).sum();
    assert!(s.leftover_bytes <= bytes_in);
    assert!(rec.stats.truncated_bytes <= bytes.len() as u64);
});
