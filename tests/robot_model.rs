//! The robot model: the vendored and own URDFs load, chains agree with the tree FK, Jacobians agree
//! with finite differences, mimic joints follow their leaders, and the mobile manipulator's frames
//! are where robot/README.md says.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use nalgebra::{Isometry3, Matrix6xX, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use stereograsp::geometry::transform::axis_angle_from_rotation;
use stereograsp::robot::{urdf, FkScratch, JointKind, RobotError, RobotModel};

fn repo(p: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(p)
}

fn load(p: &str) -> RobotModel {
    urdf::read(&repo(p)).unwrap()
}

#[test]
fn every_vendored_urdf_loads() {
    for (file, movable, actuated) in [
        ("robot/ur5e/ur5e.urdf", 6, 6),
        ("robot/ur5/ur5_robot.urdf", 6, 6),
        ("robot/franka_panda/panda_pybullet.urdf", 9, 8),
        ("robot/franka_panda/panda_primitives.urdf", 9, 8),
        ("robot/mobile_manipulator.urdf", 10, 9),
    ] {
        let m = load(file);
        assert_eq!(m.movable_joints().len(), movable, "{file}");
        assert_eq!(m.actuated_joints().len(), actuated, "{file}");
    }
}

#[test]
fn mobile_manipulator_has_the_described_structure() {
    let m = load("robot/mobile_manipulator.urdf");
    assert_eq!(m.root_link().name, "base_footprint");
    assert_eq!(
        m.actuated_joint_names(),
        [
            "left_wheel_joint",
            "right_wheel_joint",
            "shoulder_pan_joint",
            "shoulder_lift_joint",
            "elbow_joint",
            "wrist_1_joint",
            "wrist_2_joint",
            "wrist_3_joint",
            "gripper_left_finger_joint",
        ]
    );
    let wheel = &m.joints()[m.joint_index("left_wheel_joint").unwrap()];
    assert_eq!(wheel.kind, JointKind::Continuous);
    assert_eq!((wheel.limits.lower, wheel.limits.upper), (None, None));
    assert_eq!(wheel.limits.velocity, Some(10.0));
    // every collision shape is a primitive
    for link in m.links() {
        for c in &link.collisions {
            assert!(
                !matches!(c.shape, stereograsp::robot::Shape::Mesh { .. }),
                "{}",
                link.name
            );
        }
    }
}

/// The arm of the mobile manipulator is the UR5e: same tool0 pose relative to the arm base.
#[test]
fn mobile_manipulator_arm_is_the_ur5e() {
    let mm = load("robot/mobile_manipulator.urdf")
        .chain("ur_base_link", "tool0")
        .unwrap();
    let ur = load("robot/ur5e/ur5e.urdf")
        .chain("base_link", "tool0")
        .unwrap();
    assert_eq!(mm.joint_names(), ur.joint_names());
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for _ in 0..50 {
        let q = ur.random_configuration(&mut rng);
        let a = mm.fk(&q).unwrap();
        let b = ur.fk(&q).unwrap();
        // the mobile manipulator's URDF prints 15 significant digits: pi to 3e-15 rad
        assert!((a.translation.vector - b.translation.vector).norm() < 1e-12);
        assert!(a.rotation.angle_to(&b.rotation) < 1e-12);
    }
}

#[test]
fn camera_optical_frames_follow_the_convention() {
    let m = load("robot/mobile_manipulator.urdf");
    let q = vec![0.0; m.actuated_joints().len()];
    let poses = m.link_poses(&q).unwrap();
    let pose = |name: &str| poses.root_from_link[m.link_index(name).unwrap()];
    let tool0 = pose("tool0");
    let left = pose("left_camera_optical_frame");
    let right = pose("right_camera_optical_frame");
    let tool_from_left = tool0.inverse() * left;
    // z forward along the approach (tool0 z), image down (optical y) towards the gripper (+x)
    assert!((tool_from_left.rotation * Vector3::z() - Vector3::z()).norm() < 1e-12);
    assert!((tool_from_left.rotation * Vector3::y() - Vector3::x()).norm() < 1e-12);
    // right_from_left: the project's stereo convention, right camera at +x of the left one
    let right_from_left = right.inverse() * left;
    assert!(right_from_left.rotation.angle() < 1e-12);
    assert!((right_from_left.translation.vector - Vector3::new(-0.06, 0.0, 0.0)).norm() < 1e-12);
}

#[test]
fn gripper_fingers_follow_the_mimic() {
    let m = load("robot/mobile_manipulator.urdf");
    let mut q = vec![0.0; m.actuated_joints().len()];
    let finger = m
        .actuated_joints()
        .iter()
        .position(|&j| m.joints()[j].name == "gripper_left_finger_joint")
        .unwrap();
    for opening_m in [0.0, 0.03, 0.085] {
        q[finger] = opening_m / 2.0;
        let poses = m.link_poses(&q).unwrap();
        let p = |n: &str| {
            poses.root_from_link[m.link_index(n).unwrap()]
                .translation
                .vector
        };
        let gap = (p("gripper_left_finger_link") - p("gripper_right_finger_link")).norm();
        assert!(
            (gap - opening_m).abs() < 1e-12,
            "opening {opening_m}: gap {gap}"
        );
    }
    // a chain to the mimic finger is driven by the leader
    let chain = m
        .chain("gripper_base_link", "gripper_right_finger_link")
        .unwrap();
    assert_eq!(chain.joint_names(), ["gripper_left_finger_joint"]);
    let tip = chain.fk(&[0.02]).unwrap();
    assert!((tip.translation.vector - Vector3::new(0.0, -0.02, 0.07)).norm() < 1e-12);
}

