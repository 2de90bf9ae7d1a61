//! Shape models for the sample-consensus driver ([`super::ransac`]): a plane in 3-D, a level
//! (one height), a circle and a pair of orthogonal lines in the support plane, and an upright
//! cone. Each minimal fit is algebraic; each refinement minimises the geometric residuals,
//! whitened by each datum's covariance, with Levenberg-Marquardt ([`weighted_least_squares`]),
//! which also gives the first-order covariance of the parameters. A square column of known
//! height ([`fit_square_column`]) is fitted by the same refinement, made robust by trimmed
//! rounds instead of sample consensus.
//!
//! Frames: 2-D data are points in the support plane (metres, any in-plane axes); 3-D data of the
//! cone are points in a support frame whose z axis is the plane's normal (up), `z` the height
//! above the plane.

use nalgebra::{DMatrix, DVector, Matrix2, Matrix3, Point2, Point3, Unit, Vector2, Vector3, SVD};

use super::outline::SquareColumn;
use super::ransac::Estimator;

/// Smallest standard deviation a residual is given, metres: keeps the weights finite when a
/// datum's covariance is zero (synthetic data).
pub const MIN_SIGMA_M: f64 = 1e-6;

/// A point in the support plane with its 2x2 covariance (m^2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanePoint {
    pub p: Point2<f64>,
    pub cov_m2: Matrix2<f64>,
}

impl PlanePoint {
    pub fn exact(x: f64, y: f64) -> Self {
        Self {
            p: Point2::new(x, y),
            cov_m2: Matrix2::zeros(),
        }
    }
}

/// A point in the support frame (z up, height above the plane) with its 3x3 covariance (m^2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SupportPoint {
    pub p: Point3<f64>,
    pub cov_m2: Matrix3<f64>,
}

impl SupportPoint {
    pub fn exact(p: Point3<f64>) -> Self {
        Self {
            p,
            cov_m2: Matrix3::zeros(),
        }
    }

    /// The point projected onto the plane, with the in-plane block of its covariance.
    pub fn projected(&self) -> PlanePoint {
        PlanePoint {
            p: Point2::new(self.p.x, self.p.y),
            cov_m2: self.cov_m2.fixed_view::<2, 2>(0, 0).into_owned(),
        }
    }
}

/// The chi-square distribution's 99.9 % point for `dof` degrees of freedom (Wilson and
/// Hilferty's cube-root approximation: 2 % high at 2 and 3 degrees of freedom, within 1 %
/// from 10 up).
pub fn chi2_999(dof: usize) -> f64 {
    let k = dof.max(1) as f64;
    let a = 2.0 / (9.0 * k);
    k * (1.0 - a + 3.090_232 * a.sqrt()).powi(3)
}

/// The result of [`weighted_least_squares`].
#[derive(Debug, Clone, PartialEq)]
pub struct WlsSolution {
    pub x: DVector<f64>,
    /// `(J^T W J)^-1` at the solution: the parameter covariance when the weights are the inverse
    /// variances of the residuals.
    pub covariance: DMatrix<f64>,
    /// `sum_i (r_i / sigma_i)^2` at the solution.
    pub chi2: f64,
    /// Residuals minus parameters.
    pub dof: usize,
}

