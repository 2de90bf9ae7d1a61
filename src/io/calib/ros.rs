//! ROS `camera_info` YAML (as ROS `camera_calibration` and `camera_info_manager` write it), one
//! file per camera; a left/right pair makes a rig.
//!
//! ```yaml
//! image_width: 640
//! image_height: 480
//! camera_name: narrow_stereo/left
//! camera_matrix: {rows: 3, cols: 3, data: [fx, 0, cx, 0, fy, cy, 0, 0, 1]}
//! distortion_model: plumb_bob          # 5 coefficients; rational_polynomial: 8
//! distortion_coefficients: {rows: 1, cols: 5, data: [k1, k2, p1, p2, k3]}
//! rectification_matrix: {rows: 3, cols: 3, data: [...]}   # R: rect_from_raw
//! projection_matrix: {rows: 3, cols: 4, data: [fx', 0, cx', Tx, 0, fy', cy', Ty, 0, 0, 1, 0]}
//! ```
//!
//! ## The rig of a pair
//!
//! ROS's `R` (`rectification_matrix`) turns each camera's optical frame into its rectified frame,
//! `p_in_left_rect = R_l p_in_left`, `p_in_right_rect = R_r p_in_right`; the rectified frames are
//! parallel. `P = K' [I | t]` projects a point given in the *left* rectified frame into that
//! camera's rectified image, so the camera's rectified frame is the left one shifted:
//! `p_in_cam_rect = p_in_left_rect + t` with `t = K'^-1 P[:, 3]`. For the usual right camera
//! `P[:, 3] = (Tx, Ty, 0)`, `Tx = -fx' B`, so `t = (-B, -B_y, 0)` with `B = -P[0][3] / P[0][0]`
//! and `B_y = -P[1][3] / P[1][1]`: `p_in_right_rect = p_in_left_rect - (B, B_y, 0)`. With
//! `t_rect = t_r - t_l` (`t_l = 0` for the left camera):
//!
//! ```text
//! p_in_right = R_r^T p_in_right_rect = R_r^T (R_l p_in_left + t_rect)
//! right_from_left = (rotation R_r^T R_l, translation R_r^T t_rect)
//! ```
//!
//! Writing goes the other way through [`Rectification::new`]: `R1`/`P1` into the left file,
//! `R2`/`P2` into the right (`P2[0][3] = fx' t_x`).

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Matrix3, Matrix3x4, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::Deserialize;

use super::{read_text, resolve_image_size, shortest, write_text, CalibError, ReadOptions};
use crate::geometry::rig::MIN_BASELINE_M;
use crate::geometry::transform::{rotation_from_matrix, ROTATION_TOLERANCE};
use crate::geometry::{Distortion, ImageSize, PinholeCamera, Rectification, StereoRig};

const FORMAT: &str = "ROS camera_info YAML";

/// The file names of a pair in a folder (ROS camera_calibration's tarball layout).
pub const LEFT_FILE: &str = "left.yaml";
/// See [`LEFT_FILE`].
pub const RIGHT_FILE: &str = "right.yaml";

/// Whether a text looks like a ROS camera_info file: it has `camera_matrix` and
/// `projection_matrix` keys, or (a damaged file, which then gets a precise error about what is
/// missing) `distortion_model` or `rectification_matrix` without any OpenCV matrix.
pub fn looks_like(text: &str) -> bool {
    let has_key = |key: &str| {
        text.lines().any(|l| {
            l.strip_prefix(key)
                .is_some_and(|rest| rest.trim_start().starts_with(':'))
        })
    };
    (has_key("camera_matrix") && has_key("projection_matrix"))
        || ((has_key("distortion_model") || has_key("rectification_matrix"))
            && !text.contains("!!opencv-matrix"))
}

/// Only the keys this reader needs; real files carry others, which are ignored.
#[derive(Debug, Deserialize)]
struct CameraInfoFile {
    image_width: Option<u32>,
    image_height: Option<u32>,
    camera_name: Option<String>,
    camera_matrix: Option<MatrixField>,
    distortion_model: Option<String>,
    distortion_coefficients: Option<MatrixField>,
    rectification_matrix: Option<MatrixField>,
    projection_matrix: Option<MatrixField>,
}

