//! Pairing left and right detections of the same object.
//!
//! A left box and a right box of the same class may pair when their centres satisfy the
//! epipolar constraint (the symmetric distance of the undistorted centres to each other's
//! epipolar lines, `x_R^T F x_L` as a distance in pixels, below a threshold), the centres
//! triangulate to a depth inside the configured range, the box heights agree within a ratio and
//! their vertical extents overlap. Among the admissible pairs, one assignment minimising the
//! total cost is solved at once (Kuhn-Munkres, `pathfinding`), not greedily, so a box never
//! takes another's partner because it came first.
//!
//! The detector's class is a hypothesis: it boxes some cylinders as cones in one image and as
//! cylinders in the other. So the boxes left without a partner of their class are paired again
//! across classes (`cross_class`), through the same gates and one more assignment; each such
//! pair is offered once per class, as two pairs with the same boxes, the box of the other class
//! counting with confidence 0 (it was not found as this class). The localisation tries the
//! more confident first and the other where the geometry refutes it. Boxes left without any
//! partner are reported with the reason their class gave.
//!
//! An object the detector finds well in one view can be faint in the other (the shipped int8
//! model scores some at 0.03-0.13 in one image and far above the chain's 0.15 in the other). With
//! `faint_below` set, the boxes below it are faint: each pairs only with a box at or above it
//! that found no partner among those, through the same gates, same class first and then across
//! classes, and only where no paired box of its own view overlaps it by `FAINT_SAME_OBJECT_IOU`
//! (that object is taken). A faint box left without a partner is no detection: it is dropped,
//! not reported. Run the detector at the faint threshold to use it; the boxes above the
//! threshold do not depend on it (`YoloDetector::detect`).

use nalgebra::{Matrix3, Point2};
use pathfinding::prelude::{kuhn_munkres_min, Matrix};
use serde::{Deserialize, Serialize};

use super::{iou, Detection};
use crate::geometry::epipolar::symmetric_epipolar_distance_px;
use crate::geometry::triangulate::{triangulate_in_left, Method, TriangulationConfig};
use crate::geometry::StereoRig;

/// Gates of [`pair_stereo_detections`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PairingConfig {
    /// Largest symmetric epipolar distance of the box centres, pixels. Box centres are not
    /// exact correspondences (the two views see slightly different silhouettes), so this is
    /// looser than a point match's band.
    pub max_epipolar_px: f64,
    /// Depth range of the triangulated centres along the left optical axis, metres.
    pub depth_range_m: [f64; 2],
    /// Largest ratio between the two box heights (and widths), >= 1.
    pub max_size_ratio: f64,
    /// Least overlap of the two boxes' vertical extents, as a share of the shorter one.
    pub min_vertical_overlap: f64,
    /// Pair the boxes left without a partner of their class with each other across classes,
    /// offering both classes (see the module doc).
    pub cross_class: bool,
    /// Boxes below this confidence are faint: each may only be the partner of a box at or
    /// above it that has no partner otherwise (see the module doc). 0: every box is a
    /// detection.
    pub faint_below: f32,
}

impl PairingConfig {
    /// Checks the gates; errors name the offending key.
    pub fn validate(&self) -> Result<(), super::DetectError> {
        let bad = |field: &str, problem: String| {
            Err(super::DetectError::Config {
                field: field.to_string(),
                problem,
            })
        };
        if !(self.max_epipolar_px > 0.0 && self.max_epipolar_px.is_finite()) {
            return bad(
                "max_epipolar_px",
                format!(
                    "expected a positive number of pixels, found {}",
                    self.max_epipolar_px
                ),
            );
        }
        let [near, far] = self.depth_range_m;
        if !(near > 0.0 && far > near && far.is_finite()) {
            return bad(
                "depth_range_m",
                format!("expected [near, far] with 0 < near < far, found [{near}, {far}]"),
            );
        }
        if !(self.max_size_ratio >= 1.0 && self.max_size_ratio.is_finite()) {
            return bad(
                "max_size_ratio",
                format!("expected at least 1, found {}", self.max_size_ratio),
            );
        }
        if !(0.0..=1.0).contains(&self.min_vertical_overlap) {
            return bad(
                "min_vertical_overlap",
                format!("expected 0..=1, found {}", self.min_vertical_overlap),
            );
        }
        if !(0.0..=1.0).contains(&self.faint_below) {
            return bad(
                "faint_below",
                format!("expected 0 (off) to 1, found {}", self.faint_below),
            );
        }
        Ok(())
    }
}

