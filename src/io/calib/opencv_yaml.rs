//! OpenCV FileStorage YAML, as `cv::FileStorage` writes it for `stereoCalibrate`,
//! `stereoRectify` and `calibrateCamera` results.
//!
//! ```text
//! %YAML:1.0
//! ---
//! image_width: 640
//! image_height: 480
//! M1: !!opencv-matrix
//!    rows: 3
//!    cols: 3
//!    dt: d
//!    data: [ 5.3480326845051309e+02, 0., 3.3568643204394891e+02, 0.,
//!        5.3480326845051309e+02, 2.4066183054066337e+02, 0., 0., 1. ]
//! D1: ...   (1x4, 1x5, 1x8, 1x12, 1x14 or Nx1: k1 k2 p1 p2 [k3 [k4 k5 k6 [s1..s4 [tx ty]]]])
//! M2: ...   D2: ...
//! R: ...    (3x3, or a 3x1 Rodrigues vector)   T: ... (3x1 or 1x3, in the calibration's unit)
//! E: ...    F: ...    (optional; checked against R, T and M1, M2)
//! R1: ...   R2: ...   P1: ...   P2: ...   Q: ... (optional; R1 R2 P1 P2 checked against R, T)
//! ```
//!
//! `R, T` are `right_from_left` (`p_right = R p_left + T`), the project's own convention. `T`
//! is in the unit of the chessboard squares the calibration used; the project reads it as metres.
//!
//! The `%YAML:1.0` directive is not standard YAML, so this module has its own small parser for
//! the subset `FileStorage` writes: top-level `key: value` lines whose value is a scalar, a flow
//! sequence `[ ... ]` (which may span lines), a block sequence of scalars, or an
//! `!!opencv-matrix` mapping (`rows`, `cols`, `dt`, `data`). Other nested values are skipped.
//! Syntax errors give the line; every error names the file and the key.
//!
//! OpenCV's stereo files often have no image size; `image_width`/`image_height` or
//! `imageSize`/`image_size` (`[w, h]`) are read when present, otherwise the caller must give one
//! ([`ReadOptions::image_size`]).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::{DMatrix, Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

use super::{read_text, resolve_image_size, write_text, CalibError, ReadOptions};
use crate::geometry::transform::{rotation_from_matrix, skew, ROTATION_TOLERANCE};
use crate::geometry::{Distortion, ImageSize, PinholeCamera, Rectification, StereoRig};

const FORMAT: &str = "OpenCV FileStorage YAML";

/// Largest disagreement accepted between a file's `E` (or `F`) and the one computed from its
/// `R`, `T` (and `M1`, `M2`), both scaled to unit Frobenius norm with the sign fixed.
///
/// `stereoCalibrate` computes `E` and `F` from the same `R`, `T` it writes, so a file printed with
/// OpenCV's 17 digits agrees to about 1e-15, and one printed with 6 significant digits (relative
/// error 5e-6 per entry) to about 1e-5. A matrix from another calibration, a transposed `E` or a
/// different convention is off by order 1.
pub const EPIPOLAR_TOLERANCE: f64 = 1e-4;

/// Whether a text looks like OpenCV FileStorage YAML: it starts with OpenCV's `%YAML:` directive
/// or holds an `!!opencv-matrix`.
pub fn looks_like(text: &str) -> bool {
    text.trim_start_matches('\u{feff}')
        .trim_start()
        .starts_with("%YAML:")
        || text.contains("!!opencv-matrix")
}

// ---------------------------------------------------------------------------------------------
// The FileStorage subset.

/// One number or word of a sequence, with the line it is on.
#[derive(Debug, Clone, PartialEq)]
struct Item {
    text: String,
    line: usize,
}

/// An `!!opencv-matrix`, as written; checked only when it is used.
#[derive(Debug, Clone, PartialEq)]
struct Mat {
    rows: usize,
    cols: usize,
    dt: String,
    data: Vec<f64>,
    line: usize,
}

#[derive(Debug, Clone, PartialEq)]
enum Value {
    Scalar(String),
    Sequence(Vec<Item>),
    Matrix(Mat),
    /// A value this reader does not interpret (a mapping, another tag), named for errors.
    Other(String),
}

#[derive(Debug, Clone)]
struct Entry {
    value: Value,
    line: usize,
    /// Index into [`Storage::files`].
    file: usize,
}

/// The top level of one or more FileStorage files (intrinsics and extrinsics may be two files).
#[derive(Debug, Clone, Default)]
struct Storage {
    files: Vec<PathBuf>,
    entries: BTreeMap<String, Entry>,
}

fn syntax(path: &Path, line: usize, message: impl std::fmt::Display) -> CalibError {
    CalibError::Syntax {
        path: path.to_path_buf(),
        format: FORMAT,
        message: format!("line {line}: {message}"),
    }
}

/// The line without its comment (`#` at the start or after a blank, outside quotes).
fn strip_comment(line: &str) -> &str {
    let mut quote: Option<char> = None;
    let mut previous_blank = true;
    for (i, c) in line.char_indices() {
        match quote {
            Some(q) if c == q => quote = None,
            Some(_) => {}
            None if c == '"' || c == '\'' => quote = Some(c),
            None if c == '#' && previous_blank => return &line[..i],
            None => {}
        }
        previous_blank = c.is_whitespace();
    }
    line
}

fn indent_of(line: &str) -> usize {
    line.len() - line.trim_start().len()
}

/// `key: rest` (the colon followed by a blank or the end of the line).
fn split_key(line: &str) -> Option<(&str, &str)> {
    let bytes = line.as_bytes();
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b':'
            && (i + 1 == bytes.len() || bytes[i + 1] == b' ' || bytes[i + 1] == b'\t')
        {
            let key = line[..i].trim();
            let key = key.trim_matches('"');
            return (!key.is_empty() && !key.contains(' ')).then_some((key, &line[i + 1..]));
        }
        i += 1;
    }
    None
}