#[derive(Debug, Deserialize)]
struct MatrixField {
    rows: Option<usize>,
    cols: Option<usize>,
    data: Vec<f64>,
}

/// One camera's camera_info.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraInfo {
    pub camera_name: Option<String>,
    /// The raw (distorted) camera: `camera_matrix`, `distortion_*`, the image size.
    pub camera: PinholeCamera,
    /// `rectification_matrix`: `p_in_rect = rect_from_raw * p_in_camera`.
    pub rect_from_raw: Rotation3<f64>,
    /// `projection_matrix`: projects points in the left rectified frame into this camera's
    /// rectified image.
    pub projection: Matrix3x4<f64>,
}

fn matrix(
    path: &Path,
    field: &str,
    m: Option<&MatrixField>,
    rows: usize,
    cols: usize,
) -> Result<Vec<f64>, CalibError> {
    let m = m.ok_or_else(|| CalibError::field(path, field, "missing"))?;
    if let (Some(r), Some(c)) = (m.rows, m.cols) {
        if (r, c) != (rows, cols) {
            return Err(CalibError::field(
                path,
                field,
                format!("expected {rows}x{cols}, found rows: {r}, cols: {c}"),
            ));
        }
    }
    if m.data.len() != rows * cols {
        return Err(CalibError::field(
            path,
            format!("{field}.data"),
            format!(
                "expected {} entries ({rows}x{cols}), found {}",
                rows * cols,
                m.data.len()
            ),
        ));
    }
    finite(path, field, &m.data)?;
    Ok(m.data.clone())
}

fn finite(path: &Path, field: &str, data: &[f64]) -> Result<(), CalibError> {
    match data.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(CalibError::field(
            path,
            format!("{field}.data"),
            format!("entry {i} is {}, not a finite number", data[i]),
        )),
        None => Ok(()),
    }
}

/// Parses one camera_info file; `path` is used in messages. The image size must be in the file
/// (or, if the file has zeros there, given in `options`).
pub fn parse_camera_info(
    text: &str,
    path: &Path,
    options: &ReadOptions,
) -> Result<CameraInfo, CalibError> {
    let file: CameraInfoFile = serde_yaml::from_str(text).map_err(|e| CalibError::Syntax {
        path: path.to_path_buf(),
        format: FORMAT,
        message: e.to_string(),
    })?;
    let in_file = match (file.image_width, file.image_height) {
        (Some(w), Some(h)) if w > 0 && h > 0 => {
            Some((ImageSize::new(w, h), "image_width/image_height"))
        }
        (Some(_), Some(_)) => None, // zeros: an uncalibrated camera_info
        (None, _) => return Err(CalibError::field(path, "image_width", "missing")),
        (_, None) => return Err(CalibError::field(path, "image_height", "missing")),
    };
    let size = resolve_image_size(path, in_file, options, "this camera_info")?;
    let k = matrix(path, "camera_matrix", file.camera_matrix.as_ref(), 3, 3)?;
    let model = file
        .distortion_model
        .as_deref()
        .ok_or_else(|| CalibError::field(path, "distortion_model", "missing"))?;
    let expected = match model {
        "plumb_bob" => 5,
        "rational_polynomial" => 8,
        other => {
            return Err(CalibError::field(
                path,
                "distortion_model",
                format!(
                    "model `{other}` is not supported: expected plumb_bob (5 coefficients) or \
                     rational_polynomial (8)"
                ),
            ))
        }
    };
    let d = file
        .distortion_coefficients
        .as_ref()
        .ok_or_else(|| CalibError::field(path, "distortion_coefficients", "missing"))?;
    if d.data.len() != expected {
        return Err(CalibError::field(
            path,
            "distortion_coefficients",
            format!(
                "{model} has {expected} coefficients, found {}",
                d.data.len()
            ),
        ));
    }
    if let (Some(r), Some(c)) = (d.rows, d.cols) {
        if r * c != d.data.len() {
            return Err(CalibError::field(
                path,
                "distortion_coefficients",
                format!("rows: {r}, cols: {c} but data has {}", d.data.len()),
            ));
        }
    }
    finite(path, "distortion_coefficients", &d.data)?;
    let distortion = Distortion::from_opencv(&d.data)
        .map_err(|e| CalibError::field(path, "distortion_coefficients", e))?;
    let k = Matrix3::from_row_slice(&k);
    let camera = PinholeCamera::from_k(&k, distortion, size)
        .map_err(|e| CalibError::field(path, "camera_matrix", e))?;
    let r = matrix(
        path,
        "rectification_matrix",
        file.rectification_matrix.as_ref(),
        3,
        3,
    )?;
    let rect_from_raw = rotation_from_matrix(&Matrix3::from_row_slice(&r), ROTATION_TOLERANCE)
        .map_err(|e| CalibError::field(path, "rectification_matrix", e))?;
    let p = matrix(
        path,
        "projection_matrix",
        file.projection_matrix.as_ref(),
        3,
        4,
    )?;
    let projection = Matrix3x4::from_row_slice(&p);
    check_projection(path, &projection)?;
    Ok(CameraInfo {
        camera_name: file.camera_name,
        camera,
        rect_from_raw,
        projection,
    })
}

