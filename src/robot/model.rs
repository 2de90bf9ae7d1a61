//! The robot model: links, joints, limits, mimic couplings and collision primitives, in our own
//! types (nalgebra 0.33), read from a URDF by [`crate::robot::urdf`].
//!
//! Joint vectors come in two sizes, always in the URDF's document order:
//! * **movable** joints: every revolute, continuous and prismatic joint;
//! * **actuated** joints: the movable joints without a `<mimic>` element. A mimic joint follows its
//!   leader, `q_mimic = multiplier * q_leader + offset`, and is filled in by
//!   [`RobotModel::movable_from_actuated`].
//!
//! Angles are in radians, prismatic positions in metres; velocities in rad/s or m/s, efforts in
//! N·m or N, depending on the joint type.

use std::collections::HashMap;

use nalgebra::{Isometry3, Unit, Vector3};

use super::error::RobotError;
use super::kin_bridge::KinTree;

/// The kind of a URDF joint the robot layer models.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// Rigid connection.
    Fixed,
    /// Rotation about the axis, within position limits.
    Revolute,
    /// Rotation about the axis without position limits.
    Continuous,
    /// Translation along the axis, within position limits.
    Prismatic,
}

impl JointKind {
    /// True for joints that have a position variable.
    pub fn is_movable(self) -> bool {
        !matches!(self, JointKind::Fixed)
    }

    /// The unit of the joint's position: `"rad"` or `"m"` (or `""` for a fixed joint).
    pub fn unit(self) -> &'static str {
        match self {
            JointKind::Fixed => "",
            JointKind::Revolute | JointKind::Continuous => "rad",
            JointKind::Prismatic => "m",
        }
    }
}

/// Limits from a joint's `<limit>` element. `None` where the URDF gives none (a continuous joint's
/// position, a zero velocity or effort).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct JointLimits {
    /// Lower position limit (rad or m).
    pub lower: Option<f64>,
    /// Upper position limit (rad or m).
    pub upper: Option<f64>,
    /// Velocity limit, positive (rad/s or m/s).
    pub velocity: Option<f64>,
    /// Effort limit, positive (N·m or N).
    pub effort: Option<f64>,
}

impl JointLimits {
    /// True when `value` lies within the position limits (a missing bound does not constrain).
    pub fn contains(&self, value: f64) -> bool {
        self.lower.map_or(true, |l| value >= l) && self.upper.map_or(true, |u| value <= u)
    }

    /// `value` moved inside the position limits.
    pub fn clamp(&self, value: f64) -> f64 {
        let v = self.lower.map_or(value, |l| value.max(l));
        self.upper.map_or(v, |u| v.min(u))
    }
}

/// A `<mimic>` coupling: `q = multiplier * q_leader + offset`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mimic {
    /// Index of the leader joint in [`RobotModel::joints`].
    pub leader: usize,
    pub multiplier: f64,
    /// Offset (rad or m).
    pub offset: f64,
}

/// A joint of the model.
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    pub name: String,
    pub kind: JointKind,
    /// Index of the parent link in [`RobotModel::links`].
    pub parent_link: usize,
    /// Index of the child link in [`RobotModel::links`].
    pub child_link: usize,
    /// The joint frame at zero position in the parent link's frame (the URDF `<origin>`).
    pub parent_from_joint: Isometry3<f64>,
    /// The motion axis in the joint frame (unit; `x` for fixed joints, as URDF's default).
    pub axis: Unit<Vector3<f64>>,
    pub limits: JointLimits,
    pub mimic: Option<Mimic>,
}

/// A collision primitive in its link's frame. Meshes are kept by name only: the robot layer never
/// opens mesh files.
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    /// A box centred on its frame, with edge lengths along x, y, z.
    Box {
        size_m: Vector3<f64>,
    },
    /// A cylinder centred on its frame, its axis along z.
    Cylinder {
        radius_m: f64,
        length_m: f64,
    },
    /// A capsule centred on its frame, its axis along z (`length_m` between the sphere centres).
    Capsule {
        radius_m: f64,
        length_m: f64,
    },
    Sphere {
        radius_m: f64,
    },
    /// A mesh file reference (`package://...` or a relative path), never opened here.
    Mesh {
        filename: String,
        scale: Vector3<f64>,
    },
}

