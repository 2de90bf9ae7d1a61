//! Calibration files: reading and writing the stereo rig in the formats users have.
//!
//! * [`rig_toml`]: the project's own TOML rig file (what the rest of the project writes);
//! * [`opencv_yaml`]: OpenCV FileStorage YAML (`M1 D1 M2 D2 R T E F`, `%YAML:1.0`,
//!   `!!opencv-matrix`), and the mono form `camera_matrix`/`distortion_coefficients`;
//! * [`ros`]: ROS `camera_info` YAML, one file per camera; a left/right pair makes a rig;
//! * [`middlebury`]: Middlebury / ETH3D `calib.txt` (a rectified rig).
//!
//! [`read_rig`] and [`write_rig`] pick the format from the file names and contents (see
//! [`CalibFormat::detect`]). Every error names the file and the field, the value found and what
//! was expected. `calib/README.md` describes the formats for users.
//!
//! All formats share the project's conventions: `right_from_left` is OpenCV's `(R, T)`,
//! `p_in_right = right_from_left * p_in_left`; pixels are x right, y down, the centre of the
//! top-left pixel at (0, 0) (OpenCV's and ROS's convention; Middlebury uses the same).

pub mod detect;
pub mod middlebury;
pub mod opencv_yaml;
pub mod rig_toml;
pub mod ros;

pub use detect::CalibFormat;

use std::path::{Path, PathBuf};

use crate::geometry::{ImageSize, StereoRig};

