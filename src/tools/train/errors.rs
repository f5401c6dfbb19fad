//! `train --lodo --lodo-errors`: where the leave-one-dataset-out runs lose their left-out
//! road users under the deployed fused decision (one reliability, temperature after the
//! discount, the profile's rule) — the confusion by kind of object (ground-truth cut-out or
//! detector cluster), the road users by range band and by points per object, which inputs
//! of the network lie outside what the *other* data sets (the run's training objects:
//! their cut-outs, clusters, thinned frames, resampled views and the simulator's clusters)
//! show for the object's class, and every lost road user with its inputs.
//!
//! Printed only; nothing here changes training or the deployed blob.

use super::data::{self, Sample};
use super::network::{self as train, FusedLodo, TrainConfig};
use crate::nn::Profile;
use crate::perception::features::{FeatureVector, FEATURE_LEN};

/// Range bands (m, lower bounds) of the report.
const RANGE_BANDS_M: [f32; 4] = [0.0, 10.0, 20.0, 30.0];
/// Point-count bins (lower bounds) of the report.
const POINT_BINS: [f32; 4] = [0.0, 50.0, 100.0, 300.0];
/// Quantiles of a class's training values that bound "what the training shows": an input
/// below the first or above the second is outside it.
const SUPPORT_QUANTILES: (f64, f64) = (0.01, 0.99);

/// Label of bin `k` of `bins` (lower bounds; the last is open).
fn bin_label(bins: &[f32], k: usize, unit: &str) -> String {
    match bins.get(k + 1) {
        Some(hi) => format!("{}–{hi}{unit}", bins[k]),
        None => format!("{}+{unit}", bins[k]),
    }
}

/// Index of the bin of `bins` (lower bounds) holding `v` (0 below the first bound).
fn bin_of(bins: &[f32], v: f32) -> usize {
    bins.iter().rposition(|&lo| v >= lo).unwrap_or(0)
}

