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
/// independent clients are part of the test environment (`./test.sh` installs them).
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

use ugv_perception::decide::status::{MonitorParams, StatusMonitor};
use ugv_perception::decide::track::{Detection, EgoMotion};
use ugv_perception::io::can::{CanBackend, TxQueue, TxWorker};
use ugv_perception::perception::detect::DetectorStorage;
use ugv_perception::runtime::cycle::{Cycle, CycleParams};
use ugv_perception::time::{Duration, Instant};
use ugv_perception::wire::can::messages::{encode, sensor, VehMotion};
use ugv_perception::wire::can::AliveCounter;

/// A replayed run on a simulated clock: the vehicle drives at 8 m/s towards a static
/// obstacle in its path, past one beside the path, while a pedestrian crosses. Every 10 ms
/// the transmit worker runs; every 20 ms a `VEH_Motion` frame arrives; every 100 ms a
/// perception cycle runs (the decision half of `runtime::cycle::Cycle` on these
/// detections). All frames go through the real `TxQueue` and `TxWorker` into `backend`. Returns the backend and the number of frames sent.
pub fn replay_run<B: CanBackend>(backend: B, seconds: i64) -> (B, u64) {
    let t0 = Instant::from_millis(0);
    let mut storage = DetectorStorage::new();
    let mut cycle = Cycle::new(CycleParams::default(), &mut storage).expect("the cycle builds");
    let mut monitor = StatusMonitor::new(MonitorParams::default(), t0);
    let queue = TxQueue::from_budget();
    let mut worker = TxWorker::new(backend);
    let mut veh_counter = AliveCounter::new();
    let speed = 8.0f32;
    for tick in 0..=(seconds * 100) {
        let now = Instant::from_millis(tick * 10);
        let t = tick as f32 * 0.01;
        if tick % 2 == 0 {
            let m = VehMotion {
                speed_valid: true,
                yaw_rate_valid: true,
                speed_mps: speed,
                yaw_rate_rps: 0.0,
            };
            monitor.vehicle_frame(now, &encode(&m, &mut veh_counter));
        }
        if tick % 10 == 0 {
            let start = now;
            let det = |x: f32, y: f32, class: u8, bel: f32, pl: f32| Detection {
                x,
                y,
                z: -0.8,
                length: 0.8,
                width: 0.8,
                height: 1.0,
                yaw: 0.1,
                class,
                bel,
                pl,
                points: 50,
                ..Default::default()
            };
            let dets = [
                det(45.0 - speed * t, 0.2, 5, 0.55, 0.9),
                det(30.0 - speed * t, 4.0, 7, 0.3, 0.8),
                det(25.0 - speed * t + 0.0, -6.0 + 1.2 * t, 2, 0.1, 0.7),
            ];
            let visible: Vec<Detection> = dets.iter().copied().filter(|d| d.x > 0.5).collect();
            monitor.sensor_seen(sensor::LASER_FRONT, now);
            let ego = EgoMotion {
                speed_mps: speed,
                yaw_rate_rps: 0.0,
            };
            let untrusted = monitor.output_untrusted(now);
            let r = cycle.run_detections(now, ego, &visible, untrusted);
            assert_eq!(r.result.frames, cycle.frames().len());
            for f in cycle.frames() {
                queue.push(*f);
            }
            monitor.cycle_finished(now, Duration::from_micros(3_000 + (tick % 7) * 100));
            let _ = start;
        }
        monitor.set_tx_counts(queue.counts().to_tx_counts());
        if let Some((_, hb)) = monitor.poll(now) {
            for f in hb {
                queue.push(f);
            }
        }
        worker.service(&queue, now, usize::MAX);
    }
    let sent = queue.counts().sent;
    assert_eq!(
        queue.counts().to_tx_counts().dropped,
        0,
        "the run loses no frame"
    );
    (worker.into_inner(), sent)
}
