//! Forward kinematics of the vendored URDFs (robot/) against pybullet's poses
//! (tests/data/fk_reference_pybullet/, provenance in its README). pybullet sets each movable
//! joint independently (no mimic), which is what `link_poses_movable` does.
//!
//! Tolerance: pybullet keeps about float32 precision; its own cross-check against an independent
//! numpy FK agrees to 1.1e-7 m and 5e-7 in rotation-matrix entries. We allow 1e-6 m and 1e-6 in
//! each rotation-matrix entry (the tolerance), ten times pybullet's own round-off.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use stereograsp::robot::{urdf, RobotModel};

fn repo(p: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(p)
}

struct Row {
    config: usize,
    joints: Vec<(String, f64)>,
    link: String,
    position_m: Vector3<f64>,
    rotation: UnitQuaternion<f64>,
}

fn read_csv(name: &str) -> Vec<Row> {
    let text =
        std::fs::read_to_string(repo("tests/data/fk_reference_pybullet").join(name)).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let link_col = header.iter().position(|h| *h == "link").unwrap();
    let joint_names = &header[1..link_col];
    lines
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let num = |i: usize| f[i].parse::<f64>().unwrap();
            Row {
                config: f[0].parse().unwrap(),
                joints: joint_names
                    .iter()
                    .enumerate()
                    .map(|(k, n)| (n.to_string(), num(1 + k)))
                    .collect(),
                link: f[link_col].to_string(),
                position_m: Vector3::new(num(link_col + 1), num(link_col + 2), num(link_col + 3)),
                rotation: UnitQuaternion::from_quaternion(Quaternion::new(
                    num(link_col + 7),
                    num(link_col + 4),
                    num(link_col + 5),
                    num(link_col + 6),
                )),
            }
        })
        .collect()
}

/// Checks every row; returns the number of rows checked.
fn check(model: &RobotModel, csv: &str) -> usize {
    let rows = read_csv(csv);
    assert!(rows.len() > 100, "{csv}: only {} rows", rows.len());
    let movable = model.movable_joint_names();
    let mut worst_p = 0.0f64;
    let mut worst_r = 0.0f64;
    for row in &rows {
        // the CSV's joint columns are exactly the movable joints; put them in our order
        assert_eq!(row.joints.len(), movable.len(), "{csv}: joint columns");
        let q: Vec<f64> = movable
            .iter()
            .map(|name| row.joints.iter().find(|(n, _)| n == name).unwrap().1)
            .collect();
        let poses = model.link_poses_movable(&q).unwrap();
        let link = model.link_index(&row.link).unwrap();
        let pose = poses.root_from_link[link];
        let dp = (pose.translation.vector - row.position_m).norm();
        let dr = (pose.rotation.to_rotation_matrix().into_inner()
            - row.rotation.to_rotation_matrix().into_inner())
        .abs()
        .max();
        worst_p = worst_p.max(dp);
        worst_r = worst_r.max(dr);
        assert!(
            dp <= 1e-6 && dr <= 1e-6,
            "{csv}: config {} link {}: position error {dp:.3e} m, rotation-matrix error {dr:.3e}",
            row.config,
            row.link
        );
    }
    eprintln!(
        "{csv}: {} rows, worst {worst_p:.2e} m, {worst_r:.2e}",
        rows.len()
    );
    rows.len()
}

#[test]
fn ur5e_matches_pybullet() {
    let model = urdf::read(&repo("robot/ur5e/ur5e.urdf")).unwrap();
    assert_eq!(model.movable_joint_names().len(), 6);
    assert_eq!(check(&model, "ur5e_fk.csv"), 210);
}

#[test]
fn ur5_matches_pybullet() {
    let model = urdf::read(&repo("robot/ur5/ur5_robot.urdf")).unwrap();
    assert_eq!(check(&model, "ur5_robot_fk.csv"), 210);
}

#[test]
fn panda_matches_pybullet_without_mimic() {
    let model = urdf::read(&repo("robot/franka_panda/panda_pybullet.urdf")).unwrap();
    assert_eq!(model.movable_joint_names().len(), 9);
    assert_eq!(model.actuated_joint_names().len(), 8);
    assert_eq!(check(&model, "panda_pybullet_fk.csv"), 252);
}
