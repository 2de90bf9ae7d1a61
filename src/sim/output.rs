//! Writing a rendered scene: PNG images, the rig, truth.json, PFM depth maps and label PNGs.

use std::io::Write;
use std::path::{Path, PathBuf};

use image::{GrayImage, ImageFormat};

use super::render::{RenderedScene, RenderedView};
use super::{SimError, RIG_FILE, TRUTH_FILE};
use crate::io::{calib::rig_toml, truth};

/// Which optional files [`write_scene`] writes besides the images, rig and truth.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct WriteOptions {
    /// `depth_left.pfm`, `depth_right.pfm`: f32 metres along each camera's z axis, NaN where the
    /// ray hit nothing.
    pub depth: bool,
    /// `labels_left.png`, `labels_right.png`: 8-bit object index + 1, 0 = background.
    pub labels: bool,
}

/// Writes `left.png`, `right.png`, `rig.toml`, `truth.json` and the optional maps into
/// `out_dir` (created if needed). Returns the paths written, in order.
pub fn write_scene(
    scene: &RenderedScene,
    out_dir: &Path,
    options: &WriteOptions,
) -> Result<Vec<PathBuf>, SimError> {
    std::fs::create_dir_all(out_dir).map_err(|cause| SimError::Io {
        path: out_dir.to_path_buf(),
        action: "create output folder",
        cause,
    })?;
    let mut written = Vec::new();
    for (name, view) in [("left", &scene.left), ("right", &scene.right)] {
        let path = out_dir.join(format!("{name}.png"));
        save_png(&path, |p| view.image.save_with_format(p, ImageFormat::Png))?;
        written.push(path);
    }
    let rig_path = out_dir.join(RIG_FILE);
    let description = format!(
        "rendered scene `{}`, seed {}",
        scene.truth.scene, scene.truth.seed
    );
    rig_toml::write(&scene.rig, &rig_path, Some(&description))?;
    written.push(rig_path);
    let truth_path = out_dir.join(TRUTH_FILE);
    truth::write(&scene.truth, &truth_path)?;
    written.push(truth_path);
    if options.depth {
        for (name, view) in [("left", &scene.left), ("right", &scene.right)] {
            let path = out_dir.join(format!("depth_{name}.pfm"));
            write_pfm(&path, view.width_px(), view.height_px(), &view.depth_m)?;
            written.push(path);
        }
    }
    if options.labels {
        for (name, view) in [("left", &scene.left), ("right", &scene.right)] {
            let path = out_dir.join(format!("labels_{name}.png"));
            let labels = label_image(view);
            save_png(&path, |p| labels.save_with_format(p, ImageFormat::Png))?;
            written.push(path);
        }
    }
    Ok(written)
}

fn label_image(view: &RenderedView) -> GrayImage {
    GrayImage::from_raw(view.width_px(), view.height_px(), view.labels.clone())
        .unwrap_or_else(|| GrayImage::new(view.width_px(), view.height_px()))
}

