//! Bouguet stereo rectification (the method of OpenCV's `stereoRectify`).
//!
//! Each camera is turned by half the relative rotation so both look the same way, then both by
//! the rotation that takes the baseline onto the image x axis (or y for a vertical rig). The
//! rectified cameras share one distortion-free `K` (square pixels, same principal point: zero
//! disparity at infinity), and in the rectified frames `p_in_right_rect = p_in_left_rect + t` with
//! `t = (t_x, 0, 0)`, so corresponding points lie on the same image row.
//!
//! Frames: `left_rect_from_left` (OpenCV's `R1`) and `right_rect_from_right` (`R2`) are pure
//! rotations about each camera's optical centre.

use nalgebra::{
    Isometry3, Matrix3, Matrix3x4, Matrix4, Point2, Rotation3, Translation3, UnitQuaternion,
    Vector2, Vector3,
};

use super::camera::{CameraError, ImageSize, PinholeCamera};
use super::distortion::Distortion;
use super::rig::{RigError, StereoRig};

/// The result of rectifying a rig.
#[derive(Debug, Clone, PartialEq)]
pub struct Rectification {
    /// The rig the rectification was computed for.
    pub rig: StereoRig,
    /// `p_in_left_rect = left_rect_from_left * p_in_left` (OpenCV `R1`).
    pub left_rect_from_left: Rotation3<f64>,
    /// `p_in_right_rect = right_rect_from_right * p_in_right` (OpenCV `R2`).
    pub right_rect_from_right: Rotation3<f64>,
    /// The rectified, distortion-free rig: same size, both cameras with the shared `K`, and
    /// `right_from_left` a pure translation along x (or y for a vertical rig).
    pub rectified: StereoRig,
    /// Whether the baseline is mostly vertical (then rows become columns: disparity is along y).
    pub vertical: bool,
}

/// Per-pixel maps from rectified pixels to source (distorted) pixels, as OpenCV's
/// `initUndistortRectifyMap` writes them: `source = (map_x[i], map_y[i])` for rectified pixel
/// `i = v * width + u`. Pixels whose source cannot be computed hold NaN.
#[derive(Debug, Clone, PartialEq)]
pub struct RectificationMap {
    pub size: ImageSize,
    pub map_x_px: Vec<f32>,
    pub map_y_px: Vec<f32>,
}

/// Which camera of the rig.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    Left,
    Right,
}

