//! Middlebury / ETH3D `calib.txt`: a rectified stereo pair.
//!
//! ```text
//! cam0=[3997.684 0 1176.728; 0 3997.684 1011.728; 0 0 1]
//! cam1=[3997.684 0 1307.839; 0 3997.684 1011.728; 0 0 1]
//! doffs=131.111
//! baseline=193.001
//! width=2964
//! height=1988
//! ndisp=280
//! isint=0
//! vmin=31
//! vmax=257
//! dyavg=0.918
//! dymax=1.516
//! ```
//!
//! `cam0`, `cam1` are the rectified left and right camera matrices in pixels, `baseline` is in
//! **millimetres**, `doffs = cx1 - cx0` is the disparity offset (depth
//! `Z = baseline * f / (d + doffs)`), `width`/`height` the image size. `ndisp isint vmin vmax dyavg
//! dymax` describe the benchmark's disparity range and are kept but not used. The rig is
//! `right_from_left = (I, (-baseline / 1000, 0, 0))` with no distortion.

use std::path::Path;

use nalgebra::{Isometry3, Matrix3};

use super::{read_text, resolve_image_size, write_text, CalibError, ReadOptions};
use crate::geometry::{Distortion, ImageSize, PinholeCamera, StereoRig};

const FORMAT: &str = "Middlebury calib.txt";

/// Largest rotation, in radians, and off-axis translation, in metres, of a rig that is written
/// as rectified: what a rig read from a Middlebury file or made by the rectification has (zero up
/// to rounding), far below any physical misalignment.
pub const RECTIFIED_TOLERANCE: f64 = 1e-9;

/// Whether a text looks like a Middlebury calib.txt (a `cam0=` line).
pub fn looks_like(text: &str) -> bool {
    text.lines().any(|l| {
        l.trim_start()
            .strip_prefix("cam0")
            .is_some_and(|rest| rest.trim_start().starts_with('='))
    })
}

/// The contents of a calib.txt.
#[derive(Debug, Clone, PartialEq)]
pub struct MiddleburyCalib {
    /// Left rectified camera matrix, pixels.
    pub cam0: Matrix3<f64>,
    /// Right rectified camera matrix, pixels.
    pub cam1: Matrix3<f64>,
    /// `cx1 - cx0`, pixels.
    pub doffs_px: f64,
    pub baseline_mm: f64,
    pub width_px: u32,
    pub height_px: u32,
    /// Benchmark extras, not used by the rig.
    pub ndisp: Option<f64>,
    pub isint: Option<f64>,
    pub vmin: Option<f64>,
    pub vmax: Option<f64>,
    pub dyavg: Option<f64>,
    pub dymax: Option<f64>,
}

fn syntax(path: &Path, line: usize, message: impl std::fmt::Display) -> CalibError {
    CalibError::Syntax {
        path: path.to_path_buf(),
        format: FORMAT,
        message: format!("line {line}: {message}"),
    }
}

/// Half a unit of the last printed digit of a number (`131.111` -> 5e-4): how far the printed
/// value may be from the one it was printed from.
fn rounding_of(text: &str) -> f64 {
    let (mantissa, exponent) = match text.find(['e', 'E']) {
        Some(i) => (&text[..i], text[i + 1..].parse::<i32>().unwrap_or(0)),
        None => (text, 0),
    };
    let decimals = mantissa
        .split_once('.')
        .map_or(0, |(_, d)| i32::try_from(d.len()).unwrap_or(i32::MAX));
    0.5 * 10f64.powi(exponent.saturating_sub(decimals))
}

fn number(path: &Path, line: usize, key: &str, text: &str) -> Result<f64, CalibError> {
    let v: f64 = text.trim().parse().map_err(|_| {
        syntax(
            path,
            line,
            format!("`{key}` must be a number, found `{}`", text.trim()),
        )
    })?;
    if !v.is_finite() {
        return Err(CalibError::field(
            path,
            key,
            format!("{v} is not a finite number (line {line})"),
        ));
    }
    Ok(v)
}

