//! Hand-eye calibration: `flange_from_camera` of a camera on the arm (eye-in-hand) or
//! `base_from_camera` of a fixed camera watching a target on the arm (eye-to-hand), from robot
//! poses and camera-from-target poses.
//!
//! Eye-in-hand: the target is fixed in the base frame, so for every pose `i`
//! `base_from_target = G_i X C_i` with `G_i = base_from_flange_i`, `X = flange_from_camera` and
//! `C_i = camera_from_target_i`. Two poses give `A X = X B` with `A = G_j^-1 G_i` (the flange's
//! motion) and `B = C_j C_i^-1` (the camera's). Eye-to-hand is the same problem with
//! `G_i = flange_from_base_i` (the inverse robot pose): then `X = base_from_camera` and the
//! constant is `flange_from_target`.
//!
//! Closed-form solvers of `A X = X B` over all pose pairs `i < j`:
//! - Tsai-Lenz (1989): modified Rodrigues vectors, `skew(P_A + P_B) P'_X = P_B - P_A` in least
//!   squares, then the translation from `(R_A - I) t_X = R_X t_B - t_A`;
//! - Park-Martin (1994): the rotation vectors satisfy `alpha_A = R_X beta_B`; `R_X` is the
//!   orthogonal Procrustes solution of `sum alpha beta^T` (SVD), the translation as above;
//! - Daniilidis (1999): unit dual quaternions, rotation and translation together from the null
//!   space of the stacked `6 x 8` screw-congruence equations.
//!
//! Then [`calibrate`] refines `X` and the constant jointly by Gauss-Newton over all poses (not
//! pose pairs), with residuals of the predicted against the measured camera pose weighted by
//! the expected noise and a Huber loss (IRLS), and gives the covariance of `X`, residuals per pose,
//! a degeneracy check (too few poses, too small or too parallel rotations) and a leave-one-out
//! consistency figure.

use nalgebra::{
    DMatrix, Isometry3, Matrix3, Matrix6, Point3, Quaternion, Rotation3, SMatrix, SVector,
    Translation3, UnitQuaternion, Vector3, Vector6,
};
use serde::Serialize;

use crate::geometry::transform::skew;

/// One observation: the robot's pose and the camera's view of the target at that moment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PosePair {
    /// `base_from_flange` (eye-in-hand) or `flange_from_base` (eye-to-hand: see the module doc).
    pub robot: Isometry3<f64>,
    /// `camera_from_target`.
    pub camera_from_target: Isometry3<f64>,
}

/// A closed-form solver of `A X = X B`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    TsaiLenz,
    ParkMartin,
    Daniilidis,
}

impl Method {
    pub const ALL: [Method; 3] = [Method::TsaiLenz, Method::ParkMartin, Method::Daniilidis];
}

/// Settings of [`calibrate`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct HandEyeConfig {
    /// The closed-form start of the refinement.
    pub initial: Method,
    /// Expected noise of a camera pose relative to the prediction: rotation (rad, per axis) and
    /// translation (m, per axis). They weight rotation against translation residuals.
    pub rotation_sigma_rad: f64,
    pub translation_sigma_m: f64,
    /// Huber threshold on a pose's weighted residual norm (in sigmas).
    pub huber_k: f64,
    pub max_iterations: usize,
    /// Fewer poses are refused.
    pub min_poses: usize,
    /// Robot motions rotating less than this do not count towards the rotation checks.
    pub min_rotation_deg: f64,
    /// Refuse when the rotation axes of the motions span less than this angle (deg): the
    /// translation along a common axis is then undetermined.
    pub min_axis_spread_deg: f64,
    /// Warn below this axis spread (deg).
    pub warn_axis_spread_deg: f64,
    /// Compute the leave-one-out figure (one refinement per pose).
    pub leave_one_out: bool,
}

impl Default for HandEyeConfig {
    fn default() -> Self {
        Self {
            initial: Method::ParkMartin,
            rotation_sigma_rad: 2e-3,
            translation_sigma_m: 3e-3,
            huber_k: 3.0,
            max_iterations: 50,
            min_poses: 3,
            min_rotation_deg: 5.0,
            min_axis_spread_deg: 5.0,
            warn_axis_spread_deg: 15.0,
            leave_one_out: true,
        }
    }
}

/// Why hand-eye calibration refused the data.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HandEyeError {
    #[error("{found} poses given; at least {min} are needed")]
    TooFewPoses { found: usize, min: usize },
    #[error("only {found} robot motions rotate by at least {min_deg} deg; at least 2 are needed (largest rotation {largest_deg:.2} deg)")]
    TooLittleRotation {
        found: usize,
        min_deg: f64,
        largest_deg: f64,
    },
    #[error("the rotation axes of the robot motions span only {spread_deg:.2} deg (minimum {min_deg} deg): rotate about at least two clearly different axes")]
    ParallelAxes { spread_deg: f64, min_deg: f64 },
    #[error("the {method:?} solver found no solution (degenerate motions)")]
    Degenerate { method: Method },
}

