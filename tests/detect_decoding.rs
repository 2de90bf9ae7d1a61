//! The YOLO detector through ONNX Runtime on tiny hand-written ONNX graphs, one per output layout
//! (YOLOv5 `[1, N, 5+nc]`, YOLOv8/11 `[1, 4+nc, N]`, end-to-end `[1, K, 6]`): each graph returns
//! a constant tensor, so the boxes, classes and NMS the detector reports can be checked exactly.
//! Also: the clear errors for a corrupt model, a wrong input rank and bad config.
//!
//! Needs the ONNX Runtime library that `make setup` installs (.deps/onnxruntime/) or
//! ORT_DYLIB_PATH.
#![cfg(feature = "onnx")]
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::path::PathBuf;

use common::onnx_graph::{constant_output_model, Dim};
use image::RgbImage;
use stereograsp::perception::detect::onnx::{OnnxConfig, YoloDetector};
use stereograsp::perception::detect::{
    DetectError, Detection, Detector, DetectorConfig, OutputLayout,
};

const NAMES: &str = "{0: 'cylinder', 1: 'cone', 2: 'cube'}";

fn fixed_input() -> Vec<Dim> {
    vec![
        Dim::Fixed(1),
        Dim::Fixed(3),
        Dim::Fixed(192),
        Dim::Fixed(320),
    ]
}

fn write_model(dir: &tempfile::TempDir, name: &str, bytes: &[u8]) -> PathBuf {
    let path = dir.path().join(name);
    std::fs::write(&path, bytes).unwrap();
    path
}

/// A 1280x720 image: letterboxed into 320x192 with scale 0.25 and 6 rows of padding on top, so
/// a network box `[u0, v0, u1, v1]` is the image box `[4 u0 - 0.5, 4 (v0 - 6) - 0.5, ...]`.
fn image() -> RgbImage {
    RgbImage::from_pixel(1280, 720, image::Rgb([90, 120, 150]))
}

fn image_box(u0: f64, v0: f64, u1: f64, v1: f64) -> [f64; 4] {
    [
        4.0 * u0 - 0.5,
        4.0 * (v0 - 6.0) - 0.5,
        4.0 * u1 - 0.5,
        4.0 * (v1 - 6.0) - 0.5,
    ]
}

fn assert_detection(d: &Detection, class: &str, confidence: f32, b: [f64; 4]) {
    assert_eq!(d.class_name, class, "{d:?}");
    assert!((d.confidence - confidence).abs() < 1e-6, "{d:?}");
    for (got, want) in d.box_px.iter().zip(b) {
        assert!((got - want).abs() < 1e-4, "{d:?}, expected box {b:?}");
    }
    assert_eq!(d.grasp_region_px, d.box_px);
}

#[test]
fn yolov8_layout_decodes_boxes_classes_and_class_wise_nms() {
    let dir = tempfile::tempdir().unwrap();
    // [1, 4 + 3, 4]: rows cx, cy, w, h, then one row of scores per class; one column per anchor.
    #[rustfmt::skip]
    let values = [
        100.0, 102.0, 102.0, 200.0, // cx
        50.0, 51.0, 51.0, 100.0,    // cy
        40.0, 40.0, 40.0, 10.0,     // w
        20.0, 20.0, 20.0, 10.0,     // h
        0.9, 0.8, 0.0, 0.2,         // cylinder
        0.1, 0.0, 0.7, 0.0,         // cone
        0.0, 0.0, 0.0, 0.1,         // cube
    ];
    let model = constant_output_model(&fixed_input(), &[1, 7, 4], &values, &[("names", NAMES)]);
    let path = write_model(&dir, "v8.onnx", &model);
    let mut detector =
        YoloDetector::load(&path, DetectorConfig::default(), &OnnxConfig::default()).unwrap();
    assert_eq!(detector.layout(), OutputLayout::YoloV8);
    assert_eq!(detector.input_size(), (320, 192));
    assert_eq!(detector.class_names(), ["cylinder", "cone", "cube"]);
    let found = detector.detect(&image()).unwrap();
    // Anchor 1 overlaps anchor 0 (same class, IoU 0.82): suppressed. Anchor 2 overlaps it as
    // much but is a cone: kept. Anchor 3 is below the 0.25 confidence threshold.
    assert_eq!(found.len(), 2, "{found:?}");
    assert_detection(
        &found[0],
        "cylinder",
        0.9,
        image_box(80.0, 40.0, 120.0, 60.0),
    );
    assert_detection(&found[1], "cone", 0.7, image_box(82.0, 41.0, 122.0, 61.0));

    // The class filter keeps cones only.
    let config = DetectorConfig {
        class_filter: vec!["cone".to_string()],
        ..DetectorConfig::default()
    };
    let mut cones = YoloDetector::load(&path, config, &OnnxConfig::default()).unwrap();
    let found = cones.detect(&image()).unwrap();
    assert_eq!(found.len(), 1);
    assert_eq!(found[0].class_name, "cone");
}