/// `[a b c; d e f; g h i]` with the rounding of each entry.
fn camera_matrix(
    path: &Path,
    line: usize,
    key: &str,
    text: &str,
) -> Result<(Matrix3<f64>, Matrix3<f64>), CalibError> {
    let inner = text
        .trim()
        .strip_prefix('[')
        .and_then(|t| t.strip_suffix(']'))
        .ok_or_else(|| {
            syntax(
                path,
                line,
                format!("`{key}` must be `[fx 0 cx; 0 fy cy; 0 0 1]`"),
            )
        })?;
    let rows: Vec<&str> = inner.split(';').collect();
    let mut m = Matrix3::zeros();
    let mut rounding = Matrix3::zeros();
    let bad = || {
        syntax(
            path,
            line,
            format!(
                "`{key}` must be a 3x3 matrix `[fx 0 cx; 0 fy cy; 0 0 1]`, found `{}`",
                text.trim()
            ),
        )
    };
    if rows.len() != 3 {
        return Err(bad());
    }
    for (r, row) in rows.iter().enumerate() {
        let entries: Vec<&str> = row
            .split([' ', '\t', ','])
            .filter(|s| !s.is_empty())
            .collect();
        if entries.len() != 3 {
            return Err(bad());
        }
        for (c, entry) in entries.iter().enumerate() {
            m[(r, c)] = number(path, line, key, entry)?;
            rounding[(r, c)] = rounding_of(entry);
        }
    }
    Ok((m, rounding))
}

/// Parses a calib.txt; `path` is used in messages.
pub fn parse(text: &str, path: &Path) -> Result<MiddleburyCalib, CalibError> {
    let mut cam0 = None;
    let mut cam1 = None;
    let mut scalars: Vec<(&str, f64, usize, f64)> = Vec::new(); // key, value, line, rounding
    let mut seen: Vec<(&str, usize)> = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let trimmed = raw.trim();
        if trimmed.is_empty() || trimmed.starts_with('#') {
            continue;
        }
        let Some((key, value)) = trimmed.split_once('=') else {
            return Err(syntax(
                path,
                line,
                format!("expected `key=value`, found `{trimmed}`"),
            ));
        };
        let key = key.trim();
        if let Some((_, first)) = seen.iter().find(|(k, _)| *k == key) {
            return Err(syntax(
                path,
                line,
                format!("`{key}` is given twice (first at line {first})"),
            ));
        }
        seen.push((key, line));
        match key {
            "cam0" => cam0 = Some(camera_matrix(path, line, key, value)?),
            "cam1" => cam1 = Some(camera_matrix(path, line, key, value)?),
            // Files in the wild carry other keys; they describe nothing the rig needs.
            _ => {
                if let Ok(v) = number(path, line, key, value) {
                    scalars.push((key, v, line, rounding_of(value.trim())));
                } else if matches!(
                    key,
                    "doffs"
                        | "baseline"
                        | "width"
                        | "height"
                        | "ndisp"
                        | "isint"
                        | "vmin"
                        | "vmax"
                        | "dyavg"
                        | "dymax"
                ) {
                    number(path, line, key, value)?;
                }
            }
        }
    }
    let get = |key: &str| scalars.iter().find(|s| s.0 == key).copied();
    let require = |key: &str| get(key).ok_or_else(|| CalibError::field(path, key, "missing"));
    let ((cam0, round0), (cam1, round1)) = (
        cam0.ok_or_else(|| CalibError::field(path, "cam0", "missing"))?,
        cam1.ok_or_else(|| CalibError::field(path, "cam1", "missing"))?,
    );
    let pixels = |key: &str| -> Result<u32, CalibError> {
        let (_, v, line, _) = require(key)?;
        if v >= 1.0 && v.fract() == 0.0 && v <= u32::MAX as f64 {
            Ok(v as u32)
        } else {
            Err(CalibError::field(
                path,
                key,
                format!("expected a positive whole number of pixels, found {v} (line {line})"),
            ))
        }
    };
    let (_, baseline_mm, baseline_line, _) = require("baseline")?;
    if !(baseline_mm > 0.0) {
        return Err(CalibError::field(
            path,
            "baseline",
            format!("expected a positive baseline in millimetres, found {baseline_mm} (line {baseline_line})"),
        ));
    }
    let (_, doffs_px, doffs_line, doffs_rounding) = require("doffs")?;
    let cx_difference = cam1[(0, 2)] - cam0[(0, 2)];
    let tolerance = doffs_rounding + round0[(0, 2)] + round1[(0, 2)];
    if !((doffs_px - cx_difference).abs() <= tolerance) {
        return Err(CalibError::field(
            path,
            "doffs",
            format!(
                "{doffs_px} (line {doffs_line}) should be cx1 - cx0 = {cx_difference} (tolerance \
                 {tolerance:.1e} from the printed digits)"
            ),
        ));
    }
    // A rectified pair: both cameras share the focal lengths and the principal row.
    for (r, c, what) in [(0, 0, "fx"), (1, 1, "fy"), (1, 2, "cy")] {
        let (a, b) = (cam0[(r, c)], cam1[(r, c)]);
        let tolerance = round0[(r, c)] + round1[(r, c)];
        if !((a - b).abs() <= tolerance) {
            return Err(CalibError::field(
                path,
                "cam1",
                format!(
                    "{what} = {b} differs from cam0's {a}: calib.txt describes a rectified pair, whose                      cameras share fx, fy and cy"
                ),
            ));
        }
    }
    let optional = |key: &str| get(key).map(|s| s.1);
    Ok(MiddleburyCalib {
        cam0,
        cam1,
        doffs_px,
        baseline_mm,
        width_px: pixels("width")?,
        height_px: pixels("height")?,
        ndisp: optional("ndisp"),
        isint: optional("isint"),
        vmin: optional("vmin"),
        vmax: optional("vmax"),
        dyavg: optional("dyavg"),
        dymax: optional("dymax"),
    })
}

