//! `stereograsp detect`: YOLO detections in one image, or paired detections in a stereo pair, as
//! JSON and an overlay image.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use clap::Args;
use image::{Rgb, RgbImage};
use imageproc::drawing::{draw_hollow_rect_mut, draw_line_segment_mut};
use imageproc::rect::Rect;
use serde::{Deserialize, Serialize};

use stereograsp::io::calib::{read_rig, ReadOptions};
use stereograsp::perception::detect::{
    detect_two_stage, detect_whole_to_part, pair_stereo_detections, Detection, Detector,
    DetectorConfig, PairingConfig, StereoPairing, TilingConfig,
};
use stereograsp::perception::image::load_dynamic;

/// The shipped detector config.
pub const DEFAULT_CONFIG: &str = "config/detect.toml";

/// `config/detect.toml`: the model, its thresholds, tiling and pairing. Relative paths resolve
/// against the file's folder.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DetectFileConfig {
    /// The ONNX model (an Ultralytics YOLO export).
    pub model: Option<PathBuf>,
    /// An optional second model run on each object crop to find the grasp region.
    pub region_model: Option<PathBuf>,
    /// Margin around the object box for the region model's crop, as a share of the box size.
    pub region_crop_margin: f64,
    pub detector: DetectorConfig,
    #[cfg(feature = "onnx")]
    pub onnx: stereograsp::perception::detect::onnx::OnnxConfig,
    /// Whole-to-part tiling (off unless `[tiling]` is given or `--tile`).
    pub tiling: Option<TilingConfig>,
    pub pairing: PairingConfig,
}

impl DetectFileConfig {
    /// Reads a config file, resolving its relative paths against its folder.
    pub fn read(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("{}: cannot read detector config", path.display()))?;
        let mut config: Self = toml::from_str(&text)
            .map_err(|e| anyhow::anyhow!("{}: not a valid detector config: {e}", path.display()))?;
        let base = path.parent().unwrap_or(Path::new("."));
        for p in [&mut config.model, &mut config.region_model]
            .into_iter()
            .flatten()
        {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        }
        #[cfg(feature = "onnx")]
        if let Some(p) = config.onnx.library_path.as_mut() {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        }
        config
            .detector
            .validate()
            .with_context(|| format!("{}: [detector]", path.display()))?;
        config
            .pairing
            .validate()
            .with_context(|| format!("{}: [pairing]", path.display()))?;
        Ok(config)
    }
}

/// Detect cylinders, cones and cubes (or whatever the model knows) in an image, or in both
/// images of a stereo pair and pair them.
///
/// One image (`--image`): JSON with top-level `detections`, each `class`, `confidence`,
/// `box_px` as [x_min, y_min, x_max, y_max] (pixel edges; the centre of the top-left pixel is
/// (0, 0)). A pair (`--left`, `--right`, `--calib`): also `pairs`, each with `class`,
/// `box_left_px`, `box_right_px`, `epipolar_px`, and `unpaired` with the reason.
#[derive(Debug, Args)]
pub struct DetectArgs {
    /// One image (PNG or JPEG, grey or colour, 8 or 16 bit).
    #[arg(long, conflicts_with_all = ["left", "right"], required_unless_present = "left")]
    pub image: Option<PathBuf>,
    /// Left image of a stereo pair.
    #[arg(long, requires_all = ["right", "calib"])]
    pub left: Option<PathBuf>,
    /// Right image of a stereo pair.
    #[arg(long, requires = "left")]
    pub right: Option<PathBuf>,
    /// The rig calibration for pairing, any format the project reads (two files for a ROS pair).
    #[arg(long, num_args = 1..=2, value_name = "FILE")]
    pub calib: Vec<PathBuf>,
    /// Detector config (TOML).
    #[arg(long, value_name = "FILE", default_value = DEFAULT_CONFIG)]
    pub config: PathBuf,
    /// The ONNX model, overriding the config's.
    #[arg(long, value_name = "FILE")]
    pub model: Option<PathBuf>,
    /// Whole-to-part: tile the image when nothing (or only small targets) is found.
    #[arg(long)]
    pub tile: bool,
    /// ONNX Runtime intra-op threads (0: one per core), overriding the config's.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Where to write the detections (JSON).
    #[arg(long)]
    pub json: PathBuf,
    /// Where to write an overlay image (PNG): boxes coloured by class; for a pair both images
    /// side by side with the pairs joined.
    #[arg(long)]
    pub overlay: Option<PathBuf>,
}