/// Residual of one pose after refinement.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PoseResidual {
    pub rotation_rad: f64,
    pub translation_m: f64,
    /// IRLS weight of the pose at the end (1: inlier; below: down-weighted by the Huber loss).
    pub weight: f64,
}

/// The result of [`calibrate`].
#[derive(Debug, Clone, PartialEq)]
pub struct HandEyeResult {
    /// `flange_from_camera` (eye-in-hand) or `base_from_camera` (eye-to-hand).
    pub x: Isometry3<f64>,
    /// `base_from_target` (eye-in-hand) or `flange_from_target` (eye-to-hand).
    pub constant: Isometry3<f64>,
    /// The closed-form start.
    pub initial_x: Isometry3<f64>,
    /// Covariance of `X` under a right perturbation `X exp([w; v])`: rotation `w` (rad) then
    /// translation `v` (m), scaled by the a-posteriori variance factor.
    pub covariance: Matrix6<f64>,
    pub residuals: Vec<PoseResidual>,
    pub rms_rotation_rad: f64,
    pub rms_translation_m: f64,
    /// Angle spanned by the motions' rotation axes (deg) and the largest motion rotation (deg).
    pub axis_spread_deg: f64,
    pub largest_rotation_deg: f64,
    /// Largest change of `X` when one pose is left out: rotation (rad) and translation (m).
    pub leave_one_out: Option<(f64, f64)>,
    pub warnings: Vec<String>,
    pub iterations: usize,
}

impl HandEyeResult {
    /// Standard deviations of `X`: rotation per axis (rad) and translation per axis (m).
    pub fn sigmas(&self) -> ([f64; 3], [f64; 3]) {
        let d = |i: usize| self.covariance[(i, i)].max(0.0).sqrt();
        ([d(0), d(1), d(2)], [d(3), d(4), d(5)])
    }
}

/// The motions `(A, B)` of all pose pairs `i < j`: `A = G_j^-1 G_i`, `B = C_j C_i^-1`.
pub fn motions(pairs: &[PosePair]) -> Vec<(Isometry3<f64>, Isometry3<f64>)> {
    let mut out = Vec::new();
    for i in 0..pairs.len() {
        for j in i + 1..pairs.len() {
            let a = pairs[j].robot.inverse() * pairs[i].robot;
            let b = pairs[j].camera_from_target * pairs[i].camera_from_target.inverse();
            out.push((a, b));
        }
    }
    out
}

/// The translation of `A X = X B` given `R_X`: least squares of `(R_A - I) t = R_X t_B - t_A`.
fn solve_translation(
    motions: &[(Isometry3<f64>, Isometry3<f64>)],
    r_x: &Rotation3<f64>,
) -> Option<Vector3<f64>> {
    let mut ata = Matrix3::zeros();
    let mut atb = Vector3::zeros();
    for (a, b) in motions {
        let m = a.rotation.to_rotation_matrix().into_inner() - Matrix3::identity();
        let rhs = r_x * b.translation.vector - a.translation.vector;
        ata += m.transpose() * m;
        atb += m.transpose() * rhs;
    }
    ata.try_inverse().map(|inv| inv * atb)
}

/// Solves `A X = X B` in closed form (module doc); `None` for degenerate motions.
pub fn solve_ax_xb(
    motions: &[(Isometry3<f64>, Isometry3<f64>)],
    method: Method,
) -> Option<Isometry3<f64>> {
    if motions.len() < 2 {
        return None;
    }
    let rotation = match method {
        Method::TsaiLenz => tsai_lenz_rotation(motions)?,
        Method::ParkMartin => park_martin_rotation(motions)?,
        Method::Daniilidis => return daniilidis(motions),
    };
    let t = solve_translation(motions, &rotation)?;
    Some(Isometry3::from_parts(
        Translation3::from(t),
        UnitQuaternion::from_rotation_matrix(&rotation),
    ))
}

/// Modified Rodrigues vector `2 sin(theta / 2) n`.
fn modified_rodrigues(q: &UnitQuaternion<f64>) -> Vector3<f64> {
    let q = if q.w < 0.0 {
        UnitQuaternion::new_unchecked(-q.into_inner())
    } else {
        *q
    };
    2.0 * q.imag()
}

fn tsai_lenz_rotation(motions: &[(Isometry3<f64>, Isometry3<f64>)]) -> Option<Rotation3<f64>> {
    let mut ata = Matrix3::zeros();
    let mut atb = Vector3::zeros();
    for (a, b) in motions {
        let pa = modified_rodrigues(&a.rotation);
        let pb = modified_rodrigues(&b.rotation);
        let m = skew(&(pa + pb));
        let rhs = pb - pa;
        ata += m.transpose() * m;
        atb += m.transpose() * rhs;
    }
    let p_prime = ata.try_inverse()? * atb;
    let p = 2.0 * p_prime / (1.0 + p_prime.norm_squared()).sqrt();
    let n2 = p.norm_squared();
    let r = (1.0 - n2 / 2.0) * Matrix3::identity()
        + 0.5 * (p * p.transpose() + (4.0 - n2).max(0.0).sqrt() * skew(&p));
    Some(crate::geometry::transform::nearest_rotation(&r))
}

