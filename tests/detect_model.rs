//! The shipped detector (models/shapes_yolov8n.onnx with config/detect.toml) on freshly rendered
//! tabletop scenes whose seeds neither training (data-set seeds 1 to 5: scene seeds
//! 1 000 000 + to 5 000 000 +) nor the published evaluations (6 000 000 + and 7 000 000 +) used,
//! and the `detect` command's JSON.
//!
//! The bounds come from the 300-scene evaluation in models/README.md, loosened by the sampling
//! noise of a small test set (see each assertion), not tuned to pass.
#![cfg(feature = "onnx")]
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;
use std::process::Command;

use stereograsp::experiment::detection::{evaluate, DetectionEvalConfig};
use stereograsp::perception::detect::onnx::{OnnxConfig, YoloDetector};
use stereograsp::perception::detect::{iou, Detector, DetectorConfig};
use stereograsp::sim::{Renderer, SceneConfig};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn model() -> PathBuf {
    root().join("models/shapes_yolov8n.onnx")
}

/// A renderer of the wrist camera's tabletop scenes.
fn tabletop_renderer() -> Renderer {
    let scene = SceneConfig::read(&root().join("config/scenes/tabletop.toml")).unwrap();
    Renderer::new(&scene).unwrap()
}

/// The shipped model with `config`.
fn shipped_model(config: DetectorConfig) -> YoloDetector {
    YoloDetector::load(&model(), config, &OnnxConfig::default()).unwrap()
}

/// The shipped `[detector]` settings of config/detect.toml (threshold, NMS, merging, mirror).
fn shipped_detector_config() -> DetectorConfig {
    let text = std::fs::read_to_string(root().join("config/detect.toml")).unwrap();
    let value: toml::Value = toml::from_str(&text).unwrap();
    value["detector"].clone().try_into().unwrap()
}

#[test]
fn shipped_model_finds_the_objects_of_fresh_scenes_with_tight_boxes() {
    let shipped = shipped_detector_config();
    let detector = shipped_model(DetectorConfig {
        // Everything down to 0.001 for the AP curve, as `experiment detect` runs it.
        confidence_threshold: 0.001,
        max_detections: 300,
        ..shipped.clone()
    });
    finds_the_objects_of_fresh_scenes(detector, &shipped, &SHIPPED_300);
}

/// The localisation chain's int8 model (config/locate.toml's `detector_model`, with the
/// shipped settings and no mirror pass), against its own held-out figures.
#[test]
fn int8_model_finds_the_objects_of_fresh_scenes_with_tight_boxes() {
    let int8 = DetectorConfig {
        flip_test: false,
        ..shipped_detector_config()
    };
    let detector = YoloDetector::load(
        &root().join("models/shapes_yolov8n_int8.onnx"),
        DetectorConfig {
            confidence_threshold: 0.001,
            max_detections: 300,
            ..int8.clone()
        },
        &OnnxConfig::default(),
    )
    .unwrap();
    finds_the_objects_of_fresh_scenes(detector, &int8, &INT8_300);
}

