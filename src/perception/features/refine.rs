//! Sub-pixel refinement of a stereo match along its epipolar line.
//!
//! Both patches are sampled in the rig's rectified frame, where the epipolar line of the left
//! point is the row `v_rect(left)`: the left patch around the left point, the right patch on the
//! same rectified row, shifted by `delta` along it. An integer search over `delta` maximises the
//! zero-mean normalised cross-correlation (ZNCC); a parabola through the peak and its neighbours
//! gives a first sub-pixel shift; Levenberg-Marquardt on the affine photometric model
//! `L(x) = a R(x + delta) + b` (least squares over the patch, bilinear interpolation) then refines
//! `delta` until a step moves it by less than a tenth of its own standard deviation. Its Jacobian
//! takes the image gradient at each sample (the bilinear interpolant's slope at the pixel cells'
//! middles, interpolated: [`GrayImage::sample_bilinear_with_gradient`]) through the derivative
//! of the rectification map: one image pass per iteration. A step that does not lower the cost
//! is refused and the damping raised. The refined right point lies exactly on the left point's
//! epipolar line.
//!
//! With [`RefineConfig::disparity_gradient`] (the default), the shift varies linearly over the
//! patch:
//! `L(i, j) = a R(along + delta + g_i i + g_j j, across + j) + b` for the patch offsets `(i, j)`,
//! `g_i, g_j` the disparity gradient along and across the line. A surface slanted to the baseline
//! (the table seen at a tilt, an object's side) has a disparity that changes across the patch;
//! a constant shift fits such a patch with a bias that grows with the baseline. Only `delta`, the
//! shift at the patch centre, is the result; `g_i, g_j` are nuisance parameters, bounded by
//! `max_disparity_gradient`.

use nalgebra::{Point2, SMatrix, SVector};

use crate::geometry::rectify::{Rectification, Side};
use crate::perception::image::GrayImage;

/// Settings of the refinement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RefineConfig {
    /// The patch is `(2 h + 1)^2` pixels.
    pub half_window_px: usize,
    /// Integer search range around the matched position along the line, in pixels.
    pub search_px: i32,
    /// Levenberg-Marquardt iterations at most (each samples the patch once).
    pub max_iterations: usize,
    /// The shift has converged when a step moves it by less than the larger of this and
    /// [`SHIFT_TOLERANCE_SIGMAS`] of its standard deviation, in pixels.
    pub min_shift_tolerance_px: f64,
    /// Matches whose refined ZNCC is below this are refused (the patches do not agree).
    pub min_zncc: f32,
    /// Matches whose disparity standard deviation exceeds this are refused (no texture along the
    /// epipolar line: the aperture problem).
    pub max_disparity_sigma_px: f64,
    /// Image noise floor used in the disparity standard deviation, in grey levels (0-255).
    pub noise_floor_grey: f64,
    /// Also estimate the disparity gradient over the patch (module doc).
    pub disparity_gradient: bool,
    /// Largest |g_i|, |g_j| (pixels of disparity per pixel); a step beyond is clamped.
    pub max_disparity_gradient: f64,
}

impl Default for RefineConfig {
    fn default() -> Self {
        Self {
            half_window_px: 4,
            search_px: 2,
            max_iterations: 10,
            min_shift_tolerance_px: 1e-3,
            min_zncc: 0.8,
            max_disparity_sigma_px: 0.1,
            noise_floor_grey: 1.0,
            disparity_gradient: true,
            max_disparity_gradient: 0.3,
        }
    }
}

/// A refined correspondence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Refined {
    pub left_px: Point2<f64>,
    pub right_px: Point2<f64>,
    /// Rectified disparity `along_left - along_right`, in rectified pixels.
    pub disparity_px: f64,
    /// How far refinement moved the right point along the line from the keypoint's projection
    /// onto it, in rectified pixels.
    pub shift_px: f64,
    /// ZNCC of the patches at the refined shift.
    pub zncc: f32,
    /// RMS of `L - (a R + b)` over the patch, in grey levels (0-255).
    pub residual_grey: f32,
    /// Standard deviation of the refined disparity, in rectified pixels: `sigma_I / sqrt(sum (a
    /// dR/d delta)^2)` from the final iteration, with `sigma_I` the larger of the residual
    /// RMS and the noise floor. Large when the patch has little texture along the epipolar line.
    pub disparity_sigma_px: f64,
}

/// Why a match could not be refined.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error, serde::Serialize)]
pub enum RefineFailure {
    #[error("the patch leaves the image")]
    OutsideImage,
    #[error("the patch is textureless")]
    Textureless,
    #[error("the correlation peak is at the edge of the search range")]
    PeakAtEdge,
    #[error("the refined patches do not agree (ZNCC below the minimum)")]
    LowCorrelation,
    #[error("the refinement did not converge")]
    NoConvergence,
    #[error("too little texture along the epipolar line (disparity uncertain)")]
    Aperture,
    #[error("two patch sizes give different disparities (the patch straddles a depth edge)")]
    WindowsDisagree,
}

/// The map from rectified to source pixels of one side, as its second-order Taylor expansion
/// about a point: `f(c + d) = f(c) + J d + d^T H d / 2` per coordinate, from central
/// differences over a 3x3 stencil of `STENCIL_PX` spacing (exact for a quadratic map). Over a
/// patch the map (a rotation and the lens distortion) is smooth: the next term, the third
/// derivative of the distortion times `|d|^3 / 6`, stays below 1e-3 px for `|d| <= 10` px
/// (the patch plus the search range and the disparity gradient's shift with the default
/// settings) 100 px from the corners of a 1280x720 image with `k1 = -0.12` (a test checks it),
/// against refined disparity errors of about 0.1 px; and each sample costs a few
/// multiplications instead of a distortion.
#[derive(Debug, Clone, Copy)]
struct LocalMap {
    centre: Point2<f64>,
    /// Per source coordinate: value, d/dx, d/dy, d2/dx2, d2/dxdy, d2/dy2.
    coefficients: [[f64; 6]; 2],
}

