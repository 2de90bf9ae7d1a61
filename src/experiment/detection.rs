//! Detector accuracy on rendered scenes with ground truth: mAP50, recall and precision at the
//! detector's threshold, box-edge errors, wrong-class detections and latency.
//!
//! Which truth counts:
//! - an object of a detector class (cylinder, cone, cube) whose visible share in the view is at
//!   least [`DetectionEvalConfig::min_visible_fraction`] must be found (it counts for recall);
//! - a more hidden one (heavily occluded, or mostly outside the image) is "ignored": a detection
//!   on it is neither a true nor a false positive (PASCAL VOC's "difficult" rule);
//! - distractors are background: a detection on one is a false positive.
//!
//! Matching, per image and class, strongest detection first: a detection takes the unmatched
//! truth box of its class with the highest IoU, if at least `match_iou`; else it is a false
//! positive (counted as "wrong class" when it overlaps a truth object of another class by at
//! least `match_iou`). AP is the area under the interpolated precision-recall curve sampled at
//! 101 recall points (COCO's and Ultralytics' rule), at IoU 0.5; mAP50 is its mean over classes.
//!
//! Box accuracy is measured on "unoccluded" objects (visible share at least
//! `unoccluded_fraction`: nothing in front and not cut by the border) matched at the operating
//! threshold: the four edge errors against the truth box of the visible pixels.

use std::time::Instant;

use serde::Serialize;

use crate::io::truth::{ObjectClass, Truth, TruthObject};
use crate::perception::detect::{iou, Detection, Detector};
use crate::sim::dataset::YOLO_CLASSES;
use crate::sim::{Renderer, SimError};

/// Settings of [`evaluate`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DetectionEvalConfig {
    pub scenes: u32,
    /// Scene `i` is rendered with seed `seed + i`.
    pub seed: u64,
    /// Evaluate the right view too (each scene gives two images).
    pub both_views: bool,
    pub min_visible_fraction: f64,
    pub unoccluded_fraction: f64,
    pub match_iou: f64,
    /// The operating point: recall, precision and box errors use detections at or above it.
    /// The detector itself should run with a much lower threshold so the AP curve is complete.
    pub operating_confidence: f32,
    /// Box-edge error bound for the "within" share, pixels.
    pub edge_tolerance_px: f64,
}

impl Default for DetectionEvalConfig {
    fn default() -> Self {
        Self {
            scenes: 300,
            seed: 7_000_000,
            both_views: true,
            min_visible_fraction: 0.5,
            unoccluded_fraction: 0.98,
            match_iou: 0.5,
            operating_confidence: 0.25,
            edge_tolerance_px: 3.0,
        }
    }
}

/// Per-class figures.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ClassReport {
    pub class: String,
    pub ap50: f64,
    pub objects: u64,
    pub found: u64,
    pub recall: f64,
    pub false_positives: u64,
    pub precision: f64,
}

/// Distribution of absolute box-edge errors, pixels.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct EdgeErrors {
    pub boxes: u64,
    pub median_px: f64,
    pub p95_px: f64,
    pub max_px: f64,
    /// Share of boxes whose four edges are all within the tolerance.
    pub all_edges_within_tolerance: f64,
    /// Mean signed error (detection minus truth) of the left, top, right and bottom edges: a
    /// bias the network learnt, or a coordinate-convention error, shows here.
    pub mean_signed_px: [f64; 4],
    pub tolerance_px: f64,
}

/// Recall and precision at one confidence threshold (all classes).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ThresholdRow {
    pub confidence: f32,
    pub recall: f64,
    pub precision: f64,
    pub f1: f64,
}

/// The thresholds of the sweep in [`DetectionReport::thresholds`].
pub const SWEEP: [f32; 12] = [
    0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.5, 0.6, 0.7, 0.8,
];

