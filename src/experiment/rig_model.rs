//! The full rig model against the ideal parallel-rig closed form, as a table of 3D error against
//! depth.
//!
//! The seeds claim that modelling the rig with its real convergence and mounting errors, instead
//! of assuming an ideal parallel rig (`z = f b / d`), makes the position millimetres better. This
//! experiment measures it: points are drawn at known depths in the left camera's field of view,
//! projected exactly through both (distorted, non-parallel) cameras, disturbed with Gaussian pixel
//! noise, and triangulated by
//! * `optimal`, `dlt`, `midpoint`: the full rig model ([`crate::geometry::triangulate`]);
//! * `parallel_raw`: the closed form on the raw pixels with the left camera's `fx, cx, cy` and the
//!   rig's baseline, which is what assuming an ideal rig amounts to;
//! * `parallel_rectified`: the closed form on Bouguet-rectified pixels, rotated back into the left
//!   frame; exact in theory, so it shows the closed form itself is not at fault once the rig model
//!   is used to rectify.
//!
//! Every row reports the RMS, mean, 95th percentile and maximum 3D error in millimetres and how
//! many points each method rejected, plus, for `optimal`, the RMS predicted by the propagated
//! covariance, so the covariance can be checked against the measured scatter.

use nalgebra::{Isometry3, Point2, Point3, Translation3, Vector2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::Serialize;

use crate::geometry::rectify::{Rectification, RectifyError, Side};
use crate::geometry::transform::rotation_from_rpy;
use crate::geometry::triangulate::triangulate_parallel_closed_form;
use crate::geometry::{
    triangulate_in_left, CameraError, Distortion, DistortionError, ImageSize, Method,
    PinholeCamera, RigError, StereoRig, TriangulationConfig,
};

/// Settings of the experiment.
#[derive(Debug, Clone, PartialEq)]
pub struct RigModelConfig {
    /// Depths along the left optical axis at which points are drawn, in metres.
    pub depths_m: Vec<f64>,
    /// Points drawn per depth.
    pub points_per_depth: usize,
    /// Standard deviation of the Gaussian noise added to each pixel coordinate, in pixels.
    pub pixel_sigma_px: f64,
    /// Points are drawn over this central share of the left image's width and height.
    pub field_fraction: f64,
    pub seed: u64,
}

impl Default for RigModelConfig {
    fn default() -> Self {
        Self {
            depths_m: vec![0.3, 0.4, 0.5, 0.6, 0.8, 1.0, 1.25, 1.5, 2.0],
            points_per_depth: 500,
            pixel_sigma_px: 0.3,
            field_fraction: 0.8,
            seed: 1,
        }
    }
}

/// One row of the table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RigModelRow {
    pub rig: String,
    pub method: String,
    pub depth_m: f64,
    pub points: usize,
    pub rejected: usize,
    pub rms_error_mm: f64,
    pub mean_error_mm: f64,
    pub p95_error_mm: f64,
    pub max_error_mm: f64,
    /// For `optimal` only: `sqrt(mean(trace(covariance)))`, the RMS 3D error the covariance
    /// predicts.
    pub predicted_rms_mm: Option<f64>,
}

/// The whole result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RigModelReport {
    pub experiment: &'static str,
    pub seed: u64,
    pub pixel_sigma_px: f64,
    pub points_per_depth: usize,
    pub rigs: Vec<RigSummary>,
    pub rows: Vec<RigModelRow>,
}

/// What rig a block of rows was measured on.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RigSummary {
    pub name: String,
    pub baseline_m: f64,
    pub convergence_deg: f64,
    pub description: String,
}