/// A camera_info projection matrix is `[fx' 0 cx' Tx; 0 fy' cy' Ty; 0 0 1 0]`: positive focal
/// lengths, zero skew, bottom row `[0 0 1 0]`.
fn check_projection(path: &Path, p: &Matrix3x4<f64>) -> Result<(), CalibError> {
    let bad = |problem: String| Err(CalibError::field(path, "projection_matrix", problem));
    if p.iter().any(|v| !v.is_finite()) {
        return bad("has a non-finite entry".to_string());
    }
    if !(p[(0, 0)] > 0.0 && p[(1, 1)] > 0.0) {
        return bad(format!(
            "focal lengths P[0][0] = {} and P[1][1] = {} must be positive",
            p[(0, 0)],
            p[(1, 1)]
        ));
    }
    let bottom = [p[(2, 0)], p[(2, 1)], p[(2, 2)], p[(2, 3)]];
    // Round-off from the writer that made the file (1e-17 where 0 was meant) is fine.
    let off = |v: f64, want: f64| (v - want).abs() > 1e-9;
    let near_zero_bottom = !(off(bottom[0], 0.0) || off(bottom[1], 0.0) || off(bottom[2], 1.0))
        && bottom[3].abs() <= 1e-9 * p[(0, 3)].abs().max(1.0);
    if !near_zero_bottom || p[(1, 0)].abs() > 1e-9 * p[(1, 1)] || p[(0, 1)].abs() > 1e-9 * p[(0, 0)]
    {
        return bad(format!(
            "expected [fx' 0 cx' Tx; 0 fy' cy' Ty; 0 0 1 0], found bottom row {bottom:?}, P[0][1] = {}, P[1][0] = {}",
            p[(0, 1)],
            p[(1, 0)]
        ));
    }
    Ok(())
}

/// Reads one camera_info file.
pub fn read_camera_info(path: &Path, options: &ReadOptions) -> Result<CameraInfo, CalibError> {
    parse_camera_info(&read_text(path)?, path, options)
}

/// `t = K'^-1 P[:, 3]`: where the camera's rectified frame sits relative to the left rectified
/// frame (`p_in_cam_rect = p_in_left_rect + t`), in metres.
fn rectified_offset(path: &Path, p: &Matrix3x4<f64>) -> Result<Vector3<f64>, CalibError> {
    let k: Matrix3<f64> = p.fixed_view::<3, 3>(0, 0).into_owned();
    let k_inv = k.try_inverse().ok_or_else(|| {
        CalibError::field(
            path,
            "projection_matrix",
            "its left 3x3 block (the rectified camera matrix) is singular",
        )
    })?;
    Ok(k_inv * p.column(3))
}

