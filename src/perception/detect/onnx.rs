//! [`YoloDetector`]: any Ultralytics YOLO ONNX export, run through ONNX Runtime (`ort`,
//! `load-dynamic`). The only module of the crate that names `ort` types.
//!
//! The ONNX Runtime library is loaded once per process, from (first that is given) the path in
//! [`OnnxConfig::library_path`], the `ORT_DYLIB_PATH` environment variable, or
//! [`default_library_path`] (where `make setup` installs the PyPI wheel's library).

use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

use image::RgbImage;
use ort::environment::Environment;
use ort::session::builder::GraphOptimizationLevel;
use ort::session::Session;
use ort::value::{TensorRef, ValueType};
use serde::{Deserialize, Serialize};

use super::decode::{decode, Candidate, OutputLayout};
use super::letterbox::Letterbox;
use super::nms::{merged_boxes, nms_per_class};
use super::{DetectError, Detection, Detector, DetectorConfig};

/// Merge-NMS averages the candidates down to this confidence, whatever the detection
/// threshold (the floor `experiment detect` runs the network at for its precision-recall curve).
pub const MERGE_POOL_CONFIDENCE: f32 = 0.001;

/// The ONNX Runtime version the project installs and tests with.
pub const ONNXRUNTIME_VERSION: &str = "1.31.1";

/// Where `make setup` puts the library: `.deps/onnxruntime/` of this source tree.
pub fn default_library_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join(".deps/onnxruntime")
        .join(format!("libonnxruntime.so.{ONNXRUNTIME_VERSION}"))
}

/// The library path to use: `configured`, else `ORT_DYLIB_PATH`, else the default.
pub fn library_path(configured: Option<&Path>) -> PathBuf {
    configured
        .map(Path::to_path_buf)
        .or_else(|| std::env::var_os("ORT_DYLIB_PATH").map(PathBuf::from))
        .unwrap_or_else(default_library_path)
}

/// Model-specific settings besides [`DetectorConfig`].
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OnnxConfig {
    /// The ONNX Runtime shared library (see the module doc).
    pub library_path: Option<PathBuf>,
    /// Class names, when the model's metadata has none (Ultralytics writes `names`); when both
    /// exist they must agree in number.
    pub class_names: Vec<String>,
    /// Force an output layout instead of inferring it from the output shape.
    pub layout: Option<OutputLayout>,
    /// Network input `[width, height]` for models with dynamic spatial dimensions (default
    /// 640 x 640); ignored for fixed-size models.
    pub input_size_px: Option<[u32; 2]>,
}

struct Runtime {
    path: PathBuf,
    environment: Environment,
}

static RUNTIME: OnceLock<Mutex<Option<Runtime>>> = OnceLock::new();

