//! Object shapes and their ray casting (parry3d-f64).
//!
//! Every object has a frame whose origin is the centre of its base on the table and whose z axis
//! is its axis (up); x is along a face normal for boxes and along the long axis for a capsule
//! lying on the table. `size_m` gives the extents along x, y, z of that frame. parry's cylinders
//! and cones have their axis along their local y (cone apex at `+half_height`), so each solid
//! carries the fixed `object_from_shape` transform from parry's frame to the object frame.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector2, Vector3};
use parry3d_f64::bounding_volume::Aabb;
use parry3d_f64::query::{Ray, RayCast};
use parry3d_f64::shape::{Ball, Capsule, Cone, Cuboid, Cylinder};

use super::texture::{Face, ObjectTexture, SurfacePoint};
use crate::io::truth::{ObjectClass, Shape};

/// The shape and size of an object, in its own frame (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ShapeKind {
    Cylinder {
        radius_m: f64,
        height_m: f64,
    },
    /// Base radius at z = 0, apex at z = height.
    Cone {
        radius_m: f64,
        height_m: f64,
    },
    /// A box `[x, y, z]` standing on its base.
    Box {
        size_m: [f64; 3],
    },
    Sphere {
        radius_m: f64,
    },
    /// A capsule lying on the table along the object's x axis; `length_m` is end to end.
    Capsule {
        radius_m: f64,
        length_m: f64,
    },
}

impl ShapeKind {
    /// The truth.json name of the shape.
    pub fn shape(&self) -> Shape {
        match self {
            Self::Cylinder { .. } => Shape::Cylinder,
            Self::Cone { .. } => Shape::Cone,
            Self::Box { .. } => Shape::Box,
            Self::Sphere { .. } => Shape::Sphere,
            Self::Capsule { .. } => Shape::Capsule,
        }
    }

    /// Extents `[x, y, z]` in the object frame, in metres.
    pub fn size_m(&self) -> [f64; 3] {
        match *self {
            Self::Cylinder { radius_m, height_m } | Self::Cone { radius_m, height_m } => {
                [2.0 * radius_m, 2.0 * radius_m, height_m]
            }
            Self::Box { size_m } => size_m,
            Self::Sphere { radius_m } => [2.0 * radius_m; 3],
            Self::Capsule { radius_m, length_m } => [length_m, 2.0 * radius_m, 2.0 * radius_m],
        }
    }

    pub fn height_m(&self) -> f64 {
        self.size_m()[2]
    }

    /// The radius of round shapes (base radius for cones).
    pub fn radius_m(&self) -> Option<f64> {
        match *self {
            Self::Cylinder { radius_m, .. }
            | Self::Cone { radius_m, .. }
            | Self::Sphere { radius_m }
            | Self::Capsule { radius_m, .. } => Some(radius_m),
            Self::Box { .. } => None,
        }
    }

    /// Radius of the disc, about the origin in the table plane, that holds the footprint.
    pub fn footprint_radius_m(&self) -> f64 {
        let [x, y, _] = self.size_m();
        match self {
            Self::Box { .. } => 0.5 * (x * x + y * y).sqrt(),
            _ => 0.5 * x.max(y),
        }
    }

