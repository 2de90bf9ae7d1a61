//! Numeric inverse kinematics for any serial chain: damped least squares with Levenberg-Marquardt
//! damping, joint limits, seeded random restarts and a time budget.
//!
//! Each step solves `min |W (e - J dq)|^2 + lambda^2 |dq|^2`, i.e.
//! `dq = J_w^T (J_w J_w^T + lambda^2 I)^-1 e_w` with `J_w = W J`, `e_w = W e`, where `e` stacks the
//! tip's position error (m) and rotation error (rotation vector of `R_target R_tip^-1`, rad) in the
//! base frame, `J` is the geometric Jacobian ([`KinematicChain::jacobian_with`]) and
//! `W = diag(1, 1, 1, rho, rho, rho)` weighs radians against metres (`rho` =
//! [`IkConfig::rotation_weight_m`]). A step is kept only if it lowers `|e_w|` (then `lambda`
//! shrinks), otherwise `lambda` grows; joints are clamped into their limits after each step. An
//! attempt that stalls is restarted from a configuration drawn uniformly inside the limits.

use std::time::Instant;

use nalgebra::{Isometry3, Matrix6, Matrix6xX, Unit, Vector3, Vector6};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::chain::{FkScratch, KinematicChain};
use super::error::RobotError;
use super::model::JointKind;
use crate::geometry::transform::axis_angle_from_rotation;

/// What the tip has to match.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum IkGoal {
    /// Position and orientation.
    Pose,
    /// The tip origin's position only.
    Position,
    /// Position, and the tip's axis `axis_in_tip` along the target's same axis; the rotation about
    /// that axis is free (a cylinder grasped across its axis, a suction cup).
    FreeAxis { axis_in_tip: Unit<Vector3<f64>> },
}

/// Settings of the numeric solver. The defaults reach the benchmark's accuracy targets (0.1 mm,
/// 0.01 deg) with a margin.
#[derive(Debug, Clone, PartialEq)]
pub struct IkConfig {
    /// Success when the tip origin is within this distance of the target (m).
    pub position_tolerance_m: f64,
    /// Success when the rotation error (or the free axis's angle) is below this (rad).
    pub rotation_tolerance_rad: f64,
    /// Steps per attempt before a restart.
    pub max_iterations: usize,
    /// Attempts (the first from the seed, the others from random configurations).
    pub max_attempts: usize,
    /// Wall-clock budget for one solve (s); the solver stops at the first check past it.
    pub time_budget_s: f64,
    /// Seed of the restart generator: same input, same output (unless the time budget cuts in).
    pub seed: u64,
    /// Weight `rho` of the rotation error against the position error (m per rad).
    pub rotation_weight_m: f64,
    /// Initial Levenberg-Marquardt damping `lambda^2` (m^2).
    pub initial_damping: f64,
}

impl Default for IkConfig {
    fn default() -> Self {
        IkConfig {
            position_tolerance_m: 1e-5,
            rotation_tolerance_rad: 1e-4,
            max_iterations: 20,
            max_attempts: 10_000,
            time_budget_s: 0.01,
            seed: 0x5eed,
            rotation_weight_m: 0.3,
            initial_damping: 1e-1,
        }
    }
}

/// A configuration that reaches the target.
#[derive(Debug, Clone, PartialEq)]
pub struct IkSolution {
    /// Values of the chain's joints ([`KinematicChain::joint_names`]).
    pub joints: Vec<f64>,
    /// Remaining distance of the tip origin from the target (m).
    pub position_error_m: f64,
    /// Remaining rotation error (rad; the free axis's angle for [`IkGoal::FreeAxis`], 0 for
    /// [`IkGoal::Position`]).
    pub rotation_error_rad: f64,
    /// Attempts used (1 = converged from the seed).
    pub attempts: usize,
    /// Steps used in all attempts.
    pub iterations: usize,
}

/// Which requirement could not be met.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FailedConstraint {
    /// The target is farther from the base than the chain can reach.
    OutOfReach,
    /// The position could not be met (the orientation could).
    Position,
    /// The orientation could not be met (the position could).
    Orientation,
    /// Neither position nor orientation could be met.
    PositionAndOrientation,
    /// The pose is reachable, but only outside the joint limits.
    JointLimits,
}

impl std::fmt::Display for FailedConstraint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            FailedConstraint::OutOfReach => "target out of reach",
            FailedConstraint::Position => "position not reached",
            FailedConstraint::Orientation => "orientation not reached",
            FailedConstraint::PositionAndOrientation => "position and orientation not reached",
            FailedConstraint::JointLimits => "reachable only outside the joint limits",
        })
    }
}

