//! The one boundary with the `k` kinematics crate.
//!
//! `k` 0.32 is built on nalgebra 0.30 while the rest of the crate uses nalgebra 0.33: every
//! conversion between the two happens here, and no `k` or nalgebra 0.30 type leaves this module.
//!
//! The `k` chains are built from our own [`Joint`]s (origin, axis, kind, limits) rather than from
//! `urdf_rs::Robot`, so that the model is validated once (a tree, mimic leaders that exist, ...)
//! before `k` sees it: `k`'s own URDF conversion panics on a missing mimic leader and silently
//! keeps the last of two parents. Mimic couplings are applied by us
//! ([`super::model::RobotModel::movable_from_actuated`]): `k` propagates them only through its
//! limit-checked setter, which fails on the first out-of-range mimic value and is not the setter a
//! solver loop wants; here every movable joint is set with `set_joint_positions_unchecked`.
//!
//! `k`'s nodes sit behind `Arc<Mutex<..>>` and hold their FK results in caches, so a chain is
//! stateful: each of our wrappers keeps its chain behind one more `Mutex` so that a whole
//! "set positions, update transforms, read" sequence is atomic when the model is shared.

use std::sync::{Mutex, MutexGuard};

use k::nalgebra as kna;
use k::InverseKinematicsSolver;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};

use super::model::{Joint, JointKind};

/// nalgebra 0.30 (k) → 0.33.
fn iso_from_k(iso: &kna::Isometry3<f64>) -> Isometry3<f64> {
    let t = &iso.translation.vector;
    let q = iso.rotation.quaternion();
    Isometry3::from_parts(
        Translation3::new(t.x, t.y, t.z),
        UnitQuaternion::new_unchecked(Quaternion::new(q.w, q.i, q.j, q.k)),
    )
}

/// nalgebra 0.33 → 0.30 (k).
fn iso_to_k(iso: &Isometry3<f64>) -> kna::Isometry3<f64> {
    let t = &iso.translation.vector;
    let q = iso.rotation.quaternion();
    kna::Isometry3::from_parts(
        kna::Translation3::new(t.x, t.y, t.z),
        kna::UnitQuaternion::new_unchecked(kna::Quaternion::new(q.w, q.i, q.j, q.k)),
    )
}

fn vec_to_k(v: &Vector3<f64>) -> kna::Unit<kna::Vector3<f64>> {
    kna::Unit::new_unchecked(kna::Vector3::new(v.x, v.y, v.z))
}

/// A `k` node for one of our joints.
fn node_for(joint: &Joint) -> k::Node<f64> {
    let joint_type = match joint.kind {
        JointKind::Fixed => k::JointType::Fixed,
        JointKind::Revolute | JointKind::Continuous => k::JointType::Rotational {
            axis: vec_to_k(&joint.axis),
        },
        JointKind::Prismatic => k::JointType::Linear {
            axis: vec_to_k(&joint.axis),
        },
    };
    let limits = match (joint.limits.lower, joint.limits.upper) {
        (Some(lower), Some(upper)) if joint.kind.is_movable() => {
            Some(k::joint::Range::new(lower, upper))
        }
        _ => None,
    };
    k::NodeBuilder::new()
        .name(&joint.name)
        .joint_type(joint_type)
        .limits(limits)
        .origin(iso_to_k(&joint.parent_from_joint))
        .into_node()
}

fn lock(chain: &Mutex<k::Chain<f64>>) -> MutexGuard<'_, k::Chain<f64>> {
    // A poisoned lock only means another thread panicked between "set" and "read"; the next
    // call sets every joint again, so the chain's state is still usable.
    chain
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// The whole tree as a `k::Chain`.
#[derive(Debug)]
pub(crate) struct KinTree {
    chain: Mutex<k::Chain<f64>>,
    /// For each movable node of the `k` chain (in `k`'s order), the slot in our movable-joint
    /// vector that holds its value.
    slot_of_k_movable: Vec<usize>,
    /// For each of our links, the index of its node in `k`'s node order (the root node for the
    /// root link, else the node of its parent joint).
    node_of_link: Vec<usize>,
}

