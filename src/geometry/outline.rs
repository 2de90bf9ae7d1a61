//! A square column (a cube, or a square prism standing on one end) on a support plane, fitted to
//! its outline in both images of a stereo rig.
//!
//! The column stands on the plane `z = 0` of a support frame (z up, `left_from_support` maps it
//! into the left camera's frame): footprint centre `(x, y)`, yaw `psi` about z, side `s`,
//! height `h`. Its eight vertices `left_from_support * (x + R(psi) (+-s/2, +-s/2), {0, h})`
//! project into each image; the convex hull of the projections is the column's outline there.
//! The measured outline is a convex polygon per image (a segmentation's hull corners, pixels).
//! The fit minimises, over both images,
//!
//! `sum_c (d(c, hull(q)) / sigma)^2 + sum_v (out(v(q), polygon) / sigma)^2`
//!
//! where `c` runs over the measured corners, `d` is a point's distance to the projected hull's
//! boundary, `v` over the eight projected vertices and `out` is how far a vertex lies outside the
//! measured polygon (zero inside). The first term pulls the model's outline through the
//! measured corners; the second keeps it from reaching beyond the measured outline where the
//! corners alone would allow it (a corner lies on an edge of a larger outline as well). The
//! residual count is fixed (corners plus eight per image), so Levenberg-Marquardt
//! ([`weighted_least_squares`]) applies, with a central-difference Jacobian.
//!
//! The parameter covariance is `(J^T J)^-1` of the whitened residuals at the solution (a vertex
//! inside the measured outline adds nothing to it). Where the corners' residuals exceed `sigma`
//! (their chi-square per degree of freedom above 1), it is scaled up by that ratio. On
//! synthetic outlines with `sigma` of noise on each corner coordinate it is conservative by
//! about a factor of two (a unit test), as a corner's distance to the outline is taken to the
//! nearer of two edges.

use nalgebra::{DMatrix, DVector, Isometry3, Matrix5, Point2, Point3, Vector2, Vector3, Vector5};

use super::fit::weighted_least_squares;
use super::StereoRig;

/// A square column on the support plane, support-frame coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SquareColumn {
    pub centre_m: Point2<f64>,
    pub yaw_rad: f64,
    pub side_m: f64,
    pub height_m: f64,
}

impl SquareColumn {
    fn params(&self) -> Vector5<f64> {
        Vector5::new(
            self.centre_m.x,
            self.centre_m.y,
            self.yaw_rad,
            self.side_m,
            self.height_m,
        )
    }

    fn from_params(q: &[f64]) -> Self {
        Self {
            centre_m: Point2::new(q[0], q[1]),
            yaw_rad: q[2],
            side_m: q[3],
            height_m: q[4],
        }
    }

    /// The normals of its two pairs of faces, `(cos yaw, sin yaw)` and `(-sin yaw, cos yaw)`.
    pub fn normals(&self) -> [Vector2<f64>; 2] {
        let (s, c) = self.yaw_rad.sin_cos();
        [Vector2::new(c, s), Vector2::new(-s, c)]
    }

    /// The footprint's two in-plane distances of `p` (support frame) from the faces, `|u| - side
    /// / 2` and `|v| - side / 2` for its coordinates `u, v` along the normals (negative inside),
    /// with their gradients with respect to `[centre x, centre y, yaw, side]` and to `p`'s
    /// (x, y) (`d n0 / d yaw = n1`, `d n1 / d yaw = -n0`). A corner of the footprint lies at
    /// zero from both.
    pub fn face_distances(&self, p: &Point2<f64>) -> [(f64, [f64; 4], Vector2<f64>); 2] {
        let [n0, n1] = self.normals();
        let d = p - self.centre_m;
        let (u, v) = (n0.dot(&d), n1.dot(&d));
        let (su, sv) = (u.signum(), v.signum());
        let half = 0.5 * self.side_m;
        [
            (
                u.abs() - half,
                [-su * n0.x, -su * n0.y, su * v, -0.5],
                n0 * su,
            ),
            (
                v.abs() - half,
                [-sv * n1.x, -sv * n1.y, -sv * u, -0.5],
                n1 * sv,
            ),
        ]
    }

