//! Ray casting the scene for each camera, shading, the sensor model and the ground truth.
//!
//! For each pixel centre `(x, y)` of a camera the ray is the camera's own
//! [`PinholeCamera::pixel_ray`] (so lens distortion in the images is exactly the calibration's),
//! taken into the world with the camera's pose and cast against the objects (bounding sphere,
//! then the object-frame box, then parry's solid), the table top (a parry cuboid), the floor,
//! the walls and, for rays that leave the room, a gradient backdrop.
//!
//! Shading: `albedo * (ambient + diffuse * max(0, n . l) * lit)`, where `lit` is 0 when a shadow
//! ray towards the light meets an object (or, for the floor and walls, the table). The albedo is
//! a procedural texture in surface coordinates. The sensor then blurs (Gaussian, imageproc) and
//! adds per-channel noise: the sum of four uniforms (Irwin-Hall, standard deviation
//! `noise_sigma_grey`, within 3.5 sigma) drawn from a hash of (seed, camera, x, y, channel), so
//! the result does not depend on how rayon splits the rows. Depth is the distance along the
//! camera's z axis of the pixel centre's hit; NaN where the ray sees the backdrop.

use image::{ImageBuffer, Rgb, RgbImage};
use nalgebra::{Isometry3, Point2, Point3, Vector3};
use parry3d_f64::query::{Ray, RayCast};
use parry3d_f64::shape::Cuboid;
use rayon::prelude::*;

use super::config::{SceneConfig, SensorConfig};
use super::layout::{box_edge_points, draw_layout, projected_box, Light, SceneLayout};
use super::shapes::{ObjectGeometry, ObjectHit};
use super::texture::{self, TableTexture};
use super::SimError;
use crate::geometry::{PinholeCamera, StereoRig};
use crate::io::truth::{Plane, Pose, Truth, TruthObject, SCHEMA_VERSION};

/// One camera's rendering: the RGB image and, per pixel (row-major, `y * width + x`), the depth
/// along the camera's z axis in metres (NaN where nothing was hit) and the label (object index
/// + 1; 0 for the table, floor, walls and backdrop).
#[derive(Clone, PartialEq)]
pub struct RenderedView {
    pub image: RgbImage,
    pub depth_m: Vec<f32>,
    pub labels: Vec<u8>,
}

impl std::fmt::Debug for RenderedView {
    /// Sizes only: the buffers hold millions of entries.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let labelled = self.labels.iter().filter(|l| **l > 0).count();
        let with_depth = self.depth_m.iter().filter(|d| d.is_finite()).count();
        write!(
            f,
            "RenderedView {{ {}x{}, {with_depth} pixels with depth, {labelled} labelled }}",
            self.width_px(),
            self.height_px()
        )
    }
}

impl RenderedView {
    pub fn width_px(&self) -> u32 {
        self.image.width()
    }

    pub fn height_px(&self) -> u32 {
        self.image.height()
    }

    fn index(&self, x: u32, y: u32) -> Option<usize> {
        (x < self.width_px() && y < self.height_px())
            .then(|| y as usize * self.width_px() as usize + x as usize)
    }

    /// Depth in metres at a pixel; `None` outside the image or where nothing was hit.
    pub fn depth_at(&self, x: u32, y: u32) -> Option<f32> {
        self.index(x, y)
            .and_then(|i| self.depth_m.get(i).copied())
            .filter(|d| d.is_finite())
    }

    /// Label at a pixel (object index + 1, 0 = background); `None` outside the image.
    pub fn label_at(&self, x: u32, y: u32) -> Option<u8> {
        self.index(x, y).and_then(|i| self.labels.get(i).copied())
    }
}

/// A rendered stereo scene with its exact ground truth.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderedScene {
    pub rig: StereoRig,
    pub world_from_left: Isometry3<f64>,
    pub left: RenderedView,
    pub right: RenderedView,
    pub truth: Truth,
}

/// Renders scenes of one config. Building it checks the config, builds the rig and tabulates
/// the pixel rays of both cameras (the undistortion is the costly part); rendering many seeds
/// with one `Renderer` reuses them.
#[derive(Clone)]
pub struct Renderer {
    config: SceneConfig,
    rig: StereoRig,
    /// Unit ray of each pixel centre in each camera's frame (NaN where undistortion fails);
    /// shared by the renderers [`Renderer::with_sensor`] derives.
    rays: std::sync::Arc<[Vec<Vector3<f64>>; 2]>,
}

