//! A full grasp plan: candidates, IK for pre-grasp, grasp and lift (nearest the current joints,
//! no branch jump between consecutive waypoints), collision checks along every motion (not only at
//! its end), and a time-parameterised trajectory pre-grasp -> grasp -> close -> lift. During the
//! lift the grasped object, at its located pose and size, moves with the tcp and is checked
//! against the table, the other objects and the arm.
//!
//! Refusals name the check that failed for each candidate (unreachable, joint limit, branch jump,
//! collision, low confidence, too wide) with its numbers.

use std::time::Instant;

use nalgebra::{Isometry3, UnitQuaternion, Vector3};

use super::chain::KinematicChain;
use super::collision::{
    rigidly_attached_links, AttachedNear, AttachedObject, CollisionModel, Obstacle, ObstacleShape,
};
use super::grasp::{
    grasp_candidates, GraspCandidate, GraspConfig, GraspError, LocatedObject, Rejection,
};
use super::ik::{IkConfig, IkError, IkGoal, IkSolution, NumericIk};
use super::model::{JointLimits, RobotModel};
use super::trajectory::{time_parameterize, JointTrajectory, TrajectoryConfig, TrajectoryError};
use super::ur::UrSolver;
use super::RobotError;

/// Which links and joints of the model the planner uses.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotSetup {
    /// The planning frame (the arm's mount: the mobile base's `base_link`).
    pub base_link: String,
    pub tcp_link: String,
    /// The camera whose frame the located objects are in.
    pub camera_link: String,
    /// The gripper's actuated finger joint (opening = `finger_scale` * its value).
    pub finger_joint: String,
    pub finger_scale: f64,
    /// Links that may touch the grasped object.
    pub finger_links: Vec<String>,
}

impl RobotSetup {
    /// robot/franka_panda/panda_primitives.urdf (the vendored panda_pybullet.urdf with capsules
    /// and boxes instead of its collision meshes, so every link is checked; the vendored file
    /// itself is refused unless `allow_unchecked_links`): the hand's grasp target as the tcp, the
    /// hand as the (eye-in-hand) camera frame.
    pub fn panda() -> Self {
        RobotSetup {
            base_link: "panda_link0".into(),
            tcp_link: "panda_grasptarget".into(),
            camera_link: "panda_hand".into(),
            finger_joint: "panda_finger_joint1".into(),
            finger_scale: 2.0,
            finger_links: vec!["panda_leftfinger".into(), "panda_rightfinger".into()],
        }
    }

    /// robot/mobile_manipulator.urdf.
    pub fn mobile_manipulator() -> Self {
        RobotSetup {
            base_link: "base_link".into(),
            tcp_link: "tcp".into(),
            camera_link: "left_camera_optical_frame".into(),
            finger_joint: "gripper_left_finger_joint".into(),
            finger_scale: 2.0,
            finger_links: vec![
                "gripper_left_finger_link".into(),
                "gripper_right_finger_link".into(),
            ],
        }
    }
}

/// Settings of the planner.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanConfig {
    pub grasp: GraspConfig,
    pub trajectory: TrajectoryConfig,
    pub ik: IkConfig,
    /// Minimum distance kept from obstacles and between links (m).
    pub collision_margin_m: f64,
    /// Largest joint step between two collision samples of a motion (rad or m).
    pub collision_step: f64,
    /// Largest change of any joint between pre-grasp and grasp, and grasp and lift (rad): more
    /// means the IK changed branch.
    pub max_waypoint_jump_rad: f64,
    /// Largest deviation of the TCP from the straight approach and lift lines (m).
    pub max_line_deviation_m: f64,
    /// The table's top height in the base frame (m); `None`: the located object's bottom.
    pub table_z_m: Option<f64>,
    /// Table patch modelled around the object: x (towards the robot and away), y and thickness
    /// (m). Its near edge must not reach under the arm's base: 0.3 m, the object 0.15 m from it.
    pub table_size_m: [f64; 3],
    /// Plan even when some links have only mesh collision geometry (which is not checked: the
    /// robot layer never opens meshes). Off by default: such a robot is refused.
    pub allow_unchecked_links: bool,
}