    /// Signed distance of `p` (support frame) from the column's surface, its four sides and its
    /// top (negative inside; the base stands on the table), with its gradients with respect to
    /// `[centre x, centre y, yaw, side]` (the height held) and to `p`.
    pub fn signed_distance(&self, p: &Point3<f64>) -> (f64, [f64; 4], Vector3<f64>) {
        let [(du, qu, pu), (dv, qv, pv)] = self.face_distances(&Point2::new(p.x, p.y));
        let a = [du, dv, p.z - self.height_m];
        let dq = [qu, qv, [0.0; 4]];
        let dp = [
            Vector3::new(pu.x, pu.y, 0.0),
            Vector3::new(pv.x, pv.y, 0.0),
            Vector3::z(),
        ];
        // Inside, the nearest face's distance; outside, the distance to the nearest point of
        // the surface (a face, an edge or a corner).
        let (dist, w) = if a.iter().all(|x| *x <= 0.0) {
            let k = if a[0] >= a[1] && a[0] >= a[2] {
                0
            } else if a[1] >= a[2] {
                1
            } else {
                2
            };
            let mut w = [0.0; 3];
            w[k] = 1.0;
            (a[k], w)
        } else {
            let outside = a.map(|x| x.max(0.0));
            let n = outside.iter().map(|x| x * x).sum::<f64>().sqrt();
            (n, outside.map(|x| x / n))
        };
        let mut gq = [0.0; 4];
        let mut gp = Vector3::zeros();
        for k in 0..3 {
            gp += dp[k] * w[k];
            for (g, q) in gq.iter_mut().zip(&dq[k]) {
                *g += q * w[k];
            }
        }
        (dist, gq, gp)
    }

    /// The eight vertices in the support frame: the base's four (z = 0), then the top's.
    pub fn vertices_in_support(&self) -> [Point3<f64>; 8] {
        let (c, s) = (self.yaw_rad.cos(), self.yaw_rad.sin());
        let half = 0.5 * self.side_m;
        std::array::from_fn(|k| {
            let a = if k & 1 == 0 { -half } else { half };
            let b = if k & 2 == 0 { -half } else { half };
            let z = if k & 4 == 0 { 0.0 } else { self.height_m };
            Point3::new(
                self.centre_m.x + c * a - s * b,
                self.centre_m.y + s * a + c * b,
                z,
            )
        })
    }
}

/// The result of [`fit_square_column_to_outlines`].
#[derive(Debug, Clone, PartialEq)]
pub struct OutlineFit {
    pub column: SquareColumn,
    /// Covariance of `(x, y, psi, s, h)` (metres, radians; module doc).
    pub covariance: Matrix5<f64>,
    /// `sum_c (d(c, hull) / sigma)^2` over both images' corners at the solution.
    pub corner_chi2: f64,
    /// Corners minus the five parameters.
    pub corner_dof: usize,
    /// RMS of the corners' distances to the fitted outline, pixels.
    pub corner_rms_px: f64,
    /// `sum_v (out(v) / sigma)^2`: how far the fitted outline reaches beyond the measured one.
    pub excess_chi2: f64,
    /// The projected vertices in that sum: eight per image.
    pub excess_terms: usize,
}

/// Yaw starts of the fit: a square's yaw is defined modulo 90 degrees.
const YAW_STARTS: usize = 9;
/// Central-difference steps of `(x, y, psi, s, h)`.
const STEPS: [f64; 5] = [1e-5, 1e-5, 1e-4, 1e-5, 1e-5];
/// Levenberg-Marquardt iterations at most, per start.
const MAX_ITERATIONS: usize = 60;

