//! Simulator clusters (std): for the off-road classes, which exist in no labelled real data
//! set here, and for the urban classes as the four-line MRS1104 sees them, a sensor no real
//! data set here has (`tools::sim`).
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
//! [`urban_clusters`] does the same for random streets ([`random_street`]: kerbs, parked
//! and moving cars of random size and heading, pedestrians standing, walking and crossing,
//! cyclists, poles and walls at random places) seen by the MRS1104 alone, as the urban HIL
//! scenarios mount it (±50°, one revolution of 80 ms in the cloud), driven at 2–9 m/s;
//! its obstacles are labelled the same way (car, pedestrian, cyclist; pole, wall, kerb and
//! clusters on nothing are *other*; with `furniture` so are posts, bins and trees).
//!
//! The worlds are drawn from seeds [`SEED_BASE`]`..` and [`URBAN_SEED_BASE`]`..`: none is a
//! committed scenario (those use the fixed scenes of `tools::sim::scenes` with seed 2026),
//! so the committed scenarios stay tests the networks never saw. Every world is one split
//! group.

use anyhow::Result;

use super::data::Sample;
use crate::perception::detect::{DetectConfig, Detector, DetectorStorage};
use crate::point::Point;
use crate::tools::sim::lidar::{beam, LMS_MAX_MM, LMS_PERIOD_US, LMS_VALUES};
use crate::tools::sim::world::{Class, Ditch, Ground, Material, Motion, Object, Shape, World};
use crate::tools::sim::{Mount, Pose, Rng};

/// First seed of the training worlds (the committed scenarios use 2026).
pub const SEED_BASE: u64 = 910_000;
/// Worlds generated for training.
pub const WORLDS: u64 = 24;
/// First seed of the urban training streets.
pub const URBAN_SEED_BASE: u64 = 930_000;
/// Urban streets generated for training by default (`train --urban-sim-worlds`).
pub const URBAN_WORLDS: u64 = 24;
/// Total draw weight of the urban simulator clusters relative to one real data set
/// (`train --sim-share`): alike. A third keeps the pooled real held-out figure but brings
/// back false brakes in four HIL fault scenes and recognises fewer of their objects
/// (README, *The MRS1104 in the urban network*).
pub const URBAN_SIM_SHARE: f32 = 1.0;
/// Source name of the simulator's samples.
pub const SOURCE: &str = "sim";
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

fn pose_at(t_us: i64, speed_mps: f32) -> Pose {
    Pose {
        x: speed_mps * t_us as f32 * 1e-6,
        y: 0.0,
        yaw: 0.0,
    }
}

/// The scanners of one drive: an optional LMS2xx pushbroom, the MRS1104 and the azimuths it
/// sends (degrees, sensor frame), the vehicle's speed (m/s).
struct Rig {
    pushbroom: Option<Mount>,
    mrs: Mount,
    mrs_half_fov_deg: f32,
    speed_mps: f32,
}

