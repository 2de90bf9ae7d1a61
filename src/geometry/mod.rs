//! Layer 1: geometry. Cameras, distortion, stereo rigs, epipolar geometry, rectification,
//! triangulation, rigid transforms and calibration from planar targets. Pure math on nalgebra: no I/O, no images, no robot.

pub mod calibration;
pub mod camera;
pub mod distortion;
pub mod epipolar;
pub mod fit;
pub mod outline;
pub mod ransac;
pub mod rectify;
pub mod rig;
#[cfg(test)]
pub(crate) mod test_rigs;
pub mod transform;
pub mod triangulate;

pub use camera::{CameraError, ImageSize, PinholeCamera};
pub use distortion::{Distortion, DistortionError, UndistortConfig};
pub use rectify::{Rectification, RectificationMap, Side};
pub use rig::{RigError, StereoRig};
pub use triangulate::{
    triangulate_in_left, Method, Rejection, TriangulatedPoint, TriangulationConfig,
};
