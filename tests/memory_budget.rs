//! Every structure fits its `memory.toml` region, and the map covers the regions.

use ugv_perception::config::budget;
use ugv_perception::tools::memory_map::{regions, unplaced};

#[test]
fn every_region_fits_its_budget() {
    let rs = regions();
    assert!(!rs.is_empty());
    for r in &rs {
        assert!(
            r.budget > 0,
            "region {} has no budget in memory.toml",
            r.name
        );
        assert!(r.used > 0, "region {} reports no bytes", r.name);
        assert!(
            r.used <= r.budget,
            "region {} uses {} bytes, over its budget of {} — raise budget_bytes in memory.toml or shrink the structure",
            r.name,
            r.used,
            r.budget
        );
    }
}

#[test]
fn every_mapped_region_exists_in_memory_toml() {
    for r in regions() {
        assert!(
            budget::region_budget(r.name).is_some(),
            "{} is not in memory.toml",
            r.name
        );
    }
    // Every region holds a structure: a capacity nobody uses is a stale budget line.
    let un = unplaced();
    assert!(un.is_empty(), "regions without a structure: {un:?}");
}
