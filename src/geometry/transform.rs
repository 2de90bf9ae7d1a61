//! Rigid transforms and their conversions.
//!
//! A transform is an [`Isometry3`] named `to_from_from` (for example `right_from_left`), so that
//! compositions read right to left and the frames cancel:
//! `let p_in_base = base_from_flange * flange_from_camera * p_in_camera;`.
//!
//! Rotation conventions written once:
//! * quaternions are stored and printed as `[x, y, z, w]` (ROS `geometry_msgs/Quaternion` order);
//! * roll-pitch-yaw is the URDF `rpy` and ROS `tf2::Quaternion::setRPY` convention: fixed axes,
//!   roll about x first, then pitch about y, then yaw about z, so `R = Rz(yaw) * Ry(pitch) * Rx(roll)`;
//! * axis-angle is a rotation vector `axis * angle_rad` (OpenCV's Rodrigues vector).

use nalgebra::{Isometry3, Matrix3, Matrix4, Rotation3, Translation3, UnitQuaternion, Vector3};

/// Why a matrix or quaternion could not be read as a rigid transform.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TransformError {
    /// An entry is NaN or infinite.
    #[error("entry ({row}, {col}) is not finite ({value})")]
    NonFinite { row: usize, col: usize, value: f64 },
    /// The rotation block is not orthonormal with determinant +1.
    #[error(
        "rotation is not orthonormal: |R^T R - I| = {orthogonality_error:.3e} (tolerance {tolerance:.1e}), det(R) = {determinant:.6}"
    )]
    NotARotation {
        orthogonality_error: f64,
        determinant: f64,
        tolerance: f64,
    },
    /// An orthonormal matrix with determinant -1: a mirror, not a rotation.
    #[error("matrix is orthonormal but a reflection (det = {determinant:.6}), not a rotation (det = +1)")]
    Reflection { determinant: f64 },
    /// The bottom row of a 4x4 homogeneous matrix is not `[0, 0, 0, 1]`.
    #[error("bottom row of a 4x4 rigid transform must be [0, 0, 0, 1], found {0:?}")]
    BadBottomRow([f64; 4]),
    /// A quaternion has zero or non-finite norm.
    #[error("quaternion {0:?} has no usable norm")]
    BadQuaternion([f64; 4]),
    /// A quaternion read as a rotation is not of unit length.
    #[error("quaternion {quaternion:?} has norm {norm:.6}; a rotation needs a unit quaternion (tolerance {tolerance:.0e})")]
    NotUnitQuaternion {
        quaternion: [f64; 4],
        norm: f64,
        tolerance: f64,
    },
}

/// Default tolerance on `|R^T R - I|` (Frobenius) for rotations read from files. Files printed
/// with 8 significant digits stay well inside it; a scaled or sheared matrix does not.
pub const ROTATION_TOLERANCE: f64 = 1e-5;

/// Checks that `m` is a proper rotation (`R^T R = I` within `tolerance`, `det R > 0`) and returns it
/// re-orthonormalised (nearest rotation through the SVD), so round-off in files does not accumulate.
pub fn rotation_from_matrix(
    m: &Matrix3<f64>,
    tolerance: f64,
) -> Result<Rotation3<f64>, TransformError> {
    for row in 0..3 {
        for col in 0..3 {
            let value = m[(row, col)];
            if !value.is_finite() {
                return Err(TransformError::NonFinite { row, col, value });
            }
        }
    }
    let orthogonality_error = (m.transpose() * m - Matrix3::identity()).norm();
    let determinant = m.determinant();
    if orthogonality_error <= tolerance && determinant < 0.0 {
        return Err(TransformError::Reflection { determinant });
    }
    if orthogonality_error > tolerance || determinant <= 0.0 {
        return Err(TransformError::NotARotation {
            orthogonality_error,
            determinant,
            tolerance,
        });
    }
    Ok(nearest_rotation(m))
}

/// The rotation nearest to `m` in the Frobenius norm: `U V^T` from the SVD `m = U S V^T`, with the
/// sign fixed so that the determinant is +1.
pub fn nearest_rotation(m: &Matrix3<f64>) -> Rotation3<f64> {
    let svd = m.svd(true, true);
    match (svd.u, svd.v_t) {
        (Some(u), Some(v_t)) => {
            let mut r = u * v_t;
            if r.determinant() < 0.0 {
                let mut u_fixed = u;
                u_fixed.column_mut(2).neg_mut();
                r = u_fixed * v_t;
            }
            Rotation3::from_matrix_unchecked(r)
        }
        // The SVD of a finite 3x3 matrix always converges; keep a defined answer anyway.
        _ => Rotation3::from_matrix(m),
    }
}

