//! SURF-style keypoints and descriptors (Bay, Ess, Tuytelaars, Van Gool: "Speeded-Up Robust
//! Features", CVIU 2008), computed inside regions of interest only.
//!
//! Detector (Fast-Hessian): at each sample point and filter size `L` (9, 15, 21, 27 in the first
//! octave, then 15, 27, 39, 51, ...; `L = 3 (2^(o+1) (i+1) + 1)`), box-filter approximations of the
//! second derivatives give `det H = Dxx Dyy - (0.9 Dxy)^2`, every lobe normalised by the filter
//! area `L^2` as in the paper (intensities in grey levels 0-255). Sample steps double per octave.
//! Maxima above the threshold in a 3x3x3 neighbourhood (space and scale) are kept and refined to
//! sub-pixel and sub-scale by a quadratic fit: `offset = -H^-1 g` over the 3x3x3 cube (in octaves
//! whose step exceeds one pixel the position is then refitted on the pixel grid). The scale of
//! a keypoint is `s = 1.2 L / 9` pixels; the sign of `Dxx + Dyy` (the Laplacian) is kept.
//! [`SecondDerivatives::Gaussian`] swaps the box filters for sampled Gaussian derivatives on
//! the same scales ([`super::gaussian`]), for keypoints that repeat under rotation.
//!
//! Orientation: Haar responses of side `4s` at the points of radius up to `6s` (step `s`),
//! Gaussian-weighted (`sigma = 2.5 s`), summed in a window of 60 degrees slid in 5 degree steps; the
//! longest sum gives the angle. Upright SURF (U-SURF) skips it (angle 0), which is what rectified
//! or near-parallel stereo wants.
//!
//! Descriptor: a square of side `20s` around the keypoint, turned by the orientation, split into
//! 4x4 sub-regions of 5x5 samples (spacing `s`); Haar responses of side `2s`, Gaussian-weighted
//! (`sigma = 3.3 s`), expressed along and across the orientation, give per sub-region
//! `(sum du, sum dv, sum |du|, sum |dv|)` (64-d) or, extended, those sums split by the sign of the
//! other response (128-d). The vector is normalised to unit length.
//!
//! Keypoints are kept only where the descriptor square lies wholly inside the integral image
//! (the region of interest plus the filter margin), so every descriptor is made of real pixels.

use super::integral::{IntegralImage, PixelRect};
use crate::perception::image::GrayImage;

/// Detector and descriptor settings.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SurfConfig {
    /// Threshold on the Hessian determinant (grey levels 0-255, filter-area normalised as in
    /// Bay et al.; not OpenCV's lobe-area units).
    pub hessian_threshold: f32,
    /// Number of octaves (filter sizes double per octave).
    pub octaves: usize,
    /// Sample step of the first octave in pixels (1 as OpenCV, 2 as Bay et al.'s speed setting).
    pub initial_step_px: usize,
    /// Upright SURF: no orientation (angle 0).
    pub upright: bool,
    /// 128-d extended descriptor instead of 64-d.
    pub extended: bool,
    /// Keep at most this many keypoints per region of interest (the strongest).
    pub max_keypoints: usize,
    /// How the detector's second derivatives are computed: Bay et al.'s box filters or sampled
    /// Gaussian derivatives (isotropic; see [`SecondDerivatives`]).
    #[serde(default)]
    pub derivatives: SecondDerivatives,
    /// Spread the kept keypoints over the region: with `n` > 0 the region is cut into `n x n`
    /// cells and, when `max_keypoints` binds, the keypoints are taken in rounds, each round the
    /// strongest not yet taken of every cell (0: the strongest of the whole region). Where one
    /// texture outshines another (a speckled table behind a striped object), the weaker one
    /// still gets its cells' share.
    #[serde(default)]
    pub grid_cells: usize,
}

/// The second derivatives of the detector's scale space.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SecondDerivatives {
    /// Fast-Hessian: box filters on the integral image, `Dxy` weighted 0.9 (Bay et al.). Fast,
    /// but not isotropic: the response of a structure depends on its angle to the pixel grid
    /// (measured: 51 % repeatability at 1.5 px under a 30 degree turn of a rendered texture).
    #[default]
    Box,
    /// Sampled Gaussian derivatives on an image pyramid (octave `o` on `2^o x 2^o` block means,
    /// so it samples every `2^o` pixels whatever `initial_step_px` says), on the same scales,
    /// with the same suppression and quadratic fit (on the octave's own samples, which need no
    /// refit on the pixel grid; [`super::gaussian`]): isotropic up to the sampling (91 % on the
    /// same turn); detection and description up to a third slower (`benches/features.rs`).
    Gaussian,
}

impl Default for SurfConfig {
    fn default() -> Self {
        Self::stereo()
    }
}

impl SurfConfig {
    /// For rectified or near-parallel stereo: U-SURF, 64-d, three octaves, step 1.
    pub fn stereo() -> Self {
        Self {
            hessian_threshold: 100.0,
            octaves: 3,
            initial_step_px: 1,
            upright: true,
            extended: false,
            max_keypoints: 2000,
            derivatives: SecondDerivatives::Box,
            grid_cells: 0,
        }
    }

    /// Rotation-invariant SURF as in the paper: four octaves, oriented, 64-d.
    pub fn oriented() -> Self {
        Self {
            octaves: 4,
            upright: false,
            ..Self::stereo()
        }
    }

    /// Rotation-invariant SURF whose detector takes Gaussian second derivatives in place of
    /// the box filters, so that keypoints repeat under rotation (see [`SecondDerivatives`]);
    /// orientation and descriptor as [`SurfConfig::oriented`].
    pub fn rotation_invariant() -> Self {
        Self {
            derivatives: SecondDerivatives::Gaussian,
            ..Self::oriented()
        }
    }

    /// Faster: first-octave step 2 (Bay et al.'s setting), U-SURF.
    pub fn fast() -> Self {
        Self {
            initial_step_px: 2,
            ..Self::stereo()
        }
    }

    /// Descriptor length.
    pub fn descriptor_len(&self) -> usize {
        if self.extended {
            128
        } else {
            64
        }
    }

    /// Filter size of layer `layer` (0..4) of octave `octave`.
    pub fn filter_size(octave: usize, layer: usize) -> usize {
        3 * ((1usize << (octave + 1)) * (layer + 1) + 1)
    }

    /// Pixels around a region of interest that the filters of the last octave reach.
    pub fn filter_margin_px(&self) -> i64 {
        (Self::filter_size(self.octaves.max(1) - 1, 3) / 2 + 1) as i64
    }
}

/// A keypoint with its descriptor.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Keypoint {
    /// Position, image coordinates (pixel centres at integers).
    pub x_px: f64,
    pub y_px: f64,
    /// SURF scale `s = 1.2 L / 9`, in pixels.
    pub scale_px: f64,
    /// Orientation in radians (0 for U-SURF), image axes (x right, y down).
    pub angle_rad: f64,
    /// Hessian determinant at the keypoint.
    pub response: f32,
    /// Sign of the Laplacian `Dxx + Dyy`: true for positive (a dark blob on bright).
    pub laplacian_positive: bool,
    #[serde(skip)]
    pub descriptor: Vec<f32>,
}

/// Square of Bay et al.'s relative weight 0.9 of the Dxy response.
const DXY_WEIGHT_SQUARED: f64 = 0.81;

/// One box of a box filter, relative to the filter window's top-left pixel.
#[derive(Debug, Clone, Copy)]
struct FilterBox {
    x0: usize,
    y0: usize,
    x1: usize,
    y1: usize,
    weight: f32,
}

/// The Dxx, Dyy, Dxy boxes of a filter of size `size` (odd, multiple of 3), weights divided by
/// box area.
fn hessian_boxes(size: usize) -> ([FilterBox; 2], [FilterBox; 2], [FilterBox; 4]) {
    let l = size / 3;
    let c = size / 2;
    // Bay et al.'s normalisation: every lobe by the filter area, so that the 0.9 weight of Dxy
    // balances the responses (OpenCV divides each lobe by its own area, which weights Dxy about
    // 2.7 times more in the determinant and costs rotation invariance: measured here, 36 % against
    // 53 % repeatability at 30 degrees).
    let area_xx = (size * size) as f32;
    let ylo = c + 1 - l; // c - (l - 1)
    let yhi = c + l;
    // The lobes (+1, -2, +1) side by side are the whole (+1) minus three times the middle: two
    // boxes instead of three.
    let dxx = [
        FilterBox {
            x0: 0,
            y0: ylo,
            x1: 3 * l,
            y1: yhi,
            weight: 1.0 / area_xx,
        },
        FilterBox {
            x0: l,
            y0: ylo,
            x1: 2 * l,
            y1: yhi,
            weight: -3.0 / area_xx,
        },
    ];
    let dyy = dxx.map(|b| FilterBox {
        x0: b.y0,
        y0: b.x0,
        x1: b.y1,
        y1: b.x1,
        weight: b.weight,
    });
    let area_xy = (size * size) as f32;
    let (a0, a1, b0, b1) = (c - l, c, c + 1, c + 1 + l);
    let dxy = [
        FilterBox {
            x0: a0,
            y0: a0,
            x1: a1,
            y1: a1,
            weight: 1.0 / area_xy,
        },
        FilterBox {
            x0: b0,
            y0: a0,
            x1: b1,
            y1: a1,
            weight: -1.0 / area_xy,
        },
        FilterBox {
            x0: a0,
            y0: b0,
            x1: a1,
            y1: b1,
            weight: -1.0 / area_xy,
        },
        FilterBox {
            x0: b0,
            y0: b0,
            x1: b1,
            y1: b1,
            weight: 1.0 / area_xy,
        },
    ];
    (dxx, dyy, dxy)
}

