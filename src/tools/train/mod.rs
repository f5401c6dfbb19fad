//! `ugv-perception train`: train the BP network on real objects, quantize it to int8, write
//! the blob, and report float vs int8 accuracy, the confusion matrices, the logistic-regression
//! baseline and (with `--table6`) paper 000's feature-combination table, all on the held-out
//! split.
//!
//! The blob written for the default configuration is the one committed as
//! `src/nn/weights_<profile>.bin` (`tests/nn_blob.rs` checks that they match).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::Parser;

use crate::fusion::classify::{Classifier, ClassifierConfig, Evidence};
use crate::perception::features::FeatureVector;
pub mod data;
pub mod errors;
pub mod network;
pub mod sim_data;

use self::network::{self as train, progress_bar, FusedLodo, TrainConfig, FEATURE_SETS};
use crate::nn::Profile;

#[derive(Parser, Debug)]
#[command(
    name = "ugv-perception train",
    about = "train the BP network and export the int8 blob"
)]
struct Args {
    /// Class profile: urban or offroad.
    #[arg(long, default_value = "urban")]
    profile: String,
    /// Epochs of on-line back-propagation.
    #[arg(long, default_value_t = 2000)]
    epochs: usize,
    /// Learning rate.
    #[arg(long, default_value_t = 0.1)]
    lr: f32,
    /// Seed of the weights, shuffles and split.
    #[arg(long, default_value_t = 2026)]
    seed: u64,
    /// Feature set: paper 000's Table 6 A, B, C, D, E (D + point count + range), F (E
    /// without reflectance), G (F without point count), H (shape only, the default), I (H
    /// without length), J (H + area, volume, density), or a comma-separated list of names.
    #[arg(long, default_value = "H")]
    features: String,
    /// Write the int8 blob here.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Also train every feature set A–E and print the Table 6 comparison.
    #[arg(long)]
    table6: bool,
    /// Data root (default ../shared/data/lidar beside the crate).
    #[arg(long)]
    data: Option<PathBuf>,
    /// Train on ground-truth cut-outs only, not on the detector's clusters (still tested
    /// on them; for comparison — the committed blobs are trained on both).
    #[arg(long)]
    cut_outs_only: bool,
    /// Also report leave-one-dataset-out: train on all data sets but one, test on that one.
    #[arg(long)]
    lodo: bool,
    /// With `--lodo`: write each leave-one-dataset-out run's network, calibrated and
    /// discounted from the other runs as the fused left-out figures use it, to
    /// `DIR/<profile>_without_<data set>.bin` (for `eval --urban-weights`: recognition
    /// scored on objects the network never saw).
    #[arg(long, requires = "lodo")]
    lodo_out: Option<PathBuf>,
    /// With `--lodo`: where the left-out road users are lost (`errors::report`): the fused
    /// decision's confusion by kind of object, road users by range band and points, the
    /// inputs outside what the other data sets show for the class, every lost road user.
    #[arg(long, requires = "lodo")]
    lodo_errors: bool,
    /// Visit every training object once per epoch instead of drawing data sets and classes
    /// alike (for comparison).
    #[arg(long)]
    no_balance: bool,
    /// Do not train on the frames thinned to half the beams (for comparison).
    #[arg(long)]
    no_thin: bool,
    /// Keep the soft-max as trained (temperature 1; for comparison).
    #[arg(long)]
    no_calibrate: bool,
    /// Resampled views per ground-truth cut-out (other sensors' beams, farther, mounted
    /// higher or lower, partly occluded; `data::resample_view`); 0 for none (comparison).
    #[arg(long, default_value_t = data::VIEWS_PER_CUT_OUT)]
    views: usize,
    /// Range (m) a resampled view may move any cut-out to, however near it was recorded (the
    /// range factor spans 1 to max(2, reach / range)); 0 for ×1–2 only, as before.
    #[arg(long, default_value_t = data::VIEW_REACH_M)]
    view_reach: f32,
    /// Resampled views per detector cluster of KITTI and Argoverse 2 (its points inside its
    /// box, seen as `--views` sees a cut-out: farther, coarser beams, another mount, partly
    /// occluded); 0: none (before). Default `data::VIEWS_PER_CLUSTER` (3) for the urban
    /// profile, 0 for the off-road one.
    #[arg(long)]
    cluster_views: Option<usize>,
    /// L2 weight decay per back-propagation step (0: none).
    #[arg(long, default_value_t = 0.0)]
    weight_decay: f32,
    /// Write every training object (source, group, label, class, detector cluster or
    /// cut-out, augmented, the features) to this CSV file, for analysis.
    #[arg(long)]
    dump: Option<PathBuf>,
    /// Train Argoverse 2's parked bicycles and motorcycles as *cyclist*, as ridden ones
    /// (the mapping before; for comparison — the default makes them *other*).
    #[arg(long)]
    parked_as_cyclists: bool,
    /// Discount each class's mass by its leave-one-dataset-out precision instead of one
    /// reliability for every class (measured, not deployed: it costs pedestrians).
    #[arg(long)]
    class_reliability: bool,
    /// Fit the temperature to the soft-max before its Shafer discount (before; for
    /// comparison — the default fits it to the discounted soft-max).
    #[arg(long)]
    calibrate_before_discount: bool,
    /// Share of the last epochs whose weights are averaged into the trained network
    /// (stochastic weight averaging; 0: the last epoch's weights, as before).
    #[arg(long, default_value_t = network::AVERAGE_LAST_EPOCHS)]
    average_last: f32,
    /// Standard deviation of Gaussian noise on the standardised inputs of every training
    /// step, in units of each input's spread (0: none, as before).
    #[arg(long, default_value_t = network::INPUT_NOISE)]
    input_noise: f32,
    /// Random simulated streets whose MRS1104 clusters the urban network is also trained on
    /// (`sim_data::urban_clusters`; never left out, never scored in the left-out figures);
    /// 0 for real data only (before; for comparison).
    #[arg(long, default_value_t = sim_data::URBAN_WORLDS)]
    urban_sim_worlds: u64,
    /// Total draw weight of the simulator's clusters relative to one real data set (default
    /// `sim_data::URBAN_SIM_SHARE` for the urban profile, 1 — alike, as always — for the
    /// off-road one).
    #[arg(long)]
    sim_share: Option<f32>,
    /// Put street furniture (posts, bins, trees, labelled *other*) on the simulated streets
    /// (measured, not deployed).
    #[arg(long)]
    street_furniture: bool,
    /// Per class (the profile's order, comma-separated; urban: car, pedestrian, cyclist,
    /// other vehicle, other), a factor on the draw weight of the simulator's clusters of
    /// that class (default: 1 each, as before).
    #[arg(long, value_delimiter = ',')]
    sim_class_share: Vec<f32>,
    /// The face values (face_depth, side_depth, side_share) of objects whose fitted box is
    /// shorter than this (m) are set to 0 — no planar face, the values would carry the
    /// sampling density — before training and scoring; 0 keeps them everywhere (session 9).
    /// Changes nothing for a feature set without them (H).
    #[arg(long, default_value_t = crate::perception::features::FACE_MIN_LENGTH_M)]
    face_min_length: f32,
    /// With `--lodo`: also train the leave-one-dataset-out runs with these seeds
    /// (comma-separated) and report the fused decision of the seed ensemble (the mean of
    /// the members' calibrated probabilities; `--seed` is the first member) beside each
    /// seed's own.
    #[arg(long, value_delimiter = ',')]
    ensemble_seeds: Vec<u64>,
    /// Class-prior correction (logit adjustment): lower each output's bias by this times
    /// the log of its class's share of the training draws (`network::draw_prior`); 1: the
    /// prior-free decision, 0: none (measured, not deployed).
    #[arg(long, default_value_t = 0.0)]
    prior_correction: f32,
}