/// Why no solution was found, with the closest configuration reached.
#[derive(Debug, Clone, PartialEq)]
pub struct IkFailure {
    pub failed: FailedConstraint,
    /// Position error of the best attempt (m).
    pub position_error_m: f64,
    /// Rotation error of the best attempt (rad).
    pub rotation_error_rad: f64,
    pub attempts: usize,
    pub iterations: usize,
    pub elapsed_s: f64,
    /// Distance of the target from the base origin (m).
    pub target_distance_m: f64,
    /// Upper bound of the chain's reach from the base origin (m).
    pub reach_bound_m: f64,
    /// Joints of the best configuration that sit on a position limit, with `"lower"`/`"upper"`.
    pub joints_at_limits: Vec<(String, &'static str)>,
    /// The best configuration reached.
    pub closest_joints: Vec<f64>,
}

impl std::fmt::Display for IkFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}: closest reached {:.4} mm and {:.4} deg from the target after {} attempts ({} steps, {:.2} ms); \
             target {:.3} m from the base origin, the chain reaches at most {:.3} m",
            self.failed,
            self.position_error_m * 1e3,
            self.rotation_error_rad.to_degrees(),
            self.attempts,
            self.iterations,
            self.elapsed_s * 1e3,
            self.target_distance_m,
            self.reach_bound_m
        )?;
        if !self.joints_at_limits.is_empty() {
            let list: Vec<String> = self
                .joints_at_limits
                .iter()
                .map(|(n, side)| format!("{n} at its {side} limit"))
                .collect();
            write!(f, "; joint limits: {}", list.join(", "))?;
        }
        Ok(())
    }
}

/// An IK refusal.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IkError {
    /// The seed or target is not usable.
    #[error(transparent)]
    Input(#[from] RobotError),
    /// No configuration within the limits reaches the target.
    #[error("no IK solution for {base} -> {tip}: {failure}")]
    NotFound {
        base: String,
        tip: String,
        failure: Box<IkFailure>,
    },
}

/// Position and rotation residuals and the weighted error vector `e_w` for `goal`.
fn residual(
    goal: &IkGoal,
    target: &Isometry3<f64>,
    tip: &Isometry3<f64>,
    rho: f64,
) -> (Vector6<f64>, f64, f64) {
    let e_p = target.translation.vector - tip.translation.vector;
    let (e_r, rot_err) = match goal {
        IkGoal::Pose => {
            let r = axis_angle_from_rotation(&(target.rotation * tip.rotation.inverse()));
            (r, r.norm())
        }
        IkGoal::Position => (Vector3::zeros(), 0.0),
        IkGoal::FreeAxis { axis_in_tip } => {
            let u_tip = tip.rotation * axis_in_tip.into_inner();
            let u_target = target.rotation * axis_in_tip.into_inner();
            let cross = u_tip.cross(&u_target);
            let s = cross.norm();
            let angle = s.atan2(u_tip.dot(&u_target));
            let dir = if s > 1e-12 {
                cross / s
            } else if angle > 1.0 {
                // opposite axes: any direction perpendicular to u_tip
                let helper = if u_tip.x.abs() < 0.9 {
                    Vector3::x()
                } else {
                    Vector3::y()
                };
                u_tip.cross(&helper).normalize()
            } else {
                Vector3::zeros()
            };
            (dir * angle, angle)
        }
    };
    let e = Vector6::new(e_p.x, e_p.y, e_p.z, rho * e_r.x, rho * e_r.y, rho * e_r.z);
    (e, e_p.norm(), rot_err)
}

/// Weighs (and for partial goals projects) the Jacobian in place.
fn weigh_jacobian(goal: &IkGoal, tip: &Isometry3<f64>, rho: f64, j: &mut Matrix6xX<f64>) {
    match goal {
        IkGoal::Pose => {
            for c in 0..j.ncols() {
                for r in 3..6 {
                    j[(r, c)] *= rho;
                }
            }
        }
        IkGoal::Position => {
            for c in 0..j.ncols() {
                for r in 3..6 {
                    j[(r, c)] = 0.0;
                }
            }
        }
        IkGoal::FreeAxis { axis_in_tip } => {
            // rotation about the tip's own axis does not change the error: project it out
            let u = tip.rotation * axis_in_tip.into_inner();
            for c in 0..j.ncols() {
                let w = Vector3::new(j[(3, c)], j[(4, c)], j[(5, c)]);
                let w_perp = w - u * u.dot(&w);
                for r in 0..3 {
                    j[(3 + r, c)] = rho * w_perp[r];
                }
            }
        }
    }
}