/// A box as four corner offsets (relative to the window's top-left corner index) and a weight.
#[derive(Debug, Clone, Copy)]
struct BoxOffsets {
    a: usize,
    b: usize,
    c: usize,
    d: usize,
    weight: f32,
}

impl BoxOffsets {
    fn new(b: &FilterBox, stride: usize) -> Self {
        Self {
            a: b.y0 * stride + b.x0,
            b: b.y0 * stride + b.x1,
            c: b.y1 * stride + b.x0,
            d: b.y1 * stride + b.x1,
            weight: b.weight,
        }
    }
}

/// Adds one weighted box of a filter to a row of samples: `acc[i] += w * box(base + i * step)`.
/// Written over plain slices in chunks of `step`, so the loops vectorise where `step` is a
/// constant after inlining (see [`layer_responses`]).
#[inline(always)]
fn accumulate_box(
    acc: &mut [f32],
    data: &[u32],
    base: usize,
    b: &BoxOffsets,
    step: usize,
    first: bool,
) {
    let n = acc.len();
    // Whole chunks of `step` corners: up to `step - 1` corners past the last one are read (and
    // ignored), so the last row of the domain may need the one-at-a-time loop below.
    let span = n * step;
    let w = b.weight;
    // Box sums stay below 2^31 (boxes of under half a million pixels), so the signed conversion,
    // which vectorises, is exact.
    let value = |a: u32, b: u32, c: u32, d: u32| {
        w * d.wrapping_sub(b).wrapping_sub(c).wrapping_add(a) as i32 as f32
    };
    let slices = (
        data.get(base + b.a..base + b.a + span),
        data.get(base + b.b..base + b.b + span),
        data.get(base + b.c..base + b.c + span),
        data.get(base + b.d..base + b.d + span),
    );
    if let (Some(a), Some(bb), Some(c), Some(d)) = slices {
        let corners = a
            .chunks_exact(step)
            .zip(bb.chunks_exact(step))
            .zip(c.chunks_exact(step))
            .zip(d.chunks_exact(step));
        if first {
            for (o, (((a, b), c), d)) in acc.iter_mut().zip(corners) {
                *o = value(a[0], b[0], c[0], d[0]);
            }
        } else {
            for (o, (((a, b), c), d)) in acc.iter_mut().zip(corners) {
                *o += value(a[0], b[0], c[0], d[0]);
            }
        }
        return;
    }
    for (i, o) in acc.iter_mut().enumerate() {
        let k = base + i * step;
        let v = match (
            data.get(k + b.a),
            data.get(k + b.b),
            data.get(k + b.c),
            data.get(k + b.d),
        ) {
            (Some(&a), Some(&bb), Some(&c), Some(&d)) => value(a, bb, c, d),
            _ => 0.0,
        };
        if first {
            *o = v;
        } else {
            *o += v;
        }
    }
}

/// The Hessian responses of one filter on a grid of `gw x gh` samples `step` pixels apart;
/// `base` is the corner index of the first sample's window.
#[inline(always)]
fn layer_rows(
    data: &[u32],
    stride: usize,
    base: usize,
    filter: &LayerFilter,
    (gw, gh): (usize, usize),
    step: usize,
) -> Vec<f32> {
    let mut response = Vec::with_capacity(gw * gh);
    let (mut xx, mut yy, mut xy) = (vec![0f32; gw], vec![0f32; gw], vec![0f32; gw]);
    let w2 = DXY_WEIGHT_SQUARED as f32;
    for j in 0..gh {
        let row = base + j * step * stride;
        for (k, b) in filter.dxx.iter().enumerate() {
            accumulate_box(&mut xx, data, row, b, step, k == 0);
        }
        for (k, b) in filter.dyy.iter().enumerate() {
            accumulate_box(&mut yy, data, row, b, step, k == 0);
        }
        for (k, b) in filter.dxy.iter().enumerate() {
            accumulate_box(&mut xy, data, row, b, step, k == 0);
        }
        response.extend(
            xx.iter()
                .zip(&yy)
                .zip(&xy)
                .map(|((&a, &b), &c)| a * b - w2 * c * c),
        );
    }
    response
}

/// A filter's boxes as corner offsets in one integral image.
struct LayerFilter {
    dxx: [BoxOffsets; 2],
    dyy: [BoxOffsets; 2],
    dxy: [BoxOffsets; 4],
    size: usize,
}

impl LayerFilter {
    fn new(size: usize, stride: usize) -> Self {
        let (dxx, dyy, dxy) = hessian_boxes(size);
        Self {
            dxx: dxx.map(|b| BoxOffsets::new(&b, stride)),
            dyy: dyy.map(|b| BoxOffsets::new(&b, stride)),
            dxy: dxy.map(|b| BoxOffsets::new(&b, stride)),
            size,
        }
    }
}

/// [`layer_rows`] at step 1, with the corners the boxes share read once. The boxes of
/// [`hessian_boxes`] line up: the two of `Dxx` span the same rows, so with the row difference
/// `V = R(yhi) - R(ylo)` each is `V(x1) - V(x0)`; the two of `Dyy` span the same columns, so
/// each is a difference of the column differences `H(r) = R(r)(yhi) - R(r)(ylo)`, kept for every
/// corner row of the layer; the four of `Dxy` pair up by rows, so their signed sum is four reads
/// of `D = R(a1) - R(a0) - R(b1) + R(b0)`. Each filter is then one exact integer (lobe weights
/// +1 and -3 for `Dxx` and `Dyy`, +-1 for `Dxy`) times `1 / size^2`. `None` when the layer's
/// corners leave `data`.
#[inline(always)]
fn layer_rows_dense(
    data: &[u32],
    stride: usize,
    base: usize,
    size: usize,
    (gw, gh): (usize, usize),
) -> Option<Vec<f32>> {
    let (l, c) = (size / 3, size / 2);
    let (ylo, yhi) = (c + 1 - l, c + l);
    let (a0, a1, b0, b1) = (c - l, c, c + 1, c + 1 + l);
    if gw == 0 || gh == 0 {
        return Some(Vec::new());
    }
    // Every corner read: rows up to gh - 1 + size, columns up to gw - 1 + size.
    let last = base + (gh - 1 + size) * stride + gw - 1 + size;
    if last >= data.len() {
        return None;
    }
    let inv_area = 1.0 / (size * size) as f32;
    let w2 = DXY_WEIGHT_SQUARED as f32;
    let row = |y: usize, len: usize| &data[base + y * stride..base + y * stride + len];
    // H for corner rows 0 .. gh + 3l, gw columns each.
    let mut h = Vec::with_capacity((gh + 3 * l) * gw);
    for r in 0..gh + 3 * l {
        let line = &data[base + r * stride..base + r * stride + gw + yhi];
        h.extend(
            line[yhi..]
                .iter()
                .zip(&line[ylo..])
                .map(|(&hi, &lo)| hi.wrapping_sub(lo)),
        );
    }
    let mut response = Vec::with_capacity(gw * gh);
    let (mut v, mut d) = (vec![0u32; gw + 3 * l], vec![0u32; gw + b1]);
    let (mut xx, mut yy) = (vec![0f32; gw], vec![0f32; gw]);
    for j in 0..gh {
        for (o, (&hi, &lo)) in v.iter_mut().zip(
            row(j + yhi, gw + 3 * l)
                .iter()
                .zip(row(j + ylo, gw + 3 * l)),
        ) {
            *o = hi.wrapping_sub(lo);
        }
        let lobes = v[3 * l..]
            .iter()
            .zip(&v[..gw])
            .zip(v[2 * l..].iter().zip(&v[l..]));
        for (o, ((&x3, &x0), (&x2, &x1))) in xx.iter_mut().zip(lobes) {
            let whole = x3.wrapping_sub(x0);
            let middle = x2.wrapping_sub(x1);
            *o = whole.wrapping_sub(middle.wrapping_mul(3)) as i32 as f32 * inv_area;
        }
        let (h0, h1, h2, h3) = (
            &h[j * gw..(j + 1) * gw],
            &h[(j + l) * gw..(j + l + 1) * gw],
            &h[(j + 2 * l) * gw..(j + 2 * l + 1) * gw],
            &h[(j + 3 * l) * gw..(j + 3 * l + 1) * gw],
        );
        for (o, ((&y3, &y0), (&y2, &y1))) in
            yy.iter_mut().zip(h3.iter().zip(h0).zip(h2.iter().zip(h1)))
        {
            let whole = y3.wrapping_sub(y0);
            let middle = y2.wrapping_sub(y1);
            *o = whole.wrapping_sub(middle.wrapping_mul(3)) as i32 as f32 * inv_area;
        }
        let rows = (
            row(j + a0, gw + b1),
            row(j + a1, gw + b1),
            row(j + b0, gw + b1),
            row(j + b1, gw + b1),
        );
        for (o, (((&ra0, &ra1), &rb0), &rb1)) in d
            .iter_mut()
            .zip(rows.0.iter().zip(rows.1).zip(rows.2).zip(rows.3))
        {
            *o = ra1.wrapping_sub(ra0).wrapping_sub(rb1).wrapping_add(rb0);
        }
        let lobes = d[a1..]
            .iter()
            .zip(&d[a0..])
            .zip(d[b1..].iter().zip(&d[b0..]));
        response.extend(xx.iter().zip(&yy).zip(lobes).map(
            |((&x, &y), ((&p1, &p0), (&q1, &q0)))| {
                let xy =
                    p1.wrapping_sub(p0).wrapping_sub(q1).wrapping_add(q0) as i32 as f32 * inv_area;
                x * y - w2 * xy * xy
            },
        ));
    }
    Some(response)
}

