//! Object and background fusion (the grasping seed's sample system): object photos taken on a
//! plain background are cut out automatically and pasted at random scale, rotation, brightness
//! and position onto background images, giving a YOLO data set with exact boxes.
//!
//! Cut-out ([`cut_out`]):
//! 1. a background colour model from the photo's border frame: the median hue (circular),
//!    saturation and value, and their spreads (median absolute deviation);
//! 2. a pixel is background when its saturation and value lie within the model's tolerance and,
//!    for a coloured background, its hue too (a grey background's hue means nothing);
//! 3. the largest 8-connected foreground component is the object (specks and shadows at the
//!    border fall away);
//! 4. holes are filled: background-coloured pixels the border cannot reach through background
//!    (a highlight, a label the colour of the backdrop) belong to the object.
//!
//! Input layout: `objects/<class>/*.png|jpg` (the folder name is the class; classes are sorted
//! by name for their ids) and `backgrounds/*.png|jpg`. Output: as `dataset synth`
//! (`images/{train,val}`, `labels/{train,val}`, `data.yaml`, `index.jsonl`).

use std::path::{Path, PathBuf};

use image::{GrayImage, Luma, RgbImage};
use imageproc::region_labelling::{connected_components, Connectivity};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::SimError;
use crate::perception::color::{hue_distance_deg, rgb_to_hsv};

/// Tolerances of the background model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CutOutConfig {
    /// Width of the border frame the model is learnt from, as a share of the shorter side.
    pub border_fraction: f64,
    /// Tolerance = max(floor, spread_factor * MAD), per channel.
    pub spread_factor: f32,
    pub value_floor: f32,
    pub saturation_floor: f32,
    pub hue_floor_deg: f32,
    /// A background with median saturation below this is grey: hue is not used.
    pub grey_saturation: f32,
}

impl Default for CutOutConfig {
    fn default() -> Self {
        Self {
            border_fraction: 0.03,
            spread_factor: 4.0,
            value_floor: 0.12,
            saturation_floor: 0.12,
            hue_floor_deg: 12.0,
            grey_saturation: 0.15,
        }
    }
}

/// An object cut out of its photo: the pixels inside its mask's bounding box and the mask.
#[derive(Debug, Clone, PartialEq)]
pub struct Sprite {
    pub rgb: RgbImage,
    /// 255 inside the object, 0 outside; same size as `rgb`.
    pub mask: GrayImage,
    /// Where the bounding box sat in the photo: `[x0, y0]` of its top-left pixel.
    pub origin_px: [u32; 2],
}

impl Sprite {
    pub fn area_px(&self) -> u64 {
        self.mask.pixels().filter(|p| p.0[0] > 0).count() as u64
    }
}

fn median(values: &mut [f32]) -> f32 {
    values.sort_by(f32::total_cmp);
    values.get(values.len() / 2).copied().unwrap_or(0.0)
}