/// A missed object, for looking at.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Miss {
    pub scene_seed: u64,
    pub view: &'static str,
    pub class: String,
    pub box_px: [f64; 4],
    pub visible_fraction: f64,
    /// Best confidence among same-class detections overlapping it by at least `match_iou`, if
    /// any (below the operating threshold).
    pub best_confidence: Option<f32>,
}

/// Everything [`evaluate`] measured.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct DetectionReport {
    pub config: Option<DetectionEvalConfig>,
    pub scene_config: String,
    pub images: u64,
    pub map50: f64,
    pub recall: f64,
    pub precision: f64,
    pub objects: u64,
    pub found: u64,
    pub false_positives: u64,
    pub wrong_class: u64,
    pub ignored_detections: u64,
    pub classes: Vec<ClassReport>,
    pub unoccluded_edge_errors: EdgeErrors,
    pub mean_inference_ms: f64,
    /// Recall and precision over a sweep of thresholds ([`SWEEP`]): greedy matching in order of
    /// confidence makes the matches above a threshold the same as when matching those alone.
    /// Pick an operating point on scenes other than the ones reported.
    pub thresholds: Vec<ThresholdRow>,
    pub misses: Vec<Miss>,
}

#[derive(Clone, Copy)]
struct Scored {
    confidence: f32,
    true_positive: bool,
}

fn class_index(class: ObjectClass) -> Option<usize> {
    YOLO_CLASSES.iter().position(|&c| c == class)
}