/// [`layer_rows`], specialised for the sample steps of the presets (1, 2, 4, 8 pixels; any other
/// step takes the same code unspecialised), compiled for AVX-512 and AVX2 as well as the baseline and chosen at run time.
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512bw+avx512vl+avx2+fma",
    "x86_64+avx2+fma",
))]
fn layer_responses(
    data: &[u32],
    stride: usize,
    base: usize,
    filter: &LayerFilter,
    grid: (usize, usize),
    step: usize,
) -> Vec<f32> {
    // The literal steps make `step` a constant inside the inlined loops.
    match step {
        1 => layer_rows_dense(data, stride, base, filter.size, grid)
            .unwrap_or_else(|| layer_rows(data, stride, base, filter, grid, 1)),
        2 => layer_rows(data, stride, base, filter, grid, 2),
        4 => layer_rows(data, stride, base, filter, grid, 4),
        8 => layer_rows(data, stride, base, filter, grid, 8),
        _ => layer_rows(data, stride, base, filter, grid, step),
    }
}

/// Hessian responses of one layer on the octave's sample grid.
struct Layer {
    size: usize,
    response: Vec<f32>,
}

/// Detects keypoints inside `roi` (clipped to the image) and describes them. An empty, tiny
/// (narrower or lower than the smallest filter, 9 px), uniform or saturated region gives no
/// keypoints.
pub fn detect_and_describe(
    image: &GrayImage,
    roi: &PixelRect,
    config: &SurfConfig,
) -> Vec<Keypoint> {
    let Some(roi) = roi.clip(image.width, image.height) else {
        return Vec::new();
    };
    let smallest = SurfConfig::filter_size(0, 0) as i64;
    if roi.width < smallest || roi.height < smallest {
        return Vec::new();
    }
    let margin = config.filter_margin_px();
    let Some(integral) = IntegralImage::new(image, &roi.grow(margin)) else {
        return Vec::new();
    };
    let mut keypoints = match config.derivatives {
        SecondDerivatives::Box => detect(&integral, &roi, config),
        SecondDerivatives::Gaussian => {
            super::gaussian::detect(image, &integral.domain, &roi, config)
        }
    };
    keypoints.sort_by(|a, b| {
        b.response
            .total_cmp(&a.response)
            .then(a.y_px.total_cmp(&b.y_px))
            .then(a.x_px.total_cmp(&b.x_px))
    });
    if config.grid_cells > 0 && keypoints.len() > config.max_keypoints {
        keypoints = spread_over_grid(keypoints, &roi, config.grid_cells);
    }
    let mut described = Vec::with_capacity(keypoints.len().min(config.max_keypoints));
    for mut kp in keypoints {
        if described.len() >= config.max_keypoints {
            break;
        }
        if !config.upright {
            kp.angle_rad = orientation(&integral, &kp);
        }
        if let Some(d) = descriptor(&integral, &kp, config.extended) {
            kp.descriptor = d;
            described.push(kp);
        }
    }
    described
}

/// `sorted` (strongest first) reordered in rounds over an `n x n` grid of `roi`: round `k`
/// holds the `k`-th strongest keypoint of every cell that has one, strongest first.
fn spread_over_grid(sorted: Vec<Keypoint>, roi: &PixelRect, n: usize) -> Vec<Keypoint> {
    // Pixel centres are integers: the region spans [x - 0.5, x + width - 0.5).
    let cell = |v: f64, origin: i64, size: i64| {
        let f = (v - origin as f64 + 0.5) / size as f64;
        ((f * n as f64).floor().max(0.0) as usize).min(n - 1)
    };
    let mut taken = vec![0usize; n * n];
    let mut ranked: Vec<(usize, Keypoint)> = sorted
        .into_iter()
        .map(|kp| {
            let c = cell(kp.y_px, roi.y, roi.height) * n + cell(kp.x_px, roi.x, roi.width);
            let round = taken[c];
            taken[c] += 1;
            (round, kp)
        })
        .collect();
    // Stable: within a round the order stays strongest first.
    ranked.sort_by_key(|(round, _)| *round);
    ranked.into_iter().map(|(_, kp)| kp).collect()
}

/// Fast-Hessian detection over the region `roi` of the integral image.
fn detect(integral: &IntegralImage, roi: &PixelRect, config: &SurfConfig) -> Vec<Keypoint> {
    let mut out = Vec::new();
    let dom = integral.domain;
    let stride = integral.stride();
    let data = integral.raw();
    // The previous octave's layers and grid: (layers, gx0, gy0, gw, gh, step).
    let mut previous: Option<(Vec<Layer>, i64, i64, usize, usize, i64)> = None;
    for octave in 0..config.octaves {
        let step = config.initial_step_px.max(1) << octave;
        let max_size = SurfConfig::filter_size(octave, 3);
        let half = (max_size / 2) as i64;
        // Sample points on a grid aligned with the image origin, inside the roi, whose largest
        // filter of this octave lies inside the integral domain.
        let lo_x = (roi.x).max(dom.x + half);
        let hi_x = (roi.x + roi.width - 1).min(dom.x + dom.width - 1 - half);
        let lo_y = (roi.y).max(dom.y + half);
        let hi_y = (roi.y + roi.height - 1).min(dom.y + dom.height - 1 - half);
        if hi_x < lo_x || hi_y < lo_y {
            continue;
        }
        let s = step as i64;
        let gx0 = (lo_x + s - 1) / s; // first grid index >= lo_x
        let gy0 = (lo_y + s - 1) / s;
        let gx1 = hi_x / s;
        let gy1 = hi_y / s;
        if gx1 < gx0 + 2 || gy1 < gy0 + 2 {
            continue; // too small for 3x3 suppression
        }
        let gw = (gx1 - gx0 + 1) as usize;
        let gh = (gy1 - gy0 + 1) as usize;
        // The first two filter sizes of an octave are the second and fourth of the previous one
        // (15 and 27 for octave 1): take their responses on this octave's coarser grid instead of
        // computing them again.
        let reused = |layer: usize| -> Option<Layer> {
            let (prev_layers, pgx0, pgy0, pgw, pgh, ps) = previous.as_ref()?;
            if layer >= 2 || *ps * 2 != s {
                return None;
            }
            let src = &prev_layers[[1, 3][layer]];
            // This grid's sample (gx0 + i, gy0 + j) is the previous grid's (2 (gx0 + i) - pgx0,
            // 2 (gy0 + j) - pgy0): every second sample of a range that must lie inside it.
            let (pi0, pj0) = (2 * gx0 - pgx0, 2 * gy0 - pgy0);
            let (pi1, pj1) = (pi0 + 2 * (gw as i64 - 1), pj0 + 2 * (gh as i64 - 1));
            if pi0 < 0 || pj0 < 0 || pi1 >= *pgw as i64 || pj1 >= *pgh as i64 {
                return None;
            }
            let mut response = Vec::with_capacity(gw * gh);
            for j in 0..gh {
                let start = (pj0 as usize + 2 * j) * pgw + pi0 as usize;
                let row = start..start + 2 * (gw - 1) + 1;
                response.extend(src.response[row].iter().step_by(2));
            }
            Some(Layer {
                size: src.size,
                response,
            })
        };
        let layers: Vec<Layer> = (0..4)
            .map(|layer| {
                let size = SurfConfig::filter_size(octave, layer);
                if let Some(l) = reused(layer) {
                    return l;
                }
                let hs = (size / 2) as i64;
                // Window top-left corner of the first sample, domain-relative.
                let wx = ((gx0 * s) - hs - dom.x) as usize;
                let wy = ((gy0 * s) - hs - dom.y) as usize;
                let response = layer_responses(
                    data,
                    stride,
                    integral.corner_index(wx, wy),
                    &LayerFilter::new(size, stride),
                    (gw, gh),
                    step,
                );
                Layer { size, response }
            })
            .collect();
        let responses = [0, 1, 2, 3].map(|k| &layers[k].response[..]);
        scale_space_maxima(responses, (gw, gh), config.hessian_threshold, |m| {
            let (i, j) = (m.i, m.j);
            let (here, above) = (&layers[m.mid], &layers[m.mid + 1]);
            let offset = m.offset;
            let mut x_px = ((gx0 + i as i64) * s) as f64 + offset.x * step as f64;
            let mut y_px = ((gy0 + j as i64) * s) as f64 + offset.y * step as f64;
            if step > 1 {
                // The grid of this octave is coarse: refit the position on the pixel grid.
                if let Some((x, y)) = refine_on_pixel_grid(integral, x_px, y_px, here.size) {
                    x_px = x;
                    y_px = y;
                }
            }
            if !roi.contains(x_px, y_px) {
                return;
            }
            let laplacian_positive = laplacian_positive_at(
                integral,
                (gx0 + i as i64) * s,
                (gy0 + j as i64) * s,
                here.size,
            );
            out.push(detected(
                &m,
                (x_px, y_px),
                (here.size, above.size),
                laplacian_positive,
            ));
        });
        previous = Some((layers, gx0, gy0, gw, gh, s));
    }
    out
}