    /// The outward unit normal (object frame) of the face nearest to a point on or near the
    /// surface; on an edge, the normal of one of the faces that meet there.
    pub fn outward_normal(&self, p: &Point3<f64>) -> Vector3<f64> {
        let radial = |x: f64, y: f64| {
            Vector2::new(x, y)
                .try_normalize(1e-15)
                .unwrap_or_else(Vector2::x)
        };
        match *self {
            Self::Cylinder { radius_m, height_m } => {
                let rho = (p.x * p.x + p.y * p.y).sqrt();
                let (side, top, bottom) =
                    ((rho - radius_m).abs(), (p.z - height_m).abs(), p.z.abs());
                if side <= top && side <= bottom {
                    let r = radial(p.x, p.y);
                    Vector3::new(r.x, r.y, 0.0)
                } else if top <= bottom {
                    Vector3::z()
                } else {
                    -Vector3::z()
                }
            }
            Self::Cone { radius_m, height_m } => {
                let rho = (p.x * p.x + p.y * p.y).sqrt();
                // Distance to the slanted line through (r, 0) and (0, h) in the (rho, z) plane.
                let slant = Vector2::new(height_m, radius_m).normalize();
                let side = (Vector2::new(rho - radius_m, p.z).dot(&slant)).abs();
                if side <= p.z.abs() {
                    let r = radial(p.x, p.y);
                    Vector3::new(r.x * slant.x, r.y * slant.x, slant.y)
                } else {
                    -Vector3::z()
                }
            }
            Self::Box { size_m } => {
                let c = [p.x, p.y, p.z - 0.5 * size_m[2]];
                let mut best = (f64::INFINITY, Vector3::z());
                for axis in 0..3 {
                    let gap = (c[axis].abs() - 0.5 * size_m[axis]).abs();
                    if gap < best.0 {
                        let mut n = Vector3::zeros();
                        n[axis] = if c[axis] >= 0.0 { 1.0 } else { -1.0 };
                        best = (gap, n);
                    }
                }
                best.1
            }
            Self::Sphere { radius_m } => (p - Point3::new(0.0, 0.0, radius_m))
                .try_normalize(1e-15)
                .unwrap_or_else(Vector3::z),
            Self::Capsule { radius_m, length_m } => {
                let half = 0.5 * length_m - radius_m;
                (p - Point3::new(p.x.clamp(-half, half), 0.0, radius_m))
                    .try_normalize(1e-15)
                    .unwrap_or_else(Vector3::z)
            }
        }
    }

