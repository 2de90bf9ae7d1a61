//! Decoding the raw output tensor of an Ultralytics YOLO export into candidate boxes.
//!
//! Three layouts, told apart by the output shape and the number of classes `nc`:
//! - YOLOv5: `[1, N, 5 + nc]`, rows `cx, cy, w, h, objectness, class scores...`; the confidence
//!   of class `c` is `objectness * score_c`;
//! - YOLOv8 / YOLO11: `[1, 4 + nc, N]`, columns `cx, cy, w, h, class scores...` (no objectness);
//! - end-to-end exports with NMS inside the graph: `[1, K, 6]`, rows
//!   `x_min, y_min, x_max, y_max, score, class`.
//!
//! Coordinates are in network-input pixels (see [`super::letterbox`]); scores are already
//! probabilities (the exports apply the sigmoid).

use serde::{Deserialize, Serialize};

/// The layout of a model's output tensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OutputLayout {
    /// `[1, N, 5 + nc]`.
    YoloV5,
    /// `[1, 4 + nc, N]`.
    YoloV8,
    /// `[1, K, 6]`, NMS done in the graph.
    EndToEnd,
}

impl OutputLayout {
    /// The layout of an output of `shape` for `nc` classes (when known from the model's
    /// metadata or config), or why none fits. A shape that fits both YOLOv5 and end-to-end
    /// (`[1, N, 6]` with one class) is read as end-to-end only when `end_to_end_hint` says so
    /// (Ultralytics writes `end2end` or `nms` into the metadata of such exports).
    pub fn infer(shape: &[i64], nc: Option<usize>, end_to_end_hint: bool) -> Result<Self, String> {
        let dims: Vec<i64> = shape.to_vec();
        let [b, d1, d2] = dims[..] else {
            return Err(format!(
                "output has shape {shape:?}; expected rank 3: [1, 4+nc, N] (YOLOv8/11), [1, N, 5+nc] (YOLOv5) or [1, K, 6] (end-to-end)"
            ));
        };
        if b != 1 || d1 <= 0 || d2 <= 0 {
            return Err(format!(
                "output has shape {shape:?}; expected a batch of 1 and fixed positive sizes"
            ));
        }
        let (d1, d2) = (d1 as usize, d2 as usize);
        let v8 = |nc: usize| d1 == 4 + nc;
        let v5 = |nc: usize| d2 == 5 + nc;
        match nc {
            Some(nc) => {
                if end_to_end_hint && d2 == 6 {
                    return Ok(Self::EndToEnd);
                }
                match (v8(nc), v5(nc)) {
                    (true, false) => Ok(Self::YoloV8),
                    (false, true) => Ok(Self::YoloV5),
                    // Both fit (e.g. [1, 7, 8] for three classes): anchors outnumber channels.
                    (true, true) if d2 > d1 => Ok(Self::YoloV8),
                    (true, true) => Ok(Self::YoloV5),
                    (false, false) if d2 == 6 => Ok(Self::EndToEnd),
                    (false, false) => Err(format!(
                        "output has shape {shape:?}, which fits no layout for {nc} classes: expected [1, {}, N], [1, N, {}] or [1, K, 6]",
                        4 + nc,
                        5 + nc
                    )),
                }
            }
            // Without class names: anchors outnumber channels by far in YOLOv5/8 outputs.
            None => {
                if end_to_end_hint && d2 == 6 {
                    Ok(Self::EndToEnd)
                } else if d1 > 4 && d2 > d1 {
                    Ok(Self::YoloV8)
                } else if d2 > 5 && d1 > d2 {
                    Ok(Self::YoloV5)
                } else {
                    Err(format!(
                        "output has shape {shape:?}: cannot tell its layout without the class names; give them in the config"
                    ))
                }
            }
        }
    }

    /// Number of classes the layout implies for an output of `shape` (end-to-end: unknown).
    pub fn class_count(&self, shape: &[i64]) -> Option<usize> {
        match (self, shape) {
            (Self::YoloV8, [_, d1, _]) => usize::try_from(*d1 - 4).ok(),
            (Self::YoloV5, [_, _, d2]) => usize::try_from(*d2 - 5).ok(),
            _ => None,
        }
    }
}

/// A box before NMS, in network-input pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    pub class_id: usize,
    pub confidence: f32,
    /// `[u_min, v_min, u_max, v_max]`.
    pub box_in_input: [f64; 4],
}

