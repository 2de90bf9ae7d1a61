//! The two ways of making detector training data, end to end through the binary:
//! `dataset synth` (rendered scenes) and `dataset compose` (photos cut out and pasted onto
//! backgrounds, on images made here). Folders have spaces in their names, as users' do.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;
use std::process::Command;

use image::{Rgb, RgbImage};
use stereograsp::io::truth;
use stereograsp::perception::color::{hue_distance_deg, rgb_to_hsv};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_stereograsp"))
}

fn run(cmd: &mut Command) -> String {
    let out = cmd.output().unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "{text}");
    text
}

/// `(class, [x_centre, y_centre, w, h])` lines of a YOLO label file.
fn labels(path: &Path) -> Vec<(usize, [f64; 4])> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().map(|t| t.parse().unwrap()).collect();
            assert_eq!(v.len(), 5, "{l}");
            (v[0] as usize, [v[1], v[2], v[3], v[4]])
        })
        .collect()
}

#[test]
fn synth_writes_yolo_labels_that_match_the_renderers_truth() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("synth set");
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/scenes/synth.toml");
    run(bin()
        .args([
            "dataset",
            "synth",
            "--n",
            "3",
            "--seed",
            "4",
            "--val-every",
            "3",
        ])
        .arg("--scene")
        .arg(&scene)
        .arg("--out")
        .arg(&out));
    let yaml = std::fs::read_to_string(out.join("data.yaml")).unwrap();
    assert!(
        yaml.contains("train: images/train") && yaml.contains("2: \"cube\""),
        "{yaml}"
    );
    let index = std::fs::read_to_string(out.join("index.jsonl")).unwrap();
    let records: Vec<serde_json::Value> = index
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(records.len(), 6, "two views of three scenes");
    assert_eq!(
        records.iter().filter(|r| r["split"] == "val").count(),
        2,
        "the third scene is validation"
    );

    // Re-render the first scene's left view and compare labels with its truth boxes.
    let config = stereograsp::sim::SceneConfig::read(&scene).unwrap();
    let first = &records[0];
    let seed = first["scene_seed"].as_u64().unwrap();
    assert_eq!(seed, 4_000_000);
    let renderer = stereograsp::sim::Renderer::new(&config).unwrap();
    let noise = first["noise_sigma_grey"].as_f64().unwrap();
    let blur = first["blur_sigma_px"].as_f64().unwrap();
    let rendered = renderer
        .with_sensor(stereograsp::sim::SensorConfig {
            noise_sigma_grey: noise,
            blur_sigma_px: blur,
            supersampling: 1,
        })
        .unwrap()
        .render(seed)
        .unwrap();
    let written = image::open(out.join("images/train/000000_left.png"))
        .unwrap()
        .into_rgb8();
    assert_eq!(written, rendered.left.image, "the image is the render");
    let lines = labels(&out.join("labels/train/000000_left.txt"));
    let expected: Vec<&truth::TruthObject> = rendered
        .truth
        .objects
        .iter()
        .filter(|o| stereograsp::sim::dataset::LabelRule::default().labels(o, true))
        .collect();
    assert_eq!(lines.len(), expected.len());
    for ((class, b), object) in lines.iter().zip(expected) {
        assert_eq!(
            Some(*class),
            stereograsp::sim::dataset::yolo_class_id(object.class)
        );
        let t = object.box_left_px.unwrap();
        // Back to pixel edges: x_min = (xc - w/2) W - 0.5; labels keep 6 decimals.
        let x_min = (b[0] - b[2] / 2.0) * 1280.0 - 0.5;
        let y_max = (b[1] + b[3] / 2.0) * 720.0 - 0.5;
        assert!(
            (x_min - t[0]).abs() < 0.01 && (y_max - t[3]).abs() < 0.01,
            "{b:?} vs {t:?}"
        );
    }
}

/// An object photo: one coloured shape on a plain, slightly noisy background.
fn object_photo(colour: [u8; 3], disc: bool, background: [u8; 3]) -> RgbImage {
    RgbImage::from_fn(160, 120, |x, y| {
        let (dx, dy) = (x as f64 - 80.0, y as f64 - 60.0);
        let inside = if disc {
            dx * dx + dy * dy <= 40.0 * 40.0
        } else {
            dx.abs() <= 35.0 && dy.abs() <= 30.0
        };
        if inside {
            Rgb(colour)
        } else {
            let n = ((x * 5 + y * 3) % 7) as u8;
            Rgb(background.map(|c| c.saturating_add(n)))
        }
    })
}