/// Fits a [`SquareColumn`] to the measured outlines `[left, right]` (convex polygons in
/// order, image pixels; at least three corners each), starting from `start` with its yaw
/// replaced by each of nine values over 90 degrees (`YAW_STARTS`); the best fit by total cost.
/// A measured corner's residual is its distance to the projected outline or, where nearer, to
/// the meeting point of the two sides around a projected side shorter than `chamfer_px`: the
/// corner extraction drops such a side (a face seen almost edge-on) and intersects its
/// neighbours ([`crate::perception::segment`]), which puts the corner outside the outline by
/// the short side's depth. `None` when no start converges to a column with positive side and
/// height that projects into both images.
pub fn fit_square_column_to_outlines(
    rig: &StereoRig,
    left_from_support: &Isometry3<f64>,
    outlines: [&[Point2<f64>]; 2],
    start: &SquareColumn,
    sigma_px: f64,
    chamfer_px: f64,
) -> Option<OutlineFit> {
    if outlines.iter().any(|o| o.len() < 3) || !(sigma_px > 0.0) {
        return None;
    }
    let corners = outlines[0].len() + outlines[1].len();
    if corners <= 5 {
        return None;
    }
    let residuals = |q: &[f64]| -> Option<DVector<f64>> {
        let column = SquareColumn::from_params(q);
        if !(column.side_m > 0.0 && column.height_m > 0.0) {
            return None;
        }
        let vertices = column.vertices_in_support();
        let mut r = Vec::with_capacity(corners + 16);
        let mut excess = Vec::with_capacity(16);
        for (side, outline) in outlines.iter().enumerate() {
            let projected = vertices
                .iter()
                .map(|v| project_into(rig, side, &(left_from_support * v)))
                .collect::<Option<Vec<Point2<f64>>>>()?;
            let hull = convex_hull(&projected);
            if hull.len() < 3 {
                return None;
            }
            let chamfers = chamfer_corners(&hull, chamfer_px);
            r.extend(outline.iter().map(|c| {
                let on_hull = boundary_distance(c, &hull);
                chamfers
                    .iter()
                    .map(|v| (c - v).norm())
                    .fold(on_hull, f64::min)
                    / sigma_px
            }));
            excess.extend(
                projected
                    .iter()
                    .map(|v| outside_distance(v, outline) / sigma_px),
            );
        }
        r.extend(excess);
        Some(DVector::from_vec(r))
    };
    let jacobian = |q: &DVector<f64>, r: &DVector<f64>| -> Option<DMatrix<f64>> {
        let mut j = DMatrix::zeros(r.len(), 5);
        for k in 0..5 {
            let (mut a, mut b) = (q.clone(), q.clone());
            a[k] += STEPS[k];
            b[k] -= STEPS[k];
            let d = (residuals(a.as_slice())? - residuals(b.as_slice())?) / (2.0 * STEPS[k]);
            j.set_column(k, &d);
        }
        Some(j)
    };
    let eval = |q: &DVector<f64>| {
        let r = residuals(q.as_slice())?;
        let j = jacobian(q, &r)?;
        Some((r, j))
    };
    let base = start.params();
    let mut best: Option<(f64, DVector<f64>)> = None;
    for k in 0..YAW_STARTS {
        let mut q0 = DVector::from_column_slice(base.as_slice());
        q0[2] = k as f64 * std::f64::consts::FRAC_PI_2 / YAW_STARTS as f64;
        let Some(solution) = weighted_least_squares(q0, eval, MAX_ITERATIONS) else {
            continue;
        };
        if best.as_ref().map_or(true, |(c, _)| solution.chi2 < *c) {
            best = Some((solution.chi2, solution.x));
        }
    }
    let (_, q) = best?;
    let r = residuals(q.as_slice())?;
    let j = jacobian(&q, &r)?;
    let corner_chi2 = r.rows(0, corners).norm_squared();
    let excess_chi2 = r.rows(corners, r.len() - corners).norm_squared();
    let corner_dof = corners - 5;
    let information = j.transpose() * &j;
    let scale = (corner_chi2 / corner_dof as f64).max(1.0);
    let covariance: Matrix5<f64> = information.try_inverse()?.fixed_view::<5, 5>(0, 0) * scale;
    if !covariance.iter().all(|v| v.is_finite()) {
        return None;
    }
    Some(OutlineFit {
        column: SquareColumn::from_params(q.as_slice()),
        covariance,
        corner_chi2,
        corner_dof,
        corner_rms_px: sigma_px * (corner_chi2 / corners as f64).sqrt(),
        excess_chi2,
        excess_terms: r.len() - corners,
    })
}