/// Why a rectification could not be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RectifyError {
    #[error("rectified camera: {0}")]
    Camera(#[from] CameraError),
    #[error("rectified rig: {0}")]
    Rig(#[from] RigError),
}

impl Rectification {
    /// Rectifies a rig (Bouguet; OpenCV `stereoRectify` with `CALIB_ZERO_DISPARITY` and no
    /// scaling: `alpha = -1`).
    ///
    /// The new focal length is the smaller of the two cameras' focal lengths across the baseline
    /// direction, shrunk for barrel distortion as OpenCV does; the principal point is chosen so the
    /// centre of the undistorted, rectified image corners lands at the image centre.
    pub fn new(rig: &StereoRig) -> Result<Self, RectifyError> {
        let r = rig.right_from_left.rotation;
        let t = rig.right_from_left.translation.vector;
        // Half of the relative rotation, backwards: r_r = rodrigues(-om / 2).
        let half_back = UnitQuaternion::from_scaled_axis(-0.5 * r.scaled_axis());
        let t_half = half_back * t;
        let vertical = t_half.y.abs() > t_half.x.abs();
        let idx = if vertical { 1 } else { 0 };
        let c = t_half[idx];
        let mut uu = Vector3::zeros();
        uu[idx] = if c > 0.0 { 1.0 } else { -1.0 };
        // Global rotation taking t_half onto the chosen axis.
        let ww = t_half.cross(&uu);
        let nw = ww.norm();
        let nt = t_half.norm();
        let w_r = if nw > 0.0 {
            UnitQuaternion::from_scaled_axis(ww * ((c.abs() / nt).clamp(-1.0, 1.0).acos() / nw))
        } else {
            UnitQuaternion::identity()
        };
        // R1 = wR * r_r^T = wR * rodrigues(+om/2); R2 = wR * r_r.
        let left_rect_from_left = (w_r * half_back.inverse()).to_rotation_matrix();
        let right_rect_from_right = (w_r * half_back).to_rotation_matrix();
        let t_rect = right_rect_from_right * t;

        let size = rig.image_size();
        let (w, h) = (size.width_px as f64, size.height_px as f64);
        // Focal length: OpenCV's rule.
        let mut fc_new = f64::MAX;
        for cam in [&rig.left, &rig.right] {
            let fc = if vertical { cam.fx_px } else { cam.fy_px };
            let dk1 = cam.distortion.k1;
            let fc = if dk1 < 0.0 {
                fc * (1.0 + dk1 * (w * w + h * h) / (4.0 * fc * fc))
            } else {
                fc
            };
            fc_new = fc_new.min(fc);
        }
        // Principal point: mean of the rectified image corners, per camera, then shared.
        let corners = [
            Point2::new(0.0, 0.0),
            Point2::new(w - 1.0, 0.0),
            Point2::new(0.0, h - 1.0),
            Point2::new(w - 1.0, h - 1.0),
        ];
        let mut cc_sum = Vector2::zeros();
        let mut count = 0.0;
        for (cam, rot) in [
            (&rig.left, &left_rect_from_left),
            (&rig.right, &right_rect_from_right),
        ] {
            let mut mean = Vector2::zeros();
            let mut n = 0.0;
            for corner in &corners {
                if let Some(xn) = cam.normalized_from_pixel(corner) {
                    let ray = rot * Vector3::new(xn.x, xn.y, 1.0);
                    if ray.z > 0.0 {
                        mean += Vector2::new(ray.x / ray.z, ray.y / ray.z) * fc_new;
                        n += 1.0;
                    }
                }
            }
            if n > 0.0 {
                cc_sum += Vector2::new((w - 1.0) / 2.0, (h - 1.0) / 2.0) - mean / n;
                count += 1.0;
            }
        }
        let cc = if count > 0.0 {
            cc_sum / count
        } else {
            Vector2::new((w - 1.0) / 2.0, (h - 1.0) / 2.0)
        };
        let camera = PinholeCamera::new(fc_new, fc_new, cc.x, cc.y, Distortion::NONE, size)?;
        let rectified = StereoRig::new(
            camera,
            camera,
            Isometry3::from_parts(Translation3::from(t_rect), UnitQuaternion::identity()),
        )?;
        Ok(Self {
            rig: *rig,
            left_rect_from_left,
            right_rect_from_right,
            rectified,
            vertical,
        })
    }

    fn parts(&self, side: Side) -> (&PinholeCamera, &Rotation3<f64>) {
        match side {
            Side::Left => (&self.rig.left, &self.left_rect_from_left),
            Side::Right => (&self.rig.right, &self.right_rect_from_right),
        }
    }

    /// The rectified camera (shared by both sides).
    pub fn camera(&self) -> &PinholeCamera {
        &self.rectified.left
    }

    /// Rectified pixel of a source (distorted) pixel: undistort, rotate, project with the new `K`.
    /// `None` when undistortion fails or the ray turns behind the rectified camera.
    pub fn rectify_pixel(&self, side: Side, uv_px: &Point2<f64>) -> Option<Point2<f64>> {
        let (cam, _) = self.parts(side);
        self.rectify_normalized(side, &cam.normalized_from_pixel(uv_px)?)
    }

    /// Rectified pixel of a normalised undistorted point of `side`'s source camera (the second
    /// half of [`Rectification::rectify_pixel`], for a caller that has undistorted already).
    /// `None` when the ray turns behind the rectified camera.
    pub fn rectify_normalized(&self, side: Side, xn: &Vector2<f64>) -> Option<Point2<f64>> {
        let (_, rot) = self.parts(side);
        let ray = rot * Vector3::new(xn.x, xn.y, 1.0);
        if !(ray.z > 0.0) {
            return None;
        }
        let k = self.camera();
        Some(Point2::new(
            k.fx_px * ray.x / ray.z + k.cx_px,
            k.fy_px * ray.y / ray.z + k.cy_px,
        ))
    }

    /// Source (distorted) pixel of a rectified pixel: the inverse of
    /// [`Rectification::rectify_pixel`]. `None` when the ray turns behind the source camera.
    pub fn source_pixel(&self, side: Side, uv_rect_px: &Point2<f64>) -> Option<Point2<f64>> {
        let (cam, rot) = self.parts(side);
        let k = self.camera();
        let ray_rect = Vector3::new(
            (uv_rect_px.x - k.cx_px) / k.fx_px,
            (uv_rect_px.y - k.cy_px) / k.fy_px,
            1.0,
        );
        let ray = rot.inverse() * ray_rect;
        if !(ray.z > 0.0) {
            return None;
        }
        Some(cam.pixel_from_normalized(&Vector2::new(ray.x / ray.z, ray.y / ray.z)))
    }

    /// The per-pixel source map of one side (OpenCV `initUndistortRectifyMap`).
    pub fn map(&self, side: Side) -> RectificationMap {
        let size = self.camera().image_size;
        let n = size.width_px as usize * size.height_px as usize;
        let mut map_x_px = Vec::with_capacity(n);
        let mut map_y_px = Vec::with_capacity(n);
        for v in 0..size.height_px {
            for u in 0..size.width_px {
                match self.source_pixel(side, &Point2::new(u as f64, v as f64)) {
                    Some(p) => {
                        map_x_px.push(p.x as f32);
                        map_y_px.push(p.y as f32);
                    }
                    None => {
                        map_x_px.push(f32::NAN);
                        map_y_px.push(f32::NAN);
                    }
                }
            }
        }
        RectificationMap {
            size,
            map_x_px,
            map_y_px,
        }
    }

    /// OpenCV's 3x4 projection matrices `P1 = K [I | 0]` and `P2 = K [I | t]` of the rectified
    /// cameras, `t` the rectified translation (metres), so `P2[0][3] = fx * t_x`.
    pub fn projection_matrices(&self) -> (Matrix3x4<f64>, Matrix3x4<f64>) {
        let k = self.camera().k_matrix();
        let t = self.rectified.right_from_left.translation.vector;
        let mut p1 = Matrix3x4::zeros();
        p1.fixed_view_mut::<3, 3>(0, 0).copy_from(&k);
        let mut p2 = p1;
        p2.set_column(3, &(k * t));
        (p1, p2)
    }

    /// OpenCV's disparity-to-depth matrix `Q` for a horizontal rig: `[X Y Z W]^T = Q [u v d 1]^T`
    /// with `d = u_left - u_right` in rectified pixels, giving the point in the left rectified
    /// frame.
    pub fn q_matrix(&self) -> Matrix4<f64> {
        let k = self.camera();
        let tx = self.rectified.right_from_left.translation.vector.x;
        Matrix4::new(
            1.0,
            0.0,
            0.0,
            -k.cx_px,
            0.0,
            1.0,
            0.0,
            -k.cy_px,
            0.0,
            0.0,
            0.0,
            k.fx_px,
            0.0,
            0.0,
            -1.0 / tx,
            0.0,
        )
    }

    /// `left_rect_from_left` as a 3x3 matrix (OpenCV `R1`).
    pub fn r1(&self) -> Matrix3<f64> {
        self.left_rect_from_left.into_inner()
    }

    /// `right_rect_from_right` as a 3x3 matrix (OpenCV `R2`).
    pub fn r2(&self) -> Matrix3<f64> {
        self.right_rect_from_right.into_inner()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    fn imperfect_converging_rig() -> StereoRig {
        crate::geometry::test_rigs::imperfect_converging_rig(0.01)
    }

    #[test]
    fn rectified_correspondences_share_rows() {
        let rig = imperfect_converging_rig();
        let rect = Rectification::new(&rig).unwrap();
        assert!(!rect.vertical);
        let t = rect.rectified.right_from_left.translation.vector;
        assert!(
            t.y.abs() < 1e-12 && t.z.abs() < 1e-12 && (t.norm() - rig.baseline_m()).abs() < 1e-12
        );
        for p_in_left in [
            Point3::new(0.05, 0.02, 0.6),
            Point3::new(-0.1, -0.08, 0.9),
            Point3::new(0.2, 0.1, 1.8),
        ] {
            let ul = rig.left.project(&p_in_left).unwrap();
            let ur = rig
                .right
                .project(&(rig.right_from_left * p_in_left))
                .unwrap();
            let rl = rect.rectify_pixel(Side::Left, &ul).unwrap();
            let rr = rect.rectify_pixel(Side::Right, &ur).unwrap();
            assert!((rl.y - rr.y).abs() < 1e-9, "rows {} vs {}", rl.y, rr.y);
            assert!(rl.x > rr.x, "positive disparity");
            // Q reprojects the disparity to the point in the left rectified frame.
            let d = rl.x - rr.x;
            let x = rect.q_matrix() * nalgebra::Vector4::new(rl.x, rl.y, d, 1.0);
            let p_rect = Point3::new(x.x / x.w, x.y / x.w, x.z / x.w);
            let expected = rect.left_rect_from_left * p_in_left;
            assert!((p_rect - expected).norm() < 1e-9);
        }
    }

    #[test]
    fn map_inverts_rectify_pixel() {
        let rig = imperfect_converging_rig();
        let rect = Rectification::new(&rig).unwrap();
        let map = rect.map(Side::Right);
        let w = map.size.width_px as usize;
        for (u, v) in [(0usize, 0usize), (640, 360), (1279, 719), (100, 600)] {
            let i = v * w + u;
            let src = Point2::new(map.map_x_px[i] as f64, map.map_y_px[i] as f64);
            let back = rect.rectify_pixel(Side::Right, &src).unwrap();
            // f32 storage of the map limits this to about 1e-4 px.
            assert!((back - Point2::new(u as f64, v as f64)).norm() < 1e-3);
        }
    }
}
