//! Object detection: the [`Detector`] trait, YOLO output decoding, non-maximum suppression,
//! whole-to-part tiling, the optional second (grasp-region) stage and left-right box pairing.
//!
//! Boxes are `[x_min, y_min, x_max, y_max]` in the project's pixel coordinates (x right, y down,
//! the centre of the top-left pixel at (0, 0)), measured at pixel edges: a box covering the whole
//! `W x H` image is `[-0.5, -0.5, W - 0.5, H - 0.5]`, the convention of the renderer's
//! `truth.json`.
//!
//! ONNX Runtime sits behind the `onnx` cargo feature in [`onnx`] alone; everything else here
//! (decoding, NMS, tiling, pairing) is plain Rust and is tested on its own.

pub mod decode;
pub mod letterbox;
pub mod nms;
#[cfg(feature = "onnx")]
pub mod onnx;
pub mod pairing;
pub mod tiling;

use std::path::PathBuf;

use image::RgbImage;
use serde::{Deserialize, Serialize};

pub use decode::OutputLayout;
pub use letterbox::Letterbox;
pub use nms::{iou, merged_boxes, nms_per_class};
pub use pairing::{
    pair_stereo_detections, PairingConfig, StereoPair, StereoPairing, UnpairedReason,
};
pub use tiling::{detect_whole_to_part, TilingConfig};

/// One detected object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    /// Index into the detector's class names.
    pub class_id: usize,
    /// The class name (`class` in JSON).
    #[serde(rename = "class")]
    pub class_name: String,
    pub confidence: f32,
    /// `[x_min, y_min, x_max, y_max]`, pixel-edge coordinates (module doc).
    pub box_px: [f64; 4],
    /// The part of the object to grasp (the second stage's box, e.g. the visible top face); the
    /// object box itself when there is no second stage.
    pub grasp_region_px: [f64; 4],
}

impl Detection {
    /// Centre of the box, pixel coordinates.
    pub fn centre_px(&self) -> [f64; 2] {
        [
            (self.box_px[0] + self.box_px[2]) / 2.0,
            (self.box_px[1] + self.box_px[3]) / 2.0,
        ]
    }

    pub fn width_px(&self) -> f64 {
        self.box_px[2] - self.box_px[0]
    }

    pub fn height_px(&self) -> f64 {
        self.box_px[3] - self.box_px[1]
    }
}

/// Thresholds and limits common to every detector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DetectorConfig {
    /// Least confidence (class score, times objectness for YOLOv5) a detection needs.
    pub confidence_threshold: f32,
    /// Boxes of one class overlapping a stronger one by more than this IoU are suppressed.
    pub iou_threshold: f32,
    /// Merge-NMS: each kept box becomes the confidence-weighted mean of the candidates of its
    /// class overlapping it by an IoU above this (0: off, the strongest box as it is).
    pub merge_iou: f32,
    /// Test-time augmentation: also run the network on the mirrored image and put both views'
    /// candidates through NMS (and merging) together. Twice the inference time; tighter boxes
    /// and fewer misses (models/README.md gives both settings' figures).
    pub flip_test: bool,
    /// Keep only these classes (names); empty: all.
    pub class_filter: Vec<String>,
    /// Most detections kept per image, strongest first.
    pub max_detections: usize,
    /// ONNX Runtime intra-op threads (0: ONNX Runtime's default, one per core).
    pub intra_threads: usize,
    /// Let ONNX Runtime's intra-op threads spin, waiting for work, between and after the
    /// graph's operators (ONNX Runtime's own default). Faster inference (the shipped model on
    /// 2 cores, 2 threads: 38-41 ms per image spinning, 54 ms not, `benches/detect.rs`), but the
    /// spinning threads hold the cores after it: the localisation chain, whose work after
    /// detection runs on the same cores, turns it off (`experiment locate`, 12 scenes: features
    /// 45-57 ms per pair after spinning detection, 31-38 ms otherwise).
    pub spinning: bool,
}