/// A faint box overlapping a paired box of its own view by at least this IoU is taken to be a
/// second box on that box's object, which has its pair.
pub const FAINT_SAME_OBJECT_IOU: f64 = 0.5;

impl Default for PairingConfig {
    fn default() -> Self {
        Self {
            max_epipolar_px: 12.0,
            depth_range_m: [0.1, 5.0],
            max_size_ratio: 1.5,
            min_vertical_overlap: 0.5,
            cross_class: true,
            faint_below: 0.0,
        }
    }
}

/// A left and a right detection of one object.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StereoPair {
    #[serde(rename = "class")]
    pub class_name: String,
    pub class_id: usize,
    /// Indices into the left and right detection lists.
    pub left_index: usize,
    pub right_index: usize,
    pub box_left_px: [f64; 4],
    pub box_right_px: [f64; 4],
    /// The boxes' confidences as this class: 0 for a box of another class (a pair across
    /// classes).
    pub confidence_left: f32,
    pub confidence_right: f32,
    /// Symmetric epipolar distance of the undistorted box centres, pixels.
    pub epipolar_px: f64,
    /// Depth of the triangulated centres along the left optical axis, metres (a coarse range
    /// for gating, not the object's position).
    pub centre_depth_m: f64,
}

/// Why a box has no partner.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "reason", rename_all = "snake_case")]
pub enum UnpairedReason {
    /// No box of the same class in the other image.
    NoCandidateOfClass,
    /// Boxes of the class exist, but none passes the gates; the closest one's figures.
    GatesFailed {
        best_epipolar_px: f64,
        detail: String,
    },
    /// Admissible partners were all taken by boxes they fit better.
    LostAssignment,
}

/// A box without a partner.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Unpaired {
    /// `left` or `right`.
    pub side: &'static str,
    pub index: usize,
    #[serde(rename = "class")]
    pub class_name: String,
    pub class_id: usize,
    pub confidence: f32,
    pub box_px: [f64; 4],
    #[serde(flatten)]
    pub reason: UnpairedReason,
}

/// The result of pairing.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct StereoPairing {
    pub pairs: Vec<StereoPair>,
    pub unpaired: Vec<Unpaired>,
}

/// What the gates found for one left-right candidate.
enum Gate {
    Pass {
        cost: f64,
        epipolar_px: f64,
        depth_m: f64,
    },
    Fail {
        epipolar_px: f64,
        detail: String,
    },
}