/// `p_in_left` projected into the left image (`side` 0) or the right one; `None` behind it.
fn project_into(rig: &StereoRig, side: usize, p_in_left: &Point3<f64>) -> Option<Point2<f64>> {
    if side == 0 {
        rig.left.project(p_in_left)
    } else {
        rig.right.project(&(rig.right_from_left * p_in_left))
    }
}

/// Convex hull of points in a plane (Andrew's monotone chain), counter-clockwise in a frame
/// whose y axis is 90 degrees counter-clockwise from x (image pixels: clockwise on screen);
/// `xy` gives each point's coordinates. Collinear points are left out; fewer than three
/// points are returned sorted, as they are.
pub fn convex_hull_by<T: Copy>(points: &[T], xy: impl Fn(&T) -> Point2<f64>) -> Vec<T> {
    let mut p: Vec<T> = points.to_vec();
    p.sort_by(|a, b| {
        let (a, b) = (xy(a), xy(b));
        a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y))
    });
    if p.len() < 3 {
        return p;
    }
    let cross = |o: &T, a: &T, b: &T| {
        let (o, a, b) = (xy(o), xy(a), xy(b));
        (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x)
    };
    let mut hull: Vec<T> = Vec::with_capacity(2 * p.len());
    for pass in 0..2 {
        let start = hull.len();
        let ordered: Box<dyn Iterator<Item = &T>> = if pass == 0 {
            Box::new(p.iter())
        } else {
            Box::new(p.iter().rev())
        };
        for q in ordered {
            while hull.len() >= start + 2
                && cross(&hull[hull.len() - 2], &hull[hull.len() - 1], q) <= 0.0
            {
                hull.pop();
            }
            hull.push(*q);
        }
        hull.pop();
    }
    hull
}

fn convex_hull(points: &[Point2<f64>]) -> Vec<Point2<f64>> {
    convex_hull_by(points, |p| *p)
}

/// For each side of the convex polygon `hull` shorter than `min_side_px`, the point where the
/// lines of its two neighbouring sides meet (none for a triangle, or where they are parallel).
fn chamfer_corners(hull: &[Point2<f64>], min_side_px: f64) -> Vec<Point2<f64>> {
    let n = hull.len();
    if n < 4 {
        return Vec::new();
    }
    (0..n)
        .filter(|&i| (hull[(i + 1) % n] - hull[i]).norm() < min_side_px)
        .filter_map(|i| {
            let (a, b) = (hull[(i + n - 1) % n], hull[i]);
            let (c, d) = (hull[(i + 1) % n], hull[(i + 2) % n]);
            let (u, v) = (b - a, d - c);
            let det = u.perp(&v);
            if det.abs() < 1e-9 * u.norm() * v.norm() {
                return None;
            }
            let t = (c - a).perp(&v) / det;
            Some(a + u * t)
        })
        .collect()
}

