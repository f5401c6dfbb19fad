//! Simulator clusters for the off-road classes (std): rock, trunk, shrub and water exist in
//! no labelled real data set here, only in the simulator (`tools::sim`).
//!
//! [`offroad_clusters`] builds one random off-road world per seed (rocks, standing and
//! fallen trunks, porous shrubs, puddles at random sizes and places on a dirt track with a
//! random slope), drives the scenario's two scanners through it at 4 m/s — the LMS2xx
//! pushbroom (181 beams at 1°, 75 Hz, 8 m, points kept 1.5 s) and the MRS1104 (4 layers,
//! 0.25°, ±30°, one revolution) at the committed scenario's mounts, each jittered per world
//! (height ±0.15 m, pitch ±1.5°) — casts their beams with the simulator's own
//! [`beam`], places the returns with the vehicle's pose as the replay's accumulator does,
//! runs the detector of the replay (ROI 0–25 m × ±6 m) every 0.4 s, and labels every kept
//! obstacle by the truth box its centre lies in (grown by 0.5 m), else `background`
//! (*other*: the simulator knows every object, so a cluster on none is ground clutter, a
//! ditch's edge or a merge of nothing labelled).
//!
//! The worlds are drawn from seeds [`SEED_BASE`]`..`: none is a committed scenario (those
//! use the fixed scenes of `tools::sim::scenes` with seed 2026), so the committed off-road
//! scenario stays a test the network never saw. Every world is one split group.

use anyhow::Result;

use super::data::Sample;
use crate::perception::detect::{DetectConfig, Detector, DetectorStorage};
use crate::point::Point;
use crate::tools::sim::lidar::{beam, LMS_MAX_MM, LMS_PERIOD_US, LMS_VALUES};
use crate::tools::sim::world::{Class, Ditch, Ground, Material, Object, Shape, World};
use crate::tools::sim::{Mount, Pose, Rng};

/// First seed of the training worlds (the committed scenarios use 2026).
pub const SEED_BASE: u64 = 910_000;
/// Worlds generated for training.
pub const WORLDS: u64 = 24;
/// Vehicle speed (m/s), as in the committed off-road scenario.
const SPEED_MPS: f32 = 4.0;
/// How long pushbroom points are kept (µs), as in the replay.
const PUSHBROOM_HISTORY_US: i64 = 1_500_000;
/// MRS1104 layer elevations (degrees) and the time between layers (µs).
const MRS_LAYERS_DEG: [f32; 4] = [-5.0, -2.5, 0.0, 2.5];
const MRS_LAYER_US: i64 = 20_000;

fn uniform(rng: &mut Rng, lo: f32, hi: f32) -> f32 {
    lo + (hi - lo) * rng.uniform()
}

