//! The stereo rig: two calibrated cameras and the rigid transform between them.
//!
//! The one extrinsics convention of the project is `right_from_left`: it maps a point in the left
//! camera's optical frame to the right camera's, `p_in_right = right_from_left * p_in_left`. It is
//! exactly OpenCV's `(R, T)` from `stereoCalibrate`/`stereoRectify` (`p2 = R p1 + T`). For a usual
//! side-by-side rig the right camera sits at `+x` of the left one, so `T` is about `(-b, 0, 0)`.

use nalgebra::{Isometry3, Matrix3, Point3, Vector3};
use serde::{Deserialize, Serialize};

use super::camera::{ImageSize, PinholeCamera};
use super::transform::skew;

/// Why a rig was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RigError {
    #[error("the baseline is {baseline_m} m: the two cameras must be at different places")]
    NoBaseline { baseline_m: f64 },
    #[error("right_from_left is not finite")]
    NonFinite,
    #[error("left and right images differ in size: left {left}, right {right}")]
    SizeMismatch { left: ImageSize, right: ImageSize },
}

/// A calibrated stereo rig (see the module doc for the extrinsics convention).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StereoRig {
    pub left: PinholeCamera,
    pub right: PinholeCamera,
    /// `p_in_right = right_from_left * p_in_left`.
    pub right_from_left: Isometry3<f64>,
}

/// Smallest baseline accepted, in metres (a tenth of a millimetre).
pub const MIN_BASELINE_M: f64 = 1e-4;

impl StereoRig {
    /// A rig from two cameras and `right_from_left`. Both images must have the same size (what
    /// every stereo matcher and rectifier assumes); the baseline must be at least
    /// [`MIN_BASELINE_M`].
    pub fn new(
        left: PinholeCamera,
        right: PinholeCamera,
        right_from_left: Isometry3<f64>,
    ) -> Result<Self, RigError> {
        let t = right_from_left.translation.vector;
        let q = right_from_left.rotation.coords;
        if !(t.iter().all(|v| v.is_finite())
            && q.iter().all(|v| v.is_finite())
            && t.norm().is_finite())
        {
            return Err(RigError::NonFinite);
        }
        if t.norm() < MIN_BASELINE_M {
            return Err(RigError::NoBaseline {
                baseline_m: t.norm(),
            });
        }
        if left.image_size != right.image_size {
            return Err(RigError::SizeMismatch {
                left: left.image_size,
                right: right.image_size,
            });
        }
        Ok(Self {
            left,
            right,
            right_from_left,
        })
    }

    /// `p_in_left = left_from_right * p_in_right`.
    pub fn left_from_right(&self) -> Isometry3<f64> {
        self.right_from_left.inverse()
    }

    /// Distance between the two optical centres, in metres.
    pub fn baseline_m(&self) -> f64 {
        self.right_from_left.translation.vector.norm()
    }

    /// The right camera's optical centre in the left frame: `-R^T T`.
    pub fn right_center_in_left(&self) -> Point3<f64> {
        self.left_from_right() * Point3::origin()
    }

    /// Angle between the two optical axes, in degrees (0 for a parallel rig). Unsigned: use
    /// [`StereoRig::axes_converge`] for the direction.
    pub fn convergence_deg(&self) -> f64 {
        let right_axis_in_left = self.left_from_right().rotation * Vector3::z();
        right_axis_in_left.z.clamp(-1.0, 1.0).acos().to_degrees()
    }

    /// Whether the optical axes turn towards each other (toe-in): the right axis, seen in the left
    /// frame, points towards the left camera's side of the baseline.
    pub fn axes_converge(&self) -> bool {
        let baseline_in_left = self.right_center_in_left().coords;
        let right_axis_in_left = self.left_from_right().rotation * Vector3::z();
        // Toe-in: the right axis has a component back towards the left camera.
        right_axis_in_left.dot(&baseline_in_left) < 0.0
    }

    /// The image size shared by both cameras.
    pub fn image_size(&self) -> ImageSize {
        self.left.image_size
    }