impl KinTree {
    /// Builds the `k` tree. `joints` must form a validated tree rooted at `root_link` over
    /// `link_count` links; `movable` lists the movable joints in our slot order.
    pub(crate) fn new(
        joints: &[Joint],
        link_count: usize,
        root_link: usize,
        movable: &[usize],
    ) -> Self {
        let root = k::NodeBuilder::new().name("root").into_node();
        let nodes: Vec<k::Node<f64>> = joints.iter().map(node_for).collect();
        // node of each link: None until set
        let mut link_node: Vec<Option<k::Node<f64>>> = vec![None; link_count];
        link_node[root_link] = Some(root.clone());
        for (j, joint) in joints.iter().enumerate() {
            link_node[joint.child_link] = Some(nodes[j].clone());
        }
        for (j, joint) in joints.iter().enumerate() {
            if let Some(parent) = &link_node[joint.parent_link] {
                nodes[j].set_parent(parent);
            }
        }
        let chain = k::Chain::from_root(root);
        let order: Vec<k::Node<f64>> = chain.iter().cloned().collect();
        let position_of = |node: &k::Node<f64>| order.iter().position(|n| n == node).unwrap_or(0);
        let node_of_link = link_node
            .iter()
            .map(|n| n.as_ref().map_or(0, position_of))
            .collect();
        let mut slot_of_k_movable = Vec::new();
        for node in &order {
            if let Some(j) = nodes.iter().position(|n| n == node) {
                if joints[j].kind.is_movable() {
                    slot_of_k_movable.push(movable.iter().position(|&m| m == j).unwrap_or(0));
                }
            }
        }
        KinTree {
            chain: Mutex::new(chain),
            slot_of_k_movable,
            node_of_link,
        }
    }

    /// `root_from_link` for every link, with the movable joints at `q_movable` (our slot order).
    pub(crate) fn link_poses(&self, q_movable: &[f64]) -> Vec<Isometry3<f64>> {
        let positions: Vec<f64> = self
            .slot_of_k_movable
            .iter()
            .map(|&s| q_movable.get(s).copied().unwrap_or(0.0))
            .collect();
        let chain = lock(&self.chain);
        chain.set_joint_positions_unchecked(&positions);
        let transforms = chain.update_transforms();
        self.node_of_link
            .iter()
            .map(|&n| {
                transforms
                    .get(n)
                    .map_or_else(Isometry3::identity, iso_from_k)
            })
            .collect()
    }
}

/// A serial path of joints (from the joint below a base link down to a tip link) as a `k::Chain`
/// whose first node is its root, so that its world frame is the base link's frame.
#[derive(Debug)]
pub(crate) struct KinPath {
    chain: Mutex<k::Chain<f64>>,
}

impl KinPath {
    /// `path` lists our joints from the base down to the tip.
    pub(crate) fn new(joints: &[Joint], path: &[usize]) -> Self {
        let nodes: Vec<k::Node<f64>> = path.iter().map(|&j| node_for(&joints[j])).collect();
        for pair in nodes.windows(2) {
            pair[1].set_parent(&pair[0]);
        }
        let root = nodes
            .first()
            .cloned()
            .unwrap_or_else(|| k::NodeBuilder::new().name("base").into_node());
        KinPath {
            chain: Mutex::new(k::Chain::from_root(root)),
        }
    }

    /// `base_from_frame` after each joint of the path (the joint's child-link frame), with the
    /// path's movable joints at `q_path_movable` (path order).
    pub(crate) fn frames(&self, q_path_movable: &[f64], out: &mut Vec<Isometry3<f64>>) {
        let chain = lock(&self.chain);
        chain.set_joint_positions_unchecked(q_path_movable);
        out.clear();
        out.extend(chain.update_transforms().iter().map(iso_from_k));
    }
}

/// `k`'s own Jacobian IK solver (`k::JacobianIkSolver`) on a serial path without mimic joints,
/// kept for the benchmark's side-by-side comparison.
pub struct KJacobianSolver {
    chain: Mutex<k::SerialChain<f64>>,
    solver: k::JacobianIkSolver<f64>,
}

impl std::fmt::Debug for KJacobianSolver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("KJacobianSolver")
            .field("solver", &self.solver)
            .finish()
    }
}

impl KJacobianSolver {
    /// `position_tolerance_m` and `rotation_tolerance_rad` are `k`'s `allowable_target_distance`
    /// and `allowable_target_angle`; `max_iterations` its `num_max_try`. `k`'s step multiplier is
    /// 0.5, its default in the examples.
    pub(crate) fn new(
        joints: &[Joint],
        path: &[usize],
        position_tolerance_m: f64,
        rotation_tolerance_rad: f64,
        max_iterations: usize,
    ) -> Self {
        let KinPath { chain } = KinPath::new(joints, path);
        let chain = chain.into_inner().unwrap_or_else(|p| p.into_inner());
        KJacobianSolver {
            chain: Mutex::new(k::SerialChain::new_unchecked(chain)),
            solver: k::JacobianIkSolver::new(
                position_tolerance_m,
                rotation_tolerance_rad,
                0.5,
                max_iterations,
            ),
        }
    }

    /// Solves from `seed` (path's movable joints) for `base_from_tip`; `None` when `k` reports no
    /// convergence (or any other error).
    pub fn solve(&self, base_from_tip: &Isometry3<f64>, seed: &[f64]) -> Option<Vec<f64>> {
        let chain = self.chain.lock().unwrap_or_else(|p| p.into_inner());
        chain.set_joint_positions_clamped(seed);
        let target = iso_to_k(base_from_tip);
        match self.solver.solve(&chain, &target) {
            Ok(()) => Some(chain.joint_positions()),
            Err(_) => None,
        }
    }
}
