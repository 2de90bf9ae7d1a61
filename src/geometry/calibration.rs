//! Camera and stereo-rig calibration from planar targets (chessboards): Zhang's closed-form start
//! and our own bundle adjustment (Levenberg-Marquardt over every parameter together).
//!
//! Model (the project's camera model, OpenCV's 5-coefficient Brown-Conrady): a board point
//! `p_in_board = (X, Y, 0)` metres is seen at `uv = K distort(pi(camera_from_board_i p))`, with
//! `pi` the perspective division and `K = [fx 0 cx; 0 fy cy]`. A stereo rig adds
//! `right_from_left`: the right camera sees `right_from_left * left_from_board_i * p`, so the
//! non-parallel rig and its mounting errors are estimated, not assumed away.
//!
//! Bundle adjustment minimises the sum of squared reprojection errors (pixels) over the
//! intrinsics of each camera, one pose per view and (stereo) the extrinsics, with numeric
//! Jacobians built view by view. Standard deviations come from the final Jacobian:
//! `sigma^2 (J^T J)^-1` with `sigma^2` the residual variance per degree of freedom.

use nalgebra::{
    DMatrix, DVector, Isometry3, Matrix3, Point2, Point3, Translation3, UnitQuaternion, Vector2,
    Vector3,
};

use super::{Distortion, ImageSize, PinholeCamera, StereoRig};

/// One view of a planar target: matched board points (z = 0, metres) and image points (px).
#[derive(Debug, Clone, PartialEq)]
pub struct BoardView {
    pub board_m: Vec<Point2<f64>>,
    pub image_px: Vec<Point2<f64>>,
}

/// Settings of the bundle adjustment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationConfig {
    pub max_iterations: usize,
    /// Stop when the relative decrease of the cost falls below this.
    pub tolerance: f64,
    /// Estimate k3 (else fixed at 0).
    pub estimate_k3: bool,
    /// [`calibrate_stereo_checked`]: leave out views whose RMS exceeds three times the median
    /// view's and [`GROSS_VIEW_RMS_PX`], and solve again.
    pub reject_outlier_views: bool,
}

impl Default for CalibrationConfig {
    fn default() -> Self {
        Self {
            max_iterations: 100,
            tolerance: 1e-12,
            estimate_k3: true,
            reject_outlier_views: true,
        }
    }
}

/// Why calibration failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    #[error("{found} views with at least 4 points; at least {min} are needed")]
    TooFewViews { found: usize, min: usize },
    #[error("view {view}: {board} board points but {image} image points")]
    Mismatch {
        view: usize,
        board: usize,
        image: usize,
    },
    #[error("the closed-form start failed: {0}")]
    Initialisation(String),
    #[error("the bundle adjustment diverged (non-finite cost)")]
    Diverged,
}

/// Intrinsics as a parameter vector `[fx, fy, cx, cy, k1, k2, p1, p2, k3]`.
const N_INTRINSICS: usize = 9;

fn camera_from_params(p: &[f64], size: ImageSize) -> Option<PinholeCamera> {
    let d = Distortion::from_opencv(&p[4..9]).ok()?;
    PinholeCamera::new(p[0], p[1], p[2], p[3], d, size).ok()
}

fn project(p: &[f64], camera_from_board: &Isometry3<f64>, board: &Point2<f64>) -> Vector2<f64> {
    let q = camera_from_board * Point3::new(board.x, board.y, 0.0);
    let xn = Vector2::new(q.x / q.z, q.y / q.z);
    let (k1, k2, p1, p2, k3) = (p[4], p[5], p[6], p[7], p[8]);
    let r2 = xn.norm_squared();
    let radial = 1.0 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2;
    let (x, y) = (xn.x, xn.y);
    let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
    let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
    Vector2::new(p[0] * xd + p[2], p[1] * yd + p[3])
}

fn pose_from_params(p: &[f64]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(p[3], p[4], p[5]),
        UnitQuaternion::from_scaled_axis(Vector3::new(p[0], p[1], p[2])),
    )
}

fn params_from_pose(t: &Isometry3<f64>) -> [f64; 6] {
    let w = t.rotation.scaled_axis();
    let v = t.translation.vector;
    [w.x, w.y, w.z, v.x, v.y, v.z]
}

