//! `truth.json`: the exact ground truth of a rendered stereo scene (see `sim`).
//!
//! The schema is stable: experiments and tools read it. Adding a key is allowed (readers ignore
//! keys they do not know); renaming or changing the meaning of one needs a new
//! [`SCHEMA_VERSION`]. All frames and conventions are the project's (`ARCHITECTURE.md`): the left
//! camera's optical frame is x right, y down, z forward; pixels have the centre of the top-left
//! pixel at (0, 0); quaternions are `[x, y, z, w]`.
//!
//! ```text
//! {
//!   "schema_version": 1,
//!   "scene": "tabletop",            // the scene config's name
//!   "seed": 7,                      // render_scene(config, seed) reproduces the files exactly
//!   "image_size_px": [1280, 720],
//!   "rig_file": "rig.toml",         // the rig, beside this file (project rig TOML)
//!   "world_from_left": { "translation_m": [x, y, z], "quaternion_xyzw": [x, y, z, w] },
//!                                   // world: z up, table top is z = 0, centred on the origin
//!   "table_plane_in_left": { "normal": [nx, ny, nz], "offset_m": d },
//!                                   // n . p = d for points p (left frame) on the table top,
//!                                   // n the unit normal pointing up, out of the table
//!   "table_size_m": [x, y], "table_texture": "wood",
//!   "light_direction_in_left": [x, y, z],   // unit vector towards the light
//!   "objects": [ {
//!     "id": 0,                      // index; label maps hold id + 1 (0 = background)
//!     "class": "cylinder",          // "cylinder" | "cone" | "cube" | "distractor"
//!     "shape": "cylinder",          // "cylinder" | "cone" | "box" | "sphere" | "capsule"
//!     "grasp_point_in_left_m": [x, y, z],   // on the axis at grasp_height_fraction * height
//!     "pose_in_left": { "translation_m": [..], "quaternion_xyzw": [..] },
//!                                   // left_from_object: object frame origin = centre of the
//!                                   // base on the table, z = axis (up), x = a face normal (boxes)
//!                                   // or the long axis (capsules)
//!     "size_m": [x, y, z],          // extents in the object frame: cylinder [2r, 2r, h],
//!                                   // cone [2r_base, 2r_base, h], cube [a, a, h]
//!     "radius_m": r,                // round shapes (base radius for cones); null for boxes
//!     "height_m": h,
//!     "axis_in_left": [x, y, z],    // the object's z axis in the left frame
//!     "box_left_px": [x_min, y_min, x_max, y_max],  // visible pixels, pixel-edge coordinates:
//!     "box_right_px": [..],         // pixels i..j span [i - 0.5, j + 0.5]; null when not visible
//!     "visible_fraction_left": f,   // visible pixels / pixels of the unoccluded silhouette,
//!     "visible_fraction_right": f,  // counting the part cut by the image border
//!     "visible_pixels_left": n, "visible_pixels_right": n,
//!     "colour": "red", "colour_rgb": [r, g, b],    // palette entry of the main colour
//!     "texture": "label"
//!   } ]
//! }
//! ```

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3, Unit, Vector3};
use serde::{Deserialize, Serialize};

use crate::geometry::transform::{
    isometry_from_translation_quaternion, quaternion_xyzw, TransformError,
};

/// The schema version this code writes and reads.
pub const SCHEMA_VERSION: u32 = 1;

/// Why a truth file could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum TruthError {
    #[error("{}: cannot {action}: {cause}", path.display())]
    Io {
        path: PathBuf,
        action: &'static str,
        /// Not a `source()`: the message already carries it (printed once either way).
        cause: std::io::Error,
    },
    #[error("{}: not a valid truth.json: {message}", path.display())]
    Syntax { path: PathBuf, message: String },
    #[error("{}: field `schema_version`: this build reads version {SCHEMA_VERSION}, found {found}", path.display())]
    Version { path: PathBuf, found: u32 },
    #[error("{}: field `{field}`: {cause}", path.display())]
    Transform {
        path: PathBuf,
        field: String,
        cause: TransformError,
    },
}

/// The class of an object, as a detector would label it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObjectClass {
    Cylinder,
    Cone,
    Cube,
    Distractor,
}

impl ObjectClass {
    pub const ALL: [ObjectClass; 4] = [Self::Cylinder, Self::Cone, Self::Cube, Self::Distractor];