fn park_martin_rotation(motions: &[(Isometry3<f64>, Isometry3<f64>)]) -> Option<Rotation3<f64>> {
    // alpha = R_X beta: maximise sum alpha^T R beta (orthogonal Procrustes).
    let mut h = Matrix3::zeros();
    for (a, b) in motions {
        h += a.rotation.scaled_axis() * b.rotation.scaled_axis().transpose();
    }
    let svd = h.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let d = (u * v_t).determinant().signum();
    let r = u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * v_t;
    (h.norm() > 0.0).then(|| Rotation3::from_matrix_unchecked(r))
}

/// `(real, dual)` unit dual quaternion of a rigid transform: `q` and `q' = (0, t) q / 2`.
fn dual_quaternion(t: &Isometry3<f64>) -> (Quaternion<f64>, Quaternion<f64>) {
    let q = t.rotation.into_inner();
    let tq = Quaternion::from_parts(0.0, t.translation.vector);
    (q, tq * q * 0.5)
}

fn daniilidis(motions: &[(Isometry3<f64>, Isometry3<f64>)]) -> Option<Isometry3<f64>> {
    let mut t = DMatrix::<f64>::zeros(6 * motions.len(), 8);
    for (k, (a, b)) in motions.iter().enumerate() {
        let (qa, qa_d) = dual_quaternion(a);
        let (mut qb, mut qb_d) = dual_quaternion(b);
        // The screw congruence needs equal scalar parts (of the real and the dual quaternion):
        // choose the sign of b that matches a best in both (the real parts alone are ambiguous
        // for rotations near 180 deg).
        let same = (qa.w - qb.w).powi(2) + (qa_d.w - qb_d.w).powi(2);
        let flipped = (qa.w + qb.w).powi(2) + (qa_d.w + qb_d.w).powi(2);
        if flipped < same {
            qb = -qb;
            qb_d = -qb_d;
        }
        let (a_v, a_dv, b_v, b_dv) = (qa.imag(), qa_d.imag(), qb.imag(), qb_d.imag());
        let mut block = SMatrix::<f64, 6, 8>::zeros();
        block.fixed_view_mut::<3, 1>(0, 0).copy_from(&(a_v - b_v));
        block
            .fixed_view_mut::<3, 3>(0, 1)
            .copy_from(&skew(&(a_v + b_v)));
        block.fixed_view_mut::<3, 1>(3, 0).copy_from(&(a_dv - b_dv));
        block
            .fixed_view_mut::<3, 3>(3, 1)
            .copy_from(&skew(&(a_dv + b_dv)));
        block.fixed_view_mut::<3, 1>(3, 4).copy_from(&(a_v - b_v));
        block
            .fixed_view_mut::<3, 3>(3, 5)
            .copy_from(&skew(&(a_v + b_v)));
        t.view_mut((6 * k, 0), (6, 8)).copy_from(&block);
    }
    let svd = (t.transpose() * &t).symmetric_eigen();
    // The two eigenvectors of the smallest eigenvalues span the solutions.
    let mut order: Vec<usize> = (0..8).collect();
    order.sort_by(|&i, &j| svd.eigenvalues[i].total_cmp(&svd.eigenvalues[j]));
    let v7 = svd.eigenvectors.column(order[0]).into_owned();
    let v8 = svd.eigenvectors.column(order[1]).into_owned();
    let (u1, d1) = (v7.rows(0, 4).into_owned(), v7.rows(4, 4).into_owned());
    let (u2, d2) = (v8.rows(0, 4).into_owned(), v8.rows(4, 4).into_owned());
    // lambda1 v7 + lambda2 v8 with |q| = 1 and q . q' = 0; s = lambda1 / lambda2.
    let (a, b, c) = (u1.dot(&d1), u1.dot(&d2) + u2.dot(&d1), u2.dot(&d2));
    let roots: Vec<f64> = if a.abs() < 1e-12 {
        if b.abs() < 1e-12 {
            return None;
        }
        vec![-c / b]
    } else {
        let disc = b * b - 4.0 * a * c;
        if disc < 0.0 {
            return None;
        }
        vec![
            (-b + disc.sqrt()) / (2.0 * a),
            (-b - disc.sqrt()) / (2.0 * a),
        ]
    };
    // Of the admissible roots, the one whose transform satisfies the motions best (the
    // textbook choice, the larger norm, can pick a solution turned by 180 deg when the two
    // smallest singular values are close).
    let candidate = |s: f64| -> Option<Isometry3<f64>> {
        let val = s * s * u1.dot(&u1) + 2.0 * s * u1.dot(&u2) + u2.dot(&u2);
        if !(val > 0.0) {
            return None;
        }
        let l2 = 1.0 / val.sqrt();
        let sol = &v7 * (s * l2) + &v8 * l2;
        let q = Quaternion::new(sol[0], sol[1], sol[2], sol[3]);
        let q_d = Quaternion::new(sol[4], sol[5], sol[6], sol[7]);
        let t = (q_d * q.conjugate()) * 2.0;
        let rotation = UnitQuaternion::try_new(q, 1e-9)?;
        Some(Isometry3::from_parts(
            Translation3::from(t.imag()),
            rotation,
        ))
    };
    let residual = |x: &Isometry3<f64>| -> f64 {
        motions
            .iter()
            .map(|(a, b)| {
                let d = (a * x).inverse() * (x * b);
                d.rotation.angle() + d.translation.vector.norm()
            })
            .sum()
    };
    roots
        .iter()
        .filter_map(|&s| candidate(s))
        .min_by(|x, y| residual(x).total_cmp(&residual(y)))
}