const STENCIL_PX: f64 = 4.0;

impl LocalMap {
    fn new(rect: &Rectification, side: Side, centre: Point2<f64>) -> Option<Self> {
        let mut f = [[Point2::origin(); 3]; 3];
        for (a, row) in f.iter_mut().enumerate() {
            for (b, value) in row.iter_mut().enumerate() {
                let p = Point2::new(
                    centre.x + (a as f64 - 1.0) * STENCIL_PX,
                    centre.y + (b as f64 - 1.0) * STENCIL_PX,
                );
                *value = rect.source_pixel(side, &p)?;
            }
        }
        let h = STENCIL_PX;
        let mut coefficients = [[0.0; 6]; 2];
        for (k, c) in coefficients.iter_mut().enumerate() {
            let v = |a: usize, b: usize| f[a][b][k];
            *c = [
                v(1, 1),
                (v(2, 1) - v(0, 1)) / (2.0 * h),
                (v(1, 2) - v(1, 0)) / (2.0 * h),
                (v(2, 1) - 2.0 * v(1, 1) + v(0, 1)) / (h * h),
                (v(2, 2) - v(2, 0) - v(0, 2) + v(0, 0)) / (4.0 * h * h),
                (v(1, 2) - 2.0 * v(1, 1) + v(1, 0)) / (h * h),
            ];
        }
        Some(Self {
            centre,
            coefficients,
        })
    }

    #[inline]
    fn eval(&self, p: &Point2<f64>) -> Point2<f64> {
        let (dx, dy) = (p.x - self.centre.x, p.y - self.centre.y);
        let at = |c: &[f64; 6]| {
            c[0] + c[1] * dx
                + c[2] * dy
                + 0.5 * c[3] * dx * dx
                + c[4] * dx * dy
                + 0.5 * c[5] * dy * dy
        };
        Point2::new(at(&self.coefficients[0]), at(&self.coefficients[1]))
    }

    /// The source point and its derivative along rectified x (`vertical` false) or y.
    fn eval_with_derivative(&self, p: &Point2<f64>, vertical: bool) -> (Point2<f64>, [f64; 2]) {
        let (dx, dy) = (p.x - self.centre.x, p.y - self.centre.y);
        let d = |c: &[f64; 6]| {
            if vertical {
                c[2] + c[4] * dx + c[5] * dy
            } else {
                c[1] + c[3] * dx + c[4] * dy
            }
        };
        (
            self.eval(p),
            [d(&self.coefficients[0]), d(&self.coefficients[1])],
        )
    }
}

struct Sampler<'a> {
    rect: &'a Rectification,
    vertical: bool,
    /// Local expansions of the left and right maps about the match, where they could be built.
    local: [Option<LocalMap>; 2],
}

impl Sampler<'_> {
    #[inline]
    fn rect_point(&self, along: f64, across: f64) -> Point2<f64> {
        if self.vertical {
            Point2::new(across, along)
        } else {
            Point2::new(along, across)
        }
    }

    /// Samples `image` (of `side`) at the rectified positions `(along + i, across + j)` for the
    /// patch offsets, or `None` when any sample falls outside.
    fn patch(
        &self,
        image: &GrayImage,
        side: Side,
        along: f64,
        across: f64,
        h: i64,
        out: &mut Vec<f32>,
    ) -> Option<()> {
        out.clear();
        let mut whole = true;
        self.sample_grid(image, side, along, across, [h, h], |value| {
            whole &= value.is_some();
            out.push(value.unwrap_or(0.0));
        });
        whole.then_some(())
    }

    /// Hands `take` the bilinear sample of `image` (of `side`) at each rectified position
    /// `(along + i, across + j)`, `|i| <= half[0]`, `|j| <= half[1]`, row by row, or `None`
    /// where it falls outside. Through a local map, the source points of a row are computed
    /// first (a loop the compiler vectorises), then the samples.
    #[inline(always)]
    fn sample_grid(
        &self,
        image: &GrayImage,
        side: Side,
        along: f64,
        across: f64,
        half: [i64; 2],
        mut take: impl FnMut(Option<f32>),
    ) {
        let [ha, hc] = half;
        let k = usize::from(matches!(side, Side::Right));
        match &self.local[k] {
            Some(map) => {
                let mut row = [Point2::origin(); 64];
                for j in -hc..=hc {
                    let mut is = -ha..=ha;
                    loop {
                        let mut len = 0;
                        for (p, i) in row.iter_mut().zip(is.by_ref()) {
                            *p = map.eval(&self.rect_point(along + i as f64, across + j as f64));
                            len += 1;
                        }
                        for src in &row[..len] {
                            take(image.sample_bilinear(src.x, src.y));
                        }
                        if len < row.len() {
                            break;
                        }
                    }
                }
            }
            None => {
                for j in -hc..=hc {
                    for i in -ha..=ha {
                        let p = self.rect_point(along + i as f64, across + j as f64);
                        take(
                            self.rect
                                .source_pixel(side, &p)
                                .and_then(|src| image.sample_bilinear(src.x, src.y)),
                        );
                    }
                }
            }
        }
    }
}

