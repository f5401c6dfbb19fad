//! A ray-cast 64-beam sensor for synthetic detection scenes: 1.73 m above a flat ground,
//! HDL-64E-like (rings every 0.4° from −24° to +2°, returns every 0.2° of azimuth over
//! −40°…40°), seeing axis-aligned boxes and the ground; and where the obstacles found lie.

use ugv_perception::perception::detect::Obstacle;
use ugv_perception::point::Point;

/// Ground height in the sensor frame (m).
pub const GROUND: f32 = -1.73;

/// An axis-aligned box `[x0, x1] × [y0, y1] × [z0, z1]` (sensor frame).
pub type Aabb = [f32; 6];

/// Distance along the unit ray `d` from the origin to box `b` (slab method), if it meets it.
pub fn hit_box(d: [f32; 3], b: &Aabb) -> Option<f32> {
    let (mut t0, mut t1) = (0.0f32, f32::INFINITY);
    for k in 0..3 {
        let (lo, hi) = (b[2 * k], b[2 * k + 1]);
        if d[k].abs() < 1e-9 {
            if !(lo..=hi).contains(&0.0) {
                return None;
            }
            continue;
        }
        let (a, c) = ((lo / d[k]), (hi / d[k]));
        t0 = t0.max(a.min(c));
        t1 = t1.min(a.max(c));
    }
    (t0 <= t1 && t0 > 0.0).then_some(t0)
}

/// The sensor's returns from `boxes` and from the ground within `ground_m` (horizontal
/// range), each kept when `keep(azimuth_deg, return, ray_meets_a_box)` says so (missing
/// returns, as `eval --dropout` or a lost packet loses them).
pub fn scan(boxes: &[Aabb], ground_m: f32, keep: impl Fn(f32, &Point, bool) -> bool) -> Vec<Point> {
    let mut pts = Vec::new();
    for ring in 0..66 {
        let el = (-24.0f32 + ring as f32 * 0.4).to_radians();
        for step in 0..400 {
            let az_deg = -40.0 + step as f32 * 0.2;
            let az = az_deg.to_radians();
            let d = [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()];
            let mut t = boxes
                .iter()
                .filter_map(|b| hit_box(d, b))
                .fold(f32::INFINITY, f32::min);
            let object = t.is_finite();
            if d[2] < 0.0 {
                let tg = GROUND / d[2];
                if tg * el.cos() <= ground_m {
                    t = t.min(tg);
                }
            }
            if t.is_finite() {
                let p = Point::new(t * d[0], t * d[1], t * d[2], 0.3);
                if keep(az_deg, &p, object) {
                    pts.push(p);
                }
            }
        }
    }
    pts
}

/// Obstacles whose box centre lies in `b`'s footprint grown by `m`.
pub fn centred_in(obs: &[Obstacle], b: &Aabb, m: f32) -> usize {
    obs.iter()
        .filter(|o| {
            (b[0] - m..=b[1] + m).contains(&o.bbox.x) && (b[2] - m..=b[3] + m).contains(&o.bbox.y)
        })
        .count()
}
