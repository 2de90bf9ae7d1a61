//! A serial kinematic chain between two links of a [`RobotModel`]: forward kinematics
//! `base_from_tip(q)` and the geometric Jacobian, over the chain's *variables*: the actuated
//! joints that move it (a mimic joint on the path is driven by its leader), in URDF order.

use nalgebra::{Isometry3, Matrix6xX, Unit, Vector3};
use rand::Rng;

use super::error::RobotError;
use super::kin_bridge::{KJacobianSolver, KinPath};
use super::model::{JointKind, JointLimits, RobotModel};

/// How one movable joint of the path follows the chain's variables:
/// `q_joint = multiplier * q[variable] + offset`.
#[derive(Debug, Clone)]
struct Drive {
    /// Index of the joint in the path (and of its frame in the FK output).
    frame: usize,
    variable: usize,
    multiplier: f64,
    offset: f64,
    axis: Unit<Vector3<f64>>,
    prismatic: bool,
}

/// A serial chain from `base` down to `tip`.
#[derive(Debug)]
pub struct KinematicChain {
    source_name: String,
    base_name: String,
    tip_name: String,
    /// Model joint indices of the path, base to tip.
    path: Vec<usize>,
    /// Model joint indices of the variables (actuated joints), URDF order.
    variables: Vec<usize>,
    names: Vec<String>,
    kinds: Vec<JointKind>,
    limits: Vec<JointLimits>,
    drives: Vec<Drive>,
    kin: KinPath,
    /// Sum of the joint offsets along the path plus the prismatic strokes: no point of the tip is
    /// farther than this from the base origin (m).
    reach_bound_m: f64,
}

/// The frames of one FK evaluation; reused between calls to avoid allocation in solver loops.
#[derive(Debug, Default, Clone)]
pub struct FkScratch {
    frames: Vec<Isometry3<f64>>,
    q_path: Vec<f64>,
}

impl RobotModel {
    /// The serial chain from link `base` down to link `tip` (`tip` must be `base` or below it).
    pub fn chain(&self, base: &str, tip: &str) -> Result<KinematicChain, RobotError> {
        let base_link = self.link_index(base)?;
        let tip_link = self.link_index(tip)?;
        let links = self.path_from_root(tip_link);
        let Some(start) = links.iter().position(|&l| l == base_link) else {
            return Err(RobotError::NotAChain {
                source_name: self.source_name.clone(),
                base: base.to_owned(),
                tip: tip.to_owned(),
                path: links
                    .iter()
                    .map(|&l| self.links[l].name.as_str())
                    .collect::<Vec<_>>()
                    .join(" -> "),
            });
        };
        let path: Vec<usize> = links[start + 1..]
            .iter()
            .filter_map(|&l| self.links[l].parent_joint)
            .collect();
        let mut variables: Vec<usize> = path
            .iter()
            .filter(|&&j| self.joints[j].kind.is_movable())
            .map(|&j| self.joints[j].mimic.map_or(j, |m| m.leader))
            .collect();
        variables.sort_unstable();
        variables.dedup();
        let mut drives = Vec::new();
        let mut reach_bound_m = 0.0;
        for (frame, &j) in path.iter().enumerate() {
            let joint = &self.joints[j];
            reach_bound_m += joint.parent_from_joint.translation.vector.norm();
            if !joint.kind.is_movable() {
                continue;
            }
            let (leader, multiplier, offset) = match joint.mimic {
                Some(m) => (m.leader, m.multiplier, m.offset),
                None => (j, 1.0, 0.0),
            };
            let variable = variables.iter().position(|&v| v == leader).unwrap_or(0);
            let prismatic = joint.kind == JointKind::Prismatic;
            if prismatic {
                let stroke = self.joints[leader]
                    .limits
                    .lower
                    .map_or(0.0, f64::abs)
                    .max(self.joints[leader].limits.upper.map_or(0.0, f64::abs));
                reach_bound_m += (multiplier * stroke).abs() + offset.abs();
            }
            drives.push(Drive {
                frame,
                variable,
                multiplier,
                offset,
                axis: joint.axis,
                prismatic,
            });
        }
        Ok(KinematicChain {
            source_name: self.source_name.clone(),
            base_name: base.to_owned(),
            tip_name: tip.to_owned(),
            names: variables
                .iter()
                .map(|&j| self.joints[j].name.clone())
                .collect(),
            kinds: variables.iter().map(|&j| self.joints[j].kind).collect(),
            limits: variables.iter().map(|&j| self.joints[j].limits).collect(),
            kin: KinPath::new(&self.joints, &path),
            path,
            variables,
            drives,
            reach_bound_m,
        })
    }