fn gate(
    rig: &StereoRig,
    f: &Matrix3<f64>,
    l: &Detection,
    r: &Detection,
    config: &PairingConfig,
) -> Gate {
    let [lx, ly] = l.centre_px();
    let [rx, ry] = r.centre_px();
    let (ul, ur) = (Point2::new(lx, ly), Point2::new(rx, ry));
    let (Some(il), Some(ir)) = (
        rig.left.undistort_pixel(&ul),
        rig.right.undistort_pixel(&ur),
    ) else {
        return Gate::Fail {
            epipolar_px: f64::INFINITY,
            detail: "box centre outside the lens model's range".to_string(),
        };
    };
    let epipolar_px = symmetric_epipolar_distance_px(f, &il, &ir);
    if !(epipolar_px <= config.max_epipolar_px) {
        return Gate::Fail {
            epipolar_px,
            detail: format!(
                "centres {epipolar_px:.1} px from each other's epipolar lines (max {})",
                config.max_epipolar_px
            ),
        };
    }
    let point = triangulate_in_left(
        rig,
        &ul,
        &ur,
        Method::Optimal,
        &TriangulationConfig::default(),
    );
    let depth_m = match point {
        Ok(p) => p.depth_m[0],
        Err(reason) => {
            return Gate::Fail {
                epipolar_px,
                detail: format!("centres do not triangulate: {reason}"),
            }
        }
    };
    let [d_min, d_max] = config.depth_range_m;
    if !(depth_m >= d_min && depth_m <= d_max) {
        return Gate::Fail {
            epipolar_px,
            detail: format!("centre depth {depth_m:.3} m outside [{d_min}, {d_max}] m"),
        };
    }
    let ratio = |a: f64, b: f64| if a > b { a / b } else { b / a };
    let h_ratio = ratio(l.height_px(), r.height_px());
    let w_ratio = ratio(l.width_px(), r.width_px());
    let size_ratio = h_ratio.max(w_ratio);
    if !(size_ratio <= config.max_size_ratio) {
        return Gate::Fail {
            epipolar_px,
            detail: format!(
                "box sizes differ by a factor {size_ratio:.2} (max {})",
                config.max_size_ratio
            ),
        };
    }
    let overlap = (l.box_px[3].min(r.box_px[3]) - l.box_px[1].max(r.box_px[1])).max(0.0)
        / l.height_px().min(r.height_px()).max(1e-9);
    if !(overlap >= config.min_vertical_overlap) {
        return Gate::Fail {
            epipolar_px,
            detail: format!(
                "vertical extents overlap by {:.0} % (min {:.0} %)",
                overlap * 100.0,
                config.min_vertical_overlap * 100.0
            ),
        };
    }
    // Each term is 0 for a perfect pair and about 1 at its gate.
    let cost = (epipolar_px / config.max_epipolar_px).powi(2)
        + (size_ratio.ln() / config.max_size_ratio.ln().max(1e-9)).powi(2)
        + (1.0 - overlap.min(1.0));
    Gate::Pass {
        cost,
        epipolar_px,
        depth_m,
    }
}

/// One assignment of `n_l` left to `n_r` right boxes minimising the total cost among the
/// admissible pairs (`cost` is `None` for the others), as (left, right) indices.
fn assign(
    n_l: usize,
    n_r: usize,
    cost: impl Fn(usize, usize) -> Option<f64>,
) -> Vec<(usize, usize)> {
    // Kuhn-Munkres on integer costs; rows must not outnumber columns, so transpose when needed.
    // Inadmissible pairs cost more than any set of admissible ones: the assignment first
    // maximises the number of admissible pairs, then minimises their total cost.
    const SCALE: f64 = 1e6;
    let scaled = |i: usize, j: usize| cost(i, j).map(|c| (c * SCALE).round() as i64);
    let big = (n_l.max(n_r) as i64 + 1) * (4.0 * SCALE) as i64;
    let mut assigned: Vec<(usize, usize)> = Vec::new();
    if n_l > 0 && n_r > 0 {
        let transpose = n_l > n_r;
        let (rows, cols) = if transpose { (n_r, n_l) } else { (n_l, n_r) };
        let weights = Matrix::from_fn(rows, cols, |(a, b)| {
            let (i, j) = if transpose { (b, a) } else { (a, b) };
            scaled(i, j).unwrap_or(big)
        });
        let (_, assignment) = kuhn_munkres_min(&weights);
        for (a, &b) in assignment.iter().enumerate() {
            let (i, j) = if transpose { (b, a) } else { (a, b) };
            if scaled(i, j).is_some() {
                assigned.push((i, j));
            }
        }
    }
    assigned
}