/// Renders the scenes, runs `detector` on each view and measures it (module doc).
/// `progress(done, total)` is called after each scene.
pub fn evaluate(
    detector: &mut dyn Detector,
    renderer: &Renderer,
    config: &DetectionEvalConfig,
    mut progress: impl FnMut(u32, u32),
) -> Result<DetectionReport, EvalError> {
    let names = detector.class_names().to_vec();
    // The detector's class ids must name our classes.
    let class_of_id: Vec<Option<usize>> = names
        .iter()
        .map(|n| YOLO_CLASSES.iter().position(|c| c.name() == n))
        .collect();
    if class_of_id.iter().all(Option::is_none) {
        return Err(EvalError::Classes(names));
    }
    let nc = YOLO_CLASSES.len();
    let mut scored: Vec<Vec<Scored>> = vec![Vec::new(); nc];
    let mut objects = vec![0u64; nc];
    let mut found = vec![0u64; nc];
    let mut false_pos = vec![0u64; nc];
    let mut wrong_class = 0u64;
    let mut ignored = 0u64;
    let mut edge_errors: Vec<f64> = Vec::new();
    let mut boxes_within = 0u64;
    let mut boxes_measured = 0u64;
    let mut signed_sum = [0.0f64; 4];
    let mut misses = Vec::new();
    let mut inference_s = 0.0;
    let mut images = 0u64;

    for i in 0..config.scenes {
        let seed = config.seed.wrapping_add(i as u64);
        let scene = renderer.render(seed)?;
        let views: &[(&'static str, bool)] = if config.both_views {
            &[("left", true), ("right", false)]
        } else {
            &[("left", true)]
        };
        for &(view_name, left) in views {
            let view = if left { &scene.left } else { &scene.right };
            let start = Instant::now();
            let detections = detector.detect(&view.image)?;
            inference_s += start.elapsed().as_secs_f64();
            images += 1;
            let outcome = match_image(&scene.truth, left, &detections, &class_of_id, config);
            for (k, n) in outcome.objects.iter().enumerate() {
                objects[k] += n;
            }
            for (k, d) in outcome.scored {
                if let Some(list) = scored.get_mut(k) {
                    list.push(d);
                }
                if d.confidence >= config.operating_confidence {
                    if d.true_positive {
                        found[k] += 1;
                    } else {
                        false_pos[k] += 1;
                    }
                }
            }
            wrong_class += outcome.wrong_class_at_operating;
            ignored += outcome.ignored_at_operating;
            for errors in outcome.unoccluded_edges {
                boxes_measured += 1;
                if errors.iter().all(|e| e.abs() <= config.edge_tolerance_px) {
                    boxes_within += 1;
                }
                for (sum, e) in signed_sum.iter_mut().zip(errors) {
                    *sum += e;
                }
                edge_errors.extend(errors.map(f64::abs));
            }
            for (object, best) in outcome.missed {
                misses.push(Miss {
                    scene_seed: seed,
                    view: view_name,
                    class: object.class.name().to_string(),
                    box_px: if left {
                        object.box_left_px
                    } else {
                        object.box_right_px
                    }
                    .unwrap_or_default(),
                    visible_fraction: if left {
                        object.visible_fraction_left
                    } else {
                        object.visible_fraction_right
                    },
                    best_confidence: best,
                });
            }
        }
        progress(i + 1, config.scenes);
    }

    let classes: Vec<ClassReport> = (0..nc)
        .map(|k| {
            let ap = average_precision(&scored[k], objects[k]);
            ClassReport {
                class: YOLO_CLASSES[k].name().to_string(),
                ap50: ap,
                objects: objects[k],
                found: found[k],
                recall: ratio(found[k], objects[k]),
                false_positives: false_pos[k],
                precision: ratio(found[k], found[k] + false_pos[k]),
            }
        })
        .collect();
    let total_objects: u64 = objects.iter().sum();
    let total_found: u64 = found.iter().sum();
    let total_fp: u64 = false_pos.iter().sum();
    edge_errors.sort_by(f64::total_cmp);
    let thresholds = SWEEP
        .iter()
        .map(|&t| {
            let (tp, fp) = scored.iter().flatten().fold((0u64, 0u64), |(tp, fp), s| {
                match (s.confidence >= t, s.true_positive) {
                    (true, true) => (tp + 1, fp),
                    (true, false) => (tp, fp + 1),
                    _ => (tp, fp),
                }
            });
            let total: u64 = objects.iter().sum();
            let (recall, precision) = (ratio(tp, total), ratio(tp, tp + fp));
            ThresholdRow {
                confidence: t,
                recall,
                precision,
                f1: if recall + precision > 0.0 {
                    2.0 * recall * precision / (recall + precision)
                } else {
                    0.0
                },
            }
        })
        .collect();
    Ok(DetectionReport {
        config: Some(config.clone()),
        scene_config: renderer.config().name.clone(),
        images,
        map50: classes.iter().map(|c| c.ap50).sum::<f64>() / nc as f64,
        recall: ratio(total_found, total_objects),
        precision: ratio(total_found, total_found + total_fp),
        objects: total_objects,
        found: total_found,
        false_positives: total_fp,
        wrong_class,
        ignored_detections: ignored,
        classes,
        unoccluded_edge_errors: EdgeErrors {
            boxes: boxes_measured,
            median_px: quantile(&edge_errors, 0.5),
            p95_px: quantile(&edge_errors, 0.95),
            max_px: edge_errors.last().copied().unwrap_or(0.0),
            all_edges_within_tolerance: ratio(boxes_within, boxes_measured),
            mean_signed_px: signed_sum.map(|s| {
                if boxes_measured > 0 {
                    s / boxes_measured as f64
                } else {
                    0.0
                }
            }),
            tolerance_px: config.edge_tolerance_px,
        },
        mean_inference_ms: if images > 0 {
            inference_s * 1e3 / images as f64
        } else {
            0.0
        },
        thresholds,
        misses,
    })
}

/// Why the evaluation could not run.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error(transparent)]
    Render(#[from] SimError),
    #[error(transparent)]
    Detect(#[from] crate::perception::detect::DetectError),
    #[error("the detector's classes {0:?} include none of cylinder, cone, cube")]
    Classes(Vec<String>),
}

struct ImageOutcome<'a> {
    /// Objects that count, per class.
    objects: Vec<u64>,
    /// Every detection of a known class with its verdict.
    scored: Vec<(usize, Scored)>,
    wrong_class_at_operating: u64,
    ignored_at_operating: u64,
    /// Signed edge errors `[left, top, right, bottom]` (detection minus truth) of unoccluded
    /// objects matched at the operating threshold.
    unoccluded_edges: Vec<[f64; 4]>,
    missed: Vec<(&'a TruthObject, Option<f32>)>,
}

fn match_image<'a>(
    truth: &'a Truth,
    left: bool,
    detections: &[Detection],
    class_of_id: &[Option<usize>],
    config: &DetectionEvalConfig,
) -> ImageOutcome<'a> {
    let nc = YOLO_CLASSES.len();
    struct Target<'a> {
        object: &'a TruthObject,
        class: Option<usize>,
        bbox: [f64; 4],
        counts: bool,
        unoccluded: bool,
        matched_at_operating: bool,
        matched: bool,
        best_confidence: Option<f32>,
    }
    let mut targets: Vec<Target> = truth
        .objects
        .iter()
        .filter_map(|o| {
            let (bbox, fraction) = if left {
                (o.box_left_px, o.visible_fraction_left)
            } else {
                (o.box_right_px, o.visible_fraction_right)
            };
            bbox.map(|b| Target {
                object: o,
                class: class_index(o.class),
                bbox: b,
                counts: class_index(o.class).is_some() && fraction >= config.min_visible_fraction,
                unoccluded: fraction >= config.unoccluded_fraction,
                matched_at_operating: false,
                matched: false,
                best_confidence: None,
            })
        })
        .collect();
    let mut objects = vec![0u64; nc];
    for t in &targets {
        if let (true, Some(k)) = (t.counts, t.class) {
            objects[k] += 1;
        }
    }
    let mut order: Vec<&Detection> = detections.iter().collect();
    order.sort_by(|a, b| b.confidence.total_cmp(&a.confidence));
    let mut scored = Vec::new();
    let mut wrong_class = 0;
    let mut ignored = 0;
    let mut edges = Vec::new();
    for d in order {
        let Some(Some(k)) = class_of_id.get(d.class_id).copied() else {
            continue;
        };
        let operating = d.confidence >= config.operating_confidence;
        let best = targets
            .iter_mut()
            .filter(|t| t.class == Some(k) && !t.matched)
            .map(|t| (iou(&t.bbox, &d.box_px), t))
            .filter(|(v, _)| *v >= config.match_iou)
            .max_by(|a, b| a.0.total_cmp(&b.0));
        match best {
            Some((_, t)) => {
                t.matched = true;
                t.best_confidence = Some(t.best_confidence.unwrap_or(0.0).max(d.confidence));
                if t.counts {
                    scored.push((
                        k,
                        Scored {
                            confidence: d.confidence,
                            true_positive: true,
                        },
                    ));
                    if operating {
                        t.matched_at_operating = true;
                        if t.unoccluded {
                            edges.push([
                                d.box_px[0] - t.bbox[0],
                                d.box_px[1] - t.bbox[1],
                                d.box_px[2] - t.bbox[2],
                                d.box_px[3] - t.bbox[3],
                            ]);
                        }
                    }
                } else if operating {
                    ignored += 1;
                }
            }
            None => {
                scored.push((
                    k,
                    Scored {
                        confidence: d.confidence,
                        true_positive: false,
                    },
                ));
                if operating
                    && targets.iter().any(|t| {
                        t.class.is_some_and(|c| c != k)
                            && iou(&t.bbox, &d.box_px) >= config.match_iou
                    })
                {
                    wrong_class += 1;
                }
            }
        }
    }
    let missed = targets
        .iter()
        .filter(|t| t.counts && !t.matched_at_operating)
        .map(|t| (t.object, t.best_confidence))
        .collect();
    ImageOutcome {
        objects,
        scored,
        wrong_class_at_operating: wrong_class,
        ignored_at_operating: ignored,
        unoccluded_edges: edges,
        missed,
    }
}