fn save_png(
    path: &Path,
    save: impl FnOnce(&Path) -> image::ImageResult<()>,
) -> Result<(), SimError> {
    save(path).map_err(|e| SimError::Image {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

/// Writes a one-channel PFM (`Pf`, little-endian, scanlines bottom to top as the format
/// requires; OpenCV's `imread` reads it back top-down). `values` is row-major, top row first.
pub fn write_pfm(path: &Path, width: u32, height: u32, values: &[f32]) -> Result<(), SimError> {
    let io_error = |cause| SimError::Io {
        path: path.to_path_buf(),
        action: "write",
        cause,
    };
    let (w, h) = (width as usize, height as usize);
    if values.len() != w * h {
        return Err(SimError::Pfm {
            path: path.to_path_buf(),
            message: format!("{} values for a {width}x{height} image", values.len()),
        });
    }
    let mut bytes = format!("Pf\n{width} {height}\n-1.0\n").into_bytes();
    bytes.reserve(4 * w * h);
    for row in values.chunks(w.max(1)).rev() {
        for v in row {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
    }
    let mut file = std::fs::File::create(path).map_err(io_error)?;
    file.write_all(&bytes).map_err(io_error)
}

/// Reads a one-channel PFM written by [`write_pfm`] (or any `Pf` file, either endianness):
/// `(width, height, values)` with values row-major, top row first.
pub fn read_pfm(path: &Path) -> Result<(u32, u32, Vec<f32>), SimError> {
    let bytes = std::fs::read(path).map_err(|cause| SimError::Io {
        path: path.to_path_buf(),
        action: "read",
        cause,
    })?;
    let bad = |message: String| SimError::Pfm {
        path: path.to_path_buf(),
        message,
    };
    // Four whitespace-separated header tokens (`Pf`, width, height, scale), then exactly one
    // whitespace byte, then the data.
    let mut tokens = Vec::new();
    let mut pos = 0;
    while tokens.len() < 4 {
        while bytes.get(pos).is_some_and(u8::is_ascii_whitespace) {
            pos += 1;
        }
        let start = pos;
        while bytes.get(pos).is_some_and(|b| !b.is_ascii_whitespace()) {
            pos += 1;
        }
        if start == pos {
            return Err(bad("the header ends early".into()));
        }
        tokens.push(String::from_utf8_lossy(&bytes[start..pos]).into_owned());
    }
    pos += 1;
    if tokens[0] != "Pf" {
        return Err(bad(format!(
            "expected a one-channel `Pf` file, found `{}`",
            tokens[0]
        )));
    }
    let parse_dim = |s: &str| {
        s.parse::<u32>()
            .map_err(|_| bad(format!("expected an image size, found `{s}`")))
    };
    let (width, height) = (parse_dim(&tokens[1])?, parse_dim(&tokens[2])?);
    let scale: f32 = tokens[3].parse().map_err(|_| {
        bad(format!(
            "expected the scale (negative: little-endian), found `{}`",
            tokens[3]
        ))
    })?;
    let (w, h) = (width as usize, height as usize);
    let data = bytes.get(pos..).unwrap_or_default();
    if data.len() != 4 * w * h {
        return Err(bad(format!(
            "expected {} data bytes for {width}x{height}, found {}",
            4 * w * h,
            data.len()
        )));
    }
    let mut values = vec![0f32; w * h];
    for (row_from_bottom, chunk) in data.chunks(4 * w.max(1)).enumerate() {
        let row = h - 1 - row_from_bottom;
        for (x, b) in chunk.chunks_exact(4).enumerate() {
            let raw = [b[0], b[1], b[2], b[3]];
            values[row * w + x] = if scale < 0.0 {
                f32::from_le_bytes(raw)
            } else {
                f32::from_be_bytes(raw)
            };
        }
    }
    Ok((width, height, values))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pfm_round_trips_with_nan_and_bottom_up_rows() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("d.pfm");
        let values = vec![0.5, f32::NAN, 1.25, 2.0, -3.0, 7.5];
        write_pfm(&path, 3, 2, &values).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let header = b"Pf\n3 2\n-1.0\n";
        assert_eq!(&bytes[..header.len()], header);
        // First stored row is the bottom one: 2.0, -3.0, 7.5.
        assert_eq!(
            &bytes[header.len()..header.len() + 4],
            &2.0f32.to_le_bytes()
        );
        let (w, h, back) = read_pfm(&path).unwrap();
        assert_eq!((w, h), (3, 2));
        for (a, b) in values.iter().zip(&back) {
            assert!(a == b || (a.is_nan() && b.is_nan()));
        }
        assert!(write_pfm(&path, 4, 2, &values).is_err());
        std::fs::write(&path, b"PF\n1 1\n-1.0\n\0\0\0\0").unwrap();
        assert!(read_pfm(&path).unwrap_err().to_string().contains("Pf"));
    }
}
