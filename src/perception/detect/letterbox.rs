//! Letterbox preprocessing: the image scaled by one factor to fit the network input, centred,
//! the rest filled with grey 114 (Ultralytics' convention), as a planar RGB `f32` tensor in
//! [0, 1].
//!
//! Coordinates: the network sees continuous input coordinates `u` in which input pixel `i`
//! covers `[i, i + 1]`. An image point at project pixel coordinate `x` (pixel centres at
//! integers) sits at `u = (x + 0.5) * scale + pad_x`, so a network box maps back as
//! `x = (u - pad_x) / scale - 0.5`.

use image::RgbImage;

/// Grey level of the padding (Ultralytics' LetterBox fill).
pub const PAD_GREY: u8 = 114;

/// How an image of `image_w x image_h` maps into a network input of `input_w x input_h`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Letterbox {
    pub scale: f64,
    pub pad_x: f64,
    pub pad_y: f64,
    /// Size of the scaled image inside the input, pixels.
    pub scaled_w: u32,
    pub scaled_h: u32,
    pub input_w: u32,
    pub input_h: u32,
}

impl Letterbox {
    /// The letterbox of an image into an input; `None` for an empty image or input.
    pub fn new(image_w: u32, image_h: u32, input_w: u32, input_h: u32) -> Option<Self> {
        if image_w == 0 || image_h == 0 || input_w == 0 || input_h == 0 {
            return None;
        }
        // One factor for both axes (Ultralytics' gain r); the scaled size is rounded, so the
        // resize stretches the axes by up to half a pixel over the image, which the inverse
        // mapping ignores as Ultralytics' own `scale_boxes` does.
        let scale = (input_w as f64 / image_w as f64).min(input_h as f64 / image_h as f64);
        let scaled_w = ((image_w as f64 * scale).round() as u32).clamp(1, input_w);
        let scaled_h = ((image_h as f64 * scale).round() as u32).clamp(1, input_h);
        // Ultralytics puts round(pad / 2 - 0.1) before the image: that is pad / 2 rounded down.
        let pad_x = ((input_w - scaled_w) / 2) as f64;
        let pad_y = ((input_h - scaled_h) / 2) as f64;
        Some(Self {
            scale,
            pad_x,
            pad_y,
            scaled_w,
            scaled_h,
            input_w,
            input_h,
        })
    }

    /// A network-input box `[u_min, v_min, u_max, v_max]` as an image box in project pixel-edge
    /// coordinates.
    pub fn to_image_box(&self, b: &[f64; 4]) -> [f64; 4] {
        [
            (b[0] - self.pad_x) / self.scale - 0.5,
            (b[1] - self.pad_y) / self.scale - 0.5,
            (b[2] - self.pad_x) / self.scale - 0.5,
            (b[3] - self.pad_y) / self.scale - 0.5,
        ]
    }

    /// The planar RGB input tensor (`3 x input_h x input_w`, values in [0, 1]): the image
    /// resized by area averaging (each input pixel is the mean of the image area it covers, so
    /// down-scaling does not alias) into the centre, grey 114 around it.
    pub fn tensor(&self, image: &RgbImage) -> Vec<f32> {
        let (iw, ih) = (self.input_w as usize, self.input_h as usize);
        let plane = iw * ih;
        let mut out = vec![PAD_GREY as f32 / 255.0; 3 * plane];
        let resized = area_resize(image, self.scaled_w, self.scaled_h);
        let (ox, oy) = (self.pad_x as usize, self.pad_y as usize);
        let sw = self.scaled_w as usize;
        for (y, row) in resized.chunks_exact(sw * 3).enumerate() {
            for (x, px) in row.chunks_exact(3).enumerate() {
                let i = (oy + y) * iw + ox + x;
                for (c, v) in px.iter().enumerate() {
                    if let Some(slot) = out.get_mut(c * plane + i) {
                        *slot = v / 255.0;
                    }
                }
            }
        }
        out
    }
}

/// Resizes `image` to `w x h` by area averaging: output pixel `(x, y)` is the mean of the image
/// over `[x * sx, (x + 1) * sx] x [y * sy, (y + 1) * sy]` (pixel-coverage weights, as OpenCV's
/// INTER_AREA), with `sx = W / w`, `sy = H / h`. Up-scaling (a small crop into a larger input)
/// interpolates bilinearly between the two nearest source pixels per axis instead. Returns
/// interleaved RGB `f32` (0-255).
pub fn area_resize(image: &RgbImage, w: u32, h: u32) -> Vec<f32> {
    let (src_w, src_h) = (image.width() as usize, image.height() as usize);
    let (w, h) = (w as usize, h as usize);
    let mut out = vec![0f32; w * h * 3];
    if src_w == 0 || src_h == 0 || w == 0 || h == 0 {
        return out;
    }
    let x_taps = area_taps(src_w, w);
    let y_taps = area_taps(src_h, h);
    let raw = image.as_raw();
    // Horizontal pass into rows of w pixels, then vertical.
    let mut rows = vec![0f32; src_h * w * 3];
    for y in 0..src_h {
        let src_row = &raw[y * src_w * 3..(y + 1) * src_w * 3];
        let dst_row = &mut rows[y * w * 3..(y + 1) * w * 3];
        for (x, taps) in x_taps.iter().enumerate() {
            let mut acc = [0f32; 3];
            for &(i, weight) in taps {
                for c in 0..3 {
                    acc[c] += weight * src_row[3 * i + c] as f32;
                }
            }
            dst_row[3 * x..3 * x + 3].copy_from_slice(&acc);
        }
    }
    for (y, taps) in y_taps.iter().enumerate() {
        let dst_row = &mut out[y * w * 3..(y + 1) * w * 3];
        for &(j, weight) in taps {
            let src_row = &rows[j * w * 3..(j + 1) * w * 3];
            for (d, s) in dst_row.iter_mut().zip(src_row) {
                *d += weight * s;
            }
        }
    }
    out
}