/// Homography `image ~ H board` by the normalised DLT (Hartley's normalisation of both sides).
pub fn homography(board: &[Point2<f64>], image: &[Point2<f64>]) -> Option<Matrix3<f64>> {
    if board.len() < 4 || board.len() != image.len() {
        return None;
    }
    let normaliser = |pts: &[Point2<f64>]| {
        let n = pts.len() as f64;
        let c = pts.iter().fold(Vector2::zeros(), |a, p| a + p.coords) / n;
        let d = pts.iter().map(|p| (p.coords - c).norm()).sum::<f64>() / n;
        let s = if d > 0.0 { 2f64.sqrt() / d } else { 1.0 };
        Matrix3::new(s, 0.0, -s * c.x, 0.0, s, -s * c.y, 0.0, 0.0, 1.0)
    };
    let (tb, ti) = (normaliser(board), normaliser(image));
    let mut a = DMatrix::<f64>::zeros(2 * board.len(), 9);
    for (k, (b, i)) in board.iter().zip(image).enumerate() {
        let b = tb * b.to_homogeneous();
        let i = ti * i.to_homogeneous();
        let (x, y, u, v) = (b.x / b.z, b.y / b.z, i.x / i.z, i.y / i.z);
        let rows = [
            [-x, -y, -1.0, 0.0, 0.0, 0.0, u * x, u * y, u],
            [0.0, 0.0, 0.0, -x, -y, -1.0, v * x, v * y, v],
        ];
        for (r, row) in rows.iter().enumerate() {
            for (c, val) in row.iter().enumerate() {
                a[(2 * k + r, c)] = *val;
            }
        }
    }
    let ata = a.transpose() * &a;
    let eig = ata.symmetric_eigen();
    let (idx, _) = eig
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|x, y| x.1.total_cmp(y.1))?;
    let h = eig.eigenvectors.column(idx);
    let hn = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
    let h = ti.try_inverse()? * hn * tb;
    (h[(2, 2)].abs() > 1e-15).then(|| h / h[(2, 2)])
}

/// Zhang's closed form: `(fx, fy, cx, cy)` from at least three homographies, zero skew.
pub fn zhang_intrinsics(hs: &[Matrix3<f64>]) -> Option<[f64; 4]> {
    let v = |h: &Matrix3<f64>, i: usize, j: usize| {
        let (hi, hj) = (h.column(i), h.column(j));
        [
            hi[0] * hj[0],
            hi[0] * hj[1] + hi[1] * hj[0],
            hi[1] * hj[1],
            hi[2] * hj[0] + hi[0] * hj[2],
            hi[2] * hj[1] + hi[1] * hj[2],
            hi[2] * hj[2],
        ]
    };
    let mut a = DMatrix::<f64>::zeros(2 * hs.len() + 1, 6);
    for (k, h) in hs.iter().enumerate() {
        let v12 = v(h, 0, 1);
        let v11 = v(h, 0, 0);
        let v22 = v(h, 1, 1);
        for c in 0..6 {
            a[(2 * k, c)] = v12[c];
            a[(2 * k + 1, c)] = v11[c] - v22[c];
        }
    }
    // Zero skew: B12 = 0.
    a[(2 * hs.len(), 1)] = 1.0;
    let eig = (a.transpose() * &a).symmetric_eigen();
    let (idx, _) = eig
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|x, y| x.1.total_cmp(y.1))?;
    let b = eig.eigenvectors.column(idx);
    let (b11, b12, b22, b13, b23, b33) = (b[0], b[1], b[2], b[3], b[4], b[5]);
    let cy = (b12 * b13 - b11 * b23) / (b11 * b22 - b12 * b12);
    let lambda = b33 - (b13 * b13 + cy * (b12 * b13 - b11 * b23)) / b11;
    let fx = (lambda / b11).sqrt();
    let fy = (lambda * b11 / (b11 * b22 - b12 * b12)).sqrt();
    let cx = -b13 * fx * fx / lambda;
    [fx, fy, cx, cy]
        .iter()
        .all(|x| x.is_finite())
        .then_some([fx, fy, cx, cy])
}

/// `camera_from_board` from a homography and the intrinsics (Zhang), with the rotation made
/// orthonormal.
pub fn pose_from_homography(k: &Matrix3<f64>, h: &Matrix3<f64>) -> Option<Isometry3<f64>> {
    let m = k.try_inverse()? * h;
    let lambda = 1.0 / m.column(0).norm();
    let mut r1 = m.column(0) * lambda;
    let mut r2 = m.column(1) * lambda;
    let mut t = m.column(2) * lambda;
    if t.z < 0.0 {
        r1 = -r1;
        r2 = -r2;
        t = -t;
    }
    let r3 = r1.cross(&r2);
    let r = Matrix3::from_columns(&[r1, r2, r3]);
    let rot = super::transform::nearest_rotation(&r);
    Some(Isometry3::from_parts(
        Translation3::from(t.into_owned()),
        UnitQuaternion::from_rotation_matrix(&rot),
    ))
}

