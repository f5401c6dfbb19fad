//! Benchmark of the classification path: int8 network inference per object, one Dempster
//! fusion of three sources over five classes, and one full obstacle decision
//! (`fusion::classify`), alone and as a seed ensemble of three. Run with `cargo run --release --example classify_bench`.
//!
//! Each figure is the median over 31 batches of the per-call time in a batch of calls on
//! varied inputs (so nothing is hoisted out of the loop), plus the slowest batch. Two clocks:
//! wall time, and the thread's CPU time (`CLOCK_THREAD_CPUTIME_ID`), which leaves out the
//! time the thread was preempted — on a shared machine the CPU-time figure is the cost.

use std::hint::black_box;
use std::time::Instant;

use ugv_perception::fusion::classify::{Classifier, Evidence};
use ugv_perception::fusion::dst::{self, Mass};
use ugv_perception::nn::Profile;
use ugv_perception::perception::features::FeatureVector;

const BATCHES: usize = 31;

/// CPU time of the calling thread (ns).
fn thread_cpu_ns() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; the call only writes into it.
    #[allow(unsafe_code)]
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return f64::NAN;
    }
    ts.tv_sec as f64 * 1e9 + ts.tv_nsec as f64
}

/// (wall median, wall slowest, CPU median, CPU slowest) per call, ns.
fn time_per_call(calls: usize, mut f: impl FnMut(usize)) -> [f64; 4] {
    for i in 0..calls {
        f(i); // warm-up
    }
    let mut wall = Vec::with_capacity(BATCHES);
    let mut cpu = Vec::with_capacity(BATCHES);
    for _ in 0..BATCHES {
        let t = Instant::now();
        let c = thread_cpu_ns();
        for i in 0..calls {
            f(i);
        }
        cpu.push((thread_cpu_ns() - c) / calls as f64);
        wall.push(t.elapsed().as_secs_f64() * 1e9 / calls as f64);
    }
    wall.sort_by(|a, b| a.total_cmp(b));
    cpu.sort_by(|a, b| a.total_cmp(b));
    [
        wall[BATCHES / 2],
        wall[BATCHES - 1],
        cpu[BATCHES / 2],
        cpu[BATCHES - 1],
    ]
}

fn features(i: usize) -> FeatureVector {
    let k = (i % 97) as f32 / 97.0;
    FeatureVector {
        area: 0.1 + 8.0 * k,
        volume: 0.2 + 12.0 * k,
        density: 0.2 + 0.5 * k,
        reflectance_variance: 0.02 * k,
        eigenvalues: [0.3 + k, 0.1 + 0.3 * k, 0.05 + 0.1 * k],
        points: 50 + (i % 900) as u32,
        range: 3.0 + 15.0 * k,
        length: 0.3 + 4.0 * k,
        width: 0.3 + 1.5 * k,
        height: 0.7 + 1.0 * k,
        fill: 0.2 + 0.5 * k,
        linearity: 0.8 - 0.5 * k,
        planarity: 0.1 + 0.4 * k,
        verticality: 0.6 - 0.5 * k,
        z_centroid: 0.5,
        z_spread: 0.29,
        face_depth: 0.3 * k,
        side_depth: 0.3 + 0.5 * k,
        side_share: 0.1 + 0.2 * k,
    }
}

fn main() {
    let classifier = match Classifier::new(Profile::Urban) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: embedded network refused: {e}");
            std::process::exit(1);
        }
    };
    let inputs: Vec<FeatureVector> = (0..1024).map(features).collect();

    let nn = time_per_call(20_000, |i| {
        black_box(classifier.net.infer(black_box(&inputs[i % inputs.len()])));
    });

    // Three random sources over five classes, each with singletons, a pair and Θ.
    let mut seed = 0x1234_5678_9abc_def0u64;
    let mut rnd = || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 11) as f64 / (1u64 << 53) as f64
    };
    let sources: Vec<[Mass; 3]> = (0..256)
        .map(|_| {
            let mut s = [Mass::vacuous(5).unwrap(); 3];
            for m in s.iter_mut() {
                let w: Vec<f64> = (0..4).map(|_| 0.05 + rnd()).collect();
                let t: f64 = w.iter().sum();
                *m = Mass::from_focal(
                    5,
                    &[
                        (0b00001, w[0] / t),
                        (0b00010, w[1] / t),
                        (0b01100, w[2] / t),
                        (0b11111, w[3] / t),
                    ],
                )
                .unwrap();
            }
            s
        })
        .collect();
    let ds = time_per_call(20_000, |i| {
        black_box(dst::dempster_n(black_box(&sources[i % sources.len()]))).ok();
    });

    let cl = time_per_call(5_000, |i| {
        let ev = Evidence {
            penetration: Some((i % 10) as f64 / 10.0),
            camera: None,
        };
        black_box(classifier.classify(black_box(&inputs[i % inputs.len()]), &ev));
    });

    // A seed ensemble of three (two more members; copies cost what other seeds cost).
    let members = [classifier.net, classifier.net];
    let ens = time_per_call(5_000, |i| {
        let ev = Evidence {
            penetration: Some((i % 10) as f64 / 10.0),
            camera: None,
        };
        black_box(classifier.classify_ensemble(
            black_box(&members),
            black_box(&inputs[i % inputs.len()]),
            &ev,
        ));
    });

    println!("classification benchmarks, per call (median / slowest of {BATCHES} batches)");
    println!("| stage | CPU time median | CPU slowest | wall median | wall slowest | target |");
    println!("| --- | --- | --- | --- | --- | --- |");
    let row = |name: &str, t: [f64; 4], target: &str| {
        println!(
            "| {name} | {:.0} ns | {:.0} ns | {:.0} ns | {:.0} ns | {target} |",
            t[2], t[3], t[0], t[1]
        );
    };
    row("int8 BP network, one object (9-50-30-5)", nn, "< 5 µs");
    row("Dempster, 3 sources × 5 classes", ds, "< 2 µs");
    row(
        "full decision (net + shape + penetration + camera slot)",
        cl,
        "—",
    );
    row(
        "the same, seed ensemble of 3 (`classify_ensemble`, two more networks)",
        ens,
        "—",
    );
}