    pub fn name(&self) -> &'static str {
        match self {
            Self::Cylinder => "cylinder",
            Self::Cone => "cone",
            Self::Cube => "cube",
            Self::Distractor => "distractor",
        }
    }
}

/// The geometric shape of an object.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Shape {
    Cylinder,
    Cone,
    Box,
    Sphere,
    Capsule,
}

impl Shape {
    /// The name in `truth.json` (`cylinder`, `cone`, `box`, `sphere`, `capsule`).
    pub fn name(&self) -> &'static str {
        match self {
            Self::Cylinder => "cylinder",
            Self::Cone => "cone",
            Self::Box => "box",
            Self::Sphere => "sphere",
            Self::Capsule => "capsule",
        }
    }
}

/// A rigid transform `to_from_from` as written in the file.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub translation_m: [f64; 3],
    pub quaternion_xyzw: [f64; 4],
}

impl Pose {
    pub fn from_isometry(iso: &Isometry3<f64>) -> Self {
        let t = iso.translation.vector;
        Self {
            translation_m: [t.x, t.y, t.z],
            quaternion_xyzw: quaternion_xyzw(&iso.rotation),
        }
    }

    /// The transform; refuses a zero or non-finite quaternion or translation.
    pub fn to_isometry(&self) -> Result<Isometry3<f64>, TransformError> {
        isometry_from_translation_quaternion(self.translation_m, self.quaternion_xyzw)
    }
}

/// A plane `normal . p = offset_m`, `normal` a unit vector.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Plane {
    pub normal: [f64; 3],
    pub offset_m: f64,
}

impl Plane {
    /// Signed distance of a point from the plane, positive on the normal's side.
    pub fn signed_distance_m(&self, p: &Point3<f64>) -> f64 {
        Vector3::from(self.normal).dot(&p.coords) - self.offset_m
    }

    /// The plane through `point` with unit `normal`.
    pub fn from_point_normal(point: &Point3<f64>, normal: &Unit<Vector3<f64>>) -> Self {
        Self {
            normal: [normal.x, normal.y, normal.z],
            offset_m: normal.dot(&point.coords),
        }
    }
}

/// The ground truth of one scene (see the module doc for every key).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    pub schema_version: u32,
    pub scene: String,
    pub seed: u64,
    pub image_size_px: [u32; 2],
    pub rig_file: String,
    pub world_from_left: Pose,
    pub table_plane_in_left: Plane,
    pub table_size_m: [f64; 2],
    pub table_texture: String,
    pub light_direction_in_left: [f64; 3],
    pub objects: Vec<TruthObject>,
}

/// One object of a scene (see the module doc).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TruthObject {
    pub id: u32,
    pub class: ObjectClass,
    pub shape: Shape,
    pub grasp_point_in_left_m: [f64; 3],
    /// `left_from_object`.
    pub pose_in_left: Pose,
    pub size_m: [f64; 3],
    pub radius_m: Option<f64>,
    pub height_m: f64,
    pub axis_in_left: [f64; 3],
    /// `[x_min, y_min, x_max, y_max]` of the visible pixels, pixel-edge coordinates.
    pub box_left_px: Option<[f64; 4]>,
    pub box_right_px: Option<[f64; 4]>,
    pub visible_fraction_left: f64,
    pub visible_fraction_right: f64,
    pub visible_pixels_left: u64,
    pub visible_pixels_right: u64,
    pub colour: String,
    pub colour_rgb: [u8; 3],
    pub texture: String,
}

impl Truth {
    /// How many objects of each class, in [`ObjectClass::ALL`] order.
    pub fn count_by_class(&self) -> [(ObjectClass, usize); 4] {
        ObjectClass::ALL.map(|c| (c, self.objects.iter().filter(|o| o.class == c).count()))
    }
}

