//! The pinhole camera with Brown-Conrady distortion.
//!
//! Frames and pixels: the camera's optical frame is x right, y down, z forward. Image coordinates
//! are x right, y down, with the centre of the top-left pixel at `(0, 0)` (OpenCV's convention), so
//! a `W x H` image spans `[-0.5, W - 0.5] x [-0.5, H - 0.5]`.
//!
//! Projection of `p_in_camera = (X, Y, Z)`, `Z > 0`:
//! `x = X/Z, y = Y/Z`, `(x_d, y_d) = distort(x, y)`, `u = fx x_d + cx`, `v = fy y_d + cy`.

use nalgebra::{Matrix2x3, Matrix3, Point2, Point3, Unit, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use super::distortion::{Distortion, UndistortConfig};

/// Image size in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ImageSize {
    pub width_px: u32,
    pub height_px: u32,
}

impl ImageSize {
    pub fn new(width_px: u32, height_px: u32) -> Self {
        Self {
            width_px,
            height_px,
        }
    }

    /// Whether a pixel position lies on the image (see the module's pixel convention).
    pub fn contains(&self, uv_px: &Point2<f64>) -> bool {
        uv_px.x >= -0.5
            && uv_px.y >= -0.5
            && uv_px.x <= self.width_px as f64 - 0.5
            && uv_px.y <= self.height_px as f64 - 0.5
    }
}

impl std::fmt::Display for ImageSize {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}x{}", self.width_px, self.height_px)
    }
}

/// Why camera parameters were refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CameraError {
    #[error("`{field}` must be a positive focal length in pixels, found {value}")]
    NonPositiveFocal { field: &'static str, value: f64 },
    #[error("`{field}` is not finite ({value})")]
    NonFinite { field: &'static str, value: f64 },
    #[error("image size must be at least 1x1 pixels, found {0}")]
    EmptyImage(ImageSize),
    #[error("camera matrix has skew {skew} (K[0][1]); only zero skew is supported")]
    Skew { skew: f64 },
    #[error("camera matrix bottom row must be [0, 0, 1], found {0:?}")]
    BadBottomRow([f64; 3]),
}

/// A calibrated pinhole camera with lens distortion. Construct with [`PinholeCamera::new`], which
/// checks the parameters; fields are public to read.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PinholeCamera {
    pub fx_px: f64,
    pub fy_px: f64,
    pub cx_px: f64,
    pub cy_px: f64,
    pub distortion: Distortion,
    pub image_size: ImageSize,
}

impl PinholeCamera {
    /// A camera from its intrinsics. Refuses non-positive or non-finite focal lengths, non-finite
    /// principal points or coefficients and an empty image.
    pub fn new(
        fx_px: f64,
        fy_px: f64,
        cx_px: f64,
        cy_px: f64,
        distortion: Distortion,
        image_size: ImageSize,
    ) -> Result<Self, CameraError> {
        for (field, value) in [
            ("fx_px", fx_px),
            ("fy_px", fy_px),
            ("cx_px", cx_px),
            ("cy_px", cy_px),
        ] {
            if !value.is_finite() {
                return Err(CameraError::NonFinite { field, value });
            }
        }
        for (field, value) in [("fx_px", fx_px), ("fy_px", fy_px)] {
            if value <= 0.0 {
                return Err(CameraError::NonPositiveFocal { field, value });
            }
        }
        for (field, value) in [
            ("k1", distortion.k1),
            ("k2", distortion.k2),
            ("p1", distortion.p1),
            ("p2", distortion.p2),
            ("k3", distortion.k3),
            ("k4", distortion.k4),
            ("k5", distortion.k5),
            ("k6", distortion.k6),
        ] {
            if !value.is_finite() {
                return Err(CameraError::NonFinite { field, value });
            }
        }
        if image_size.width_px == 0 || image_size.height_px == 0 {
            return Err(CameraError::EmptyImage(image_size));
        }
        Ok(Self {
            fx_px,
            fy_px,
            cx_px,
            cy_px,
            distortion,
            image_size,
        })
    }

