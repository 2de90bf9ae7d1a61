//! Two-view triangulation for a general (non-parallel, imperfect) rig, and the ideal
//! parallel-rig closed form kept for comparison.
//!
//! Inputs are measured (distorted) pixels in the left and right images; the result is the point
//! in the left camera's optical frame. Every method first undistorts both pixels, so the lens
//! model and the full `right_from_left` (rotation and all three translation components) are
//! used; nothing assumes the cameras are parallel.

use nalgebra::{Matrix3, Matrix4, Point2, Point3, Vector2, Vector3};

use super::rig::StereoRig;

/// Triangulation method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// Linear (DLT): the null vector of the 4x4 system `[x P3 - P1; y P3 - P2]` of both
    /// cameras, in normalised coordinates (Hartley & Zisserman 12.2).
    Dlt,
    /// The midpoint of the shortest segment between the two back-projected rays.
    Midpoint,
    /// Optimal two-view triangulation: both pixels are moved by the smallest total squared
    /// distance (in undistorted pixels) that makes them satisfy the epipolar constraint exactly,
    /// with Lindstrom's iterated correction ("Triangulation made easy", CVPR 2010: niter2, iterated
    /// to convergence), then the now intersecting rays are intersected.
    Optimal,
}

/// Settings of [`triangulate_in_left`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TriangulationConfig {
    /// Standard deviation of each pixel coordinate's measurement noise, in pixels; drives the
    /// covariance.
    pub pixel_sigma_px: f64,
    /// Points whose rays meet at a smaller angle are rejected: their depth is not determined.
    pub min_parallax_deg: f64,
    /// Points closer to either camera than this (along its optical axis) are rejected.
    pub min_depth_m: f64,
}

impl Default for TriangulationConfig {
    fn default() -> Self {
        Self {
            pixel_sigma_px: 0.3,
            min_parallax_deg: 0.05,
            min_depth_m: 1e-3,
        }
    }
}

/// A triangulated point with its quality.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TriangulatedPoint {
    pub p_in_left: Point3<f64>,
    /// First-order covariance of `p_in_left` (m^2): `(sum_i J_i^T J_i / sigma^2)^-1`, `J_i` the 2x3
    /// Jacobian of camera i's full projection (distortion included) at the point.
    pub covariance_m2: Matrix3<f64>,
    /// Distance in pixels between each measured pixel and the reprojection of the point:
    /// `[left, right]`.
    pub reprojection_px: [f64; 2],
    /// Angle between the two rays at the point, in degrees.
    pub parallax_deg: f64,
    /// Depth along each camera's optical axis, in metres: `[left, right]`.
    pub depth_m: [f64; 2],
}

/// Why a correspondence gave no point. Not an error: the caller says why the point was skipped.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum Rejection {
    #[error("pixel ({u:.2}, {v:.2}) in the {side} image cannot be undistorted (outside the lens model's range)")]
    NotUndistortable { side: &'static str, u: f64, v: f64 },
    #[error("the rays are parallel: no intersection")]
    ParallelRays,
    #[error("point is behind the {side} camera (depth {depth_m:.4} m, minimum {min_depth_m} m)")]
    Behind {
        side: &'static str,
        depth_m: f64,
        min_depth_m: f64,
    },
    #[error("parallax {parallax_deg:.4} deg is below the minimum {min_parallax_deg} deg: depth not determined")]
    LowParallax {
        parallax_deg: f64,
        min_parallax_deg: f64,
    },
    #[error("the covariance is singular (degenerate geometry)")]
    Degenerate,
}

/// Triangulates a left/right pixel correspondence into the left camera's frame, with the chosen
/// method, and reports its covariance, reprojection errors, parallax and depths.
pub fn triangulate_in_left(
    rig: &StereoRig,
    uv_left_px: &Point2<f64>,
    uv_right_px: &Point2<f64>,
    method: Method,
    config: &TriangulationConfig,
) -> Result<TriangulatedPoint, Rejection> {
    let xl = rig
        .left
        .normalized_from_pixel(uv_left_px)
        .ok_or(Rejection::NotUndistortable {
            side: "left",
            u: uv_left_px.x,
            v: uv_left_px.y,
        })?;
    let xr = rig
        .right
        .normalized_from_pixel(uv_right_px)
        .ok_or(Rejection::NotUndistortable {
            side: "right",
            u: uv_right_px.x,
            v: uv_right_px.y,
        })?;
    let p_in_left = match method {
        Method::Dlt => dlt_in_left(rig, &xl, &xr),
        Method::Midpoint => midpoint_in_left(rig, &xl, &xr),
        Method::Optimal => {
            let (xl_c, xr_c) = optimal_correction(rig, &xl, &xr);
            midpoint_in_left(rig, &xl_c, &xr_c)
        }
    }
    .ok_or(Rejection::ParallelRays)?;
    assess(rig, p_in_left, uv_left_px, uv_right_px, config)
}

