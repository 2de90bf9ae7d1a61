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

use nalgebra::{Matrix3, Point2};
use pathfinding::prelude::{kuhn_munkres_min, Matrix};
use serde::{Deserialize, Serialize};

use super::Detection;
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
}

impl Default for PairingConfig {
    fn default() -> Self {
        Self {
            max_epipolar_px: 12.0,
            depth_range_m: [0.1, 5.0],
            max_size_ratio: 1.5,
            min_vertical_overlap: 0.5,
            cross_class: true,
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
    let cost_if = |i: usize, j: usize, same_class: bool| match gates.get(i).and_then(|g| g.get(j)) {
        Some(Gate::Pass { cost, .. }) if (left[i].class_id == right[j].class_id) == same_class => {
            Some(*cost)
        }
        _ => None,
    };
    let mut assigned = assign(left.len(), right.len(), |i, j| cost_if(i, j, true));
    assigned.sort_unstable();

    // The boxes without a partner of their class, across classes.
    let mut crossed: Vec<(usize, usize)> = Vec::new();
    if config.cross_class {
        let free_left: Vec<usize> = (0..left.len())
            .filter(|i| assigned.iter().all(|&(a, _)| a != *i))
            .collect();
        let free_right: Vec<usize> = (0..right.len())
            .filter(|j| assigned.iter().all(|&(_, b)| b != *j))
            .collect();
        crossed = assign(free_left.len(), free_right.len(), |a, b| {
            cost_if(free_left[a], free_right[b], false)
        })
        .into_iter()
        .map(|(a, b)| (free_left[a], free_right[b]))
        .collect();
        crossed.sort_unstable();
    }

    let mut result = StereoPairing::default();
    let all = assigned
        .iter()
        .map(|&p| (p, false))
        .chain(crossed.iter().map(|&p| (p, true)));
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
    for (i, l) in left.iter().enumerate() {
        if assigned.iter().chain(&crossed).any(|&(a, _)| a == i) {
            continue;
        }
        let candidates = right
            .iter()
            .enumerate()
            .filter(|(_, r)| r.class_id == l.class_id)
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
        if assigned.iter().chain(&crossed).any(|&(_, b)| b == j) {
            continue;
        }
        let candidates = left
            .iter()
            .enumerate()
            .filter(|(_, l)| l.class_id == r.class_id)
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