    /// A camera from a 3x3 camera matrix `K = [fx 0 cx; 0 fy cy; 0 0 1]`.
    pub fn from_k(
        k: &Matrix3<f64>,
        distortion: Distortion,
        image_size: ImageSize,
    ) -> Result<Self, CameraError> {
        let bottom = [k[(2, 0)], k[(2, 1)], k[(2, 2)]];
        if (bottom[0]).abs() > 1e-12 || (bottom[1]).abs() > 1e-12 || (bottom[2] - 1.0).abs() > 1e-12
        {
            return Err(CameraError::BadBottomRow(bottom));
        }
        let skew = k[(0, 1)];
        if !skew.is_finite() || skew.abs() > 1e-9 * k[(0, 0)].abs().max(1.0) || k[(1, 0)] != 0.0 {
            return Err(CameraError::Skew { skew });
        }
        Self::new(
            k[(0, 0)],
            k[(1, 1)],
            k[(0, 2)],
            k[(1, 2)],
            distortion,
            image_size,
        )
    }

    /// An ideal camera (no distortion) with square pixels and the principal point at the image
    /// centre, for a horizontal field of view in degrees.
    pub fn ideal_from_fov(
        horizontal_fov_deg: f64,
        image_size: ImageSize,
    ) -> Result<Self, CameraError> {
        let f = 0.5 * image_size.width_px as f64 / (0.5 * horizontal_fov_deg.to_radians()).tan();
        Self::new(
            f,
            f,
            0.5 * (image_size.width_px as f64 - 1.0),
            0.5 * (image_size.height_px as f64 - 1.0),
            Distortion::NONE,
            image_size,
        )
    }

    /// The camera matrix `K`.
    pub fn k_matrix(&self) -> Matrix3<f64> {
        Matrix3::new(
            self.fx_px, 0.0, self.cx_px, 0.0, self.fy_px, self.cy_px, 0.0, 0.0, 1.0,
        )
    }

    /// The inverse camera matrix `K^-1`.
    pub fn k_inverse(&self) -> Matrix3<f64> {
        Matrix3::new(
            1.0 / self.fx_px,
            0.0,
            -self.cx_px / self.fx_px,
            0.0,
            1.0 / self.fy_px,
            -self.cy_px / self.fy_px,
            0.0,
            0.0,
            1.0,
        )
    }

    /// Pixel of a normalised, undistorted point `(X/Z, Y/Z)`: applies distortion then `K`.
    pub fn pixel_from_normalized(&self, xn: &Vector2<f64>) -> Point2<f64> {
        let xd = self.distortion.distort(xn);
        Point2::new(
            self.fx_px * xd.x + self.cx_px,
            self.fy_px * xd.y + self.cy_px,
        )
    }

    /// Normalised undistorted point of a pixel: `K^-1` then iterative undistortion. `None` when the
    /// undistortion does not converge (see [`Distortion::undistort`]).
    pub fn normalized_from_pixel(&self, uv_px: &Point2<f64>) -> Option<Vector2<f64>> {
        let xd = Vector2::new(
            (uv_px.x - self.cx_px) / self.fx_px,
            (uv_px.y - self.cy_px) / self.fy_px,
        );
        self.distortion.undistort(&xd, &UndistortConfig::default())
    }

    /// The pixel an ideal (distortion-free) camera with the same `K` would have seen:
    /// `K * undistort(K^-1 uv)`. This is the space the fundamental matrix lives in.
    pub fn undistort_pixel(&self, uv_px: &Point2<f64>) -> Option<Point2<f64>> {
        Some(self.ideal_pixel_from_normalized(&self.normalized_from_pixel(uv_px)?))
    }

