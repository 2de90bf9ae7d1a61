//! `stereograsp fk`, `ik` and `plan`: forward and inverse kinematics of a URDF, and grasp plans,
//! as JSON.

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::{bail, Context};
use clap::{Args, ValueEnum};
use nalgebra::{Isometry3, Quaternion, Translation3, Unit, UnitQuaternion, Vector3};
use serde::Serialize;

use stereograsp::geometry::transform::quaternion_xyzw;
use stereograsp::robot::{
    urdf, GripperSpec, IkConfig, IkGoal, IkSolution, KinematicChain, LocatedObject, NumericIk,
    PlanConfig, Planner, RobotModel, RobotSetup, UrSolver,
};

/// Print every link's pose for the given joint values.
///
/// Joint values are radians (revolute, continuous) or metres (prismatic), in the URDF's order of
/// movable joints. Give either every movable joint, or every movable joint except the mimic
/// joints (which then follow their leaders); a wrong count is an error that lists the names.
#[derive(Debug, Args)]
pub struct FkArgs {
    /// The robot's URDF.
    #[arg(long, value_name = "FILE")]
    pub urdf: PathBuf,
    /// Joint values, comma-separated (`--joints=-0.5,1.2,...` for a leading minus).
    #[arg(long, value_name = "Q1,Q2,...", allow_hyphen_values = true)]
    pub joints: String,
    /// Express the poses in this link's frame (default: the root link).
    #[arg(long, value_name = "LINK")]
    pub base: Option<String>,
    /// Print only the links from the base down to this link.
    #[arg(long, value_name = "LINK")]
    pub tip: Option<String>,
    /// Accept joint values outside the URDF's position limits.
    #[arg(long)]
    pub ignore_limits: bool,
}

/// Which IK solver to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SolverArg {
    /// The UR closed form where the chain is a known UR arm, else numeric.
    Auto,
    /// Damped least squares with restarts (any chain).
    Numeric,
    /// The UR closed form (fails on other chains).
    ClosedForm,
}

/// What the tip must match.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum GoalArg {
    /// Position and orientation.
    Pose,
    /// Position only.
    Position,
    /// Position and one tip axis (`--free-axis`); rotation about it free.
    FreeAxis,
}

/// Solve for joint values that put a tip link at a pose.
///
/// Prints JSON `joints` (radians or metres, the chain's joints in URDF order, named in
/// `joint_names`), or exits non-zero with the reason there is none (which constraint failed and
/// how far the closest configuration stayed from the target).
#[derive(Debug, Args)]
pub struct IkArgs {
    /// The robot's URDF.
    #[arg(long, value_name = "FILE")]
    pub urdf: PathBuf,
    /// The link to place.
    #[arg(long, value_name = "LINK")]
    pub tip: String,
    /// The frame of the pose (default: the root link).
    #[arg(long, value_name = "LINK")]
    pub base: Option<String>,
    /// Target pose of the tip in the base frame: x,y,z (m), qx,qy,qz,qw.
    #[arg(long, value_name = "X,Y,Z,QX,QY,QZ,QW", allow_hyphen_values = true)]
    pub pose: String,
    /// Current joint values of the chain (default: zeros moved inside the limits); the solution
    /// nearest them is preferred.
    #[arg(long, value_name = "Q1,Q2,...", allow_hyphen_values = true)]
    pub seed: Option<String>,
    #[arg(long, value_enum, default_value_t = SolverArg::Auto)]
    pub solver: SolverArg,
    #[arg(long, value_enum, default_value_t = GoalArg::Pose)]
    pub goal: GoalArg,
    /// The free axis in the tip frame for `--goal free-axis`, x,y,z.
    #[arg(
        long,
        value_name = "X,Y,Z",
        allow_hyphen_values = true,
        default_value = "0,0,1"
    )]
    pub free_axis: String,
    /// Time budget of the numeric solver (ms).
    #[arg(long, default_value_t = 50.0)]
    pub timeout_ms: f64,
    /// Seed of the numeric solver's restarts.
    #[arg(long, default_value_t = 0)]
    pub restarts_seed: u64,
}

fn parse_numbers(text: &str, what: &str) -> anyhow::Result<Vec<f64>> {
    text.split(',')
        .map(|s| {
            let s = s.trim();
            let v: f64 = s
                .parse()
                .with_context(|| format!("{what}: `{s}` is not a number"))?;
            if !v.is_finite() {
                bail!("{what}: `{s}` is not finite");
            }
            Ok(v)
        })
        .collect()
}

#[derive(Debug, Serialize)]
struct PoseReport {
    translation_m: [f64; 3],
    quaternion_xyzw: [f64; 4],
}

