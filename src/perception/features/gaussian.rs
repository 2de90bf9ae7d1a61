//! The detector with isotropic second derivatives
//! ([`SecondDerivatives::Gaussian`](super::surf::SecondDerivatives::Gaussian)): the
//! Fast-Hessian scale space of [`super::surf`] (the same filter sizes `L`, scales
//! `s = 1.2 L / 9`, four layers per octave, 3x3x3 suppression and quadratic fit), with
//! `Lxx`, `Lyy`, `Lxy` from sampled Gaussian derivatives of standard deviation `s` in place of
//! the box filters.
//!
//! Why: a box filter's response to a structure changes with the structure's angle to the pixel
//! grid, so under a rotation the determinant maxima move or vanish; Gaussian derivatives are
//! isotropic (`det H` is a rotation invariant of the Gaussian-smoothed image), up to sampling.
//!
//! How, for speed: octave `o` works on the region's pixels averaged over `2^o x 2^o` blocks (an
//! image pyramid), where its scales are `s / 2^o`: between 0.85 and 3.6 samples for every
//! octave, so the separable kernels stay short (radius `ceil(3 sigma)`). The smoothing of the
//! block averages (variance `(1 - 4^-o) / 12` samples squared) is taken off the kernels'. The
//! fit of a maximum is on the octave's own samples (no refit on the pixel grid: a level is an
//! image, not a subsampled response).
//!
//! The determinant is scale-normalised (`s^4 det H`) and put in the box filters' units, so that
//! [`SurfConfig::hessian_threshold`] means about the same for both: on a quadratic image the
//! 9x9 box filter's `Dxx` (area-normalised, integral image at 16 levels per grey level) is
//! `16 * 135 / 81 = 26.7` times `Lxx`, where `s^2 Lxx` is `1.44` times it. The box gain grows
//! with the filter size (18.5 times `s^2 Lxx` at 9, 20 at 15, towards 22 for large filters), so
//! at coarse scales the same threshold is up to about 1.4 times stricter here.

use super::integral::PixelRect;
use super::surf::{detected, scale_space_maxima, Keypoint, SurfConfig};
use crate::perception::image::GrayImage;

/// Gaussian `s^4 det H` to box-filter determinant units (module doc).
const TO_BOX_UNITS: f32 = {
    let ratio = 16.0 * 135.0 / 81.0 / 1.44;
    ratio * ratio
};

/// One level of the pyramid: grey levels (0-255), row-major.
struct Level {
    width: usize,
    height: usize,
    data: Vec<f32>,
}

impl Level {
    /// The pixels of `domain` (inside `image`), clamped to [0, 1] (NaN to 0) and in grey levels.
    fn from_image(image: &GrayImage, domain: &PixelRect) -> Option<Self> {
        let (w, h) = (domain.width as usize, domain.height as usize);
        let (x0, y0) = (domain.x as usize, domain.y as usize);
        let mut data = Vec::with_capacity(w * h);
        for y in y0..y0 + h {
            let row = image
                .data
                .get(y * image.width + x0..y * image.width + x0 + w)?;
            #[allow(
                clippy::manual_clamp,
                reason = "clamp keeps NaN; max and min map it to 0"
            )]
            data.extend(row.iter().map(|v| v.max(0.0).min(1.0) * 255.0));
        }
        Some(Self {
            width: w,
            height: h,
            data,
        })
    }

    /// The means of 2x2 blocks (an odd last row or column is dropped).
    fn halved(&self) -> Self {
        let (w, h) = (self.width / 2, self.height / 2);
        let mut data = Vec::with_capacity(w * h);
        for y in 0..h {
            let top = &self.data[2 * y * self.width..][..2 * w];
            let bottom = &self.data[(2 * y + 1) * self.width..][..2 * w];
            data.extend(
                top.chunks_exact(2)
                    .zip(bottom.chunks_exact(2))
                    .map(|(t, b)| 0.25 * ((t[0] + t[1]) + (b[0] + b[1]))),
            );
        }
        Self {
            width: w,
            height: h,
            data,
        }
    }
}