    /// `k`'s own Jacobian IK solver on the chain `base` → `tip`, for comparison in benchmarks.
    /// Refused when a mimic joint lies on the path (`k` would move it independently).
    pub fn k_jacobian_solver(
        &self,
        chain: &KinematicChain,
        position_tolerance_m: f64,
        rotation_tolerance_rad: f64,
        max_iterations: usize,
    ) -> Result<KJacobianSolver, RobotError> {
        if let Some(&j) = chain.path.iter().find(|&&j| self.joints[j].mimic.is_some()) {
            return Err(RobotError::Unsupported {
                source_name: self.source_name.clone(),
                element: format!("joint {:?}", self.joints[j].name),
                what: "k's Jacobian solver on a chain with a mimic joint".to_owned(),
            });
        }
        Ok(KJacobianSolver::new(
            &self.joints,
            &chain.path,
            position_tolerance_m,
            rotation_tolerance_rad,
            max_iterations,
        ))
    }
}

impl KinematicChain {
    pub fn base_link(&self) -> &str {
        &self.base_name
    }

    pub fn tip_link(&self) -> &str {
        &self.tip_name
    }

    /// Number of variables.
    pub fn dof(&self) -> usize {
        self.variables.len()
    }

    /// Names of the variables (actuated joints that move the chain), URDF order.
    pub fn joint_names(&self) -> &[String] {
        &self.names
    }

    /// Indices of the variables in the model's [`RobotModel::joints`].
    pub fn joint_indices(&self) -> &[usize] {
        &self.variables
    }

    pub fn joint_kinds(&self) -> &[JointKind] {
        &self.kinds
    }

    pub fn limits(&self) -> &[JointLimits] {
        &self.limits
    }

    /// An upper bound on the distance from the base origin to the tip origin over all joint
    /// values: the sum of the joint offsets along the path plus the prismatic strokes (m).
    pub fn reach_bound_m(&self) -> f64 {
        self.reach_bound_m
    }

    /// Checks the number of values, that each is finite and inside its joint's limits.
    pub fn check(&self, q: &[f64]) -> Result<(), RobotError> {
        self.check_count(q.len())?;
        for ((name, lim), (&v, kind)) in self
            .names
            .iter()
            .zip(&self.limits)
            .zip(q.iter().zip(&self.kinds))
        {
            if !v.is_finite() {
                return Err(RobotError::NonFiniteJoint {
                    joint: name.clone(),
                    value: v,
                });
            }
            if !lim.contains(v) {
                return Err(RobotError::JointOutOfLimits {
                    joint: name.clone(),
                    value: v,
                    lower: lim.lower.unwrap_or(f64::NEG_INFINITY),
                    upper: lim.upper.unwrap_or(f64::INFINITY),
                    unit: kind.unit(),
                });
            }
        }
        Ok(())
    }

    fn check_count(&self, found: usize) -> Result<(), RobotError> {
        if found == self.dof() {
            return Ok(());
        }
        Err(RobotError::JointCount {
            what: format!(
                "{}: chain {} -> {}",
                self.source_name, self.base_name, self.tip_name
            ),
            expected: self.dof(),
            found,
            names: self.names.join(", "),
        })
    }

    /// `base_from_tip` at `q` (finite values of the chain's variables; limits not checked).
    pub fn fk(&self, q: &[f64]) -> Result<Isometry3<f64>, RobotError> {
        self.check_count(q.len())?;
        if let Some((name, &v)) = self.names.iter().zip(q).find(|(_, v)| !v.is_finite()) {
            return Err(RobotError::NonFiniteJoint {
                joint: name.clone(),
                value: v,
            });
        }
        let mut scratch = FkScratch::default();
        Ok(self.fk_with(q, &mut scratch))
    }