/// Minimises `sum_i (r_i(x) / sigma_i)^2` with Levenberg-Marquardt. `eval(x)` returns the
/// whitened residuals `r_i / sigma_i` and their Jacobian (rows `dr_i/dx / sigma_i`), or `None`
/// where the model is undefined. `None` when the normal matrix is singular at the solution.
pub fn weighted_least_squares<F>(
    x0: DVector<f64>,
    mut eval: F,
    max_iterations: usize,
) -> Option<WlsSolution>
where
    F: FnMut(&DVector<f64>) -> Option<(DVector<f64>, DMatrix<f64>)>,
{
    let n = x0.len();
    let mut x = x0;
    let (mut r, mut j) = eval(&x)?;
    if r.len() < n {
        return None;
    }
    let mut cost = r.norm_squared();
    let mut lambda = 1e-3;
    for _ in 0..max_iterations {
        let jt = j.transpose();
        let h = &jt * &j;
        let g = &jt * &r;
        let mut improved = false;
        for _ in 0..10 {
            let mut damped = h.clone();
            for k in 0..n {
                damped[(k, k)] += lambda * h[(k, k)].max(1e-12);
            }
            let Some(chol) = damped.cholesky() else {
                lambda *= 10.0;
                continue;
            };
            let step = -chol.solve(&g);
            let candidate = &x + &step;
            if let Some((rc, jc)) = eval(&candidate) {
                let c = rc.norm_squared();
                if c.is_finite() && c <= cost {
                    let small = step.norm() <= 1e-12 * (1.0 + x.norm());
                    let converged = small || cost - c <= 1e-14 * cost.max(1e-300);
                    x = candidate;
                    r = rc;
                    j = jc;
                    cost = c;
                    lambda = (lambda * 0.3).max(1e-12);
                    improved = true;
                    if converged {
                        return solution(x, &j, cost, n);
                    }
                    break;
                }
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    solution(x, &j, cost, n)
}

fn solution(x: DVector<f64>, j: &DMatrix<f64>, chi2: f64, n: usize) -> Option<WlsSolution> {
    let covariance = (j.transpose() * j).try_inverse()?;
    if !covariance.iter().all(|v| v.is_finite()) {
        return None;
    }
    Some(WlsSolution {
        x,
        covariance,
        chi2,
        dof: j.nrows().saturating_sub(n),
    })
}

/// Standard deviation of a residual whose gradient with respect to the datum is `g`, for a
/// datum covariance `c`: `sqrt(g^T C g)`, at least [`MIN_SIGMA_M`].
fn sigma_along<const D: usize>(
    g: &nalgebra::SVector<f64, D>,
    c: &nalgebra::SMatrix<f64, D, D>,
) -> f64 {
    (g.transpose() * c * g)[(0, 0)]
        .max(0.0)
        .sqrt()
        .max(MIN_SIGMA_M)
}

// ---------------------------------------------------------------------------------------------
// Plane

/// A plane `normal . p = offset_m` in 3-D.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane3 {
    pub normal: Unit<Vector3<f64>>,
    pub offset_m: f64,
}

impl Plane3 {
    pub fn signed_distance_m(&self, p: &Point3<f64>) -> f64 {
        self.normal.dot(&p.coords) - self.offset_m
    }

    /// The same plane with the normal pointing to the side `p` is on.
    pub fn facing(&self, p: &Point3<f64>) -> Self {
        if self.signed_distance_m(p) < 0.0 {
            Self {
                normal: -self.normal,
                offset_m: -self.offset_m,
            }
        } else {
            *self
        }
    }
}

/// Total least squares plane through points: the centroid and the direction of least spread.
fn plane_through(points: &[Point3<f64>]) -> Option<Plane3> {
    if points.len() < 3 {
        return None;
    }
    let centroid = points
        .iter()
        .fold(Vector3::zeros(), |acc, p| acc + p.coords)
        / points.len() as f64;
    let mut scatter = Matrix3::zeros();
    for p in points {
        let d = p.coords - centroid;
        scatter += d * d.transpose();
    }
    let svd = SVD::new(scatter, true, false);
    let u = svd.u?;
    let mut order = [0usize, 1, 2];
    order.sort_by(|a, b| svd.singular_values[*a].total_cmp(&svd.singular_values[*b]));
    let k = order[0];
    // Collinear points: the two smallest spreads both vanish against the largest.
    if !(svd.singular_values[order[1]] > 1e-12 * svd.singular_values[order[2]]) {
        return None;
    }
    let normal = Unit::try_new(u.column(k).into_owned(), 1e-12)?;
    Some(Plane3 {
        normal,
        offset_m: normal.dot(&centroid),
    })
}

/// Plane through 3-D points; residual: the orthogonal distance (metres).
#[derive(Debug, Clone, Copy, Default)]
pub struct PlaneFit;

impl Estimator for PlaneFit {
    type Datum = Point3<f64>;
    type Model = Plane3;

    fn sample_size(&self) -> usize {
        3
    }

    fn fit(&self, sample: &[Point3<f64>]) -> Vec<Plane3> {
        if sample.len() == 3 {
            let n = (sample[1] - sample[0]).cross(&(sample[2] - sample[0]));
            let scale = (sample[1] - sample[0]).norm() * (sample[2] - sample[0]).norm();
            return match Unit::try_new(n, 1e-9 * scale.max(1e-300)) {
                Some(normal) if scale > 0.0 => vec![Plane3 {
                    normal,
                    offset_m: normal.dot(&sample[0].coords),
                }],
                _ => Vec::new(),
            };
        }
        plane_through(sample).into_iter().collect()
    }

    fn residual(&self, model: &Plane3, datum: &Point3<f64>) -> f64 {
        model.signed_distance_m(datum).abs()
    }

    fn refine(&self, model: &Plane3, inliers: &[Point3<f64>]) -> Option<Plane3> {
        let plane = plane_through(inliers)?;
        // Keep the starting model's orientation.
        Some(if plane.normal.dot(&model.normal) < 0.0 {
            Plane3 {
                normal: -plane.normal,
                offset_m: -plane.offset_m,
            }
        } else {
            plane
        })
    }
}

// ---------------------------------------------------------------------------------------------
// Level

/// A measured height with its standard deviation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Height {
    pub z_m: f64,
    pub sigma_m: f64,
}

/// One height that many measurements share (the top face of a cylinder or box); the refinement
/// is the inverse-variance weighted mean.
#[derive(Debug, Clone, Copy, Default)]
pub struct LevelFit;

impl LevelFit {
    /// Variance of the weighted mean of `inliers`: `1 / sum_i sigma_i^-2`.
    pub fn variance_m2(inliers: &[Height]) -> f64 {
        1.0 / inliers
            .iter()
            .map(|h| h.sigma_m.max(MIN_SIGMA_M).powi(-2))
            .sum::<f64>()
    }
}

impl Estimator for LevelFit {
    type Datum = Height;
    type Model = f64;

    fn sample_size(&self) -> usize {
        1
    }

    fn fit(&self, sample: &[Height]) -> Vec<f64> {
        self.refine(&0.0, sample).into_iter().collect()
    }

    fn residual(&self, model: &f64, datum: &Height) -> f64 {
        (datum.z_m - model).abs()
    }

    fn refine(&self, _: &f64, inliers: &[Height]) -> Option<f64> {
        let (sw, swz) = inliers.iter().fold((0.0, 0.0), |(sw, swz), h| {
            let w = h.sigma_m.max(MIN_SIGMA_M).powi(-2);
            (sw + w, swz + w * h.z_m)
        });
        (sw > 0.0).then(|| swz / sw)
    }
}

// ---------------------------------------------------------------------------------------------
// Circle

/// A circle in the support plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Circle {
    pub centre: Point2<f64>,
    pub radius_m: f64,
}

/// Circle through 2-D points: minimal sample three points (the circumcircle), larger samples the
/// algebraic (Kasa) fit; residual `| |p - c| - r |` (metres), refined geometrically.
#[derive(Debug, Clone, Copy)]
pub struct CircleFit {
    /// Radii outside this range are not candidates, metres.
    pub radius_range_m: [f64; 2],
}

impl Default for CircleFit {
    fn default() -> Self {
        Self {
            radius_range_m: [1e-3, 1.0],
        }
    }
}

impl CircleFit {
    fn admissible(&self, c: &Circle) -> bool {
        c.radius_m.is_finite()
            && c.centre.coords.iter().all(|v| v.is_finite())
            && c.radius_m >= self.radius_range_m[0]
            && c.radius_m <= self.radius_range_m[1]
    }

    /// Algebraic fit `x^2 + y^2 = 2 a x + 2 b y + c` in least squares (centred for conditioning).
    fn kasa(points: &[PlanePoint]) -> Option<Circle> {
        let n = points.len() as f64;
        let mean = points.iter().fold(Vector2::zeros(), |a, p| a + p.p.coords) / n;
        let mut ata = Matrix3::zeros();
        let mut atb = Vector3::zeros();
        for p in points {
            let d = p.p.coords - mean;
            let row = Vector3::new(2.0 * d.x, 2.0 * d.y, 1.0);
            ata += row * row.transpose();
            atb += row * d.norm_squared();
        }
        let scale = ata.norm().max(1e-300);
        let lu = ata.lu();
        if lu.determinant().abs() <= 1e-15 * scale.powi(3) {
            return None;
        }
        let s = lu.solve(&atb)?;
        let r2 = s.z + s.x * s.x + s.y * s.y;
        (r2 > 0.0).then(|| Circle {
            centre: Point2::from(mean + Vector2::new(s.x, s.y)),
            radius_m: r2.sqrt(),
        })
    }

