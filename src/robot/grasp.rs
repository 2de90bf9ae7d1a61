//! Grasp candidates for a parallel gripper from a located object: top-down and side approaches,
//! the opening from the object's size, a pre-grasp pose along the approach and a lift pose, and
//! the rejection of candidates whose localisation uncertainty exceeds the gripper's tolerance.
//!
//! The gripper's TCP frame (the URDF's `tcp`): z is the approach direction (from the gripper into
//! the object), y the closing direction, x = y × z. All poses are in the robot base frame
//! (x forward, y left, z up).

use nalgebra::{
    Isometry3, Matrix3, Point3, Rotation3, Translation3, Unit, UnitQuaternion, Vector3,
};
use serde::{Deserialize, Serialize};

/// A located object as perception reports it, in the (left) camera's optical frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LocatedObject {
    /// The point to grasp (the object's centre), camera frame (m).
    pub grasp_point_in_camera_m: [f64; 3],
    /// The symmetry axis of an elongated object (a cylinder), camera frame; `None` for a box.
    #[serde(default)]
    pub axis_in_camera: Option<[f64; 3]>,
    /// A box's yaw: the direction of its first edge (`size_m[0]`) about the base's vertical,
    /// measured in the base frame from its x axis (rad); `None` when unknown or for a cylinder.
    #[serde(default)]
    pub yaw_rad: Option<f64>,
    /// A box's edge lengths (first edge, second edge, height); a cylinder's (diameter, diameter,
    /// length along the axis) (m).
    pub size_m: [f64; 3],
    /// Covariance of the grasp point, camera frame (m^2), row-major.
    pub covariance_m2: [[f64; 3]; 3],
}

/// The gripper's dimensions (defaults: robot/mobile_manipulator.urdf's gripper).
#[derive(Debug, Clone, PartialEq)]
pub struct GripperSpec {
    pub max_opening_m: f64,
    /// The largest position error the gripper tolerates across its closing and approach axes (m);
    /// the thesis's gripper tolerates 10 mm.
    pub tolerance_m: f64,
    /// From the TCP back to the palm along the approach axis (m).
    pub tcp_to_palm_m: f64,
    /// From the TCP forward to the fingertips along the approach axis (m).
    pub tcp_to_fingertip_m: f64,
    /// Half the pads' extent along the TCP x axis (m).
    pub pad_half_width_m: f64,
}

impl GripperSpec {
    /// The Franka hand (80 mm stroke); pad and palm offsets approximate, from the URDF's frames
    /// (fingers 58.4 mm and the grasp target 105 mm from the hand frame).
    pub fn franka_hand() -> Self {
        GripperSpec {
            max_opening_m: 0.08,
            tolerance_m: 0.010,
            tcp_to_palm_m: 0.04,
            tcp_to_fingertip_m: 0.01,
            pad_half_width_m: 0.01,
        }
    }
}

impl Default for GripperSpec {
    fn default() -> Self {
        GripperSpec {
            max_opening_m: 0.085,
            tolerance_m: 0.010,
            tcp_to_palm_m: 0.025,
            tcp_to_fingertip_m: 0.025,
            pad_half_width_m: 0.01,
        }
    }
}

/// Settings of the candidate generation.
#[derive(Debug, Clone, PartialEq)]
pub struct GraspConfig {
    pub gripper: GripperSpec,
    /// Opening = object width + this (m).
    pub opening_margin_m: f64,
    /// How far the closed fingers squeeze below the object's width (m).
    pub squeeze_m: f64,
    /// A candidate is rejected when `sigmas * sigma` along its closing or approach axis exceeds
    /// the gripper's tolerance (2: about 95 % of the located positions are within it).
    pub uncertainty_sigmas: f64,
    /// Distance of the pre-grasp pose back along the approach (m).
    pub pre_grasp_distance_m: f64,
    /// Height of the lift pose above the grasp (m).
    pub lift_height_m: f64,
    /// Clearance kept between the gripper and the table or the object's far side (m); keep it above
    /// the planner's collision margin.
    pub clearance_m: f64,
    /// Also propose side approaches.
    pub side_grasps: bool,
}

