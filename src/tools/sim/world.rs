//! The simulated world: ground, objects, materials, motion, ground truth and the ray caster.
//!
//! World frame: x east along the road, y north, z up, metres; the vehicle starts at the
//! origin heading +x. The ground is `z = slope_x · x + ditch(x)` (a ditch is a cosine dip
//! across the whole width between two x values). Objects are boxes, vertical cylinders or
//! ellipsoids standing on the ground, or water surfaces lying on it. A *porous* object (a
//! shrub) lets a beam through with probability `porosity` and is hit otherwise; water
//! returns nothing to a laser (or, rarely, an invalid echo) and shows the sky to a camera.

use super::Rng;
use crate::wire::can::messages::ObjectClass;

/// What a surface is made of: how bright it is to a laser and what colour to a camera.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Material {
    /// Road surface.
    Asphalt,
    /// Concrete (kerbs, walls).
    Concrete,
    /// Bare earth.
    Dirt,
    /// Grass.
    Grass,
    /// Painted car body.
    CarPaint,
    /// Clothing.
    Cloth,
    /// Metal (poles, bicycles).
    Metal,
    /// Stone.
    Rock,
    /// Tree bark.
    Bark,
    /// Leaves of a shrub.
    Foliage,
    /// Open water.
    Water,
}

impl Material {
    /// Diffuse laser reflectivity, 0–1.
    pub fn reflectivity(self) -> f32 {
        match self {
            Material::Asphalt => 0.12,
            Material::Concrete => 0.45,
            Material::Dirt => 0.25,
            Material::Grass => 0.35,
            Material::CarPaint => 0.55,
            Material::Cloth => 0.30,
            Material::Metal => 0.80,
            Material::Rock => 0.40,
            Material::Bark => 0.20,
            Material::Foliage => 0.50,
            Material::Water => 0.02,
        }
    }

    /// Base colour (sRGB) under daylight.
    pub fn rgb(self) -> [u8; 3] {
        match self {
            Material::Asphalt => [70, 70, 75],
            Material::Concrete => [170, 170, 165],
            Material::Dirt => [125, 95, 65],
            Material::Grass => [80, 130, 55],
            Material::CarPaint => [170, 30, 35],
            Material::Cloth => [40, 60, 140],
            Material::Metal => [150, 155, 160],
            Material::Rock => [120, 115, 110],
            Material::Bark => [90, 60, 35],
            Material::Foliage => [45, 105, 35],
            // Water mirrors the sky: low saturation, high value (paper 001 Fig. 3).
            Material::Water => [200, 205, 215],
        }
    }
}

/// Ground-truth class of an object.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Class {
    /// Passenger car.
    Car,
    /// Pedestrian.
    Pedestrian,
    /// Cyclist with bicycle.
    Cyclist,
    /// Pole, post.
    Pole,
    /// Wall, fence.
    Wall,
    /// Kerb stone along the road.
    Kerb,
    /// Rock.
    Rock,
    /// Tree trunk (standing or fallen).
    Trunk,
    /// Shrub.
    Shrub,
    /// Water (puddle, ford).
    Water,
}

impl Class {
    /// Lower-case name used in the ground-truth files.
    pub fn name(self) -> &'static str {
        match self {
            Class::Car => "car",
            Class::Pedestrian => "pedestrian",
            Class::Cyclist => "cyclist",
            Class::Pole => "pole",
            Class::Wall => "wall",
            Class::Kerb => "kerb",
            Class::Rock => "rock",
            Class::Trunk => "trunk",
            Class::Shrub => "shrub",
            Class::Water => "water",
        }
    }

    /// The class code of the DBC's `Obj_Class` / `Brk_Class` value table.
    pub fn can_code(self) -> ObjectClass {
        match self {
            Class::Car => ObjectClass::Car,
            Class::Pedestrian => ObjectClass::Pedestrian,
            Class::Cyclist => ObjectClass::Cyclist,
            Class::Pole | Class::Wall | Class::Kerb => ObjectClass::Other,
            Class::Rock => ObjectClass::Rock,
            Class::Trunk => ObjectClass::Trunk,
            Class::Shrub => ObjectClass::Shrub,
            Class::Water => ObjectClass::Water,
        }
    }

    /// Whether the vehicle may drive over it (kerbs are mounted at low speed, not obstacles).
    pub fn is_obstacle(self) -> bool {
        !matches!(self, Class::Kerb)
    }
}

