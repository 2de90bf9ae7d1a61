//! The ground-truth scene renderer (`stereograsp::sim`) and `stereograsp render`: determinism,
//! truth against the images, depth and labels against the analytic shapes, written files, configs
//! and the command line. Most scenes render at reduced resolution to keep the run short; one test
//! renders the full 1280x720 tabletop scene.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point2, Point3, Vector3};
use stereograsp::geometry::PinholeCamera;
use stereograsp::io::calib::rig_toml;
use stereograsp::io::truth::{self, ObjectClass, Shape, TruthObject};
use stereograsp::sim::{
    read_pfm, render_scene, write_scene, CountRange, RenderedScene, Renderer, SceneConfig,
    TableTextureKind, TextureKind, WriteOptions,
};

fn scenes_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("config/scenes")
}

/// The config with its inline rig scaled to `width_px` (focal lengths, principal points and
/// image size scale together, so the field of view and the scene are the same).
fn scaled(mut config: SceneConfig, width_px: u32) -> SceneConfig {
    let rig = config.rig.as_mut().expect("an inline rig");
    let s = width_px as f64 / rig.image_size_px[0] as f64;
    rig.image_size_px = [width_px, (rig.image_size_px[1] as f64 * s).round() as u32];
    rig.focal_length_px = rig.focal_length_px.map(|f| f * s);
    rig.principal_point_offset_px = rig.principal_point_offset_px.map(|v| v * s);
    let m = &mut rig.mounting_error;
    m.right_focal_offset_px = m.right_focal_offset_px.map(|v| v * s);
    m.right_principal_point_offset_px = m.right_principal_point_offset_px.map(|v| v * s);
    config
}

fn files_of(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let path = e.unwrap().path();
            (
                path.file_name().unwrap().to_string_lossy().into_owned(),
                std::fs::read(&path).unwrap(),
            )
        })
        .collect();
    files.sort();
    files
}

const ALL_FILES: WriteOptions = WriteOptions {
    depth: true,
    labels: true,
};

#[test]
fn same_seed_gives_identical_files_whatever_the_thread_count() {
    let config = scaled(SceneConfig::tabletop(), 480);
    let renderer = Renderer::new(&config).unwrap();
    let one_thread = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let a = one_thread.install(|| renderer.render(11).unwrap());
    let b = renderer.render(11).unwrap();
    let c = render_scene(&config, 11).unwrap();
    let dirs: Vec<tempfile::TempDir> = (0..3).map(|_| tempfile::tempdir().unwrap()).collect();
    for (scene, dir) in [&a, &b, &c].iter().zip(&dirs) {
        write_scene(scene, dir.path(), &ALL_FILES).unwrap();
    }
    let files = files_of(dirs[0].path());
    assert_eq!(files.len(), 8);
    assert_eq!(files, files_of(dirs[1].path()));
    assert_eq!(files, files_of(dirs[2].path()));

    let other = renderer.render(12).unwrap();
    assert_ne!(other.truth.objects, a.truth.objects);
    assert_ne!(other.left.image, a.left.image);
    assert_ne!(other.truth.world_from_left, a.truth.world_from_left);
}

/// Supersampling averages n x n rays for colour only: depth, labels and truth stay those of the
/// pixel centres.
#[test]
fn supersampling_changes_colour_only() {
    let one = scaled(SceneConfig::tabletop(), 240);
    let mut two = one.clone();
    two.sensor.supersampling = 2;
    let (a, b) = (
        render_scene(&one, 2).unwrap(),
        render_scene(&two, 2).unwrap(),
    );
    assert_eq!(a.truth, b.truth);
    assert_eq!(a.left.labels, b.left.labels);
    assert!(a
        .left
        .depth_m
        .iter()
        .zip(&b.left.depth_m)
        .all(|(x, y)| x.to_bits() == y.to_bits()));
    assert_ne!(a.left.image, b.left.image);
    assert_eq!(b.left.image, render_scene(&two, 2).unwrap().left.image);
}