impl std::fmt::Debug for Renderer {
    /// Without the ray tables.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Renderer")
            .field("config", &self.config.name)
            .field("rig", &self.rig)
            .finish_non_exhaustive()
    }
}

/// Renders one scene: [`Renderer::new`] then [`Renderer::render`].
pub fn render_scene(config: &SceneConfig, seed: u64) -> Result<RenderedScene, SimError> {
    Renderer::new(config)?.render(seed)
}

impl Renderer {
    pub fn new(config: &SceneConfig) -> Result<Self, SimError> {
        config.validate()?;
        let rig = config.build_rig()?;
        let rays = [pixel_rays(&rig.left), pixel_rays(&rig.right)];
        Ok(Self {
            config: config.clone(),
            rig,
            rays: std::sync::Arc::new(rays),
        })
    }

    /// The same renderer with another sensor (noise, blur, supersampling), sharing the ray
    /// tables: a data set varies the sensor from scene to scene without recomputing them.
    pub fn with_sensor(&self, sensor: SensorConfig) -> Result<Self, SimError> {
        let mut config = self.config.clone();
        config.sensor = sensor;
        config.validate()?;
        Ok(Self {
            config,
            rig: self.rig,
            rays: std::sync::Arc::clone(&self.rays),
        })
    }

    pub fn rig(&self) -> &StereoRig {
        &self.rig
    }

    pub fn config(&self) -> &SceneConfig {
        &self.config
    }

    /// Draws the scene of `seed` and renders both views. The same seed gives byte-identical
    /// results whatever the number of threads.
    pub fn render(&self, seed: u64) -> Result<RenderedScene, SimError> {
        let layout = draw_layout(&self.config, &self.rig, seed)?;
        let world = World::new(&self.config, &layout);
        let world_from_right = layout.world_from_left * self.rig.left_from_right();
        let pixel_seed = splitmix64(seed ^ 0x243f_6a88_85a3_08d3);
        let left = self.render_view(
            &world,
            &layout,
            Side::Left,
            &layout.world_from_left,
            pixel_seed,
        );
        let right = self.render_view(&world, &layout, Side::Right, &world_from_right, pixel_seed);
        let truth = self.truth(&layout, seed, [&left, &right]);
        Ok(RenderedScene {
            rig: self.rig,
            world_from_left: layout.world_from_left,
            left: left.view,
            right: right.view,
            truth,
        })
    }

    fn camera(&self, side: Side) -> &PinholeCamera {
        match side {
            Side::Left => &self.rig.left,
            Side::Right => &self.rig.right,
        }
    }

