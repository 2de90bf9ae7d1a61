//! Whole-to-part detection (the maritime seed): detect on the whole image first; where nothing
//! is found, or a target is smaller than a configured size (a far boat in a 4096x3072 frame
//! shrinks to a few input pixels once the frame is letterboxed), tile the image into
//! overlapping sub-images, detect in each at full resolution and merge everything with NMS.

use image::RgbImage;
use serde::{Deserialize, Serialize};

use super::nms::nms_per_class;
use super::{DetectError, Detection, Detector};

/// When and how [`detect_whole_to_part`] tiles.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TilingConfig {
    /// Tile side in image pixels (tiles at the right and bottom edges are moved inwards, so
    /// every tile is full size when the image is large enough).
    pub tile_px: u32,
    /// Overlap of neighbouring tiles as a share of the tile side, in [0, 0.9]: an object up to
    /// about `overlap * tile_px` wide lies whole in at least one tile.
    pub overlap: f64,
    /// Tile when a whole-image detection's shorter side is below this many image pixels; 0:
    /// only when the whole image gives nothing.
    pub min_target_px: f64,
    /// Tile always, whatever the whole image gave.
    pub always: bool,
    /// IoU above which boxes of one class from the whole image and the tiles are merged.
    pub merge_iou: f64,
}

impl Default for TilingConfig {
    fn default() -> Self {
        Self {
            tile_px: 640,
            overlap: 0.25,
            min_target_px: 24.0,
            always: false,
            merge_iou: 0.5,
        }
    }
}

/// A rectangle of an image: `x0, y0` (top-left pixel) and size, all inside the image.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Crop {
    pub x0: u32,
    pub y0: u32,
    pub width: u32,
    pub height: u32,
}

impl Crop {
    /// The crop around a pixel-edge box grown by `margin` of its width and height on each side,
    /// clipped to a `w x h` image; `None` when nothing of it is inside.
    pub fn around(b: &[f64; 4], margin: f64, w: u32, h: u32) -> Option<Self> {
        let (bw, bh) = (b[2] - b[0], b[3] - b[1]);
        let x0 = (b[0] - margin * bw + 0.5).floor().max(0.0);
        let y0 = (b[1] - margin * bh + 0.5).floor().max(0.0);
        let x1 = (b[2] + margin * bw + 0.5).ceil().min(w as f64);
        let y1 = (b[3] + margin * bh + 0.5).ceil().min(h as f64);
        (x1 > x0 && y1 > y0 && x0.is_finite() && y0.is_finite()).then_some(Self {
            x0: x0 as u32,
            y0: y0 as u32,
            width: (x1 - x0) as u32,
            height: (y1 - y0) as u32,
        })
    }

    /// The crop's pixels as an image of its own.
    pub fn extract(&self, image: &RgbImage) -> RgbImage {
        image::imageops::crop_imm(image, self.x0, self.y0, self.width, self.height).to_image()
    }

    /// A box in the crop's pixel coordinates as a box in the image's.
    pub fn to_image(&self, b: &[f64; 4]) -> [f64; 4] {
        let (dx, dy) = (self.x0 as f64, self.y0 as f64);
        [b[0] + dx, b[1] + dy, b[2] + dx, b[3] + dy]
    }
}

/// Origins of overlapping tiles of side `tile` along an axis of `n` pixels.
fn tile_origins(n: u32, tile: u32, overlap: f64) -> Vec<u32> {
    if n <= tile {
        return vec![0];
    }
    let stride = ((tile as f64 * (1.0 - overlap)).round() as u32).max(1);
    let mut origins = Vec::new();
    let mut x = 0;
    while x + tile < n {
        origins.push(x);
        x += stride;
    }
    origins.push(n - tile);
    origins
}

/// The tiles of a `w x h` image.
pub fn tiles(w: u32, h: u32, config: &TilingConfig) -> Vec<Crop> {
    let tile = config.tile_px.max(1);
    let mut out = Vec::new();
    for &y0 in &tile_origins(h, tile, config.overlap) {
        for &x0 in &tile_origins(w, tile, config.overlap) {
            out.push(Crop {
                x0,
                y0,
                width: tile.min(w),
                height: tile.min(h),
            });
        }
    }
    out
}

