//! Side by side with OpenCV (feature `opencv`, Debian's OpenCV 4.6) on its own stereo chessboard
//! sample (tests/data/opencv_stereo_chessboard, origin and license in its README):
//! - the corners our `calibrate stereo --images` finds (OpenCV's detector and cornerSubPix) are
//!   the ones OpenCV 5.1 found (the reference CSV);
//! - our bundle adjustment against `cv::stereoCalibrate` on the same corners and the same camera
//!   model (k1 k2 p1 p2 k3, fx and fy free, both started from `cv::calibrateCamera`), all 13
//!   pairs, in the same run: the reprojection RMS (both define it as the RMS of the point
//!   distances over both cameras) and the rig.
#![cfg(feature = "opencv")]
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;
use std::process::Command;

use opencv::core::{Mat, Point2f, Point3f, Size, TermCriteria, TermCriteria_Type, Vector};
use opencv::prelude::*;
use stereograsp::geometry::calibration::{calibrate_stereo_checked, CalibrationConfig};
use stereograsp::geometry::ImageSize;
use stereograsp::io::corners::{read_stereo_corners, StereoCorners};

fn data() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/opencv_stereo_chessboard")
}

fn reference() -> StereoCorners {
    read_stereo_corners(
        &data().join("opencv5.1_corners_subpix.csv"),
        0.025,
        Some((9, 6)),
    )
    .unwrap()
}

#[test]
fn corners_found_in_the_images_are_opencvs() {
    let (found, size, warnings) =
        stereograsp::io::corners::from_images(&data().join("images"), (9, 6), 0.025).unwrap();
    assert_eq!(size, ImageSize::new(640, 480));
    assert!(warnings.is_empty(), "{warnings:?}");
    let reference = reference();
    assert_eq!(found.pair_ids.len(), 13);
    let mut worst = 0.0f64;
    for (k, (l, r)) in found.left.iter().zip(&found.right).enumerate() {
        for (mine, theirs) in [(l, &reference.left[k]), (r, &reference.right[k])] {
            assert_eq!(mine.image_px.len(), 54);
            for (a, b) in mine.image_px.iter().zip(&theirs.image_px) {
                worst = worst.max((a - b).norm());
            }
        }
    }
    // Same detector and refinement (4.6 here, 5.1 for the CSV): far below the corner noise
    // (about 0.3 px per the calibrations).
    assert!(worst < 0.05, "largest corner difference {worst:.4} px");
}

/// `calibrate stereo --images DIR` for the 9x6, 25 mm sample board.
fn calibrate_images(images: &std::path::Path, out: &std::path::Path) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_stereograsp"));
    cmd.args([
        "calibrate",
        "stereo",
        "--pattern",
        "9x6",
        "--square-m",
        "0.025",
    ])
    .arg("--images")
    .arg(images)
    .arg("--out")
    .arg(out);
    cmd
}

