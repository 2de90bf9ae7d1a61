//! Closed-form inverse kinematics of Universal-Robots-type arms (6R: shoulder pan, three
//! parallel axes, two wrist axes), all 8 branches.
//!
//! ## The DH model
//! UR's published Denavit-Hartenberg table: `A_i(theta_i) = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)`
//! with `d = (d1, 0, 0, d4, d5, d6)`, `a = (0, -a2, -a3, 0, 0, 0)`, `alpha = (pi/2, 0, 0, pi/2,
//! -pi/2, 0)`, so `dh0_from_dh6 = A1 A2 A3 A4 A5 A6` ([`UrGeometry::fk_dh`]).
//!
//! ## Solving `dh0_from_dh6 = T` (derivation)
//! Let `p = T`'s translation, `x6, y6, z6` its rotation columns, `z1 = (sin th1, -cos th1, 0)` the
//! axis of joints 2-4 in frame 0. Joints 2, 3, 4 are parallel, so every frame from 1 to 5 keeps the
//! same offset along `z1`: the wrist centre `p5 = p - d6 z6` satisfies `p5 . z1 = d4`, giving
//! `th1 = atan2(p5y, p5x) + asin(d4 / r)` or `atan2(p5y, p5x) + pi - asin(d4 / r)` with
//! `r = |p5_xy|` (none if `r < |d4|`). In frame 4 the axis `z1` is `(0, 1, 0)` and `z5 =
//! (-sin th5, cos th5, 0)`, so `p . z1 = d4 + d6 cos th5`: `th5 = +-acos((p . z1 - d4) / d6)`.
//! Expressing `z1` in frame 6 gives `(sin th5 cos th6, -sin th5 sin th6, cos th5) = (x6 . z1,
//! y6 . z1, z6 . z1)`, so `th6 = atan2(-(y6 . z1) / sin th5, (x6 . z1) / sin th5)` (free when
//! `sin th5 = 0`: the current value is kept). Then `A1^-1 T A6^-1 A5^-1 = A2 A3 A4` is a planar
//! 3R arm: its translation is `(-a2 c2 - a3 c23, -a2 s2 - a3 s23, d4)`, so
//! `cos th3 = (x^2 + y^2 - a2^2 - a3^2) / (2 a2 a3)`, `th3 = +-acos(..)`,
//! `th2 = atan2(y, x) - atan2(-a3 sin th3, -a2 - a3 cos th3)`, and its rotation is
//! `Rz(th2 + th3 + th4) Rx(pi/2)`, giving `th4`. Two choices each for `th1`, `th5`, `th3`: 8
//! branches.
//!
//! ## From the DH frames to the URDF's (derived, then verified by FK)
//! The URDF's links are not the DH frames. [`UrSolver::new`] derives the two fixed transforms
//! `base_from_dh0` and `dh6_from_tip` with `base_from_tip(q) = base_from_dh0 * dh0_from_dh6(q) *
//! dh6_from_tip` from the URDF itself: `dh0` has its z along joint 1's axis, its origin `d1` below
//! the point where axes 1 and 2 meet, and its x along the x of joint 1's frame at `q = 0` turned by
//! a multiple of 90 degrees about z (this takes the URDF's base yaw convention: for the ROS 2 /
//! airo-models UR5e the result is `base_link_inertia`, i.e. `base_link` turned by pi; for the old
//! ros-industrial UR5 `base_link` turned by pi as well), and `dh6_from_tip` then follows from the
//! zero configuration (for `tool0` of both files it is the identity: `tool0` is DH frame 6). The
//! joint values are the DH angles, no offsets or sign flips: this and the 90-degree choice are
//! *verified* on random configurations (position within 1e-9 m, rotation within 1e-9 rad) and
//! the solver is refused if they do not hold.

use std::f64::consts::{FRAC_PI_2, PI, TAU};

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::chain::{FkScratch, KinematicChain};
use super::error::RobotError;
use super::ik::{check_target, not_found, FailedConstraint, IkError, IkFailure, IkSolution};
use super::model::JointKind;

