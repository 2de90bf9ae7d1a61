//! Chessboard corner files: the corners of stereo board views, as a detector wrote them.
//!
//! CSV with a header line naming at least these columns (any order, extra columns ignored):
//! `pair_id,camera,col,row,x_px,y_px`. `camera` is `left` or `right`; `col, row` index the inner
//! corner on the board (0-based), `x_px, y_px` its image position (x right, y down, the centre of
//! the top-left pixel at (0, 0)). This is the layout of the OpenCV reference corners in
//! `tests/data/opencv_stereo_chessboard/`. Board coordinates are `(col, row) * square`, in metres.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::Point2;

use crate::geometry::calibration::BoardView;

/// Why a corner file could not be read (or corners found in images).
#[derive(Debug, thiserror::Error)]
pub enum CornerError {
    #[error("{path}: {problem}")]
    Images { path: PathBuf, problem: String },
    #[error("{path}: cannot read: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {problem}")]
    Format { path: PathBuf, problem: String },
}

/// The views of the board seen by both cameras, in `pair_id` order.
#[derive(Debug, Clone, PartialEq)]
pub struct StereoCorners {
    pub pair_ids: Vec<String>,
    pub left: Vec<BoardView>,
    pub right: Vec<BoardView>,
}

/// Reads a corner file; `square_m` is the board's square size. `pattern` (inner corners
/// `cols x rows`), when given, is checked: every corner must index inside it.
pub fn read_stereo_corners(
    path: &Path,
    square_m: f64,
    pattern: Option<(usize, usize)>,
) -> Result<StereoCorners, CornerError> {
    let text = std::fs::read_to_string(path).map_err(|source| CornerError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    parse_stereo_corners(&text, path, square_m, pattern)
}

/// [`read_stereo_corners`] on the file's text (`path` names it in errors).
pub fn parse_stereo_corners(
    text: &str,
    path: &Path,
    square_m: f64,
    pattern: Option<(usize, usize)>,
) -> Result<StereoCorners, CornerError> {
    let fail = |problem: String| CornerError::Format {
        path: path.to_path_buf(),
        problem,
    };
    if !(square_m.is_finite() && square_m > 0.0) {
        return Err(fail(format!(
            "square size {square_m} m: expected a positive length"
        )));
    }
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let (_, header) = lines
        .next()
        .ok_or_else(|| fail("empty file: expected a CSV header line".into()))?;
    let columns: Vec<&str> = header.split(',').map(str::trim).collect();
    let column = |name: &str| {
        columns.iter().position(|c| *c == name).ok_or_else(|| {
            fail(format!(
                "header has no `{name}` column (expected pair_id,camera,col,row,x_px,y_px; found {header})"
            ))
        })
    };
    let (c_pair, c_camera, c_col, c_row, c_x, c_y) = (
        column("pair_id")?,
        column("camera")?,
        column("col")?,
        column("row")?,
        column("x_px")?,
        column("y_px")?,
    );
    // (pair, is_right) -> view, and the (col, row) already seen in it.
    type Views = BTreeMap<(String, bool), (BoardView, Vec<(usize, usize)>)>;
    let mut views: Views = BTreeMap::new();
    for (index, line) in lines {
        let line_no = index + 1;
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let field = |k: usize, name: &str| {
            fields
                .get(k)
                .copied()
                .ok_or_else(|| fail(format!("line {line_no}: no `{name}` field")))
        };
        let number = |k: usize, name: &str| -> Result<f64, CornerError> {
            let v = field(k, name)?;
            v.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| fail(format!("line {line_no}: `{name}` is {v:?}, not a number")))
        };
        let index_field = |k: usize, name: &str| -> Result<usize, CornerError> {
            let v = field(k, name)?;
            v.parse::<usize>().map_err(|_| {
                fail(format!(
                    "line {line_no}: `{name}` is {v:?}, not a corner index (0, 1, ...)"
                ))
            })
        };
        let pair = field(c_pair, "pair_id")?.to_string();
        let right = match field(c_camera, "camera")? {
            "left" => false,
            "right" => true,
            other => {
                return Err(fail(format!(
                    "line {line_no}: camera {other:?}: expected `left` or `right`"
                )))
            }
        };
        let (col, row) = (index_field(c_col, "col")?, index_field(c_row, "row")?);
        if let Some((cols, rows)) = pattern {
            if col >= cols || row >= rows {
                return Err(fail(format!(
                    "line {line_no}: corner ({col}, {row}) lies outside the {cols}x{rows} pattern"
                )));
            }
        }
        let (x, y) = (number(c_x, "x_px")?, number(c_y, "y_px")?);
        let (view, seen) = views.entry((pair.clone(), right)).or_insert_with(|| {
            (
                BoardView {
                    board_m: Vec::new(),
                    image_px: Vec::new(),
                },
                Vec::new(),
            )
        });
        if seen.contains(&(col, row)) {
            return Err(fail(format!(
                "line {line_no}: corner ({col}, {row}) of pair {pair} ({}) given twice",
                if right { "right" } else { "left" }
            )));
        }
        seen.push((col, row));
        view.board_m
            .push(Point2::new(col as f64 * square_m, row as f64 * square_m));
        view.image_px.push(Point2::new(x, y));
    }
    let mut pair_ids: Vec<String> = views.keys().map(|(p, _)| p.clone()).collect();
    pair_ids.dedup();
    sort_pair_ids(&mut pair_ids);
    let mut left = Vec::with_capacity(pair_ids.len());
    let mut right = Vec::with_capacity(pair_ids.len());
    for pair in &pair_ids {
        let mut sides = Vec::with_capacity(2);
        for is_right in [false, true] {
            let (view, seen) = views.remove(&(pair.clone(), is_right)).ok_or_else(|| {
                fail(format!(
                    "pair {pair} has corners for one camera only (no {} view)",
                    if is_right { "right" } else { "left" }
                ))
            })?;
            // Row by row, column fastest, whatever the file's line order: left and right then
            // pair up by board corner.
            let mut order: Vec<usize> = (0..seen.len()).collect();
            order.sort_by_key(|&k| (seen[k].1, seen[k].0));
            let sorted = BoardView {
                board_m: order.iter().map(|&k| view.board_m[k]).collect(),
                image_px: order.iter().map(|&k| view.image_px[k]).collect(),
            };
            let keys: Vec<(usize, usize)> = order.iter().map(|&k| seen[k]).collect();
            sides.push((sorted, keys));
        }
        let (r, rk) = sides
            .pop()
            .ok_or_else(|| fail(format!("pair {pair}: no views")))?;
        let (l, lk) = sides
            .pop()
            .ok_or_else(|| fail(format!("pair {pair}: no views")))?;
        if lk != rk {
            return Err(fail(format!(
                "pair {pair}: the left view has {} corners and the right {}, not the same ones: both cameras must see the same corners",
                lk.len(),
                rk.len()
            )));
        }
        if lk.len() < 4 {
            return Err(fail(format!(
                "pair {pair}: {} corners; a view needs at least 4",
                lk.len()
            )));
        }
        left.push(l);
        right.push(r);
    }
    if pair_ids.is_empty() {
        return Err(fail("no corners after the header".into()));
    }
    Ok(StereoCorners {
        pair_ids,
        left,
        right,
    })
}

