//! Epipolar lines and epipolar distances.
//!
//! `F` is a fundamental matrix with `u_right^T F u_left = 0` on homogeneous undistorted pixels
//! `u = (u, v, 1)` (see [`crate::geometry::rig::StereoRig::fundamental`]). Lines are returned as
//! `(a, b, c)` with `a^2 + b^2 = 1`, so `a u + b v + c` is a signed distance in pixels.

use nalgebra::{Matrix3, Point2, Vector3};

fn homogeneous(p: &Point2<f64>) -> Vector3<f64> {
    Vector3::new(p.x, p.y, 1.0)
}

fn normalized_line(l: Vector3<f64>) -> Option<Vector3<f64>> {
    let n = (l.x * l.x + l.y * l.y).sqrt();
    (n > 0.0 && n.is_finite()).then(|| l / n)
}

/// The epipolar line in the right image of a left pixel: `l_right = F u_left`, normalised. `None`
/// when the pixel is the left epipole (no line).
pub fn epipolar_line_in_right(f: &Matrix3<f64>, uv_left_px: &Point2<f64>) -> Option<Vector3<f64>> {
    normalized_line(f * homogeneous(uv_left_px))
}

/// The epipolar line in the left image of a right pixel: `l_left = F^T u_right`, normalised.
pub fn epipolar_line_in_left(f: &Matrix3<f64>, uv_right_px: &Point2<f64>) -> Option<Vector3<f64>> {
    normalized_line(f.transpose() * homogeneous(uv_right_px))
}

/// Signed distance in pixels from a point to a normalised line.
pub fn distance_to_line_px(line: &Vector3<f64>, uv_px: &Point2<f64>) -> f64 {
    line.dot(&homogeneous(uv_px))
}

/// The Sampson distance in pixels, the first-order geometric distance of the pair from satisfying
/// the constraint (Hartley & Zisserman eq. 11.9):
/// `d = |u_r^T F u_l| / sqrt((F u_l)_1^2 + (F u_l)_2^2 + (F^T u_r)_1^2 + (F^T u_r)_2^2)`.
/// It is the smallest total pixel displacement of both points, to first order.
pub fn sampson_distance_px(
    f: &Matrix3<f64>,
    uv_left_px: &Point2<f64>,
    uv_right_px: &Point2<f64>,
) -> f64 {
    let ul = homogeneous(uv_left_px);
    let ur = homogeneous(uv_right_px);
    let fl = f * ul;
    let ftr = f.transpose() * ur;
    let num = ur.dot(&fl);
    let den = fl.x * fl.x + fl.y * fl.y + ftr.x * ftr.x + ftr.y * ftr.y;
    if den > 0.0 {
        num.abs() / den.sqrt()
    } else {
        f64::INFINITY
    }
}

/// The symmetric epipolar distance in pixels: the root mean square of the right point's
/// distance to `F u_l` and the left point's distance to `F^T u_r`:
/// `d = sqrt((d(u_r, F u_l)^2 + d(u_l, F^T u_r)^2) / 2)`.
pub fn symmetric_epipolar_distance_px(
    f: &Matrix3<f64>,
    uv_left_px: &Point2<f64>,
    uv_right_px: &Point2<f64>,
) -> f64 {
    match (
        epipolar_line_in_right(f, uv_left_px),
        epipolar_line_in_left(f, uv_right_px),
    ) {
        (Some(lr), Some(ll)) => {
            let dr = distance_to_line_px(&lr, uv_right_px);
            let dl = distance_to_line_px(&ll, uv_left_px);
            (0.5 * (dr * dr + dl * dl)).sqrt()
        }
        _ => f64::INFINITY,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A rectified rig's F: corresponding points share a row.
    fn rectified_f() -> Matrix3<f64> {
        Matrix3::new(0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0)
    }

    #[test]
    fn rectified_distances_are_row_offsets() {
        let f = rectified_f();
        let l = Point2::new(100.0, 50.0);
        let r = Point2::new(80.0, 53.0);
        let line = epipolar_line_in_right(&f, &l).unwrap();
        assert!((distance_to_line_px(&line, &r).abs() - 3.0).abs() < 1e-12);
        assert!((symmetric_epipolar_distance_px(&f, &l, &r) - 3.0).abs() < 1e-12);
        // Sampson splits the 3 px between both points: sqrt(1.5^2 + 1.5^2).
        assert!((sampson_distance_px(&f, &l, &r) - 3.0 / 2f64.sqrt()).abs() < 1e-12);
        assert!(sampson_distance_px(&f, &l, &Point2::new(10.0, 50.0)) < 1e-12);
    }
}