/// One random off-road world of seed `seed`.
pub fn random_world(seed: u64) -> World {
    let mut rng = Rng::new(seed, 7);
    let mut objects: Vec<Object> = Vec::new();
    let place = |rng: &mut Rng, objects: &[Object], clearance: f32| -> (f32, f32) {
        // Up to 40 tries for a spot `clearance` m from every object placed.
        let mut p = (0.0, 0.0);
        for _ in 0..40 {
            p = (uniform(rng, 7.0, 32.0), uniform(rng, -6.5, 6.5));
            if objects
                .iter()
                .all(|o| (o.x - p.0).hypot(o.y - p.1) > clearance)
            {
                break;
            }
        }
        p
    };
    let count =
        |rng: &mut Rng, lo: u32, hi: u32| lo + (rng.next_u64() % u64::from(hi - lo + 1)) as u32;
    for _ in 0..count(&mut rng, 2, 4) {
        let (x, y) = place(&mut rng, &objects, 2.5);
        let r = uniform(&mut rng, 0.2, 0.8);
        objects.push(Object {
            class: Class::Rock,
            material: Material::Rock,
            shape: Shape::Ellipsoid {
                rx: r * uniform(&mut rng, 0.8, 1.3),
                ry: r * uniform(&mut rng, 0.7, 1.1),
                rz: r * uniform(&mut rng, 0.6, 1.0),
            },
            x,
            y,
            porosity: 0.0,
            motion: None,
        });
    }
    for _ in 0..count(&mut rng, 1, 2) {
        let (x, y) = place(&mut rng, &objects, 2.5);
        objects.push(Object {
            class: Class::Trunk,
            material: Material::Bark,
            shape: Shape::Cylinder {
                radius: uniform(&mut rng, 0.1, 0.4),
                height: uniform(&mut rng, 2.0, 8.0),
            },
            x,
            y,
            porosity: 0.0,
            motion: None,
        });
    }
    for _ in 0..count(&mut rng, 0, 1) {
        let (x, y) = place(&mut rng, &objects, 4.0);
        objects.push(Object {
            class: Class::Trunk,
            material: Material::Bark,
            shape: Shape::Log {
                radius: uniform(&mut rng, 0.12, 0.3),
                length: uniform(&mut rng, 2.0, 5.0),
                yaw: uniform(&mut rng, -1.5, 1.5),
            },
            x,
            y,
            porosity: 0.0,
            motion: None,
        });
    }
    for _ in 0..count(&mut rng, 1, 3) {
        let (x, y) = place(&mut rng, &objects, 3.0);
        let r = uniform(&mut rng, 0.5, 1.3);
        objects.push(Object {
            class: Class::Shrub,
            material: Material::Foliage,
            shape: Shape::Ellipsoid {
                rx: r * uniform(&mut rng, 0.8, 1.2),
                ry: r * uniform(&mut rng, 0.8, 1.2),
                rz: r * uniform(&mut rng, 0.6, 1.0),
            },
            x,
            y,
            porosity: uniform(&mut rng, 0.25, 0.6),
            motion: None,
        });
    }
    for _ in 0..count(&mut rng, 0, 1) {
        let (x, y) = place(&mut rng, &objects, 4.0);
        objects.push(Object {
            class: Class::Water,
            material: Material::Water,
            shape: Shape::Surface {
                length: uniform(&mut rng, 1.5, 4.5),
                width: uniform(&mut rng, 1.5, 4.5),
            },
            x,
            y,
            porosity: 0.0,
            motion: None,
        });
    }
    let ditch = (rng.uniform() < 0.4).then(|| {
        let x0 = uniform(&mut rng, 20.0, 40.0);
        Ditch {
            x0,
            x1: x0 + uniform(&mut rng, 1.5, 3.0),
            depth: uniform(&mut rng, 0.2, 0.7),
        }
    });
    World {
        ground: Ground {
            slope_x: uniform(&mut rng, -0.03, 0.04),
            ditch,
            road: Material::Dirt,
            verge: Material::Grass,
            road_half_width: uniform(&mut rng, 2.0, 3.5),
        },
        objects,
    }
}

/// A world point in the vehicle frame of `pose` (z unchanged).
fn to_vehicle(pose: &Pose, w: [f32; 3], refl: f32) -> Point {
    let (x, y) = pose.to_vehicle(w[0], w[1]);
    Point::new(x, y, w[2], refl)
}

/// The return of one beam as a point in the vehicle frame of `now`; `None` without echo or
/// beyond `max_mm`.
#[allow(clippy::too_many_arguments)]
fn point_of(
    world: &World,
    pose: &Pose,
    mount: &Mount,
    (az, el): (f32, f32),
    t_us: i64,
    (max_m, max_mm, noise): (f32, u32, f32),
    rng: &mut Rng,
    now: &Pose,
) -> Option<Point> {
    let r = beam(world, pose, mount, az, el, t_us, max_m, noise, rng);
    if r.range_mm == 0 || r.range_mm > max_mm {
        return None;
    }
    let range = r.range_mm as f32 * 1e-3;
    let (sa, ca) = az.to_radians().sin_cos();
    let (se, ce) = el.to_radians().sin_cos();
    let (o, d) = pose.sensor_ray(mount, [ce * ca, ce * sa, se]);
    let w = [
        o[0] + d[0] * range,
        o[1] + d[1] * range,
        o[2] + d[2] * range,
    ];
    Some(to_vehicle(now, w, f32::from(r.rssi) / 255.0))
}

fn pose_at(t_us: i64) -> Pose {
    Pose {
        x: SPEED_MPS * t_us as f32 * 1e-6,
        y: 0.0,
        yaw: 0.0,
    }
}

/// The points the replay's accumulator would hold at `t_us` (vehicle frame).
fn cloud(
    world: &World,
    t_us: i64,
    pushbroom: &Mount,
    mrs: &Mount,
    rng: &mut Rng,
    out: &mut Vec<Point>,
) {
    out.clear();
    let now = pose_at(t_us);
    // Pushbroom scans of the last 1.5 s.
    let mut t = t_us - PUSHBROOM_HISTORY_US;
    while t <= t_us {
        if t >= 0 {
            let pose = pose_at(t);
            for i in 0..LMS_VALUES {
                let az = i as f32 - 90.0;
                out.extend(point_of(
                    world,
                    &pose,
                    pushbroom,
                    (az, 0.0),
                    t,
                    (20.0, LMS_MAX_MM, 0.01),
                    rng,
                    &now,
                ));
            }
        }
        t += LMS_PERIOD_US;
    }
    // One MRS1104 revolution: the four layers of the last 80 ms.
    for (k, &el) in MRS_LAYERS_DEG.iter().enumerate() {
        let t = t_us - (MRS_LAYERS_DEG.len() - 1 - k) as i64 * MRS_LAYER_US;
        let pose = pose_at(t.max(0));
        for i in 0..=240 {
            let az = -30.0 + 0.25 * i as f32;
            out.extend(point_of(
                world,
                &pose,
                mrs,
                (az, el),
                t,
                (64.0, u32::MAX, 0.02),
                rng,
                &now,
            ));
        }
    }
}

