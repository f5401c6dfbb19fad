//! Robustness of the blob parser and of int8 inference (a property-based stand-in for a fuzz
//! target, seeded with the real embedded blob): arbitrary bytes never panic; a real blob with
//! random bytes changed *and its CRC recomputed* (so the damage reaches the deeper checks and
//! the weights) either is refused or gives a network whose inference does not panic.

use proptest::prelude::*;
use ugv_perception::nn::{blob, URBAN_BLOB};
use ugv_perception::perception::features::FEATURE_LEN;

fn with_crc(mut b: Vec<u8>) -> Vec<u8> {
    if b.len() >= 4 {
        let n = b.len() - 4;
        let crc = blob::crc32(&b[..n]);
        b[n..].copy_from_slice(&crc.to_le_bytes());
    }
    b
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(500))]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..4000)) {
        let _ = blob::parse(&bytes);
        let _ = blob::parse(&with_crc(bytes));
    }

    #[test]
    fn mutated_real_blob_is_refused_or_safe(
        edits in prop::collection::vec((0usize..4000, any::<u8>()), 1..12),
        cut in 0usize..64,
        features in prop::array::uniform32(any::<f32>()),
    ) {
        let mut b = URBAN_BLOB.to_vec();
        for (at, v) in edits {
            let i = at % b.len();
            b[i] = v;
        }
        if cut > 56 {
            b.truncate(b.len() - cut);
        }
        let b = with_crc(b);
        if let Ok(net) = blob::parse(&b) {
            let mut f = [0.0f32; FEATURE_LEN];
            f.copy_from_slice(&features[..FEATURE_LEN]);
            let out = net.infer_array(&f);
            prop_assert!((out.class as usize) < net.n_out());
            let p = out.probabilities();
            prop_assert!(p.iter().all(|v| v.is_finite()));
        }
    }
}