/// Solves the robot-world / hand-eye problem `A_i X = Z B_i` for all `i` in closed form (the
/// Kronecker formulation of Li, Wang and Wu 2010 / Shah 2013): the rotations from the null
/// vector of the stacked `(I (x) R_A) vec(R_X) - (R_B^T (x) I) vec(R_Z) = 0` (scaled to unit
/// determinant, then each projected to the nearest rotation), the translations from the least
/// squares of `R_A t_X - t_Z = R_Z t_B - t_A`. `X` and `Z` are the two fixed unknowns (for a
/// camera on the arm: the hand-eye transform and the world-to-base transform, in whichever
/// direction the `A_i`, `B_i` are given), `A_i`, `B_i` the measured pairs. `None` when fewer than
/// three pairs are given or the system is degenerate.
pub fn solve_ax_zb(
    pairs: &[(Isometry3<f64>, Isometry3<f64>)],
) -> Option<(Isometry3<f64>, Isometry3<f64>)> {
    if pairs.len() < 3 {
        return None;
    }
    let mut ktk = SMatrix::<f64, 18, 18>::zeros();
    for (a, b) in pairs {
        let ra = a.rotation.to_rotation_matrix().into_inner();
        let rb = b.rotation.to_rotation_matrix().into_inner();
        let mut k = SMatrix::<f64, 9, 18>::zeros();
        // Column-major vec: vec(R_A R_X) = (I (x) R_A) vec(R_X); vec(R_Z R_B) = (R_B^T (x) I) vec(R_Z).
        for col in 0..3 {
            k.fixed_view_mut::<3, 3>(3 * col, 3 * col).copy_from(&ra);
            for blk in 0..3 {
                let w = rb[(blk, col)]; // (R_B^T)[(col, blk)]
                let mut block = k.fixed_view_mut::<3, 3>(3 * col, 9 + 3 * blk);
                block -= Matrix3::identity() * w;
            }
        }
        ktk += k.transpose() * k;
    }
    let eig = ktk.symmetric_eigen();
    let (min_index, _) = eig
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|x, y| x.1.total_cmp(y.1))?;
    let v = eig.eigenvectors.column(min_index);
    let rx_raw = Matrix3::from_column_slice(v.rows(0, 9).as_slice());
    let rz_raw = Matrix3::from_column_slice(v.rows(9, 9).as_slice());
    let det = rx_raw.determinant();
    if det.abs() < 1e-12 {
        return None;
    }
    let scale = det.signum() * det.abs().cbrt();
    let rx = crate::geometry::transform::nearest_rotation(&(rx_raw / scale));
    let rz = crate::geometry::transform::nearest_rotation(&(rz_raw / scale));
    let mut ata = Matrix6::zeros();
    let mut atb = Vector6::zeros();
    for (a, b) in pairs {
        let ra = a.rotation.to_rotation_matrix().into_inner();
        let mut m = SMatrix::<f64, 3, 6>::zeros();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&ra);
        m.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(-Matrix3::identity()));
        let rhs = rz * b.translation.vector - a.translation.vector;
        ata += m.transpose() * m;
        atb += m.transpose() * rhs;
    }
    let t = ata.try_inverse()? * atb;
    let iso = |r: &Rotation3<f64>, t: Vector3<f64>| {
        Isometry3::from_parts(
            Translation3::from(t),
            UnitQuaternion::from_rotation_matrix(r),
        )
    };
    Some((
        iso(&rx, t.fixed_rows::<3>(0).into_owned()),
        iso(&rz, t.fixed_rows::<3>(3).into_owned()),
    ))
}

/// `exp` of a twist `[w; v]` as a rigid transform (rotation vector `w`, translation `v`; the
/// first-order coupling is left out: it only changes the parameterisation, not the optimum).
fn exp_twist(d: &Vector6<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(d[3], d[4], d[5]),
        UnitQuaternion::from_scaled_axis(Vector3::new(d[0], d[1], d[2])),
    )
}