impl Default for GraspConfig {
    fn default() -> Self {
        GraspConfig {
            gripper: GripperSpec::default(),
            opening_margin_m: 0.015,
            squeeze_m: 0.003,
            uncertainty_sigmas: 2.0,
            pre_grasp_distance_m: 0.10,
            lift_height_m: 0.10,
            clearance_m: 0.01,
            side_grasps: true,
        }
    }
}

/// A grasp candidate, poses of the TCP in the base frame.
#[derive(Debug, Clone, PartialEq)]
pub struct GraspCandidate {
    pub name: String,
    pub base_from_grasp: Isometry3<f64>,
    pub base_from_pre_grasp: Isometry3<f64>,
    pub base_from_lift: Isometry3<f64>,
    /// Opening before closing (m).
    pub opening_m: f64,
    /// Opening commanded to grasp (m).
    pub closed_opening_m: f64,
    /// A TCP axis about which the grasp may turn freely (a standing cylinder seen from above).
    pub free_axis_in_tcp: Option<Unit<Vector3<f64>>>,
    /// Standard deviation of the grasp point along the closing and approach axes (m).
    pub sigma_closing_m: f64,
    pub sigma_approach_m: f64,
}

/// A candidate that was not proposed, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Rejection {
    pub candidate: String,
    pub reason: String,
}

impl std::fmt::Display for Rejection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.candidate, self.reason)
    }
}

/// The object's data are not usable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GraspError {
    #[error("object: {field} is not finite: {value:?}")]
    NonFinite {
        field: &'static str,
        value: Vec<f64>,
    },
    #[error("object: size_m must be positive lengths, found {0:?}")]
    BadSize([f64; 3]),
    #[error("object: axis_in_camera must be a non-zero vector, found {0:?}")]
    BadAxis([f64; 3]),
    #[error("object: covariance_m2 must be symmetric positive semi-definite, found {0:?} (eigenvalues {1:?})")]
    BadCovariance([[f64; 3]; 3], [f64; 3]),
    #[error(
        "object: grasp point {grasp_z_m:.3} m high is inside the table (top at {table_z_m:.3} m)"
    )]
    InsideTable { grasp_z_m: f64, table_z_m: f64 },
    #[error(
        "object: grasp point is behind the robot (x = {x_m:.3} m in the base frame, expected > 0)"
    )]
    BehindRobot { x_m: f64 },
}

/// The object in the base frame.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectInBase {
    pub grasp_point: Point3<f64>,
    /// `base_from_object`: z the object's axis (or vertical), x its first edge.
    pub base_from_object: Isometry3<f64>,
    pub size_m: Vector3<f64>,
    pub covariance_m2: Matrix3<f64>,
    /// A cylinder (an axis was given).
    pub has_axis: bool,
    /// Its extent along the base's vertical (m).
    pub height_m: f64,
}

fn finite(field: &'static str, v: &[f64]) -> Result<(), GraspError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(GraspError::NonFinite {
            field,
            value: v.to_vec(),
        })
    }
}

