//! Images as users have them: PNG or JPEG, grey or colour, 8 or 16 bit, loaded into one
//! floating-point grey representation for the vision code, with errors that name the file.
//!
//! Pixel convention: `data[y * width + x]` is the pixel whose centre is at image coordinates
//! `(x, y)`; x right, y down, the centre of the top-left pixel at `(0, 0)`.

use std::path::{Path, PathBuf};

use crate::geometry::rectify::RectificationMap;
use crate::geometry::ImageSize;

/// Why an image could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ImageError {
    // `reason`, not `source`: the message carries it, so a printed error chain does not repeat it.
    #[error("{}: cannot read image: {reason}", path.display())]
    Read {
        path: PathBuf,
        reason: std::io::Error,
    },
    #[error("{}: not a PNG or JPEG image this build can decode: {message}", path.display())]
    Decode { path: PathBuf, message: String },
    #[error("{}: image is {found}, expected {expected} ({reason})", path.display())]
    Size {
        path: PathBuf,
        found: ImageSize,
        expected: ImageSize,
        reason: String,
    },
    #[error("{}: image is empty (0 pixels)", path.display())]
    Empty { path: PathBuf },
}

/// A single-channel floating-point image, intensities in `[0, 1]` whatever the source depth.
#[derive(Debug, Clone, PartialEq)]
pub struct GrayImage {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

impl GrayImage {
    /// A constant image.
    pub fn new(width: usize, height: usize, value: f32) -> Self {
        Self {
            width,
            height,
            data: vec![value; width * height],
        }
    }

    pub fn size(&self) -> ImageSize {
        ImageSize::new(self.width as u32, self.height as u32)
    }

    /// The pixel at integer coordinates, `None` outside.
    pub fn get(&self, x: usize, y: usize) -> Option<f32> {
        (x < self.width && y < self.height).then(|| self.data[y * self.width + x])
    }

    /// Bilinear sample at image coordinates (pixel centres at integers). `None` outside
    /// `[0, width-1] x [0, height-1]`.
    #[inline]
    pub fn sample_bilinear(&self, x: f64, y: f64) -> Option<f32> {
        let (w, h) = (self.width, self.height);
        if !(x >= 0.0
            && y >= 0.0
            && x <= w.saturating_sub(1) as f64
            && y <= h.saturating_sub(1) as f64)
        {
            return None;
        }
        // x, y >= 0 here, so truncation is the floor (and needs no libm call).
        let x0 = (x as usize).min(w.saturating_sub(2));
        let y0 = (y as usize).min(h.saturating_sub(2));
        let fx = (x - x0 as f64) as f32;
        let fy = (y - y0 as f64) as f32;
        // The next column and row, or the same one in an image one pixel wide or high.
        let dx = usize::from(w > 1);
        let dy = if h > 1 { w } else { 0 };
        let i = y0 * w + x0;
        let (a, b) = (*self.data.get(i)?, *self.data.get(i + dx)?);
        let (c, d) = (*self.data.get(i + dy)?, *self.data.get(i + dy + dx)?);
        let top = a + (b - a) * fx;
        let bottom = c + (d - c) * fx;
        Some(top + (bottom - top) * fy)
    }

    /// Bilinear samples at `(x + i, y + j)` for `i, j` in `-h..=h`, row by row, into `out`, or
    /// `None` (with `out` cleared) when any falls outside: the same values as
    /// [`Self::sample_bilinear`] at each, but the interpolation weights, shared by the whole
    /// patch, are computed once.
    pub fn sample_patch_bilinear(
        &self,
        x: f64,
        y: f64,
        h: usize,
        out: &mut Vec<f32>,
    ) -> Option<()> {
        out.clear();
        let (w, ht) = (self.width, self.height);
        let hf = h as f64;
        // Interior: every sample's cell and its right and lower neighbours inside the image.
        let (x_lo, y_lo) = (x - hf, y - hf);
        if !(x_lo >= 0.0 && y_lo >= 0.0 && x + hf < (w as f64 - 1.0) && y + hf < (ht as f64 - 1.0))
        {
            for j in -(h as i64)..=h as i64 {
                for i in -(h as i64)..=h as i64 {
                    match self.sample_bilinear(x + i as f64, y + j as f64) {
                        Some(v) => out.push(v),
                        None => {
                            out.clear();
                            return None;
                        }
                    }
                }
            }
            return Some(());
        }
        let (x0, y0) = (x as usize, y as usize);
        let fx = (x - x0 as f64) as f32;
        let fy = (y - y0 as f64) as f32;
        for j in 0..=2 * h {
            let row = (y0 + j - h) * w + x0 - h;
            let (top, bottom) = (
                self.data.get(row..row + 2 * h + 2)?,
                self.data.get(row + w..row + w + 2 * h + 2)?,
            );
            for i in 0..=2 * h {
                let t = top[i] + (top[i + 1] - top[i]) * fx;
                let b = bottom[i] + (bottom[i + 1] - bottom[i]) * fx;
                out.push(t + (b - t) * fy);
            }
        }
        Some(())
    }