/// Weighted residual of pose `p` for `x` and the constant `c`: the measured camera pose against
/// the predicted `C = X^-1 G^-1 c`, as `[rotation vector / sigma_r; translation / sigma_t]`.
fn pose_residual(
    p: &PosePair,
    x: &Isometry3<f64>,
    c: &Isometry3<f64>,
    config: &HandEyeConfig,
) -> Vector6<f64> {
    let predicted = x.inverse() * p.robot.inverse() * c;
    let err = p.camera_from_target.inverse() * predicted;
    let w = err.rotation.scaled_axis() / config.rotation_sigma_rad;
    let v = err.translation.vector / config.translation_sigma_m;
    Vector6::new(w.x, w.y, w.z, v.x, v.y, v.z)
}

/// The constant `G_i X C_i` averaged over the poses (chordal mean of the rotations).
fn mean_constant(pairs: &[PosePair], x: &Isometry3<f64>) -> Isometry3<f64> {
    let mut r = Matrix3::zeros();
    let mut t = Vector3::zeros();
    for p in pairs {
        let c = p.robot * x * p.camera_from_target;
        r += c.rotation.to_rotation_matrix().into_inner();
        t += c.translation.vector;
    }
    let rotation = crate::geometry::transform::nearest_rotation(&r);
    Isometry3::from_parts(
        Translation3::from(t / pairs.len().max(1) as f64),
        UnitQuaternion::from_rotation_matrix(&rotation),
    )
}

/// Degeneracy figures of the robot motions: (motions rotating at least `min_deg`, largest
/// rotation in degrees, axis spread in degrees). The spread is `asin` of the square root of
/// the second-largest over the largest eigenvalue of `sum n n^T` over the rotation axes `n` of
/// those motions: 0 when all axes are parallel, 90 deg for two perpendicular axes.
pub fn motion_spread(pairs: &[PosePair], min_deg: f64) -> (usize, f64, f64) {
    let mut scatter = Matrix3::zeros();
    let mut count = 0;
    let mut largest = 0.0f64;
    for (a, _) in motions(pairs) {
        let angle = a.rotation.angle().to_degrees();
        largest = largest.max(angle);
        if angle >= min_deg {
            if let Some(axis) = a.rotation.axis() {
                scatter += axis.into_inner() * axis.into_inner().transpose();
                count += 1;
            }
        }
    }
    let mut eig: Vec<f64> = scatter.symmetric_eigenvalues().iter().copied().collect();
    eig.sort_by(|a, b| b.total_cmp(a));
    let spread = if eig[0] > 0.0 {
        (eig[1].max(0.0) / eig[0])
            .sqrt()
            .min(1.0)
            .asin()
            .to_degrees()
    } else {
        0.0
    };
    (count, largest, spread)
}

/// Gauss-Newton refinement of `(X, constant)` over all poses with a Huber IRLS loss. Returns
/// the refined pair, the normal matrix's inverse block of `X`, the final weights and the
/// iterations used.
fn refine(
    pairs: &[PosePair],
    x0: &Isometry3<f64>,
    config: &HandEyeConfig,
) -> (
    Isometry3<f64>,
    Isometry3<f64>,
    Matrix6<f64>,
    Vec<f64>,
    f64,
    usize,
) {
    let mut x = *x0;
    let mut c = mean_constant(pairs, &x);
    let n = pairs.len();
    let mut weights = vec![1.0; n];
    let mut iterations = 0;
    let mut jtj = SMatrix::<f64, 12, 12>::identity();
    let eps = 1e-6;
    for it in 0..config.max_iterations {
        iterations = it + 1;
        jtj = SMatrix::<f64, 12, 12>::zeros();
        let mut jtr = SVector::<f64, 12>::zeros();
        for (k, p) in pairs.iter().enumerate() {
            let r = pose_residual(p, &x, &c, config);
            let norm = r.norm();
            weights[k] = if norm <= config.huber_k {
                1.0
            } else {
                config.huber_k / norm
            };
            let mut jac = SMatrix::<f64, 6, 12>::zeros();
            for d in 0..12 {
                let mut delta = Vector6::zeros();
                delta[d % 6] = eps;
                let (xp, xm, cp, cm) = if d < 6 {
                    (x * exp_twist(&delta), x * exp_twist(&-delta), c, c)
                } else {
                    (x, x, c * exp_twist(&delta), c * exp_twist(&-delta))
                };
                let col = (pose_residual(p, &xp, &cp, config) - pose_residual(p, &xm, &cm, config))
                    / (2.0 * eps);
                jac.set_column(d, &col);
            }
            jtj += weights[k] * jac.transpose() * jac;
            jtr += weights[k] * jac.transpose() * r;
        }
        let Some(step) = jtj.lu().solve(&(-jtr)) else {
            break;
        };
        let dx: Vector6<f64> = step.fixed_rows::<6>(0).into_owned();
        let dc: Vector6<f64> = step.fixed_rows::<6>(6).into_owned();
        x *= exp_twist(&dx);
        c *= exp_twist(&dc);
        if step.norm() < 1e-10 {
            break;
        }
    }
    // A-posteriori variance factor: weighted residual energy over the redundancy.
    let energy: f64 = pairs
        .iter()
        .zip(&weights)
        .map(|(p, w)| w * pose_residual(p, &x, &c, config).norm_squared())
        .sum();
    let dof = (6 * n).saturating_sub(12).max(1) as f64;
    let factor = energy / dof;
    let cov_full = jtj
        .try_inverse()
        .unwrap_or_else(SMatrix::<f64, 12, 12>::zeros);
    let cov_x: Matrix6<f64> = cov_full.fixed_view::<6, 6>(0, 0).into_owned() * factor;
    (x, c, cov_x, weights, factor, iterations)
}