/// `detector` (at threshold 0.001) on 20 fresh scenes, at `operating`'s threshold, against the
/// figures of its 300 held-out scenes.
fn finds_the_objects_of_fresh_scenes(
    mut detector: YoloDetector,
    operating: &DetectorConfig,
    figures: &Figures300,
) {
    let renderer = tabletop_renderer();
    let config = DetectionEvalConfig {
        scenes: 20,
        seed: 9_200_000,
        operating_confidence: operating.confidence_threshold,
        ..DetectionEvalConfig::default()
    };
    let report = evaluate(&mut detector, &renderer, &config, |_, _| {}).unwrap();
    println!("{}", stereograsp::experiment::detection::markdown(&report));
    assert!(report.objects >= 120, "{} objects", report.objects);
    // Recall: the evaluation measured `figures.recall` on 300 scenes. Here about 160 objects are
    // counted, but each scene's two views see the same objects, so the misses come in
    // correlated pairs: take half the count as the number of independent trials. A recall that
    // good then falls below that - 3 sqrt(r (1 - r) / n) with probability < 0.2 % (the
    // 1 / n covers the count's rounding).
    let n = report.objects as f64 / 2.0;
    let r = figures.recall;
    let min_recall = r - 3.0 * (r * (1.0 - r) / n).sqrt() - 1.0 / n;
    assert!(
        report.recall >= min_recall,
        "recall {:.3} < {min_recall:.3}; misses: {:?}",
        report.recall,
        report.misses
    );
    // Precision is a share of the detections (halved the same way).
    let detections = (report.found + report.false_positives) as f64;
    let nd = detections / 2.0;
    let p = figures.precision;
    let min_precision = p - 3.0 * (p * (1.0 - p) / nd).sqrt() - 1.0 / nd;
    assert!(
        report.precision >= min_precision,
        "precision {:.3} < {min_precision:.3}",
        report.precision
    );
    // Wrong-class detections (cones taken for cylinders and back: the model's weak point) as a
    // share of the detections, bounded the same way.
    let w = figures.wrong_class_share;
    let max_wrong = w + 3.0 * (w * (1.0 - w) / nd).sqrt() + 1.0 / nd;
    assert!(
        report.wrong_class as f64 / detections <= max_wrong,
        "{} wrong-class detections of {detections}",
        report.wrong_class
    );
    // Box edges of unoccluded objects: the median edge error is a stable statistic (hundreds of
    // edges); allow half a pixel over the 300-scene median, and a pixel over its p95 (a tail
    // quantile of a few hundred edges moves by about a pixel between samples).
    let e = &report.unoccluded_edge_errors;
    assert!(e.boxes >= 20, "{} unoccluded boxes", e.boxes);
    assert!(
        e.median_px <= figures.median_edge_px + 0.5,
        "median edge error {:.2} px",
        e.median_px
    );
    assert!(
        e.p95_px <= figures.p95_edge_px + 1.0,
        "p95 edge error {:.2} px",
        e.p95_px
    );
}

/// With the mirror pass on, the detector is symmetric: the detections of the mirrored image are
/// the mirrored detections of the image (both runs see the same two tensors, mirrored; only the
/// order of float sums differs). A wrong mapping of the mirror's boxes (off by a pixel, or x
/// not reflected) breaks this by pixels.
#[test]
fn the_mirror_pass_makes_detection_mirror_symmetric() {
    let renderer = tabletop_renderer();
    let image = renderer.render(9_250_000).unwrap().left.image;
    let mirrored = image::imageops::flip_horizontal(&image);
    let mut detector = shipped_model(DetectorConfig {
        flip_test: true,
        merge_iou: 0.6,
        ..DetectorConfig::default()
    });
    let direct = detector.detect(&image).unwrap();
    let of_mirror = detector.detect(&mirrored).unwrap();
    assert!(direct.len() >= 3, "{direct:?}");
    assert_eq!(direct.len(), of_mirror.len(), "{direct:?} vs {of_mirror:?}");
    // The image's x edges at -0.5 and W - 0.5: x mirrors to W - 1 - x.
    let w = image.width() as f64;
    for d in &direct {
        let b = d.box_px;
        let expected = [w - 1.0 - b[2], b[1], w - 1.0 - b[0], b[3]];
        let m = of_mirror
            .iter()
            .filter(|m| m.class_id == d.class_id)
            .max_by(|a, b| iou(&a.box_px, &expected).total_cmp(&iou(&b.box_px, &expected)))
            .unwrap_or_else(|| panic!("no mirrored twin of {d:?} in {of_mirror:?}"));
        assert!((m.confidence - d.confidence).abs() < 1e-4, "{m:?} vs {d:?}");
        for (a, e) in m.box_px.iter().zip(expected) {
            assert!(
                (a - e).abs() < 1e-3,
                "{:?} vs mirrored {expected:?}",
                m.box_px
            );
        }
    }
}

/// With merging on, a detection's box does not depend on the threshold it passed: the shipped
/// detector gives exactly the detections that the 0.001 run of `experiment detect` (whose
/// threshold sweep and box errors models/README.md reports) has at or above that threshold.
#[test]
fn shipped_detections_are_the_low_threshold_run_cut_at_the_threshold() {
    let renderer = tabletop_renderer();
    let shipped = shipped_detector_config();
    assert!(shipped.merge_iou > 0.0);
    let mut at_threshold = shipped_model(shipped.clone());
    let mut everything = shipped_model(DetectorConfig {
        confidence_threshold: 0.001,
        max_detections: 300,
        ..shipped.clone()
    });
    for seed in [9_260_000, 9_260_001] {
        let image = renderer.render(seed).unwrap().left.image;
        let direct = at_threshold.detect(&image).unwrap();
        let cut: Vec<_> = everything
            .detect(&image)
            .unwrap()
            .into_iter()
            .filter(|d| d.confidence >= shipped.confidence_threshold)
            .collect();
        assert!(!direct.is_empty());
        assert_eq!(direct, cut, "scene {seed}");
    }
}

