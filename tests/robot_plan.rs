//! Grasp planning on robot/mobile_manipulator.urdf: a standing cylinder on a table in front of the
//! robot, seen by the wrist camera; the plan's trajectory is checked by FK and against the limits,
//! and each bad input gets its own refusal.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use stereograsp::robot::plan::object_seen_from;
use stereograsp::robot::{
    urdf, CollisionModel, Obstacle, ObstacleShape, PlanConfig, PlanError, Planner, RobotModel,
    RobotSetup, UrGeometry, UrSolver,
};

fn model() -> RobotModel {
    urdf::read(&PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("robot/mobile_manipulator.urdf"))
        .unwrap()
}

/// A configuration with the camera looking down at the table: the tcp 0.3 m above (0.6, 0,
/// 0.35), pointing down.
fn looking_down(model: &RobotModel, planner: &Planner<'_>) -> Vec<f64> {
    let chain = planner.chain();
    let ur = UrSolver::new(chain, UrGeometry::UR5E).unwrap();
    let down = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    let target = Isometry3::from_parts(Translation3::new(0.55, 0.0, 0.70), down);
    let seed = [0.0, -1.2, 1.2, -1.5, -1.57, 0.0];
    let arm = ur.solve(&target, &seed).unwrap().joints;
    let mut q = vec![0.0; model.actuated_joints().len()];
    for (name, v) in chain.joint_names().iter().zip(&arm) {
        let j = model.joint_index(name).unwrap();
        let slot = model
            .actuated_joints()
            .iter()
            .position(|&a| a == j)
            .unwrap();
        q[slot] = *v;
    }
    q
}

const TABLE_Z: f64 = 0.35;

fn target(
    planner: &Planner<'_>,
    q: &[f64],
    at: Vector3<f64>,
    sigma_m: f64,
) -> stereograsp::robot::LocatedObject {
    let base_from_camera = planner.base_from_camera(q).unwrap();
    object_seen_from(
        &base_from_camera,
        &at,
        Some(Vector3::z()),
        [0.06, 0.06, 0.10],
        sigma_m,
    )
}

#[test]
fn plans_a_top_down_grasp_of_a_standing_cylinder() {
    let m = model();
    let planner =
        Planner::new(&m, RobotSetup::mobile_manipulator(), PlanConfig::default()).unwrap();
    let q = looking_down(&m, &planner);
    let object = target(
        &planner,
        &q,
        Vector3::new(0.65, 0.05, TABLE_Z + 0.05),
        0.002,
    );
    let plan = planner.plan(&q, &object, &[]).unwrap();
    assert!(
        plan.candidate.name.starts_with("top-down"),
        "{}",
        plan.candidate.name
    );
    let t = &plan.trajectory;
    assert_eq!(t.joint_names.len(), 7);
    assert_eq!(t.joint_names[6], "gripper_left_finger_joint");
    // the waypoints reach the candidate's poses (closed form: well under a micrometre)
    let chain = planner.chain();
    for (q_arm, pose) in [
        (&plan.grasp, plan.candidate.base_from_grasp),
        (&plan.lift, plan.candidate.base_from_lift),
    ] {
        let reached = chain.fk(q_arm).unwrap();
        assert!((reached.translation.vector - pose.translation.vector).norm() < 1e-6);
        // the free axis may turn the tcp about z; the approach axis must be the same
        let z = reached.rotation * Vector3::z();
        assert!((z - pose.rotation * Vector3::z()).norm() < 1e-6);
    }
    // the trajectory ends at the lift, at rest, with the fingers closed on the 60 mm object
    let last = t.points.last().unwrap();
    assert_eq!(&last.positions[..6], plan.lift.as_slice());
    assert!(last.velocities.iter().all(|v| *v == 0.0));
    assert!((last.positions[6] * 2.0 - plan.candidate.closed_opening_m).abs() < 1e-12);
    assert!(plan.candidate.closed_opening_m < 0.06);
    // every sample inside the limits and monotonic in time
    let limits = chain.limits();
    for p in &t.points {
        chain.check(&p.positions[..6]).unwrap();
        for (i, v) in p.velocities[..6].iter().enumerate() {
            assert!(v.abs() <= limits[i].velocity.unwrap() * 0.5 * (1.0 + 1e-9));
        }
    }
    for w in t.points.windows(2) {
        assert!(w[1].time_from_start.as_secs_f64() > w[0].time_from_start.as_secs_f64());
    }
    // it serialises as a ROS JointTrajectory
    let json = serde_json::to_value(t).unwrap();
    assert!(json["points"][0]["time_from_start"]["nanosec"].is_u64());
}

