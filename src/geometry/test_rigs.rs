//! Rigs shared by the unit tests of the geometry layer.

use nalgebra::{Isometry3, Translation3};

use super::camera::{ImageSize, PinholeCamera};
use super::distortion::Distortion;
use super::rig::StereoRig;
use super::transform::rotation_from_rpy;

/// A 1280x720 rig as real ones are: two slightly different distorted cameras, the right one
/// 0.1 m to the right, `dy_m` off the baseline and 2 mm back, toed in 6 degrees with 0.5 and
/// 0.3 degree mounting errors about the other axes.
pub(crate) fn imperfect_converging_rig(dy_m: f64) -> StereoRig {
    let size = ImageSize::new(1280, 720);
    let left = PinholeCamera::new(
        910.0,
        905.0,
        652.0,
        355.0,
        Distortion::from_opencv(&[-0.12, 0.05, 0.0008, -0.0004, 0.0]).unwrap(),
        size,
    )
    .unwrap();
    let right = PinholeCamera::new(
        915.0,
        912.0,
        630.0,
        366.0,
        Distortion::from_opencv(&[-0.10, 0.03, -0.0005, 0.0003, 0.0]).unwrap(),
        size,
    )
    .unwrap();
    let left_from_right = Isometry3::from_parts(
        Translation3::new(0.1, dy_m, -0.002),
        rotation_from_rpy(0.5f64.to_radians(), -6f64.to_radians(), 0.3f64.to_radians()),
    );
    StereoRig::new(left, right, left_from_right.inverse()).unwrap()
}

/// A 1280x720 rig whose right camera has OpenCV's rational (k4-k6) distortion, 0.12 m baseline,
/// slightly turned: the calibration-file round trips use it to exercise every coefficient.
pub(crate) fn rational_distortion_rig() -> StereoRig {
    let size = ImageSize::new(1280, 720);
    let left = PinholeCamera::new(
        910.0,
        905.5,
        652.25,
        355.0,
        Distortion::from_opencv(&[-0.12, 0.05, 0.0008, -0.0004, 0.01]).unwrap(),
        size,
    )
    .unwrap();
    let right = PinholeCamera::new(
        915.0,
        912.0,
        630.0,
        366.0,
        Distortion::from_opencv(&[0.1, -0.02, 0.0, 0.0, 0.0, 0.3, 0.01, -0.002]).unwrap(),
        size,
    )
    .unwrap();
    let left_from_right = Isometry3::from_parts(
        Translation3::new(0.12, 0.004, -0.002),
        rotation_from_rpy(0.01, -0.1, 0.004),
    );
    StereoRig::new(left, right, left_from_right.inverse()).unwrap()
}
