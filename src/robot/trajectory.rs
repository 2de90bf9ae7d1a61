//! Time-parameterised joint trajectories through waypoints, under velocity and acceleration
//! limits, checked at every sample.
//!
//! Each segment between consecutive waypoints is a straight line in joint space,
//! `q(t) = q_a + s(t) (q_b - q_a)`, with one trapezoidal profile `s(t)` (rest to rest) shared by
//! all joints, so the joints start and stop together. The profile's peak rate and acceleration
//! are the largest that keep every joint inside its limits:
//! `s_dot_max = min_i v_i / |dq_i|`, `s_ddot_max = min_i a_i / |dq_i|`. Its duration is
//! `T = 1 / s_dot_max + s_dot_max / s_ddot_max` when the cruise phase exists
//! (`s_dot_max^2 / s_ddot_max < 1`), else `T = 2 / sqrt(s_ddot_max)` (triangular). Every waypoint is
//! reached at rest, which is what a pre-grasp -> grasp -> close -> lift sequence wants.

use serde::{Deserialize, Serialize};

use super::model::JointLimits;

/// Limits and sampling of the time parameterisation.
#[derive(Debug, Clone, PartialEq)]
pub struct TrajectoryConfig {
    /// Fraction of each URDF velocity limit to use, in (0, 1].
    pub velocity_scale: f64,
    /// Acceleration limit of every joint (rad/s^2 or m/s^2): the URDF has none.
    pub max_acceleration: f64,
    /// Velocity limit for joints whose URDF gives none (rad/s or m/s).
    pub fallback_velocity: f64,
    /// Time between samples (s); each segment's end is sampled too.
    pub sample_period_s: f64,
}

impl Default for TrajectoryConfig {
    fn default() -> Self {
        TrajectoryConfig {
            velocity_scale: 0.5,
            max_acceleration: 1.0,
            fallback_velocity: 0.5,
            sample_period_s: 0.02,
        }
    }
}

/// `builtin_interfaces/Duration` of ROS 2.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct RosDuration {
    pub sec: i32,
    pub nanosec: u32,
}

impl RosDuration {
    pub fn from_secs_f64(t_s: f64) -> Self {
        let total_ns = (t_s.max(0.0) * 1e9).round();
        let sec = (total_ns / 1e9).floor();
        RosDuration {
            sec: sec as i32,
            nanosec: (total_ns - sec * 1e9) as u32,
        }
    }

    pub fn as_secs_f64(&self) -> f64 {
        f64::from(self.sec) + f64::from(self.nanosec) * 1e-9
    }
}

/// One point of a `trajectory_msgs/JointTrajectory`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryPoint {
    pub positions: Vec<f64>,
    pub velocities: Vec<f64>,
    pub accelerations: Vec<f64>,
    pub time_from_start: RosDuration,
}

/// A `trajectory_msgs/JointTrajectory` (without header), as the ROS node sends it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JointTrajectory {
    pub joint_names: Vec<String>,
    pub points: Vec<TrajectoryPoint>,
}

impl JointTrajectory {
    /// Duration of the trajectory (s).
    pub fn duration_s(&self) -> f64 {
        self.points
            .last()
            .map_or(0.0, |p| p.time_from_start.as_secs_f64())
    }
}

/// Why a trajectory was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrajectoryError {
    #[error("trajectory: {joints} joint names but {limits} limits")]
    Mismatch { joints: usize, limits: usize },
    #[error("trajectory: waypoint {index} has {found} values, expected {expected}")]
    WaypointSize {
        index: usize,
        found: usize,
        expected: usize,
    },
    #[error("trajectory: waypoint {index}, joint {joint:?}: {value} is outside its limits [{lower}, {upper}]")]
    OutOfLimits {
        index: usize,
        joint: String,
        value: f64,
        lower: f64,
        upper: f64,
    },
    #[error("trajectory: waypoint {index}, joint {joint:?}: {value} is not finite")]
    NonFinite {
        index: usize,
        joint: String,
        value: f64,
    },
    #[error("trajectory config: {0}")]
    Config(String),
    /// A sample broke a limit (a bug guard: the parameterisation is built to stay inside).
    #[error("trajectory sample at {time_s:.3} s, joint {joint:?}: {what} {value} exceeds {limit}")]
    SampleViolation {
        time_s: f64,
        joint: String,
        what: &'static str,
        value: f64,
        limit: f64,
    },
}

/// Normalised trapezoid: `s(t)` from 0 to 1 with peak rate `v` and acceleration `a`.
#[derive(Debug, Clone, Copy)]
struct Trapezoid {
    t_acc: f64,
    duration: f64,
    v_peak: f64,
    a: f64,
}

