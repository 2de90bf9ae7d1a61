//! Which calibration format a file is: by its extension, then by what it holds.

use std::path::{Path, PathBuf};

use super::{list_paths, middlebury, opencv_yaml, read_text, rig_toml, ros, CalibError};

/// The calibration file formats this crate reads and writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CalibFormat {
    /// The project's rig TOML ([`super::rig_toml`]).
    Toml,
    /// OpenCV FileStorage YAML ([`super::opencv_yaml`]).
    OpenCvYaml,
    /// A pair of ROS camera_info YAML files ([`super::ros`]).
    RosCameraInfo,
    /// Middlebury / ETH3D `calib.txt` ([`super::middlebury`]).
    Middlebury,
}

/// What the detection error lists.
const KNOWN_FORMATS: &str = "project rig TOML (.toml with format = \"stereograsp-rig\"), \
     OpenCV FileStorage YAML (.yml/.yaml starting with %YAML:1.0 or holding !!opencv-matrix), \
     ROS camera_info YAML (.yaml with camera_matrix and projection_matrix), \
     Middlebury/ETH3D calib.txt (cam0=[...] lines)";

impl CalibFormat {
    /// All formats, in the order they are listed to users.
    pub const ALL: [CalibFormat; 4] = [
        CalibFormat::Toml,
        CalibFormat::OpenCvYaml,
        CalibFormat::RosCameraInfo,
        CalibFormat::Middlebury,
    ];

    /// The format of a short name: `toml`, `opencv`, `ros` or `middlebury`.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|f| f.name() == name)
    }

    /// The short name ([`CalibFormat::from_name`] reads it back).
    pub fn name(self) -> &'static str {
        match self {
            CalibFormat::Toml => "toml",
            CalibFormat::OpenCvYaml => "opencv",
            CalibFormat::RosCameraInfo => "ros",
            CalibFormat::Middlebury => "middlebury",
        }
    }

    /// A description for messages.
    pub fn description(self) -> &'static str {
        match self {
            CalibFormat::Toml => "project TOML",
            CalibFormat::OpenCvYaml => "OpenCV FileStorage YAML",
            CalibFormat::RosCameraInfo => "ROS camera_info",
            CalibFormat::Middlebury => "Middlebury calib.txt",
        }
    }

    pub(crate) fn paths_expected(self) -> &'static str {
        match self {
            CalibFormat::Toml | CalibFormat::Middlebury => "one file",
            CalibFormat::OpenCvYaml => {
                "one file, or two (intrinsics M1 D1 M2 D2, then extrinsics R T)"
            }
            CalibFormat::RosCameraInfo => {
                "two files (left, then right) or one folder with left.yaml and right.yaml"
            }
        }
    }

    /// The format of one file's text: by extension first (`.toml`; `.yml`/`.yaml` is OpenCV when
    /// it starts with `%YAML` or holds `!!opencv-matrix`, ROS when it has `camera_matrix` and
    /// `projection_matrix`; `.txt` is Middlebury), by content for other names. The error names
    /// the file and lists the formats.
    pub fn detect(path: &Path, text: &str) -> Result<Self, CalibError> {
        let by_content = || {
            if rig_toml::looks_like(text) {
                Some(CalibFormat::Toml)
            } else if opencv_yaml::looks_like(text) {
                Some(CalibFormat::OpenCvYaml)
            } else if ros::looks_like(text) {
                Some(CalibFormat::RosCameraInfo)
            } else if middlebury::looks_like(text) {
                Some(CalibFormat::Middlebury)
            } else {
                None
            }
        };
        let found = if has_extension(path, &["toml"]) {
            Some(CalibFormat::Toml)
        } else if has_extension(path, &["yml", "yaml"]) {
            if opencv_yaml::looks_like(text) {
                Some(CalibFormat::OpenCvYaml)
            } else if ros::looks_like(text) {
                Some(CalibFormat::RosCameraInfo)
            } else {
                None
            }
        } else if has_extension(path, &["txt"]) {
            Some(CalibFormat::Middlebury)
        } else {
            by_content()
        };
        found.ok_or_else(|| {
            CalibError::unsupported(
                path,
                format!(
                    "cannot tell which calibration format this is; known formats: {KNOWN_FORMATS}"
                ),
            )
        })
    }

    /// The format of the paths given to [`super::read_rig`]: a folder is a ROS pair; one file is
    /// detected by [`CalibFormat::detect`]; two files must be both ROS or both OpenCV.
    pub fn detect_paths(paths: &[PathBuf]) -> Result<Self, CalibError> {
        let detect_file = |path: &PathBuf| -> Result<CalibFormat, CalibError> {
            if path.is_dir() {
                return Ok(CalibFormat::RosCameraInfo);
            }
            CalibFormat::detect(path, &read_text(path)?)
        };
        match paths {
            [] => Err(CalibError::Arguments {
                message: "no calibration file given".to_string(),
            }),
            [one] => detect_file(one),
            [a, b] => {
                let (fa, fb) = (detect_file(a)?, detect_file(b)?);
                match (fa, fb) {
                    (CalibFormat::RosCameraInfo, CalibFormat::RosCameraInfo)
                        if !a.is_dir() && !b.is_dir() =>
                    {
                        Ok(fa)
                    }
                    (CalibFormat::OpenCvYaml, CalibFormat::OpenCvYaml) => Ok(fa),
                    _ => Err(CalibError::Arguments {
                        message: format!(
                            "two calibration files must be a ROS camera_info pair (left, right) \
                             or OpenCV intrinsics then extrinsics; found {} ({}) and {} ({})",
                            a.display(),
                            fa.description(),
                            b.display(),
                            fb.description()
                        ),
                    }),
                }
            }
            _ => Err(CalibError::Arguments {
                message: format!(
                    "a rig is read from one or two paths, got {}: {}",
                    paths.len(),
                    list_paths(paths)
                ),
            }),
        }
    }

    /// The format to write to the paths given to [`super::write_rig`]: two paths or a folder
    /// (an existing folder, or a path ending in `/`) are a ROS pair; otherwise by extension:
    /// `.toml`, `.yml`/`.yaml` (OpenCV), `.txt` (Middlebury).
    pub fn detect_output(out: &[PathBuf]) -> Result<Self, CalibError> {
        match out {
            [] => Err(CalibError::Arguments {
                message: "no output file given".to_string(),
            }),
            [_, _] => Ok(CalibFormat::RosCameraInfo),
            [path] => {
                let text = path.as_os_str().to_string_lossy();
                if path.is_dir() || text.ends_with('/') || text.ends_with('\\') {
                    Ok(CalibFormat::RosCameraInfo)
                } else if has_extension(path, &["toml"]) {
                    Ok(CalibFormat::Toml)
                } else if has_extension(path, &["yml", "yaml"]) {
                    Ok(CalibFormat::OpenCvYaml)
                } else if has_extension(path, &["txt"]) {
                    Ok(CalibFormat::Middlebury)
                } else {
                    Err(CalibError::unsupported(
                        path,
                        "cannot tell which format to write from this name: use .toml, .yml \
                         (OpenCV), .txt (Middlebury), a folder or two .yaml files (ROS), or \
                         name the format",
                    ))
                }
            }
            _ => Err(CalibError::Arguments {
                message: format!(
                    "a rig is written to one or two paths, got {}: {}",
                    out.len(),
                    list_paths(out)
                ),
            }),
        }
    }
}