#[derive(Debug, Serialize)]
struct ImageOutput<'a> {
    image: String,
    width_px: u32,
    height_px: u32,
    detections: &'a [Detection],
}

#[derive(Debug, Serialize)]
struct PairOutput<'a> {
    left: ImageOutput<'a>,
    right: ImageOutput<'a>,
    pairs: &'a [stereograsp::perception::detect::StereoPair],
    unpaired: &'a [stereograsp::perception::detect::pairing::Unpaired],
}

/// A loaded detector with its settings.
pub struct Loaded {
    pub object: Box<dyn Detector>,
    pub region: Option<Box<dyn Detector>>,
    pub config: DetectFileConfig,
}

impl Detector for Loaded {
    fn class_names(&self) -> &[String] {
        self.object.class_names()
    }

    /// Detects in one image: whole-to-part when tiling is on, then the second stage.
    fn detect(
        &mut self,
        image: &RgbImage,
    ) -> Result<Vec<Detection>, stereograsp::perception::detect::DetectError> {
        let mut found = match &self.config.tiling {
            Some(tiling) => detect_whole_to_part(
                self.object.as_mut(),
                image,
                tiling,
                self.config.detector.max_detections,
            )?,
            None => self.object.detect(image)?,
        };
        if let Some(region) = self.region.as_mut() {
            // The second stage on the merged detections: run it through a detector that
            // returns them as they are.
            let mut fixed = Fixed(
                std::mem::take(&mut found),
                self.object.class_names().to_vec(),
            );
            found = detect_two_stage(
                &mut fixed,
                Some(region.as_mut()),
                image,
                self.config.region_crop_margin,
            )?;
        }
        Ok(found)
    }
}

/// A detector that returns given detections (to run the second stage after tiling).
struct Fixed(Vec<Detection>, Vec<String>);

impl Detector for Fixed {
    fn class_names(&self) -> &[String] {
        &self.1
    }
    fn detect(
        &mut self,
        _: &RgbImage,
    ) -> Result<Vec<Detection>, stereograsp::perception::detect::DetectError> {
        Ok(std::mem::take(&mut self.0))
    }
}

/// Loads the detector of a config file, with command-line overrides.
pub fn load(
    config_path: &Path,
    model: Option<&Path>,
    tile: bool,
    threads: Option<usize>,
) -> anyhow::Result<Loaded> {
    let mut config = DetectFileConfig::read(config_path)?;
    if let Some(m) = model {
        config.model = Some(m.to_path_buf());
    }
    if tile && config.tiling.is_none() {
        config.tiling = Some(TilingConfig::default());
    }
    if let Some(t) = threads {
        config.detector.intra_threads = t;
    }
    let model_path = config.model.clone().ok_or_else(|| {
        anyhow::anyhow!(
            "{}: no `model` given (and no --model)",
            config_path.display()
        )
    })?;
    load_models(config, &model_path)
}

/// Loads the detector of an already read config with `model`.
pub fn load_with(
    mut config: DetectFileConfig,
    model: &Path,
    threads: Option<usize>,
) -> anyhow::Result<Loaded> {
    if let Some(t) = threads {
        config.detector.intra_threads = t;
    }
    config.model = Some(model.to_path_buf());
    load_models(config, model)
}