/// Pairs `left` and `right` detections (see the module doc).
pub fn pair_stereo_detections(
    rig: &StereoRig,
    left: &[Detection],
    right: &[Detection],
    config: &PairingConfig,
) -> StereoPairing {
    let f = rig.fundamental();
    // Every left-right candidate through the gates, of any class: the classes are compared
    // where the costs are read.
    let gates: Vec<Vec<Gate>> = left
        .iter()
        .map(|l| right.iter().map(|r| gate(rig, &f, l, r, config)).collect())
        .collect();
    let faint = |d: &Detection| d.confidence < config.faint_below;
    let cost_if = |i: usize, j: usize, same_class: bool| match gates.get(i).and_then(|g| g.get(j)) {
        Some(Gate::Pass { cost, .. }) if (left[i].class_id == right[j].class_id) == same_class => {
            Some(*cost)
        }
        _ => None,
    };
    // One assignment among the boxes not yet taken that `eligible` admits, of admissible pairs
    // only, as (left, right) indices.
    let assign_free = |taken: &[(usize, usize)],
                       eligible_left: &dyn Fn(usize) -> bool,
                       eligible_right: &dyn Fn(usize) -> bool,
                       cost: &dyn Fn(usize, usize) -> Option<f64>| {
        let free_left: Vec<usize> = (0..left.len())
            .filter(|&i| eligible_left(i) && taken.iter().all(|&(a, _)| a != i))
            .collect();
        let free_right: Vec<usize> = (0..right.len())
            .filter(|&j| eligible_right(j) && taken.iter().all(|&(_, b)| b != j))
            .collect();
        let mut got: Vec<(usize, usize)> = assign(free_left.len(), free_right.len(), |a, b| {
            cost(free_left[a], free_right[b])
        })
        .into_iter()
        .map(|(a, b)| (free_left[a], free_right[b]))
        .collect();
        got.sort_unstable();
        got
    };
    let strong_left = |i: usize| !faint(&left[i]);
    let strong_right = |j: usize| !faint(&right[j]);
    let assigned = assign_free(&[], &strong_left, &strong_right, &|i, j| {
        cost_if(i, j, true)
    });

    // The boxes without a partner of their class, across classes.
    let mut crossed: Vec<(usize, usize)> = Vec::new();
    if config.cross_class {
        crossed = assign_free(&assigned, &strong_left, &strong_right, &|i, j| {
            cost_if(i, j, false)
        });
    }

    // Faint partners for the boxes still alone: one box of each pair at or above
    // `faint_below`, the faint one on no paired box's object.
    let mut faint_same: Vec<(usize, usize)> = Vec::new();
    let mut faint_crossed: Vec<(usize, usize)> = Vec::new();
    if left.iter().chain(right).any(faint) {
        let paired: Vec<(usize, usize)> = assigned.iter().chain(&crossed).copied().collect();
        let paired_left: Vec<[f64; 4]> = paired.iter().map(|&(a, _)| left[a].box_px).collect();
        let paired_right: Vec<[f64; 4]> = paired.iter().map(|&(_, b)| right[b].box_px).collect();
        let on_paired_object = |b: &[f64; 4], paired_boxes: &[[f64; 4]]| {
            paired_boxes
                .iter()
                .any(|p| iou(b, p) >= FAINT_SAME_OBJECT_IOU)
        };
        let eligible_left =
            |i: usize| !faint(&left[i]) || !on_paired_object(&left[i].box_px, &paired_left);
        let eligible_right =
            |j: usize| !faint(&right[j]) || !on_paired_object(&right[j].box_px, &paired_right);
        let one_faint = |i: usize, j: usize| faint(&left[i]) != faint(&right[j]);
        faint_same = assign_free(&paired, &eligible_left, &eligible_right, &|i, j| {
            cost_if(i, j, true).filter(|_| one_faint(i, j))
        });
        if config.cross_class {
            let taken: Vec<(usize, usize)> = paired.iter().chain(&faint_same).copied().collect();
            faint_crossed = assign_free(&taken, &eligible_left, &eligible_right, &|i, j| {
                cost_if(i, j, false).filter(|_| one_faint(i, j))
            });
        }
    }

    let mut result = StereoPairing::default();
    let all = assigned
        .iter()
        .map(|&p| (p, false))
        .chain(crossed.iter().map(|&p| (p, true)))
        .chain(faint_same.iter().map(|&p| (p, false)))
        .chain(faint_crossed.iter().map(|&p| (p, true)));
    for ((i, j), cross) in all {
        let (
            Some(l),
            Some(r),
            Some(Some(Gate::Pass {
                epipolar_px,
                depth_m,
                ..
            })),
        ) = (left.get(i), right.get(j), gates.get(i).map(|g| g.get(j)))
        else {
            continue;
        };
        let pair = |d: &Detection, confidence_left: f32, confidence_right: f32| StereoPair {
            class_name: d.class_name.clone(),
            class_id: d.class_id,
            left_index: i,
            right_index: j,
            box_left_px: l.box_px,
            box_right_px: r.box_px,
            confidence_left,
            confidence_right,
            epipolar_px: *epipolar_px,
            centre_depth_m: *depth_m,
        };
        if !cross {
            result.pairs.push(pair(l, l.confidence, r.confidence));
        } else {
            // Both classes, the more confident first.
            let as_left = pair(l, l.confidence, 0.0);
            let as_right = pair(r, 0.0, r.confidence);
            if r.confidence > l.confidence {
                result.pairs.extend([as_right, as_left]);
            } else {
                result.pairs.extend([as_left, as_right]);
            }
        }
    }
    let reason = |of_class: Vec<&Gate>| {
        if of_class.is_empty() {
            return UnpairedReason::NoCandidateOfClass;
        }
        if of_class.iter().any(|g| matches!(g, Gate::Pass { .. })) {
            return UnpairedReason::LostAssignment;
        }
        let best = of_class
            .iter()
            .filter_map(|g| match g {
                Gate::Fail {
                    epipolar_px,
                    detail,
                } => Some((*epipolar_px, detail.clone())),
                Gate::Pass { .. } => None,
            })
            .min_by(|a, b| a.0.total_cmp(&b.0));
        match best {
            Some((best_epipolar_px, detail)) => UnpairedReason::GatesFailed {
                best_epipolar_px,
                detail,
            },
            None => UnpairedReason::NoCandidateOfClass,
        }
    };
    // The boxes at or above `faint_below` left alone, each with what its class's candidates
    // among those (the faint boxes are no detections) gave.
    let taken: Vec<(usize, usize)> = assigned
        .iter()
        .chain(&crossed)
        .chain(&faint_same)
        .chain(&faint_crossed)
        .copied()
        .collect();
    for (i, l) in left.iter().enumerate() {
        if faint(l) || taken.iter().any(|&(a, _)| a == i) {
            continue;
        }
        let candidates = right
            .iter()
            .enumerate()
            .filter(|(_, r)| r.class_id == l.class_id && !faint(r))
            .filter_map(|(j, _)| gates.get(i).and_then(|g| g.get(j)))
            .collect();
        result.unpaired.push(Unpaired {
            side: "left",
            index: i,
            class_name: l.class_name.clone(),
            class_id: l.class_id,
            confidence: l.confidence,
            box_px: l.box_px,
            reason: reason(candidates),
        });
    }
    for (j, r) in right.iter().enumerate() {
        if faint(r) || taken.iter().any(|&(_, b)| b == j) {
            continue;
        }
        let candidates = left
            .iter()
            .enumerate()
            .filter(|(_, l)| l.class_id == r.class_id && !faint(l))
            .filter_map(|(i, _)| gates.get(i).and_then(|g| g.get(j)))
            .collect();
        result.unpaired.push(Unpaired {
            side: "right",
            index: j,
            class_name: r.class_name.clone(),
            class_id: r.class_id,
            confidence: r.confidence,
            box_px: r.box_px,
            reason: reason(candidates),
        });
    }
    result
}