impl Sampler<'_> {
    /// Samples the right image at the rectified positions `(along + i + shift, across + j)`,
    /// `shift = gradient[0] i + gradient[1] j`, for the patch offsets (`None` when any sample
    /// falls outside), with each sample's derivative along the line (per rectified pixel of
    /// `along`) in `derivative`: the image gradient at the source point times the map's
    /// derivative there. Through the exact map, for a match near the edge of the rectified
    /// domain where no local map was built ([`warp_locally`] takes the others).
    #[allow(clippy::too_many_arguments)]
    fn warped_patch_exact(
        &self,
        image: &GrayImage,
        along: f64,
        across: f64,
        gradient: [f64; 2],
        h: i64,
        out: &mut Vec<f32>,
        derivative: &mut Vec<f32>,
    ) -> Option<()> {
        out.clear();
        derivative.clear();
        const E: f64 = 0.25;
        for j in -h..=h {
            for i in -h..=h {
                let shift = gradient[0] * i as f64 + gradient[1] * j as f64;
                let p = self.rect_point(along + i as f64 + shift, across + j as f64);
                // The map's derivative by central differences of the exact map.
                let q = |e: f64| {
                    self.rect.source_pixel(
                        Side::Right,
                        &self.rect_point(along + i as f64 + shift + e, across + j as f64),
                    )
                };
                let (plus, minus) = (q(E)?, q(-E)?);
                let (src, d) = (
                    self.rect.source_pixel(Side::Right, &p)?,
                    [
                        (plus.x - minus.x) / (2.0 * E),
                        (plus.y - minus.y) / (2.0 * E),
                    ],
                );
                let (value, gx, gy) = image.sample_bilinear_with_gradient(src.x, src.y)?;
                out.push(value);
                derivative.push(gx * d[0] as f32 + gy * d[1] as f32);
            }
        }
        Some(())
    }
}

/// The buffers one match's refinements reuse from patch to patch, so that sampling a patch
/// allocates nothing (allocating and freeing took a few per cent of the localisation's time in
/// a profile of the locate bench): the right patches at the current
/// solution and at the step tried, their derivatives, the integer search's strip and the local
/// warp's source points.
#[derive(Debug, Default)]
struct Buffers {
    current: Vec<f32>,
    trial: Vec<f32>,
    derivative: Vec<f32>,
    strip: Vec<f32>,
    taken: Vec<bool>,
    window: Vec<f32>,
    scores: Vec<Option<f32>>,
    warp: WarpBuffers,
}

/// [`warp_locally`]'s source points, the map's derivatives there and the image gradients.
#[derive(Debug, Default)]
struct WarpBuffers {
    xs: Vec<f64>,
    ys: Vec<f64>,
    d0: Vec<f32>,
    d1: Vec<f32>,
    gx: Vec<f32>,
    gy: Vec<f32>,
}

/// [`Sampler::warped_patch_exact`] through a local map of the right side: the source points and
/// the map's derivatives first, a row at a time, then the image samples
/// ([`GrayImage::sample_bilinear_with_gradient_many`]), each pass a short loop, compiled for
/// AVX-512 and AVX2 as well as the baseline and chosen at run time (the same arithmetic, so the
/// same values, on each).
#[allow(clippy::too_many_arguments)]
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512bw+avx512vl+avx2+fma",
    "x86_64+avx2+fma",
))]
fn warp_locally(
    map: &LocalMap,
    vertical: bool,
    image: &GrayImage,
    along: f64,
    across: f64,
    gradient: [f64; 2],
    h: i64,
    out: &mut Vec<f32>,
    derivative: &mut Vec<f32>,
    buffers: &mut WarpBuffers,
) -> Option<()> {
    let side = (2 * h + 1).max(0) as usize;
    let n = side * side;
    let WarpBuffers {
        xs,
        ys,
        d0,
        d1,
        gx,
        gy,
    } = buffers;
    for v in [&mut *xs, &mut *ys] {
        v.clear();
        v.resize(n, 0.0);
    }
    for v in [&mut *d0, &mut *d1] {
        v.clear();
        v.resize(n, 0.0);
    }
    let rows = xs
        .chunks_exact_mut(side)
        .zip(ys.chunks_exact_mut(side))
        .zip(d0.chunks_exact_mut(side).zip(d1.chunks_exact_mut(side)));
    for (((xs, ys), (d0, d1)), j) in rows.zip(-h..=h) {
        let samples = xs.iter_mut().zip(ys).zip(d0.iter_mut().zip(d1));
        for (((x, y), (d0, d1)), i) in samples.zip(-h..=h) {
            let shift = gradient[0] * i as f64 + gradient[1] * j as f64;
            let (a, c) = (along + i as f64 + shift, across + j as f64);
            let p = if vertical {
                Point2::new(c, a)
            } else {
                Point2::new(a, c)
            };
            let (src, d) = map.eval_with_derivative(&p, vertical);
            (*x, *y, *d0, *d1) = (src.x, src.y, d[0] as f32, d[1] as f32);
        }
    }
    image.sample_bilinear_with_gradient_many(xs, ys, out, gx, gy)?;
    derivative.clear();
    derivative.extend(
        gx.iter()
            .zip(gy.iter())
            .zip(d0.iter().zip(d1.iter()))
            .map(|((gx, gy), (d0, d1))| gx * d0 + gy * d1),
    );
    Some(())
}

#[inline]
fn zncc(a: &[f32], b: &[f32]) -> Option<f32> {
    zncc_above(a, b, MIN_STD_GREY)
}

/// Below about 0.5 grey levels of standard deviation there is nothing to correlate.
const MIN_STD_GREY: f32 = 0.5;

/// Zero-mean normalised cross-correlation of two equal-size patches (grey levels scaled to
/// 0-1); `None` when either patch's standard deviation is below `min_std_grey` (0-255 levels).
#[inline]
pub(crate) fn zncc_above(a: &[f32], b: &[f32], min_std_grey: f32) -> Option<f32> {
    zncc_with_mean(a, mean(a), b, min_std_grey)
}

#[inline]
fn mean(a: &[f32]) -> f32 {
    lane_sum(a) / a.len() as f32
}

/// Values summed side by side in [`lane_sum`]: one AVX2 vector of `f32`.
const ZNCC_LANES: usize = 8;