/// Link lengths of a UR arm (m), as in Universal Robots' DH table (`a2`, `a3` given as positive
/// lengths; the table's `a` entries are `-a2`, `-a3`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UrGeometry {
    pub d1_m: f64,
    pub a2_m: f64,
    pub a3_m: f64,
    pub d4_m: f64,
    pub d5_m: f64,
    pub d6_m: f64,
}

impl UrGeometry {
    /// UR5e (e-Series).
    pub const UR5E: UrGeometry = UrGeometry {
        d1_m: 0.1625,
        a2_m: 0.425,
        a3_m: 0.3922,
        d4_m: 0.1333,
        d5_m: 0.0997,
        d6_m: 0.0996,
    };
    /// UR5 (CB-series).
    pub const UR5: UrGeometry = UrGeometry {
        d1_m: 0.089159,
        a2_m: 0.425,
        a3_m: 0.39225,
        d4_m: 0.10915,
        d5_m: 0.09465,
        d6_m: 0.0823,
    };
    /// The presets [`UrSolver::detect`] tries, with their names.
    pub const PRESETS: [(&'static str, UrGeometry); 2] = [("UR5e", Self::UR5E), ("UR5", Self::UR5)];

    fn a(&self) -> [f64; 6] {
        [0.0, -self.a2_m, -self.a3_m, 0.0, 0.0, 0.0]
    }

    fn d(&self) -> [f64; 6] {
        [self.d1_m, 0.0, 0.0, self.d4_m, self.d5_m, self.d6_m]
    }

    /// `dh(i-1)_from_dh(i) = Rz(theta) Tz(d) Tx(a) Rx(alpha)` for joint `i` (0-based).
    fn link(&self, i: usize, theta: f64) -> Isometry3<f64> {
        const ALPHA: [f64; 6] = [FRAC_PI_2, 0.0, 0.0, FRAC_PI_2, -FRAC_PI_2, 0.0];
        let a = self.a()[i];
        let d = self.d()[i];
        let (s, c) = theta.sin_cos();
        Isometry3::from_parts(
            Translation3::new(a * c, a * s, d),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), theta)
                * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), ALPHA[i]),
        )
    }

    /// Forward kinematics of the DH model, `dh0_from_dh6(theta)`.
    pub fn fk_dh(&self, theta: &[f64; 6]) -> Isometry3<f64> {
        (0..6).fold(Isometry3::identity(), |acc, i| acc * self.link(i, theta[i]))
    }

    /// All solutions of `dh0_from_dh6(theta) = t` (up to 8), angles in (-pi, pi]. `theta6_free`
    /// is used for the wrist-singular case (`sin th5 = 0`), where only `th4 + th6` (or their
    /// difference) is determined. Targets slightly outside the workspace (an `acos` argument past 1
    /// by less than `slack`) are solved at the boundary.
    pub fn solve_dh(&self, t: &Isometry3<f64>, theta6_free: f64, slack: f64) -> DhSolutions {
        let mut out = DhSolutions::default();
        let g = self;
        let rot = t.rotation.to_rotation_matrix();
        let m = rot.matrix();
        let x6 = m.column(0).into_owned();
        let y6 = m.column(1).into_owned();
        let z6 = m.column(2).into_owned();
        let p = t.translation.vector;
        let p5 = p - z6 * g.d6_m;
        let r = p5.x.hypot(p5.y);
        if r < g.d4_m.abs() * (1.0 - slack) || r == 0.0 {
            out.failure = Some(DhFailure::Shoulder { wrist_radius_m: r });
            return out;
        }
        let beta = (g.d4_m / r).clamp(-1.0, 1.0).asin();
        let psi = p5.y.atan2(p5.x);
        for th1 in [psi + beta, psi + PI - beta] {
            let (s1, c1) = th1.sin_cos();
            let z1 = Vector3::new(s1, -c1, 0.0);
            let c5 = (p.dot(&z1) - g.d4_m) / g.d6_m;
            if c5.abs() > 1.0 + slack {
                out.note(DhFailure::Wrist { cos_theta5: c5 });
                continue;
            }
            let base5 = c5.clamp(-1.0, 1.0).acos();
            for th5 in [base5, -base5] {
                let s5 = th5.sin();
                let th6 = if s5.abs() < 1e-12 {
                    theta6_free
                } else {
                    (-(y6.dot(&z1)) / s5).atan2(x6.dot(&z1) / s5)
                };
                let t14 = g.link(0, th1).inverse()
                    * t
                    * g.link(5, th6).inverse()
                    * g.link(4, th5).inverse();
                let (x, y) = (t14.translation.vector.x, t14.translation.vector.y);
                let (a2, a3) = (-g.a2_m, -g.a3_m);
                let c3 = (x * x + y * y - a2 * a2 - a3 * a3) / (2.0 * a2 * a3);
                if c3.abs() > 1.0 + slack {
                    out.note(DhFailure::Elbow { cos_theta3: c3 });
                    continue;
                }
                let base3 = c3.clamp(-1.0, 1.0).acos();
                let r14 = t14.rotation.to_rotation_matrix();
                let th234 = r14[(1, 0)].atan2(r14[(0, 0)]);
                for th3 in [base3, -base3] {
                    let th2 = y.atan2(x) - (a3 * th3.sin()).atan2(a2 + a3 * th3.cos());
                    let th4 = th234 - th2 - th3;
                    out.solutions
                        .push([th1, th2, th3, th4, th5, th6].map(wrap_angle));
                }
            }
        }
        out
    }
}

