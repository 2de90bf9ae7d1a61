//! A cone's surface fitted to both images at once: for a tall cone seen from above, whose flanks
//! keypoint matching cannot use.
//!
//! Seen from above at close range, a cone's flank recedes steeply: its disparity changes by
//! about (baseline / depth) x (height / radius) pixels per pixel, 0.6-0.8 for a cone three to
//! four times as tall as its radius at 0.3-0.45 m. Left and right images then show each patch
//! of the flank stretched differently: SURF descriptors do not match and the refinement's patch
//! model (a disparity gradient of at most 0.3) does not fit, so such a cone keeps a handful of
//! points. Its surface is still textured, and a cone standing on the support plane has four
//! parameters: the axis position `(cx, cy)` on the plane, the base radius `r` and the height
//! `h`. Each hypothesis maps every left pixel on the flank to a right pixel exactly (the left
//! ray meets the cone; the point projects into the right image), so the two images can be
//! compared over the whole flank with no patch model at all.
//!
//! The fit: the axis and radius start from the boxes (their centres' rays meet the table; the
//! left box's size at that range gives the radius: from above, a cone's box is its base
//! circle's); a sweep of heights (steps of `sweep_step_px` of disparity at the apex) picks the
//! one whose ZNCC over the flank's samples is highest; Levenberg-Marquardt then fits
//! `L = a R(u(x; cx, cy, r, h)) + b` over the samples, all six parameters together, the right
//! point's derivative in the cone's exact: the hit along the left ray differentiated
//! implicitly, through the right camera's projection Jacobian. The samples are the left pixels
//! of the box, on a grid, whose rays meet the flank between `radial_band` of the radius from
//! the axis (away from the apex and from the base's silhouette, where left and right pixels
//! mix the table in), whose point the right camera sees (not hidden behind the cone), and
//! where neither ray grazes the surface (`min_incidence_cosine`: near the silhouette one pixel
//! spans a long stretch of the surface, and the hit's derivatives grow without bound).
//!
//! The covariance of `(cx, cy, r, h)` is Gauss-Newton's, `s^2 (J^T J)^-1` with `s^2` the
//! residual variance, times `correlation_factor`: neighbouring samples' residuals are not
//! independent (the image's blur and the bilinear interpolation spread one error over a few
//! pixels).
//!
//! The fitted cone is refused where the images agree on it too little (`min_zncc`) or over too
//! few samples (`min_samples`: a small, far box cannot tell a cone's flank from another
//! surface), where its flank is shallow enough for the matches' refinement
//! (`min_flank_gradient`: there, points that failed failed for another reason), and where the
//! same pixels fit an upright cylinder, its flat top and wall fitted the same way, at least as
//! well ([`fit_cone_surface`]).

#[cfg(test)]
use nalgebra::Vector4;
use nalgebra::{Isometry3, Matrix4, Point2, Point3, SMatrix, SVector, Vector3};
use rayon::prelude::*;

use super::image::GrayImage;
use crate::geometry::camera::PinholeCamera;
use crate::geometry::StereoRig;

/// Settings of [`fit_cone_surface`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConeSurfaceConfig {
    /// The left pixels sampled: a grid of this many pixels in the left box.
    pub stride_px: usize,
    /// The height sweep's samples: every this many of the grid's in each direction.
    pub sweep_subsample: usize,
    /// The sweep's step: this much disparity at the apex, pixels.
    pub sweep_step_px: f64,
    /// The heights swept, up to this, metres.
    pub max_height_m: f64,
    /// The flank's samples lie this share of the radius from the axis, at least and at most.
    pub radial_band: [f64; 2],
    /// ... and both rays meet the surface at an angle whose cosine (ray against the surface's
    /// normal) is at least this: a ray that grazes the surface sees a long stretch of it in
    /// one pixel, mixed with what lies behind its silhouette, and the hit along it moves
    /// without bound with the solid's parameters (its derivative `dt/dp` grows as
    /// `1 / cosine`), so a few such samples would outweigh the rest in `J^T J` and the
    /// covariance would be far too small (README.md: without it, the cones of the steep-cone
    /// calibration seeds had a mean normalised error of 22-59 before any model error; 0.1,
    /// about 84 degrees, brought it to 3.2-4.7, and 0.2 cut whole flanks of the steepest
    /// cones seen from above, which meet a vertical ray at about 0.2). 0: off.
    pub min_incidence_cosine: f64,
    /// The fitted surface's ZNCC over its samples must reach this.
    pub min_zncc: f64,
    /// ... over at least this many samples. The fit is for cones seen close, whose flank
    /// covers thousands of pixels (a 25 mm cone at 0.5 m: about 1100 samples at a 2 px
    /// stride); a small box has too few pixels to tell a cone's flank from another surface
    /// (README.md: distractors boxed as cones were fitted with 200-310 samples).
    pub min_samples: usize,
    /// The fitted cone's flank must recede this steeply at least: its disparity changes by
    /// about (baseline / depth) x (height / radius) pixels per pixel. Shallower flanks are what
    /// the refinement's patch model fits (its disparity gradient is bounded by 0.3:
    /// `RefineConfig::max_disparity_gradient`); a box whose points fail on such a flank fails
    /// for another reason, which the surface fit does not answer.
    pub min_flank_gradient: f64,
    /// Levenberg-Marquardt iterations at most.
    pub max_iterations: usize,
    /// The Gauss-Newton covariance is multiplied by this (see the module doc): samples 2 px
    /// apart whose residuals are correlated over a few pixels hold less than their count says.
    /// Chosen, not measured: the model error calibrated after it
    /// (`ModelSigma::cone_surface`, README.md) holds what it leaves out.
    pub correlation_factor: f64,
}