#[test]
fn yolov5_layout_multiplies_objectness_and_class_score() {
    let dir = tempfile::tempdir().unwrap();
    // [1, 3, 5 + 3]: rows cx, cy, w, h, objectness, three class scores.
    #[rustfmt::skip]
    let values = [
        160.0, 96.0, 32.0, 32.0, 0.9, 0.1, 0.1, 0.9,
        161.0, 96.0, 32.0, 32.0, 0.5, 0.0, 0.0, 1.0,
        40.0, 40.0, 20.0, 20.0, 0.2, 1.0, 0.0, 0.0,
    ];
    let model = constant_output_model(&fixed_input(), &[1, 3, 8], &values, &[("names", NAMES)]);
    let path = write_model(&dir, "v5.onnx", &model);
    let mut detector =
        YoloDetector::load(&path, DetectorConfig::default(), &OnnxConfig::default()).unwrap();
    assert_eq!(detector.layout(), OutputLayout::YoloV5);
    let found = detector.detect(&image()).unwrap();
    // Row 0: cube at 0.9 * 0.9; row 1 (0.5) overlaps it and is suppressed; row 2 has 0.2.
    assert_eq!(found.len(), 1, "{found:?}");
    assert_detection(
        &found[0],
        "cube",
        0.81,
        image_box(144.0, 80.0, 176.0, 112.0),
    );
}

#[test]
fn end_to_end_layout_keeps_the_graphs_nms_and_drops_empty_rows() {
    let dir = tempfile::tempdir().unwrap();
    // [1, 4, 6]: rows x_min, y_min, x_max, y_max, score, class; the graph pads with zeros.
    #[rustfmt::skip]
    let values = [
        10.0, 16.0, 50.0, 46.0, 0.6, 1.0,
        200.0, 100.0, 240.0, 150.0, 0.95, 0.0,
        0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
        0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
    ];
    let model = constant_output_model(
        &fixed_input(),
        &[1, 4, 6],
        &values,
        &[("names", NAMES), ("end2end", "True")],
    );
    let path = write_model(&dir, "e2e.onnx", &model);
    let mut detector =
        YoloDetector::load(&path, DetectorConfig::default(), &OnnxConfig::default()).unwrap();
    assert_eq!(detector.layout(), OutputLayout::EndToEnd);
    let found = detector.detect(&image()).unwrap();
    assert_eq!(found.len(), 2, "{found:?}");
    assert_detection(
        &found[0],
        "cylinder",
        0.95,
        image_box(200.0, 100.0, 240.0, 150.0),
    );
    assert_detection(&found[1], "cone", 0.6, image_box(10.0, 16.0, 50.0, 46.0));
}