#[cfg(feature = "onnx")]
fn load_models(config: DetectFileConfig, model_path: &Path) -> anyhow::Result<Loaded> {
    use stereograsp::perception::detect::onnx::{OnnxConfig, YoloDetector};
    let object = YoloDetector::load(model_path, config.detector.clone(), &config.onnx)?;
    let region = match &config.region_model {
        // The region model shares the thresholds but not the mirror pass: whether a region
        // model's boxes survive mirroring is its own business.
        Some(path) => Some(Box::new(YoloDetector::load(
            path,
            DetectorConfig {
                flip_test: false,
                ..config.detector.clone()
            },
            &OnnxConfig {
                class_names: Vec::new(),
                ..config.onnx.clone()
            },
        )?) as Box<dyn Detector>),
        None => None,
    };
    Ok(Loaded {
        object: Box::new(object),
        region,
        config,
    })
}

#[cfg(not(feature = "onnx"))]
fn load_models(_: DetectFileConfig, model_path: &Path) -> anyhow::Result<Loaded> {
    anyhow::bail!(
        "{}: this build has no ONNX Runtime support; rebuild with the `onnx` feature (on by default)",
        model_path.display()
    )
}

pub fn run(args: DetectArgs) -> anyhow::Result<()> {
    let mut loaded = load(&args.config, args.model.as_deref(), args.tile, args.threads)?;
    match (&args.image, &args.left, &args.right) {
        (Some(path), _, _) => {
            let image = load_dynamic(path)?.to_rgb8();
            let start = Instant::now();
            let found = loaded.detect(&image)?;
            let ms = start.elapsed().as_secs_f64() * 1e3;
            let out = ImageOutput {
                image: path.display().to_string(),
                width_px: image.width(),
                height_px: image.height(),
                detections: &found,
            };
            super::write_file(&args.json, &serde_json::to_string_pretty(&out)?)?;
            print_detections("", &found, ms);
            println!("wrote {}", args.json.display());
            if let Some(path) = &args.overlay {
                let mut canvas = image.clone();
                draw_boxes(&mut canvas, &found, 0);
                save_png(&canvas, path)?;
            }
        }
        (None, Some(left_path), Some(right_path)) => {
            let rig = read_rig(&args.calib, &ReadOptions::default())?;
            let left = load_dynamic(left_path)?.to_rgb8();
            let right = load_dynamic(right_path)?.to_rgb8();
            for (path, img) in [(left_path, &left), (right_path, &right)] {
                let size = rig.image_size();
                if (img.width(), img.height()) != (size.width_px, size.height_px) {
                    anyhow::bail!(
                        "{}: image is {}x{}, but the calibration is for {size} images",
                        path.display(),
                        img.width(),
                        img.height()
                    );
                }
            }
            let start = Instant::now();
            let found_left = loaded.detect(&left)?;
            let ms_left = start.elapsed().as_secs_f64() * 1e3;
            let found_right = loaded.detect(&right)?;
            let ms_right = start.elapsed().as_secs_f64() * 1e3 - ms_left;
            let pairing =
                pair_stereo_detections(&rig, &found_left, &found_right, &loaded.config.pairing);
            let out = PairOutput {
                left: ImageOutput {
                    image: left_path.display().to_string(),
                    width_px: left.width(),
                    height_px: left.height(),
                    detections: &found_left,
                },
                right: ImageOutput {
                    image: right_path.display().to_string(),
                    width_px: right.width(),
                    height_px: right.height(),
                    detections: &found_right,
                },
                pairs: &pairing.pairs,
                unpaired: &pairing.unpaired,
            };
            super::write_file(&args.json, &serde_json::to_string_pretty(&out)?)?;
            print_detections("left: ", &found_left, ms_left);
            print_detections("right: ", &found_right, ms_right);
            // A pair across classes is listed once per class.
            let across = pairing
                .pairs
                .iter()
                .filter(|p| {
                    let class = |d: &[Detection], k: usize| d.get(k).map(|d| d.class_id);
                    class(&found_left, p.left_index) != class(&found_right, p.right_index)
                })
                .count();
            println!(
                "{} pairs ({} of them across classes: {} box pairs, each offered as both classes), {} unpaired boxes",
                pairing.pairs.len(),
                across,
                across / 2,
                pairing.unpaired.len()
            );
            for u in &pairing.unpaired {
                println!(
                    "  unpaired {} {} #{}: {}",
                    u.side,
                    u.class_name,
                    u.index,
                    serde_json::to_string(&u.reason)?
                );
            }
            println!("wrote {}", args.json.display());
            if let Some(path) = &args.overlay {
                save_png(
                    &pair_overlay(&left, &right, &found_left, &found_right, &pairing),
                    path,
                )?;
            }
        }
        _ => anyhow::bail!("give --image, or --left, --right and --calib"),
    }
    Ok(())
}

