//! Our bundle adjustment on OpenCV's 13 stereo chessboard pairs (9x6 inner corners, 25 mm
//! squares), from the corners OpenCV 5.1 found in them (tests/data/opencv_stereo_chessboard,
//! origin and license in its README), so the solver is tested apart from corner detection.
//!
//! References: OpenCV's shipped mono calibration of the left camera (`left_intrinsics.yml`,
//! fx = fy = 535.9157 px with the aspect ratio fixed, RMS 0.3926 px on corners of its own era);
//! no ground truth exists, so the figures are compared with tolerances, not digits.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;
use std::path::PathBuf;

use nalgebra::Point2;
use stereograsp::geometry::calibration::{
    calibrate_camera, calibrate_stereo, BoardView, CalibrationConfig,
};
use stereograsp::geometry::ImageSize;

const SQUARE_M: f64 = 0.025;
/// `avg_reprojection_error` of OpenCV's shipped `left_intrinsics.yml` (it happens to be close to
/// pi / 8, which clippy would have us write instead).
#[allow(clippy::approx_constant)]
const OPENCV_LEFT_RMS_PX: f64 = 0.392_590_99;

/// `(left views, right views)` in pair order.
fn views() -> (Vec<BoardView>, Vec<BoardView>) {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/opencv_stereo_chessboard/opencv5.1_corners_subpix.csv");
    let text = std::fs::read_to_string(path).unwrap();
    let mut by: BTreeMap<(u32, String), BoardView> = BTreeMap::new();
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let pair: u32 = f[0].parse().unwrap();
        let (col, row): (f64, f64) = (f[3].parse().unwrap(), f[4].parse().unwrap());
        let (x, y): (f64, f64) = (f[5].parse().unwrap(), f[6].parse().unwrap());
        let view = by.entry((pair, f[1].to_string())).or_insert(BoardView {
            board_m: Vec::new(),
            image_px: Vec::new(),
        });
        view.board_m
            .push(Point2::new(col * SQUARE_M, row * SQUARE_M));
        view.image_px.push(Point2::new(x, y));
    }
    let pairs: Vec<u32> = by
        .keys()
        .map(|k| k.0)
        .collect::<std::collections::BTreeSet<_>>()
        .into_iter()
        .collect();
    let take = |side: &str| {
        pairs
            .iter()
            .map(|p| by[&(*p, side.to_string())].clone())
            .collect::<Vec<_>>()
    };
    (take("left"), take("right"))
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
fn stereo_rig_from_the_thirteen_pairs() {
    let (left, right) = views();
    let cal = calibrate_stereo(
        &left,
        &right,
        ImageSize::new(640, 480),
        &CalibrationConfig::default(),
    )
    .unwrap();
    let t = cal.rig.right_from_left.translation.vector;
    println!(
        "rms left {:.4} right {:.4} all {:.4} px; baseline {:.4} m, t {:?}, convergence {:.3} deg; sigma extrinsics {:?}; {} iterations",
        cal.rms_left_px, cal.rms_right_px, cal.rms_px, cal.rig.baseline_m(), t, cal.rig.convergence_deg(), cal.sigmas_extrinsics, cal.iterations
    );
    // Both cameras' mono RMS is about 0.4 px; the joint solution adds only 6 extrinsic
    // parameters to explain both, so it cannot be much worse.
    assert!(cal.rms_left_px < 0.45 && cal.rms_right_px < 0.5, "{cal:?}");
    // The sample's rig: cameras side by side, the right one about 8 cm along +x of the left.
    assert!(
        t.x < -0.07 && t.x > -0.10 && t.y.abs() < 0.01 && t.z.abs() < 0.01,
        "{t:?}"
    );
    assert!(cal.rig.convergence_deg() < 3.0);
}