    fn render_view(
        &self,
        world: &World,
        layout: &SceneLayout,
        side: Side,
        world_from_camera: &Isometry3<f64>,
        pixel_seed: u64,
    ) -> ViewResult {
        let camera = self.camera(side);
        let (w, h) = (
            camera.image_size.width_px as usize,
            camera.image_size.height_px as usize,
        );
        let rays = &self.rays[side as usize];
        let origin = world_from_camera * Point3::origin();
        let rotation = world_from_camera.rotation.to_rotation_matrix();
        let n = world.objects.len();
        let ss = self.config.sensor.supersampling.max(1);

        let mut colour = vec![0f32; w * h * 3];
        let mut depth = vec![f32::NAN; w * h];
        let mut labels = vec![0u8; w * h];
        let silhouette_in_image = colour
            .par_chunks_mut(w * 3)
            .zip(depth.par_chunks_mut(w))
            .zip(labels.par_chunks_mut(w))
            .enumerate()
            .map(|(y, ((colour_row, depth_row), label_row))| {
                let mut silhouette = vec![0u64; n];
                for x in 0..w {
                    let Some(ray_in_camera) = rays.get(y * w + x).filter(|r| r.x.is_finite())
                    else {
                        continue;
                    };
                    let dir = rotation * ray_in_camera;
                    let hit = world.trace(&origin, &dir, Some(&mut silhouette));
                    if let Surface::Object(k) = hit.surface {
                        label_row[x] = (k + 1) as u8;
                    }
                    if hit.surface != Surface::Backdrop {
                        depth_row[x] = (hit.t * ray_in_camera.z) as f32;
                    }
                    let rgb = if ss == 1 {
                        world.shade(&origin, &dir, &hit)
                    } else {
                        let mut sum = [0f32; 3];
                        for j in 0..ss {
                            for i in 0..ss {
                                let offset = |k: u32| (k as f64 + 0.5) / ss as f64 - 0.5;
                                let uv = Point2::new(x as f64 + offset(i), y as f64 + offset(j));
                                let sub_dir = camera
                                    .pixel_ray(&uv)
                                    .map_or(dir, |r| rotation * r.into_inner());
                                let sub_hit = world.trace(&origin, &sub_dir, None);
                                let c = world.shade(&origin, &sub_dir, &sub_hit);
                                for (s, v) in sum.iter_mut().zip(c) {
                                    *s += v;
                                }
                            }
                        }
                        sum.map(|s| s / (ss * ss) as f32)
                    };
                    colour_row[3 * x..3 * x + 3].copy_from_slice(&rgb);
                }
                silhouette
            })
            .reduce(|| vec![0u64; n], add_counts);

        // The silhouette's part beyond the image border: cast against each object alone over its
        // unclipped projected box, outside the image.
        let camera_from_world = world_from_camera.inverse();
        let silhouette_outside: Vec<u64> = layout
            .objects
            .iter()
            .zip(&world.objects)
            .map(|(object, geometry)| {
                let (wi, hi) = (w as i64, h as i64);
                let region =
                    match projected_box(camera, &camera_from_world, &box_edge_points(object, 8)) {
                        Some(b) => [
                            ((b[0] - 2.0).floor() as i64).max(-wi),
                            ((b[1] - 2.0).floor() as i64).max(-hi),
                            ((b[2] + 2.0).ceil() as i64).min(2 * wi),
                            ((b[3] + 2.0).ceil() as i64).min(2 * hi),
                        ],
                        None => [-wi, -hi, 2 * wi, 2 * hi],
                    };
                (region[1]..=region[3])
                    .into_par_iter()
                    .map(|y| {
                        let mut count = 0u64;
                        for x in region[0]..=region[2] {
                            if (0..wi).contains(&x) && (0..hi).contains(&y) {
                                continue;
                            }
                            let uv = Point2::new(x as f64, y as f64);
                            if let Some(ray) = camera.pixel_ray(&uv) {
                                if geometry
                                    .cast(&origin, &(rotation * ray.into_inner()), f64::INFINITY)
                                    .is_some()
                                {
                                    count += 1;
                                }
                            }
                        }
                        count
                    })
                    .sum()
            })
            .collect();

        let image = self.sensor(colour, w as u32, h as u32, side, pixel_seed);
        ViewResult {
            view: RenderedView {
                image,
                depth_m: depth,
                labels,
            },
            silhouette_px: silhouette_in_image
                .iter()
                .zip(&silhouette_outside)
                .map(|(a, b)| a + b)
                .collect(),
        }
    }

    /// Blur, noise, quantisation to 8 bits.
    fn sensor(&self, colour: Vec<f32>, w: u32, h: u32, side: Side, pixel_seed: u64) -> RgbImage {
        let s = &self.config.sensor;
        let mut linear: ImageBuffer<Rgb<f32>, Vec<f32>> = match ImageBuffer::from_raw(w, h, colour)
        {
            Some(image) => image,
            None => ImageBuffer::new(w, h), // unreachable: the buffer has w * h * 3 entries
        };
        if s.blur_sigma_px > 0.0 {
            linear = imageproc::filter::gaussian_blur_f32(&linear, s.blur_sigma_px as f32);
        }
        let sigma = s.noise_sigma_grey as f32;
        let mut out = vec![0u8; (w * h * 3) as usize];
        out.par_chunks_mut(w as usize * 3)
            .zip(linear.as_raw().par_chunks(w as usize * 3))
            .enumerate()
            .for_each(|(y, (out_row, in_row))| {
                for (i, (o, v)) in out_row.iter_mut().zip(in_row).enumerate() {
                    let (x, channel) = (i / 3, i % 3);
                    let noise = if sigma > 0.0 {
                        sigma
                            * irwin_hall_normal(
                                pixel_seed,
                                side as u64,
                                x as u64,
                                y as u64,
                                channel as u64,
                            )
                    } else {
                        0.0
                    };
                    *o = (v * 255.0 + noise).round().clamp(0.0, 255.0) as u8;
                }
            });
        match RgbImage::from_raw(w, h, out) {
            Some(image) => image,
            None => RgbImage::new(w, h), // unreachable: the buffer has w * h * 3 entries
        }
    }