/// Hand-eye calibration of `pairs` (module doc): checks, closed-form start, joint refinement,
/// covariance, residuals and leave-one-out.
pub fn calibrate(
    pairs: &[PosePair],
    config: &HandEyeConfig,
) -> Result<HandEyeResult, HandEyeError> {
    let min_poses = config.min_poses.max(3);
    if pairs.len() < min_poses {
        return Err(HandEyeError::TooFewPoses {
            found: pairs.len(),
            min: min_poses,
        });
    }
    let (rotating, largest, spread) = motion_spread(pairs, config.min_rotation_deg);
    if rotating < 2 {
        return Err(HandEyeError::TooLittleRotation {
            found: rotating,
            min_deg: config.min_rotation_deg,
            largest_deg: largest,
        });
    }
    if spread < config.min_axis_spread_deg {
        return Err(HandEyeError::ParallelAxes {
            spread_deg: spread,
            min_deg: config.min_axis_spread_deg,
        });
    }
    let mut warnings = Vec::new();
    if spread < config.warn_axis_spread_deg {
        warnings.push(format!(
            "the rotation axes span only {spread:.1} deg (below {} deg): the translation is weakly determined",
            config.warn_axis_spread_deg
        ));
    }
    let all_motions = motions(pairs);
    let initial_x = solve_ax_xb(&all_motions, config.initial).ok_or(HandEyeError::Degenerate {
        method: config.initial,
    })?;
    let (x, constant, covariance, weights, _, iterations) = refine(pairs, &initial_x, config);
    let residuals: Vec<PoseResidual> = pairs
        .iter()
        .zip(&weights)
        .map(|(p, &weight)| {
            let predicted = x.inverse() * p.robot.inverse() * constant;
            let err = p.camera_from_target.inverse() * predicted;
            PoseResidual {
                rotation_rad: err.rotation.angle(),
                translation_m: err.translation.vector.norm(),
                weight,
            }
        })
        .collect();
    let downweighted = residuals.iter().filter(|r| r.weight < 1.0).count();
    if downweighted > 0 {
        warnings.push(format!(
            "{downweighted} of {} poses exceed {} sigma and were down-weighted (see residuals)",
            pairs.len(),
            config.huber_k
        ));
    }
    let rms = |f: &dyn Fn(&PoseResidual) -> f64| {
        (residuals.iter().map(|r| f(r).powi(2)).sum::<f64>() / residuals.len() as f64).sqrt()
    };
    let leave_one_out = if config.leave_one_out && pairs.len() > min_poses {
        let mut worst = (0.0f64, 0.0f64);
        for k in 0..pairs.len() {
            let subset: Vec<PosePair> = pairs
                .iter()
                .enumerate()
                .filter(|(i, _)| *i != k)
                .map(|(_, p)| *p)
                .collect();
            if let Some(start) = solve_ax_xb(&motions(&subset), config.initial) {
                let (xk, ..) = refine(&subset, &start, config);
                let d = x.inverse() * xk;
                worst = (
                    worst.0.max(d.rotation.angle()),
                    worst
                        .1
                        .max((xk.translation.vector - x.translation.vector).norm()),
                );
            }
        }
        Some(worst)
    } else {
        None
    };
    Ok(HandEyeResult {
        x,
        constant,
        initial_x,
        covariance,
        rms_rotation_rad: rms(&|r| r.rotation_rad),
        rms_translation_m: rms(&|r| r.translation_m),
        residuals,
        axis_spread_deg: spread,
        largest_rotation_deg: largest,
        leave_one_out,
        warnings,
        iterations,
    })
}