impl Trapezoid {
    fn new(v: f64, a: f64) -> Self {
        if v * v / a >= 1.0 {
            let t_acc = (1.0 / a).sqrt();
            Trapezoid {
                t_acc,
                duration: 2.0 * t_acc,
                v_peak: a * t_acc,
                a,
            }
        } else {
            Trapezoid {
                t_acc: v / a,
                duration: 1.0 / v + v / a,
                v_peak: v,
                a,
            }
        }
    }

    /// `(s, s_dot, s_ddot)` at `t`.
    fn at(&self, t: f64) -> (f64, f64, f64) {
        let t = t.clamp(0.0, self.duration);
        if t < self.t_acc {
            (0.5 * self.a * t * t, self.a * t, self.a)
        } else if t <= self.duration - self.t_acc {
            let s_acc = 0.5 * self.a * self.t_acc * self.t_acc;
            (s_acc + self.v_peak * (t - self.t_acc), self.v_peak, 0.0)
        } else {
            let r = self.duration - t;
            (1.0 - 0.5 * self.a * r * r, self.a * r, -self.a)
        }
    }
}

/// Time-parameterises `waypoints` (rest to rest at each) for joints `names` with `limits`.
pub fn time_parameterize(
    names: &[String],
    limits: &[JointLimits],
    waypoints: &[Vec<f64>],
    config: &TrajectoryConfig,
) -> Result<JointTrajectory, TrajectoryError> {
    if names.len() != limits.len() {
        return Err(TrajectoryError::Mismatch {
            joints: names.len(),
            limits: limits.len(),
        });
    }
    if !(config.velocity_scale > 0.0 && config.velocity_scale <= 1.0) {
        return Err(TrajectoryError::Config(format!(
            "velocity_scale must be in (0, 1], found {}",
            config.velocity_scale
        )));
    }
    for (what, v) in [
        ("max_acceleration", config.max_acceleration),
        ("fallback_velocity", config.fallback_velocity),
        ("sample_period_s", config.sample_period_s),
    ] {
        if !(v > 0.0 && v.is_finite()) {
            return Err(TrajectoryError::Config(format!(
                "{what} must be a positive number, found {v}"
            )));
        }
    }
    let n = names.len();
    for (index, w) in waypoints.iter().enumerate() {
        if w.len() != n {
            return Err(TrajectoryError::WaypointSize {
                index,
                found: w.len(),
                expected: n,
            });
        }
        for ((name, lim), &value) in names.iter().zip(limits).zip(w) {
            if !value.is_finite() {
                return Err(TrajectoryError::NonFinite {
                    index,
                    joint: name.clone(),
                    value,
                });
            }
            if !lim.contains(value) {
                return Err(TrajectoryError::OutOfLimits {
                    index,
                    joint: name.clone(),
                    value,
                    lower: lim.lower.unwrap_or(f64::NEG_INFINITY),
                    upper: lim.upper.unwrap_or(f64::INFINITY),
                });
            }
        }
    }
    let v_max: Vec<f64> = limits
        .iter()
        .map(|l| l.velocity.unwrap_or(config.fallback_velocity) * config.velocity_scale)
        .collect();
    let a_max = config.max_acceleration;
    let mut points = Vec::new();
    let mut t0 = 0.0;
    if let Some(first) = waypoints.first() {
        points.push(TrajectoryPoint {
            positions: first.clone(),
            velocities: vec![0.0; n],
            accelerations: vec![0.0; n],
            time_from_start: RosDuration::from_secs_f64(0.0),
        });
    }
    for pair in waypoints.windows(2) {
        let (qa, qb) = (&pair[0], &pair[1]);
        let dq: Vec<f64> = qa.iter().zip(qb).map(|(a, b)| b - a).collect();
        let mut s_dot = f64::INFINITY;
        let mut s_ddot = f64::INFINITY;
        for (d, v) in dq.iter().zip(&v_max) {
            if d.abs() > 1e-12 {
                s_dot = s_dot.min(v / d.abs());
                s_ddot = s_ddot.min(a_max / d.abs());
            }
        }
        if !s_dot.is_finite() {
            continue; // the same waypoint twice
        }
        let profile = Trapezoid::new(s_dot, s_ddot);
        let steps = (profile.duration / config.sample_period_s).ceil().max(1.0) as usize;
        for k in 1..=steps {
            let t = (k as f64 * config.sample_period_s).min(profile.duration);
            let (s, sd, sdd) = profile.at(t);
            points.push(TrajectoryPoint {
                positions: qa.iter().zip(&dq).map(|(a, d)| a + s * d).collect(),
                velocities: dq.iter().map(|d| sd * d).collect(),
                accelerations: dq.iter().map(|d| sdd * d).collect(),
                time_from_start: RosDuration::from_secs_f64(t0 + t),
            });
        }
        // the segment ends exactly on the waypoint, at rest
        if let Some(last) = points.last_mut() {
            last.positions = qb.clone();
            last.velocities = vec![0.0; n];
        }
        t0 += profile.duration;
    }
    let trajectory = JointTrajectory {
        joint_names: names.to_vec(),
        points,
    };
    check_samples(&trajectory, limits, &v_max, a_max)?;
    Ok(trajectory)
}