/// The rig of a left and a right camera_info (see the module doc for the derivation).
pub fn rig_from_pair(
    left: &CameraInfo,
    left_path: &Path,
    right: &CameraInfo,
    right_path: &Path,
) -> Result<StereoRig, CalibError> {
    let (size_l, size_r) = (left.camera.image_size, right.camera.image_size);
    if size_l != size_r {
        return Err(CalibError::field(
            right_path,
            "image_width/image_height",
            format!(
                "the right camera is {size_r} px but the left ({}) is {size_l} px: a stereo pair \
                 has one image size",
                left_path.display()
            ),
        ));
    }
    // Both rectified cameras of a pair are one and the same ideal camera.
    let kl: Matrix3<f64> = left.projection.fixed_view::<3, 3>(0, 0).into_owned();
    let kr: Matrix3<f64> = right.projection.fixed_view::<3, 3>(0, 0).into_owned();
    if (kl - kr).abs().max() > 1e-6 * kl[(0, 0)].abs().max(1.0) {
        return Err(CalibError::field(
            right_path,
            "projection_matrix",
            format!(
                "its rectified camera [fx' cx' fy' cy'] = [{} {} {} {}] differs from the left's ({}) [{} {} {} {}]:                  a rectified pair shares one camera matrix",
                kr[(0, 0)],
                kr[(0, 2)],
                kr[(1, 1)],
                kr[(1, 2)],
                left_path.display(),
                kl[(0, 0)],
                kl[(0, 2)],
                kl[(1, 1)],
                kl[(1, 2)]
            ),
        ));
    }
    let t_l = rectified_offset(left_path, &left.projection)?;
    let t_r = rectified_offset(right_path, &right.projection)?;
    if t_l.norm() >= MIN_BASELINE_M && t_r.norm() < MIN_BASELINE_M {
        return Err(CalibError::field(
            left_path,
            "projection_matrix",
            format!(
                "the left camera has the baseline term (P[0][3] = {}) and the right ({}) none: \
                 are left and right swapped?",
                left.projection[(0, 3)],
                right_path.display()
            ),
        ));
    }
    let t_rect = t_r - t_l;
    if t_rect.norm() < MIN_BASELINE_M {
        return Err(CalibError::field(
            right_path,
            "projection_matrix",
            format!(
                "no baseline: P[0][3] = {}, P[1][3] = {} (a right camera has P[0][3] = -fx' B, \
                 B the baseline in metres)",
                right.projection[(0, 3)],
                right.projection[(1, 3)]
            ),
        ));
    }
    let right_from_right_rect = right.rect_from_raw.inverse();
    let rotation = right_from_right_rect * left.rect_from_raw;
    let translation = right_from_right_rect * t_rect;
    let right_from_left = Isometry3::from_parts(
        Translation3::from(translation),
        UnitQuaternion::from_rotation_matrix(&rotation),
    );
    StereoRig::new(left.camera, right.camera, right_from_left)
        .map_err(|e| CalibError::field(right_path, "projection_matrix", e))
}

/// Parses a rig from the texts of the left and right camera_info files.
pub fn parse_pair(
    left: (&Path, &str),
    right: (&Path, &str),
    options: &ReadOptions,
) -> Result<StereoRig, CalibError> {
    let l = parse_camera_info(left.1, left.0, options)?;
    let r = parse_camera_info(right.1, right.0, options)?;
    rig_from_pair(&l, left.0, &r, right.0)
}

/// Reads a rig from the left and right camera_info files.
pub fn read_pair(
    left: &Path,
    right: &Path,
    options: &ReadOptions,
) -> Result<StereoRig, CalibError> {
    parse_pair(
        (left, &read_text(left)?),
        (right, &read_text(right)?),
        options,
    )
}

/// The left and right files of a folder: `left.yaml` and `right.yaml` (or `.yml`).
pub fn pair_in_folder(dir: &Path) -> Result<(PathBuf, PathBuf), CalibError> {
    let find = |stem: &str| -> Result<PathBuf, CalibError> {
        let candidates = [
            dir.join(format!("{stem}.yaml")),
            dir.join(format!("{stem}.yml")),
        ];
        candidates
            .iter()
            .find(|p| p.is_file())
            .cloned()
            .ok_or_else(|| {
                CalibError::unsupported(
                    dir,
                    format!(
                        "a ROS camera_info folder must hold {stem}.yaml (as camera_calibration's \
                     tarball does); not found"
                    ),
                )
            })
    };
    Ok((find("left")?, find("right")?))
}

/// Reads a rig from a folder holding `left.yaml` and `right.yaml`.
pub fn read_folder(dir: &Path, options: &ReadOptions) -> Result<StereoRig, CalibError> {
    let (left, right) = pair_in_folder(dir)?;
    read_pair(&left, &right, options)
}