impl Default for PlanConfig {
    fn default() -> Self {
        PlanConfig {
            grasp: GraspConfig::default(),
            trajectory: TrajectoryConfig::default(),
            ik: IkConfig {
                time_budget_s: 0.005,
                ..IkConfig::default()
            },
            collision_margin_m: 0.005,
            collision_step: 0.02,
            max_waypoint_jump_rad: 1.0,
            max_line_deviation_m: 0.01,
            table_z_m: None,
            table_size_m: [0.3, 0.8, 0.03],
            allow_unchecked_links: false,
        }
    }
}

/// A planned grasp.
#[derive(Debug, Clone, PartialEq)]
pub struct GraspPlan {
    pub candidate: GraspCandidate,
    /// The chain's joint names then the finger joint, as in the trajectory.
    pub trajectory: JointTrajectory,
    /// Arm joints at pre-grasp, grasp and lift.
    pub pre_grasp: Vec<f64>,
    pub grasp: Vec<f64>,
    pub lift: Vec<f64>,
    /// Candidates tried before (or instead of) this one, with the reason they were refused.
    pub rejected: Vec<Rejection>,
    pub planning_time_s: f64,
}

/// No plan.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    #[error(transparent)]
    Robot(#[from] RobotError),
    #[error(transparent)]
    Object(#[from] GraspError),
    #[error(transparent)]
    Trajectory(#[from] TrajectoryError),
    #[error("the current configuration is in collision: {0}")]
    StartInCollision(String),
    #[error("no grasp: {}", .0.iter().map(|r| r.to_string()).collect::<Vec<_>>().join("; "))]
    Refused(Vec<Rejection>),
}

/// The planner for one robot.
#[derive(Debug)]
pub struct Planner<'a> {
    model: &'a RobotModel,
    setup: RobotSetup,
    chain: KinematicChain,
    collision: CollisionModel,
    /// Slots of the chain's joints and of the finger joint in the model's actuated vector.
    chain_slots: Vec<usize>,
    finger_slot: usize,
    finger_links: Vec<usize>,
    tcp_link: usize,
    /// Links never checked against the held object: the fingers and every link rigidly fixed to
    /// the tcp (the hand touches what it holds and never moves against it).
    held_skip_links: Vec<usize>,
    config: PlanConfig,
}

impl<'a> Planner<'a> {
    pub fn new(
        model: &'a RobotModel,
        setup: RobotSetup,
        config: PlanConfig,
    ) -> Result<Self, RobotError> {
        let chain = model.chain(&setup.base_link, &setup.tcp_link)?;
        model.chain(&setup.base_link, &setup.camera_link)?;
        let slot = |j: usize| model.actuated_joints().iter().position(|&a| a == j);
        let chain_slots: Vec<usize> = chain
            .joint_indices()
            .iter()
            .filter_map(|&j| slot(j))
            .collect();
        let finger = model.joint_index(&setup.finger_joint)?;
        let finger_slot = slot(finger).ok_or_else(|| RobotError::UnknownJoint {
            source_name: model.source_name().to_owned(),
            name: setup.finger_joint.clone(),
            known: model.actuated_joint_names().join(", "),
        })?;
        let finger_links = setup
            .finger_links
            .iter()
            .map(|n| model.link_index(n))
            .collect::<Result<Vec<_>, _>>()?;
        let collision = CollisionModel::new(model, &[])?;
        let tcp_link = model.link_index(&setup.tcp_link)?;
        let mut held_skip_links = rigidly_attached_links(model, tcp_link);
        held_skip_links.extend(&finger_links);
        if !config.allow_unchecked_links && !collision.unchecked_links().is_empty() {
            return Err(RobotError::Unsupported {
                source_name: model.source_name().to_owned(),
                element: format!("links {}", collision.unchecked_links().join(", ")),
                what: "planning with mesh-only collision geometry (meshes are never opened, so these links would not be checked); give them primitives or set allow_unchecked_links".to_owned(),
            });
        }
        Ok(Planner {
            model,
            collision,
            chain,
            chain_slots,
            finger_slot,
            finger_links,
            tcp_link,
            held_skip_links,
            setup,
            config,
        })
    }

    pub fn chain(&self) -> &KinematicChain {
        &self.chain
    }

    /// `base_from_camera` at the given actuated joints (eye-in-hand: the camera moves with them).
    pub fn base_from_camera(&self, q_actuated: &[f64]) -> Result<Isometry3<f64>, RobotError> {
        let poses = self.model.link_poses(q_actuated)?;
        let base = poses.root_from_link[self.model.link_index(&self.setup.base_link)?];
        let cam = poses.root_from_link[self.model.link_index(&self.setup.camera_link)?];
        Ok(base.inverse() * cam)
    }

    fn with_arm(&self, q_actuated: &[f64], arm: &[f64], finger: f64) -> Vec<f64> {
        let mut q = q_actuated.to_vec();
        for (&s, &v) in self.chain_slots.iter().zip(arm) {
            q[s] = v;
        }
        q[self.finger_slot] = finger;
        q
    }

    /// IK solutions for `target` nearest `near` first: every valid branch of the closed form, or
    /// the numeric solver's one.
    fn solve_ranked(
        &self,
        ur: Option<&UrSolver<'_>>,
        target: &Isometry3<f64>,
        near: &[f64],
    ) -> Result<Vec<Vec<f64>>, IkError> {
        match ur {
            Some(s) => Ok(s
                .solve_ranked(target, near)?
                .into_iter()
                .map(|x| x.joints)
                .collect()),
            None => Ok(vec![
                NumericIk::new(&self.chain, self.config.ik.clone())
                    .solve(target, IkGoal::Pose, near)?
                    .joints,
            ]),
        }
    }

    fn solve_nearest(
        &self,
        ur: Option<&UrSolver<'_>>,
        target: &Isometry3<f64>,
        near: &[f64],
    ) -> Result<IkSolution, IkError> {
        match ur {
            Some(s) => s.solve(target, near),
            None => NumericIk::new(&self.chain, self.config.ik.clone()).solve(
                target,
                IkGoal::Pose,
                near,
            ),
        }
    }

    /// Checks a joint-space straight motion from `a` to `b` (arm joints; the rest of the robot at
    /// `q_rest`, fingers at `finger`) against self-collision and the obstacles, sampled at most
    /// `collision_step` apart.
    fn motion_contact(
        &self,
        q_rest: &[f64],
        a: &[f64],
        b: &[f64],
        finger: f64,
        obstacles: &[Obstacle],
        ignored: &[(usize, usize)],
    ) -> Result<Option<String>, RobotError> {
        let span = a
            .iter()
            .zip(b)
            .map(|(x, y)| (y - x).abs())
            .fold(0.0, f64::max);
        let steps = (span / self.config.collision_step).ceil().max(1.0) as usize;
        let mut arm = vec![0.0; a.len()];
        for k in 0..=steps {
            let s = k as f64 / steps as f64;
            for i in 0..a.len() {
                arm[i] = a[i] + s * (b[i] - a[i]);
            }
            let poses = self
                .model
                .link_poses(&self.with_arm(q_rest, &arm, finger))?;
            if let Some(c) = self.collision.first_contact(
                &poses,
                obstacles,
                ignored,
                self.config.collision_margin_m,
            ) {
                return Ok(Some(format!(
                    "collision at {:.0} % of the motion: {c}",
                    s * 100.0
                )));
            }
        }
        Ok(None)
    }

    /// The largest distance of the TCP from the straight line `from` -> `to` along the joint
    /// motion `a` -> `b` (sampled like the collision check).
    fn line_deviation(
        &self,
        a: &[f64],
        b: &[f64],
        from: &Isometry3<f64>,
        to: &Isometry3<f64>,
    ) -> f64 {
        let (p0, p1) = (from.translation.vector, to.translation.vector);
        let d = p1 - p0;
        let len2 = d.norm_squared().max(1e-18);
        let steps = 20;
        let mut worst: f64 = 0.0;
        let mut arm = vec![0.0; a.len()];
        for k in 0..=steps {
            let s = k as f64 / steps as f64;
            for i in 0..a.len() {
                arm[i] = a[i] + s * (b[i] - a[i]);
            }
            if let Ok(t) = self.chain.fk(&arm) {
                let p = t.translation.vector;
                let u = ((p - p0).dot(&d) / len2).clamp(0.0, 1.0);
                worst = worst.max((p - (p0 + d * u)).norm());
            }
        }
        worst
    }

    /// Plans a grasp of `target` (in the camera frame at `q_actuated`) with `others` as obstacles.
    pub fn plan(
        &self,
        q_actuated: &[f64],
        target: &LocatedObject,
        others: &[LocatedObject],
    ) -> Result<GraspPlan, PlanError> {
        let start = Instant::now();
        self.model.check_actuated(q_actuated)?;
        let base_from_camera = self.base_from_camera(q_actuated)?;
        let object = target.in_base(&base_from_camera)?;
        if !(object.grasp_point.x > 0.0) {
            return Err(GraspError::BehindRobot {
                x_m: object.grasp_point.x,
            }
            .into());
        }
        let bottom_z = object.grasp_point.z - object.height_m / 2.0;
        let table_z = self.config.table_z_m.unwrap_or(bottom_z);
        if object.grasp_point.z < table_z {
            return Err(GraspError::InsideTable {
                grasp_z_m: object.grasp_point.z,
                table_z_m: table_z,
            }
            .into());
        }
        // obstacles in the model's root frame
        let poses0 = self.model.link_poses(q_actuated)?;
        let root_from_base = poses0.root_from_link[self.model.link_index(&self.setup.base_link)?];
        let [tx, ty, tz] = self.config.table_size_m;
        let mut obstacles = vec![Obstacle {
            name: "table".into(),
            root_from_shape: root_from_base
                * Isometry3::translation(
                    object.grasp_point.x,
                    object.grasp_point.y,
                    table_z - tz / 2.0,
                ),
            shape: ObstacleShape::Box {
                size_m: Vector3::new(tx, ty, tz),
            },
        }];
        let as_obstacle = |name: String, o: &super::grasp::ObjectInBase| Obstacle {
            name,
            root_from_shape: root_from_base * o.base_from_object,
            shape: if o.has_axis {
                ObstacleShape::Cylinder {
                    radius_m: o.size_m.x / 2.0,
                    length_m: o.size_m.z,
                }
            } else {
                ObstacleShape::Box { size_m: o.size_m }
            },
        };
        obstacles.push(as_obstacle("the target object".into(), &object));
        for (i, other) in others.iter().enumerate() {
            obstacles.push(as_obstacle(
                format!("object {}", i + 1),
                &other.in_base(&base_from_camera)?,
            ));
        }
        let target_index = 1;
        let fingers_on_target: Vec<(usize, usize)> = self
            .finger_links
            .iter()
            .map(|&l| (l, target_index))
            .collect();
        let all_links_on_target: Vec<(usize, usize)> = (0..self.model.links().len())
            .map(|l| (l, target_index))
            .collect();

        if let Some(c) =
            self.collision
                .first_contact(&poses0, &obstacles, &[], self.config.collision_margin_m)
        {
            return Err(PlanError::StartInCollision(c.to_string()));
        }

        let current: Vec<f64> = self.chain_slots.iter().map(|&s| q_actuated[s]).collect();
        let current_finger = q_actuated[self.finger_slot];
        let ur = UrSolver::detect(&self.chain).ok().map(|(s, _)| s);
        let (candidates, mut rejected) = grasp_candidates(&object, table_z, &self.config.grasp);
        let finger_lim: JointLimits =
            self.model.joints()[self.model.actuated_joints()[self.finger_slot]].limits;
        let ctx = MotionContext {
            q_actuated,
            current: &current,
            obstacles: &obstacles,
            fingers_on_target: &fingers_on_target,
            all_links_on_target: &all_links_on_target,
            target_index,
        };
        let current_tcp = self.chain.fk(&current)?;
        for cand in candidates {
            let open = cand.opening_m / self.setup.finger_scale;
            let closed = cand.closed_opening_m / self.setup.finger_scale;
            if !finger_lim.contains(open) {
                rejected.push(Rejection {
                    candidate: cand.name.clone(),
                    reason: format!(
                        "joint limit: the opening {:.1} mm is outside the finger's range",
                        cand.opening_m * 1e3
                    ),
                });
                continue;
            }
            // a free axis gives 8 orientations, 45 degrees apart, nearest the current tcp first
            let mut turns: Vec<UnitQuaternion<f64>> = match cand.free_axis_in_tcp {
                Some(axis) => (0..8)
                    .map(|k| {
                        UnitQuaternion::from_axis_angle(
                            &axis,
                            k as f64 * std::f64::consts::FRAC_PI_4,
                        )
                    })
                    .collect(),
                None => vec![UnitQuaternion::identity()],
            };
            turns.sort_by(|a, b| {
                let da = (cand.base_from_pre_grasp.rotation * a).angle_to(&current_tcp.rotation);
                let db = (cand.base_from_pre_grasp.rotation * b).angle_to(&current_tcp.rotation);
                da.total_cmp(&db)
            });
            let mut first_reason: Option<String> = None;
            let mut tries = 0usize;
            for turn in turns {
                let turned =
                    |p: &Isometry3<f64>| Isometry3::from_parts(p.translation, p.rotation * turn);
                let poses = [
                    turned(&cand.base_from_pre_grasp),
                    turned(&cand.base_from_grasp),
                    turned(&cand.base_from_lift),
                ];
                let pres = match self.solve_ranked(ur.as_ref(), &poses[0], &current) {
                    Ok(p) => p,
                    Err(e) => {
                        tries += 1;
                        first_reason.get_or_insert(format!("pre-grasp {e}"));
                        continue;
                    }
                };
                for pre in pres {
                    tries += 1;
                    match self.try_motion(ur.as_ref(), &ctx, &pre, &poses, open, closed) {
                        Ok((grasp, lift)) => {
                            let mut names: Vec<String> = self.chain.joint_names().to_vec();
                            names.push(self.setup.finger_joint.clone());
                            let mut limits: Vec<JointLimits> = self.chain.limits().to_vec();
                            limits.push(finger_lim);
                            let w = |arm: &[f64], f: f64| {
                                let mut v = arm.to_vec();
                                v.push(f);
                                v
                            };
                            let waypoints = vec![
                                w(&current, current_finger),
                                w(&current, open),
                                w(&pre, open),
                                w(&grasp, open),
                                w(&grasp, closed),
                                w(&lift, closed),
                            ];
                            let trajectory = time_parameterize(
                                &names,
                                &limits,
                                &waypoints,
                                &self.config.trajectory,
                            )?;
                            let mut candidate = cand.clone();
                            candidate.base_from_pre_grasp = poses[0];
                            candidate.base_from_grasp = poses[1];
                            candidate.base_from_lift = poses[2];
                            return Ok(GraspPlan {
                                candidate,
                                trajectory,
                                pre_grasp: pre,
                                grasp,
                                lift,
                                rejected,
                                planning_time_s: start.elapsed().as_secs_f64(),
                            });
                        }
                        Err(PlanStep::Refused(reason)) => {
                            first_reason.get_or_insert(reason);
                        }
                        Err(PlanStep::Failed(e)) => return Err(e),
                    }
                }
            }
            let mut reason = first_reason.unwrap_or_else(|| "no IK solution".to_owned());
            if tries > 1 {
                reason.push_str(&format!(
                    " (and {} other orientations or IK branches refused)",
                    tries - 1
                ));
            }
            rejected.push(Rejection {
                candidate: cand.name.clone(),
                reason,
            });
        }
        Err(PlanError::Refused(rejected))
    }
}

/// (what, from, to, finger value, ignored (link, obstacle) pairs)
type MotionCheck<'m> = (
    &'static str,
    &'m [f64],
    &'m [f64],
    f64,
    &'m [(usize, usize)],
);