    /// Weighted geometric fit and its parameter covariance `[cx, cy, r]`.
    pub fn refine_with_covariance(
        &self,
        model: &Circle,
        inliers: &[PlanePoint],
    ) -> Option<(Circle, WlsSolution)> {
        if inliers.len() < 3 {
            return None;
        }
        let x0 = DVector::from_vec(vec![model.centre.x, model.centre.y, model.radius_m]);
        let sol = weighted_least_squares(
            x0,
            |x| {
                let c = Vector2::new(x[0], x[1]);
                let mut r = DVector::zeros(inliers.len());
                let mut j = DMatrix::zeros(inliers.len(), 3);
                for (i, p) in inliers.iter().enumerate() {
                    let d = p.p.coords - c;
                    let rho = d.norm();
                    if !(rho > 1e-12) {
                        return None;
                    }
                    let g = d / rho;
                    let s = sigma_along(&g, &p.cov_m2);
                    r[i] = (rho - x[2]) / s;
                    j[(i, 0)] = -g.x / s;
                    j[(i, 1)] = -g.y / s;
                    j[(i, 2)] = -1.0 / s;
                }
                Some((r, j))
            },
            50,
        )?;
        let circle = Circle {
            centre: Point2::new(sol.x[0], sol.x[1]),
            radius_m: sol.x[2],
        };
        self.admissible(&circle).then_some((circle, sol))
    }
}

impl Estimator for CircleFit {
    type Datum = PlanePoint;
    type Model = Circle;

    fn sample_size(&self) -> usize {
        3
    }

    fn fit(&self, sample: &[PlanePoint]) -> Vec<Circle> {
        if sample.len() < 3 {
            return Vec::new();
        }
        let circle = if sample.len() == 3 {
            circumcircle(&sample[0].p, &sample[1].p, &sample[2].p)
        } else {
            Self::kasa(sample)
        };
        circle.filter(|c| self.admissible(c)).into_iter().collect()
    }

    fn residual(&self, model: &Circle, datum: &PlanePoint) -> f64 {
        ((datum.p - model.centre).norm() - model.radius_m).abs()
    }

    fn refine(&self, model: &Circle, inliers: &[PlanePoint]) -> Option<Circle> {
        self.refine_with_covariance(model, inliers).map(|(c, _)| c)
    }
}

/// The circle through three points; `None` when they are (nearly) collinear.
pub fn circumcircle(a: &Point2<f64>, b: &Point2<f64>, c: &Point2<f64>) -> Option<Circle> {
    let (ab, ac) = (b - a, c - a);
    let cross = ab.x * ac.y - ab.y * ac.x;
    let scale = ab.norm() * ac.norm() * (c - b).norm();
    // |cross| = 2 * area; relative to the side lengths it is the sine of an angle.
    if !(cross.abs() > 1e-9 * scale.powf(2.0 / 3.0)) {
        return None;
    }
    let (b2, c2) = (ab.norm_squared(), ac.norm_squared());
    let ux = (ac.y * b2 - ab.y * c2) / (2.0 * cross);
    let uy = (ab.x * c2 - ac.x * b2) / (2.0 * cross);
    let offset = Vector2::new(ux, uy);
    Some(Circle {
        centre: a + offset,
        radius_m: offset.norm(),
    })
}

// ---------------------------------------------------------------------------------------------
// Upright cone

/// A cone whose axis is the support plane's normal through `centre`: its radius at height `z`
/// is `base_radius_m + slope * z` (slope < 0 for a cone standing on its base; 0 is a cylinder).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UprightCone {
    pub centre: Point2<f64>,
    pub base_radius_m: f64,
    pub slope: f64,
}

impl UprightCone {
    pub fn radius_at_m(&self, z_m: f64) -> f64 {
        self.base_radius_m + self.slope * z_m
    }

    /// Height where the radius vanishes (the apex); `None` for a non-narrowing model.
    pub fn apex_height_m(&self) -> Option<f64> {
        (self.slope < 0.0).then(|| -self.base_radius_m / self.slope)
    }
}

/// Upright cone through 3-D support-frame points: the minimal sample is five points solving the
/// linear relaxation `x^2 + y^2 = 2 a x + 2 b y + A + B z + C z^2` (a, b the centre,
/// `A = r0^2 - a^2 - b^2`, `B = 2 r0 k`, `C = k^2`), from which `r0 = sqrt(A + a^2 + b^2)`,
/// `k = B / (2 r0)`. Residual: the distance to the slanted side in the (radial, height) plane,
/// `(rho - r0 - k z) / sqrt(1 + k^2)` (metres).
#[derive(Debug, Clone, Copy)]
pub struct ConeFit {
    pub radius_range_m: [f64; 2],
    /// Slopes outside this range are not candidates (|k| = tan of the half-angle).
    pub slope_range: [f64; 2],
}

impl Default for ConeFit {
    fn default() -> Self {
        Self {
            radius_range_m: [1e-3, 1.0],
            slope_range: [-5.0, 0.5],
        }
    }
}

impl ConeFit {
    fn admissible(&self, c: &UprightCone) -> bool {
        c.centre.coords.iter().all(|v| v.is_finite())
            && c.base_radius_m >= self.radius_range_m[0]
            && c.base_radius_m <= self.radius_range_m[1]
            && c.slope >= self.slope_range[0]
            && c.slope <= self.slope_range[1]
    }