fn unquote(s: &str) -> String {
    let s = s.trim();
    for q in ['"', '\''] {
        if s.len() >= 2 && s.starts_with(q) && s.ends_with(q) {
            return s[1..s.len() - 1].to_string();
        }
    }
    s.to_string()
}

/// A number as FileStorage writes it: `0.`, `-1.`, `5.3e+02`, `.Nan`, `.Inf`, `-.Inf`.
fn parse_number(text: &str) -> Option<f64> {
    let lower = text.to_ascii_lowercase();
    match lower.as_str() {
        ".nan" => Some(f64::NAN),
        ".inf" | "+.inf" => Some(f64::INFINITY),
        "-.inf" => Some(f64::NEG_INFINITY),
        _ => {
            let ok = !lower.is_empty()
                && lower
                    .chars()
                    .all(|c| c.is_ascii_digit() || matches!(c, '.' | '-' | '+' | 'e'));
            if ok {
                lower.parse::<f64>().ok()
            } else {
                None
            }
        }
    }
}

/// Reads a flow sequence whose `[` starts `first` (on line `first_line`); `next` is the index of
/// the following line in `lines` and is advanced past the closing `]`.
fn parse_flow(
    lines: &[&str],
    next: &mut usize,
    first: &str,
    first_line: usize,
    path: &Path,
    key: &str,
) -> Result<Vec<Item>, CalibError> {
    let mut items = Vec::new();
    let mut current = String::new();
    let mut current_line = first_line;
    let mut text = first.strip_prefix('[').unwrap_or(first);
    let mut line_no = first_line;
    loop {
        for (i, c) in text.char_indices() {
            match c {
                ',' | ']' => {
                    let item = current.trim();
                    if !item.is_empty() {
                        items.push(Item {
                            text: item.to_string(),
                            line: current_line,
                        });
                    } else if c == ',' {
                        return Err(syntax(
                            path,
                            line_no,
                            format!("`{key}`: empty entry in a sequence"),
                        ));
                    }
                    // An empty item before `]` is `[ ]` or a trailing comma: tolerated.
                    current.clear();
                    if c == ']' {
                        let rest = text[i + 1..].trim();
                        if !rest.is_empty() {
                            return Err(syntax(
                                path,
                                line_no,
                                format!("`{key}`: unexpected `{rest}` after `]`"),
                            ));
                        }
                        return Ok(items);
                    }
                }
                '[' | '{' => {
                    return Err(syntax(
                        path,
                        line_no,
                        format!("`{key}`: nested sequences or mappings are not supported here"),
                    ))
                }
                c => {
                    if current.trim().is_empty() && !c.is_whitespace() {
                        current_line = line_no;
                    }
                    current.push(c);
                }
            }
        }
        current.push(' ');
        let Some(raw) = lines.get(*next) else {
            return Err(syntax(
                path,
                first_line,
                format!("`{key}`: the sequence opened here is never closed with `]`"),
            ));
        };
        text = strip_comment(raw);
        line_no = *next + 1;
        *next += 1;
    }
}

/// Skips the indented lines that belong to the entry before `next`; returns whether they were a
/// block sequence (`- item` lines) and its items.
fn take_block(lines: &[&str], next: &mut usize) -> (Vec<Item>, bool) {
    let mut items = Vec::new();
    let mut all_dashes = true;
    let mut any = false;
    while let Some(raw) = lines.get(*next) {
        let line = strip_comment(raw);
        if line.trim().is_empty() {
            *next += 1;
            continue;
        }
        if indent_of(line) == 0 && !line.trim_start().starts_with("- ") {
            break;
        }
        any = true;
        match line.trim_start().strip_prefix("- ") {
            Some(item) if !item.contains(": ") => items.push(Item {
                text: unquote(item),
                line: *next + 1,
            }),
            _ => all_dashes = false,
        }
        *next += 1;
    }
    (items, any && all_dashes)
}

/// Reads the `rows`/`cols`/`dt`/`data` lines of an `!!opencv-matrix` that starts after `next`.
fn parse_matrix(
    lines: &[&str],
    next: &mut usize,
    key: &str,
    key_line: usize,
    path: &Path,
) -> Result<Mat, CalibError> {
    let mut rows = None;
    let mut cols = None;
    let mut dt = None;
    let mut data = None;
    while let Some(raw) = lines.get(*next) {
        let line = strip_comment(raw);
        if line.trim().is_empty() {
            *next += 1;
            continue;
        }
        if indent_of(line) == 0 {
            break;
        }
        let line_no = *next + 1;
        *next += 1;
        let Some((field, rest)) = split_key(line.trim_start()) else {
            return Err(syntax(
                path,
                line_no,
                format!(
                    "matrix `{key}`: expected `rows:`, `cols:`, `dt:` or `data:`, found `{}`",
                    line.trim()
                ),
            ));
        };
        let rest = rest.trim();
        let count = |s: &str| -> Result<usize, CalibError> {
            s.parse::<usize>().map_err(|_| {
                syntax(
                    path,
                    line_no,
                    format!("matrix `{key}`: `{field}` must be a whole number, found `{s}`"),
                )
            })
        };
        let duplicate = |seen: bool| -> Result<(), CalibError> {
            if seen {
                Err(syntax(
                    path,
                    line_no,
                    format!("matrix `{key}`: `{field}` given twice"),
                ))
            } else {
                Ok(())
            }
        };
        match field {
            "rows" => {
                duplicate(rows.is_some())?;
                rows = Some(count(rest)?);
            }
            "cols" => {
                duplicate(cols.is_some())?;
                cols = Some(count(rest)?);
            }
            "dt" => {
                duplicate(dt.is_some())?;
                dt = Some(unquote(rest));
            }
            "data" => {
                duplicate(data.is_some())?;
                if !rest.starts_with('[') {
                    return Err(syntax(
                        path,
                        line_no,
                        format!("matrix `{key}`: `data` must be a sequence `[ ... ]`"),
                    ));
                }
                let items = parse_flow(lines, next, rest, line_no, path, key)?;
                let mut values = Vec::with_capacity(items.len());
                for (n, item) in items.iter().enumerate() {
                    let value = parse_number(&item.text).ok_or_else(|| {
                        syntax(
                            path,
                            item.line,
                            format!(
                                "matrix `{key}`: entry {n} of `data` is `{}`, not a number",
                                item.text
                            ),
                        )
                    })?;
                    values.push(value);
                }
                data = Some(values);
            }
            other => {
                return Err(syntax(
                    path,
                    line_no,
                    format!(
                        "matrix `{key}`: unknown entry `{other}` (expected rows, cols, dt, data)"
                    ),
                ))
            }
        }
    }
    let missing = |what: &str| syntax(path, key_line, format!("matrix `{key}` has no `{what}`"));
    Ok(Mat {
        rows: rows.ok_or_else(|| missing("rows"))?,
        cols: cols.ok_or_else(|| missing("cols"))?,
        dt: dt.ok_or_else(|| missing("dt"))?,
        data: data.ok_or_else(|| missing("data"))?,
        line: key_line,
    })
}