/// The candidates of `data` (row-major, of `shape`, in `layout`) with confidence of at least
/// `min_confidence`, keeping for each anchor its best class (as Ultralytics' non-multi-label
/// NMS). `allowed(class_id)` filters classes. Non-finite values are skipped.
pub fn decode(
    layout: OutputLayout,
    shape: &[i64],
    data: &[f32],
    min_confidence: f32,
    allowed: impl Fn(usize) -> bool,
) -> Vec<Candidate> {
    let [_, d1, d2] = shape else {
        return Vec::new();
    };
    let (d1, d2) = (*d1 as usize, *d2 as usize);
    if data.len() < d1 * d2 {
        return Vec::new();
    }
    let centre_box = |cx: f32, cy: f32, w: f32, h: f32| {
        let (cx, cy, w, h) = (cx as f64, cy as f64, w as f64, h as f64);
        [cx - w / 2.0, cy - h / 2.0, cx + w / 2.0, cy + h / 2.0]
    };
    let mut out = Vec::new();
    let mut push = |class_id: usize, confidence: f32, b: [f64; 4]| {
        if confidence >= min_confidence
            && confidence.is_finite()
            && b.iter().all(|v| v.is_finite())
            && b[2] > b[0]
            && b[3] > b[1]
            && allowed(class_id)
        {
            out.push(Candidate {
                class_id,
                confidence,
                box_in_input: b,
            });
        }
    };
    match layout {
        OutputLayout::YoloV8 => {
            let n = d2;
            let at = |row: usize, j: usize| data[row * n + j];
            for j in 0..n {
                let best = (4..d1).map(|row| (row - 4, at(row, j))).fold(
                    None,
                    |acc: Option<(usize, f32)>, (c, s)| match acc {
                        Some((_, bs)) if bs >= s => acc,
                        _ if s.is_nan() => acc,
                        _ => Some((c, s)),
                    },
                );
                if let Some((c, s)) = best {
                    push(c, s, centre_box(at(0, j), at(1, j), at(2, j), at(3, j)));
                }
            }
        }
        OutputLayout::YoloV5 => {
            for row in data.chunks_exact(d2).take(d1) {
                let objectness = row[4];
                let best =
                    row[5..]
                        .iter()
                        .enumerate()
                        .fold(None, |acc: Option<(usize, f32)>, (c, &s)| match acc {
                            Some((_, bs)) if bs >= s => acc,
                            _ if s.is_nan() => acc,
                            _ => Some((c, s)),
                        });
                if let Some((c, s)) = best {
                    push(
                        c,
                        objectness * s,
                        centre_box(row[0], row[1], row[2], row[3]),
                    );
                }
            }
        }
        OutputLayout::EndToEnd => {
            for row in data.chunks_exact(d2).take(d1) {
                let class = row[5];
                if class.is_finite() && class >= 0.0 && class.fract() == 0.0 {
                    push(
                        class as usize,
                        row[4],
                        [row[0] as f64, row[1] as f64, row[2] as f64, row[3] as f64],
                    );
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layouts_are_told_apart_by_shape_and_class_count() {
        assert_eq!(
            OutputLayout::infer(&[1, 7, 2100], Some(3), false),
            Ok(OutputLayout::YoloV8)
        );
        assert_eq!(
            OutputLayout::infer(&[1, 6300, 8], Some(3), false),
            Ok(OutputLayout::YoloV5)
        );
        assert_eq!(
            OutputLayout::infer(&[1, 300, 6], Some(3), false),
            Ok(OutputLayout::EndToEnd)
        );
        // One class: YOLOv5 and end-to-end share [1, N, 6]; the metadata hint decides.
        assert_eq!(
            OutputLayout::infer(&[1, 300, 6], Some(1), false),
            Ok(OutputLayout::YoloV5)
        );
        assert_eq!(
            OutputLayout::infer(&[1, 300, 6], Some(1), true),
            Ok(OutputLayout::EndToEnd)
        );
        assert_eq!(
            OutputLayout::infer(&[1, 7, 2100], None, false),
            Ok(OutputLayout::YoloV8)
        );
        assert!(OutputLayout::infer(&[1, 9, 2100], Some(3), false).is_err());
        assert!(OutputLayout::infer(&[1, 2100], Some(3), false).is_err());
        assert!(OutputLayout::infer(&[2, 7, 2100], Some(3), false).is_err());
    }

    #[test]
    fn yolov8_columns_decode_to_the_best_class() {
        // Two anchors, two classes: rows cx, cy, w, h, s0, s1.
        let data = [
            10.0, 50.0, // cx
            20.0, 60.0, // cy
            4.0, 10.0, // w
            6.0, 20.0, // h
            0.1, 0.9, // class 0
            0.7, 0.2, // class 1
        ];
        let c = decode(OutputLayout::YoloV8, &[1, 6, 2], &data, 0.5, |_| true);
        assert_eq!(c.len(), 2);
        assert_eq!((c[0].class_id, c[0].confidence), (1, 0.7));
        assert_eq!(c[0].box_in_input, [8.0, 17.0, 12.0, 23.0]);
        assert_eq!((c[1].class_id, c[1].confidence), (0, 0.9));
        // Class filter and threshold.
        let c = decode(OutputLayout::YoloV8, &[1, 6, 2], &data, 0.5, |k| k == 0);
        assert_eq!(c.len(), 1);
        assert!(decode(OutputLayout::YoloV8, &[1, 6, 2], &data, 0.95, |_| true).is_empty());
    }

    #[test]
    fn yolov5_confidence_is_objectness_times_class_score() {
        let data = [
            10.0, 20.0, 4.0, 6.0, 0.5, 0.2, 0.8, //
            30.0, 30.0, 2.0, 2.0, 0.1, 0.9, 0.1,
        ];
        let c = decode(OutputLayout::YoloV5, &[1, 2, 7], &data, 0.3, |_| true);
        assert_eq!(c.len(), 1);
        assert_eq!(c[0].class_id, 1);
        assert!((c[0].confidence - 0.4).abs() < 1e-6);
    }

    #[test]
    fn end_to_end_rows_are_corner_boxes() {
        let data = [1.0, 2.0, 3.0, 5.0, 0.9, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let c = decode(OutputLayout::EndToEnd, &[1, 2, 6], &data, 0.25, |_| true);
        assert_eq!(c.len(), 1);
        assert_eq!(c[0].class_id, 2);
        assert_eq!(c[0].box_in_input, [1.0, 2.0, 3.0, 5.0]);
    }

    #[test]
    fn non_finite_values_are_skipped() {
        let data = [
            f32::NAN,
            20.0,
            4.0,
            6.0,
            0.9,
            10.0,
            20.0,
            4.0,
            6.0,
            f32::NAN,
        ];
        let c = decode(OutputLayout::YoloV8, &[1, 5, 2], &data, 0.25, |_| true);
        assert!(c.is_empty(), "{c:?}");
    }
}