impl Default for ConeSurfaceConfig {
    fn default() -> Self {
        Self {
            stride_px: 2,
            sweep_subsample: 2,
            sweep_step_px: 0.5,
            max_height_m: 0.2,
            radial_band: [0.15, 0.85],
            min_incidence_cosine: 0.1,
            min_zncc: 0.8,
            min_samples: 600,
            min_flank_gradient: 0.3,
            max_iterations: 100,
            correlation_factor: 4.0,
        }
    }
}

/// The two solids a cone box's pixels are fitted to: the cone, and the cylinder it is checked
/// against (the detector boxes some cylinders as cones).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SolidKind {
    Cone,
    Cylinder,
}

impl SolidKind {
    fn name(self) -> &'static str {
        match self {
            SolidKind::Cone => "cone",
            SolidKind::Cylinder => "cylinder",
        }
    }
}

/// An upright cone or cylinder on the support plane (support frame: the plane is `z = 0`, `z`
/// up): a cone's apex, a cylinder's flat top at `height_m`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UprightSolid {
    pub kind: SolidKind,
    pub centre: Point2<f64>,
    pub radius_m: f64,
    pub height_m: f64,
}

impl UprightSolid {
    #[cfg(test)]
    fn params(&self) -> [f64; 4] {
        [self.centre.x, self.centre.y, self.radius_m, self.height_m]
    }

    fn from_params(kind: SolidKind, p: &[f64; 4]) -> Self {
        Self {
            kind,
            centre: Point2::new(p[0], p[1]),
            radius_m: p[2],
            height_m: p[3],
        }
    }

    /// The first point where the ray `o + t d` (`d` a unit vector) meets the solid's surface,
    /// as `t`, or `None` where it misses it (passes beside it, or meets the table first).
    pub fn hit(&self, o: &Point3<f64>, d: &Vector3<f64>) -> Option<f64> {
        let (r, h) = (self.radius_m, self.height_m);
        if !(r > 0.0 && h > 0.0) {
            return None;
        }
        if self.kind == SolidKind::Cylinder {
            return self.cylinder_hit(o, d);
        }
        // (qx + t dx)^2 + (qy + t dy)^2 = k^2 (w - t dz)^2, with q = o - centre, w = h - qz
        // and k = r / h: the radius at height z is k (h - z).
        let k2 = (r / h).powi(2);
        let (qx, qy, w) = (o.x - self.centre.x, o.y - self.centre.y, h - o.z);
        let a = d.x * d.x + d.y * d.y - k2 * d.z * d.z;
        let b = 2.0 * (qx * d.x + qy * d.y + k2 * w * d.z);
        let c = qx * qx + qy * qy - k2 * w * w;
        let roots = if a.abs() < 1e-12 {
            [-c / b, f64::NAN]
        } else {
            let disc = b * b - 4.0 * a * c;
            if disc < 0.0 {
                return None;
            }
            let s = disc.sqrt();
            [(-b - s) / (2.0 * a), (-b + s) / (2.0 * a)]
        };
        let mut best: Option<f64> = None;
        for t in roots {
            let z = o.z + t * d.z;
            if t > 0.0 && (0.0..=h).contains(&z) && best.map_or(true, |b| t < b) {
                best = Some(t);
            }
        }
        best
    }

    /// [`Self::hit`] for a cylinder: its wall `rho = r` for `0 <= z <= h`, or its top disc.
    fn cylinder_hit(&self, o: &Point3<f64>, d: &Vector3<f64>) -> Option<f64> {
        let (r, h) = (self.radius_m, self.height_m);
        let (qx, qy) = (o.x - self.centre.x, o.y - self.centre.y);
        let mut best: Option<f64> = None;
        let mut take = |t: f64| {
            if t > 0.0 && best.map_or(true, |b| t < b) {
                best = Some(t);
            }
        };
        if d.z.abs() > 1e-12 {
            let t = (h - o.z) / d.z;
            let (x, y) = (qx + t * d.x, qy + t * d.y);
            if x * x + y * y <= r * r {
                take(t);
            }
        }
        let a = d.x * d.x + d.y * d.y;
        if a > 1e-12 {
            let b = 2.0 * (qx * d.x + qy * d.y);
            let c = qx * qx + qy * qy - r * r;
            let disc = b * b - 4.0 * a * c;
            if disc >= 0.0 {
                for t in [
                    (-b - disc.sqrt()) / (2.0 * a),
                    (-b + disc.sqrt()) / (2.0 * a),
                ] {
                    if (0.0..=h).contains(&(o.z + t * d.z)) {
                        take(t);
                    }
                }
            }
        }
        best
    }

    /// How the hit `t` of the ray `o + t d` ([`Self::hit`]) moves with the parameters
    /// `[cx, cy, r, h]`: `dt/dp = -(dF/dp) / (dF/dt)` for the surface `F(t; p) = 0` the ray
    /// meets there (implicit differentiation). `None` where the ray grazes the surface
    /// (`dF/dt` vanishes: the hit jumps).
    fn hit_derivatives(&self, o: &Point3<f64>, d: &Vector3<f64>, t: f64) -> Option<[f64; 4]> {
        let (r, h) = (self.radius_m, self.height_m);
        let x = o.x + t * d.x - self.centre.x;
        let y = o.y + t * d.y - self.centre.y;
        let z = o.z + t * d.z;
        let (df_dt, df_dp) = match self.kind {
            // F = x^2 + y^2 - (r/h)^2 (h - z)^2.
            SolidKind::Cone => {
                let (k2, w) = ((r / h).powi(2), h - z);
                (
                    2.0 * (x * d.x + y * d.y + k2 * w * d.z),
                    [
                        -2.0 * x,
                        -2.0 * y,
                        -2.0 * k2 * w * w / r,
                        -2.0 * r * r * (1.0 - z / h) * z / (h * h),
                    ],
                )
            }
            // The top disc, F = z - h; the wall, F = x^2 + y^2 - r^2 (which hit() took).
            SolidKind::Cylinder if self.on_top(z) => (d.z, [0.0, 0.0, 0.0, -1.0]),
            SolidKind::Cylinder => (
                2.0 * (x * d.x + y * d.y),
                [-2.0 * x, -2.0 * y, -2.0 * r, 0.0],
            ),
        };
        // A grazing ray: |dF/dt| tiny against the surface's scale (r per metre of ray).
        if !(df_dt.abs() > 1e-9 * r.max(1e-3)) {
            return None;
        }
        Some(df_dp.map(|g| -g / df_dt))
    }

