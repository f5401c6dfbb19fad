//! The `dst` JSON reader and the combination behind it: any document is a result or an
//! error, never a panic, and a result's masses are finite.
#![no_main]

use libfuzzer_sys::fuzz_target;
use ugv_perception::tools::dst;

fuzz_target!(|data: &[u8]| {
    let Ok(doc) = serde_json::from_slice::<serde_json::Value>(data) else {
        return;
    };
    if let Ok(out) = dst::run(&doc) {
        if let Some(k) = out.get("conflict").and_then(|k| k.as_f64()) {
            assert!(k.is_finite() && (-1e-9..=1.0 + 1e-9).contains(&k), "{k}");
        }
    }
});