/// Checks every sample against the position, velocity and acceleration limits (with 1e-9 relative
/// slack for round-off).
pub fn check_samples(
    trajectory: &JointTrajectory,
    limits: &[JointLimits],
    v_max: &[f64],
    a_max: f64,
) -> Result<(), TrajectoryError> {
    for p in &trajectory.points {
        let time_s = p.time_from_start.as_secs_f64();
        for (i, name) in trajectory.joint_names.iter().enumerate() {
            let lim = limits[i];
            let (q, v, a) = (p.positions[i], p.velocities[i], p.accelerations[i]);
            let slack = 1e-9;
            let violation = |what: &'static str, value: f64, limit: f64| {
                Err(TrajectoryError::SampleViolation {
                    time_s,
                    joint: name.clone(),
                    what,
                    value,
                    limit,
                })
            };
            if let Some(l) = lim.lower {
                if q < l - slack {
                    return violation("position", q, l);
                }
            }
            if let Some(u) = lim.upper {
                if q > u + slack {
                    return violation("position", q, u);
                }
            }
            if v.abs() > v_max[i] * (1.0 + slack) {
                return violation("speed", v.abs(), v_max[i]);
            }
            if a.abs() > a_max * (1.0 + slack) {
                return violation("acceleration", a.abs(), a_max);
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits(n: usize) -> Vec<JointLimits> {
        vec![
            JointLimits {
                lower: Some(-3.0),
                upper: Some(3.0),
                velocity: Some(1.0),
                effort: None,
            };
            n
        ]
    }

    fn names(n: usize) -> Vec<String> {
        (0..n).map(|i| format!("j{i}")).collect()
    }

    #[test]
    fn trapezoid_reaches_one_at_rest() {
        for (v, a) in [(0.5, 1.0), (10.0, 1.0), (1.0, 0.1)] {
            let p = Trapezoid::new(v, a);
            let (s, sd, _) = p.at(p.duration);
            assert!((s - 1.0).abs() < 1e-12 && sd.abs() < 1e-12);
            // continuity at the phase boundaries
            for t in [p.t_acc, p.duration - p.t_acc] {
                let (a1, _, _) = p.at(t - 1e-9);
                let (a2, _, _) = p.at(t + 1e-9);
                assert!((a1 - a2).abs() < 1e-8);
            }
        }
    }

    #[test]
    fn segments_respect_limits_and_end_on_the_waypoints() {
        let cfg = TrajectoryConfig::default();
        let w = vec![
            vec![0.0, 0.0],
            vec![1.0, -0.5],
            vec![1.0, -0.5],
            vec![-1.0, 0.2],
        ];
        let t = time_parameterize(&names(2), &limits(2), &w, &cfg).unwrap();
        // the slowest joint moves 2 rad at 0.5 rad/s cruise with 1 rad/s^2: T = 4 + 0.5 s;
        // the first segment's 1 rad: T = 2 + 0.5 s
        assert!((t.duration_s() - 7.0).abs() < 1e-6, "{}", t.duration_s());
        let ends: Vec<&TrajectoryPoint> = t
            .points
            .iter()
            .filter(|p| p.velocities.iter().all(|v| *v == 0.0))
            .collect();
        assert_eq!(ends.first().unwrap().positions, w[0]);
        assert_eq!(ends.last().unwrap().positions, w[3]);
        for pair in t.points.windows(2) {
            assert!(pair[1].time_from_start.as_secs_f64() > pair[0].time_from_start.as_secs_f64());
        }
    }

    #[test]
    fn waypoints_outside_limits_are_refused() {
        let cfg = TrajectoryConfig::default();
        let w = vec![vec![0.0], vec![3.5]];
        let e = time_parameterize(&names(1), &limits(1), &w, &cfg).unwrap_err();
        assert!(
            matches!(e, TrajectoryError::OutOfLimits { index: 1, .. }),
            "{e}"
        );
        let w = vec![vec![0.0], vec![f64::NAN]];
        assert!(time_parameterize(&names(1), &limits(1), &w, &cfg).is_err());
    }

    #[test]
    fn ros_duration_round_trips() {
        let d = RosDuration::from_secs_f64(2.5);
        assert_eq!(
            d,
            RosDuration {
                sec: 2,
                nanosec: 500_000_000
            }
        );
        assert!((d.as_secs_f64() - 2.5).abs() < 1e-12);
    }
}