/// One camera's calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraCalibration {
    pub camera: PinholeCamera,
    pub camera_from_board: Vec<Isometry3<f64>>,
    /// RMS reprojection error over all points, and per view (px).
    pub rms_px: f64,
    pub per_view_rms_px: Vec<f64>,
    /// Standard deviations of `[fx, fy, cx, cy, k1, k2, p1, p2, k3]`.
    pub sigmas: [f64; 9],
    pub iterations: usize,
}

/// The closed-form start of one camera.
fn initial_camera(
    views: &[BoardView],
) -> Result<([f64; 9], Vec<Isometry3<f64>>), CalibrationError> {
    let hs: Vec<Matrix3<f64>> = views
        .iter()
        .map(|v| homography(&v.board_m, &v.image_px))
        .collect::<Option<_>>()
        .ok_or_else(|| CalibrationError::Initialisation("a homography failed".into()))?;
    let [fx, fy, cx, cy] = zhang_intrinsics(&hs).ok_or_else(|| {
        CalibrationError::Initialisation("no intrinsics from the homographies".into())
    })?;
    let k = Matrix3::new(fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0);
    let poses = hs
        .iter()
        .map(|h| pose_from_homography(&k, h))
        .collect::<Option<Vec<_>>>()
        .ok_or_else(|| CalibrationError::Initialisation("a view's pose failed".into()))?;
    Ok(([fx, fy, cx, cy, 0.0, 0.0, 0.0, 0.0, 0.0], poses))
}

/// A bundle-adjustment problem: parameters, which of them are free, and the residuals.
struct Problem<'a> {
    /// Per view: (left board view, optional right board view).
    views: Vec<(&'a BoardView, Option<&'a BoardView>)>,
    stereo: bool,
    free: Vec<bool>,
}