/// One `<collision>` element.
#[derive(Debug, Clone, PartialEq)]
pub struct Collision {
    pub link_from_shape: Isometry3<f64>,
    pub shape: Shape,
}

/// A link of the model.
#[derive(Debug, Clone, PartialEq)]
pub struct Link {
    pub name: String,
    /// The joint whose child this link is (`None` for the root).
    pub parent_joint: Option<usize>,
    pub collisions: Vec<Collision>,
}

/// A robot read from a URDF: a tree of links joined by joints, with the kinematics through the `k`
/// crate behind one private boundary module (`kin_bridge`).
#[derive(Debug)]
pub struct RobotModel {
    pub(crate) name: String,
    pub(crate) source_name: String,
    pub(crate) links: Vec<Link>,
    pub(crate) joints: Vec<Joint>,
    pub(crate) root_link: usize,
    pub(crate) movable: Vec<usize>,
    pub(crate) actuated: Vec<usize>,
    pub(crate) link_index: HashMap<String, usize>,
    pub(crate) joint_index: HashMap<String, usize>,
    pub(crate) kin: KinTree,
}

/// Poses of every link in the root link's frame, `root_from_link`, indexed like
/// [`RobotModel::links`].
#[derive(Debug, Clone, PartialEq)]
pub struct LinkPoses {
    pub root_from_link: Vec<Isometry3<f64>>,
}

impl RobotModel {
    /// The `<robot name=...>`.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Where the model came from (a file path, or a name given to [`crate::robot::urdf::parse`]).
    pub fn source_name(&self) -> &str {
        &self.source_name
    }