    /// Signed distance from a point (object frame) to the surface, in metres: negative inside.
    /// Exact (the Euclidean distance to the nearest surface point) for every shape.
    pub fn signed_distance_m(&self, p: &Point3<f64>) -> f64 {
        match *self {
            Self::Cylinder { radius_m, height_m } => {
                let radial = (p.x * p.x + p.y * p.y).sqrt() - radius_m;
                let axial = (p.z - 0.5 * height_m).abs() - 0.5 * height_m;
                let outside = Vector3::new(radial.max(0.0), axial.max(0.0), 0.0).norm();
                outside + radial.max(axial).min(0.0)
            }
            Self::Cone { radius_m, height_m } => {
                // Distance to the slanted side (in the half-plane through the axis) and to the base.
                let q = Vector2::new((p.x * p.x + p.y * p.y).sqrt(), p.z);
                let a = Vector2::new(radius_m, 0.0);
                let b = Vector2::new(0.0, height_m);
                let ab = b - a;
                let s = ((q - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
                let side = (q - (a + ab * s)).norm();
                let base = if q.x <= radius_m {
                    p.z.abs()
                } else {
                    f64::INFINITY
                };
                let inside = p.z >= 0.0 && q.x <= radius_m * (1.0 - p.z / height_m);
                let d = side.min(base);
                if inside {
                    -d
                } else {
                    d
                }
            }
            Self::Box { size_m } => {
                let c = p - Point3::new(0.0, 0.0, 0.5 * size_m[2]);
                let q = c.map(f64::abs) - Vector3::from(size_m) * 0.5;
                q.map(|v| v.max(0.0)).norm() + q.max().min(0.0)
            }
            Self::Sphere { radius_m } => (p - Point3::new(0.0, 0.0, radius_m)).norm() - radius_m,
            Self::Capsule { radius_m, length_m } => {
                let half = 0.5 * length_m - radius_m;
                let x = p.x.clamp(-half, half);
                (p - Point3::new(x, 0.0, radius_m)).norm() - radius_m
            }
        }
    }

    /// The bounding box in the object frame.
    pub fn aabb_in_object(&self) -> Aabb {
        let [x, y, z] = self.size_m();
        Aabb::new(
            Point3::new(-0.5 * x, -0.5 * y, 0.0),
            Point3::new(0.5 * x, 0.5 * y, z),
        )
    }
}

/// An object as placed in a scene.
#[derive(Debug, Clone, PartialEq)]
pub struct PlacedObject {
    pub class: ObjectClass,
    pub shape: ShapeKind,
    pub world_from_object: Isometry3<f64>,
    pub texture: ObjectTexture,
    /// The palette entry the main colour came from.
    pub colour_name: String,
}

impl PlacedObject {
    /// The grasp point: on the axis at `fraction` of the height, in the object frame.
    pub fn grasp_point_in_object(&self, fraction: f64) -> Point3<f64> {
        Point3::new(0.0, 0.0, fraction * self.shape.height_m())
    }
}

/// How far before the bounding box GJK's rays start, in metres.
const GJK_START_MARGIN_M: f64 = 1e-4;

/// A parry solid in its own (shape) frame.
#[derive(Debug, Clone)]
enum Solid {
    Cylinder(Cylinder),
    Cone(Cone),
    Cuboid(Cuboid),
    Ball(Ball),
    Capsule(Capsule),
}

impl Solid {
    /// The time of impact of a ray in the shape frame (parry's normals are not used: at a zero
    /// time of impact they are unreliable, and the analytic ones are exact).
    fn cast(&self, ray: &Ray, max_t: f64) -> Option<f64> {
        match self {
            Self::Cylinder(s) => s.cast_local_ray(ray, max_t, true),
            Self::Cone(s) => s.cast_local_ray(ray, max_t, true),
            Self::Cuboid(s) => s.cast_local_ray(ray, max_t, true),
            Self::Ball(s) => s.cast_local_ray(ray, max_t, true),
            Self::Capsule(s) => s.cast_local_ray(ray, max_t, true),
        }
    }

    fn intersects(&self, ray: &Ray, max_t: f64) -> bool {
        match self {
            Self::Cylinder(s) => s.intersects_local_ray(ray, max_t),
            Self::Cone(s) => s.intersects_local_ray(ray, max_t),
            Self::Cuboid(s) => s.intersects_local_ray(ray, max_t),
            Self::Ball(s) => s.intersects_local_ray(ray, max_t),
            Self::Capsule(s) => s.intersects_local_ray(ray, max_t),
        }
    }
}

/// Where a ray met an object.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ObjectHit {
    /// Distance along the (unit) ray, in metres.
    pub t: f64,
    pub p_in_object: Point3<f64>,
    /// Outward unit normal in the object frame.
    pub normal_in_object: Vector3<f64>,
}

/// An object ready for ray casting: frames, bounds and the parry solid.
#[derive(Debug, Clone)]
pub(crate) struct ObjectGeometry {
    pub shape: ShapeKind,
    pub texture: ObjectTexture,
    pub world_from_object: Isometry3<f64>,
    object_from_world: Isometry3<f64>,
    /// Object frame to parry's frame (`object_from_shape` is a translation, and a rotation
    /// taking y to z for cylinders and cones).
    shape_from_object: Isometry3<f64>,
    aabb_in_object: Aabb,
    sphere_centre_in_world: Point3<f64>,
    sphere_radius_m: f64,
    solid: Solid,
}

impl ObjectGeometry {
    pub fn new(object: &PlacedObject) -> Self {
        let shape = object.shape;
        let size = shape.size_m();
        let up = |z: f64| Translation3::new(0.0, 0.0, z);
        // Rx(+90 deg) takes parry's y axis to the object's z axis.
        let y_to_z =
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2);
        let (solid, object_from_shape) = match shape {
            ShapeKind::Cylinder { radius_m, height_m } => (
                Solid::Cylinder(Cylinder::new(0.5 * height_m, radius_m)),
                Isometry3::from_parts(up(0.5 * height_m), y_to_z),
            ),
            ShapeKind::Cone { radius_m, height_m } => (
                Solid::Cone(Cone::new(0.5 * height_m, radius_m)),
                Isometry3::from_parts(up(0.5 * height_m), y_to_z),
            ),
            ShapeKind::Box { size_m } => (
                Solid::Cuboid(Cuboid::new(Vector3::from(size_m) * 0.5)),
                Isometry3::from_parts(up(0.5 * size_m[2]), UnitQuaternion::identity()),
            ),
            ShapeKind::Sphere { radius_m } => (
                Solid::Ball(Ball::new(radius_m)),
                Isometry3::from_parts(up(radius_m), UnitQuaternion::identity()),
            ),
            ShapeKind::Capsule { radius_m, length_m } => (
                Solid::Capsule(Capsule::new_x(0.5 * length_m - radius_m, radius_m)),
                Isometry3::from_parts(up(radius_m), UnitQuaternion::identity()),
            ),
        };
        let half = Vector3::from(size) * 0.5;
        let centre_in_object = Point3::new(0.0, 0.0, half.z);
        Self {
            shape,
            texture: object.texture,
            world_from_object: object.world_from_object,
            object_from_world: object.world_from_object.inverse(),
            shape_from_object: object_from_shape.inverse(),
            aabb_in_object: shape.aabb_in_object(),
            sphere_centre_in_world: object.world_from_object * centre_in_object,
            // Slightly enlarged so round-off never culls a grazing hit that parry would find.
            sphere_radius_m: half.norm() * (1.0 + 1e-9) + 1e-9,
            solid,
        }
    }