/// Geometry of an object; positions are of its centre at time 0, heights above the ground.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    /// Oriented box standing on the ground.
    Box {
        /// Length along `yaw` (m).
        length: f32,
        /// Width (m).
        width: f32,
        /// Height (m).
        height: f32,
        /// Heading (rad).
        yaw: f32,
    },
    /// Vertical cylinder standing on the ground.
    Cylinder {
        /// Radius (m).
        radius: f32,
        /// Height (m).
        height: f32,
    },
    /// Horizontal cylinder lying on the ground (a fallen trunk) along `yaw`.
    Log {
        /// Radius (m).
        radius: f32,
        /// Length (m).
        length: f32,
        /// Heading of the axis (rad).
        yaw: f32,
    },
    /// Ellipsoid resting on the ground (rocks, shrubs).
    Ellipsoid {
        /// Semi-axis along x (m).
        rx: f32,
        /// Semi-axis along y (m).
        ry: f32,
        /// Semi-axis along z (m).
        rz: f32,
    },
    /// A flat surface lying on the ground (water), axis-aligned rectangle.
    Surface {
        /// Extent along x (m).
        length: f32,
        /// Extent along y (m).
        width: f32,
    },
}

/// Straight-line motion from `t_start_us` to `t_stop_us` (still before and after).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Motion {
    /// Velocity along x (m/s).
    pub vx: f32,
    /// Velocity along y (m/s).
    pub vy: f32,
    /// Start of the motion (µs).
    pub t_start_us: i64,
    /// End of the motion (µs).
    pub t_stop_us: i64,
}

/// One object of the scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Object {
    /// Ground-truth class.
    pub class: Class,
    /// Surface material.
    pub material: Material,
    /// Geometry.
    pub shape: Shape,
    /// Centre x at time 0 (m).
    pub x: f32,
    /// Centre y at time 0 (m).
    pub y: f32,
    /// Probability that a beam passes through (0 solid; shrubs 0.3–0.7).
    pub porosity: f32,
    /// Motion, if it moves.
    pub motion: Option<Motion>,
}

/// A ground-truth box at one instant (world frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthBox {
    /// Index of the object in the scene.
    pub id: usize,
    /// Class.
    pub class: Class,
    /// Centre x, y (m) and bottom z (m).
    pub x: f32,
    /// Centre y (m).
    pub y: f32,
    /// Ground height under it (m).
    pub z: f32,
    /// Length (m).
    pub length: f32,
    /// Width (m).
    pub width: f32,
    /// Height (m).
    pub height: f32,
    /// Heading (rad).
    pub yaw: f32,
}

impl Object {
    /// Centre at time `t_us`.
    pub fn position(&self, t_us: i64) -> (f32, f32) {
        match self.motion {
            None => (self.x, self.y),
            Some(m) => {
                let t = t_us.clamp(m.t_start_us, m.t_stop_us.max(m.t_start_us)) - m.t_start_us;
                let s = t as f32 * 1e-6;
                (self.x + m.vx * s, self.y + m.vy * s)
            }
        }
    }

    /// Its box: (length, width, height, yaw).
    pub fn extent(&self) -> (f32, f32, f32, f32) {
        match self.shape {
            Shape::Box {
                length,
                width,
                height,
                yaw,
            } => (length, width, height, yaw),
            Shape::Cylinder { radius, height } => (2.0 * radius, 2.0 * radius, height, 0.0),
            Shape::Log {
                radius,
                length,
                yaw,
            } => (length, 2.0 * radius, 2.0 * radius, yaw),
            Shape::Ellipsoid { rx, ry, rz } => (2.0 * rx, 2.0 * ry, 2.0 * rz, 0.0),
            Shape::Surface { length, width } => (length, width, 0.0, 0.0),
        }
    }
}