impl Default for DetectorConfig {
    fn default() -> Self {
        Self {
            confidence_threshold: 0.25,
            iou_threshold: 0.6,
            merge_iou: 0.0,
            flip_test: false,
            class_filter: Vec::new(),
            max_detections: 100,
            intra_threads: 0,
            spinning: true,
        }
    }
}

impl DetectorConfig {
    /// Checks the thresholds; `field` errors name the offending key.
    pub fn validate(&self) -> Result<(), DetectError> {
        let bad = |field: &str, problem: String| {
            Err(DetectError::Config {
                field: field.to_string(),
                problem,
            })
        };
        if !(0.0..=1.0).contains(&self.confidence_threshold) {
            return bad(
                "confidence_threshold",
                format!("expected 0..=1, found {}", self.confidence_threshold),
            );
        }
        if !(self.iou_threshold > 0.0 && self.iou_threshold <= 1.0) {
            return bad(
                "iou_threshold",
                format!("expected (0, 1], found {}", self.iou_threshold),
            );
        }
        if !(0.0..1.0).contains(&self.merge_iou) {
            return bad(
                "merge_iou",
                format!("expected 0 (off) up to below 1, found {}", self.merge_iou),
            );
        }
        if self.max_detections == 0 {
            return bad("max_detections", "expected at least 1".to_string());
        }
        Ok(())
    }
}

/// Why detection could not run.
#[derive(Debug, thiserror::Error)]
pub enum DetectError {
    #[error("ONNX Runtime library {}: {reason} (set ORT_DYLIB_PATH or run `make setup`, which installs it into .deps/onnxruntime/)", path.display())]
    Runtime { path: PathBuf, reason: String },
    #[error("{}: cannot load model: {reason}", path.display())]
    Model { path: PathBuf, reason: String },
    #[error("{}: {problem}", path.display())]
    ModelShape { path: PathBuf, problem: String },
    #[error("{}: inference failed: {reason}", path.display())]
    Inference { path: PathBuf, reason: String },
    #[error("detector config: field `{field}`: {problem}")]
    Config { field: String, problem: String },
    #[error("image is {width}x{height}: too small to detect in")]
    EmptyImage { width: u32, height: u32 },
}

/// Something that finds objects in an RGB image. `Send`, so that the two views of a stereo
/// pair can be detected on two threads ([`detect_stereo`]).
pub trait Detector: Send {
    /// The class names, indexed by `Detection::class_id`.
    fn class_names(&self) -> &[String];

    /// Detections in `image`, strongest first, after thresholds and NMS.
    fn detect(&mut self, image: &RgbImage) -> Result<Vec<Detection>, DetectError>;
}

/// Detects in both images of a stereo pair. With a detector for each view, the two run at once
/// on two threads: on few cores one inference with half the threads each is faster than two
/// with all of them one after the other (the shipped model on 2 cores: 64 ms per image on one
/// thread, 38 ms on two, `benches/detect.rs`). With one detector, left then right.
pub fn detect_stereo(
    left_detector: &mut dyn Detector,
    right_detector: Option<&mut dyn Detector>,
    left: &RgbImage,
    right: &RgbImage,
) -> Result<(Vec<Detection>, Vec<Detection>), DetectError> {
    match right_detector {
        None => Ok((left_detector.detect(left)?, left_detector.detect(right)?)),
        Some(right_detector) => {
            let (found_left, found_right) = std::thread::scope(|scope| {
                let other = scope.spawn(|| right_detector.detect(right));
                let mine = left_detector.detect(left);
                // A panic on the other thread is re-raised here as it would have been in line.
                let theirs = other
                    .join()
                    .unwrap_or_else(|panic| std::panic::resume_unwind(panic));
                (mine, theirs)
            });
            Ok((found_left?, found_right?))
        }
    }
}