    /// Bilinear sample and its gradient `(value, d/dx, d/dy)` at image coordinates. The
    /// gradient is `I(x + 1/2, y) - I(x - 1/2, y)` (and the same in y) of the bilinear
    /// interpolant `I`: the interpolant's own slope at the middle of each pixel cell, linearly
    /// interpolated between cell middles. It is continuous (the interpolant's derivative jumps at
    /// pixel edges, which stalls Gauss-Newton at a minimum on an edge) and, unlike central
    /// differences over two pixels, keeps the full slope of a sharp edge: central differences
    /// halve it, and a Gauss-Newton step taken with half the slope overshoots by nearly twice the
    /// error and oscillates. `None` where the stencil would leave the image, that is outside
    /// `[1, width-2] x [1, height-2]`, and in images less than 4 pixels wide or high.
    #[inline(always)]
    pub fn sample_bilinear_with_gradient(&self, x: f64, y: f64) -> Option<(f32, f32, f32)> {
        let (pixels, fx, fy) = self.gradient_stencil(x, y)?;
        Some(interpolate_with_gradient(&pixels, fx, fy))
    }

    /// The pixels [`Self::sample_bilinear_with_gradient`] reads at `(x, y)` (see
    /// [`interpolate_with_gradient`] for their order) and the point's fractions within its
    /// cell, or `None` where the stencil would leave the image.
    #[inline(always)]
    fn gradient_stencil(&self, x: f64, y: f64) -> Option<([f32; STENCIL], f32, f32)> {
        let (w, h) = (self.width, self.height);
        if w < 4 || h < 4 {
            return None;
        }
        if !(x >= 1.0
            && y >= 1.0
            && x <= w.saturating_sub(2) as f64
            && y <= h.saturating_sub(2) as f64)
        {
            return None;
        }
        // w >= 4 and 1 <= x <= w - 2, so 1 <= x0 <= w - 3 and x0 + 2 <= w - 1 (and the same
        // for rows).
        let x0 = (x as usize).min(w - 3);
        let y0 = (y as usize).min(h - 3);
        let fx = (x - x0 as f64) as f32;
        let fy = (y - y0 as f64) as f32;
        // The 4x4 stencil, rows y0 - 1 .. y0 + 2 and columns x0 - 1 .. x0 + 2, all inside the
        // image (above), read whole: the slopes then select between values already loaded,
        // without branches on the sub-pixel position (which no predictor guesses).
        let first = (y0 - 1) * w + x0 - 1;
        let stencil = self.data.get(first..first + 3 * w + 4)?;
        let row =
            |k: usize| -> Option<&[f32; 4]> { stencil.get(k * w..k * w + 4)?.try_into().ok() };
        let (r0, r1, r2, r3) = (row(0)?, row(1)?, row(2)?, row(3)?);
        Some((
            [
                r1[0], r1[1], r1[2], r1[3], r2[0], r2[1], r2[2], r2[3], r0[1], r0[2], r3[1], r3[2],
            ],
            fx,
            fy,
        ))
    }

