//! A simple camera renderer: a pinhole camera at its mount casts one ray per pixel into the
//! same world the lasers see and writes YUYV frames (the project's frame file format,
//! [`crate::io::camera`]).
//!
//! What it is for is the evidence a colour camera adds (paper 001 §3, Fig. 3), so each
//! material's appearance follows the physics of the surface, not a feature's breakpoints:
//! - **water** is a mirror: the sky in the reflected direction, weighted by the Fresnel
//!   reflectance of a water surface (Schlick, n = 1.33: 2 % head-on, most of the light at the
//!   grazing angles a vehicle camera sees a puddle from), over the dark water body; a still
//!   surface is smooth (gentle ripples tilt the mirror by a degree or so);
//! - **rock** is grey (weathered stone reflects all colours about alike), darker than the
//!   track, and textured: lichen and cracks as albedo noise at centimetre to decimetre scale;
//! - **bark** is dark brown with furrows along the trunk's axis: an albedo that varies fast
//!   around the trunk and slowly along it, so its edges and stripes run parallel;
//! - **foliage** is green and irregular: leaf clumps of varying hue and brightness at a few
//!   centimetres, and gaps (porosity) through which the background shows;
//! - the **ground** has its own colour per material with a little grain.
//!
//! Textures are value noise anchored to the world point hit, so a surface looks the same from
//! frame to frame. The sky is brighter than the exposure's white (see [`SKY_HORIZON`]).
//! Shading is a Lambert term on the surface normal's z plus distance haze; a
//! little seeded sensor noise per pixel keeps colours from being perfectly flat.

use super::world::{Material, Shape, World};
use super::{Mount, Pose, Rng};

/// Camera intrinsics and mount.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraModel {
    /// Width in pixels (even: YUYV packs pixel pairs).
    pub width: u16,
    /// Height in pixels.
    pub height: u16,
    /// Horizontal field of view (degrees).
    pub hfov_deg: f32,
    /// Mount in the vehicle frame.
    pub mount: Mount,
}

impl CameraModel {
    /// Focal length in pixels.
    pub fn focal_px(&self) -> f32 {
        (self.width as f32 / 2.0) / (self.hfov_deg.to_radians() / 2.0).tan()
    }

    /// Bytes of one YUYV frame.
    pub fn frame_bytes(&self) -> usize {
        self.width as usize * self.height as usize * 2
    }
}

/// Sky radiance in the units the terrain is exposed for (a diffuse surface of albedo `rgb`
/// under the sun reads `rgb`): the daytime sky near the horizon is two to three times as
/// bright as sunlit soil, so a camera exposed for the track clips it (values above 255 are
/// clipped at the output, as a sensor saturates) and its mirror image in water stays brighter
/// than the terrain around it.
const SKY_TOP: [f32; 3] = [150.0, 215.0, 300.0];
const SKY_HORIZON: [f32; 3] = [290.0, 310.0, 340.0];

/// The dark body of the water under the reflection (suspended silt, the bottom in shade).
const WATER_BODY: [f32; 3] = [45.0, 48.0, 40.0];

/// Fresnel reflectance of a water surface (Schlick's approximation, n = 1.33, R0 = 0.02) for
/// a ray meeting it at `sin_elevation` (the cosine of the incidence angle from the normal).
fn fresnel_water(sin_elevation: f32) -> f32 {
    let c = 1.0 - sin_elevation.clamp(0.0, 1.0);
    let c2 = c * c;
    0.02 + 0.98 * c2 * c2 * c
}

/// Diffuse colour of a material under daylight (RGB 0–255). The terrain and the urban
/// materials are [`Material::rgb`]; rock is a darker, almost neutral grey (weathered stone).
fn albedo(m: Material) -> [f32; 3] {
    match m {
        Material::Rock => [96.0, 94.0, 91.0],
        _ => m.rgb().map(f32::from),
    }
}