/// Why a calibration file could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum CalibError {
    // `reason`, not `source`: the message carries it, so a printed error chain does not repeat it.
    #[error("{}: cannot {action}: {reason}", path.display())]
    Io {
        path: PathBuf,
        action: &'static str,
        reason: std::io::Error,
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
    /// The files asked for do not make one rig (none, too many, or a mix of formats).
    #[error("{message}")]
    Arguments { message: String },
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
            reason: source,
        }
    }

    pub(crate) fn unsupported(path: &Path, message: impl Into<String>) -> Self {
        Self::Unsupported {
            path: path.to_path_buf(),
            message: message.into(),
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

/// Options for reading a rig.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReadOptions {
    /// The image size of both cameras, for files that do not record it (OpenCV's
    /// `stereoCalibrate` files often do not). When the file has a size too, the two must agree.
    pub image_size: Option<ImageSize>,
}

/// Reconciles the image size found in a file (with the field it came from) with the one given in
/// `options`. `what` says what kind of file lacks it, for the error.
pub(crate) fn resolve_image_size(
    path: &Path,
    in_file: Option<(ImageSize, &str)>,
    options: &ReadOptions,
    what: &str,
) -> Result<ImageSize, CalibError> {
    match (in_file, options.image_size) {
        (Some((size, _)), None) => Ok(size),
        (Some((size, field)), Some(given)) => {
            if size == given {
                Ok(size)
            } else {
                Err(CalibError::field(
                    path,
                    field,
                    format!(
                        "the file says {size} px but an image size of {given} px was given; \
                         the intrinsics belong to one resolution"
                    ),
                ))
            }
        }
        (None, Some(given)) => Ok(given),
        (None, None) => Err(CalibError::field(
            path,
            "image_width/image_height",
            format!(
                "missing: {what} records no image size (neither image_width/image_height nor \
                 imageSize); pass it with `--image-size WxH`"
            ),
        )),
    }
}

/// The shortest decimal text that parses back to exactly `value` (Rust's `{:?}`: `910.0`,
/// `1e-7`), so written files round-trip bit for bit.
pub(crate) fn shortest(value: f64) -> String {
    format!("{value:?}")
}

/// Reads a rig from one path (a file, or a folder holding a ROS `left.yaml` and `right.yaml`) or
/// two (ROS left then right camera_info, or OpenCV intrinsics then extrinsics), detecting the
/// format (see [`CalibFormat::detect_paths`]).
pub fn read_rig(paths: &[PathBuf], options: &ReadOptions) -> Result<StereoRig, CalibError> {
    let format = CalibFormat::detect_paths(paths)?;
    read_rig_as(paths, format, options)
}

/// Reads a rig from files in a given format (see [`read_rig`] for what the paths may be).
pub fn read_rig_as(
    paths: &[PathBuf],
    format: CalibFormat,
    options: &ReadOptions,
) -> Result<StereoRig, CalibError> {
    match (format, paths) {
        (CalibFormat::RosCameraInfo, [dir]) if dir.is_dir() => ros::read_folder(dir, options),
        (CalibFormat::RosCameraInfo, [left, right]) => ros::read_pair(left, right, options),
        (CalibFormat::RosCameraInfo, [one]) => Err(CalibError::unsupported(
            one,
            "holds one ROS camera_info (one camera): a rig needs the right camera too; pass \
             the left then the right file, or the folder holding left.yaml and right.yaml",
        )),
        (CalibFormat::OpenCvYaml, [_] | [_, _]) => opencv_yaml::read_rig(paths, options),
        (CalibFormat::Toml, [path]) => {
            let rig = rig_toml::read(path)?;
            resolve_image_size(path, Some((rig.image_size(), "image_size_px")), options, "")?;
            Ok(rig)
        }
        (CalibFormat::Middlebury, [path]) => middlebury::read(path, options),
        (_, []) => Err(CalibError::Arguments {
            message: "no calibration file given".to_string(),
        }),
        (format, paths) => Err(CalibError::Arguments {
            message: format!(
                "a {} rig is {}; got {} paths: {}",
                format.description(),
                format.paths_expected(),
                paths.len(),
                list_paths(paths)
            ),
        }),
    }
}

/// Writes a rig in a format given or detected from the output paths (see
/// [`CalibFormat::detect_output`]); returns the files written.
///
/// OpenCV YAML also gets `E`, `F` and the rectification `R1 R2 P1 P2 Q`; a ROS pair gets the
/// rectification in `rectification_matrix`/`projection_matrix`; Middlebury refuses a rig that is
/// not rectified.
pub fn write_rig(
    rig: &StereoRig,
    out: &[PathBuf],
    format: Option<CalibFormat>,
) -> Result<Vec<PathBuf>, CalibError> {
    let format = match format {
        Some(f) => f,
        None => CalibFormat::detect_output(out)?,
    };
    match (format, out) {
        (CalibFormat::Toml, [path]) => {
            rig_toml::write(rig, path, None)?;
            Ok(vec![path.clone()])
        }
        (CalibFormat::OpenCvYaml, [path]) => {
            opencv_yaml::write(rig, path)?;
            Ok(vec![path.clone()])
        }
        (CalibFormat::Middlebury, [path]) => {
            middlebury::write(rig, path)?;
            Ok(vec![path.clone()])
        }
        (CalibFormat::RosCameraInfo, [dir]) => {
            if detect::has_extension(dir, &["yml", "yaml"]) {
                return Err(CalibError::unsupported(
                    dir,
                    "a ROS camera_info rig is two files (left, right) or a folder for left.yaml \
                     and right.yaml, not one YAML file",
                ));
            }
            ros::write_folder(rig, dir)
        }
        (CalibFormat::RosCameraInfo, [left, right]) => {
            ros::write_pair(rig, left, right)?;
            Ok(vec![left.clone(), right.clone()])
        }
        (_, []) => Err(CalibError::Arguments {
            message: "no output file given".to_string(),
        }),
        (format, out) => Err(CalibError::Arguments {
            message: format!(
                "a {} rig is written to {}; got {} paths: {}",
                format.description(),
                format.paths_expected(),
                out.len(),
                list_paths(out)
            ),
        }),
    }
}

pub(crate) fn list_paths(paths: &[PathBuf]) -> String {
    paths
        .iter()
        .map(|p| p.display().to_string())
        .collect::<Vec<_>>()
        .join(", ")
}