    pub fn links(&self) -> &[Link] {
        &self.links
    }

    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }

    /// The root link (the only link that is no joint's child).
    pub fn root_link(&self) -> &Link {
        &self.links[self.root_link]
    }

    /// Index of the root link in [`Self::links`].
    pub fn root_link_index(&self) -> usize {
        self.root_link
    }

    /// Indices (into [`Self::joints`]) of the movable joints, in URDF order.
    pub fn movable_joints(&self) -> &[usize] {
        &self.movable
    }

    /// Indices (into [`Self::joints`]) of the actuated joints (movable, not mimic), in URDF order.
    pub fn actuated_joints(&self) -> &[usize] {
        &self.actuated
    }

    /// Names of the movable joints, in URDF order.
    pub fn movable_joint_names(&self) -> Vec<&str> {
        self.movable
            .iter()
            .map(|&j| self.joints[j].name.as_str())
            .collect()
    }

    /// Names of the actuated joints, in URDF order.
    pub fn actuated_joint_names(&self) -> Vec<&str> {
        self.actuated
            .iter()
            .map(|&j| self.joints[j].name.as_str())
            .collect()
    }

    /// Index of the link called `name`, or an error listing the links.
    pub fn link_index(&self, name: &str) -> Result<usize, RobotError> {
        self.link_index
            .get(name)
            .copied()
            .ok_or_else(|| RobotError::UnknownLink {
                source_name: self.source_name.clone(),
                name: name.to_owned(),
                known: self
                    .links
                    .iter()
                    .map(|l| l.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }

    /// Index of the joint called `name`, or an error listing the joints.
    pub fn joint_index(&self, name: &str) -> Result<usize, RobotError> {
        self.joint_index
            .get(name)
            .copied()
            .ok_or_else(|| RobotError::UnknownJoint {
                source_name: self.source_name.clone(),
                name: name.to_owned(),
                known: self
                    .joints
                    .iter()
                    .map(|j| j.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }

    /// Values for every movable joint from values of the actuated joints, each mimic joint set to
    /// `multiplier * q_leader + offset`.
    pub fn movable_from_actuated(&self, q_actuated: &[f64]) -> Result<Vec<f64>, RobotError> {
        self.check_count("actuated joints", q_actuated.len(), &self.actuated)?;
        let mut by_joint = vec![0.0; self.joints.len()];
        for (&j, &q) in self.actuated.iter().zip(q_actuated) {
            by_joint[j] = q;
        }
        Ok(self
            .movable
            .iter()
            .map(|&j| match self.joints[j].mimic {
                Some(m) => m.multiplier * by_joint[m.leader] + m.offset,
                None => by_joint[j],
            })
            .collect())
    }

    /// Checks that every actuated value is finite and inside its joint's position limits.
    pub fn check_actuated(&self, q_actuated: &[f64]) -> Result<(), RobotError> {
        self.check_count("actuated joints", q_actuated.len(), &self.actuated)?;
        for (&j, &q) in self.actuated.iter().zip(q_actuated) {
            self.check_value(j, q)?;
        }
        Ok(())
    }

    /// Checks one joint value: finite and within the position limits.
    pub(crate) fn check_value(&self, joint: usize, value: f64) -> Result<(), RobotError> {
        let j = &self.joints[joint];
        if !value.is_finite() {
            return Err(RobotError::NonFiniteJoint {
                joint: j.name.clone(),
                value,
            });
        }
        if !j.limits.contains(value) {
            return Err(RobotError::JointOutOfLimits {
                joint: j.name.clone(),
                value,
                lower: j.limits.lower.unwrap_or(f64::NEG_INFINITY),
                upper: j.limits.upper.unwrap_or(f64::INFINITY),
                unit: j.kind.unit(),
            });
        }
        Ok(())
    }

    pub(crate) fn check_count(
        &self,
        what: &str,
        found: usize,
        joints: &[usize],
    ) -> Result<(), RobotError> {
        if found == joints.len() {
            return Ok(());
        }
        Err(RobotError::JointCount {
            what: format!("{}: {what}", self.source_name),
            expected: joints.len(),
            found,
            names: joints
                .iter()
                .map(|&j| self.joints[j].name.as_str())
                .collect::<Vec<_>>()
                .join(", "),
        })
    }

    /// Forward kinematics of the whole tree with every movable joint set independently (mimic
    /// couplings *not* applied, as in pybullet's reference): `root_from_link` for each link.
    /// Values need only be finite; limits are not checked (use [`Self::check_actuated`]).
    pub fn link_poses_movable(&self, q_movable: &[f64]) -> Result<LinkPoses, RobotError> {
        self.check_count("movable joints", q_movable.len(), &self.movable)?;
        for (&j, &q) in self.movable.iter().zip(q_movable) {
            if !q.is_finite() {
                return Err(RobotError::NonFiniteJoint {
                    joint: self.joints[j].name.clone(),
                    value: q,
                });
            }
        }
        Ok(LinkPoses {
            root_from_link: self.kin.link_poses(q_movable),
        })
    }

    /// Forward kinematics from the actuated joints, mimic joints following their leaders:
    /// `root_from_link` for each link.
    pub fn link_poses(&self, q_actuated: &[f64]) -> Result<LinkPoses, RobotError> {
        let q_movable = self.movable_from_actuated(q_actuated)?;
        self.link_poses_movable(&q_movable)
    }

    /// The links from the root down to `link` (both included), as indices into [`Self::links`].
    pub fn path_from_root(&self, link: usize) -> Vec<usize> {
        let mut path = vec![link];
        let mut current = link;
        while let Some(j) = self.links[current].parent_joint {
            current = self.joints[j].parent_link;
            path.push(current);
        }
        path.reverse();
        path
    }
}

/// `base_from_tip` from two root-frame poses: `base_from_root * root_from_tip`.
pub fn relative_pose(
    root_from_base: &Isometry3<f64>,
    root_from_tip: &Isometry3<f64>,
) -> Isometry3<f64> {
    root_from_base.inverse() * root_from_tip
}
