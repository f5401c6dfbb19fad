//! Scene builders: the worlds the committed scenarios are made from, by name.
//!
//! | name | what |
//! | --- | --- |
//! | `urban-stop` | a street with kerbs, parked cars, a pole, a wall, a cyclist on the cycle path and a pedestrian who crosses and stops in the lane 35 m ahead |
//! | `urban-static` | the same street with a car parked in the lane 30 m ahead (the fault scenarios' base) |
//! | `offroad` | a dirt track with rocks, a standing and a fallen trunk, porous shrubs, a puddle on the track, a gentle slope and a ditch |
//! | `offroad-water` | the same dirt track with a wide puddle across it 13 m ahead, where the pushbroom's beams reach it, a rock and a shrub beside the track |
//! | `empty` | flat ground, nothing on it (for the recorded-device scenario's vehicle) |

use super::world::{Class, Ditch, Ground, Material, Motion, Object, Shape, World};

#[allow(clippy::too_many_arguments)]
fn boxed(
    class: Class,
    material: Material,
    x: f32,
    y: f32,
    l: f32,
    w: f32,
    h: f32,
    yaw: f32,
) -> Object {
    Object {
        class,
        material,
        shape: Shape::Box {
            length: l,
            width: w,
            height: h,
            yaw,
        },
        x,
        y,
        porosity: 0.0,
        motion: None,
    }
}

fn street() -> World {
    let mut objects = vec![
        // Kerbs along both sides of a 7 m road.
        boxed(
            Class::Kerb,
            Material::Concrete,
            40.0,
            3.6,
            90.0,
            0.2,
            0.12,
            0.0,
        ),
        boxed(
            Class::Kerb,
            Material::Concrete,
            40.0,
            -3.6,
            90.0,
            0.2,
            0.12,
            0.0,
        ),
        // Parked cars beyond the right kerb.
        boxed(
            Class::Car,
            Material::CarPaint,
            14.0,
            -5.0,
            4.4,
            1.8,
            1.5,
            0.0,
        ),
        boxed(
            Class::Car,
            Material::CarPaint,
            21.0,
            -5.1,
            4.6,
            1.9,
            1.6,
            0.05,
        ),
        // A wall along the left pavement, a pole at its edge.
        boxed(
            Class::Wall,
            Material::Concrete,
            30.0,
            8.0,
            40.0,
            0.3,
            2.5,
            0.0,
        ),
        Object {
            class: Class::Pole,
            material: Material::Metal,
            shape: Shape::Cylinder {
                radius: 0.1,
                height: 4.0,
            },
            x: 18.0,
            y: 4.3,
            porosity: 0.0,
            motion: None,
        },
    ];
    // A cyclist on the cycle path, riding away.
    objects.push(Object {
        class: Class::Cyclist,
        material: Material::Cloth,
        shape: Shape::Box {
            length: 1.8,
            width: 0.6,
            height: 1.7,
            yaw: 0.0,
        },
        x: 12.0,
        y: 5.5,
        porosity: 0.0,
        motion: Some(Motion {
            vx: 4.0,
            vy: 0.0,
            t_start_us: 0,
            t_stop_us: 60_000_000,
        }),
    });
    World {
        ground: Ground {
            slope_x: 0.0,
            ditch: None,
            road: Material::Asphalt,
            verge: Material::Concrete,
            road_half_width: 3.5,
        },
        objects,
    }
}