impl From<&Isometry3<f64>> for PoseReport {
    fn from(p: &Isometry3<f64>) -> Self {
        let t = p.translation.vector;
        PoseReport {
            translation_m: [t.x, t.y, t.z],
            quaternion_xyzw: quaternion_xyzw(&p.rotation),
        }
    }
}

#[derive(Debug, Serialize)]
struct FkReport {
    robot: String,
    /// The frame the poses are in.
    frame: String,
    joints: BTreeMap<String, f64>,
    links: BTreeMap<String, PoseReport>,
}

/// The values of every movable joint from the command line: all movable joints, or all but the
/// mimic joints.
fn movable_values(model: &RobotModel, q: &[f64]) -> anyhow::Result<Vec<f64>> {
    let movable = model.movable_joint_names();
    let actuated = model.actuated_joint_names();
    if q.len() == actuated.len() {
        return Ok(model.movable_from_actuated(q)?);
    }
    if q.len() == movable.len() {
        // each mimic joint must agree with its leader
        let full = model.movable_from_actuated(
            &model
                .actuated_joints()
                .iter()
                .map(|&j| {
                    let slot = model
                        .movable_joints()
                        .iter()
                        .position(|&m| m == j)
                        .unwrap_or(0);
                    q[slot]
                })
                .collect::<Vec<_>>(),
        )?;
        for ((name, given), implied) in movable.iter().zip(q).zip(&full) {
            if (given - implied).abs() > 1e-9 {
                bail!("joint {name:?} is a mimic joint: its value follows its leader ({implied}), found {given}");
            }
        }
        return Ok(full);
    }
    let mimic: Vec<&str> = movable
        .iter()
        .filter(|n| !actuated.contains(n))
        .copied()
        .collect();
    if mimic.is_empty() {
        bail!(
            "{}: expected {} joint values ({}), found {}",
            model.source_name(),
            movable.len(),
            movable.join(", "),
            q.len()
        );
    }
    bail!(
        "{}: expected {} joint values ({}) or {} without the mimic joints ({}), found {}",
        model.source_name(),
        movable.len(),
        movable.join(", "),
        actuated.len(),
        mimic.join(", "),
        q.len()
    )
}

pub fn run_fk(args: FkArgs) -> anyhow::Result<()> {
    let model = urdf::read(&args.urdf)?;
    let q = parse_numbers(&args.joints, "--joints")?;
    let q_movable = movable_values(&model, &q)?;
    if !args.ignore_limits {
        for (&j, &v) in model.movable_joints().iter().zip(&q_movable) {
            let joint = &model.joints()[j];
            if !joint.limits.contains(v) {
                bail!(
                    "joint {:?} = {v} is outside its limits [{}, {}] {} (--ignore-limits to accept)",
                    joint.name,
                    joint.limits.lower.unwrap_or(f64::NEG_INFINITY),
                    joint.limits.upper.unwrap_or(f64::INFINITY),
                    joint.kind.unit()
                );
            }
        }
    }
    let poses = model.link_poses_movable(&q_movable)?;
    let base_name = args
        .base
        .clone()
        .unwrap_or_else(|| model.root_link().name.clone());
    let base = model.link_index(&base_name)?;
    let base_from_root = poses.root_from_link[base].inverse();
    let selected: Vec<usize> = match &args.tip {
        None => (0..model.links().len()).collect(),
        Some(tip) => {
            // validates that tip is below base
            model.chain(&base_name, tip)?;
            let path = model.path_from_root(model.link_index(tip)?);
            let start = path.iter().position(|&l| l == base).unwrap_or(0);
            path[start..].to_vec()
        }
    };
    let report = FkReport {
        robot: model.name().to_owned(),
        frame: base_name,
        joints: model
            .movable_joint_names()
            .iter()
            .zip(&q_movable)
            .map(|(n, v)| ((*n).to_owned(), *v))
            .collect(),
        links: selected
            .iter()
            .map(|&l| {
                (
                    model.links()[l].name.clone(),
                    PoseReport::from(&(base_from_root * poses.root_from_link[l])),
                )
            })
            .collect(),
    };
    println!("{}", serde_json::to_string_pretty(&report)?);
    Ok(())
}

#[derive(Debug, Serialize)]
struct IkReport {
    robot: String,
    base: String,
    tip: String,
    solver: String,
    joint_names: Vec<String>,
    joints: Vec<f64>,
    position_error_m: f64,
    rotation_error_deg: f64,
    /// The tip pose the solution reaches, by forward kinematics.
    reached: PoseReport,
}