    /// [`Self::sample_bilinear_with_gradient`] at each point `(xs[k], ys[k])` (equal lengths),
    /// into `value`, `gx` and `gy` (cleared first), or `None` when any point's stencil leaves
    /// the image: the same values, computed [`GRADIENT_BATCH`] points at a time, the stencils
    /// gathered first and the interpolation then run over the batch, a loop the compiler
    /// vectorises (the same arithmetic on each lane, so the same values).
    #[inline(always)]
    pub fn sample_bilinear_with_gradient_many(
        &self,
        xs: &[f64],
        ys: &[f64],
        value: &mut Vec<f32>,
        gx: &mut Vec<f32>,
        gy: &mut Vec<f32>,
    ) -> Option<()> {
        value.clear();
        gx.clear();
        gy.clear();
        for (xs, ys) in xs.chunks(GRADIENT_BATCH).zip(ys.chunks(GRADIENT_BATCH)) {
            // Lane-major: `pixels[k][lane]`, so that the interpolation loop reads each operand
            // as one vector.
            let mut pixels = [[0.0f32; GRADIENT_BATCH]; STENCIL];
            let (mut fx, mut fy) = ([0.0f32; GRADIENT_BATCH], [0.0f32; GRADIENT_BATCH]);
            for (lane, (&x, &y)) in xs.iter().zip(ys).enumerate() {
                let (p, a, b) = self.gradient_stencil(x, y)?;
                for (k, v) in p.into_iter().enumerate() {
                    pixels[k][lane] = v;
                }
                (fx[lane], fy[lane]) = (a, b);
            }
            let mut out = [[0.0f32; GRADIENT_BATCH]; 3];
            for lane in 0..GRADIENT_BATCH {
                let p = std::array::from_fn(|k| pixels[k][lane]);
                let (v, dx, dy) = interpolate_with_gradient(&p, fx[lane], fy[lane]);
                (out[0][lane], out[1][lane], out[2][lane]) = (v, dx, dy);
            }
            let n = xs.len();
            value.extend_from_slice(&out[0][..n]);
            gx.extend_from_slice(&out[1][..n]);
            gy.extend_from_slice(&out[2][..n]);
        }
        Some(())
    }

    /// Converts a decoded image of any layout and depth to grey, with the ITU-R BT.601 luma
    /// weights on colour (as OpenCV's `COLOR_RGB2GRAY`), keeping 16-bit precision.
    pub fn from_dynamic(image: &image::DynamicImage) -> Self {
        let width = image.width() as usize;
        let height = image.height() as usize;
        let data = match image {
            image::DynamicImage::ImageLuma8(g) => {
                g.as_raw().iter().map(|&v| v as f32 / 255.0).collect()
            }
            image::DynamicImage::ImageLuma16(g) => {
                g.as_raw().iter().map(|&v| v as f32 / 65535.0).collect()
            }
            image::DynamicImage::ImageLumaA8(_) | image::DynamicImage::ImageLumaA16(_) => image
                .to_luma16()
                .as_raw()
                .iter()
                .map(|&v| v as f32 / 65535.0)
                .collect(),
            other => {
                let rgb = other.to_rgb32f();
                rgb.pixels()
                    .map(|p| (0.299 * p[0] + 0.587 * p[1] + 0.114 * p[2]).clamp(0.0, 1.0))
                    .collect()
            }
        };
        Self {
            width,
            height,
            data,
        }
    }

    /// 8-bit grey image of this one (rounded, clamped), for writing.
    pub fn to_luma8(&self) -> image::GrayImage {
        let raw = self
            .data
            .iter()
            .map(|&v| (v * 255.0).round().clamp(0.0, 255.0) as u8)
            .collect();
        image::GrayImage::from_raw(self.width as u32, self.height as u32, raw)
            .unwrap_or_else(|| image::GrayImage::new(self.width as u32, self.height as u32))
    }