    fn truth(&self, layout: &SceneLayout, seed: u64, views: [&ViewResult; 2]) -> Truth {
        let left_from_world = layout.world_from_left.inverse();
        let fraction = self.config.objects.grasp_height_fraction;
        let stats = views.map(|v| label_stats(&v.view, layout.objects.len()));
        let objects = layout
            .objects
            .iter()
            .enumerate()
            .map(|(k, object)| {
                let left_from_object = left_from_world * object.world_from_object;
                let grasp = left_from_object * object.grasp_point_in_object(fraction);
                let axis = left_from_object.rotation * Vector3::z();
                let per_view = |v: usize| {
                    let (count, bbox) = stats[v].get(k).copied().unwrap_or((0, None));
                    let silhouette = views[v].silhouette_px.get(k).copied().unwrap_or(0);
                    let visible_fraction = if silhouette > 0 {
                        count as f64 / silhouette as f64
                    } else {
                        0.0
                    };
                    (count, bbox, visible_fraction)
                };
                let (left_count, box_left_px, left_fraction) = per_view(0);
                let (right_count, box_right_px, right_fraction) = per_view(1);
                TruthObject {
                    id: k as u32,
                    class: object.class,
                    shape: object.shape.shape(),
                    grasp_point_in_left_m: [grasp.x, grasp.y, grasp.z],
                    pose_in_left: Pose::from_isometry(&left_from_object),
                    size_m: object.shape.size_m(),
                    radius_m: object.shape.radius_m(),
                    height_m: object.shape.height_m(),
                    axis_in_left: [axis.x, axis.y, axis.z],
                    box_left_px,
                    box_right_px,
                    visible_fraction_left: left_fraction,
                    visible_fraction_right: right_fraction,
                    visible_pixels_left: left_count,
                    visible_pixels_right: right_count,
                    colour: object.colour_name.clone(),
                    colour_rgb: object
                        .texture
                        .primary
                        .map(|c| (c * 255.0).round().clamp(0.0, 255.0) as u8),
                    texture: object.texture.kind.name().to_string(),
                }
            })
            .collect();
        let up_in_left = nalgebra::Unit::new_normalize(left_from_world.rotation * Vector3::z());
        let table_point_in_left = left_from_world * Point3::origin();
        let light = left_from_world.rotation * layout.light.towards_light_in_world.into_inner();
        let size = self.rig.image_size();
        Truth {
            schema_version: SCHEMA_VERSION,
            scene: self.config.name.clone(),
            seed,
            image_size_px: [size.width_px, size.height_px],
            rig_file: super::RIG_FILE.to_string(),
            world_from_left: Pose::from_isometry(&layout.world_from_left),
            table_plane_in_left: Plane::from_point_normal(&table_point_in_left, &up_in_left),
            table_size_m: layout.table_size_m,
            table_texture: layout.table_texture.name().to_string(),
            light_direction_in_left: [light.x, light.y, light.z],
            objects,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Side {
    Left = 0,
    Right = 1,
}

struct ViewResult {
    view: RenderedView,
    /// Per object: pixels of the unoccluded silhouette, inside and beyond the image.
    silhouette_px: Vec<u64>,
}

fn add_counts(mut a: Vec<u64>, b: Vec<u64>) -> Vec<u64> {
    for (x, y) in a.iter_mut().zip(b) {
        *x += y;
    }
    a
}

/// Per object: visible pixel count and the box of visible pixels in pixel-edge coordinates.
fn label_stats(view: &RenderedView, n: usize) -> Vec<(u64, Option<[f64; 4]>)> {
    let w = view.width_px() as usize;
    let mut count = vec![0u64; n];
    let mut bounds = vec![[usize::MAX, usize::MAX, 0, 0]; n];
    for (i, &label) in view.labels.iter().enumerate() {
        let Some(k) = (label as usize).checked_sub(1) else {
            continue;
        };
        if let (Some(c), Some(b)) = (count.get_mut(k), bounds.get_mut(k)) {
            let (x, y) = (i % w, i / w);
            *c += 1;
            *b = [b[0].min(x), b[1].min(y), b[2].max(x), b[3].max(y)];
        }
    }
    count
        .iter()
        .zip(&bounds)
        .map(|(&c, b)| {
            let bbox = (c > 0).then(|| {
                [
                    b[0] as f64 - 0.5,
                    b[1] as f64 - 0.5,
                    b[2] as f64 + 0.5,
                    b[3] as f64 + 0.5,
                ]
            });
            (c, bbox)
        })
        .collect()
}

/// Unit rays of all pixel centres, row-major; NaN where undistortion does not converge.
fn pixel_rays(camera: &PinholeCamera) -> Vec<Vector3<f64>> {
    let (w, h) = (
        camera.image_size.width_px as usize,
        camera.image_size.height_px as usize,
    );
    let mut rays = vec![Vector3::repeat(f64::NAN); w * h];
    rays.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, r) in row.iter_mut().enumerate() {
            if let Some(ray) = camera.pixel_ray(&Point2::new(x as f64, y as f64)) {
                *r = ray.into_inner();
            }
        }
    });
    rays
}

