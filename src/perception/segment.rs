//! Colour segmentation of one object inside its detection box (grown by a margin): an HSV mask
//! around the box's dominant hue, the connected component at the box centre, its outer contour,
//! the convex hull and the hull's corner points (for the cube fit of [`super::locate`]).
//!
//! Pixel convention (ARCHITECTURE.md): the centre of the top-left pixel is (0, 0). Contour points
//! are the centres of the component's boundary pixels, half a pixel inside the object's edge for
//! a side along a pixel row or column (about 0.35 px for a diagonal side), so each hull side is
//! moved out by half a pixel before neighbouring sides are intersected into corners.

use image::RgbImage;
use imageproc::contours::{find_contours, BorderType};
use imageproc::geometry::{approximate_polygon_dp, convex_hull};
use imageproc::point::Point;
use imageproc::region_labelling::{connected_components, Connectivity};
use nalgebra::{Point2, Vector2};

use super::color::{hue_distance_deg, rgb_to_hsv};

/// Settings of [`segment_in_box`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HsvSegmentConfig {
    /// Pixels within this hue distance of the object's hue belong to it, degrees.
    pub hue_tolerance_deg: f32,
    /// Pixels less saturated than this are background (the table, greys), 0-1.
    pub min_saturation: f32,
    /// Pixels darker than this are background (shadows), 0-1.
    pub min_value: f32,
    /// The object's hue is taken from the central share of the box (each side).
    pub centre_fraction: f64,
    /// Douglas-Peucker tolerance that reduces the hull to its corners, pixels.
    pub polygon_epsilon_px: f64,
    /// Smallest component accepted, as a share of the box area.
    pub min_area_fraction: f64,
    /// Hull sides shorter than this are chamfers of a corner, not sides, pixels.
    pub min_side_px: f64,
    /// The box is moved out by this share of its width or height on each side before the
    /// object is segmented (a detector's box can end a few pixels inside the silhouette; see
    /// [`segment_in_box`]).
    pub box_margin_fraction: f64,
}

impl Default for HsvSegmentConfig {
    fn default() -> Self {
        Self {
            hue_tolerance_deg: 18.0,
            min_saturation: 0.4,
            min_value: 0.12,
            centre_fraction: 0.4,
            polygon_epsilon_px: 2.0,
            min_area_fraction: 0.15,
            min_side_px: 6.0,
            box_margin_fraction: 0.1,
        }
    }
}

/// The segmented object.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Silhouette {
    pub hue_deg: f32,
    pub area_px: usize,
    /// Convex hull corners, image pixels, in contour order.
    pub corners_px: Vec<[f64; 2]>,
}

/// Why no silhouette was found.
#[derive(Debug, Clone, PartialEq, thiserror::Error, serde::Serialize)]
pub enum SegmentFailure {
    #[error("the box {box_px:?} is empty or outside the image")]
    EmptyBox { box_px: [f64; 4] },
    #[error("no saturated colour at the box centre (the object is grey or textured in many hues)")]
    NoHue,
    #[error("the colour component covers {share:.2} of the box, under the minimum {min:.2}")]
    TooSmall { share: f64, min: f64 },
    #[error("the hull has {corners} corners: not a polygon")]
    TooFewCorners { corners: usize },
}