/// The numeric solver for one chain.
#[derive(Debug)]
pub struct NumericIk<'a> {
    chain: &'a KinematicChain,
    config: IkConfig,
}

impl<'a> NumericIk<'a> {
    pub fn new(chain: &'a KinematicChain, config: IkConfig) -> Self {
        NumericIk { chain, config }
    }

    pub fn config(&self) -> &IkConfig {
        &self.config
    }

    /// Solves for `base_from_tip = target` (as far as `goal` asks) starting from `seed` (the
    /// chain's joints, inside their limits). The solution is the first found; revolute joints are
    /// then moved by whole turns towards the seed where their limits allow, so that among the
    /// equivalent configurations the one nearest the seed is returned.
    pub fn solve(
        &self,
        target: &Isometry3<f64>,
        goal: IkGoal,
        seed: &[f64],
    ) -> Result<IkSolution, IkError> {
        let chain = self.chain;
        chain.check(seed)?;
        check_target(target)?;
        let cfg = &self.config;
        let rho = cfg.rotation_weight_m;
        let start = Instant::now();
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        let mut scratch = FkScratch::default();
        let n = chain.dof();
        let mut jac = Matrix6xX::zeros(n);
        let mut jac_new = Matrix6xX::zeros(n);
        let mut q = seed.to_vec();
        let mut q_new = vec![0.0; n];
        let mut best: Option<(f64, Vec<f64>, f64, f64)> = None; // (cost, q, pos, rot)
        let mut iterations = 0;
        let mut attempts = 0;
        let limits = chain.limits();
        'attempts: while attempts < cfg.max_attempts.max(1) {
            attempts += 1;
            if attempts > 1 {
                if start.elapsed().as_secs_f64() > cfg.time_budget_s {
                    break;
                }
                q = chain.random_configuration(&mut rng);
            }
            let mut tip = chain.jacobian_with(&q, &mut scratch, &mut jac);
            let (mut e, mut pos_err, mut rot_err) = residual(&goal, target, &tip, rho);
            let mut cost = e.norm_squared();
            let mut lambda2 = cfg.initial_damping;
            weigh_jacobian(&goal, &tip, rho, &mut jac);
            for _ in 0..cfg.max_iterations {
                if pos_err < cfg.position_tolerance_m && rot_err < cfg.rotation_tolerance_rad {
                    let joints = nearest_turns(chain, &q, seed);
                    return Ok(IkSolution {
                        joints,
                        position_error_m: pos_err,
                        rotation_error_rad: rot_err,
                        attempts,
                        iterations,
                    });
                }
                iterations += 1;
                if iterations % 8 == 0 && start.elapsed().as_secs_f64() > cfg.time_budget_s {
                    record_best(&mut best, cost, &q, pos_err, rot_err);
                    break 'attempts;
                }
                let jjt: Matrix6<f64> = &jac * jac.transpose();
                let a = jjt + Matrix6::identity() * lambda2;
                let Some(chol) = a.cholesky() else {
                    lambda2 *= 10.0;
                    continue;
                };
                let y = chol.solve(&e);
                let dq = jac.transpose() * y;
                for i in 0..n {
                    q_new[i] = limits[i].clamp(q[i] + dq[i]);
                }
                // FK and Jacobian at the trial point together: the Jacobian costs little next to
                // the FK and is needed if the step is kept
                let tip_new = chain.jacobian_with(&q_new, &mut scratch, &mut jac_new);
                let (e_new, p_new, r_new) = residual(&goal, target, &tip_new, rho);
                let cost_new = e_new.norm_squared();
                if cost_new < cost {
                    let improvement = cost - cost_new;
                    std::mem::swap(&mut q, &mut q_new);
                    std::mem::swap(&mut jac, &mut jac_new);
                    tip = tip_new;
                    weigh_jacobian(&goal, &tip, rho, &mut jac);
                    e = e_new;
                    cost = cost_new;
                    pos_err = p_new;
                    rot_err = r_new;
                    lambda2 = (lambda2 * 0.1).max(1e-12);
                    // stalled far from the goal (a local minimum against a limit): restart
                    if improvement < 1e-14 && cost > 1e-10 {
                        break;
                    }
                } else {
                    lambda2 *= 10.0;
                    if lambda2 > 1e3 {
                        break;
                    }
                }
            }
            if pos_err < cfg.position_tolerance_m && rot_err < cfg.rotation_tolerance_rad {
                let joints = nearest_turns(chain, &q, seed);
                return Ok(IkSolution {
                    joints,
                    position_error_m: pos_err,
                    rotation_error_rad: rot_err,
                    attempts,
                    iterations,
                });
            }
            record_best(&mut best, cost, &q, pos_err, rot_err);
        }
        let (_, closest, pos, rot) =
            best.unwrap_or((f64::INFINITY, seed.to_vec(), f64::NAN, f64::NAN));
        Err(not_found(
            chain,
            target,
            closest,
            pos,
            rot,
            cfg.position_tolerance_m,
            cfg.rotation_tolerance_rad,
            attempts,
            iterations,
            start.elapsed().as_secs_f64(),
        ))
    }
}

