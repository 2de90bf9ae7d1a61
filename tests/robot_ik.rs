//! Inverse kinematics: the UR closed form (all branches, the DH-to-URDF mapping) and the numeric
//! solver (pose, position-only, free axis), each checked by the URDF's own forward kinematics.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::f64::consts::{PI, TAU};
use std::path::PathBuf;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use stereograsp::robot::{
    urdf, FailedConstraint, IkConfig, IkError, IkGoal, KinematicChain, NumericIk, UrGeometry,
    UrSolver,
};

fn repo(p: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(p)
}

fn chain(file: &str, base: &str, tip: &str) -> KinematicChain {
    urdf::read(&repo(file)).unwrap().chain(base, tip).unwrap()
}

fn pose_error(chain: &KinematicChain, q: &[f64], target: &Isometry3<f64>) -> (f64, f64) {
    let t = chain.fk(q).unwrap();
    (
        (t.translation.vector - target.translation.vector).norm(),
        t.rotation.angle_to(&target.rotation),
    )
}

fn angle_diff(a: f64, b: f64) -> f64 {
    ((a - b + PI).rem_euclid(TAU) - PI).abs()
}

#[test]
fn ur5e_mapping_is_base_link_inertia_to_tool0() {
    let c = chain("robot/ur5e/ur5e.urdf", "base_link", "tool0");
    let s = UrSolver::new(&c, UrGeometry::UR5E).unwrap();
    // DH frame 0 is base_link turned by pi about z (base_link_inertia), DH frame 6 is tool0
    let expected = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), PI);
    assert!(s.base_from_dh0().translation.vector.norm() < 1e-12);
    assert!(s.base_from_dh0().rotation.angle_to(&expected) < 1e-9);
    assert!(s.dh6_from_tip().translation.vector.norm() < 1e-9);
    assert!(s.dh6_from_tip().rotation.angle() < 1e-9);
    // the wrong geometry is refused by the FK check
    assert!(UrSolver::new(&c, UrGeometry::UR5).is_err());
    let (_, name) = UrSolver::detect(&c).unwrap();
    assert_eq!(name, "UR5e");
}

#[test]
fn ur5_old_description_is_detected() {
    let c = chain("robot/ur5/ur5_robot.urdf", "base_link", "tool0");
    let (s, name) = UrSolver::detect(&c).unwrap();
    assert_eq!(name, "UR5");
    let expected = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), PI);
    assert!(s.base_from_dh0().rotation.angle_to(&expected) < 1e-9);
}

/// Every branch reproduces the pose through the URDF FK, and the sampled configuration is one of
/// the branches (modulo whole turns). Round-off of the closed form is ~1e-15 per operation; 1e-9
/// m / rad leaves room for the ill-conditioning near (but not at) the singularities.
#[test]
fn ur_closed_form_finds_all_branches() {
    for (file, base, tip, g) in [
        (
            "robot/ur5e/ur5e.urdf",
            "base_link",
            "tool0",
            UrGeometry::UR5E,
        ),
        (
            "robot/ur5/ur5_robot.urdf",
            "base_link",
            "tool0",
            UrGeometry::UR5,
        ),
        (
            "robot/mobile_manipulator.urdf",
            "base_footprint",
            "tcp",
            UrGeometry::UR5E,
        ),
    ] {
        let c = chain(file, base, tip);
        let s = UrSolver::new(&c, g).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut branch_counts = [0usize; 9];
        for _ in 0..500 {
            let q = c.random_configuration(&mut rng);
            let target = c.fk(&q).unwrap();
            let sols = s.solve_all(&target, q[5]);
            branch_counts[sols.solutions.len()] += 1;
            assert!(!sols.solutions.is_empty(), "{file}: no solution for {q:?}");
            let mut found = false;
            for th in &sols.solutions {
                let (pe, re) = pose_error(&c, th, &target);
                assert!(
                    pe < 1e-9 && re < 1e-9,
                    "{file}: branch {th:?}: {pe:.2e} m {re:.2e} rad"
                );
                found |= th.iter().zip(&q).all(|(a, b)| angle_diff(*a, *b) < 1e-6);
            }
            assert!(found, "{file}: {q:?} is not among {:?}", sols.solutions);
        }
        // branches come in elbow pairs; the full 8 occur (a pose far out has fewer: the other
        // shoulder or wrist choice leaves the wrist out of the elbow's reach)
        assert!(
            branch_counts.iter().skip(1).step_by(2).all(|&n| n == 0),
            "{file}: {branch_counts:?}"
        );
        assert!(branch_counts[8] > 0, "{file}: {branch_counts:?}");
        eprintln!("{file}: solutions per pose (0..=8): {branch_counts:?}");
    }
}