/// Quality of a point already triangulated: depths, parallax, reprojection and covariance.
fn assess(
    rig: &StereoRig,
    p_in_left: Point3<f64>,
    uv_left_px: &Point2<f64>,
    uv_right_px: &Point2<f64>,
    config: &TriangulationConfig,
) -> Result<TriangulatedPoint, Rejection> {
    let p_in_right = rig.right_from_left * p_in_left;
    for (side, depth_m) in [("left", p_in_left.z), ("right", p_in_right.z)] {
        if !(depth_m >= config.min_depth_m) {
            return Err(Rejection::Behind {
                side,
                depth_m,
                min_depth_m: config.min_depth_m,
            });
        }
    }
    let ray_left = p_in_left.coords;
    let ray_right = p_in_left - rig.right_center_in_left();
    let parallax_deg = ray_left.angle(&ray_right).to_degrees();
    if parallax_deg < config.min_parallax_deg {
        return Err(Rejection::LowParallax {
            parallax_deg,
            min_parallax_deg: config.min_parallax_deg,
        });
    }
    let (proj_left, j_left) = rig
        .left
        .project_with_jacobian(&p_in_left)
        .ok_or(Rejection::Degenerate)?;
    let (proj_right, j_right_local) = rig
        .right
        .project_with_jacobian(&p_in_right)
        .ok_or(Rejection::Degenerate)?;
    let r_rl = rig
        .right_from_left
        .rotation
        .to_rotation_matrix()
        .into_inner();
    let j_right = j_right_local * r_rl;
    let sigma2 = config.pixel_sigma_px * config.pixel_sigma_px;
    let information = (j_left.transpose() * j_left + j_right.transpose() * j_right) / sigma2;
    let covariance_m2 = information.try_inverse().ok_or(Rejection::Degenerate)?;
    let covariance_m2 = 0.5 * (covariance_m2 + covariance_m2.transpose());
    Ok(TriangulatedPoint {
        p_in_left,
        covariance_m2,
        reprojection_px: [
            (proj_left - uv_left_px).norm(),
            (proj_right - uv_right_px).norm(),
        ],
        parallax_deg,
        depth_m: [p_in_left.z, p_in_right.z],
    })
}

/// DLT on normalised coordinates with `P_l = [I | 0]`, `P_r = [R | T]`.
fn dlt_in_left(rig: &StereoRig, xl: &Vector2<f64>, xr: &Vector2<f64>) -> Option<Point3<f64>> {
    let r = rig
        .right_from_left
        .rotation
        .to_rotation_matrix()
        .into_inner();
    let t = rig.right_from_left.translation.vector;
    let mut p_r = nalgebra::Matrix3x4::zeros();
    p_r.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    p_r.set_column(3, &t);
    let mut p_l = nalgebra::Matrix3x4::zeros();
    p_l.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&Matrix3::identity());
    let mut a = Matrix4::zeros();
    a.set_row(0, &(p_l.row(2) * xl.x - p_l.row(0)));
    a.set_row(1, &(p_l.row(2) * xl.y - p_l.row(1)));
    a.set_row(2, &(p_r.row(2) * xr.x - p_r.row(0)));
    a.set_row(3, &(p_r.row(2) * xr.y - p_r.row(1)));
    // Null vector: eigenvector of A^T A with the smallest eigenvalue.
    let eig = (a.transpose() * a).symmetric_eigen();
    let (i_min, _) = eig
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|x, y| x.1.total_cmp(y.1))?;
    let x = eig.eigenvectors.column(i_min);
    if x[3].abs() < 1e-15 {
        return None;
    }
    Some(Point3::new(x[0] / x[3], x[1] / x[3], x[2] / x[3]))
}

