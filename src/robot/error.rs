//! Errors of the robot layer. Each names the file (or the model it came from), the element, the
//! value found and what was expected, so that a user can fix the URDF or the command line.

use std::path::PathBuf;

/// Why a URDF could not be loaded, or why a kinematic query was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RobotError {
    /// The file could not be read.
    #[error("{}: cannot read the URDF: {message}", path.display())]
    Io { path: PathBuf, message: String },
    /// The text is not well-formed XML or does not have the URDF's structure (urdf-rs's message,
    /// which gives the line and column).
    #[error("{source_name}: not a readable URDF: {message}")]
    Parse {
        source_name: String,
        message: String,
    },
    /// The URDF is well-formed but not a valid robot: not a tree, duplicate names, a joint whose
    /// parent or child link is not declared, a missing limit, a non-finite number.
    #[error("{source_name}: {element}: {problem}")]
    Invalid {
        source_name: String,
        /// The element at fault, e.g. `joint "elbow_joint"` or `link "tool0"`.
        element: String,
        problem: String,
    },
    /// A URDF feature the robot layer does not model (floating, planar and spherical joints, a
    /// mimic of a mimic joint).
    #[error("{source_name}: {element}: not supported: {what}")]
    Unsupported {
        source_name: String,
        element: String,
        what: String,
    },
    /// A link name that the model does not have.
    #[error("{source_name}: no link named {name:?}; the links are: {known}")]
    UnknownLink {
        source_name: String,
        name: String,
        known: String,
    },
    /// A joint name (from a configuration or the command line) that the model does not have.
    #[error("{source_name}: no joint named {name:?}; the joints are: {known}")]
    UnknownJoint {
        source_name: String,
        name: String,
        known: String,
    },
    /// `tip` is not below `base` in the kinematic tree, so there is no serial chain between them.
    #[error("{source_name}: link {tip:?} is not below link {base:?}, so they do not bound a serial chain (the path from the root to {tip:?} is: {path})")]
    NotAChain {
        source_name: String,
        base: String,
        tip: String,
        path: String,
    },
    /// A vector of joint values has the wrong length.
    #[error("{what}: expected {expected} joint values ({names}), found {found}")]
    JointCount {
        what: String,
        expected: usize,
        found: usize,
        names: String,
    },
    /// A joint value is NaN or infinite.
    #[error("joint {joint:?}: value {value} is not finite")]
    NonFiniteJoint { joint: String, value: f64 },
    /// A joint value lies outside the URDF's position limits.
    #[error("joint {joint:?}: {value} is outside its limits [{lower}, {upper}] ({unit})")]
    JointOutOfLimits {
        joint: String,
        value: f64,
        lower: f64,
        upper: f64,
        unit: &'static str,
    },
    /// A pose given to a solver is not usable (non-finite entries).
    #[error("target pose is not finite: {0}")]
    BadTarget(String),
}

impl RobotError {
    pub(crate) fn invalid(
        source_name: &str,
        element: impl Into<String>,
        problem: impl Into<String>,
    ) -> Self {
        RobotError::Invalid {
            source_name: source_name.to_owned(),
            element: element.into(),
            problem: problem.into(),
        }
    }
}