/// The sum of `a`, value `k` added to lane `k % ZNCC_LANES` and the lanes added
/// pairwise at the end: the additions of a vector of values are one instruction, where a
/// single running sum was a chain of dependent additions (and it rounds less).
#[inline(always)]
fn lane_sum(a: &[f32]) -> f32 {
    let mut acc = [0.0f32; ZNCC_LANES];
    let chunks = a.chunks_exact(ZNCC_LANES);
    for (lane, &x) in chunks.remainder().iter().enumerate() {
        acc[lane] += x;
    }
    for chunk in chunks {
        for (acc, &x) in acc.iter_mut().zip(chunk) {
            *acc += x;
        }
    }
    let [a0, a1, a2, a3, a4, a5, a6, a7] = acc;
    ((a0 + a1) + (a2 + a3)) + ((a4 + a5) + (a6 + a7))
}

/// [`zncc_above`] with `a`'s mean `ma` given, for a caller that correlates one patch with many.
#[inline]
fn zncc_with_mean(a: &[f32], ma: f32, b: &[f32], min_std_grey: f32) -> Option<f32> {
    let n = a.len() as f32;
    let mb = mean(b);
    // Lane by lane as in `lane_sum`, the three sums side by side.
    let (mut sab, mut saa, mut sbb) = ([0.0f32; ZNCC_LANES], [0.0; ZNCC_LANES], [0.0; ZNCC_LANES]);
    let mut add = |lane: usize, x: f32, y: f32| {
        let (dx, dy) = (x - ma, y - mb);
        sab[lane] += dx * dy;
        saa[lane] += dx * dx;
        sbb[lane] += dy * dy;
    };
    let len = a.len().min(b.len());
    let (a, b) = (&a[..len], &b[..len]);
    let (chunks_a, chunks_b) = (a.chunks_exact(ZNCC_LANES), b.chunks_exact(ZNCC_LANES));
    for (lane, (&x, &y)) in chunks_a
        .remainder()
        .iter()
        .zip(chunks_b.remainder())
        .enumerate()
    {
        add(lane, x, y);
    }
    for (ca, cb) in chunks_a.zip(chunks_b) {
        for (lane, (&x, &y)) in ca.iter().zip(cb).enumerate() {
            add(lane, x, y);
        }
    }
    let total = |v: [f32; ZNCC_LANES]| lane_sum(&v);
    let (sab, saa, sbb) = (total(sab), total(saa), total(sbb));
    let floor = n * (min_std_grey / 255.0f32).powi(2);
    (saa > floor && sbb > floor).then(|| sab / (saa * sbb).sqrt())
}

/// A refinement state: shift, photometric gain and offset, disparity gradient.
#[derive(Debug, Clone, Copy)]
struct Solution {
    delta: f64,
    a: f64,
    b: f64,
    gradient: [f64; 2],
    /// `sum (a dR/d delta)^2` at the last iteration.
    gradient_energy: f64,
}

struct PatchFit<'a> {
    sampler: &'a Sampler<'a>,
    right_image: &'a GrayImage,
    left_patch: &'a [f32],
    ar: f64,
    cl: f64,
    h: i64,
    config: &'a RefineConfig,
}

/// The least-squares problem at one parameter vector: the normal equations (`n` x `n` upper
/// left block used), the cost and what the shift's standard deviation needs.
struct Linearised {
    jtj: SMatrix<f64, 5, 5>,
    jtr: SVector<f64, 5>,
    /// `sum (L - (a R + b))^2`.
    cost: f64,
    gradient_energy: f64,
}

/// The normal equations of the first `N` parameters, accumulated sample by sample on the upper
/// triangle only (the outer product per sample was the loop's main cost) and mirrored at the
/// end; `N` a constant, so that the loops unroll.
struct NormalSums<const N: usize> {
    jtj: [[f64; N]; N],
    jtr: [f64; N],
    cost: f64,
    gradient_energy: f64,
}

impl<const N: usize> NormalSums<N> {
    #[inline(always)]
    fn new() -> Self {
        Self {
            jtj: [[0.0; N]; N],
            jtr: [0.0; N],
            cost: 0.0,
            gradient_energy: 0.0,
        }
    }

    /// One sample at patch offset `(i, j)`: the left value, the right value and its derivative
    /// along the line.
    #[inline(always)]
    fn add(&mut self, s: &Solution, left: f32, right: f32, derivative: f32, i: f64, j: f64) {
        let r_val = right as f64;
        let grad = derivative as f64;
        let residual = left as f64 - (s.a * r_val + s.b);
        let ag = s.a * grad;
        let jac = [ag, r_val, 1.0, ag * i, ag * j];
        self.gradient_energy += ag * ag;
        self.cost += residual * residual;
        for row in 0..N {
            for col in row..N {
                self.jtj[row][col] += jac[row] * jac[col];
            }
            self.jtr[row] += jac[row] * residual;
        }
    }

    #[inline(always)]
    fn finish(self) -> Linearised {
        let mut jtj = SMatrix::<f64, 5, 5>::zeros();
        let mut jtr = SVector::<f64, 5>::zeros();
        for row in 0..N {
            for col in 0..N {
                jtj[(row, col)] = if col >= row {
                    self.jtj[row][col]
                } else {
                    self.jtj[col][row]
                };
            }
            jtr[row] = self.jtr[row];
        }
        Linearised {
            jtj,
            jtr,
            cost: self.cost,
            gradient_energy: self.gradient_energy,
        }
    }
}