/// int8 accuracy of `quant` over `samples[idx]` that `keep` accepts and the profile labels:
/// (correct, total, per-class (correct, total)).
fn subset_accuracy(
    quant: &crate::nn::QuantNet,
    samples: &[data::Sample],
    idx: &[usize],
    profile: Profile,
    keep: impl Fn(&data::Sample) -> bool,
) -> (usize, usize, Vec<(usize, usize)>) {
    let n_out = profile.classes().len();
    let mut per = vec![(0usize, 0usize); n_out];
    let (mut ok, mut n) = (0, 0);
    for &i in idx {
        let s = &samples[i];
        let Some(c) = data::class_of(profile, &s.label) else {
            continue;
        };
        if s.augmented || !keep(s) {
            continue;
        }
        let hit = quant.infer_array(&s.features).class as usize == c;
        n += 1;
        ok += usize::from(hit);
        per[c].1 += 1;
        per[c].0 += usize::from(hit);
    }
    (ok, n, per)
}

fn pct_of(ok: usize, n: usize) -> String {
    if n == 0 {
        "-".into()
    } else {
        format!("{:.1} % ({ok}/{n})", 100.0 * ok as f64 / n as f64)
    }
}

/// The accuracy row of one split: all held-out objects, cut-outs, detector clusters, and
/// the detector clusters of cars and pedestrians.
fn accuracy_row(
    name: &str,
    quant: &crate::nn::QuantNet,
    samples: &[data::Sample],
    te: &[usize],
    profile: Profile,
) -> String {
    let (a, n, _) = subset_accuracy(quant, samples, te, profile, |_| true);
    let (ca, cn, _) = subset_accuracy(quant, samples, te, profile, |s| !s.from_detector);
    let (da, dn, per) = subset_accuracy(quant, samples, te, profile, |s| s.from_detector);
    let class = |k: usize| per.get(k).map_or("-".into(), |p| pct_of(p.0, p.1));
    format!(
        "| {name} | {} | {} | {} | {} | {} |",
        pct_of(a, n),
        pct_of(ca, cn),
        pct_of(da, dn),
        class(0),
        class(1)
    )
}

