//! `stereograsp features`: SURF-style keypoints inside regions of interest, stereo matches
//! (epipolar-constrained or brute force) refined to sub-pixel, as JSON, and an overlay image.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, ValueEnum};
use image::{Rgb, RgbImage};
use imageproc::drawing::{draw_hollow_circle_mut, draw_hollow_rect_mut, draw_line_segment_mut};
use imageproc::rect::Rect;

use stereograsp::geometry::epipolar::epipolar_line_in_right;
use stereograsp::geometry::StereoRig;
use stereograsp::io::calib::{read_rig, ReadOptions};
use stereograsp::perception::features::pipeline::{
    stereo_features, MatcherKind, StereoFeatureConfig, StereoFeatures,
};
use stereograsp::perception::features::{PixelRect, SurfConfig};
use stereograsp::perception::image::{load_dynamic, GrayImage};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MatcherArg {
    /// Only right keypoints near the left keypoint's epipolar line, in the disparity range, with
    /// the same Laplacian sign.
    Epipolar,
    /// Every left descriptor against every right one (the baseline).
    Brute,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PresetArg {
    /// U-SURF, 64-d, 3 octaves, step 1: rectified or near-parallel stereo.
    Stereo,
    /// Rotation-invariant SURF, 4 octaves, Bay et al.'s box filters.
    Oriented,
    /// Rotation-invariant SURF whose detector takes Gaussian second derivatives: keypoints that
    /// repeat under rotation (91 % against 51 % at 30 degrees), up to a third slower.
    RotationInvariant,
    /// U-SURF with a first-octave sample step of 2.
    Fast,
}

#[derive(Debug, Args)]
pub struct FeaturesArgs {
    /// Left image (PNG or JPEG, grey or colour, 8 or 16 bit).
    #[arg(long)]
    pub left: PathBuf,
    /// Right image.
    #[arg(long)]
    pub right: PathBuf,
    /// The rig calibration, any format the project reads (two files for a ROS pair).
    #[arg(long, required = true, num_args = 1..=2, value_name = "FILE")]
    pub calib: Vec<PathBuf>,
    /// A region of interest in the left image, x,y,w,h in pixels (x, y of its top-left pixel).
    /// Repeat for several; none means the whole image. Regions partly outside are clipped.
    #[arg(long, value_parser = parse_roi, value_name = "X,Y,W,H")]
    pub roi: Vec<PixelRect>,
    /// Regions of interest in the right image (default: where each left region can appear, from
    /// the epipolar geometry and the depth range).
    #[arg(long, value_parser = parse_roi, value_name = "X,Y,W,H")]
    pub roi_right: Vec<PixelRect>,
    #[arg(long, value_enum, default_value = "epipolar")]
    pub matcher: MatcherArg,
    #[arg(long, value_enum, default_value = "stereo")]
    pub preset: PresetArg,
    /// Hessian threshold (grey levels 0-255, Bay et al.'s normalisation), overriding the preset.
    #[arg(long)]
    pub threshold: Option<f32>,
    /// Scene depth range in metres (sets the disparity range).
    #[arg(long, default_value_t = 0.15)]
    pub min_depth_m: f64,
    #[arg(long, default_value_t = 10.0)]
    pub max_depth_m: f64,
    /// Image size WxH for calibration files that do not record it.
    #[arg(long, value_name = "WxH", value_parser = parse_size)]
    pub image_size: Option<stereograsp::geometry::ImageSize>,
    /// Where to write keypoints and matches (JSON).
    #[arg(long)]
    pub json: PathBuf,
    /// Where to write an overlay image (PNG): the two images side by side, regions, keypoints,
    /// matches and a few epipolar lines.
    #[arg(long)]
    pub overlay: Option<PathBuf>,
}

fn parse_size(s: &str) -> Result<stereograsp::geometry::ImageSize, String> {
    let [w, h] = super::parse_size(s)?;
    Ok(stereograsp::geometry::ImageSize::new(w, h))
}

fn parse_roi(s: &str) -> Result<PixelRect, String> {
    let v: Vec<i64> = s
        .split(',')
        .map(|p| {
            p.trim()
                .parse::<i64>()
                .map_err(|e| format!("`{p}` in `{s}`: {e}"))
        })
        .collect::<Result<_, _>>()?;
    match v[..] {
        [x, y, w, h] if w > 0 && h > 0 => Ok(PixelRect::new(x, y, w, h)),
        [_, _, _, _] => Err(format!("`{s}`: width and height must be positive")),
        _ => Err(format!("`{s}`: expected x,y,w,h")),
    }
}

pub fn run(args: FeaturesArgs) -> anyhow::Result<()> {
    if !(args.min_depth_m > 0.0 && args.max_depth_m > args.min_depth_m) {
        anyhow::bail!(
            "--min-depth-m and --max-depth-m must satisfy 0 < min < max, found {} and {}",
            args.min_depth_m,
            args.max_depth_m
        );
    }
    let rig = read_rig(
        &args.calib,
        &ReadOptions {
            image_size: args.image_size,
        },
    )?;
    let left_dyn = load_dynamic(&args.left)?;
    let right_dyn = load_dynamic(&args.right)?;
    let left = GrayImage::from_dynamic(&left_dyn);
    let right = GrayImage::from_dynamic(&right_dyn);
    for (path, img) in [(&args.left, &left), (&args.right, &right)] {
        if img.size() != rig.image_size() {
            anyhow::bail!(
                "{}: image is {}, but the calibration {} is for {} images",
                path.display(),
                img.size(),
                args.calib[0].display(),
                rig.image_size()
            );
        }
    }
    let mut surf = match args.preset {
        PresetArg::Stereo => SurfConfig::stereo(),
        PresetArg::Oriented => SurfConfig::oriented(),
        PresetArg::RotationInvariant => SurfConfig::rotation_invariant(),
        PresetArg::Fast => SurfConfig::fast(),
    };
    if let Some(t) = args.threshold {
        if !(t >= 0.0) {
            anyhow::bail!("--threshold must be >= 0, found {t}");
        }
        surf.hessian_threshold = t;
    }
    let config = StereoFeatureConfig {
        surf,
        matcher: match args.matcher {
            MatcherArg::Epipolar => MatcherKind::Epipolar,
            MatcherArg::Brute => MatcherKind::BruteForce,
        },
        min_depth_m: args.min_depth_m,
        max_depth_m: args.max_depth_m,
        ..Default::default()
    };
    let result = stereo_features(&left, &right, &rig, &args.roi, &args.roi_right, &config)
        .context("rectifying the rig for epipolar matching")?;
    super::write_file(&args.json, &serde_json::to_string_pretty(&result)?)?;
    println!(
        "{} + {} keypoints, {} descriptor matches, {} refined matches ({:?}); detect {:.1} ms, match {:.1} ms, refine {:.1} ms",
        result.keypoints_left.len(),
        result.keypoints_right.len(),
        result.descriptor_matches.len(),
        result.matches.len(),
        result.matcher,
        result.detect_ms,
        result.match_ms,
        result.refine_ms
    );
    for (reason, n) in &result.refinement_rejected {
        println!("  refinement refused {n}: {reason}");
    }
    println!("wrote {}", args.json.display());
    if let Some(path) = &args.overlay {
        let overlay = draw_overlay(&left_dyn.to_rgb8(), &right_dyn.to_rgb8(), &rig, &result);
        super::create_parent(path)?;
        overlay
            .save(path)
            .with_context(|| format!("writing {}", path.display()))?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

/// The two images side by side with regions (blue), keypoints (grey), matches (green lines from
/// left to right) and, for up to eight matches, the left point's epipolar line in the right image
/// (yellow).
fn draw_overlay(
    left: &RgbImage,
    right: &RgbImage,
    rig: &StereoRig,
    result: &StereoFeatures,
) -> RgbImage {
    let (w, h) = (left.width(), left.height());
    let mut out = RgbImage::new(w * 2, h.max(right.height()));
    image::imageops::overlay(&mut out, left, 0, 0);
    image::imageops::overlay(&mut out, right, w as i64, 0);
    let blue = Rgb([40u8, 120, 255]);
    let grey = Rgb([200u8, 200, 200]);
    let green = Rgb([40u8, 230, 60]);
    let yellow = Rgb([255u8, 220, 0]);
    for (rois, dx) in [(&result.rois_left, 0i64), (&result.rois_right, w as i64)] {
        for r in rois {
            if r.width > 0 && r.height > 0 {
                draw_hollow_rect_mut(
                    &mut out,
                    Rect::at((r.x + dx) as i32, r.y as i32)
                        .of_size(r.width as u32, r.height as u32),
                    blue,
                );
            }
        }
    }
    for (kps, dx) in [
        (&result.keypoints_left, 0.0),
        (&result.keypoints_right, w as f64),
    ] {
        for k in kps {
            draw_hollow_circle_mut(
                &mut out,
                ((k.x_px + dx) as i32, k.y_px as i32),
                (2.0 * k.scale_px).max(2.0) as i32,
                grey,
            );
        }
    }
    for m in &result.matches {
        draw_line_segment_mut(
            &mut out,
            (m.left_px[0] as f32, m.left_px[1] as f32),
            ((m.right_px[0] + w as f64) as f32, m.right_px[1] as f32),
            green,
        );
    }
    let f = rig.fundamental();
    let step = (result.matches.len() / 8).max(1);
    for m in result.matches.iter().step_by(step).take(8) {
        let Some(ul) = rig
            .left
            .undistort_pixel(&nalgebra::Point2::new(m.left_px[0], m.left_px[1]))
        else {
            continue;
        };
        let Some(line) = epipolar_line_in_right(&f, &ul) else {
            continue;
        };
        // The line lives in undistorted pixels: draw it as a polyline through the distortion.
        let mut prev: Option<(f32, f32)> = None;
        for i in 0..=64 {
            let u = i as f64 * (w as f64 - 1.0) / 64.0;
            if line.y.abs() < 1e-12 {
                break;
            }
            let v = -(line.x * u + line.z) / line.y;
            let p = rig.right.distort_pixel(&nalgebra::Point2::new(u, v));
            let q = ((p.x + w as f64) as f32, p.y as f32);
            if let Some(a) = prev {
                if q.1 > -1e4 && q.1 < 1e4 {
                    draw_line_segment_mut(&mut out, a, q, yellow);
                }
            }
            prev = Some(q);
        }
        draw_hollow_circle_mut(
            &mut out,
            (m.left_px[0] as i32, m.left_px[1] as i32),
            6,
            yellow,
        );
    }
    out
}
