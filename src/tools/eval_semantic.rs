//! What the kept obstacles are, on frames that label every point (SemanticKITTI).
//!
//! The eval judges detections against boxes of road users only; a kept obstacle that matches
//! none is *unmatched* on KITTI and SemanticKITTI alike. SemanticKITTI also names the class of
//! every point (vegetation, pole, building, …), so there each kept obstacle is put down to the
//! class most of its points carry, grouped into [`GROUPS`]. An option that adds detections can
//! then be priced: pieces of vegetation or of a building are false candidates, a person or a
//! pole is a real obstacle the labels do not score.
//!
//! The classes are looked up by the exact coordinates of the points as loaded, so they follow
//! `--keep-rings` and `--dropout` (which remove points); a perturbation that moves points
//! (`--tilt`, `--range-noise`, `--z-offset`) leaves them unfound ([`UNFOUND`]).

use super::dataset::LabelledFrame;
use crate::perception::cluster::NO_LABEL;
use crate::perception::detect::{Detector, Obstacle};
use crate::point::Point;
use std::collections::HashMap;

/// The groups of SemanticKITTI classes an obstacle is put down to, in report order.
pub const GROUPS: [&str; 11] = [
    "car",
    "other vehicle",
    "person",
    "two-wheeler",
    "pole/sign",
    "trunk",
    "vegetation/terrain",
    "building/fence/structure",
    "ground",
    "other object",
    "unlabelled/outlier",
];

/// Index past [`GROUPS`]: the obstacle's points were not found in the class table.
pub const UNFOUND: usize = GROUPS.len();

/// Per-point classes of one frame, by the bits of each point's coordinates.
#[derive(Debug, Clone, Default)]
pub struct PointClasses(HashMap<[u32; 3], u8>);

impl PointClasses {
    /// The table of `points` with their SemanticKITTI labels (lower 16 bits the class);
    /// non-finite points are left out, as the loader leaves them out.
    pub fn new(points: &[Point], labels: &[u32]) -> Self {
        let mut m = HashMap::with_capacity(points.len());
        for (p, &l) in points.iter().zip(labels) {
            if p.is_finite() {
                m.insert(key(p), group_of(l & 0xFFFF) as u8);
            }
        }
        Self(m)
    }

    /// The group of point `p` ([`UNFOUND`] when it is not in the table).
    pub fn group(&self, p: &Point) -> usize {
        self.0.get(&key(p)).map_or(UNFOUND, |g| usize::from(*g))
    }
}

fn key(p: &Point) -> [u32; 3] {
    [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()]
}

/// The group ([`GROUPS`] index) of a SemanticKITTI class id (moving classes 252–259 as their
/// static twins).
pub fn group_of(semantic: u32) -> usize {
    match semantic {
        10 | 252 => 0,
        13 | 16 | 18 | 20 | 256..=259 => 1,
        30 | 254 => 2,
        11 | 15 | 31 | 32 | 253 | 255 => 3,
        80 | 81 => 4,
        71 => 5,
        70 | 72 => 6,
        50..=52 => 7,
        40 | 44 | 48 | 49 | 60 => 8,
        99 => 9,
        _ => 10,
    }
}

/// The group most points of each of `kept` carry (ties to the lower index; [`UNFOUND`] for an
/// obstacle none of whose points is in the table), in the order of `kept`.
pub fn kept_groups(
    f: &LabelledFrame,
    classes: &PointClasses,
    det: &Detector<'_>,
    kept: &[&Obstacle],
) -> Vec<usize> {
    let mut counts = vec![[0usize; UNFOUND + 1]; kept.len()];
    // The first kept obstacle of each cluster label, if any.
    let top = kept
        .iter()
        .map(|o| usize::from(o.cluster))
        .max()
        .unwrap_or(0);
    let mut slot = vec![None; top + 1];
    for (k, o) in kept.iter().enumerate().rev() {
        slot[usize::from(o.cluster)] = Some(k);
    }
    for (i, p) in f.points.iter().enumerate() {
        let lab = det.point_label(i);
        if lab == NO_LABEL {
            continue;
        }
        if let Some(&Some(k)) = slot.get(usize::from(lab)) {
            counts[k][classes.group(p)] += 1;
        }
    }
    counts
        .iter()
        .map(|c| {
            let best = (0..UNFOUND).max_by_key(|&g| (c[g], usize::MAX - g));
            best.filter(|&g| c[g] > 0).unwrap_or(UNFOUND)
        })
        .collect()
}

/// One report line of kept obstacles by group, e.g. `car 3, person 2, vegetation/terrain 20`
/// (groups without obstacles left out).
pub fn line(by_group: &[usize; UNFOUND + 1]) -> String {
    let mut parts: Vec<String> = GROUPS
        .iter()
        .zip(by_group)
        .filter(|(_, n)| **n > 0)
        .map(|(g, n)| format!("{g} {n}"))
        .collect();
    if by_group[UNFOUND] > 0 {
        parts.push(format!(
            "points not found (moved by a perturbation) {}",
            by_group[UNFOUND]
        ));
    }
    if parts.is_empty() {
        "none".into()
    } else {
        parts.join(", ")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn classes_group_as_their_kind_and_moving_ones_as_static() {
        assert_eq!(group_of(10), group_of(252));
        assert_eq!(GROUPS[group_of(30)], "person");
        assert_eq!(GROUPS[group_of(254)], "person");
        assert_eq!(GROUPS[group_of(70)], "vegetation/terrain");
        assert_eq!(GROUPS[group_of(80)], "pole/sign");
        assert_eq!(GROUPS[group_of(51)], "building/fence/structure");
        assert_eq!(GROUPS[group_of(0)], "unlabelled/outlier");
        assert_eq!(GROUPS[group_of(99)], "other object");
    }

    #[test]
    fn points_are_found_by_their_exact_coordinates_only() {
        let p = [
            Point::new(1.0, 2.0, 0.5, 0.1),
            Point::new(f32::NAN, 0.0, 0.0, 0.0),
        ];
        let c = PointClasses::new(&p, &[70, 30]);
        assert_eq!(GROUPS[c.group(&p[0])], "vegetation/terrain");
        assert_eq!(c.group(&Point::new(1.0, 2.0, 0.5 + 1e-6, 0.1)), UNFOUND);
        assert_eq!(c.0.len(), 1, "the non-finite point is not in the table");
    }

    #[test]
    fn the_line_names_only_groups_with_obstacles() {
        let mut n = [0usize; UNFOUND + 1];
        assert_eq!(line(&n), "none");
        n[2] = 2;
        n[6] = 5;
        n[UNFOUND] = 1;
        assert_eq!(
            line(&n),
            "person 2, vegetation/terrain 5, points not found (moved by a perturbation) 1"
        );
    }
}