#[cfg(test)]
mod tests {
    use nalgebra::{Isometry3, Translation3, UnitQuaternion};

    use super::*;
    use crate::geometry::{Distortion, ImageSize, PinholeCamera};

    /// An ideal parallel rig: f = 920 px, 6 cm baseline, 1280x720. Epipolar lines are image
    /// rows, and a centre disparity d is the depth 55.2 / d metres.
    fn parallel_rig() -> StereoRig {
        let size = ImageSize::new(1280, 720);
        let camera =
            PinholeCamera::new(920.0, 920.0, 639.5, 359.5, Distortion::NONE, size).unwrap();
        let right_from_left = Isometry3::from_parts(
            Translation3::new(-0.06, 0.0, 0.0),
            UnitQuaternion::identity(),
        );
        StereoRig::new(camera, camera, right_from_left).unwrap()
    }

    /// A 40 x 40 box of class `class_id` centred at (x, y).
    fn det(class_id: usize, x: f64, y: f64) -> Detection {
        let b = [x - 20.0, y - 20.0, x + 20.0, y + 20.0];
        Detection {
            class_id,
            class_name: ["cylinder", "cone", "cube"][class_id].to_string(),
            confidence: 0.9,
            box_px: b,
            grasp_region_px: b,
        }
    }

    #[test]
    fn assignment_pairs_every_box_where_greedy_would_strand_one() {
        let rig = parallel_rig();
        // Left A prefers right B' (2 px off its row) over its true partner A' (8 px off), but B
        // can only pair with B' (A' is 20 px off B's row, beyond the 12 px gate). Greedy
        // first-come would give A-B' and leave B alone; the assignment pairs A-A' and B-B'.
        let left = [det(0, 500.0, 306.0), det(0, 520.0, 318.0)];
        let right = [det(0, 450.0, 298.0), det(0, 470.0, 308.0)];
        let pairing = pair_stereo_detections(&rig, &left, &right, &PairingConfig::default());
        let pairs: Vec<(usize, usize)> = pairing
            .pairs
            .iter()
            .map(|p| (p.left_index, p.right_index))
            .collect();
        assert_eq!(pairs, vec![(0, 0), (1, 1)], "{pairing:?}");
        assert!(pairing.unpaired.is_empty());
        let a = &pairing.pairs[0];
        assert!((a.epipolar_px - 8.0).abs() < 1e-6, "{a:?}");
        // Disparity 50 px: 55.2 / 50 m.
        assert!((a.centre_depth_m - 1.104).abs() < 1e-3, "{a:?}");
    }