/// A model's figures on the 300 held-out scenes at its operating threshold (models/README.md).
struct Figures300 {
    recall: f64,
    precision: f64,
    /// Wrong-class detections as a share of the detections.
    wrong_class_share: f64,
    median_edge_px: f64,
    p95_edge_px: f64,
}

/// `stereograsp experiment detect --scenes 300 --seed 7000000`: 289 wrong-class detections of
/// 3077.
const SHIPPED_300: Figures300 = Figures300 {
    recall: 0.976,
    precision: 0.830,
    wrong_class_share: 0.0939,
    median_edge_px: 0.63,
    p95_edge_px: 2.87,
};

/// `stereograsp experiment detect --scenes 300 --seed 7000000 --model
/// models/shapes_yolov8n_int8.onnx --no-mirror`: 205 wrong-class detections of 2920.
const INT8_300: Figures300 = Figures300 {
    recall: 0.959,
    precision: 0.860,
    wrong_class_share: 0.0702,
    median_edge_px: 0.77,
    p95_edge_px: 3.45,
};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_stereograsp"))
}

/// Runs `stereograsp detect <args> --json JSON` from the repository root (where the default
/// config lives) and returns the JSON it wrote.
fn detect(args: &[&std::ffi::OsStr], json: &std::path::Path) -> serde_json::Value {
    let out = bin()
        .current_dir(root())
        .arg("detect")
        .args(args)
        .arg("--json")
        .arg(json)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&std::fs::read(json).unwrap()).unwrap()
}