/// Sampled Gaussian kernels of radius `ceil(3 sigma)`: smoothing `g0` (sum 1), first derivative
/// `g1` (`sum u g1(u) = 1`) and second derivative `g2` (`sum g2 = 0`, `sum u^2 g2(u) / 2 = 1`),
/// so that correlating with them gives exact derivatives of polynomials up to the second degree.
fn kernels(sigma: f64) -> [Vec<f32>; 3] {
    let r = (3.0 * sigma).ceil().max(1.0) as i64;
    let g: Vec<f64> = (-r..=r)
        .map(|u| (-((u * u) as f64) / (2.0 * sigma * sigma)).exp())
        .collect();
    let sum: f64 = g.iter().sum();
    let g0: Vec<f64> = g.iter().map(|v| v / sum).collect();
    let u = |k: usize| (k as i64 - r) as f64;
    // Correlating with u g0(u) (the Gaussian derivative up to sign and scale), scaled to unit
    // response on a line.
    let m1: f64 = g0.iter().enumerate().map(|(k, v)| u(k) * u(k) * v).sum();
    let g1: Vec<f64> = g0.iter().enumerate().map(|(k, v)| u(k) * v / m1).collect();
    let raw: Vec<f64> = g0
        .iter()
        .enumerate()
        .map(|(k, v)| (u(k) * u(k) / (sigma * sigma) - 1.0) * v)
        .collect();
    let mean: f64 = raw.iter().sum();
    // Take the sum off in proportion to g0 (which keeps the symmetry), then scale.
    let centred: Vec<f64> = raw.iter().zip(&g0).map(|(v, w)| v - mean * w).collect();
    let m2: f64 = centred
        .iter()
        .enumerate()
        .map(|(k, v)| u(k) * u(k) * v / 2.0)
        .sum();
    let g2: Vec<f64> = centred.iter().map(|v| v / m2).collect();
    [g0, g1, g2].map(|k| k.iter().map(|&v| v as f32).collect())
}

/// The scale-normalised determinant (in box units) and the Laplacian sign on the grid
/// `[x0, x0 + gw) x [y0, y0 + gh)` of `level`, smoothing `sigma` on top of what the level has and
/// normalising by the layer's nominal scale `nominal` (both in the level's samples). The kernels
/// must fit: `x0 >= r`, `x0 + gw + r <= width`, the same in y.
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512bw+avx512vl+avx2+fma",
    "x86_64+avx2+fma"
))]
fn hessian_layer(
    level: &Level,
    (x0, y0): (usize, usize),
    (gw, gh): (usize, usize),
    sigma: f64,
    nominal: f64,
) -> (Vec<f32>, Vec<bool>) {
    let [g0, g1, g2] = kernels(sigma);
    let r = g0.len() / 2;
    let rows = gh + 2 * r;
    // Row pass: the three kernels along x, for the rows the column pass needs.
    let mut along = [
        vec![0f32; rows * gw],
        vec![0f32; rows * gw],
        vec![0f32; rows * gw],
    ];
    for (ri, y) in (y0 - r..y0 + gh + r).enumerate() {
        let line = &level.data[y * level.width + x0 - r..][..gw + 2 * r];
        for (out, kernel) in along.iter_mut().zip([&g0, &g1, &g2]) {
            let out = &mut out[ri * gw..(ri + 1) * gw];
            for (t, &k) in kernel.iter().enumerate() {
                for (o, &v) in out.iter_mut().zip(&line[t..t + gw]) {
                    *o += k * v;
                }
            }
        }
    }
    // Column pass: Lxx = g0(y) g2(x), Lyy = g2(y) g0(x), Lxy = g1(y) g1(x).
    let norm = (nominal * nominal * nominal * nominal) as f32 * TO_BOX_UNITS;
    let mut det = Vec::with_capacity(gw * gh);
    let mut laplacian = Vec::with_capacity(gw * gh);
    let (mut xx, mut yy, mut xy) = (vec![0f32; gw], vec![0f32; gw], vec![0f32; gw]);
    for j in 0..gh {
        for acc in [&mut xx, &mut yy, &mut xy] {
            acc.iter_mut().for_each(|v| *v = 0.0);
        }
        for t in 0..2 * r + 1 {
            let at = (j + t) * gw..(j + t + 1) * gw;
            let (s0, s1, s2) = (&along[0][at.clone()], &along[1][at.clone()], &along[2][at]);
            let (k0, k1, k2) = (g0[t], g1[t], g2[t]);
            let sums = xx.iter_mut().zip(yy.iter_mut()).zip(xy.iter_mut());
            for (((a, b), c), ((&v0, &v1), &v2)) in sums.zip(s0.iter().zip(s1).zip(s2)) {
                *a += k0 * v2;
                *b += k2 * v0;
                *c += k1 * v1;
            }
        }
        det.extend(
            xx.iter()
                .zip(&yy)
                .zip(&xy)
                .map(|((&a, &b), &c)| (a * b - c * c) * norm),
        );
        laplacian.extend(xx.iter().zip(&yy).map(|(&a, &b)| a + b >= 0.0));
    }
    (det, laplacian)
}

