//! Drawing one scene from a config and a seed: table, camera pose, light and objects.
//!
//! Objects are placed by rejection sampling on the table: their footprint discs keep
//! `min_gap_m` apart (no interpenetration), both cameras keep `min_clearance_m` from them, each
//! object's axis midpoint projects into the left image (so it is at least partly in view), and,
//! when the config asks, objects lie wholly inside both images or do not overlap in the left one.
//! A layout where some object ends up hidden behind others is drawn again. Everything comes from
//! one ChaCha8 stream seeded with the scene seed, so a seed always gives the same scene.

use nalgebra::{
    Isometry3, Matrix3, Point3, Rotation3, Translation3, Unit, UnitQuaternion, Vector3,
};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::config::{parse_colour, DistractorKind, SceneConfig};
use super::shapes::{ObjectGeometry, PlacedObject, ShapeKind};
use super::texture::{ObjectTexture, TableTexture, TextureFrame};
use super::SimError;
use crate::geometry::{PinholeCamera, StereoRig};
use crate::io::truth::ObjectClass;

/// Times a whole layout is drawn again before giving up.
const MAX_LAYOUT_ATTEMPTS: u32 = 50;
/// Least difference in luma (Rec. 601, [0, 1]) between an object's two colours.
const MIN_LUMA_CONTRAST: f32 = 0.2;

/// The distant light and the ambient term.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Light {
    /// Unit vector from the scene towards the light, world frame.
    pub towards_light_in_world: Unit<Vector3<f64>>,
    pub ambient: f32,
    pub diffuse: f32,
}

/// One drawn scene, before rendering.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneLayout {
    pub world_from_left: Isometry3<f64>,
    /// Table extents along world x and y, in metres.
    pub table_size_m: [f64; 2],
    pub table_texture: TableTexture,
    pub light: Light,
    pub objects: Vec<PlacedObject>,
    /// Seeds of the floor and wall textures.
    pub floor_seed: u32,
    pub wall_seed: u32,
}

/// The left camera's pose for a look-at point: the camera sits at `distance_m` from it, its
/// optical axis (z) through it at `tilt_rad` from straight down, displaced towards `azimuth_rad`
/// about world z, and rolled by `roll_rad` about its optical axis. At zero roll the image x axis
/// is horizontal; image y points down the slope towards the near side.
pub fn camera_pose(
    look_at_in_world: &Point3<f64>,
    distance_m: f64,
    tilt_rad: f64,
    azimuth_rad: f64,
    roll_rad: f64,
) -> Isometry3<f64> {
    let (st, ct) = tilt_rad.sin_cos();
    let (sa, ca) = azimuth_rad.sin_cos();
    let back = Vector3::new(st * ca, st * sa, ct);
    let centre = look_at_in_world + back * distance_m;
    let z = -back;
    let x0 = Vector3::new(-sa, ca, 0.0);
    let y0 = z.cross(&x0);
    let (sr, cr) = roll_rad.sin_cos();
    let x = x0 * cr + y0 * sr;
    let y = z.cross(&x);
    let rotation = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    Isometry3::from_parts(
        Translation3::from(centre.coords),
        UnitQuaternion::from_rotation_matrix(&rotation),
    )
}

/// Draws a scene. Fails only when the config leaves no room for its objects.
pub fn draw_layout(
    config: &SceneConfig,
    rig: &StereoRig,
    seed: u64,
) -> Result<SceneLayout, SimError> {
    // Geometry (table, camera, light, objects) and appearance (textures, colours) draw from
    // separate streams, so changing textures or palettes keeps the same scene geometry.
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut look = ChaCha8Rng::seed_from_u64(seed ^ 0x6a09_e667_f3bc_c908);
    let mut last_problem = String::new();
    for _ in 0..MAX_LAYOUT_ATTEMPTS {
        match try_layout(config, rig, &mut rng, &mut look)? {
            Ok(layout) => return Ok(layout),
            Err(problem) => last_problem = problem,
        }
    }
    Err(SimError::Layout {
        path: config.source_path(),
        seed,
        attempts: MAX_LAYOUT_ATTEMPTS,
        problem: last_problem,
    })
}