/// Cuts the object out of a photo on a plain background (module doc); `None` when no object is
/// found (the whole photo matches the background) or the object touches the whole border.
pub fn cut_out(photo: &RgbImage, config: &CutOutConfig) -> Option<Sprite> {
    let (w, h) = (photo.width(), photo.height());
    if w < 8 || h < 8 {
        return None;
    }
    let frame = ((w.min(h) as f64 * config.border_fraction).round() as u32).max(2);
    let mut hue_x = Vec::new();
    let mut hue_y = Vec::new();
    let mut sats = Vec::new();
    let mut vals = Vec::new();
    let mut hues = Vec::new();
    for (x, y, p) in photo.enumerate_pixels() {
        if x < frame || y < frame || x >= w - frame || y >= h - frame {
            let hsv = rgb_to_hsv(p.0);
            let a = hsv.hue_deg.to_radians();
            hue_x.push(a.cos() * hsv.saturation);
            hue_y.push(a.sin() * hsv.saturation);
            sats.push(hsv.saturation);
            vals.push(hsv.value);
            hues.push(hsv.hue_deg);
        }
    }
    let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len().max(1) as f32;
    let hue0 = mean(&hue_y)
        .atan2(mean(&hue_x))
        .to_degrees()
        .rem_euclid(360.0);
    let s0 = median(&mut sats.clone());
    let v0 = median(&mut vals.clone());
    let mad = |v: &[f32], c: f32| median(&mut v.iter().map(|x| (x - c).abs()).collect::<Vec<_>>());
    let tol_s = (config.spread_factor * mad(&sats, s0)).max(config.saturation_floor);
    let tol_v = (config.spread_factor * mad(&vals, v0)).max(config.value_floor);
    let hue_spread = median(
        &mut hues
            .iter()
            .map(|&hh| hue_distance_deg(hh, hue0))
            .collect::<Vec<_>>(),
    );
    let tol_h = (config.spread_factor * hue_spread).max(config.hue_floor_deg);
    let grey = s0 < config.grey_saturation;

    let mut foreground = GrayImage::new(w, h);
    for (x, y, p) in photo.enumerate_pixels() {
        let hsv = rgb_to_hsv(p.0);
        let background = (hsv.saturation - s0).abs() <= tol_s
            && (hsv.value - v0).abs() <= tol_v
            && (grey || hue_distance_deg(hsv.hue_deg, hue0) <= tol_h);
        if !background {
            foreground.put_pixel(x, y, Luma([255]));
        }
    }
    // The largest 8-connected component.
    let labels = connected_components(&foreground, Connectivity::Eight, Luma([0u8]));
    let mut counts: Vec<u64> = Vec::new();
    for p in labels.pixels() {
        let l = p.0[0] as usize;
        if l > 0 {
            if counts.len() <= l {
                counts.resize(l + 1, 0);
            }
            counts[l] += 1;
        }
    }
    let (best, _) = counts.iter().enumerate().skip(1).max_by_key(|(_, &n)| n)?;
    let mut mask = GrayImage::new(w, h);
    for (x, y, p) in labels.enumerate_pixels() {
        if p.0[0] as usize == best {
            mask.put_pixel(x, y, Luma([255]));
        }
    }
    // Hole filling: flood the non-object pixels from the border (4-connected); what is not
    // reached is a hole.
    let mut outside = vec![false; (w * h) as usize];
    let mut stack: Vec<(u32, u32)> = Vec::new();
    let idx = |x: u32, y: u32| (y * w + x) as usize;
    for x in 0..w {
        for y in [0, h - 1] {
            stack.push((x, y));
        }
    }
    for y in 0..h {
        for x in [0, w - 1] {
            stack.push((x, y));
        }
    }
    while let Some((x, y)) = stack.pop() {
        if mask.get_pixel(x, y).0[0] > 0 || outside[idx(x, y)] {
            continue;
        }
        outside[idx(x, y)] = true;
        if x > 0 {
            stack.push((x - 1, y));
        }
        if x + 1 < w {
            stack.push((x + 1, y));
        }
        if y > 0 {
            stack.push((x, y - 1));
        }
        if y + 1 < h {
            stack.push((x, y + 1));
        }
    }
    let (mut x0, mut y0, mut x1, mut y1) = (u32::MAX, u32::MAX, 0, 0);
    for y in 0..h {
        for x in 0..w {
            if !outside[idx(x, y)] {
                mask.put_pixel(x, y, Luma([255]));
                (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
            }
        }
    }
    if x1 < x0 || (x0 == 0 && y0 == 0 && x1 == w - 1 && y1 == h - 1) {
        return None;
    }
    let (cw, ch) = (x1 - x0 + 1, y1 - y0 + 1);
    Some(Sprite {
        rgb: image::imageops::crop_imm(photo, x0, y0, cw, ch).to_image(),
        mask: image::imageops::crop_imm(&mask, x0, y0, cw, ch).to_image(),
        origin_px: [x0, y0],
    })
}

/// How [`compose_dataset`] places objects.
#[derive(Debug, Clone, PartialEq)]
pub struct ComposeOptions {
    pub images: u32,
    pub seed: u64,
    /// Output image size (backgrounds are scaled to cover it and centre-cropped).
    pub size_px: [u32; 2],
    /// Objects per image.
    pub objects_per_image: [u32; 2],
    /// Longest side of a pasted object, as a share of the image's shorter side.
    pub object_size: [f64; 2],
    pub rotation_deg: [f64; 2],
    /// Brightness factor applied to the object's pixels.
    pub brightness: [f64; 2],
    /// A placement whose pixels overlap already pasted objects by more than this share of
    /// either is redrawn (boxes stay those of mostly visible objects).
    pub max_overlap: f64,
    /// Every n-th image goes to `val` (0: none).
    pub val_every: u32,
    pub cut_out: CutOutConfig,
}

impl Default for ComposeOptions {
    fn default() -> Self {
        Self {
            images: 100,
            seed: 0,
            size_px: [1280, 720],
            objects_per_image: [1, 4],
            object_size: [0.1, 0.4],
            rotation_deg: [-30.0, 30.0],
            brightness: [0.7, 1.3],
            max_overlap: 0.2,
            val_every: 10,
            cut_out: CutOutConfig::default(),
        }
    }
}

/// What [`compose_dataset`] did.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ComposeSummary {
    pub classes: Vec<String>,
    /// Photos cut out per class.
    pub sprites_per_class: Vec<usize>,
    /// Photos where no object was found (file and why).
    pub rejected_photos: Vec<String>,
    pub train_images: u32,
    pub val_images: u32,
    pub labels: u64,
    /// Objects drawn but not pasted: no free place in 20 tries.
    pub unplaced_objects: u64,
    pub data_yaml: PathBuf,
}