#[test]
fn class_names_come_from_config_when_the_model_has_none() {
    let dir = tempfile::tempdir().unwrap();
    // [1, 4 + 2, 8]: the first anchor holds a box; the others score 0.
    let mut values = [0.0f32; 6 * 8];
    for (row, v) in [10.0, 10.0, 8.0, 8.0, 0.1, 0.9].into_iter().enumerate() {
        values[row * 8] = v;
    }
    // Dynamic batch and spatial dimensions: the input size comes from the config.
    let dynamic = [
        Dim::Param("batch"),
        Dim::Fixed(3),
        Dim::Param("height"),
        Dim::Param("width"),
    ];
    let model = constant_output_model(&dynamic, &[1, 6, 8], &values, &[]);
    let path = write_model(&dir, "nameless.onnx", &model);
    let onnx = OnnxConfig {
        class_names: vec!["buoy".into(), "boat".into()],
        input_size_px: Some([64, 64]),
        ..OnnxConfig::default()
    };
    let mut detector = YoloDetector::load(&path, DetectorConfig::default(), &onnx).unwrap();
    assert_eq!(detector.input_size(), (64, 64));
    let found = detector
        .detect(&RgbImage::from_pixel(64, 64, image::Rgb([0, 0, 0])))
        .unwrap();
    assert_eq!(found.len(), 1);
    assert_detection(&found[0], "boat", 0.9, [5.5, 5.5, 13.5, 13.5]);

    // Four names fit neither [1, 4 + 4, N] nor [1, N, 5 + 4]: an error with the shape.
    // (Three would fit [1, N, 5 + 3] with N = 6: a YOLOv5 reading of the same tensor.)
    let wrong = OnnxConfig {
        class_names: vec!["a".into(), "b".into(), "c".into(), "d".into()],
        input_size_px: Some([64, 64]),
        ..OnnxConfig::default()
    };
    let err = YoloDetector::load(&path, DetectorConfig::default(), &wrong).unwrap_err();
    assert!(matches!(err, DetectError::ModelShape { .. }), "{err}");
}

#[test]
fn bad_models_and_config_give_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let corrupt = write_model(&dir, "corrupt.onnx", b"this is not a protobuf");
    let err = YoloDetector::load(&corrupt, DetectorConfig::default(), &OnnxConfig::default())
        .unwrap_err();
    let text = err.to_string();
    assert!(
        text.contains("corrupt.onnx") && text.contains("cannot load model"),
        "{text}"
    );

    let missing = dir.path().join("missing model.onnx");
    let err = YoloDetector::load(&missing, DetectorConfig::default(), &OnnxConfig::default())
        .unwrap_err();
    assert!(err.to_string().contains("no such file"), "{err}");

    let rank3 = [Dim::Fixed(3), Dim::Fixed(192), Dim::Fixed(320)];
    let model = constant_output_model(&rank3, &[1, 7, 1], &[0.0; 7], &[("names", NAMES)]);
    let path = write_model(&dir, "rank3.onnx", &model);
    let err =
        YoloDetector::load(&path, DetectorConfig::default(), &OnnxConfig::default()).unwrap_err();
    assert!(err.to_string().contains("expected rank 4"), "{err}");

    let model = constant_output_model(&fixed_input(), &[1, 9, 5], &[0.0; 45], &[("names", NAMES)]);
    let path = write_model(&dir, "odd_output.onnx", &model);
    let err =
        YoloDetector::load(&path, DetectorConfig::default(), &OnnxConfig::default()).unwrap_err();
    assert!(err.to_string().contains("fits no layout"), "{err}");

    let model = constant_output_model(&fixed_input(), &[1, 7, 2], &[0.0; 14], &[("names", NAMES)]);
    let path = write_model(&dir, "ok.onnx", &model);
    let config = DetectorConfig {
        class_filter: vec!["boat".to_string()],
        ..DetectorConfig::default()
    };
    let err = YoloDetector::load(&path, config, &OnnxConfig::default()).unwrap_err();
    assert!(err.to_string().contains("unknown class `boat`"), "{err}");
    let config = DetectorConfig {
        iou_threshold: 0.0,
        ..DetectorConfig::default()
    };
    let err = YoloDetector::load(&path, config, &OnnxConfig::default()).unwrap_err();
    assert!(err.to_string().contains("iou_threshold"), "{err}");
}
