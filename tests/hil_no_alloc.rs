//! Zero allocations in the replay's configuration: every committed scenario under
//! `hil/scenarios/` replays through the real byte paths (driver threads, the replay's
//! perception cycle with its ROI, profile and accumulated clouds, the transmit path) with the
//! binary's counting allocator (`runtime::alloc::CountingAlloc`) and the tools' logger
//! installed, as `ugv-perception run` / `replay` have them, and `allocations_after_start`
//! must read 0. The default-config cycle test (`cycle_no_alloc`) cannot see a path that only
//! the replay's configuration takes; this one can.
//!
//! One test function: the counter counts every thread while armed, so nothing else may run
//! in this process meanwhile.

use std::path::{Path, PathBuf};

use ugv_perception::runtime::alloc::{self, CountingAlloc};
use ugv_perception::tools::replay::{replay, Options};

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

fn scenarios() -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("hil/scenarios");
    let mut v: Vec<PathBuf> = std::fs::read_dir(&root)
        .expect("hil/scenarios")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.join("manifest.toml").is_file())
        .collect();
    v.sort();
    v
}

#[test]
fn every_scenario_replays_without_an_allocation_after_start() {
    // As the binary: the stderr logger at its default level (records on reconnects etc.).
    let _ = ugv_perception::tools::logger::init();
    // The counter counts (otherwise a 0 below would prove nothing).
    let before = alloc::allocations();
    alloc::arm();
    let probe = std::hint::black_box(vec![1u8; 16]);
    alloc::disarm();
    assert!(alloc::allocations() > before && probe[0] == 1);

    let all = scenarios();
    assert!(all.len() >= 9, "{} scenarios", all.len());
    let mut bad = Vec::new();
    for dir in &all {
        let mut out = Vec::new();
        let s = replay(dir, &Options::default(), &mut out)
            .unwrap_or_else(|e| panic!("{}: {e:#}", dir.display()));
        println!(
            "{}: cycles={} scans={} allocations_after_start={:?}",
            s.name,
            s.cycles,
            s.scans.iter().sum::<u64>(),
            s.allocations_after_start
        );
        assert!(
            s.cycles > 0 && s.scans.iter().sum::<u64>() > 0,
            "{}",
            s.name
        );
        match s.allocations_after_start {
            Some(0) => {}
            k => bad.push(format!("{}: {k:?}", s.name)),
        }
    }
    assert!(bad.is_empty(), "allocations after start: {bad:?}");
}
