//! Benchmark of the classification path: int8 network inference per object, one Dempster
//! fusion of three sources over five classes, and one full obstacle decision
//! (`fusion::classify`). Run with `cargo run --release --example classify_bench`.
//!
//! Each figure is the median over 31 batches of the per-call time in a batch of calls on
//! varied inputs (so nothing is hoisted out of the loop), plus the slowest batch.

use std::hint::black_box;
use std::time::Instant;

use ugv_perception::features::FeatureVector;
use ugv_perception::fusion::classify::{Classifier, Evidence};
use ugv_perception::fusion::dst::{self, Mass};
use ugv_perception::nn::Profile;

const BATCHES: usize = 31;

fn time_per_call(calls: usize, mut f: impl FnMut(usize)) -> (f64, f64) {
    for i in 0..calls {
        f(i); // warm-up
    }
    let mut per = Vec::with_capacity(BATCHES);
    for _ in 0..BATCHES {
        let t = Instant::now();
        for i in 0..calls {
            f(i);
        }
        per.push(t.elapsed().as_secs_f64() * 1e9 / calls as f64);
    }
    per.sort_by(|a, b| a.total_cmp(b));
    (per[BATCHES / 2], per[BATCHES - 1])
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
    }
}

fn main() {
    let classifier = match Classifier::new(Profile::Urban) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: embedded network refused: {e:?}");
            std::process::exit(1);
        }
    };
    let inputs: Vec<FeatureVector> = (0..1024).map(features).collect();

    let (nn_p50, nn_max) = time_per_call(20_000, |i| {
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
    let (ds_p50, ds_max) = time_per_call(20_000, |i| {
        black_box(dst::dempster_n(black_box(&sources[i % sources.len()]))).ok();
    });

    let (cl_p50, cl_max) = time_per_call(5_000, |i| {
        let ev = Evidence {
            penetration: Some((i % 10) as f64 / 10.0),
            camera: None,
        };
        black_box(classifier.classify(black_box(&inputs[i % inputs.len()]), &ev));
    });

    println!("classification benchmarks (median / slowest of {BATCHES} batches, per call)");
    println!("| stage | median | slowest batch | target |");
    println!("| --- | --- | --- | --- |");
    println!(
        "| int8 BP network, one object (9-50-30-5) | {:.0} ns | {:.0} ns | < 5 µs |",
        nn_p50, nn_max
    );
    println!(
        "| Dempster, 3 sources × 5 classes | {:.0} ns | {:.0} ns | < 2 µs |",
        ds_p50, ds_max
    );
    println!(
        "| full decision (net + shape + penetration + camera slot) | {:.0} ns | {:.0} ns | — |",
        cl_p50, cl_max
    );
}
