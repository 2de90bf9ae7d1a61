//! The hand-eye calibration file (`stereograsp calibrate hand-eye --out`), TOML: the transform
//! `x` (`flange_from_camera` eye-in-hand, `base_from_camera` eye-to-hand), the constant of the
//! problem (`base_from_target` or `flange_from_target`) and the quality figures.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::geometry::transform::quaternion_xyzw;
use crate::io::poses::Setup;

/// The identifier in the file's `format` field.
pub const FORMAT: &str = "stereograsp-hand-eye";

/// A pose as written: translation (m) and unit quaternion.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseOut {
    pub translation_m: [f64; 3],
    pub quaternion_xyzw: [f64; 4],
}

impl From<&Isometry3<f64>> for PoseOut {
    fn from(t: &Isometry3<f64>) -> Self {
        let v = t.translation.vector;
        Self {
            translation_m: [v.x, v.y, v.z],
            quaternion_xyzw: quaternion_xyzw(&t.rotation),
        }
    }
}

/// How good the calibration is (see `stereograsp calibrate hand-eye`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Quality {
    pub poses: usize,
    pub rms_rotation_mrad: f64,
    pub rms_translation_mm: f64,
    pub sigma_rotation_mrad: [f64; 3],
    pub sigma_translation_mm: [f64; 3],
    pub leave_one_out_rotation_mrad: Option<f64>,
    pub leave_one_out_translation_mm: Option<f64>,
    pub axis_spread_deg: f64,
    pub largest_rotation_deg: f64,
    pub refinement_iterations: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HandEyeFile {
    pub format: String,
    /// `eye_in_hand` or `eye_to_hand`.
    pub setup: String,
    /// What `x` is: `flange_from_camera` or `base_from_camera`.
    pub x_is: String,
    pub x: PoseOut,
    pub constant_is: String,
    pub constant: PoseOut,
    pub quality: Quality,
    pub warnings: Vec<String>,
}

/// Why a hand-eye file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum HandEyeFileError {
    #[error("{}: cannot read: {source}", path.display())]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: not a hand-eye calibration file: {message}", path.display())]
    Syntax { path: PathBuf, message: String },
    #[error("{}: {field}: {problem}", path.display())]
    Field {
        path: PathBuf,
        field: String,
        problem: String,
    },
}

/// A read hand-eye file: the setup and `x` as an isometry.
#[derive(Debug, Clone, PartialEq)]
pub struct HandEye {
    pub setup: Setup,
    pub x: Isometry3<f64>,
    pub file: HandEyeFile,
}

/// The names of `x` and the constant for a setup.
pub fn names(setup: Setup) -> (&'static str, &'static str, &'static str) {
    match setup {
        Setup::EyeInHand => ("eye_in_hand", "flange_from_camera", "base_from_target"),
        Setup::EyeToHand => ("eye_to_hand", "base_from_camera", "flange_from_target"),
    }
}

/// Reads a hand-eye file written by `stereograsp calibrate hand-eye`.
pub fn read(path: &Path) -> Result<HandEye, HandEyeFileError> {
    let text = std::fs::read_to_string(path).map_err(|source| HandEyeFileError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let file: HandEyeFile = toml::from_str(&text).map_err(|e| HandEyeFileError::Syntax {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let field = |field: &str, problem: String| HandEyeFileError::Field {
        path: path.to_path_buf(),
        field: field.to_string(),
        problem,
    };
    if file.format != FORMAT {
        return Err(field(
            "format",
            format!("{:?}: expected {FORMAT:?}", file.format),
        ));
    }
    let setup = match file.setup.as_str() {
        "eye_in_hand" => Setup::EyeInHand,
        "eye_to_hand" => Setup::EyeToHand,
        other => {
            return Err(field(
                "setup",
                format!("{other:?}: expected \"eye_in_hand\" or \"eye_to_hand\""),
            ))
        }
    };
    let (_, x_is, _) = names(setup);
    if file.x_is != x_is {
        return Err(field(
            "x_is",
            format!(
                "{:?} does not go with setup {:?}: expected {x_is:?}",
                file.x_is, file.setup
            ),
        ));
    }
    let [x, y, z, w] = file.x.quaternion_xyzw;
    let q = Quaternion::new(w, x, y, z);
    if !((q.norm() - 1.0).abs() <= 1e-6) || file.x.translation_m.iter().any(|v| !v.is_finite()) {
        return Err(field(
            "x",
            format!(
                "expected a finite translation and a unit quaternion (norm {:.6})",
                q.norm()
            ),
        ));
    }
    let pose = Isometry3::from_parts(
        Translation3::from(Vector3::from(file.x.translation_m)),
        UnitQuaternion::from_quaternion(q),
    );
    Ok(HandEye {
        setup,
        x: pose,
        file,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> HandEyeFile {
        HandEyeFile {
            format: FORMAT.to_string(),
            setup: "eye_in_hand".to_string(),
            x_is: "flange_from_camera".to_string(),
            x: (&Isometry3::translation(0.01, 0.02, 0.03)).into(),
            constant_is: "base_from_target".to_string(),
            constant: (&Isometry3::identity()).into(),
            quality: Quality {
                poses: 12,
                rms_rotation_mrad: 1.0,
                rms_translation_mm: 1.0,
                sigma_rotation_mrad: [0.1; 3],
                sigma_translation_mm: [0.2; 3],
                leave_one_out_rotation_mrad: None,
                leave_one_out_translation_mm: Some(0.3),
                axis_spread_deg: 80.0,
                largest_rotation_deg: 40.0,
                refinement_iterations: 5,
            },
            warnings: vec![],
        }
    }

    fn write(file: &HandEyeFile) -> (tempfile::TempDir, PathBuf) {
        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let path = dir.path().join("hand eye.toml");
        let text = toml::to_string(file).unwrap_or_else(|e| panic!("{e}"));
        std::fs::write(&path, text).unwrap_or_else(|e| panic!("{e}"));
        (dir, path)
    }

    #[test]
    fn reads_back_what_is_written_and_names_bad_fields() {
        let (_d, path) = write(&sample());
        let read_back = read(&path).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(read_back.setup, Setup::EyeInHand);
        assert!((read_back.x.translation.vector - Vector3::new(0.01, 0.02, 0.03)).norm() < 1e-15);
        let err = |f: HandEyeFile| {
            let (_d, path) = write(&f);
            read(&path).map(|_| ()).unwrap_err().to_string()
        };
        let e = err(HandEyeFile {
            setup: "on_the_table".into(),
            ..sample()
        });
        assert!(e.contains("hand eye.toml") && e.contains("setup"), "{e}");
        let e = err(HandEyeFile {
            x_is: "base_from_camera".into(),
            ..sample()
        });
        assert!(
            e.contains("x_is") && e.contains("flange_from_camera"),
            "{e}"
        );
        let mut bad_q = sample();
        bad_q.x.quaternion_xyzw = [0.0, 0.0, 0.0, 2.0];
        assert!(err(bad_q).contains("unit quaternion"));
        let missing = read(Path::new("/nonexistent/hand_eye.toml")).unwrap_err();
        assert!(missing.to_string().contains("cannot read"));
    }
}
