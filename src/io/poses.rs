//! Hand-eye pose files: robot poses (4x4, translation + quaternion, or joint angles) with the
//! camera's view of the target at each, as JSON.
//!
//! ```json
//! {
//!   "units": "m",
//!   "setup": "eye_in_hand",
//!   "robot_poses_are": "base_from_flange",
//!   "poses": [
//!     {"robot": {"matrix": [[1,0,0,0.5],[0,1,0,0],[0,0,1,0.4],[0,0,0,1]]},
//!      "camera_from_target": {"translation": [0.01, 0.02, 0.45], "quaternion_xyzw": [0, 0, 0, 1]}},
//!     {"robot": {"joints": [0.1, -1.2, 1.5, -0.3, 1.57, 0.0]},
//!      "camera_from_target": {"matrix": [[...]]}}
//!   ]
//! }
//! ```
//!
//! An entry may give `"image": "pose07.png"` (relative to the pose file's folder) instead of
//! `camera_from_target`: a picture of the board at that pose, whose pose the caller finds (PnP
//! with the calibrated camera, [`read_with_images`]).
//!
//! `units` (`m` or `mm`) applies to every translation in the file; `setup` is `eye_in_hand` (camera on the
//! flange, target fixed) or `eye_to_hand` (camera fixed, target on the flange);
//! `robot_poses_are` says the direction of the robot poses, `base_from_flange` (what a robot
//! reports) or `flange_from_base`. Joint angles (radians) need the robot model's forward
//! kinematics, which the caller supplies.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Matrix4, Quaternion, Translation3, UnitQuaternion, Vector3};
use serde::Deserialize;

use crate::geometry::transform::isometry_from_matrix4;