impl Problem<'_> {
    /// Layout: left intrinsics (9), [right intrinsics (9), right_from_left (6)], view poses (6
    /// each).
    fn view_offset(&self) -> usize {
        if self.stereo {
            N_INTRINSICS * 2 + 6
        } else {
            N_INTRINSICS
        }
    }

    fn residual_count(&self) -> usize {
        self.views
            .iter()
            .map(|(l, r)| 2 * (l.image_px.len() + r.map_or(0, |r| r.image_px.len())))
            .sum()
    }

    /// Residuals of view `k` (left points then right points).
    fn view_residuals(&self, params: &[f64], k: usize, out: &mut Vec<f64>) {
        out.clear();
        let (left, right) = self.views[k];
        let off = self.view_offset() + 6 * k;
        let left_from_board = pose_from_params(&params[off..off + 6]);
        for (b, i) in left.board_m.iter().zip(&left.image_px) {
            let uv = project(&params[0..9], &left_from_board, b);
            out.push(uv.x - i.x);
            out.push(uv.y - i.y);
        }
        if let Some(right) = right {
            let right_from_left = pose_from_params(&params[18..24]);
            let right_from_board = right_from_left * left_from_board;
            for (b, i) in right.board_m.iter().zip(&right.image_px) {
                let uv = project(&params[9..18], &right_from_board, b);
                out.push(uv.x - i.x);
                out.push(uv.y - i.y);
            }
        }
    }

    /// Whether parameter `j` affects view `k`.
    fn affects(&self, j: usize, k: usize) -> bool {
        let off = self.view_offset();
        j < off || (j - off) / 6 == k
    }

    fn residuals(&self, params: &[f64]) -> Vec<f64> {
        let mut all = Vec::with_capacity(self.residual_count());
        let mut buf = Vec::new();
        for k in 0..self.views.len() {
            self.view_residuals(params, k, &mut buf);
            all.extend_from_slice(&buf);
        }
        all
    }

    fn jacobian(&self, params: &[f64]) -> DMatrix<f64> {
        let n = params.len();
        let mut jac = DMatrix::<f64>::zeros(self.residual_count(), n);
        let mut row = 0;
        let (mut plus, mut minus) = (Vec::new(), Vec::new());
        let mut p = params.to_vec();
        for k in 0..self.views.len() {
            let mut len = 0;
            for j in (0..n).filter(|&j| self.free[j] && self.affects(j, k)) {
                let h = 1e-6 * params[j].abs().max(1e-2);
                p[j] = params[j] + h;
                self.view_residuals(&p, k, &mut plus);
                p[j] = params[j] - h;
                self.view_residuals(&p, k, &mut minus);
                p[j] = params[j];
                len = plus.len();
                for (r, (a, b)) in plus.iter().zip(&minus).enumerate() {
                    jac[(row + r, j)] = (a - b) / (2.0 * h);
                }
            }
            if len == 0 {
                let mut buf = Vec::new();
                self.view_residuals(params, k, &mut buf);
                len = buf.len();
            }
            row += len;
        }
        jac
    }

    /// Levenberg-Marquardt from `params`; returns the parameters, the final Jacobian and the
    /// iterations.
    fn solve(
        &self,
        mut params: Vec<f64>,
        config: &CalibrationConfig,
    ) -> Result<(Vec<f64>, DMatrix<f64>, usize), CalibrationError> {
        let cost = |p: &[f64]| self.residuals(p).iter().map(|r| r * r).sum::<f64>();
        let mut current = cost(&params);
        if !current.is_finite() {
            return Err(CalibrationError::Diverged);
        }
        let mut lambda = 1e-3;
        let mut iterations = 0;
        let free: Vec<usize> = (0..params.len()).filter(|&j| self.free[j]).collect();
        for it in 0..config.max_iterations {
            iterations = it + 1;
            let jac_full = self.jacobian(&params);
            let jac = jac_full.select_columns(free.iter());
            let r = DVector::from_vec(self.residuals(&params));
            let jtj = jac.transpose() * &jac;
            let jtr = jac.transpose() * r;
            let mut improved = false;
            for _ in 0..10 {
                let mut a = jtj.clone();
                for d in 0..a.nrows() {
                    a[(d, d)] += lambda * jtj[(d, d)].max(1e-12);
                }
                let Some(step) = a.lu().solve(&(-&jtr)) else {
                    lambda *= 10.0;
                    continue;
                };
                let mut trial = params.clone();
                for (s, &j) in step.iter().zip(&free) {
                    trial[j] += s;
                }
                let c = cost(&trial);
                if c.is_finite() && c < current {
                    let relative = (current - c) / current.max(1e-300);
                    params = trial;
                    current = c;
                    lambda = (lambda / 10.0).max(1e-12);
                    improved = true;
                    if relative < config.tolerance {
                        let jac = self.jacobian(&params);
                        return Ok((params, jac, iterations));
                    }
                    break;
                }
                lambda *= 10.0;
            }
            if !improved {
                break;
            }
        }
        let jac = self.jacobian(&params);
        Ok((params, jac, iterations))
    }

    /// Standard deviations of the free parameters (zeros for fixed ones).
    fn sigmas(&self, params: &[f64], jac: &DMatrix<f64>) -> Vec<f64> {
        let free: Vec<usize> = (0..params.len()).filter(|&j| self.free[j]).collect();
        let j = jac.select_columns(free.iter());
        let r = self.residuals(params);
        let dof = r.len().saturating_sub(free.len()).max(1) as f64;
        let s2 = r.iter().map(|x| x * x).sum::<f64>() / dof;
        let mut out = vec![0.0; params.len()];
        if let Some(inv) = (j.transpose() * &j).try_inverse() {
            for (c, &jj) in free.iter().enumerate() {
                out[jj] = (s2 * inv[(c, c)].max(0.0)).sqrt();
            }
        }
        out
    }
}

fn check_views(views: &[BoardView]) -> Result<(), CalibrationError> {
    for (k, v) in views.iter().enumerate() {
        if v.board_m.len() != v.image_px.len() {
            return Err(CalibrationError::Mismatch {
                view: k,
                board: v.board_m.len(),
                image: v.image_px.len(),
            });
        }
    }
    let usable = views.iter().filter(|v| v.board_m.len() >= 4).count();
    if usable < 3 {
        return Err(CalibrationError::TooFewViews {
            found: usable,
            min: 3,
        });
    }
    Ok(())
}

/// Which residuals an RMS covers.
#[derive(Clone, Copy)]
enum Which {
    All,
    Left,
    Right,
}