/// The normal equations of the first `n` (3 or 5) parameters at `s` over the patch of
/// half-size `h` (samples row by row), compiled for AVX-512 and AVX2 as well as the baseline
/// and chosen at run time: the same arithmetic in the same order, so the same sums, on each.
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512bw+avx512vl+avx2+fma",
    "x86_64+avx2+fma",
))]
fn normal_equations(
    n: usize,
    s: &Solution,
    h: i64,
    left: &[f32],
    right: &[f32],
    derivative: &[f32],
) -> Linearised {
    fn sum<const N: usize>(
        s: &Solution,
        h: i64,
        left: &[f32],
        right: &[f32],
        derivative: &[f32],
    ) -> Linearised {
        let mut sums = NormalSums::<N>::new();
        let side = (2 * h + 1).max(0) as usize;
        let samples = left.iter().zip(right).zip(derivative).enumerate();
        for (k, ((&l, &r), &d)) in samples {
            let (i, j) = ((k % side) as i64 - h, (k / side) as i64 - h);
            sums.add(s, l, r, d, i as f64, j as f64);
        }
        sums.finish()
    }
    if n == 3 {
        sum::<3>(s, h, left, right, derivative)
    } else {
        sum::<5>(s, h, left, right, derivative)
    }
}

/// The damping after the first refused step (Marquardt's: the normal equations' diagonal scaled
/// by `1 + lambda`; raised tenfold on each refusal, lowered tenfold on each accepted step).
/// Below about 0.1 the step barely changes: at 1e-3, the value before, a refused step was
/// retried at nearly the same step three times over, each retry sampling the patch again,
/// before the damping grew enough to matter. At 1 the shift's step is about halved where the
/// normal equations are near diagonal. A damped step within the convergence tolerance ends the
/// refinement, as it did before after the damping had grown: after refusals the undamped step
/// can be a few times the tolerance (twice at 1, about eleven times at 10). On the development
/// and validation scenes (seeds 9 100 000 and 9 200 000, 120 each, truth boxes) it cut the
/// first refinement's patch samplings by 14 %, refined 1.3 % more matches (fewer ran out of
/// iterations) and located 0.4-0.5 points more of the objects (README.md).
const FIRST_DAMPING: f64 = 1.0;

/// The shift has converged when a step moves it by less than this share of its own standard
/// deviation (or by less than [`RefineConfig::min_shift_tolerance_px`]): the rest adds under
/// 1 % to its variance (more when the step was damped: [`FIRST_DAMPING`]).
pub const SHIFT_TOLERANCE_SIGMAS: f64 = 0.1;

impl PatchFit<'_> {
    fn linearise(
        &self,
        s: &Solution,
        n: usize,
        right_patch: &mut Vec<f32>,
        derivative: &mut Vec<f32>,
        warp: &mut WarpBuffers,
    ) -> Option<Linearised> {
        let (along, across) = (self.ar + s.delta, self.cl);
        match &self.sampler.local[1] {
            Some(map) => warp_locally(
                map,
                self.sampler.vertical,
                self.right_image,
                along,
                across,
                s.gradient,
                self.h,
                right_patch,
                derivative,
                warp,
            )?,
            None => self.sampler.warped_patch_exact(
                self.right_image,
                along,
                across,
                s.gradient,
                self.h,
                right_patch,
                derivative,
            )?,
        }
        Some(normal_equations(
            n,
            s,
            self.h,
            self.left_patch,
            right_patch,
            derivative,
        ))
    }

    /// Levenberg-Marquardt on `L = a R(ar + delta + g_i i + g_j j) + b` from `start`:
    /// parameters `[delta, a, b]`, plus `[g_i, g_j]` when `with_gradient`. A step that does
    /// not lower the cost (or leaves the search range or the image) is refused and the damping
    /// raised; an accepted one lowers it, so near the minimum the steps are Gauss-Newton's.
    /// Undamped, with the central differences' flattened gradient before, the 5-parameter model
    /// (its gradient terms weakly determined on little texture) oscillated or crept past the
    /// iteration cap on a fifth of the matches of rendered scenes, which were refused.
    /// Converged when the shift step falls below [`SHIFT_TOLERANCE_SIGMAS`] of the shift's
    /// standard deviation; each iteration samples the patch once. Returns the solution and the
    /// right patch sampled there (warped by its disparity gradient), kept from the last
    /// iteration, in `buffers.current`.
    ///
    /// Returning before that last step (it moves the shift by under the tolerance) would save
    /// one patch more, but it was tried for the cross-check's patch and changed which matches
    /// pass: the planar p95 of development scenes went from 2.10 to 2.51 mm.
    fn solve(
        &self,
        start: Solution,
        with_gradient: bool,
        buffers: &mut Buffers,
    ) -> Result<Solution, RefineFailure> {
        let n = if with_gradient { 5 } else { 3 };
        // The patch at the current solution, and the one at the step tried.
        let Buffers {
            current: right_patch,
            trial: trial_patch,
            derivative,
            warp,
            ..
        } = buffers;
        let mut current = start;
        let mut at = self
            .linearise(&current, n, right_patch, derivative, warp)
            .ok_or(RefineFailure::OutsideImage)?;
        current.gradient_energy = at.gradient_energy;
        let patch_len = self.left_patch.len() as f64;
        let noise = self.config.noise_floor_grey / 255.0;
        let mut lambda = 0.0;
        for _ in 0..self.config.max_iterations {
            let mut a = at.jtj;
            for d in 0..n {
                a[(d, d)] *= 1.0 + lambda;
            }
            let step = if with_gradient {
                a.lu().solve(&at.jtr)
            } else {
                let sub = a.fixed_view::<3, 3>(0, 0).into_owned();
                let r = at.jtr.fixed_rows::<3>(0).into_owned();
                sub.lu()
                    .solve(&r)
                    .map(|s| SVector::<f64, 5>::new(s[0], s[1], s[2], 0.0, 0.0))
            };
            let Some(step) = step else {
                return Err(RefineFailure::Textureless);
            };
            let step_delta = step[0].clamp(-0.5, 0.5);
            let g_max = self.config.max_disparity_gradient;
            let candidate = Solution {
                delta: current.delta + step_delta,
                a: current.a + step[1],
                b: current.b + step[2],
                gradient: if with_gradient {
                    [
                        (current.gradient[0] + step[3]).clamp(-g_max, g_max),
                        (current.gradient[1] + step[4]).clamp(-g_max, g_max),
                    ]
                } else {
                    current.gradient
                },
                gradient_energy: 0.0,
            };
            let sigma_i = (at.cost / patch_len).sqrt().max(noise);
            let tolerance = if at.gradient_energy > 0.0 {
                (SHIFT_TOLERANCE_SIGMAS * sigma_i / at.gradient_energy.sqrt())
                    .max(self.config.min_shift_tolerance_px)
            } else {
                self.config.min_shift_tolerance_px
            };
            // Damping shortens the step only after steps that failed to lower the cost: a step
            // it made small says the cost's minimum along the step is within the tolerance.
            let converged = step_delta.abs() < tolerance;
            let next = (candidate.delta.abs() <= self.config.search_px as f64 + 1.0)
                .then(|| self.linearise(&candidate, n, trial_patch, derivative, warp))
                .flatten();
            match next {
                Some(next) if next.cost <= at.cost => {
                    current = Solution {
                        gradient_energy: next.gradient_energy,
                        ..candidate
                    };
                    at = next;
                    std::mem::swap(right_patch, trial_patch);
                    if converged {
                        return Ok(current);
                    }
                    lambda *= 0.1;
                    if lambda < 1e-6 {
                        lambda = 0.0;
                    }
                }
                _ => {
                    // At the minimum a step can fail to lower the cost by rounding alone.
                    if converged {
                        return Ok(current);
                    }
                    lambda = if lambda == 0.0 {
                        FIRST_DAMPING
                    } else {
                        lambda * 10.0
                    };
                }
            }
        }
        Err(RefineFailure::NoConvergence)
    }
}