fn yaml_matrix(name: &str, rows: usize, cols: usize, data: &[f64]) -> String {
    let values: Vec<String> = data.iter().map(|v| shortest(*v)).collect();
    format!(
        "{name}:\n  rows: {rows}\n  cols: {cols}\n  data: [{}]\n",
        values.join(", ")
    )
}

fn camera_info_text(
    name: &str,
    camera: &PinholeCamera,
    rect_from_raw: &Rotation3<f64>,
    projection: &Matrix3x4<f64>,
) -> String {
    let d = camera.distortion.to_opencv();
    let model = if d.len() == 8 {
        "rational_polynomial"
    } else {
        "plumb_bob"
    };
    let row_major = |m: &[f64], rows: usize, cols: usize| -> Vec<f64> {
        // nalgebra stores columns; files are row-major.
        (0..rows * cols)
            .map(|i| m[(i % cols) * rows + i / cols])
            .collect()
    };
    let k = camera.k_matrix();
    let size = camera.image_size;
    let mut out = format!(
        "# stereograsp: ROS camera_info. rectification_matrix: p_rect = R p_camera; \
         projection_matrix: P = K' [I | t], t in metres.\n\
         image_width: {}\nimage_height: {}\ncamera_name: {name}\n",
        size.width_px, size.height_px
    );
    out.push_str(&yaml_matrix(
        "camera_matrix",
        3,
        3,
        &row_major(k.as_slice(), 3, 3),
    ));
    out.push_str(&format!("distortion_model: {model}\n"));
    out.push_str(&yaml_matrix("distortion_coefficients", 1, d.len(), &d));
    out.push_str(&yaml_matrix(
        "rectification_matrix",
        3,
        3,
        &row_major(rect_from_raw.matrix().as_slice(), 3, 3),
    ));
    out.push_str(&yaml_matrix(
        "projection_matrix",
        3,
        4,
        &row_major(projection.as_slice(), 3, 4),
    ));
    out
}

/// The left and right camera_info texts of a rig, with the Bouguet rectification (`R1`/`P1`,
/// `R2`/`P2`). Fails only when the rig cannot be rectified.
pub fn to_strings(
    rig: &StereoRig,
) -> Result<(String, String), crate::geometry::rectify::RectifyError> {
    let rect = Rectification::new(rig)?;
    let (p1, p2) = rect.projection_matrices();
    Ok((
        camera_info_text("left", &rig.left, &rect.left_rect_from_left, &p1),
        camera_info_text("right", &rig.right, &rect.right_rect_from_right, &p2),
    ))
}

/// Writes the rig as a left and a right camera_info file.
pub fn write_pair(rig: &StereoRig, left: &Path, right: &Path) -> Result<(), CalibError> {
    let (l, r) = to_strings(rig).map_err(|e| {
        CalibError::unsupported(
            left,
            format!("cannot rectify the rig to write R and P: {e}"),
        )
    })?;
    write_text(left, &l)?;
    write_text(right, &r)
}