/// A cosine-shaped ditch across the whole width.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ditch {
    /// Start x (m).
    pub x0: f32,
    /// End x (m).
    pub x1: f32,
    /// Depth at the middle (m).
    pub depth: f32,
}

/// The terrain and its surface material.
#[derive(Debug, Clone, PartialEq)]
pub struct Ground {
    /// Rise per metre along x.
    pub slope_x: f32,
    /// Optional ditch.
    pub ditch: Option<Ditch>,
    /// Surface material of the driving area (|y| < `road_half_width`).
    pub road: Material,
    /// Surface material beside it.
    pub verge: Material,
    /// Half width of the driving area (m).
    pub road_half_width: f32,
}

impl Ground {
    /// Ground height at (x, y).
    pub fn height(&self, x: f32, _y: f32) -> f32 {
        let mut z = self.slope_x * x;
        if let Some(d) = self.ditch {
            if x > d.x0 && x < d.x1 {
                let u = (x - d.x0) / (d.x1 - d.x0);
                z -= d.depth * 0.5 * (1.0 - (core::f32::consts::TAU * u).cos());
            }
        }
        z
    }

    /// Surface material at (x, y).
    pub fn material(&self, _x: f32, y: f32) -> Material {
        if y.abs() < self.road_half_width {
            self.road
        } else {
            self.verge
        }
    }
}

/// What a ray hit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Distance along the (unit) ray (m).
    pub range: f32,
    /// Material hit.
    pub material: Material,
    /// Index of the object hit, `None` for the ground.
    pub object: Option<usize>,
    /// Surface normal's z component (for shading).
    pub normal_z: f32,
}

/// A scene: terrain and objects.
#[derive(Debug, Clone, PartialEq)]
pub struct World {
    /// Terrain.
    pub ground: Ground,
    /// Objects.
    pub objects: Vec<Object>,
}

fn slab(o: f32, d: f32, lo: f32, hi: f32, tmin: &mut f32, tmax: &mut f32) -> bool {
    if d.abs() < 1e-9 {
        return o >= lo && o <= hi;
    }
    let (mut a, mut b) = ((lo - o) / d, (hi - o) / d);
    if a > b {
        core::mem::swap(&mut a, &mut b);
    }
    *tmin = tmin.max(a);
    *tmax = tmax.min(b);
    *tmin <= *tmax
}

impl World {
    /// Ground-truth boxes of every object at `t_us`.
    pub fn truth(&self, t_us: i64) -> Vec<TruthBox> {
        self.objects
            .iter()
            .enumerate()
            .map(|(id, o)| {
                let (x, y) = o.position(t_us);
                let (length, width, height, yaw) = o.extent();
                TruthBox {
                    id,
                    class: o.class,
                    x,
                    y,
                    z: self.ground.height(x, y),
                    length,
                    width,
                    height,
                    yaw,
                }
            })
            .collect()
    }