    /// Whether a cylinder's surface point at height `z` is on its top disc (to rounding).
    fn on_top(&self, z: f64) -> bool {
        (z - self.height_m).abs() <= 1e-9 * self.height_m.max(1.0)
    }

    /// The cosine of the angle between the unit ray `d` and the surface's normal at its point
    /// `p` (1: head on; 0: grazing).
    fn incidence_cosine(&self, p: &Point3<f64>, d: &Vector3<f64>) -> f64 {
        let (x, y) = (p.x - self.centre.x, p.y - self.centre.y);
        let normal = match self.kind {
            SolidKind::Cone => {
                let k2 = (self.radius_m / self.height_m).powi(2);
                Vector3::new(x, y, k2 * (self.height_m - p.z))
            }
            SolidKind::Cylinder if self.on_top(p.z) => Vector3::z(),
            SolidKind::Cylinder => Vector3::new(x, y, 0.0),
        };
        let norm = normal.norm();
        if norm > 0.0 {
            (normal.dot(d) / norm).abs()
        } else {
            0.0
        }
    }

    /// Whether the surface point `p` is one a sample may use: a cone's flank between `band`
    /// of the radius from the axis (away from the apex and from the base's silhouette); a
    /// cylinder's top within `band[1]` of its radius (away from its rim), or its wall between
    /// `band` of its height.
    fn in_band(&self, p: &Point3<f64>, band: [f64; 2]) -> bool {
        let rho = (p.x - self.centre.x).hypot(p.y - self.centre.y) / self.radius_m;
        match self.kind {
            SolidKind::Cone => (band[0]..=band[1]).contains(&rho),
            SolidKind::Cylinder => {
                let z = p.z / self.height_m;
                if z > 1.0 - 1e-9 {
                    rho <= band[1]
                } else {
                    (band[0]..=band[1]).contains(&z)
                }
            }
        }
    }
}

/// The fitted cone, its parameters' covariance and how well the images agree on it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConeSurfaceFit {
    pub cone: UprightSolid,
    /// Covariance of `(cx, cy, r, h)`, m^2.
    pub covariance: Matrix4<f64>,
    /// ZNCC of the left samples and their right points on the fitted cone.
    pub zncc: f64,
    pub samples: usize,
    /// RMS of `L - (a R + b)` over the samples, grey levels (0-255).
    pub rms_grey: f64,
    /// That residual as a shift of the right image: the RMS residual over the RMS grey-level
    /// gradient, pixels.
    pub rms_px: f64,
}

/// One view: its camera, its centre in the support frame and the support-to-camera map.
struct View<'a> {
    camera: &'a PinholeCamera,
    origin: Point3<f64>,
    from_support: Isometry3<f64>,
}

impl View<'_> {
    fn ray(&self, uv: &Point2<f64>) -> Option<Vector3<f64>> {
        let ray = self.camera.pixel_ray(uv)?;
        Some(self.from_support.inverse().rotation * ray.into_inner())
    }

    /// Where the table point under the pixel `uv` lies (support frame).
    fn on_table(&self, uv: &Point2<f64>) -> Option<(Point3<f64>, f64)> {
        let d = self.ray(uv)?;
        let t = -self.origin.z / d.z;
        (t > 0.0 && t.is_finite()).then(|| (self.origin + d * t, t))
    }
}

/// A left sample: its grey level and its ray (support frame).
struct Sample {
    left: f32,
    ray: Vector3<f64>,
}

/// Which surface points a sample may use: `radial_band` and `min_incidence_cosine` of
/// [`ConeSurfaceConfig`].
#[derive(Debug, Clone, Copy)]
struct Gate {
    band: [f64; 2],
    min_cosine: f64,
}

impl Gate {
    fn of(config: &ConeSurfaceConfig) -> Self {
        Self {
            band: config.radial_band,
            min_cosine: config.min_incidence_cosine,
        }
    }
}

/// The right pixel that the cone maps a sample to, where it is on the flank's band, the right
/// camera sees it and neither ray grazes the surface, and where along the left ray the cone
/// is met.
fn right_point(
    cone: &UprightSolid,
    left: &View,
    right: &View,
    ray: &Vector3<f64>,
    gate: Gate,
) -> Option<(Point2<f64>, f64)> {
    let t = cone.hit(&left.origin, ray)?;
    let p = left.origin + ray * t;
    if !cone.in_band(&p, gate.band) || cone.incidence_cosine(&p, ray) < gate.min_cosine {
        return None;
    }
    let v = p - right.origin;
    let range = v.norm();
    let towards = v / range;
    let seen = cone.hit(&right.origin, &towards)?;
    if (seen - range).abs() > 1e-6 || cone.incidence_cosine(&p, &towards) < gate.min_cosine {
        return None;
    }
    Some((right.camera.project(&(right.from_support * p))?, t))
}

/// ZNCC of two equal-length sequences; `None` when either is flat.
fn zncc(a: &[f64], b: &[f64]) -> Option<f64> {
    let n = a.len() as f64;
    if a.is_empty() || a.len() != b.len() {
        return None;
    }
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        let (dx, dy) = (x - ma, y - mb);
        sab += dx * dy;
        saa += dx * dx;
        sbb += dy * dy;
    }
    (saa > 0.0 && sbb > 0.0).then(|| sab / (saa * sbb).sqrt())
}