/// What a motion check needs besides the candidate.
struct MotionContext<'c> {
    q_actuated: &'c [f64],
    current: &'c [f64],
    obstacles: &'c [Obstacle],
    fingers_on_target: &'c [(usize, usize)],
    all_links_on_target: &'c [(usize, usize)],
    /// Index of the grasped object among `obstacles`.
    target_index: usize,
}

enum PlanStep {
    /// This try is refused, with the reason; others may succeed.
    Refused(String),
    /// A hard error (bad model data): stop planning.
    Failed(PlanError),
}

impl Planner<'_> {
    /// From a pre-grasp solution: grasp and lift IK (nearest the previous waypoint), the branch
    /// and straight-line checks, and the collision checks of every motion.
    fn try_motion(
        &self,
        ur: Option<&UrSolver<'_>>,
        ctx: &MotionContext<'_>,
        pre: &[f64],
        poses: &[Isometry3<f64>; 3],
        open: f64,
        closed: f64,
    ) -> Result<(Vec<f64>, Vec<f64>), PlanStep> {
        let refused = |r: String| PlanStep::Refused(r);
        let grasp = self
            .solve_nearest(ur, &poses[1], pre)
            .map_err(|e| refused(format!("grasp {e}")))?
            .joints;
        let lift = self
            .solve_nearest(ur, &poses[2], &grasp)
            .map_err(|e| refused(format!("lift {e}")))?
            .joints;
        let jump = |a: &[f64], b: &[f64]| {
            a.iter()
                .zip(b)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f64::max)
        };
        let (j1, j2) = (jump(pre, &grasp), jump(&grasp, &lift));
        if j1.max(j2) > self.config.max_waypoint_jump_rad {
            return Err(refused(format!(
                "branch jump: a joint moves {j1:.2} rad between pre-grasp and grasp and {j2:.2} rad between grasp and lift (at most {:.2})",
                self.config.max_waypoint_jump_rad
            )));
        }
        let dev = self
            .line_deviation(pre, &grasp, &poses[0], &poses[1])
            .max(self.line_deviation(&grasp, &lift, &poses[1], &poses[2]));
        if dev > self.config.max_line_deviation_m {
            return Err(refused(format!(
                "the approach or lift leaves its straight line by {:.1} mm (at most {:.1} mm)",
                dev * 1e3,
                self.config.max_line_deviation_m * 1e3
            )));
        }
        let checks: [MotionCheck<'_>; 5] = [
            ("opening", ctx.current, ctx.current, open, &[]),
            ("move to pre-grasp", ctx.current, pre, open, &[]),
            ("approach", pre, &grasp, open, ctx.fingers_on_target),
            ("close", &grasp, &grasp, closed, ctx.fingers_on_target),
            // the robot against all but the target; the target, held, is checked after this
            ("lift", &grasp, &lift, closed, ctx.all_links_on_target),
        ];
        for (what, a, b, finger, ignored) in checks {
            match self.motion_contact(ctx.q_actuated, a, b, finger, ctx.obstacles, ignored) {
                Ok(Some(c)) => return Err(refused(format!("{what}: {c}"))),
                Ok(None) => {}
                Err(e) => return Err(PlanStep::Failed(e.into())),
            }
        }
        match self.held_object_contact(ctx, &grasp, &lift, closed) {
            Ok(Some(c)) => return Err(refused(format!("lift: {c}"))),
            Ok(None) => {}
            Err(e) => return Err(PlanStep::Failed(e.into())),
        }
        Ok((grasp, lift))
    }
}

