//! Class-wise greedy non-maximum suppression, and merge-NMS box averaging.

/// Intersection over union of two `[x_min, y_min, x_max, y_max]` boxes (0 when either is
/// empty).
pub fn iou(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    let iw = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let ih = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = iw * ih;
    let area = |r: &[f64; 4]| (r[2] - r[0]).max(0.0) * (r[3] - r[1]).max(0.0);
    let union = area(a) + area(b) - inter;
    if union > 0.0 {
        inter / union
    } else {
        0.0
    }
}

/// Indices of the items kept by class-wise greedy NMS, strongest first: items are visited in
/// order of decreasing score (ties: lower index first, so the result is deterministic), and an
/// item is dropped when it overlaps an already kept item of the same class by an IoU above
/// `iou_threshold`. At most `max_keep` indices are returned.
pub fn nms_per_class<T>(
    items: &[T],
    score: impl Fn(&T) -> f32,
    class: impl Fn(&T) -> usize,
    bbox: impl Fn(&T) -> [f64; 4],
    iou_threshold: f64,
    max_keep: usize,
) -> Vec<usize> {
    let mut order: Vec<usize> = (0..items.len()).collect();
    order.sort_by(|&i, &j| {
        score(&items[j])
            .total_cmp(&score(&items[i]))
            .then(i.cmp(&j))
    });
    let mut kept: Vec<usize> = Vec::new();
    for i in order {
        if kept.len() >= max_keep {
            break;
        }
        let (c, b) = (class(&items[i]), bbox(&items[i]));
        if kept
            .iter()
            .all(|&k| class(&items[k]) != c || iou(&bbox(&items[k]), &b) <= iou_threshold)
        {
            kept.push(i);
        }
    }
    kept
}

/// Merge-NMS (YOLOv5's `merge`): for each of the `kept` items, the score-weighted mean of the
/// boxes of every item of `pool` of its class overlapping it by an IoU above `merge_iou` (the
/// kept item itself among them when it is in the pool). The network gives several neighbouring
/// candidates per object; their mean scatters less than the strongest one alone. Returns one
/// box per kept item, in order (the kept box itself when nothing in the pool overlaps it).
pub fn merged_boxes<T>(
    pool: &[T],
    kept: &[T],
    score: impl Fn(&T) -> f32,
    class: impl Fn(&T) -> usize,
    bbox: impl Fn(&T) -> [f64; 4],
    merge_iou: f64,
) -> Vec<[f64; 4]> {
    kept.iter()
        .map(|kept| {
            let (c, b) = (class(kept), bbox(kept));
            let mut sum = [0.0; 4];
            let mut weight = 0.0;
            for item in pool.iter().filter(|i| class(i) == c) {
                let ib = bbox(item);
                if iou(&ib, &b) > merge_iou {
                    let w = score(item) as f64;
                    for (s, v) in sum.iter_mut().zip(ib) {
                        *s += w * v;
                    }
                    weight += w;
                }
            }
            if weight > 0.0 {
                sum.map(|s| s / weight)
            } else {
                b
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    type Item = (usize, f32, [f64; 4]);

    fn run(items: &[Item], threshold: f64) -> Vec<usize> {
        nms_per_class(items, |i| i.1, |i| i.0, |i| i.2, threshold, 100)
    }

    #[test]
    fn iou_of_known_boxes() {
        assert_eq!(iou(&[0.0, 0.0, 2.0, 2.0], &[1.0, 0.0, 3.0, 2.0]), 2.0 / 6.0);
        assert_eq!(iou(&[0.0, 0.0, 1.0, 1.0], &[2.0, 2.0, 3.0, 3.0]), 0.0);
        assert_eq!(iou(&[0.0, 0.0, 0.0, 0.0], &[0.0, 0.0, 0.0, 0.0]), 0.0);
    }

    #[test]
    fn overlapping_boxes_of_one_class_keep_the_strongest() {
        let items = [
            (0, 0.6, [0.0, 0.0, 10.0, 10.0]),
            (0, 0.9, [1.0, 1.0, 11.0, 11.0]), // IoU 0.68 with the first
            (1, 0.5, [0.0, 0.0, 10.0, 10.0]), // other class: kept
            (0, 0.4, [20.0, 20.0, 30.0, 30.0]),
        ];
        assert_eq!(run(&items, 0.6), vec![1, 2, 3]);
        // A looser threshold keeps both.
        assert_eq!(run(&items, 0.7), vec![1, 0, 2, 3]);
    }

    #[test]
    fn ties_are_broken_by_index() {
        let items = [
            (0, 0.5, [0.0, 0.0, 1.0, 1.0]),
            (0, 0.5, [0.0, 0.0, 1.0, 1.0]),
        ];
        assert_eq!(run(&items, 0.5), vec![0]);
    }

    #[test]
    fn merged_boxes_are_score_weighted_means_of_their_class_neighbours() {
        let items = [
            (0, 0.75, [0.0, 0.0, 10.0, 10.0]),
            (0, 0.25, [1.0, 1.0, 11.0, 11.0]), // IoU 0.68 with the first: merged into it
            (1, 0.9, [0.0, 0.0, 10.0, 10.0]),  // other class: not merged
            (0, 0.5, [6.0, 0.0, 16.0, 10.0]),  // IoU 0.25: not merged
        ];
        let kept = [items[0], items[2], items[3]];
        let boxes = merged_boxes(&items, &kept, |i| i.1, |i| i.0, |i| i.2, 0.6);
        assert_eq!(
            boxes,
            vec![
                [0.25, 0.25, 10.25, 10.25],
                [0.0, 0.0, 10.0, 10.0],
                [6.0, 0.0, 16.0, 10.0]
            ]
        );
        // A merge IoU above every overlap leaves each box as it was.
        let alone = merged_boxes(&items, &items[..1], |i| i.1, |i| i.0, |i| i.2, 0.7);
        assert_eq!(alone, vec![[0.0, 0.0, 10.0, 10.0]]);
    }
}
