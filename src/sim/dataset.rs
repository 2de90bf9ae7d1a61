//! Detector training data from the renderer: a YOLO-format data set (`images/`, `labels/`,
//! `data.yaml`) of domain-randomised scenes, with the ground truth of every image kept beside it.
//!
//! The scene config (by default `config/scenes/synth.toml`) already randomises what a scene draws
//! per seed: camera distance, tilt, azimuth and roll, the table and its texture, object counts,
//! sizes, colours and textures (flat to busy), distractors, lighting direction and strength,
//! occlusion and truncation at the image border. On top of it [`SynthOptions::sensor`] draws the
//! sensor per scene: noise and blur. Colour, brightness, flip, scale and mosaic augmentation are
//! left to the trainer, which applies them per epoch.
//!
//! Background images ([`SynthOptions::backgrounds`], `--backgrounds DIR`): in a share of the
//! views, every pixel that sees neither an object nor the table (the floor, the walls, the sky
//! beyond them) is replaced by a random background photo, scaled to cover the image, so the
//! network does not learn the renderer's room as "not an object".
//!
//! Both views of a scene are written as two images (`NNNNNN_left.png`, `NNNNNN_right.png`), at the
//! rig's full resolution; scenes go to `train` or `val` by [`SynthOptions::val_every`].
//!
//! A label line is `class x_centre y_centre width height`, normalised by the image size with the
//! image spanning [0, 1]: the renderer's box `[x_min, y_min, x_max, y_max]` is in pixel-edge
//! coordinates of the project's convention (centre of the top-left pixel at (0, 0), so the image
//! spans [-0.5, W - 0.5]), hence `x_centre = ((x_min + x_max) / 2 + 0.5) / W`.

use std::io::Write;
use std::path::{Path, PathBuf};

use image::{ImageFormat, RgbImage};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::config::{Range, SensorConfig};
use super::render::Renderer;
use super::SimError;
use crate::io::truth::{ObjectClass, TruthObject};

/// The classes of the data set, in YOLO class-id order.
pub const YOLO_CLASSES: [ObjectClass; 3] =
    [ObjectClass::Cylinder, ObjectClass::Cone, ObjectClass::Cube];

/// The YOLO class id of an object class (`None` for distractors: they are background).
pub fn yolo_class_id(class: ObjectClass) -> Option<usize> {
    YOLO_CLASSES.iter().position(|&c| c == class)
}

/// Which rendered objects get a label.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LabelRule {
    /// Least share of the object's silhouette that must be visible (occlusion and truncation):
    /// below it an object is too hidden to label as what it is.
    pub min_visible_fraction: f64,
    /// Least visible pixels.
    pub min_visible_px: u64,
    /// Least width and height of the visible box, in pixels.
    pub min_box_side_px: f64,
}

impl Default for LabelRule {
    fn default() -> Self {
        Self {
            min_visible_fraction: 0.25,
            min_visible_px: 60,
            min_box_side_px: 6.0,
        }
    }
}

impl LabelRule {
    /// Whether `object` seen in the left (`left = true`) or right view gets a label.
    pub fn labels(&self, object: &TruthObject, left: bool) -> bool {
        let (bbox, fraction, pixels) = if left {
            (
                object.box_left_px,
                object.visible_fraction_left,
                object.visible_pixels_left,
            )
        } else {
            (
                object.box_right_px,
                object.visible_fraction_right,
                object.visible_pixels_right,
            )
        };
        yolo_class_id(object.class).is_some()
            && fraction >= self.min_visible_fraction
            && pixels >= self.min_visible_px
            && bbox.is_some_and(|b| {
                b[2] - b[0] >= self.min_box_side_px && b[3] - b[1] >= self.min_box_side_px
            })
    }
}

/// The sensor drawn per scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorRandomisation {
    /// Additive noise standard deviation, grey levels.
    pub noise_sigma_grey: Range,
    /// Optical blur, pixels.
    pub blur_sigma_px: Range,
}

impl Default for SensorRandomisation {
    fn default() -> Self {
        Self {
            noise_sigma_grey: Range::new(0.5, 4.0),
            blur_sigma_px: Range::new(0.0, 1.5),
        }
    }
}

/// How [`synth_dataset`] draws and writes a data set.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthOptions {
    /// Scenes to render (each gives two images).
    pub scenes: u32,
    /// Data-set seed: scene `i` is rendered with seed `scene_seed(seed, i)`.
    pub seed: u64,
    /// Every `val_every`-th scene (i % val_every == val_every - 1) goes to `val`; 0: none.
    pub val_every: u32,
    pub sensor: SensorRandomisation,
    pub labels: LabelRule,
    /// Background photos (see the module doc); empty: the rendered room everywhere.
    pub backgrounds: Vec<RgbImage>,
    /// Share of views that get a background photo.
    pub background_probability: f64,
}