/// The process's ONNX Runtime environment, loading the library from `path` the first time.
/// Asking for another library later is an error (a process can load only one).
fn environment(path: &Path) -> Result<Environment, DetectError> {
    let slot = RUNTIME.get_or_init(|| Mutex::new(None));
    let mut guard = slot.lock().map_err(|_| DetectError::Runtime {
        path: path.to_path_buf(),
        reason: "a previous load panicked".to_string(),
    })?;
    if let Some(runtime) = guard.as_ref() {
        if runtime.path != path {
            return Err(DetectError::Runtime {
                path: path.to_path_buf(),
                reason: format!(
                    "this process already loaded ONNX Runtime from {}",
                    runtime.path.display()
                ),
            });
        }
        return Ok(runtime.environment.clone());
    }
    if !path.is_file() {
        return Err(DetectError::Runtime {
            path: path.to_path_buf(),
            reason: "no such file".to_string(),
        });
    }
    let environment = ort::init_from(path)
        .map_err(|e| DetectError::Runtime {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?
        .with_name("stereograsp")
        .build()
        .map_err(|e| DetectError::Runtime {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
    *guard = Some(Runtime {
        path: path.to_path_buf(),
        environment: environment.clone(),
    });
    Ok(environment)
}

/// A YOLO detector: letterbox, ONNX Runtime, layout-aware decoding, class-wise NMS.
pub struct YoloDetector {
    session: Session,
    model_path: PathBuf,
    input_name: String,
    input_w: u32,
    input_h: u32,
    layout: OutputLayout,
    output_shape: Vec<i64>,
    class_names: Vec<String>,
    config: DetectorConfig,
}

impl std::fmt::Debug for YoloDetector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("YoloDetector")
            .field("model", &self.model_path)
            .field("input", &(self.input_w, self.input_h))
            .field("layout", &self.layout)
            .field("output_shape", &self.output_shape)
            .field("class_names", &self.class_names)
            .finish_non_exhaustive()
    }
}

/// Reads Ultralytics' `names` metadata: a Python dict literal such as
/// `{0: 'cylinder', 1: 'cone', 2: 'cube'}` (keys in order 0..n).
pub fn parse_names_metadata(text: &str) -> Option<Vec<String>> {
    let inner = text.trim().strip_prefix('{')?.strip_suffix('}')?;
    let mut names = Vec::new();
    let mut rest = inner.trim();
    while !rest.is_empty() {
        let (key, after) = rest.split_once(':')?;
        let index: usize = key.trim().parse().ok()?;
        if index != names.len() {
            return None;
        }
        let after = after.trim_start();
        let quote = after.chars().next().filter(|c| *c == '\'' || *c == '"')?;
        let body = &after[1..];
        let end = body.find(quote)?;
        names.push(body[..end].to_string());
        rest = body[end + 1..].trim_start();
        rest = rest.strip_prefix(',').unwrap_or(rest).trim_start();
    }
    Some(names)
}

fn tensor_shape(dtype: &ValueType) -> Option<Vec<i64>> {
    match dtype {
        ValueType::Tensor { shape, .. } => Some(shape.iter().copied().collect()),
        _ => None,
    }
}

impl YoloDetector {
    /// Loads `model_path`, checks its input (`[1, 3, H, W]` float) and output, and finds the
    /// layout and class names.
    pub fn load(
        model_path: &Path,
        config: DetectorConfig,
        onnx: &OnnxConfig,
    ) -> Result<Self, DetectError> {
        config.validate()?;
        let environment = environment(&library_path(onnx.library_path.as_deref()))?;
        let model_err = |reason: String| DetectError::Model {
            path: model_path.to_path_buf(),
            reason,
        };
        let shape_err = |problem: String| DetectError::ModelShape {
            path: model_path.to_path_buf(),
            problem,
        };
        if !model_path.is_file() {
            return Err(model_err("no such file".to_string()));
        }
        let mut builder = Session::builder(&environment)
            .map_err(|e| model_err(e.to_string()))?
            .with_optimization_level(GraphOptimizationLevel::Level3)
            .map_err(|e| model_err(e.to_string()))?
            .with_intra_op_spinning(config.spinning)
            .map_err(|e| model_err(e.to_string()))?;
        if config.intra_threads > 0 {
            builder = builder
                .with_intra_threads(config.intra_threads)
                .map_err(|e| model_err(e.to_string()))?;
        }
        let session = builder
            .commit_from_file(model_path)
            .map_err(|e| model_err(format!("not a model ONNX Runtime can load: {e}")))?;

        let [input] = session.inputs() else {
            return Err(shape_err(format!(
                "expected one input (the image), found {}",
                session.inputs().len()
            )));
        };
        let input_name = input.name().to_string();
        let in_shape = tensor_shape(input.dtype())
            .ok_or_else(|| shape_err(format!("input `{input_name}` is not a tensor")))?;
        let (input_w, input_h) = match in_shape[..] {
            [b, c, h, w] if (b == 1 || b < 0) && c == 3 => {
                let [dw, dh] = onnx.input_size_px.unwrap_or([640, 640]);
                (
                    if w > 0 { w as u32 } else { dw },
                    if h > 0 { h as u32 } else { dh },
                )
            }
            _ => {
                return Err(shape_err(format!(
                    "input `{input_name}` has shape {in_shape:?}; expected rank 4, [1, 3, height, width]"
                )))
            }
        };
        let Some(output) = session.outputs().first() else {
            return Err(shape_err("the model has no output".to_string()));
        };
        let output_shape = tensor_shape(output.dtype())
            .ok_or_else(|| shape_err("the first output is not a tensor".to_string()))?;

        let metadata = session.metadata().map_err(|e| model_err(e.to_string()))?;
        let meta_names = metadata
            .custom("names")
            .and_then(|text| parse_names_metadata(&text));
        let end_to_end_hint = ["end2end", "nms"]
            .iter()
            .any(|k| metadata.custom(k).is_some_and(|v| v.trim() == "True"));
        drop(metadata);
        let class_names = match (meta_names, onnx.class_names.is_empty()) {
            (Some(m), true) => m,
            (None, false) => onnx.class_names.clone(),
            (Some(m), false) => {
                if m.len() != onnx.class_names.len() {
                    return Err(shape_err(format!(
                        "the model's metadata names {} classes ({m:?}) but the config gives {}",
                        m.len(),
                        onnx.class_names.len()
                    )));
                }
                onnx.class_names.clone()
            }
            (None, true) => Vec::new(),
        };
        let nc = (!class_names.is_empty()).then_some(class_names.len());
        let layout = match onnx.layout {
            Some(l) => l,
            None => OutputLayout::infer(&output_shape, nc, end_to_end_hint).map_err(shape_err)?,
        };
        let class_names =
            if class_names.is_empty() {
                match layout.class_count(&output_shape) {
                    Some(n) => (0..n).map(|i| format!("class{i}")).collect(),
                    None => return Err(shape_err(
                        "end-to-end output without class names: give `class_names` in the config"
                            .to_string(),
                    )),
                }
            } else {
                class_names
            };
        if let Some(n) = layout.class_count(&output_shape) {
            if n != class_names.len() {
                return Err(shape_err(format!(
                    "output shape {output_shape:?} ({layout:?}) holds {n} classes, but {} names are given",
                    class_names.len()
                )));
            }
        }
        for name in &config.class_filter {
            if !class_names.contains(name) {
                return Err(DetectError::Config {
                    field: "class_filter".to_string(),
                    problem: format!("unknown class `{name}`; the model has {class_names:?}"),
                });
            }
        }
        Ok(Self {
            session,
            model_path: model_path.to_path_buf(),
            input_name,
            input_w,
            input_h,
            layout,
            output_shape,
            class_names,
            config,
        })
    }

    pub fn layout(&self) -> OutputLayout {
        self.layout
    }

    /// Network input `(width, height)`.
    pub fn input_size(&self) -> (u32, u32) {
        (self.input_w, self.input_h)
    }

    pub fn config(&self) -> &DetectorConfig {
        &self.config
    }

    pub fn model_path(&self) -> &Path {
        &self.model_path
    }
}

impl YoloDetector {
    /// The decoded candidates (confidence at least `min_confidence`, allowed classes) of one
    /// input tensor, in network-input pixels.
    fn candidates(
        &mut self,
        input: &[f32],
        min_confidence: f32,
    ) -> Result<Vec<Candidate>, DetectError> {
        let infer_err = |reason: String| DetectError::Inference {
            path: self.model_path.clone(),
            reason,
        };
        let shape = [1usize, 3, self.input_h as usize, self.input_w as usize];
        let tensor =
            TensorRef::from_array_view((shape, input)).map_err(|e| infer_err(e.to_string()))?;
        let outputs = self
            .session
            .run(ort::inputs![self.input_name.as_str() => tensor])
            .map_err(|e| infer_err(e.to_string()))?;
        let Some((_, value)) = outputs.iter().next() else {
            return Err(infer_err("no output".to_string()));
        };
        let (out_shape, data) = value
            .try_extract_tensor::<f32>()
            .map_err(|e| infer_err(format!("output is not a float tensor: {e}")))?;
        let out_shape: Vec<i64> = out_shape.iter().copied().collect();
        let filter: Vec<usize> = self
            .config
            .class_filter
            .iter()
            .filter_map(|n| self.class_names.iter().position(|c| c == n))
            .collect();
        let nc = self.class_names.len();
        let candidates = decode(self.layout, &out_shape, data, min_confidence, |c| {
            c < nc && (filter.is_empty() || filter.contains(&c))
        });
        Ok(candidates)
    }
}

impl Detector for YoloDetector {
    fn class_names(&self) -> &[String] {
        &self.class_names
    }

    fn detect(&mut self, image: &RgbImage) -> Result<Vec<Detection>, DetectError> {
        let letterbox = Letterbox::new(image.width(), image.height(), self.input_w, self.input_h)
            .ok_or(DetectError::EmptyImage {
            width: image.width(),
            height: image.height(),
        })?;
        let input = letterbox.tensor(image);
        let threshold = self.config.confidence_threshold;
        // End-to-end outputs come suppressed by the graph; with the mirror's candidates added
        // they need our NMS all the same.
        let graph_nms = self.layout == OutputLayout::EndToEnd && !self.config.flip_test;
        let merging = self.config.merge_iou > 0.0 && !graph_nms;
        // Merging averages over every candidate down to MERGE_POOL_CONFIDENCE whatever the
        // threshold, so a detection's box does not depend on the threshold it passed (and the
        // threshold sweep of `experiment detect`, which runs at 0.001, is exact).
        let floor = if merging {
            threshold.min(MERGE_POOL_CONFIDENCE)
        } else {
            threshold
        };
        let mut pool = self.candidates(&input, floor)?;
        if self.config.flip_test {
            // Mirror the input tensor's rows (the image and its padding): a box at input x in
            // the mirror lies at width - x in the input, whatever the padding.
            let mut mirrored = input;
            for row in mirrored.chunks_exact_mut(self.input_w as usize) {
                row.reverse();
            }
            let width = self.input_w as f64;
            pool.extend(self.candidates(&mirrored, floor)?.into_iter().map(|mut c| {
                let b = c.box_in_input;
                c.box_in_input = [width - b[2], b[1], width - b[0], b[3]];
                c
            }));
        }
        let strong: Vec<Candidate> = pool
            .iter()
            .filter(|c| c.confidence >= threshold)
            .copied()
            .collect();
        let mut kept: Vec<Candidate> = if graph_nms {
            // NMS is in the graph; keep its order, strongest first.
            let mut kept = strong;
            kept.sort_by(|a, b| b.confidence.total_cmp(&a.confidence));
            kept.truncate(self.config.max_detections);
            kept
        } else {
            // Greedy NMS keeps the same boxes above the threshold whether or not weaker
            // candidates take part, so it runs on the strong ones alone.
            nms_per_class(
                &strong,
                |c| c.confidence,
                |c| c.class_id,
                |c| c.box_in_input,
                self.config.iou_threshold as f64,
                self.config.max_detections,
            )
            .into_iter()
            .filter_map(|i| strong.get(i).copied())
            .collect()
        };
        if merging {
            let merged = merged_boxes(
                &pool,
                &kept,
                |c| c.confidence,
                |c| c.class_id,
                |c| c.box_in_input,
                self.config.merge_iou as f64,
            );
            for (c, b) in kept.iter_mut().zip(merged) {
                c.box_in_input = b;
            }
        }
        let (w, h) = (image.width() as f64, image.height() as f64);
        Ok(kept
            .into_iter()
            .filter_map(|c| {
                let b = letterbox.to_image_box(&c.box_in_input);
                // Clip to the image's pixel edges.
                let b = [
                    b[0].clamp(-0.5, w - 0.5),
                    b[1].clamp(-0.5, h - 0.5),
                    b[2].clamp(-0.5, w - 0.5),
                    b[3].clamp(-0.5, h - 0.5),
                ];
                (b[2] > b[0] && b[3] > b[1]).then(|| Detection {
                    class_id: c.class_id,
                    class_name: self
                        .class_names
                        .get(c.class_id)
                        .cloned()
                        .unwrap_or_default(),
                    confidence: c.confidence,
                    box_px: b,
                    grasp_region_px: b,
                })
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ultralytics_names_metadata_parses() {
        assert_eq!(
            parse_names_metadata("{0: 'cylinder', 1: 'cone', 2: 'cube'}"),
            Some(vec!["cylinder".into(), "cone".into(), "cube".into()])
        );
        assert_eq!(
            parse_names_metadata("{0: \"traffic light\"}"),
            Some(vec!["traffic light".into()])
        );
        assert_eq!(parse_names_metadata("{}"), Some(vec![]));
        assert_eq!(parse_names_metadata("{1: 'a'}"), None);
        assert_eq!(parse_names_metadata("['a']"), None);
    }
}