/// Whether a point (vehicle frame) lies in the truth box `b` (vehicle frame centre `c`)
/// grown by `grow` m on every side.
fn in_box(px: f32, py: f32, c: (f32, f32), len: f32, wid: f32, yaw: f32, grow: f32) -> bool {
    let (s, co) = yaw.sin_cos();
    let (dx, dy) = (px - c.0, py - c.1);
    let u = co * dx + s * dy;
    let v = -s * dx + co * dy;
    u.abs() <= len / 2.0 + grow && v.abs() <= wid / 2.0 + grow
}

/// The detector's kept obstacles on [`WORLDS`] random off-road worlds, labelled from the
/// simulator's truth (see the module documentation), as samples of source `sim`.
///
/// # Errors
/// A detector configuration the budget refuses.
pub fn offroad_clusters(out: &mut Vec<Sample>) -> Result<()> {
    let cfg = DetectConfig {
        roi: crate::config::Roi {
            x_min: 0.0,
            x_max: 25.0,
            y_min: -6.0,
            y_max: 6.0,
            z_min: -3.2,
            z_max: 3.2,
        },
        ..DetectConfig::default()
    };
    let mut storage = DetectorStorage::new();
    let mut det = Detector::new(cfg, storage.buffers())
        .map_err(|e| anyhow::anyhow!("detector configuration: {e}"))?;
    let mut points = Vec::new();
    for w in 0..WORLDS {
        let seed = SEED_BASE + w;
        let world = random_world(seed);
        let mut rng = Rng::new(seed, 11);
        let pushbroom = Mount {
            x: 3.0,
            y: 0.0,
            z: 1.8 + uniform(&mut rng, -0.15, 0.15),
            roll: 0.0,
            pitch: 15.0 + uniform(&mut rng, -1.5, 1.5),
            yaw: 0.0,
        };
        let mrs = Mount {
            x: 3.3,
            y: 0.0,
            z: 1.0 + uniform(&mut rng, -0.15, 0.15),
            roll: 0.0,
            pitch: 3.0 + uniform(&mut rng, -1.5, 1.5),
            yaw: 0.0,
        };
        // Cycles every 0.4 s from 1.6 s (a full pushbroom history) to 6 s.
        let mut t_us = 1_600_000i64;
        while t_us <= 6_000_000 {
            cloud(&world, t_us, &pushbroom, &mrs, &mut rng, &mut points);
            det.process(&points);
            let now = pose_at(t_us);
            let truth = world.truth(t_us);
            for o in det.obstacles().iter().filter(|o| o.verdict.keep) {
                let label = truth
                    .iter()
                    .find(|tb| {
                        in_box(
                            o.bbox.x,
                            o.bbox.y,
                            now.to_vehicle(tb.x, tb.y),
                            tb.length,
                            tb.width,
                            tb.yaw - now.yaw,
                            0.5,
                        )
                    })
                    .map_or("background", |tb| tb.class.name());
                out.push(Sample {
                    features: o.features.to_array(),
                    label: label.to_string(),
                    group: format!("sim/{seed}"),
                    source: "sim",
                    from_detector: true,
                    augmented: false,
                });
            }
            t_us += 400_000;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn random_worlds_hold_the_off_road_classes_and_differ_by_seed() {
        let mut seen = [0usize; 4];
        for w in 0..WORLDS {
            let world = random_world(SEED_BASE + w);
            assert_eq!(world, random_world(SEED_BASE + w), "deterministic");
            for o in &world.objects {
                let k = match o.class {
                    Class::Rock => 0,
                    Class::Trunk => 1,
                    Class::Shrub => 2,
                    Class::Water => 3,
                    other => panic!("unexpected class {other:?}"),
                };
                seen[k] += 1;
            }
        }
        assert!(seen.iter().all(|&n| n >= 5), "{seen:?}");
        assert_ne!(random_world(SEED_BASE), random_world(SEED_BASE + 1));
        // None of the training worlds is the committed off-road scene.
        let committed = crate::tools::sim::scenes::by_name("offroad").unwrap();
        assert!((0..WORLDS).all(|w| random_world(SEED_BASE + w) != committed));
    }
}