impl Default for SynthOptions {
    fn default() -> Self {
        Self {
            scenes: 100,
            seed: 0,
            val_every: 10,
            sensor: SensorRandomisation::default(),
            labels: LabelRule::default(),
            backgrounds: Vec::new(),
            background_probability: 0.5,
        }
    }
}

/// The pixels of a rendered view that see neither an object nor the table top (or its edge):
/// true where the ray met the floor, a wall or nothing. `world_from_camera` is the view's pose,
/// `table_size_m` and `thickness_m` the table's.
pub fn background_mask(
    view: &super::RenderedView,
    camera: &crate::geometry::PinholeCamera,
    world_from_camera: &nalgebra::Isometry3<f64>,
    table_size_m: [f64; 2],
    thickness_m: f64,
) -> Vec<bool> {
    let w = view.width_px() as usize;
    view.depth_m
        .iter()
        .zip(&view.labels)
        .enumerate()
        .map(|(i, (&depth, &label))| {
            if label != 0 {
                return false;
            }
            if !depth.is_finite() {
                return true;
            }
            let uv = nalgebra::Point2::new((i % w) as f64, (i / w) as f64);
            let Some(ray) = camera.pixel_ray(&uv) else {
                return false;
            };
            // depth is along the optical axis: the point is ray * depth / ray_z.
            let p_in_camera = nalgebra::Point3::from(ray.into_inner() * (depth as f64 / ray.z));
            let p = world_from_camera * p_in_camera;
            let on_table = p.z >= -thickness_m - 1e-3
                && p.x.abs() <= table_size_m[0] / 2.0 + 1e-3
                && p.y.abs() <= table_size_m[1] / 2.0 + 1e-3;
            !on_table
        })
        .collect()
}

/// `background` scaled to cover `w x h` and centre-cropped.
pub fn fit_to_cover(background: &RgbImage, w: u32, h: u32) -> RgbImage {
    let s = (w as f64 / background.width().max(1) as f64)
        .max(h as f64 / background.height().max(1) as f64);
    let sw = ((background.width() as f64 * s).ceil() as u32).max(w);
    let sh = ((background.height() as f64 * s).ceil() as u32).max(h);
    let scaled = image::imageops::resize(background, sw, sh, image::imageops::FilterType::Triangle);
    image::imageops::crop_imm(&scaled, (sw - w) / 2, (sh - h) / 2, w, h).to_image()
}

/// The renderer seed of scene `index` of data set `seed`: `seed * 1_000_000 + index`, so data sets
/// with different seeds never share a scene while they hold fewer than a million scenes.
pub fn scene_seed(seed: u64, index: u32) -> u64 {
    seed.wrapping_mul(1_000_000).wrapping_add(index as u64)
}

/// What [`synth_dataset`] wrote.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct SynthSummary {
    pub train_images: u32,
    pub val_images: u32,
    /// Labels per class, in [`YOLO_CLASSES`] order.
    pub labels_per_class: [u64; 3],
    /// Objects rendered but not labelled (too occluded, truncated or small).
    pub unlabelled_objects: u64,
    /// Seeds whose layout could not be drawn (skipped; the next index is used).
    pub skipped_seeds: Vec<u64>,
    pub data_yaml: PathBuf,
}

/// One record of `index.jsonl`: where an image came from and what it holds.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct IndexRecord {
    pub image: String,
    pub split: String,
    pub scene_seed: u64,
    pub view: String,
    pub noise_sigma_grey: f64,
    pub blur_sigma_px: f64,
    /// Index of the background photo pasted behind the table, if any.
    pub background: Option<usize>,
    /// Labelled objects: `[class_id, x_min, y_min, x_max, y_max]` in the project's pixel-edge
    /// coordinates.
    pub labels: Vec<(usize, [f64; 4])>,
}