    /// `K * xn`: the ideal camera's pixel of a normalised undistorted point (the second half
    /// of [`PinholeCamera::undistort_pixel`], for a caller that has `xn` already).
    pub fn ideal_pixel_from_normalized(&self, xn: &Vector2<f64>) -> Point2<f64> {
        Point2::new(
            self.fx_px * xn.x + self.cx_px,
            self.fy_px * xn.y + self.cy_px,
        )
    }

    /// Adds the lens distortion to an ideal pixel: inverse of [`PinholeCamera::undistort_pixel`].
    pub fn distort_pixel(&self, uv_ideal_px: &Point2<f64>) -> Point2<f64> {
        let xn = Vector2::new(
            (uv_ideal_px.x - self.cx_px) / self.fx_px,
            (uv_ideal_px.y - self.cy_px) / self.fy_px,
        );
        self.pixel_from_normalized(&xn)
    }

    /// Projects a point in this camera's optical frame to a (distorted) pixel. `None` for points
    /// on or behind the image plane (`Z <= 0`).
    pub fn project(&self, p_in_camera: &Point3<f64>) -> Option<Point2<f64>> {
        if !(p_in_camera.z > 0.0) {
            return None;
        }
        let xn = Vector2::new(p_in_camera.x / p_in_camera.z, p_in_camera.y / p_in_camera.z);
        Some(self.pixel_from_normalized(&xn))
    }

    /// The box `[x_min, y_min, x_max, y_max]` (pixel coordinates) of the projections of
    /// `points_in_camera`; `None` when a point does not project ([`PinholeCamera::project`]).
    pub fn projected_box(
        &self,
        points_in_camera: impl IntoIterator<Item = Point3<f64>>,
    ) -> Option<[f64; 4]> {
        let mut b = [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ];
        for p in points_in_camera {
            let uv = self.project(&p)?;
            b = [
                b[0].min(uv.x),
                b[1].min(uv.y),
                b[2].max(uv.x),
                b[3].max(uv.y),
            ];
        }
        Some(b)
    }

    /// Projects a point and returns the 2x3 Jacobian `d uv_px / d p_in_camera` (px per metre),
    /// distortion included.
    pub fn project_with_jacobian(
        &self,
        p_in_camera: &Point3<f64>,
    ) -> Option<(Point2<f64>, Matrix2x3<f64>)> {
        let (x, y, z) = (p_in_camera.x, p_in_camera.y, p_in_camera.z);
        if !(z > 0.0) {
            return None;
        }
        let xn = Vector2::new(x / z, y / z);
        let (xd, j_dist) = self.distortion.distort_with_jacobian(&xn);
        // d xn / d p
        let j_norm = Matrix2x3::new(1.0 / z, 0.0, -x / (z * z), 0.0, 1.0 / z, -y / (z * z));
        let j_k = nalgebra::Matrix2::new(self.fx_px, 0.0, 0.0, self.fy_px);
        let uv = Point2::new(
            self.fx_px * xd.x + self.cx_px,
            self.fy_px * xd.y + self.cy_px,
        );
        Some((uv, j_k * j_dist * j_norm))
    }