/// The samples' left and right grey levels on `cone` (those it maps into the right image).
fn agreement(
    cone: &UprightSolid,
    samples: &[Sample],
    views: [&View; 2],
    right_image: &GrayImage,
    gate: Gate,
) -> (Vec<f64>, Vec<f64>) {
    let mut l = Vec::new();
    let mut r = Vec::new();
    for s in samples {
        let Some((uv, _)) = right_point(cone, views[0], views[1], &s.ray, gate) else {
            continue;
        };
        if let Some(v) = right_image.sample_bilinear(uv.x, uv.y) {
            l.push(s.left as f64);
            r.push(v as f64);
        }
    }
    (l, r)
}

/// The least-squares problem at one parameter vector `[cx, cy, r, h, a, b]`.
struct Linearised {
    jtj: SMatrix<f64, 6, 6>,
    jtr: SVector<f64, 6>,
    /// Mean squared residual.
    cost: f64,
    n: usize,
    /// The right image's squared grey-level gradient at the samples' points, summed.
    gradient_energy: f64,
    zncc: f64,
}

fn linearise(
    kind: SolidKind,
    x: &SVector<f64, 6>,
    samples: &[Sample],
    views: [&View; 2],
    right_image: &GrayImage,
    gate: Gate,
) -> Option<Linearised> {
    let cone = UprightSolid::from_params(kind, &[x[0], x[1], x[2], x[3]]);
    let (a, b) = (x[4], x[5]);
    let (left, right) = (views[0], views[1]);
    let per_sample = |s: &Sample| -> Option<([f64; 6], f64, f64, f64, f64)> {
        let (uv, t) = right_point(&cone, left, right, &s.ray, gate)?;
        let (value, gx, gy) = right_image.sample_bilinear_with_gradient(uv.x, uv.y)?;
        let (gx, gy) = (gx as f64, gy as f64);
        // The right pixel moves with the parameters only through the hit along the left ray:
        // du/dp = (du/dq) d (dt/dp), with du/dq the right camera's projection Jacobian.
        let q = left.origin + s.ray * t;
        let (_, j_project) = right
            .camera
            .project_with_jacobian(&(right.from_support * q))?;
        let du_dt = j_project * (right.from_support.rotation * s.ray);
        let dt_dp = cone.hit_derivatives(&left.origin, &s.ray, t)?;
        let mut jac = [0.0; 6];
        for (j, dt) in jac.iter_mut().zip(dt_dp) {
            *j = -a * (gx * du_dt.x + gy * du_dt.y) * dt;
        }
        let r_val = value as f64;
        jac[4] = -r_val;
        jac[5] = -1.0;
        let residual = s.left as f64 - (a * r_val + b);
        Some((jac, residual, gx * gx + gy * gy, s.left as f64, r_val))
    };
    let rows: Vec<_> = samples.par_iter().filter_map(per_sample).collect();
    if rows.len() < 7 {
        return None;
    }
    let mut jtj = SMatrix::<f64, 6, 6>::zeros();
    let mut jtr = SVector::<f64, 6>::zeros();
    let (mut cost, mut energy) = (0.0, 0.0);
    let (mut ls, mut rs) = (
        Vec::with_capacity(rows.len()),
        Vec::with_capacity(rows.len()),
    );
    for (jac, res, g2, l, r) in &rows {
        let j = SVector::<f64, 6>::from_row_slice(jac);
        jtj += j * j.transpose();
        jtr += j * *res;
        cost += res * res;
        energy += g2;
        ls.push(*l);
        rs.push(*r);
    }
    Some(Linearised {
        jtj,
        jtr,
        cost: cost / rows.len() as f64,
        n: rows.len(),
        gradient_energy: energy,
        zncc: zncc(&ls, &rs)?,
    })
}

/// What [`fit_solid`] starts from: the views, the start's axis and radius, the range of the
/// table under the left box's centre, and the samples.
struct Problem<'a> {
    views: [View<'a>; 2],
    centre: Point2<f64>,
    radius_m: f64,
    range_m: f64,
    samples: Vec<Sample>,
    coarse: Vec<Sample>,
}