#[test]
fn chain_fk_equals_the_tree_fk() {
    let m = load("robot/mobile_manipulator.urdf");
    let chain = m.chain("base_link", "tcp").unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for _ in 0..20 {
        let q_chain = chain.random_configuration(&mut rng);
        let mut q = vec![0.0; m.actuated_joints().len()];
        for (v, &j) in chain.joint_indices().iter().enumerate() {
            let slot = m.actuated_joints().iter().position(|&a| a == j).unwrap();
            q[slot] = q_chain[v];
        }
        let poses = m.link_poses(&q).unwrap();
        let root_from_base = poses.root_from_link[m.link_index("base_link").unwrap()];
        let root_from_tcp = poses.root_from_link[m.link_index("tcp").unwrap()];
        let expected = root_from_base.inverse() * root_from_tcp;
        let got = chain.fk(&q_chain).unwrap();
        assert!((got.translation.vector - expected.translation.vector).norm() < 1e-12);
        assert!(got.rotation.angle_to(&expected.rotation) < 1e-12);
    }
}

/// Central differences: truncation ~ h^2/6 |f'''| ~ 2e-13 for h = 1e-6 and arm-sized
/// derivatives, round-off ~ eps |p| / h ~ 2e-10; 1e-8 is well above both.
#[test]
fn jacobian_matches_central_differences() {
    for (file, base, tip) in [
        (
            "robot/franka_panda/panda_pybullet.urdf",
            "panda_link0",
            "panda_hand",
        ),
        ("robot/mobile_manipulator.urdf", "base_link", "tcp"),
        (
            "robot/mobile_manipulator.urdf",
            "tool0",
            "gripper_right_finger_link",
        ),
    ] {
        let m = load(file);
        let chain = m.chain(base, tip).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let h = 1e-6;
        for _ in 0..10 {
            let q = chain.random_configuration(&mut rng);
            let mut scratch = FkScratch::default();
            let mut jac = Matrix6xX::zeros(chain.dof());
            chain.jacobian_with(&q, &mut scratch, &mut jac);
            for c in 0..chain.dof() {
                let mut qp = q.clone();
                let mut qm = q.clone();
                qp[c] += h;
                qm[c] -= h;
                let tp: Isometry3<f64> = chain.fk(&qp).unwrap();
                let tm: Isometry3<f64> = chain.fk(&qm).unwrap();
                let v = (tp.translation.vector - tm.translation.vector) / (2.0 * h);
                let w =
                    axis_angle_from_rotation(&(tp.rotation * tm.rotation.inverse())) / (2.0 * h);
                for r in 0..3 {
                    assert!(
                        (jac[(r, c)] - v[r]).abs() < 1e-8,
                        "{file} {tip}: v[{r}] col {c}"
                    );
                    assert!(
                        (jac[(r + 3, c)] - w[r]).abs() < 1e-8,
                        "{file} {tip}: w[{r}] col {c}"
                    );
                }
            }
        }
    }
}

#[test]
fn bad_queries_are_refused_with_names() {
    let m = load("robot/franka_panda/panda_pybullet.urdf");
    match m.chain("panda_hand", "panda_link3") {
        Err(RobotError::NotAChain { path, .. }) => assert!(path.contains("panda_link2")),
        other => panic!("{other:?}"),
    }
    let e = m.chain("panda_link0", "nope").unwrap_err().to_string();
    assert!(e.contains("\"nope\"") && e.contains("panda_hand"), "{e}");
    let chain = m.chain("panda_link0", "panda_hand").unwrap();
    let e = chain.fk(&[0.0; 3]).unwrap_err().to_string();
    assert!(
        e.contains("expected 7") && e.contains("panda_joint7"),
        "{e}"
    );
    let e = chain
        .check(&[0.0, 0.0, 0.0, 0.5, 0.0, 1.0, 0.0])
        .unwrap_err()
        .to_string();
    assert!(e.contains("panda_joint4") && e.contains("0.5"), "{e}");
    let e = chain
        .fk(&[0.0, f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0])
        .unwrap_err();
    assert!(matches!(e, RobotError::NonFiniteJoint { .. }));
}

/// panda_primitives.urdf is panda_pybullet.urdf with other collision geometry only: the same
/// links, joints and limits, the same pose of every link, and no mesh collision left.
#[test]
fn panda_primitives_only_changes_the_collision_geometry() {
    use stereograsp::robot::Shape;
    let vendored = load("robot/franka_panda/panda_pybullet.urdf");
    let derived = load("robot/franka_panda/panda_primitives.urdf");
    assert_eq!(vendored.joints(), derived.joints());
    assert_eq!(vendored.links().len(), derived.links().len());
    let q = [0.3, -0.5, 0.2, -2.0, 0.4, 1.8, -0.6, 0.02];
    let (a, b) = (
        vendored.link_poses(&q).unwrap(),
        derived.link_poses(&q).unwrap(),
    );
    for (i, link) in derived.links().iter().enumerate() {
        assert_eq!(link.name, vendored.links()[i].name);
        assert!(
            (a.root_from_link[i].to_homogeneous() - b.root_from_link[i].to_homogeneous()).norm()
                < 1e-12
        );
        assert!(
            link.collisions
                .iter()
                .all(|c| !matches!(c.shape, Shape::Mesh { .. })),
            "{}",
            link.name
        );
    }
}