/// Reads a 4x4 homogeneous matrix `[R t; 0 0 0 1]` as a rigid transform `to_from_from`.
pub fn isometry_from_matrix4(m: &Matrix4<f64>) -> Result<Isometry3<f64>, TransformError> {
    for row in 0..4 {
        for col in 0..4 {
            let value = m[(row, col)];
            if !value.is_finite() {
                return Err(TransformError::NonFinite { row, col, value });
            }
        }
    }
    let bottom = [m[(3, 0)], m[(3, 1)], m[(3, 2)], m[(3, 3)]];
    let expected = [0.0, 0.0, 0.0, 1.0];
    if bottom
        .iter()
        .zip(expected)
        .any(|(a, b)| (a - b).abs() > 1e-9)
    {
        return Err(TransformError::BadBottomRow(bottom));
    }
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
    let rotation = rotation_from_matrix(&r, ROTATION_TOLERANCE)?;
    let t = Vector3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]);
    Ok(Isometry3::from_parts(
        Translation3::from(t),
        UnitQuaternion::from_rotation_matrix(&rotation),
    ))
}

/// The 4x4 homogeneous matrix `[R t; 0 0 0 1]` of a rigid transform.
pub fn matrix4_from_isometry(iso: &Isometry3<f64>) -> Matrix4<f64> {
    iso.to_homogeneous()
}

/// How far from 1 the norm of a quaternion read from a file may be: four printed decimals
/// (`[0, 0, 0.7071, 0.7071]`) pass, a scaled or mistyped quaternion does not.
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

/// A rigid transform from a translation in metres and a quaternion `[x, y, z, w]`. The quaternion
/// must be of unit length within [`QUATERNION_NORM_TOLERANCE`] and is then normalised; a zero,
/// non-finite or clearly non-unit one is refused.
pub fn isometry_from_translation_quaternion(
    translation_m: [f64; 3],
    quaternion_xyzw: [f64; 4],
) -> Result<Isometry3<f64>, TransformError> {
    for (col, value) in translation_m.iter().enumerate() {
        if !value.is_finite() {
            return Err(TransformError::NonFinite {
                row: 0,
                col,
                value: *value,
            });
        }
    }
    let [x, y, z, w] = quaternion_xyzw;
    let norm = (x * x + y * y + z * z + w * w).sqrt();
    if !norm.is_finite() || norm < 1e-12 {
        return Err(TransformError::BadQuaternion(quaternion_xyzw));
    }
    if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
        return Err(TransformError::NotUnitQuaternion {
            quaternion: quaternion_xyzw,
            norm,
            tolerance: QUATERNION_NORM_TOLERANCE,
        });
    }
    let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
    Ok(Isometry3::from_parts(
        Translation3::from(Vector3::from(translation_m)),
        q,
    ))
}

/// The quaternion of a rotation as `[x, y, z, w]`, with `w >= 0` so the output is unique.
pub fn quaternion_xyzw(q: &UnitQuaternion<f64>) -> [f64; 4] {
    let c = q.coords; // nalgebra stores [i, j, k, w]
    let sign = if c[3] < 0.0 { -1.0 } else { 1.0 };
    [sign * c[0], sign * c[1], sign * c[2], sign * c[3]]
}

/// Rotation from URDF / ROS roll-pitch-yaw in radians: `R = Rz(yaw) * Ry(pitch) * Rx(roll)`.
pub fn rotation_from_rpy(roll_rad: f64, pitch_rad: f64, yaw_rad: f64) -> UnitQuaternion<f64> {
    let rx = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), roll_rad);
    let ry = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), pitch_rad);
    let rz = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_rad);
    rz * ry * rx
}

/// Roll, pitch, yaw in radians of a rotation, inverse of [`rotation_from_rpy`], with pitch in
/// `[-pi/2, pi/2]`. At pitch = +-pi/2 (gimbal lock) roll is set to zero and yaw carries the rest.
pub fn rpy_from_rotation(q: &UnitQuaternion<f64>) -> [f64; 3] {
    let r = q.to_rotation_matrix();
    let m = r.matrix();
    let cos_pitch = (m[(0, 0)] * m[(0, 0)] + m[(1, 0)] * m[(1, 0)]).sqrt();
    let pitch = (-m[(2, 0)]).atan2(cos_pitch);
    if cos_pitch < 1e-7 {
        // R = Rz(yaw) Ry(+-pi/2) Rx(roll) depends only on yaw -+ roll.
        let yaw = (-m[(0, 1)]).atan2(m[(1, 1)]);
        [0.0, pitch, yaw]
    } else {
        let roll = m[(2, 1)].atan2(m[(2, 2)]);
        let yaw = m[(1, 0)].atan2(m[(0, 0)]);
        [roll, pitch, yaw]
    }
}

/// Rotation from a rotation vector `axis * angle_rad` (OpenCV's Rodrigues vector).
pub fn rotation_from_axis_angle(rotation_vector_rad: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(*rotation_vector_rad)
}

/// Rotation vector `axis * angle_rad` of a rotation, angle in `[0, pi]`.
pub fn axis_angle_from_rotation(q: &UnitQuaternion<f64>) -> Vector3<f64> {
    q.scaled_axis()
}