/// Why the DH equations have no solution (the first reason met).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DhFailure {
    /// The wrist centre is closer to joint 1's axis than the shoulder offset `d4`.
    Shoulder { wrist_radius_m: f64 },
    /// `|cos th5| > 1`: the tool axis cannot be reached from the wrist.
    Wrist { cos_theta5: f64 },
    /// `|cos th3| > 1`: the wrist is out of the elbow's reach.
    Elbow { cos_theta3: f64 },
}

/// The solutions of [`UrGeometry::solve_dh`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DhSolutions {
    pub solutions: Vec<[f64; 6]>,
    pub failure: Option<DhFailure>,
}

impl DhSolutions {
    fn note(&mut self, f: DhFailure) {
        if self.failure.is_none() {
            self.failure = Some(f);
        }
    }
}

/// Angle in (-pi, pi].
fn wrap_angle(a: f64) -> f64 {
    let w = a.rem_euclid(TAU);
    if w > PI {
        w - TAU
    } else {
        w
    }
}

/// Why a chain cannot use the closed form.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum UrError {
    /// Not 6 revolute joints in a row without mimic couplings.
    #[error("chain {base} -> {tip} is not a UR-type arm: {reason}")]
    NotUrChain {
        base: String,
        tip: String,
        reason: String,
    },
    /// The DH model with this geometry does not reproduce the URDF's FK.
    #[error("chain {base} -> {tip} does not match the UR DH model with d1={d1_m} a2={a2_m} a3={a3_m} d4={d4_m} d5={d5_m} d6={d6_m}: FK differs by up to {position_error_m:.3e} m / {rotation_error_rad:.3e} rad (tolerance 1e-9)")]
    GeometryMismatch {
        base: String,
        tip: String,
        d1_m: f64,
        a2_m: f64,
        a3_m: f64,
        d4_m: f64,
        d5_m: f64,
        d6_m: f64,
        position_error_m: f64,
        rotation_error_rad: f64,
    },
}

/// The closed-form solver for one UR-type chain.
#[derive(Debug)]
pub struct UrSolver<'a> {
    chain: &'a KinematicChain,
    geometry: UrGeometry,
    base_from_dh0: Isometry3<f64>,
    dh6_from_tip: Isometry3<f64>,
    /// Acceptance of a branch: FK error of the DH model against the target (m, rad).
    tolerance: f64,
}