/// Runs `object` on the image, then, when given, `region` on each object's crop (the box grown
/// by `margin` of its size on every side): the region detector's strongest box, mapped back into
/// the image and clipped to the object box, becomes the detection's `grasp_region_px`. Without a
/// region detector, or when it finds nothing in a crop, the region is the object box.
pub fn detect_two_stage(
    object: &mut dyn Detector,
    region: Option<&mut dyn Detector>,
    image: &RgbImage,
    margin: f64,
) -> Result<Vec<Detection>, DetectError> {
    let mut detections = object.detect(image)?;
    let Some(region) = region else {
        return Ok(detections);
    };
    for d in &mut detections {
        let Some(crop) = tiling::Crop::around(&d.box_px, margin, image.width(), image.height())
        else {
            continue;
        };
        let sub = crop.extract(image);
        let found = region.detect(&sub)?;
        if let Some(best) = found.first() {
            let b = crop.to_image(&best.box_px);
            let clipped = [
                b[0].max(d.box_px[0]),
                b[1].max(d.box_px[1]),
                b[2].min(d.box_px[2]),
                b[3].min(d.box_px[3]),
            ];
            if clipped[2] > clipped[0] && clipped[3] > clipped[1] {
                d.grasp_region_px = clipped;
            }
        }
    }
    Ok(detections)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Returns fixed boxes, whatever the image (the detectors' own tests run real models; this
    /// tests how the second stage maps crop boxes back).
    struct Fixed {
        boxes: Vec<[f64; 4]>,
        seen: Vec<(u32, u32)>,
        names: Vec<String>,
    }

    impl Detector for Fixed {
        fn class_names(&self) -> &[String] {
            &self.names
        }
        fn detect(&mut self, image: &RgbImage) -> Result<Vec<Detection>, DetectError> {
            self.seen.push((image.width(), image.height()));
            Ok(self
                .boxes
                .iter()
                .map(|&b| Detection {
                    class_id: 0,
                    class_name: self.names[0].clone(),
                    confidence: 0.9,
                    box_px: b,
                    grasp_region_px: b,
                })
                .collect())
        }
    }

    #[test]
    fn the_second_stage_box_is_mapped_from_the_crop_and_clipped_to_the_object() {
        let image = RgbImage::new(640, 480);
        let mut object = Fixed {
            boxes: vec![[99.5, 99.5, 199.5, 299.5]],
            seen: Vec::new(),
            names: vec!["cylinder".into()],
        };
        // In crop coordinates: the crop starts at (100 - 10, 100 - 20) = (90, 80) with a 10 %
        // margin; the region's box runs past the object's bottom and is clipped to it.
        let mut region = Fixed {
            boxes: vec![[20.0, 10.0, 80.0, 400.0]],
            seen: Vec::new(),
            names: vec!["top".into()],
        };
        let found = detect_two_stage(&mut object, Some(&mut region), &image, 0.1).unwrap();
        assert_eq!(region.seen, vec![(120, 240)]);
        assert_eq!(found[0].box_px, [99.5, 99.5, 199.5, 299.5]);
        assert_eq!(found[0].grasp_region_px, [110.0, 99.5, 170.0, 299.5]);
    }

    #[test]
    fn a_merge_iou_of_one_or_more_is_refused_by_name() {
        let config = DetectorConfig {
            merge_iou: 1.0,
            ..DetectorConfig::default()
        };
        let err = config.validate().unwrap_err().to_string();
        assert!(err.contains("`merge_iou`"), "{err}");
        assert!(DetectorConfig {
            merge_iou: 0.6,
            ..DetectorConfig::default()
        }
        .validate()
        .is_ok());
    }

    #[test]
    fn without_a_second_stage_the_region_is_the_object_box() {
        let image = RgbImage::new(64, 64);
        let mut object = Fixed {
            boxes: vec![[9.5, 9.5, 19.5, 19.5]],
            seen: Vec::new(),
            names: vec!["cube".into()],
        };
        let found = detect_two_stage(&mut object, None, &image, 0.1).unwrap();
        assert_eq!(found[0].grasp_region_px, found[0].box_px);
    }
}