    /// The unit ray, in this camera's optical frame, through a (distorted) pixel. `None` when
    /// undistortion does not converge.
    pub fn pixel_ray(&self, uv_px: &Point2<f64>) -> Option<Unit<Vector3<f64>>> {
        let xn = self.normalized_from_pixel(uv_px)?;
        Some(Unit::new_normalize(Vector3::new(xn.x, xn.y, 1.0)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// OpenCV's shipped calibration of its left chessboard camera (left_intrinsics.yml).
    pub(crate) fn opencv_left_camera() -> PinholeCamera {
        PinholeCamera::new(
            535.9157,
            535.9157,
            342.2832,
            235.5708,
            Distortion::from_opencv(&[-0.26637, -0.038589, 0.0017832, -0.00028122, 0.23839])
                .unwrap(),
            ImageSize::new(640, 480),
        )
        .unwrap()
    }

    #[test]
    fn refuses_bad_intrinsics() {
        let size = ImageSize::new(640, 480);
        assert!(matches!(
            PinholeCamera::new(-500.0, 500.0, 320.0, 240.0, Distortion::NONE, size),
            Err(CameraError::NonPositiveFocal { field: "fx_px", .. })
        ));
        assert!(matches!(
            PinholeCamera::new(500.0, 500.0, f64::NAN, 240.0, Distortion::NONE, size),
            Err(CameraError::NonFinite { field: "cx_px", .. })
        ));
        assert!(matches!(
            PinholeCamera::new(
                500.0,
                500.0,
                320.0,
                240.0,
                Distortion::NONE,
                ImageSize::new(0, 480)
            ),
            Err(CameraError::EmptyImage(_))
        ));
        let mut k = Matrix3::new(500.0, 3.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0);
        assert!(matches!(
            PinholeCamera::from_k(&k, Distortion::NONE, size),
            Err(CameraError::Skew { .. })
        ));
        k[(0, 1)] = 0.0;
        k[(2, 2)] = 2.0;
        assert!(matches!(
            PinholeCamera::from_k(&k, Distortion::NONE, size),
            Err(CameraError::BadBottomRow(_))
        ));
    }

    #[test]
    fn projection_jacobian_matches_finite_differences() {
        let cam = opencv_left_camera();
        let p = Point3::new(0.12, -0.08, 0.6);
        let (_, j) = cam.project_with_jacobian(&p).unwrap();
        let h = 1e-7;
        for c in 0..3 {
            let mut dp = Vector3::zeros();
            dp[c] = h;
            let numeric =
                (cam.project(&(p + dp)).unwrap() - cam.project(&(p - dp)).unwrap()) / (2.0 * h);
            assert!((numeric - j.column(c)).norm() < 1e-4, "column {c}");
        }
    }

    #[test]
    fn points_behind_are_not_projected() {
        let cam = opencv_left_camera();
        assert!(cam.project(&Point3::new(0.0, 0.0, -1.0)).is_none());
        assert!(cam.project(&Point3::new(0.0, 0.0, 0.0)).is_none());
    }

    /// The box of projected points is that of their pixels, and no box when one is behind.
    #[test]
    fn projected_box_bounds_the_projections() {
        let cam = opencv_left_camera();
        let points = [
            Point3::new(-0.1, 0.05, 1.0),
            Point3::new(0.2, -0.1, 2.0),
            Point3::new(0.0, 0.2, 0.5),
        ];
        let uv: Vec<Point2<f64>> = points.iter().map(|p| cam.project(p).unwrap()).collect();
        let b = cam.projected_box(points).unwrap();
        let fold = |f: fn(f64, f64) -> f64, c: fn(&Point2<f64>) -> f64| {
            uv.iter().map(c).reduce(f).unwrap()
        };
        assert_eq!(b[0], fold(f64::min, |p| p.x));
        assert_eq!(b[1], fold(f64::min, |p| p.y));
        assert_eq!(b[2], fold(f64::max, |p| p.x));
        assert_eq!(b[3], fold(f64::max, |p| p.y));
        assert!(cam
            .projected_box([points[0], Point3::new(0.0, 0.0, -1.0)])
            .is_none());
    }

    proptest! {
        /// Every pixel of the image maps to a ray whose projection is that pixel again.
        #[test]
        fn pixel_ray_then_project_round_trips(u in -0.5f64..639.5, v in -0.5f64..479.5) {
            let cam = opencv_left_camera();
            let uv = Point2::new(u, v);
            let ray = cam.pixel_ray(&uv);
            prop_assert!(ray.is_some());
            let ray = ray.unwrap_or(Vector3::z_axis());
            let back = cam.project(&Point3::from(ray.into_inner() * 0.7));
            prop_assert!(back.is_some());
            prop_assert!((back.unwrap_or(uv) - uv).norm() < 1e-8);
        }
    }
}