#[test]
fn bad_inputs_are_refused_with_the_reason() {
    let m = model();
    let planner =
        Planner::new(&m, RobotSetup::mobile_manipulator(), PlanConfig::default()).unwrap();
    let q = looking_down(&m, &planner);

    let behind = target(&planner, &q, Vector3::new(-0.6, 0.0, TABLE_Z + 0.05), 0.002);
    let e = planner.plan(&q, &behind, &[]).unwrap_err().to_string();
    assert!(e.contains("behind the robot"), "{e}");

    let mut nan = target(&planner, &q, Vector3::new(0.65, 0.0, TABLE_Z + 0.05), 0.002);
    nan.size_m[0] = f64::NAN;
    let e = planner.plan(&q, &nan, &[]).unwrap_err().to_string();
    assert!(e.contains("size_m") && e.contains("not finite"), "{e}");

    let uncertain = target(&planner, &q, Vector3::new(0.65, 0.0, TABLE_Z + 0.05), 0.008);
    match planner.plan(&q, &uncertain, &[]) {
        Err(PlanError::Refused(r)) => assert!(
            r.iter().all(|x| x.reason.contains("low confidence")),
            "{r:?}"
        ),
        other => panic!("{other:?}"),
    }

    let far = target(&planner, &q, Vector3::new(1.8, 0.0, TABLE_Z + 0.05), 0.002);
    match planner.plan(&q, &far, &[]) {
        Err(PlanError::Refused(r)) => {
            assert!(r.iter().any(|x| x.reason.contains("out of reach")), "{r:?}")
        }
        other => panic!("{other:?}"),
    }

    let inside = PlanConfig {
        table_z_m: Some(TABLE_Z + 0.2),
        ..PlanConfig::default()
    };
    let p2 = Planner::new(&m, RobotSetup::mobile_manipulator(), inside).unwrap();
    let object = target(&p2, &q, Vector3::new(0.65, 0.0, TABLE_Z + 0.05), 0.002);
    let e = p2.plan(&q, &object, &[]).unwrap_err().to_string();
    assert!(e.contains("inside the table"), "{e}");

    let mut out_of_limits = q.clone();
    let elbow = m.joint_index("elbow_joint").unwrap();
    let slot = m
        .actuated_joints()
        .iter()
        .position(|&a| a == elbow)
        .unwrap();
    out_of_limits[slot] = 4.0;
    let e = planner
        .plan(&out_of_limits, &object, &[])
        .unwrap_err()
        .to_string();
    assert!(e.contains("elbow_joint") && e.contains("limits"), "{e}");
}

/// A tall neighbour 2 cm beside the target: the planner must turn the wrist (the free axis) so
/// that the camera clears it; the plan is then checked sample by sample with the collision model.
#[test]
fn a_tall_neighbour_is_avoided_along_the_whole_trajectory() {
    let m = model();
    let planner =
        Planner::new(&m, RobotSetup::mobile_manipulator(), PlanConfig::default()).unwrap();
    let q = looking_down(&m, &planner);
    let at = Vector3::new(0.65, 0.05, TABLE_Z + 0.05);
    let object = target(&planner, &q, at, 0.002);
    let mut beside = target(&planner, &q, at + Vector3::new(-0.08, 0.0, 0.05), 0.002);
    beside.size_m = [0.06, 0.06, 0.2];
    let plan = planner
        .plan(&q, &object, std::slice::from_ref(&beside))
        .unwrap();
    // independent check: the neighbour as an obstacle at every sample of the trajectory
    let base_from_camera = planner.base_from_camera(&q).unwrap();
    let b = beside.in_base(&base_from_camera).unwrap();
    let poses0 = m.link_poses(&q).unwrap();
    let root_from_base = poses0.root_from_link[m.link_index("base_link").unwrap()];
    let obstacle = Obstacle {
        name: "neighbour".into(),
        root_from_shape: root_from_base * b.base_from_object,
        shape: ObstacleShape::Cylinder {
            radius_m: 0.03,
            length_m: 0.2,
        },
    };
    let collision = CollisionModel::new(&m, &[]).unwrap();
    let names = &plan.trajectory.joint_names;
    for p in &plan.trajectory.points {
        let mut full = q.clone();
        for (name, v) in names.iter().zip(&p.positions) {
            let j = m.joint_index(name).unwrap();
            let slot = m.actuated_joints().iter().position(|&a| a == j).unwrap();
            full[slot] = *v;
        }
        let poses = m.link_poses(&full).unwrap();
        let c = collision.first_contact(&poses, std::slice::from_ref(&obstacle), &[], 0.0);
        assert_eq!(c, None, "at {:?}", p.time_from_start);
    }
}