/// Projection of the object's bounding-box edges (finely sampled, so lens distortion bends them
/// correctly) into a camera whose pose in the left frame is `left_from_camera`.
fn projected_extent(
    object: &TruthObject,
    camera: &PinholeCamera,
    left_from_camera: &Isometry3<f64>,
) -> Option<[f64; 4]> {
    let left_from_object = object.pose_in_left.to_isometry().unwrap();
    let camera_from_object = left_from_camera.inverse() * left_from_object;
    let [sx, sy, sz] = object.size_m;
    let corner = |i: usize| {
        Point3::new(
            if i & 1 == 0 { -0.5 * sx } else { 0.5 * sx },
            if i & 2 == 0 { -0.5 * sy } else { 0.5 * sy },
            if i & 4 == 0 { 0.0 } else { sz },
        )
    };
    let mut b = [
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    ];
    for a in 0..8 {
        for bit in [1, 2, 4] {
            let (pa, pb) = (corner(a), corner(a | bit));
            for k in 0..=32 {
                let p = pa + (pb - pa) * (k as f64 / 32.0);
                let uv = camera.project(&(camera_from_object * p))?;
                b = [
                    b[0].min(uv.x),
                    b[1].min(uv.y),
                    b[2].max(uv.x),
                    b[3].max(uv.y),
                ];
            }
        }
    }
    Some(b)
}

#[test]
fn boxes_and_visible_fractions_agree_with_the_poses() {
    let config = scaled(SceneConfig::tabletop(), 640);
    let renderer = Renderer::new(&config).unwrap();
    let (mut fully_visible, mut truncated_or_hidden) = (0, 0);
    for seed in 0..8 {
        let scene = renderer.render(seed).unwrap();
        let views = [
            (&scene.rig.left, Isometry3::identity()),
            (&scene.rig.right, scene.rig.left_from_right()),
        ];
        for object in &scene.truth.objects {
            let per_view = [
                (
                    object.box_left_px,
                    object.visible_fraction_left,
                    object.visible_pixels_left,
                ),
                (
                    object.box_right_px,
                    object.visible_fraction_right,
                    object.visible_pixels_right,
                ),
            ];
            for ((camera, left_from_camera), (bbox, fraction, pixels)) in views.iter().zip(per_view)
            {
                assert!((0.0..=1.0).contains(&fraction), "{fraction}");
                assert_eq!(bbox.is_none(), pixels == 0);
                assert_eq!(fraction == 0.0, pixels == 0);
                let Some(b) = bbox else {
                    truncated_or_hidden += 1;
                    continue;
                };
                // Visible pixels lie inside the projection of the object's bounding box; a pixel
                // whose centre is inside reaches 0.5 px beyond it (pixel-edge coordinates).
                let extent = projected_extent(object, camera, left_from_camera).unwrap();
                assert!(
                    b[0] >= extent[0] - 0.5 - 1e-6
                        && b[1] >= extent[1] - 0.5 - 1e-6
                        && b[2] <= extent[2] + 0.5 + 1e-6
                        && b[3] <= extent[3] + 0.5 + 1e-6,
                    "seed {seed} object {}: box {b:?} outside the projection {extent:?}",
                    object.id
                );
                let size = camera.image_size;
                assert!(b[0] >= -0.5 && b[1] >= -0.5);
                assert!(b[2] <= size.width_px as f64 - 0.5 && b[3] <= size.height_px as f64 - 0.5);
                if fraction == 1.0 {
                    fully_visible += 1;
                    // The grasp point is inside a convex object, so its projection is inside the
                    // silhouette; the pixel box covers the silhouette's pixel centres, which
                    // leaves at most one pixel of slack at its edge.
                    let p_in_camera = left_from_camera.inverse()
                        * Point3::from(Vector3::from(object.grasp_point_in_left_m));
                    let uv = camera.project(&p_in_camera).unwrap();
                    assert!(
                        uv.x >= b[0] - 1.0
                            && uv.x <= b[2] + 1.0
                            && uv.y >= b[1] - 1.0
                            && uv.y <= b[3] + 1.0,
                        "seed {seed} object {}: grasp point {uv:?} outside {b:?}",
                        object.id
                    );
                } else {
                    truncated_or_hidden += 1;
                }
            }
        }
    }
    // Both branches were exercised.
    assert!(fully_visible > 20, "{fully_visible}");
    assert!(truncated_or_hidden > 0, "{truncated_or_hidden}");
}

