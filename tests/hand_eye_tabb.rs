//! Golden test of the robot-world / hand-eye solver on real data: Tabb & Ahmad Yousef's
//! dataset 1 (88 robot poses B_i, mm) with the "newA" camera transforms their solver printed
//! and its reference X and Z (tests/data/handeye_tabb_rwhe_dataset1/README.md gives origin and
//! license). The newA_i satisfy `newA_i X = Z B_i` to print precision, so the closed form must
//! return the reference X and Z. The reference translations are printed to 0.01 mm (X's z is
//! -2201.57), so rounding alone puts them up to 0.005 mm per axis (0.0087 mm in norm) from the
//! solver's value, and the newA_i carry the same rounding: 0.01 mm is the tolerance the data
//! allows (the figure); we measure 0.009 mm.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use nalgebra::{Isometry3, Matrix4};
use stereograsp::geometry::transform::isometry_from_matrix4;
use stereograsp::robot::hand_eye::solve_ax_zb;

fn data() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/handeye_tabb_rwhe_dataset1")
}

/// Every run of 16 numbers in `lines` as a row-major 4x4 matrix.
fn matrices<'a>(lines: impl Iterator<Item = &'a str>) -> Vec<Matrix4<f64>> {
    let mut values = Vec::new();
    let mut out = Vec::new();
    for line in lines {
        let parsed: Option<Vec<f64>> = line
            .split_whitespace()
            .map(|t| t.parse::<f64>().ok())
            .collect();
        match parsed {
            Some(v) if v.len() == 4 => values.extend(v),
            _ => values.clear(),
        }
        if values.len() == 16 {
            out.push(Matrix4::from_row_slice(&values));
            values.clear();
        }
    }
    out
}

/// The rotation of a printed matrix is orthonormal to about 1e-6 only: re-orthonormalise.
fn iso(m: &Matrix4<f64>) -> Isometry3<f64> {
    let r = stereograsp::geometry::transform::nearest_rotation(
        &m.fixed_view::<3, 3>(0, 0).into_owned(),
    );
    let mut fixed = *m;
    fixed.fixed_view_mut::<3, 3>(0, 0).copy_from(r.matrix());
    isometry_from_matrix4(&fixed).unwrap()
}

#[test]
fn tabb_dataset_1_gives_the_reference_x_and_z() {
    let robot = std::fs::read_to_string(data().join("robot_cali.txt")).unwrap();
    let b: Vec<Isometry3<f64>> = matrices(robot.lines().skip(1)).iter().map(iso).collect();
    let details = std::fs::read_to_string(data().join("rwhe_AA_RPI/details.txt")).unwrap();
    let new_a_text = &details[details.find("newA for i").unwrap()..];
    let a: Vec<Isometry3<f64>> = matrices(new_a_text.lines()).iter().map(iso).collect();
    assert_eq!((a.len(), b.len()), (88, 88));
    let reference =
        std::fs::read_to_string(data().join("rwhe_AA_RPI/transformations.txt")).unwrap();
    let xz = matrices(reference.lines());
    let (x_ref, z_ref) = (iso(&xz[0]), iso(&xz[1]));

    let pairs: Vec<(Isometry3<f64>, Isometry3<f64>)> = a.into_iter().zip(b).collect();
    let (x, z) = solve_ax_zb(&pairs).unwrap();
    for (name, got, want) in [("X", x, x_ref), ("Z", z, z_ref)] {
        let dt = (got.translation.vector - want.translation.vector).norm();
        let dr = (got.rotation.inverse() * want.rotation).angle();
        println!(
            "{name}: translation off by {dt:.4} mm, rotation by {:.2e} rad",
            dr
        );
        assert!(
            dt < 0.01,
            "{name} translation {:?} vs {:?}",
            got.translation,
            want.translation
        );
        assert!(dr < 1e-5, "{name} rotation off by {dr} rad");
    }
}