/// A shelf just above the target blocks every top-down approach: the top-down candidate is refused
/// for a collision with it (the side approach may or may not get through).
#[test]
fn a_shelf_above_blocks_the_top_down_grasp() {
    let m = model();
    let planner =
        Planner::new(&m, RobotSetup::mobile_manipulator(), PlanConfig::default()).unwrap();
    let q = looking_down(&m, &planner);
    let at = Vector3::new(0.65, 0.05, TABLE_Z + 0.05);
    let object = target(&planner, &q, at, 0.002);
    // a 30 x 30 cm plate 2 cm thick, 6 cm above the object's top
    let base_from_camera = planner.base_from_camera(&q).unwrap();
    let mut shelf = object_seen_from(
        &base_from_camera,
        &(at + Vector3::new(0.0, 0.0, 0.12)),
        None,
        [0.3, 0.3, 0.02],
        0.002,
    );
    shelf.yaw_rad = Some(0.0);
    let rejected = match planner.plan(&q, &object, &[shelf]) {
        Err(PlanError::Refused(r)) => r,
        Ok(plan) => {
            assert!(
                !plan.candidate.name.starts_with("top-down"),
                "{}",
                plan.candidate.name
            );
            plan.rejected
        }
        Err(e) => panic!("{e}"),
    };
    let top = rejected
        .iter()
        .find(|r| r.candidate.starts_with("top-down"))
        .unwrap();
    assert!(
        top.reason.contains("collision") && top.reason.contains("object 1"),
        "{top}"
    );
}

/// The Panda (7-DOF, numeric IK) plans through the same code; its URDF has only mesh collision
/// geometry, which the planner refuses unless told to plan without those links checked.
#[test]
fn panda_plans_with_the_numeric_solver() {
    let m = urdf::read(
        &PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("robot/franka_panda/panda_pybullet.urdf"),
    )
    .unwrap();
    let e = Planner::new(&m, RobotSetup::panda(), PlanConfig::default()).unwrap_err();
    assert!(
        e.to_string().contains("panda_link3") && e.to_string().contains("mesh"),
        "{e}"
    );
    let mut config = PlanConfig {
        allow_unchecked_links: true,
        ..PlanConfig::default()
    };
    config.grasp.gripper = stereograsp::robot::GripperSpec::franka_hand();
    let planner = Planner::new(&m, RobotSetup::panda(), config).unwrap();
    assert!(UrSolver::detect(planner.chain()).is_err());
    // the "ready" pose: the hand looks down at the table in front
    let q = vec![0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785, 0.0];
    let base_from_camera = planner.base_from_camera(&q).unwrap();
    let object = object_seen_from(
        &base_from_camera,
        &Vector3::new(0.5, 0.1, 0.05),
        Some(Vector3::z()),
        [0.05, 0.05, 0.10],
        0.002,
    );
    let plan = planner.plan(&q, &object, &[]).unwrap();
    let chain = planner.chain();
    let reached = chain.fk(&plan.grasp).unwrap();
    // the numeric solver's tolerance is 1e-5 m
    assert!(
        (reached.translation.vector - plan.candidate.base_from_grasp.translation.vector).norm()
            < 1e-5
    );
    assert_eq!(plan.trajectory.joint_names.len(), 8);
    for p in &plan.trajectory.points {
        chain.check(&p.positions[..7]).unwrap();
    }
}

