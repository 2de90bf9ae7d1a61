//! The project's own rig file (TOML), the format everything in the project writes.
//!
//! ```toml
//! format = "stereograsp-rig"
//! version = 1
//! image_size_px = [1280, 720]
//!
//! [left]
//! fx_px = 910.0
//! fy_px = 910.0
//! cx_px = 639.5
//! cy_px = 359.5
//! distortion = [k1, k2, p1, p2, k3]   # OpenCV order: 4, 5 or 8 entries
//!
//! [right]
//! # ... likewise
//!
//! # p_in_right = right_from_left * p_in_left: OpenCV's (R, T).
//! [right_from_left]
//! translation_m = [-0.12, 0.0, 0.0]
//! quaternion_xyzw = [0.0, 0.0, 0.0, 1.0]
//! ```

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{read_text, write_text, CalibError};
use crate::geometry::transform::{isometry_from_translation_quaternion, quaternion_xyzw};
use crate::geometry::{Distortion, ImageSize, PinholeCamera, StereoRig};

/// The value of the `format` key.
pub const FORMAT_NAME: &str = "stereograsp-rig";
/// The version this code reads and writes.
pub const FORMAT_VERSION: u32 = 1;

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RigFile {
    format: String,
    version: u32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    description: Option<String>,
    image_size_px: Vec<u32>,
    left: CameraTable,
    right: CameraTable,
    right_from_left: TransformTable,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraTable {
    fx_px: f64,
    fy_px: f64,
    cx_px: f64,
    cy_px: f64,
    distortion: Vec<f64>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct TransformTable {
    // Vec, not arrays: serde's fixed-size arrays silently drop extra TOML entries.
    translation_m: Vec<f64>,
    quaternion_xyzw: Vec<f64>,
}

/// Whether a text looks like the project's rig file (used to detect the format).
pub fn looks_like(text: &str) -> bool {
    text.lines()
        .any(|l| l.trim_start().starts_with("format") && l.contains(FORMAT_NAME))
}

/// Parses the project's rig file; `path` is only used in error messages.
pub fn parse(text: &str, path: &Path) -> Result<StereoRig, CalibError> {
    let file: RigFile = toml::from_str(text).map_err(|e| CalibError::Syntax {
        path: path.to_path_buf(),
        format: "stereograsp rig TOML",
        message: e.to_string(),
    })?;
    if file.format != FORMAT_NAME {
        return Err(CalibError::field(
            path,
            "format",
            format!("expected \"{FORMAT_NAME}\", found \"{}\"", file.format),
        ));
    }
    if file.version != FORMAT_VERSION {
        return Err(CalibError::field(
            path,
            "version",
            format!(
                "this build reads version {FORMAT_VERSION}, found {}",
                file.version
            ),
        ));
    }
    let size = match file.image_size_px[..] {
        [w, h] => ImageSize::new(w, h),
        _ => {
            return Err(CalibError::field(
                path,
                "image_size_px",
                format!(
                    "expected [width, height], found {} entries",
                    file.image_size_px.len()
                ),
            ))
        }
    };
    let translation_m: [f64; 3] = file
        .right_from_left
        .translation_m
        .as_slice()
        .try_into()
        .map_err(|_| {
            CalibError::field(
                path,
                "right_from_left.translation_m",
                format!(
                    "expected [x, y, z], found {} entries",
                    file.right_from_left.translation_m.len()
                ),
            )
        })?;
    let quaternion: [f64; 4] = file
        .right_from_left
        .quaternion_xyzw
        .as_slice()
        .try_into()
        .map_err(|_| {
            CalibError::field(
                path,
                "right_from_left.quaternion_xyzw",
                format!(
                    "expected [x, y, z, w], found {} entries",
                    file.right_from_left.quaternion_xyzw.len()
                ),
            )
        })?;
    let camera = |name: &str, c: &CameraTable| -> Result<PinholeCamera, CalibError> {
        let distortion = Distortion::from_opencv(&c.distortion)
            .map_err(|e| CalibError::field(path, format!("{name}.distortion"), e))?;
        PinholeCamera::new(c.fx_px, c.fy_px, c.cx_px, c.cy_px, distortion, size)
            .map_err(|e| CalibError::field(path, name.to_string(), e))
    };
    let left = camera("left", &file.left)?;
    let right = camera("right", &file.right)?;
    let right_from_left = isometry_from_translation_quaternion(translation_m, quaternion)
        .map_err(|e| CalibError::field(path, "right_from_left", e))?;
    StereoRig::new(left, right, right_from_left)
        .map_err(|e| CalibError::field(path, "right_from_left", e))
}

/// Reads the project's rig file.
pub fn read(path: &Path) -> Result<StereoRig, CalibError> {
    parse(&read_text(path)?, path)
}

/// The project's rig file as text.
pub fn to_string(rig: &StereoRig, description: Option<&str>) -> String {
    let camera = |c: &PinholeCamera| CameraTable {
        fx_px: c.fx_px,
        fy_px: c.fy_px,
        cx_px: c.cx_px,
        cy_px: c.cy_px,
        distortion: c.distortion.to_opencv(),
    };
    let t = rig.right_from_left.translation.vector;
    let file = RigFile {
        format: FORMAT_NAME.to_string(),
        version: FORMAT_VERSION,
        description: description.map(str::to_string),
        image_size_px: vec![rig.image_size().width_px, rig.image_size().height_px],
        left: camera(&rig.left),
        right: camera(&rig.right),
        right_from_left: TransformTable {
            translation_m: vec![t.x, t.y, t.z],
            quaternion_xyzw: quaternion_xyzw(&rig.right_from_left.rotation).to_vec(),
        },
    };
    let body = toml::to_string(&file).unwrap_or_else(|e| format!("# serialisation failed: {e}\n"));
    format!(
        "# stereograsp stereo rig. Pixels: x right, y down, centre of the top-left pixel at (0, 0).\n\
         # right_from_left maps points in the left camera frame into the right camera frame\n\
         # (p_in_right = right_from_left * p_in_left), as OpenCV's R, T.\n{body}"
    )
}

/// Writes the project's rig file.
pub fn write(rig: &StereoRig, path: &Path, description: Option<&str>) -> Result<(), CalibError> {
    write_text(path, &to_string(rig, description))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rig() -> StereoRig {
        crate::geometry::test_rigs::rational_distortion_rig()
    }

    #[test]
    fn round_trip_is_exact() {
        let rig = rig();
        let text = to_string(&rig, Some("test rig"));
        assert!(looks_like(&text));
        let back = parse(&text, Path::new("rig.toml")).unwrap();
        assert_eq!(back.left, rig.left);
        assert_eq!(back.right, rig.right);
        assert!(
            (back.right_from_left.to_homogeneous() - rig.right_from_left.to_homogeneous()).norm()
                < 1e-15
        );
    }

    /// Regression: fixed-size arrays let `toml` drop a fifth quaternion entry silently, which
    /// shifted the rotation instead of failing.
    #[test]
    fn errors_name_the_file_and_field() {
        let text = to_string(&rig(), None).replace("fx_px = 910.0", "fx_px = -910.0");
        let e = parse(&text, Path::new("calib/bad rig.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("calib/bad rig.toml") && e.contains("left") && e.contains("fx_px"),
            "{e}"
        );
        let text =
            to_string(&rig(), None).replace("format = \"stereograsp-rig\"", "format = \"other\"");
        let e = parse(&text, Path::new("r.toml")).unwrap_err().to_string();
        assert!(e.contains("format"), "{e}");
        let text = to_string(&rig(), None) + "\nextra = 1\n";
        assert!(parse(&text, Path::new("r.toml")).is_err());
        let text =
            to_string(&rig(), None).replace("quaternion_xyzw = [", "quaternion_xyzw = [0.0, ");
        let e = parse(&text, Path::new("r.toml")).unwrap_err().to_string();
        assert!(e.contains("quaternion_xyzw"), "{e}");
    }
}
