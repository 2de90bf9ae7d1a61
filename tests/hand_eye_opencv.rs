//! Eye-in-hand calibration side by side with OpenCV's `calibrateHandEye` (feature `opencv`), all
//! five of its methods, on the same synthetic pose sets: the noise (1 mrad / 1 mm on the
//! robot poses, 2 mrad / 5 mm on the camera's target poses), 15 poses per set, 100 sets. Our
//! figure is the refined result of `robot::hand_eye::calibrate` (a closed-form start, then the
//! joint robust refinement); the comparison is the mean error of X over the sets.
#![cfg(feature = "opencv")]
#![allow(clippy::unwrap_used, clippy::expect_used)]

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};
use opencv::calib3d::HandEyeCalibrationMethod;
use opencv::core::{Mat, Vector};
use opencv::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use stereograsp::robot::hand_eye::{calibrate, HandEyeConfig, PosePair};

fn flange_from_camera() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(0.04, -0.06, 0.05),
        UnitQuaternion::from_euler_angles(0.05, -0.1, 1.57),
    )
}

fn perturb(rng: &mut ChaCha8Rng, rot_rad: f64, trans_m: f64) -> Isometry3<f64> {
    let (r, t) = (
        Normal::new(0.0, rot_rad).unwrap(),
        Normal::new(0.0, trans_m).unwrap(),
    );
    let mut draw = |d: &Normal<f64>| Vector3::new(d.sample(rng), d.sample(rng), d.sample(rng));
    let w = draw(&r);
    let v = draw(&t);
    Isometry3::from_parts(Translation3::from(v), UnitQuaternion::from_scaled_axis(w))
}

/// One pose set: the flange turned up to about 35 degrees about random axes around a posture
/// 0.5 m above the target, the camera's view of the target, the noise on both.
fn pose_set(seed: u64, n: usize) -> Vec<PosePair> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let base_from_target = Isometry3::translation(0.5, 0.1, 0.0);
    let x = flange_from_camera();
    (0..n)
        .map(|_| {
            let axis = Vector3::new(
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
            );
            let turn = UnitQuaternion::from_scaled_axis(axis.normalize() * rng.gen_range(0.2..0.6));
            // Looking down (flange z towards -z of the base), turned, at 0.45-0.55 m.
            let down = UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0);
            let base_from_flange = Isometry3::from_parts(
                Translation3::new(
                    0.5 + rng.gen_range(-0.1..0.1),
                    0.1 + rng.gen_range(-0.1..0.1),
                    rng.gen_range(0.45..0.55),
                ),
                turn * down,
            );
            let camera_from_target = x.inverse() * base_from_flange.inverse() * base_from_target;
            PosePair {
                robot: base_from_flange * perturb(&mut rng, 1e-3, 1e-3),
                camera_from_target: camera_from_target * perturb(&mut rng, 2e-3, 5e-3),
            }
        })
        .collect()
}

fn mat3(m: &Matrix3<f64>) -> Mat {
    let rows: Vec<Vec<f64>> = (0..3)
        .map(|r| (0..3).map(|c| m[(r, c)]).collect())
        .collect();
    Mat::from_slice_2d(&rows).unwrap()
}

fn vec3(v: &Vector3<f64>) -> Mat {
    Mat::from_slice_2d(&[[v.x], [v.y], [v.z]]).unwrap()
}

fn opencv_hand_eye(pairs: &[PosePair], method: HandEyeCalibrationMethod) -> Isometry3<f64> {
    let mut r_g2b = Vector::<Mat>::new();
    let mut t_g2b = Vector::<Mat>::new();
    let mut r_t2c = Vector::<Mat>::new();
    let mut t_t2c = Vector::<Mat>::new();
    for p in pairs {
        r_g2b.push(mat3(p.robot.rotation.to_rotation_matrix().matrix()));
        t_g2b.push(vec3(&p.robot.translation.vector));
        r_t2c.push(mat3(
            p.camera_from_target.rotation.to_rotation_matrix().matrix(),
        ));
        t_t2c.push(vec3(&p.camera_from_target.translation.vector));
    }
    let (mut r, mut t) = (Mat::default(), Mat::default());
    opencv::calib3d::calibrate_hand_eye(&r_g2b, &t_g2b, &r_t2c, &t_t2c, &mut r, &mut t, method)
        .unwrap();
    let m = Matrix3::from_fn(|i, j| *r.at_2d::<f64>(i as i32, j as i32).unwrap());
    let v = Vector3::from_fn(|i, _| *t.at_2d::<f64>(i as i32, 0).unwrap());
    Isometry3::from_parts(Translation3::from(v), UnitQuaternion::from_matrix(&m))
}