/// For each of `n_out` output pixels, the source pixels it covers and their weights (summing
/// to 1).
fn area_taps(n_in: usize, n_out: usize) -> Vec<Vec<(usize, f32)>> {
    let ratio = n_in as f64 / n_out as f64;
    (0..n_out)
        .map(|k| {
            if ratio <= 1.0 {
                // Bilinear: the output pixel centre in source pixel coordinates.
                let p = ((k as f64 + 0.5) * ratio - 0.5).clamp(0.0, (n_in - 1) as f64);
                let i = p.floor() as usize;
                let f = (p - i as f64) as f32;
                return if f > 0.0 && i + 1 < n_in {
                    vec![(i, 1.0 - f), (i + 1, f)]
                } else {
                    vec![(i, 1.0)]
                };
            }
            let (lo, hi) = (k as f64 * ratio, ((k + 1) as f64 * ratio).min(n_in as f64));
            let mut taps = Vec::new();
            let mut i = lo.floor() as usize;
            while (i as f64) < hi && i < n_in {
                let cover = (hi.min(i as f64 + 1.0) - lo.max(i as f64)).max(0.0);
                if cover > 1e-9 {
                    taps.push((i, (cover / (hi - lo)) as f32));
                }
                i += 1;
            }
            taps
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wide_image_is_padded_top_and_bottom() {
        let lb = Letterbox::new(1280, 720, 320, 192).unwrap();
        assert_eq!((lb.scaled_w, lb.scaled_h), (320, 180));
        assert_eq!((lb.pad_x, lb.pad_y), (0.0, 6.0));
        assert!((lb.scale - 0.25).abs() < 1e-12);
        // The input's full extent maps to the image's pixel edges.
        let b = lb.to_image_box(&[0.0, 6.0, 320.0, 186.0]);
        for (got, want) in b.iter().zip([-0.5, -0.5, 1279.5, 719.5]) {
            assert!((got - want).abs() < 1e-9, "{b:?}");
        }
    }

    #[test]
    fn area_resize_averages_blocks_exactly() {
        // 4x2 image of distinct values down to 2x1: each output is the mean of a 2x2 block.
        let mut image = RgbImage::new(4, 2);
        for (i, p) in image.pixels_mut().enumerate() {
            *p = image::Rgb([i as u8 * 10, 0, 255]);
        }
        let out = area_resize(&image, 2, 1);
        // Block 0: values 0, 10, 40, 50 -> 25; block 1: 20, 30, 60, 70 -> 45.
        assert!(
            (out[0] - 25.0).abs() < 1e-4 && (out[3] - 45.0).abs() < 1e-4,
            "{out:?}"
        );
        assert!((out[2] - 255.0).abs() < 1e-3);
    }

    #[test]
    fn fractional_ratio_weights_sum_to_one() {
        for (n_in, n_out) in [
            (1280, 320),
            (720, 180),
            (1000, 333),
            (7, 3),
            (100, 320),
            (3, 7),
        ] {
            for taps in area_taps(n_in, n_out) {
                let sum: f32 = taps.iter().map(|t| t.1).sum();
                assert!((sum - 1.0).abs() < 1e-5, "{n_in}->{n_out}: {taps:?}");
            }
        }
    }

    #[test]
    fn up_scaling_interpolates_linearly() {
        // 2 -> 4 pixels: a ramp stays a ramp between the two source pixel centres.
        let mut image = RgbImage::new(2, 1);
        image.put_pixel(0, 0, image::Rgb([0, 0, 0]));
        image.put_pixel(1, 0, image::Rgb([200, 0, 0]));
        let out = area_resize(&image, 4, 1);
        let reds: Vec<f32> = out.chunks(3).map(|p| p[0]).collect();
        // Source positions -0.25 (clamped to 0), 0.25, 0.75, 1.25 (clamped to 1).
        assert_eq!(reds, vec![0.0, 50.0, 150.0, 200.0]);
    }

    #[test]
    fn tensor_is_planar_with_grey_padding() {
        let image = RgbImage::from_pixel(8, 4, image::Rgb([255, 0, 0]));
        let lb = Letterbox::new(8, 4, 8, 8).unwrap();
        let t = lb.tensor(&image);
        assert_eq!(t.len(), 3 * 64);
        assert!((t[0] - 114.0 / 255.0).abs() < 1e-6); // top padding row, red plane
        assert!((t[2 * 8] - 1.0).abs() < 1e-6); // first image row, red plane
        assert!(t[64 + 2 * 8].abs() < 1e-6); // green plane
    }
}