/// Writes the rig as `left.yaml` and `right.yaml` in a folder (created if needed); returns the
/// two files.
pub fn write_folder(rig: &StereoRig, dir: &Path) -> Result<Vec<PathBuf>, CalibError> {
    let (left, right) = (dir.join(LEFT_FILE), dir.join(RIGHT_FILE));
    write_pair(rig, &left, &right)?;
    Ok(vec![left, right])
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    fn rig() -> StereoRig {
        crate::geometry::test_rigs::rational_distortion_rig()
    }

    fn pair(l: &str, r: &str) -> Result<StereoRig, CalibError> {
        parse_pair(
            (Path::new("ros/left.yaml"), l),
            (Path::new("ros/right.yaml"), r),
            &ReadOptions::default(),
        )
    }

    /// Round trip through the rectification: rig -> R1 P1, R2 P2 -> rig. Both directions are
    /// exact up to rounding, so 1e-9 leaves six orders of magnitude.
    #[test]
    fn round_trip_through_rectification() {
        let rig = rig();
        let (l, r) = to_strings(&rig).unwrap();
        assert!(looks_like(&l) && looks_like(&r));
        let back = pair(&l, &r).unwrap();
        assert_eq!(back.left, rig.left);
        assert_eq!(back.right, rig.right);
        let d =
            (back.right_from_left.to_homogeneous() - rig.right_from_left.to_homogeneous()).norm();
        assert!(d < 1e-9, "{d}");
    }

    /// The derivation, checked against ROS's definition of P instead of against the writer: a
    /// point's rectified right pixel is `P_r [R_l p_in_left; 1]`, and also `K' R_r p_in_right`
    /// with `p_in_right = right_from_left * p_in_left`.
    #[test]
    fn right_from_left_agrees_with_the_definition_of_p() {
        let (ry_l, ry_r) = (0.05_f64, -0.03_f64);
        let rot_y = |a: f64| {
            format!(
                "[{c}, 0, {s}, 0, 1, 0, {ms}, 0, {c}]",
                c = a.cos(),
                s = a.sin(),
                ms = -a.sin()
            )
        };
        let file = |r: &str, tx: f64| {
            format!(
                "image_width: 640\nimage_height: 480\ncamera_name: cam\nextra_key: 3\n\
                 camera_matrix: {{rows: 3, cols: 3, data: [700, 0, 320, 0, 700, 240, 0, 0, 1]}}\n\
                 distortion_model: plumb_bob\n\
                 distortion_coefficients: {{rows: 1, cols: 5, data: [0, 0, 0, 0, 0]}}\n\
                 rectification_matrix: {{rows: 3, cols: 3, data: {r}}}\n\
                 projection_matrix: {{rows: 3, cols: 4, data: [650, 0, 310, {tx}, 0, 650, 245, 0, 0, 0, 1, 0]}}\n"
            )
        };
        let b = 0.12;
        let rig = pair(&file(&rot_y(ry_l), 0.0), &file(&rot_y(ry_r), -650.0 * b)).unwrap();
        assert!((rig.baseline_m() - b).abs() < 1e-12);
        let k_rect = Matrix3::new(650.0, 0.0, 310.0, 0.0, 650.0, 245.0, 0.0, 0.0, 1.0);
        let (r_l, r_r) = (
            nalgebra::Rotation3::from_axis_angle(&Vector3::y_axis(), ry_l),
            nalgebra::Rotation3::from_axis_angle(&Vector3::y_axis(), ry_r),
        );
        let p_r = Matrix3x4::new(
            650.0,
            0.0,
            310.0,
            -650.0 * b,
            0.0,
            650.0,
            245.0,
            0.0,
            0.0,
            0.0,
            1.0,
            0.0,
        );
        for p_in_left in [Point3::new(0.1, -0.2, 1.5), Point3::new(-0.3, 0.1, 4.0)] {
            let p_stereo = r_l * p_in_left;
            let a = p_r * p_stereo.to_homogeneous();
            let b = k_rect * (r_r * (rig.right_from_left * p_in_left)).coords;
            assert!((a / a.z - b / b.z).norm() < 1e-9, "{a} vs {b}");
        }
    }

    #[test]
    fn refusals_name_the_file_and_field() {
        let (l, r) = to_strings(&rig()).unwrap();
        let e = pair(&l, &r.replace("image_width: 1280", "image_width: 640"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("ros/right.yaml") && e.contains("image_width") && e.contains("1280x720"),
            "{e}"
        );
        let e = pair(&l, &r.replace("rational_polynomial", "equidistant"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("ros/right.yaml")
                && e.contains("distortion_model")
                && e.contains("equidistant"),
            "{e}"
        );
        let e = pair(&l, &l).unwrap_err().to_string();
        assert!(
            e.contains("ros/right.yaml") && e.contains("baseline"),
            "{e}"
        );
        let e = pair(&r, &l).unwrap_err().to_string();
        assert!(e.contains("swapped"), "{e}");
        let e = pair("just: [text", &r).unwrap_err().to_string();
        assert!(e.contains("ros/left.yaml") && e.contains("line"), "{e}");
        let e = pair(&l.replace("projection_matrix", "projection"), &r)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("ros/left.yaml") && e.contains("projection_matrix") && e.contains("missing"),
            "{e}"
        );
    }
}