/// Fits an upright cone to the left box's flank pixels and the right image (module doc), and
/// refuses it where the same pixels fit an upright cylinder at least as well: the detector
/// boxes some cylinders as cones, and a striped cylinder's top, seen from above, can agree
/// with a cone whose disparity differs from it by whole stripe periods (a cylinder of the
/// tuning seeds, 9 500 035, was fitted so 30 mm off: README.md). `box_left`, `box_right`: the
/// boxes `[x0, y0, x1, y1]`; `min_height_to_radius`: the sweep's lowest cone. The error says why
/// no cone was fitted.
#[allow(clippy::too_many_arguments)]
pub fn fit_cone_surface(
    left_image: &GrayImage,
    right_image: &GrayImage,
    rig: &StereoRig,
    left_from_support: &Isometry3<f64>,
    box_left: &[f64; 4],
    box_right: &[f64; 4],
    min_height_to_radius: f64,
    config: &ConeSurfaceConfig,
) -> Result<ConeSurfaceFit, String> {
    let problem = Problem::new(
        left_image,
        rig,
        left_from_support,
        box_left,
        box_right,
        config,
    )?;
    let fit = fit_solid(
        SolidKind::Cone,
        &problem,
        right_image,
        rig,
        min_height_to_radius,
        config,
    )?;
    let cone = fit.cone;
    let mid = left_from_support * Point3::new(cone.centre.x, cone.centre.y, 0.5 * cone.height_m);
    let flank_gradient = rig.baseline_m() / mid.z * cone.height_m / cone.radius_m;
    if flank_gradient < config.min_flank_gradient {
        return Err(format!(
            "its surface: the fitted cone's flank ({:.1} mm tall, radius {:.1} mm, at {:.3} m) changes its disparity by {flank_gradient:.2} px per pixel, and the surface fit is for flanks steeper than {} (min_flank_gradient): the matches' refinement fits shallower ones",
            cone.height_m * 1e3,
            cone.radius_m * 1e3,
            mid.z,
            config.min_flank_gradient
        ));
    }
    // The rival: a cylinder as low as half its radius, where its fit ended (converged or
    // not: the question is only whether it explains the pixels as well).
    if let Ok(rival) = optimise(SolidKind::Cylinder, &problem, right_image, rig, 0.5, config) {
        let (solid, at) = (rival.solid, rival.at);
        if at.zncc >= fit.zncc {
            return Err(format!(
                "its surface: its pixels fit a cylinder ({:.1} mm tall, radius {:.1} mm: ZNCC {:.3} over {} samples) at least as well as a cone ({:.1} mm tall, radius {:.1} mm: ZNCC {:.3} over {})",
                solid.height_m * 1e3,
                solid.radius_m * 1e3,
                at.zncc,
                at.n,
                cone.height_m * 1e3,
                cone.radius_m * 1e3,
                fit.zncc,
                fit.samples
            ));
        }
    }
    Ok(fit)
}

impl<'a> Problem<'a> {
    fn new(
        left_image: &GrayImage,
        rig: &'a StereoRig,
        left_from_support: &Isometry3<f64>,
        box_left: &[f64; 4],
        box_right: &[f64; 4],
        config: &ConeSurfaceConfig,
    ) -> Result<Self, String> {
        let right_from_support = rig.right_from_left * left_from_support;
        let left = View {
            camera: &rig.left,
            origin: left_from_support.inverse() * Point3::origin(),
            from_support: *left_from_support,
        };
        let right = View {
            camera: &rig.right,
            origin: right_from_support.inverse() * Point3::origin(),
            from_support: right_from_support,
        };
        // The start: each box centre's ray meets the table; the left box's mean size at that
        // range is the base circle's diameter.
        let centre_of = |b: &[f64; 4]| Point2::new(0.5 * (b[0] + b[2]), 0.5 * (b[1] + b[3]));
        let no_start = || "its surface: a box centre's ray does not meet the table".to_string();
        let (cl, range_m) = left.on_table(&centre_of(box_left)).ok_or_else(no_start)?;
        let (cr, _) = right.on_table(&centre_of(box_right)).ok_or_else(no_start)?;
        let size_px = 0.5 * ((box_left[2] - box_left[0]) + (box_left[3] - box_left[1]));

        // The left samples: the box's pixels on the grid.
        let stride = config.stride_px.max(1);
        let x0 = box_left[0].max(0.0).ceil() as usize;
        let y0 = box_left[1].max(0.0).ceil() as usize;
        let x1 = (box_left[2].min(left_image.width as f64 - 1.0))
            .floor()
            .max(0.0) as usize;
        let y1 = (box_left[3].min(left_image.height as f64 - 1.0))
            .floor()
            .max(0.0) as usize;
        let columns = (x1 + 1).saturating_sub(x0).div_ceil(stride);
        let grid = columns * (y1 + 1).saturating_sub(y0).div_ceil(stride);
        if grid < config.min_samples {
            return Err(format!(
                "its surface: the left box holds {grid} samples at a {stride} px stride, at least {} needed",
                config.min_samples
            ));
        }
        let sub = config.sweep_subsample.max(1);
        let mut samples = Vec::new();
        let mut coarse = Vec::new();
        for (row, y) in (y0..=y1).step_by(stride).enumerate() {
            for (col, x) in (x0..=x1).step_by(stride).enumerate() {
                let (Some(value), Some(ray)) = (
                    left_image.get(x, y),
                    left.ray(&Point2::new(x as f64, y as f64)),
                ) else {
                    continue;
                };
                if row % sub == 0 && col % sub == 0 {
                    coarse.push(Sample { left: value, ray });
                }
                samples.push(Sample { left: value, ray });
            }
        }
        Ok(Self {
            views: [left, right],
            centre: Point2::new(0.5 * (cl.x + cr.x), 0.5 * (cl.y + cr.y)),
            radius_m: 0.5 * size_px * range_m / rig.left.fx_px,
            range_m,
            samples,
            coarse,
        })
    }
}

/// Where [`optimise`] ended: the solid, the problem linearised there and whether the last
/// step was under a micrometre.
struct Optimised {
    solid: UprightSolid,
    at: Linearised,
    converged: bool,
}

/// One solid fitted to the samples ([`optimise`]), kept where it converged and the images
/// agree on it, with its parameters' covariance.
fn fit_solid(
    kind: SolidKind,
    problem: &Problem,
    right_image: &GrayImage,
    rig: &StereoRig,
    min_height_to_radius: f64,
    config: &ConeSurfaceConfig,
) -> Result<ConeSurfaceFit, String> {
    let name = kind.name();
    let Optimised {
        solid,
        at,
        converged,
    } = optimise(
        kind,
        problem,
        right_image,
        rig,
        min_height_to_radius,
        config,
    )?;
    if !converged {
        return Err(format!(
            "its surface: the {name}'s fit did not converge (ZNCC {:.2} over {} samples)",
            at.zncc, at.n
        ));
    }
    if at.n < config.min_samples || at.zncc < config.min_zncc {
        return Err(format!(
            "its surface: the images agree on the fitted {name} with a ZNCC of {:.2} over {} samples ({} over {} needed)",
            at.zncc, at.n, config.min_zncc, config.min_samples
        ));
    }
    let dof = at.n.saturating_sub(6).max(1) as f64;
    let s2 = at.cost * at.n as f64 / dof;
    let inverse = at
        .jtj
        .try_inverse()
        .ok_or_else(|| format!("its surface: the fitted {name} is not determined"))?;
    let covariance = inverse.fixed_view::<4, 4>(0, 0).into_owned() * s2 * config.correlation_factor;
    let rms = at.cost.sqrt();
    Ok(ConeSurfaceFit {
        cone: solid,
        covariance,
        zncc: at.zncc,
        samples: at.n,
        rms_grey: rms * 255.0,
        rms_px: rms / (at.gradient_energy / at.n as f64).sqrt().max(1e-9),
    })
}