impl Storage {
    /// Adds the entries of one file; a key already given (in this file or an earlier one) is an
    /// error.
    fn add_file(&mut self, text: &str, path: &Path) -> Result<(), CalibError> {
        let file = self.files.len();
        self.files.push(path.to_path_buf());
        let text = text.trim_start_matches('\u{feff}');
        let lines: Vec<&str> = text.lines().collect();
        let mut next = 0;
        let mut content_seen = false;
        while let Some(raw) = lines.get(next) {
            let line_no = next + 1;
            next += 1;
            let line = strip_comment(raw).trim_end();
            if line.trim().is_empty() {
                continue;
            }
            if line.starts_with('%') {
                if content_seen || !line.starts_with("%YAML") {
                    return Err(syntax(
                        path,
                        line_no,
                        format!("unexpected directive `{line}` (only %YAML at the top)"),
                    ));
                }
                continue;
            }
            if line.trim() == "---" {
                continue;
            }
            if line.trim() == "..." {
                break;
            }
            if indent_of(line) > 0 {
                return Err(syntax(
                    path,
                    line_no,
                    format!(
                        "unexpected indentation: expected a top-level `key: value`, found `{}`",
                        line.trim()
                    ),
                ));
            }
            content_seen = true;
            let Some((key, rest)) = split_key(line) else {
                return Err(syntax(
                    path,
                    line_no,
                    format!("expected `key: value`, found `{line}`"),
                ));
            };
            if let Some(first) = self.entries.get(key) {
                return Err(syntax(
                    path,
                    line_no,
                    format!(
                        "key `{key}` is given twice (first at line {} of {})",
                        first.line,
                        self.files
                            .get(first.file)
                            .map(|p| p.display().to_string())
                            .unwrap_or_default()
                    ),
                ));
            }
            let rest = rest.trim();
            let value = if let Some(after) = rest.strip_prefix("!!opencv-matrix") {
                if !after.trim().is_empty() {
                    return Err(syntax(
                        path,
                        line_no,
                        format!("matrix `{key}`: put rows, cols, dt, data on the following lines"),
                    ));
                }
                Value::Matrix(parse_matrix(&lines, &mut next, key, line_no, path)?)
            } else if rest.starts_with("!!") {
                take_block(&lines, &mut next);
                Value::Other(format!(
                    "a value tagged {}",
                    rest.split_whitespace().next().unwrap_or(rest)
                ))
            } else if rest.starts_with('[') {
                Value::Sequence(parse_flow(&lines, &mut next, rest, line_no, path, key)?)
            } else if rest.starts_with('{') {
                if !rest.ends_with('}') {
                    take_block(&lines, &mut next);
                }
                Value::Other("a mapping".to_string())
            } else if rest.is_empty() {
                match take_block(&lines, &mut next) {
                    (items, true) => Value::Sequence(items),
                    _ => Value::Other("a mapping".to_string()),
                }
            } else {
                Value::Scalar(unquote(rest))
            };
            self.entries.insert(
                key.to_string(),
                Entry {
                    value,
                    line: line_no,
                    file,
                },
            );
        }
        Ok(())
    }

    fn parse(files: &[(&Path, &str)]) -> Result<Self, CalibError> {
        let mut storage = Storage::default();
        for (path, text) in files {
            storage.add_file(text, path)?;
        }
        Ok(storage)
    }

    fn first_path(&self) -> &Path {
        self.files
            .first()
            .map(PathBuf::as_path)
            .unwrap_or(Path::new(""))
    }

    fn path_of(&self, entry: &Entry) -> &Path {
        self.files
            .get(entry.file)
            .map(PathBuf::as_path)
            .unwrap_or(Path::new(""))
    }

    fn has(&self, key: &str) -> bool {
        self.entries.contains_key(key)
    }

    /// The error for a key that is missing; names all files looked in.
    fn missing(&self, key: &str, hint: &str) -> CalibError {
        let looked = if self.files.len() > 1 {
            format!(" (looked in {})", super::list_paths(&self.files))
        } else {
            String::new()
        };
        CalibError::field(self.first_path(), key, format!("missing{looked}{hint}"))
    }