/// Distance from `p` to the segment `a`-`b`.
fn segment_distance(p: &Point2<f64>, a: &Point2<f64>, b: &Point2<f64>) -> f64 {
    let d = b - a;
    let len2 = d.norm_squared();
    let t = if len2 > 0.0 {
        ((p - a).dot(&d) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p - (a + d * t)).norm()
}

/// Distance from `p` to the boundary of the closed polygon `polygon`.
fn boundary_distance(p: &Point2<f64>, polygon: &[Point2<f64>]) -> f64 {
    polygon
        .iter()
        .zip(polygon.iter().cycle().skip(1))
        .map(|(a, b)| segment_distance(p, a, b))
        .fold(f64::INFINITY, f64::min)
}

/// How far `p` lies outside the convex polygon `polygon` (either orientation): zero inside,
/// else its distance to the boundary.
fn outside_distance(p: &Point2<f64>, polygon: &[Point2<f64>]) -> f64 {
    let crosses: Vec<f64> = polygon
        .iter()
        .zip(polygon.iter().cycle().skip(1))
        .map(|(a, b)| (b - a).perp(&(p - a)))
        .collect();
    let inside = crosses.iter().all(|&c| c >= 0.0) || crosses.iter().all(|&c| c <= 0.0);
    if inside {
        0.0
    } else {
        boundary_distance(p, polygon)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The signed distance's gradients agree with central differences, inside (nearest a side
    /// or the top) and outside (off a face, an edge, a corner), and a point on a face is at 0.
    #[test]
    fn the_column_distance_and_its_gradients_are_exact() {
        let c = SquareColumn {
            centre_m: Point2::new(0.1, -0.2),
            yaw_rad: 0.4,
            side_m: 0.05,
            height_m: 0.06,
        };
        let [n0, n1] = c.normals();
        let at = |a: f64, b: f64, z: f64| {
            let q = c.centre_m + n0 * a + n1 * b;
            Point3::new(q.x, q.y, z)
        };
        assert!(c.signed_distance(&at(0.025, 0.01, 0.03)).0.abs() < 1e-12);
        assert!((c.signed_distance(&at(0.0, 0.0, 0.03)).0 + 0.025).abs() < 1e-12);
        let cases = [
            at(0.02, 0.003, 0.03),
            at(0.004, 0.001, 0.055),
            at(0.031, 0.01, 0.02),
            at(0.031, -0.029, 0.02),
            at(0.031, -0.029, 0.07),
            at(-0.01, 0.012, 0.065),
        ];
        let e = 1e-7;
        for p in cases {
            let (_, gq, gp) = c.signed_distance(&p);
            let params = [c.centre_m.x, c.centre_m.y, c.yaw_rad, c.side_m];
            for k in 0..4 {
                let moved = |d: f64| {
                    let mut q = params;
                    q[k] += d;
                    SquareColumn {
                        centre_m: Point2::new(q[0], q[1]),
                        yaw_rad: q[2],
                        side_m: q[3],
                        height_m: c.height_m,
                    }
                    .signed_distance(&p)
                    .0
                };
                let numeric = (moved(e) - moved(-e)) / (2.0 * e);
                assert!(
                    (numeric - gq[k]).abs() < 1e-6,
                    "{p}: parameter {k}: {numeric} vs {}",
                    gq[k]
                );
            }
            for k in 0..3 {
                let mut d = Vector3::zeros();
                d[k] = e;
                let numeric =
                    (c.signed_distance(&(p + d)).0 - c.signed_distance(&(p - d)).0) / (2.0 * e);
                assert!(
                    (numeric - gp[k]).abs() < 1e-6,
                    "{p}: axis {k}: {numeric} vs {}",
                    gp[k]
                );
            }
        }
    }
    use crate::geometry::fit::chi2_999;
    use crate::geometry::test_rigs;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};
    use rand::{Rng, SeedableRng};

    /// The support frame of a table 0.6 m below the left camera's optical centre along its axis,
    /// seen 40 degrees from straight down (z up, towards the camera).
    fn table() -> Isometry3<f64> {
        let rotation = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 130f64.to_radians());
        Isometry3::from_parts(Translation3::new(0.0, 0.1, 0.6), rotation)
    }

    fn outlines(
        rig: &StereoRig,
        left_from_support: &Isometry3<f64>,
        column: &SquareColumn,
    ) -> [Vec<Point2<f64>>; 2] {
        let vertices: Vec<Point3<f64>> = column
            .vertices_in_support()
            .iter()
            .map(|v| left_from_support * v)
            .collect();
        std::array::from_fn(|side| projected_hull(rig, side, &vertices))
    }

    #[test]
    fn a_column_is_recovered_from_its_noisy_outlines_within_its_covariance() {
        let rig = test_rigs::imperfect_converging_rig(0.001);
        let left_from_support = table();
        let truth = SquareColumn {
            centre_m: Point2::new(0.03, -0.02),
            yaw_rad: 0.3,
            side_m: 0.04,
            height_m: 0.05,
        };
        let sigma = 0.3;
        let clean = outlines(&rig, &left_from_support, &truth);
        assert!(clean.iter().all(|o| o.len() == 6), "a hexagon in each view");
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let mut nees = Vec::new();
        for _ in 0..200 {
            let noisy: [Vec<Point2<f64>>; 2] = std::array::from_fn(|side| {
                clean[side]
                    .iter()
                    .map(|p| {
                        let n: [f64; 2] = [
                            rng.sample(rand_distr::StandardNormal),
                            rng.sample(rand_distr::StandardNormal),
                        ];
                        Point2::new(p.x + sigma * n[0], p.y + sigma * n[1])
                    })
                    .collect()
            });
            let start = SquareColumn {
                centre_m: truth.centre_m + nalgebra::Vector2::new(0.004, -0.003),
                yaw_rad: 0.0,
                side_m: 0.035,
                height_m: 0.035,
            };
            let fit = fit_square_column_to_outlines(
                &rig,
                &left_from_support,
                [&noisy[0], &noisy[1]],
                &start,
                sigma,
                SHIPPED_CHAMFER_PX,
            )
            .unwrap();
            let e = fit.column.params() - truth.params();
            let mut e = e;
            // Yaw modulo 90 degrees.
            e[2] = (e[2] + std::f64::consts::FRAC_PI_4).rem_euclid(std::f64::consts::FRAC_PI_2)
                - std::f64::consts::FRAC_PI_4;
            let c2 = fit.covariance.fixed_view::<2, 2>(0, 0).into_owned();
            let e2 = e.fixed_rows::<2>(0).into_owned();
            nees.push((e2.transpose() * c2.try_inverse().unwrap() * e2)[(0, 0)]);
            assert!(e2.norm() < 2e-3, "centre {:.2} mm off", e2.norm() * 1e3);
        }
        let mean = nees.iter().sum::<f64>() / nees.len() as f64;
        // Two degrees of freedom; the mean of 200 draws has a standard error of about 0.14.
        // It comes out near 1.1: the covariance is conservative by about a factor of two (a
        // corner's distance to the outline takes the nearer of two edges), within the 50 %
        // the localisation's covariance is held to.
        assert!((1.0..3.0).contains(&mean), "mean planar NEES {mean:.2}");
    }

    /// The chamfer length the localisation passes: the segmentation's shortest side (6 px)
    /// plus its polygon tolerance (2 px).
    const SHIPPED_CHAMFER_PX: f64 = 8.0;

    /// The hull of `points_in_left` projected into the left (`side` 0) or right image.
    fn projected_hull(
        rig: &StereoRig,
        side: usize,
        points_in_left: &[Point3<f64>],
    ) -> Vec<Point2<f64>> {
        let projected: Vec<Point2<f64>> = points_in_left
            .iter()
            .map(|p| project_into(rig, side, p).unwrap())
            .collect();
        convex_hull(&projected)
    }

    /// A column fitted to `outlines` from a 30 mm start at the origin: its corners' chi-square
    /// over the 99.9 % point of chi-square for its degrees of freedom.
    fn chi2_over_limit(
        rig: &StereoRig,
        left_from_support: &Isometry3<f64>,
        outlines: &[Vec<Point2<f64>>; 2],
    ) -> f64 {
        let start = SquareColumn {
            centre_m: Point2::origin(),
            yaw_rad: 0.0,
            side_m: 0.03,
            height_m: 0.03,
        };
        let fit = fit_square_column_to_outlines(
            rig,
            left_from_support,
            [&outlines[0], &outlines[1]],
            &start,
            0.3,
            SHIPPED_CHAMFER_PX,
        )
        .unwrap();
        fit.corner_chi2 / chi2_999(fit.corner_dof)
    }

    #[test]
    fn a_round_outline_is_not_a_square_column() {
        let rig = test_rigs::imperfect_converging_rig(0.001);
        let left_from_support = table();
        // A ball of radius 20 mm resting on the table: its outline in each image is the
        // projection of a circle of points around it, seen from the camera.
        let c_in_left = left_from_support * Point3::new(0.0, 0.0, 0.02);
        let outlines: [Vec<Point2<f64>>; 2] = std::array::from_fn(|side| {
            let eye = if side == 0 {
                Point3::origin()
            } else {
                rig.right_center_in_left()
            };
            let view = (c_in_left - eye).normalize();
            let u = view.cross(&Vector3::y()).normalize();
            let v = view.cross(&u);
            let rim: Vec<Point3<f64>> = (0..24)
                .map(|k| {
                    let a = k as f64 / 24.0 * std::f64::consts::TAU;
                    c_in_left + (u * a.cos() + v * a.sin()) * 0.02
                })
                .collect();
            projected_hull(&rig, side, &rim)
        });
        // Far beyond the 99.9 % point.
        let ratio = chi2_over_limit(&rig, &left_from_support, &outlines);
        assert!(ratio > 10.0, "chi-square {ratio:.1} times its 99.9 % point");
    }

    /// A cylinder (radius 20 mm, 40 mm tall) boxed as a cube: its outline, the hull of its base
    /// and top circles (12 points each, as coarse as a segmentation's hull corners), is no
    /// square column's: its chi-square is far beyond the 99.9 % point (33 times it when this
    /// test was written).
    #[test]
    fn a_cylinders_outline_is_not_a_square_column() {
        let rig = test_rigs::imperfect_converging_rig(0.001);
        let left_from_support = table();
        let circles: Vec<Point3<f64>> = (0..24)
            .map(|k| {
                let a = (k % 12) as f64 / 12.0 * std::f64::consts::TAU;
                let z = if k < 12 { 0.0 } else { 0.04 };
                left_from_support * Point3::new(0.02 * a.cos(), 0.02 * a.sin(), z)
            })
            .collect();
        let outlines = std::array::from_fn(|side| projected_hull(&rig, side, &circles));
        let ratio = chi2_over_limit(&rig, &left_from_support, &outlines);
        assert!(ratio > 10.0, "chi-square {ratio:.1} times its 99.9 % point");
    }

    /// A column turned so that one face is seen almost edge-on: its projected outline has a
    /// side a few pixels long, which the segmentation's corner extraction drops, meeting the
    /// two sides around it instead (`segment::refined_corners`, sides under 6 px). Those
    /// corners, with 0.3 px of noise, fit the column within the 99.9 % point when the fit
    /// knows of such corners (the shipped 8 px), and not when it does not.
    #[test]
    fn a_corner_where_a_short_side_was_dropped_fits_the_column() {
        let rig = test_rigs::imperfect_converging_rig(0.001);
        // Seen nearly from above (as a wrist camera over the table sees a cube), the column's
        // vertical edges project a few pixels long: the table `tilt` degrees from straight
        // down, 0.6 m away, the column under the camera and turned by `yaw`.
        let table_at = |tilt_deg: f64| {
            let rotation = UnitQuaternion::from_axis_angle(
                &Vector3::x_axis(),
                (180.0 - tilt_deg).to_radians(),
            );
            Isometry3::from_parts(Translation3::new(0.0, 0.0, 0.6), rotation)
        };
        let column = |yaw_deg: f64| SquareColumn {
            centre_m: Point2::new(0.01, -0.01),
            yaw_rad: yaw_deg.to_radians(),
            side_m: 0.04,
            height_m: 0.04,
        };
        let shortest = |pose: &Isometry3<f64>, c: &SquareColumn| {
            outlines(&rig, pose, c)
                .iter()
                .flat_map(|o| (0..o.len()).map(move |i| (o[(i + 1) % o.len()] - o[i]).norm()))
                .fold(f64::INFINITY, f64::min)
        };
        // The tilt and yaw (whole degrees) whose shortest projected side, in either view, is
        // nearest 3 px.
        let (tilt, yaw) = (0..30)
            .flat_map(|t| (0..90).map(move |y| (t as f64, y as f64)))
            .min_by(|a, b| {
                let e = |(t, y): (f64, f64)| (shortest(&table_at(t), &column(y)) - 3.0).abs();
                e(*a).total_cmp(&e(*b))
            })
            .unwrap();
        let left_from_support = table_at(tilt);
        let truth = column(yaw);
        let short = shortest(&left_from_support, &truth);
        assert!((short - 3.0).abs() < 1.0, "{short}");
        // The extracted corners: each side under 6 px dropped, its neighbours met.
        let measured: [Vec<Point2<f64>>; 2] =
            outlines(&rig, &left_from_support, &truth).map(|hull| {
                let n = hull.len();
                let mut corners = Vec::new();
                for i in 0..n {
                    let (into, out) = (
                        (hull[i] - hull[(i + n - 1) % n]).norm(),
                        (hull[(i + 1) % n] - hull[i]).norm(),
                    );
                    if out < 6.0 {
                        // The lines through the sides before and after the short one meet
                        // where a + t (b - a) = c + u (d - c).
                        let (a, b) = (hull[(i + n - 1) % n], hull[i]);
                        let (c, d) = (hull[(i + 1) % n], hull[(i + 2) % n]);
                        let m = nalgebra::Matrix2::from_columns(&[b - a, c - d]);
                        let tu = m.try_inverse().unwrap() * (c - a);
                        corners.push(a + (b - a) * tu[0]);
                    } else if into >= 6.0 {
                        corners.push(hull[i]);
                    }
                }
                corners
            });
        let dropped: usize = outlines(&rig, &left_from_support, &truth)
            .iter()
            .zip(&measured)
            .map(|(h, m)| h.len() - m.len())
            .sum();
        assert!(dropped >= 1, "no side dropped");
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        let start = SquareColumn {
            centre_m: truth.centre_m + nalgebra::Vector2::new(0.004, -0.003),
            yaw_rad: 0.0,
            side_m: 0.035,
            height_m: 0.035,
        };
        let (mut passed, mut passed_without, draws) = (0, 0, 50);
        for _ in 0..draws {
            let noisy: [Vec<Point2<f64>>; 2] = std::array::from_fn(|side| {
                measured[side]
                    .iter()
                    .map(|p| {
                        let n: [f64; 2] = [
                            rng.sample(rand_distr::StandardNormal),
                            rng.sample(rand_distr::StandardNormal),
                        ];
                        Point2::new(p.x + 0.3 * n[0], p.y + 0.3 * n[1])
                    })
                    .collect()
            });
            let fit = |chamfer_px: f64| {
                fit_square_column_to_outlines(
                    &rig,
                    &left_from_support,
                    [&noisy[0], &noisy[1]],
                    &start,
                    0.3,
                    chamfer_px,
                )
                .unwrap()
            };
            let with = fit(SHIPPED_CHAMFER_PX);
            passed += usize::from(with.corner_chi2 <= chi2_999(with.corner_dof));
            let e = (with.column.centre_m - truth.centre_m).norm();
            assert!(e < 2e-3, "centre {:.2} mm off", e * 1e3);
            let without = fit(0.0);
            passed_without += usize::from(without.corner_chi2 <= chi2_999(without.corner_dof));
        }
        eprintln!(
            "tilt {tilt} deg, yaw {yaw} deg: shortest side {short:.1} px, {dropped} dropped; {passed} and {passed_without} of {draws} passed with and without"
        );
        // At the 99.9 % point nearly every draw passes; without the dropped sides' corners
        // nearly none does.
        assert!(passed >= draws - 2, "{passed} of {draws} passed");
        assert!(
            passed_without <= draws / 5,
            "{passed_without} of {draws} passed without"
        );
    }

    #[test]
    fn the_outside_distance_is_zero_inside_and_the_boundary_distance_outside() {
        let square = [
            Point2::new(0.0, 0.0),
            Point2::new(1.0, 0.0),
            Point2::new(1.0, 1.0),
            Point2::new(0.0, 1.0),
        ];
        assert_eq!(outside_distance(&Point2::new(0.5, 0.5), &square), 0.0);
        assert!((outside_distance(&Point2::new(1.5, 0.5), &square) - 0.5).abs() < 1e-12);
        let reversed: Vec<Point2<f64>> = square.iter().rev().copied().collect();
        assert_eq!(outside_distance(&Point2::new(0.5, 0.5), &reversed), 0.0);
        assert!((boundary_distance(&Point2::new(0.5, 0.4), &square) - 0.4).abs() < 1e-12);
    }
}
