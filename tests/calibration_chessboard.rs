//! Our bundle adjustment on OpenCV's 13 stereo chessboard pairs (9x6 inner corners, 25 mm
//! squares), from the corners OpenCV 5.1 found in them (tests/data/opencv_stereo_chessboard,
//! origin and license in its README), so the solver is tested apart from corner detection.
//!
//! References: OpenCV's shipped mono calibration of the left camera (`left_intrinsics.yml`,
//! fx = fy = 535.9157 px with the aspect ratio fixed, RMS 0.3926 px on corners of its own era);
//! no ground truth exists, so the figures are compared with tolerances, not digits.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use stereograsp::geometry::calibration::{
    calibrate_camera, calibrate_stereo_checked, BoardView, CalibrationConfig,
};
use stereograsp::geometry::ImageSize;
use stereograsp::io::corners::read_stereo_corners;

const SQUARE_M: f64 = 0.025;
/// `avg_reprojection_error` of OpenCV's shipped `left_intrinsics.yml` (it happens to be close to
/// pi / 8, which clippy would have us write instead).
#[allow(clippy::approx_constant)]
const OPENCV_LEFT_RMS_PX: f64 = 0.392_590_99;

/// `(left views, right views)` in pair order.
fn views() -> (Vec<BoardView>, Vec<BoardView>) {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/opencv_stereo_chessboard/opencv5.1_corners_subpix.csv");
    let c = read_stereo_corners(&path, SQUARE_M, Some((9, 6))).unwrap();
    (c.left, c.right)
}

#[test]
fn left_camera_matches_opencvs_shipped_calibration() {
    let (left, _) = views();
    assert_eq!(left.len(), 13);
    let cal = calibrate_camera(
        &left,
        ImageSize::new(640, 480),
        &CalibrationConfig::default(),
    )
    .unwrap();
    let c = &cal.camera;
    println!(
        "fx {:.3} fy {:.3} cx {:.3} cy {:.3} dist {:?} rms {:.4} px, sigmas {:?}, {} iterations",
        c.fx_px,
        c.fy_px,
        c.cx_px,
        c.cy_px,
        c.distortion.to_opencv(),
        cal.rms_px,
        cal.sigmas,
        cal.iterations
    );
    assert!((c.fx_px / 535.9157 - 1.0).abs() < 0.01, "fx {}", c.fx_px);
    assert!((c.fy_px / 535.9157 - 1.0).abs() < 0.01, "fy {}", c.fy_px);
    // OpenCV's 0.3926 px came from corners of an older OpenCV (and a fixed aspect ratio), so
    // it is not the same problem: "comparable" is within 0.05 px (the data's README). The
    // same-corners comparison with OpenCV's calibrateCamera in one run comes with the opencv
    // feature's parity test.
    assert!(
        (cal.rms_px - OPENCV_LEFT_RMS_PX).abs() < 0.05,
        "RMS {} px",
        cal.rms_px
    );
    assert_eq!(cal.per_view_rms_px.len(), 13);
}

#[test]
fn all_thirteen_pairs_can_be_kept() {
    let (left, right) = views();
    let config = CalibrationConfig {
        reject_outlier_views: false,
        ..CalibrationConfig::default()
    };
    let cal = calibrate_stereo_checked(&left, &right, ImageSize::new(640, 480), &config).unwrap();
    assert!(cal.rejected_views.is_empty());
    assert_eq!(cal.per_view_rms_px.len(), 13);
    assert!(cal.rms_left_px < 0.45 && cal.rms_right_px < 0.5, "{cal:?}");
    assert!((cal.rig.left.fx_px / 535.9157 - 1.0).abs() < 0.01);
}

/// A view with its corners in the wrong order (a board detected upside down in one camera) is a
/// gross error: left out, with the reason, and the rest solved as without it.
#[test]
fn a_view_with_mis_ordered_corners_is_left_out() {
    let (left, mut right) = views();
    right[4].image_px.reverse();
    let cal = calibrate_stereo_checked(
        &left,
        &right,
        ImageSize::new(640, 480),
        &CalibrationConfig::default(),
    )
    .unwrap();
    let rejected: Vec<usize> = cal.rejected_views.iter().map(|r| r.0).collect();
    assert_eq!(rejected, vec![4], "{:?}", cal.rejected_views);
    assert!(cal.rejected_views[0].1.contains("the median view's"));
    assert_eq!(cal.first_pass_view_rms_px.len(), 13);
    assert_eq!(cal.per_view_rms_px.len(), 12);
    assert!((cal.rig.left.fx_px / 535.9157 - 1.0).abs() < 0.01);
    assert!(cal.rms_px < 0.5, "{}", cal.rms_px);
}

#[test]
fn stereo_rig_from_the_thirteen_pairs() {
    let (left, right) = views();
    let cal = calibrate_stereo_checked(
        &left,
        &right,
        ImageSize::new(640, 480),
        &CalibrationConfig::default(),
    )
    .unwrap();
    let t = cal.rig.right_from_left.translation.vector;
    println!(
        "epipolar {:.4} px, rejected {:?}, coverage {:?}, spread {:.1} deg, warnings {:?}\nrms left {:.4} right {:.4} all {:.4} px; baseline {:.4} m, t {:?}, convergence {:.3} deg; sigma extrinsics {:?}; {} iterations",
        cal.epipolar_rms_px, cal.rejected_views, cal.coverage, cal.board_orientation_spread_deg, cal.warnings,
        cal.rms_left_px, cal.rms_right_px, cal.rms_px, cal.rig.baseline_m(), t, cal.rig.convergence_deg(), cal.sigmas_extrinsics, cal.iterations
    );
    // The sample's rig: cameras side by side, the right one about 8 cm along +x of the left.
    assert!(
        t.x < -0.07 && t.x > -0.10 && t.y.abs() < 0.01 && t.z.abs() < 0.01,
        "{t:?}"
    );
    assert!(cal.rig.convergence_deg() < 3.0);
    // All 13 pairs are used, as OpenCV uses them. Pair 2 (left02/right02) is the poorest: 1.23 px
    // against a median of 0.30 px (OpenCV's own left_intrinsics.yml shows 1.18 px for left02, the
    // others 0.16-0.38 px): kept, under the 2 px floor for gross errors, and named in a warning.
    assert!(cal.rejected_views.is_empty(), "{:?}", cal.rejected_views);
    assert_eq!(cal.per_view_rms_px.len(), 13);
    assert_eq!(cal.suspicious_views.len(), 1, "{:?}", cal.suspicious_views);
    assert_eq!(cal.suspicious_views[0].0, 1);
    assert!((cal.suspicious_views[0].1 - 1.23).abs() < 0.01);
    assert!(cal.warnings.iter().any(|w| w.contains("suspicious_views")));
    assert!((cal.rig.left.fx_px / 535.9157 - 1.0).abs() < 0.01);
    assert!(cal.rms_left_px < 0.45 && cal.rms_right_px < 0.5, "{cal:?}");
    // Corner pairs of a consistent rig lie on each other's epipolar lines to about the corner
    // noise (the reprojection RMS per axis is about 0.3 px).
    assert!(cal.epipolar_rms_px < 0.5, "{}", cal.epipolar_rms_px);
}