impl MiddleburyCalib {
    /// The rectified rig: both cameras distortion-free, `right_from_left = (I, (-B, 0, 0))` with
    /// `B = baseline / 1000` metres. `path` is used in messages.
    pub fn to_rig(&self, path: &Path, options: &ReadOptions) -> Result<StereoRig, CalibError> {
        let size = resolve_image_size(
            path,
            Some((
                ImageSize::new(self.width_px, self.height_px),
                "width/height",
            )),
            options,
            "",
        )?;
        let camera = |key: &str, k: &Matrix3<f64>| {
            PinholeCamera::from_k(k, Distortion::NONE, size)
                .map_err(|e| CalibError::field(path, key, e))
        };
        let left = camera("cam0", &self.cam0)?;
        let right = camera("cam1", &self.cam1)?;
        StereoRig::new(
            left,
            right,
            Isometry3::translation(-self.baseline_mm / 1000.0, 0.0, 0.0),
        )
        .map_err(|e| CalibError::field(path, "baseline", e))
    }

    /// The calib.txt of a rectified rig, refusing (with the numbers) one that is not: rotation
    /// within [`RECTIFIED_TOLERANCE`] rad of identity, translation along -x (right camera at +x)
    /// within [`RECTIFIED_TOLERANCE`] m, no distortion, equal `fy` and `cy`.
    pub fn from_rig(rig: &StereoRig) -> Result<Self, String> {
        let mut problems = Vec::new();
        let angle = rig.right_from_left.rotation.angle();
        if angle > RECTIFIED_TOLERANCE {
            problems.push(format!("right_from_left rotates by {angle:.3e} rad"));
        }
        let t = rig.right_from_left.translation.vector;
        if t.y.abs() > RECTIFIED_TOLERANCE || t.z.abs() > RECTIFIED_TOLERANCE || !(t.x < 0.0) {
            problems.push(format!(
                "the translation ({}, {}, {}) m is not along -x (right camera to the right)",
                t.x, t.y, t.z
            ));
        }
        for (name, camera) in [("left", &rig.left), ("right", &rig.right)] {
            if !camera.distortion.is_zero() {
                problems.push(format!(
                    "the {name} camera has distortion {:?}",
                    camera.distortion.to_opencv()
                ));
            }
        }
        let same =
            |a: f64, b: f64| (a - b).abs() <= RECTIFIED_TOLERANCE * a.abs().max(b.abs()).max(1.0);
        if !same(rig.left.fy_px, rig.right.fy_px) {
            problems.push(format!(
                "fy differs: {} vs {} px",
                rig.left.fy_px, rig.right.fy_px
            ));
        }
        if !same(rig.left.cy_px, rig.right.cy_px) {
            problems.push(format!(
                "cy differs: {} vs {} px",
                rig.left.cy_px, rig.right.cy_px
            ));
        }
        if !problems.is_empty() {
            return Err(format!(
                "a Middlebury calib.txt describes a rectified rig, and this one is not: {}; \
                 rectify first (geometry::Rectification, or `stereograsp calib convert --rectify`)",
                problems.join("; ")
            ));
        }
        let size = rig.image_size();
        Ok(Self {
            cam0: rig.left.k_matrix(),
            cam1: rig.right.k_matrix(),
            doffs_px: rig.right.cx_px - rig.left.cx_px,
            baseline_mm: -t.x * 1000.0,
            width_px: size.width_px,
            height_px: size.height_px,
            ndisp: None,
            isint: None,
            vmin: None,
            vmax: None,
            dyavg: None,
            dymax: None,
        })
    }