/// The scene called `name`, `None` if there is none.
pub fn by_name(name: &str) -> Option<World> {
    match name {
        "urban-stop" => {
            let mut w = street();
            // Crosses from the right pavement at 1.4 m/s and stops in the middle of the lane.
            w.objects.push(Object {
                class: Class::Pedestrian,
                material: Material::Cloth,
                shape: Shape::Cylinder {
                    radius: 0.3,
                    height: 1.75,
                },
                x: 35.0,
                y: -4.2,
                porosity: 0.0,
                motion: Some(Motion {
                    vx: 0.0,
                    vy: 1.4,
                    t_start_us: 0,
                    t_stop_us: 3_000_000,
                }),
            });
            Some(w)
        }
        "urban-static" => {
            let mut w = street();
            w.objects.push(boxed(
                Class::Car,
                Material::CarPaint,
                30.0,
                0.3,
                4.5,
                1.8,
                1.5,
                0.0,
            ));
            Some(w)
        }
        "offroad" => {
            let mut objects = vec![
                // Rocks.
                Object {
                    class: Class::Rock,
                    material: Material::Rock,
                    shape: Shape::Ellipsoid {
                        rx: 0.6,
                        ry: 0.5,
                        rz: 0.45,
                    },
                    x: 14.0,
                    y: 3.2,
                    porosity: 0.0,
                    motion: None,
                },
                Object {
                    class: Class::Rock,
                    material: Material::Rock,
                    shape: Shape::Ellipsoid {
                        rx: 0.4,
                        ry: 0.4,
                        rz: 0.35,
                    },
                    x: 19.0,
                    y: -1.6,
                    porosity: 0.0,
                    motion: None,
                },
                // A standing trunk and a fallen one beside the track.
                Object {
                    class: Class::Trunk,
                    material: Material::Bark,
                    shape: Shape::Cylinder {
                        radius: 0.25,
                        height: 5.0,
                    },
                    x: 17.0,
                    y: -4.0,
                    porosity: 0.0,
                    motion: None,
                },
                Object {
                    class: Class::Trunk,
                    material: Material::Bark,
                    shape: Shape::Log {
                        radius: 0.2,
                        length: 4.0,
                        yaw: 0.3,
                    },
                    x: 26.0,
                    y: 4.5,
                    porosity: 0.0,
                    motion: None,
                },
                // Porous shrubs.
                Object {
                    class: Class::Shrub,
                    material: Material::Foliage,
                    shape: Shape::Ellipsoid {
                        rx: 0.9,
                        ry: 0.8,
                        rz: 0.7,
                    },
                    x: 11.0,
                    y: -3.3,
                    porosity: 0.45,
                    motion: None,
                },
                Object {
                    class: Class::Shrub,
                    material: Material::Foliage,
                    shape: Shape::Ellipsoid {
                        rx: 1.1,
                        ry: 1.0,
                        rz: 0.8,
                    },
                    x: 23.0,
                    y: 2.6,
                    porosity: 0.35,
                    motion: None,
                },
                // A puddle across the track.
                Object {
                    class: Class::Water,
                    material: Material::Water,
                    shape: Shape::Surface {
                        length: 3.0,
                        width: 4.0,
                    },
                    x: 29.0,
                    y: 0.2,
                    porosity: 0.0,
                    motion: None,
                },
            ];
            objects.shrink_to_fit();
            Some(World {
                ground: Ground {
                    slope_x: 0.02,
                    ditch: Some(Ditch {
                        x0: 36.0,
                        x1: 38.5,
                        depth: 0.6,
                    }),
                    road: Material::Dirt,
                    verge: Material::Grass,
                    road_half_width: 2.5,
                },
                objects,
            })
        }
        "offroad-water" => {
            let mut objects = vec![
                Object {
                    class: Class::Water,
                    material: Material::Water,
                    shape: Shape::Surface {
                        length: 3.0,
                        width: 5.0,
                    },
                    x: 13.0,
                    y: 0.0,
                    porosity: 0.0,
                    motion: None,
                },
                Object {
                    class: Class::Rock,
                    material: Material::Rock,
                    shape: Shape::Ellipsoid {
                        rx: 0.5,
                        ry: 0.45,
                        rz: 0.4,
                    },
                    x: 9.0,
                    y: 3.4,
                    porosity: 0.0,
                    motion: None,
                },
                Object {
                    class: Class::Shrub,
                    material: Material::Foliage,
                    shape: Shape::Ellipsoid {
                        rx: 0.9,
                        ry: 0.8,
                        rz: 0.7,
                    },
                    x: 17.0,
                    y: -3.6,
                    porosity: 0.4,
                    motion: None,
                },
            ];
            objects.shrink_to_fit();
            Some(World {
                ground: Ground {
                    slope_x: 0.0,
                    ditch: None,
                    road: Material::Dirt,
                    verge: Material::Grass,
                    road_half_width: 2.5,
                },
                objects,
            })
        }
        "empty" => Some(World {
            ground: Ground {
                slope_x: 0.0,
                ditch: None,
                road: Material::Concrete,
                verge: Material::Concrete,
                road_half_width: 10.0,
            },
            objects: vec![],
        }),
        _ => None,
    }
}

/// The names [`by_name`] knows.
pub const NAMES: &[&str] = &[
    "urban-stop",
    "urban-static",
    "offroad",
    "offroad-water",
    "empty",
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_named_scene_builds_and_the_pedestrian_ends_in_the_lane() {
        for n in NAMES {
            assert!(by_name(n).is_some(), "{n}");
        }
        assert!(by_name("nowhere").is_none());
        let w = by_name("urban-stop").unwrap();
        let p = w
            .truth(10_000_000)
            .into_iter()
            .find(|b| b.class == Class::Pedestrian)
            .unwrap();
        assert!(p.y.abs() < 0.5, "{}", p.y);
    }
}
