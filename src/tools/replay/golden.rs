//! Golden `candump -L` logs: read, compare frame by frame, and when they differ say how in
//! decoded signals (`t=1.300 UGV_BrakeRequest Brk_Decel 3.5 → 0`), not in hex.

use crate::io::can::candump::CandumpReader;
use crate::wire::can::messages::{self, MAX_SIGNALS};
use crate::wire::can::CanFrame;
use anyhow::{Context, Result};
use std::fmt::Write as _;
use std::path::Path;

/// Frames of a candump log with their times (µs).
///
/// # Errors
/// An unreadable file or a line that is not `candump -L`.
pub fn read_log(path: &Path) -> Result<Vec<(i64, CanFrame)>> {
    let f = std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
    let mut r = CandumpReader::new(std::io::BufReader::new(f));
    let mut out = Vec::new();
    while let Some(x) = r
        .next_frame()
        .map_err(|e| anyhow::anyhow!("{}: {e:?}", path.display()))?
    {
        out.push(x);
    }
    Ok(out)
}

/// One frame's signals as `name=value` pairs.
pub fn describe(frame: &CanFrame) -> String {
    let Some(def) = messages::by_id(frame.id().raw() as u16) else {
        return format!("id 0x{:03X} data {:02X?}", frame.id().raw(), frame.data());
    };
    let mut data = [0u8; 8];
    data[..frame.data().len()].copy_from_slice(frame.data());
    let mut v = [0f64; MAX_SIGNALS];
    messages::raw_values(def, &data, &mut v);
    let mut s = String::from(def.name);
    for (sig, val) in def.signals.iter().zip(v.iter()) {
        let _ = write!(s, " {}={}", sig.name, trim(*val));
    }
    s
}

fn trim(v: f64) -> String {
    let s = format!("{v:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s.is_empty() || s == "-" {
        "0".into()
    } else {
        s.to_string()
    }
}

/// Signal-by-signal differences of two frames of the same message.
fn signal_diff(a: &CanFrame, b: &CanFrame) -> String {
    let Some(def) = messages::by_id(a.id().raw() as u16) else {
        return format!("{:02X?} → {:02X?}", a.data(), b.data());
    };
    let mut da = [0u8; 8];
    let mut db = [0u8; 8];
    da[..a.data().len()].copy_from_slice(a.data());
    db[..b.data().len()].copy_from_slice(b.data());
    let (mut va, mut vb) = ([0f64; MAX_SIGNALS], [0f64; MAX_SIGNALS]);
    messages::raw_values(def, &da, &mut va);
    messages::raw_values(def, &db, &mut vb);
    let mut s = String::from(def.name);
    for ((sig, x), y) in def.signals.iter().zip(va.iter()).zip(vb.iter()) {
        if x != y {
            let _ = write!(s, " {} {} → {}", sig.name, trim(*x), trim(*y));
        }
    }
    s
}

/// Compare `expected` (golden) with `got`; `None` when they match frame for frame and
/// time for time, else a readable diff of at most `max_lines` differences.
pub fn diff(
    expected: &[(i64, CanFrame)],
    got: &[(i64, CanFrame)],
    max_lines: usize,
) -> Option<String> {
    if expected == got {
        return None;
    }
    let mut s = String::new();
    let _ = writeln!(
        s,
        "golden: {} frames, this run: {} frames",
        expected.len(),
        got.len()
    );
    let mut shown = 0;
    let n = expected.len().max(got.len());
    for i in 0..n {
        if shown >= max_lines {
            let _ = writeln!(s, "  … (more differences not shown)");
            break;
        }
        match (expected.get(i), got.get(i)) {
            (Some(e), Some(g)) if e == g => {}
            (Some((te, fe)), Some((tg, fg))) => {
                shown += 1;
                if fe.id() == fg.id() && te == tg {
                    let _ = writeln!(
                        s,
                        "  #{i} t={:.3}s {}",
                        *te as f64 * 1e-6,
                        signal_diff(fe, fg)
                    );
                } else {
                    let _ = writeln!(
                        s,
                        "  #{i} golden t={:.3}s {}",
                        *te as f64 * 1e-6,
                        describe(fe)
                    );
                    let _ = writeln!(
                        s,
                        "  #{i} run    t={:.3}s {}",
                        *tg as f64 * 1e-6,
                        describe(fg)
                    );
                }
            }
            (Some((te, fe)), None) => {
                shown += 1;
                let _ = writeln!(
                    s,
                    "  #{i} missing in this run: t={:.3}s {}",
                    *te as f64 * 1e-6,
                    describe(fe)
                );
            }
            (None, Some((tg, fg))) => {
                shown += 1;
                let _ = writeln!(
                    s,
                    "  #{i} not in golden: t={:.3}s {}",
                    *tg as f64 * 1e-6,
                    describe(fg)
                );
            }
            (None, None) => {}
        }
    }
    Some(s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::can::messages::BrakeRequest;

    #[test]
    fn a_changed_deceleration_is_named_in_the_diff() {
        let a = messages::encode_with_counter(
            &BrakeRequest {
                request: true,
                decel_mps2: 3.5,
                ..BrakeRequest::default()
            },
            1,
        );
        let b = messages::encode_with_counter(&BrakeRequest::default(), 1);
        assert!(diff(&[(100, a)], &[(100, a)], 5).is_none());
        let d = diff(&[(100_000, a)], &[(100_000, b)], 5).unwrap();
        assert!(d.contains("Brk_Decel 3.5 → 0"), "{d}");
        assert!(d.contains("Brk_Request 1 → 0"), "{d}");
        let d = diff(&[(100_000, a)], &[], 5).unwrap();
        assert!(d.contains("missing in this run"), "{d}");
    }
}