/// What a ray hit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Surface {
    Object(usize),
    TableTop,
    TableEdge,
    Floor,
    Wall,
    Backdrop,
}

#[derive(Debug, Clone, Copy)]
struct Hit {
    t: f64,
    surface: Surface,
    /// World-frame unit normal (outward for objects and the table).
    normal: Vector3<f64>,
    object: Option<ObjectHit>,
}

/// The scene as the ray caster sees it.
struct World {
    objects: Vec<ObjectGeometry>,
    table: Cuboid,
    table_centre: Point3<f64>,
    table_texture: TableTexture,
    floor_z_m: f64,
    room_half_size_m: f64,
    wall_top_z_m: f64,
    light: Light,
    shadows: bool,
    floor_seed: u32,
    wall_seed: u32,
}

impl World {
    fn new(config: &SceneConfig, layout: &SceneLayout) -> Self {
        let t = &config.table;
        Self {
            objects: layout.objects.iter().map(ObjectGeometry::new).collect(),
            table: Cuboid::new(Vector3::new(
                0.5 * layout.table_size_m[0],
                0.5 * layout.table_size_m[1],
                0.5 * t.thickness_m,
            )),
            table_centre: Point3::new(0.0, 0.0, -0.5 * t.thickness_m),
            table_texture: layout.table_texture,
            floor_z_m: t.floor_z_m,
            room_half_size_m: t.room_half_size_m,
            wall_top_z_m: t.wall_top_z_m,
            light: layout.light,
            shadows: config.lighting.shadows,
            floor_seed: layout.floor_seed,
            wall_seed: layout.wall_seed,
        }
    }

    /// The nearest hit of the ray `origin + t dir` (world frame, unit `dir`). With
    /// `silhouette`, every object the ray meets at all is counted there (occluded or not).
    fn trace(
        &self,
        origin: &Point3<f64>,
        dir: &Vector3<f64>,
        mut silhouette: Option<&mut Vec<u64>>,
    ) -> Hit {
        let mut best = Hit {
            t: f64::INFINITY,
            surface: Surface::Backdrop,
            normal: -dir,
            object: None,
        };
        for (k, object) in self.objects.iter().enumerate() {
            let max_t = if silhouette.is_some() {
                f64::INFINITY
            } else {
                best.t
            };
            if let Some(hit) = object.cast(origin, dir, max_t) {
                if let Some(count) = silhouette.as_deref_mut().and_then(|s| s.get_mut(k)) {
                    *count += 1;
                }
                if hit.t < best.t {
                    best = Hit {
                        t: hit.t,
                        surface: Surface::Object(k),
                        normal: object.normal_in_world(&hit),
                        object: Some(hit),
                    };
                }
            }
        }
        let ray_in_table = Ray::new(origin - self.table_centre.coords, *dir);
        if let Some(hit) = self
            .table
            .cast_local_ray_and_get_normal(&ray_in_table, best.t, true)
        {
            if hit.time_of_impact < best.t {
                best = Hit {
                    t: hit.time_of_impact,
                    surface: if hit.normal.z > 0.5 {
                        Surface::TableTop
                    } else {
                        Surface::TableEdge
                    },
                    normal: hit.normal,
                    object: None,
                };
            }
        }
        if best.surface != Surface::Backdrop {
            return best;
        }
        // The room: floor, four walls, open above the walls.
        let r = self.room_half_size_m;
        let mut t_wall = f64::INFINITY;
        let mut wall_normal = Vector3::zeros();
        for axis in 0..2 {
            let d = dir[axis];
            if d.abs() > 1e-12 {
                let plane = r * d.signum();
                let t = (plane - origin[axis]) / d;
                if t > 0.0 && t < t_wall {
                    t_wall = t;
                    wall_normal = Vector3::zeros();
                    wall_normal[axis] = -d.signum();
                }
            }
        }
        let t_floor = if dir.z < 0.0 {
            (self.floor_z_m - origin.z) / dir.z
        } else {
            f64::INFINITY
        };
        if t_floor > 0.0 && t_floor <= t_wall {
            return Hit {
                t: t_floor,
                surface: Surface::Floor,
                normal: Vector3::z(),
                object: None,
            };
        }
        if t_wall.is_finite() && origin.z + t_wall * dir.z <= self.wall_top_z_m {
            return Hit {
                t: t_wall,
                surface: Surface::Wall,
                normal: wall_normal,
                object: None,
            };
        }
        best
    }