    /// Resamples the image through a rectification map (bilinear), like OpenCV's `remap`.
    /// Rectified pixels whose source lies outside the image get `fill`.
    pub fn remap(&self, map: &RectificationMap, fill: f32) -> GrayImage {
        let data = map
            .map_x_px
            .iter()
            .zip(&map.map_y_px)
            .map(|(&x, &y)| self.sample_bilinear(x as f64, y as f64).unwrap_or(fill))
            .collect();
        GrayImage {
            width: map.size.width_px as usize,
            height: map.size.height_px as usize,
            data,
        }
    }
}

/// Decodes an image file, detecting the format from its content (not the extension).
pub fn load_dynamic(path: &Path) -> Result<image::DynamicImage, ImageError> {
    let reader = image::ImageReader::open(path).map_err(|source| ImageError::Read {
        path: path.to_path_buf(),
        reason: source,
    })?;
    let reader = reader
        .with_guessed_format()
        .map_err(|source| ImageError::Read {
            path: path.to_path_buf(),
            reason: source,
        })?;
    let image = reader.decode().map_err(|e| ImageError::Decode {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    if image.width() == 0 || image.height() == 0 {
        return Err(ImageError::Empty {
            path: path.to_path_buf(),
        });
    }
    Ok(image)
}

/// Loads any supported image as grey `[0, 1]`.
pub fn load_gray(path: &Path) -> Result<GrayImage, ImageError> {
    Ok(GrayImage::from_dynamic(&load_dynamic(path)?))
}

/// Loads a stereo pair as grey and checks both have the same size and, when given, the size the
/// calibration expects.
pub fn load_stereo_pair(
    left: &Path,
    right: &Path,
    expected: Option<ImageSize>,
) -> Result<(GrayImage, GrayImage), ImageError> {
    let l = load_gray(left)?;
    let r = load_gray(right)?;
    if let Some(expected) = expected {
        for (path, image) in [(left, &l), (right, &r)] {
            if image.size() != expected {
                return Err(ImageError::Size {
                    path: path.to_path_buf(),
                    found: image.size(),
                    expected,
                    reason: "the calibration's image size".to_string(),
                });
            }
        }
    }
    if l.size() != r.size() {
        return Err(ImageError::Size {
            path: right.to_path_buf(),
            found: r.size(),
            expected: l.size(),
            reason: format!("the size of the left image {}", left.display()),
        });
    }
    Ok((l, r))
}

/// A disparity map: `data[y * width + x]` is `u_left - u_right` in pixels for the left pixel
/// `(x, y)`, NaN where unknown.
#[derive(Debug, Clone, PartialEq)]
pub struct DisparityMap {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

impl DisparityMap {
    /// Reads a ground-truth disparity PNG (8 or 16 bit grey) where `disparity = value / scale`
    /// and `value == 0` means unknown (Middlebury's convention: scale 1 for full-size 8-bit maps,
    /// 4 for quarter size, 256 for KITTI's 16-bit maps).
    pub fn from_png(path: &Path, levels_per_px: f32) -> Result<Self, ImageError> {
        let image = load_dynamic(path)?;
        let width = image.width() as usize;
        let height = image.height() as usize;
        let values: Vec<f32> = match &image {
            image::DynamicImage::ImageLuma16(g) => g.as_raw().iter().map(|&v| v as f32).collect(),
            other => other
                .to_luma8()
                .as_raw()
                .iter()
                .map(|&v| v as f32)
                .collect(),
        };
        let data = values
            .into_iter()
            .map(|v| {
                if v == 0.0 {
                    f32::NAN
                } else {
                    v / levels_per_px
                }
            })
            .collect();
        Ok(Self {
            width,
            height,
            data,
        })
    }

    /// The disparity at a pixel, `None` outside or where unknown.
    pub fn get(&self, x: usize, y: usize) -> Option<f32> {
        if x >= self.width || y >= self.height {
            return None;
        }
        let d = self.data[y * self.width + x];
        d.is_finite().then_some(d)
    }
}

/// Pixels in a [`GrayImage::sample_bilinear_with_gradient`] stencil.
const STENCIL: usize = 12;

/// Points per batch of [`GrayImage::sample_bilinear_with_gradient_many`]: two AVX2 vectors.
pub const GRADIENT_BATCH: usize = 16;

/// The bilinear value and gradient at fractions `(fx, fy)` of the cell whose corners are the
/// stencil's `a = p[1], b = p[2], c = p[5], d = p[6]`; `p[0..4]` is the cell's upper row from the
/// column before to the one after, `p[4..8]` its lower row, `p[8..10]` the row above's two
/// middle pixels and `p[10..12]` the row below's (see
/// [`GrayImage::sample_bilinear_with_gradient`] for the gradient).
#[inline(always)]
fn interpolate_with_gradient(p: &[f32; STENCIL], fx: f32, fy: f32) -> (f32, f32, f32) {
    let (a, b, c, d) = (p[1], p[2], p[5], p[6]);
    let lerp = |p: f32, q: f32, t: f32| p + (q - p) * t;
    let value = lerp(lerp(a, b, fx), lerp(c, d, fx), fy);
    // The slope along one axis at fraction `t` of the cell [0, 1] whose samples before, at the
    // start, at the end and after are `m, p, q, n`: the cell's slope `q - p` at its middle,
    // interpolated towards the neighbouring cell's.
    let slope = |m: f32, p: f32, q: f32, n: f32, t: f32| {
        let (from, to, s) = if t < 0.5 {
            (p - m, q - p, t + 0.5)
        } else {
            (q - p, n - q, t - 0.5)
        };
        lerp(from, to, s)
    };
    let gx = lerp(slope(p[0], a, b, p[3], fx), slope(p[4], c, d, p[7], fx), fy);
    let gy = lerp(
        slope(p[8], a, c, p[10], fy),
        slope(p[9], b, d, p[11], fy),
        fx,
    );
    (value, gx, gy)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sampled_patch_equals_its_samples_one_by_one() {
        let img = GrayImage {
            width: 17,
            height: 13,
            data: (0..17 * 13)
                .map(|k| ((k * 37) % 101) as f32 / 101.0)
                .collect(),
        };
        let mut out = Vec::new();
        // Interior, touching the borders (the per-sample path), and outside.
        for &(x, y) in &[
            (8.3, 6.7),
            (3.0, 3.0),
            (2.5, 9.1),
            (13.99, 9.5),
            (14.2, 6.0),
            (1.0, 1.0),
        ] {
            let got = img.sample_patch_bilinear(x, y, 2, &mut out);
            let mut want = Vec::new();
            let all = (-2..=2).all(|j| {
                (-2..=2).all(|i| {
                    img.sample_bilinear(x + i as f64, y + j as f64)
                        .map(|v| want.push(v))
                        .is_some()
                })
            });
            assert_eq!(got.is_some(), all, "at ({x}, {y})");
            if all {
                for (a, b) in out.iter().zip(&want) {
                    assert!((a - b).abs() < 1e-6, "at ({x}, {y}): {a} against {b}");
                }
            } else {
                assert!(out.is_empty());
            }
        }
    }

    #[test]
    fn all_depths_and_layouts_load_to_the_same_grey() {
        let dir = tempfile::tempdir().unwrap();
        let (w, h) = (8u32, 4u32);
        let g8 = image::GrayImage::from_fn(w, h, |x, y| image::Luma([(x * 30 + y * 5) as u8]));
        let g16 = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(w, h, |x, y| {
            image::Luma([((x * 30 + y * 5) as u16) * 257])
        });
        let rgb = image::RgbImage::from_fn(w, h, |x, y| {
            let v = (x * 30 + y * 5) as u8;
            image::Rgb([v, v, v])
        });
        let paths = [
            dir.path().join("g8.png"),
            dir.path().join("g16.png"),
            dir.path().join("rgb.png"),
        ];
        g8.save(&paths[0]).unwrap();
        g16.save(&paths[1]).unwrap();
        rgb.save(&paths[2]).unwrap();
        let images: Vec<GrayImage> = paths.iter().map(|p| load_gray(p).unwrap()).collect();
        for img in &images[1..] {
            for (a, b) in images[0].data.iter().zip(&img.data) {
                assert!((a - b).abs() < 1e-6);
            }
        }
        // JPEG with a misleading extension: the content decides.
        let jpeg_as_png = dir.path().join("photo with space.png");
        rgb.save_with_format(&jpeg_as_png, image::ImageFormat::Jpeg)
            .unwrap();
        assert_eq!(
            load_gray(&jpeg_as_png).unwrap().size(),
            ImageSize::new(w, h)
        );
    }

    #[test]
    fn bad_files_name_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("missing.png");
        assert!(load_gray(&missing)
            .unwrap_err()
            .to_string()
            .contains("missing.png"));
        let garbage = dir.path().join("garbage.png");
        std::fs::write(&garbage, b"not an image at all").unwrap();
        let e = load_gray(&garbage).unwrap_err().to_string();
        assert!(e.contains("garbage.png"), "{e}");
    }

    #[test]
    fn pair_size_mismatch_is_reported() {
        let dir = tempfile::tempdir().unwrap();
        let l = dir.path().join("l.png");
        let r = dir.path().join("r.png");
        image::GrayImage::new(8, 4).save(&l).unwrap();
        image::GrayImage::new(6, 4).save(&r).unwrap();
        let e = load_stereo_pair(&l, &r, None).unwrap_err().to_string();
        assert!(
            e.contains("r.png") && e.contains("6x4") && e.contains("8x4"),
            "{e}"
        );
        let e = load_stereo_pair(&l, &l, Some(ImageSize::new(640, 480)))
            .unwrap_err()
            .to_string();
        assert!(e.contains("640x480"), "{e}");
    }

    #[test]
    fn bilinear_sampling_interpolates() {
        let img = GrayImage {
            width: 2,
            height: 2,
            data: vec![0.0, 1.0, 2.0, 3.0],
        };
        assert_eq!(img.sample_bilinear(0.5, 0.5), Some(1.5));
        assert_eq!(img.sample_bilinear(1.0, 1.0), Some(3.0));
        assert_eq!(img.sample_bilinear(1.01, 0.0), None);
    }

    #[test]
    fn the_sampled_gradient_is_exact_on_a_ramp_and_continuous_across_pixel_edges() {
        // A ramp: every cell's slope is the same, so is their interpolation.
        let (w, h) = (9usize, 7usize);
        let ramp = GrayImage {
            width: w,
            height: h,
            data: (0..w * h)
                .map(|k| 0.5 * (k % w) as f32 - 0.25 * (k / w) as f32)
                .collect(),
        };
        for (x, y) in [(1.0, 1.0), (3.3, 2.7), (7.0, 5.0), (4.999, 3.001)] {
            let (v, gx, gy) = ramp.sample_bilinear_with_gradient(x, y).unwrap();
            assert!((v - ramp.sample_bilinear(x, y).unwrap()).abs() < 1e-6);
            assert!(
                (gx - 0.5).abs() < 1e-6 && (gy + 0.25).abs() < 1e-6,
                "{gx} {gy}"
            );
        }
        // Outside [1, w - 2] x [1, h - 2] the stencil would leave the image.
        assert_eq!(ramp.sample_bilinear_with_gradient(0.99, 3.0), None);
        assert_eq!(ramp.sample_bilinear_with_gradient(3.0, 5.01), None);
        // On a curved image the gradient has no jump at a pixel edge (the derivative of the
        // bilinear interpolant has one).
        let curved = GrayImage {
            width: w,
            height: h,
            data: (0..w * h).map(|k| ((k % w) as f32).powi(2)).collect(),
        };
        let (_, before, _) = curved.sample_bilinear_with_gradient(3.999, 3.0).unwrap();
        let (_, after, _) = curved.sample_bilinear_with_gradient(4.001, 3.0).unwrap();
        assert!(
            (before - 8.0).abs() < 0.01 && (after - 8.0).abs() < 0.01,
            "{before} {after}"
        );
        let tiny = GrayImage::new(3, 3, 1.0);
        assert_eq!(tiny.sample_bilinear_with_gradient(1.0, 1.0), None);
    }

    /// The batched sampler gives the one-point sampler's values bit for bit, across batch
    /// boundaries, and `None` when any point's stencil leaves the image.
    #[test]
    fn batched_gradient_samples_equal_single_ones() {
        let (w, h) = (23usize, 17usize);
        let img = GrayImage {
            width: w,
            height: h,
            data: (0..w * h)
                .map(|k| ((k * 7919) % 251) as f32 / 251.0)
                .collect(),
        };
        // 37 points: two full batches and a partial one; fractions on both sides of 0.5.
        let xs: Vec<f64> = (0..37).map(|k| 1.0 + (k as f64 * 0.537) % 20.0).collect();
        let ys: Vec<f64> = (0..37).map(|k| 1.0 + (k as f64 * 0.291) % 14.0).collect();
        let (mut v, mut gx, mut gy) = (vec![9.0], Vec::new(), Vec::new());
        img.sample_bilinear_with_gradient_many(&xs, &ys, &mut v, &mut gx, &mut gy)
            .unwrap();
        assert_eq!(v.len(), xs.len());
        for k in 0..xs.len() {
            let single = img.sample_bilinear_with_gradient(xs[k], ys[k]).unwrap();
            assert_eq!((v[k], gx[k], gy[k]), single, "point {k}");
        }
        let mut outside = xs.clone();
        outside[20] = (w - 1) as f64;
        assert_eq!(
            img.sample_bilinear_with_gradient_many(&outside, &ys, &mut v, &mut gx, &mut gy),
            None
        );
    }

    #[test]
    fn the_sampled_gradient_keeps_the_full_slope_of_a_sharp_edge() {
        // A step between columns 4 and 5: the interpolant rises by 1 over that cell. Central
        // differences would give 0.5 there; the cell's own slope is 1 at its middle and stays
        // above half of it across the cell.
        let (w, h) = (10usize, 5usize);
        let edge = GrayImage {
            width: w,
            height: h,
            data: (0..w * h).map(|k| f32::from(k % w >= 5)).collect(),
        };
        let at = |x: f64| edge.sample_bilinear_with_gradient(x, 2.0).unwrap();
        assert!((at(4.5).1 - 1.0).abs() < 1e-6, "{:?}", at(4.5));
        for x in [4.01, 4.25, 4.75, 4.99] {
            assert!(at(x).1 > 0.5, "at {x}: {:?}", at(x));
        }
        // And it falls to zero a cell away, where the image is flat.
        assert!(at(3.5).1.abs() < 1e-6 && at(6.5).1.abs() < 1e-6);
        assert!(at(4.5).2.abs() < 1e-6);
    }
}