/// A maximum of the scale space: sample `(i, j)` of layer `mid` (1 or 2 of the four layers of an
/// octave), its response, and the offset of the quadratic fit (x and y in samples, z in layers).
pub(crate) struct ScaleSpaceMaximum {
    pub i: usize,
    pub j: usize,
    pub mid: usize,
    pub response: f32,
    pub offset: nalgebra::Vector3<f64>,
}

/// The keypoint of a maximum at `position`, its scale interpolated between the filter sizes of
/// its layer and the next (`s = 1.2 L / 9`), not yet oriented or described.
pub(crate) fn detected(
    m: &ScaleSpaceMaximum,
    (x_px, y_px): (f64, f64),
    (here, above): (usize, usize),
    laplacian_positive: bool,
) -> Keypoint {
    let size = here as f64 + m.offset.z * (above - here) as f64;
    Keypoint {
        x_px,
        y_px,
        scale_px: 1.2 * size / 9.0,
        angle_rad: 0.0,
        response: m.response,
        laplacian_positive,
        descriptor: Vec::new(),
    }
}

/// The maxima of an octave's four layers of responses on a `gw x gh` grid: above `threshold`,
/// strictly above their 26 neighbours in space and scale, and whose quadratic fit over the
/// 3x3x3 cube (`offset = -H^-1 g`) stays within one sample; `emit` gets each.
pub(crate) fn scale_space_maxima(
    layers: [&[f32]; 4],
    (gw, gh): (usize, usize),
    threshold: f32,
    mut emit: impl FnMut(ScaleSpaceMaximum),
) {
    if gw < 3 || gh < 3 || layers.iter().any(|l| l.len() < gw * gh) {
        return;
    }
    // 3x3 maxima of every layer, so that the 3x3x3 test is three comparisons per sample
    // (vectorised); ties within the layer are then resolved exactly on the few candidates.
    let maxima: Vec<Vec<f32>> = layers.iter().map(|l| max3x3(l, gw, gh)).collect();
    let mut candidates = vec![0u8; gw];
    let mut hits = Vec::new();
    for mid in 1..3 {
        let (below, here, above) = (layers[mid - 1], layers[mid], layers[mid + 1]);
        for j in 1..gh - 1 {
            let row = j * gw..(j + 1) * gw;
            nms_candidates(
                &here[row.clone()],
                &maxima[mid][row.clone()],
                &maxima[mid - 1][row.clone()],
                &maxima[mid + 1][row],
                threshold,
                &mut candidates,
            );
            hits.clear();
            marked_indices(&candidates, &mut hits);
            for &i in hits.iter().filter(|&&i| i >= 1 && i < gw - 1) {
                // Strictly above its 8 neighbours in the layer (the maxima allow ties).
                if !above_its_neighbours(here, gw, i, j) {
                    continue;
                }
                let r = |l: &[f32], dj: isize, di: isize| {
                    l[((j as isize + dj) as usize) * gw + (i as isize + di) as usize] as f64
                };
                // Quadratic fit over the 3x3x3 cube: gradient and Hessian by central differences.
                let g = nalgebra::Vector3::new(
                    (r(here, 0, 1) - r(here, 0, -1)) / 2.0,
                    (r(here, 1, 0) - r(here, -1, 0)) / 2.0,
                    (r(above, 0, 0) - r(below, 0, 0)) / 2.0,
                );
                let c = r(here, 0, 0);
                let dxx = r(here, 0, 1) + r(here, 0, -1) - 2.0 * c;
                let dyy = r(here, 1, 0) + r(here, -1, 0) - 2.0 * c;
                let dss = r(above, 0, 0) + r(below, 0, 0) - 2.0 * c;
                let dxy = (r(here, 1, 1) - r(here, 1, -1) - r(here, -1, 1) + r(here, -1, -1)) / 4.0;
                let dxs =
                    (r(above, 0, 1) - r(above, 0, -1) - r(below, 0, 1) + r(below, 0, -1)) / 4.0;
                let dys =
                    (r(above, 1, 0) - r(above, -1, 0) - r(below, 1, 0) + r(below, -1, 0)) / 4.0;
                let h = nalgebra::Matrix3::new(dxx, dxy, dxs, dxy, dyy, dys, dxs, dys, dss);
                let Some(offset) = h.try_inverse().map(|inverse| inverse * -g) else {
                    continue;
                };
                if offset.iter().any(|o| !o.is_finite() || o.abs() > 1.0) {
                    continue;
                }
                emit(ScaleSpaceMaximum {
                    i,
                    j,
                    mid,
                    response: here[j * gw + i],
                    offset,
                });
            }
        }
    }
}

/// The largest of three responses (they are finite: no NaN handling, so it is one instruction
/// per pair).
#[inline(always)]
fn max3(a: f32, b: f32, c: f32) -> f32 {
    let ab = if a > b { a } else { b };
    if ab > c {
        ab
    } else {
        c
    }
}

/// The maximum over the 3x3 neighbourhood of every interior sample of a `gw x gh` grid (row
/// and column 0 and the last ones are left at minus infinity: they are never candidates).
#[multiversion::multiversion(targets("x86_64+avx512f+avx512bw+avx512vl+avx2", "x86_64+avx2"))]
fn max3x3(response: &[f32], gw: usize, gh: usize) -> Vec<f32> {
    let mut maxima = vec![f32::NEG_INFINITY; gw * gh];
    if gw < 3 || gh < 3 || response.len() < gw * gh {
        return maxima;
    }
    // Horizontal 3-maxima of three rows at a time, in small buffers that stay in cache.
    let horizontal = |row: &[f32], out: &mut [f32]| {
        let (left, mid, right) = (&row[..gw - 2], &row[1..gw - 1], &row[2..]);
        for (o, ((&a, &b), &c)) in out[1..gw - 1]
            .iter_mut()
            .zip(left.iter().zip(mid).zip(right))
        {
            *o = max3(a, b, c);
        }
    };
    let mut rows = [
        vec![f32::NEG_INFINITY; gw],
        vec![f32::NEG_INFINITY; gw],
        vec![f32::NEG_INFINITY; gw],
    ];
    horizontal(&response[..gw], &mut rows[0]);
    horizontal(&response[gw..2 * gw], &mut rows[1]);
    for j in 1..gh - 1 {
        horizontal(
            &response[(j + 1) * gw..(j + 2) * gw],
            &mut rows[(j + 1) % 3],
        );
        let (up, here, down) = (&rows[(j - 1) % 3], &rows[j % 3], &rows[(j + 1) % 3]);
        let out = &mut maxima[j * gw..(j + 1) * gw];
        for (o, ((&a, &b), &c)) in out.iter_mut().zip(up.iter().zip(here).zip(down)) {
            *o = max3(a, b, c);
        }
    }
    maxima
}

/// Whether the interior sample `(i, j)` of a `gw`-wide grid is strictly above its 8 neighbours:
/// the tie check after [`nms_candidates`], whose 3x3 maximum of the own layer allows ties.
fn above_its_neighbours(response: &[f32], gw: usize, i: usize, j: usize) -> bool {
    let v = response[j * gw + i];
    (0..9).all(|k| k == 4 || response[(j + k / 3 - 1) * gw + (i + k % 3 - 1)] < v)
}

/// Marks the samples of one row that are above the threshold, at least the 3x3 maximum of
/// their own layer and above the 3x3 maxima of the layers below and above.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512bw+avx512vl+avx2", "x86_64+avx2"))]
fn nms_candidates(
    response: &[f32],
    max_here: &[f32],
    max_below: &[f32],
    max_above: &[f32],
    threshold: f32,
    out: &mut [u8],
) {
    let rows = response
        .iter()
        .zip(max_here)
        .zip(max_below.iter().zip(max_above));
    for (o, ((&v, &here), (&below, &above))) in out.iter_mut().zip(rows) {
        *o = ((v > threshold) & (v >= here) & (v > below) & (v > above)) as u8;
    }
}