    #[test]
    fn unpaired_boxes_say_why() {
        let rig = parallel_rig();
        let left = [
            det(0, 500.0, 300.0), // no cylinder on the right
            det(1, 700.0, 300.0), // the right cone is 40 px off its row
            det(2, 900.0, 300.0), // the right cube has a negative disparity: behind the rig
        ];
        let right = [det(1, 650.0, 340.0), det(2, 950.0, 300.0)];
        let pairing = pair_stereo_detections(&rig, &left, &right, &PairingConfig::default());
        assert!(pairing.pairs.is_empty(), "{pairing:?}");
        let left_reasons: Vec<&UnpairedReason> = pairing
            .unpaired
            .iter()
            .filter(|u| u.side == "left")
            .map(|u| &u.reason)
            .collect();
        assert_eq!(left_reasons[0], &UnpairedReason::NoCandidateOfClass);
        match left_reasons[1] {
            UnpairedReason::GatesFailed {
                best_epipolar_px, ..
            } => assert!((best_epipolar_px - 40.0).abs() < 1e-6),
            other => panic!("{other:?}"),
        }
        match left_reasons[2] {
            UnpairedReason::GatesFailed { detail, .. } => {
                assert!(
                    detail.contains("depth") || detail.contains("triangulate"),
                    "{detail}"
                )
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(pairing.unpaired.len(), 5);
    }

    /// A cylinder boxed as a cone in the right image: no partner of its class on either side,
    /// so the two boxes pair across classes, offered as both classes (the more confident box's
    /// first), each box counting with confidence 0 as the other's class. A box that has a
    /// partner of its class is not offered across. With `cross_class` off they stay unpaired.
    #[test]
    fn boxes_without_a_partner_of_their_class_pair_across_classes() {
        let rig = parallel_rig();
        let mut cylinder = det(0, 500.0, 300.0);
        cylinder.confidence = 0.4;
        let left = [cylinder, det(2, 800.0, 300.0)];
        let right = [det(1, 450.0, 301.0), det(2, 750.0, 300.0)];
        let pairing = pair_stereo_detections(&rig, &left, &right, &PairingConfig::default());
        assert!(pairing.unpaired.is_empty(), "{pairing:?}");
        let got: Vec<(&str, usize, usize, f32, f32)> = pairing
            .pairs
            .iter()
            .map(|p| {
                (
                    p.class_name.as_str(),
                    p.left_index,
                    p.right_index,
                    p.confidence_left,
                    p.confidence_right,
                )
            })
            .collect();
        assert_eq!(
            got,
            vec![
                ("cube", 1, 1, 0.9, 0.9),
                ("cone", 0, 0, 0.0, 0.9),
                ("cylinder", 0, 0, 0.4, 0.0),
            ]
        );
        assert_eq!(pairing.pairs[1].box_left_px, pairing.pairs[2].box_left_px);
        let strict = PairingConfig {
            cross_class: false,
            ..PairingConfig::default()
        };
        let pairing = pair_stereo_detections(&rig, &left, &right, &strict);
        assert_eq!(pairing.pairs.len(), 1);
        assert_eq!(pairing.unpaired.len(), 2);
    }

    /// With `faint_below` at 0.15: a box found at 0.9 in the left image and only at 0.07 in the
    /// right pairs with that faint box; a faint box on an object already paired in its view
    /// takes no partner (the left faint cone on the paired cube's box), two faint boxes never
    /// pair, and faint boxes left alone are not reported. With `faint_below` at 0 every box is
    /// a detection, and the two faint boxes pair too.
    #[test]
    fn a_box_without_a_partner_takes_a_faint_one_of_the_other_view() {
        let rig = parallel_rig();
        let faint = |mut d: Detection| {
            d.confidence = 0.07;
            d
        };
        let left = [
            det(0, 500.0, 300.0),        // its partner is faint
            det(2, 800.0, 300.0),        // paired with the right cube
            faint(det(1, 801.0, 300.0)), // a second box on the paired cube
            faint(det(1, 300.0, 200.0)), // its partner is faint too
            det(1, 1000.0, 500.0),       // no partner at all
        ];
        let right = [
            faint(det(0, 450.0, 300.0)),
            det(2, 750.0, 300.0),
            faint(det(1, 751.0, 300.0)), // could pair with the left faint cone on the cube
            faint(det(1, 250.0, 200.0)),
        ];
        let config = PairingConfig {
            faint_below: 0.15,
            ..PairingConfig::default()
        };
        let pairing = pair_stereo_detections(&rig, &left, &right, &config);
        let got: Vec<(usize, usize)> = pairing
            .pairs
            .iter()
            .map(|p| (p.left_index, p.right_index))
            .collect();
        assert_eq!(got, vec![(1, 1), (0, 0)], "{pairing:?}");
        assert!((pairing.pairs[1].confidence_right - 0.07).abs() < 1e-6);
        let alone: Vec<(&str, usize)> =
            pairing.unpaired.iter().map(|u| (u.side, u.index)).collect();
        assert_eq!(alone, vec![("left", 4)], "{pairing:?}");
        assert_eq!(
            pairing.unpaired[0].reason,
            UnpairedReason::NoCandidateOfClass
        );

        let every_box = pair_stereo_detections(&rig, &left, &right, &PairingConfig::default());
        let got: Vec<(usize, usize)> = every_box
            .pairs
            .iter()
            .map(|p| (p.left_index, p.right_index))
            .collect();
        assert_eq!(got, vec![(0, 0), (1, 1), (2, 2), (3, 3)], "{every_box:?}");
    }

    /// A faint box of another class is a partner across classes, offered as both classes as
    /// any pair across classes, the detection's class first.
    #[test]
    fn a_faint_partner_of_another_class_pairs_across_classes() {
        let rig = parallel_rig();
        let mut cone = det(1, 450.0, 300.0);
        cone.confidence = 0.05;
        let config = PairingConfig {
            faint_below: 0.15,
            ..PairingConfig::default()
        };
        let pairing =
            pair_stereo_detections(&rig, &[det(0, 500.0, 300.0)], &[cone.clone()], &config);
        let got: Vec<(&str, f32, f32)> = pairing
            .pairs
            .iter()
            .map(|p| (p.class_name.as_str(), p.confidence_left, p.confidence_right))
            .collect();
        assert_eq!(got, vec![("cylinder", 0.9, 0.0), ("cone", 0.0, 0.05)]);
        assert!(pairing.unpaired.is_empty());
        let strict = PairingConfig {
            cross_class: false,
            ..config
        };
        let pairing = pair_stereo_detections(&rig, &[det(0, 500.0, 300.0)], &[cone], &strict);
        assert!(pairing.pairs.is_empty());
        assert_eq!(pairing.unpaired.len(), 1);
    }

    #[test]
    fn bad_pairing_gates_name_their_key() {
        for (config, key) in [
            (
                PairingConfig {
                    max_epipolar_px: 0.0,
                    ..PairingConfig::default()
                },
                "max_epipolar_px",
            ),
            (
                PairingConfig {
                    depth_range_m: [1.0, 0.5],
                    ..PairingConfig::default()
                },
                "depth_range_m",
            ),
            (
                PairingConfig {
                    max_size_ratio: 0.9,
                    ..PairingConfig::default()
                },
                "max_size_ratio",
            ),
            (
                PairingConfig {
                    min_vertical_overlap: f64::NAN,
                    ..PairingConfig::default()
                },
                "min_vertical_overlap",
            ),
            (
                PairingConfig {
                    faint_below: 1.5,
                    ..PairingConfig::default()
                },
                "faint_below",
            ),
        ] {
            let err = config.validate().unwrap_err().to_string();
            assert!(err.contains(key), "{err}");
        }
        assert!(PairingConfig::default().validate().is_ok());
    }

    #[test]
    fn boxes_of_different_size_do_not_pair() {
        let rig = parallel_rig();
        let left = [det(2, 500.0, 300.0)];
        let mut big = det(2, 460.0, 300.0);
        big.box_px = [420.0, 260.0, 500.0, 340.0]; // 80 px against 40 px
        let pairing = pair_stereo_detections(&rig, &left, &[big], &PairingConfig::default());
        assert!(pairing.pairs.is_empty());
        match &pairing.unpaired[0].reason {
            UnpairedReason::GatesFailed { detail, .. } => assert!(detail.contains("factor 2.00")),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn empty_sides_give_no_pairs() {
        let rig = parallel_rig();
        let left = [det(0, 500.0, 300.0)];
        let pairing = pair_stereo_detections(&rig, &left, &[], &PairingConfig::default());
        assert!(pairing.pairs.is_empty());
        assert_eq!(pairing.unpaired.len(), 1);
        let none = pair_stereo_detections(&rig, &[], &[], &PairingConfig::default());
        assert_eq!(none, StereoPairing::default());
    }
}
