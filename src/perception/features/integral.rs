//! Integral images over a region of interest, for the box filters of SURF.
//!
//! Intensities are quantised to 12 bits (`round(v * 4080)` for `v` in `[0, 1]`, ties to even, 16 levels per
//! 8-bit grey level) and summed in wrapping `u32` arithmetic: a box sum computed from four
//! wrapped corner values is exact whenever the true sum is below `2^32`, that is for any box of
//! fewer than a million pixels, whatever the size of the image. Box sums are returned in 8-bit
//! grey-level units (`/ 16`).

use crate::perception::image::GrayImage;

/// Quantisation steps per unit intensity.
const LEVELS: f32 = 4080.0;
/// Quantisation steps per 8-bit grey level.
const LEVELS_PER_GREY: f32 = 16.0;

/// A rectangle of pixels: `x, y` of its top-left pixel and its size, in image pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct PixelRect {
    pub x: i64,
    pub y: i64,
    pub width: i64,
    pub height: i64,
}

impl PixelRect {
    pub fn new(x: i64, y: i64, width: i64, height: i64) -> Self {
        Self {
            x,
            y,
            width,
            height,
        }
    }

    /// The whole image.
    pub fn full(width: usize, height: usize) -> Self {
        Self::new(0, 0, width as i64, height as i64)
    }

    /// Intersection with `[0, width) x [0, height)`; `None` when empty.
    pub fn clip(&self, width: usize, height: usize) -> Option<Self> {
        let x0 = self.x.max(0);
        let y0 = self.y.max(0);
        let x1 = (self.x.saturating_add(self.width)).min(width as i64);
        let y1 = (self.y.saturating_add(self.height)).min(height as i64);
        (x1 > x0 && y1 > y0).then(|| Self::new(x0, y0, x1 - x0, y1 - y0))
    }

    /// Grown by `margin` pixels on every side.
    pub fn grow(&self, margin: i64) -> Self {
        Self::new(
            self.x - margin,
            self.y - margin,
            self.width + 2 * margin,
            self.height + 2 * margin,
        )
    }

    /// Whether the pixel position `(x, y)` (pixel centres at integers) lies inside.
    pub fn contains(&self, x: f64, y: f64) -> bool {
        x >= self.x as f64 - 0.5
            && y >= self.y as f64 - 0.5
            && x < (self.x + self.width) as f64 - 0.5
            && y < (self.y + self.height) as f64 - 0.5
    }
}

/// The integral image of one rectangle of an image.
#[derive(Debug, Clone)]
pub struct IntegralImage {
    /// The pixels summed, in image coordinates.
    pub domain: PixelRect,
    stride: usize,
    /// `data[(y + 1) * stride + (x + 1)]` = sum of the quantised pixels of the domain with
    /// domain-relative coordinates `<= (x, y)`; row and column 0 are zero.
    data: Vec<u32>,
}

/// One row of the integral image: `out[x] = above[x] + sum(q(src[..=x]))`, with the quantisation
/// and the addition of the row above in loops that vectorise around the serial prefix sum.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512bw+avx512vl+avx2", "x86_64+avx2"))]
fn accumulate_row(src: &[f32], above: &[u32], out: &mut [u32]) {
    // Rounding to the nearest integer by adding 2^23: for 0 <= x < 2^22 the low mantissa bits
    // of `x + 2^23` are `round(x)` (ties to even). `max` and `min` also map NaN to 0. This
    // vectorises, where the saturating float-to-integer conversion does not.
    const TWO_23: f32 = 8_388_608.0;
    #[allow(
        clippy::manual_clamp,
        reason = "clamp keeps NaN; max and min map it to 0"
    )]
    for (o, &v) in out.iter_mut().zip(src) {
        *o = (v.max(0.0).min(1.0) * LEVELS + TWO_23).to_bits() - TWO_23.to_bits();
    }
    let mut row_sum = 0u32;
    for o in out.iter_mut() {
        row_sum = row_sum.wrapping_add(*o);
        *o = row_sum;
    }
    for (o, &a) in out.iter_mut().zip(above) {
        *o = o.wrapping_add(a);
    }
}