fn print_detections(prefix: &str, found: &[Detection], ms: f64) {
    let mut counts: Vec<(String, usize)> = Vec::new();
    for d in found {
        match counts.iter_mut().find(|(c, _)| *c == d.class_name) {
            Some((_, n)) => *n += 1,
            None => counts.push((d.class_name.clone(), 1)),
        }
    }
    let list: Vec<String> = counts.iter().map(|(c, n)| format!("{n} {c}")).collect();
    println!(
        "{prefix}{} detections ({}) in {ms:.1} ms",
        found.len(),
        if list.is_empty() {
            "none".to_string()
        } else {
            list.join(", ")
        }
    );
}

/// Colour of a class id in overlays.
fn class_colour(class_id: usize) -> Rgb<u8> {
    const COLOURS: [[u8; 3]; 6] = [
        [255, 60, 60],
        [60, 220, 60],
        [70, 130, 255],
        [255, 200, 0],
        [255, 0, 255],
        [0, 230, 230],
    ];
    Rgb(COLOURS[class_id % COLOURS.len()])
}

fn draw_boxes(canvas: &mut RgbImage, found: &[Detection], x_offset: i32) {
    for d in found {
        let colour = class_colour(d.class_id);
        for grow in 0..2 {
            let b = d.box_px;
            let x = (b[0] + 0.5).round() as i32 - grow + x_offset;
            let y = (b[1] + 0.5).round() as i32 - grow;
            let w = ((b[2] - b[0]).round() as i32 + 2 * grow).max(1) as u32;
            let h = ((b[3] - b[1]).round() as i32 + 2 * grow).max(1) as u32;
            draw_hollow_rect_mut(canvas, Rect::at(x, y).of_size(w, h), colour);
        }
        if d.grasp_region_px != d.box_px {
            let g = d.grasp_region_px;
            let x = (g[0] + 0.5).round() as i32 + x_offset;
            let y = (g[1] + 0.5).round() as i32;
            let w = ((g[2] - g[0]).round() as u32).max(1);
            let h = ((g[3] - g[1]).round() as u32).max(1);
            draw_hollow_rect_mut(canvas, Rect::at(x, y).of_size(w, h), Rgb([255, 255, 255]));
        }
    }
}

fn pair_overlay(
    left: &RgbImage,
    right: &RgbImage,
    found_left: &[Detection],
    found_right: &[Detection],
    pairing: &StereoPairing,
) -> RgbImage {
    let w = left.width();
    let mut out = RgbImage::new(w + right.width(), left.height().max(right.height()));
    image::imageops::overlay(&mut out, left, 0, 0);
    image::imageops::overlay(&mut out, right, w as i64, 0);
    draw_boxes(&mut out, found_left, 0);
    draw_boxes(&mut out, found_right, w as i32);
    for p in &pairing.pairs {
        let cl = [
            (p.box_left_px[0] + p.box_left_px[2]) / 2.0,
            (p.box_left_px[1] + p.box_left_px[3]) / 2.0,
        ];
        let cr = [
            (p.box_right_px[0] + p.box_right_px[2]) / 2.0 + w as f64,
            (p.box_right_px[1] + p.box_right_px[3]) / 2.0,
        ];
        draw_line_segment_mut(
            &mut out,
            (cl[0] as f32, cl[1] as f32),
            (cr[0] as f32, cr[1] as f32),
            class_colour(p.class_id),
        );
    }
    out
}

fn save_png(image: &RgbImage, path: &Path) -> anyhow::Result<()> {
    super::create_parent(path)?;
    image
        .save(path)
        .with_context(|| format!("writing {}", path.display()))?;
    println!("wrote {}", path.display());
    Ok(())
}
