//! Ground height for the patches no method accepted: nearest-ground propagation along the
//! local grade (two-pass chamfer over the lattice).

use super::{finite_or, GroundConfig, GroundPatch, Lattice};

/// Carry the ground height into every patch: ground patches keep their value, the others
/// continue the nearest ground patch (two-pass chamfer propagation) along its grade, for at
/// most `fill_extrapolate_m`: the first-order "ground continues as it was" prediction over
/// the lattice. The grade comes from ground patches two patches either side (a 0.15 m kerb
/// reads as a 5 % grade over that baseline) and is clamped to `fill_max_grade`.
pub(super) fn fill(p: &mut [GroundPatch], lat: Lattice, patch_m: f32, cfg: &GroundConfig) {
    let (nx, ny) = (lat.nx, lat.ny);
    let max_grade = finite_or(cfg.fill_max_grade, 0.2).max(0.0);
    let reach = finite_or(cfg.fill_extrapolate_m, 3.0).max(0.0);
    // Grade at every ground patch from ground patches two (else one) patches either side.
    for r in 0..nx {
        for c in 0..ny {
            let i = r * ny + c;
            if !p[i].ground {
                continue;
            }
            let at = |rr: usize, cc: usize| -> Option<f32> {
                (rr < nx && cc < ny && p[rr * ny + cc].ground).then(|| p[rr * ny + cc].low)
            };
            let grade = |lo: Option<f32>, hi: Option<f32>, span: f32| match (lo, hi) {
                (Some(a), Some(b)) => Some((b - a) / (span * patch_m)),
                _ => None,
            };
            let here = Some(p[i].low);
            let mut g = [0.0f32; 2];
            for (axis, gk) in g.iter_mut().enumerate() {
                let step = |k: usize, up: bool| -> Option<f32> {
                    let (rr, cc) = if axis == 0 {
                        (
                            if up {
                                r.checked_add(k)?
                            } else {
                                r.checked_sub(k)?
                            },
                            c,
                        )
                    } else {
                        (
                            r,
                            if up {
                                c.checked_add(k)?
                            } else {
                                c.checked_sub(k)?
                            },
                        )
                    };
                    at(rr, cc)
                };
                let v = grade(step(2, false), step(2, true), 4.0)
                    .or_else(|| grade(here, step(2, true), 2.0))
                    .or_else(|| grade(step(2, false), here, 2.0))
                    .or_else(|| grade(step(1, false), step(1, true), 2.0))
                    .unwrap_or(0.0);
                *gk = v.clamp(-max_grade, max_grade);
            }
            p[i].grad = g;
            // The lowest point of a patch on a grade lies at its downhill edge: the ground at
            // the patch centre is higher by half a patch of grade along each axis.
            p[i].g = p[i].low + 0.5 * patch_m * (g[0].abs() + g[1].abs());
        }
    }
    // s = distance (in patches) to the source of g; 0 for measured ground.
    for (i, q) in p.iter_mut().enumerate() {
        q.src = i as u32;
        if q.ground {
            q.s = 0.0;
        } else {
            q.s = f32::INFINITY;
        }
    }
    const D: f32 = core::f32::consts::SQRT_2;
    let relax = |p: &mut [GroundPatch], i: usize, j: usize, w: f32| {
        let d = p[j].s + w;
        if d < p[i].s {
            p[i].s = d;
            p[i].src = p[j].src;
        }
    };
    for r in 0..nx {
        for c in 0..ny {
            let i = r * ny + c;
            if c > 0 {
                relax(p, i, i - 1, 1.0);
            }
            if r > 0 {
                relax(p, i, i - ny, 1.0);
                if c > 0 {
                    relax(p, i, i - ny - 1, D);
                }
                if c + 1 < ny {
                    relax(p, i, i - ny + 1, D);
                }
            }
        }
    }
    for r in (0..nx).rev() {
        for c in (0..ny).rev() {
            let i = r * ny + c;
            if c + 1 < ny {
                relax(p, i, i + 1, 1.0);
            }
            if r + 1 < nx {
                relax(p, i, i + ny, 1.0);
                if c + 1 < ny {
                    relax(p, i, i + ny + 1, D);
                }
                if c > 0 {
                    relax(p, i, i + ny - 1, D);
                }
            }
        }
    }
    // Extrapolate from the source along its grade, at most `reach` metres.
    for i in 0..p.len() {
        if p[i].ground {
            continue;
        }
        let j = p[i].src as usize;
        let Some(src) = p.get(j).filter(|q| q.ground).copied() else {
            p[i].g = 0.0;
            continue;
        };
        let dx = ((i / ny) as f32 - (j / ny) as f32) * patch_m;
        let dy = ((i % ny) as f32 - (j % ny) as f32) * patch_m;
        let (dx, dy) = (dx.clamp(-reach, reach), dy.clamp(-reach, reach));
        let g = src.g + src.grad[0] * dx + src.grad[1] * dy;
        p[i].g = if g.is_finite() { g } else { 0.0 };
    }
}