/// Appends the indices of the non-zero flags to `out`, skipping eight zero flags at a time
/// (candidates are sparse: a few per row of hundreds of samples).
fn marked_indices(flags: &[u8], out: &mut Vec<usize>) {
    let mut chunks = flags.chunks_exact(8);
    let mut base = 0;
    for chunk in chunks.by_ref() {
        let mut word = [0u8; 8];
        word.copy_from_slice(chunk);
        if u64::from_ne_bytes(word) != 0 {
            out.extend((0..8).filter(|&k| chunk[k] != 0).map(|k| base + k));
        }
        base += 8;
    }
    let rest = chunks.remainder();
    out.extend((0..rest.len()).filter(|&k| rest[k] != 0).map(|k| base + k));
}

/// The sign of `Dxx + Dyy` at the sample `(x, y)` of filter size `size`, from the exact integer
/// box sums (the lobes weigh +1 and -3 times the common factor `1 / size^2`).
fn laplacian_positive_at(integral: &IntegralImage, x: i64, y: i64, size: usize) -> bool {
    let hs = (size / 2) as i64;
    let stride = integral.stride();
    let data = integral.raw();
    let base = integral.corner_index(
        (x - hs - integral.domain.x).max(0) as usize,
        (y - hs - integral.domain.y).max(0) as usize,
    );
    let (dxx, dyy, _) = hessian_boxes(size);
    let area = (size * size) as f32;
    let sum = |boxes: &[FilterBox]| -> i64 {
        boxes
            .iter()
            .map(|b| {
                let o = BoxOffsets::new(b, stride);
                let corner = |k: usize| data.get(base + k).copied().unwrap_or(0);
                let v = corner(o.d)
                    .wrapping_sub(corner(o.b))
                    .wrapping_sub(corner(o.c))
                    .wrapping_add(corner(o.a));
                (o.weight * area).round() as i64 * v as i32 as i64
            })
            .sum()
    };
    sum(&dxx) + sum(&dyy) >= 0
}

/// Hessian determinant of filter size `size` centred on pixel `(x, y)`, `None` when the filter
/// leaves the integral domain.
fn determinant_at(integral: &IntegralImage, x: i64, y: i64, size: usize) -> Option<f64> {
    let hs = (size / 2) as i64;
    if !integral.contains_box(x - hs, y - hs, size as i64, size as i64) {
        return None;
    }
    let stride = integral.stride();
    let data = integral.raw();
    let base = integral.corner_index(
        (x - hs - integral.domain.x) as usize,
        (y - hs - integral.domain.y) as usize,
    );
    let (dxx, dyy, dxy) = hessian_boxes(size);
    let sum = |boxes: &[FilterBox]| -> f64 {
        boxes
            .iter()
            .map(|b| {
                let o = BoxOffsets::new(b, stride);
                let v = data[base + o.d]
                    .wrapping_sub(data[base + o.b])
                    .wrapping_sub(data[base + o.c])
                    .wrapping_add(data[base + o.a]);
                v as f64 * o.weight as f64
            })
            .sum()
    };
    let (xx, yy, xy) = (sum(&dxx), sum(&dyy), sum(&dxy));
    Some(xx * yy - DXY_WEIGHT_SQUARED * xy * xy)
}

/// Refits a keypoint found on a coarse grid (step > 1) on the pixel grid: the determinant at
/// the 3x3 pixels around it (moving to the strongest for at most two steps) and a quadratic fit.
/// `None` when the pixel-grid maximum is not found nearby.
fn refine_on_pixel_grid(
    integral: &IntegralImage,
    x_px: f64,
    y_px: f64,
    size: usize,
) -> Option<(f64, f64)> {
    let (mut cx, mut cy) = (x_px.round() as i64, y_px.round() as i64);
    for _ in 0..3 {
        let mut v = [[0f64; 3]; 3];
        for (j, row) in v.iter_mut().enumerate() {
            for (i, val) in row.iter_mut().enumerate() {
                *val = determinant_at(integral, cx + i as i64 - 1, cy + j as i64 - 1, size)?;
            }
        }
        let (mut bi, mut bj) = (1usize, 1usize);
        for j in 0..3 {
            for i in 0..3 {
                if v[j][i] > v[bj][bi] {
                    bi = i;
                    bj = j;
                }
            }
        }
        if (bi, bj) != (1, 1) {
            cx += bi as i64 - 1;
            cy += bj as i64 - 1;
            continue;
        }
        let gx = (v[1][2] - v[1][0]) / 2.0;
        let gy = (v[2][1] - v[0][1]) / 2.0;
        let hxx = v[1][2] + v[1][0] - 2.0 * v[1][1];
        let hyy = v[2][1] + v[0][1] - 2.0 * v[1][1];
        let hxy = (v[2][2] - v[2][0] - v[0][2] + v[0][0]) / 4.0;
        // The 2x2 system H o = -g by Cramer's rule (a singular H gives non-finite offsets,
        // refused below).
        let det = hxx * hyy - hxy * hxy;
        let (ox, oy) = ((hxy * gy - hyy * gx) / det, (hxy * gx - hxx * gy) / det);
        if !(ox.abs() <= 1.0 && oy.abs() <= 1.0) {
            return None;
        }
        return Some((cx as f64 + ox, cy as f64 + oy));
    }
    None
}

/// Haar responses `(dx, dy)` of side `2 * half` centred at pixel `(x, y)` (a 2h x 2h square:
/// right half minus left half, bottom half minus top half), from the 3x3 corner grid.
#[inline]
fn haar(integral: &IntegralImage, x: i64, y: i64, half: i64) -> (f32, f32) {
    let x0 = x - half;
    let y0 = y - half;
    let q00 = integral.box_sum(x0, y0, half, half);
    let q01 = integral.box_sum(x, y0, half, half);
    let q10 = integral.box_sum(x0, y, half, half);
    let q11 = integral.box_sum(x, y, half, half);
    ((q01 + q11) - (q00 + q10), (q10 + q11) - (q00 + q01))
}

/// [`haar`] without clipping, from the 3x3 corner grid: the caller guarantees the square lies
/// inside the domain.
#[inline]
fn haar_inside(integral: &IntegralImage, x: i64, y: i64, half: i64) -> (f32, f32) {
    let data = integral.raw();
    let stride = integral.stride();
    let x0 = (x - half - integral.domain.x) as usize;
    let y0 = (y - half - integral.domain.y) as usize;
    let h = half as usize;
    let r0 = y0 * stride + x0;
    let r1 = r0 + h * stride;
    let r2 = r1 + h * stride;
    let (Some(t), Some(m), Some(bt)) = (
        data.get(r0..=r0 + 2 * h),
        data.get(r1..=r1 + 2 * h),
        data.get(r2..=r2 + 2 * h),
    ) else {
        return (0.0, 0.0);
    };
    let (t0, t1, t2) = (t[0], t[h], t[2 * h]);
    let (m0, m1, m2) = (m[0], m[h], m[2 * h]);
    let (b0, b1, b2) = (bt[0], bt[h], bt[2 * h]);
    let q =
        |a: u32, b: u32, c: u32, d: u32| d.wrapping_sub(b).wrapping_sub(c).wrapping_add(a) as f32;
    let q00 = q(t0, t1, m0, m1);
    let q01 = q(t1, t2, m1, m2);
    let q10 = q(m0, m1, b0, b1);
    let q11 = q(m1, m2, b1, b2);
    (
        ((q01 + q11) - (q00 + q10)) / 16.0,
        ((q10 + q11) - (q00 + q01)) / 16.0,
    )
}

/// Gaussian weights of the descriptor's 20x20 samples (`sigma = 3.3 s`; independent of `s` in
/// sample units).
fn descriptor_weights() -> &'static [f32; 400] {
    static WEIGHTS: std::sync::OnceLock<[f32; 400]> = std::sync::OnceLock::new();
    WEIGHTS.get_or_init(|| {
        let mut w = [0f32; 400];
        for v in 0..20 {
            for u in 0..20 {
                let (ou, ov) = (u as f64 - 9.5, v as f64 - 9.5);
                w[v * 20 + u] = (-(ou * ou + ov * ov) / (2.0 * 3.3 * 3.3)).exp() as f32;
            }
        }
        w
    })
}