fn parse_pose(text: &str) -> anyhow::Result<Isometry3<f64>> {
    let v = parse_numbers(text, "--pose")?;
    let [x, y, z, qx, qy, qz, qw] = v.as_slice() else {
        bail!(
            "--pose: expected 7 numbers x,y,z,qx,qy,qz,qw, found {}",
            v.len()
        );
    };
    let q = Quaternion::new(*qw, *qx, *qy, *qz);
    let norm = q.norm();
    if (norm - 1.0).abs() > 1e-3 {
        bail!("--pose: the quaternion ({qx}, {qy}, {qz}, {qw}) has norm {norm}, expected 1 (within 1e-3)");
    }
    Ok(Isometry3::from_parts(
        Translation3::new(*x, *y, *z),
        UnitQuaternion::from_quaternion(q),
    ))
}

fn default_seed(chain: &KinematicChain) -> Vec<f64> {
    chain.limits().iter().map(|l| l.clamp(0.0)).collect()
}

pub fn run_ik(args: IkArgs) -> anyhow::Result<()> {
    let model = urdf::read(&args.urdf)?;
    let base_name = args
        .base
        .clone()
        .unwrap_or_else(|| model.root_link().name.clone());
    let chain = model.chain(&base_name, &args.tip)?;
    let target = parse_pose(&args.pose)?;
    let seed = match &args.seed {
        Some(s) => parse_numbers(s, "--seed")?,
        None => default_seed(&chain),
    };
    chain.check(&seed).context("--seed")?;
    let goal = match args.goal {
        GoalArg::Pose => IkGoal::Pose,
        GoalArg::Position => IkGoal::Position,
        GoalArg::FreeAxis => {
            let a = parse_numbers(&args.free_axis, "--free-axis")?;
            let [x, y, z] = a.as_slice() else {
                bail!("--free-axis: expected 3 numbers x,y,z, found {}", a.len());
            };
            let v = Vector3::new(*x, *y, *z);
            if v.norm() < 1e-9 {
                bail!("--free-axis: the axis must not be zero");
            }
            IkGoal::FreeAxis {
                axis_in_tip: Unit::new_normalize(v),
            }
        }
    };
    if !(args.timeout_ms > 0.0) {
        bail!("--timeout-ms must be > 0, found {}", args.timeout_ms);
    }
    let numeric = || {
        NumericIk::new(
            &chain,
            IkConfig {
                time_budget_s: args.timeout_ms * 1e-3,
                seed: args.restarts_seed,
                ..IkConfig::default()
            },
        )
        .solve(&target, goal, &seed)
    };
    let closed_form = |solver: &UrSolver<'_>| match goal {
        IkGoal::Pose => solver.solve(&target, &seed),
        IkGoal::FreeAxis { axis_in_tip } => {
            solver.solve_free_axis(&target, &axis_in_tip, &seed, 360)
        }
        IkGoal::Position => numeric(),
    };
    let (solution, solver_name): (IkSolution, String) = match args.solver {
        SolverArg::Numeric => (numeric()?, "numeric".to_owned()),
        SolverArg::ClosedForm => {
            let (solver, name) = UrSolver::detect(&chain)?;
            if goal == IkGoal::Position {
                bail!("--solver closed-form: position-only goals need the numeric solver");
            }
            (closed_form(&solver)?, format!("closed-form ({name})"))
        }
        SolverArg::Auto => match UrSolver::detect(&chain) {
            Ok((solver, name)) if goal != IkGoal::Position => {
                (closed_form(&solver)?, format!("closed-form ({name})"))
            }
            _ => (numeric()?, "numeric".to_owned()),
        },
    };
    let reached = chain.fk(&solution.joints)?;
    let report = IkReport {
        robot: model.name().to_owned(),
        base: base_name,
        tip: args.tip.clone(),
        solver: solver_name,
        joint_names: chain.joint_names().to_vec(),
        joints: solution.joints.clone(),
        position_error_m: solution.position_error_m,
        rotation_error_deg: solution.rotation_error_rad.to_degrees(),
        reached: PoseReport::from(&reached),
    };
    println!("{}", serde_json::to_string_pretty(&report)?);
    Ok(())
}