/// Midpoint of the common perpendicular of the rays `s d_l` (from the left centre) and
/// `c_r + t d_r` (from the right centre), all in the left frame.
fn midpoint_in_left(rig: &StereoRig, xl: &Vector2<f64>, xr: &Vector2<f64>) -> Option<Point3<f64>> {
    let left_from_right = rig.left_from_right();
    let c_r = left_from_right.translation.vector;
    let d_l = Vector3::new(xl.x, xl.y, 1.0);
    let d_r = left_from_right.rotation * Vector3::new(xr.x, xr.y, 1.0);
    // Solve [d_l -d_r] [s t]^T = c_r in the least-squares sense.
    let a = d_l.dot(&d_l);
    let b = d_l.dot(&d_r);
    let c = d_r.dot(&d_r);
    let d = d_l.dot(&c_r);
    let e = d_r.dot(&c_r);
    let den = a * c - b * b;
    if den.abs() < 1e-14 * a * c {
        return None;
    }
    let s = (d * c - b * e) / den;
    let t = (b * d - a * e) / den;
    let on_left = d_l * s;
    let on_right = c_r + d_r * t;
    Some(Point3::from(0.5 * (on_left + on_right)))
}

/// Lindstrom's optimal correction in undistorted pixel space: returns corrected normalised
/// points satisfying `x_r^T E x_l = 0`.
///
/// With `F` on undistorted pixels, `n = S F^T u_r`, `n' = S F u_l` (the constraint's gradients),
/// `Ẽ = S F S^T` and `c = u_r^T F u_l`, the constraint along the step `(-λ n, -λ n')` is the quadratic
/// `c - 2 b λ + a λ^2 = 0` with `a = n'^T Ẽ n`, `b = (n·n + n'·n')/2`, solved by
/// `λ = c / (b + sqrt(b^2 - a c))`. The step directions are then re-evaluated at the corrected
/// points and the step recomputed from the measured points (niter2); repeated until the points
/// stop moving.
fn optimal_correction(
    rig: &StereoRig,
    xl: &Vector2<f64>,
    xr: &Vector2<f64>,
) -> (Vector2<f64>, Vector2<f64>) {
    let kl = rig.left.k_matrix();
    let kr = rig.right.k_matrix();
    // Unnormalised F so pixel units are exact.
    let f = rig.right.k_inverse().transpose() * rig.essential() * rig.left.k_inverse();
    let ul = kl * Vector3::new(xl.x, xl.y, 1.0);
    let ur = kr * Vector3::new(xr.x, xr.y, 1.0);
    let e_tilde = f.fixed_view::<2, 2>(0, 0).into_owned();
    let c = ur.dot(&(f * ul));
    let n0 = (f.transpose() * ur).fixed_rows::<2>(0).into_owned(); // gradient w.r.t. u_l
    let m0 = (f * ul).fixed_rows::<2>(0).into_owned(); // gradient w.r.t. u_r
    let mut n = n0;
    let mut m = m0;
    let mut dl = Vector2::zeros();
    let mut dr = Vector2::zeros();
    for _ in 0..10 {
        let a = m.dot(&(e_tilde * n));
        let b = 0.5 * (n0.dot(&n) + m0.dot(&m));
        let disc = b * b - a * c;
        if disc < 0.0 || b + disc.sqrt() == 0.0 {
            break;
        }
        let lambda = c / (b + disc.sqrt());
        let new_dl = -lambda * n;
        let new_dr = -lambda * m;
        let moved = (new_dl - dl).norm() + (new_dr - dr).norm();
        dl = new_dl;
        dr = new_dr;
        // Gradients at the corrected points.
        n = n0 + e_tilde.transpose() * dr;
        m = m0 + e_tilde * dl;
        if moved < 1e-12 {
            break;
        }
    }
    let ul_c = Vector2::new(ul.x + dl.x, ul.y + dl.y);
    let ur_c = Vector2::new(ur.x + dr.x, ur.y + dr.y);
    (
        Vector2::new(
            (ul_c.x - rig.left.cx_px) / rig.left.fx_px,
            (ul_c.y - rig.left.cy_px) / rig.left.fy_px,
        ),
        Vector2::new(
            (ur_c.x - rig.right.cx_px) / rig.right.fx_px,
            (ur_c.y - rig.right.cy_px) / rig.right.fy_px,
        ),
    )
}