    /// `base_from_tip` at `q`, without checks (`q.len() == dof()` is the caller's duty; missing
    /// values read as 0).
    pub fn fk_with(&self, q: &[f64], scratch: &mut FkScratch) -> Isometry3<f64> {
        self.frames(q, scratch);
        scratch
            .frames
            .last()
            .copied()
            .unwrap_or_else(Isometry3::identity)
    }

    fn frames(&self, q: &[f64], scratch: &mut FkScratch) {
        scratch.q_path.clear();
        scratch.q_path.extend(
            self.drives
                .iter()
                .map(|d| d.multiplier * q.get(d.variable).copied().unwrap_or(0.0) + d.offset),
        );
        self.kin.frames(&scratch.q_path, &mut scratch.frames);
    }

    /// `base_from_tip` and the geometric Jacobian at `q`, in the base frame: rows 0-2 map joint
    /// rates to the linear velocity of the tip origin, rows 3-5 to the angular velocity,
    /// `[v; w] = J q_dot`. A revolute joint with axis `a` through `o` contributes
    /// `[a x (p_tip - o); a]`, a prismatic one `[a; 0]`; a mimic joint adds `multiplier` times its
    /// column to its leader's.
    pub fn jacobian_with(
        &self,
        q: &[f64],
        scratch: &mut FkScratch,
        jacobian: &mut Matrix6xX<f64>,
    ) -> Isometry3<f64> {
        self.frames(q, scratch);
        let base_from_tip = scratch
            .frames
            .last()
            .copied()
            .unwrap_or_else(Isometry3::identity);
        let p_tip = base_from_tip.translation.vector;
        if jacobian.ncols() != self.dof() {
            *jacobian = Matrix6xX::zeros(self.dof());
        } else {
            jacobian.fill(0.0);
        }
        for d in &self.drives {
            let Some(frame) = scratch.frames.get(d.frame) else {
                continue;
            };
            let a = frame.rotation * d.axis.into_inner();
            let mut col = jacobian.column_mut(d.variable);
            if d.prismatic {
                for r in 0..3 {
                    col[r] += d.multiplier * a[r];
                }
            } else {
                let v = a.cross(&(p_tip - frame.translation.vector));
                for r in 0..3 {
                    col[r] += d.multiplier * v[r];
                    col[r + 3] += d.multiplier * a[r];
                }
            }
        }
        base_from_tip
    }

    /// The Jacobian at `q` (see [`Self::jacobian_with`]), checked like [`Self::fk`].
    pub fn jacobian(&self, q: &[f64]) -> Result<Matrix6xX<f64>, RobotError> {
        self.fk(q)?;
        let mut scratch = FkScratch::default();
        let mut j = Matrix6xX::zeros(self.dof());
        self.jacobian_with(q, &mut scratch, &mut j);
        Ok(j)
    }

    /// For each joint variable's first movable joint on the path (base to tip): that joint's
    /// frame after its motion, `base_from_joint`, and its axis in the base frame, at `q`
    /// (unchecked like [`Self::fk_with`]).
    pub fn joint_axes(&self, q: &[f64]) -> Vec<(Isometry3<f64>, Unit<Vector3<f64>>)> {
        let mut scratch = FkScratch::default();
        self.frames(q, &mut scratch);
        self.drives
            .iter()
            .filter_map(|d| {
                let frame = scratch.frames.get(d.frame)?;
                Some((
                    *frame,
                    Unit::new_normalize(frame.rotation * d.axis.into_inner()),
                ))
            })
            .collect()
    }

    /// True when every variable drives exactly one joint of the path and no mimic coupling is
    /// involved (the joints of the path are the variables, in order).
    pub fn is_simple(&self) -> bool {
        self.drives.len() == self.dof()
            && self
                .drives
                .iter()
                .enumerate()
                .all(|(i, d)| d.variable == i && d.multiplier == 1.0 && d.offset == 0.0)
    }

    /// A configuration drawn uniformly inside the limits (continuous joints in [-pi, pi]).
    pub fn random_configuration(&self, rng: &mut impl Rng) -> Vec<f64> {
        self.limits
            .iter()
            .map(|l| {
                let lo = l.lower.unwrap_or(-std::f64::consts::PI);
                let hi = l.upper.unwrap_or(std::f64::consts::PI);
                if hi > lo {
                    rng.gen_range(lo..=hi)
                } else {
                    lo
                }
            })
            .collect()
    }
}
