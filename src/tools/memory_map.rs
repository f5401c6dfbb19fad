//! `ugv-perception memory-map`: the memory map, like a linker map — for every region of
//! `memory.toml`, its capacity, the bytes the structures placed in it use, and its budget.
//!
//! The table [`regions`] is where a structure is placed in a region; `tests/memory_budget.rs`
//! fails when a region's structures outgrow its budget or a region has no structure.

use crate::config::budget as b;
use std::process::ExitCode;

/// One line of the memory map.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Region {
    /// Region name as in `memory.toml`.
    pub name: &'static str,
    /// Capacity in words a person reads.
    pub capacity: String,
    /// Bytes the region's structures use.
    pub used: usize,
    /// Byte budget from `memory.toml`.
    pub budget: usize,
}

/// Every region with a structure placed in it.
pub fn regions() -> Vec<Region> {
    use crate::perception::detect::bytes;
    let mut v = vec![
        Region {
            name: "frame",
            capacity: format!("{} points", b::FRAME_MAX_POINTS),
            used: bytes::FRAME,
            budget: b::FRAME_BUDGET_BYTES,
        },
        Region {
            name: "grid",
            capacity: format!(
                "{}x{} cells x {} height voxels",
                b::GRID_MAX_CELLS_X,
                b::GRID_MAX_CELLS_Y,
                b::GRID_Z_LEVELS
            ),
            used: bytes::GRID,
            budget: b::GRID_BUDGET_BYTES,
        },
        Region {
            name: "ground",
            capacity: format!(
                "{} cells, {} patches",
                b::GRID_MAX_CELLS,
                b::GROUND_MAX_PATCHES
            ),
            used: bytes::GROUND,
            budget: b::GROUND_BUDGET_BYTES,
        },
        Region {
            name: "morph",
            capacity: format!("{} cells (images, labels, scratch)", b::GRID_MAX_CELLS),
            used: bytes::MORPH,
            budget: b::MORPH_BUDGET_BYTES,
        },
        Region {
            name: "clusters",
            capacity: format!("{} clusters", b::CLUSTERS_MAX_CLUSTERS),
            used: bytes::CLUSTERS,
            budget: b::CLUSTERS_BUDGET_BYTES,
        },
        Region {
            name: "obstacles",
            capacity: format!("{} obstacles", b::OBSTACLES_MAX_OBSTACLES),
            used: bytes::OBSTACLES,
            budget: b::OBSTACLES_BUDGET_BYTES,
        },
        Region {
            name: "tracks",
            capacity: format!(
                "{} tracks (table + per-cycle obstacle arrays)",
                b::TRACKS_MAX_TRACKS
            ),
            used: crate::decide::corridor::VehicleOutput::<
                { crate::decide::corridor::MAX_OBSTACLES },
            >::BYTES,
            budget: b::TRACKS_BUDGET_BYTES,
        },
        Region {
            name: "scan",
            capacity: format!(
                "{} points x {} echoes",
                b::SCAN_MAX_SCAN_POINTS,
                b::SCAN_MAX_ECHOES
            ),
            used: crate::wire::scan::SCAN_BYTES,
            budget: b::SCAN_BUDGET_BYTES,
        },
        Region {
            name: "telegram",
            capacity: format!(
                "{} bytes per scanner connection",
                b::TELEGRAM_MAX_TELEGRAM_BYTES
            ),
            used: crate::io::cola_tcp::RX_STORAGE_BYTES
                .max(crate::io::lms2xx_serial::RX_STORAGE_BYTES),
            budget: b::TELEGRAM_BUDGET_BYTES,
        },
        Region {
            name: "camera",
            capacity: format!(
                "{} frames of {}x{} YUYV",
                b::CAMERA_POOL_DEPTH,
                b::CAMERA_MAX_WIDTH,
                b::CAMERA_MAX_HEIGHT
            ),
            used: crate::io::camera::FRAME_POOL_BYTES,
            budget: b::CAMERA_BUDGET_BYTES,
        },
        Region {
            name: "queues",
            capacity: format!(
                "scan {}, CAN rx {}, CAN tx {}",
                b::QUEUES_SCAN_QUEUE_DEPTH,
                b::QUEUES_CAN_RX_QUEUE_DEPTH,
                b::QUEUES_CAN_TX_QUEUE_DEPTH
            ),
            used: crate::io::record::SCAN_CHANNEL_BYTES
                + crate::io::odometry::ODOMETRY_QUEUE_BYTES
                + crate::io::can::TxQueue::bytes(b::QUEUES_CAN_TX_QUEUE_DEPTH)
                + b::QUEUES_LOG_RING_DEPTH * core::mem::size_of::<crate::runtime::log::LogRecord>(),
            budget: b::QUEUES_BUDGET_BYTES,
        },
        Region {
            name: "accumulate",
            capacity: format!("{} world points", b::ACCUMULATE_MAX_POINTS),
            used: b::ACCUMULATE_MAX_POINTS
                * core::mem::size_of::<crate::perception::accumulate::WorldPoint>(),
            budget: b::ACCUMULATE_BUDGET_BYTES,
        },
        Region {
            name: "water",
            capacity: format!(
                "{0}x{0} cells of 1 m, {1}x{1} fine cells each; {2} regions per cycle, {3} held",
                b::WATER_GRID_CELLS,
                b::WATER_FINE_PER_CELL,
                b::WATER_MAX_REGIONS,
                b::WATER_MAX_REMEMBERED
            ),
            used: crate::runtime::camera::WaterMap::BYTES
                + b::WATER_MAX_REGIONS * core::mem::size_of::<crate::decide::track::Detection>()
                + core::mem::size_of::<crate::runtime::water_memory::WaterMemory>(),
            budget: b::WATER_BUDGET_BYTES,
        },
        Region {
            name: "nn",
            capacity: format!(
                "{}-{}-{}-{} int8 network, classifier and masses",
                b::NN_MAX_INPUTS,
                b::NN_HIDDEN1,
                b::NN_HIDDEN2,
                b::NN_MAX_OUTPUTS
            ),
            used: crate::fusion::classify::Classifier::BYTES,
            budget: b::NN_BUDGET_BYTES,
        },
        Region {
            name: "camera_model",
            capacity: format!(
                "{} components, {} training samples, {} pixels",
                b::CAMERA_MODEL_MAX_COMPONENTS,
                b::CAMERA_MODEL_MAX_TRAIN_SAMPLES,
                b::CAMERA_MODEL_MAX_PIXELS
            ),
            used: crate::perception::camera::traversable::CameraModel::BYTES
                + crate::perception::camera::traversable::PIXEL_BYTES,
            budget: b::CAMERA_MODEL_BUDGET_BYTES,
        },
    ];
    v.sort_by_key(|r| b::REGIONS.iter().position(|(n, _)| *n == r.name));
    v
}