/// The CLI on a copy of the images in a folder with a space, plus a pair without a board and an
/// image whose partner is missing: both named in warnings, the 13 good pairs used.
#[test]
fn calibrate_stereo_from_images_names_what_it_leaves_out() {
    let dir = tempfile::tempdir().unwrap();
    let images = dir.path().join("board images");
    std::fs::create_dir_all(&images).unwrap();
    for entry in std::fs::read_dir(data().join("images")).unwrap() {
        let p = entry.unwrap().path();
        std::fs::copy(&p, images.join(p.file_name().unwrap())).unwrap();
    }
    let blank = image::GrayImage::from_pixel(640, 480, image::Luma([128u8]));
    blank.save(images.join("left99.png")).unwrap();
    blank.save(images.join("right99.png")).unwrap();
    blank.save(images.join("left50.png")).unwrap();
    let report = dir.path().join("report.json");
    let out = calibrate_images(&images, &dir.path().join("rig.toml"))
        .arg("--report")
        .arg(&report)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("left99.png") && stderr.contains("no 9x6 chessboard found"),
        "{stderr}"
    );
    assert!(
        stderr.contains("left50.png") && stderr.contains("other camera"),
        "{stderr}"
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(report["views_used"], 13);
    // An unreadable image is an error naming it.
    std::fs::write(images.join("left77.png"), b"not a png").unwrap();
    std::fs::write(images.join("right77.png"), b"not a png").unwrap();
    let out = calibrate_images(&images, &dir.path().join("rig.toml"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("left77.png"));
}

fn cv_points(views: &[stereograsp::geometry::calibration::BoardView]) -> Vector<Vector<Point2f>> {
    views
        .iter()
        .map(|v| {
            v.image_px
                .iter()
                .map(|p| Point2f::new(p.x as f32, p.y as f32))
                .collect()
        })
        .collect()
}

fn cv_board(views: &[stereograsp::geometry::calibration::BoardView]) -> Vector<Vector<Point3f>> {
    views
        .iter()
        .map(|v| {
            v.board_m
                .iter()
                .map(|p| Point3f::new(p.x as f32, p.y as f32, 0.0))
                .collect()
        })
        .collect()
}

#[test]
fn bundle_adjustment_against_opencv_stereo_calibrate() {
    let c = reference();
    let size = Size::new(640, 480);
    let board = cv_board(&c.left);
    let (left_px, right_px) = (cv_points(&c.left), cv_points(&c.right));
    let mono = |points: &Vector<Vector<Point2f>>| {
        let (mut k, mut d) = (Mat::default(), Mat::default());
        let (mut rv, mut tv) = (Vector::<Mat>::new(), Vector::<Mat>::new());
        let rms = opencv::calib3d::calibrate_camera_def(
            &board, points, size, &mut k, &mut d, &mut rv, &mut tv,
        )
        .unwrap();
        (k, d, rms)
    };
    let (mut k1, mut d1, _) = mono(&left_px);
    let (mut k2, mut d2, _) = mono(&right_px);
    let (mut r, mut t, mut e, mut f) = (
        Mat::default(),
        Mat::default(),
        Mat::default(),
        Mat::default(),
    );
    let criteria = TermCriteria::new(
        TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32,
        100,
        1e-10,
    )
    .unwrap();
    let opencv_rms = opencv::calib3d::stereo_calibrate(
        &board,
        &left_px,
        &right_px,
        &mut k1,
        &mut d1,
        &mut k2,
        &mut d2,
        size,
        &mut r,
        &mut t,
        &mut e,
        &mut f,
        opencv::calib3d::CALIB_USE_INTRINSIC_GUESS,
        criteria,
    )
    .unwrap();
    let ours = calibrate_stereo_checked(
        &c.left,
        &c.right,
        ImageSize::new(640, 480),
        &CalibrationConfig::default(),
    )
    .unwrap();
    let fx_cv = *k1.at_2d::<f64>(0, 0).unwrap();
    let t_cv: Vec<f64> = (0..3).map(|i| *t.at_2d::<f64>(i, 0).unwrap()).collect();
    let baseline_cv = t_cv.iter().map(|v| v * v).sum::<f64>().sqrt();
    println!(
        "RMS: ours {:.4} px, OpenCV stereoCalibrate {:.4} px; left fx ours {:.2}, OpenCV {:.2}; baseline ours {:.2} mm, OpenCV {:.2} mm",
        ours.rms_px,
        opencv_rms,
        ours.rig.left.fx_px,
        fx_cv,
        ours.rig.baseline_m() * 1e3,
        baseline_cv * 1e3
    );
    assert!(ours.rejected_views.is_empty());
    // The same model on the same corners: the least-squares optimum is one, so the RMS should
    // agree to the solvers' convergence (1 %), and ours must not be worse.
    assert!(
        ours.rms_px <= opencv_rms * 1.01,
        "ours {} against OpenCV {}",
        ours.rms_px,
        opencv_rms
    );
    assert!((ours.rig.left.fx_px / fx_cv - 1.0).abs() < 0.01);
    assert!((ours.rig.baseline_m() / baseline_cv - 1.0).abs() < 0.01);
}