/// One attempt: `Ok(Err(why))` when this draw did not work out.
fn try_layout(
    config: &SceneConfig,
    rig: &StereoRig,
    rng: &mut ChaCha8Rng,
    look: &mut ChaCha8Rng,
) -> Result<Result<SceneLayout, String>, SimError> {
    let t = &config.table;
    let table_size_m = [t.width_m.sample(rng), t.depth_m.sample(rng)];
    let x = &config.textures;
    let table_kind = *x.table_kinds.choose(look).ok_or_else(|| {
        config_error(
            config,
            "textures.table_kinds",
            "expected at least one kind, found []",
        )
    })?;
    let table_texture = TableTexture::random(table_kind, x.min_feature_m, look);

    let c = &config.camera;
    let look_at = Point3::new(
        symmetric(rng, c.look_at_half_extent_m[0]),
        symmetric(rng, c.look_at_half_extent_m[1]),
        c.look_at_height_m.sample(rng),
    );
    let world_from_left = camera_pose(
        &look_at,
        c.distance_m.sample(rng),
        c.tilt_from_vertical_deg.sample(rng).to_radians(),
        c.azimuth_deg.sample(rng).to_radians(),
        c.roll_deg.sample(rng).to_radians(),
    );
    let world_from_right = world_from_left * rig.left_from_right();

    let l = &config.lighting;
    let (elevation, azimuth) = (
        l.elevation_deg.sample(rng).to_radians(),
        l.azimuth_deg.sample(rng).to_radians(),
    );
    let light = Light {
        towards_light_in_world: Unit::new_normalize(Vector3::new(
            elevation.cos() * azimuth.cos(),
            elevation.cos() * azimuth.sin(),
            elevation.sin(),
        )),
        ambient: l.ambient.sample(rng) as f32,
        diffuse: l.diffuse.sample(rng) as f32,
    };

    // The classes to place, in random order so ids do not follow classes.
    let o = &config.objects;
    let mut classes = Vec::new();
    for (class, count) in [
        (ObjectClass::Cylinder, o.cylinder.count),
        (ObjectClass::Cone, o.cone.count),
        (ObjectClass::Cube, o.cube.count),
        (ObjectClass::Distractor, o.distractor.count),
    ] {
        for _ in 0..count.sample(rng) {
            classes.push(class);
        }
    }
    classes.shuffle(rng);

    let views = [
        (&rig.left, world_from_left.inverse()),
        (&rig.right, world_from_right.inverse()),
    ];
    let mut objects: Vec<PlacedObject> = Vec::new();
    let mut left_boxes: Vec<[f64; 4]> = Vec::new();
    for class in classes {
        let shape = draw_shape(config, class, rng)?;
        let (texture, colour_name) = draw_texture(config, class, &shape, look)?;
        let footprint = shape.footprint_radius_m();
        let hx = 0.5 * table_size_m[0] - t.edge_margin_m - footprint;
        let hy = 0.5 * table_size_m[1] - t.edge_margin_m - footprint;
        if hx <= 0.0 || hy <= 0.0 {
            return Ok(Err(format!(
                "a {} of footprint radius {footprint:.3} m does not fit a {:.2} x {:.2} m table",
                class.name(),
                table_size_m[0],
                table_size_m[1]
            )));
        }
        let mut placed = None;
        for _ in 0..o.max_placement_attempts {
            let position = Vector3::new(symmetric(rng, hx), symmetric(rng, hy), 0.0);
            let yaw = rng.gen_range(0.0..std::f64::consts::TAU);
            let world_from_object = Isometry3::from_parts(
                Translation3::from(position),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
            );
            let candidate = PlacedObject {
                class,
                shape,
                world_from_object,
                texture,
                colour_name: colour_name.clone(),
            };
            if let Some(left_box) = acceptable(config, &candidate, &objects, &left_boxes, &views) {
                placed = Some((candidate, left_box));
                break;
            }
        }
        match placed {
            Some((object, left_box)) => {
                objects.push(object);
                left_boxes.push(left_box);
            }
            None => {
                return Ok(Err(format!(
                    "no place found for object {} (a {}) in {} tries",
                    objects.len(),
                    class.name(),
                    o.max_placement_attempts
                )))
            }
        }
    }

    if let Some(hidden) = first_hidden_object(&objects, &world_from_left, &rig.left) {
        return Ok(Err(format!(
            "object {hidden} is hidden behind others in the left view"
        )));
    }
    Ok(Ok(SceneLayout {
        world_from_left,
        table_size_m,
        table_texture,
        light,
        objects,
        floor_seed: look.gen(),
        wall_seed: look.gen(),
    }))
}