/// The points the replay's accumulator would hold at `t_us` (vehicle frame).
fn cloud(world: &World, t_us: i64, rig: &Rig, rng: &mut Rng, out: &mut Vec<Point>) {
    out.clear();
    let pose_at = |t_us: i64| pose_at(t_us, rig.speed_mps);
    let now = pose_at(t_us);
    // Pushbroom scans of the last 1.5 s.
    if let Some(pushbroom) = &rig.pushbroom {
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
    }
    // One MRS1104 revolution: the four layers of the last 80 ms.
    for (k, &el) in MRS_LAYERS_DEG.iter().enumerate() {
        let t = t_us - (MRS_LAYERS_DEG.len() - 1 - k) as i64 * MRS_LAYER_US;
        let pose = pose_at(t.max(0));
        let steps = (2.0 * rig.mrs_half_fov_deg / 0.25).round() as usize;
        for i in 0..=steps {
            let az = -rig.mrs_half_fov_deg + 0.25 * i as f32;
            out.extend(point_of(
                world,
                &pose,
                &rig.mrs,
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

/// The replay's detector (ROI 0–25 m × ±6 m, the default configuration).
fn replay_detector(storage: &mut DetectorStorage) -> Result<Detector<'_>> {
    let cfg = DetectConfig {
        roi: crate::config::Roi {
            x_min: 0.0,
            x_max: 25.0,
            y_min: -6.0,
            y_max: 6.0,
            z_min: -3.2,
            z_max: 3.2,
        },
        // The raw face values: the training applies `TrainConfig::face_min_length_m`.
        face_min_length_m: 0.0,
        ..DetectConfig::default()
    };
    Detector::new(cfg, storage.buffers())
        .map_err(|e| anyhow::anyhow!("detector configuration: {e}"))
}

/// Drive `rig` through `world` and push the detector's kept obstacles of every cycle from
/// `t0_us` to `t1_us` (every 0.4 s), labelled from the truth box their centre lies in
/// (grown by 0.5 m; the first in the world's object order), else `background`, in split
/// group `group`.
#[allow(clippy::too_many_arguments)]
fn drive(
    det: &mut Detector<'_>,
    world: &World,
    rig: &Rig,
    (t0_us, t1_us): (i64, i64),
    group: &str,
    rng: &mut Rng,
    points: &mut Vec<Point>,
    out: &mut Vec<Sample>,
) {
    let mut t_us = t0_us;
    while t_us <= t1_us {
        cloud(world, t_us, rig, rng, points);
        det.process(points);
        let now = pose_at(t_us, rig.speed_mps);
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
                group: group.to_string(),
                source: SOURCE,
                from_detector: true,
                augmented: false,
            });
        }
        t_us += 400_000;
    }
}

/// The MRS1104 at the committed scenarios' mount (x 3.3 m, height 1.0 m, pitch 3°), height
/// and pitch jittered by ±0.15 m and ±1.5°.
fn jittered_mrs(rng: &mut Rng) -> Mount {
    Mount {
        x: 3.3,
        y: 0.0,
        z: 1.0 + uniform(rng, -0.15, 0.15),
        roll: 0.0,
        pitch: 3.0 + uniform(rng, -1.5, 1.5),
        yaw: 0.0,
    }
}

/// The detector's kept obstacles on [`WORLDS`] random off-road worlds, labelled from the
/// simulator's truth (see the module documentation), as samples of source [`SOURCE`].
///
/// # Errors
/// A detector configuration the budget refuses.
pub fn offroad_clusters(out: &mut Vec<Sample>) -> Result<()> {
    let mut storage = DetectorStorage::new();
    let mut det = replay_detector(&mut storage)?;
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
        let rig = Rig {
            pushbroom: Some(pushbroom),
            mrs: jittered_mrs(&mut rng),
            mrs_half_fov_deg: 30.0,
            speed_mps: SPEED_MPS,
        };
        // Cycles every 0.4 s from 1.6 s (a full pushbroom history) to 6 s.
        drive(
            &mut det,
            &world,
            &rig,
            (1_600_000, 6_000_000),
            &format!("sim/{seed}"),
            &mut rng,
            &mut points,
            out,
        );
    }
    Ok(())
}

/// Height (m) and radius of a pedestrian of the random streets: cylinders 1.5–1.95 m tall,
/// 0.2–0.35 m in radius (children to tall adults with a bag).
fn pedestrian_shape(rng: &mut Rng) -> Shape {
    Shape::Cylinder {
        radius: uniform(rng, 0.2, 0.35),
        height: uniform(rng, 1.5, 1.95),
    }
}

/// A motion at (`vx`, `vy`) m/s for the whole drive.
fn steady(vx: f32, vy: f32) -> Option<Motion> {
    Some(Motion {
        vx,
        vy,
        t_start_us: 0,
        t_stop_us: 60_000_000,
    })
}

