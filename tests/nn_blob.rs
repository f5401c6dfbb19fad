//! The committed int8 blobs (`src/nn/weights_*.bin`) are exactly what the training program
//! produces for the default configuration and seed, on the shared data.

use std::path::Path;

use ugv_perception::nn::{blob, Profile, OFFROAD_BLOB, URBAN_BLOB};
use ugv_perception::perception::features::FEATURE_LEN;
use ugv_perception::tools::train::{data, network as train, sim_data};

#[test]
fn committed_blobs_match_the_training_output() {
    if cfg!(debug_assertions) {
        println!("SKIPPED: training 2000 epochs needs an optimised build (cargo test --release)");
        return;
    }
    let root = data::default_root();
    if !root.join("lidarnet_objects/lidarnet_objects.csv").is_file() {
        println!("SKIPPED: {} not found", root.display());
        return;
    }
    for (profile, committed, name) in [
        (Profile::Urban, URBAN_BLOB, "weights_urban.bin"),
        (Profile::OffRoad, OFFROAD_BLOB, "weights_offroad.bin"),
    ] {
        let (samples, _, missing) = data::load_for(&root, profile).expect("data loads");
        assert!(missing.is_empty(), "data incomplete: {missing:?}");
        let dep = train::deploy(
            &samples,
            profile,
            &train::TrainConfig::default(),
            &|_| true,
            None,
        );
        let out = &dep.pooled;
        assert!(
            dep.blob == committed,
            "src/nn/{name} is stale: regenerate with `ugv-perception train --profile {} --out src/nn/{name}`",
            if profile == Profile::Urban { "urban" } else { "offroad" }
        );
        let net = blob::parse(committed).unwrap();
        assert_eq!(net, dep.quant);
        // The reliability stored is the mean leave-one-dataset-out int8 accuracy on the
        // objects of classes each run trained on (urban) or the pooled held-out accuracy
        // (off-road), and the soft-max was softened (never sharpened) by the fitted
        // temperature.
        assert!(
            dep.lodo.len() >= 3,
            "{name}: {} left-out data sets",
            dep.lodo.len()
        );
        let acc: Vec<f64> = dep
            .lodo
            .iter()
            .filter_map(|(_, o)| {
                let seen: Vec<_> = o.test.iter().filter(|t| o.counts.0[t.1] > 0).collect();
                let ok = seen
                    .iter()
                    .filter(|t| o.quant.infer_array(&t.0).class as usize == t.1)
                    .count();
                (!seen.is_empty()).then(|| ok as f64 / seen.len() as f64)
            })
            .collect();
        let mean = acc.iter().sum::<f64>() / acc.len() as f64;
        let want = if train::calibrates_across_sensors(profile) {
            mean
        } else {
            out.int8_confusion.accuracy()
        };
        assert!(
            (net.reliability as f64 - want).abs() < 1e-6,
            "{name}: {} vs {acc:?}",
            net.reliability
        );
        // One reliability for every class (the per-class discount is measured by
        // `train --lodo`, not deployed); entries beyond the outputs are 0.
        let n_out = profile.classes().len();
        assert!(
            net.class_reliability[..n_out]
                .iter()
                .all(|&r| r == net.reliability)
                && net.class_reliability[n_out..].iter().all(|&r| r == 0.0),
            "{name}: class reliabilities {:?}",
            net.class_reliability
        );
        // The temperature is fitted by a search over [0.25, 20]: it must lie inside, not at a
        // bound (a fit pinned there did not find the optimum). Below 1 is honest too: a
        // network trained on noisy inputs with averaged weights is less confident than its
        // accuracy warrants, and the calibration sharpens it (off-road since session 7).
        assert!(
            dep.temperature > 0.26 && dep.temperature < 19.9,
            "{name}: temperature {}",
            dep.temperature
        );
        // The int8 network stays close to the float one on the held-out objects.
        let gap = (out.float_confusion.accuracy() - out.int8_confusion.accuracy()).abs();
        assert!(gap <= 0.02, "{name}: float/int8 gap {gap}");
        // Off-road's held-out split includes the simulator's clusters (partial views of
        // rocks and shrubs from four scan lines: about 71 % right) and is held to 0.80 as a
        // whole. Urban's includes the simulated MRS1104 streets since session 8 (about 82 %
        // right): its floor of 0.85 is on the real held-out objects (`train` prints them as
        // "pooled, real data sets only"), as before the simulator joined.
        let (accuracy, floor) = if profile == Profile::Urban {
            // As the network reads them (`out.test` holds those inputs).
            let cfg = train::TrainConfig::default();
            let sim: Vec<[f32; FEATURE_LEN]> = samples
                .iter()
                .filter(|s| s.source == sim_data::SOURCE)
                .map(|s| cfg.inputs(&s.features))
                .collect();
            let real: Vec<_> = out.test.iter().filter(|t| !sim.contains(&t.0)).collect();
            assert!(
                real.len() < out.test.len() && !real.is_empty(),
                "{name}: {} real of {} held out",
                real.len(),
                out.test.len()
            );
            let right = real
                .iter()
                .filter(|t| dep.quant.infer_array(&t.0).class as usize == t.1)
                .count();
            (right as f64 / real.len() as f64, 0.85)
        } else {
            (out.int8_confusion.accuracy(), 0.80)
        };
        assert!(accuracy > floor, "{name}: accuracy {accuracy}");
    }
    let _ = Path::new(env!("CARGO_MANIFEST_DIR"));
}