fn hash3(x: i32, y: i32, z: i32, seed: u32) -> f32 {
    let mut h = (x as u32).wrapping_mul(0x8da6_b343)
        ^ (y as u32).wrapping_mul(0xd816_3841)
        ^ (z as u32).wrapping_mul(0xcb1a_b31f)
        ^ seed.wrapping_mul(0x9e37_79b9);
    h ^= h >> 13;
    h = h.wrapping_mul(0x5bd1_e995);
    h ^= h >> 15;
    (h & 0xffff) as f32 / 32767.5 - 1.0
}

/// Trilinear value noise in [−1, 1] on the unit lattice (`q` in lattice units).
fn value_noise(q: [f32; 3], seed: u32) -> f32 {
    let f = q.map(f32::floor);
    let t = [0, 1, 2].map(|k| {
        let u = q[k] - f[k];
        u * u * (3.0 - 2.0 * u)
    });
    let (x, y, z) = (f[0] as i32, f[1] as i32, f[2] as i32);
    let mut acc = 0.0;
    for dz in 0..2 {
        for dy in 0..2 {
            for dx in 0..2 {
                let w = (if dx == 1 { t[0] } else { 1.0 - t[0] })
                    * (if dy == 1 { t[1] } else { 1.0 - t[1] })
                    * (if dz == 1 { t[2] } else { 1.0 - t[2] });
                acc += w * hash3(x + dx, y + dy, z + dz, seed);
            }
        }
    }
    acc
}

/// Albedo gain (≈ 1) and per-channel tint of `material` at world point `p` on `object`.
fn texture(
    world: &World,
    object: Option<usize>,
    material: Material,
    p: [f32; 3],
) -> (f32, [f32; 3]) {
    let n = |scale: f32, seed: u32| value_noise(p.map(|c| c / scale), seed);
    match material {
        // Lichen, cracks and pits: two octaves, strong.
        Material::Rock => (1.0 + 0.22 * n(0.25, 1) + 0.18 * n(0.07, 2), [1.0; 3]),
        Material::Bark => {
            // Coordinates across / along the trunk's axis.
            let (across, along) = match object.and_then(|i| world.objects.get(i)) {
                Some(o) => match o.shape {
                    Shape::Cylinder { radius, .. } => {
                        let a = libm::atan2f(p[1] - o.y, p[0] - o.x);
                        (a * radius, p[2])
                    }
                    Shape::Log { yaw, .. } => {
                        let (sn, cs) = yaw.sin_cos();
                        let (dx, dy) = (p[0] - o.x, p[1] - o.y);
                        (-sn * dx + cs * dy + p[2], cs * dx + sn * dy)
                    }
                    _ => (p[0] + p[1], p[2]),
                },
                None => (p[0] + p[1], p[2]),
            };
            // Furrows 3–4 cm apart, each running about 60 cm along the axis.
            let f = value_noise([across / 0.035, along / 0.6, 0.0], 3);
            (1.0 + 0.4 * f, [1.0; 3])
        }
        Material::Foliage => {
            // Leaf clumps: brightness and hue (yellow-green to blue-green) at a few cm.
            let g = 1.0 + 0.35 * n(0.05, 4) + 0.2 * n(0.15, 5);
            let h = 0.25 * n(0.08, 6);
            (g, [1.0 + h, 1.0, 1.0 - h])
        }
        Material::Dirt => (1.0 + 0.08 * n(0.3, 8) + 0.05 * n(0.05, 9), [1.0; 3]),
        Material::Grass => (1.0 + 0.15 * n(0.04, 10), [1.0; 3]),
        _ => (1.0 + 0.03 * n(0.1, 11), [1.0; 3]),
    }
}