    /// Essential matrix `E = [T]x R`, with `x_right^T E x_left = 0` for normalised homogeneous
    /// points `(X/Z, Y/Z, 1)` of the same 3D point in the two cameras.
    pub fn essential(&self) -> Matrix3<f64> {
        let r = self
            .right_from_left
            .rotation
            .to_rotation_matrix()
            .into_inner();
        skew(&self.right_from_left.translation.vector) * r
    }

    /// Fundamental matrix `F = K_r^-T E K_l^-1`, with `u_right^T F u_left = 0` for homogeneous
    /// *undistorted* pixels (see [`PinholeCamera::undistort_pixel`]). Scaled to unit Frobenius norm.
    pub fn fundamental(&self) -> Matrix3<f64> {
        let f = self.right.k_inverse().transpose() * self.essential() * self.left.k_inverse();
        let n = f.norm();
        if n > 0.0 {
            f / n
        } else {
            f
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::distortion::Distortion;
    use crate::geometry::transform::rotation_from_rpy;
    use nalgebra::{Translation3, Vector2};

    fn camera() -> PinholeCamera {
        PinholeCamera::new(
            800.0,
            800.0,
            640.0,
            360.0,
            Distortion::NONE,
            ImageSize::new(1280, 720),
        )
        .unwrap()
    }

    /// A rig whose cameras turn 5 degrees each towards each other, 0.12 m apart.
    fn converging_rig() -> StereoRig {
        let toe = 5f64.to_radians();
        // Right camera at +0.12 m x in the left frame, yawed (about the optical y axis) by -2 toe.
        let left_from_right = Isometry3::from_parts(
            Translation3::new(0.12, 0.0, 0.0),
            rotation_from_rpy(0.0, -2.0 * toe, 0.0),
        );
        StereoRig::new(camera(), camera(), left_from_right.inverse()).unwrap()
    }

    #[test]
    fn convergence_and_baseline() {
        let rig = converging_rig();
        assert!((rig.baseline_m() - 0.12).abs() < 1e-12);
        assert!((rig.convergence_deg() - 10.0).abs() < 1e-9);
        assert!(rig.axes_converge());
        let diverging = StereoRig::new(camera(), camera(), rig.right_from_left.inverse()).unwrap();
        assert!(!StereoRig {
            right_from_left: Isometry3::from_parts(
                Translation3::new(-0.12, 0.0, 0.0),
                diverging.right_from_left.rotation
            ),
            ..diverging
        }
        .axes_converge());
    }

    #[test]
    fn essential_and_fundamental_vanish_on_correspondences() {
        let rig = converging_rig();
        let e = rig.essential();
        let f = rig.fundamental();
        for p_in_left in [
            Point3::new(0.1, -0.05, 0.7),
            Point3::new(-0.2, 0.1, 1.5),
            Point3::new(0.0, 0.0, 0.4),
        ] {
            let p_in_right = rig.right_from_left * p_in_left;
            let xl = Vector3::new(p_in_left.x / p_in_left.z, p_in_left.y / p_in_left.z, 1.0);
            let xr = Vector3::new(
                p_in_right.x / p_in_right.z,
                p_in_right.y / p_in_right.z,
                1.0,
            );
            assert!((xr.transpose() * e * xl)[0].abs() < 1e-12);
            let ul = rig.left.pixel_from_normalized(&Vector2::new(xl.x, xl.y));
            let ur = rig.right.pixel_from_normalized(&Vector2::new(xr.x, xr.y));
            let r =
                (Vector3::new(ur.x, ur.y, 1.0).transpose() * f * Vector3::new(ul.x, ul.y, 1.0))[0];
            assert!(r.abs() < 1e-12);
        }
    }

    #[test]
    fn refuses_zero_baseline_and_size_mismatch() {
        assert!(matches!(
            StereoRig::new(camera(), camera(), Isometry3::identity()),
            Err(RigError::NoBaseline { .. })
        ));
        let small = PinholeCamera::new(
            800.0,
            800.0,
            320.0,
            240.0,
            Distortion::NONE,
            ImageSize::new(640, 480),
        )
        .unwrap();
        let t = Isometry3::translation(-0.1, 0.0, 0.0);
        assert!(matches!(
            StereoRig::new(camera(), small, t),
            Err(RigError::SizeMismatch { .. })
        ));
    }
}