/// Segments the object in `box_px` (`[x_min, y_min, x_max, y_max]`, pixel-edge coordinates),
/// in the box moved out by `box_margin_fraction` of its width or height on each side: a
/// detector's box can end a few pixels inside the object's silhouette, which cuts the hull
/// along the box's edge and puts false corners there. Colour of the object's hue within that
/// margin that touches the object (a neighbour of that hue, pressed against it) joins its
/// component and pulls the hull out; putting back each grown side that the component still
/// reached was tried and not kept (on the tuning scenes it changed one cube only, with the
/// detector's boxes, from 0.39 mm off to 1.27 mm).
pub fn segment_in_box(
    image: &RgbImage,
    box_px: &[f64; 4],
    config: &HsvSegmentConfig,
) -> Result<Silhouette, SegmentFailure> {
    let (w, h) = (image.width() as i64, image.height() as i64);
    let (bw, bh) = (box_px[2] - box_px[0], box_px[3] - box_px[1]);
    let grow = config.box_margin_fraction.max(0.0);
    let crop = [
        box_px[0] - grow * bw,
        box_px[1] - grow * bh,
        box_px[2] + grow * bw,
        box_px[3] + grow * bh,
    ];
    let x0 = (crop[0].floor() as i64).clamp(0, w);
    let y0 = (crop[1].floor() as i64).clamp(0, h);
    let x1 = (crop[2].ceil() as i64).clamp(0, w);
    let y1 = (crop[3].ceil() as i64).clamp(0, h);
    if !(bw >= 3.0 && bh >= 3.0) || x1 - x0 < 3 || y1 - y0 < 3 {
        return Err(SegmentFailure::EmptyBox { box_px: *box_px });
    }
    let (cw, ch) = ((x1 - x0) as u32, (y1 - y0) as u32);
    let hsv: Vec<_> = (0..ch)
        .flat_map(|y| (0..cw).map(move |x| (x, y)))
        .map(|(x, y)| rgb_to_hsv(image.get_pixel(x0 as u32 + x, y0 as u32 + y).0))
        .collect();
    let at = |x: u32, y: u32| hsv[(y * cw + x) as usize];

    // The dominant hue of the saturated pixels in the centre of the box (not of the grown
    // crop): histogram peak, then the circular mean of the pixels near it.
    let margin = (1.0 - config.centre_fraction).max(0.0) * 0.5;
    let in_crop = |v: f64, lo: i64, len: u32| (v - lo as f64).clamp(0.0, len as f64);
    let (cx0, cx1) = (
        in_crop(box_px[0] + bw * margin, x0, cw) as u32,
        in_crop(box_px[2] - bw * margin, x0, cw).ceil() as u32,
    );
    let (cy0, cy1) = (
        in_crop(box_px[1] + bh * margin, y0, ch) as u32,
        in_crop(box_px[3] - bh * margin, y0, ch).ceil() as u32,
    );
    let mut bins = [0usize; 36];
    let mut centre = Vec::new();
    for y in cy0..cy1.min(ch) {
        for x in cx0..cx1.min(cw) {
            let p = at(x, y);
            if p.saturation >= config.min_saturation && p.value >= config.min_value {
                bins[((p.hue_deg / 10.0) as usize).min(35)] += 1;
                centre.push(p.hue_deg);
            }
        }
    }
    let peak = bins
        .iter()
        .enumerate()
        .max_by_key(|(_, n)| **n)
        .filter(|(_, n)| **n > 0)
        .map(|(i, _)| i as f32 * 10.0 + 5.0)
        .ok_or(SegmentFailure::NoHue)?;
    let (s, c) = centre
        .iter()
        .filter(|hue| hue_distance_deg(**hue, peak) <= config.hue_tolerance_deg)
        .fold((0.0f64, 0.0f64), |(s, c), hue| {
            let a = (*hue as f64).to_radians();
            (s + a.sin(), c + a.cos())
        });
    if s == 0.0 && c == 0.0 {
        return Err(SegmentFailure::NoHue);
    }
    let hue_deg = (s.atan2(c).to_degrees().rem_euclid(360.0)) as f32;

    let mask = image::GrayImage::from_fn(cw, ch, |x, y| {
        let p = at(x, y);
        let inside = p.saturation >= config.min_saturation
            && p.value >= config.min_value
            && hue_distance_deg(p.hue_deg, hue_deg) <= config.hue_tolerance_deg;
        image::Luma([if inside { 255 } else { 0 }])
    });
    // The component with most pixels in the centre region.
    let labels = connected_components(&mask, Connectivity::Eight, image::Luma([0u8]));
    let mut counts = std::collections::HashMap::<u32, (usize, usize)>::new();
    for (x, y, l) in labels.enumerate_pixels() {
        if l.0[0] == 0 {
            continue;
        }
        let e = counts.entry(l.0[0]).or_default();
        e.0 += 1;
        if (cx0..cx1).contains(&x) && (cy0..cy1).contains(&y) {
            e.1 += 1;
        }
    }
    let (label, (area_px, _)) = counts
        .into_iter()
        .max_by_key(|(label, (_, central))| (*central, std::cmp::Reverse(*label)))
        .ok_or(SegmentFailure::NoHue)?;
    // The share of the box within the image (a box may hang off its edge).
    let clipped = |lo: f64, hi: f64, n: i64| {
        ((hi.ceil() as i64).clamp(0, n) - (lo.floor() as i64).clamp(0, n)).max(1) as f64
    };
    let share =
        area_px as f64 / (clipped(box_px[0], box_px[2], w) * clipped(box_px[1], box_px[3], h));
    if share < config.min_area_fraction {
        return Err(SegmentFailure::TooSmall {
            share,
            min: config.min_area_fraction,
        });
    }
    let component = image::GrayImage::from_fn(cw, ch, |x, y| {
        image::Luma([if labels.get_pixel(x, y).0[0] == label {
            255
        } else {
            0
        }])
    });
    let outer: Vec<Point<i32>> = find_contours::<i32>(&component)
        .into_iter()
        .filter(|c| c.border_type == BorderType::Outer)
        .max_by_key(|c| c.points.len())
        .map(|c| c.points)
        .unwrap_or_default();
    let mut hull = convex_hull(outer.clone());
    if hull.len() < 3 {
        return Err(SegmentFailure::TooFewCorners {
            corners: hull.len(),
        });
    }
    // Douglas-Peucker on the closed hull: split it at the vertex farthest from the first into
    // two open chains, simplify each, join them.
    let d2 = |a: &Point<i32>, b: &Point<i32>| {
        let (dx, dy) = ((a.x - b.x) as i64, (a.y - b.y) as i64);
        dx * dx + dy * dy
    };
    let far = (1..hull.len())
        .max_by_key(|&i| d2(&hull[0], &hull[i]))
        .unwrap_or(1);
    let eps = config.polygon_epsilon_px.max(1e-3);
    let mut polygon = approximate_polygon_dp(&hull[..=far], eps, false);
    polygon.pop();
    hull.push(hull[0]);
    let mut second = approximate_polygon_dp(&hull[far..], eps, false);
    second.pop();
    polygon.extend(second);
    let corners = refined_corners(&polygon, &outer, config.min_side_px, 0.5);
    if corners.len() < 3 {
        return Err(SegmentFailure::TooFewCorners {
            corners: corners.len(),
        });
    }
    Ok(Silhouette {
        hue_deg,
        area_px,
        corners_px: corners
            .into_iter()
            .map(|p| [p.x + x0 as f64, p.y + y0 as f64])
            .collect(),
    })
}

