//! `ugv-perception bench [FILE.bin] [--runs N] [--warmup N] [--element adaptive|traditional] [--cpu K] [--clock wall|thread] [--face-values-always]`:
//! per-stage and whole-detection latency, p50 / p99 / max over N runs on one thread.
//!
//! Default frame: KITTI `kitti_full/training/velodyne/000000.bin` (120k points) from
//! `../shared/data/lidar`, else the embedded scene. The detector and its buffers are set up
//! once; every run re-processes the frame from scratch (grid cleared, nothing cached), as the
//! vehicle loop does. `--cpu K` pins the thread to core K. This is a benchmark, not a test:
//! the figures depend on the machine and its load. `--clock thread` times each stage by the
//! thread's CPU time (`CLOCK_THREAD_CPUTIME_ID`) instead of the wall clock: time the thread
//! spends preempted on a loaded machine is then left out (cache misses and the caches that
//! other processes evict are not).

use super::eval::STAGES;
use crate::perception::detect::{DetectConfig, Detector, DetectorStorage};
use crate::point::Point;
use clap::Parser;
use std::process::ExitCode;
use std::time::Instant;

#[derive(Parser, Debug)]
#[command(
    name = "ugv-perception bench",
    about = "Benchmark the detection stages"
)]
struct Args {
    /// Frame to process (float32 x y z reflectance).
    file: Option<std::path::PathBuf>,
    /// Timed runs (after the warm-up runs).
    #[arg(long, default_value_t = 300)]
    runs: usize,
    /// Untimed warm-up runs before the timed ones (1 is enough under
    /// `valgrind --tool=callgrind`, where instructions, not time, are counted).
    #[arg(long, default_value_t = 20)]
    warmup: usize,
    /// Structuring element: adaptive or traditional.
    #[arg(long, default_value = "adaptive")]
    element: String,
    /// Reflectance scale of the file.
    #[arg(long, default_value_t = 1.0)]
    reflectance_scale: f32,
    #[command(flatten)]
    grid: super::detect::GridArgs,
    /// Pin the benchmark thread to this CPU core.
    #[arg(long)]
    cpu: Option<usize>,
    /// Also time the pipeline without the issue-12 stages (no ROI margin, no overhang cut,
    /// no split pass, no box completion), run for run interleaved with the default one, and
    /// print both with their ratio.
    #[arg(long)]
    baseline: bool,
    /// Clock of the timings: wall (default) or thread (the thread's CPU time, which leaves
    /// out the time it waits preempted on a loaded machine).
    #[arg(long, default_value = "wall")]
    clock: String,
    /// Compute every obstacle's face values although the embedded network does not read
    /// them (`DetectConfig::face_values_always`; the cost before they were gated on its
    /// feature mask).
    #[arg(long)]
    face_values_always: bool,
    #[command(flatten)]
    ground: super::detect::GroundArgs,
    /// Read the beam geometry from every frame and set the person gates from it
    /// (`PersonSplit::vertical_step_from_frame`, `eval --person-vertical-step auto`): its
    /// cost falls in the clusters stage.
    #[arg(long)]
    person_step_auto: bool,
}

/// The clock stages are timed by.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Clock {
    /// `Instant` (monotonic wall clock).
    Wall,
    /// The calling thread's CPU time.
    Thread,
}

/// The thread's CPU time (s).
fn thread_cpu_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec on the stack; the call only writes it.
    #[allow(unsafe_code)]
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return 0.0;
    }
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

/// Start of an interval on `clock`; [`elapsed_s`] gives the seconds since.
#[derive(Clone, Copy)]
enum Mark {
    Wall(Instant),
    Thread(f64),
}

fn mark(clock: Clock) -> Mark {
    match clock {
        Clock::Wall => Mark::Wall(Instant::now()),
        Clock::Thread => Mark::Thread(thread_cpu_s()),
    }
}

fn elapsed_s(m: Mark) -> f64 {
    match m {
        Mark::Wall(s) => s.elapsed().as_secs_f64(),
        Mark::Thread(s) => (thread_cpu_s() - s).max(0.0),
    }
}