/// Plan a grasp of a located object: candidates, IK, collision checks along every motion, and a
/// time-parameterised joint trajectory pre-grasp -> grasp -> close -> lift.
///
/// OBJECT.json is either one located object or `{"target": {...}, "others": [{...}]}` (others are
/// obstacles); a located object is `{"grasp_point_in_camera_m": [x, y, z], "axis_in_camera":
/// [x, y, z] or null, "yaw_rad": number or null, "size_m": [a, b, c], "covariance_m2": [[..],
/// [..], [..]]}` in the camera's optical frame (see `stereograsp::robot::LocatedObject`). The
/// camera's pose comes from the joints (eye-in-hand). Writes the plan as JSON (its `trajectory`
/// is a ROS `trajectory_msgs/JointTrajectory`); refusals exit non-zero with each candidate's reason.
#[derive(Debug, Args)]
pub struct PlanArgs {
    /// The robot's URDF (robot/mobile_manipulator.urdf, or
    /// robot/franka_panda/panda_primitives.urdf with --setup panda).
    #[arg(long, value_name = "FILE")]
    pub robot: PathBuf,
    /// The located object(s).
    #[arg(long, value_name = "OBJECT.json")]
    pub object: PathBuf,
    /// The robot's current joints (as for `fk`), which also place the camera.
    #[arg(long, value_name = "Q1,Q2,...", allow_hyphen_values = true)]
    pub camera_pose_from_joints: String,
    /// Where to write the plan.
    #[arg(long, value_name = "OUT")]
    pub json: PathBuf,
    /// Link and joint names of the planner.
    #[arg(long, value_enum, default_value_t = SetupArg::MobileManipulator)]
    pub setup: SetupArg,
    /// The table's top height in the planning frame (m); default: the object's bottom.
    #[arg(long, allow_hyphen_values = true)]
    pub table_z_m: Option<f64>,
    /// Plan although some links have only mesh collision geometry (not checked).
    #[arg(long)]
    pub allow_unchecked_links: bool,
}

/// Planner presets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SetupArg {
    /// robot/mobile_manipulator.urdf: base_link, tcp, left_camera_optical_frame, 85 mm gripper.
    MobileManipulator,
    /// robot/franka_panda/panda_primitives.urdf: panda_link0, panda_grasptarget, panda_hand.
    Panda,
}

#[derive(Debug, serde::Deserialize)]
#[serde(untagged)]
enum ObjectFile {
    Scene {
        target: LocatedObject,
        #[serde(default)]
        others: Vec<LocatedObject>,
    },
    One(LocatedObject),
}

#[derive(Debug, Serialize)]
struct PlanReport {
    robot: String,
    candidate: String,
    opening_m: f64,
    closed_opening_m: f64,
    pre_grasp: PoseReport,
    grasp: PoseReport,
    lift: PoseReport,
    rejected: Vec<String>,
    planning_time_ms: f64,
    duration_s: f64,
    trajectory: stereograsp::robot::JointTrajectory,
}

pub fn run_plan(args: PlanArgs) -> anyhow::Result<()> {
    let model = urdf::read(&args.robot)?;
    let text = std::fs::read_to_string(&args.object)
        .with_context(|| format!("cannot read {}", args.object.display()))?;
    let (target, others) = match serde_json::from_str::<ObjectFile>(&text).with_context(|| {
        format!(
            "{}: not a located object (see `stereograsp plan --help`)",
            args.object.display()
        )
    })? {
        ObjectFile::Scene { target, others } => (target, others),
        ObjectFile::One(target) => (target, Vec::new()),
    };
    let q = parse_numbers(&args.camera_pose_from_joints, "--camera-pose-from-joints")?;
    let q_movable = movable_values(&model, &q)?;
    // the actuated values, in the model's order
    let q_actuated: Vec<f64> = model
        .actuated_joints()
        .iter()
        .map(|&j| {
            let slot = model
                .movable_joints()
                .iter()
                .position(|&m| m == j)
                .unwrap_or(0);
            q_movable[slot]
        })
        .collect();
    let (setup, gripper) = match args.setup {
        SetupArg::MobileManipulator => (RobotSetup::mobile_manipulator(), GripperSpec::default()),
        SetupArg::Panda => (RobotSetup::panda(), GripperSpec::franka_hand()),
    };
    let mut config = PlanConfig {
        table_z_m: args.table_z_m,
        allow_unchecked_links: args.allow_unchecked_links,
        ..PlanConfig::default()
    };
    config.grasp.gripper = gripper;
    let planner = Planner::new(&model, setup, config)?;
    let plan = planner.plan(&q_actuated, &target, &others)?;
    let report = PlanReport {
        robot: model.name().to_owned(),
        candidate: plan.candidate.name.clone(),
        opening_m: plan.candidate.opening_m,
        closed_opening_m: plan.candidate.closed_opening_m,
        pre_grasp: PoseReport::from(&plan.candidate.base_from_pre_grasp),
        grasp: PoseReport::from(&plan.candidate.base_from_grasp),
        lift: PoseReport::from(&plan.candidate.base_from_lift),
        rejected: plan.rejected.iter().map(|r| r.to_string()).collect(),
        planning_time_ms: plan.planning_time_s * 1e3,
        duration_s: plan.trajectory.duration_s(),
        trajectory: plan.trajectory,
    };
    std::fs::write(&args.json, serde_json::to_string_pretty(&report)?)
        .with_context(|| format!("cannot write {}", args.json.display()))?;
    println!(
        "{}: {} ({} trajectory points, {:.2} s), planned in {:.1} ms; wrote {}",
        report.robot,
        report.candidate,
        report.trajectory.points.len(),
        report.duration_s,
        report.planning_time_ms,
        args.json.display()
    );
    Ok(())
}