fn config_error(config: &SceneConfig, field: &str, problem: &str) -> SimError {
    SimError::Config {
        path: config.source_path(),
        field: field.to_string(),
        problem: problem.to_string(),
    }
}

fn symmetric<R: Rng + ?Sized>(rng: &mut R, half: f64) -> f64 {
    if half > 0.0 {
        rng.gen_range(-half..=half)
    } else {
        0.0
    }
}

fn draw_shape<R: Rng + ?Sized>(
    config: &SceneConfig,
    class: ObjectClass,
    rng: &mut R,
) -> Result<ShapeKind, SimError> {
    let o = &config.objects;
    Ok(match class {
        ObjectClass::Cylinder => ShapeKind::Cylinder {
            radius_m: o.cylinder.radius_m.sample(rng),
            height_m: o.cylinder.height_m.sample(rng),
        },
        ObjectClass::Cone => ShapeKind::Cone {
            radius_m: o.cone.radius_m.sample(rng),
            height_m: o.cone.height_m.sample(rng),
        },
        ObjectClass::Cube => {
            let side = o.cube.side_m.sample(rng);
            let height = o.cube.height_m.map_or(side, |h| h.sample(rng));
            ShapeKind::Box {
                size_m: [side, side, height],
            }
        }
        ObjectClass::Distractor => {
            let size = o.distractor.size_m.sample(rng);
            let kind = *o.distractor.kinds.choose(rng).ok_or_else(|| {
                config_error(
                    config,
                    "objects.distractor.kinds",
                    "expected at least one kind, found []",
                )
            })?;
            match kind {
                DistractorKind::Sphere => ShapeKind::Sphere {
                    radius_m: 0.5 * size,
                },
                DistractorKind::Capsule => ShapeKind::Capsule {
                    radius_m: 0.25 * size,
                    length_m: 1.5 * size,
                },
                DistractorKind::FlatBox => ShapeKind::Box {
                    size_m: [
                        size,
                        size * rng.gen_range(0.5..=1.0),
                        rng.gen_range(0.008..=0.02),
                    ],
                },
            }
        }
    })
}

fn draw_texture<R: Rng + ?Sized>(
    config: &SceneConfig,
    class: ObjectClass,
    shape: &ShapeKind,
    rng: &mut R,
) -> Result<(ObjectTexture, String), SimError> {
    let x = &config.textures;
    let (palette, palette_field) = if class == ObjectClass::Cube {
        (&x.cube_palette, "textures.cube_palette")
    } else {
        (&x.palette, "textures.palette")
    };
    let pick =
        |rng: &mut R, list: &Vec<String>, field: &str| -> Result<(String, [f32; 3]), SimError> {
            let name = list.choose(rng).ok_or_else(|| {
                config_error(config, field, "expected at least one colour, found []")
            })?;
            let rgb = parse_colour(name).map_err(|p| config_error(config, field, &p))?;
            Ok((name.clone(), rgb))
        };
    let (name, primary) = pick(rng, palette, palette_field)?;
    // The second colour must differ in brightness, not only in hue: feature detectors see grey.
    let luma = |c: &[f32; 3]| 0.299 * c[0] + 0.587 * c[1] + 0.114 * c[2];
    let mut secondary = None;
    for _ in 0..16 {
        let candidate = pick(rng, &x.palette, "textures.palette")?;
        if (luma(&candidate.1) - luma(&primary)).abs() >= MIN_LUMA_CONTRAST {
            secondary = Some(candidate.1);
            break;
        }
    }
    let secondary = secondary.unwrap_or_else(|| {
        if luma(&primary) > 0.45 {
            primary.map(|c| c * 0.3)
        } else {
            primary.map(|c| c + (1.0 - c) * 0.75)
        }
    });
    let kind = *x.object_kinds.choose(rng).ok_or_else(|| {
        config_error(
            config,
            "textures.object_kinds",
            "expected at least one kind, found []",
        )
    })?;
    let [sx, sy, sz] = shape.size_m();
    let frame = match shape {
        ShapeKind::Box { .. } => TextureFrame {
            height_m: sz,
            perimeter_m: sx.min(sy),
        },
        _ => TextureFrame {
            height_m: sz,
            perimeter_m: std::f64::consts::PI * sx,
        },
    };
    let texture = ObjectTexture::random(
        kind,
        (primary, secondary),
        class == ObjectClass::Cube,
        frame,
        x.min_feature_m,
        rng,
    );
    Ok((texture, name))
}