// One function per stage, never inlined, so that `valgrind --tool=callgrind` (inclusive
// cost of `bench::stage_*`) counts each stage's instructions on its own.
#[inline(never)]
fn stage_grid(det: &mut Detector<'_>, points: &[Point]) {
    det.bin(points);
}
#[inline(never)]
fn stage_ground(det: &mut Detector<'_>) {
    det.segment_ground();
}
#[inline(never)]
fn stage_occupancy(det: &mut Detector<'_>, points: &[Point]) {
    det.occupancy(points);
}
#[inline(never)]
fn stage_morph(det: &mut Detector<'_>) {
    det.morphology();
}
#[inline(never)]
fn stage_cluster(det: &mut Detector<'_>, points: &[Point]) {
    det.cluster(points);
}
#[inline(never)]
fn stage_finish(det: &mut Detector<'_>, points: &[Point]) {
    det.finish(points);
}

/// Run every stage on `points` (the order of `Detector::process`), timing each on `clock`
/// (seconds).
fn timed_process(det: &mut Detector<'_>, points: &[Point], clock: Clock) -> [f64; 6] {
    let mut t = [0.0; 6];
    let s = mark(clock);
    stage_grid(det, points);
    t[0] = elapsed_s(s);
    let s = mark(clock);
    stage_ground(det);
    t[1] = elapsed_s(s);
    let s = mark(clock);
    stage_occupancy(det, points);
    t[2] = elapsed_s(s);
    let s = mark(clock);
    stage_morph(det);
    t[3] = elapsed_s(s);
    let s = mark(clock);
    stage_cluster(det, points);
    t[4] = elapsed_s(s);
    let s = mark(clock);
    stage_finish(det, points);
    t[5] = elapsed_s(s);
    t
}

/// p50, p99 and max of `v` (sorted in place), in the same unit.
pub fn percentiles(v: &mut [f64]) -> (f64, f64, f64) {
    if v.is_empty() {
        return (0.0, 0.0, 0.0);
    }
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    (at(0.5), at(0.99), v[v.len() - 1])
}

fn pin(cpu: usize) -> anyhow::Result<()> {
    // SAFETY: `set` is a plain bitmask on the stack, zeroed before use; the call only reads it.
    #[allow(unsafe_code)]
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
            anyhow::bail!(
                "sched_setaffinity({cpu}): {}",
                std::io::Error::last_os_error()
            );
        }
    }
    Ok(())
}