/// Renders `options.scenes` scenes with `renderer` and writes the data set into `out_dir`:
/// `images/{train,val}/*.png`, `labels/{train,val}/*.txt`, `data.yaml` (Ultralytics format, with
/// the absolute path of `out_dir`) and `index.jsonl`. `progress` is called after each scene with
/// the number done.
pub fn synth_dataset(
    renderer: &Renderer,
    options: &SynthOptions,
    out_dir: &Path,
    mut progress: impl FnMut(u32),
) -> Result<SynthSummary, SimError> {
    for range in [
        ("noise_sigma_grey", options.sensor.noise_sigma_grey),
        ("blur_sigma_px", options.sensor.blur_sigma_px),
    ] {
        if !(range.1.min >= 0.0 && range.1.max >= range.1.min) {
            return Err(SimError::Config {
                path: out_dir.to_path_buf(),
                field: format!("sensor.{}", range.0),
                problem: format!(
                    "expected 0 <= min <= max, found [{}, {}]",
                    range.1.min, range.1.max
                ),
            });
        }
    }
    for split in ["train", "val"] {
        for kind in ["images", "labels"] {
            create_dir(&out_dir.join(kind).join(split))?;
        }
    }
    let mut summary = SynthSummary::default();
    let mut index = Vec::new();
    let (width, height) = {
        let size = renderer.rig().image_size();
        (size.width_px as f64, size.height_px as f64)
    };
    let mut next_index = 0u32;
    for done in 0..options.scenes {
        let split = if options.val_every > 0 && done % options.val_every == options.val_every - 1 {
            "val"
        } else {
            "train"
        };
        // A scene whose layout cannot be drawn is skipped and the next seed taken, at most a
        // hundred times in a row (a config that never lays out is an error, not a loop).
        let (scene_seed_used, sensor, scene) = {
            let mut tries = 0;
            loop {
                let s = scene_seed(options.seed, next_index);
                next_index = next_index.wrapping_add(1);
                let mut rng = ChaCha8Rng::seed_from_u64(s ^ 0x5eed_da7a_5e70_0001);
                let sensor = SensorConfig {
                    noise_sigma_grey: options.sensor.noise_sigma_grey.sample(&mut rng),
                    blur_sigma_px: options.sensor.blur_sigma_px.sample(&mut rng),
                    supersampling: renderer.config().sensor.supersampling,
                };
                match renderer.with_sensor(sensor.clone())?.render(s) {
                    Ok(scene) => break (s, sensor, scene),
                    Err(e @ SimError::Layout { .. }) => {
                        summary.skipped_seeds.push(s);
                        tries += 1;
                        if tries >= 100 {
                            return Err(e);
                        }
                    }
                    Err(e) => return Err(e),
                }
            }
        };
        let mut bg_rng = ChaCha8Rng::seed_from_u64(scene_seed_used ^ 0xbac6_0000_0001);
        for (view_name, view, left) in [("left", &scene.left, true), ("right", &scene.right, false)]
        {
            let mut image = view.image.clone();
            let mut background_index = None;
            if !options.backgrounds.is_empty()
                && bg_rng.gen_bool(options.background_probability.clamp(0.0, 1.0))
            {
                let k = bg_rng.gen_range(0..options.backgrounds.len());
                let (camera, world_from_camera) = if left {
                    (&scene.rig.left, scene.world_from_left)
                } else {
                    (
                        &scene.rig.right,
                        scene.world_from_left * scene.rig.left_from_right(),
                    )
                };
                let mask = background_mask(
                    view,
                    camera,
                    &world_from_camera,
                    scene.truth.table_size_m,
                    renderer.config().table.thickness_m,
                );
                let bg = fit_to_cover(&options.backgrounds[k], image.width(), image.height());
                for ((p, b), m) in image.pixels_mut().zip(bg.pixels()).zip(&mask) {
                    if *m {
                        *p = *b;
                    }
                }
                background_index = Some(k);
            }
            let stem = format!("{done:06}_{view_name}");
            let image_rel = format!("images/{split}/{stem}.png");
            let image_path = out_dir.join(&image_rel);
            image
                .save_with_format(&image_path, ImageFormat::Png)
                .map_err(|e| SimError::Image {
                    path: image_path.clone(),
                    message: e.to_string(),
                })?;
            let mut lines = String::new();
            let mut labels = Vec::new();
            for object in &scene.truth.objects {
                let bbox = if left {
                    object.box_left_px
                } else {
                    object.box_right_px
                };
                match (
                    yolo_class_id(object.class),
                    bbox,
                    options.labels.labels(object, left),
                ) {
                    (Some(class), Some(b), true) => {
                        let [xc, yc, w, h] = yolo_box(&b, width, height);
                        lines.push_str(&format!("{class} {xc:.6} {yc:.6} {w:.6} {h:.6}\n"));
                        if let Some(n) = summary.labels_per_class.get_mut(class) {
                            *n += 1;
                        }
                        labels.push((class, b));
                    }
                    (Some(_), Some(_), false) => summary.unlabelled_objects += 1,
                    _ => {}
                }
            }
            let label_path = out_dir.join(format!("labels/{split}/{stem}.txt"));
            write_file(&label_path, lines.as_bytes(), "write label file")?;
            if split == "val" {
                summary.val_images += 1;
            } else {
                summary.train_images += 1;
            }
            index.push(IndexRecord {
                image: image_rel,
                split: split.to_string(),
                scene_seed: scene_seed_used,
                view: view_name.to_string(),
                noise_sigma_grey: sensor.noise_sigma_grey,
                blur_sigma_px: sensor.blur_sigma_px,
                background: background_index,
                labels,
            });
        }
        progress(done + 1);
    }

    let mut jsonl = String::new();
    for record in &index {
        if let Ok(line) = serde_json::to_string(record) {
            jsonl.push_str(&line);
            jsonl.push('\n');
        }
    }
    write_file(
        &out_dir.join("index.jsonl"),
        jsonl.as_bytes(),
        "write index.jsonl",
    )?;
    let root = std::fs::canonicalize(out_dir).map_err(|cause| SimError::Io {
        path: out_dir.to_path_buf(),
        action: "resolve the data-set folder",
        cause,
    })?;
    let names: Vec<&str> = YOLO_CLASSES.iter().map(|c| c.name()).collect();
    let data_yaml = write_data_yaml(
        out_dir,
        &root,
        &format!(
            "Written by `stereograsp dataset synth` (scene config `{}`, seed {}, {} scenes).",
            renderer.config().name,
            options.seed,
            options.scenes
        ),
        &names,
    )?;
    summary.data_yaml = data_yaml;
    Ok(summary)
}