/// A composed image's record in `index.jsonl`.
#[derive(Debug, Clone, Serialize)]
pub struct ComposeRecord {
    pub image: String,
    pub split: String,
    pub background: String,
    /// `(class id, [x_min, y_min, x_max, y_max], source photo)`, pixel-edge coordinates.
    pub labels: Vec<(usize, [f64; 4], String)>,
}

/// The PNG and JPEG files of a folder, sorted by name.
pub fn image_files(dir: &Path) -> Result<Vec<PathBuf>, SimError> {
    let entries = std::fs::read_dir(dir).map_err(|cause| SimError::Io {
        path: dir.to_path_buf(),
        action: "list folder",
        cause,
    })?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_file()
                && p.extension().and_then(|e| e.to_str()).is_some_and(|e| {
                    matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg")
                })
        })
        .collect();
    files.sort();
    Ok(files)
}

/// An image file as 8-bit RGB.
pub fn load_rgb(path: &Path) -> Result<RgbImage, SimError> {
    crate::perception::image::load_dynamic(path)
        .map(|i| i.to_rgb8())
        .map_err(|e| SimError::Image {
            path: path.to_path_buf(),
            message: e.to_string(),
        })
}

/// One placement of a sprite: rotation and scale about its centre, then translation.
struct Placement {
    scale: f64,
    cos: f64,
    sin: f64,
    centre: [f64; 2],
    brightness: f32,
}

impl Placement {
    /// Output pixel -> sprite coordinates (pixel centres at integers).
    fn to_sprite(&self, x: f64, y: f64, sprite: &Sprite) -> (f64, f64) {
        let (dx, dy) = (x - self.centre[0], y - self.centre[1]);
        let u = (self.cos * dx + self.sin * dy) / self.scale;
        let v = (-self.sin * dx + self.cos * dy) / self.scale;
        (
            u + (sprite.rgb.width() as f64 - 1.0) / 2.0,
            v + (sprite.rgb.height() as f64 - 1.0) / 2.0,
        )
    }

    /// Bounding rectangle of the placed sprite in output pixels (inclusive), unclipped.
    fn extent(&self, sprite: &Sprite) -> [f64; 4] {
        let (hw, hh) = (
            sprite.rgb.width() as f64 / 2.0 * self.scale,
            sprite.rgb.height() as f64 / 2.0 * self.scale,
        );
        let rx = hw * self.cos.abs() + hh * self.sin.abs();
        let ry = hw * self.sin.abs() + hh * self.cos.abs();
        [
            self.centre[0] - rx - 1.0,
            self.centre[1] - ry - 1.0,
            self.centre[0] + rx + 1.0,
            self.centre[1] + ry + 1.0,
        ]
    }
}