fn rms_per_view(problem: &Problem, params: &[f64], which: Which) -> (f64, Vec<f64>) {
    let (mut sum, mut points) = (0.0, 0usize);
    let mut per_view = Vec::new();
    let mut buf = Vec::new();
    for k in 0..problem.views.len() {
        problem.view_residuals(params, k, &mut buf);
        let n_left = (2 * problem.views[k].0.image_px.len()).min(buf.len());
        let slice = match which {
            Which::All => &buf[..],
            Which::Left => &buf[..n_left],
            Which::Right => &buf[n_left..],
        };
        let s: f64 = slice.iter().map(|r| r * r).sum();
        let pts = slice.len() / 2;
        sum += s;
        points += pts;
        per_view.push(if pts > 0 {
            (s / pts as f64).sqrt()
        } else {
            0.0
        });
    }
    let rms = if points > 0 {
        (sum / points as f64).sqrt()
    } else {
        0.0
    };
    (rms, per_view)
}

/// Calibrates one camera from views of a planar target (module doc).
pub fn calibrate_camera(
    views: &[BoardView],
    size: ImageSize,
    config: &CalibrationConfig,
) -> Result<CameraCalibration, CalibrationError> {
    check_views(views)?;
    let (intrinsics, poses) = initial_camera(views)?;
    let mut params: Vec<f64> = intrinsics.to_vec();
    for p in &poses {
        params.extend_from_slice(&params_from_pose(p));
    }
    let mut free = vec![true; params.len()];
    free[8] = config.estimate_k3;
    let problem = Problem {
        views: views.iter().map(|v| (v, None)).collect(),
        stereo: false,
        free,
    };
    let (params, jac, iterations) = problem.solve(params, config)?;
    let sig = problem.sigmas(&params, &jac);
    let camera = camera_from_params(&params[0..9], size).ok_or(CalibrationError::Diverged)?;
    let (rms_px, per_view_rms_px) = rms_per_view(&problem, &params, Which::All);
    let mut sigmas = [0.0; 9];
    sigmas.copy_from_slice(&sig[0..9]);
    Ok(CameraCalibration {
        camera,
        camera_from_board: (0..views.len())
            .map(|k| pose_from_params(&params[N_INTRINSICS + 6 * k..N_INTRINSICS + 6 * k + 6]))
            .collect(),
        rms_px,
        per_view_rms_px,
        sigmas,
        iterations,
    })
}

/// A stereo calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct StereoCalibration {
    pub rig: StereoRig,
    pub left_from_board: Vec<Isometry3<f64>>,
    /// RMS reprojection error of each camera and of both (px).
    pub rms_left_px: f64,
    pub rms_right_px: f64,
    pub rms_px: f64,
    /// Per view `[left, right]` RMS (px).
    pub per_view_rms_px: Vec<[f64; 2]>,
    /// Standard deviations: left and right intrinsics (as [`CameraCalibration::sigmas`]) and
    /// `right_from_left` as `[wx, wy, wz (rad), tx, ty, tz (m)]`.
    pub sigmas_left: [f64; 9],
    pub sigmas_right: [f64; 9],
    pub sigmas_extrinsics: [f64; 6],
    /// RMS of the symmetric epipolar distance of the corner pairs (undistorted, px) under the
    /// calibrated rig's fundamental matrix: how well the rig model explains the pairs.
    pub epipolar_rms_px: f64,
    pub iterations: usize,
    /// Views left out as outliers, with why (their RMS against the others').
    pub rejected_views: Vec<(usize, String)>,
    /// The first solution's `[left, right]` RMS (px) of every view given, in input order: the
    /// figures the outlier test judged (a left-out view has no figure in the final solution).
    pub first_pass_view_rms_px: Vec<[f64; 2]>,
    /// Views kept although their RMS exceeds three times the median view's: `(view, rms_px)`,
    /// input order, for the caller to name (see the warnings).
    pub suspicious_views: Vec<(usize, f64)>,
    /// Share of an 8 x 6 grid of image cells holding a corner, left and right: low coverage
    /// leaves the distortion at the image border unconstrained.
    pub coverage: [f64; 2],
    /// Largest angle between two board orientations (deg): similar poses leave the focal
    /// length and the distortion entangled.
    pub board_orientation_spread_deg: f64,
    pub warnings: Vec<String>,
}

/// Share of the cells of an `nx x ny` grid over the image that hold at least one point.
pub fn coverage(views: &[BoardView], size: ImageSize, nx: usize, ny: usize) -> f64 {
    let mut cells = vec![false; nx * ny];
    for v in views {
        for p in &v.image_px {
            let cx = ((p.x + 0.5) / size.width_px as f64 * nx as f64).floor();
            let cy = ((p.y + 0.5) / size.height_px as f64 * ny as f64).floor();
            if cx >= 0.0 && cy >= 0.0 && (cx as usize) < nx && (cy as usize) < ny {
                cells[cy as usize * nx + cx as usize] = true;
            }
        }
    }
    cells.iter().filter(|c| **c).count() as f64 / cells.len().max(1) as f64
}