/// Entry point.
///
/// # Errors
/// Bad arguments or an unreadable frame.
pub fn main(args: &[String]) -> anyhow::Result<ExitCode> {
    let a = match super::parse_args::<Args>("bench", args) {
        Ok(a) => a,
        Err(code) => return Ok(code),
    };
    if let Some(c) = a.cpu {
        pin(c)?;
    }
    let clock = match a.clock.as_str() {
        "wall" => Clock::Wall,
        "thread" => Clock::Thread,
        other => anyhow::bail!("--clock {other}: expected wall or thread"),
    };
    let mut storage_points = vec![Point::default(); crate::config::budget::FRAME_MAX_POINTS];
    let default = super::dataset::shared_lidar_dir()
        .map(|d| d.join("kitti_full/training/velodyne/000000.bin"));
    let (name, n) = match a.file.clone().or(default.filter(|p| p.exists())) {
        Some(p) => {
            let (n, _, _) = super::detect::read_xyzr(&p, a.reflectance_scale, &mut storage_points)?;
            (p.display().to_string(), n)
        }
        None => {
            let mut f = crate::point::Frame::new(&mut storage_points);
            f.extend_from_xyzr_le(super::scene::DEFAULT_FRAME, 1.0);
            (
                "embedded scene (../shared/data/lidar not found)".to_string(),
                f.len(),
            )
        }
    };
    let points = &storage_points[..n];
    let mut cfg = DetectConfig {
        element: super::detect::parse_element(&a.element)?,
        face_values_always: a.face_values_always,
        ..a.grid.checked_config()?
    };
    a.ground.apply(&mut cfg)?;
    if a.person_step_auto {
        if let Some(ps) = cfg.split.as_mut().and_then(|sp| sp.person.as_mut()) {
            ps.vertical_step_from_frame = true;
        }
    }
    let base_cfg = DetectConfig {
        roi_margin_m: 0.0,
        clearance_m: f32::INFINITY,
        split: None,
        box_completion: false,
        ..cfg
    };
    let classifier = crate::fusion::classify::Classifier::new(crate::nn::Profile::Urban)
        .map_err(|e| anyhow::anyhow!("classifier: {e}"))?;
    let mut storage = DetectorStorage::new();
    let mut det = Detector::new(cfg, storage.buffers()).map_err(|e| anyhow::anyhow!("{e}"))?;
    det.set_classifier(Some(classifier));
    let mut base_storage = a.baseline.then(DetectorStorage::new);
    let mut base = match base_storage.as_mut() {
        Some(st) => {
            let mut d =
                Detector::new(base_cfg, st.buffers()).map_err(|e| anyhow::anyhow!("{e}"))?;
            d.set_classifier(Some(classifier));
            Some(d)
        }
        None => None,
    };
    for _ in 0..a.warmup {
        timed_process(&mut det, points, clock);
        if let Some(b) = base.as_mut() {
            timed_process(b, points, clock);
        }
    }
    let runs = a.runs.max(1);
    let mut per_stage: Vec<Vec<f64>> = vec![Vec::with_capacity(runs); STAGES.len()];
    let mut total = Vec::with_capacity(runs);
    let mut base_stage: Vec<Vec<f64>> = vec![Vec::with_capacity(runs); STAGES.len()];
    let mut base_total = Vec::with_capacity(runs);
    for _ in 0..runs {
        let t = timed_process(&mut det, points, clock);
        for (k, v) in t.iter().enumerate() {
            per_stage[k].push(v * 1e3);
        }
        total.push(t.iter().sum::<f64>() * 1e3);
        if let Some(b) = base.as_mut() {
            let t = timed_process(b, points, clock);
            for (k, v) in t.iter().enumerate() {
                base_stage[k].push(v * 1e3);
            }
            base_total.push(t.iter().sum::<f64>() * 1e3);
        }
    }
    let g = det.geometry();
    println!(
        "frame: {name} ({n} points), element {}, grid {} x {} cells of {} m, {runs} runs, one thread, classifier on{}",
        a.element,
        g.nx(),
        g.ny(),
        g.cell_m(),
        if clock == Clock::Thread {
            ", thread CPU time"
        } else {
            ""
        }
    );
    if base.is_none() {
        println!(
            "{:<10} {:>9} {:>9} {:>9}   (ms)",
            "stage", "p50", "p99", "max"
        );
        for (k, st) in STAGES.iter().enumerate() {
            let (p50, p99, max) = percentiles(&mut per_stage[k]);
            println!("{st:<10} {p50:>9.3} {p99:>9.3} {max:>9.3}");
        }
        let (p50, p99, max) = percentiles(&mut total);
        println!("{:<10} {p50:>9.3} {p99:>9.3} {max:>9.3}", "total");
    } else {
        println!(
            "{:<10} {:>9} {:>9} {:>9} | {:>9} {:>9} {:>9} | {:>7} {:>7}   (ms; baseline = without the issue-12 stages)",
            "stage", "p50", "p99", "max", "base p50", "base p99", "base max", "p50 x", "p99 x"
        );
        let row = |st: &str, v: &mut [f64], w: &mut [f64]| {
            let (p50, p99, max) = percentiles(v);
            let (b50, b99, bmax) = percentiles(w);
            println!(
                "{st:<10} {p50:>9.3} {p99:>9.3} {max:>9.3} | {b50:>9.3} {b99:>9.3} {bmax:>9.3} | {:>7.2} {:>7.2}",
                p50 / b50.max(1e-9),
                p99 / b99.max(1e-9)
            );
        };
        for (k, st) in STAGES.iter().enumerate() {
            row(st, &mut per_stage[k], &mut base_stage[k]);
        }
        row("total", &mut total, &mut base_total);
    }
    println!("obstacles: {}", det.obstacles().len());
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::percentiles;

    #[test]
    fn percentiles_of_a_ramp() {
        let mut v: Vec<f64> = (1..=100).rev().map(f64::from).collect();
        assert_eq!(percentiles(&mut v), (51.0, 99.0, 100.0));
        assert_eq!(percentiles(&mut []), (0.0, 0.0, 0.0));
    }
}