    /// Bounding sphere (centre in world, radius in metres).
    pub fn bounding_sphere(&self) -> (Point3<f64>, f64) {
        (self.sphere_centre_in_world, self.sphere_radius_m)
    }

    /// Whether the ray `origin + t dir` (unit `dir`, world frame) can meet the bounding sphere
    /// at some `t` in `[0, max_t]`: `|o + t d - c|^2 <= r^2`.
    #[inline]
    pub fn may_hit(&self, origin: &Point3<f64>, dir: &Vector3<f64>, max_t: f64) -> bool {
        let oc = self.sphere_centre_in_world - origin;
        let tca = oc.dot(dir);
        let d2 = oc.norm_squared() - tca * tca;
        let r2 = self.sphere_radius_m * self.sphere_radius_m;
        if d2 > r2 {
            return false;
        }
        let thc = (r2 - d2).sqrt();
        tca + thc >= 0.0 && tca - thc <= max_t
    }

    /// The nearest hit of the ray (world frame, unit `dir`) with this object, up to `max_t`.
    pub fn cast(&self, origin: &Point3<f64>, dir: &Vector3<f64>, max_t: f64) -> Option<ObjectHit> {
        if !self.may_hit(origin, dir, max_t) {
            return None;
        }
        let ray_in_object = Ray::new(
            self.object_from_world * origin,
            self.object_from_world.rotation * dir,
        );
        let t_box = self
            .aabb_in_object
            .cast_local_ray(&ray_in_object, max_t, true)?;
        // GJK starts just before the box's entry point (fewer iterations than from the far
        // camera), outside the solid even where the solid touches its box.
        let t_start = (t_box - GJK_START_MARGIN_M).max(0.0);
        let ray_in_shape = Ray::new(
            self.shape_from_object * ray_in_object.point_at(t_start),
            self.shape_from_object.rotation * ray_in_object.dir,
        );
        let t_local = self.solid.cast(&ray_in_shape, max_t - t_start)?;
        let t_gjk = t_start + t_local;
        let t = match self.solid {
            Solid::Cylinder(_) | Solid::Cone(_) | Solid::Capsule(_) => {
                refine_hit(&self.shape, &ray_in_object, t_gjk)?
            }
            Solid::Cuboid(_) | Solid::Ball(_) => t_gjk,
        };
        let p_in_object = ray_in_object.point_at(t);
        Some(ObjectHit {
            t,
            p_in_object,
            normal_in_object: self.shape.outward_normal(&p_in_object),
        })
    }