/// Bilinear mask coverage and colour of a sprite at sprite coordinates `(u, v)`.
fn sample(sprite: &Sprite, u: f64, v: f64) -> Option<(f32, [f32; 3])> {
    let (w, h) = (sprite.rgb.width() as i64, sprite.rgb.height() as i64);
    let (x0, y0) = (u.floor() as i64, v.floor() as i64);
    let (fx, fy) = ((u - x0 as f64) as f32, (v - y0 as f64) as f32);
    let mut alpha = 0.0;
    let mut rgb = [0f32; 3];
    let mut weight_in = 0.0;
    for (dx, dy, wgt) in [
        (0, 0, (1.0 - fx) * (1.0 - fy)),
        (1, 0, fx * (1.0 - fy)),
        (0, 1, (1.0 - fx) * fy),
        (1, 1, fx * fy),
    ] {
        let (x, y) = (x0 + dx, y0 + dy);
        if x < 0 || y < 0 || x >= w || y >= h || wgt <= 0.0 {
            continue;
        }
        let m = sprite.mask.get_pixel(x as u32, y as u32).0[0] as f32 / 255.0;
        if m > 0.0 {
            let p = sprite.rgb.get_pixel(x as u32, y as u32).0;
            for c in 0..3 {
                rgb[c] += wgt * m * p[c] as f32;
            }
            weight_in += wgt * m;
        }
        alpha += wgt * m;
    }
    (alpha > 0.0 && weight_in > 0.0).then(|| (alpha, rgb.map(|c| c / weight_in)))
}