impl std::fmt::Display for CalibFormat {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Whether the path's extension is one of `extensions` (lower case; compared case-insensitively).
pub(crate) fn has_extension(path: &Path, extensions: &[&str]) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| extensions.iter().any(|x| e.eq_ignore_ascii_case(x)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for f in CalibFormat::ALL {
            assert_eq!(CalibFormat::from_name(f.name()), Some(f));
        }
        assert_eq!(CalibFormat::from_name("xml"), None);
    }

    #[test]
    fn detection_by_extension_and_content() {
        let p = Path::new;
        let ros = "image_width: 640\ncamera_matrix:\n  data: []\nprojection_matrix:\n  data: []\n";
        let cv = "%YAML:1.0\nM1: !!opencv-matrix\n";
        let mb = "cam0=[1 0 1; 0 1 1; 0 0 1]\n";
        assert_eq!(
            CalibFormat::detect(p("a.yml"), cv).ok(),
            Some(CalibFormat::OpenCvYaml)
        );
        assert_eq!(
            CalibFormat::detect(p("a.yaml"), ros).ok(),
            Some(CalibFormat::RosCameraInfo)
        );
        assert_eq!(
            CalibFormat::detect(p("a.TXT"), "").ok(),
            Some(CalibFormat::Middlebury)
        );
        assert_eq!(
            CalibFormat::detect(p("calib"), mb).ok(),
            Some(CalibFormat::Middlebury)
        );
        assert_eq!(
            CalibFormat::detect(p("x.toml"), "").ok(),
            Some(CalibFormat::Toml)
        );
        let e = CalibFormat::detect(p("notes.yml"), "hello: world\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("notes.yml") && e.contains("Middlebury") && e.contains("ROS"),
            "{e}"
        );
    }

    #[test]
    fn output_detection() {
        let one = |s: &str| CalibFormat::detect_output(&[PathBuf::from(s)]).ok();
        assert_eq!(one("r.toml"), Some(CalibFormat::Toml));
        assert_eq!(one("r.yml"), Some(CalibFormat::OpenCvYaml));
        assert_eq!(one("calib.txt"), Some(CalibFormat::Middlebury));
        assert_eq!(one("ros_out/"), Some(CalibFormat::RosCameraInfo));
        assert_eq!(one("rig"), None);
        assert_eq!(
            CalibFormat::detect_output(&[PathBuf::from("l.yaml"), PathBuf::from("r.yaml")]).ok(),
            Some(CalibFormat::RosCameraInfo)
        );
    }
}