/// Refines the match `left_px` <-> `right_px` (see the module doc).
pub fn refine_match(
    rect: &Rectification,
    left_image: &GrayImage,
    right_image: &GrayImage,
    left_px: &Point2<f64>,
    right_px: &Point2<f64>,
    config: &RefineConfig,
) -> Result<Refined, RefineFailure> {
    let problem = Problem::new(rect, left_px, right_px)?;
    let mut buffers = Buffers::default();
    problem
        .refine(left_image, right_image, config, Start::Search, &mut buffers)
        .map(|(refined, _)| refined)
}

/// Refines as [`refine_match`], then again with a `(2 cross_half_window_px + 1)^2` patch, and
/// returns the first result with the second patch's disparity beside it. The second patch's own
/// integer search runs first: when its correlation peak is within a pixel of the first
/// solution, its refinement starts from that solution (shift, photometric gain and offset,
/// disparity gradient), where the two patches' optima coincide on one surface, and converges in
/// a few steps; when the peak is elsewhere (the larger patch straddles a depth edge and sees the
/// other surface) it starts from that peak, as [`refine_match`] would, and the disparities
/// differ. Both share one expansion of the rectification maps. The second refinement stops at
/// `cross_tolerance_px` (or `config`'s tolerance if larger): the caller compares the two
/// disparities with a threshold, and a tolerance a tenth of it cannot change that comparison
/// by more than the tenth.
#[allow(clippy::too_many_arguments)]
pub fn refine_match_cross_checked(
    rect: &Rectification,
    left_image: &GrayImage,
    right_image: &GrayImage,
    left_px: &Point2<f64>,
    right_px: &Point2<f64>,
    config: &RefineConfig,
    cross_half_window_px: usize,
    cross_tolerance_px: f64,
) -> Result<(Refined, f64), RefineFailure> {
    let problem = Problem::new(rect, left_px, right_px)?;
    let mut buffers = Buffers::default();
    let (refined, solution) =
        problem.refine(left_image, right_image, config, Start::Search, &mut buffers)?;
    let other = RefineConfig {
        half_window_px: cross_half_window_px,
        min_shift_tolerance_px: config.min_shift_tolerance_px.max(cross_tolerance_px),
        ..*config
    };
    let (second, _) = problem.refine(
        left_image,
        right_image,
        &other,
        Start::Near(solution),
        &mut buffers,
    )?;
    Ok((refined, second.disparity_px))
}

/// Where a refinement starts.
#[derive(Debug, Clone, Copy)]
enum Start {
    /// The integer search's peak.
    Search,
    /// This solution, when the integer search's peak is within a pixel of it; else the peak.
    Near(Solution),
}

/// One match's rectified coordinates and the local maps around them.
struct Problem<'a> {
    sampler: Sampler<'a>,
    left_px: Point2<f64>,
    /// Left point along and across the rectified line, and the right keypoint along it.
    al: f64,
    cl: f64,
    ar: f64,
}

impl<'a> Problem<'a> {
    fn new(
        rect: &'a Rectification,
        left_px: &Point2<f64>,
        right_px: &Point2<f64>,
    ) -> Result<Self, RefineFailure> {
        let mut sampler = Sampler {
            rect,
            vertical: rect.vertical,
            local: [None, None],
        };
        let split = |p: Point2<f64>| {
            if rect.vertical {
                (p.y, p.x)
            } else {
                (p.x, p.y)
            }
        };
        let (al, cl) = split(
            rect.rectify_pixel(Side::Left, left_px)
                .ok_or(RefineFailure::OutsideImage)?,
        );
        let (ar, _) = split(
            rect.rectify_pixel(Side::Right, right_px)
                .ok_or(RefineFailure::OutsideImage)?,
        );
        sampler.local = [
            LocalMap::new(rect, Side::Left, sampler.rect_point(al, cl)),
            LocalMap::new(rect, Side::Right, sampler.rect_point(ar, cl)),
        ];
        Ok(Self {
            sampler,
            left_px: *left_px,
            al,
            cl,
            ar,
        })
    }