/// Detects keypoints inside `roi` from the pixels of `domain` (the region plus the filter
/// margin, inside `image`), as [`super::surf`]'s detector does with box filters.
pub(crate) fn detect(
    image: &GrayImage,
    domain: &PixelRect,
    roi: &PixelRect,
    config: &SurfConfig,
) -> Vec<Keypoint> {
    let mut out = Vec::new();
    // The pyramid's blocks start at multiples of their size in the image, so that a sample's
    // value does not depend on where the region starts (the same keypoints in any region).
    let align = 1i64 << (config.octaves.max(1) - 1).min(16);
    let (x0, y0) = (
        domain.x.div_euclid(align) * align,
        domain.y.div_euclid(align) * align,
    );
    let domain = &PixelRect::new(
        x0,
        y0,
        domain.width + domain.x - x0,
        domain.height + domain.y - y0,
    );
    let Some(mut level) = Level::from_image(image, domain) else {
        return out;
    };
    for octave in 0..config.octaves {
        if octave > 0 {
            level = level.halved();
        }
        let factor = (1usize << octave) as f64;
        // Sample (i, j) of this level is the pixel (factor i + c, factor j + c) of the domain.
        let c = (factor - 1.0) / 2.0;
        let blur_so_far = (1.0 - 1.0 / (factor * factor)) / 12.0;
        let sizes = [0, 1, 2, 3].map(|layer| SurfConfig::filter_size(octave, layer));
        let nominal = sizes.map(|size| 1.2 * size as f64 / 9.0 / factor);
        let sigma = nominal.map(|n| (n * n - blur_so_far).max(0.09).sqrt());
        let reach = (3.0 * sigma[3]).ceil().max(1.0) as i64;
        // The grid: the roi's samples and one more on each side, where every kernel fits.
        let to_level = |p: i64, origin: i64| ((p - origin) as f64 - c) / factor;
        let lo_x = (to_level(roi.x, domain.x).floor() as i64 - 1).max(reach);
        let lo_y = (to_level(roi.y, domain.y).floor() as i64 - 1).max(reach);
        let hi_x = (to_level(roi.x + roi.width - 1, domain.x).ceil() as i64 + 1)
            .min(level.width as i64 - 1 - reach);
        let hi_y = (to_level(roi.y + roi.height - 1, domain.y).ceil() as i64 + 1)
            .min(level.height as i64 - 1 - reach);
        if hi_x < lo_x + 2 || hi_y < lo_y + 2 {
            continue;
        }
        let (gx0, gy0) = (lo_x as usize, lo_y as usize);
        let (gw, gh) = ((hi_x - lo_x + 1) as usize, (hi_y - lo_y + 1) as usize);
        let layers: Vec<(Vec<f32>, Vec<bool>)> = (0..4)
            .map(|k| hessian_layer(&level, (gx0, gy0), (gw, gh), sigma[k], nominal[k]))
            .collect();
        let responses = [0, 1, 2, 3].map(|k| &layers[k].0[..]);
        scale_space_maxima(responses, (gw, gh), config.hessian_threshold, |m| {
            let x_px = domain.x as f64 + factor * ((gx0 + m.i) as f64 + m.offset.x) + c;
            let y_px = domain.y as f64 + factor * ((gy0 + m.j) as f64 + m.offset.y) + c;
            if !roi.contains(x_px, y_px) {
                return;
            }
            let laplacian_positive = layers[m.mid].1[m.j * gw + m.i];
            let sizes = (sizes[m.mid], sizes[m.mid + 1]);
            out.push(detected(&m, (x_px, y_px), sizes, laplacian_positive));
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The kernels differentiate polynomials up to the second degree exactly.
    #[test]
    fn kernels_give_exact_derivatives_of_quadratics() {
        for sigma in [0.85, 1.2, 2.0, 3.6] {
            let [g0, g1, g2] = kernels(sigma);
            let r = (g0.len() / 2) as f64;
            let apply = |k: &[f32], f: &dyn Fn(f64) -> f64| -> f64 {
                k.iter()
                    .enumerate()
                    .map(|(t, &w)| w as f64 * f(t as f64 - r + 0.7))
                    .sum()
            };
            // f(x) = 3 + 2x + 1.5 x^2 at x = 0.7: f' = 4.1, f'' = 3; g0 keeps a line.
            let f = |x: f64| 3.0 + 2.0 * x + 1.5 * x * x;
            assert!(
                (apply(&g0, &|x| 2.0 + 3.0 * x) - 4.1).abs() < 1e-4,
                "sigma {sigma}"
            );
            assert!((apply(&g1, &f) - 4.1).abs() < 1e-4, "sigma {sigma}");
            assert!((apply(&g2, &f) - 3.0).abs() < 1e-4, "sigma {sigma}");
        }
    }
}