/// Why the experiment could not run.
#[derive(Debug, thiserror::Error)]
pub enum RigModelError {
    #[error("rectifying rig `{rig}`: {source}")]
    Rectify { rig: String, source: RectifyError },
    #[error("building the built-in rig: {0}")]
    Camera(#[from] CameraError),
    #[error("building the built-in rig: {0}")]
    Rig(#[from] RigError),
    #[error("building the built-in rig: {0}")]
    Distortion(#[from] DistortionError),
    #[error("no depths given")]
    NoDepths,
    #[error("pixel noise sigma must be finite and >= 0 px, found {0}")]
    BadSigma(f64),
}

/// The built-in rigs: a converging wrist rig with mounting errors, and a nominally parallel rig
/// with the small mounting errors any real build has.
pub fn builtin_rigs() -> Result<Vec<(String, String, StereoRig)>, RigModelError> {
    let size = ImageSize::new(1280, 720);
    let left = PinholeCamera::new(
        905.0,
        903.0,
        646.0,
        357.0,
        Distortion::from_opencv(&[-0.11, 0.04, 0.0006, -0.0004, 0.0])?,
        size,
    )?;
    let right = PinholeCamera::new(
        912.0,
        910.0,
        633.0,
        364.0,
        Distortion::from_opencv(&[-0.09, 0.03, -0.0005, 0.0003, 0.0])?,
        size,
    )?;
    // Converging: 12 cm baseline, 10 degrees of toe-in, 0.4 / 0.3 degree mounting errors about
    // the other axes, 3 mm and 2 mm offsets off the baseline.
    let converging = StereoRig::new(
        left,
        right,
        Isometry3::from_parts(
            Translation3::new(0.12, 0.003, -0.002),
            rotation_from_rpy(
                0.4f64.to_radians(),
                -10f64.to_radians(),
                0.3f64.to_radians(),
            ),
        )
        .inverse(),
    )?;
    // Nominally parallel: 6 cm baseline, 0.5 / 0.4 / 0.3 degree mounting errors, 1 mm offsets.
    let near_parallel = StereoRig::new(
        left,
        right,
        Isometry3::from_parts(
            Translation3::new(0.06, 0.001, 0.001),
            rotation_from_rpy(
                0.5f64.to_radians(),
                -0.4f64.to_radians(),
                0.3f64.to_radians(),
            ),
        )
        .inverse(),
    )?;
    Ok(vec![
        (
            "converging".to_string(),
            "1280x720, f ~ 905 px, baseline 0.12 m, 10 deg toe-in, 0.3-0.4 deg mounting errors, barrel distortion"
                .to_string(),
            converging,
        ),
        (
            "near_parallel".to_string(),
            "1280x720, f ~ 905 px, baseline 0.06 m, nominally parallel with 0.3-0.5 deg mounting errors, barrel distortion"
                .to_string(),
            near_parallel,
        ),
    ])
}

struct Errors {
    errors_mm: Vec<f64>,
    rejected: usize,
    predicted_var_m2: Vec<f64>,
}

impl Errors {
    fn new() -> Self {
        Self {
            errors_mm: Vec::new(),
            rejected: 0,
            predicted_var_m2: Vec::new(),
        }
    }

    fn push(&mut self, estimate: Option<Point3<f64>>, truth: &Point3<f64>) {
        match estimate {
            Some(p) => self.errors_mm.push((p - truth).norm() * 1e3),
            None => self.rejected += 1,
        }
    }

    fn row(mut self, rig: &str, method: &str, depth_m: f64, points: usize) -> RigModelRow {
        self.errors_mm.sort_by(f64::total_cmp);
        let n = self.errors_mm.len();
        let stat = |f: &dyn Fn(&[f64]) -> f64| if n == 0 { f64::NAN } else { f(&self.errors_mm) };
        let rms = stat(&|e| (e.iter().map(|x| x * x).sum::<f64>() / e.len() as f64).sqrt());
        let mean = stat(&|e| e.iter().sum::<f64>() / e.len() as f64);
        let p95 = stat(&|e| e[((e.len() as f64 * 0.95).ceil() as usize).clamp(1, e.len()) - 1]);
        let max = stat(&|e| e[e.len() - 1]);
        let predicted_rms_mm = (!self.predicted_var_m2.is_empty()).then(|| {
            (self.predicted_var_m2.iter().sum::<f64>() / self.predicted_var_m2.len() as f64).sqrt()
                * 1e3
        });
        RigModelRow {
            rig: rig.to_string(),
            method: method.to_string(),
            depth_m,
            points,
            rejected: self.rejected,
            rms_error_mm: rms,
            mean_error_mm: mean,
            p95_error_mm: p95,
            max_error_mm: max,
            predicted_rms_mm,
        }
    }
}

/// Runs the experiment on the given rigs (`(name, description, rig)`).
pub fn run(
    config: &RigModelConfig,
    rigs: &[(String, String, StereoRig)],
) -> Result<RigModelReport, RigModelError> {
    if config.depths_m.is_empty() {
        return Err(RigModelError::NoDepths);
    }
    let mut rows = Vec::new();
    let mut summaries = Vec::new();
    let noise = Normal::new(0.0, config.pixel_sigma_px)
        .map_err(|_| RigModelError::BadSigma(config.pixel_sigma_px))?;
    let tri_config = TriangulationConfig {
        pixel_sigma_px: config.pixel_sigma_px.max(1e-6),
        ..TriangulationConfig::default()
    };
    for (name, description, rig) in rigs {
        summaries.push(RigSummary {
            name: name.clone(),
            baseline_m: rig.baseline_m(),
            convergence_deg: rig.convergence_deg(),
            description: description.clone(),
        });
        let rect = Rectification::new(rig).map_err(|source| RigModelError::Rectify {
            rig: name.clone(),
            source,
        })?;
        let rect_cam = *rect.camera();
        let rect_baseline = rect.rectified.baseline_m();
        let size = rig.image_size();
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        for &depth_m in &config.depths_m {
            let mut optimal = Errors::new();
            let mut dlt = Errors::new();
            let mut midpoint = Errors::new();
            let mut parallel_raw = Errors::new();
            let mut parallel_rect = Errors::new();
            let mut drawn = 0;
            let mut attempts = 0;
            while drawn < config.points_per_depth && attempts < 100 * config.points_per_depth {
                attempts += 1;
                let half = 0.5 * config.field_fraction;
                let u = (rng.gen_range(0.5 - half..0.5 + half)) * size.width_px as f64;
                let v = (rng.gen_range(0.5 - half..0.5 + half)) * size.height_px as f64;
                let Some(xn) = rig.left.normalized_from_pixel(&Point2::new(u, v)) else {
                    continue;
                };
                let truth = Point3::new(xn.x * depth_m, xn.y * depth_m, depth_m);
                let (Some(ul), Some(ur)) = (
                    rig.left.project(&truth),
                    rig.right.project(&(rig.right_from_left * truth)),
                ) else {
                    continue;
                };
                if !size.contains(&ur) {
                    continue;
                }
                drawn += 1;
                let ul = ul + Vector2::new(noise.sample(&mut rng), noise.sample(&mut rng));
                let ur = ur + Vector2::new(noise.sample(&mut rng), noise.sample(&mut rng));
                match triangulate_in_left(rig, &ul, &ur, Method::Optimal, &tri_config) {
                    Ok(t) => {
                        optimal.push(Some(t.p_in_left), &truth);
                        optimal.predicted_var_m2.push(t.covariance_m2.trace());
                    }
                    Err(_) => optimal.push(None, &truth),
                }
                for (errors, method) in [(&mut dlt, Method::Dlt), (&mut midpoint, Method::Midpoint)]
                {
                    errors.push(
                        triangulate_in_left(rig, &ul, &ur, method, &tri_config)
                            .ok()
                            .map(|t| t.p_in_left),
                        &truth,
                    );
                }
                parallel_raw.push(
                    triangulate_parallel_closed_form(
                        rig.left.fx_px,
                        rig.baseline_m(),
                        &Point2::new(rig.left.cx_px, rig.left.cy_px),
                        &ul,
                        &ur,
                    ),
                    &truth,
                );
                let rectified = rect
                    .rectify_pixel(Side::Left, &ul)
                    .zip(rect.rectify_pixel(Side::Right, &ur))
                    .and_then(|(rl, rr)| {
                        triangulate_parallel_closed_form(
                            rect_cam.fx_px,
                            rect_baseline,
                            &Point2::new(rect_cam.cx_px, rect_cam.cy_px),
                            &rl,
                            &rr,
                        )
                    })
                    .map(|p_in_left_rect| rect.left_rect_from_left.inverse() * p_in_left_rect);
                parallel_rect.push(rectified, &truth);
            }
            rows.push(optimal.row(name, "optimal", depth_m, drawn));
            rows.push(dlt.row(name, "dlt", depth_m, drawn));
            rows.push(midpoint.row(name, "midpoint", depth_m, drawn));
            rows.push(parallel_raw.row(name, "parallel_raw", depth_m, drawn));
            rows.push(parallel_rect.row(name, "parallel_rectified", depth_m, drawn));
        }
    }
    Ok(RigModelReport {
        experiment: "rig_model",
        seed: config.seed,
        pixel_sigma_px: config.pixel_sigma_px,
        points_per_depth: config.points_per_depth,
        rigs: summaries,
        rows,
    })
}

/// Millimetres with three decimals, or `-` when every point was rejected.
fn mm(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.3}")
    } else {
        "-".to_string()
    }
}

/// The report as a Markdown table (one line per rig, depth and method).
pub fn markdown_table(report: &RigModelReport) -> String {
    let mut s = String::from(
        "| rig | depth (m) | method | points | rejected | RMS (mm) | mean (mm) | p95 (mm) | max (mm) | predicted RMS (mm) |\n|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in &report.rows {
        s.push_str(&format!(
            "| {} | {:.2} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            r.rig,
            r.depth_m,
            r.method,
            r.points,
            r.rejected,
            mm(r.rms_error_mm),
            mm(r.mean_error_mm),
            mm(r.p95_error_mm),
            mm(r.max_error_mm),
            r.predicted_rms_mm
                .map(|v| format!("{v:.3}"))
                .unwrap_or_else(|| "-".to_string()),
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_free_full_model_is_exact_and_parallel_raw_is_not() {
        // With no pixel noise the full model must recover every point (to numerical precision)
        // while the ideal-rig assumption is off by millimetres on a converging rig.
        let config = RigModelConfig {
            depths_m: vec![0.5],
            points_per_depth: 50,
            pixel_sigma_px: 0.0,
            ..Default::default()
        };
        let rigs = builtin_rigs().unwrap();
        let report = run(&config, &rigs[..1]).unwrap();
        let get = |m: &str| report.rows.iter().find(|r| r.method == m).unwrap();
        assert!(get("optimal").max_error_mm < 1e-6);
        assert!(get("parallel_rectified").max_error_mm < 1e-6);
        assert!(get("parallel_raw").rms_error_mm > 1.0);
        assert_eq!(get("optimal").points, 50);
    }
}
