//! `stereograsp fk` and `stereograsp ik`, run as a user would.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;
use std::process::{Command, Output};

use serde_json::Value;

fn repo(p: &str) -> String {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join(p)
        .display()
        .to_string()
}

fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_stereograsp"))
        .args(args)
        .output()
        .unwrap()
}

fn json(out: &Output) -> Value {
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn vec_of(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

/// The pybullet reference row of the UR5e's tool0 in configuration `config`: joints, position,
/// quaternion xyzw.
fn reference_tool0(config: &str) -> (Vec<String>, Vec<f64>, Vec<f64>) {
    let text =
        std::fs::read_to_string(repo("tests/data/fk_reference_pybullet/ur5e_fk.csv")).unwrap();
    let row = text
        .lines()
        .find(|l| l.starts_with(&format!("{config},")) && l.contains(",tool0,"))
        .unwrap();
    let f: Vec<&str> = row.split(',').collect();
    let joints = f[1..7].iter().map(|s| s.to_string()).collect();
    let nums: Vec<f64> = f[8..15].iter().map(|s| s.parse().unwrap()).collect();
    (joints, nums[..3].to_vec(), nums[3..].to_vec())
}

#[test]
fn fk_prints_every_link_and_matches_pybullet() {
    let (joints, p, q) = reference_tool0("3");
    let arg = format!("--joints={}", joints.join(","));
    let v = json(&run(&["fk", "--urdf", &repo("robot/ur5e/ur5e.urdf"), &arg]));
    let links = v["links"].as_object().unwrap();
    assert_eq!(links.len(), 11);
    let t = vec_of(&links["tool0"]["translation_m"]);
    let quat = vec_of(&links["tool0"]["quaternion_xyzw"]);
    for i in 0..3 {
        assert!((t[i] - p[i]).abs() < 1e-6, "{t:?} vs {p:?}");
    }
    // the angle between the rotations (q and -q are the same one); the CSV's quaternion is
    // printed from float32, so normalise it; 1e-6 rad is the FK tolerance of the reference
    let norm: f64 = q.iter().map(|a| a * a).sum::<f64>().sqrt();
    let dot: f64 = quat.iter().zip(&q).map(|(a, b)| a * b).sum::<f64>() / norm;
    let angle_rad = 2.0 * dot.abs().min(1.0).acos();
    assert!(angle_rad < 1e-6, "{quat:?} vs {q:?}: {angle_rad:e} rad");
}

#[test]
fn fk_base_and_tip_select_the_chain_and_frame() {
    let v = json(&run(&[
        "fk",
        "--urdf",
        &repo("robot/mobile_manipulator.urdf"),
        "--joints=0,0,0,-1.57,1.57,-1.57,-1.57,0,0.02",
        "--base",
        "tool0",
        "--tip",
        "left_camera_optical_frame",
    ]));
    assert_eq!(v["frame"], "tool0");
    let links = v["links"].as_object().unwrap();
    assert_eq!(links.len(), 3, "{links:?}"); // tool0, camera_link, left optical
    assert_eq!(vec_of(&links["tool0"]["translation_m"]), [0.0, 0.0, 0.0]);
    let cam = vec_of(&links["left_camera_optical_frame"]["translation_m"]);
    // robot/README.md: camera_link 0.075 m to -x and 0.03 m along z of tool0; left camera 0.03 m
    // to the left (camera_link +y = tool0 +y)
    for (a, b) in cam.iter().zip([-0.075, 0.03, 0.03]) {
        assert!((a - b).abs() < 1e-12, "{cam:?}");
    }
}

#[test]
fn fk_wrong_count_lists_the_joints() {
    let out = run(&[
        "fk",
        "--urdf",
        &repo("robot/franka_panda/panda_pybullet.urdf"),
        "--joints=0,0",
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("expected 9") && err.contains("panda_joint7") && err.contains("8 without"),
        "{err}"
    );
    let out = run(&[
        "fk",
        "--urdf",
        &repo("robot/ur5e/ur5e.urdf"),
        "--joints=0,0,4,0,0,0",
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("elbow_joint") && err.contains("limits"),
        "{err}"
    );
}

/// ik then fk: the joints printed by ik put the tip where asked, for the closed form and the
/// numeric solver.
#[test]
fn ik_then_fk_reaches_the_pose() {
    let pose = "0.35,-0.25,0.4,0.9238795,0.3826834,0,0"; // 45 deg about x then flipped
    for (urdf, tip, seed, solver) in [
        (
            "robot/ur5e/ur5e.urdf",
            "tool0",
            "0,-1.5,1.5,-1.5,-1.5,0",
            "closed-form",
        ),
        (
            "robot/ur5e/ur5e.urdf",
            "tool0",
            "0,-1.5,1.5,-1.5,-1.5,0",
            "numeric",
        ),
        (
            "robot/franka_panda/panda_pybullet.urdf",
            "panda_hand",
            "0,0,0,-1.5,0,1.5,0",
            "auto",
        ),
    ] {
        let v = json(&run(&[
            "ik",
            "--urdf",
            &repo(urdf),
            "--tip",
            tip,
            &format!("--pose={pose}"),
            &format!("--seed={seed}"),
            "--solver",
            solver,
        ]));
        let q: Vec<String> = vec_of(&v["joints"])
            .iter()
            .map(|x| format!("{x:.17}"))
            .collect();
        let mut all = q.clone();
        if urdf.contains("panda") {
            all.push("0".into()); // the finger (its mimic follows)
        }
        let f = json(&run(&[
            "fk",
            "--urdf",
            &repo(urdf),
            &format!("--joints={}", all.join(",")),
        ]));
        let t = vec_of(&f["links"][tip]["translation_m"]);
        for (a, b) in t.iter().zip([0.35, -0.25, 0.4]) {
            // the numeric solver's tolerance is 1e-5 m
            assert!((a - b).abs() < 1e-5, "{urdf} {solver}: {t:?}");
        }
    }
}

#[test]
fn ik_unreachable_exits_with_the_reason() {
    let out = run(&[
        "ik",
        "--urdf",
        &repo("robot/ur5e/ur5e.urdf"),
        "--tip",
        "tool0",
        "--pose=2.5,0,0.3,0,0,0,1",
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("out of reach") && err.contains("mm") && err.contains("reaches at most"),
        "{err}"
    );
    let out = run(&[
        "ik",
        "--urdf",
        &repo("robot/ur5e/ur5e.urdf"),
        "--tip",
        "tool0",
        "--pose=0.3,0,0.3,0,0,0,2",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("norm"));
}

/// A joint configuration of the mobile manipulator with the camera over the table, and a
/// standing cylinder there, as the camera sees it.
fn plan_scene(at: nalgebra::Vector3<f64>) -> (String, String) {
    use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
    use stereograsp::robot::{plan::object_seen_from, urdf, UrGeometry, UrSolver};
    let m = urdf::read(&PathBuf::from(repo("robot/mobile_manipulator.urdf"))).unwrap();
    let chain = m.chain("base_link", "tcp").unwrap();
    let ur = UrSolver::new(&chain, UrGeometry::UR5E).unwrap();
    let down = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    let arm = ur
        .solve(
            &Isometry3::from_parts(Translation3::new(0.55, 0.0, 0.7), down),
            &[0.0, -1.2, 1.2, -1.5, -1.57, 0.0],
        )
        .unwrap()
        .joints;
    // actuated: 2 wheels, 6 arm joints, the finger
    let mut q = vec![0.0, 0.0];
    q.extend(&arm);
    q.push(0.0);
    let poses = m.link_poses(&q).unwrap();
    let base = poses.root_from_link[m.link_index("base_link").unwrap()];
    let cam = poses.root_from_link[m.link_index("left_camera_optical_frame").unwrap()];
    let object = object_seen_from(
        &(base.inverse() * cam),
        &at,
        Some(Vector3::z()),
        [0.06, 0.06, 0.1],
        0.002,
    );
    let joints = q
        .iter()
        .map(|v| format!("{v:.17}"))
        .collect::<Vec<_>>()
        .join(",");
    (joints, serde_json::to_string(&object).unwrap())
}

#[test]
fn plan_writes_a_joint_trajectory() {
    let dir = tempfile::tempdir().unwrap();
    let (joints, object) = plan_scene(nalgebra::Vector3::new(0.65, 0.05, 0.4));
    let object_path = dir.path().join("object.json");
    std::fs::write(&object_path, object).unwrap();
    let out_path = dir.path().join("plan.json");
    let out = run(&[
        "plan",
        "--robot",
        &repo("robot/mobile_manipulator.urdf"),
        "--object",
        &object_path.display().to_string(),
        &format!("--camera-pose-from-joints={joints}"),
        "--json",
        &out_path.display().to_string(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let plan: Value = serde_json::from_str(&std::fs::read_to_string(&out_path).unwrap()).unwrap();
    let t = &plan["trajectory"];
    assert_eq!(t["joint_names"].as_array().unwrap().len(), 7);
    let points = t["points"].as_array().unwrap();
    assert!(points.len() > 10);
    assert!(
        points.last().unwrap()["time_from_start"]["sec"]
            .as_i64()
            .unwrap()
            >= 1
    );
    assert!(plan["candidate"].as_str().unwrap().starts_with("top-down"));
}

#[test]
fn plan_refusal_exits_with_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let (joints, object) = plan_scene(nalgebra::Vector3::new(-0.6, 0.0, 0.4));
    let object_path = dir.path().join("object.json");
    std::fs::write(&object_path, object).unwrap();
    let out = run(&[
        "plan",
        "--robot",
        &repo("robot/mobile_manipulator.urdf"),
        "--object",
        &object_path.display().to_string(),
        &format!("--camera-pose-from-joints={joints}"),
        "--json",
        &dir.path().join("plan.json").display().to_string(),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("behind the robot"), "{err}");
    assert!(!dir.path().join("plan.json").exists());
    // not a located object
    std::fs::write(&object_path, "{\"size_m\": [1, 2]}").unwrap();
    let out = run(&[
        "plan",
        "--robot",
        &repo("robot/mobile_manipulator.urdf"),
        "--object",
        &object_path.display().to_string(),
        &format!("--camera-pose-from-joints={joints}"),
        "--json",
        &dir.path().join("plan.json").display().to_string(),
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a located object"));
}

/// The Panda plans from the command line with every link checked
/// (robot/franka_panda/panda_primitives.urdf, no --allow-unchecked-links); the vendored
/// mesh-only file is refused with the links it could not check.
#[test]
fn plan_with_the_panda_checks_every_link() {
    use nalgebra::Vector3;
    use stereograsp::robot::{plan::object_seen_from, urdf};
    let dir = tempfile::tempdir().unwrap();
    let m = urdf::read(&PathBuf::from(repo(
        "robot/franka_panda/panda_primitives.urdf",
    )))
    .unwrap();
    // the ready pose, fingers closed (8 actuated; the mimic finger follows)
    let q = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785, 0.0];
    let poses = m.link_poses(&q).unwrap();
    let base = poses.root_from_link[m.link_index("panda_link0").unwrap()];
    let cam = poses.root_from_link[m.link_index("panda_hand").unwrap()];
    let object = object_seen_from(
        &(base.inverse() * cam),
        &Vector3::new(0.5, 0.1, 0.05),
        Some(Vector3::z()),
        [0.05, 0.05, 0.1],
        0.002,
    );
    let object_path = dir.path().join("object.json");
    std::fs::write(&object_path, serde_json::to_string(&object).unwrap()).unwrap();
    let joints = q.map(|v| v.to_string()).join(",");
    let out_path = dir.path().join("plan.json");
    let plan_with = |urdf: &str| {
        run(&[
            "plan",
            "--robot",
            &repo(urdf),
            "--setup",
            "panda",
            "--object",
            &object_path.display().to_string(),
            &format!("--camera-pose-from-joints={joints}"),
            "--json",
            &out_path.display().to_string(),
        ])
    };
    let out = plan_with("robot/franka_panda/panda_primitives.urdf");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let plan: Value = serde_json::from_str(&std::fs::read_to_string(&out_path).unwrap()).unwrap();
    assert_eq!(
        plan["trajectory"]["joint_names"].as_array().unwrap().len(),
        8
    );
    std::fs::remove_file(&out_path).unwrap();
    let out = plan_with("robot/franka_panda/panda_pybullet.urdf");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("mesh") && err.contains("panda_link1"), "{err}");
    assert!(!out_path.exists());
}
