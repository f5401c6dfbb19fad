//! Property tests of `fusion::dst` on random mass functions: the algebra Dempster's rule must
//! obey, the ordering Bel ≤ BetP ≤ Pl, and no panic or NaN on any valid input.

use proptest::prelude::*;
use ugv_perception::fusion::dst::{self, DstError, Mass};

/// A random mass function over `n` classes: up to 6 focal sets with positive weights.
fn mass(n: u8) -> impl Strategy<Value = Mass> {
    let top = dst::theta(n) as u32;
    prop::collection::vec((1..=top, 0.01f64..1.0), 1..6).prop_map(move |v| {
        let total: f64 = v.iter().map(|e| e.1).sum();
        let focal: Vec<(u8, f64)> = v.iter().map(|&(s, w)| (s as u8, w / total)).collect();
        Mass::from_focal(n, &focal).expect("valid by construction")
    })
}

fn three(n: u8) -> impl Strategy<Value = (Mass, Mass, Mass)> {
    (mass(n), mass(n), mass(n))
}

fn close(a: &Mass, b: &Mass) -> bool {
    (0..=a.theta()).all(|s| (a.get(s) - b.get(s)).abs() < 1e-9)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn dempster_is_commutative_and_associative((a, b, c) in (1u8..=5).prop_flat_map(three)) {
        match (dst::dempster(&a, &b), dst::dempster(&b, &a)) {
            (Ok((ab, k1)), Ok((ba, k2))) => {
                prop_assert!(close(&ab, &ba));
                prop_assert!((k1 - k2).abs() < 1e-12);
                if let (Ok((l, _)), Ok((bc, _))) = (dst::dempster(&ab, &c), dst::dempster(&b, &c)) {
                    if let Ok((r, _)) = dst::dempster(&a, &bc) {
                        prop_assert!(close(&l, &r));
                    }
                }
            }
            (Err(e1), Err(e2)) => {
                prop_assert_eq!(e1, DstError::TotalConflict);
                prop_assert_eq!(e2, DstError::TotalConflict);
            }
            _ => prop_assert!(false, "commutativity of failure"),
        }
    }

    #[test]
    fn intervals_are_ordered_and_normalised((a, b, c) in (1u8..=6).prop_flat_map(three)) {
        for rule in 0..3 {
            let r = match rule {
                0 => dst::dempster_n(&[a, b, c]),
                1 => dst::yager_n(&[a, b, c]),
                _ => dst::murphy(&[a, b, c], None),
            };
            let Ok((m, k)) = r else { continue };
            prop_assert!((0.0..=1.0 + 1e-12).contains(&k));
            let total: f64 = m.focal().map(|(_, v)| v).sum();
            prop_assert!((total - 1.0).abs() < 1e-9);
            let p = m.pignistic();
            prop_assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-9);
            for cl in 0..m.n() {
                let s = dst::singleton(cl);
                let (bel, pl, bp) = (m.bel(s), m.pl(s), m.betp(cl));
                prop_assert!(bel <= bp + 1e-12 && bp <= pl + 1e-12, "{bel} {bp} {pl}");
                prop_assert!((bp - p[cl as usize]).abs() < 1e-12);
            }
            let d = dst::decide(&m, k, &dst::DecisionRule::default());
            prop_assert!(d.best < m.n());
        }
    }

    #[test]
    fn discounting_moves_mass_to_theta(a in (1u8..=6).prop_flat_map(mass), r in 0.0f64..=1.0) {
        let d = a.discount(r).unwrap();
        prop_assert!((d.get(d.theta()) - (r * a.get(a.theta()) + 1.0 - r)).abs() < 1e-12);
        for s in 1..a.theta() {
            prop_assert!((d.get(s) - r * a.get(s)).abs() < 1e-12);
        }
        // The vacuous mass is Dempster's neutral element.
        let (same, k) = dst::dempster(&a, &Mass::vacuous(a.n()).unwrap()).unwrap();
        prop_assert_eq!(k, 0.0);
        prop_assert!(close(&same, &a));
    }
}