/// A lone object wholly inside both images is seen whole: visible fraction exactly 1. An object
/// cut by the border is not.
#[test]
fn visible_fraction_is_one_for_a_lone_object_and_below_one_when_cut() {
    let mut config = scaled(SceneConfig::tabletop(), 480);
    let o = &mut config.objects;
    o.allow_truncation = false;
    o.cone.count = CountRange::new(0, 0);
    o.cube.count = CountRange::new(0, 0);
    o.distractor.count = CountRange::new(0, 0);
    o.cylinder.count = CountRange::new(1, 1);
    let renderer = Renderer::new(&config).unwrap();
    for seed in 0..4 {
        let scene = renderer.render(seed).unwrap();
        let [object] = &scene.truth.objects[..] else {
            panic!("expected one object");
        };
        assert_eq!(object.visible_fraction_left, 1.0, "seed {seed}");
        assert_eq!(object.visible_fraction_right, 1.0, "seed {seed}");
    }

    // Close cameras and many objects: some are cut by the border.
    let mut config = scaled(SceneConfig::tabletop(), 480);
    config.camera.distance_m = stereograsp::sim::Range::new(0.3, 0.35);
    config.objects.cylinder.count = CountRange::new(4, 4);
    let renderer = Renderer::new(&config).unwrap();
    let (w, h) = (480.0, 270.0);
    let mut cut = 0;
    for seed in 0..4 {
        let scene = renderer.render(seed).unwrap();
        for object in &scene.truth.objects {
            let Some(b) = object.box_left_px else {
                continue;
            };
            let touches = b[0] == -0.5 || b[1] == -0.5 || b[2] == w - 0.5 || b[3] == h - 0.5;
            if touches && object.visible_fraction_left < 0.99 {
                cut += 1;
            }
        }
    }
    assert!(cut > 0, "no object cut by the border with fraction < 1");
}

