//! Grasp planning time on robot/mobile_manipulator.urdf (and, second row, the Panda): a standing cylinder (60 mm x 100 mm,
//! sigma 2 mm) placed uniformly on a table patch in front of the robot (x 0.5-0.8 m, y -0.2-0.2 m
//! in base_link, table top 0.25 m, 0.35 m above the floor), the wrist camera over the table. Reports the share planned,
//! the median and p99 planning time (candidates, IK, collision checks along every motion,
//! trajectory), and the refusal reasons met.
//!
//! Run: `cargo bench --bench plan` (`PLAN_BENCH_SCENES`, default 500; `PLAN_BENCH_VERBOSE=1`
//! prints each refusal).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;
use std::time::Instant;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use stereograsp::robot::plan::object_seen_from;
use stereograsp::robot::{urdf, PlanConfig, Planner, RobotSetup, UrGeometry, UrSolver};

fn main() {
    let n: usize = std::env::var("PLAN_BENCH_SCENES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(500);
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let m = urdf::read(&root.join("robot/mobile_manipulator.urdf")).unwrap();
    let planner =
        Planner::new(&m, RobotSetup::mobile_manipulator(), PlanConfig::default()).unwrap();
    let ur = UrSolver::new(planner.chain(), UrGeometry::UR5E).unwrap();
    let down = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    let arm = ur
        .solve(
            &Isometry3::from_parts(Translation3::new(0.55, 0.0, 0.7), down),
            &[0.0, -1.2, 1.2, -1.5, -1.57, 0.0],
        )
        .unwrap()
        .joints;
    let mut q = vec![0.0, 0.0];
    q.extend(&arm);
    q.push(0.0);
    let base_from_camera = planner.base_from_camera(&q).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(77);
    let mut times = Vec::new();
    let mut planned = 0;
    let mut reasons: std::collections::BTreeMap<String, usize> = Default::default();
    for _ in 0..n {
        let at = Vector3::new(
            rng.gen_range(0.5..0.8),
            rng.gen_range(-0.2..0.2),
            0.35 + 0.05,
        );
        let object = object_seen_from(
            &base_from_camera,
            &at,
            Some(Vector3::z()),
            [0.06, 0.06, 0.1],
            0.002,
        );
        let start = Instant::now();
        let result = planner.plan(&q, &object, &[]);
        times.push(start.elapsed().as_secs_f64() * 1e3);
        match result {
            Ok(_) => planned += 1,
            Err(e) => {
                let s = e.to_string();
                let key = [
                    "collision",
                    "out of reach",
                    "branch jump",
                    "straight line",
                    "joint limit",
                ]
                .iter()
                .find(|k| s.contains(*k))
                .map_or("other", |k| k);
                *reasons.entry(key.to_string()).or_default() += 1;
                if std::env::var("PLAN_BENCH_VERBOSE").is_ok() {
                    eprintln!("{at:?}: {s}");
                }
            }
        }
    }
    report(
        "mobile manipulator (UR5e, closed form)",
        n,
        planned,
        times,
        &reasons,
    );
    panda(n);
}

fn report(
    what: &str,
    n: usize,
    planned: usize,
    mut times: Vec<f64>,
    reasons: &std::collections::BTreeMap<String, usize>,
) {
    times.sort_by(f64::total_cmp);
    let pct = |p: f64| times[((times.len() - 1) as f64 * p).round() as usize];
    println!(
        "grasp planning, {what}, {n} scenes: planned {:.1} %, median {:.2} ms, p99 {:.2} ms; refusals: {reasons:?}",
        100.0 * planned as f64 / n as f64,
        pct(0.5),
        pct(0.99)
    );
}

/// The same protocol on robot/franka_panda/panda_primitives.urdf (every link checked, numeric
/// IK): a 50 mm x 100 mm cylinder on a table at z = 0, x 0.4-0.6 m, y -0.2-0.2 m in panda_link0,
/// the hand over the table in the "ready" pose.
fn panda(n: usize) {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let m = urdf::read(&root.join("robot/franka_panda/panda_primitives.urdf")).unwrap();
    let mut config = PlanConfig::default();
    config.grasp.gripper = stereograsp::robot::GripperSpec::franka_hand();
    let planner = Planner::new(&m, RobotSetup::panda(), config).unwrap();
    let q = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785, 0.0];
    let base_from_camera = planner.base_from_camera(&q).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(78);
    let mut times = Vec::new();
    let mut planned = 0;
    let mut reasons: std::collections::BTreeMap<String, usize> = Default::default();
    for _ in 0..n {
        let at = Vector3::new(rng.gen_range(0.4..0.6), rng.gen_range(-0.2..0.2), 0.05);
        let object = object_seen_from(
            &base_from_camera,
            &at,
            Some(Vector3::z()),
            [0.05, 0.05, 0.1],
            0.002,
        );
        let start = Instant::now();
        let result = planner.plan(&q, &object, &[]);
        times.push(start.elapsed().as_secs_f64() * 1e3);
        match result {
            Ok(_) => planned += 1,
            Err(e) => {
                let s = e.to_string();
                let key = [
                    "collision",
                    "out of reach",
                    "branch jump",
                    "straight line",
                    "joint limit",
                ]
                .iter()
                .find(|k| s.contains(*k))
                .map_or("other", |k| k);
                *reasons.entry(key.to_string()).or_default() += 1;
            }
        }
    }
    report("Panda (7-DOF, numeric IK)", n, planned, times, &reasons);
}