    /// The file's text, numbers in their shortest exact form.
    pub fn to_text(&self) -> String {
        let matrix = |m: &Matrix3<f64>| {
            let rows: Vec<String> = (0..3)
                .map(|r| {
                    (0..3)
                        .map(|c| format!("{}", m[(r, c)]))
                        .collect::<Vec<_>>()
                        .join(" ")
                })
                .collect();
            format!("[{}]", rows.join("; "))
        };
        let mut out = format!(
            "cam0={}\ncam1={}\ndoffs={}\nbaseline={}\nwidth={}\nheight={}\n",
            matrix(&self.cam0),
            matrix(&self.cam1),
            self.doffs_px,
            self.baseline_mm,
            self.width_px,
            self.height_px
        );
        for (key, value) in [
            ("ndisp", self.ndisp),
            ("isint", self.isint),
            ("vmin", self.vmin),
            ("vmax", self.vmax),
            ("dyavg", self.dyavg),
            ("dymax", self.dymax),
        ] {
            if let Some(v) = value {
                out.push_str(&format!("{key}={v}\n"));
            }
        }
        out
    }
}

/// Reads a calib.txt as a rig.
pub fn read(path: &Path, options: &ReadOptions) -> Result<StereoRig, CalibError> {
    parse(&read_text(path)?, path)?.to_rig(path, options)
}

/// The calib.txt of a rectified rig (see [`MiddleburyCalib::from_rig`]).
pub fn to_string(rig: &StereoRig) -> Result<String, String> {
    Ok(MiddleburyCalib::from_rig(rig)?.to_text())
}