    /// Whether the ray meets this object at some `t` in `[0, max_t]` (shadow rays).
    pub fn blocks(&self, origin: &Point3<f64>, dir: &Vector3<f64>, max_t: f64) -> bool {
        if !self.may_hit(origin, dir, max_t) {
            return false;
        }
        let ray_in_object = Ray::new(
            self.object_from_world * origin,
            self.object_from_world.rotation * dir,
        );
        let Some(t_box) = self
            .aabb_in_object
            .cast_local_ray(&ray_in_object, max_t, true)
        else {
            return false;
        };
        let t_start = (t_box - GJK_START_MARGIN_M).max(0.0);
        let ray_in_shape = Ray::new(
            self.shape_from_object * ray_in_object.point_at(t_start),
            self.shape_from_object.rotation * ray_in_object.dir,
        );
        self.solid.intersects(&ray_in_shape, max_t - t_start)
    }

    /// The outward normal in the world frame.
    pub fn normal_in_world(&self, hit: &ObjectHit) -> Vector3<f64> {
        self.world_from_object.rotation * hit.normal_in_object
    }

    /// Surface coordinates of a hit, for texturing (see [`SurfacePoint`]).
    pub fn surface_point(&self, hit: &ObjectHit) -> SurfacePoint {
        let p = hit.p_in_object;
        let n = hit.normal_in_object;
        let (face, u_m, v_m) = match self.shape {
            ShapeKind::Cylinder { radius_m, .. } | ShapeKind::Cone { radius_m, .. } => {
                if n.z > 0.7 {
                    (Face::Top, p.x, p.y)
                } else if n.z < -0.7 {
                    (Face::Bottom, p.x, -p.y)
                } else {
                    (Face::Side, radius_m * p.y.atan2(p.x), p.z)
                }
            }
            ShapeKind::Box { .. } => {
                let a = n.map(f64::abs);
                if a.z >= a.x && a.z >= a.y {
                    if n.z > 0.0 {
                        (Face::Top, p.x, p.y)
                    } else {
                        (Face::Bottom, p.x, -p.y)
                    }
                } else if a.x >= a.y {
                    if n.x > 0.0 {
                        (Face::BoxSide(0), p.y, p.z)
                    } else {
                        (Face::BoxSide(1), -p.y, p.z)
                    }
                } else if n.y > 0.0 {
                    (Face::BoxSide(2), -p.x, p.z)
                } else {
                    (Face::BoxSide(3), p.x, p.z)
                }
            }
            ShapeKind::Sphere { radius_m } => (Face::Side, radius_m * p.y.atan2(p.x), p.z),
            ShapeKind::Capsule { radius_m, .. } => {
                (Face::Side, radius_m * (p.z - radius_m).atan2(p.y), p.x)
            }
        };
        SurfacePoint {
            face,
            u_m,
            v_m,
            p_in_object: p,
        }
    }
}