#[test]
fn compose_cuts_objects_out_and_writes_tight_boxes() {
    let dir = tempfile::tempdir().unwrap();
    let objects = dir.path().join("object photos");
    for (class, colour, disc) in [("ball", [220, 40, 40], true), ("box", [40, 60, 220], false)] {
        std::fs::create_dir_all(objects.join(class)).unwrap();
        for (k, bg) in [[200, 200, 200], [90, 90, 90]].into_iter().enumerate() {
            object_photo(colour, disc, bg)
                .save(objects.join(class).join(format!("photo {k}.png")))
                .unwrap();
        }
    }
    // A blank photo is reported, not pasted as a background-coloured "object".
    RgbImage::from_pixel(100, 100, Rgb([128, 128, 128]))
        .save(objects.join("ball").join("empty.png"))
        .unwrap();
    let backgrounds = dir.path().join("back grounds");
    std::fs::create_dir_all(&backgrounds).unwrap();
    for k in 0..2u32 {
        // Low-saturation textures: the pasted objects' hues stand out.
        RgbImage::from_fn(400, 300, |x, y| {
            let v = (100 + (x / 20 + y / 20 + k) % 2 * 60) as u8;
            Rgb([v, v, v.saturating_add(10)])
        })
        .save(backgrounds.join(format!("bg {k}.jpg")))
        .unwrap();
    }
    let out = dir.path().join("composed set");
    let text = run(bin()
        .args([
            "dataset", "compose", "--n", "6", "--seed", "3", "--size", "320x240",
        ])
        .arg("--objects")
        .arg(&objects)
        .arg("--backgrounds")
        .arg(&backgrounds)
        .arg("--out")
        .arg(&out));
    assert!(text.contains("2 ball, 2 box"), "{text}");
    assert!(text.contains("empty.png: no object"), "{text}");
    let yaml = std::fs::read_to_string(out.join("data.yaml")).unwrap();
    assert!(
        yaml.contains("0: \"ball\"") && yaml.contains("1: \"box\""),
        "{yaml}"
    );

    let index = std::fs::read_to_string(out.join("index.jsonl")).unwrap();
    let mut boxes_checked = 0;
    for line in index.lines() {
        let record: serde_json::Value = serde_json::from_str(line).unwrap();
        let image = image::open(out.join(record["image"].as_str().unwrap()))
            .unwrap()
            .into_rgb8();
        let label_file = out.join(
            record["image"]
                .as_str()
                .unwrap()
                .replace("images/", "labels/")
                .replace(".png", ".txt"),
        );
        let lines = labels(&label_file);
        let entries = record["labels"].as_array().unwrap();
        assert_eq!(lines.len(), entries.len());
        for entry in entries {
            let class = entry[0].as_u64().unwrap() as usize;
            let b: Vec<f64> = entry[1]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect();
            // The object's hue (red 0 deg, blue about 231 deg) reaches within a pixel of every
            // edge of its box: the box is tight (edge pixels blend with the background, so the
            // outermost row may be too pale to tell). Brightness changes keep the hue.
            let hue = if class == 0 { 0.0 } else { 231.0 };
            let is_object = |x: u32, y: u32| {
                let hsv = rgb_to_hsv(image.get_pixel(x, y).0);
                hsv.saturation > 0.5 && hue_distance_deg(hsv.hue_deg, hue) < 20.0
            };
            let (x0, y0) = ((b[0] + 0.5) as u32, (b[1] + 0.5) as u32);
            let (x1, y1) = ((b[2] - 0.5) as u32, (b[3] - 0.5) as u32);
            assert!(x1 < image.width() && y1 < image.height());
            let rows_have = |ys: [u32; 2]| ys.iter().any(|&y| (x0..=x1).any(|x| is_object(x, y)));
            let cols_have = |xs: [u32; 2]| xs.iter().any(|&x| (y0..=y1).any(|y| is_object(x, y)));
            assert!(
                rows_have([y0, y0 + 1])
                    && rows_have([y1, y1 - 1])
                    && cols_have([x0, x0 + 1])
                    && cols_have([x1, x1 - 1]),
                "{b:?}"
            );
            boxes_checked += 1;
        }
    }
    assert!(boxes_checked >= 6, "{boxes_checked} boxes");
}

#[test]
fn synth_backgrounds_replace_the_room_but_not_the_table_or_objects() {
    let dir = tempfile::tempdir().unwrap();
    let backgrounds = dir.path().join("my backgrounds");
    std::fs::create_dir_all(&backgrounds).unwrap();
    RgbImage::from_pixel(320, 200, Rgb([255, 0, 255]))
        .save(backgrounds.join("magenta.png"))
        .unwrap();
    let out = dir.path().join("set");
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/scenes/synth.toml");
    run(bin()
        .args([
            "dataset",
            "synth",
            "--n",
            "2",
            "--seed",
            "5",
            "--val-every",
            "0",
        ])
        .arg("--scene")
        .arg(&scene)
        .arg("--backgrounds")
        .arg(&backgrounds)
        .arg("--out")
        .arg(&out));
    let config = stereograsp::sim::SceneConfig::read(&scene).unwrap();
    let renderer = stereograsp::sim::Renderer::new(&config).unwrap();
    let index = std::fs::read_to_string(out.join("index.jsonl")).unwrap();
    let mut replaced_views = 0;
    for line in index.lines() {
        let r: serde_json::Value = serde_json::from_str(line).unwrap();
        let rendered = renderer
            .with_sensor(stereograsp::sim::SensorConfig {
                noise_sigma_grey: r["noise_sigma_grey"].as_f64().unwrap(),
                blur_sigma_px: r["blur_sigma_px"].as_f64().unwrap(),
                supersampling: 1,
            })
            .unwrap()
            .render(r["scene_seed"].as_u64().unwrap())
            .unwrap();
        let view = if r["view"] == "left" {
            &rendered.left
        } else {
            &rendered.right
        };
        let written = image::open(out.join(r["image"].as_str().unwrap()))
            .unwrap()
            .into_rgb8();
        let magenta = written.pixels().filter(|p| p.0 == [255, 0, 255]).count();
        // Objects are never painted over.
        for (i, (p, q)) in written.pixels().zip(view.image.pixels()).enumerate() {
            if view.labels[i] > 0 {
                assert_eq!(p, q, "object pixel {i} changed");
            }
        }
        if r["background"].is_null() {
            assert_eq!(written, view.image);
        } else {
            replaced_views += 1;
            assert!(magenta > 0, "a background view shows the photo");
            // The table (most of a downward view) is kept: less than half is replaced.
            assert!(
                magenta < written.pixels().len() / 2,
                "{magenta} magenta pixels"
            );
        }
    }
    assert!(replaced_views >= 1, "half the views get a background");
}