/// Points on the edges of the object's bounding box, in the world frame.
pub(crate) fn box_edge_points(object: &PlacedObject, per_edge: usize) -> Vec<Point3<f64>> {
    let aabb = object.shape.aabb_in_object();
    let corner = |i: usize| {
        Point3::new(
            if i & 1 == 0 { aabb.mins.x } else { aabb.maxs.x },
            if i & 2 == 0 { aabb.mins.y } else { aabb.maxs.y },
            if i & 4 == 0 { aabb.mins.z } else { aabb.maxs.z },
        )
    };
    let mut points = Vec::with_capacity(12 * (per_edge + 1));
    for a in 0..8usize {
        for bit in [1usize, 2, 4] {
            let b = a | bit;
            if b == a {
                continue;
            }
            let (pa, pb) = (corner(a), corner(b));
            for k in 0..=per_edge {
                let s = k as f64 / per_edge.max(1) as f64;
                points.push(object.world_from_object * (pa + (pb - pa) * s));
            }
        }
    }
    points
}

/// The box `[x_min, y_min, x_max, y_max]` (pixel coordinates) of the projection of `points`
/// (world frame); `None` when a point is behind the camera.
pub(crate) fn projected_box(
    camera: &PinholeCamera,
    camera_from_world: &Isometry3<f64>,
    points: &[Point3<f64>],
) -> Option<[f64; 4]> {
    camera.projected_box(points.iter().map(|p| camera_from_world * p))
}

/// Checks a candidate placement; returns its left-image box when acceptable.
fn acceptable(
    config: &SceneConfig,
    candidate: &PlacedObject,
    placed: &[PlacedObject],
    left_boxes: &[[f64; 4]],
    views: &[(&PinholeCamera, Isometry3<f64>); 2],
) -> Option<[f64; 4]> {
    let o = &config.objects;
    let position = candidate.world_from_object.translation.vector;
    let r = candidate.shape.footprint_radius_m();
    for other in placed {
        let d = (other.world_from_object.translation.vector - position)
            .xy()
            .norm();
        if d < r + other.shape.footprint_radius_m() + o.min_gap_m {
            return None;
        }
    }
    let geometry = ObjectGeometry::new(candidate);
    let (centre, radius) = geometry.bounding_sphere();
    for (_, camera_from_world) in views {
        let camera_centre = camera_from_world.inverse() * Point3::origin();
        if (camera_centre - centre).norm() < radius + config.camera.min_clearance_m {
            return None;
        }
    }
    let (left, left_from_world) = &views[0];
    let mid_axis =
        candidate.world_from_object * Point3::new(0.0, 0.0, 0.5 * candidate.shape.height_m());
    let uv = left.project(&(left_from_world * mid_axis))?;
    if !left.image_size.contains(&uv) {
        return None;
    }
    let edges = box_edge_points(candidate, 4);
    let left_box = projected_box(left, left_from_world, &edges)?;
    if !o.allow_truncation {
        for (camera, camera_from_world) in views {
            let b = projected_box(camera, camera_from_world, &edges)?;
            let (w, h) = (
                camera.image_size.width_px as f64,
                camera.image_size.height_px as f64,
            );
            if b[0] < 0.5 || b[1] < 0.5 || b[2] > w - 1.5 || b[3] > h - 1.5 {
                return None;
            }
        }
    }
    if !o.allow_occlusion {
        let overlaps = |a: &[f64; 4], b: &[f64; 4]| {
            a[0] <= b[2] && b[0] <= a[2] && a[1] <= b[3] && b[1] <= a[3]
        };
        if left_boxes.iter().any(|b| overlaps(b, &left_box)) {
            return None;
        }
    }
    Some(left_box)
}