/// Regions of `memory.toml` that no structure is placed in yet.
pub fn unplaced() -> Vec<&'static str> {
    let placed = regions();
    b::REGIONS
        .iter()
        .map(|(n, _)| *n)
        .filter(|n| !placed.iter().any(|r| r.name == *n))
        .collect()
}

/// Entry point: prints the map; exits 1 when a region is over budget.
///
/// # Errors
/// Never (the signature is the tools' common one).
pub fn main(_args: &[String]) -> anyhow::Result<ExitCode> {
    let rs = regions();
    println!(
        "{:<10} {:<42} {:>12} {:>12} {:>6}",
        "region", "capacity", "used", "budget", "use%"
    );
    let mut over = false;
    let (mut used, mut budget) = (0usize, 0usize);
    for r in &rs {
        let pct = if r.budget > 0 {
            100.0 * r.used as f64 / r.budget as f64
        } else {
            f64::INFINITY
        };
        let flag = if r.used > r.budget {
            "  OVER BUDGET"
        } else {
            ""
        };
        over |= r.used > r.budget;
        used += r.used;
        budget += r.budget;
        println!(
            "{:<10} {:<42} {:>12} {:>12} {:>5.1}%{flag}",
            r.name, r.capacity, r.used, r.budget, pct
        );
    }
    for n in unplaced() {
        println!(
            "{:<10} {:<42} {:>12} {:>12}",
            n,
            "(no structure placed yet)",
            "-",
            b::region_budget(n).unwrap_or(0)
        );
    }
    println!("{:<10} {:<42} {:>12} {:>12}", "total", "", used, budget);
    Ok(if over {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}