/// Signed distance (metres, negative inside) from a point in the object frame to the object
/// described by the truth: written here from the schema, independently of the renderer.
fn signed_distance_from_truth(object: &TruthObject, p: &Point3<f64>) -> f64 {
    let [sx, sy, sz] = object.size_m;
    // Distance from q to the segment a-b in the plane.
    let segment = |q: Point2<f64>, a: Point2<f64>, b: Point2<f64>| {
        let ab = b - a;
        let s = ((q - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
        (q - (a + ab * s)).norm()
    };
    let rho = (p.x * p.x + p.y * p.y).sqrt();
    let q = Point2::new(rho, p.z);
    match object.shape {
        Shape::Cylinder => {
            let r = object.radius_m.unwrap();
            let (c0, c1, c2, c3) = (
                Point2::new(0.0, 0.0),
                Point2::new(r, 0.0),
                Point2::new(r, sz),
                Point2::new(0.0, sz),
            );
            let d = segment(q, c0, c1)
                .min(segment(q, c1, c2))
                .min(segment(q, c2, c3));
            if rho <= r && (0.0..=sz).contains(&p.z) {
                -d
            } else {
                d
            }
        }
        Shape::Cone => {
            let r = object.radius_m.unwrap();
            let (apex, rim, centre) = (Point2::new(0.0, sz), Point2::new(r, 0.0), Point2::origin());
            let d = segment(q, centre, rim).min(segment(q, rim, apex));
            if p.z >= 0.0 && rho <= r * (1.0 - p.z / sz) {
                -d
            } else {
                d
            }
        }
        Shape::Box => {
            let half = [0.5 * sx, 0.5 * sy, 0.5 * sz];
            let c = [p.x, p.y, p.z - 0.5 * sz];
            let excess: Vec<f64> = (0..3).map(|i| c[i].abs() - half[i]).collect();
            let outside = excess
                .iter()
                .map(|e| e.max(0.0).powi(2))
                .sum::<f64>()
                .sqrt();
            outside
                + excess
                    .iter()
                    .cloned()
                    .fold(f64::NEG_INFINITY, f64::max)
                    .min(0.0)
        }
        Shape::Sphere => (p - Point3::new(0.0, 0.0, 0.5 * sz)).norm() - 0.5 * sz,
        Shape::Capsule => {
            let r = 0.5 * sz;
            let half = 0.5 * sx - r;
            (p - Point3::new(p.x.clamp(-half, half), 0.0, r)).norm() - r
        }
    }
}

/// Every labelled pixel, back-projected with its depth, lies on its object's surface (within
/// 1e-6 m; the depth is f32, 6e-8 relative, 5e-8 m at 0.8 m) and inside no other object; no
/// background pixel lies inside an object.
fn check_depth_and_labels(scene: &RenderedScene) -> usize {
    let objects = &scene.truth.objects;
    let object_from_left: Vec<Isometry3<f64>> = objects
        .iter()
        .map(|o| o.pose_in_left.to_isometry().unwrap().inverse())
        .collect();
    let mut labelled = 0;
    for (camera, view, left_from_camera) in [
        (&scene.rig.left, &scene.left, Isometry3::identity()),
        (&scene.rig.right, &scene.right, scene.rig.left_from_right()),
    ] {
        let w = view.width_px();
        for (i, (&label, &depth)) in view.labels.iter().zip(&view.depth_m).enumerate() {
            let (x, y) = (i as u32 % w, i as u32 / w);
            if label > 0 {
                assert!(depth.is_finite(), "labelled pixel ({x}, {y}) has no depth");
            }
            if !depth.is_finite() {
                continue;
            }
            let ray = camera
                .pixel_ray(&Point2::new(x as f64, y as f64))
                .unwrap()
                .into_inner();
            let p_in_left = left_from_camera * Point3::from(ray * (depth as f64 / ray.z));
            for (k, object) in objects.iter().enumerate() {
                let d = signed_distance_from_truth(object, &(object_from_left[k] * p_in_left));
                if label as usize == k + 1 {
                    assert!(
                        d.abs() < 1e-6,
                        "pixel ({x}, {y}) labelled {k}: {d:e} m from its surface"
                    );
                    labelled += 1;
                } else {
                    assert!(
                        d > -1e-6,
                        "pixel ({x}, {y}) (label {label}) is {d:e} m inside object {k}"
                    );
                }
            }
        }
    }
    labelled
}

#[test]
fn depth_and_labels_agree_with_the_analytic_shapes() {
    for (config, seeds) in [
        (scaled(SceneConfig::tabletop(), 480), 0..3),
        (scaled(SceneConfig::converging_rig(), 480), 0..2),
    ] {
        let renderer = Renderer::new(&config).unwrap();
        for seed in seeds {
            let scene = renderer.render(seed).unwrap();
            assert!(check_depth_and_labels(&scene) > 1000);
            // Objects stand upright on the table: their base centre is on the table plane and
            // their axis is its normal.
            let plane = scene.truth.table_plane_in_left;
            for object in &scene.truth.objects {
                let base = Point3::from(Vector3::from(object.pose_in_left.translation_m));
                assert!(plane.signed_distance_m(&base).abs() < 1e-12);
                assert!(
                    (Vector3::from(object.axis_in_left) - Vector3::from(plane.normal)).norm()
                        < 1e-12
                );
            }
        }
    }
}

/// One full-resolution render of the reference scene: the same invariants at 1280x720.
#[test]
fn full_resolution_tabletop_scene() {
    let config = SceneConfig::read(&scenes_dir().join("tabletop.toml")).unwrap();
    let scene = render_scene(&config, 3).unwrap();
    assert_eq!(scene.left.image.dimensions(), (1280, 720));
    assert_eq!(scene.truth.image_size_px, [1280, 720]);
    assert!(check_depth_and_labels(&scene) > 10_000);
    let counts = scene.truth.count_by_class();
    for (class, n) in counts {
        let range = match class {
            ObjectClass::Cylinder => config.objects.cylinder.count,
            ObjectClass::Cone => config.objects.cone.count,
            ObjectClass::Cube => config.objects.cube.count,
            ObjectClass::Distractor => config.objects.distractor.count,
        };
        assert!(
            (range.min as usize..=range.max as usize).contains(&n),
            "{class:?}: {n}"
        );
    }
}

/// Absolute 4-neighbour Laplacian of the grey left image at the pixels of an object whose whole
/// 5x5 neighbourhood belongs to it (away from silhouette edges), as (pixel index, |L|).
fn interior_laplacian(scene: &RenderedScene, label: u8) -> Vec<(usize, f64)> {
    let view = &scene.left;
    let (w, h) = (view.width_px() as i64, view.height_px() as i64);
    let grey = |x: i64, y: i64| {
        let p = view.image.get_pixel(x as u32, y as u32).0;
        (p[0] as f64 + p[1] as f64 + p[2] as f64) / 3.0
    };
    let mut out = Vec::new();
    for y in 2..h - 2 {
        for x in 2..w - 2 {
            let inside = (-2..=2).all(|dy| {
                (-2..=2).all(|dx| view.labels[((y + dy) * w + x + dx) as usize] == label)
            });
            if inside {
                let l = 4.0 * grey(x, y)
                    - grey(x - 1, y)
                    - grey(x + 1, y)
                    - grey(x, y - 1)
                    - grey(x, y + 1);
                out.push(((y * w + x) as usize, l.abs()));
            }
        }
    }
    out
}

/// Objects carry texture a feature detector can use. The reference is the same scene (same
/// geometry and light) rendered with flat, untextured surfaces and neither blur nor noise. Where
/// that flat render is smooth (|L| <= 3: away from face creases and shadow edges), its Laplacian
/// holds only smooth shading and 8-bit rounding: independent roundings (uniform, sd 0.29 grey
/// levels) give a Laplacian of sd sqrt(20) 0.29 = 1.3, mean |L| 1.0. Over the same pixels the
/// textured render must reach three times that.
#[test]
fn objects_have_texture_for_feature_detection() {
    let mut textured = scaled(SceneConfig::tabletop(), 960);
    textured.sensor.noise_sigma_grey = 0.0;
    textured.sensor.blur_sigma_px = 0.0;
    textured.camera.distance_m = stereograsp::sim::Range::new(0.3, 0.5);
    let mut flat = textured.clone();
    flat.textures.object_kinds = vec![TextureKind::Flat];
    flat.textures.table_kinds = vec![TableTextureKind::Flat];
    let (textured, flat) = (
        Renderer::new(&textured).unwrap(),
        Renderer::new(&flat).unwrap(),
    );
    let mut checked = 0;
    for seed in 0..3 {
        let (a, b) = (textured.render(seed).unwrap(), flat.render(seed).unwrap());
        // Textures do not move anything: same layout, same labels.
        assert_eq!(a.left.labels, b.left.labels);
        for object in &a.truth.objects {
            let label = object.id as u8 + 1;
            let smooth: Vec<(usize, f64)> = interior_laplacian(&b, label)
                .into_iter()
                .filter(|(_, l)| *l <= 3.0)
                .collect();
            if smooth.len() < 200 {
                continue;
            }
            let flat_mean = smooth.iter().map(|(_, l)| l).sum::<f64>() / smooth.len() as f64;
            let textured_l: std::collections::HashMap<usize, f64> =
                interior_laplacian(&a, label).into_iter().collect();
            let textured_mean =
                smooth.iter().map(|(i, _)| textured_l[i]).sum::<f64>() / smooth.len() as f64;
            assert!(
                textured_mean > 3.0,
                "seed {seed} object {} ({}): mean |Laplacian| {textured_mean:.2} textured vs \
                 {flat_mean:.2} flat over {} pixels",
                object.id,
                object.texture,
                smooth.len()
            );
            checked += 1;
        }
    }
    assert!(checked >= 8, "{checked}");
}

/// The schema's key names are stable: experiments read them.
#[test]
fn written_files_read_back_equal_and_keep_the_schema() {
    let scene = render_scene(&scaled(SceneConfig::converging_rig(), 320), 5).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let written = write_scene(&scene, &dir.path().join("new/folder"), &ALL_FILES).unwrap();
    let names: Vec<String> = written
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        names,
        [
            "left.png",
            "right.png",
            "rig.toml",
            "truth.json",
            "depth_left.pfm",
            "depth_right.pfm",
            "labels_left.png",
            "labels_right.png"
        ]
    );
    let out = dir.path().join("new/folder");

    let rig = rig_toml::read(&out.join("rig.toml")).unwrap();
    assert_eq!(rig.left, scene.rig.left);
    assert_eq!(rig.right, scene.rig.right);
    assert!(
        (rig.right_from_left.to_homogeneous() - scene.rig.right_from_left.to_homogeneous()).norm()
            < 1e-15
    );

    let truth = truth::read(&out.join("truth.json")).unwrap();
    assert_eq!(truth, scene.truth);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("truth.json")).unwrap()).unwrap();
    let keys = |v: &serde_json::Value| {
        let mut k: Vec<String> = v.as_object().unwrap().keys().cloned().collect();
        k.sort();
        k
    };
    assert_eq!(
        keys(&json),
        [
            "image_size_px",
            "light_direction_in_left",
            "objects",
            "rig_file",
            "scene",
            "schema_version",
            "seed",
            "table_plane_in_left",
            "table_size_m",
            "table_texture",
            "world_from_left"
        ]
    );
    assert_eq!(
        keys(&json["objects"][0]),
        [
            "axis_in_left",
            "box_left_px",
            "box_right_px",
            "class",
            "colour",
            "colour_rgb",
            "grasp_point_in_left_m",
            "height_m",
            "id",
            "pose_in_left",
            "radius_m",
            "shape",
            "size_m",
            "texture",
            "visible_fraction_left",
            "visible_fraction_right",
            "visible_pixels_left",
            "visible_pixels_right"
        ]
    );
    assert_eq!(
        keys(&json["objects"][0]["pose_in_left"]),
        ["quaternion_xyzw", "translation_m"]
    );
    assert_eq!(keys(&json["table_plane_in_left"]), ["normal", "offset_m"]);

    for (name, view) in [("left", &scene.left), ("right", &scene.right)] {
        let (w, h, depth) = read_pfm(&out.join(format!("depth_{name}.pfm"))).unwrap();
        assert_eq!((w, h), view.image.dimensions());
        assert!(depth
            .iter()
            .zip(&view.depth_m)
            .all(|(a, b)| a.to_bits() == b.to_bits()));
        let labels = image::open(out.join(format!("labels_{name}.png")))
            .unwrap()
            .into_luma8();
        assert_eq!(labels.into_raw(), view.labels);
        let rgb = image::open(out.join(format!("{name}.png")))
            .unwrap()
            .into_rgb8();
        assert_eq!(rgb, view.image);
    }
}