fn errors(x: &Isometry3<f64>) -> (f64, f64) {
    let truth = flange_from_camera();
    (
        (truth.inverse() * x).rotation.angle() * 1e3,
        (x.translation.vector - truth.translation.vector).norm() * 1e3,
    )
}

/// Picks the rotation (mrad) or the translation (mm) error.
type Pick = fn(&(f64, f64)) -> f64;

#[test]
fn refined_hand_eye_against_opencvs_five_methods() {
    let methods = [
        ("tsai", HandEyeCalibrationMethod::CALIB_HAND_EYE_TSAI),
        ("park", HandEyeCalibrationMethod::CALIB_HAND_EYE_PARK),
        ("horaud", HandEyeCalibrationMethod::CALIB_HAND_EYE_HORAUD),
        ("andreff", HandEyeCalibrationMethod::CALIB_HAND_EYE_ANDREFF),
        (
            "daniilidis",
            HandEyeCalibrationMethod::CALIB_HAND_EYE_DANIILIDIS,
        ),
    ];
    let sets = 100;
    let config = HandEyeConfig {
        rotation_sigma_rad: 2e-3,
        translation_sigma_m: 5e-3,
        leave_one_out: false,
        ..HandEyeConfig::default()
    };
    let mut opencv_sets: Vec<Vec<(f64, f64)>> = vec![Vec::new(); methods.len()];
    let mut ours_sets: Vec<(f64, f64)> = Vec::new();
    for seed in 0..sets {
        let pairs = pose_set(1000 + seed, 15);
        for (k, (_, m)) in methods.iter().enumerate() {
            opencv_sets[k].push(errors(&opencv_hand_eye(&pairs, *m)));
        }
        ours_sets.push(errors(&calibrate(&pairs, &config).unwrap().x));
    }
    let n = sets as f64;
    let mean = |v: &[(f64, f64)], pick: Pick| v.iter().map(pick).sum::<f64>() / n;
    let (rot, trans): (Pick, Pick) = (|e| e.0, |e| e.1);
    for ((name, _), e) in methods.iter().zip(&opencv_sets) {
        println!(
            "OpenCV {name:<10}: rotation {:.3} mrad, translation {:.3} mm",
            mean(e, rot),
            mean(e, trans)
        );
    }
    println!(
        "stereograsp refined: rotation {:.3} mrad, translation {:.3} mm",
        mean(&ours_sets, rot),
        mean(&ours_sets, trans)
    );
    // Against OpenCV's best method for each figure, paired over the same sets: the mean
    // difference and its standard error.
    for (what, pick) in [("rotation (mrad)", rot), ("translation (mm)", trans)] {
        let best = (0..methods.len())
            .min_by(|&a, &b| mean(&opencv_sets[a], pick).total_cmp(&mean(&opencv_sets[b], pick)))
            .unwrap();
        let d: Vec<f64> = ours_sets
            .iter()
            .zip(&opencv_sets[best])
            .map(|(o, c)| pick(o) - pick(c))
            .collect();
        let md = d.iter().sum::<f64>() / n;
        let se = (d.iter().map(|x| (x - md).powi(2)).sum::<f64>() / (n - 1.0) / n).sqrt();
        println!(
            "{what}: ours minus OpenCV {} = {md:.4} +- {se:.4} (standard error, {sets} sets)",
            methods[best].0
        );
        assert!(
            md < 0.0,
            "{what}: ours is worse than OpenCV's {} by {md:.4} on average",
            methods[best].0
        );
    }
}
