//! A simple camera renderer: a pinhole camera at its mount casts one ray per pixel into the
//! same world the lasers see and writes YUYV frames (the project's frame file format,
//! [`crate::io::camera`]).
//!
//! What it is for is the evidence a colour camera adds (paper 001 §3): water mirrors the sky
//! (low saturation, high value, faint ripples); shrubs show ragged outlines (their porosity
//! lets some pixel rays through, so edges break up) and green foliage; trunks are dark bark
//! with straight parallel edges; the ground has its own colour model per material. Shading is
//! a Lambert term on the surface normal's z plus distance haze; a little seeded sensor noise
//! keeps colours from being perfectly flat.

use super::world::{Material, World};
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

const SKY_TOP: [f32; 3] = [110.0, 160.0, 225.0];
const SKY_HORIZON: [f32; 3] = [200.0, 215.0, 235.0];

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
                    let base = hit.material.rgb().map(f32::from);
                    if hit.material == Material::Water {
                        // Mirror: the sky in the reflected direction, slightly darkened.
                        let s = sky(-dw[2]);
                        let ripple = 1.0 + 0.04 * rng.gauss();
                        [0, 1, 2].map(|k| 0.9 * s[k] * ripple)
                    } else {
                        let shade = 0.55 + 0.45 * hit.normal_z.abs().min(1.0);
                        let haze = (hit.range / 120.0).min(0.6);
                        let grain = if hit.material == Material::Foliage {
                            0.25
                        } else {
                            0.05
                        };
                        let g = 1.0 + grain * rng.gauss();
                        [0, 1, 2]
                            .map(|k| (base[k] * shade * g) * (1.0 - haze) + SKY_HORIZON[k] * haze)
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
        let (u, v) = px(8.0, 2.0, 0.0);
        let (s, val) = hsv_sv(yuyv_rgb(&out, 64, u, v));
        assert!(s < 0.25 && val > 0.6, "water s={s} v={val}");
        let (u, v) = px(7.0, -2.0, 0.8);
        let rgb = yuyv_rgb(&out, 64, u, v);
        assert!(rgb[1] > rgb[0] && rgb[1] > rgb[2], "shrub {rgb:?}");
        let (u, v) = px(4.0, 0.0, 0.0);
        let (s, _) = hsv_sv(yuyv_rgb(&out, 64, u, v));
        assert!(s > 0.25, "dirt s={s}");
    }
}