impl LocatedObject {
    /// Validates the object and expresses it in the base frame.
    pub fn in_base(&self, base_from_camera: &Isometry3<f64>) -> Result<ObjectInBase, GraspError> {
        finite("grasp_point_in_camera_m", &self.grasp_point_in_camera_m)?;
        finite("size_m", &self.size_m)?;
        let cov_flat: Vec<f64> = self.covariance_m2.iter().flatten().copied().collect();
        finite("covariance_m2", &cov_flat)?;
        if let Some(a) = &self.axis_in_camera {
            finite("axis_in_camera", a)?;
        }
        if let Some(y) = self.yaw_rad {
            finite("yaw_rad", &[y])?;
        }
        if self.size_m.iter().any(|s| !(*s > 0.0)) {
            return Err(GraspError::BadSize(self.size_m));
        }
        let c = Matrix3::from_fn(|r, k| self.covariance_m2[r][k]);
        let eig = c.symmetric_eigenvalues();
        let asym = (c - c.transpose()).abs().max();
        if asym > 1e-12 * c.abs().max().max(1e-30)
            || eig.min() < -1e-12 * eig.max().abs().max(1e-30)
        {
            return Err(GraspError::BadCovariance(
                self.covariance_m2,
                [eig[0], eig[1], eig[2]],
            ));
        }
        let r = base_from_camera.rotation.to_rotation_matrix();
        let p = base_from_camera
            * Point3::new(
                self.grasp_point_in_camera_m[0],
                self.grasp_point_in_camera_m[1],
                self.grasp_point_in_camera_m[2],
            );
        let up = Vector3::z();
        let (z_obj, x_obj, has_axis) = match self.axis_in_camera {
            Some(a) => {
                let v = Vector3::new(a[0], a[1], a[2]);
                if v.norm() < 1e-9 {
                    return Err(GraspError::BadAxis(a));
                }
                let mut z = (r * v).normalize();
                if z.z < 0.0 {
                    z = -z;
                }
                let helper = if z.z.abs() > 0.9 { Vector3::x() } else { up };
                let x = helper.cross(&z).cross(&z).normalize() * -1.0;
                (z, x, true)
            }
            None => {
                let yaw = self.yaw_rad.unwrap_or(0.0);
                (up, Vector3::new(yaw.cos(), yaw.sin(), 0.0), false)
            }
        };
        let y_obj = z_obj.cross(&x_obj);
        let rot = Rotation3::from_basis_unchecked(&[x_obj, y_obj, z_obj]);
        let size = Vector3::new(self.size_m[0], self.size_m[1], self.size_m[2]);
        // vertical extent of the box / cylinder
        let height_m = if has_axis {
            size.z * z_obj.z.abs() + size.x * (1.0 - z_obj.z * z_obj.z).max(0.0).sqrt()
        } else {
            size.z
        };
        Ok(ObjectInBase {
            grasp_point: p,
            base_from_object: Isometry3::from_parts(
                Translation3::from(p.coords),
                UnitQuaternion::from_rotation_matrix(&rot),
            ),
            size_m: size,
            covariance_m2: r * c * r.transpose(),
            has_axis,
            height_m,
        })
    }
}

/// A TCP pose with z along `approach` and y along `closing` (made orthogonal to it).
fn tcp_pose(
    position: Vector3<f64>,
    approach: Vector3<f64>,
    closing: Vector3<f64>,
) -> Isometry3<f64> {
    let z = approach.normalize();
    let y = (closing - z * z.dot(&closing)).normalize();
    let x = y.cross(&z);
    Isometry3::from_parts(
        Translation3::from(position),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_basis_unchecked(&[x, y, z])),
    )
}

/// (name, approach, closing axis, width across the fingers (m), free about the approach)
type Proposal = (String, Vector3<f64>, Vector3<f64>, f64, bool);