#[test]
fn detect_command_writes_detections_and_pairs() {
    let dir = tempfile::tempdir().unwrap();
    let scene_dir = dir.path().join("a scene");
    let out = bin()
        .args(["render", "--seed", "9300001"])
        .arg("--scene")
        .arg(root().join("config/scenes/tabletop.toml"))
        .arg("--out")
        .arg(&scene_dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    let json = dir.path().join("one image.json");
    let overlay = dir.path().join("one image.png");
    let left = scene_dir.join("left.png");
    let v = detect(
        &[
            "--image".as_ref(),
            left.as_os_str(),
            "--overlay".as_ref(),
            overlay.as_os_str(),
        ],
        &json,
    );
    let detections = v["detections"].as_array().unwrap();
    assert!(!detections.is_empty());
    for d in detections {
        assert!(["cylinder", "cone", "cube"].contains(&d["class"].as_str().unwrap()));
        assert!(
            d["confidence"].as_f64().unwrap()
                >= shipped_detector_config().confidence_threshold as f64 - 1e-6
        );
        let b: Vec<f64> = d["box_px"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        assert!(b.len() == 4 && b[0] < b[2] && b[1] < b[3] && b[0] >= -0.5 && b[2] <= 1279.5);
    }
    assert!(image::open(&overlay).is_ok());

    let json = dir.path().join("pair.json");
    let (right, rig) = (scene_dir.join("right.png"), scene_dir.join("rig.toml"));
    let v = detect(
        &[
            "--left".as_ref(),
            left.as_os_str(),
            "--right".as_ref(),
            right.as_os_str(),
            "--calib".as_ref(),
            rig.as_os_str(),
        ],
        &json,
    );
    let pairs = v["pairs"].as_array().unwrap();
    assert!(!pairs.is_empty(), "{v}");
    for p in pairs {
        assert!(p["class"].is_string());
        assert_eq!(p["box_left_px"].as_array().unwrap().len(), 4);
        assert_eq!(p["box_right_px"].as_array().unwrap().len(), 4);
        assert!(p["epipolar_px"].as_f64().unwrap() <= 12.0);
    }
    assert!(v["unpaired"].is_array());
}

#[test]
fn a_missing_onnx_runtime_library_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let image = dir.path().join("grey.png");
    image::RgbImage::new(64, 48).save(&image).unwrap();
    let out = bin()
        .current_dir(root())
        .env("ORT_DYLIB_PATH", "/nonexistent/libonnxruntime.so.1.31.1")
        .arg("detect")
        .arg("--image")
        .arg(&image)
        .arg("--json")
        .arg(dir.path().join("out.json"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("/nonexistent/libonnxruntime.so.1.31.1") && err.contains("ORT_DYLIB_PATH"),
        "{err}"
    );
}

/// `experiment detect` names the model and detector settings it ran in its JSON, and
/// `--no-mirror` turns the shipped config's mirror pass off: each command's report is the one
/// the library's evaluation gives on the same scene with that setting, and the two settings
/// give different reports on it (so a flag that changed nothing would fail here).
#[test]
fn experiment_detect_reports_its_settings_and_no_mirror_turns_the_mirror_off() {
    let dir = tempfile::tempdir().unwrap();
    let renderer = tabletop_renderer();
    let shipped = shipped_detector_config();
    assert!(
        shipped.flip_test,
        "the shipped config has the mirror pass on"
    );
    let seed = 9_310_000;
    let mut edge_medians = Vec::new();
    for no_mirror in [false, true] {
        let json = dir.path().join(format!("report {no_mirror}.json"));
        let mut command = bin();
        command.current_dir(root()).args([
            "experiment",
            "detect",
            "--scenes",
            "1",
            "--seed",
            &seed.to_string(),
            "--left-only",
        ]);
        if no_mirror {
            command.arg("--no-mirror");
        }
        let out = command.arg("--json").arg(&json).output().unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
        assert_eq!(v["images"], 1);
        assert_eq!(v["detector"]["flip_test"], !no_mirror);
        assert!(v["model"]
            .as_str()
            .unwrap()
            .ends_with("shapes_yolov8n.onnx"));
        let operating = v["config"]["operating_confidence"].as_f64().unwrap();
        assert!((operating - shipped.confidence_threshold as f64).abs() < 1e-6);

        // The same evaluation in this process, with the mirror pass as the flag asks.
        let mut detector = shipped_model(DetectorConfig {
            confidence_threshold: 0.001,
            max_detections: 300,
            flip_test: !no_mirror,
            ..shipped.clone()
        });
        let config = DetectionEvalConfig {
            scenes: 1,
            seed,
            both_views: false,
            operating_confidence: shipped.confidence_threshold,
            ..DetectionEvalConfig::default()
        };
        let report = evaluate(&mut detector, &renderer, &config, |_, _| {}).unwrap();
        // Through text, as the command writes it (f32 confidences print as written).
        let expected: serde_json::Value =
            serde_json::from_str(&serde_json::to_string(&report).unwrap()).unwrap();
        for key in ["found", "false_positives", "wrong_class", "thresholds"] {
            assert_eq!(v[key], expected[key], "{key}, no_mirror {no_mirror}");
        }
        let median = v["unoccluded_edge_errors"]["median_px"].as_f64().unwrap();
        assert!((median - report.unoccluded_edge_errors.median_px).abs() < 1e-9);
        edge_medians.push(median);
    }
    assert!(
        (edge_medians[0] - edge_medians[1]).abs() > 1e-6,
        "the mirror pass changed nothing on scene {seed}: {edge_medians:?}"
    );
}

/// The localisation chain detects both views at once, one single-threaded detector per view
/// without spinning (`parallel_views`): the boxes must be those of one detector on both threads
/// taking the views in turn, on every scene.
#[test]
fn both_views_at_once_give_the_boxes_of_one_view_after_the_other() {
    use stereograsp::perception::detect::detect_stereo;
    let renderer = tabletop_renderer();
    let shipped = DetectorConfig {
        flip_test: false,
        ..shipped_detector_config()
    };
    let mut both = shipped_model(DetectorConfig {
        intra_threads: 2,
        spinning: true,
        ..shipped.clone()
    });
    let per_view = DetectorConfig {
        intra_threads: 1,
        spinning: false,
        ..shipped
    };
    let (mut left, mut right) = (
        shipped_model(per_view.clone()),
        shipped_model(per_view.clone()),
    );
    let mut boxes = 0;
    for seed in 9_300_000..9_300_003 {
        let scene = renderer.render(seed).unwrap();
        let (l, r) = (&scene.left.image, &scene.right.image);
        let in_turn = detect_stereo(&mut both, None, l, r).unwrap();
        let at_once = detect_stereo(&mut left, Some(&mut right), l, r).unwrap();
        assert_eq!(in_turn, at_once, "scene {seed}");
        boxes += in_turn.0.len() + in_turn.1.len();
    }
    // Something to compare: the scenes hold three to six objects each.
    assert!(boxes >= 12, "{boxes} boxes in three pairs");
}