/// Skew-symmetric cross-product matrix: `skew(a) * b = a x b`.
pub fn skew(a: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn close(a: &Matrix3<f64>, b: &Matrix3<f64>, tol: f64) -> bool {
        (a - b).norm() < tol
    }

    #[test]
    fn rpy_matches_explicit_urdf_product() {
        let (r, p, y) = (0.3_f64, -0.7_f64, 2.1_f64);
        let rx = Matrix3::new(1.0, 0.0, 0.0, 0.0, r.cos(), -r.sin(), 0.0, r.sin(), r.cos());
        let ry = Matrix3::new(p.cos(), 0.0, p.sin(), 0.0, 1.0, 0.0, -p.sin(), 0.0, p.cos());
        let rz = Matrix3::new(y.cos(), -y.sin(), 0.0, y.sin(), y.cos(), 0.0, 0.0, 0.0, 1.0);
        let q = rotation_from_rpy(r, p, y);
        assert!(close(
            &q.to_rotation_matrix().into_inner(),
            &(rz * ry * rx),
            1e-12
        ));
    }

    #[test]
    fn rpy_gimbal_lock_round_trips_the_rotation() {
        let q = rotation_from_rpy(0.4, std::f64::consts::FRAC_PI_2, -1.0);
        let [r, p, y] = rpy_from_rotation(&q);
        let back = rotation_from_rpy(r, p, y);
        assert!(q.angle_to(&back) < 1e-9);
    }

    #[test]
    fn matrix4_rejects_scaled_rotation_and_bad_row() {
        let mut m = Matrix4::identity();
        m[(0, 0)] = 1.1;
        assert!(matches!(
            isometry_from_matrix4(&m),
            Err(TransformError::NotARotation { .. })
        ));
        let mut m = Matrix4::identity();
        m[(3, 0)] = 1.0;
        assert!(matches!(
            isometry_from_matrix4(&m),
            Err(TransformError::BadBottomRow(_))
        ));
        let mut m = Matrix4::identity();
        m[(1, 3)] = f64::NAN;
        assert!(matches!(
            isometry_from_matrix4(&m),
            Err(TransformError::NonFinite { .. })
        ));
        let mut m = Matrix4::identity();
        m[(2, 2)] = -1.0; // a reflection
        assert!(matches!(
            isometry_from_matrix4(&m),
            Err(TransformError::Reflection { .. })
        ));
    }

    #[test]
    // 0.7071 is the point: a quaternion printed with four decimals.
    #[allow(clippy::approx_constant)]
    fn zero_or_non_unit_quaternions_are_refused() {
        assert!(isometry_from_translation_quaternion([0.0; 3], [0.0; 4]).is_err());
        assert!(matches!(
            isometry_from_translation_quaternion([0.0; 3], [0.1, 0.2, 0.3, 0.4]),
            Err(TransformError::NotUnitQuaternion { .. })
        ));
        // Four printed decimals are fine.
        assert!(isometry_from_translation_quaternion([0.0; 3], [0.0, 0.0, 0.7071, 0.7071]).is_ok());
    }

    proptest! {
        #[test]
        fn rpy_round_trip(r in -3.1f64..3.1, p in -1.5f64..1.5, y in -3.1f64..3.1) {
            let q = rotation_from_rpy(r, p, y);
            let [r2, p2, y2] = rpy_from_rotation(&q);
            prop_assert!((r - r2).abs() < 1e-9 && (p - p2).abs() < 1e-9 && (y - y2).abs() < 1e-9);
        }

        #[test]
        fn transform_inverse_is_identity(tx in -5.0f64..5.0, ty in -5.0f64..5.0, tz in -5.0f64..5.0,
                                         ax in -3.0f64..3.0, ay in -3.0f64..3.0, az in -3.0f64..3.0) {
            let a_from_b = Isometry3::from_parts(
                Translation3::new(tx, ty, tz),
                rotation_from_axis_angle(&Vector3::new(ax, ay, az)),
            );
            let identity = a_from_b * a_from_b.inverse();
            prop_assert!(identity.translation.vector.norm() < 1e-12);
            prop_assert!(identity.rotation.angle() < 1e-12);
        }

        #[test]
        fn matrix4_and_quaternion_round_trip(tx in -5.0f64..5.0, ax in -3.0f64..3.0, ay in -3.0f64..3.0, az in -3.0f64..3.0) {
            let iso = Isometry3::from_parts(
                Translation3::new(tx, -tx, 0.5 * tx),
                rotation_from_axis_angle(&Vector3::new(ax, ay, az)),
            );
            let back = isometry_from_matrix4(&matrix4_from_isometry(&iso)).map_err(|e| TestCaseError::fail(e.to_string()))?;
            prop_assert!((back.to_homogeneous() - iso.to_homogeneous()).norm() < 1e-12);
            let q = quaternion_xyzw(&iso.rotation);
            let t = iso.translation.vector;
            let back = isometry_from_translation_quaternion([t.x, t.y, t.z], q).map_err(|e| TestCaseError::fail(e.to_string()))?;
            prop_assert!(back.rotation.angle_to(&iso.rotation) < 1e-12);
            let rv = axis_angle_from_rotation(&iso.rotation);
            prop_assert!(rotation_from_axis_angle(&rv).angle_to(&iso.rotation) < 1e-12);
        }
    }
}
