//! Chessboard corners in images, through OpenCV (feature `opencv`): `findChessboardCorners`
//! (adaptive threshold, normalised image) and `cornerSubPix` (11x11 window, 30 iterations or
//! 0.01 px), as OpenCV's stereo_calib sample does. Corners come row by row (column index
//! fastest), in OpenCV's order for the board it found; image coordinates with the centre of the
//! top-left pixel at (0, 0), which is OpenCV's convention too.

use nalgebra::Point2;
use opencv::core::{Mat, Point2f, Size, TermCriteria, TermCriteria_Type, Vector, CV_8UC1};
use opencv::prelude::*;

use super::image::GrayImage;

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
