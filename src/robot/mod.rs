//! Layer 3: the robot. URDF models ([`urdf`], [`model`]), forward kinematics and Jacobians
//! ([`chain`], through the `k` crate behind one private boundary module), inverse kinematics
//! ([`ik`]: numeric for any chain; [`ur`]: closed form for UR arms), collision checking
//! ([`collision`], parry3d-f64), grasp candidates ([`grasp`]), trajectories ([`trajectory`]),
//! full grasp plans ([`plan`]) and hand-eye calibration ([`hand_eye`]). Uses only [`crate::geometry`]; reads URDF files itself.
//!
//! Frames: robot and mobile bases are x forward, y left, z up (REP-103); camera optical frames x
//! right, y down, z forward. Transforms are named `to_from_from`: a chain's FK is `base_from_tip`.
//! Joint values are radians (revolute, continuous) or metres (prismatic), in the URDF's order.

pub mod chain;
pub mod collision;
pub mod error;
pub mod grasp;
pub mod hand_eye;
pub mod ik;
mod kin_bridge;
pub mod model;
pub mod plan;
pub mod trajectory;
pub mod ur;
pub mod urdf;

pub use chain::{FkScratch, KinematicChain};
pub use collision::{
    AttachedNear, AttachedObject, CollisionModel, Contact, Obstacle, ObstacleShape,
};
pub use error::RobotError;
pub use grasp::{GraspCandidate, GraspConfig, GraspError, GripperSpec, LocatedObject, Rejection};
pub use ik::{FailedConstraint, IkConfig, IkError, IkFailure, IkGoal, IkSolution, NumericIk};
pub use kin_bridge::KJacobianSolver;
pub use model::{
    Collision, Joint, JointKind, JointLimits, Link, LinkPoses, Mimic, RobotModel, Shape,
};
pub use plan::{GraspPlan, PlanConfig, PlanError, Planner, RobotSetup};
pub use trajectory::{JointTrajectory, TrajectoryConfig, TrajectoryError, TrajectoryPoint};
pub use ur::{UrError, UrGeometry, UrSolver};