/// The `q` quantile (0–1) of sorted values (nearest rank); `None` when empty.
fn quantile(sorted: &[f32], q: f64) -> Option<f32> {
    if sorted.is_empty() {
        return None;
    }
    let k = ((sorted.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize;
    sorted.get(k).copied()
}

/// Per class, per input of `mask`: the (low, high) quantiles of the training objects'
/// values ([`SUPPORT_QUANTILES`]); `None` where the class has no training object.
type Support = Vec<[Option<(f32, f32)>; FEATURE_LEN]>;

fn support(
    samples: &[Sample],
    train_idx: &[usize],
    profile: Profile,
    n_out: usize,
    mask: u32,
) -> Support {
    let mut out: Support = vec![[None; FEATURE_LEN]; n_out];
    for (c, row) in out.iter_mut().enumerate() {
        for (f, slot) in row.iter_mut().enumerate() {
            if mask & (1 << f) == 0 {
                continue;
            }
            let mut v: Vec<f32> = train_idx
                .iter()
                .map(|&i| &samples[i])
                .filter(|s| data::class_of(profile, &s.label) == Some(c))
                .map(|s| s.features[f])
                .filter(|x| x.is_finite())
                .collect();
            v.sort_by(f32::total_cmp);
            if let (Some(lo), Some(hi)) = (
                quantile(&v, SUPPORT_QUANTILES.0),
                quantile(&v, SUPPORT_QUANTILES.1),
            ) {
                *slot = Some((lo, hi));
            }
        }
    }
    out
}

/// The inputs of `mask` at which `f` lies outside class `c`'s training support, with the
/// side: ("height+", …).
fn outside(sup: &Support, c: usize, f: &[f32; FEATURE_LEN], mask: u32) -> Vec<String> {
    let mut v = Vec::new();
    for (k, name) in FeatureVector::NAMES.iter().enumerate() {
        if mask & (1 << k) == 0 {
            continue;
        }
        if let Some(Some((lo, hi))) = sup.get(c).map(|r| r[k]) {
            if f[k] < lo {
                v.push(format!("{name}-"));
            } else if f[k] > hi {
                v.push(format!("{name}+"));
            }
        }
    }
    v
}

/// The report for every left-out data set of `lodo` (see the module's documentation).
pub fn report(
    samples: &[Sample],
    lodo: &[(&'static str, train::Outcome)],
    profile: Profile,
    cfg: &TrainConfig,
    trainable: &dyn Fn(&Sample) -> bool,
) {
    let classes = profile.classes();
    let n_out = classes.len();
    let road: &[usize] = if profile == Profile::Urban {
        &[0, 1]
    } else {
        &[0]
    };
    let runs: Vec<FusedLodo> =
        train::lodo_fused(&[lodo], profile, false, cfg.calibrate_discounted, None);
    println!("\n# left-out errors (`--lodo-errors`; fused decision, one reliability, temperature after the discount)");
    for r in &runs {
        let Some((_, o)) = lodo.iter().find(|(l, _)| *l == r.left) else {
            continue;
        };
        // The scored objects in the order of `r.answers`: the run's test objects (the
        // left-out set's real objects of a profile class) of classes it was trained on.
        let idx: Vec<usize> = (0..samples.len())
            .filter(|&i| {
                let s = &samples[i];
                s.source == r.left && !s.augmented
            })
            .filter(|&i| {
                data::class_of(profile, &samples[i].label)
                    .is_some_and(|c| o.counts.0.get(c).copied().unwrap_or(0) > 0)
            })
            .collect();
        if idx.len() != r.answers.len() {
            println!(
                "leave {} out: {} scored objects, {} answers: skipped",
                r.left,
                idx.len(),
                r.answers.len()
            );
            continue;
        }
        let train_idx: Vec<usize> = (0..samples.len())
            .filter(|&i| samples[i].source != r.left && trainable(&samples[i]))
            .collect();
        let sup = support(samples, &train_idx, profile, n_out, cfg.feature_mask);
        println!("\n## leave {} out", r.left);
        // The class mix the run's training draws (`network::draw_prior`; what a prior
        // correction divides out).
        let labelled: Vec<(&str, usize)> = train_idx
            .iter()
            .filter_map(|&i| {
                data::class_of(profile, &samples[i].label).map(|c| (samples[i].source, c))
            })
            .collect();
        let mut w = train::balance_weights_with(&labelled, f64::from(cfg.sim_share));
        for (w, (src, c)) in w.iter_mut().zip(&labelled) {
            if *src == super::sim_data::SOURCE {
                *w *= cfg.sim_class_share.get(*c).copied().unwrap_or(1.0).max(0.0);
            }
        }
        let y: Vec<usize> = labelled.iter().map(|l| l.1).collect();
        let prior = train::draw_prior(&y, cfg.balance.then_some(&w[..]), n_out);
        println!(
            "training draws by class: {}",
            classes
                .iter()
                .zip(&prior)
                .map(|(c, p)| format!("{c} {:.1} %", 100.0 * p))
                .collect::<Vec<_>>()
                .join(", ")
        );
        // Confusion by kind: rows truth, columns the decision (+ unknown).
        for (kind, det) in [("cut-outs", false), ("detector clusters", true)] {
            println!(
                "\n{kind}: truth \\ decision | {} | unknown |",
                classes.join(" | ")
            );
            for (c, name) in classes.iter().enumerate() {
                let mut row = vec![0usize; n_out + 1];
                for (a, &i) in r.answers.iter().zip(&idx) {
                    if a.2 == c && samples[i].from_detector == det {
                        row[a.3.min(n_out)] += 1;
                    }
                }
                if row.iter().sum::<usize>() > 0 {
                    println!(
                        "  {name}: {}",
                        row.iter()
                            .map(usize::to_string)
                            .collect::<Vec<_>>()
                            .join(" ")
                    );
                }
            }
        }
        // Road users by range band and by points.
        let mut header = String::from("| road users |");
        for k in 0..RANGE_BANDS_M.len() {
            header.push_str(&format!(" {} |", bin_label(&RANGE_BANDS_M, k, " m")));
        }
        for k in 0..POINT_BINS.len() {
            header.push_str(&format!(" {} |", bin_label(&POINT_BINS, k, " points")));
        }
        println!("\n{header}");
        println!(
            "|{}",
            " --- |".repeat(1 + RANGE_BANDS_M.len() + POINT_BINS.len())
        );
        for (name, cs) in [
            (classes[road[0]], &road[..1]),
            (classes[road[road.len() - 1]], &road[road.len() - 1..]),
            ("both", road),
        ] {
            let mut by_range = vec![(0usize, 0usize); RANGE_BANDS_M.len()];
            let mut by_points = vec![(0usize, 0usize); POINT_BINS.len()];
            for a in r.answers.iter().filter(|a| cs.contains(&a.2)) {
                let hit = usize::from(a.3 == a.2);
                let b = &mut by_range[bin_of(&RANGE_BANDS_M, a.0)];
                *b = (b.0 + hit, b.1 + 1);
                let b = &mut by_points[bin_of(&POINT_BINS, a.1 as f32)];
                *b = (b.0 + hit, b.1 + 1);
            }
            let cells: Vec<String> = by_range
                .iter()
                .chain(&by_points)
                .map(|(o, n)| format!("{o}/{n}"))
                .collect();
            println!("| {name} | {} |", cells.join(" | "));
        }
        // Inputs outside the class's training support: lost vs recognised road users.
        let (mut lost_n, mut kept_n) = (0usize, 0usize);
        let mut lost_out = [0usize; FEATURE_LEN];
        let mut kept_out = [0usize; FEATURE_LEN];
        let (mut lost_any, mut kept_any) = (0usize, 0usize);
        for (a, &i) in r.answers.iter().zip(&idx) {
            if !road.contains(&a.2) {
                continue;
            }
            let f = &samples[i].features;
            let hit = a.3 == a.2;
            let mut any = false;
            for (k, slot) in sup[a.2].iter().enumerate() {
                if let Some((lo, hi)) = slot {
                    if f[k] < *lo || f[k] > *hi {
                        any = true;
                        if hit {
                            kept_out[k] += 1;
                        } else {
                            lost_out[k] += 1;
                        }
                    }
                }
            }
            if hit {
                kept_n += 1;
                kept_any += usize::from(any);
            } else {
                lost_n += 1;
                lost_any += usize::from(any);
            }
        }
        println!(
            "\nroad users with an input outside their class's training {:.0}–{:.0} % range (the other data sets, their views and the simulator): lost {lost_any}/{lost_n}, recognised {kept_any}/{kept_n}; per input (lost / recognised):",
            100.0 * SUPPORT_QUANTILES.0,
            100.0 * SUPPORT_QUANTILES.1
        );
        let mut line = String::from(" ");
        for (k, name) in FeatureVector::NAMES.iter().enumerate() {
            if cfg.feature_mask & (1 << k) != 0 {
                line.push_str(&format!(" {name} {}/{};", lost_out[k], kept_out[k]));
            }
        }
        println!("{line}");
        // The training support of the road-user classes, for reading the list below.
        for &c in road {
            let mut line = format!("  training range of {}:", classes[c]);
            for (k, name) in FeatureVector::NAMES.iter().enumerate() {
                if let Some((lo, hi)) = sup[c][k] {
                    line.push_str(&format!(" {name} {lo:.2}–{hi:.2};"));
                }
            }
            println!("{line}");
        }
        // Every lost road user.
        println!("\nlost road users: kind, truth -> decision, range m, points, length × width × height m, fill, linearity, planarity, verticality, eigenvalues; inputs outside the class's training range");
        for (a, &i) in r.answers.iter().zip(&idx) {
            if !road.contains(&a.2) || a.3 == a.2 {
                continue;
            }
            let s = &samples[i];
            let f = &s.features;
            let called = classes.get(a.3).copied().unwrap_or("unknown");
            let out = outside(&sup, a.2, f, cfg.feature_mask);
            println!(
                "  {} {} -> {called}: {:.1} m, {} pts, {:.2} × {:.2} × {:.2}, fill {:.2}, lin {:.2}, plan {:.2}, vert {:.2}, eig {:.3}/{:.3}/{:.3}; {} ({})",
                if s.from_detector { "cluster" } else { "cut-out" },
                classes[a.2],
                a.0,
                a.1,
                f[9],
                f[10],
                f[11],
                f[12],
                f[13],
                f[14],
                f[15],
                f[4],
                f[5],
                f[6],
                if out.is_empty() {
                    "inside".to_string()
                } else {
                    out.join(" ")
                },
                s.label
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{bin_of, quantile, POINT_BINS, RANGE_BANDS_M};

    #[test]
    fn bins_take_their_lower_bound_and_the_last_is_open() {
        assert_eq!(bin_of(&RANGE_BANDS_M, 0.0), 0);
        assert_eq!(bin_of(&RANGE_BANDS_M, 9.99), 0);
        assert_eq!(bin_of(&RANGE_BANDS_M, 10.0), 1);
        assert_eq!(bin_of(&RANGE_BANDS_M, 65.0), 3);
        assert_eq!(bin_of(&POINT_BINS, 49.0), 0);
        assert_eq!(bin_of(&POINT_BINS, 300.0), 3);
    }

    #[test]
    fn quantiles_are_nearest_rank_and_none_when_empty() {
        let v: Vec<f32> = (0..101).map(|k| k as f32).collect();
        assert_eq!(quantile(&v, 0.01), Some(1.0));
        assert_eq!(quantile(&v, 0.99), Some(99.0));
        assert_eq!(quantile(&v, 2.0), Some(100.0));
        assert_eq!(quantile(&[], 0.5), None);
    }
}
