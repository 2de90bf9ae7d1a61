//! Brown-Conrady lens distortion with OpenCV's rational extension.
//!
//! On normalised image coordinates `(x, y) = (X/Z, Y/Z)` in the camera's optical frame
//! (x right, y down, z forward), with `r^2 = x^2 + y^2`:
//!
//! ```text
//! radial = (1 + k1 r^2 + k2 r^4 + k3 r^6) / (1 + k4 r^2 + k5 r^4 + k6 r^6)
//! x_d = x * radial + 2 p1 x y + p2 (r^2 + 2 x^2)
//! y_d = y * radial + p1 (r^2 + 2 y^2) + 2 p2 x y
//! ```
//!
//! which is exactly OpenCV's model for `distCoeffs = (k1, k2, p1, p2[, k3[, k4, k5, k6]])`.

use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};

/// Distortion coefficients, in OpenCV's order. All zero means an ideal pinhole.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Distortion {
    pub k1: f64,
    pub k2: f64,
    pub p1: f64,
    pub p2: f64,
    pub k3: f64,
    pub k4: f64,
    pub k5: f64,
    pub k6: f64,
}

/// Why a list of distortion coefficients was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DistortionError {
    #[error("expected 4, 5 or 8 distortion coefficients (k1 k2 p1 p2 [k3 [k4 k5 k6]]), found {0}")]
    WrongCount(usize),
    #[error(
        "coefficient {index} is {value}: thin-prism and tilt terms (coefficients 9-14) are not supported, only zeros there"
    )]
    Unsupported { index: usize, value: f64 },
    #[error("coefficient {index} is not finite ({value})")]
    NonFinite { index: usize, value: f64 },
}

/// Settings of the iterative undistortion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UndistortConfig {
    /// Stop once the re-distorted point is this close to the input, in normalised units
    /// (1e-12 is about 1e-9 px for a 1000 px focal length).
    pub tolerance: f64,
    /// Give up (and report no solution) after this many Newton steps.
    pub max_iterations: usize,
}

impl Default for UndistortConfig {
    fn default() -> Self {
        Self {
            tolerance: 1e-12,
            max_iterations: 50,
        }
    }
}

impl Distortion {
    /// No distortion.
    pub const NONE: Distortion = Distortion {
        k1: 0.0,
        k2: 0.0,
        p1: 0.0,
        p2: 0.0,
        k3: 0.0,
        k4: 0.0,
        k5: 0.0,
        k6: 0.0,
    };

    /// From OpenCV's `distCoeffs` vector: 4, 5, 8, 12 or 14 entries; the thin-prism and tilt
    /// entries beyond the eighth must be zero.
    pub fn from_opencv(coefficients: &[f64]) -> Result<Self, DistortionError> {
        let n = coefficients.len();
        if !matches!(n, 4 | 5 | 8 | 12 | 14) {
            return Err(DistortionError::WrongCount(n));
        }
        for (index, &value) in coefficients.iter().enumerate() {
            if !value.is_finite() {
                return Err(DistortionError::NonFinite { index, value });
            }
            if index >= 8 && value != 0.0 {
                return Err(DistortionError::Unsupported { index, value });
            }
        }
        let get = |i: usize| coefficients.get(i).copied().unwrap_or(0.0);
        Ok(Self {
            k1: get(0),
            k2: get(1),
            p1: get(2),
            p2: get(3),
            k3: get(4),
            k4: get(5),
            k5: get(6),
            k6: get(7),
        })
    }

    /// OpenCV's `distCoeffs`: five entries, or eight when the rational terms are used.
    pub fn to_opencv(&self) -> Vec<f64> {
        let mut v = vec![self.k1, self.k2, self.p1, self.p2, self.k3];
        if self.is_rational() {
            v.extend([self.k4, self.k5, self.k6]);
        }
        v
    }

    /// Whether any of the rational denominator terms k4-k6 is non-zero.
    pub fn is_rational(&self) -> bool {
        self.k4 != 0.0 || self.k5 != 0.0 || self.k6 != 0.0
    }

    /// Whether all coefficients are zero.
    pub fn is_zero(&self) -> bool {
        *self == Self::NONE
    }

    /// All coefficients are finite.
    pub fn is_finite(&self) -> bool {
        self.to_array().iter().all(|c| c.is_finite())
    }

    /// The eight coefficients `[k1, k2, p1, p2, k3, k4, k5, k6]`.
    pub fn to_array(&self) -> [f64; 8] {
        [
            self.k1, self.k2, self.p1, self.p2, self.k3, self.k4, self.k5, self.k6,
        ]
    }

    /// Distorts a normalised point (see the module equation).
    pub fn distort(&self, xn: &Vector2<f64>) -> Vector2<f64> {
        self.distort_with_jacobian(xn).0
    }