impl<'a> UrSolver<'a> {
    /// Derives the DH-to-URDF mapping for `chain` with `geometry` and verifies it by FK (see the
    /// module doc).
    pub fn new(chain: &'a KinematicChain, geometry: UrGeometry) -> Result<Self, UrError> {
        let not_ur = |reason: String| UrError::NotUrChain {
            base: chain.base_link().to_owned(),
            tip: chain.tip_link().to_owned(),
            reason,
        };
        if chain.dof() != 6 {
            return Err(not_ur(format!("{} joints, expected 6", chain.dof())));
        }
        if !chain.is_simple() {
            return Err(not_ur(
                "a mimic joint or joints out of URDF order on the path".to_owned(),
            ));
        }
        if let Some(k) = chain
            .joint_kinds()
            .iter()
            .find(|k| **k == JointKind::Prismatic)
        {
            return Err(not_ur(format!(
                "a {k:?} joint, expected revolute joints only"
            )));
        }
        let zero = [0.0; 6];
        let axes = chain.joint_axes(&zero);
        let [(f1, w1), (f2, w2), ..] = axes.as_slice() else {
            return Err(not_ur("fewer than two joint axes".to_owned()));
        };
        // the point on axis 1 nearest axis 2 (they meet on UR arms)
        let o1 = f1.translation.vector;
        let o2 = f2.translation.vector;
        let c = w1.dot(w2);
        let denom = 1.0 - c * c;
        if denom < 1e-9 {
            return Err(not_ur("joint axes 1 and 2 are parallel".to_owned()));
        }
        let d = o2 - o1;
        let t = (d.dot(w1) - d.dot(w2) * c) / denom;
        let shoulder = o1 + w1.into_inner() * t;
        // frame with z along axis 1 and x from joint 1's frame
        let align = UnitQuaternion::rotation_between(
            &Vector3::z(),
            &(f1.rotation.inverse() * w1.into_inner()),
        )
        .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI));
        let rot0 = f1.rotation * align;
        let mut rng = ChaCha8Rng::seed_from_u64(0x00de_5eed);
        let samples: Vec<Vec<f64>> = (0..16)
            .map(|_| chain.random_configuration(&mut rng))
            .collect();
        let mut worst = (f64::INFINITY, f64::INFINITY);
        for quarter in 0..4 {
            let yaw =
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), quarter as f64 * FRAC_PI_2);
            let rotation = rot0 * yaw;
            let origin = shoulder - (rotation * Vector3::z()) * geometry.d1_m;
            let base_from_dh0 = Isometry3::from_parts(Translation3::from(origin), rotation);
            let Ok(base_from_tip0) = chain.fk(&zero) else {
                continue;
            };
            let dh6_from_tip =
                (base_from_dh0 * geometry.fk_dh(&[0.0; 6])).inverse() * base_from_tip0;
            let mut err = (0.0f64, 0.0f64);
            for q in &samples {
                let Ok(urdf) = chain.fk(q) else { continue };
                let theta = [q[0], q[1], q[2], q[3], q[4], q[5]];
                let dh = base_from_dh0 * geometry.fk_dh(&theta) * dh6_from_tip;
                err.0 = err
                    .0
                    .max((urdf.translation.vector - dh.translation.vector).norm());
                err.1 = err.1.max(urdf.rotation.angle_to(&dh.rotation));
            }
            if err.0 < 1e-9 && err.1 < 1e-9 {
                return Ok(UrSolver {
                    chain,
                    geometry,
                    base_from_dh0,
                    dh6_from_tip,
                    tolerance: 1e-8,
                });
            }
            if err.0 < worst.0 {
                worst = err;
            }
        }
        Err(UrError::GeometryMismatch {
            base: chain.base_link().to_owned(),
            tip: chain.tip_link().to_owned(),
            d1_m: geometry.d1_m,
            a2_m: geometry.a2_m,
            a3_m: geometry.a3_m,
            d4_m: geometry.d4_m,
            d5_m: geometry.d5_m,
            d6_m: geometry.d6_m,
            position_error_m: worst.0,
            rotation_error_rad: worst.1,
        })
    }

    /// Tries the [`UrGeometry::PRESETS`]; returns the solver and the preset's name.
    pub fn detect(chain: &'a KinematicChain) -> Result<(Self, &'static str), UrError> {
        let mut last = None;
        for (name, g) in UrGeometry::PRESETS {
            match Self::new(chain, g) {
                Ok(s) => return Ok((s, name)),
                Err(e @ UrError::NotUrChain { .. }) => return Err(e),
                Err(e) => last = Some(e),
            }
        }
        Err(last.unwrap_or_else(|| UrError::NotUrChain {
            base: chain.base_link().to_owned(),
            tip: chain.tip_link().to_owned(),
            reason: "no preset".to_owned(),
        }))
    }

    pub fn geometry(&self) -> &UrGeometry {
        &self.geometry
    }

    /// The derived `base_from_dh0` (see the module doc).
    pub fn base_from_dh0(&self) -> &Isometry3<f64> {
        &self.base_from_dh0
    }

    /// The derived `dh6_from_tip` (see the module doc).
    pub fn dh6_from_tip(&self) -> &Isometry3<f64> {
        &self.dh6_from_tip
    }

    /// All branches for `base_from_tip = target`, as URDF joint values in (-pi, pi] (limits not
    /// applied; whole turns not chosen). `theta6_free` fills joint 6 at a wrist singularity.
    pub fn solve_all(&self, target: &Isometry3<f64>, theta6_free: f64) -> DhSolutions {
        let t06 = self.base_from_dh0.inverse() * target * self.dh6_from_tip.inverse();
        self.geometry.solve_dh(&t06, theta6_free, 1e-12)
    }

    /// The branch nearest `current` (Euclidean distance over the joints, each joint moved by
    /// whole turns to its nearest equivalent within limits) that respects the limits and
    /// reproduces the target within 1e-8 m / 1e-8 rad. Errors say which constraint failed: out
    /// of reach (with the closest boundary pose's error) or joint limits (with the joints that
    /// block each branch).
    pub fn solve(&self, target: &Isometry3<f64>, current: &[f64]) -> Result<IkSolution, IkError> {
        let ranked = self.ranked(target, current)?;
        match ranked.first() {
            Some(q) => Ok(self.solution(q, target, ranked.len())),
            None => Err(IkError::Input(RobotError::BadTarget(
                "no branch".to_owned(),
            ))),
        }
    }

    /// Every valid branch (inside the limits, reproducing the target), nearest `current` first;
    /// errors as [`Self::solve`]. A caller that must also avoid collisions tries them in order.
    pub fn solve_ranked(
        &self,
        target: &Isometry3<f64>,
        current: &[f64],
    ) -> Result<Vec<IkSolution>, IkError> {
        let ranked = self.ranked(target, current)?;
        Ok(ranked
            .iter()
            .map(|q| self.solution(q, target, ranked.len()))
            .collect())
    }

    fn solution(&self, q: &[f64; 6], target: &Isometry3<f64>, branches: usize) -> IkSolution {
        // the errors reported are the URDF's (through `k`), not the DH model's
        let tip = self.chain.fk_with(q, &mut FkScratch::default());
        IkSolution {
            joints: q.to_vec(),
            position_error_m: (tip.translation.vector - target.translation.vector).norm(),
            rotation_error_rad: tip.rotation.angle_to(&target.rotation),
            attempts: 1,
            iterations: branches,
        }
    }

    /// The valid branches sorted by distance to `current` (never empty on `Ok`).
    fn ranked(&self, target: &Isometry3<f64>, current: &[f64]) -> Result<Vec<[f64; 6]>, IkError> {
        self.chain.check(current)?;
        check_target(target)?;
        let t06 = self.base_from_dh0.inverse() * target * self.dh6_from_tip.inverse();
        let sols = self
            .geometry
            .solve_dh(&t06, current.get(5).copied().unwrap_or(0.0), 1e-12);
        let limits = self.chain.limits();
        let mut valid: Vec<([f64; 6], f64)> = Vec::new();
        let mut blocked: Vec<(String, &'static str)> = Vec::new();
        let mut reproduced = 0usize;
        for theta in &sols.solutions {
            // accuracy of this branch in the DH frame
            let dh = self.geometry.fk_dh(theta);
            let pe = (dh.translation.vector - t06.translation.vector).norm();
            let re = dh.rotation.angle_to(&t06.rotation);
            if !(pe < self.tolerance && re < self.tolerance) {
                continue;
            }
            reproduced += 1;
            let mut q = [0.0; 6];
            let mut ok = true;
            for i in 0..6 {
                let c = current[i];
                let base = theta[i] + ((c - theta[i]) / TAU).round() * TAU;
                let pick = [base, base - TAU, base + TAU]
                    .into_iter()
                    .filter(|v| limits[i].contains(*v))
                    .min_by(|a, b| (a - c).abs().total_cmp(&(b - c).abs()));
                match pick {
                    Some(v) => q[i] = v,
                    None => {
                        ok = false;
                        let side = if limits[i].upper.is_some_and(|u| theta[i] > u) {
                            "upper"
                        } else {
                            "lower"
                        };
                        let name = self.chain.joint_names()[i].clone();
                        if !blocked.iter().any(|(n, _)| *n == name) {
                            blocked.push((name, side));
                        }
                        break;
                    }
                }
            }
            if !ok {
                continue;
            }
            let dist: f64 = q.iter().zip(current).map(|(a, b)| (a - b) * (a - b)).sum();
            valid.push((q, dist));
        }
        if !valid.is_empty() {
            valid.sort_by(|a, b| a.1.total_cmp(&b.1));
            return Ok(valid.into_iter().map(|(q, _)| q).collect());
        }
        if reproduced > 0 {
            // reachable, but every branch is blocked by a joint limit
            return Err(IkError::NotFound {
                base: self.chain.base_link().to_owned(),
                tip: self.chain.tip_link().to_owned(),
                failure: Box::new(IkFailure {
                    failed: FailedConstraint::JointLimits,
                    position_error_m: 0.0,
                    rotation_error_rad: 0.0,
                    attempts: 1,
                    iterations: sols.solutions.len(),
                    elapsed_s: 0.0,
                    target_distance_m: target.translation.vector.norm(),
                    reach_bound_m: self.chain.reach_bound_m(),
                    joints_at_limits: blocked,
                    closest_joints: current.to_vec(),
                }),
            });
        }
        // unreachable: solve at the workspace boundary to say how far the target is
        let boundary =
            self.geometry
                .solve_dh(&t06, current.get(5).copied().unwrap_or(0.0), f64::INFINITY);
        let mut closest = (f64::INFINITY, f64::INFINITY, current.to_vec());
        for theta in &boundary.solutions {
            let dh = self.geometry.fk_dh(theta);
            let pe = (dh.translation.vector - t06.translation.vector).norm();
            if pe < closest.0 {
                closest = (pe, dh.rotation.angle_to(&t06.rotation), theta.to_vec());
            }
        }
        let mut err = not_found(
            self.chain,
            target,
            closest.2,
            closest.0,
            closest.1,
            1e-9,
            1e-9,
            1,
            boundary.solutions.len(),
            0.0,
        );
        if let (IkError::NotFound { failure, .. }, Some(reason)) = (&mut err, sols.failure) {
            if failure.failed != FailedConstraint::OutOfReach {
                failure.failed = match reason {
                    DhFailure::Shoulder { .. } | DhFailure::Elbow { .. } => {
                        FailedConstraint::OutOfReach
                    }
                    DhFailure::Wrist { .. } => FailedConstraint::Orientation,
                };
            }
        }
        Err(err)
    }

    /// Like [`Self::solve`] with the rotation about the tip's `axis_in_tip` free: tries the target
    /// turned about that axis in `samples` equal steps and keeps the solution nearest `current`.
    pub fn solve_free_axis(
        &self,
        target: &Isometry3<f64>,
        axis_in_tip: &nalgebra::Unit<Vector3<f64>>,
        current: &[f64],
        samples: usize,
    ) -> Result<IkSolution, IkError> {
        let mut best: Option<(IkSolution, f64)> = None;
        let mut last_err = None;
        for k in 0..samples.max(1) {
            let turn = UnitQuaternion::from_axis_angle(
                axis_in_tip,
                TAU * k as f64 / samples.max(1) as f64,
            );
            let turned = target * Isometry3::from_parts(Translation3::identity(), turn);
            match self.solve(&turned, current) {
                Ok(s) => {
                    let d: f64 = s
                        .joints
                        .iter()
                        .zip(current)
                        .map(|(a, b)| (a - b) * (a - b))
                        .sum();
                    if best.as_ref().map_or(true, |(_, bd)| d < *bd) {
                        best = Some((s, d));
                    }
                }
                Err(e @ IkError::Input(_)) => return Err(e),
                Err(e) => last_err = Some(e),
            }
        }
        match (best, last_err) {
            (Some((s, _)), _) => Ok(s),
            (None, Some(e)) => Err(e),
            (None, None) => Err(IkError::Input(RobotError::BadTarget(
                "no samples".to_owned(),
            ))),
        }
    }
}