/// Grasp candidates for `object` (in the base frame) on a table whose top is at `table_z_m`;
/// the rejected ones with their reasons. Top-down candidates come first.
pub fn grasp_candidates(
    object: &ObjectInBase,
    table_z_m: f64,
    config: &GraspConfig,
) -> (Vec<GraspCandidate>, Vec<Rejection>) {
    let g = &config.gripper;
    let p = object.grasp_point.coords;
    let r = object.base_from_object.rotation.to_rotation_matrix();
    let (x_obj, y_obj, z_obj) = (
        r.matrix().column(0).into_owned(),
        r.matrix().column(1).into_owned(),
        r.matrix().column(2).into_owned(),
    );
    let up = Vector3::z();
    let top_z = p.z + object.height_m / 2.0;
    let mut proposals: Vec<Proposal> = Vec::new();
    let down = -up;
    let standing = z_obj.z > (30f64).to_radians().cos();
    let toward = Vector3::new(p.x, p.y, 0.0);
    let toward = if toward.norm() > 1e-6 {
        toward.normalize()
    } else {
        Vector3::x()
    };
    if object.has_axis && standing {
        // any horizontal closing direction: free about the approach
        proposals.push((
            "top-down across the axis".into(),
            down,
            up.cross(&toward),
            object.size_m.x,
            true,
        ));
    } else if object.has_axis {
        let across = up.cross(&z_obj);
        proposals.push((
            "top-down across the axis".into(),
            down,
            across,
            object.size_m.x,
            false,
        ));
    } else {
        proposals.push((
            "top-down across the first edge".into(),
            down,
            x_obj,
            object.size_m.x,
            false,
        ));
        proposals.push((
            "top-down across the second edge".into(),
            down,
            y_obj,
            object.size_m.y,
            false,
        ));
    }
    if config.side_grasps && (standing || !object.has_axis) {
        let closing = up.cross(&toward);
        let width = if object.has_axis {
            object.size_m.x
        } else {
            closing.dot(&x_obj).abs() * object.size_m.x
                + closing.dot(&y_obj).abs() * object.size_m.y
        };
        proposals.push(("side, from the robot".into(), toward, closing, width, false));
    }

    let mut candidates = Vec::new();
    let mut rejected = Vec::new();
    for (name, approach, closing, width, free) in proposals {
        let sigma_c = (closing.transpose() * object.covariance_m2 * closing)[0]
            .max(0.0)
            .sqrt();
        let sigma_a = (approach.transpose() * object.covariance_m2 * approach)[0]
            .max(0.0)
            .sqrt();
        let opening = width + config.opening_margin_m;
        if opening > g.max_opening_m {
            rejected.push(Rejection {
                candidate: name,
                reason: format!(
                    "the object is {:.1} mm wide across the fingers: with the {:.1} mm margin it needs {:.1} mm, the gripper opens {:.1} mm",
                    width * 1e3,
                    config.opening_margin_m * 1e3,
                    opening * 1e3,
                    g.max_opening_m * 1e3
                ),
            });
            continue;
        }
        let k = config.uncertainty_sigmas;
        if k * sigma_c > g.tolerance_m || k * sigma_a > g.tolerance_m {
            rejected.push(Rejection {
                candidate: name,
                reason: format!(
                    "low confidence: {k} sigma of the located position is {:.1} mm along the closing axis and {:.1} mm along the approach, the gripper tolerates {:.1} mm",
                    k * sigma_c * 1e3,
                    k * sigma_a * 1e3,
                    g.tolerance_m * 1e3
                ),
            });
            continue;
        }
        let position = if approach.z < -0.5 {
            // top-down: palm above the top, fingertips above the table, else at the centre
            let z =
                p.z.max(top_z + config.clearance_m - g.tcp_to_palm_m)
                    .max(table_z_m + g.tcp_to_fingertip_m + config.clearance_m);
            Vector3::new(p.x, p.y, z)
        } else {
            // side: pads above the table, palm clear of the object's near side
            let depth = if object.has_axis {
                object.size_m.x
            } else {
                approach.dot(&x_obj).abs() * object.size_m.x
                    + approach.dot(&y_obj).abs() * object.size_m.y
            };
            let back = (depth / 2.0 + config.clearance_m - g.tcp_to_palm_m).max(0.0);
            let mut q = p - approach * back;
            q.z = q.z.max(table_z_m + g.pad_half_width_m + config.clearance_m);
            q
        };
        let grasp = tcp_pose(position, approach, closing);
        let pre = Isometry3::from_parts(
            Translation3::from(position - approach * config.pre_grasp_distance_m),
            grasp.rotation,
        );
        let lift = Isometry3::from_parts(
            Translation3::from(position + up * config.lift_height_m),
            grasp.rotation,
        );
        candidates.push(GraspCandidate {
            name,
            base_from_grasp: grasp,
            base_from_pre_grasp: pre,
            base_from_lift: lift,
            opening_m: opening,
            closed_opening_m: (width - config.squeeze_m).max(0.0),
            free_axis_in_tcp: if free { Some(Vector3::z_axis()) } else { None },
            sigma_closing_m: sigma_c,
            sigma_approach_m: sigma_a,
        });
    }
    (candidates, rejected)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera_looking_down() -> Isometry3<f64> {
        // optical z down, x along -y of the base, y along -x: a camera 0.5 m above (0.6, 0, 0)
        let rot = Rotation3::from_basis_unchecked(&[-Vector3::y(), -Vector3::x(), -Vector3::z()]);
        Isometry3::from_parts(
            Translation3::new(0.6, 0.0, 0.5),
            UnitQuaternion::from_rotation_matrix(&rot),
        )
    }

    fn cylinder(cov: f64) -> LocatedObject {
        LocatedObject {
            grasp_point_in_camera_m: [0.0, 0.0, 0.45],
            axis_in_camera: Some([0.0, 0.0, -1.0]),
            yaw_rad: None,
            size_m: [0.06, 0.06, 0.10],
            covariance_m2: [[cov, 0.0, 0.0], [0.0, cov, 0.0], [0.0, 0.0, cov]],
        }
    }

    #[test]
    fn standing_cylinder_gives_a_free_top_down_and_a_side_grasp() {
        let o = cylinder(1e-6).in_base(&camera_looking_down()).unwrap();
        assert!((o.grasp_point - Point3::new(0.6, 0.0, 0.05)).norm() < 1e-12);
        assert!((o.height_m - 0.10).abs() < 1e-12);
        let (c, r) = grasp_candidates(&o, 0.0, &GraspConfig::default());
        assert!(r.is_empty(), "{r:?}");
        assert_eq!(c.len(), 2);
        let top = &c[0];
        assert!(top.free_axis_in_tcp.is_some());
        // palm 10 mm above the top (0.10 m): tcp at 0.11 - 0.025 = 0.085 m
        assert!((top.base_from_grasp.translation.z - 0.085).abs() < 1e-12);
        // approach straight down, pre-grasp 10 cm above
        let z = top.base_from_grasp.rotation * Vector3::z();
        assert!((z + Vector3::z()).norm() < 1e-12);
        assert!((top.base_from_pre_grasp.translation.z - 0.185).abs() < 1e-12);
        assert!((top.opening_m - 0.075).abs() < 1e-12);
    }

    #[test]
    fn uncertain_or_wide_objects_are_rejected_with_numbers() {
        // sigma 6 mm: 2 sigma = 12 mm > 10 mm
        let o = cylinder(36e-6).in_base(&camera_looking_down()).unwrap();
        let (c, r) = grasp_candidates(&o, 0.0, &GraspConfig::default());
        assert!(c.is_empty());
        assert!(
            r[0].reason.contains("12.0 mm") && r[0].reason.contains("10.0 mm"),
            "{}",
            r[0]
        );
        let mut wide = cylinder(1e-6);
        wide.size_m = [0.09, 0.09, 0.1];
        let o = wide.in_base(&camera_looking_down()).unwrap();
        let (c, r) = grasp_candidates(&o, 0.0, &GraspConfig::default());
        assert!(c.is_empty());
        assert!(r[0].reason.contains("85.0 mm"), "{}", r[0]);
    }

    #[test]
    fn bad_objects_are_refused() {
        let mut o = cylinder(1e-6);
        o.grasp_point_in_camera_m[1] = f64::NAN;
        assert!(matches!(
            o.in_base(&camera_looking_down()),
            Err(GraspError::NonFinite { .. })
        ));
        let mut o = cylinder(1e-6);
        o.covariance_m2[0][1] = 1.0;
        assert!(matches!(
            o.in_base(&camera_looking_down()),
            Err(GraspError::BadCovariance(..))
        ));
        let mut o = cylinder(1e-6);
        o.size_m[2] = 0.0;
        assert!(matches!(
            o.in_base(&camera_looking_down()),
            Err(GraspError::BadSize(_))
        ));
    }
}