/// The first object none of whose sample rays (from the left camera to points on its axis and
/// the centre of its top) reaches it before the other objects, if any.
fn first_hidden_object(
    objects: &[PlacedObject],
    world_from_left: &Isometry3<f64>,
    left: &PinholeCamera,
) -> Option<usize> {
    let geometry: Vec<ObjectGeometry> = objects.iter().map(ObjectGeometry::new).collect();
    let origin = world_from_left * Point3::origin();
    let left_from_world = world_from_left.inverse();
    (0..objects.len()).find(|&k| {
        let object = &objects[k];
        let h = object.shape.height_m();
        let visible = [0.2, 0.5, 0.8, 0.999].iter().any(|f| {
            let target = object.world_from_object * Point3::new(0.0, 0.0, f * h);
            let in_image = left
                .project(&(left_from_world * target))
                .is_some_and(|uv| left.image_size.contains(&uv));
            let Some(dir) = (target - origin).try_normalize(1e-12) else {
                return false;
            };
            let nearest = geometry
                .iter()
                .enumerate()
                .filter_map(|(i, g)| g.cast(&origin, &dir, f64::INFINITY).map(|hit| (i, hit.t)))
                .min_by(|a, b| a.1.total_cmp(&b.1));
            in_image && nearest.is_some_and(|(i, _)| i == k)
        });
        !visible
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn camera_looks_at_its_target_from_the_right_place() {
        let target = Point3::new(0.1, -0.05, 0.02);
        for (tilt, az, roll) in [(0.0, 0.0, 0.0), (0.5, 1.0, 0.1), (0.6, -2.5, -0.14)] {
            let world_from_camera = camera_pose(&target, 0.5, tilt, az, roll);
            let camera_from_world = world_from_camera.inverse();
            let t_in_camera = camera_from_world * target;
            assert!(t_in_camera.x.abs() < 1e-12 && t_in_camera.y.abs() < 1e-12);
            assert!((t_in_camera.z - 0.5).abs() < 1e-12);
            let axis = world_from_camera.rotation * Vector3::z();
            assert!(((-axis.z).acos() - tilt).abs() < 1e-9);
            // Image x is horizontal at zero roll; its tilt out of the horizontal equals the roll.
            let x_axis = world_from_camera.rotation * Vector3::x();
            if roll == 0.0 {
                assert!(x_axis.z.abs() < 1e-12);
            }
            // Up in the world is up in the image (negative image y) for moderate tilts.
            let up_in_camera = camera_from_world.rotation * Vector3::z();
            assert!(up_in_camera.y < 0.0 || tilt == 0.0);
        }
    }

    #[test]
    fn layouts_keep_objects_apart_on_the_table_and_in_view() {
        let config = SceneConfig::tabletop();
        let rig = config.build_rig().unwrap();
        for seed in 0..20 {
            let layout = draw_layout(&config, &rig, seed).unwrap();
            let n = layout.objects.len();
            let o = &config.objects;
            assert!(
                n as u32
                    >= o.cylinder.count.min
                        + o.cone.count.min
                        + o.cube.count.min
                        + o.distractor.count.min
            );
            for (i, a) in layout.objects.iter().enumerate() {
                let pa = a.world_from_object.translation.vector;
                assert_eq!(pa.z, 0.0);
                assert!(pa.x.abs() + a.shape.footprint_radius_m() <= 0.5 * layout.table_size_m[0]);
                for b in &layout.objects[i + 1..] {
                    let d = (b.world_from_object.translation.vector - pa).norm();
                    assert!(
                        d >= a.shape.footprint_radius_m()
                            + b.shape.footprint_radius_m()
                            + o.min_gap_m
                    );
                }
            }
            assert_eq!(draw_layout(&config, &rig, seed).unwrap(), layout);
        }
    }

    #[test]
    fn an_impossible_config_is_an_error_not_a_hang() {
        let mut config = SceneConfig::tabletop();
        config.objects.cube.count = super::super::config::CountRange::new(30, 30);
        config.objects.cube.side_m = super::super::config::Range::fixed(0.3);
        config.objects.max_placement_attempts = 20;
        let rig = config.build_rig().unwrap();
        let e = draw_layout(&config, &rig, 1).unwrap_err().to_string();
        assert!(e.contains("seed 1"), "{e}");
    }
}