impl IntegralImage {
    /// The integral image of `image` over `rect` (clipped to the image). `None` when the clipped
    /// rectangle is empty.
    pub fn new(image: &GrayImage, rect: &PixelRect) -> Option<Self> {
        let domain = rect.clip(image.width, image.height)?;
        let (w, h) = (domain.width as usize, domain.height as usize);
        let stride = w + 1;
        let mut data = vec![0u32; stride * (h + 1)];
        let x0 = domain.x as usize;
        for y in 0..h {
            let src_row = (domain.y as usize + y) * image.width + x0;
            let src = image.data.get(src_row..src_row + w)?;
            let (above, below) = data.split_at_mut((y + 1) * stride);
            accumulate_row(src, &above[y * stride + 1..], &mut below[1..stride]);
        }
        Some(Self {
            domain,
            stride,
            data,
        })
    }

    /// Flat index of the corner `(x, y)` in domain-relative corner coordinates
    /// (`0..=width`, `0..=height`).
    #[inline]
    pub(crate) fn corner_index(&self, x: usize, y: usize) -> usize {
        y * self.stride + x
    }

    #[inline]
    pub(crate) fn stride(&self) -> usize {
        self.stride
    }

    #[inline]
    pub(crate) fn raw(&self) -> &[u32] {
        &self.data
    }

    /// Sum over the box with top-left pixel `(x, y)` (image coordinates) and size `w x h`, clipped
    /// to the domain (pixels outside count as zero), in 8-bit grey-level units.
    pub fn box_sum(&self, x: i64, y: i64, w: i64, h: i64) -> f32 {
        let dx = self.domain.x;
        let dy = self.domain.y;
        let cw = self.domain.width;
        let ch = self.domain.height;
        let x0 = (x - dx).clamp(0, cw) as usize;
        let y0 = (y - dy).clamp(0, ch) as usize;
        let x1 = (x - dx + w).clamp(0, cw) as usize;
        let y1 = (y - dy + h).clamp(0, ch) as usize;
        if x1 <= x0 || y1 <= y0 {
            return 0.0;
        }
        let d = &self.data;
        let s = d[y1 * self.stride + x1]
            .wrapping_sub(d[y0 * self.stride + x1])
            .wrapping_sub(d[y1 * self.stride + x0])
            .wrapping_add(d[y0 * self.stride + x0]);
        s as f32 / LEVELS_PER_GREY
    }

    /// Whether the box lies wholly inside the domain.
    pub fn contains_box(&self, x: i64, y: i64, w: i64, h: i64) -> bool {
        x >= self.domain.x
            && y >= self.domain.y
            && x + w <= self.domain.x + self.domain.width
            && y + h <= self.domain.y + self.domain.height
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_sums_match_direct_sums() {
        let (w, h) = (37, 23);
        let image = GrayImage {
            width: w,
            height: h,
            data: (0..w * h)
                .map(|i| ((i * 7919) % 256) as f32 / 255.0)
                .collect(),
        };
        let rect = PixelRect::new(5, 3, 20, 15);
        let ii = IntegralImage::new(&image, &rect).unwrap();
        for (x, y, bw, bh) in [(5, 3, 1, 1), (6, 4, 7, 5), (10, 10, 15, 8), (0, 0, 40, 40)] {
            let mut direct = 0.0f64;
            for yy in y..y + bh {
                for xx in x..x + bw {
                    if rect.contains(xx as f64, yy as f64) && (xx as usize) < w && (yy as usize) < h
                    {
                        direct +=
                            (image.data[yy as usize * w + xx as usize] * 255.0).round() as f64;
                    }
                }
            }
            let s = ii.box_sum(x, y, bw, bh) as f64;
            assert!(
                (s - direct).abs() < 1e-3 * direct.max(1.0),
                "box ({x},{y},{bw},{bh}): {s} vs {direct}"
            );
        }
    }

    #[test]
    fn wrapping_sums_stay_exact_on_large_images() {
        // 4096 x 3072 white image: the total sum (5e10) overflows u32 many times, box sums do not.
        let image = GrayImage::new(4096, 3072, 1.0);
        let ii = IntegralImage::new(&image, &PixelRect::full(4096, 3072)).unwrap();
        assert_eq!(ii.box_sum(4000, 3000, 90, 70), 90.0 * 70.0 * 255.0);
    }

    #[test]
    fn empty_rects_give_none() {
        let image = GrayImage::new(10, 10, 0.5);
        assert!(IntegralImage::new(&image, &PixelRect::new(20, 20, 5, 5)).is_none());
        assert!(IntegralImage::new(&image, &PixelRect::new(2, 2, 0, 5)).is_none());
        assert_eq!(
            PixelRect::new(-5, -5, 10, 10).clip(10, 10),
            Some(PixelRect::new(0, 0, 5, 5))
        );
    }
}