/// Writes a rectified rig as calib.txt; a rig that is not rectified is refused.
pub fn write(rig: &StereoRig, path: &Path) -> Result<(), CalibError> {
    let text = to_string(rig).map_err(|message| CalibError::unsupported(path, message))?;
    write_text(path, &text)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Rectification;
    use nalgebra::Translation3;

    const SAMPLE: &str = "cam0=[3997.684 0 1176.728; 0 3997.684 1011.728; 0 0 1]\n\
        cam1=[3997.684 0 1307.839; 0 3997.684 1011.728; 0 0 1]\ndoffs=131.111\nbaseline=193.001\n\
        width=2964\nheight=1988\nndisp=280\nisint=0\nvmin=31\nvmax=257\ndyavg=0.918\ndymax=1.516\n";

    #[test]
    fn reads_the_documented_layout() {
        let path = Path::new("mb/calib.txt");
        assert!(looks_like(SAMPLE));
        let calib = parse(SAMPLE, path).unwrap();
        assert_eq!(calib.ndisp, Some(280.0));
        let rig = calib.to_rig(path, &ReadOptions::default()).unwrap();
        assert_eq!(rig.left.fx_px, 3997.684);
        assert_eq!(rig.right.cx_px, 1307.839);
        assert_eq!(rig.image_size(), ImageSize::new(2964, 1988));
        assert!((rig.baseline_m() - 0.193001).abs() < 1e-15);
        // Depth from disparity agrees with the format's Z = baseline * f / (d + doffs).
        let p = nalgebra::Point3::new(0.3, -0.1, 2.5);
        let d = rig.left.project(&p).unwrap().x
            - rig.right.project(&(rig.right_from_left * p)).unwrap().x;
        let z = 193.001 * 3997.684 / (d + 131.111) / 1000.0;
        assert!((z - 2.5).abs() < 1e-9, "{z}");
    }

    #[test]
    fn round_trip_is_exact() {
        let path = Path::new("calib.txt");
        let rig = parse(SAMPLE, path)
            .unwrap()
            .to_rig(path, &ReadOptions::default())
            .unwrap();
        let text = to_string(&rig).unwrap();
        let back = parse(&text, path)
            .unwrap()
            .to_rig(path, &ReadOptions::default())
            .unwrap();
        assert_eq!(back.left, rig.left);
        assert_eq!(back.right, rig.right);
        assert!(
            (back.right_from_left.translation.vector - rig.right_from_left.translation.vector)
                .norm()
                < 1e-12
        );
    }

    #[test]
    fn refuses_an_unrectified_rig_and_accepts_its_rectification() {
        let path = Path::new("calib.txt");
        let mut rig = parse(SAMPLE, path)
            .unwrap()
            .to_rig(path, &ReadOptions::default())
            .unwrap();
        rig.right_from_left = Isometry3::from_parts(
            Translation3::new(-0.19, 0.002, 0.0),
            nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.05, 0.0),
        );
        rig.left.distortion.k1 = -0.1;
        let e = to_string(&rig).unwrap_err();
        assert!(
            e.contains("rectify first")
                && e.contains("5.000e-2 rad")
                && e.contains("0.002")
                && e.contains("-0.1"),
            "{e}"
        );
        let rectified = Rectification::new(&rig).unwrap().rectified;
        assert!(to_string(&rectified).is_ok());
    }

    #[test]
    fn errors_name_the_file_field_and_line() {
        let path = Path::new("mb/calib.txt");
        let e = parse(&SAMPLE.replace("doffs=131.111", "doffs=130"), path)
            .unwrap_err()
            .to_string();
        assert!(e.contains("mb/calib.txt") && e.contains("doffs"), "{e}");
        let e = parse(
            &SAMPLE.replace("cam1=[3997.684 0 1307.839;", "cam1=[3997.684 0;"),
            path,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("line 2") && e.contains("cam1"), "{e}");
        let e = parse(&SAMPLE.replace("baseline=193.001\n", ""), path)
            .unwrap_err()
            .to_string();
        assert!(e.contains("`baseline`") && e.contains("missing"), "{e}");
        let e = parse(&SAMPLE.replace("width=2964", "width=abc"), path)
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 5") && e.contains("width"), "{e}");
        let e = parse(&SAMPLE.replace("0 0 1]\ndoffs", "0 0 2]\ndoffs"), path)
            .unwrap()
            .to_rig(path, &ReadOptions::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("cam1") && e.contains("bottom row"), "{e}");
    }
}
