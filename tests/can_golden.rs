//! The CAN encoders give, byte for byte, the frames of the hand-written encoders they
//! replaced (`tests/golden/can_random.candump`, written by the hand-written encoders of
//! `wire::can::messages` before the code was generated from the DBC).
//!
//! For every message: every signal at its DBC minimum, at its maximum, then random values —
//! within the DBC ranges (integer signals) and, for scaled signals, also far outside them,
//! at ±infinity and NaN, so the saturation and NaN rules are compared too. The values go
//! through the message struct (`Message::from_values`), exactly as a caller's would, and are
//! encoded with alive counter `k % 15`. `UGV_BLESS=1` rewrites the golden file (do that only
//! for a deliberate change of the bus format, and review the diff like code).

mod can_support;

use can_support::{pick_values, Pick, Rng};
use std::fmt::Write as _;
use ugv_perception::io::can::candump::format_line;
use ugv_perception::wire::can::messages::{
    encode_with_counter, BrakeRequest, Diag, Message, ObjA, ObjB, ObjC, ObjHeader, Status,
    SteerCorridor, VehGnssPos, VehImu, VehMotion,
};

/// Random cases per message after the minimum and the maximum.
const RANDOM_CASES: usize = 300;

fn frames<M: Message>(rng: &mut Rng, out: &mut String, t: &mut i64) {
    let def = M::DEF;
    let mut picks = vec![Pick::Min, Pick::Max];
    picks.extend(std::iter::repeat_n(Pick::Random, RANDOM_CASES));
    for (k, pick) in picks.into_iter().enumerate() {
        let mut v = pick_values(def, pick, rng);
        if k % 3 == 2 {
            // Scaled signals outside their range, at infinity or NaN.
            for (sig, x) in def.signals.iter().zip(v.iter_mut()).skip(2) {
                if sig.factor != 1.0 {
                    *x = match rng.next_u64() % 6 {
                        0 => f64::NAN,
                        1 => f64::INFINITY,
                        2 => f64::NEG_INFINITY,
                        3 => sig.max + (sig.max - sig.min) * rng.unit(),
                        4 => sig.min - (sig.max - sig.min) * rng.unit(),
                        _ => *x,
                    };
                }
            }
        }
        let frame = encode_with_counter(&M::from_values(&v), (k % 15) as u8);
        let mut line = [0u8; 80];
        let n = format_line(*t, "can0", &frame, &mut line);
        out.push_str(std::str::from_utf8(&line[..n]).unwrap());
        *t += 1000;
    }
}

fn all_frames() -> String {
    let mut rng = Rng::new(0x601D_E4C0);
    let mut out = String::new();
    let mut t = 0;
    frames::<VehMotion>(&mut rng, &mut out, &mut t);
    frames::<VehImu>(&mut rng, &mut out, &mut t);
    frames::<VehGnssPos>(&mut rng, &mut out, &mut t);
    frames::<BrakeRequest>(&mut rng, &mut out, &mut t);
    frames::<Status>(&mut rng, &mut out, &mut t);
    frames::<SteerCorridor>(&mut rng, &mut out, &mut t);
    frames::<Diag>(&mut rng, &mut out, &mut t);
    frames::<ObjHeader>(&mut rng, &mut out, &mut t);
    frames::<ObjA>(&mut rng, &mut out, &mut t);
    frames::<ObjB>(&mut rng, &mut out, &mut t);
    frames::<ObjC>(&mut rng, &mut out, &mut t);
    out
}

#[test]
fn encoders_give_the_golden_frames() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/golden/can_random.candump"
    );
    let now = all_frames();
    assert_eq!(now.lines().count(), 11 * (RANDOM_CASES + 2));
    if std::env::var_os("UGV_BLESS").is_some() {
        std::fs::write(path, &now).unwrap();
    }
    let golden = std::fs::read_to_string(path).expect("tests/golden/can_random.candump");
    let mut diff = String::new();
    let mut differing = 0;
    for (i, (a, b)) in now.lines().zip(golden.lines()).enumerate() {
        if a != b {
            differing += 1;
            if differing <= 10 {
                let _ = writeln!(diff, "line {}: now {a} golden {b}", i + 1);
            }
        }
    }
    assert_eq!(
        now.lines().count(),
        golden.lines().count(),
        "frame count differs"
    );
    assert_eq!(differing, 0, "{differing} frames differ:\n{diff}");
}