/// Render the view at `t_us` from `pose` into `out` (YUYV, `frame_bytes` long).
pub fn render(
    cam: &CameraModel,
    world: &World,
    pose: &Pose,
    t_us: i64,
    rng: &mut Rng,
    out: &mut [u8],
) {
    let (w, h) = (cam.width as usize, cam.height as usize);
    let f = cam.focal_px();
    let mut row = vec![[0f32; 3]; w];
    for v in 0..h {
        for (u, px) in row.iter_mut().enumerate() {
            // Camera frame: x forward, y left, z up.
            let dy = -((u as f32 + 0.5) - w as f32 / 2.0) / f;
            let dz = -((v as f32 + 0.5) - h as f32 / 2.0) / f;
            let n = (1.0 + dy * dy + dz * dz).sqrt();
            let d = [1.0 / n, dy / n, dz / n];
            let (o, dw) = pose.sensor_ray(&cam.mount, d);
            let sky = |dz: f32| {
                let s = dz.clamp(0.0, 1.0);
                [0, 1, 2].map(|k| SKY_HORIZON[k] + (SKY_TOP[k] - SKY_HORIZON[k]) * s)
            };
            *px = match world.cast(o, dw, t_us, 80.0, rng) {
                None => sky(dw[2]),
                Some(hit) => {
                    let p = [0, 1, 2].map(|k| o[k] + dw[k] * hit.range);
                    if hit.material == Material::Water {
                        // Ripples tilt the mirror a little (smooth: low frequency, small).
                        let tilt = 0.02 * value_noise([p[0] / 0.6, p[1] / 0.6, 0.0], 7);
                        let up = (-dw[2] + tilt).clamp(0.0, 1.0);
                        let r = fresnel_water(up);
                        let s = sky(up);
                        [0, 1, 2].map(|k| r * s[k] + (1.0 - r) * WATER_BODY[k])
                    } else {
                        let base = albedo(hit.material);
                        let (gain, tint) = texture(world, hit.object, hit.material, p);
                        let shade = 0.55 + 0.45 * hit.normal_z.abs().min(1.0);
                        let haze = (hit.range / 120.0).min(0.6);
                        [0, 1, 2].map(|k| {
                            (base[k] * shade * gain * tint[k]) * (1.0 - haze)
                                + SKY_HORIZON[k] * haze
                        })
                    }
                }
            };
            let noise = 1.5 * rng.gauss();
            for c in px.iter_mut() {
                *c = (*c + noise).clamp(0.0, 255.0);
            }
        }
        for (pair, px) in row.chunks_exact(2).enumerate() {
            let yuv = |p: [f32; 3]| {
                let y = 0.299 * p[0] + 0.587 * p[1] + 0.114 * p[2];
                let u = -0.168_736 * p[0] - 0.331_264 * p[1] + 0.5 * p[2] + 128.0;
                let vv = 0.5 * p[0] - 0.418_688 * p[1] - 0.081_312 * p[2] + 128.0;
                (y, u, vv)
            };
            let (y0, u0, v0) = yuv(px[0]);
            let (y1, u1, v1) = yuv(px[1]);
            let at = (v * w + pair * 2) * 2;
            if let Some(o) = out.get_mut(at..at + 4) {
                o[0] = y0.round().clamp(0.0, 255.0) as u8;
                o[1] = (0.5 * (u0 + u1)).round().clamp(0.0, 255.0) as u8;
                o[2] = y1.round().clamp(0.0, 255.0) as u8;
                o[3] = (0.5 * (v0 + v1)).round().clamp(0.0, 255.0) as u8;
            }
        }
    }
}

/// Decode YUYV pixel (`u`, `v`) back to RGB (for tests and pictures).
pub fn yuyv_rgb(frame: &[u8], width: usize, x: usize, y: usize) -> [u8; 3] {
    let at = (y * width + (x & !1)) * 2;
    let Some(q) = frame.get(at..at + 4) else {
        return [0; 3];
    };
    let yy = f32::from(if x & 1 == 0 { q[0] } else { q[2] });
    let (u, v) = (f32::from(q[1]) - 128.0, f32::from(q[3]) - 128.0);
    [
        (yy + 1.402 * v).clamp(0.0, 255.0) as u8,
        (yy - 0.344_136 * u - 0.714_136 * v).clamp(0.0, 255.0) as u8,
        (yy + 1.772 * u).clamp(0.0, 255.0) as u8,
    ]
}