/// Numerical slack on the held object's clearances (m): an object resting on the table touches
/// it at distance 0, which parry may report as a few nanometres of overlap.
const RESTING_CONTACT_SLACK_M: f64 = 1e-4;

impl Planner<'_> {
    /// The lift with the object held: the target, at its located pose and size, fixed to the tcp
    /// from the grasp on, checked at every sample of the lift motion against the table, the other
    /// objects and the arm links (not the fingers nor the links rigid with the tcp).
    ///
    /// The object starts in contact (resting on the table, perhaps touching a neighbour), so the
    /// clearance asked of each pair is what it had at the grasp, growing with the lift: against an
    /// obstacle at least `min(margin, d0 + |tcp - tcp_grasp|)`, against a robot link at least
    /// `min(margin, d0)` (m), minus [`RESTING_CONTACT_SLACK_M`]. Lifting straight up off the table
    /// keeps the distance to it equal to the rise; sliding along it or dipping into it does not.
    fn held_object_contact(
        &self,
        ctx: &MotionContext<'_>,
        grasp: &[f64],
        lift: &[f64],
        closed: f64,
    ) -> Result<Option<String>, RobotError> {
        let Some(target) = ctx.obstacles.get(ctx.target_index) else {
            return Ok(None);
        };
        let margin = self.config.collision_margin_m;
        let poses_at_grasp =
            self.model
                .link_poses(&self.with_arm(ctx.q_actuated, grasp, closed))?;
        let root_from_tcp_at_grasp = poses_at_grasp.root_from_link[self.tcp_link];
        let held = AttachedObject {
            name: "the held object".into(),
            link: self.tcp_link,
            link_from_shape: root_from_tcp_at_grasp.inverse() * target.root_from_shape,
            shape: target.shape.clone(),
        };
        let skip_obstacles = [ctx.target_index];
        let near = |poses: &super::model::LinkPoses| {
            self.collision.attached_near(
                poses,
                &held,
                ctx.obstacles,
                &skip_obstacles,
                &self.held_skip_links,
                margin,
            )
        };
        let at_grasp = near(&poses_at_grasp);
        let span = grasp
            .iter()
            .zip(lift)
            .map(|(x, y)| (y - x).abs())
            .fold(0.0, f64::max);
        let steps = (span / self.config.collision_step).ceil().max(1.0) as usize;
        let mut arm = vec![0.0; grasp.len()];
        for k in 1..=steps {
            let s = k as f64 / steps as f64;
            for (i, x) in arm.iter_mut().enumerate() {
                *x = grasp[i] + s * (lift[i] - grasp[i]);
            }
            let poses = self
                .model
                .link_poses(&self.with_arm(ctx.q_actuated, &arm, closed))?;
            let moved_m = (poses.root_from_link[self.tcp_link].translation.vector
                - root_from_tcp_at_grasp.translation.vector)
                .norm();
            for (what, d) in near(&poses) {
                let d0 = at_grasp
                    .iter()
                    .find(|(w, _)| *w == what)
                    .map_or(margin, |(_, d0)| *d0);
                let wanted = match what {
                    AttachedNear::Obstacle(_) => margin.min(d0 + moved_m),
                    AttachedNear::Link(_) => margin.min(d0),
                };
                if d < wanted - RESTING_CONTACT_SLACK_M {
                    return Ok(Some(format!(
                        "collision at {:.0} % of the motion: {} (its located size, moving with the tcp) and {} are {:.1} mm apart (at least {:.1} mm wanted)",
                        s * 100.0,
                        held.name,
                        self.collision.near_name(what, ctx.obstacles),
                        d * 1e3,
                        wanted.max(0.0) * 1e3
                    )));
                }
            }
        }
        Ok(None)
    }
}

/// A located object's pose helper for tests and tools: the camera-frame object for a point in
/// the base frame seen from `base_from_camera`.
pub fn object_seen_from(
    base_from_camera: &Isometry3<f64>,
    point_in_base: &Vector3<f64>,
    axis_in_base: Option<Vector3<f64>>,
    size_m: [f64; 3],
    sigma_m: f64,
) -> LocatedObject {
    let camera_from_base = base_from_camera.inverse();
    let p = camera_from_base * nalgebra::Point3::from(*point_in_base);
    let axis = axis_in_base.map(|a| {
        let v = camera_from_base.rotation * a;
        [v.x, v.y, v.z]
    });
    let c = sigma_m * sigma_m;
    LocatedObject {
        grasp_point_in_camera_m: [p.x, p.y, p.z],
        axis_in_camera: axis,
        yaw_rad: None,
        size_m,
        covariance_m2: [[c, 0.0, 0.0], [0.0, c, 0.0], [0.0, 0.0, c]],
    }
}
