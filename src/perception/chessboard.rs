//! Chessboard corners in images, through OpenCV (feature `opencv`): `findChessboardCorners`
//! (adaptive threshold, normalised image) and `cornerSubPix` (11x11 window, 30 iterations or
//! 0.01 px), as OpenCV's stereo_calib sample does. Corners come row by row (column index
//! fastest), in OpenCV's order for the board it found; image coordinates with the centre of the
//! top-left pixel at (0, 0), which is OpenCV's convention too.

use nalgebra::Point2;
use opencv::core::{Mat, Point2f, Size, TermCriteria, TermCriteria_Type, Vector, CV_8UC1};
use opencv::prelude::*;

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};

use super::image::GrayImage;
use crate::geometry::PinholeCamera;

/// OpenCV failed (it reports bad arguments, not "no board": that is `Ok(None)`).
#[derive(Debug, thiserror::Error)]
#[error("OpenCV: {0}")]
pub struct ChessboardError(String);

fn cv<T>(r: opencv::Result<T>) -> Result<T, ChessboardError> {
    r.map_err(|e| ChessboardError(e.to_string()))
}

/// The `cols x rows` inner corners of a chessboard in `image`, refined to sub-pixel; `None` when
/// the board is not found (whole).
pub fn find_corners(
    image: &GrayImage,
    cols: usize,
    rows: usize,
) -> Result<Option<Vec<Point2<f64>>>, ChessboardError> {
    if cols < 2 || rows < 2 || image.width == 0 || image.height == 0 {
        return Ok(None);
    }
    let bytes: Vec<u8> = image
        .data
        .iter()
        .map(|v| (v * 255.0).round().clamp(0.0, 255.0) as u8)
        .collect();
    let mut mat = cv(Mat::new_rows_cols_with_default(
        image.height as i32,
        image.width as i32,
        CV_8UC1,
        0.into(),
    ))?;
    cv(mat.data_bytes_mut())?.copy_from_slice(&bytes);
    let pattern = Size::new(cols as i32, rows as i32);
    let mut corners: Vector<Point2f> = Vector::new();
    let flags =
        opencv::calib3d::CALIB_CB_ADAPTIVE_THRESH | opencv::calib3d::CALIB_CB_NORMALIZE_IMAGE;
    if !cv(opencv::calib3d::find_chessboard_corners(
        &mat,
        pattern,
        &mut corners,
        flags,
    ))? {
        return Ok(None);
    }
    let criteria = cv(TermCriteria::new(
        TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32,
        30,
        0.01,
    ))?;
    cv(opencv::imgproc::corner_sub_pix(
        &mat,
        &mut corners,
        Size::new(11, 11),
        Size::new(-1, -1),
        criteria,
    ))?;
    if corners.len() != cols * rows {
        return Ok(None);
    }
    Ok(Some(
        corners
            .iter()
            .map(|p| Point2::new(p.x as f64, p.y as f64))
            .collect(),
    ))
}

/// The camera's pose of a planar board (`camera_from_target`, metres) from its corners:
/// OpenCV's `solvePnP` with IPPE (planar targets), the camera's intrinsics and distortion.
/// `board_m` are the corners on the board plane (z = 0).
pub fn board_pose(
    image_px: &[Point2<f64>],
    board_m: &[Point2<f64>],
    camera: &PinholeCamera,
) -> Result<Isometry3<f64>, ChessboardError> {
    if image_px.len() != board_m.len() || image_px.len() < 4 {
        return Err(ChessboardError(format!(
            "{} image and {} board points: need at least 4 pairs",
            image_px.len(),
            board_m.len()
        )));
    }
    let object: Vector<opencv::core::Point3d> = board_m
        .iter()
        .map(|p| opencv::core::Point3d::new(p.x, p.y, 0.0))
        .collect();
    let image: Vector<opencv::core::Point2d> = image_px
        .iter()
        .map(|p| opencv::core::Point2d::new(p.x, p.y))
        .collect();
    let k = cv(Mat::from_slice_2d(&[
        [camera.fx_px, 0.0, camera.cx_px],
        [0.0, camera.fy_px, camera.cy_px],
        [0.0, 0.0, 1.0],
    ]))?;
    let coefficients = camera.distortion.to_opencv();
    let d = cv(Mat::from_slice(&coefficients))?;
    let (mut rvec, mut tvec) = (Mat::default(), Mat::default());
    let ok = cv(opencv::calib3d::solve_pnp(
        &object,
        &image,
        &k,
        &d,
        &mut rvec,
        &mut tvec,
        false,
        opencv::calib3d::SOLVEPNP_IPPE,
    ))?;
    if !ok {
        return Err(ChessboardError("solvePnP found no pose".into()));
    }
    let mut r = Mat::default();
    cv(opencv::calib3d::rodrigues(
        &rvec,
        &mut r,
        &mut Mat::default(),
    ))?;
    let at = |m: &Mat, i: i32, j: i32| cv(m.at_2d::<f64>(i, j).copied());
    let mut rot = Matrix3::zeros();
    for i in 0..3 {
        for j in 0..3 {
            rot[(i, j)] = at(&r, i as i32, j as i32)?;
        }
    }
    let t = Vector3::new(at(&tvec, 0, 0)?, at(&tvec, 1, 0)?, at(&tvec, 2, 0)?);
    Ok(Isometry3::from_parts(
        Translation3::from(t),
        UnitQuaternion::from_matrix(&rot),
    ))
}