/// An urban confusion folded to car / pedestrian / rest (rows truth, columns prediction),
/// with the recall of cars and pedestrians.
fn fold3(c: &train::Confusion) -> String {
    let g = |k: usize| k.min(2);
    let mut m = [[0usize; 3]; 3];
    for (t, row) in c.m.iter().enumerate() {
        for (p, &v) in row.iter().enumerate() {
            m[g(t)][g(p)] += v;
        }
    }
    let recall = |k: usize| pct_of(m[k][k], m[k].iter().sum());
    format!(
        "  folded (truth car/pedestrian/rest -> predicted car/pedestrian/rest): car {:?}, pedestrian {:?}, rest {:?}; car recall {}, pedestrian recall {}",
        m[0],
        m[1],
        m[2],
        recall(0),
        recall(1)
    )
}

/// The per-class factors of `--sim-class-share` (one per class of the profile, or none: 1
/// each).
fn sim_class_share(v: &[f32], classes: usize) -> Result<[f32; crate::nn::MAX_OUTPUTS]> {
    let mut out = [1.0; crate::nn::MAX_OUTPUTS];
    if v.is_empty() {
        return Ok(out);
    }
    anyhow::ensure!(
        v.len() == classes && v.iter().all(|x| x.is_finite() && *x >= 0.0),
        "--sim-class-share takes {classes} factors >= 0, one per class, got {v:?}"
    );
    out[..classes].copy_from_slice(v);
    Ok(out)
}

/// The mask of a named feature set (A–K) or of a comma-separated list of feature names.
fn mask_of(name: &str) -> Result<u32> {
    if let Some((_, _, m)) = FEATURE_SETS
        .iter()
        .find(|(n, _, _)| n.eq_ignore_ascii_case(name))
    {
        return Ok(*m);
    }
    let mut mask = 0u32;
    for f in name.split(',').map(str::trim) {
        let k = FeatureVector::NAMES
            .iter()
            .position(|n| n.eq_ignore_ascii_case(f))
            .with_context(|| {
                format!(
                    "unknown feature set or feature `{f}` (sets A to K, or names: {})",
                    FeatureVector::NAMES.join(", ")
                )
            })?;
        mask |= 1 << k;
    }
    Ok(mask)
}

fn features_of(mask: u32) -> String {
    FeatureVector::NAMES
        .iter()
        .enumerate()
        .filter(|(k, _)| mask & (1 << k) != 0)
        .map(|(_, n)| *n)
        .collect::<Vec<_>>()
        .join(", ")
}

/// The feature vector of a [`FeatureVector::to_array`] array.
fn from_array(f: &[f32; crate::perception::features::FEATURE_LEN]) -> FeatureVector {
    FeatureVector::from_array(f)
}

/// Held-out accuracy of the fused decision (network + covariance-shape evidence; no
/// penetration or camera for cut-out objects) next to the network alone.
fn report_fusion(
    quant: &crate::nn::QuantNet,
    out: &train::Outcome,
    profile: Profile,
) -> Result<()> {
    let config = ClassifierConfig::for_profile(profile).map_err(|e| anyhow::anyhow!("{e}"))?;
    let c = Classifier::with(*quant, config).map_err(|e| anyhow::anyhow!("{e}"))?;
    let (mut best_ok, mut decided, mut decided_ok, mut unknown) = (0usize, 0usize, 0usize, 0usize);
    let mut reasons = [0usize; 3];
    for (f, y) in &out.test {
        let r = c.classify(&from_array(f), &Evidence::default());
        best_ok += usize::from(r.decision.best as usize == *y);
        match r.decision.verdict {
            Ok(k) => {
                decided += 1;
                decided_ok += usize::from(k as usize == *y);
            }
            Err(why) => {
                unknown += 1;
                reasons[why as usize] += 1;
            }
        }
    }
    let n = out.test.len().max(1) as f64;
    println!(
        "fused decision (deployed int8 net discounted by {:.3} + shape evidence): best class {:.2} %; {} unknown ({:.1} %), {:.2} % correct among the {} decided",
        quant.reliability,
        100.0 * best_ok as f64 / n,
        unknown,
        100.0 * unknown as f64 / n,
        100.0 * decided_ok as f64 / decided.max(1) as f64,
        decided
    );
    println!(
        "  unknown because of: conflict {}, ignorance {}, ambiguity {}",
        reasons[0], reasons[1], reasons[2]
    );
    // Coverage / accuracy trade-off of the BetP threshold of the decision rule.
    let mut line = String::from("  min BetP → answered / correct among answered:");
    for t in [0.4, 0.5, 0.6, 0.7, 0.8, 0.9] {
        let mut cc = c;
        cc.config.rule.min_betp = t;
        let (mut answered, mut ok) = (0usize, 0usize);
        for (f, y) in &out.test {
            if let Ok(k) = cc
                .classify(&from_array(f), &Evidence::default())
                .decision
                .verdict
            {
                answered += 1;
                ok += usize::from(k as usize == *y);
            }
        }
        line.push_str(&format!(
            " {t:.1}: {:.1} % / {:.2} %;",
            100.0 * answered as f64 / n,
            100.0 * ok as f64 / answered.max(1) as f64
        ));
    }
    println!("{line}");
    Ok(())
}