/// AP: the precision envelope (precision made non-increasing from high recall down) sampled at
/// the 101 recall points 0, 0.01, ..., 1 and averaged.
fn average_precision(scored: &[Scored], objects: u64) -> f64 {
    if objects == 0 {
        return 0.0;
    }
    let mut list = scored.to_vec();
    list.sort_by(|a, b| b.confidence.total_cmp(&a.confidence));
    let mut tp = 0u64;
    let mut curve: Vec<(f64, f64)> = Vec::with_capacity(list.len());
    for (i, s) in list.iter().enumerate() {
        if s.true_positive {
            tp += 1;
        }
        curve.push((tp as f64 / objects as f64, tp as f64 / (i + 1) as f64));
    }
    // Envelope from the right.
    for i in (0..curve.len().saturating_sub(1)).rev() {
        curve[i].1 = curve[i].1.max(curve[i + 1].1);
    }
    (0..=100)
        .map(|r| {
            let recall = r as f64 / 100.0;
            curve
                .iter()
                .find(|(rec, _)| *rec >= recall - 1e-12)
                .map_or(0.0, |(_, p)| *p)
        })
        .sum::<f64>()
        / 101.0
}

fn ratio(a: u64, b: u64) -> f64 {
    if b > 0 {
        a as f64 / b as f64
    } else {
        0.0
    }
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

/// The report as a Markdown table.
pub fn markdown(report: &DetectionReport) -> String {
    let mut s = format!(
        "Detector on {} images of `{}`: mAP50 {:.3}, recall {:.3}, precision {:.3} ({} of {} objects, {} false positives, {} wrong class); mean inference {:.1} ms\n\n",
        report.images,
        report.scene_config,
        report.map50,
        report.recall,
        report.precision,
        report.found,
        report.objects,
        report.false_positives,
        report.wrong_class,
        report.mean_inference_ms
    );
    s.push_str("| class | AP50 | objects | found | recall | false pos. | precision |\n");
    s.push_str("|---|---|---|---|---|---|---|\n");
    for c in &report.classes {
        s.push_str(&format!(
            "| {} | {:.3} | {} | {} | {:.3} | {} | {:.3} |\n",
            c.class, c.ap50, c.objects, c.found, c.recall, c.false_positives, c.precision
        ));
    }
    s.push_str("\n| threshold | recall | precision | F1 |\n|---|---|---|---|\n");
    for t in &report.thresholds {
        s.push_str(&format!(
            "| {:.2} | {:.3} | {:.3} | {:.3} |\n",
            t.confidence, t.recall, t.precision, t.f1
        ));
    }
    let e = &report.unoccluded_edge_errors;
    s.push_str(&format!(
        "\nBox edges of {} unoccluded objects: median {:.2} px, p95 {:.2} px, max {:.2} px; all four edges within {} px: {:.1} %\n",
        e.boxes,
        e.median_px,
        e.p95_px,
        e.max_px,
        e.tolerance_px,
        e.all_edges_within_tolerance * 100.0
    ));
    let [l, t, r, b] = e.mean_signed_px;
    s.push_str(&format!(
        "Mean signed edge errors (detection minus truth; x right, y down): left {l:+.2}, top {t:+.2}, right {r:+.2}, bottom {b:+.2} px\n"
    ));
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(confidence: f32, true_positive: bool) -> Scored {
        Scored {
            confidence,
            true_positive,
        }
    }

    #[test]
    fn perfect_detections_give_ap_one() {
        let list = [s(0.9, true), s(0.8, true)];
        assert!((average_precision(&list, 2) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn half_the_objects_found_cleanly_gives_about_half() {
        // Recall reaches 0.5 at precision 1; beyond it precision is 0: 51 of 101 points.
        let list = [s(0.9, true)];
        assert!((average_precision(&list, 2) - 51.0 / 101.0).abs() < 1e-12);
    }

    #[test]
    fn a_false_positive_ranked_first_lowers_ap() {
        let list = [s(0.95, false), s(0.9, true)];
        // Precision 0.5 at recall 1 everywhere on the envelope.
        assert!((average_precision(&list, 1) - 0.5).abs() < 1e-12);
    }
}