/// Whole-to-part detection (module doc). Boxes from a tile that touch one of the tile's inner
/// borders (an edge that is not the image's) are dropped: they are objects cut by the tile, found
/// whole by a neighbouring tile or the whole image.
pub fn detect_whole_to_part(
    detector: &mut dyn Detector,
    image: &RgbImage,
    config: &TilingConfig,
    max_detections: usize,
) -> Result<Vec<Detection>, DetectError> {
    if !(0.0..=0.9).contains(&config.overlap) || config.tile_px < 32 {
        return Err(DetectError::Config {
            field: "tiling".to_string(),
            problem: format!(
                "expected tile_px >= 32 and overlap in [0, 0.9], found {} and {}",
                config.tile_px, config.overlap
            ),
        });
    }
    let whole = detector.detect(image)?;
    let small = whole
        .iter()
        .any(|d| d.width_px().min(d.height_px()) < config.min_target_px);
    let (w, h) = (image.width(), image.height());
    if !(config.always || whole.is_empty() || small) || (w <= config.tile_px && h <= config.tile_px)
    {
        return Ok(whole);
    }
    let mut all = whole;
    for crop in tiles(w, h, config) {
        let sub = crop.extract(image);
        for mut d in detector.detect(&sub)? {
            let edge = 1.0;
            let b = d.box_px;
            let cut = (crop.x0 > 0 && b[0] < -0.5 + edge)
                || (crop.y0 > 0 && b[1] < -0.5 + edge)
                || (crop.x0 + crop.width < w && b[2] > crop.width as f64 - 0.5 - edge)
                || (crop.y0 + crop.height < h && b[3] > crop.height as f64 - 0.5 - edge);
            if cut {
                continue;
            }
            d.box_px = crop.to_image(&d.box_px);
            d.grasp_region_px = crop.to_image(&d.grasp_region_px);
            all.push(d);
        }
    }
    let keep = nms_per_class(
        &all,
        |d| d.confidence,
        |d| d.class_id,
        |d| d.box_px,
        config.merge_iou,
        max_detections,
    );
    Ok(keep
        .into_iter()
        .filter_map(|i| all.get(i).cloned())
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tiles_cover_the_image_with_overlap() {
        let config = TilingConfig {
            tile_px: 1024,
            overlap: 0.25,
            ..TilingConfig::default()
        };
        let t = tiles(4096, 3072, &config);
        let xs: Vec<u32> = t.iter().filter(|c| c.y0 == 0).map(|c| c.x0).collect();
        assert_eq!(xs, vec![0, 768, 1536, 2304, 3072]);
        let ys: Vec<u32> = t.iter().filter(|c| c.x0 == 0).map(|c| c.y0).collect();
        assert_eq!(ys, vec![0, 768, 1536, 2048]);
        assert!(t
            .iter()
            .all(|c| c.x0 + c.width <= 4096 && c.y0 + c.height <= 3072));
        // A small image is one tile.
        assert_eq!(tiles(640, 480, &config).len(), 1);
    }

    #[test]
    fn crop_maps_boxes_back_and_clips() {
        let c = Crop::around(&[99.5, 49.5, 199.5, 149.5], 0.5, 220, 1000).unwrap();
        assert_eq!((c.x0, c.y0, c.width, c.height), (50, 0, 170, 200));
        assert_eq!(c.to_image(&[-0.5, -0.5, 9.5, 9.5]), [49.5, -0.5, 59.5, 9.5]);
        assert!(Crop::around(&[5000.0, 0.0, 5010.0, 10.0], 0.0, 100, 100).is_none());
    }
}

#[cfg(test)]
mod detect_tests {
    use super::*;

    /// Finds a bright square wherever the image is exactly white, but only when the square is at
    /// least `min_px` pixels wide in the image it is given (like a network that cannot see
    /// targets smaller than a few input pixels): a stand-in for the network, to test the tiling
    /// logic alone.
    struct WhiteSquares {
        min_px: u32,
        calls: Vec<(u32, u32)>,
        names: Vec<String>,
    }

    impl Detector for WhiteSquares {
        fn class_names(&self) -> &[String] {
            &self.names
        }
        fn detect(&mut self, image: &RgbImage) -> Result<Vec<Detection>, DetectError> {
            self.calls.push((image.width(), image.height()));
            let (mut x0, mut y0, mut x1, mut y1) = (u32::MAX, u32::MAX, 0, 0);
            for (x, y, p) in image.enumerate_pixels() {
                if p.0 == [255, 255, 255] {
                    (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
                }
            }
            // "Sees" it only if the image is small enough relative to the square.
            let visible = x1 >= x0 && (x1 - x0 + 1) * 2048 / image.width().max(1) >= self.min_px;
            Ok(if visible {
                let b = [
                    x0 as f64 - 0.5,
                    y0 as f64 - 0.5,
                    x1 as f64 + 0.5,
                    y1 as f64 + 0.5,
                ];
                vec![Detection {
                    class_id: 0,
                    class_name: "boat".into(),
                    confidence: 0.8,
                    box_px: b,
                    grasp_region_px: b,
                }]
            } else {
                Vec::new()
            })
        }
    }

    #[test]
    fn a_target_too_small_for_the_whole_image_is_found_in_a_tile() {
        let mut image = RgbImage::from_pixel(4096, 3072, image::Rgb([20, 40, 60]));
        for y in 2000..2010 {
            for x in 3000..3012 {
                image.put_pixel(x, y, image::Rgb([255, 255, 255]));
            }
        }
        let mut detector = WhiteSquares {
            min_px: 20,
            calls: Vec::new(),
            names: vec!["boat".into()],
        };
        let config = TilingConfig {
            tile_px: 1024,
            ..TilingConfig::default()
        };
        let found = detect_whole_to_part(&mut detector, &image, &config, 100).unwrap();
        // Whole image first (nothing), then the 5 x 4 tiles.
        assert_eq!(detector.calls[0], (4096, 3072));
        assert_eq!(detector.calls.len(), 1 + 20);
        // Several overlapping tiles see it; NMS merges them into one box in image coordinates.
        assert_eq!(found.len(), 1, "{found:?}");
        assert_eq!(found[0].box_px, [2999.5, 1999.5, 3011.5, 2009.5]);
    }

    #[test]
    fn no_tiling_when_the_whole_image_finds_large_targets() {
        let mut image = RgbImage::from_pixel(2048, 1536, image::Rgb([0, 0, 0]));
        for y in 100..200 {
            for x in 100..200 {
                image.put_pixel(x, y, image::Rgb([255, 255, 255]));
            }
        }
        let mut detector = WhiteSquares {
            min_px: 20,
            calls: Vec::new(),
            names: vec!["boat".into()],
        };
        let found =
            detect_whole_to_part(&mut detector, &image, &TilingConfig::default(), 100).unwrap();
        assert_eq!(detector.calls.len(), 1);
        assert_eq!(found.len(), 1);
    }
}