/// The check a user runs on the robot: one point fixed on the target, seen at every pose,
/// mapped through the robot pose and `x` into the frame where it must stay still (the base
/// eye-in-hand, the flange eye-to-hand: `robot * x * camera_from_target * p` is the same at
/// every pose). Its spread is what the calibration is worth at that point, in the units a user
/// grasps with.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PointCheck {
    /// The point's mean position in the fixed frame (m).
    pub mean_m: [f64; 3],
    /// Distance of each pose's mapped point from the mean (m).
    pub deviations_m: Vec<f64>,
    /// RMS and largest distance from the mean (m).
    pub rms_m: f64,
    pub max_m: f64,
}

/// [`PointCheck`] of `point_in_target` over `pairs` with the calibration `x`; `None` without
/// poses.
pub fn check_point(
    pairs: &[PosePair],
    x: &Isometry3<f64>,
    point_in_target: &Point3<f64>,
) -> Option<PointCheck> {
    if pairs.is_empty() {
        return None;
    }
    let mapped: Vec<Point3<f64>> = pairs
        .iter()
        .map(|p| p.robot * (x * (p.camera_from_target * point_in_target)))
        .collect();
    let mean = mapped.iter().fold(Vector3::zeros(), |s, q| s + q.coords) / mapped.len() as f64;
    let deviations_m: Vec<f64> = mapped.iter().map(|q| (q.coords - mean).norm()).collect();
    let rms_m =
        (deviations_m.iter().map(|d| d * d).sum::<f64>() / deviations_m.len() as f64).sqrt();
    let max_m = deviations_m.iter().copied().fold(0.0, f64::max);
    Some(PointCheck {
        mean_m: [mean.x, mean.y, mean.z],
        deviations_m,
        rms_m,
        max_m,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    fn truth() -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(0.03, -0.05, 0.11),
            UnitQuaternion::from_euler_angles(0.2, -0.4, 1.1),
        )
    }

    fn base_from_target() -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(0.6, 0.1, -0.05),
            UnitQuaternion::from_euler_angles(3.0, 0.1, -0.3),
        )
    }

    fn perturb(t: &Isometry3<f64>, rng: &mut ChaCha8Rng, rot: f64, trans: f64) -> Isometry3<f64> {
        let nr = Normal::new(0.0, rot.max(1e-300)).unwrap();
        let nt = Normal::new(0.0, trans.max(1e-300)).unwrap();
        let d = Vector6::new(
            nr.sample(rng),
            nr.sample(rng),
            nr.sample(rng),
            nt.sample(rng),
            nt.sample(rng),
            nt.sample(rng),
        );
        if rot == 0.0 && trans == 0.0 {
            *t
        } else {
            t * exp_twist(&d)
        }
    }

    /// `n` poses of a flange looking down at the target from varied directions, with noise on
    /// the robot poses (rot_r, trans_r) and camera poses (rot_c, trans_c).
    fn poses(n: usize, seed: u64, noise: [f64; 4]) -> Vec<PosePair> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let x = truth();
        (0..n)
            .map(|_| {
                let rotation = UnitQuaternion::from_euler_angles(
                    std::f64::consts::PI + rng.gen_range(-0.5..0.5),
                    rng.gen_range(-0.5..0.5),
                    rng.gen_range(-1.5..1.5),
                );
                let flange = Isometry3::from_parts(
                    Translation3::new(
                        rng.gen_range(0.4..0.8),
                        rng.gen_range(-0.2..0.4),
                        rng.gen_range(0.3..0.6),
                    ),
                    rotation,
                );
                let camera_from_target = x.inverse() * flange.inverse() * base_from_target();
                PosePair {
                    robot: perturb(&flange, &mut rng, noise[0], noise[1]),
                    camera_from_target: perturb(&camera_from_target, &mut rng, noise[2], noise[3]),
                }
            })
            .collect()
    }

    fn errors(x: &Isometry3<f64>) -> (f64, f64) {
        let t = truth();
        (
            (t.inverse() * x).rotation.angle(),
            (x.translation.vector - t.translation.vector).norm(),
        )
    }

    /// Regression: with noise, the textbook root choice (the larger norm) once returned a
    /// rotation 180 deg off (seed 1169, one draw in 200); the root that fits the motions is
    /// right.
    #[test]
    fn daniilidis_picks_the_root_that_fits_the_motions() {
        let pairs = poses(15, 1169, [1e-3, 1e-3, 2e-3, 5e-3]);
        let (r, t) = errors(&solve_ax_xb(&motions(&pairs), Method::Daniilidis).unwrap());
        assert!(r < 1e-2 && t < 2e-2, "{r} rad {t} m");
    }

    #[test]
    fn every_closed_form_solver_recovers_an_exact_transform() {
        let pairs = poses(10, 1, [0.0; 4]);
        for method in Method::ALL {
            let x = solve_ax_xb(&motions(&pairs), method).unwrap();
            let (r, t) = errors(&x);
            assert!(r < 1e-9 && t < 1e-9, "{method:?}: {r} rad, {t} m");
        }
    }

    #[test]
    fn refinement_with_noise_is_within_its_covariance() {
        // The noise: 1 mrad / 1 mm on the robot, 2 mrad / 5 mm on the camera, 15 poses.
        let pairs = poses(15, 7, [1e-3, 1e-3, 2e-3, 5e-3]);
        let config = HandEyeConfig {
            rotation_sigma_rad: 2.5e-3,
            translation_sigma_m: 5e-3,
            ..HandEyeConfig::default()
        };
        let result = calibrate(&pairs, &config).unwrap();
        let (r, t) = errors(&result.x);
        let (sr, st) = result.sigmas();
        let sr = (sr[0].powi(2) + sr[1].powi(2) + sr[2].powi(2)).sqrt();
        let st = (st[0].powi(2) + st[1].powi(2) + st[2].powi(2)).sqrt();
        // The errors are draws from (about) the propagated distribution: within 3 of its
        // standard deviations (norms of three components).
        assert!(r < 3.0 * sr, "rotation error {r} rad, sigma {sr}");
        assert!(t < 3.0 * st, "translation error {t} m, sigma {st}");
        assert!(r < 3e-3 && t < 5e-3, "{r} rad {t} m");
        let (lr, lt) = result.leave_one_out.unwrap();
        assert!(lr < 5e-3 && lt < 5e-3, "leave-one-out {lr} rad {lt} m");
    }

    #[test]
    fn degenerate_motions_are_refused_with_numbers() {
        // Rotations about one axis only (z), any translation.
        let x = truth();
        let pairs: Vec<PosePair> = (0..6)
            .map(|k| {
                let flange = Isometry3::from_parts(
                    Translation3::new(0.5 + 0.02 * k as f64, 0.0, 0.4),
                    UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.3 * k as f64),
                );
                PosePair {
                    robot: flange,
                    camera_from_target: x.inverse() * flange.inverse() * base_from_target(),
                }
            })
            .collect();
        match calibrate(&pairs, &HandEyeConfig::default()) {
            Err(HandEyeError::ParallelAxes { spread_deg, .. }) => assert!(spread_deg < 1.0),
            other => panic!("{other:?}"),
        }
        match calibrate(&pairs[..2], &HandEyeConfig::default()) {
            Err(HandEyeError::TooFewPoses { found: 2, min: 3 }) => {}
            other => panic!("{other:?}"),
        }
        // Pure translations.
        let still: Vec<PosePair> = (0..5)
            .map(|k| {
                let flange = Isometry3::from_parts(
                    Translation3::new(0.5, 0.03 * k as f64, 0.4),
                    UnitQuaternion::identity(),
                );
                PosePair {
                    robot: flange,
                    camera_from_target: x.inverse() * flange.inverse() * base_from_target(),
                }
            })
            .collect();
        assert!(matches!(
            calibrate(&still, &HandEyeConfig::default()),
            Err(HandEyeError::TooLittleRotation { found: 0, .. })
        ));
    }

    #[test]
    fn an_outlier_pose_is_down_weighted() {
        let mut pairs = poses(12, 3, [5e-4, 5e-4, 1e-3, 2e-3]);
        // A camera pose off by 5 cm (a misdetected board).
        pairs[4].camera_from_target *= Translation3::new(0.05, 0.0, 0.0);
        let result = calibrate(&pairs, &HandEyeConfig::default()).unwrap();
        assert!(
            result.residuals[4].weight < 0.5,
            "{:?}",
            result.residuals[4]
        );
        let (r, t) = errors(&result.x);
        assert!(r < 3e-3 && t < 5e-3, "{r} rad {t} m");
        assert!(result.warnings.iter().any(|w| w.contains("down-weighted")));
    }

    #[test]
    fn eye_to_hand_is_the_same_problem_with_inverse_robot_poses() {
        // A fixed camera (base_from_camera = X) watches a target on the flange.
        let x = truth();
        let flange_from_target = Isometry3::from_parts(
            Translation3::new(0.0, 0.02, 0.08),
            UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3),
        );
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let pairs: Vec<PosePair> = (0..10)
            .map(|_| {
                let flange = Isometry3::from_parts(
                    Translation3::new(
                        rng.gen_range(0.3..0.6),
                        rng.gen_range(-0.2..0.2),
                        rng.gen_range(0.2..0.5),
                    ),
                    UnitQuaternion::from_euler_angles(
                        rng.gen_range(-0.6..0.6),
                        rng.gen_range(-0.6..0.6),
                        rng.gen_range(-1.0..1.0),
                    ),
                );
                PosePair {
                    robot: flange.inverse(),
                    camera_from_target: x.inverse() * flange * flange_from_target,
                }
            })
            .collect();
        let result = calibrate(&pairs, &HandEyeConfig::default()).unwrap();
        let (r, t) = errors(&result.x);
        assert!(r < 1e-8 && t < 1e-8, "{r} {t}");
        let c = result.constant;
        assert!((c.translation.vector - flange_from_target.translation.vector).norm() < 1e-8);
    }
}