    /// A matrix entry checked for its shape (one of `shapes`) and finite values.
    fn matrix(
        &self,
        key: &str,
        shapes: &[(usize, usize)],
    ) -> Result<Option<(DMatrix<f64>, &Path)>, CalibError> {
        let Some(entry) = self.entries.get(key) else {
            return Ok(None);
        };
        let path = self.path_of(entry);
        let mat = match &entry.value {
            Value::Matrix(m) => m,
            Value::Scalar(s) => {
                return Err(CalibError::field(
                    path,
                    key,
                    format!(
                        "expected an !!opencv-matrix, found the scalar `{s}` (line {})",
                        entry.line
                    ),
                ))
            }
            Value::Sequence(_) => {
                return Err(CalibError::field(
                    path,
                    key,
                    format!(
                        "expected an !!opencv-matrix, found a plain sequence (line {})",
                        entry.line
                    ),
                ))
            }
            Value::Other(what) => {
                return Err(CalibError::field(
                    path,
                    key,
                    format!(
                        "expected an !!opencv-matrix, found {what} (line {})",
                        entry.line
                    ),
                ))
            }
        };
        let dt_ok = matches!(
            mat.dt.trim_start_matches('1'),
            "d" | "f" | "i" | "u" | "s" | "w" | "c"
        ) && mat.dt.len() <= 2;
        if !dt_ok {
            return Err(CalibError::field(
                path,
                key,
                format!(
                    "dt `{}` (line {}): only single-channel matrices (dt d, f, i, u, s, w, c) are supported",
                    mat.dt, mat.line
                ),
            ));
        }
        if mat.rows.checked_mul(mat.cols) != Some(mat.data.len()) {
            return Err(CalibError::field(
                path,
                key,
                format!(
                    "declares {}x{} ({} entries) but data has {} (line {})",
                    mat.rows,
                    mat.cols,
                    mat.rows.saturating_mul(mat.cols),
                    mat.data.len(),
                    mat.line
                ),
            ));
        }
        if !shapes.contains(&(mat.rows, mat.cols)) {
            let expected: Vec<String> = shapes.iter().map(|(r, c)| format!("{r}x{c}")).collect();
            return Err(CalibError::field(
                path,
                key,
                format!(
                    "expected a {} matrix, found {}x{} (line {})",
                    expected.join(" or "),
                    mat.rows,
                    mat.cols,
                    mat.line
                ),
            ));
        }
        for (i, v) in mat.data.iter().enumerate() {
            if !v.is_finite() {
                return Err(CalibError::field(
                    path,
                    key,
                    format!(
                        "entry ({}, {}) is {v}, not a finite number (line {})",
                        i / mat.cols.max(1),
                        i % mat.cols.max(1),
                        mat.line
                    ),
                ));
            }
        }
        Ok(Some((
            DMatrix::from_row_slice(mat.rows, mat.cols, &mat.data),
            path,
        )))
    }

    fn required_matrix(
        &self,
        key: &str,
        shapes: &[(usize, usize)],
        hint: &str,
    ) -> Result<(DMatrix<f64>, &Path), CalibError> {
        self.matrix(key, shapes)?
            .ok_or_else(|| self.missing(key, hint))
    }

    /// A whole positive number: a scalar, or a one-entry matrix.
    fn positive_int(&self, key: &str) -> Result<Option<(u32, &Path)>, CalibError> {
        let Some(entry) = self.entries.get(key) else {
            return Ok(None);
        };
        let path = self.path_of(entry);
        let text = match &entry.value {
            Value::Scalar(s) => s.clone(),
            _ => {
                return Err(CalibError::field(
                    path,
                    key,
                    format!("expected a whole number of pixels (line {})", entry.line),
                ))
            }
        };
        positive_pixels(&text)
            .map(|v| Some((v, path)))
            .ok_or_else(|| {
                CalibError::field(
                    path,
                    key,
                    format!(
                        "expected a positive whole number of pixels, found `{text}` (line {})",
                        entry.line
                    ),
                )
            })
    }