    /// Whether the point is in the shadow of an object (or, for the floor and walls, of the
    /// table). Objects are convex, so one never shadows itself where it faces the light.
    fn in_shadow(&self, p: &Point3<f64>, normal: &Vector3<f64>, surface: Surface) -> bool {
        let l = self.light.towards_light_in_world.into_inner();
        let origin = p + normal * 1e-7;
        let blocked_by_object =
            self.objects.iter().enumerate().any(|(k, o)| {
                surface != Surface::Object(k) && o.blocks(&origin, &l, f64::INFINITY)
            });
        blocked_by_object
            || (matches!(surface, Surface::Floor | Surface::Wall)
                && self.table.intersects_local_ray(
                    &Ray::new(origin - self.table_centre.coords, l),
                    f64::INFINITY,
                ))
    }

    /// Radiance (RGB, about [0, 1]) seen along the ray.
    fn shade(&self, origin: &Point3<f64>, dir: &Vector3<f64>, hit: &Hit) -> [f32; 3] {
        let p = origin + dir * hit.t;
        let albedo = match hit.surface {
            Surface::Backdrop => return texture::backdrop_radiance(dir),
            Surface::Object(k) => match (self.objects.get(k), &hit.object) {
                (Some(o), Some(h)) => o.texture.albedo(&o.surface_point(h)),
                _ => [0.5; 3],
            },
            Surface::TableTop => self.table_texture.albedo_top(p.x, p.y),
            Surface::TableEdge => self.table_texture.albedo_edge(&p),
            Surface::Floor => texture::floor_albedo(p.x, p.y, self.floor_seed),
            Surface::Wall => texture::wall_albedo(&p, self.wall_seed),
        };
        let mut n = hit.normal;
        if n.dot(dir) > 0.0 {
            n = -n;
        }
        let n_dot_l = n.dot(&self.light.towards_light_in_world) as f32;
        let lit = if n_dot_l > 0.0 && !(self.shadows && self.in_shadow(&p, &n, hit.surface)) {
            n_dot_l
        } else {
            0.0
        };
        let k = self.light.ambient + self.light.diffuse * lit;
        albedo.map(|a| a * k)
    }
}

/// The splitmix64 finaliser: a strong 64-bit mix.
fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A standard normal approximated by the sum of four uniforms from one hash of
/// `(seed, camera, x, y, channel)`: `(U1 + U2 + U3 + U4 - 2) * sqrt(3)`, unit variance.
fn irwin_hall_normal(seed: u64, camera: u64, x: u64, y: u64, channel: u64) -> f32 {
    let h = splitmix64(seed ^ splitmix64((camera << 62) ^ (channel << 60) ^ (y << 30) ^ x));
    let u = |shift: u32| ((h >> shift) & 0xffff) as f32 * (1.0 / 65536.0) + 0.5 / 65536.0;
    (u(0) + u(16) + u(32) + u(48) - 2.0) * 3f32.sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pixel_noise_has_unit_variance_and_no_correlation_between_neighbours() {
        let n = 200_000u64;
        let (mut sum, mut sum2, mut cross) = (0f64, 0f64, 0f64);
        let mut previous = 0f64;
        for i in 0..n {
            let z = irwin_hall_normal(42, 0, i % 1000, i / 1000, 0) as f64;
            sum += z;
            sum2 += z * z;
            cross += z * previous;
            previous = z;
        }
        let mean = sum / n as f64;
        let var = sum2 / n as f64 - mean * mean;
        // Standard errors: mean 1/sqrt(n) = 0.0022, variance sqrt(2/n) ~ 0.0032 (Irwin-Hall is
        // lighter-tailed than a normal, so less); allow 5 of them.
        assert!(mean.abs() < 0.012, "mean {mean}");
        assert!((var - 1.0).abs() < 0.016, "variance {var}");
        assert!((cross / n as f64).abs() < 0.012);
    }
}