/// A view is left out as an outlier above this RMS (px) as well as above three times the median
/// view's (or above six times the median): a view at 1-2 px is poor (blur, a bent board, corners
/// off by a fraction of a pixel) but carries information; mis-detected or mis-ordered corners
/// give several pixels.
pub const GROSS_VIEW_RMS_PX: f64 = 2.0;

/// Calibrates a stereo rig and checks it: a first joint solution; views whose RMS exceeds
/// three times the median view's and [`GROSS_VIEW_RMS_PX`] (or six times the median and half a
/// pixel) are left out and the rig solved again (views above three times the median that stay
/// are listed in `suspicious_views`, with a warning); then the epipolar error, coverage and
/// pose-diversity figures, with warnings.
pub fn calibrate_stereo_checked(
    left: &[BoardView],
    right: &[BoardView],
    size: ImageSize,
    config: &CalibrationConfig,
) -> Result<StereoCalibration, CalibrationError> {
    let first = calibrate_stereo(left, right, size, config)?;
    let mut worst: Vec<f64> = first
        .per_view_rms_px
        .iter()
        .map(|v| v[0].max(v[1]))
        .collect();
    let per_view = worst.clone();
    worst.sort_by(f64::total_cmp);
    let median = worst[worst.len() / 2];
    // A gross error: above three times the median view's and GROSS_VIEW_RMS_PX, or above six
    // times the median (and half a pixel) whatever the floor.
    let limit = (3.0 * median)
        .max(GROSS_VIEW_RMS_PX)
        .min((6.0 * median).max(0.5));
    let rejected: Vec<(usize, String)> = per_view
        .iter()
        .enumerate()
        .filter(|(_, &r)| config.reject_outlier_views && r > limit)
        .map(|(k, &r)| {
            (
                k,
                format!(
                    "RMS {r:.2} px, {:.1}x the median view's {median:.2} px (the limit for a gross error: {limit:.2} px)",
                    r / median.max(1e-12)
                ),
            )
        })
        .collect();
    let too_few_left = left.len() - rejected.len() < 3;
    let mut kept_outliers = None;
    let first_pass_view_rms_px = first.per_view_rms_px.clone();
    let (mut cal, rejected) = if rejected.is_empty() || too_few_left {
        if !rejected.is_empty() {
            kept_outliers = Some(rejected.len());
        }
        (first, Vec::new())
    } else {
        let keep = |k: &usize| !rejected.iter().any(|(r, _)| r == k);
        let l: Vec<BoardView> = (0..left.len())
            .filter(keep)
            .map(|k| left[k].clone())
            .collect();
        let r: Vec<BoardView> = (0..right.len())
            .filter(keep)
            .map(|k| right[k].clone())
            .collect();
        (calibrate_stereo(&l, &r, size, config)?, rejected)
    };
    cal.rejected_views = rejected;
    cal.first_pass_view_rms_px = first_pass_view_rms_px;
    // Every view above three times the median that stays in the solution (kept by the limit,
    // by --keep-all-views, or because too few views would remain) is named.
    cal.suspicious_views = per_view
        .iter()
        .enumerate()
        .filter(|(k, &r)| r > 3.0 * median && !cal.rejected_views.iter().any(|(v, _)| v == k))
        .map(|(k, &r)| (k, r))
        .collect();
    if let Some(n) = kept_outliers {
        cal.warnings.push(format!(
            "{n} views look like gross outliers but were kept: fewer than 3 views would remain"
        ));
    }
    if !cal.suspicious_views.is_empty() {
        cal.warnings.push(format!(
            "{} views kept with more than 3x the median view's RMS ({median:.2} px): check those images (blur, a bent board); they are listed in suspicious_views",
            cal.suspicious_views.len()
        ));
    }
    // Epipolar error of the corner pairs that are kept.
    let f = cal.rig.fundamental();
    let (mut sum, mut n) = (0.0, 0usize);
    for (k, (l, r)) in left.iter().zip(right).enumerate() {
        if cal.rejected_views.iter().any(|(v, _)| *v == k) {
            continue;
        }
        for (pl, pr) in l.image_px.iter().zip(&r.image_px) {
            if let (Some(ul), Some(ur)) = (
                cal.rig.left.undistort_pixel(pl),
                cal.rig.right.undistort_pixel(pr),
            ) {
                let d = super::epipolar::symmetric_epipolar_distance_px(&f, &ul, &ur);
                sum += d * d;
                n += 1;
            }
        }
    }
    cal.epipolar_rms_px = if n > 0 { (sum / n as f64).sqrt() } else { 0.0 };
    cal.coverage = [coverage(left, size, 8, 6), coverage(right, size, 8, 6)];
    let normals: Vec<Vector3<f64>> = cal
        .left_from_board
        .iter()
        .map(|p| p.rotation * Vector3::z())
        .collect();
    let mut spread = 0.0f64;
    for (i, a) in normals.iter().enumerate() {
        for b in &normals[i + 1..] {
            spread = spread.max(a.angle(b).to_degrees());
        }
    }
    cal.board_orientation_spread_deg = spread;
    if cal.coverage.iter().any(|c| *c < 0.6) {
        cal.warnings.push(format!(
            "the corners cover only {:.0} % (left) and {:.0} % (right) of the image: add views with the board near the corners and edges",
            cal.coverage[0] * 100.0,
            cal.coverage[1] * 100.0
        ));
    }
    if spread < 20.0 {
        cal.warnings.push(format!(
            "the board orientations differ by at most {spread:.1} deg: tilt the board more (30 deg or more) between views"
        ));
    }
    if !cal.rejected_views.is_empty() {
        cal.warnings.push(format!(
            "{} views were left out as outliers",
            cal.rejected_views.len()
        ));
    }
    Ok(cal)
}