#[test]
fn every_shipped_scene_config_parses_and_matches_its_preset() {
    let mut seen = Vec::new();
    for entry in std::fs::read_dir(scenes_dir()).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let config = SceneConfig::read(&path).unwrap_or_else(|e| panic!("{e}"));
            config.build_rig().unwrap_or_else(|e| panic!("{e}"));
            let preset = match config.name.as_str() {
                "tabletop" => Some(SceneConfig::tabletop()),
                "converging_rig" => Some(SceneConfig::converging_rig()),
                "parallel_rig" => Some(SceneConfig::parallel_rig()),
                _ => None,
            };
            if let Some(preset) = preset {
                assert_eq!(
                    config,
                    SceneConfig {
                        source: Some(path.clone()),
                        ..preset
                    },
                    "{} differs from its preset",
                    path.display()
                );
            }
            seen.push(config.name);
        }
    }
    seen.sort();
    assert_eq!(
        seen,
        [
            "converging_rig",
            "parallel_rig",
            "steep_cones",
            "synth",
            "tabletop",
            "tabletop_visible"
        ]
    );
    let rig = SceneConfig::converging_rig().build_rig().unwrap();
    assert!((rig.convergence_deg() - 11.0).abs() < 1.0);
    assert!((rig.baseline_m() - 0.12).abs() < 2e-3);
}