/// The inner corners of a `cols x rows` board on its plane (m), in OpenCV's order: row by row,
/// the column index fastest, the first corner at the origin.
pub fn board_points(cols: usize, rows: usize, square_m: f64) -> Vec<Point2<f64>> {
    (0..cols * rows)
        .map(|i| Point2::new((i % cols) as f64 * square_m, (i / cols) as f64 * square_m))
        .collect()
}

/// Sorts pair ids as a person numbers them: numbers in numeric order (2 before 10), then the
/// others as text (a total order).
fn sort_pair_ids(ids: &mut [String]) {
    ids.sort_by_key(|p| {
        let n = p.parse::<u64>().ok();
        (n.is_none(), n, p.clone())
    });
}

/// Writes corners in the format [`read_stereo_corners`] reads (with a `corner_index` column).
pub fn to_csv(corners: &StereoCorners, cols: usize) -> String {
    let mut out = String::from("pair_id,camera,corner_index,col,row,x_px,y_px\n");
    for (k, pair) in corners.pair_ids.iter().enumerate() {
        for (camera, views) in [("left", &corners.left), ("right", &corners.right)] {
            let Some(view) = views.get(k) else { continue };
            for (i, p) in view.image_px.iter().enumerate() {
                let (col, row) = (i % cols.max(1), i / cols.max(1));
                out.push_str(&format!(
                    "{pair},{camera},{i},{col},{row},{:.6},{:.6}\n",
                    p.x, p.y
                ));
            }
        }
    }
    out
}