/// Upright Haar responses on the descriptor's 20x20 sample grid, from one shared grid of
/// integral-image corners: with the sample spacing and the Haar half-size both rounded to
/// `h = round(s)`, the 2h x 2h Haar squares of neighbouring samples share their corners, so the
/// 400 samples need 22 x 22 corner reads instead of 400 x 9. `None` when the grid leaves the
/// domain.
fn upright_haar_grid(integral: &IntegralImage, kp: &Keypoint) -> Option<UprightGrid> {
    let h = (kp.scale_px.round() as i64).max(1);
    // Sample centres: c_i = c_0 + i h, centred on the keypoint.
    let c0x = (kp.x_px - 9.5 * h as f64).round() as i64;
    let c0y = (kp.y_px - 9.5 * h as f64).round() as i64;
    // Corner k sits at c_0 - h + k h, k = 0..=21, in domain-relative corner coordinates.
    let kx0 = c0x - h - integral.domain.x;
    let ky0 = c0y - h - integral.domain.y;
    let span = 21 * h;
    if kx0 < 0
        || ky0 < 0
        || kx0 + span > integral.domain.width
        || ky0 + span > integral.domain.height
    {
        return None;
    }
    let data = integral.raw();
    let stride = integral.stride();
    let (h, kx0, ky0) = (h as usize, kx0 as usize, ky0 as usize);
    let mut corners = [[0u32; 22]; 22];
    // Every h-th corner of 22 rows h apart; the literal spacings of the small scales make the
    // gathers contiguous loads and shuffles.
    let gather = |corners: &mut [[u32; 22]; 22], h: usize| -> Option<()> {
        for (l, row) in corners.iter_mut().enumerate() {
            let start = (ky0 + l * h) * stride + kx0;
            let line = data.get(start..start + 21 * h + 1)?;
            for (c, &v) in row.iter_mut().zip(line.iter().step_by(h)) {
                *c = v;
            }
        }
        Some(())
    };
    match h {
        1 => gather(&mut corners, 1)?,
        2 => gather(&mut corners, 2)?,
        3 => gather(&mut corners, 3)?,
        _ => gather(&mut corners, h)?,
    }
    Some(haar_from_corners(&corners))
}

/// The upright Haar responses of the descriptor's 20x20 samples, `[v][u]`.
struct UprightGrid {
    dx: [[f32; 20]; 20],
    dy: [[f32; 20]; 20],
}

/// Quadrant sums between neighbouring corners, then the Haar responses as differences of
/// quadrant pairs: row-wise loops over fixed-size arrays, which vectorise.
#[multiversion::multiversion(targets("x86_64+avx512f+avx512bw+avx512vl+avx2", "x86_64+avx2"))]
fn haar_from_corners(corners: &[[u32; 22]; 22]) -> UprightGrid {
    let mut quad = [[0f32; 21]; 21];
    for (q, (top, bottom)) in quad.iter_mut().zip(corners.iter().zip(&corners[1..])) {
        let corners = top[..21]
            .iter()
            .zip(&top[1..])
            .zip(bottom[..21].iter().zip(&bottom[1..]));
        for (o, ((&a, &b), (&c, &d))) in q.iter_mut().zip(corners) {
            // Quadrant sums are far below 2^31: the signed conversion vectorises.
            *o = d.wrapping_sub(b).wrapping_sub(c).wrapping_add(a) as i32 as f32 / 16.0;
        }
    }
    let mut grid = UprightGrid {
        dx: [[0f32; 20]; 20],
        dy: [[0f32; 20]; 20],
    };
    let rows = grid.dx.iter_mut().zip(grid.dy.iter_mut());
    for ((dx, dy), (q0, q1)) in rows.zip(quad.iter().zip(&quad[1..])) {
        let quadrants = q0[..20]
            .iter()
            .zip(&q0[1..])
            .zip(q1[..20].iter().zip(&q1[1..]));
        for ((x, y), ((&q00, &q01), (&q10, &q11))) in
            dx.iter_mut().zip(dy.iter_mut()).zip(quadrants)
        {
            *x = (q01 + q11) - (q00 + q10);
            *y = (q10 + q11) - (q00 + q01);
        }
    }
    grid
}

/// Dominant orientation of a keypoint (see the module doc).
fn orientation(integral: &IntegralImage, kp: &Keypoint) -> f64 {
    let s = kp.scale_px;
    let half = ((2.0 * s).round() as i64).max(1); // Haar side 4s
                                                  // Samples and Haar squares all inside the domain: no clipping needed.
    let reach = (6.0 * s).ceil() as i64 + half + 1;
    let (cx, cy) = (kp.x_px.round() as i64, kp.y_px.round() as i64);
    let inside = integral.contains_box(cx - reach, cy - reach, 2 * reach + 1, 2 * reach + 1);
    let mut samples: Vec<(f64, f64, f64)> = Vec::with_capacity(113);
    for j in -6i64..=6 {
        for i in -6i64..=6 {
            if i * i + j * j > 36 {
                continue;
            }
            let x = (kp.x_px + i as f64 * s).round() as i64;
            let y = (kp.y_px + j as f64 * s).round() as i64;
            // sigma = 2.5 s, in sample units independent of s.
            let w = (-((i * i + j * j) as f64) / (2.0 * 2.5 * 2.5)).exp();
            let (dx, dy) = if inside {
                haar_inside(integral, x, y, half)
            } else {
                haar(integral, x, y, half)
            };
            let (dx, dy) = (dx as f64 * w, dy as f64 * w);
            if dx != 0.0 || dy != 0.0 {
                samples.push((dy.atan2(dx), dx, dy));
            }
        }
    }
    // Sliding 60-degree window in 5-degree steps, as sums over the samples sorted by angle: with
    // the list repeated at +2 pi, each window is one contiguous run, summed from prefix sums.
    samples.sort_by(|p, q| p.0.total_cmp(&q.0));
    let two_pi = 2.0 * std::f64::consts::PI;
    let angles: Vec<f64> = samples
        .iter()
        .map(|p| p.0)
        .chain(samples.iter().map(|p| p.0 + two_pi))
        .collect();
    let mut prefix = Vec::with_capacity(angles.len() + 1);
    prefix.push((0.0, 0.0));
    for (k, _) in angles.iter().enumerate() {
        let (_, dx, dy) = samples[k % samples.len().max(1)];
        let (px, py) = prefix[k];
        prefix.push((px + dx, py + dy));
    }
    let window = std::f64::consts::PI / 3.0;
    let mut best = (0.0, 0.0, -1.0);
    for k in 0..72 {
        let start = (k as f64 * 5.0).to_radians() - std::f64::consts::PI;
        let lo = angles.partition_point(|&a| a < start);
        let hi = angles.partition_point(|&a| a < start + window);
        let (sx, sy) = (prefix[hi].0 - prefix[lo].0, prefix[hi].1 - prefix[lo].1);
        let n = sx * sx + sy * sy;
        if n > best.2 {
            best = (sx, sy, n);
        }
    }
    best.1.atan2(best.0)
}

/// Adds one weighted sample's responses along (`du`) and across (`dv`) the orientation to a
/// sub-region's sums: `(du, dv, |du|, |dv|)`, or, extended, those split by the other's sign.
#[inline(always)]
fn add_sample(acc: &mut [f32; 8], du: f32, dv: f32, extended: bool) {
    if extended {
        if dv >= 0.0 {
            acc[0] += du;
            acc[1] += du.abs();
        } else {
            acc[2] += du;
            acc[3] += du.abs();
        }
        if du >= 0.0 {
            acc[4] += dv;
            acc[5] += dv.abs();
        } else {
            acc[6] += dv;
            acc[7] += dv.abs();
        }
    } else {
        acc[0] += du;
        acc[1] += dv;
        acc[2] += du.abs();
        acc[3] += dv.abs();
    }
}

/// The upright descriptor's sub-region sums from the 20x20 Haar responses (along and across are
/// x and y), weighted first in one pass that vectorises.
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512bw+avx512vl+avx2+fma",
    "x86_64+avx2+fma"
))]
fn upright_sums(grid: &UprightGrid, weights: &[f32; 400], extended: bool, d: &mut [f32]) {
    // Per band of 5 sample rows: column sums of each weighted channel (20 wide, vectorised),
    // then the 5-column sums of the band's four sub-regions.
    let k = if extended { 8 } else { 4 };
    for sj in 0..4 {
        let mut columns = [[0f32; 20]; 8];
        for v in sj * 5..sj * 5 + 5 {
            let (x_row, y_row) = (&grid.dx[v], &grid.dy[v]);
            let w_row = &weights[v * 20..v * 20 + 20];
            if extended {
                for i in 0..20 {
                    let (u, v) = (w_row[i] * x_row[i], w_row[i] * y_row[i]);
                    let (u_pos, v_pos) = (u >= 0.0, v >= 0.0);
                    // du split by the sign of dv, dv by the sign of du.
                    let channels = [
                        if v_pos { u } else { 0.0 },
                        if v_pos { u.abs() } else { 0.0 },
                        if v_pos { 0.0 } else { u },
                        if v_pos { 0.0 } else { u.abs() },
                        if u_pos { v } else { 0.0 },
                        if u_pos { v.abs() } else { 0.0 },
                        if u_pos { 0.0 } else { v },
                        if u_pos { 0.0 } else { v.abs() },
                    ];
                    for (c, value) in columns.iter_mut().zip(channels) {
                        c[i] += value;
                    }
                }
            } else {
                let [c0, c1, c2, c3, ..] = &mut columns;
                for i in 0..20 {
                    let (u, v) = (w_row[i] * x_row[i], w_row[i] * y_row[i]);
                    c0[i] += u;
                    c1[i] += v;
                    c2[i] += u.abs();
                    c3[i] += v.abs();
                }
            }
        }
        for si in 0..4 {
            let base = (sj * 4 + si) * k;
            for (c, column) in columns.iter().take(k).enumerate() {
                if let Some(out) = d.get_mut(base + c) {
                    *out = column[si * 5..si * 5 + 5].iter().sum();
                }
            }
        }
    }
}