/// The ideal parallel-rig closed form (seed C): `z = f b / d`, `x = (u_l - c_x) z / f`,
/// `y = (v_l - c_y) z / f`, with `d = u_l - u_r`, on the raw pixels, in the left frame. It assumes
/// identical, distortion-free, perfectly parallel cameras displaced along x; on a real rig it is
/// only correct after rectification. `None` for a non-positive disparity.
pub fn triangulate_parallel_closed_form(
    f_px: f64,
    baseline_m: f64,
    principal_point_px: &Point2<f64>,
    uv_left_px: &Point2<f64>,
    uv_right_px: &Point2<f64>,
) -> Option<Point3<f64>> {
    let d = uv_left_px.x - uv_right_px.x;
    if !(d > 0.0) {
        return None;
    }
    let z = f_px * baseline_m / d;
    Some(Point3::new(
        (uv_left_px.x - principal_point_px.x) * z / f_px,
        (uv_left_px.y - principal_point_px.y) * z / f_px,
        z,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::camera::{ImageSize, PinholeCamera};
    use crate::geometry::distortion::Distortion;
    use nalgebra::Isometry3;
    use proptest::prelude::*;
    use rand::{Rng, SeedableRng};
    use rand_distr::{Distribution, Normal};

    fn imperfect_rig() -> StereoRig {
        crate::geometry::test_rigs::imperfect_converging_rig(0.004)
    }

    fn project_pair(rig: &StereoRig, p: &Point3<f64>) -> (Point2<f64>, Point2<f64>) {
        (
            rig.left.project(p).unwrap(),
            rig.right.project(&(rig.right_from_left * p)).unwrap(),
        )
    }

    proptest! {
        /// Project then triangulate returns the point, for every method, noise-free.
        #[test]
        fn project_then_triangulate_round_trips(x in -0.3f64..0.3, y in -0.2f64..0.2, z in 0.3f64..2.5) {
            let rig = imperfect_rig();
            let p = Point3::new(x, y, z);
            let (ul, ur) = project_pair(&rig, &p);
            for method in [Method::Dlt, Method::Midpoint, Method::Optimal] {
                let t = triangulate_in_left(&rig, &ul, &ur, method, &TriangulationConfig::default());
                prop_assert!(t.is_ok(), "{method:?}: {t:?}");
                let t = t.map_err(|e| TestCaseError::fail(e.to_string()))?;
                prop_assert!((t.p_in_left - p).norm() < 1e-8 * z.max(1.0), "{method:?}: {} vs {p}", t.p_in_left);
                prop_assert!(t.reprojection_px[0] < 1e-6 && t.reprojection_px[1] < 1e-6);
            }
        }
    }

    /// Gauss-Newton on the full reprojection error: the reference for the optimal method.
    fn bundle_adjust_point(
        rig: &StereoRig,
        ul: &Point2<f64>,
        ur: &Point2<f64>,
        start: Point3<f64>,
    ) -> Point3<f64> {
        let mut p = start;
        let r_rl = rig
            .right_from_left
            .rotation
            .to_rotation_matrix()
            .into_inner();
        for _ in 0..50 {
            let (pl, jl) = rig.left.project_with_jacobian(&p).unwrap();
            let (pr, jr) = rig
                .right
                .project_with_jacobian(&(rig.right_from_left * p))
                .unwrap();
            let jr = jr * r_rl;
            let rl = pl - ul;
            let rr = pr - ur;
            let h = jl.transpose() * jl + jr.transpose() * jr;
            let g = jl.transpose() * rl + jr.transpose() * rr;
            let step = h.try_inverse().unwrap() * g;
            p -= step;
            if step.norm() < 1e-14 {
                break;
            }
        }
        p
    }

    #[test]
    fn optimal_matches_reprojection_minimum_on_undistorted_rig() {
        // Without distortion, minimising the epipolar correction in undistorted pixels is the
        // maximum-likelihood point: it must agree with bundle adjustment of the point.
        let mut rig = imperfect_rig();
        rig.left.distortion = Distortion::NONE;
        rig.right.distortion = Distortion::NONE;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let noise = Normal::new(0.0, 1.0).unwrap();
        for _ in 0..50 {
            let p = Point3::new(
                rng.gen_range(-0.3..0.3),
                rng.gen_range(-0.2..0.2),
                rng.gen_range(0.4..2.0),
            );
            let (mut ul, mut ur) = project_pair(&rig, &p);
            ul.x += noise.sample(&mut rng);
            ul.y += noise.sample(&mut rng);
            ur.x += noise.sample(&mut rng);
            ur.y += noise.sample(&mut rng);
            let opt = triangulate_in_left(
                &rig,
                &ul,
                &ur,
                Method::Optimal,
                &TriangulationConfig::default(),
            )
            .unwrap();
            let ba = bundle_adjust_point(&rig, &ul, &ur, opt.p_in_left);
            assert!(
                (opt.p_in_left - ba).norm() < 1e-9 * p.z,
                "optimal {} vs BA {ba}",
                opt.p_in_left
            );
            // The other methods are not optimal: their reprojection error is never smaller.
            let mid = triangulate_in_left(
                &rig,
                &ul,
                &ur,
                Method::Midpoint,
                &TriangulationConfig::default(),
            )
            .unwrap();
            let cost =
                |t: &TriangulatedPoint| t.reprojection_px[0].powi(2) + t.reprojection_px[1].powi(2);
            assert!(cost(&opt) <= cost(&mid) + 1e-9);
        }
    }

    #[test]
    fn covariance_predicts_the_scatter() {
        // Monte Carlo: the scatter of triangulated points under sigma = 0.5 px pixel noise matches
        // the propagated covariance. With 2000 samples the sample variance of each axis has a
        // relative standard error of sqrt(2/2000) = 3 %; allow 5 sigma (15 %).
        let rig = imperfect_rig();
        let config = TriangulationConfig {
            pixel_sigma_px: 0.5,
            ..Default::default()
        };
        let p = Point3::new(0.05, -0.03, 0.8);
        let (ul, ur) = project_pair(&rig, &p);
        let predicted = triangulate_in_left(&rig, &ul, &ur, Method::Optimal, &config)
            .unwrap()
            .covariance_m2;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let noise = Normal::new(0.0, config.pixel_sigma_px).unwrap();
        let n = 2000;
        let mut samples = Vec::with_capacity(n);
        for _ in 0..n {
            let ul_n = Point2::new(ul.x + noise.sample(&mut rng), ul.y + noise.sample(&mut rng));
            let ur_n = Point2::new(ur.x + noise.sample(&mut rng), ur.y + noise.sample(&mut rng));
            samples.push(
                triangulate_in_left(&rig, &ul_n, &ur_n, Method::Optimal, &config)
                    .unwrap()
                    .p_in_left
                    .coords,
            );
        }
        let mean = samples.iter().sum::<Vector3<f64>>() / n as f64;
        let cov = samples
            .iter()
            .map(|s| (s - mean) * (s - mean).transpose())
            .sum::<Matrix3<f64>>()
            / (n as f64 - 1.0);
        for i in 0..3 {
            let ratio = cov[(i, i)] / predicted[(i, i)];
            assert!(
                (ratio - 1.0).abs() < 0.15,
                "axis {i}: sample {} vs predicted {}",
                cov[(i, i)],
                predicted[(i, i)]
            );
        }
    }

    #[test]
    fn rejects_points_behind_and_without_parallax() {
        let rig = imperfect_rig();
        // A point behind both cameras still projects through the same pixels if mirrored; build
        // the correspondence from a point behind: rays then meet behind the cameras.
        let p = Point3::new(0.05, 0.0, 1.0);
        let (ul, _) = project_pair(&rig, &p);
        // Right pixel far to the right of where the point would be: rays diverge forward.
        let ur_bad = Point2::new(
            1270.0,
            rig.right.project(&(rig.right_from_left * p)).unwrap().y,
        );
        let r = triangulate_in_left(
            &rig,
            &ul,
            &ur_bad,
            Method::Midpoint,
            &TriangulationConfig::default(),
        );
        assert!(matches!(r, Err(Rejection::Behind { .. })), "{r:?}");
        // A point 2 km away: parallax about 0.003 deg.
        let far = Point3::new(0.0, 0.0, 2000.0);
        let (ul, ur) = project_pair(&rig, &far);
        let r = triangulate_in_left(
            &rig,
            &ul,
            &ur,
            Method::Optimal,
            &TriangulationConfig::default(),
        );
        assert!(matches!(r, Err(Rejection::LowParallax { .. })), "{r:?}");
    }

    #[test]
    fn parallel_closed_form_is_exact_on_an_ideal_rig() {
        let cam = PinholeCamera::new(
            800.0,
            800.0,
            640.0,
            360.0,
            Distortion::NONE,
            ImageSize::new(1280, 720),
        )
        .unwrap();
        let rig = StereoRig::new(cam, cam, Isometry3::translation(-0.12, 0.0, 0.0)).unwrap();
        let p = Point3::new(0.1, -0.05, 0.9);
        let (ul, ur) = project_pair(&rig, &p);
        let q = triangulate_parallel_closed_form(800.0, 0.12, &Point2::new(640.0, 360.0), &ul, &ur)
            .unwrap();
        assert!((q - p).norm() < 1e-12);
        assert!(triangulate_parallel_closed_form(
            800.0,
            0.12,
            &Point2::new(640.0, 360.0),
            &ur,
            &ul
        )
        .is_none());
    }
}