    fn linear(points: &[SupportPoint]) -> Option<UprightCone> {
        let n = points.len() as f64;
        let mean = points
            .iter()
            .fold(Vector2::zeros(), |a, p| a + Vector2::new(p.p.x, p.p.y))
            / n;
        let mut ata = nalgebra::Matrix5::zeros();
        let mut atb = nalgebra::Vector5::zeros();
        for p in points {
            let d = Vector2::new(p.p.x, p.p.y) - mean;
            let z = p.p.z;
            let row = nalgebra::Vector5::new(2.0 * d.x, 2.0 * d.y, 1.0, z, z * z);
            ata += row * row.transpose();
            atb += row * d.norm_squared();
        }
        let svd = SVD::new(ata, true, true);
        let smallest = svd.singular_values.min();
        let largest = svd.singular_values.max();
        if !(smallest > 1e-13 * largest) {
            return None;
        }
        let s = svd.solve(&atb, 0.0).ok()?;
        let r0_2 = s[2] + s[0] * s[0] + s[1] * s[1];
        if !(r0_2 > 0.0) {
            return None;
        }
        let r0 = r0_2.sqrt();
        Some(UprightCone {
            centre: Point2::from(mean + Vector2::new(s[0], s[1])),
            base_radius_m: r0,
            slope: s[3] / (2.0 * r0),
        })
    }

    /// Weighted geometric fit and its parameter covariance `[cx, cy, r0, k]`.
    pub fn refine_with_covariance(
        &self,
        model: &UprightCone,
        inliers: &[SupportPoint],
    ) -> Option<(UprightCone, WlsSolution)> {
        if inliers.len() < 4 {
            return None;
        }
        let x0 = DVector::from_vec(vec![
            model.centre.x,
            model.centre.y,
            model.base_radius_m,
            model.slope,
        ]);
        let sol = weighted_least_squares(
            x0,
            |x| {
                let c = Vector2::new(x[0], x[1]);
                let (r0, k) = (x[2], x[3]);
                let s = (1.0 + k * k).sqrt();
                let mut r = DVector::zeros(inliers.len());
                let mut j = DMatrix::zeros(inliers.len(), 4);
                for (i, p) in inliers.iter().enumerate() {
                    let d = Vector2::new(p.p.x, p.p.y) - c;
                    let rho = d.norm();
                    if !(rho > 1e-12) {
                        return None;
                    }
                    let u = d / rho;
                    let e = rho - r0 - k * p.p.z;
                    let g = Vector3::new(u.x / s, u.y / s, -k / s);
                    let sigma = sigma_along(&g, &p.cov_m2);
                    r[i] = e / s / sigma;
                    j[(i, 0)] = -u.x / s / sigma;
                    j[(i, 1)] = -u.y / s / sigma;
                    j[(i, 2)] = -1.0 / s / sigma;
                    j[(i, 3)] = (-p.p.z / s - e * k / (s * s * s)) / sigma;
                }
                Some((r, j))
            },
            50,
        )?;
        let cone = UprightCone {
            centre: Point2::new(sol.x[0], sol.x[1]),
            base_radius_m: sol.x[2],
            slope: sol.x[3],
        };
        self.admissible(&cone).then_some((cone, sol))
    }
}

impl Estimator for ConeFit {
    type Datum = SupportPoint;
    type Model = UprightCone;

    fn sample_size(&self) -> usize {
        5
    }

    fn fit(&self, sample: &[SupportPoint]) -> Vec<UprightCone> {
        if sample.len() < 5 {
            return Vec::new();
        }
        Self::linear(sample)
            .filter(|c| self.admissible(c))
            .into_iter()
            .collect()
    }

    fn residual(&self, model: &UprightCone, datum: &SupportPoint) -> f64 {
        let rho = Vector2::new(datum.p.x - model.centre.x, datum.p.y - model.centre.y).norm();
        (rho - model.radius_at_m(datum.p.z)).abs() / (1.0 + model.slope * model.slope).sqrt()
    }

    fn refine(&self, model: &UprightCone, inliers: &[SupportPoint]) -> Option<UprightCone> {
        self.refine_with_covariance(model, inliers).map(|(c, _)| c)
    }
}

// ---------------------------------------------------------------------------------------------
// Orthogonal line pair

/// Two orthogonal lines in the support plane (two adjacent faces of a box seen from above):
/// line 0 is `n0 . p = offsets_m[0]` with `n0 = (cos a, sin a)`, line 1 is
/// `n1 . p = offsets_m[1]` with `n1 = (-sin a, cos a)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrthogonalLines {
    pub angle_rad: f64,
    pub offsets_m: [f64; 2],
}

impl OrthogonalLines {
    /// The unit normals of line 0 and line 1.
    pub fn normals(&self) -> [Vector2<f64>; 2] {
        let (s, c) = self.angle_rad.sin_cos();
        [Vector2::new(c, s), Vector2::new(-s, c)]
    }

    /// Signed distances of a point from line 0 and line 1.
    pub fn distances_m(&self, p: &Point2<f64>) -> [f64; 2] {
        let [n0, n1] = self.normals();
        [
            n0.dot(&p.coords) - self.offsets_m[0],
            n1.dot(&p.coords) - self.offsets_m[1],
        ]
    }

    /// Which line a point is nearer to.
    pub fn nearer_line(&self, p: &Point2<f64>) -> usize {
        let [d0, d1] = self.distances_m(p);
        usize::from(d1.abs() < d0.abs())
    }

    /// The corner where the lines meet: `offsets[0] n0 + offsets[1] n1`.
    pub fn corner(&self) -> Point2<f64> {
        let [n0, n1] = self.normals();
        Point2::from(n0 * self.offsets_m[0] + n1 * self.offsets_m[1])
    }
}

/// Two orthogonal lines through 2-D points (one angle, two offsets, fitted jointly). A minimal
/// sample is three points: two on one line, one on the other (each of the three choices is a
/// candidate). Residual: the distance to the nearer line (metres). Larger samples are not fitted
/// directly (which line a point is on is what RANSAC decides), so plain least squares has no
/// start for this model.
#[derive(Debug, Clone, Copy)]
pub struct LinePairFit {
    /// Two sample points closer than this do not define a direction, metres.
    pub min_separation_m: f64,
    /// A point within this of both lines is the shared corner: it lies on both faces and
    /// counts for both in the refinement, metres (0: each point is on its nearer line only).
    pub corner_radius_m: f64,
}

impl Default for LinePairFit {
    fn default() -> Self {
        Self {
            min_separation_m: 2e-3,
            corner_radius_m: 0.0,
        }
    }
}