/// Composes a data set (module doc) into `out_dir`.
pub fn compose_dataset(
    objects_dir: &Path,
    backgrounds_dir: &Path,
    out_dir: &Path,
    options: &ComposeOptions,
    mut progress: impl FnMut(u32),
) -> Result<ComposeSummary, SimError> {
    let config_err = |field: &str, problem: String| SimError::Config {
        path: objects_dir.to_path_buf(),
        field: field.to_string(),
        problem,
    };
    let [w, h] = options.size_px;
    if w < 16 || h < 16 {
        return Err(config_err(
            "size",
            format!("expected at least 16x16, found {w}x{h}"),
        ));
    }
    let mut summary = ComposeSummary::default();
    let mut class_dirs: Vec<PathBuf> = std::fs::read_dir(objects_dir)
        .map_err(|cause| SimError::Io {
            path: objects_dir.to_path_buf(),
            action: "list object folder",
            cause,
        })?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    class_dirs.sort();
    let mut sprites: Vec<(usize, Sprite, String)> = Vec::new();
    for dir in &class_dirs {
        let class = dir
            .file_name()
            .map(|n| n.to_string_lossy().to_string())
            .unwrap_or_default();
        let id = summary.classes.len();
        let mut n = 0;
        for photo_path in image_files(dir)? {
            let photo = load_rgb(&photo_path)?;
            match cut_out(&photo, &options.cut_out) {
                Some(sprite) => {
                    sprites.push((id, sprite, photo_path.display().to_string()));
                    n += 1;
                }
                None => summary.rejected_photos.push(format!(
                    "{}: no object stands out from the background",
                    photo_path.display()
                )),
            }
        }
        summary.classes.push(class);
        summary.sprites_per_class.push(n);
    }
    if sprites.is_empty() {
        return Err(config_err(
            "objects",
            "expected class folders (objects/<class>/*.png) holding photos with a cut-out object"
                .to_string(),
        ));
    }
    let background_files = image_files(backgrounds_dir)?;
    if background_files.is_empty() {
        return Err(SimError::Config {
            path: backgrounds_dir.to_path_buf(),
            field: "backgrounds".to_string(),
            problem: "no PNG or JPEG images".to_string(),
        });
    }
    for split in ["train", "val"] {
        for kind in ["images", "labels"] {
            let d = out_dir.join(kind).join(split);
            std::fs::create_dir_all(&d).map_err(|cause| SimError::Io {
                path: d,
                action: "create folder",
                cause,
            })?;
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed ^ 0xc049_05e0_0001);
    let mut records = Vec::new();
    let draw = |rng: &mut ChaCha8Rng, r: [f64; 2]| {
        if r[1] > r[0] {
            rng.gen_range(r[0]..=r[1])
        } else {
            r[0]
        }
    };
    for i in 0..options.images {
        let bg_path = &background_files[rng.gen_range(0..background_files.len())];
        let mut canvas = super::dataset::fit_to_cover(&load_rgb(bg_path)?, w, h);
        // Owner of each pixel: 0 background, k + 1 the k-th pasted object.
        let mut owner = vec![0u16; (w * h) as usize];
        let count = rng.gen_range(
            options.objects_per_image[0]
                ..=options.objects_per_image[1].max(options.objects_per_image[0]),
        );
        let mut pasted: Vec<(usize, String, u64)> = Vec::new();
        for _ in 0..count {
            let (class, sprite, source) = &sprites[rng.gen_range(0..sprites.len())];
            let mut placed = false;
            for _attempt in 0..20 {
                let longest = sprite.rgb.width().max(sprite.rgb.height()) as f64;
                let scale = draw(&mut rng, options.object_size) * w.min(h) as f64 / longest;
                let angle = draw(&mut rng, options.rotation_deg).to_radians();
                let mut p = Placement {
                    scale,
                    cos: angle.cos(),
                    sin: angle.sin(),
                    centre: [0.0, 0.0],
                    brightness: draw(&mut rng, options.brightness) as f32,
                };
                let e = p.extent(sprite);
                let (half_w, half_h) = ((e[2] - e[0]) / 2.0, (e[3] - e[1]) / 2.0);
                if 2.0 * half_w >= w as f64 || 2.0 * half_h >= h as f64 {
                    continue;
                }
                p.centre = [
                    rng.gen_range(half_w..(w as f64 - half_w)),
                    rng.gen_range(half_h..(h as f64 - half_h)),
                ];
                let e = p.extent(sprite);
                let (xa, ya) = (e[0].max(0.0) as u32, e[1].max(0.0) as u32);
                let (xb, yb) = (
                    (e[2].ceil() as u32).min(w - 1),
                    (e[3].ceil() as u32).min(h - 1),
                );
                // Coverage and overlap with what is there.
                let mut cover = Vec::new();
                let mut overlap_with = vec![0u64; pasted.len() + 1];
                for y in ya..=yb {
                    for x in xa..=xb {
                        let (u, v) = p.to_sprite(x as f64, y as f64, sprite);
                        if let Some((alpha, rgb)) = sample(sprite, u, v) {
                            if alpha >= 0.5 {
                                let o = owner[(y * w + x) as usize] as usize;
                                if let Some(c) = overlap_with.get_mut(o) {
                                    *c += 1;
                                }
                            }
                            cover.push((x, y, alpha, rgb));
                        }
                    }
                }
                let own = cover.iter().filter(|c| c.2 >= 0.5).count() as u64;
                let too_much = own == 0
                    || pasted.iter().enumerate().any(|(k, (_, _, area))| {
                        let o = overlap_with.get(k + 1).copied().unwrap_or(0) as f64;
                        o > options.max_overlap * own as f64
                            || o > options.max_overlap * *area as f64
                    });
                if too_much {
                    continue;
                }
                let me = (pasted.len() + 1) as u16;
                for (x, y, alpha, rgb) in cover {
                    let dst = canvas.get_pixel_mut(x, y);
                    for (d, s) in dst.0.iter_mut().zip(rgb) {
                        let src = (s * p.brightness).clamp(0.0, 255.0);
                        *d = (alpha * src + (1.0 - alpha) * *d as f32).round() as u8;
                    }
                    if alpha >= 0.5 {
                        owner[(y * w + x) as usize] = me;
                    }
                }
                pasted.push((*class, source.clone(), own));
                placed = true;
                break;
            }
            if !placed {
                summary.unplaced_objects += 1;
            }
        }
        // Boxes from the pixels each object still owns.
        let mut bounds = vec![[u32::MAX, u32::MAX, 0, 0]; pasted.len()];
        for (k, &o) in owner.iter().enumerate() {
            if o > 0 {
                if let Some(b) = bounds.get_mut(o as usize - 1) {
                    let (x, y) = (k as u32 % w, k as u32 / w);
                    *b = [b[0].min(x), b[1].min(y), b[2].max(x), b[3].max(y)];
                }
            }
        }
        let split = if options.val_every > 0 && i % options.val_every == options.val_every - 1 {
            "val"
        } else {
            "train"
        };
        let stem = format!("{i:06}");
        let image_rel = format!("images/{split}/{stem}.png");
        let image_path = out_dir.join(&image_rel);
        canvas.save(&image_path).map_err(|e| SimError::Image {
            path: image_path.clone(),
            message: e.to_string(),
        })?;
        let mut lines = String::new();
        let mut labels = Vec::new();
        for ((class, source, _), b) in pasted.iter().zip(&bounds) {
            if b[2] < b[0] {
                continue;
            }
            let bx = [
                b[0] as f64 - 0.5,
                b[1] as f64 - 0.5,
                b[2] as f64 + 0.5,
                b[3] as f64 + 0.5,
            ];
            let [xc, yc, bw, bh] = super::dataset::yolo_box(&bx, w as f64, h as f64);
            lines.push_str(&format!("{class} {xc:.6} {yc:.6} {bw:.6} {bh:.6}\n"));
            labels.push((*class, bx, source.clone()));
        }
        let label_path = out_dir.join(format!("labels/{split}/{stem}.txt"));
        std::fs::write(&label_path, lines).map_err(|cause| SimError::Io {
            path: label_path,
            action: "write label file",
            cause,
        })?;
        summary.labels += labels.len() as u64;
        if split == "val" {
            summary.val_images += 1;
        } else {
            summary.train_images += 1;
        }
        records.push(ComposeRecord {
            image: image_rel,
            split: split.to_string(),
            background: bg_path.display().to_string(),
            labels,
        });
        progress(i + 1);
    }
    let mut jsonl = String::new();
    for r in &records {
        if let Ok(line) = serde_json::to_string(r) {
            jsonl.push_str(&line);
            jsonl.push('\n');
        }
    }
    let index = out_dir.join("index.jsonl");
    std::fs::write(&index, jsonl).map_err(|cause| SimError::Io {
        path: index,
        action: "write index.jsonl",
        cause,
    })?;
    let root = std::fs::canonicalize(out_dir).map_err(|cause| SimError::Io {
        path: out_dir.to_path_buf(),
        action: "resolve the data-set folder",
        cause,
    })?;
    let names: Vec<&str> = summary.classes.iter().map(String::as_str).collect();
    summary.data_yaml = super::dataset::write_data_yaml(
        out_dir,
        &root,
        &format!(
            "Written by `stereograsp dataset compose` ({} images, seed {}).",
            options.images, options.seed
        ),
        &names,
    )?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Rgb;

    /// A photo: light grey background with mild noise, a green square with a background-grey
    /// patch inside it (a hole to fill), and a two-pixel dark speck away from it.
    fn photo() -> RgbImage {
        let mut img = RgbImage::from_fn(120, 100, |x, y| {
            let n = ((x * 7 + y * 13) % 9) as u8;
            Rgb([196 + n, 198 + n, 195 + n])
        });
        for y in 30..70 {
            for x in 40..90 {
                img.put_pixel(x, y, Rgb([30, 160, 40]));
            }
        }
        for y in 45..52 {
            for x in 60..66 {
                img.put_pixel(x, y, Rgb([198, 199, 197]));
            }
        }
        img.put_pixel(10, 80, Rgb([20, 20, 20]));
        img.put_pixel(11, 80, Rgb([20, 20, 20]));
        img
    }

    #[test]
    fn cut_out_keeps_the_object_fills_its_hole_and_drops_specks() {
        let sprite = cut_out(&photo(), &CutOutConfig::default()).unwrap();
        assert_eq!(sprite.origin_px, [40, 30]);
        assert_eq!((sprite.rgb.width(), sprite.rgb.height()), (50, 40));
        assert_eq!(sprite.area_px(), 50 * 40, "the hole is filled");
    }

    #[test]
    fn a_blank_photo_has_no_object() {
        let blank = RgbImage::from_pixel(50, 50, Rgb([200, 200, 200]));
        assert!(cut_out(&blank, &CutOutConfig::default()).is_none());
    }

    #[test]
    fn a_coloured_background_uses_hue() {
        // Blue backdrop, yellow disc of radius 15.
        let img = RgbImage::from_fn(80, 80, |x, y| {
            let (dx, dy) = (x as f64 - 40.0, y as f64 - 40.0);
            if dx * dx + dy * dy <= 225.0 {
                Rgb([230, 210, 30])
            } else {
                Rgb([40, 60, 200])
            }
        });
        let sprite = cut_out(&img, &CutOutConfig::default()).unwrap();
        assert_eq!(sprite.origin_px, [25, 25]);
        assert_eq!((sprite.rgb.width(), sprite.rgb.height()), (31, 31));
    }
}