/// Parses a truth file; `path` is only used in error messages.
pub fn parse(text: &str, path: &Path) -> Result<Truth, TruthError> {
    #[derive(Deserialize)]
    struct Version {
        schema_version: u32,
    }
    let version: Version = serde_json::from_str(text).map_err(|e| TruthError::Syntax {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    if version.schema_version != SCHEMA_VERSION {
        return Err(TruthError::Version {
            path: path.to_path_buf(),
            found: version.schema_version,
        });
    }
    let truth: Truth = serde_json::from_str(text).map_err(|e| TruthError::Syntax {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    truth
        .world_from_left
        .to_isometry()
        .map_err(|cause| TruthError::Transform {
            path: path.to_path_buf(),
            field: "world_from_left".into(),
            cause,
        })?;
    for (i, o) in truth.objects.iter().enumerate() {
        o.pose_in_left
            .to_isometry()
            .map_err(|cause| TruthError::Transform {
                path: path.to_path_buf(),
                field: format!("objects[{i}].pose_in_left"),
                cause,
            })?;
    }
    Ok(truth)
}

/// Reads a truth file.
pub fn read(path: &Path) -> Result<Truth, TruthError> {
    let text = std::fs::read_to_string(path).map_err(|cause| TruthError::Io {
        path: path.to_path_buf(),
        action: "read",
        cause,
    })?;
    parse(&text, path)
}

/// The truth as pretty-printed JSON.
pub fn to_string(truth: &Truth) -> String {
    // Serialising these plain structs cannot fail (no maps with non-string keys); keep a
    // defined answer anyway.
    serde_json::to_string_pretty(truth).unwrap_or_else(|e| format!("{{\"error\": \"{e}\"}}")) + "\n"
}

/// Writes a truth file (its folder must exist).
pub fn write(truth: &Truth, path: &Path) -> Result<(), TruthError> {
    std::fs::write(path, to_string(truth)).map_err(|cause| TruthError::Io {
        path: path.to_path_buf(),
        action: "write",
        cause,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    #[test]
    fn shape_names_are_the_file_names() {
        for shape in [
            Shape::Cylinder,
            Shape::Cone,
            Shape::Box,
            Shape::Sphere,
            Shape::Capsule,
        ] {
            assert_eq!(serde_json::to_value(shape).unwrap(), shape.name());
        }
    }

    fn truth() -> Truth {
        let pose = Isometry3::from_parts(
            Translation3::new(0.01, -0.2, 0.5),
            UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1),
        );
        Truth {
            schema_version: SCHEMA_VERSION,
            scene: "tabletop".into(),
            seed: u64::MAX,
            image_size_px: [1280, 720],
            rig_file: "rig.toml".into(),
            world_from_left: Pose::from_isometry(&pose),
            table_plane_in_left: Plane {
                normal: [0.0, -0.6, -0.8],
                offset_m: -0.4,
            },
            table_size_m: [1.2, 0.8],
            table_texture: "wood".into(),
            light_direction_in_left: [0.0, 0.0, -1.0],
            objects: vec![TruthObject {
                id: 0,
                class: ObjectClass::Cube,
                shape: Shape::Box,
                grasp_point_in_left_m: [0.0, 0.1, 0.45],
                pose_in_left: Pose::from_isometry(&pose.inverse()),
                size_m: [0.04, 0.04, 0.04],
                radius_m: None,
                height_m: 0.04,
                axis_in_left: [0.0, -0.6, -0.8],
                box_left_px: Some([10.5, 20.5, 99.5, 120.5]),
                box_right_px: None,
                visible_fraction_left: 0.75,
                visible_fraction_right: 0.0,
                visible_pixels_left: 4000,
                visible_pixels_right: 0,
                colour: "red".into(),
                colour_rgb: [217, 20, 18],
                texture: "checker".into(),
            }],
        }
    }

    #[test]
    fn round_trip_is_exact() {
        let t = truth();
        let text = to_string(&t);
        assert!(text.contains("\"box_right_px\": null"));
        assert!(text.contains("\"class\": \"cube\""));
        assert_eq!(parse(&text, Path::new("truth.json")).unwrap(), t);
    }

    #[test]
    fn errors_name_the_file_and_field() {
        let text = to_string(&truth()).replace("\"schema_version\": 1", "\"schema_version\": 2");
        let e = parse(&text, Path::new("out/truth.json"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("out/truth.json") && e.contains("schema_version") && e.contains('2'),
            "{e}"
        );
        let mut t = truth();
        t.objects[0].pose_in_left.quaternion_xyzw = [0.0; 4];
        let e = parse(&to_string(&t), Path::new("t.json"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("objects[0].pose_in_left"), "{e}");
        let e = parse("{\"schema_version\": 1}", Path::new("t.json"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("t.json") && e.contains("missing field"), "{e}");
    }

    #[test]
    fn plane_distance() {
        let n = Unit::new_normalize(Vector3::new(0.0, 0.0, 2.0));
        let plane = Plane::from_point_normal(&Point3::new(1.0, 2.0, 0.5), &n);
        assert!((plane.signed_distance_m(&Point3::new(-3.0, 4.0, 0.75)) - 0.25).abs() < 1e-15);
    }
}