#[cfg(test)]
mod tests {
    use super::super::world::{Class, Ground, Object, Shape};
    use super::*;

    fn hsv_sv(rgb: [u8; 3]) -> (f32, f32) {
        let mx = *rgb.iter().max().unwrap() as f32;
        let mn = *rgb.iter().min().unwrap() as f32;
        (if mx > 0.0 { (mx - mn) / mx } else { 0.0 }, mx / 255.0)
    }

    #[test]
    fn water_has_low_saturation_and_high_value_and_foliage_is_green() {
        let world = World {
            ground: Ground {
                slope_x: 0.0,
                ditch: None,
                road: Material::Dirt,
                verge: Material::Grass,
                road_half_width: 4.0,
            },
            objects: vec![
                Object {
                    class: Class::Water,
                    material: Material::Water,
                    shape: Shape::Surface {
                        length: 6.0,
                        width: 3.0,
                    },
                    x: 8.0,
                    y: 2.0,
                    porosity: 0.0,
                    motion: None,
                },
                Object {
                    class: Class::Shrub,
                    material: Material::Foliage,
                    shape: Shape::Ellipsoid {
                        rx: 1.0,
                        ry: 1.0,
                        rz: 0.8,
                    },
                    x: 8.0,
                    y: -2.0,
                    porosity: 0.3,
                    motion: None,
                },
            ],
        };
        let cam = CameraModel {
            width: 64,
            height: 48,
            hfov_deg: 60.0,
            mount: Mount {
                z: 1.6,
                pitch: 8.0,
                ..Mount::default()
            },
        };
        let mut out = vec![0u8; cam.frame_bytes()];
        render(
            &cam,
            &world,
            &Pose::default(),
            0,
            &mut Rng::new(1, 3),
            &mut out,
        );
        // Project the water centre and the shrub centre into the image.
        let f = cam.focal_px();
        let px = |x: f32, y: f32, z: f32| {
            // World = vehicle here; undo the 8° pitch.
            let (s, c) = 8f32.to_radians().sin_cos();
            let (dx, dz) = (x, z - 1.6);
            let (cx, cz) = (c * dx - s * dz, s * dx + c * dz);
            let u = 32.0 - f * y / cx;
            let v = 24.0 - f * cz / cx;
            (u as usize, v as usize)
        };
        // Water mirrors the sky: far less saturated than the dry track at its range and
        // about as bright (at 8 m the Fresnel reflectance is about a third).
        let (u, v) = px(8.0, 2.0, 0.0);
        let (s, val) = hsv_sv(yuyv_rgb(&out, 64, u, v));
        let (u, v) = px(8.0, -0.3, 0.0);
        let (ds, dval) = hsv_sv(yuyv_rgb(&out, 64, u, v));
        assert!(
            s < 0.25 && ds > s + 0.15 && val > 0.45 && val > dval - 0.1,
            "water s={s} v={val}, dirt s={ds} v={dval}"
        );
        // Fresnel: 2 % head-on, all at grazing incidence, monotonic between.
        assert!((fresnel_water(1.0) - 0.02).abs() < 1e-6 && fresnel_water(0.0) == 1.0);
        assert!(fresnel_water(0.1) > fresnel_water(0.2));
        let (u, v) = px(7.0, -2.0, 0.8);
        let rgb = yuyv_rgb(&out, 64, u, v);
        assert!(rgb[1] > rgb[0] && rgb[1] > rgb[2], "shrub {rgb:?}");
        let (u, v) = px(4.0, 0.0, 0.0);
        let (s, _) = hsv_sv(yuyv_rgb(&out, 64, u, v));
        assert!(s > 0.25, "dirt s={s}");
    }
}