#[test]
fn malformed_configs_name_the_file_and_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("broken scene.toml");
    for (text, field, value) in [
        (
            "[objects.cone]\nheight_m = [0.2, 0.1]\n",
            "objects.cone.height_m",
            "0.2",
        ),
        (
            "[camera]\ndistance_m = [0.3, 0.8]\ntilt_deg = 10\n",
            "tilt_deg",
            "",
        ),
        ("[sensor]\nsupersampling = 9\n", "sensor.supersampling", "9"),
        ("[rig]\nbaseline_m = \"wide\"\n", "baseline_m", "wide"),
        ("[lighting]\nambient = [0.1, 0.2, 0.3]\n", "ambient", "3"),
        (
            "[textures]\ncube_palette = [\"#12345\"]\n",
            "textures.cube_palette[0]",
            "#12345",
        ),
    ] {
        std::fs::write(&path, text).unwrap();
        let e = SceneConfig::read(&path).unwrap_err().to_string();
        assert!(
            e.contains("broken scene.toml") && e.contains(field) && e.contains(value),
            "{text}: {e}"
        );
    }
    let e = SceneConfig::read(&dir.path().join("missing.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("missing.toml"), "{e}");
}

fn stereograsp(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_stereograsp"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn cli_renders_a_scene_and_reports_what_it_wrote() {
    let dir = tempfile::tempdir().unwrap();
    let scene_path = dir.path().join("small.toml");
    std::fs::write(
        &scene_path,
        "name = \"small\"\n[rig]\nimage_size_px = [320, 180]\nfocal_length_px = 230.0\n",
    )
    .unwrap();
    let out = dir.path().join("out");
    let output = stereograsp(&[
        "render",
        "--scene",
        scene_path.to_str().unwrap(),
        "--seed",
        "4",
        "--out",
        out.to_str().unwrap(),
        "--depth",
        "--labels",
    ]);
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(
        stdout.contains("320x180") && stdout.contains("cylinder") && stdout.contains("rendered in"),
        "{stdout}"
    );
    for name in [
        "left.png",
        "right.png",
        "rig.toml",
        "truth.json",
        "depth_left.pfm",
        "labels_right.png",
    ] {
        assert!(out.join(name).exists(), "{name}");
        assert!(stdout.contains(name), "{stdout}");
    }
    let truth = truth::read(&out.join("truth.json")).unwrap();
    assert_eq!((truth.scene.as_str(), truth.seed), ("small", 4));

    let help = stereograsp(&["render", "--help"]);
    assert!(help.status.success());
    assert!(String::from_utf8_lossy(&help.stdout).contains("--labels"));
}

#[test]
fn cli_errors_exit_non_zero_with_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let missing = dir.path().join("nope.toml");
    let output = stereograsp(&[
        "render",
        "--scene",
        missing.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        stderr.contains("nope.toml") && !stderr.contains("panicked"),
        "{stderr}"
    );

    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "[objects]\ngrasp_height_fraction = 1.5\n").unwrap();
    let output = stereograsp(&[
        "render",
        "--scene",
        bad.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success());
    assert!(
        stderr.contains("bad.toml")
            && stderr.contains("objects.grasp_height_fraction")
            && stderr.contains("1.5"),
        "{stderr}"
    );

    // The output "folder" is a file.
    let small = dir.path().join("small.toml");
    std::fs::write(
        &small,
        "[rig]\nimage_size_px = [160, 90]\nfocal_length_px = 115.0\n",
    )
    .unwrap();
    let blocker = dir.path().join("a file");
    std::fs::write(&blocker, "x").unwrap();
    let output = stereograsp(&[
        "render",
        "--scene",
        small.to_str().unwrap(),
        "--out",
        blocker.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success());
    assert!(
        stderr.contains("a file") && !stderr.contains("panicked"),
        "{stderr}"
    );
}
