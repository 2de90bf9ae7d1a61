//! Keypoint repeatability under a known image transformation: the share of a reference image's
//! keypoints that the detector finds again in the transformed image, at the mapped position
//! (within a tolerance in reference pixels) and, optionally, at the mapped scale.

use crate::perception::features::Keypoint;
use crate::perception::image::GrayImage;
use crate::sim::render::RenderedScene;

/// The grey square of side `n` at `(x0, y0)` of a rendered scene's left view; `None` when it
/// leaves the image.
pub fn left_view_square(
    scene: &RenderedScene,
    x0: usize,
    y0: usize,
    n: usize,
) -> Option<GrayImage> {
    let g = GrayImage::from_dynamic(&image::DynamicImage::ImageRgb8(scene.left.image.clone()));
    let mut data = Vec::with_capacity(n * n);
    for y in y0..y0 + n {
        data.extend_from_slice(g.data.get(y * g.width + x0..y * g.width + x0 + n)?);
    }
    Some(GrayImage {
        width: n,
        height: n,
        data,
    })
}

/// Resamples `src` into a `width x height` image through `inverse` (destination pixel to source
/// position), bilinear; destination pixels whose source lies outside are mid-grey.
pub fn warp(
    src: &GrayImage,
    width: usize,
    height: usize,
    inverse: impl Fn(f64, f64) -> (f64, f64),
) -> GrayImage {
    let mut data = vec![0.5f32; width * height];
    for y in 0..height {
        for x in 0..width {
            let (sx, sy) = inverse(x as f64, y as f64);
            if let Some(v) = src.sample_bilinear(sx, sy) {
                data[y * width + x] = v;
            }
        }
    }
    GrayImage {
        width,
        height,
        data,
    }
}

/// A turn by `angle_rad` about `(centre, centre)` (pixel coordinates, y down, so a positive
/// angle turns clockwise on the screen).
#[derive(Debug, Clone, Copy)]
pub struct Turn {
    pub centre: f64,
    pub angle_rad: f64,
}

impl Turn {
    /// Where a reference pixel position goes.
    pub fn forward(&self, x: f64, y: f64) -> (f64, f64) {
        let (sin, cos) = self.angle_rad.sin_cos();
        let (dx, dy) = (x - self.centre, y - self.centre);
        (
            self.centre + cos * dx - sin * dy,
            self.centre + sin * dx + cos * dy,
        )
    }

    /// Where a turned pixel position comes from.
    pub fn inverse(&self, x: f64, y: f64) -> (f64, f64) {
        Turn {
            angle_rad: -self.angle_rad,
            ..*self
        }
        .forward(x, y)
    }

    /// The square image `src` turned (same size).
    pub fn apply(&self, src: &GrayImage) -> GrayImage {
        warp(src, src.width, src.height, |x, y| self.inverse(x, y))
    }
}

/// Repeatability of `reference` keypoints (those for which `keep(x, y)` holds) in `transformed`:
/// a reference keypoint repeats when a transformed keypoint lies within `tolerance_px` of its
/// mapped position (`forward`, distances in reference pixels: divided by `scale_factor`) and,
/// with `scale_tolerance` `Some(t)`, has a scale within the share `t` of the mapped scale.
/// Returns the share and the number of reference keypoints counted.
pub fn repeatability(
    reference: &[Keypoint],
    transformed: &[Keypoint],
    forward: impl Fn(f64, f64) -> (f64, f64),
    scale_factor: f64,
    tolerance_px: f64,
    scale_tolerance: Option<f64>,
    keep: impl Fn(f64, f64) -> bool,
) -> (f64, usize) {
    let mut counted = 0;
    let mut repeated = 0;
    for k in reference.iter().filter(|k| keep(k.x_px, k.y_px)) {
        counted += 1;
        let (x, y) = forward(k.x_px, k.y_px);
        let s = k.scale_px * scale_factor;
        if transformed.iter().any(|t| {
            let d = ((t.x_px - x).powi(2) + (t.y_px - y).powi(2)).sqrt() / scale_factor;
            d <= tolerance_px
                && scale_tolerance.map_or(true, |st| (t.scale_px / s - 1.0).abs() <= st)
        }) {
            repeated += 1;
        }
    }
    (repeated as f64 / counted.max(1) as f64, counted)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_turn_and_its_inverse_cancel_and_a_quarter_turn_maps_the_corners() {
        let t = Turn {
            centre: 199.5,
            angle_rad: 30f64.to_radians(),
        };
        let (x, y) = t.forward(12.0, 345.0);
        let (bx, by) = t.inverse(x, y);
        assert!((bx - 12.0).abs() < 1e-9 && (by - 345.0).abs() < 1e-9);
        let q = Turn {
            centre: 1.5,
            angle_rad: std::f64::consts::FRAC_PI_2,
        };
        // y down: a quarter turn takes the top-left pixel to the top-right.
        let (x, y) = q.forward(0.0, 0.0);
        assert!((x - 3.0).abs() < 1e-9 && y.abs() < 1e-9);
    }

    #[test]
    fn repeatability_counts_within_the_tolerances() {
        let kp = |x: f64, y: f64, s: f64| Keypoint {
            x_px: x,
            y_px: y,
            scale_px: s,
            angle_rad: 0.0,
            response: 1.0,
            laplacian_positive: true,
            descriptor: Vec::new(),
        };
        let reference = [
            kp(10.0, 10.0, 2.0),
            kp(20.0, 20.0, 2.0),
            kp(90.0, 90.0, 2.0),
        ];
        // Doubled: the first is 2 px off (1 reference px), the second 4 px off (2 px).
        let transformed = [kp(22.0, 20.0, 4.0), kp(44.0, 40.0, 4.0)];
        let (r, n) = repeatability(
            &reference,
            &transformed,
            |x, y| (2.0 * x, 2.0 * y),
            2.0,
            1.5,
            Some(0.3),
            |x, _| x < 50.0,
        );
        assert_eq!(n, 2);
        assert!((r - 0.5).abs() < 1e-12);
        // A wrong scale fails the scale test only.
        let small = [kp(20.0, 20.0, 1.0)];
        let doubled = |x: f64, y: f64| (2.0 * x, 2.0 * y);
        let keep = |_: f64, _: f64| true;
        let with_scale = repeatability(&reference[..1], &small, doubled, 2.0, 1.5, Some(0.3), keep);
        let without = repeatability(&reference[..1], &small, doubled, 2.0, 1.5, None, keep);
        assert_eq!((with_scale.0, without.0), (0.0, 1.0));
    }
}