/// Corners found in stereo image pairs (feature `opencv`): the images of `dir` whose names start
/// with `left` and `right` (any case) and agree after that prefix (`left01.jpg` with
/// `right01.png`) are the pairs; each board is found with OpenCV
/// ([`crate::perception::chessboard`]). Pairs where either board is not found are left out and
/// named in the returned warnings. Returns the corners and the image size (all images must share
/// it).
#[cfg(feature = "opencv")]
pub fn from_images(
    dir: &Path,
    (cols, rows): (usize, usize),
    square_m: f64,
) -> Result<(StereoCorners, crate::geometry::ImageSize, Vec<String>), CornerError> {
    use crate::perception::{chessboard, image::load_gray};
    let fail = |path: &Path, problem: String| CornerError::Images {
        path: path.to_path_buf(),
        problem,
    };
    if !(square_m.is_finite() && square_m > 0.0) {
        return Err(fail(
            dir,
            format!("square size {square_m} m: expected a positive length"),
        ));
    }
    let entries = std::fs::read_dir(dir).map_err(|source| CornerError::Read {
        path: dir.to_path_buf(),
        source,
    })?;
    // key (the name after the prefix, without extension) -> (left, right)
    let mut pairs: BTreeMap<String, (Option<PathBuf>, Option<PathBuf>)> = BTreeMap::new();
    for entry in entries.flatten() {
        let path = entry.path();
        let is_image = path
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| ["png", "jpg", "jpeg"].contains(&e.to_ascii_lowercase().as_str()));
        let Some(stem) = path.file_stem().and_then(|s| s.to_str()) else {
            continue;
        };
        if !is_image || !path.is_file() {
            continue;
        }
        let lower = stem.to_ascii_lowercase();
        let (key, is_right) = if let Some(key) = lower.strip_prefix("left") {
            (key, false)
        } else if let Some(key) = lower.strip_prefix("right") {
            (key, true)
        } else {
            continue;
        };
        let entry = pairs.entry(key.to_string()).or_default();
        let slot = if is_right { &mut entry.1 } else { &mut entry.0 };
        if let Some(other) = slot {
            return Err(fail(
                &path,
                format!(
                    "{} has the same name after left/right: one image per camera and pose",
                    other.display()
                ),
            ));
        }
        *slot = Some(path.clone());
    }
    let mut warnings = Vec::new();
    let mut size: Option<(crate::geometry::ImageSize, PathBuf)> = None;
    let mut found = StereoCorners {
        pair_ids: Vec::new(),
        left: Vec::new(),
        right: Vec::new(),
    };
    let mut keys: Vec<String> = pairs.keys().cloned().collect();
    sort_pair_ids(&mut keys);
    for key in &keys {
        let Some((left, right)) = pairs.get(key) else {
            continue;
        };
        let (Some(left), Some(right)) = (left, right) else {
            let have = left
                .as_ref()
                .or(right.as_ref())
                .map(|p| p.display().to_string());
            warnings.push(format!(
                "{}: no image of the other camera with the same name after left/right; left out",
                have.unwrap_or_default()
            ));
            continue;
        };
        let mut views = Vec::with_capacity(2);
        for path in [left, right] {
            let image = load_gray(path).map_err(|e| fail(path, e.to_string()))?;
            let this = crate::geometry::ImageSize::new(image.width as u32, image.height as u32);
            match &size {
                None => size = Some((this, path.clone())),
                Some((s, first)) if *s != this => {
                    return Err(fail(
                        path,
                        format!(
                            "{}x{} pixels, but {} is {}x{}: the images of a calibration must share one size",
                            this.width_px, this.height_px, first.display(), s.width_px, s.height_px
                        ),
                    ))
                }
                Some(_) => {}
            }
            let corners = chessboard::find_corners(&image, cols, rows)
                .map_err(|e| fail(path, e.to_string()))?;
            match corners {
                Some(c) => views.push(c),
                None => {
                    warnings.push(format!(
                        "{}: no {cols}x{rows} chessboard found; pair {key:?} left out",
                        path.display()
                    ));
                    break;
                }
            }
        }
        if let [l, r] = views.as_slice() {
            let board = board_points(cols, rows, square_m);
            found.pair_ids.push(if key.is_empty() {
                "0".into()
            } else {
                key.clone()
            });
            found.left.push(BoardView {
                board_m: board.clone(),
                image_px: l.clone(),
            });
            found.right.push(BoardView {
                board_m: board,
                image_px: r.clone(),
            });
        }
    }
    let Some((size, _)) = size else {
        return Err(fail(
            dir,
            "no stereo pairs: expected images named left*.png|jpg and right*.png|jpg".into(),
        ));
    };
    Ok((found, size, warnings))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Pairs 2 and 10, four corners each (the left view of pair 10 in shuffled line order).
    const GOOD: &str = "pair_id,camera,corner_index,col,row,x_px,y_px\n\
        2,left,0,0,0,10.5,20.25\n\
        2,left,1,1,0,40,20\n\
        2,left,9,0,1,10,50\n\
        2,left,10,1,1,40,50\n\
        2,right,0,0,0,8.5,20.0\n\
        2,right,1,1,0,38,20\n\
        2,right,9,0,1,8,50\n\
        2,right,10,1,1,38,50\n\
        10,left,10,1,1,60,70\n\
        10,left,0,0,0,30,40\n\
        10,left,9,0,1,30,70\n\
        10,left,1,1,0,60,40\n\
        10,right,0,0,0,28,40\n\
        10,right,1,1,0,58,40\n\
        10,right,9,0,1,28,70\n\
        10,right,10,1,1,58,70\n";

    #[test]
    fn reads_views_in_numeric_pair_order_with_board_coordinates() {
        let c = parse_stereo_corners(GOOD, Path::new("c.csv"), 0.025, Some((9, 6))).unwrap();
        assert_eq!(c.pair_ids, vec!["2", "10"]);
        assert_eq!(c.left[0].image_px[0], Point2::new(10.5, 20.25));
        assert_eq!(c.right[0].image_px[0], Point2::new(8.5, 20.0));
        // Sorted row by row whatever the line order, so left and right pair up by corner.
        assert_eq!(c.left[1].board_m[0], Point2::new(0.0, 0.0));
        assert_eq!(c.left[1].board_m[1], Point2::new(0.025, 0.0));
        assert_eq!(c.left[1].board_m[3], Point2::new(0.025, 0.025));
        assert_eq!(c.left[1].image_px[3], Point2::new(60.0, 70.0));
        assert_eq!(c.left[1].board_m, c.right[1].board_m);
        let mut ids = vec![
            "b".to_string(),
            "10".into(),
            "9".into(),
            "1a".into(),
            "2".into(),
        ];
        sort_pair_ids(&mut ids);
        assert_eq!(ids, vec!["2", "9", "10", "1a", "b"]);
    }

    #[test]
    fn bad_files_name_the_line_and_field() {
        let err = |text: &str, pattern| {
            parse_stereo_corners(text, Path::new("c.csv"), 0.025, pattern)
                .unwrap_err()
                .to_string()
        };
        assert!(err("", None).contains("empty file"));
        assert!(err("pair_id,camera,col,row,x_px\n", None).contains("no `y_px` column"));
        let e = err(&GOOD.replace("10.5", "ten"), None);
        assert!(e.contains("line 2") && e.contains("x_px"), "{e}");
        let e = err(&GOOD.replace("2,right", "2,middle"), None);
        assert!(e.contains("line 6") && e.contains("left` or `right"), "{e}");
        let e = err(GOOD, Some((1, 6)));
        assert!(e.contains("outside the 1x6 pattern"), "{e}");
        let right_10: String = GOOD
            .lines()
            .filter(|l| !l.starts_with("10,right"))
            .map(|l| format!("{l}\n"))
            .collect();
        let e = err(&right_10, None);
        assert!(e.contains("pair 10") && e.contains("no right view"), "{e}");
        let e = err(&GOOD.replace("10,right,10,1,1,58,70\n", ""), None);
        assert!(
            e.contains("pair 10") && e.contains("not the same ones"),
            "{e}"
        );
        let few: String = GOOD
            .lines()
            .filter(|l| !l.contains(",10,1,1,"))
            .map(|l| format!("{l}\n"))
            .collect();
        let e = err(&few, None);
        assert!(e.contains("3 corners") && e.contains("at least 4"), "{e}");
        let e = err(&format!("{GOOD}2,left,0,0,0,11,21\n"), None);
        assert!(e.contains("given twice"), "{e}");
        assert!(parse_stereo_corners(GOOD, Path::new("c.csv"), 0.0, None).is_err());
    }
}