/// The descriptor of a keypoint, `None` when its square leaves the integral domain.
fn descriptor(integral: &IntegralImage, kp: &Keypoint, extended: bool) -> Option<Vec<f32>> {
    let s = kp.scale_px;
    let half = (s.round() as i64).max(1); // Haar side 2s
    let (sin, cos) = kp.angle_rad.sin_cos();
    // The rotated 20s square, plus the Haar half-size, must fit in the domain.
    let reach = (10.0 * s * (sin.abs() + cos.abs()) + half as f64 + 1.0).ceil() as i64;
    let (cx, cy) = (kp.x_px.round() as i64, kp.y_px.round() as i64);
    if !integral.contains_box(cx - reach, cy - reach, 2 * reach + 1, 2 * reach + 1) {
        return None;
    }
    let len = if extended { 128 } else { 64 };
    let mut d = vec![0f32; len];
    let weights = descriptor_weights();
    if kp.angle_rad == 0.0 {
        let grid = upright_haar_grid(integral, kp)?;
        upright_sums(&grid, weights, extended, &mut d);
    } else {
        for sj in 0..4 {
            for si in 0..4 {
                let mut acc = [0f32; 8];
                for v in 0..5 {
                    for u in 0..5 {
                        let (gu, gv) = (si * 5 + u, sj * 5 + v);
                        // Sample offsets in units of s, centred: -9.5 .. 9.5, turned.
                        let ou = gu as f64 - 9.5;
                        let ov = gv as f64 - 9.5;
                        let px = kp.x_px + s * (ou * cos - ov * sin);
                        let py = kp.y_px + s * (ou * sin + ov * cos);
                        let (dx, dy) =
                            haar_inside(integral, px.round() as i64, py.round() as i64, half);
                        let w = weights[gv * 20 + gu];
                        // Along (du) and across (dv) the orientation.
                        let du = w * (dx * cos as f32 + dy * sin as f32);
                        let dv = w * (-dx * sin as f32 + dy * cos as f32);
                        add_sample(&mut acc, du, dv, extended);
                    }
                }
                let k = if extended { 8 } else { 4 };
                let base = (sj * 4 + si) * k;
                d[base..base + k].copy_from_slice(&acc[..k]);
            }
        }
    }
    // Eight partial sums (the length is 64 or 128), so the sum of squares vectorises.
    let mut lanes = [0f32; 8];
    for chunk in d.chunks_exact(8) {
        for (l, v) in lanes.iter_mut().zip(chunk) {
            *l += v * v;
        }
    }
    let norm = lanes.iter().sum::<f32>().sqrt();
    if !(norm > 0.0) {
        return None;
    }
    d.iter_mut().for_each(|v| *v /= norm);
    Some(d)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A smooth random texture: sum of a few sinusoids plus blobs, values in [0, 1].
    pub(crate) fn texture(width: usize, height: usize, seed: u64) -> GrayImage {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let blobs: Vec<(f64, f64, f64, f64)> = (0..(width * height / 400))
            .map(|_| {
                (
                    rng.gen_range(0.0..width as f64),
                    rng.gen_range(0.0..height as f64),
                    rng.gen_range(1.5..6.0),
                    rng.gen_range(-0.5..0.5),
                )
            })
            .collect();
        let mut data = vec![0.5f32; width * height];
        for &(bx, by, r, a) in &blobs {
            let reach = (3.0 * r) as i64;
            for y in (by as i64 - reach).max(0)..(by as i64 + reach).min(height as i64) {
                for x in (bx as i64 - reach).max(0)..(bx as i64 + reach).min(width as i64) {
                    let d2 = (x as f64 - bx).powi(2) + (y as f64 - by).powi(2);
                    data[y as usize * width + x as usize] +=
                        (a * (-d2 / (2.0 * r * r)).exp()) as f32;
                }
            }
        }
        data.iter_mut().for_each(|v| *v = v.clamp(0.0, 1.0));
        GrayImage {
            width,
            height,
            data,
        }
    }

    /// When the cap binds, the grid takes keypoints from a weak texture that the strongest-first
    /// cap leaves to a strong one: the left half of the image at full contrast, the right half
    /// at a quarter (a sixteenth of the Hessian response).
    #[test]
    fn grid_selection_spreads_kept_keypoints_over_the_region() {
        let mut img = texture(640, 480, 7);
        for y in 0..480 {
            for x in 320..640 {
                let v = &mut img.data[y * 640 + x];
                *v = 0.5 + 0.25 * (*v - 0.5);
            }
        }
        let roi = PixelRect::full(640, 480);
        let base = SurfConfig {
            hessian_threshold: 1.0,
            max_keypoints: 100,
            ..SurfConfig::stereo()
        };
        let all = detect_and_describe(
            &img,
            &roi,
            &SurfConfig {
                max_keypoints: 100_000,
                ..base
            },
        );
        let weak_found = all.iter().filter(|k| k.x_px >= 319.5).count();
        assert!(
            weak_found >= 100 && all.len() - weak_found >= 100,
            "both halves need more keypoints than the cap: {} weak of {}",
            weak_found,
            all.len()
        );
        let weak = |config: &SurfConfig| {
            let kept = detect_and_describe(&img, &roi, config);
            assert_eq!(kept.len(), 100);
            kept.iter().filter(|k| k.x_px >= 319.5).count()
        };
        let strongest = weak(&base);
        let spread = weak(&SurfConfig {
            grid_cells: 4,
            ..base
        });
        // Half the cells lie on the weak half, each with more keypoints than the 7 rounds the
        // cap takes: about half the kept ones (46 here; strongest first: none).
        assert!(
            strongest <= 10,
            "strongest first kept {strongest} weak keypoints"
        );
        assert!(
            (40..=60).contains(&spread),
            "the grid kept {spread} weak keypoints"
        );
    }

    /// The vectorised layer loops (step 1 with shared corners, steps 2, 4, 8 specialised, 3
    /// generic) against the determinant computed box by box in f64, including grids that end at
    /// the domain's edge (where the chunked loads would run past the data).
    #[test]
    fn layer_responses_match_the_direct_determinant_for_every_step() {
        let img = texture(320, 240, 5);
        let integral = IntegralImage::new(&img, &PixelRect::full(320, 240)).unwrap();
        let (stride, data) = (integral.stride(), integral.raw());
        for size in [9usize, 27, 51] {
            let hs = size / 2;
            for step in [1usize, 2, 3, 4, 8] {
                let (gw, gh) = (9usize, 5usize);
                let last_x = 319 - hs;
                let last_y = 239 - hs;
                for (x0, y0) in [
                    (hs + 3, hs + 1),
                    (last_x - (gw - 1) * step, last_y - (gh - 1) * step),
                ] {
                    let base = integral.corner_index(x0 - hs, y0 - hs);
                    let filter = LayerFilter::new(size, stride);
                    let mut results =
                        vec![layer_responses(data, stride, base, &filter, (gw, gh), step)];
                    if step == 1 {
                        // Step 1 takes the shared-corner loops (up to the domain's last corner
                        // here); the box-by-box loops they replace must agree as well.
                        assert!(layer_rows_dense(data, stride, base, size, (gw, gh)).is_some());
                        results.push(layer_rows(data, stride, base, &filter, (gw, gh), 1));
                    }
                    for response in &results {
                        assert_eq!(response.len(), gw * gh);
                        for j in 0..gh {
                            for i in 0..gw {
                                let (x, y) = ((x0 + i * step) as i64, (y0 + j * step) as i64);
                                let direct = determinant_at(&integral, x, y, size).unwrap();
                                // f32 rounding: each weighted box carries a relative error of a
                                // few epsilon, and the boxes of a term cancel, so the bound is
                                // relative to the box magnitudes, propagated through the product.
                                let at = integral.corner_index(x as usize - hs, y as usize - hs);
                                let term = |boxes: &[FilterBox]| -> (f64, f64) {
                                    boxes.iter().fold((0.0, 0.0), |(sum, mag), b| {
                                        let o = BoxOffsets::new(b, stride);
                                        let v = data[at + o.d]
                                            .wrapping_sub(data[at + o.b])
                                            .wrapping_sub(data[at + o.c])
                                            .wrapping_add(data[at + o.a]);
                                        let value = v as i32 as f64 * o.weight as f64;
                                        (sum + value, mag + value.abs())
                                    })
                                };
                                let (dxx, dyy, dxy) = hessian_boxes(size);
                                let ((xx, mxx), (yy, myy), (xy, mxy)) =
                                    (term(&dxx), term(&dyy), term(&dxy));
                                let eps = 4.0 * f32::EPSILON as f64;
                                let tolerance = eps
                                    * (yy.abs() * mxx
                                        + xx.abs() * myy
                                        + 2.0 * DXY_WEIGHT_SQUARED * xy.abs() * mxy
                                        + (xx * yy).abs()
                                        + DXY_WEIGHT_SQUARED * xy * xy)
                                    + eps * eps * (mxx * myy + mxy * mxy);
                                let got = response[j * gw + i] as f64;
                                assert!(
                                    (got - direct).abs() <= tolerance,
                                    "size {size} step {step} at ({x}, {y}): {got} vs {direct}"
                                );
                            }
                        }
                    }
                }
            }
        }
    }

    /// The 3x3 maxima and row candidates, with the tie check of `detect`, give exactly the
    /// strict 26-neighbour maxima (responses on a coarse integer lattice, so ties are common).
    #[test]
    fn vectorised_suppression_equals_the_direct_26_neighbour_test() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let (gw, gh) = (41usize, 29usize);
        let layers: Vec<Vec<f32>> = (0..3)
            .map(|_| (0..gw * gh).map(|_| rng.gen_range(0..30) as f32).collect())
            .collect();
        let maxima: Vec<Vec<f32>> = layers.iter().map(|l| max3x3(l, gw, gh)).collect();
        let threshold = 1.0;
        let mut candidates = vec![0u8; gw];
        let mut hits = Vec::new();
        let mut found = 0;
        for j in 1..gh - 1 {
            let row = j * gw..(j + 1) * gw;
            nms_candidates(
                &layers[1][row.clone()],
                &maxima[1][row.clone()],
                &maxima[0][row.clone()],
                &maxima[2][row],
                threshold,
                &mut candidates,
            );
            hits.clear();
            marked_indices(&candidates, &mut hits);
            for i in 1..gw - 1 {
                let v = layers[1][j * gw + i];
                let direct = v > threshold
                    && (0..27).all(|k| {
                        let (l, dj, di) = (k / 9, k / 3 % 3, k % 3);
                        k == 13 || layers[l][(j + dj - 1) * gw + (i + di - 1)] < v
                    });
                let kept = hits.contains(&i) && above_its_neighbours(&layers[1], gw, i, j);
                assert_eq!(kept, direct, "at ({i}, {j})");
                found += direct as usize;
            }
        }
        assert!(found > 3, "only {found} maxima: the test exercises nothing");
    }

    /// The upright sub-region sums against their definition, 64-d and extended.
    #[test]
    fn upright_sums_follow_the_definition() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let mut grid = UprightGrid {
            dx: [[0f32; 20]; 20],
            dy: [[0f32; 20]; 20],
        };
        for v in 0..20 {
            for u in 0..20 {
                grid.dx[v][u] = rng.gen_range(-1.0..1.0);
                grid.dy[v][u] = rng.gen_range(-1.0..1.0);
            }
        }
        let weights = descriptor_weights();
        for extended in [false, true] {
            let mut d = vec![0f32; if extended { 128 } else { 64 }];
            upright_sums(&grid, weights, extended, &mut d);
            for sj in 0..4 {
                for si in 0..4 {
                    let mut acc = [0f32; 8];
                    for v in sj * 5..sj * 5 + 5 {
                        for u in si * 5..si * 5 + 5 {
                            let w = weights[v * 20 + u];
                            add_sample(&mut acc, w * grid.dx[v][u], w * grid.dy[v][u], extended);
                        }
                    }
                    let k = if extended { 8 } else { 4 };
                    let got = &d[(sj * 4 + si) * k..(sj * 4 + si + 1) * k];
                    for (g, want) in got.iter().zip(&acc[..k]) {
                        assert!((g - want).abs() < 1e-5, "{extended}: {got:?} vs {acc:?}");
                    }
                }
            }
        }
    }

    #[test]
    fn finds_keypoints_on_texture_and_is_deterministic() {
        let img = texture(320, 240, 3);
        let roi = PixelRect::full(320, 240);
        let a = detect_and_describe(&img, &roi, &SurfConfig::stereo());
        let b = detect_and_describe(&img, &roi, &SurfConfig::stereo());
        assert!(a.len() > 100, "only {} keypoints", a.len());
        assert_eq!(a, b);
        // Gaussian derivatives respond to fewer of this smooth texture's structures.
        let c = detect_and_describe(&img, &roi, &SurfConfig::rotation_invariant());
        assert!(c.len() > 50, "only {} keypoints", c.len());
        assert_eq!(
            c,
            detect_and_describe(&img, &roi, &SurfConfig::rotation_invariant())
        );
        for kp in &a {
            assert_eq!(kp.descriptor.len(), 64);
            let n: f32 = kp.descriptor.iter().map(|v| v * v).sum();
            assert!((n - 1.0).abs() < 1e-4);
        }
        let ext = detect_and_describe(
            &img,
            &roi,
            &SurfConfig {
                extended: true,
                ..SurfConfig::oriented()
            },
        );
        assert!(ext.iter().all(|k| k.descriptor.len() == 128));
    }

    /// A Gaussian blob at a sub-pixel position: the strongest keypoint of both detectors lies on
    /// its centre, found in the second or third octave, so this checks those octaves'
    /// coordinates (for Gaussian derivatives, the pyramid's); with Gaussian derivatives also at
    /// its scale (the scale-normalised determinant of a Gaussian blob peaks at `s = sigma`).
    #[test]
    fn a_blob_is_found_at_its_centre_and_scale() {
        // Large enough for the descriptor square (20 s, turned) of the larger blob.
        let (w, h) = (480usize, 420usize);
        for (bx, by, sigma) in [(150.3, 120.7, 6.0), (231.6, 211.2, 9.0)] {
            let mut img = GrayImage::new(w, h, 0.2);
            for y in 0..h {
                for x in 0..w {
                    let r2 = (x as f64 - bx).powi(2) + (y as f64 - by).powi(2);
                    img.data[y * w + x] = (0.2 + 0.6 * (-r2 / (2.0 * sigma * sigma)).exp()) as f32;
                }
            }
            for config in [SurfConfig::oriented(), SurfConfig::rotation_invariant()] {
                let kps = detect_and_describe(&img, &PixelRect::full(w, h), &config);
                assert!(
                    !kps.is_empty(),
                    "{:?}, blob {sigma}: no keypoint",
                    config.derivatives
                );
                let best = &kps[0];
                let off = ((best.x_px - bx).powi(2) + (best.y_px - by).powi(2)).sqrt();
                let what = format!(
                    "{:?}, blob {sigma} px: ({}, {}) s {}",
                    config.derivatives, best.x_px, best.y_px, best.scale_px
                );
                assert!(off < 0.25, "{what}: {off:.3} px off the centre");
                if config.derivatives == SecondDerivatives::Gaussian {
                    // (The box filters' gain grows with their size: they put it near 0.7 sigma.)
                    assert!((best.scale_px / sigma - 1.0).abs() < 0.15, "{what}: scale");
                }
                assert!(!best.laplacian_positive, "{what}: a bright blob");
            }
        }
    }

    #[test]
    fn degenerate_rois_give_no_keypoints() {
        let img = texture(320, 240, 3);
        for config in [SurfConfig::stereo(), SurfConfig::rotation_invariant()] {
            degenerate_rois_give_no_keypoints_with(&img, &config);
        }
    }

    fn degenerate_rois_give_no_keypoints_with(img: &GrayImage, config: &SurfConfig) {
        for roi in [
            PixelRect::new(10, 10, 0, 0),
            PixelRect::new(10, 10, 5, 5),
            // Tiny, in the middle of the texture, where the filters and descriptors would fit.
            PixelRect::new(150, 110, 5, 5),
            PixelRect::new(150, 110, 8, 40),
            PixelRect::new(150, 110, 40, 8),
            PixelRect::new(400, 400, 50, 50),
            PixelRect::new(-100, -100, 50, 50),
        ] {
            assert!(detect_and_describe(img, &roi, config).is_empty(), "{roi:?}");
        }
        for value in [0.0, 0.5, 1.0] {
            let flat = GrayImage::new(200, 200, value);
            assert!(detect_and_describe(&flat, &PixelRect::full(200, 200), config).is_empty());
        }
        let tiny = GrayImage::new(5, 5, 0.3);
        assert!(detect_and_describe(&tiny, &PixelRect::full(5, 5), config).is_empty());
    }

    #[test]
    fn rois_partly_outside_are_clipped_and_match_the_full_image() {
        for config in [SurfConfig::stereo(), SurfConfig::rotation_invariant()] {
            rois_partly_outside_are_clipped_with(&config);
        }
    }

    fn rois_partly_outside_are_clipped_with(config: &SurfConfig) {
        let img = texture(320, 240, 5);
        let full = detect_and_describe(&img, &PixelRect::full(320, 240), config);
        // Runs off the bottom-right corner (and starts at odd coordinates).
        let roi = PixelRect::new(201, 117, 300, 300);
        let inside = detect_and_describe(&img, &roi, config);
        assert!(!inside.is_empty());
        let clipped = roi.clip(320, 240).unwrap();
        for kp in &inside {
            assert!(clipped.contains(kp.x_px, kp.y_px));
            // The same keypoint, with the same descriptor, is found on the full image.
            let twin = full
                .iter()
                .find(|f| (f.x_px - kp.x_px).abs() < 1e-9 && (f.y_px - kp.y_px).abs() < 1e-9)
                .unwrap();
            assert_eq!(twin.descriptor, kp.descriptor);
        }
    }
}