/// Polishes GJK's hit parameter of a ray (object frame, unit direction) on the analytic signed
/// distance `f(t) = sdf(o + t d)`, or finds that the ray misses. parry casts rays on cylinders,
/// cones and capsules by GJK, which stops between 1e-8 m and a few micrometres from the surface
/// and counts rays that pass that close as hits; the depth maps promise 1e-6 m.
///
/// Fast path: the secant method from `t` and `t + f(t)` (Newton's step with slope -1, towards
/// the entry point whichever side of the surface GJK stopped). When it does not reach the
/// surface (grazing rays), `f` is minimised along the ray by golden section over 1 mm around
/// GJK's value (the signed distance of a convex solid is convex along a line): a positive
/// minimum is a miss; otherwise the entry point is bracketed and bisected.
fn refine_hit(shape: &ShapeKind, ray: &Ray, t_gjk: f64) -> Option<f64> {
    const ON_SURFACE_M: f64 = 1e-12;
    const WINDOW_M: f64 = 1e-3;
    let f = |t: f64| shape.signed_distance_m(&ray.point_at(t));
    let f_gjk = f(t_gjk);
    if f_gjk.abs() <= ON_SURFACE_M {
        return Some(t_gjk);
    }
    let (mut t0, mut f0) = (t_gjk, f_gjk);
    let mut t1 = t_gjk + f_gjk;
    let mut f1 = f(t1);
    for _ in 0..8 {
        if f1.abs() <= ON_SURFACE_M || f1 == f0 {
            break;
        }
        let t2 = t1 - f1 * (t1 - t0) / (f1 - f0);
        (t0, f0) = (t1, f1);
        t1 = t2;
        f1 = f(t1);
    }
    if f1.abs() <= ON_SURFACE_M && (t1 - t_gjk).abs() < WINDOW_M && t1 >= 0.0 {
        return Some(t1);
    }
    // Robust path: minimise the convex f over the window.
    let (mut lo, mut hi) = ((t_gjk - WINDOW_M).max(0.0), t_gjk + WINDOW_M);
    let ratio = 0.5 * (5f64.sqrt() - 1.0);
    let (mut a, mut b) = (hi - ratio * (hi - lo), lo + ratio * (hi - lo));
    let (mut fa, mut fb) = (f(a), f(b));
    // 60 golden steps shrink the window below 1e-15 m; the count also bounds the loop when
    // round-off stops the window from shrinking.
    for _ in 0..60 {
        if fa <= 0.0 || fb <= 0.0 || hi - lo <= 1e-12 {
            break;
        }
        if fa < fb {
            hi = b;
            (b, fb) = (a, fa);
            a = hi - ratio * (hi - lo);
            fa = f(a);
        } else {
            lo = a;
            (a, fa) = (b, fb);
            b = lo + ratio * (hi - lo);
            fb = f(b);
        }
    }
    let t_inside = if fa <= 0.0 {
        a
    } else if fb <= 0.0 {
        b
    } else {
        return None; // the ray passes outside the solid
    };
    // Bisect the entry point between the window's start (outside) and a point inside.
    let mut outside = (t_gjk - WINDOW_M).max(0.0);
    if f(outside) <= 0.0 {
        return Some(t_gjk); // starts inside: not a ray from a camera outside the object
    }
    let mut inside = t_inside;
    for _ in 0..60 {
        if inside - outside <= 1e-13 {
            break;
        }
        let mid = 0.5 * (inside + outside);
        if f(mid) > 0.0 {
            outside = mid;
        } else {
            inside = mid;
        }
    }
    Some(inside)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::texture::{TextureFrame, TextureKind};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn object(shape: ShapeKind, world_from_object: Isometry3<f64>) -> ObjectGeometry {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let texture = ObjectTexture::random(
            TextureKind::Flat,
            ([0.5; 3], [0.5; 3]),
            false,
            TextureFrame {
                height_m: 0.1,
                perimeter_m: 0.1,
            },
            0.002,
            &mut rng,
        );
        ObjectGeometry::new(&PlacedObject {
            class: ObjectClass::Distractor,
            shape,
            world_from_object,
            texture,
            colour_name: "grey".into(),
        })
    }

    /// Hits (parry's, polished for cylinders, cones and capsules) lie on the analytic surface, far
    /// inside the 1e-6 m the depth maps promise, for rays from all around.
    #[test]
    fn hits_lie_on_the_analytic_surface() {
        let pose = Isometry3::from_parts(
            Translation3::new(0.1, -0.05, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.7),
        );
        let shapes = [
            ShapeKind::Cylinder {
                radius_m: 0.03,
                height_m: 0.12,
            },
            ShapeKind::Cone {
                radius_m: 0.04,
                height_m: 0.09,
            },
            ShapeKind::Box {
                size_m: [0.05, 0.05, 0.04],
            },
            ShapeKind::Sphere { radius_m: 0.025 },
            ShapeKind::Capsule {
                radius_m: 0.012,
                length_m: 0.07,
            },
        ];
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for shape in shapes {
            let g = object(shape, pose);
            let mut hits = 0;
            let mut worst: f64 = 0.0;
            for _ in 0..4000 {
                // Camera somewhere above the table, aiming near the object.
                let dir_up = Vector3::new(
                    rng.gen_range(-1.0..1.0),
                    rng.gen_range(-1.0..1.0),
                    rng.gen_range(0.05..1.0),
                )
                .normalize();
                let origin = g.sphere_centre_in_world + dir_up * rng.gen_range(0.3..0.8);
                let target = g.sphere_centre_in_world
                    + Vector3::new(
                        rng.gen_range(-0.06..0.06),
                        rng.gen_range(-0.06..0.06),
                        rng.gen_range(-0.06..0.06),
                    );
                let dir = (target - origin).normalize();
                if let Some(hit) = g.cast(&origin, &dir, f64::INFINITY) {
                    hits += 1;
                    let p_in_object = g.object_from_world * (origin + dir * hit.t);
                    assert!((p_in_object - hit.p_in_object).norm() < 1e-12);
                    worst = worst.max(shape.signed_distance_m(&hit.p_in_object).abs());
                    assert!(g.blocks(&origin, &dir, f64::INFINITY));
                }
            }
            assert!(hits > 300, "{shape:?}: only {hits} hits");
            // Polished hits are exact to round-off (1e-16 relative at 0.5 m); 1e-12 m leaves room.
            assert!(
                worst < 1e-12,
                "{shape:?}: worst distance to surface {worst:e} m"
            );
        }
    }

    /// The signed distance is zero on points built from each surface's parametrisation, negative
    /// inside and equal to the offset along the outward normal just outside a face.
    #[test]
    fn signed_distance_vanishes_on_parametrised_surfaces() {
        let (r, h) = (0.03, 0.1);
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for _ in 0..200 {
            let a = rng.gen_range(0.0..std::f64::consts::TAU);
            let s: f64 = rng.gen_range(0.01..0.99);
            let (c, sn) = (a.cos(), a.sin());
            let cylinder = ShapeKind::Cylinder {
                radius_m: r,
                height_m: h,
            };
            for p in [
                Point3::new(r * c, r * sn, s * h),
                Point3::new(s * r * c, s * r * sn, h),
                Point3::new(s * r * c, s * r * sn, 0.0),
            ] {
                assert!(cylinder.signed_distance_m(&p).abs() < 1e-15);
            }
            assert!(
                (cylinder.signed_distance_m(&Point3::new(0.0, 0.0, h + 0.01)) - 0.01).abs() < 1e-15
            );
            assert!(
                cylinder.signed_distance_m(&Point3::new(0.5 * r * c, 0.5 * r * sn, s * h)) < 0.0
            );
            let cone = ShapeKind::Cone {
                radius_m: r,
                height_m: h,
            };
            let on_side = Point3::new((1.0 - s) * r * c, (1.0 - s) * r * sn, s * h);
            assert!(cone.signed_distance_m(&on_side).abs() < 1e-15);
            let slant_normal = Vector3::new(h * c, h * sn, r).normalize();
            assert!(
                (cone.signed_distance_m(&(on_side + slant_normal * 1e-3)) - 1e-3).abs() < 1e-12
            );
            assert!(
                cone.signed_distance_m(&Point3::new(s * r * c, s * r * sn, 0.0))
                    .abs()
                    < 1e-15
            );
            assert!(
                (cylinder.outward_normal(&Point3::new(r * c, r * sn, s * h))
                    - Vector3::new(c, sn, 0.0))
                .norm()
                    < 1e-12
            );
            assert!((cone.outward_normal(&on_side) - slant_normal).norm() < 1e-12);
            let capsule = ShapeKind::Capsule {
                radius_m: 0.01,
                length_m: 0.06,
            };
            let on_capsule = Point3::new(0.04 * (s - 0.5), 0.01 * c, 0.01 + 0.01 * sn);
            assert!(capsule.signed_distance_m(&on_capsule).abs() < 1e-15);
            let end = Point3::new(0.02, 0.0, 0.01) + Vector3::new(c.abs(), sn, 0.0) * 0.01;
            assert!(capsule.signed_distance_m(&end).abs() < 1e-15);
        }
    }

    /// Regression: rays entering the bounding box through its top face inside a cylinder's cap
    /// start GJK on the cap, where parry's normal at a zero time of impact is arbitrary; the cap
    /// was then textured as the side in one camera and as the cap in the other.
    #[test]
    fn cap_hits_are_the_top_face_from_every_direction() {
        let (r, h) = (0.03, 0.1);
        let g = object(
            ShapeKind::Cylinder {
                radius_m: r,
                height_m: h,
            },
            Isometry3::identity(),
        );
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        for _ in 0..500 {
            let target = Point3::new(
                rng.gen_range(-0.7..0.7) * r,
                rng.gen_range(-0.7..0.7) * r,
                h,
            );
            let from =
                Vector3::new(rng.gen_range(-0.5..0.5), rng.gen_range(-0.5..0.5), 1.0).normalize();
            let origin = target + from * 0.5;
            let hit = g.cast(&origin, &(-from), f64::INFINITY).unwrap();
            assert!((hit.p_in_object - target).norm() < 1e-12);
            assert_eq!(hit.normal_in_object, Vector3::z());
            assert_eq!(g.surface_point(&hit).face, Face::Top);
        }
    }

    /// Grazing rays: one passing 0.1 um outside the side is a miss whatever GJK's tolerance
    /// says; ones passing just inside hit on the surface.
    #[test]
    fn grazing_rays_are_decided_by_the_exact_surface() {
        let r = 0.03;
        let g = object(
            ShapeKind::Cylinder {
                radius_m: r,
                height_m: 0.1,
            },
            Isometry3::identity(),
        );
        let dir = Vector3::x();
        for offset_m in [1e-7, 1e-9] {
            let origin = Point3::new(-0.5, r + offset_m, 0.05);
            assert!(g.cast(&origin, &dir, f64::INFINITY).is_none(), "{offset_m}");
        }
        for offset_m in [-1e-9, -1e-7, -1e-6, -1e-4] {
            let origin = Point3::new(-0.5, r + offset_m, 0.05);
            if let Some(hit) = g.cast(&origin, &dir, f64::INFINITY) {
                let d = g.shape.signed_distance_m(&hit.p_in_object);
                assert!(d.abs() < 1e-12, "{offset_m}: {d:e}");
                let expected = -(r * r - (r + offset_m).powi(2)).sqrt();
                assert!((hit.p_in_object.x - expected).abs() < 1e-9, "{offset_m}");
            } else {
                // Only GJK's own tolerance may lose a ray this close to the rim.
                assert!(offset_m > -1e-6, "{offset_m}: missed");
            }
        }
    }

    #[test]
    fn sizes_and_footprints() {
        let c = ShapeKind::Cylinder {
            radius_m: 0.03,
            height_m: 0.1,
        };
        assert_eq!(c.size_m(), [0.06, 0.06, 0.1]);
        let b = ShapeKind::Box {
            size_m: [0.06, 0.08, 0.02],
        };
        assert!((b.footprint_radius_m() - 0.05).abs() < 1e-15);
        let k = ShapeKind::Capsule {
            radius_m: 0.01,
            length_m: 0.06,
        };
        assert_eq!(k.size_m(), [0.06, 0.02, 0.02]);
        assert!((k.footprint_radius_m() - 0.03).abs() < 1e-15);
    }
}