/// Why a pose file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum PoseFileError {
    #[error("{}: cannot read: {reason}", path.display())]
    Read {
        path: PathBuf,
        reason: std::io::Error,
    },
    #[error("{}: not a valid pose file: {message}", path.display())]
    Syntax { path: PathBuf, message: String },
    #[error("{}: {field}: {problem}", path.display())]
    Field {
        path: PathBuf,
        field: String,
        problem: String,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Units {
    M,
    Mm,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Setup {
    EyeInHand,
    EyeToHand,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RobotPoseDirection {
    BaseFromFlange,
    FlangeFromBase,
}

/// A pose as written in the file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum PoseSpec {
    Matrix {
        matrix: [[f64; 4]; 4],
    },
    TranslationQuaternion {
        translation: [f64; 3],
        quaternion_xyzw: [f64; 4],
    },
    Joints {
        joints: Vec<f64>,
    },
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct Entry {
    robot: PoseSpec,
    /// The camera's pose of the target, or `image`: a picture of the board at that pose, from
    /// which the caller finds the pose (PnP).
    camera_from_target: Option<PoseSpec>,
    image: Option<String>,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    units: Units,
    setup: Setup,
    robot_poses_are: RobotPoseDirection,
    poses: Vec<Entry>,
}

/// A read pose file, in metres, with robot poses as `base_from_flange`.
#[derive(Debug, Clone, PartialEq)]
pub struct HandEyePoses {
    pub setup: Setup,
    /// `(base_from_flange, camera_from_target)` per pose.
    pub poses: Vec<(Isometry3<f64>, Isometry3<f64>)>,
    /// Unit warnings (a translation far too large or small for the stated unit).
    pub warnings: Vec<String>,
}

/// Forward kinematics for joint-angle poses: `base_from_flange` (m) or why not.
pub type ForwardKinematics<'a> = &'a dyn Fn(&[f64]) -> Result<Isometry3<f64>, String>;

/// The camera's pose of the target from a picture of it (`camera_from_target`, m), or why not.
pub type TargetFromImage<'a> = &'a dyn Fn(&Path) -> Result<Isometry3<f64>, String>;

/// Reads a pose file; `fk(joints)` gives `base_from_flange` (metres) for joint-angle poses, or an
/// error message (no robot model given, wrong joint count, ...). Entries with an `image` instead
/// of `camera_from_target` are refused: see [`read_with_images`].
pub fn read(path: &Path, fk: ForwardKinematics) -> Result<HandEyePoses, PoseFileError> {
    let no_images = |_: &Path| -> Result<Isometry3<f64>, String> {
        Err("this command reads camera_from_target poses, not images".to_string())
    };
    read_with_images(path, fk, &no_images, PoseImages::default())
}

/// Where the board pictures of a pose file are.
#[derive(Debug, Clone, Copy, Default)]
pub struct PoseImages<'a> {
    /// Folder that `"image"` names are relative to (default: the pose file's folder).
    pub dir: Option<&'a Path>,
    /// Pictures for the entries that give neither `camera_from_target` nor `image`, in entry
    /// order (a folder's pictures, sorted by the caller); their count must match.
    pub in_order: Option<&'a [PathBuf]>,
}

/// [`read`], where an entry may give `"image": "FILE"` instead of `camera_from_target`, or
/// neither when `images.in_order` supplies its picture; `target_from_image` finds the pose in
/// each picture.
pub fn read_with_images(
    path: &Path,
    fk: ForwardKinematics,
    target_from_image: TargetFromImage,
    images: PoseImages,
) -> Result<HandEyePoses, PoseFileError> {
    let text = std::fs::read_to_string(path).map_err(|reason| PoseFileError::Read {
        path: path.to_path_buf(),
        reason,
    })?;
    let file: File = serde_json::from_str(&text).map_err(|e| PoseFileError::Syntax {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let scale = match file.units {
        Units::M => 1.0,
        Units::Mm => 1e-3,
    };
    let field_err = |field: String, problem: String| PoseFileError::Field {
        path: path.to_path_buf(),
        field,
        problem,
    };
    let to_iso = |spec: &PoseSpec,
                  field: String|
     -> Result<(Isometry3<f64>, bool), PoseFileError> {
        match spec {
            PoseSpec::Matrix { matrix } => {
                let mut m = Matrix4::zeros();
                for (r, row) in matrix.iter().enumerate() {
                    for (c, v) in row.iter().enumerate() {
                        m[(r, c)] = *v;
                    }
                }
                let mut iso =
                    isometry_from_matrix4(&m).map_err(|e| field_err(field, e.to_string()))?;
                iso.translation.vector *= scale;
                Ok((iso, false))
            }
            PoseSpec::TranslationQuaternion {
                translation,
                quaternion_xyzw: [x, y, z, w],
            } => {
                let q = Quaternion::new(*w, *x, *y, *z);
                let n = q.norm();
                if !((n - 1.0).abs() <= 1e-3) {
                    return Err(field_err(
                        field,
                        format!("quaternion_xyzw has norm {n:.6}; expected a unit quaternion"),
                    ));
                }
                Ok((
                    Isometry3::from_parts(
                        Translation3::from(Vector3::from(*translation) * scale),
                        UnitQuaternion::from_quaternion(q),
                    ),
                    false,
                ))
            }
            PoseSpec::Joints { joints } => Ok((fk(joints).map_err(|e| field_err(field, e))?, true)),
        }
    };
    let mut poses = Vec::new();
    let mut translations = Vec::new();
    let mut next_in_order = 0usize;
    for (i, entry) in file.poses.iter().enumerate() {
        let (robot, from_fk) = to_iso(&entry.robot, format!("poses[{i}].robot"))?;
        let camera = match (&entry.camera_from_target, &entry.image) {
            (Some(spec), None) => {
                if matches!(spec, PoseSpec::Joints { .. }) {
                    return Err(field_err(
                        format!("poses[{i}].camera_from_target"),
                        "expected a matrix or translation + quaternion, not joints".to_string(),
                    ));
                }
                to_iso(spec, format!("poses[{i}].camera_from_target"))?.0
            }
            (None, Some(image)) => {
                let base = images
                    .dir
                    .unwrap_or_else(|| path.parent().unwrap_or(Path::new("")));
                target_from_image(&base.join(image))
                    .map_err(|e| field_err(format!("poses[{i}].image"), e))?
            }
            (None, None) => {
                let Some(list) = images.in_order else {
                    return Err(field_err(
                        format!("poses[{i}]"),
                        "give camera_from_target or image (or the pictures with --images DIR)"
                            .to_string(),
                    ));
                };
                let Some(picture) = list.get(next_in_order) else {
                    return Err(field_err(
                        format!("poses[{i}]"),
                        format!(
                            "only {} pictures for the poses without camera_from_target or image",
                            list.len()
                        ),
                    ));
                };
                next_in_order += 1;
                target_from_image(picture).map_err(|e| {
                    field_err(format!("poses[{i}] (picture {})", picture.display()), e)
                })?
            }
            (Some(_), Some(_)) => {
                return Err(field_err(
                    format!("poses[{i}]"),
                    "give camera_from_target or image (one of them)".to_string(),
                ))
            }
        };
        // Joint-angle poses come from the model in metres: they say nothing of the file's unit.
        if !from_fk {
            translations.push(robot.translation.vector.norm());
        }
        translations.push(camera.translation.vector.norm());
        let base_from_flange = match file.robot_poses_are {
            RobotPoseDirection::BaseFromFlange => robot,
            RobotPoseDirection::FlangeFromBase => robot.inverse(),
        };
        poses.push((base_from_flange, camera));
    }
    if let Some(list) = images.in_order {
        if next_in_order != list.len() && next_in_order > 0 {
            return Err(field_err(
                "poses".to_string(),
                format!(
                    "{} poses without camera_from_target or image, but {} pictures: one picture per pose",
                    next_in_order,
                    list.len()
                ),
            ));
        }
    }
    let mut warnings = Vec::new();
    let largest_m = translations.iter().copied().fold(0.0f64, f64::max);
    if largest_m > 20.0 {
        warnings.push(format!(
            "the largest translation is {largest_m:.1} m with units = \"{}\": are the values in mm? (1000x too large for a robot cell)",
            match file.units { Units::M => "m", Units::Mm => "mm" }
        ));
    } else if largest_m > 0.0 && largest_m < 0.02 {
        warnings.push(format!(
            "the largest translation is {:.2} mm with units = \"{}\": are the values in m? (1000x too small for a robot cell)",
            largest_m * 1e3,
            match file.units { Units::M => "m", Units::Mm => "mm" }
        ));
    }
    Ok(HandEyePoses {
        setup: file.setup,
        poses,
        warnings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(text: &str) -> (tempfile::TempDir, PathBuf) {
        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let path = dir.path().join("poses file.json");
        std::fs::write(&path, text).unwrap_or_else(|e| panic!("{e}"));
        (dir, path)
    }

    fn no_fk(_: &[f64]) -> Result<Isometry3<f64>, String> {
        Err("no robot model given (--urdf)".to_string())
    }

    #[test]
    fn all_three_pose_forms_and_units_are_read() {
        let (_d, path) = write(
            r#"{"units": "mm", "setup": "eye_in_hand", "robot_poses_are": "flange_from_base",
                "poses": [
                  {"robot": {"matrix": [[1,0,0,500],[0,1,0,0],[0,0,1,400],[0,0,0,1]]},
                   "camera_from_target": {"translation": [10, 20, 450], "quaternion_xyzw": [0, 0, 0, 1]}},
                  {"robot": {"joints": [0.5]},
                   "camera_from_target": {"translation": [0, 0, 300], "quaternion_xyzw": [0, 0, 1, 0]}}
                ]}"#,
        );
        let fk = |q: &[f64]| -> Result<Isometry3<f64>, String> {
            Ok(Isometry3::translation(q[0], 0.0, 0.0))
        };
        let poses = read(&path, &fk).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(poses.poses.len(), 2);
        // flange_from_base inverted; mm to m.
        let (b0, c0) = poses.poses[0];
        assert!((b0.translation.vector - Vector3::new(-0.5, 0.0, -0.4)).norm() < 1e-12);
        assert!((c0.translation.vector - Vector3::new(0.01, 0.02, 0.45)).norm() < 1e-12);
        // Joint poses come from FK in metres (inverted as well: the direction applies to all).
        assert!((poses.poses[1].0.translation.vector.x + 0.5).abs() < 1e-12);
        assert!(poses.warnings.is_empty(), "{:?}", poses.warnings);
    }

    #[test]
    fn mm_written_as_m_gets_a_warning_and_bad_fields_are_named() {
        let (_d, path) = write(
            r#"{"units": "m", "setup": "eye_in_hand", "robot_poses_are": "base_from_flange",
                "poses": [{"robot": {"translation": [500, 0, 400], "quaternion_xyzw": [0, 0, 0, 1]},
                           "camera_from_target": {"translation": [10, 20, 450], "quaternion_xyzw": [0, 0, 0, 1]}}]}"#,
        );
        let poses = read(&path, &no_fk).unwrap_or_else(|e| panic!("{e}"));
        assert!(poses.warnings[0].contains("in mm?"), "{:?}", poses.warnings);

        let (_d, path) = write(
            r#"{"units": "m", "setup": "eye_in_hand", "robot_poses_are": "base_from_flange",
                "poses": [{"robot": {"translation": [0.5, 0, 0.4], "quaternion_xyzw": [0, 0, 0, 2]},
                           "camera_from_target": {"translation": [0, 0, 0.4], "quaternion_xyzw": [0, 0, 0, 1]}}]}"#,
        );
        let err = read(&path, &no_fk).unwrap_err().to_string();
        assert!(
            err.contains("poses[0].robot") && err.contains("norm 2"),
            "{err}"
        );

        let (_d, path) = write(
            r#"{"units": "m", "setup": "eye_in_hand", "robot_poses_are": "base_from_flange",
                "poses": [{"robot": {"joints": [0.1, 0.2]},
                           "camera_from_target": {"translation": [0, 0, 0.4], "quaternion_xyzw": [0, 0, 0, 1]}}]}"#,
        );
        let err = read(&path, &no_fk).unwrap_err().to_string();
        assert!(
            err.contains("poses[0].robot") && err.contains("--urdf"),
            "{err}"
        );

        let (_d, path) = write(
            r#"{"units": "inch", "setup": "eye_in_hand", "robot_poses_are": "base_from_flange", "poses": []}"#,
        );
        let err = read(&path, &no_fk).unwrap_err().to_string();
        assert!(
            err.contains("poses file.json") && err.contains("inch"),
            "{err}"
        );
    }

    #[test]
    fn image_entries_go_through_the_callers_pose_finder() {
        let text = r#"{"units": "m", "setup": "eye_in_hand", "robot_poses_are": "base_from_flange",
                "poses": [{"robot": {"translation": [0.5, 0, 0.4], "quaternion_xyzw": [0, 0, 0, 1]},
                           "image": "pose 01.png"}]}"#;
        let (_d, path) = write(text);
        let seen = std::cell::RefCell::new(Vec::new());
        let finder = |image: &Path| -> Result<Isometry3<f64>, String> {
            seen.borrow_mut().push(image.to_path_buf());
            Ok(Isometry3::translation(0.0, 0.0, 0.45))
        };
        let poses = read_with_images(&path, &no_fk, &finder, PoseImages::default())
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(seen.borrow().len(), 1);
        assert_eq!(
            seen.borrow()[0],
            path.parent().unwrap_or(Path::new("")).join("pose 01.png")
        );
        assert!((poses.poses[0].1.translation.vector.z - 0.45).abs() < 1e-12);
        // Without a finder, and with both or neither of image and camera_from_target: refused.
        let e = read(&path, &no_fk).unwrap_err().to_string();
        assert!(
            e.contains("poses[0].image") && e.contains("not images"),
            "{e}"
        );
        let both = text.replace(
            r#""image": "pose 01.png""#,
            r#""image": "a.png", "camera_from_target": {"translation": [0, 0, 0.4], "quaternion_xyzw": [0, 0, 0, 1]}"#,
        );
        let (_d2, path2) = write(&both);
        let e = read_with_images(&path2, &no_fk, &finder, PoseImages::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("one of them"), "{e}");
        let failing = |_: &Path| -> Result<Isometry3<f64>, String> { Err("no board".into()) };
        let e = read_with_images(&path, &no_fk, &failing, PoseImages::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("poses[0].image: no board"), "{e}");
    }
}