impl LinePairFit {
    /// Weighted geometric fit (each inlier on its nearer line of `model`) and the parameter
    /// covariance `[angle, offset0, offset1]`. `None` unless each line keeps at least two points.
    pub fn refine_with_covariance(
        &self,
        model: &OrthogonalLines,
        inliers: &[PlanePoint],
    ) -> Option<(OrthogonalLines, WlsSolution)> {
        let sides = self.assign(model, inliers);
        let on_first = sides.iter().filter(|(_, s)| *s == 0).count();
        if on_first < 2 || sides.len() - on_first < 2 {
            return None;
        }
        let x0 = DVector::from_vec(vec![
            model.angle_rad,
            model.offsets_m[0],
            model.offsets_m[1],
        ]);
        let sol = weighted_least_squares(
            x0,
            |x| {
                let (s, c) = x[0].sin_cos();
                let n = [Vector2::new(c, s), Vector2::new(-s, c)];
                let mut r = DVector::zeros(sides.len());
                let mut j = DMatrix::zeros(sides.len(), 3);
                for (i, &(k, side)) in sides.iter().enumerate() {
                    let p = &inliers[k];
                    let sigma = sigma_along(&n[side], &p.cov_m2);
                    r[i] = (n[side].dot(&p.p.coords) - x[1 + side]) / sigma;
                    // d n0 / da = n1, d n1 / da = -n0.
                    let dn = if side == 0 { n[1] } else { -n[0] };
                    j[(i, 0)] = dn.dot(&p.p.coords) / sigma;
                    j[(i, 1 + side)] = -1.0 / sigma;
                }
                Some((r, j))
            },
            50,
        )?;
        Some((
            OrthogonalLines {
                angle_rad: sol.x[0],
                offsets_m: [sol.x[1], sol.x[2]],
            },
            sol,
        ))
    }
}

impl LinePairFit {
    /// `(index, line)` for each point on a line: its nearer line, or both lines for a point
    /// within [`Self::corner_radius_m`] of both.
    pub fn assign(&self, model: &OrthogonalLines, points: &[PlanePoint]) -> Vec<(usize, usize)> {
        let mut out = Vec::with_capacity(points.len());
        for (k, p) in points.iter().enumerate() {
            let [d0, d1] = model.distances_m(&p.p);
            if d0.abs() <= self.corner_radius_m && d1.abs() <= self.corner_radius_m {
                out.push((k, 0));
                out.push((k, 1));
            } else {
                out.push((k, usize::from(d1.abs() < d0.abs())));
            }
        }
        out
    }
}

impl Estimator for LinePairFit {
    type Datum = PlanePoint;
    type Model = OrthogonalLines;

    fn sample_size(&self) -> usize {
        3
    }

    fn fit(&self, sample: &[PlanePoint]) -> Vec<OrthogonalLines> {
        if sample.len() != 3 {
            return Vec::new();
        }
        let mut out = Vec::new();
        for lone in 0..3 {
            let (a, b) = match lone {
                0 => (&sample[1].p, &sample[2].p),
                1 => (&sample[0].p, &sample[2].p),
                _ => (&sample[0].p, &sample[1].p),
            };
            let t = b - a;
            if !(t.norm() >= self.min_separation_m) {
                continue;
            }
            let n0 = Vector2::new(-t.y, t.x).normalize();
            let angle_rad = n0.y.atan2(n0.x);
            let n1 = Vector2::new(-n0.y, n0.x);
            out.push(OrthogonalLines {
                angle_rad,
                offsets_m: [n0.dot(&a.coords), n1.dot(&sample[lone].p.coords)],
            });
        }
        out
    }

    fn residual(&self, model: &OrthogonalLines, datum: &PlanePoint) -> f64 {
        let [d0, d1] = model.distances_m(&datum.p);
        d0.abs().min(d1.abs())
    }

    fn refine(&self, model: &OrthogonalLines, inliers: &[PlanePoint]) -> Option<OrthogonalLines> {
        self.refine_with_covariance(model, inliers).map(|(m, _)| m)
    }
}

// ---------------------------------------------------------------------------------------------
// Square column