    /// Entry distance of the ray into object `i` at `t_us` (and the normal's z there).
    fn intersect(&self, i: usize, o: [f32; 3], d: [f32; 3], t_us: i64) -> Option<(f32, f32)> {
        let ob = self.objects.get(i)?;
        let (cx, cy) = ob.position(t_us);
        let gz = self.ground.height(cx, cy);
        let p = [o[0] - cx, o[1] - cy, o[2] - gz];
        match ob.shape {
            Shape::Box {
                length,
                width,
                height,
                yaw,
            } => {
                let (s, c) = yaw.sin_cos();
                let lp = [c * p[0] + s * p[1], -s * p[0] + c * p[1], p[2]];
                let ld = [c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]];
                let (mut t0, mut t1) = (0.0f32, f32::INFINITY);
                let ok = slab(lp[0], ld[0], -length / 2.0, length / 2.0, &mut t0, &mut t1)
                    && slab(lp[1], ld[1], -width / 2.0, width / 2.0, &mut t0, &mut t1)
                    && slab(lp[2], ld[2], 0.0, height, &mut t0, &mut t1);
                let top = (lp[2] + t0 * ld[2] - height).abs() < 1e-3;
                (ok && t0 > 1e-3).then_some((t0, if top { 1.0 } else { 0.0 }))
            }
            Shape::Cylinder { radius, height } => {
                let a = d[0] * d[0] + d[1] * d[1];
                if a < 1e-12 {
                    return None;
                }
                let b = 2.0 * (p[0] * d[0] + p[1] * d[1]);
                let c = p[0] * p[0] + p[1] * p[1] - radius * radius;
                let disc = b * b - 4.0 * a * c;
                if disc < 0.0 {
                    return None;
                }
                let t = (-b - disc.sqrt()) / (2.0 * a);
                let z = p[2] + t * d[2];
                (t > 1e-3 && (0.0..=height).contains(&z)).then_some((t, 0.0))
            }
            Shape::Log {
                radius,
                length,
                yaw,
            } => {
                // Axis along yaw at height radius: a cylinder in (across, z).
                let (s, c) = yaw.sin_cos();
                let lp = [c * p[0] + s * p[1], -s * p[0] + c * p[1], p[2] - radius];
                let ld = [c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]];
                let a = ld[1] * ld[1] + ld[2] * ld[2];
                if a < 1e-12 {
                    return None;
                }
                let b = 2.0 * (lp[1] * ld[1] + lp[2] * ld[2]);
                let cc = lp[1] * lp[1] + lp[2] * lp[2] - radius * radius;
                let disc = b * b - 4.0 * a * cc;
                if disc < 0.0 {
                    return None;
                }
                let t = (-b - disc.sqrt()) / (2.0 * a);
                let along = lp[0] + t * ld[0];
                let nz = (lp[2] + t * ld[2]) / radius;
                (t > 1e-3 && along.abs() <= length / 2.0).then_some((t, nz))
            }
            Shape::Ellipsoid { rx, ry, rz } => {
                let q = [p[0] / rx, p[1] / ry, (p[2] - rz) / rz];
                let e = [d[0] / rx, d[1] / ry, d[2] / rz];
                let a = e[0] * e[0] + e[1] * e[1] + e[2] * e[2];
                let b = 2.0 * (q[0] * e[0] + q[1] * e[1] + q[2] * e[2]);
                let c = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] - 1.0;
                let disc = b * b - 4.0 * a * c;
                if disc < 0.0 {
                    return None;
                }
                let t = (-b - disc.sqrt()) / (2.0 * a);
                let nz = q[2] + t * e[2];
                (t > 1e-3).then_some((t, nz))
            }
            Shape::Surface { length, width } => {
                if d[2].abs() < 1e-9 {
                    return None;
                }
                let t = (0.01 - p[2]) / d[2];
                let x = p[0] + t * d[0];
                let y = p[1] + t * d[1];
                (t > 1e-3 && x.abs() <= length / 2.0 && y.abs() <= width / 2.0).then_some((t, 1.0))
            }
        }
    }

    /// Distance along the ray to the ground, marching then bisecting (`None` beyond `max`).
    fn ground_hit(&self, o: [f32; 3], d: [f32; 3], max: f32) -> Option<f32> {
        let above = |t: f32| o[2] + t * d[2] - self.ground.height(o[0] + t * d[0], o[1] + t * d[1]);
        if above(0.0) <= 0.0 {
            return None;
        }
        let mut t = 0.0f32;
        loop {
            let step = 0.05 + 0.02 * t;
            let next = t + step;
            if next > max {
                return None;
            }
            if above(next) <= 0.0 {
                let (mut lo, mut hi) = (t, next);
                for _ in 0..12 {
                    let mid = 0.5 * (lo + hi);
                    if above(mid) > 0.0 {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                return Some(hi);
            }
            t = next;
        }
    }

    /// The first surface a unit ray from `o` along `d` meets within `max` m at `t_us`.
    /// Porous objects are passed with their porosity (drawn from `rng`).
    pub fn cast(
        &self,
        o: [f32; 3],
        d: [f32; 3],
        t_us: i64,
        max: f32,
        rng: &mut Rng,
    ) -> Option<Hit> {
        let mut best: Option<Hit> = self.ground_hit(o, d, max).map(|t| {
            let (x, y) = (o[0] + t * d[0], o[1] + t * d[1]);
            Hit {
                range: t,
                material: self.ground.material(x, y),
                object: None,
                normal_z: 1.0,
            }
        });
        // Nearest first, so a porous object in front is decided before the ones behind.
        let mut hits: [(f32, f32, usize); 64] = [(0.0, 0.0, 0); 64];
        let mut n = 0;
        for i in 0..self.objects.len() {
            if let Some((t, nz)) = self.intersect(i, o, d, t_us) {
                if t < best.map_or(max, |b| b.range) && n < hits.len() {
                    hits[n] = (t, nz, i);
                    n += 1;
                }
            }
        }
        let hits = &mut hits[..n];
        hits.sort_by(|a, b| a.0.total_cmp(&b.0));
        for &(t, nz, i) in hits.iter() {
            let ob = &self.objects[i];
            if ob.porosity > 0.0 && rng.uniform() < ob.porosity {
                continue;
            }
            best = Some(Hit {
                range: t,
                material: ob.material,
                object: Some(i),
                normal_z: nz,
            });
            break;
        }
        best
    }

    /// Traversable lattice around the route: `rows` × `cols` cells of `cell` m starting at
    /// (`x0`, `y0`); `'.'` traversable, `'#'` blocked by an obstacle at time 0, `'~'` water,
    /// `'v'` a ditch deeper than 0.3 m. One string per row, +y first.
    pub fn traversable(
        &self,
        x0: f32,
        y0: f32,
        cell: f32,
        cols: usize,
        rows: usize,
    ) -> Vec<String> {
        let mut out = Vec::with_capacity(rows);
        for r in (0..rows).rev() {
            let mut line = String::with_capacity(cols);
            for c in 0..cols {
                let x = x0 + (c as f32 + 0.5) * cell;
                let y = y0 + (r as f32 + 0.5) * cell;
                let mut ch = '.';
                if let Some(d) = self.ground.ditch {
                    if x > d.x0
                        && x < d.x1
                        && self.ground.height(x, y) < self.ground.slope_x * x - 0.3
                    {
                        ch = 'v';
                    }
                }
                for o in &self.objects {
                    if o.motion.is_some() || !o.class.is_obstacle() {
                        continue;
                    }
                    let (l, w, _, yaw) = o.extent();
                    let (s, cs) = yaw.sin_cos();
                    let (dx, dy) = (x - o.x, y - o.y);
                    let (u, v) = (cs * dx + s * dy, -s * dx + cs * dy);
                    if u.abs() <= l / 2.0 + cell / 2.0 && v.abs() <= w / 2.0 + cell / 2.0 {
                        ch = if o.class == Class::Water { '~' } else { '#' };
                    }
                }
                line.push(ch);
            }
            out.push(line);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flat() -> Ground {
        Ground {
            slope_x: 0.0,
            ditch: None,
            road: Material::Asphalt,
            verge: Material::Grass,
            road_half_width: 3.0,
        }
    }

    fn world(objects: Vec<Object>) -> World {
        World {
            ground: flat(),
            objects,
        }
    }

    fn obj(class: Class, shape: Shape, x: f32, porosity: f32) -> Object {
        Object {
            class,
            material: Material::Rock,
            shape,
            x,
            y: 0.0,
            porosity,
            motion: None,
        }
    }

    #[test]
    fn ground_hit_of_a_tilted_beam_is_at_h_over_sin() {
        let w = world(vec![]);
        let d = [30f32.to_radians().cos(), 0.0, -30f32.to_radians().sin()];
        let h = w
            .cast([0.0, 0.0, 1.5], d, 0, 40.0, &mut Rng::new(1, 0))
            .unwrap();
        assert!((h.range - 3.0).abs() < 1e-3, "{}", h.range);
        assert_eq!(h.material, Material::Asphalt);
    }

    #[test]
    fn every_shape_is_hit_at_its_front_face() {
        let shapes = [
            Shape::Box {
                length: 2.0,
                width: 2.0,
                height: 2.0,
                yaw: 0.0,
            },
            Shape::Cylinder {
                radius: 1.0,
                height: 2.0,
            },
            Shape::Ellipsoid {
                rx: 1.0,
                ry: 1.0,
                rz: 1.0,
            },
            Shape::Log {
                radius: 1.0,
                length: 4.0,
                yaw: core::f32::consts::FRAC_PI_2,
            },
        ];
        for s in shapes {
            let w = world(vec![obj(Class::Rock, s, 10.0, 0.0)]);
            let h = w
                .cast(
                    [0.0, 0.0, 1.0],
                    [1.0, 0.0, 0.0],
                    0,
                    40.0,
                    &mut Rng::new(1, 0),
                )
                .unwrap();
            assert!((h.range - 9.0).abs() < 1e-3, "{s:?}: {}", h.range);
            assert_eq!(h.object, Some(0));
        }
    }

    #[test]
    fn a_porous_shrub_lets_its_share_of_beams_through() {
        let shrub = obj(
            Class::Shrub,
            Shape::Ellipsoid {
                rx: 1.0,
                ry: 1.0,
                rz: 1.0,
            },
            10.0,
            0.4,
        );
        let wall = obj(
            Class::Wall,
            Shape::Box {
                length: 0.2,
                width: 10.0,
                height: 3.0,
                yaw: 0.0,
            },
            20.0,
            0.0,
        );
        let w = world(vec![shrub, wall]);
        let mut rng = Rng::new(3, 0);
        let through = (0..2000)
            .filter(|_| {
                w.cast([0.0, 0.0, 1.0], [1.0, 0.0, 0.0], 0, 40.0, &mut rng)
                    .unwrap()
                    .object
                    == Some(1)
            })
            .count();
        assert!((700..900).contains(&through), "{through} of 2000");
    }

    #[test]
    fn moving_objects_follow_their_motion_and_stop() {
        let mut o = obj(
            Class::Pedestrian,
            Shape::Cylinder {
                radius: 0.3,
                height: 1.8,
            },
            10.0,
            0.0,
        );
        o.motion = Some(Motion {
            vx: 0.0,
            vy: 1.5,
            t_start_us: 1_000_000,
            t_stop_us: 3_000_000,
        });
        assert_eq!(o.position(0), (10.0, 0.0));
        assert_eq!(o.position(2_000_000), (10.0, 1.5));
        assert_eq!(o.position(9_000_000), (10.0, 3.0));
    }

    #[test]
    fn traversable_marks_obstacles_water_and_ditches() {
        let mut w = world(vec![
            obj(
                Class::Rock,
                Shape::Ellipsoid {
                    rx: 0.5,
                    ry: 0.5,
                    rz: 0.5,
                },
                2.0,
                0.0,
            ),
            Object {
                material: Material::Water,
                ..obj(
                    Class::Water,
                    Shape::Surface {
                        length: 1.0,
                        width: 1.0,
                    },
                    6.0,
                    0.0,
                )
            },
        ]);
        w.ground.ditch = Some(Ditch {
            x0: 8.0,
            x1: 10.0,
            depth: 1.0,
        });
        let t = w.traversable(0.0, -0.5, 1.0, 12, 1);
        assert_eq!(t, vec![".##..~~.vv..".to_string()]);
    }
}