/// One random street of seed `seed`: a straight road 5.5–9 m wide between kerbs, with 1–5
/// parked cars beside the kerbs (3.6–5.2 × 1.6–2.0 × 1.35–1.9 m, heading within ±0.15 rad,
/// one in four angle-parked at 0.6–1.6 rad), up to two cars in the road (standing, driving
/// ahead or oncoming at up to 8 m/s, or crossing), 1–4 pedestrians (standing on the
/// pavement, walking along it or crossing the road), up to two cyclists riding along
/// either side, up to three poles, with `furniture` one to four pieces of street furniture
/// (posts, bins, trees; measured, not deployed: README), and a wall or fence beside either
/// pavement. Objects lie 5–40 m ahead; the vehicle starts at the origin.
pub fn random_street(seed: u64, furniture: bool) -> World {
    let mut rng = Rng::new(seed, 13);
    let rng = &mut rng;
    let half = uniform(rng, 2.75, 4.5);
    let count =
        |rng: &mut Rng, lo: u32, hi: u32| lo + (rng.next_u64() % u64::from(hi - lo + 1)) as u32;
    let side = |rng: &mut Rng| if rng.uniform() < 0.5 { -1.0f32 } else { 1.0 };
    let mut objects: Vec<Object> = Vec::new();
    let free = |objects: &[Object], x: f32, y: f32, clearance: f32| {
        objects.iter().all(|o| (o.x - x).hypot(o.y - y) > clearance)
    };
    let boxed = |class, material, x, y, (length, width, height, yaw), motion| Object {
        class,
        material,
        shape: Shape::Box {
            length,
            width,
            height,
            yaw,
        },
        x,
        y,
        porosity: 0.0,
        motion,
    };
    let car = |x, y, size, motion| boxed(Class::Car, Material::CarPaint, x, y, size, motion);
    let car_size = |rng: &mut Rng| {
        (
            uniform(rng, 3.6, 5.2),
            uniform(rng, 1.6, 2.0),
            uniform(rng, 1.35, 1.9),
        )
    };
    // Parked cars beside either kerb.
    for _ in 0..count(rng, 1, 5) {
        let (l, w, h) = car_size(rng);
        let s = side(rng);
        let angled = rng.uniform() < 0.25;
        let yaw = if angled {
            s * uniform(rng, 0.6, 1.6)
        } else {
            uniform(rng, -0.15, 0.15)
        };
        let reach = if angled { 0.5 * l } else { 0.5 * w };
        for _ in 0..20 {
            let (x, y) = (uniform(rng, 6.0, 40.0), s * (half + 0.3 + reach));
            if free(&objects, x, y, 0.6 * l + 2.0) {
                objects.push(car(x, y, (l, w, h, yaw), None));
                break;
            }
        }
    }
    // Cars in the road: standing, driving along it or crossing it.
    for _ in 0..count(rng, 0, 2) {
        let (l, w, h) = car_size(rng);
        let kind = rng.uniform();
        let (yaw, motion) = if kind < 0.25 {
            let v = uniform(rng, 2.0, 8.0) * side(rng);
            (core::f32::consts::FRAC_PI_2, steady(0.0, v))
        } else if kind < 0.75 {
            (
                uniform(rng, -0.1, 0.1),
                steady(uniform(rng, -8.0, 8.0), 0.0),
            )
        } else {
            (uniform(rng, -0.3, 0.3), None)
        };
        let (x, y) = (uniform(rng, 10.0, 40.0), uniform(rng, -0.6, 0.6) * half);
        if free(&objects, x, y, 0.6 * l + 2.0) {
            objects.push(car(x, y, (l, w, h, yaw), motion));
        }
    }
    // Pedestrians: standing or walking on a pavement, or crossing.
    for _ in 0..count(rng, 1, 4) {
        let s = side(rng);
        let kind = rng.uniform();
        let (y, motion) = if kind < 0.35 {
            (s * (half + uniform(rng, 0.5, 2.5)), None)
        } else if kind < 0.7 {
            (
                s * (half + uniform(rng, 0.5, 2.5)),
                steady(uniform(rng, -1.6, 1.6), 0.0),
            )
        } else {
            let start = uniform(rng, 0.0, 3.0e6) as i64;
            (
                s * (half + uniform(rng, 0.3, 1.0)),
                Some(Motion {
                    vx: 0.0,
                    vy: -s * uniform(rng, 0.8, 1.7),
                    t_start_us: start,
                    t_stop_us: start + uniform(rng, 2.0e6, 6.0e6) as i64,
                }),
            )
        };
        let x = uniform(rng, 6.0, 38.0);
        if free(&objects, x, y, 1.2) {
            objects.push(Object {
                class: Class::Pedestrian,
                material: Material::Cloth,
                shape: pedestrian_shape(rng),
                x,
                y,
                porosity: 0.0,
                motion,
            });
        }
    }
    // Cyclists riding along either side of the road.
    for _ in 0..count(rng, 0, 2) {
        let s = side(rng);
        let (x, y) = (
            uniform(rng, 6.0, 35.0),
            s * (half + uniform(rng, -1.2, 1.8)),
        );
        let v = uniform(rng, 2.0, 6.0) * if rng.uniform() < 0.7 { 1.0 } else { -1.0 };
        if free(&objects, x, y, 2.0) {
            let size = (
                uniform(rng, 1.6, 1.9),
                uniform(rng, 0.5, 0.7),
                uniform(rng, 1.5, 1.85),
                uniform(rng, -0.1, 0.1),
            );
            objects.push(boxed(
                Class::Cyclist,
                Material::Cloth,
                x,
                y,
                size,
                steady(v, 0.0),
            ));
        }
    }
    // Poles at the pavements' edges.
    for _ in 0..count(rng, 0, 3) {
        let (x, y) = (
            uniform(rng, 6.0, 40.0),
            side(rng) * (half + uniform(rng, 0.4, 1.0)),
        );
        if free(&objects, x, y, 1.0) {
            objects.push(Object {
                class: Class::Pole,
                material: Material::Metal,
                shape: Shape::Cylinder {
                    radius: uniform(rng, 0.04, 0.15),
                    height: uniform(rng, 1.0, 6.0),
                },
                x,
                y,
                porosity: 0.0,
                motion: None,
            });
        }
    }
    // Street furniture, *other* of a road user's size: bollards and posts (0.1–0.5 m
    // across, 0.5–2.2 m tall), bins and cabinets (0.4–1.2 m, 0.7–1.6 m tall) and street
    // trees (trunks 0.2–0.6 m across, 3–8 m tall) on the pavements.
    for _ in 0..if furniture { count(rng, 1, 4) } else { 0 } {
        let (x, y) = (
            uniform(rng, 6.0, 40.0),
            side(rng) * (half + uniform(rng, 0.3, 3.0)),
        );
        if !free(&objects, x, y, 1.0) {
            continue;
        }
        let kind = rng.uniform();
        let (class, material, shape) = if kind < 0.4 {
            (
                Class::Pole,
                Material::Metal,
                Shape::Cylinder {
                    radius: uniform(rng, 0.05, 0.25),
                    height: uniform(rng, 0.5, 2.2),
                },
            )
        } else if kind < 0.7 {
            (
                Class::Wall,
                Material::Concrete,
                Shape::Box {
                    length: uniform(rng, 0.4, 1.2),
                    width: uniform(rng, 0.4, 0.8),
                    height: uniform(rng, 0.7, 1.6),
                    yaw: uniform(rng, -0.3, 0.3),
                },
            )
        } else {
            (
                Class::Trunk,
                Material::Bark,
                Shape::Cylinder {
                    radius: uniform(rng, 0.1, 0.3),
                    height: uniform(rng, 3.0, 8.0),
                },
            )
        };
        objects.push(Object {
            class,
            material,
            shape,
            x,
            y,
            porosity: 0.0,
            motion: None,
        });
    }
    // A wall or fence beside either pavement.
    if rng.uniform() < 0.7 {
        let len = uniform(rng, 8.0, 40.0);
        let size = (len, uniform(rng, 0.15, 0.4), uniform(rng, 0.8, 3.0), 0.0);
        let (x, y) = (
            uniform(rng, 8.0, 40.0),
            side(rng) * (half + uniform(rng, 2.5, 5.0)),
        );
        objects.push(boxed(Class::Wall, Material::Concrete, x, y, size, None));
    }
    // Kerbs last: a cluster on a car beside the kerb is the car's.
    for s in [-1.0f32, 1.0] {
        let size = (90.0, 0.2, uniform(rng, 0.1, 0.15), 0.0);
        objects.push(boxed(
            Class::Kerb,
            Material::Concrete,
            40.0,
            s * (half + 0.1),
            size,
            None,
        ));
    }
    World {
        ground: Ground {
            slope_x: uniform(rng, -0.02, 0.02),
            ditch: None,
            road: Material::Asphalt,
            verge: Material::Concrete,
            road_half_width: half,
        },
        objects,
    }
}

