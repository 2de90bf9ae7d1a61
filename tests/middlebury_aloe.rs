//! Golden test on real data: the Middlebury 2006 "Aloe" pair with its ground-truth disparity, as
//! shipped in OpenCV's samples (provenance and license: tests/data/middlebury2006_aloe_opencv/README.md).
//!
//! What a user relies on: our image loader reads the JPEG pair and the 8-bit disparity PNG with
//! the right layout, so that `x_right = x_left - d` holds on this rectified pair. The photometric
//! check compares the mean absolute grey difference along the true disparity with the same
//! difference for a wrong model (d scaled by 0.5 or 1.5, or of the wrong sign). The README measured
//! 7.8 grey levels for the true model against 30-38 for the wrong ones; we require the true model
//! below 12 and every wrong one at least twice as large, a margin far outside JPEG noise.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use stereograsp::perception::image::{load_gray, load_stereo_pair, DisparityMap};

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/middlebury2006_aloe_opencv")
        .join(name)
}

fn mean_abs_difference_grey_levels(scale: f32) -> f64 {
    let (left, right) = load_stereo_pair(&data("aloeL.jpg"), &data("aloeR.jpg"), None).unwrap();
    let disparity = DisparityMap::from_png(&data("aloeGT.png"), 1.0).unwrap();
    let mut sum = 0.0;
    let mut n = 0usize;
    for y in 0..left.height {
        for x in 0..left.width {
            let Some(d) = disparity.get(x, y) else {
                continue;
            };
            let xr = x as f64 - (scale * d) as f64;
            let Some(r) = right.sample_bilinear(xr, y as f64) else {
                continue;
            };
            sum += ((left.data[y * left.width + x] - r).abs() * 255.0) as f64;
            n += 1;
        }
    }
    assert!(n > 1_000_000, "only {n} pixels compared");
    sum / n as f64
}

#[test]
fn aloe_pair_and_disparity_load_with_the_documented_layout() {
    let left = load_gray(&data("aloeL.jpg")).unwrap();
    assert_eq!((left.width, left.height), (1282, 1110));
    let disparity = DisparityMap::from_png(&data("aloeGT.png"), 1.0).unwrap();
    assert_eq!((disparity.width, disparity.height), (1282, 1110));
    let known = disparity.data.iter().filter(|d| d.is_finite()).count();
    let unknown_share = 1.0 - known as f64 / disparity.data.len() as f64;
    // README: 3.45 % unknown, range 0..211.
    assert!(
        (unknown_share - 0.0345).abs() < 0.001,
        "unknown share {unknown_share}"
    );
    let max = disparity
        .data
        .iter()
        .copied()
        .filter(|d| d.is_finite())
        .fold(0.0f32, f32::max);
    assert_eq!(max, 211.0);
}

#[test]
fn true_disparity_explains_the_right_image() {
    let truth = mean_abs_difference_grey_levels(1.0);
    assert!(truth < 12.0, "mean |L - R(x - d)| = {truth:.2} grey levels");
    for wrong in [0.5f32, 1.5, -1.0] {
        let e = mean_abs_difference_grey_levels(wrong);
        assert!(e > 2.0 * truth, "scale {wrong}: {e:.2} vs truth {truth:.2}");
    }
}