/// The fused decision on each left-out data set, calibrated and discounted from the other
/// runs only ([`train::lodo_fused`]): with one reliability for every class and with one
/// per class; road users are cars and pedestrians (urban), unknown counts as wrong.
fn report_lodo_fused(
    members: &[&[(&'static str, train::Outcome)]],
    profile: Profile,
    discounted_t: bool,
) {
    let lodo = members;
    let classes = profile.classes();
    let road: &[usize] = if profile == Profile::Urban {
        &[0, 1]
    } else {
        &[]
    };
    let all: Vec<usize> = (0..classes.len()).collect();
    for (per_class, dt, name) in [
        (
            false,
            false,
            "one reliability, temperature before the discount",
        ),
        (
            false,
            true,
            "one reliability, temperature after the discount",
        ),
        (true, discounted_t, "per-class reliability"),
    ] {
        let runs = train::lodo_fused(lodo, profile, per_class, dt, None);
        println!("\nfused decision on the left-out data sets ({name}, calibrated and discounted by the other runs):");
        println!("| left out | temperature | class reliabilities | five classes | car | pedestrian | road users | unknown | road users within {SCORED_REACH_M:.1} m |");
        println!("| --- | --- | --- | --- | --- | --- | --- | --- | --- |");
        let (mut mean_road, mut mean_all, mut mean_near) = (0.0, 0.0, 0.0);
        for r in &runs {
            let frac = |(ok, n): (usize, usize)| ok as f64 / n.max(1) as f64;
            let near = within_reach(r, road);
            mean_near += frac(near) / runs.len() as f64;
            let (ro, rn) = r.recognised(road);
            let (ao, an) = r.recognised(&all);
            let (co, cn) = r.recognised(&[0]);
            let (po, pn) = r.recognised(&[1]);
            mean_road += frac((ro, rn)) / runs.len() as f64;
            mean_all += frac((ao, an)) / runs.len() as f64;
            println!(
                "| {} | {:.2} | {} | {} | {co}/{cn} | {po}/{pn} | {} | {} | {} |",
                r.left,
                r.temperature,
                r.class_reliability
                    .iter()
                    .take(classes.len())
                    .map(|v| format!("{v:.2}"))
                    .collect::<Vec<_>>()
                    .join(" / "),
                pct_of(ao, an),
                pct_of(ro, rn),
                r.unknown(),
                pct_of(near.0, near.1)
            );
        }
        println!(
            "fused ({name}): mean road users {:.1} %, mean five classes {:.1} %, mean road users within {SCORED_REACH_M:.1} m {:.1} %",
            100.0 * mean_road,
            100.0 * mean_all,
            100.0 * mean_near
        );
        if profile == Profile::Urban && !per_class && dt == discounted_t {
            report_pedestrian_bins(&runs);
        }
    }
    // The decision rule's thresholds (one reliability): road users per left-out data set,
    // the mean, unknown answers and the share right among the decided.
    println!("\ndecision rule on the left-out data sets (one reliability, temperature {} the discount): min BetP / min margin -> road users per left-out set, mean road users, five-class mean, unknown, correct among decided", if discounted_t { "after" } else { "before" });
    let default = crate::fusion::dst::DecisionRule::default();
    for (betp, margin) in [
        (0.4, 0.05),
        (0.4, 0.0),
        (0.3, 0.05),
        (0.3, 0.02),
        (0.25, 0.02),
        (0.0, 0.02),
        (0.0, 0.0),
    ] {
        let rule = crate::fusion::dst::DecisionRule {
            min_betp: betp,
            min_margin: margin,
            ..default
        };
        let runs = train::lodo_fused(lodo, profile, false, discounted_t, Some(rule));
        let frac = |(ok, n): (usize, usize)| ok as f64 / n.max(1) as f64;
        let (per, mean_road) = per_left_out(&runs, road);
        let k = runs.len().max(1) as f64;
        let mean_all = runs.iter().map(|r| frac(r.recognised(&all))).sum::<f64>() / k;
        let unknown: usize = runs.iter().map(FusedLodo::unknown).sum();
        let (ok, n) = runs.iter().fold((0, 0), |(a, b), r| {
            let (o, t) = r.recognised(&all);
            (a + o, b + t)
        });
        let decided = n - unknown;
        println!(
            "  {betp:.2} / {margin:.2}: {per}; mean {:.1} %, five-class {:.1} %, unknown {unknown} of {n}, correct among decided {}",
            100.0 * mean_road,
            100.0 * mean_all,
            pct_of(ok, decided)
        );
    }
}

/// The seed ensemble on the left-out data sets: `first` (the leave-one-dataset-out runs
/// of `cfg.seed`) and the runs of each of `seeds`; each seed's own fused road users (their
/// mean and spread), then the ensemble's tables ([`report_lodo_fused`]).
fn report_ensemble(
    samples: &[data::Sample],
    profile: Profile,
    cfg: &TrainConfig,
    seeds: &[u64],
    first: &[(&'static str, train::Outcome)],
    trainable: &dyn Fn(&data::Sample) -> bool,
) {
    let others: Vec<Vec<(&'static str, train::Outcome)>> = seeds
        .iter()
        .map(|&seed| {
            let c = TrainConfig { seed, ..*cfg };
            train::lodo_runs(samples, profile, &c, trainable)
        })
        .collect();
    let mut members: Vec<&[(&'static str, train::Outcome)]> = vec![first];
    members.extend(others.iter().map(|m| &m[..]));
    let all_seeds: Vec<u64> = std::iter::once(cfg.seed)
        .chain(seeds.iter().copied())
        .collect();
    let road = [0usize, 1];
    println!("\nseed ensemble of {} (one reliability, temperature after the discount): each seed alone, then the ensemble", all_seeds.iter().map(u64::to_string).collect::<Vec<_>>().join(", "));
    let mut means = Vec::new();
    for (seed, m) in all_seeds.iter().zip(&members) {
        let runs = train::lodo_fused(&[m], profile, false, cfg.calibrate_discounted, None);
        let (per, mean) = per_left_out(&runs, &road);
        means.push(mean);
        println!(
            "  seed {seed}: {per}; mean road users {:.1} %",
            100.0 * mean
        );
    }
    let k = means.len().max(1) as f64;
    let mu = means.iter().sum::<f64>() / k;
    let (lo, hi) = means
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &m| {
            (a.min(m), b.max(m))
        });
    println!(
        "  single seeds: mean road users {:.1} % (spread {:.1}–{:.1} %)",
        100.0 * mu,
        100.0 * lo,
        100.0 * hi
    );
    println!("\n# seed ensemble ({} members)", members.len());
    report_lodo_fused(&members, profile, cfg.calibrate_discounted);
}

/// Objects of `classes` recognised per left-out data set ("argoverse2 83.0 % (78/94), …")
/// and the mean of the sets' shares.
/// The farthest an object scored on the hidden frames can lie: the corner of the ±20 m
/// all-around ROI (the forward ROI, 0–20 m × ±10 m, reaches 22.4 m). The left-out data sets
/// label objects out to 65 m; the figures within this reach are the ones those frames
/// can test (a superset of the ROI: objects beyond 20 m along an axis are kept too).
const SCORED_REACH_M: f32 = 28.3;

/// (correct, total) over the left-out objects of `classes` whose range is within
/// [`SCORED_REACH_M`]; unknown counts as wrong.
fn within_reach(r: &FusedLodo, classes: &[usize]) -> (usize, usize) {
    classes.iter().fold((0, 0), |(ok, n), &c| {
        let (o, t) = r.recognised_where(c, |range, _| range <= SCORED_REACH_M);
        (ok + o, n + t)
    })
}

fn per_left_out(runs: &[FusedLodo], classes: &[usize]) -> (String, f64) {
    let per: Vec<String> = runs
        .iter()
        .map(|r| {
            let (ok, n) = r.recognised(classes);
            format!("{} {}", r.left, pct_of(ok, n))
        })
        .collect();
    let mean = runs
        .iter()
        .map(|r| {
            let (ok, n) = r.recognised(classes);
            ok as f64 / n.max(1) as f64
        })
        .sum::<f64>()
        / runs.len().max(1) as f64;
    (per.join(", "), mean)
}

/// Range bins (m) and point-count bins of [`report_pedestrian_bins`]: lower bounds.
const RANGE_BINS_M: [f32; 3] = [0.0, 10.0, 20.0];
const POINT_BINS: [u32; 4] = [0, 50, 100, 300];

/// Left-out pedestrians (class 1) recognised by the fused decision, per range bin and per
/// point-count bin, per left-out data set and all together (the hidden frames' pedestrians
/// are recognised about half the time: which bin loses).
fn report_pedestrian_bins(runs: &[FusedLodo]) {
    fn label<T: std::fmt::Display>(bins: &[T], k: usize, unit: &str) -> String {
        match bins.get(k + 1) {
            Some(hi) => format!("{}–{hi}{unit}", bins[k]),
            None => format!("{}+{unit}", bins[k]),
        }
    }
    let mut header = String::from("| left-out pedestrians |");
    for k in 0..RANGE_BINS_M.len() {
        header.push_str(&format!(" {} |", label(&RANGE_BINS_M, k, " m")));
    }
    for k in 0..POINT_BINS.len() {
        header.push_str(&format!(" {} |", label(&POINT_BINS, k, " points")));
    }
    println!("\n{header}");
    println!(
        "|{}",
        " --- |".repeat(1 + RANGE_BINS_M.len() + POINT_BINS.len())
    );
    let in_bin = |lo: f32, hi: Option<f32>, v: f32| v >= lo && hi.is_none_or(|h| v < h);
    let row = |name: &str, rs: &[&FusedLodo]| {
        let mut line = format!("| {name} |");
        let sum = |keep: &dyn Fn(f32, u32) -> bool| {
            rs.iter().fold((0, 0), |(a, b), r| {
                let (o, n) = r.recognised_where(1, keep);
                (a + o, b + n)
            })
        };
        for (k, &lo) in RANGE_BINS_M.iter().enumerate() {
            let hi = RANGE_BINS_M.get(k + 1).copied();
            let (o, n) = sum(&|r, _| in_bin(lo, hi, r));
            line.push_str(&format!(" {o}/{n} |"));
        }
        for (k, &lo) in POINT_BINS.iter().enumerate() {
            let hi = POINT_BINS.get(k + 1).map(|&h| h as f32);
            let (o, n) = sum(&|_, p| in_bin(lo as f32, hi, p as f32));
            line.push_str(&format!(" {o}/{n} |"));
        }
        println!("{line}");
    };
    for r in runs {
        row(r.left, &[r]);
    }
    row("all left out", &runs.iter().collect::<Vec<_>>());
}

/// Write the training objects to `path` as CSV: source, group, label, class index (empty
/// when the profile does not use the label), detector cluster (0/1), augmented (0/1), then
/// the features in the order of [`FeatureVector::NAMES`].
fn write_dump(path: &std::path::Path, samples: &[data::Sample], profile: Profile) -> Result<()> {
    use std::fmt::Write as _;
    let mut s = format!(
        "source,group,label,class,from_detector,augmented,{}\n",
        FeatureVector::NAMES.join(",")
    );
    for x in samples {
        let class = data::class_of(profile, &x.label).map_or(String::new(), |c| c.to_string());
        let _ = write!(
            s,
            "{},{},{},{class},{},{}",
            x.source,
            x.group,
            x.label,
            u8::from(x.from_detector),
            u8::from(x.augmented)
        );
        for v in x.features {
            let _ = write!(s, ",{v}");
        }
        s.push('\n');
    }
    std::fs::write(path, s).with_context(|| format!("writing {}", path.display()))
}

/// Entry point of the subcommand.
///
/// # Errors
/// Bad arguments, missing or malformed data, an unwritable output file.
pub fn main(args: &[String]) -> Result<ExitCode> {
    let a = match super::parse_args::<Args>("train", args) {
        Ok(a) => a,
        Err(code) => return Ok(code),
    };
    let profile = Profile::from_name(&a.profile)
        .with_context(|| format!("unknown profile `{}`", a.profile))?;
    let root = a.data.clone().unwrap_or_else(data::default_root);
    let (mut samples, stats, missing) = data::load_for_with(
        &root,
        profile,
        data::Views {
            per_cut_out: a.views,
            reach_m: a.view_reach,
            per_cluster: a
                .cluster_views
                .unwrap_or(data::Views::for_profile(profile).per_cluster),
        },
        a.urban_sim_worlds,
        a.street_furniture,
    )?;
    if a.parked_as_cyclists {
        for s in samples
            .iter_mut()
            .filter(|s| s.label == data::PARKED_TWO_WHEELER)
        {
            s.label = "cyclist".into();
        }
    }
    // With --cut-outs-only the detector's clusters are only tested on, never trained on.
    for m in &missing {
        eprintln!("warning: {m} not found, skipped");
    }
    if samples.is_empty() {
        bail!("no training objects found under {}", root.display());
    }
    let classes = profile.classes();
    println!(
        "data: {} objects ({} boxes with < {} points skipped, {} without features, {} points outside the 6.4 m object grid)",
        samples.len(),
        stats.too_few_points,
        data::MIN_POINTS,
        stats.no_features,
        stats.points_outside
    );
    for src in ["lidarnet", "kitti", "argoverse2", "sim"] {
        let n = samples
            .iter()
            .filter(|s| s.source == src && !s.from_detector && !s.augmented)
            .count();
        let d = samples
            .iter()
            .filter(|s| s.source == src && s.from_detector && !s.augmented)
            .count();
        let t = samples
            .iter()
            .filter(|s| s.source == src && s.augmented)
            .count();
        println!("  {src}: {n} cut-outs, {d} detector clusters; {t} augmented (frames thinned to half the beams, resampled views of cut-outs; trained on, never scored)");
    }
    if let Some(p) = &a.dump {
        write_dump(p, &samples, profile)?;
    }
    let cfg = TrainConfig {
        lr: a.lr,
        epochs: a.epochs,
        seed: a.seed,
        feature_mask: mask_of(&a.features)?,
        balance: !a.no_balance,
        calibrate: !a.no_calibrate,
        weight_decay: a.weight_decay,
        class_reliability: a.class_reliability,
        calibrate_discounted: !a.calibrate_before_discount,
        average_last: a.average_last,
        input_noise: a.input_noise,
        sim_share: a.sim_share.unwrap_or(match profile {
            Profile::Urban => sim_data::URBAN_SIM_SHARE,
            Profile::OffRoad => 1.0,
        }),
        sim_class_share: sim_class_share(&a.sim_class_share, classes.len())?,
        face_min_length_m: a.face_min_length,
        prior_correction: a.prior_correction,
        ..Default::default()
    };
    // The features as the network reads them (`TrainConfig::inputs`, which training
    // applies anyway), so that the accuracy tables below score the same inputs.
    for s in &mut samples {
        s.features = cfg.inputs(&s.features);
    }
    println!(
        "network: {}-{}-{}-{} ({}), lr {}, {} epochs, seed {}, weights averaged over the last {:.0} % of the epochs, input noise {}, simulator share {}",
        cfg.feature_mask.count_ones(),
        cfg.hidden1,
        cfg.hidden2,
        classes.len(),
        features_of(cfg.feature_mask),
        cfg.lr,
        cfg.epochs,
        cfg.seed,
        100.0 * cfg.average_last.clamp(0.0, 1.0),
        cfg.input_noise,
        cfg.sim_share
    );
    if !a.sim_class_share.is_empty() {
        println!(
            "simulator share per class: {:?}",
            &cfg.sim_class_share[..classes.len()]
        );
    }
    let bar = progress_bar(cfg.epochs, &format!("{} {}", a.profile, a.features));
    let trainable =
        |s: &data::Sample| !(a.cut_outs_only && s.from_detector || a.no_thin && s.augmented);
    let dep = train::deploy(&samples, profile, &cfg, &trainable, Some(&bar));
    bar.finish_and_clear();
    let out = &dep.pooled;
    let (tr, te) = data::split(&samples, cfg.seed);
    let _ = tr;
    println!("classes:   {}", classes.join(", "));
    println!("train:     {:?}", out.counts.0);
    println!("held out:  {:?}", out.counts.1);
    println!(
        "held-out accuracy: float {:.2} %, int8 {:.2} %, logistic regression {:.2} %; int8 differs from float on {} of {} objects",
        100.0 * out.float_confusion.accuracy(),
        100.0 * out.int8_confusion.accuracy(),
        100.0 * out.logreg_confusion.accuracy(),
        out.int8_disagreements,
        out.counts.1.iter().sum::<usize>()
    );
    println!("float confusion:\n{}", out.float_confusion.render(classes));
    println!("int8 confusion:\n{}", out.int8_confusion.render(classes));
    println!(
        "logistic regression confusion:\n{}",
        out.logreg_confusion.render(classes)
    );
    // Calibration on the left-out data sets (the unseen-sensor condition).
    let (logits, y) = train::calibration_set(&dep.lodo);
    let (pl, py) = train::pooled_calibration_set(out);
    let t = dep.temperature;
    println!(
        "calibration: temperature {t:.3}, reliability {:.3} (per class {}), both from {}",
        dep.reliability,
        dep.quant
            .class_reliability
            .iter()
            .take(classes.len())
            .map(|r| format!("{r:.3}"))
            .collect::<Vec<_>>()
            .join(" / "),
        if train::calibrates_across_sensors(profile) {
            "the leave-one-dataset-out runs (left-out objects of classes the run trained on; reliability = mean int8 accuracy over the runs)"
        } else {
            "the pooled held-out split (this profile's classes come from different data sets)"
        }
    );
    println!(
        "  leave-one-out objects ({}): NLL {:.3} -> {:.3}, ECE {:.3} -> {:.3}; pooled held out ({}): NLL {:.3} -> {:.3}, ECE {:.3} -> {:.3}",
        y.len(),
        train::nll(&logits, &y, 1.0),
        train::nll(&logits, &y, t),
        train::ece(&logits, &y, 1.0),
        train::ece(&logits, &y, t),
        py.len(),
        train::nll(&pl, &py, 1.0),
        train::nll(&pl, &py, t),
        train::ece(&pl, &py, 1.0),
        train::ece(&pl, &py, t),
    );
    let r = dep.reliability;
    println!(
        "  soft-max discounted by {r:.3} (what the decision reads): leave-one-out NLL {:.3} -> {:.3}; pooled held out NLL {:.3} -> {:.3}",
        train::nll_discounted(&logits, &y, 1.0, r),
        train::nll_discounted(&logits, &y, t, r),
        train::nll_discounted(&pl, &py, 1.0, r),
        train::nll_discounted(&pl, &py, t, r),
    );
    report_fusion(&dep.quant, out, profile)?;
    println!("\nint8 accuracy on held-out objects:");
    println!(
        "| split | all held out | cut-outs | detector clusters | their {} | their {} |",
        classes[0], classes[1]
    );
    println!("| --- | --- | --- | --- | --- | --- |");
    println!(
        "{}",
        accuracy_row(
            "pooled (25 % of groups held out)",
            &dep.quant,
            &samples,
            &te,
            profile
        )
    );
    // With simulator clusters in the pooled split: its real and simulated held-out objects
    // apart (the real ones compare with a network trained without the simulator).
    let (te_sim, te_real): (Vec<usize>, Vec<usize>) = te
        .iter()
        .partition(|&&i| samples[i].source == sim_data::SOURCE);
    if !te_sim.is_empty() {
        for (name, idx) in [
            ("pooled, real data sets only", &te_real),
            ("pooled, simulator only", &te_sim),
        ] {
            println!("{}", accuracy_row(name, &dep.quant, &samples, idx, profile));
        }
    }
    if a.lodo {
        for (left, o) in &dep.lodo {
            let te: Vec<usize> = (0..samples.len())
                .filter(|&i| samples[i].source == *left)
                .collect();
            println!(
                "{}",
                accuracy_row(
                    &format!("leave {left} out"),
                    &o.quant,
                    &samples,
                    &te,
                    profile
                )
            );
        }
        // Per left-out data set: the int8 confusion, and the same folded into car /
        // pedestrian / the rest (what the run-time scoring of matched road users asks).
        for (left, o) in &dep.lodo {
            println!(
                "\nleave {left} out, int8 confusion:\n{}",
                o.int8_confusion.render(classes)
            );
            if profile == Profile::Urban {
                println!("{}", fold3(&o.int8_confusion));
            }
        }
        let mean = dep
            .lodo
            .iter()
            .map(|(_, o)| o.int8_confusion.accuracy())
            .sum::<f64>()
            / dep.lodo.len().max(1) as f64;
        println!(
            "mean leave-one-dataset-out int8 accuracy: {:.1} %",
            100.0 * mean
        );
        if train::calibrates_across_sensors(profile) {
            report_lodo_fused(&[&dep.lodo], profile, cfg.calibrate_discounted);
            if a.lodo_errors {
                errors::report(&samples, &dep.lodo, profile, &cfg, &trainable);
            }
            if !a.ensemble_seeds.is_empty() {
                report_ensemble(
                    &samples,
                    profile,
                    &cfg,
                    &a.ensemble_seeds,
                    &dep.lodo,
                    &trainable,
                );
            }
        }
    }
    if let Some(dir) = &a.lodo_out {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        for (left, o) in &dep.lodo {
            let Some(blob) =
                train::lodo_blob(&dep.lodo, left, o, profile, cfg.calibrate_discounted)
            else {
                continue;
            };
            let p = dir.join(format!("{}_without_{left}.bin", a.profile));
            std::fs::write(&p, &blob).with_context(|| format!("writing {}", p.display()))?;
            println!("wrote {} ({} bytes)", p.display(), blob.len());
        }
    }
    if let Some(p) = &a.out {
        std::fs::write(p, &dep.blob).with_context(|| format!("writing {}", p.display()))?;
        println!("wrote {} ({} bytes)", p.display(), dep.blob.len());
    }
    if a.table6 {
        println!("\nTable 6 (held out): set | features | float BP | int8 BP | logistic regression");
        for (name, desc, mask) in FEATURE_SETS {
            let c = TrainConfig {
                feature_mask: mask,
                ..cfg
            };
            let bar = progress_bar(c.epochs, &format!("{} {name}", a.profile));
            let o = train::run(&samples, profile, &c, Some(&bar));
            bar.finish_and_clear();
            println!(
                "| {name} | {desc} | {:.2} % | {:.2} % | {:.2} % |",
                100.0 * o.float_confusion.accuracy(),
                100.0 * o.int8_confusion.accuracy(),
                100.0 * o.logreg_confusion.accuracy()
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::sim_class_share;

    #[test]
    fn sim_class_share_takes_one_factor_per_class_or_none() {
        let none = sim_class_share(&[], 5).unwrap();
        assert!(none.iter().all(|&f| f == 1.0));
        let some = sim_class_share(&[1.0, 0.33, 0.33, 1.0, 1.0], 5).unwrap();
        assert_eq!(some[1], 0.33);
        assert_eq!(some[5..], none[5..]);
        assert!(sim_class_share(&[1.0, 0.5], 5).is_err());
        assert!(sim_class_share(&[1.0, -0.5, 1.0, 1.0, 1.0], 5).is_err());
        assert!(sim_class_share(&[1.0, f32::NAN, 1.0, 1.0, 1.0], 5).is_err());
    }
}