/// The detector's kept obstacles on `worlds` random streets ([`random_street`]) seen by the
/// MRS1104 alone at the urban scenarios' mount (jittered), ±50°, driven at 2–9 m/s for
/// 6 s, labelled from the simulator's truth, as samples of source [`SOURCE`].
///
/// # Errors
/// A detector configuration the budget refuses.
pub fn urban_clusters(worlds: u64, furniture: bool, out: &mut Vec<Sample>) -> Result<()> {
    let mut storage = DetectorStorage::new();
    let mut det = replay_detector(&mut storage)?;
    let mut points = Vec::new();
    for w in 0..worlds {
        let seed = URBAN_SEED_BASE + w;
        let world = random_street(seed, furniture);
        let mut rng = Rng::new(seed, 11);
        let rig = Rig {
            pushbroom: None,
            mrs: jittered_mrs(&mut rng),
            mrs_half_fov_deg: 50.0,
            speed_mps: uniform(&mut rng, 2.0, 9.0),
        };
        drive(
            &mut det,
            &world,
            &rig,
            (200_000, 6_000_000),
            &format!("sim/{seed}"),
            &mut rng,
            &mut points,
            out,
        );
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

    #[test]
    fn random_streets_hold_the_urban_classes_and_none_is_a_committed_scene() {
        let mut seen = [0usize; 4];
        for w in 0..URBAN_WORLDS {
            let world = random_street(URBAN_SEED_BASE + w, true);
            assert_eq!(
                world,
                random_street(URBAN_SEED_BASE + w, true),
                "deterministic"
            );
            for o in &world.objects {
                match o.class {
                    Class::Car => seen[0] += 1,
                    Class::Pedestrian => seen[1] += 1,
                    Class::Cyclist => seen[2] += 1,
                    Class::Pole | Class::Wall | Class::Trunk => seen[3] += 1,
                    Class::Kerb => {}
                    other => panic!("unexpected class {other:?}"),
                }
            }
        }
        assert!(seen.iter().all(|&n| n >= 10), "{seen:?}");
        for name in ["urban-stop", "urban-static"] {
            let committed = crate::tools::sim::scenes::by_name(name).unwrap();
            assert!(
                (0..URBAN_WORLDS).all(|w| random_street(URBAN_SEED_BASE + w, false) != committed)
            );
        }
    }
}
