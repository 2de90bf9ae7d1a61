//! Calibration files: reading and writing the stereo rig in the formats users have.
//!
//! * [`rig_toml`]: the project's own TOML rig file (what the rest of the project writes);
//! * `opencv_yaml`: OpenCV FileStorage YAML (`M1 D1 M2 D2 R T E F`, `%YAML:1.0`, `!!opencv-matrix`);
//! * `ros`: ROS `camera_info` YAML, one file per camera; a left/right pair makes a rig;
//! * `middlebury`: Middlebury / ETH3D `calib.txt`.
//!
//! Every error names the file and the field, the value found and what was expected.

pub mod rig_toml;

use std::path::{Path, PathBuf};

/// Why a calibration file could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum CalibError {
    #[error("{}: cannot {action}: {source}", path.display())]
    Io {
        path: PathBuf,
        action: &'static str,
        source: std::io::Error,
    },
    #[error("{}: not a valid {format} file: {message}", path.display())]
    Syntax {
        path: PathBuf,
        format: &'static str,
        message: String,
    },
    #[error("{}: field `{field}`: {problem}", path.display())]
    Field {
        path: PathBuf,
        field: String,
        problem: String,
    },
    #[error("{}: {message}", path.display())]
    Unsupported { path: PathBuf, message: String },
}

impl CalibError {
    /// A problem with one field of a file.
    pub fn field(path: &Path, field: impl Into<String>, problem: impl std::fmt::Display) -> Self {
        Self::Field {
            path: path.to_path_buf(),
            field: field.into(),
            problem: problem.to_string(),
        }
    }

    pub(crate) fn io(path: &Path, action: &'static str, source: std::io::Error) -> Self {
        Self::Io {
            path: path.to_path_buf(),
            action,
            source,
        }
    }
}

/// Reads a whole text file, naming it in the error.
pub(crate) fn read_text(path: &Path) -> Result<String, CalibError> {
    std::fs::read_to_string(path).map_err(|e| CalibError::io(path, "read", e))
}

/// Writes a whole text file, creating its folder, naming it in the error.
pub(crate) fn write_text(path: &Path, text: &str) -> Result<(), CalibError> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| CalibError::io(dir, "create folder", e))?;
    }
    std::fs::write(path, text).map_err(|e| CalibError::io(path, "write", e))
}
