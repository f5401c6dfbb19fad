//! Shared helpers of the `can_*` integration tests: the independent Python checker, a
//! deterministic value generator and scratch files.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

use ugv_perception::wire::can::messages::{MessageDef, MAX_SIGNALS};

/// The crate root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The DBC file.
pub fn dbc() -> PathBuf {
    root().join("can/ugv_perception.dbc")
}

/// A fresh scratch directory for one test.
pub fn scratch(test: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("can-{test}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

/// Runs `hil/can_check.py <args>` and returns (exit ok, parsed JSON stdout).
///
/// Panics with the script's stderr when Python or cantools cannot run at all: these
/// independent clients are part of the test environment (`.ci/run` installs them).
pub fn run_check(args: &[&str]) -> (bool, serde_json::Value) {
    let script = root().join("hil/can_check.py");
    let out = Command::new("python3")
        .arg(&script)
        .args(args)
        .output()
        .expect("python3 must be installed (see hil/requirements.txt)");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let json = serde_json::from_str(stdout.trim()).unwrap_or_else(|e| {
        panic!("can_check.py {args:?} printed no JSON ({e}).\nstdout: {stdout}\nstderr: {stderr}")
    });
    (out.status.success(), json)
}

/// Path as &str for command lines.
pub fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// A small deterministic generator (xorshift64*).
pub struct Rng(u64);

impl Rng {
    /// Seeded generator.
    pub fn new(seed: u64) -> Self {
        Self(seed.max(1))
    }
    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Uniform in [lo, hi].
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
}

/// How to pick each signal's value.
#[derive(Clone, Copy)]
pub enum Pick {
    /// Every signal at its DBC minimum.
    Min,
    /// Every signal at its DBC maximum.
    Max,
    /// Uniform within the range.
    Random,
}

/// The value nearest `v` whose f32 rounding stays inside [min, max].
fn inside_as_f32(v: f64, min: f64, max: f64) -> f64 {
    let mut x = v as f32;
    for _ in 0..8 {
        if f64::from(x) > max {
            x = f32::from_bits(if x > 0.0 {
                x.to_bits() - 1
            } else {
                x.to_bits() + 1
            });
        } else if f64::from(x) < min {
            x = f32::from_bits(if x > 0.0 {
                x.to_bits() + 1
            } else {
                x.to_bits() - 1
            });
        }
    }
    f64::from(x)
}

/// Physical values for every signal of `def` from index 2 on.
pub fn pick_values(def: &MessageDef, pick: Pick, rng: &mut Rng) -> [f64; MAX_SIGNALS] {
    let mut v = [0.0; MAX_SIGNALS];
    for (i, sig) in def.signals.iter().enumerate().skip(2) {
        let raw_span = (sig.max - sig.min) / sig.factor;
        let x = match pick {
            Pick::Min => sig.min,
            Pick::Max => sig.max,
            Pick::Random if sig.factor == 1.0 || raw_span < 40.0 => {
                // integer-valued and small signals: a random raw step
                let steps = raw_span.round() as u64 + 1;
                sig.min + (rng.next_u64() % steps) as f64 * sig.factor
            }
            Pick::Random => rng.range(sig.min, sig.max),
        };
        v[i] = if sig.factor == 1.0 {
            x
        } else {
            inside_as_f32(x, sig.min, sig.max)
        };
    }
    v
}