/// Calibrates a stereo rig from views of a planar target seen by both cameras at once:
/// each camera alone first, then everything together (module doc). `left[k]` and `right[k]`
/// must be the same moment.
pub fn calibrate_stereo(
    left: &[BoardView],
    right: &[BoardView],
    size: ImageSize,
    config: &CalibrationConfig,
) -> Result<StereoCalibration, CalibrationError> {
    if left.len() != right.len() {
        return Err(CalibrationError::Mismatch {
            view: left.len().min(right.len()),
            board: left.len(),
            image: right.len(),
        });
    }
    let mono_left = calibrate_camera(left, size, config)?;
    let mono_right = calibrate_camera(right, size, config)?;
    // right_from_left from each view, averaged (chordal mean).
    let mut rot = Matrix3::zeros();
    let mut t = Vector3::zeros();
    for (l, r) in mono_left
        .camera_from_board
        .iter()
        .zip(&mono_right.camera_from_board)
    {
        let rl = r * l.inverse();
        rot += rl.rotation.to_rotation_matrix().into_inner();
        t += rl.translation.vector;
    }
    let right_from_left = Isometry3::from_parts(
        Translation3::from(t / left.len() as f64),
        UnitQuaternion::from_rotation_matrix(&super::transform::nearest_rotation(&rot)),
    );
    let intr = |c: &PinholeCamera| {
        let d = c.distortion.to_opencv();
        let mut p = [c.fx_px, c.fy_px, c.cx_px, c.cy_px, 0.0, 0.0, 0.0, 0.0, 0.0];
        for (slot, v) in p[4..].iter_mut().zip(d) {
            *slot = v;
        }
        p
    };
    let mut params: Vec<f64> = intr(&mono_left.camera).to_vec();
    params.extend_from_slice(&intr(&mono_right.camera));
    params.extend_from_slice(&params_from_pose(&right_from_left));
    for p in &mono_left.camera_from_board {
        params.extend_from_slice(&params_from_pose(p));
    }
    let mut free = vec![true; params.len()];
    free[8] = config.estimate_k3;
    free[17] = config.estimate_k3;
    let problem = Problem {
        views: left.iter().zip(right).map(|(l, r)| (l, Some(r))).collect(),
        stereo: true,
        free,
    };
    let (params, jac, iterations) = problem.solve(params, config)?;
    let sig = problem.sigmas(&params, &jac);
    let left_camera = camera_from_params(&params[0..9], size).ok_or(CalibrationError::Diverged)?;
    let right_camera =
        camera_from_params(&params[9..18], size).ok_or(CalibrationError::Diverged)?;
    let rig = StereoRig::new(left_camera, right_camera, pose_from_params(&params[18..24]))
        .map_err(|e| CalibrationError::Initialisation(e.to_string()))?;
    let (rms_left_px, per_left) = rms_per_view(&problem, &params, Which::Left);
    let (rms_right_px, per_right) = rms_per_view(&problem, &params, Which::Right);
    let (rms_px, _) = rms_per_view(&problem, &params, Which::All);
    let copy9 = |s: &[f64]| {
        let mut a = [0.0; 9];
        a.copy_from_slice(s);
        a
    };
    let mut sigmas_extrinsics = [0.0; 6];
    sigmas_extrinsics.copy_from_slice(&sig[18..24]);
    Ok(StereoCalibration {
        rig,
        left_from_board: (0..left.len())
            .map(|k| pose_from_params(&params[24 + 6 * k..30 + 6 * k]))
            .collect(),
        rms_left_px,
        rms_right_px,
        rms_px,
        per_view_rms_px: per_left
            .into_iter()
            .zip(per_right)
            .map(|(a, b)| [a, b])
            .collect(),
        sigmas_left: copy9(&sig[0..9]),
        sigmas_right: copy9(&sig[9..18]),
        sigmas_extrinsics,
        epipolar_rms_px: 0.0,
        iterations,
        rejected_views: Vec::new(),
        first_pass_view_rms_px: Vec::new(),
        suspicious_views: Vec::new(),
        coverage: [0.0; 2],
        board_orientation_spread_deg: 0.0,
        warnings: Vec::new(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Views of a 9x6 board (25 mm) from varied poses through a known distorted camera.
    fn synthetic(params: &[f64; 9]) -> Vec<BoardView> {
        let board: Vec<Point2<f64>> = (0..6)
            .flat_map(|r| (0..9).map(move |c| Point2::new(c as f64 * 0.025, r as f64 * 0.025)))
            .collect();
        (0..8)
            .map(|k| {
                let a = k as f64;
                let pose = Isometry3::from_parts(
                    Translation3::new(-0.1 + 0.01 * a, -0.06, 0.4 + 0.03 * a),
                    UnitQuaternion::from_euler_angles(
                        0.3 * (a * 1.3).sin(),
                        0.35 * (a * 0.7).cos(),
                        0.2 * a,
                    ),
                );
                BoardView {
                    image_px: board
                        .iter()
                        .map(|b| {
                            let uv = project(params, &pose, b);
                            Point2::new(uv.x, uv.y)
                        })
                        .collect(),
                    board_m: board.clone(),
                }
            })
            .collect()
    }

    #[test]
    fn exact_views_give_back_the_camera() {
        let truth = [620.0, 618.0, 322.0, 241.0, -0.21, 0.08, 0.001, -0.0005, 0.0];
        let views = synthetic(&truth);
        let cal = calibrate_camera(
            &views,
            ImageSize::new(640, 480),
            &CalibrationConfig::default(),
        )
        .unwrap_or_else(|e| panic!("{e}"));
        let c = &cal.camera;
        let got = [c.fx_px, c.fy_px, c.cx_px, c.cy_px];
        for (g, t) in got.iter().zip(&truth[..4]) {
            assert!((g - t).abs() < 1e-4, "{got:?}");
        }
        let d = c.distortion.to_opencv();
        for (g, t) in d.iter().zip(&truth[4..]) {
            assert!((g - t).abs() < 1e-5, "{d:?}");
        }
        assert!(cal.rms_px < 1e-6, "{}", cal.rms_px);
    }

    #[test]
    fn homography_of_exact_points_is_exact() {
        let h = Matrix3::new(1.2, 0.1, 30.0, -0.05, 0.9, 40.0, 1e-4, 2e-4, 1.0);
        let board: Vec<Point2<f64>> = (0..12)
            .map(|k| Point2::new((k % 4) as f64 * 0.1, (k / 4) as f64 * 0.1))
            .collect();
        let image: Vec<Point2<f64>> = board
            .iter()
            .map(|b| {
                let p = h * b.to_homogeneous();
                Point2::new(p.x / p.z, p.y / p.z)
            })
            .collect();
        let est = homography(&board, &image).unwrap_or_else(|| panic!("no homography"));
        assert!((est - h).norm() < 1e-9, "{est}");
    }

    #[test]
    fn too_few_views_are_refused() {
        let views = synthetic(&[600.0, 600.0, 320.0, 240.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let err = calibrate_camera(
            &views[..2],
            ImageSize::new(640, 480),
            &CalibrationConfig::default(),
        )
        .unwrap_err();
        assert_eq!(err, CalibrationError::TooFewViews { found: 2, min: 3 });
    }
}