    /// The image size recorded in the file, if any, with the key it came from.
    fn image_size(&self) -> Result<Option<(ImageSize, &'static str, &Path)>, CalibError> {
        let mut found: Option<(ImageSize, &'static str, &Path)> = None;
        let w = self.positive_int("image_width")?;
        let h = self.positive_int("image_height")?;
        match (w, h) {
            (Some((w, path)), Some((h, _))) => {
                found = Some((ImageSize::new(w, h), "image_width", path));
            }
            (Some((_, path)), None) => {
                return Err(CalibError::field(
                    path,
                    "image_height",
                    "missing (image_width is given)",
                ))
            }
            (None, Some((_, path))) => {
                return Err(CalibError::field(
                    path,
                    "image_width",
                    "missing (image_height is given)",
                ))
            }
            (None, None) => {}
        }
        for key in ["imageSize", "image_size"] {
            let Some(entry) = self.entries.get(key) else {
                continue;
            };
            let path = self.path_of(entry);
            let values: Vec<String> = match &entry.value {
                Value::Sequence(items) => items.iter().map(|i| i.text.clone()).collect(),
                Value::Matrix(m) => m.data.iter().map(|v| format!("{v}")).collect(),
                Value::Scalar(s) => vec![s.clone()],
                Value::Other(what) => vec![what.clone()],
            };
            let size = match values.as_slice() {
                [w, h] => positive_pixels(w)
                    .zip(positive_pixels(h))
                    .map(|(w, h)| ImageSize::new(w, h)),
                _ => None,
            };
            let Some(size) = size else {
                return Err(CalibError::field(
                    path,
                    key,
                    format!(
                        "expected [width, height] in whole pixels, found [{}] (line {})",
                        values.join(", "),
                        entry.line
                    ),
                ));
            };
            if let Some((other, other_key, _)) = found {
                if other != size {
                    return Err(CalibError::field(
                        path,
                        key,
                        format!("says {size} px but {other_key} says {other} px"),
                    ));
                }
            }
            found = Some((size, key, path));
        }
        Ok(found)
    }

    fn resolve_size(&self, options: &ReadOptions) -> Result<ImageSize, CalibError> {
        let found = self.image_size()?;
        let path = found.map(|f| f.2).unwrap_or(self.first_path());
        resolve_image_size(
            path,
            found.map(|(s, k, _)| (s, k)),
            options,
            "this OpenCV file",
        )
    }

    /// A camera from a `K` key and a distortion key.
    fn camera(
        &self,
        k_key: &str,
        d_key: &str,
        size: ImageSize,
        hint: &str,
    ) -> Result<PinholeCamera, CalibError> {
        let (k, k_path) = self.required_matrix(k_key, &[(3, 3)], hint)?;
        let (d, d_path) = self.required_matrix(
            d_key,
            &[
                (1, 4),
                (1, 5),
                (1, 8),
                (1, 12),
                (1, 14),
                (4, 1),
                (5, 1),
                (8, 1),
                (12, 1),
                (14, 1),
            ],
            hint,
        )?;
        let coefficients: Vec<f64> = d.iter().copied().collect();
        let distortion = Distortion::from_opencv(&coefficients)
            .map_err(|e| CalibError::field(d_path, d_key, e))?;
        let k = matrix3(&k);
        PinholeCamera::from_k(&k, distortion, size).map_err(|e| CalibError::field(k_path, k_key, e))
    }

    /// Says so when a stereo key is wanted from a mono (calibrateCamera) file.
    fn refuse_mono(&self) -> Result<(), CalibError> {
        if self.has("camera_matrix") && !self.has("M1") {
            return Err(CalibError::unsupported(
                self.first_path(),
                "holds one camera (camera_matrix, distortion_coefficients, as calibrateCamera \
                 writes): a stereo rig needs M1 D1 M2 D2 R T (as stereoCalibrate writes); read \
                 it as one camera (opencv_yaml::read_camera)",
            ));
        }
        Ok(())
    }
}

fn positive_pixels(text: &str) -> Option<u32> {
    let v = parse_number(text.trim())?;
    (v >= 1.0 && v <= u32::MAX as f64 && v.fract() == 0.0).then_some(v as u32)
}

fn matrix3(m: &DMatrix<f64>) -> Matrix3<f64> {
    Matrix3::from_fn(|r, c| m[(r, c)])
}

fn vector3(m: &DMatrix<f64>) -> Vector3<f64> {
    Vector3::from_iterator(m.iter().copied())
}

/// `a` and `b` scaled to unit Frobenius norm, `b`'s sign turned to match `a`: the Frobenius
/// distance between them (infinite when either is zero).
pub fn distance_up_to_scale(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    let (na, nb) = (a.norm(), b.norm());
    if !(na > 0.0 && nb > 0.0) {
        return f64::INFINITY;
    }
    let (a, b) = (a / na, b / nb);
    (a - b).norm().min((a + b).norm())
}

// ---------------------------------------------------------------------------------------------
// Reading.

const STEREO_HINT: &str = ": a stereo file needs M1 D1 M2 D2 R T (as stereoCalibrate writes)";
const EXTRINSICS_HINT: &str = ": this file has the intrinsics (M1 D1 M2 D2) but not the \
     extrinsics R, T; OpenCV's stereo_calib sample writes those to a second file \
     (extrinsics.yml): pass both files";

/// Parses a stereo rig from the texts of one file or two (intrinsics then extrinsics); paths are
/// used in messages.
pub fn parse_rig(files: &[(&Path, &str)], options: &ReadOptions) -> Result<StereoRig, CalibError> {
    let st = Storage::parse(files)?;
    st.refuse_mono()?;
    for key in ["M1", "D1", "M2", "D2"] {
        if !st.has(key) {
            return Err(st.missing(key, STEREO_HINT));
        }
    }
    for key in ["R", "T"] {
        if !st.has(key) {
            return Err(st.missing(key, EXTRINSICS_HINT));
        }
    }
    let size = st.resolve_size(options)?;
    let left = st.camera("M1", "D1", size, STEREO_HINT)?;
    let right = st.camera("M2", "D2", size, STEREO_HINT)?;
    let (r, r_path) = st.required_matrix("R", &[(3, 3), (3, 1), (1, 3)], EXTRINSICS_HINT)?;
    let rotation = if r.len() == 9 {
        rotation_from_matrix(&matrix3(&r), ROTATION_TOLERANCE)
            .map_err(|e| CalibError::field(r_path, "R", e))?
    } else {
        // A Rodrigues vector, as stereoRectify also accepts.
        UnitQuaternion::from_scaled_axis(vector3(&r)).to_rotation_matrix()
    };
    let (t, t_path) = st.required_matrix("T", &[(3, 1), (1, 3)], EXTRINSICS_HINT)?;
    let t = vector3(&t);
    let right_from_left = Isometry3::from_parts(
        Translation3::from(t),
        UnitQuaternion::from_rotation_matrix(&rotation),
    );
    let rig = StereoRig::new(left, right, right_from_left)
        .map_err(|e| CalibError::field(t_path, "T", e))?;
    check_epipolar(&st, &rig, &rotation)?;
    check_rectification(&st, &rotation, &t)?;
    Ok(rig)
}

/// `E` and `F`, when given, must be the rig's up to scale.
fn check_epipolar(
    st: &Storage,
    rig: &StereoRig,
    rotation: &Rotation3<f64>,
) -> Result<(), CalibError> {
    let t = rig.right_from_left.translation.vector;
    let e_expected = skew(&t) * rotation.matrix();
    if let Some((e, path)) = st.matrix("E", &[(3, 3)])? {
        let d = distance_up_to_scale(&e_expected, &matrix3(&e));
        if !(d <= EPIPOLAR_TOLERANCE) {
            return Err(CalibError::field(
                path,
                "E",
                format!(
                    "disagrees with [T]x R: distance {d:.3e} after scaling both to unit norm \
                     (tolerance {EPIPOLAR_TOLERANCE:.0e}); E does not belong to this R, T"
                ),
            ));
        }
    }
    if let Some((f, path)) = st.matrix("F", &[(3, 3)])? {
        let f_expected = rig.right.k_inverse().transpose() * e_expected * rig.left.k_inverse();
        let d = distance_up_to_scale(&f_expected, &matrix3(&f));
        if !(d <= EPIPOLAR_TOLERANCE) {
            return Err(CalibError::field(
                path,
                "F",
                format!(
                    "disagrees with M2^-T [T]x R M1^-1: distance {d:.3e} after scaling both to \
                     unit norm (tolerance {EPIPOLAR_TOLERANCE:.0e}); F does not belong to this \
                     calibration"
                ),
            ));
        }
    }
    Ok(())
}

/// `R1 R2 P1 P2`, when given, must rectify this `R, T`: `R2 R R1^T = I` (both rectified frames
/// parallel) and `P2`, `P1` place the right rectified camera at `R2 T` from the left one
/// (`P_i = K' [I | t_i]`, `t_2 - t_1 = R2 T`). `Q` is only checked for its size.
fn check_rectification(
    st: &Storage,
    rotation: &Rotation3<f64>,
    t: &Vector3<f64>,
) -> Result<(), CalibError> {
    let r1 = st.matrix("R1", &[(3, 3)])?;
    let r2 = st.matrix("R2", &[(3, 3)])?;
    let p1 = st.matrix("P1", &[(3, 4)])?;
    let p2 = st.matrix("P2", &[(3, 4)])?;
    st.matrix("Q", &[(4, 4)])?;
    let (Some((r1, r1_path)), Some((r2, r2_path))) = (r1, r2) else {
        return Ok(());
    };
    let r1 = rotation_from_matrix(&matrix3(&r1), ROTATION_TOLERANCE)
        .map_err(|e| CalibError::field(r1_path, "R1", e))?;
    let r2 = rotation_from_matrix(&matrix3(&r2), ROTATION_TOLERANCE)
        .map_err(|e| CalibError::field(r2_path, "R2", e))?;
    let parallel = (r2 * rotation * r1.inverse()).matrix() - Matrix3::identity();
    if !(parallel.norm() <= EPIPOLAR_TOLERANCE) {
        return Err(CalibError::field(
            r2_path,
            "R2",
            format!(
                "R1, R2 do not rectify R: |R2 R R1^T - I| = {:.3e} (tolerance {EPIPOLAR_TOLERANCE:.0e})",
                parallel.norm()
            ),
        ));
    }
    let (Some((p1, _)), Some((p2, p2_path))) = (p1, p2) else {
        return Ok(());
    };
    let offset = |p: &DMatrix<f64>| -> Option<Vector3<f64>> {
        let k = Matrix3::from_fn(|r, c| p[(r, c)]);
        k.try_inverse()
            .map(|k_inv| k_inv * Vector3::new(p[(0, 3)], p[(1, 3)], p[(2, 3)]))
    };
    let (Some(t1), Some(t2)) = (offset(&p1), offset(&p2)) else {
        return Err(CalibError::field(
            p2_path,
            "P1/P2",
            "the left 3x3 block of a projection matrix is singular",
        ));
    };
    let expected = r2 * t;
    let error = (t2 - t1 - expected).norm() / t.norm();
    if !(error <= EPIPOLAR_TOLERANCE) {
        return Err(CalibError::field(
            p2_path,
            "P2",
            format!(
                "places the right rectified camera at {:?}, but R2 T = {:?} (relative \
                 difference {error:.3e}, tolerance {EPIPOLAR_TOLERANCE:.0e})",
                (t2 - t1).as_slice(),
                expected.as_slice()
            ),
        ));
    }
    Ok(())
}

fn read_all(paths: &[PathBuf]) -> Result<Vec<(PathBuf, String)>, CalibError> {
    paths
        .iter()
        .map(|p| Ok((p.clone(), read_text(p)?)))
        .collect()
}

fn as_refs(files: &[(PathBuf, String)]) -> Vec<(&Path, &str)> {
    files
        .iter()
        .map(|(p, t)| (p.as_path(), t.as_str()))
        .collect()
}

/// Reads a stereo rig from one file, or two (intrinsics `M1 D1 M2 D2`, then extrinsics `R T`,
/// as OpenCV's stereo_calib sample writes them).
pub fn read_rig(paths: &[PathBuf], options: &ReadOptions) -> Result<StereoRig, CalibError> {
    let files = read_all(paths)?;
    parse_rig(&as_refs(&files), options)
}

/// Parses the two cameras (`M1 D1`, `M2 D2`) of a stereo file, without extrinsics (like
/// OpenCV's `intrinsics.yml`).
pub fn parse_cameras(
    files: &[(&Path, &str)],
    options: &ReadOptions,
) -> Result<(PinholeCamera, PinholeCamera), CalibError> {
    let st = Storage::parse(files)?;
    st.refuse_mono()?;
    for key in ["M1", "D1", "M2", "D2"] {
        if !st.has(key) {
            return Err(st.missing(key, STEREO_HINT));
        }
    }
    let size = st.resolve_size(options)?;
    Ok((
        st.camera("M1", "D1", size, STEREO_HINT)?,
        st.camera("M2", "D2", size, STEREO_HINT)?,
    ))
}

/// Reads the two cameras of a stereo file (see [`parse_cameras`]).
pub fn read_cameras(
    path: &Path,
    options: &ReadOptions,
) -> Result<(PinholeCamera, PinholeCamera), CalibError> {
    parse_cameras(&[(path, &read_text(path)?)], options)
}

/// Parses the one camera of a `calibrateCamera` file: `camera_matrix`,
/// `distortion_coefficients`, `image_width`, `image_height` (like OpenCV's
/// `left_intrinsics.yml`).
pub fn parse_camera(
    text: &str,
    path: &Path,
    options: &ReadOptions,
) -> Result<PinholeCamera, CalibError> {
    let st = Storage::parse(&[(path, text)])?;
    const HINT: &str = ": a one-camera file needs camera_matrix and distortion_coefficients (as \
         calibrateCamera writes)";
    if !st.has("camera_matrix") && st.has("M1") {
        return Err(CalibError::unsupported(
            path,
            "holds a stereo calibration (M1, M2): read it as a rig or as two cameras",
        ));
    }
    let size = st.resolve_size(options)?;
    st.camera("camera_matrix", "distortion_coefficients", size, HINT)
}

/// Reads the one camera of a `calibrateCamera` file (see [`parse_camera`]).
pub fn read_camera(path: &Path, options: &ReadOptions) -> Result<PinholeCamera, CalibError> {
    parse_camera(&read_text(path)?, path, options)
}

// ---------------------------------------------------------------------------------------------
// Writing.

/// A number as OpenCV writes it: whole values as `3.`, others as `%.16e` with a signed two-digit
/// exponent (`5.3591573396163199e+02`). 17 significant digits round-trip every `f64` exactly.
pub fn format_number(value: f64) -> String {
    if value.is_nan() {
        return ".Nan".to_string();
    }
    if value.is_infinite() {
        return if value > 0.0 { ".Inf" } else { "-.Inf" }.to_string();
    }
    if value.fract() == 0.0 && value.abs() < 1e15 {
        return format!("{value:.0}.");
    }
    let text = format!("{value:.16e}");
    match text.split_once('e') {
        Some((mantissa, exponent)) => {
            let (sign, digits) = match exponent.strip_prefix('-') {
                Some(d) => ('-', d),
                None => ('+', exponent),
            };
            format!("{mantissa}e{sign}{digits:0>2}")
        }
        None => text,
    }
}

/// One `key: !!opencv-matrix` block in OpenCV's layout (rows of data wrapped near 72 columns,
/// continuation lines indented seven spaces).
fn matrix_block(key: &str, rows: usize, cols: usize, data: &[f64]) -> String {
    let mut out =
        format!("{key}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n   data: [ ");
    let mut line_len = "   data: [ ".len();
    for (i, v) in data.iter().enumerate() {
        let mut item = format_number(*v);
        item.push_str(if i + 1 == data.len() { " ]" } else { "," });
        if line_len + item.len() > 72 && line_len > "   data: [ ".len() {
            out.push_str("\n       ");
            line_len = 7;
        } else if i > 0 {
            out.push(' ');
            line_len += 1;
        }
        line_len += item.len();
        out.push_str(&item);
    }
    if data.is_empty() {
        out.push(']');
    }
    out.push('\n');
    out
}

fn row_major<const R: usize, const C: usize>(m: &nalgebra::SMatrix<f64, R, C>) -> Vec<f64> {
    m.transpose().iter().copied().collect()
}

/// The rig as OpenCV FileStorage YAML: `image_width image_height M1 D1 M2 D2 R T E F`, and the
/// Bouguet rectification `R1 R2 P1 P2 Q` (`Q` only for a horizontal rig). Fails only when the
/// rig cannot be rectified.
pub fn to_string(rig: &StereoRig) -> Result<String, crate::geometry::rectify::RectifyError> {
    let rect = Rectification::new(rig)?;
    let size = rig.image_size();
    let mut out = String::from("%YAML:1.0\n---\n");
    out.push_str(&format!(
        "# stereograsp stereo rig. R, T: p_right = R p_left + T (right_from_left), metres.\n\
         image_width: {}\nimage_height: {}\n",
        size.width_px, size.height_px
    ));
    let r = rig
        .right_from_left
        .rotation
        .to_rotation_matrix()
        .into_inner();
    let t = rig.right_from_left.translation.vector;
    let e = skew(&t) * r;
    let f = rig.right.k_inverse().transpose() * e * rig.left.k_inverse();
    let (p1, p2) = rect.projection_matrices();
    out.push_str(&matrix_block("M1", 3, 3, &row_major(&rig.left.k_matrix())));
    let d1 = rig.left.distortion.to_opencv();
    out.push_str(&matrix_block("D1", 1, d1.len(), &d1));
    out.push_str(&matrix_block("M2", 3, 3, &row_major(&rig.right.k_matrix())));
    let d2 = rig.right.distortion.to_opencv();
    out.push_str(&matrix_block("D2", 1, d2.len(), &d2));
    out.push_str(&matrix_block("R", 3, 3, &row_major(&r)));
    out.push_str(&matrix_block("T", 3, 1, t.as_slice()));
    out.push_str(&matrix_block("E", 3, 3, &row_major(&e)));
    out.push_str(&matrix_block("F", 3, 3, &row_major(&f)));
    out.push_str(&matrix_block("R1", 3, 3, &row_major(&rect.r1())));
    out.push_str(&matrix_block("R2", 3, 3, &row_major(&rect.r2())));
    out.push_str(&matrix_block("P1", 3, 4, &row_major::<3, 4>(&p1)));
    out.push_str(&matrix_block("P2", 3, 4, &row_major::<3, 4>(&p2)));
    if !rect.vertical {
        out.push_str(&matrix_block("Q", 4, 4, &row_major(&rect.q_matrix())));
    }
    Ok(out)
}

/// Writes the rig as OpenCV FileStorage YAML (see [`to_string`]).
pub fn write(rig: &StereoRig, path: &Path) -> Result<(), CalibError> {
    let text = to_string(rig).map_err(|e| {
        CalibError::unsupported(
            path,
            format!("cannot rectify the rig to write R1 R2 P1 P2: {e}"),
        )
    })?;
    write_text(path, &text)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rig() -> StereoRig {
        crate::geometry::test_rigs::rational_distortion_rig()
    }

    fn parse(text: &str) -> Result<StereoRig, CalibError> {
        parse_rig(
            &[(Path::new("cal/stereo.yml"), text)],
            &ReadOptions::default(),
        )
    }

    #[test]
    #[allow(clippy::excessive_precision)] // digits as OpenCV prints them
    fn numbers_as_opencv_writes_them() {
        assert_eq!(format_number(0.0), "0.");
        assert_eq!(format_number(1.0), "1.");
        assert_eq!(format_number(-3.0), "-3.");
        assert_eq!(format_number(535.91573396163199), "5.3591573396163199e+02");
        assert_eq!(
            format_number(-2.8122100441115472e-04),
            "-2.8122100441115472e-04"
        );
        for v in [0.1, 1e-300, -7.123456789012345e123, std::f64::consts::PI] {
            assert_eq!(parse_number(&format_number(v)), Some(v), "{v}");
        }
        for (text, v) in [("0.", 0.0), ("-1.", -1.0), ("5.3e+02", 530.0), (".5", 0.5)] {
            assert_eq!(parse_number(text), Some(v));
        }
        assert!(parse_number(".Nan").is_some_and(f64::is_nan));
        assert_eq!(parse_number("-.Inf"), Some(f64::NEG_INFINITY));
        assert_eq!(parse_number("abc"), None);
        assert_eq!(parse_number("1 2"), None);
    }

    #[test]
    fn round_trip_is_exact() {
        let rig = rig();
        let text = to_string(&rig).unwrap();
        assert!(looks_like(&text));
        let back = parse(&text).unwrap();
        assert_eq!(back.left, rig.left);
        assert_eq!(back.right, rig.right);
        let d =
            (back.right_from_left.to_homogeneous() - rig.right_from_left.to_homogeneous()).norm();
        assert!(d < 1e-12, "{d}");
    }

    #[test]
    fn parser_subset() {
        let text = "%YAML:1.0\n---\n# a comment\ncalibration_time: \"Mon Jan  1\" # trailing\n\
                    imageSize: [ 640, 480 ]\nnested:\n   a: 1\n   b: [ 1, 2 ]\nlist:\n  - 3\n  - 4\n\
                    M: !!opencv-matrix\n   rows: 2\n   cols: 2\n   dt: d\n   data: [ 1., -2.5e+00,\n       \
                    3, 4.0 ]\nlast: 7\n";
        let st = Storage::parse(&[(Path::new("x.yml"), text)]).unwrap();
        assert_eq!(
            st.entries.get("calibration_time").map(|e| e.value.clone()),
            Some(Value::Scalar("Mon Jan  1".to_string()))
        );
        assert!(matches!(
            st.entries.get("nested").map(|e| &e.value),
            Some(Value::Other(_))
        ));
        match st.entries.get("list").map(|e| &e.value) {
            Some(Value::Sequence(items)) => assert_eq!(items.len(), 2),
            other => panic!("{other:?}"),
        }
        let (m, _) = st.matrix("M", &[(2, 2)]).unwrap().unwrap();
        assert_eq!(m, DMatrix::from_row_slice(2, 2, &[1.0, -2.5, 3.0, 4.0]));
        assert_eq!(st.entries.get("last").map(|e| e.line), Some(18));
        let (size, key, _) = st.image_size().unwrap().unwrap();
        assert_eq!((size, key), (ImageSize::new(640, 480), "imageSize"));
    }

    #[test]
    fn syntax_errors_give_the_line_and_key() {
        let text = "%YAML:1.0\nM1: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1, 2,\n     x, 4 ]\n";
        let e = parse(text).unwrap_err().to_string();
        assert!(
            e.contains("cal/stereo.yml") && e.contains("line 7") && e.contains("M1"),
            "{e}"
        );
        let text =
            "%YAML:1.0\nM1: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1, 2,\n";
        let e = parse(text).unwrap_err().to_string();
        assert!(e.contains("line 6") && e.contains("never closed"), "{e}");
        let text = "%YAML:1.0\nT: 1\nT: 2\n";
        let e = parse(text).unwrap_err().to_string();
        assert!(
            e.contains("line 3") && e.contains("`T`") && e.contains("twice"),
            "{e}"
        );
        let e = parse("%YAML:1.0\n  indented: 1\n").unwrap_err().to_string();
        assert!(e.contains("line 2"), "{e}");
    }

    #[test]
    fn epipolar_checks_accept_rounding_and_refuse_other_matrices() {
        let rig = rig();
        let text = to_string(&rig).unwrap();
        // E and F rounded to 6 significant digits and F scaled to F[2][2] = 1 (as
        // stereoCalibrate does): still this calibration.
        let r = rig
            .right_from_left
            .rotation
            .to_rotation_matrix()
            .into_inner();
        let e = skew(&rig.right_from_left.translation.vector) * r;
        let f = rig.right.k_inverse().transpose() * e * rig.left.k_inverse();
        let f = f / f[(2, 2)];
        let rounded = |m: &Matrix3<f64>| -> Vec<f64> {
            row_major(m)
                .iter()
                .map(|v| format!("{v:.5e}").parse().unwrap())
                .collect()
        };
        let replace = |text: &str, key: &str, block: String| -> String {
            let start = text.find(&format!("\n{key}: ")).unwrap() + 1;
            let end = start + text[start..].find(" ]\n").unwrap() + 3;
            format!("{}{}{}", &text[..start], block, &text[end..])
        };
        let ok = replace(&text, "E", matrix_block("E", 3, 3, &rounded(&e)));
        let ok = replace(&ok, "F", matrix_block("F", 3, 3, &rounded(&f)));
        assert!(parse(&ok).is_ok());
        // The transposed E belongs to the inverse rig, not this one.
        let bad = replace(
            &text,
            "E",
            matrix_block("E", 3, 3, &row_major(&e.transpose())),
        );
        let err = parse(&bad).unwrap_err().to_string();
        assert!(
            err.contains("`E`") && err.contains("cal/stereo.yml"),
            "{err}"
        );
    }

    #[test]
    fn rodrigues_r_is_accepted() {
        let rig = rig();
        let text = to_string(&rig).unwrap();
        let start = text.find("\nR: ").unwrap() + 1;
        let end = start + text[start..].find(" ]\n").unwrap() + 3;
        let rv = rig.right_from_left.rotation.scaled_axis();
        let text = format!(
            "{}{}{}",
            &text[..start],
            matrix_block("R", 3, 1, rv.as_slice()),
            &text[end..]
        );
        let back = parse(&text).unwrap();
        assert!(
            back.right_from_left
                .rotation
                .angle_to(&rig.right_from_left.rotation)
                < 1e-12
        );
    }
}
