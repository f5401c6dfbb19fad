//! The committed int8 blobs (`src/nn/weights_*.bin`) are exactly what the training program
//! produces for the default configuration and seed, on the shared data.

use std::path::Path;

use ugv_perception::nn::{blob, Profile, OFFROAD_BLOB, URBAN_BLOB};
use ugv_perception::tools::train::{data, network as train};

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
    let (samples, _, missing) = data::load_all(&root).expect("data loads");
    assert!(missing.is_empty(), "data incomplete: {missing:?}");
    for (profile, committed, name) in [
        (Profile::Urban, URBAN_BLOB, "weights_urban.bin"),
        (Profile::OffRoad, OFFROAD_BLOB, "weights_offroad.bin"),
    ] {
        let out = train::run(&samples, profile, &train::TrainConfig::default(), None);
        assert!(
            out.blob == committed,
            "src/nn/{name} is stale: regenerate with `ugv-perception train --profile {} --out src/nn/{name}`",
            if profile == Profile::Urban { "urban" } else { "offroad" }
        );
        let net = blob::parse(committed).unwrap();
        assert_eq!(net, out.quant);
        // The int8 accuracy stored as reliability is the one measured on the held-out split.
        assert!((net.reliability as f64 - out.int8_confusion.accuracy()).abs() < 1e-6);
        // The int8 network stays close to the float one on the held-out objects.
        let gap = (out.float_confusion.accuracy() - out.int8_confusion.accuracy()).abs();
        assert!(gap <= 0.02, "{name}: float/int8 gap {gap}");
        assert!(
            out.int8_confusion.accuracy() > 0.85,
            "{name}: accuracy {}",
            out.int8_confusion.accuracy()
        );
    }
    let _ = Path::new(env!("CARGO_MANIFEST_DIR"));
}