/// Corners of a convex polygon refined on the contour: each side at least `min_side_px` long
/// is replaced by the total-least-squares line through the contour points along its middle 70 %
/// (within 1.5 px of it), moved out by `offset_px`; neighbouring kept sides are intersected.
/// Shorter sides (a corner cut by the polygon approximation) are dropped, so their two
/// neighbours meet at the true corner.
fn refined_corners(
    polygon: &[Point<i32>],
    contour: &[Point<i32>],
    min_side_px: f64,
    offset_px: f64,
) -> Vec<Point2<f64>> {
    let n = polygon.len();
    if n < 3 {
        return Vec::new();
    }
    let pts: Vec<Point2<f64>> = polygon
        .iter()
        .map(|p| Point2::new(p.x as f64, p.y as f64))
        .collect();
    let centroid = pts.iter().fold(Vector2::zeros(), |a, p| a + p.coords) / n as f64;
    let contour: Vec<Vector2<f64>> = contour
        .iter()
        .map(|p| Vector2::new(p.x as f64, p.y as f64))
        .collect();
    // Side i runs from pts[i] to pts[i + 1]: the line normal . p = d, the normal pointing out.
    let sides: Vec<(Vector2<f64>, f64)> = (0..n)
        .filter_map(|i| {
            let (a, b) = (pts[i], pts[(i + 1) % n]);
            let length = (b - a).norm();
            if length < min_side_px {
                return None;
            }
            let t = (b - a) / length;
            let normal = Vector2::new(t.y, -t.x);
            let near: Vec<&Vector2<f64>> = contour
                .iter()
                .filter(|q| {
                    let s = t.dot(&(*q - a.coords));
                    s > 0.15 * length
                        && s < 0.85 * length
                        && normal.dot(&(*q - a.coords)).abs() <= 1.5
                })
                .collect();
            let (mut normal, d) = if near.len() >= 3 {
                let m = near.iter().fold(Vector2::zeros(), |acc, q| acc + *q) / near.len() as f64;
                let mut scatter = nalgebra::Matrix2::zeros();
                for q in &near {
                    let e = *q - m;
                    scatter += e * e.transpose();
                }
                let eig = scatter.symmetric_eigen();
                let k = if eig.eigenvalues[0] <= eig.eigenvalues[1] {
                    0
                } else {
                    1
                };
                let nrm: Vector2<f64> = eig.eigenvectors.column(k).into_owned();
                (nrm, nrm.dot(&m))
            } else {
                (normal, normal.dot(&a.coords))
            };
            let mut d = d;
            if normal.dot(&(a.coords - centroid)) < 0.0 {
                normal = -normal;
                d = -d;
            }
            Some((normal, d + offset_px))
        })
        .collect();
    let n = sides.len();
    if n < 3 {
        return Vec::new();
    }
    (0..n)
        .filter_map(|i| {
            let prev = sides[(i + n - 1) % n];
            let next = sides[i];
            let det = prev.0.x * next.0.y - prev.0.y * next.0.x;
            if det.abs() < 1e-6 {
                return None;
            }
            let x = (prev.1 * next.0.y - next.1 * prev.0.y) / det;
            let y = (prev.0.x * next.1 - next.0.x * prev.1) / det;
            Some(Point2::new(x, y))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A red square on a wood-coloured background: pixels 30-70 by 20-50, so its pixel edges
    /// run from x = 29.5 to 70.5 and from y = 19.5 to 50.5.
    fn red_square_on_wood() -> RgbImage {
        let mut image = RgbImage::from_pixel(100, 80, image::Rgb([150, 110, 70]));
        for y in 20..51 {
            for x in 30..71 {
                image.put_pixel(x, y, image::Rgb([200, 20, 25]));
            }
        }
        image
    }

    /// The silhouette is [`red_square_on_wood`]'s square: its area and its four corners.
    fn assert_is_the_square(s: &Silhouette) {
        assert_eq!(s.area_px, 41 * 31);
        assert_eq!(s.corners_px.len(), 4, "{:?}", s.corners_px);
        for want in [[29.5, 19.5], [70.5, 19.5], [70.5, 50.5], [29.5, 50.5]] {
            assert!(
                s.corners_px
                    .iter()
                    .any(|c| (c[0] - want[0]).abs() < 1e-6 && (c[1] - want[1]).abs() < 1e-6),
                "{want:?} not in {:?}",
                s.corners_px
            );
        }
    }

    #[test]
    fn a_red_square_on_wood_gives_its_four_corners() {
        let image = red_square_on_wood();
        let s = segment_in_box(
            &image,
            &[25.0, 15.0, 76.0, 56.0],
            &HsvSegmentConfig::default(),
        )
        .unwrap();
        assert!(s.hue_deg < 5.0 || s.hue_deg > 355.0, "{}", s.hue_deg);
        assert_is_the_square(&s);
    }

    #[test]
    fn a_box_that_ends_inside_the_object_does_not_cut_its_corners() {
        // A detector's box 3 px inside the square's right edge and 2 px inside its bottom
        // edge: grown by a tenth of its size on each side it holds the whole square, so the
        // corners are the square's and none lies on the box's edge.
        let image = red_square_on_wood();
        let b = [29.5, 19.5, 67.5, 48.5];
        let s = segment_in_box(&image, &b, &HsvSegmentConfig::default()).unwrap();
        assert_is_the_square(&s);
        // Without the margin the hull follows the box's edges.
        let tight = HsvSegmentConfig {
            box_margin_fraction: 0.0,
            ..HsvSegmentConfig::default()
        };
        let s = segment_in_box(&image, &b, &tight).unwrap();
        assert!(
            s.corners_px.iter().any(|c| (c[0] - 67.5).abs() < 1.0),
            "{:?}",
            s.corners_px
        );
    }

    #[test]
    fn a_grey_object_has_no_hue() {
        let image = RgbImage::from_pixel(50, 50, image::Rgb([120, 120, 120]));
        assert_eq!(
            segment_in_box(
                &image,
                &[5.0, 5.0, 45.0, 45.0],
                &HsvSegmentConfig::default()
            ),
            Err(SegmentFailure::NoHue)
        );
    }
}
