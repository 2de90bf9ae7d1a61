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

/// Why a corner file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum CornerError {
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
    // Numeric pair ids in numeric order (2 before 10), others as text.
    pair_ids.sort_by(|a, b| match (a.parse::<u64>(), b.parse::<u64>()) {
        (Ok(x), Ok(y)) => x.cmp(&y),
        _ => a.cmp(b),
    });
    let mut left = Vec::with_capacity(pair_ids.len());
    let mut right = Vec::with_capacity(pair_ids.len());
    for pair in &pair_ids {
        for (is_right, out) in [(false, &mut left), (true, &mut right)] {
            let (view, _) = views.remove(&(pair.clone(), is_right)).ok_or_else(|| {
                fail(format!(
                    "pair {pair} has corners for one camera only (no {} view)",
                    if is_right { "right" } else { "left" }
                ))
            })?;
            out.push(view);
        }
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

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = "pair_id,camera,corner_index,col,row,x_px,y_px\n\
        2,left,0,0,0,10.5,20.25\n\
        2,right,0,0,0,8.5,20.0\n\
        10,left,0,1,0,30,40\n\
        10,right,0,1,0,28,40\n";

    #[test]
    fn reads_views_in_numeric_pair_order_with_board_coordinates() {
        let c = parse_stereo_corners(GOOD, Path::new("c.csv"), 0.025, Some((9, 6))).unwrap();
        assert_eq!(c.pair_ids, vec!["2", "10"]);
        assert_eq!(c.left[1].board_m[0], Point2::new(0.025, 0.0));
        assert_eq!(c.left[0].image_px[0], Point2::new(10.5, 20.25));
        assert_eq!(c.right[0].image_px[0], Point2::new(8.5, 20.0));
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
        assert!(e.contains("line 3") && e.contains("left` or `right"), "{e}");
        let e = err(GOOD, Some((1, 6)));
        assert!(e.contains("outside the 1x6 pattern"), "{e}");
        let e = err(&GOOD.replace("10,right,0,1,0,28,40\n", ""), None);
        assert!(e.contains("pair 10") && e.contains("no right view"), "{e}");
        let e = err(&format!("{GOOD}2,left,0,0,0,11,21\n"), None);
        assert!(e.contains("given twice"), "{e}");
        assert!(parse_stereo_corners(GOOD, Path::new("c.csv"), 0.0, None).is_err());
    }
}