fn record_best(best: &mut Option<(f64, Vec<f64>, f64, f64)>, cost: f64, q: &[f64], p: f64, r: f64) {
    if best.as_ref().map_or(true, |b| cost < b.0) {
        *best = Some((cost, q.to_vec(), p, r));
    }
}

pub(crate) fn check_target(target: &Isometry3<f64>) -> Result<(), RobotError> {
    let t = target.translation.vector;
    let q = target.rotation.quaternion().coords;
    if t.iter().chain(q.iter()).all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(RobotError::BadTarget(format!(
            "translation {:?}, quaternion xyzw {:?}",
            [t.x, t.y, t.z],
            [q.x, q.y, q.z, q.w]
        )))
    }
}

/// Builds the failure report for the best configuration found.
#[allow(clippy::too_many_arguments)]
pub(crate) fn not_found(
    chain: &KinematicChain,
    target: &Isometry3<f64>,
    closest: Vec<f64>,
    position_error_m: f64,
    rotation_error_rad: f64,
    position_tolerance_m: f64,
    rotation_tolerance_rad: f64,
    attempts: usize,
    iterations: usize,
    elapsed_s: f64,
) -> IkError {
    let target_distance_m = target.translation.vector.norm();
    let reach_bound_m = chain.reach_bound_m();
    let position_failed = !(position_error_m < position_tolerance_m);
    let rotation_failed = !(rotation_error_rad < rotation_tolerance_rad);
    let failed = if target_distance_m > reach_bound_m {
        FailedConstraint::OutOfReach
    } else {
        match (position_failed, rotation_failed) {
            (true, true) => FailedConstraint::PositionAndOrientation,
            (false, true) => FailedConstraint::Orientation,
            _ => FailedConstraint::Position,
        }
    };
    let joints_at_limits = chain
        .joint_names()
        .iter()
        .zip(chain.limits())
        .zip(&closest)
        .filter_map(|((name, lim), &v)| {
            let tol = 1e-9;
            if lim.lower.is_some_and(|l| v <= l + tol) {
                Some((name.clone(), "lower"))
            } else if lim.upper.is_some_and(|u| v >= u - tol) {
                Some((name.clone(), "upper"))
            } else {
                None
            }
        })
        .collect();
    IkError::NotFound {
        base: chain.base_link().to_owned(),
        tip: chain.tip_link().to_owned(),
        failure: Box::new(IkFailure {
            failed,
            position_error_m,
            rotation_error_rad,
            attempts,
            iterations,
            elapsed_s,
            target_distance_m,
            reach_bound_m,
            joints_at_limits,
            closest_joints: closest,
        }),
    }
}

/// Moves each revolute joint of `q` by whole turns towards `reference` while it stays inside its
/// limits (the pose does not change).
pub fn nearest_turns(chain: &KinematicChain, q: &[f64], reference: &[f64]) -> Vec<f64> {
    use std::f64::consts::TAU;
    q.iter()
        .zip(reference)
        .zip(chain.limits().iter().zip(chain.joint_kinds()))
        .map(|((&v, &r), (lim, kind))| {
            if *kind == JointKind::Prismatic {
                return v;
            }
            let turns = ((r - v) / TAU).round();
            let candidate = v + turns * TAU;
            // try the nearest equivalent, then one turn either side of it, keep the nearest valid
            [candidate, candidate - TAU, candidate + TAU, v]
                .into_iter()
                .filter(|c| lim.contains(*c))
                .min_by(|a, b| (a - r).abs().total_cmp(&(b - r).abs()))
                .unwrap_or(v)
        })
        .collect()
}