    /// The refinement with `config`'s patch, from `start`.
    fn refine(
        &self,
        left_image: &GrayImage,
        right_image: &GrayImage,
        config: &RefineConfig,
        start: Start,
        buffers: &mut Buffers,
    ) -> Result<(Refined, Solution), RefineFailure> {
        let Self {
            sampler,
            al,
            cl,
            ar,
            ..
        } = self;
        let (al, cl, ar) = (*al, *cl, *ar);
        let h = config.half_window_px as i64;
        let mut left_patch = Vec::new();
        sampler
            .patch(left_image, Side::Left, al, cl, h, &mut left_patch)
            .ok_or(RefineFailure::OutsideImage)?;
        let problem = PatchFit {
            sampler,
            right_image,
            left_patch: &left_patch,
            ar,
            cl,
            h,
            config,
        };
        let delta0 = integer_search(
            sampler,
            right_image,
            &left_patch,
            ar,
            cl,
            h,
            config,
            buffers,
        )?;
        let solution = match start {
            Start::Near(near) if (near.delta - delta0).abs() <= 1.0 => {
                problem.solve(near, config.disparity_gradient, buffers)?
            }
            _ => problem.solve(
                Solution {
                    delta: delta0,
                    a: 1.0,
                    b: 0.0,
                    gradient: [0.0; 2],
                    gradient_energy: 0.0,
                },
                config.disparity_gradient,
                buffers,
            )?,
        };
        let right_patch = &buffers.current;
        let Solution {
            delta,
            a,
            b,
            gradient_energy,
            ..
        } = solution;
        let score = zncc(&left_patch, right_patch).ok_or(RefineFailure::Textureless)?;
        if score < config.min_zncc {
            return Err(RefineFailure::LowCorrelation);
        }
        let n = left_patch.len() as f64;
        let residual = (left_patch
            .iter()
            .zip(right_patch)
            .map(|(l, r)| (*l as f64 - (a * *r as f64 + b)).powi(2))
            .sum::<f64>()
            / n)
            .sqrt();
        let sigma_i = residual.max(config.noise_floor_grey / 255.0);
        let disparity_sigma_px = if gradient_energy > 0.0 {
            sigma_i / gradient_energy.sqrt()
        } else {
            f64::INFINITY
        };
        if disparity_sigma_px > config.max_disparity_sigma_px {
            return Err(RefineFailure::Aperture);
        }
        let right_rect = sampler.rect_point(ar + delta, cl);
        let right_refined = sampler
            .rect
            .source_pixel(Side::Right, &right_rect)
            .ok_or(RefineFailure::OutsideImage)?;
        let refined = Refined {
            left_px: self.left_px,
            right_px: right_refined,
            disparity_px: al - (ar + delta),
            shift_px: delta,
            zncc: score,
            residual_grey: (residual * 255.0) as f32,
            disparity_sigma_px,
        };
        Ok((refined, solution))
    }
}