/// robot/franka_panda/panda_primitives.urdf (generated from the vendored file, capsules and boxes
/// instead of meshes) plans with every link checked: no link left unchecked, the default config
/// (which refuses unchecked links), and the plan re-checked sample by sample against the table
/// and the neighbour by an independent collision model.
#[test]
fn panda_with_primitive_collisions_plans_with_all_links_checked() {
    let m = urdf::read(
        &PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("robot/franka_panda/panda_primitives.urdf"),
    )
    .unwrap();
    let collision = CollisionModel::new(&m, &[]).unwrap();
    assert!(
        collision.unchecked_links().is_empty(),
        "{:?}",
        collision.unchecked_links()
    );
    let mut config = PlanConfig::default();
    assert!(!config.allow_unchecked_links);
    config.grasp.gripper = stereograsp::robot::GripperSpec::franka_hand();
    let planner = Planner::new(&m, RobotSetup::panda(), config).unwrap();
    let q = vec![0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785, 0.0];
    // the ready pose is free of self-collision with all links checked
    assert_eq!(
        collision.first_contact(&m.link_poses(&q).unwrap(), &[], &[], 0.005),
        None
    );
    let base_from_camera = planner.base_from_camera(&q).unwrap();
    let at = Vector3::new(0.5, 0.1, 0.05);
    let object = object_seen_from(
        &base_from_camera,
        &at,
        Some(Vector3::z()),
        [0.05, 0.05, 0.10],
        0.002,
    );
    let mut beside = object_seen_from(
        &base_from_camera,
        &(at + Vector3::new(0.0, -0.12, 0.0)),
        None,
        [0.05, 0.05, 0.10],
        0.002,
    );
    beside.yaw_rad = Some(0.0);
    let plan = planner
        .plan(&q, &object, std::slice::from_ref(&beside))
        .unwrap();
    let chain = planner.chain();
    let reached = chain.fk(&plan.grasp).unwrap();
    assert!(
        (reached.translation.vector - plan.candidate.base_from_grasp.translation.vector).norm()
            < 1e-5
    );
    // independent check of every trajectory sample: the neighbour box and a table top at z = 0
    let b = beside.in_base(&base_from_camera).unwrap();
    let obstacles = [
        Obstacle {
            name: "neighbour".into(),
            root_from_shape: b.base_from_object,
            shape: ObstacleShape::Box { size_m: b.size_m },
        },
        Obstacle {
            name: "table".into(),
            root_from_shape: Isometry3::translation(0.5, 0.1, -0.015),
            shape: ObstacleShape::Box {
                size_m: Vector3::new(0.3, 0.8, 0.03),
            },
        },
    ];
    for p in &plan.trajectory.points {
        let mut full = q.clone();
        for (name, v) in plan.trajectory.joint_names.iter().zip(&p.positions) {
            let j = m.joint_index(name).unwrap();
            let slot = m.actuated_joints().iter().position(|&a| a == j).unwrap();
            full[slot] = *v;
        }
        let poses = m.link_poses(&full).unwrap();
        assert_eq!(
            collision.first_contact(&poses, &obstacles, &[], 0.0),
            None,
            "at {:?}",
            p.time_from_start
        );
        chain.check(&p.positions[..7]).unwrap();
    }
}

/// The held object is attached to the tcp during the lift and checked against the other objects:
/// a 30 cm bar grasped across its middle sticks out 11 cm beyond the gripper on both sides; two
/// blocks 3 cm above its ends (clear of the gripper and of the bar at the grasp) are hit only by
/// the lifted bar. Without the blocks the same grasp plans, lifting the bar off the table.
#[test]
fn the_held_object_is_checked_against_the_other_objects_during_the_lift() {
    let m = model();
    let mut config = PlanConfig::default();
    config.grasp.side_grasps = false;
    let planner = Planner::new(&m, RobotSetup::mobile_manipulator(), config).unwrap();
    let q = looking_down(&m, &planner);
    let base_from_camera = planner.base_from_camera(&q).unwrap();
    let at = Vector3::new(0.65, 0.0, TABLE_Z + 0.025);
    let mut bar = object_seen_from(&base_from_camera, &at, None, [0.30, 0.04, 0.05], 0.002);
    bar.yaw_rad = Some(0.0);
    let free = planner.plan(&q, &bar, &[]).unwrap();
    assert!(
        free.candidate.name.starts_with("top-down"),
        "{}",
        free.candidate.name
    );

    let block = |dx: f64| {
        let mut b = object_seen_from(
            &base_from_camera,
            &(at + Vector3::new(dx, 0.0, 0.025 + 0.03 + 0.01)),
            None,
            [0.04, 0.06, 0.02],
            0.002,
        );
        b.yaw_rad = Some(0.0);
        b
    };
    let blocks = [block(0.13), block(-0.13)];
    match planner.plan(&q, &bar, &blocks) {
        Err(PlanError::Refused(r)) => {
            // across the 4 cm edge (the other is 30 cm: too wide); the robot's own motions are
            // checked first, so this reason means the gripper and arm cleared the blocks
            let top = r
                .iter()
                .find(|x| x.candidate == "top-down across the second edge")
                .unwrap();
            assert!(
                top.reason.starts_with("lift")
                    && top.reason.contains("held object")
                    && top.reason.contains("object "),
                "{r:?}"
            );
        }
        other => panic!("{other:?}"),
    }
}

/// A setup naming a joint or link the URDF does not have is refused with the name and the list of
/// the model's names, before any planning.
#[test]
fn a_missing_joint_or_link_named_in_the_setup_is_refused() {
    let m = model();
    let mut setup = RobotSetup::mobile_manipulator();
    setup.finger_joint = "gripper_finger_joint".into();
    let e = Planner::new(&m, setup, PlanConfig::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("\"gripper_finger_joint\"") && e.contains("gripper_left_finger_joint"),
        "{e}"
    );
    let mut setup = RobotSetup::mobile_manipulator();
    setup.finger_links.push("palm".into());
    let e = Planner::new(&m, setup, PlanConfig::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("\"palm\"") && e.contains("tool0"), "{e}");
    // the Panda's setup on the mobile manipulator: no panda_link0
    let e = Planner::new(&m, RobotSetup::panda(), PlanConfig::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("panda_link0"), "{e}");
}