#[test]
fn ur_solve_returns_the_branch_nearest_the_current_joints() {
    let c = chain("robot/ur5e/ur5e.urdf", "base_link", "tool0");
    let s = UrSolver::new(&c, UrGeometry::UR5E).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for _ in 0..200 {
        let q = c.random_configuration(&mut rng);
        let target = c.fk(&q).unwrap();
        // a current state 0.05 rad away from q on every joint, kept inside the limits
        let current: Vec<f64> = q
            .iter()
            .zip(c.limits())
            .map(|(v, l)| l.clamp(v + 0.05))
            .collect();
        let sol = s.solve(&target, &current).unwrap();
        for (a, b) in sol.joints.iter().zip(&q) {
            assert!((a - b).abs() < 1e-6, "{:?} vs {q:?}", sol.joints);
        }
        assert!(sol.position_error_m < 1e-9 && sol.rotation_error_rad < 1e-9);
    }
}

#[test]
fn ur_unreachable_target_says_how_far() {
    let c = chain("robot/ur5e/ur5e.urdf", "base_link", "tool0");
    let s = UrSolver::new(&c, UrGeometry::UR5E).unwrap();
    let target =
        Isometry3::from_parts(Translation3::new(2.0, 0.0, 0.3), UnitQuaternion::identity());
    match s.solve(&target, &[0.0; 6]) {
        Err(IkError::NotFound { failure, .. }) => {
            assert_eq!(failure.failed, FailedConstraint::OutOfReach);
            // the UR5e reaches about 0.85 m + tool: the boundary is more than 0.9 m short
            assert!(failure.position_error_m > 0.9, "{failure}");
            let msg = failure.to_string();
            assert!(
                msg.contains("mm") && msg.contains("reaches at most"),
                "{msg}"
            );
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn ur_joint_limits_block_branches() {
    // the UR5e with its elbow limited to [0, 0.1] rad: a pose reached with the elbow at -1 rad
    // has elbow values -1 and +1 in its branches, both outside
    let text = std::fs::read_to_string(repo("robot/ur5e/ur5e.urdf")).unwrap();
    let text = text.replace(
        r#"lower="-3.141592653589793" upper="3.141592653589793""#,
        r#"lower="0" upper="0.1""#,
    );
    let model = urdf::parse(&text, "ur5e_narrow_elbow").unwrap();
    let c = model.chain("base_link", "tool0").unwrap();
    let s = UrSolver::new(&c, UrGeometry::UR5E).unwrap();
    let free = chain("robot/ur5e/ur5e.urdf", "base_link", "tool0");
    let target = free.fk(&[0.3, -1.2, -1.0, -0.5, 1.2, 0.4]).unwrap();
    match s.solve(&target, &[0.0, -1.0, 0.05, 0.0, 1.0, 0.0]) {
        Err(IkError::NotFound { failure, .. }) => {
            assert_eq!(failure.failed, FailedConstraint::JointLimits);
            assert!(
                failure
                    .joints_at_limits
                    .iter()
                    .any(|(n, _)| n == "elbow_joint"),
                "{failure}"
            );
        }
        other => panic!("{other:?}"),
    }
    // a current state outside the limits is refused before solving
    assert!(matches!(
        s.solve(&target, &[0.0, 0.0, 4.0, 0.0, 0.0, 0.0]),
        Err(IkError::Input(_))
    ));
}

#[test]
fn ur_free_axis_reaches_a_turned_target() {
    let c = chain("robot/mobile_manipulator.urdf", "base_footprint", "tcp");
    let s = UrSolver::new(&c, UrGeometry::UR5E).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let q = c.random_configuration(&mut rng);
    let reached = c.fk(&q).unwrap();
    // turn the target about the tcp's y axis (the closing axis): still reachable with y free
    let axis = Vector3::y_axis();
    let turned = reached * UnitQuaternion::from_axis_angle(&axis, 0.7);
    let sol = s.solve_free_axis(&turned, &axis, &q, 72).unwrap();
    let t = c.fk(&sol.joints).unwrap();
    assert!((t.translation.vector - turned.translation.vector).norm() < 1e-9);
    let u = t.rotation * axis.into_inner();
    let u_target = turned.rotation * axis.into_inner();
    assert!(u.angle(&u_target) < 1e-9);
}

fn numeric_config() -> IkConfig {
    // bounded by attempts, not time, so that the test is deterministic on a slow machine
    IkConfig {
        time_budget_s: 10.0,
        max_attempts: 200,
        ..IkConfig::default()
    }
}

/// The TRAC-IK protocol on the Panda, small: sample joints inside the limits, FK, solve from a
/// random seed. Every reported solution is checked by the FK; the success rate must reach 99 %
/// (the benchmark measures the real rate on 10 000 poses).
#[test]
fn numeric_solves_random_panda_poses() {
    let c = chain(
        "robot/franka_panda/panda_pybullet.urdf",
        "panda_link0",
        "panda_hand",
    );
    let solver = NumericIk::new(&c, numeric_config());
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let n = 200;
    let mut ok = 0;
    for _ in 0..n {
        let q = c.random_configuration(&mut rng);
        let seed = c.random_configuration(&mut rng);
        let target = c.fk(&q).unwrap();
        if let Ok(sol) = solver.solve(&target, IkGoal::Pose, &seed) {
            let (pe, re) = pose_error(&c, &sol.joints, &target);
            assert!(pe < 1e-5 + 1e-12 && re < 1e-4 + 1e-12, "{pe} {re}");
            c.check(&sol.joints).unwrap();
            ok += 1;
        }
    }
    assert!(ok as f64 >= 0.99 * n as f64, "{ok}/{n}");
}

#[test]
fn numeric_position_only_and_free_axis() {
    let c = chain(
        "robot/franka_panda/panda_pybullet.urdf",
        "panda_link0",
        "panda_hand",
    );
    let solver = NumericIk::new(&c, numeric_config());
    let mut rng = ChaCha8Rng::seed_from_u64(22);
    let axis = Vector3::z_axis();
    for _ in 0..20 {
        let q = c.random_configuration(&mut rng);
        let seed = c.random_configuration(&mut rng);
        let reached = c.fk(&q).unwrap();
        // position only: any orientation
        let wild = Isometry3::from_parts(
            reached.translation,
            UnitQuaternion::from_euler_angles(1.0, 2.0, 3.0),
        );
        let sol = solver.solve(&wild, IkGoal::Position, &seed).unwrap();
        let t = c.fk(&sol.joints).unwrap();
        assert!((t.translation.vector - reached.translation.vector).norm() < 1e-5);
        // free axis: the target turned about the hand's z; z must match, the turn is free
        let turned = reached * UnitQuaternion::from_axis_angle(&axis, 1.3);
        let sol = solver
            .solve(&turned, IkGoal::FreeAxis { axis_in_tip: axis }, &seed)
            .unwrap();
        let t = c.fk(&sol.joints).unwrap();
        assert!((t.translation.vector - turned.translation.vector).norm() < 1e-5);
        let u = t.rotation * axis.into_inner();
        assert!(u.angle(&(turned.rotation * axis.into_inner())) < 1e-4);
    }
}

#[test]
fn numeric_failure_names_the_constraint_and_distance() {
    let c = chain(
        "robot/franka_panda/panda_pybullet.urdf",
        "panda_link0",
        "panda_hand",
    );
    let solver = NumericIk::new(
        &c,
        IkConfig {
            max_attempts: 5,
            ..numeric_config()
        },
    );
    let far = Isometry3::from_parts(Translation3::new(3.0, 0.0, 0.5), UnitQuaternion::identity());
    let seed = vec![0.0, 0.0, 0.0, -1.5, 0.0, 1.5, 0.0];
    match solver.solve(&far, IkGoal::Pose, &seed) {
        Err(IkError::NotFound { failure, .. }) => {
            assert_eq!(failure.failed, FailedConstraint::OutOfReach);
            assert!(failure.target_distance_m > failure.reach_bound_m);
            // the Panda reaches well under 1.2 m: at least 1.8 m short
            assert!(failure.position_error_m > 1.8, "{failure}");
            assert_eq!(failure.attempts, 5);
        }
        other => panic!("{other:?}"),
    }
    // a seed outside the limits is refused before solving
    let e = solver
        .solve(&far, IkGoal::Pose, &[0.0, 0.0, 0.0, 0.5, 0.0, 1.5, 0.0])
        .unwrap_err()
        .to_string();
    assert!(e.contains("panda_joint4"), "{e}");
}

#[test]
fn numeric_is_seeded() {
    let c = chain(
        "robot/franka_panda/panda_pybullet.urdf",
        "panda_link0",
        "panda_hand",
    );
    let solver = NumericIk::new(&c, numeric_config());
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let q = c.random_configuration(&mut rng);
    let seed = c.random_configuration(&mut rng);
    let target = c.fk(&q).unwrap();
    let a = solver.solve(&target, IkGoal::Pose, &seed).unwrap();
    let b = solver.solve(&target, IkGoal::Pose, &seed).unwrap();
    assert_eq!(a, b);
}