/// The integer search along the line and a parabola through the ZNCC peak: the first shift.
/// Compiled for AVX-512 and AVX2 as well as the baseline and chosen at run time (the same
/// arithmetic, so the same shift, on each).
#[allow(clippy::too_many_arguments)]
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512bw+avx512vl+avx2+fma",
    "x86_64+avx2+fma",
))]
fn integer_search(
    sampler: &Sampler,
    right_image: &GrayImage,
    left_patch: &[f32],
    ar: f64,
    cl: f64,
    h: i64,
    config: &RefineConfig,
    buffers: &mut Buffers,
) -> Result<f64, RefineFailure> {
    // The patches at consecutive shifts share all but one column: the right image is sampled
    // once over the whole range (`2 h + 1 + 2 search` columns) and each patch read from it.
    let search = i64::from(config.search_px.max(0));
    let side = 2 * h + 1;
    let columns = side + 2 * search;
    // Each sample, and whether it could be taken (inside the map's domain and the image); a
    // patch with any sample missing has no score.
    let Buffers {
        strip,
        taken,
        window: right_patch,
        scores,
        ..
    } = buffers;
    strip.clear();
    taken.clear();
    sampler.sample_grid(right_image, Side::Right, ar, cl, [h + search, h], |value| {
        strip.push(value.unwrap_or(0.0));
        taken.push(value.is_some());
    });
    scores.clear();
    let left_mean = mean(left_patch);
    for k in -search..=search {
        right_patch.clear();
        let first = (k + search) as usize;
        let mut whole = true;
        for row in 0..side as usize {
            let start = row * columns as usize + first;
            let window = start..start + side as usize;
            whole &= taken[window.clone()].iter().all(|t| *t);
            right_patch.extend_from_slice(&strip[window]);
        }
        scores.push(if whole {
            zncc_with_mean(left_patch, left_mean, right_patch, MIN_STD_GREY)
        } else {
            None
        });
    }
    if scores.iter().all(Option::is_none) {
        return Err(if scores.is_empty() {
            RefineFailure::OutsideImage
        } else {
            RefineFailure::Textureless
        });
    }
    let (best_k, best) = scores
        .iter()
        .enumerate()
        .filter_map(|(k, s)| s.map(|s| (k, s)))
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .ok_or(RefineFailure::Textureless)?;
    if best_k == 0 || best_k + 1 == scores.len() {
        return Err(RefineFailure::PeakAtEdge);
    }
    let (Some(sm), Some(sp)) = (scores[best_k - 1], scores[best_k + 1]) else {
        return Err(RefineFailure::PeakAtEdge);
    };
    let curvature = sm - 2.0 * best + sp;
    let parabola = if curvature < 0.0 {
        0.5 * (sm - sp) / curvature
    } else {
        0.0
    };
    Ok((best_k as i32 - config.search_px) as f64 + parabola.clamp(-0.5, 0.5) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A parallel rig (rectification is the identity) and a pair of a textured plane slanted
    /// along the baseline (frequencies up to 0.45 of Nyquist in the right image): the disparity grows by
    /// 0.1 px per right pixel. Returns the images and the right point of each left point.
    fn slanted_pair() -> (
        crate::geometry::StereoRig,
        GrayImage,
        GrayImage,
        impl Fn(f64) -> f64,
    ) {
        use crate::geometry::{Distortion, ImageSize, PinholeCamera, StereoRig};
        let (w, h) = (200usize, 100usize);
        let cam = PinholeCamera::new(
            500.0,
            500.0,
            99.5,
            49.5,
            Distortion::NONE,
            ImageSize::new(w as u32, h as u32),
        )
        .unwrap();
        let rig =
            StereoRig::new(cam, cam, nalgebra::Isometry3::translation(-0.1, 0.0, 0.0)).unwrap();
        let texture = |x: f64, y: f64| {
            (0.5 + 0.2 * (1.3 * x + 0.3 * y).sin()
                + 0.15 * (1.1 * y - 0.6 * x + 1.0).sin()
                + 0.1 * (0.9 * x + 0.8 * y).sin()) as f32
        };
        // d(xr) = 12.3 + 0.1 xr: the left point xl = xr + d(xr) = 1.1 xr + 12.3.
        let disparity = |xr: f64| 12.3 + 0.1 * xr;
        let image = |f: &dyn Fn(f64, f64) -> f32| GrayImage {
            width: w,
            height: h,
            data: (0..w * h)
                .map(|k| f((k % w) as f64, (k / w) as f64))
                .collect(),
        };
        let left = image(&texture);
        let right = image(&|x, y| texture(x + disparity(x), y));
        (rig, left, right, move |xl: f64| (xl - 12.3) / 1.1)
    }

    /// The sub-pixel refinement converges on a slanted texture and recovers the shift. With the
    /// image gradient taken by central differences (which flatten the slope of fine texture)
    /// and undamped Gauss-Newton steps, 44 of these 66 matches oscillated past the iteration
    /// cap and were refused.
    #[test]
    fn the_refinement_converges_on_a_slanted_texture() {
        let (rig, left, right, right_x) = slanted_pair();
        let rect = Rectification::new(&rig).unwrap();
        let config = RefineConfig::default();
        let (mut count, mut worst) = (0, 0.0f64);
        for yl in (30..=70).step_by(8) {
            for xl in (60..=140).step_by(8) {
                let (xl, yl) = (xl as f64, yl as f64);
                let xr = right_x(xl);
                let lp = Point2::new(xl, yl);
                // The keypoint: the nearest pixel, as a detector might give it.
                let rp = Point2::new(xr.round(), yl);
                let (refined, second) =
                    refine_match_cross_checked(&rect, &left, &right, &lp, &rp, &config, 6, 0.03)
                        .unwrap_or_else(|e| panic!("({xl}, {yl}): {e}"));
                let error = (refined.right_px.x - xr).abs();
                worst = worst.max(error);
                // Noise-free: what is left is bilinear interpolation's own bias (pixel
                // locking), up to about 0.025 px at these frequencies.
                assert!(
                    error < 0.03,
                    "({xl}, {yl}): right x {} for {xr}",
                    refined.right_px.x
                );
                assert!(
                    (second - refined.disparity_px).abs() < 0.05,
                    "({xl}, {yl}): the windows give {} and {second}",
                    refined.disparity_px
                );
                count += 1;
            }
        }
        assert_eq!(count, 66, "worst error {worst}");
    }

    #[test]
    fn the_local_maps_derivative_along_the_line_matches_the_exact_map() {
        let rig = crate::geometry::test_rigs::imperfect_converging_rig(0.002);
        let rect = Rectification::new(&rig).unwrap();
        for side in [Side::Left, Side::Right] {
            let centre = Point2::new(640.0, 360.0);
            let map = LocalMap::new(&rect, side, centre).unwrap();
            for vertical in [false, true] {
                for (dx, dy) in [(0.0, 0.0), (6.5, -3.0), (-8.0, 7.25)] {
                    let p = Point2::new(centre.x + dx, centre.y + dy);
                    let (_, d) = map.eval_with_derivative(&p, vertical);
                    let e = 1e-3;
                    let step = if vertical {
                        nalgebra::Vector2::new(0.0, e)
                    } else {
                        nalgebra::Vector2::new(e, 0.0)
                    };
                    let plus = rect.source_pixel(side, &(p + step)).unwrap();
                    let minus = rect.source_pixel(side, &(p - step)).unwrap();
                    let exact = (plus - minus) / (2.0 * e);
                    let err = (nalgebra::Vector2::new(d[0], d[1]) - exact).norm();
                    assert!(
                        err < 1e-4,
                        "{side:?} vertical {vertical} at ({dx}, {dy}): {err}"
                    );
                }
            }
        }
    }

    #[test]
    fn the_local_map_matches_the_exact_map_over_a_patch() {
        let rig = crate::geometry::test_rigs::imperfect_converging_rig(0.002);
        let rect = Rectification::new(&rig).unwrap();
        for side in [Side::Left, Side::Right] {
            for centre in [
                Point2::new(100.0, 80.0),
                Point2::new(640.0, 360.0),
                Point2::new(1180.0, 650.0),
            ] {
                let map = LocalMap::new(&rect, side, centre).unwrap();
                for dx in -10..=10 {
                    for dy in -10..=10 {
                        let p = Point2::new(centre.x + dx as f64, centre.y + dy as f64);
                        let exact = rect.source_pixel(side, &p).unwrap();
                        let d = (map.eval(&p) - exact).norm();
                        assert!(d < 1e-3, "{side:?} {centre} + ({dx}, {dy}): {d} px");
                    }
                }
            }
        }
    }
}
