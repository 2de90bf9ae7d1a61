//! IK benchmark, the TRAC-IK protocol: sample joints uniformly inside the limits, FK, solve from
//! a random seed (inside the limits). A solve counts as a success when the solver returns joints
//! inside the limits whose FK (the URDF's, through `k`) is within 0.1 mm and 0.01 deg of the
//! target. Reported per solver: success rate, median and p99 time per solve, median and max
//! position and rotation error of the successes.
//!
//! Run: `cargo bench --bench ik` (10 000 poses per robot; `IK_BENCH_POSES=1000` for a quick
//! run). Writes the table to stdout and JSON to `target/ik_bench.json` (or `$IK_BENCH_JSON`).
//! Single-threaded; times are wall-clock per solve.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;
use std::time::Instant;

use nalgebra::Isometry3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use stereograsp::robot::{urdf, IkConfig, IkGoal, KinematicChain, NumericIk, UrGeometry, UrSolver};

const POSITION_OK_M: f64 = 1e-4;
const ROTATION_OK_RAD: f64 = 0.01 * std::f64::consts::PI / 180.0;

#[derive(Debug, Serialize)]
struct Row {
    robot: String,
    solver: String,
    poses: usize,
    success_rate: f64,
    median_time_us: f64,
    p99_time_us: f64,
    median_position_error_mm: f64,
    max_position_error_mm: f64,
    median_rotation_error_deg: f64,
    max_rotation_error_deg: f64,
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

struct Case {
    target: Isometry3<f64>,
    seed: Vec<f64>,
}

fn cases(chain: &KinematicChain, n: usize, seed: u64) -> Vec<Case> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let q = chain.random_configuration(&mut rng);
            let s = chain.random_configuration(&mut rng);
            Case {
                target: chain.fk(&q).unwrap(),
                seed: s,
            }
        })
        .collect()
}

fn measure(
    robot: &str,
    solver: &str,
    chain: &KinematicChain,
    cases: &[Case],
    mut solve: impl FnMut(&Case) -> Option<Vec<f64>>,
) -> Row {
    let mut times = Vec::with_capacity(cases.len());
    let mut pos = Vec::new();
    let mut rot = Vec::new();
    for c in cases {
        let start = Instant::now();
        let sol = solve(c);
        times.push(start.elapsed().as_secs_f64() * 1e6);
        let Some(q) = sol else { continue };
        if chain.check(&q).is_err() {
            continue;
        }
        let t = chain.fk(&q).unwrap();
        let pe = (t.translation.vector - c.target.translation.vector).norm();
        let re = t.rotation.angle_to(&c.target.rotation);
        if pe < POSITION_OK_M && re < ROTATION_OK_RAD {
            pos.push(pe * 1e3);
            rot.push(re.to_degrees());
        }
    }
    times.sort_by(f64::total_cmp);
    pos.sort_by(f64::total_cmp);
    rot.sort_by(f64::total_cmp);
    Row {
        robot: robot.to_owned(),
        solver: solver.to_owned(),
        poses: cases.len(),
        success_rate: pos.len() as f64 / cases.len() as f64,
        median_time_us: percentile(&times, 0.5),
        p99_time_us: percentile(&times, 0.99),
        median_position_error_mm: percentile(&pos, 0.5),
        max_position_error_mm: pos.last().copied().unwrap_or(f64::NAN),
        median_rotation_error_deg: percentile(&rot, 0.5),
        max_rotation_error_deg: rot.last().copied().unwrap_or(f64::NAN),
    }
}

fn main() {
    let n: usize = std::env::var("IK_BENCH_POSES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(10_000);
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let config = IkConfig {
        time_budget_s: 0.005, // TRAC-IK's default timeout
        ..IkConfig::default()
    };
    let mut rows = Vec::new();
    for (robot, file, base, tip) in [
        ("UR5e", "robot/ur5e/ur5e.urdf", "base_link", "tool0"),
        (
            "Panda",
            "robot/franka_panda/panda_pybullet.urdf",
            "panda_link0",
            "panda_hand",
        ),
    ] {
        let model = urdf::read(&root.join(file)).unwrap();
        let chain = model.chain(base, tip).unwrap();
        let cs = cases(&chain, n, 2024);
        if robot == "UR5e" {
            let ur = UrSolver::new(&chain, UrGeometry::UR5E).unwrap();
            rows.push(measure(
                robot,
                "closed form (nearest branch)",
                &chain,
                &cs,
                |c| ur.solve(&c.target, &c.seed).ok().map(|s| s.joints),
            ));
        }
        let numeric = NumericIk::new(&chain, config.clone());
        rows.push(measure(
            robot,
            "numeric DLS + restarts (5 ms)",
            &chain,
            &cs,
            |c| {
                numeric
                    .solve(&c.target, IkGoal::Pose, &c.seed)
                    .ok()
                    .map(|s| s.joints)
            },
        ));
        let k_solver = model
            .k_jacobian_solver(
                &chain,
                config.position_tolerance_m,
                config.rotation_tolerance_rad,
                100,
            )
            .unwrap();
        rows.push(measure(
            robot,
            "k JacobianIkSolver (100 it.)",
            &chain,
            &cs,
            |c| k_solver.solve(&c.target, &c.seed),
        ));
    }
    println!("IK benchmark, {n} random reachable poses per robot, random seeds (TRAC-IK protocol)");
    println!("success: joints inside limits and FK within 0.1 mm / 0.01 deg of the target\n");
    println!("| robot | solver | success | median time | p99 time | median / max pos. error | median / max rot. error |");
    println!("|---|---|---|---|---|---|---|");
    for r in &rows {
        println!(
            "| {} | {} | {:.2} % | {:.1} us | {:.1} us | {:.2e} / {:.2e} mm | {:.2e} / {:.2e} deg |",
            r.robot,
            r.solver,
            r.success_rate * 100.0,
            r.median_time_us,
            r.p99_time_us,
            r.median_position_error_mm,
            r.max_position_error_mm,
            r.median_rotation_error_deg,
            r.max_rotation_error_deg
        );
    }
    let out = std::env::var("IK_BENCH_JSON")
        .map(PathBuf::from)
        .unwrap_or_else(|_| root.join("target/ik_bench.json"));
    if let Err(e) = std::fs::write(&out, serde_json::to_string_pretty(&rows).unwrap()) {
        eprintln!("could not write {}: {e}", out.display());
    } else {
        eprintln!("wrote {}", out.display());
    }
}