    /// Distorts a normalised point and returns the 2x2 Jacobian `d x_d / d x`.
    pub fn distort_with_jacobian(&self, xn: &Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>) {
        let (x, y) = (xn.x, xn.y);
        let r2 = x * x + y * y;
        let r4 = r2 * r2;
        let r6 = r4 * r2;
        let num = 1.0 + self.k1 * r2 + self.k2 * r4 + self.k3 * r6;
        let den = 1.0 + self.k4 * r2 + self.k5 * r4 + self.k6 * r6;
        let radial = num / den;
        // d radial / d r2
        let dnum = self.k1 + 2.0 * self.k2 * r2 + 3.0 * self.k3 * r4;
        let dden = self.k4 + 2.0 * self.k5 * r2 + 3.0 * self.k6 * r4;
        let dradial = (dnum * den - num * dden) / (den * den);
        let xd = x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y;
        // d r2/dx = 2x, d r2/dy = 2y
        let dxd_dx = radial + x * dradial * 2.0 * x + 2.0 * self.p1 * y + self.p2 * 6.0 * x;
        let dxd_dy = x * dradial * 2.0 * y + 2.0 * self.p1 * x + self.p2 * 2.0 * y;
        let dyd_dx = y * dradial * 2.0 * x + self.p1 * 2.0 * x + 2.0 * self.p2 * y;
        let dyd_dy = radial + y * dradial * 2.0 * y + self.p1 * 6.0 * y + 2.0 * self.p2 * x;
        (
            Vector2::new(xd, yd),
            Matrix2::new(dxd_dx, dxd_dy, dyd_dx, dyd_dy),
        )
    }

    /// Inverts [`Distortion::distort`] by Newton's method started at the distorted point.
    ///
    /// Returns `None` when it does not converge to `config.tolerance` within
    /// `config.max_iterations` (far outside the calibrated field of view, where the polynomial
    /// folds back): the caller must not use such a point.
    pub fn undistort(&self, xd: &Vector2<f64>, config: &UndistortConfig) -> Option<Vector2<f64>> {
        if !(xd.x.is_finite() && xd.y.is_finite()) {
            return None;
        }
        if self.is_zero() {
            return Some(*xd);
        }
        let mut x = *xd;
        for _ in 0..config.max_iterations {
            let (f, j) = self.distort_with_jacobian(&x);
            let residual = f - xd;
            if residual.norm() <= config.tolerance {
                return Some(x);
            }
            let step = j.lu().solve(&residual)?;
            // Damp steps that would jump far: the model is only meaningful near the image.
            let step_norm = step.norm();
            let max_step = 0.5 * (1.0 + x.norm());
            x -= if step_norm > max_step {
                step * (max_step / step_norm)
            } else {
                step
            };
            if !(x.x.is_finite() && x.y.is_finite()) {
                return None;
            }
        }
        let residual = (self.distort(&x) - xd).norm();
        (residual <= config.tolerance).then_some(x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// OpenCV's shipped calibration of its left chessboard camera (left_intrinsics.yml).
    fn opencv_left() -> Distortion {
        Distortion::from_opencv(&[-0.26637, -0.038589, 0.0017832, -0.00028122, 0.23839]).unwrap()
    }

    fn rational() -> Distortion {
        Distortion::from_opencv(&[0.8, -0.2, 0.001, -0.0005, 0.05, 1.1, -0.1, 0.1]).unwrap()
    }

    #[test]
    fn coefficient_counts() {
        assert!(Distortion::from_opencv(&[0.1, 0.2, 0.0, 0.0]).is_ok());
        assert_eq!(
            Distortion::from_opencv(&[0.1; 6]),
            Err(DistortionError::WrongCount(6))
        );
        let mut v = vec![0.0; 14];
        v[9] = 0.1;
        assert!(matches!(
            Distortion::from_opencv(&v),
            Err(DistortionError::Unsupported { index: 9, .. })
        ));
        assert!(matches!(
            Distortion::from_opencv(&[0.0, f64::NAN, 0.0, 0.0]),
            Err(DistortionError::NonFinite { index: 1, .. })
        ));
        assert_eq!(opencv_left().to_opencv().len(), 5);
        assert_eq!(rational().to_opencv().len(), 8);
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        for d in [opencv_left(), rational()] {
            let x = Vector2::new(0.31, -0.22);
            let (_, j) = d.distort_with_jacobian(&x);
            let h = 1e-7;
            for c in 0..2 {
                let mut dx = Vector2::zeros();
                dx[c] = h;
                let numeric = (d.distort(&(x + dx)) - d.distort(&(x - dx))) / (2.0 * h);
                assert!(
                    (numeric - j.column(c)).norm() < 1e-7,
                    "column {c}: {numeric} vs {}",
                    j.column(c)
                );
            }
        }
    }

    proptest! {
        /// Distortion then undistortion returns the point, over the field of view of a
        /// 640x480 camera with f = 536 px (|x| < 0.64, |y| < 0.45) and of a wide rational lens.
        #[test]
        fn undistort_inverts_distort(x in -0.64f64..0.64, y in -0.45f64..0.45) {
            for d in [opencv_left(), rational()] {
                let p = Vector2::new(x, y);
                let back = d.undistort(&d.distort(&p), &UndistortConfig::default());
                prop_assert!(back.is_some());
                let back = back.unwrap_or_default();
                prop_assert!((back - p).norm() < 1e-10, "{p} -> {back}");
            }
        }
    }

    #[test]
    fn undistort_reports_non_convergence() {
        // A strongly folding polynomial: far points have no preimage.
        let d = Distortion::from_opencv(&[-0.9, 0.0, 0.0, 0.0]).unwrap();
        assert!(d
            .undistort(&Vector2::new(5.0, 5.0), &UndistortConfig::default())
            .is_none());
        assert!(d
            .undistort(&Vector2::new(f64::NAN, 0.0), &UndistortConfig::default())
            .is_none());
    }
}