/// The height sweep from the start's axis and radius, then Levenberg-Marquardt on
/// `[cx, cy, r, h, a, b]` (module doc), for `config.max_iterations` at most.
fn optimise(
    kind: SolidKind,
    problem: &Problem,
    right_image: &GrayImage,
    rig: &StereoRig,
    min_height_to_radius: f64,
    config: &ConeSurfaceConfig,
) -> Result<Optimised, String> {
    let name = kind.name();
    let views = [&problem.views[0], &problem.views[1]];
    let gate = Gate::of(config);
    let (c0, r0, range_m) = (problem.centre, problem.radius_m, problem.range_m);
    // The height sweep: the top's disparity changes by about f b / z^2 per metre of height.
    let f_b = rig.left.fx_px * rig.baseline_m();
    let h_lo = min_height_to_radius.max(0.1) * r0;
    let h_hi = config.max_height_m.min(0.9 * range_m);
    if !(h_hi > h_lo) {
        return Err(format!(
            "its surface: no height to sweep between {:.1} and {:.1} mm",
            h_lo * 1e3,
            h_hi * 1e3
        ));
    }
    // At most this many heights: a step of nothing (a config made in code, unchecked) would
    // never end the sweep.
    const MAX_HEIGHTS: usize = 10_000;
    let mut heights = Vec::new();
    let mut h = h_lo;
    while h <= h_hi && heights.len() < MAX_HEIGHTS {
        heights.push(h);
        let z = (range_m - h).max(0.05);
        let step = config.sweep_step_px * z * z / f_b;
        if !(step > 0.0 && step.is_finite()) {
            return Err(format!(
                "its surface: the height sweep's step is {step} m (sweep_step_px {} must be > 0)",
                config.sweep_step_px
            ));
        }
        h += step;
    }
    let sub = config.sweep_subsample.max(1);
    let scored: Vec<(f64, f64)> = heights
        .par_iter()
        .filter_map(|&h| {
            let solid = UprightSolid {
                kind,
                centre: c0,
                radius_m: r0,
                height_m: h,
            };
            let (l, r) = agreement(&solid, &problem.coarse, views, right_image, gate);
            (l.len() * sub * sub >= config.min_samples)
                .then(|| zncc(&l, &r).map(|z| (h, z)))
                .flatten()
        })
        .collect();
    let Some(&(h0, z0)) = scored.iter().max_by(|a, b| a.1.total_cmp(&b.1)) else {
        return Err(format!(
            "its surface: no height puts enough of the box's pixels on a {name}"
        ));
    };

    // Levenberg-Marquardt on [cx, cy, r, h, a, b] from the sweep's best solid.
    let samples = &problem.samples;
    let mut x = SVector::<f64, 6>::from_row_slice(&[c0.x, c0.y, r0, h0, 1.0, 0.0]);
    let mut at = linearise(kind, &x, samples, views, right_image, gate)
        .ok_or_else(|| format!("its surface: the swept {name} (ZNCC {z0:.2}) holds no samples"))?;
    let mut lambda = 1e-3;
    let mut converged = false;
    for _ in 0..config.max_iterations {
        let mut a = at.jtj;
        for d in 0..6 {
            a[(d, d)] *= 1.0 + lambda;
        }
        let Some(step) = a.lu().solve(&(-at.jtr)) else {
            break;
        };
        let candidate = x + step;
        let next = (candidate[2] > 0.0 && candidate[3] > 0.0)
            .then(|| linearise(kind, &candidate, samples, views, right_image, gate))
            .flatten();
        // A step of under a micrometre: converged (the fits' standard deviations are tens of
        // micrometres at least).
        let small = step.fixed_rows::<4>(0).amax() < 1e-6;
        match next {
            Some(next) if next.cost <= at.cost && next.n * 2 >= at.n => {
                x = candidate;
                at = next;
                lambda = (lambda * 0.1).max(1e-4);
                if small {
                    converged = true;
                    break;
                }
            }
            _ => {
                if small {
                    converged = true;
                    break;
                }
                lambda *= 10.0;
                if lambda > 1e8 {
                    break;
                }
            }
        }
    }
    Ok(Optimised {
        solid: UprightSolid::from_params(kind, &[x[0], x[1], x[2], x[3]]),
        at,
        converged,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::test_rigs::imperfect_converging_rig;
    use nalgebra::{Translation3, UnitQuaternion};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    /// A texture of the support frame's points: twelve plane waves of 4-12 mm wavelength in
    /// random directions (grey levels in [0, 1]); finer ones alias on the flank, which the
    /// camera sees foreshortened several times, and point-sampled pixels do not average them.
    fn texture(seed: u64) -> impl Fn(&Point3<f64>) -> f32 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let unit = Normal::new(0.0, 1.0).unwrap();
        let waves: Vec<(Vector3<f64>, f64)> = (0..12)
            .map(|k| {
                let d = Vector3::new(
                    unit.sample(&mut rng),
                    unit.sample(&mut rng),
                    unit.sample(&mut rng),
                )
                .normalize();
                let wavelength = 4e-3 + 8e-3 * k as f64 / 11.0;
                (
                    d * (2.0 * std::f64::consts::PI / wavelength),
                    unit.sample(&mut rng),
                )
            })
            .collect();
        move |p: &Point3<f64>| {
            let v: f64 = waves
                .iter()
                .map(|(k, phase)| (k.dot(&p.coords) + phase).sin())
                .sum();
            (0.5 + 0.08 * v).clamp(0.0, 1.0) as f32
        }
    }

    /// Both images of `solid` on a table 0.4 m below the left camera (support frame: the
    /// camera looks straight down), each pixel the texture where its ray first meets the solid
    /// or the table (another texture), with 1 grey level of noise; and the boxes of the solid.
    fn pair(
        solid: &UprightSolid,
        rig: &StereoRig,
        left_from_support: &Isometry3<f64>,
    ) -> ([GrayImage; 2], [[f64; 4]; 2]) {
        let (on_solid, on_table) = (texture(1), texture(2));
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let noise = Normal::new(0.0, 1.0 / 255.0).unwrap();
        let right_from_support = rig.right_from_left * left_from_support;
        let views = [
            (&rig.left, *left_from_support),
            (&rig.right, right_from_support),
        ];
        let mut images = Vec::new();
        let mut boxes = Vec::new();
        for (camera, from_support) in views {
            let view = View {
                camera,
                origin: from_support.inverse() * Point3::origin(),
                from_support,
            };
            let (w, h) = (1280usize, 720usize);
            let mut image = GrayImage::new(w, h, 0.5);
            let mut b = [
                f64::INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::NEG_INFINITY,
            ];
            for y in 0..h {
                for x in 0..w {
                    let uv = Point2::new(x as f64, y as f64);
                    let Some(d) = view.ray(&uv) else { continue };
                    let value = match solid.hit(&view.origin, &d) {
                        Some(t) => {
                            b = [
                                b[0].min(uv.x),
                                b[1].min(uv.y),
                                b[2].max(uv.x),
                                b[3].max(uv.y),
                            ];
                            on_solid(&(view.origin + d * t))
                        }
                        None => {
                            let t = -view.origin.z / d.z;
                            on_table(&(view.origin + d * t))
                        }
                    };
                    image.data[y * w + x] = value + noise.sample(&mut rng) as f32;
                }
            }
            images.push(image);
            boxes.push([b[0] - 0.5, b[1] - 0.5, b[2] + 0.5, b[3] + 0.5]);
        }
        let [l, r]: [GrayImage; 2] = images.try_into().unwrap();
        ([l, r], [boxes[0], boxes[1]])
    }

    /// `(cx, cy, r, h)` of `fit` minus those of `truth`.
    fn error(fit: &UprightSolid, truth: &UprightSolid) -> Vector4<f64> {
        Vector4::from(fit.params()) - Vector4::from(truth.params())
    }

    /// The support frame 0.4 m below the left camera, its z axis up (the camera's -z).
    fn table_below() -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 0.4),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
        )
    }

    #[test]
    fn a_tall_cone_seen_from_above_is_recovered_from_its_flank() {
        let rig = imperfect_converging_rig(0.0);
        let left_from_support = table_below();
        let truth = UprightSolid {
            kind: SolidKind::Cone,
            centre: Point2::new(0.04, 0.01),
            radius_m: 0.03,
            height_m: 0.11,
        };
        let ([left, right], [bl, br]) = pair(&truth, &rig, &left_from_support);
        let fit = fit_cone_surface(
            &left,
            &right,
            &rig,
            &left_from_support,
            &bl,
            &br,
            0.9,
            &ConeSurfaceConfig::default(),
        )
        .unwrap();
        let e = error(&fit.cone, &truth);
        // Within 0.3 mm each, and within the 99.9 % point of its covariance (4 degrees of
        // freedom: 18.47).
        assert!(e.amax() < 3e-4, "{e:?} {fit:?}");
        let nees = (e.transpose() * fit.covariance.try_inverse().unwrap() * e)[(0, 0)];
        eprintln!(
            "error {:?} mm, normalised {nees:.2}, ZNCC {:.3} over {}",
            e * 1e3,
            fit.zncc,
            fit.samples
        );
        assert!(nees < 18.47, "normalised error {nees:.1}: {e:?} {fit:?}");
        assert!(fit.zncc > 0.9 && fit.samples > 1000, "{fit:?}");
    }

    /// A cylinder boxed as a cone: the cone's fit refuses it, and the rival's fit (the same
    /// machinery with a flat top) explains its pixels, at the cylinder's height.
    #[test]
    fn a_cylinder_is_refused_as_a_cone_and_explained_by_the_rival() {
        let rig = imperfect_converging_rig(0.0);
        let left_from_support = table_below();
        let truth = UprightSolid {
            kind: SolidKind::Cylinder,
            centre: Point2::new(0.04, 0.01),
            radius_m: 0.025,
            height_m: 0.08,
        };
        let ([left, right], [bl, br]) = pair(&truth, &rig, &left_from_support);
        let config = ConeSurfaceConfig::default();
        let err = fit_cone_surface(
            &left,
            &right,
            &rig,
            &left_from_support,
            &bl,
            &br,
            0.9,
            &config,
        )
        .unwrap_err();
        assert!(err.starts_with("its surface"), "{err}");
        let problem = Problem::new(&left, &rig, &left_from_support, &bl, &br, &config).unwrap();
        let rival = optimise(SolidKind::Cylinder, &problem, &right, &rig, 0.5, &config).unwrap();
        let (solid, zncc) = (rival.solid, rival.at.zncc);
        let e = error(&solid, &truth);
        eprintln!("{err}; the rival {:?} mm off, ZNCC {zncc:.3}", e * 1e3);
        // Seen from above, the top's pixels hold its height and not its radius (which only the
        // rim and the steep wall do): the rival is there to explain the pixels, not to measure.
        assert!(e[3].abs() < 1e-3 && zncc > 0.85, "{e:?} {solid:?} {zncc}");
    }

    #[test]
    fn a_ray_down_the_axis_meets_the_apex_and_one_beside_the_base_misses() {
        let cone = UprightSolid {
            kind: SolidKind::Cone,
            centre: Point2::new(0.1, -0.05),
            radius_m: 0.03,
            height_m: 0.1,
        };
        let down = Vector3::new(0.0, 0.0, -1.0);
        // The apex is a double root: its parameter to the square root of the rounding.
        let t = cone.hit(&Point3::new(0.1, -0.05, 0.4), &down);
        assert!(t.is_some_and(|t| (t - 0.3).abs() < 1e-6), "{t:?}");
        // Half way out, straight down: the flank at half the height.
        let t = cone.hit(&Point3::new(0.115, -0.05, 0.4), &down);
        assert!(t.is_some_and(|t| (t - 0.35).abs() < 1e-9), "{t:?}");
        assert_eq!(cone.hit(&Point3::new(0.131, -0.05, 0.4), &down), None);
        // From beside, level with its middle: the near flank.
        let across = Vector3::new(-1.0, 0.0, 0.0);
        let t = cone.hit(&Point3::new(0.3, -0.05, 0.05), &across);
        assert!(t.is_some_and(|t| (t - (0.2 - 0.015)).abs() < 1e-9), "{t:?}");
        // The flank's normal there leans out by atan(h / r) from the vertical: a ray straight
        // down meets it at cos = sin(atan(r / h)), one from beside at cos(atan(r / h)).
        let flank = Point3::new(0.115, -0.05, 0.05);
        let lean = (0.03f64 / 0.1).atan();
        assert!((cone.incidence_cosine(&flank, &down) - lean.sin()).abs() < 1e-12);
        assert!((cone.incidence_cosine(&flank, &across) - lean.cos()).abs() < 1e-12);
    }

    #[test]
    fn a_ray_meets_a_cylinders_top_or_its_wall() {
        let cylinder = UprightSolid {
            kind: SolidKind::Cylinder,
            centre: Point2::new(0.0, 0.0),
            radius_m: 0.02,
            height_m: 0.08,
        };
        let down = Vector3::new(0.0, 0.0, -1.0);
        let t = cylinder.hit(&Point3::new(0.015, 0.0, 0.5), &down);
        assert!(t.is_some_and(|t| (t - 0.42).abs() < 1e-9), "{t:?}");
        assert_eq!(cylinder.hit(&Point3::new(0.021, 0.0, 0.5), &down), None);
        let across = Vector3::new(0.0, -1.0, 0.0);
        let t = cylinder.hit(&Point3::new(0.0, 0.3, 0.04), &across);
        assert!(t.is_some_and(|t| (t - 0.28).abs() < 1e-9), "{t:?}");
        // Head on, top and wall; a ray along the wall grazes it.
        assert_eq!(
            cylinder.incidence_cosine(&Point3::new(0.015, 0.0, 0.08), &down),
            1.0
        );
        assert_eq!(
            cylinder.incidence_cosine(&Point3::new(0.0, 0.02, 0.04), &across),
            1.0
        );
        assert_eq!(
            cylinder.incidence_cosine(&Point3::new(0.02, 0.0, 0.04), &across),
            0.0
        );
        // Above the top, level: it misses; the top's points are in the band, its rim's not.
        assert_eq!(cylinder.hit(&Point3::new(0.0, 0.3, 0.09), &across), None);
        assert!(cylinder.in_band(&Point3::new(0.01, 0.0, 0.08), [0.15, 0.85]));
        assert!(!cylinder.in_band(&Point3::new(0.019, 0.0, 0.08), [0.15, 0.85]));
        assert!(!cylinder.in_band(&Point3::new(0.02, 0.0, 0.075), [0.15, 0.85]));
    }

    #[test]
    fn the_hits_derivatives_match_central_differences() {
        let cone = UprightSolid {
            kind: SolidKind::Cone,
            centre: Point2::new(0.01, -0.02),
            radius_m: 0.025,
            height_m: 0.09,
        };
        let cylinder = UprightSolid {
            kind: SolidKind::Cylinder,
            ..cone
        };
        let o = Point3::new(0.05, 0.1, 0.4);
        // Rays from above towards points on the cone's flank, the cylinder's top and its wall
        // (the wall from beside, level with its middle).
        let rays = [
            (cone, o, Point3::new(0.02, -0.015, 0.05)),
            (cone, o, Point3::new(0.0, -0.03, 0.03)),
            (cylinder, o, Point3::new(0.015, -0.01, 0.09)),
            (
                cylinder,
                Point3::new(0.3, -0.02, 0.04),
                Point3::new(0.0, -0.02, 0.04),
            ),
        ];
        for (solid, o, towards) in rays {
            let d = (towards - o).normalize();
            let t = solid.hit(&o, &d).unwrap();
            let exact = solid.hit_derivatives(&o, &d, t).unwrap();
            for (k, exact) in exact.iter().enumerate() {
                let e = 1e-6;
                let at = |e: f64| {
                    let mut p = solid.params();
                    p[k] += e;
                    UprightSolid::from_params(solid.kind, &p)
                        .hit(&o, &d)
                        .unwrap()
                };
                let numeric = (at(e) - at(-e)) / (2.0 * e);
                assert!(
                    (numeric - exact).abs() < 1e-6 * (1.0 + exact.abs()),
                    "{:?} parameter {k}: {exact} against {numeric}",
                    solid.kind
                );
            }
        }
    }
}