/// A box `[x_min, y_min, x_max, y_max]` in the project's pixel-edge coordinates as YOLO's
/// normalised `[x_centre, y_centre, width, height]` of an image `width` x `height` pixels.
pub fn yolo_box(b: &[f64; 4], width: f64, height: f64) -> [f64; 4] {
    [
        ((b[0] + b[2]) / 2.0 + 0.5) / width,
        ((b[1] + b[3]) / 2.0 + 0.5) / height,
        (b[2] - b[0]) / width,
        (b[3] - b[1]) / height,
    ]
}

/// Writes Ultralytics' `data.yaml` into `out_dir`: `path` (the data set's absolute folder
/// `root`), the `images/train` and `images/val` splits and the class names in id order.
pub fn write_data_yaml(
    out_dir: &Path,
    root: &Path,
    comment: &str,
    names: &[&str],
) -> Result<PathBuf, SimError> {
    let mut yaml = format!("# {comment}\n");
    yaml.push_str(&format!("path: {}\n", yaml_string(&root.to_string_lossy())));
    yaml.push_str("train: images/train\nval: images/val\nnames:\n");
    for (i, name) in names.iter().enumerate() {
        yaml.push_str(&format!("  {i}: {}\n", yaml_string(name)));
    }
    let path = out_dir.join("data.yaml");
    write_file(&path, yaml.as_bytes(), "write data.yaml")?;
    Ok(path)
}

/// A YAML double-quoted scalar (paths may hold spaces, colons or quotes).
fn yaml_string(s: &str) -> String {
    let mut out = String::from("\"");
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

fn create_dir(path: &Path) -> Result<(), SimError> {
    std::fs::create_dir_all(path).map_err(|cause| SimError::Io {
        path: path.to_path_buf(),
        action: "create folder",
        cause,
    })
}

fn write_file(path: &Path, bytes: &[u8], action: &'static str) -> Result<(), SimError> {
    std::fs::File::create(path)
        .and_then(|mut f| f.write_all(bytes))
        .map_err(|cause| SimError::Io {
            path: path.to_path_buf(),
            action,
            cause,
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn label_centre_maps_pixel_edges_to_the_unit_image() {
        // A box covering the whole image, [-0.5, W - 0.5], is centred at 0.5 with size 1.
        let (w, h) = (1280.0, 720.0);
        let whole = yolo_box(&[-0.5, -0.5, w - 0.5, h - 0.5], w, h);
        for (got, want) in whole.iter().zip([0.5, 0.5, 1.0, 1.0]) {
            assert!((got - want).abs() < 1e-12, "{whole:?}");
        }
        // The top-left pixel alone: edges at -0.5 and 0.5, i.e. [0, 1/W] of the unit image.
        let pixel = yolo_box(&[-0.5, -0.5, 0.5, 0.5], w, h);
        assert!((pixel[0] - 0.5 / w).abs() < 1e-15 && (pixel[2] - 1.0 / w).abs() < 1e-15);
    }

    #[test]
    fn distractors_have_no_class_id() {
        assert_eq!(yolo_class_id(ObjectClass::Distractor), None);
        assert_eq!(yolo_class_id(ObjectClass::Cube), Some(2));
    }

    #[test]
    fn scene_seeds_of_different_data_sets_do_not_overlap() {
        assert_ne!(scene_seed(1, 999_999), scene_seed(2, 0));
        assert_eq!(scene_seed(2, 5), 2_000_005);
    }
}