/// A square column of known height fitted to 3-D points on its sides and top and to corners of
/// its footprint (support frame; the silhouette's corners, each on a vertical edge): the
/// geometric residual of a point is its signed distance from the surface
/// ([`SquareColumn::signed_distance`]), of a corner its two distances from the faces that meet
/// at the nearest edge ([`SquareColumn::face_distances`]), each whitened by the datum's
/// covariance along its gradient. Points on the top and on two adjacent faces leave the side
/// free but for the top's points, which bound it from one side only; the corners measure it.
/// Robust by trimming: from each start, rounds of a weighted fit to the data within a band of
/// the last column (8, 4, 2, then 1 times `inlier_m`; a corner by its distance from the edge)
/// until the set holds still. Starts: `yaw_rad` and five more 15 degrees apart (a square
/// repeats every 90 degrees), each with the centre and side of the corners' extent along its
/// normals (the points' would take in the outliers). Returns the column that holds the most
/// points within `inlier_m` (then the most corners, then the smaller chi-square), its solution
/// (`x = [cx, cy, yaw, side]`) and the points and corners it holds; `None` when no start keeps
/// six points and two corners.
pub fn fit_square_column(
    points: &[SupportPoint],
    corners: &[PlanePoint],
    height_m: f64,
    yaw_rad: f64,
    inlier_m: f64,
) -> Option<(SquareColumn, WlsSolution, [usize; 2])> {
    const MIN_POINTS: usize = 6;
    const MIN_CORNERS: usize = 2;
    let column = |x: &DVector<f64>| SquareColumn {
        centre_m: Point2::new(x[0], x[1]),
        yaw_rad: x[2],
        side_m: x[3],
        height_m,
    };
    let corner_distance = |c: &SquareColumn, p: &PlanePoint| {
        let [(a, _, _), (b, _, _)] = c.face_distances(&p.p);
        a.hypot(b)
    };
    // The data within `band` of a column: point indices, corner indices.
    let within = |c: &SquareColumn, band: f64| -> (Vec<usize>, Vec<usize>) {
        (
            (0..points.len())
                .filter(|&i| c.signed_distance(&points[i].p).0.abs() <= band)
                .collect(),
            (0..corners.len())
                .filter(|&i| corner_distance(c, &corners[i]) <= band)
                .collect(),
        )
    };
    let fit = |x0: DVector<f64>, (set_p, set_c): &(Vec<usize>, Vec<usize>)| {
        let rows = set_p.len() + 2 * set_c.len();
        weighted_least_squares(
            x0,
            |x| {
                let c = column(x);
                if !(c.side_m > 0.0) {
                    return None;
                }
                let mut r = DVector::zeros(rows);
                let mut j = DMatrix::zeros(rows, 4);
                let mut row = 0;
                for &i in set_p {
                    let (d, gq, gp) = c.signed_distance(&points[i].p);
                    let sigma = sigma_along(&gp, &points[i].cov_m2);
                    r[row] = d / sigma;
                    for (col, g) in gq.iter().enumerate() {
                        j[(row, col)] = g / sigma;
                    }
                    row += 1;
                }
                for &i in set_c {
                    for (d, gq, gp) in c.face_distances(&corners[i].p) {
                        let sigma = sigma_along(&gp, &corners[i].cov_m2);
                        r[row] = d / sigma;
                        for (col, g) in gq.iter().enumerate() {
                            j[(row, col)] = g / sigma;
                        }
                        row += 1;
                    }
                }
                Some((r, j))
            },
            30,
        )
    };
    let mut best: Option<(SquareColumn, WlsSolution, [usize; 2])> = None;
    for k in 0..6 {
        let a = yaw_rad + k as f64 * std::f64::consts::PI / 12.0;
        let (s, c) = a.sin_cos();
        let [n0, n1] = [Vector2::new(c, s), Vector2::new(-s, c)];
        let extent = |n: &Vector2<f64>| {
            corners
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), c| {
                    let t = n.dot(&c.p.coords);
                    (lo.min(t), hi.max(t))
                })
        };
        let ((lo0, hi0), (lo1, hi1)) = (extent(&n0), extent(&n1));
        if !(hi0 > lo0 && hi1 > lo1) {
            continue;
        }
        let centre = n0 * (0.5 * (lo0 + hi0)) + n1 * (0.5 * (lo1 + hi1));
        let side = 0.5 * ((hi0 - lo0) + (hi1 - lo1));
        let mut x = DVector::from_vec(vec![centre.x, centre.y, a, side]);
        let mut set = (Vec::new(), Vec::new());
        let mut solved = None;
        for band in [8.0, 4.0, 2.0, 1.0, 1.0, 1.0] {
            let next = within(&column(&x), band * inlier_m);
            if next.0.len() < MIN_POINTS || next.1.len() < MIN_CORNERS {
                solved = None;
                break;
            }
            if band == 1.0 && next == set && solved.is_some() {
                break;
            }
            let Some(sol) = fit(x.clone(), &next) else {
                solved = None;
                break;
            };
            x = sol.x.clone();
            set = next;
            solved = Some(sol);
        }
        let Some(sol) = solved else {
            continue;
        };
        let c = column(&sol.x);
        let (on_p, on_c) = within(&c, inlier_m);
        let held = [on_p.len(), on_c.len()];
        let better = match &best {
            None => true,
            Some((_, b, h)) => held > *h || (held == *h && sol.chi2 < b.chi2),
        };
        if held[0] >= MIN_POINTS && held[1] >= MIN_CORNERS && better {
            best = Some((c, sol, held));
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::ransac::{least_squares, ransac, RansacConfig};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    const SIGMA_M: f64 = 2e-4;

    fn config(threshold_m: f64) -> RansacConfig {
        RansacConfig {
            inlier_threshold: threshold_m,
            seed: 11,
            ..RansacConfig::default()
        }
    }

    fn noisy(rng: &mut ChaCha8Rng) -> f64 {
        Normal::new(0.0, SIGMA_M).unwrap().sample(rng)
    }

    fn cov2() -> Matrix2<f64> {
        Matrix2::identity() * SIGMA_M * SIGMA_M
    }

    /// 70 points on the model plus 30 uniform outliers in the bounding square.
    #[test]
    fn circle_recovered_with_30_percent_outliers() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let truth = Circle {
            centre: Point2::new(0.12, -0.05),
            radius_m: 0.031,
        };
        let mut data = Vec::new();
        for _ in 0..70 {
            // Only a 200-degree arc is seen, as on a real object's side.
            let a = rng.gen_range(-1.0..2.5f64);
            let r = truth.radius_m + noisy(&mut rng);
            data.push(PlanePoint {
                p: truth.centre + Vector2::new(a.cos(), a.sin()) * r,
                cov_m2: cov2(),
            });
        }
        for _ in 0..30 {
            data.push(PlanePoint {
                p: truth.centre
                    + Vector2::new(rng.gen_range(-0.05..0.05), rng.gen_range(-0.05..0.05)),
                cov_m2: cov2(),
            });
        }
        let fit = CircleFit::default();
        let got = ransac(&fit, &data, &config(4.0 * SIGMA_M)).unwrap();
        let (c, sol) = fit
            .refine_with_covariance(
                &got.model,
                &got.inliers.iter().map(|&i| data[i]).collect::<Vec<_>>(),
            )
            .unwrap();
        // Mahalanobis distance of the centre error under its 2x2 covariance: below the
        // chi-square(2) 0.999 quantile, 13.8.
        let e = c.centre - truth.centre;
        let cc = sol.covariance.fixed_view::<2, 2>(0, 0).into_owned();
        let d2 = (e.transpose() * cc.try_inverse().unwrap() * e)[(0, 0)];
        assert!(d2 < 13.8, "centre error {e:?}, Mahalanobis^2 {d2}");
        let err = e.norm();
        assert!((c.radius_m - truth.radius_m).abs() < 5.0 * sol.covariance[(2, 2)].sqrt());
        assert!(got.inliers.len() >= 68, "{}", got.inliers.len());
        // Plain least squares on the same data is far off.
        let ls = least_squares(&fit, &data).unwrap();
        assert!((ls.model.centre - truth.centre).norm() > 20.0 * err);
    }

    #[test]
    fn collinear_points_give_no_circle() {
        let data: Vec<PlanePoint> = (0..20)
            .map(|i| PlanePoint::exact(0.01 * i as f64, 0.02 * i as f64))
            .collect();
        assert!(ransac(&CircleFit::default(), &data, &config(1e-3)).is_none());
    }

    #[test]
    fn cone_recovered_with_30_percent_outliers() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let truth = UprightCone {
            centre: Point2::new(-0.2, 0.3),
            base_radius_m: 0.04,
            slope: -0.04 / 0.1,
        };
        let mut data = Vec::new();
        for _ in 0..70 {
            let a = rng.gen_range(0.0..std::f64::consts::TAU);
            let z = rng.gen_range(0.005..0.09);
            let r = truth.radius_at_m(z);
            let p = Point3::new(
                truth.centre.x + r * a.cos(),
                truth.centre.y + r * a.sin(),
                z,
            );
            data.push(SupportPoint {
                p: p + Vector3::new(noisy(&mut rng), noisy(&mut rng), noisy(&mut rng)),
                cov_m2: Matrix3::identity() * SIGMA_M * SIGMA_M,
            });
        }
        for _ in 0..30 {
            data.push(SupportPoint {
                p: Point3::new(
                    truth.centre.x + rng.gen_range(-0.05..0.05),
                    truth.centre.y + rng.gen_range(-0.05..0.05),
                    rng.gen_range(0.0..0.1),
                ),
                cov_m2: Matrix3::identity() * SIGMA_M * SIGMA_M,
            });
        }
        let fit = ConeFit::default();
        let got = ransac(&fit, &data, &config(4.0 * SIGMA_M)).unwrap();
        let inliers: Vec<SupportPoint> = got.inliers.iter().map(|&i| data[i]).collect();
        let (c, sol) = fit.refine_with_covariance(&got.model, &inliers).unwrap();
        for (k, (got, want)) in [c.centre.x, c.centre.y, c.base_radius_m, c.slope]
            .iter()
            .zip([
                truth.centre.x,
                truth.centre.y,
                truth.base_radius_m,
                truth.slope,
            ])
            .enumerate()
        {
            let sigma = sol.covariance[(k, k)].sqrt();
            assert!(
                (got - want).abs() < 5.0 * sigma,
                "parameter {k}: {got} vs {want} (sigma {sigma})"
            );
        }
        // apex = -r0 / k, its variance J C J^T with J = [-1/k, r0/k^2] on (r0, k).
        let apex = c.apex_height_m().unwrap();
        let j = nalgebra::Vector2::new(-1.0 / c.slope, c.base_radius_m / (c.slope * c.slope));
        let ck = sol.covariance.fixed_view::<2, 2>(2, 2).into_owned();
        let sigma_apex = (j.transpose() * ck * j)[(0, 0)].sqrt();
        assert!(
            (apex - 0.1).abs() < 5.0 * sigma_apex,
            "apex {apex}, sigma {sigma_apex}"
        );
    }

    /// A 45 mm cube seen from above and one side, as the wrist camera sees one: 70 points on
    /// its top and two adjacent faces, 30 outliers in the box around it (so the points' extent
    /// says nothing of the side) and its silhouette's corners, one of them 6 mm off. The
    /// column is recovered within its covariance (centre: Mahalanobis distance below the
    /// chi-square(2) 0.999 quantile, 13.8; yaw and side within 5 sigma), and it holds the
    /// model's points and corners and none of the outliers that are farther than twice the
    /// threshold. With fewer than two corners there is no fit: the top's points bound the side
    /// from one side only.
    #[test]
    fn square_column_recovered_with_30_percent_outliers() {
        use std::f64::consts::{FRAC_PI_2, PI};
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let truth = SquareColumn {
            centre_m: Point2::new(0.05, -0.12),
            yaw_rad: 0.3,
            side_m: 0.045,
            height_m: 0.045,
        };
        let [n0, n1] = truth.normals();
        let half = 0.5 * truth.side_m;
        let at = |a: f64, b: f64, z: f64| {
            let q = truth.centre_m + n0 * a + n1 * b;
            Point3::new(q.x, q.y, z)
        };
        let cov3 = Matrix3::identity() * SIGMA_M * SIGMA_M;
        let mut data = Vec::new();
        for k in 0..70 {
            let (a, b) = (rng.gen_range(-half..half), rng.gen_range(-half..half));
            let z = rng.gen_range(0.002..truth.height_m);
            // The top, the +n0 face and the -n1 face.
            let p = match k % 3 {
                0 => at(a, b, truth.height_m),
                1 => at(half, b, z),
                _ => at(a, -half, z),
            };
            data.push(SupportPoint {
                p: p + Vector3::new(noisy(&mut rng), noisy(&mut rng), noisy(&mut rng)),
                cov_m2: cov3,
            });
        }
        for _ in 0..30 {
            let p = at(
                rng.gen_range(-0.05..0.05),
                rng.gen_range(-0.05..0.05),
                rng.gen_range(0.0..0.06),
            );
            data.push(SupportPoint { p, cov_m2: cov3 });
        }
        let mut corner = |a: f64, b: f64| {
            let q = at(a, b, 0.0);
            PlanePoint {
                p: Point2::new(q.x + noisy(&mut rng), q.y + noisy(&mut rng)),
                cov_m2: cov2(),
            }
        };
        let mut corners = vec![
            corner(half, half),
            corner(-half, half),
            corner(-half, -half),
            corner(half, -half),
        ];
        corners.push(PlanePoint {
            p: corners[1].p + Vector2::new(0.006, 0.0),
            cov_m2: cov2(),
        });
        let t = 4.0 * SIGMA_M;
        // Started 20 degrees off, as a face-pair fit on few side points may be.
        let start = truth.yaw_rad + 20f64.to_radians();
        let (c, sol, held) = fit_square_column(&data, &corners, truth.height_m, start, t).unwrap();
        let e = c.centre_m - truth.centre_m;
        let cc = sol.covariance.fixed_view::<2, 2>(0, 0).into_owned();
        let d2 = (e.transpose() * cc.try_inverse().unwrap() * e)[(0, 0)];
        assert!(d2 < 13.8, "centre error {e:?}, Mahalanobis^2 {d2}");
        // A square's yaw repeats every quarter turn.
        let dyaw = (c.yaw_rad - truth.yaw_rad + PI / 4.0).rem_euclid(FRAC_PI_2) - PI / 4.0;
        assert!(
            dyaw.abs() < 5.0 * sol.covariance[(2, 2)].sqrt(),
            "yaw off by {dyaw}"
        );
        assert!(
            (c.side_m - truth.side_m).abs() < 5.0 * sol.covariance[(3, 3)].sqrt(),
            "side {} for {}",
            c.side_m,
            truth.side_m
        );
        let far_outliers = data[70..]
            .iter()
            .filter(|p| truth.signed_distance(&p.p).0.abs() > 2.0 * t)
            .filter(|p| c.signed_distance(&p.p).0.abs() <= t)
            .count();
        assert_eq!(far_outliers, 0);
        assert!(held[0] >= 70 && held[1] == 4, "held {held:?}");
        // Without two corners it refuses rather than guess the side.
        assert!(fit_square_column(&data, &corners[..1], truth.height_m, start, t).is_none());
    }

    #[test]
    fn points_at_one_height_give_no_cone_slope() {
        // A cylinder's rim (all points at one height): B and C are undetermined.
        let data: Vec<SupportPoint> = (0..30)
            .map(|i| {
                let a = i as f64 * 0.2;
                SupportPoint::exact(Point3::new(0.03 * a.cos(), 0.03 * a.sin(), 0.05))
            })
            .collect();
        assert!(ransac(&ConeFit::default(), &data, &config(1e-3)).is_none());
    }

    #[test]
    fn line_pair_recovered_with_30_percent_outliers() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let truth = OrthogonalLines {
            angle_rad: 0.4,
            offsets_m: [0.1, -0.05],
        };
        let [n0, n1] = truth.normals();
        let corner = truth.corner();
        let mut data = Vec::new();
        for i in 0..70 {
            // Line 0 runs along n1 from the corner, line 1 along n0.
            let t = rng.gen_range(0.002..0.05);
            let (along, normal) = if i % 2 == 0 { (n1, n0) } else { (n0, n1) };
            data.push(PlanePoint {
                p: corner + along * t + normal * noisy(&mut rng),
                cov_m2: cov2(),
            });
        }
        for _ in 0..30 {
            data.push(PlanePoint {
                p: corner + n0 * rng.gen_range(0.0..0.05) + n1 * rng.gen_range(0.0..0.05),
                cov_m2: cov2(),
            });
        }
        let fit = LinePairFit::default();
        let got = ransac(&fit, &data, &config(4.0 * SIGMA_M)).unwrap();
        let inliers: Vec<PlanePoint> = got.inliers.iter().map(|&i| data[i]).collect();
        let (m, sol) = fit.refine_with_covariance(&got.model, &inliers).unwrap();
        // The same pair may come back with its lines swapped (angle + 90 degrees).
        // corner = o0 n0 + o1 n1: its covariance J C J^T with J = [o0 n1 - o1 n0, n0, n1] on
        // (angle, o0, o1); Mahalanobis^2 below the chi-square(2) 0.999 quantile, 13.8.
        let [m0, m1] = m.normals();
        let j =
            nalgebra::Matrix2x3::from_columns(&[m.offsets_m[0] * m1 - m.offsets_m[1] * m0, m0, m1]);
        let c3 = sol.covariance.fixed_view::<3, 3>(0, 0).into_owned();
        let cc = j * c3 * j.transpose();
        let e = m.corner() - corner;
        let d2 = (e.transpose() * cc.try_inverse().unwrap() * e)[(0, 0)];
        assert!(d2 < 13.8, "corner error {e:?}, Mahalanobis^2 {d2}");
        let angle_err = ((m.angle_rad - truth.angle_rad) / std::f64::consts::FRAC_PI_2)
            .fract()
            .abs();
        let angle_err = angle_err.min(1.0 - angle_err) * std::f64::consts::FRAC_PI_2;
        assert!(
            angle_err < 5.0 * sol.covariance[(0, 0)].sqrt(),
            "{angle_err}"
        );
    }

    #[test]
    fn one_line_only_gives_no_line_pair() {
        let data: Vec<PlanePoint> = (0..20)
            .map(|i| PlanePoint::exact(0.003 * i as f64, 0.01))
            .collect();
        let fit = LinePairFit::default();
        let got = ransac(&fit, &data, &config(1e-3));
        // A consensus may form (the lone point is any point) but refinement needs two lines.
        if let Some(got) = got {
            let inliers: Vec<PlanePoint> = got.inliers.iter().map(|&i| data[i]).collect();
            let lines: Vec<usize> = inliers
                .iter()
                .map(|p| got.model.nearer_line(&p.p))
                .collect();
            let on_first = lines.iter().filter(|l| **l == 0).count();
            assert!(on_first <= 1 || inliers.len() - on_first <= 1);
            assert!(fit.refine_with_covariance(&got.model, &inliers).is_none());
        }
    }

    #[test]
    fn plane_recovered_and_collinear_rejected() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let normal = Unit::new_normalize(Vector3::new(0.1, -0.3, -0.95));
        let truth = Plane3 {
            normal,
            offset_m: -0.6,
        };
        let (u, v) = {
            let a = normal.cross(&Vector3::x()).normalize();
            (a, normal.cross(&a))
        };
        let base = Point3::from(normal.into_inner() * truth.offset_m);
        let mut data = Vec::new();
        for _ in 0..70 {
            data.push(
                base + u * rng.gen_range(-0.3..0.3)
                    + v * rng.gen_range(-0.3..0.3)
                    + normal.into_inner() * noisy(&mut rng),
            );
        }
        for _ in 0..30 {
            data.push(
                base + u * rng.gen_range(-0.3..0.3)
                    + v * rng.gen_range(-0.3..0.3)
                    + normal.into_inner() * rng.gen_range(0.005..0.1),
            );
        }
        let got = ransac(&PlaneFit, &data, &config(4.0 * SIGMA_M)).unwrap();
        let m = got.model.facing(&Point3::origin());
        let t = truth.facing(&Point3::origin());
        assert!(m.normal.angle(&t.normal) < 1e-3);
        assert!((m.offset_m - t.offset_m).abs() < 1e-4);
        let line: Vec<Point3<f64>> = (0..10)
            .map(|i| Point3::new(i as f64, 2.0 * i as f64, 0.5))
            .collect();
        assert!(ransac(&PlaneFit, &line, &config(1e-3)).is_none());
    }
}
