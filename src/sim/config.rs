//! Scene configuration: what a rendered scene may contain, as plain structs read from TOML.
//!
//! Every struct is `#[serde(deny_unknown_fields, default)]`: a file gives only what differs from
//! [`SceneConfig::default`] (the tabletop preset), and a typo is an error naming the key. Ranges
//! are written `[min, max]` or as one number for a fixed value; each scene draws its values
//! uniformly from them. Relative paths (`rig_file`) resolve against the config file's folder.
//! `config/scenes/README.md` documents every field with the shipped scenes.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Translation3, Vector3};
use rand::Rng;
use serde::de::{self, Deserializer, SeqAccess, Visitor};
use serde::{Deserialize, Serialize, Serializer};

use super::texture::{TableTextureKind, TextureKind};
use super::SimError;
use crate::geometry::transform::rotation_from_rpy;
use crate::geometry::{Distortion, ImageSize, PinholeCamera, StereoRig};
use crate::io::calib::rig_toml;

/// Most objects a scene may hold: label maps store `index + 1` in 8 bits, 0 being background.
pub const MAX_OBJECTS: u32 = 254;

/// A closed interval `[min, max]` of a real parameter. In TOML: `[min, max]`, or one number for a
/// fixed value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Range {
    pub min: f64,
    pub max: f64,
}

impl Range {
    pub const fn new(min: f64, max: f64) -> Self {
        Self { min, max }
    }

    /// The range holding one value.
    pub const fn fixed(value: f64) -> Self {
        Self {
            min: value,
            max: value,
        }
    }

    /// A value drawn uniformly from `[min, max]` (exactly `min` for a fixed range). The caller
    /// has validated `min <= max`.
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> f64 {
        if self.max > self.min {
            rng.gen_range(self.min..=self.max)
        } else {
            self.min
        }
    }
}

impl Serialize for Range {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        if self.min == self.max {
            serializer.serialize_f64(self.min)
        } else {
            [self.min, self.max].serialize(serializer)
        }
    }
}

impl<'de> Deserialize<'de> for Range {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct RangeVisitor;
        impl<'de> Visitor<'de> for RangeVisitor {
            type Value = Range;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a number or [min, max]")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<Range, E> {
                Ok(Range::fixed(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Range, E> {
                Ok(Range::fixed(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Range, E> {
                Ok(Range::fixed(v as f64))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Range, A::Error> {
                let mut values = Vec::new();
                while let Some(v) = seq.next_element::<f64>()? {
                    values.push(v);
                }
                match values[..] {
                    [min, max] => Ok(Range::new(min, max)),
                    _ => Err(de::Error::custom(format!(
                        "expected [min, max], found {} entries",
                        values.len()
                    ))),
                }
            }
        }
        deserializer.deserialize_any(RangeVisitor)
    }
}

/// An interval of counts `[min, max]`. In TOML: `[min, max]` or one integer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CountRange {
    pub min: u32,
    pub max: u32,
}

impl CountRange {
    pub const fn new(min: u32, max: u32) -> Self {
        Self { min, max }
    }

    /// A count drawn uniformly from `min..=max`.
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> u32 {
        if self.max > self.min {
            rng.gen_range(self.min..=self.max)
        } else {
            self.min
        }
    }
}

impl Serialize for CountRange {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        if self.min == self.max {
            serializer.serialize_u32(self.min)
        } else {
            [self.min, self.max].serialize(serializer)
        }
    }
}

impl<'de> Deserialize<'de> for CountRange {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct CountVisitor;
        impl<'de> Visitor<'de> for CountVisitor {
            type Value = CountRange;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a non-negative integer or [min, max]")
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<CountRange, E> {
                u32::try_from(v)
                    .map(|n| CountRange::new(n, n))
                    .map_err(|_| E::custom(format!("expected a count >= 0, found {v}")))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<CountRange, E> {
                u32::try_from(v)
                    .map(|n| CountRange::new(n, n))
                    .map_err(|_| E::custom(format!("count {v} is too large")))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<CountRange, A::Error> {
                let mut values = Vec::new();
                while let Some(v) = seq.next_element::<u32>()? {
                    values.push(v);
                }
                match values[..] {
                    [min, max] => Ok(CountRange::new(min, max)),
                    _ => Err(de::Error::custom(format!(
                        "expected [min, max], found {} entries",
                        values.len()
                    ))),
                }
            }
        }
        deserializer.deserialize_any(CountVisitor)
    }
}

/// Deserialises a fixed-size array strictly: serde's own arrays let `toml` drop extra entries.
fn exact<'de, D, T, const N: usize>(deserializer: D) -> Result<[T; N], D::Error>
where
    D: Deserializer<'de>,
    T: Deserialize<'de>,
{
    let values = Vec::<T>::deserialize(deserializer)?;
    let n = values.len();
    values
        .try_into()
        .map_err(|_| de::Error::custom(format!("expected {N} entries, found {n}")))
}

/// One scene family: the rig, how the camera is placed, what lies on the table, textures,
/// lighting and the sensor. [`Default`] is the tabletop preset ([`SceneConfig::tabletop`]) with
/// the ideal default rig ([`RigConfig::default`]); keys missing from a file take these values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SceneConfig {
    /// Name written to truth.json (`scene`); empty: the config file's stem.
    pub name: String,
    /// Free text.
    #[serde(skip_serializing_if = "String::is_empty")]
    pub description: String,
    /// A project rig TOML (see [`rig_toml`]) to render with, relative to the config file's
    /// folder. Give either this or `[rig]`, not both; with neither, [`RigConfig::default`].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rig_file: Option<PathBuf>,
    /// An inline rig (see [`RigConfig`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rig: Option<RigConfig>,
    pub camera: CameraConfig,
    pub table: TableConfig,
    pub objects: ObjectsConfig,
    pub textures: TextureConfig,
    pub lighting: LightingConfig,
    pub sensor: SensorConfig,
    /// The file this config was read from (for error messages and relative paths); not a key.
    #[serde(skip)]
    pub source: Option<PathBuf>,
}

impl Default for SceneConfig {
    /// The tabletop preset's scene with the default (ideal) rig and no name: what a config file
    /// that gives neither `rig_file` nor `[rig]` gets (its name is then the file's stem).
    fn default() -> Self {
        Self {
            name: String::new(),
            rig: None,
            ..Self::tabletop()
        }
    }
}

/// An inline stereo rig: the left camera is the reference; the right camera sits `baseline_m`
/// along the left camera's +x axis, turned towards the left one by `convergence_deg` (toe-in)
/// about the left camera's y axis, then disturbed by the mounting errors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RigConfig {
    /// `[width, height]` of both images, in pixels.
    #[serde(deserialize_with = "exact")]
    pub image_size_px: [u32; 2],
    /// Left focal length (fx = fy), in pixels. Give this or `horizontal_fov_deg`, not both;
    /// with neither, [`DEFAULT_FOCAL_LENGTH_PX`].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub focal_length_px: Option<f64>,
    /// Horizontal field of view of the left camera, in degrees.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub horizontal_fov_deg: Option<f64>,
    /// Left principal point minus the image centre `((W - 1) / 2, (H - 1) / 2)`, in pixels.
    #[serde(deserialize_with = "exact")]
    pub principal_point_offset_px: [f64; 2],
    /// Left distortion, OpenCV order `k1 k2 p1 p2 [k3 [k4 k5 k6]]`.
    pub distortion: Vec<f64>,
    /// Right distortion; absent: the same as the left.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub right_distortion: Option<Vec<f64>>,
    /// Distance between the optical centres before mounting errors, in metres.
    pub baseline_m: f64,
    /// Total toe-in: the angle between the two optical axes before mounting errors, in degrees.
    pub convergence_deg: f64,
    pub mounting_error: MountingError,
}

/// How the right camera differs from its nominal mounting and from the left camera's intrinsics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MountingError {
    /// Extra rotation of the right camera as roll, pitch, yaw about its own x, y, z axes
    /// (`R = Rz Ry Rx`), in degrees.
    #[serde(deserialize_with = "exact")]
    pub rotation_deg: [f64; 3],
    /// Extra offset of the right camera's centre, in the left camera frame, in millimetres.
    #[serde(deserialize_with = "exact")]
    pub translation_mm: [f64; 3],
    /// Right `[fx, fy]` minus the left focal length, in pixels.
    #[serde(deserialize_with = "exact")]
    pub right_focal_offset_px: [f64; 2],
    /// Right principal point minus the left one, in pixels.
    #[serde(deserialize_with = "exact")]
    pub right_principal_point_offset_px: [f64; 2],
}

impl Default for MountingError {
    fn default() -> Self {
        Self {
            rotation_deg: [0.0; 3],
            translation_mm: [0.0; 3],
            right_focal_offset_px: [0.0; 2],
            right_principal_point_offset_px: [0.0; 2],
        }
    }
}

/// Focal length of an inline rig that gives neither `focal_length_px` nor `horizontal_fov_deg`
/// (a 69.6 degree horizontal field of view at 1280 px).
pub const DEFAULT_FOCAL_LENGTH_PX: f64 = 920.0;

impl Default for RigConfig {
    /// An ideal parallel rig: 1280x720, 920 px, principal point at the centre, no distortion,
    /// 6 cm baseline, no toe-in, no mounting errors.
    fn default() -> Self {
        Self {
            image_size_px: [1280, 720],
            focal_length_px: None,
            horizontal_fov_deg: None,
            principal_point_offset_px: [0.0, 0.0],
            distortion: vec![0.0; 5],
            right_distortion: None,
            baseline_m: 0.06,
            convergence_deg: 0.0,
            mounting_error: MountingError::default(),
        }
    }
}

impl RigConfig {
    /// The tabletop wrist rig: 6 cm baseline, 1.5 degrees toe-in, mild distortion differing
    /// between the cameras, a few tenths of a degree and millimetre of mounting error, focal
    /// lengths and principal points a few pixels apart.
    pub fn tabletop() -> Self {
        Self {
            focal_length_px: Some(920.0),
            principal_point_offset_px: [4.5, -3.0],
            distortion: vec![-0.08, 0.03, 0.0004, -0.0003, 0.0],
            right_distortion: Some(vec![-0.075, 0.027, -0.0002, 0.0005, 0.0]),
            baseline_m: 0.06,
            convergence_deg: 1.5,
            mounting_error: MountingError {
                rotation_deg: [0.15, -0.2, 0.1],
                translation_mm: [0.4, -0.6, 0.3],
                right_focal_offset_px: [3.0, 2.2],
                right_principal_point_offset_px: [-5.0, 3.5],
            },
            ..Self::default()
        }
    }

    /// A head-mounted converging rig: 0.12 m baseline, 11 degrees total toe-in (the axes cross
    /// at about 0.62 m), 1000 px, mild distortion and mounting errors.
    pub fn converging() -> Self {
        Self {
            focal_length_px: Some(1000.0),
            principal_point_offset_px: [-6.0, 4.0],
            distortion: vec![-0.06, 0.02, 0.0003, 0.0002, 0.0],
            right_distortion: Some(vec![-0.065, 0.024, -0.0004, 0.0001, 0.0]),
            baseline_m: 0.12,
            convergence_deg: 11.0,
            mounting_error: MountingError {
                rotation_deg: [0.25, 0.3, -0.15],
                translation_mm: [-0.8, 0.5, 0.6],
                right_focal_offset_px: [-4.0, -3.0],
                right_principal_point_offset_px: [6.0, -2.5],
            },
            ..Self::default()
        }
    }
}

/// Where the left camera is put, relative to a look-at point on the table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    /// Distance from the look-at point to the left camera's centre, in metres.
    pub distance_m: Range,
    /// Angle between the optical axis and straight down (world -z), in degrees.
    pub tilt_from_vertical_deg: Range,
    /// Direction, about world z, from the look-at point to the camera, in degrees.
    pub azimuth_deg: Range,
    /// Rotation about the optical axis (0: image x axis horizontal), in degrees.
    pub roll_deg: Range,
    /// Half-extents `[x, y]` of the table region, around the table centre, holding the look-at
    /// point, in metres.
    #[serde(deserialize_with = "exact")]
    pub look_at_half_extent_m: [f64; 2],
    /// Height of the look-at point above the table, in metres.
    pub look_at_height_m: Range,
    /// Least distance from either camera's centre to any object's bounding sphere, in metres.
    pub min_clearance_m: f64,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            distance_m: Range::new(0.3, 0.8),
            tilt_from_vertical_deg: Range::new(0.0, 35.0),
            azimuth_deg: Range::new(0.0, 360.0),
            roll_deg: Range::new(-8.0, 8.0),
            look_at_half_extent_m: [0.15, 0.1],
            look_at_height_m: Range::new(0.0, 0.04),
            min_clearance_m: 0.1,
        }
    }
}

/// The table (its top is the plane z = 0 of the world, centred on the origin) and the room.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TableConfig {
    /// Table extent along world x, in metres.
    pub width_m: Range,
    /// Table extent along world y, in metres.
    pub depth_m: Range,
    /// Thickness of the table top, in metres.
    pub thickness_m: f64,
    /// Height of the floor (world z, negative), in metres.
    pub floor_z_m: f64,
    /// The room's walls stand at |x| and |y| equal to this, in metres.
    pub room_half_size_m: f64,
    /// Height of the walls' top edge (world z); above it rays see the backdrop, in metres.
    pub wall_top_z_m: f64,
    /// Least distance from an object's footprint to the table edge, in metres.
    pub edge_margin_m: f64,
}

impl Default for TableConfig {
    fn default() -> Self {
        Self {
            width_m: Range::new(1.0, 1.4),
            depth_m: Range::new(0.6, 0.9),
            thickness_m: 0.03,
            floor_z_m: -0.75,
            room_half_size_m: 2.5,
            wall_top_z_m: 1.5,
            edge_margin_m: 0.02,
        }
    }
}

/// What stands on the table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObjectsConfig {
    /// The grasp point is on the axis at this fraction of the height.
    pub grasp_height_fraction: f64,
    /// Least gap between the footprint discs of two objects, in metres.
    pub min_gap_m: f64,
    /// Objects may be cut by the image border (when false: wholly inside both images).
    pub allow_truncation: bool,
    /// Objects may hide each other (when false: their boxes in the left image do not overlap).
    pub allow_occlusion: bool,
    /// Positions tried per object before the whole layout is drawn again.
    pub max_placement_attempts: u32,
    pub cylinder: RoundClassConfig,
    pub cone: RoundClassConfig,
    pub cube: CubeClassConfig,
    pub distractor: DistractorConfig,
}

impl Default for ObjectsConfig {
    fn default() -> Self {
        Self {
            grasp_height_fraction: 0.5,
            min_gap_m: 0.01,
            allow_truncation: true,
            allow_occlusion: true,
            max_placement_attempts: 400,
            cylinder: RoundClassConfig {
                count: CountRange::new(1, 2),
                radius_m: Range::new(0.02, 0.04),
                height_m: Range::new(0.06, 0.15),
            },
            cone: RoundClassConfig {
                count: CountRange::new(1, 2),
                radius_m: Range::new(0.025, 0.045),
                height_m: Range::new(0.05, 0.12),
            },
            cube: CubeClassConfig::default(),
            distractor: DistractorConfig::default(),
        }
    }
}

/// Cylinders or cones: how many and how big.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RoundClassConfig {
    pub count: CountRange,
    /// Radius (of the base, for cones), in metres.
    pub radius_m: Range,
    pub height_m: Range,
}

impl Default for RoundClassConfig {
    fn default() -> Self {
        Self {
            count: CountRange::new(1, 2),
            radius_m: Range::new(0.02, 0.04),
            height_m: Range::new(0.06, 0.15),
        }
    }
}

/// Cubes (square base `side_m`, height `height_m`, the side again when absent).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CubeClassConfig {
    pub count: CountRange,
    pub side_m: Range,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub height_m: Option<Range>,
}

impl Default for CubeClassConfig {
    fn default() -> Self {
        Self {
            count: CountRange::new(1, 2),
            side_m: Range::new(0.03, 0.06),
            height_m: None,
        }
    }
}

/// Shapes of distractor objects.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DistractorKind {
    /// A ball of diameter `size`.
    Sphere,
    /// A capsule lying on the table: length `1.5 size`, diameter `size / 2`.
    Capsule,
    /// A flat box `size x (0.5-1) size x 8-20 mm`.
    FlatBox,
}

/// Distractors: objects of class `distractor`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DistractorConfig {
    pub count: CountRange,
    pub kinds: Vec<DistractorKind>,
    /// Characteristic size (see [`DistractorKind`]), in metres.
    pub size_m: Range,
}

impl Default for DistractorConfig {
    fn default() -> Self {
        Self {
            count: CountRange::new(1, 3),
            kinds: vec![
                DistractorKind::Sphere,
                DistractorKind::Capsule,
                DistractorKind::FlatBox,
            ],
            size_m: Range::new(0.02, 0.06),
        }
    }
}

/// Surface textures and colours.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TextureConfig {
    /// Textures drawn for objects.
    pub object_kinds: Vec<TextureKind>,
    /// Textures drawn for the table top.
    pub table_kinds: Vec<TableTextureKind>,
    /// Colours of cylinders, cones and distractors: names (see [`parse_colour`]) or `#rrggbb`.
    pub palette: Vec<String>,
    /// Colours of cubes: keep them strongly saturated (they are segmented by hue). Cube textures
    /// only darken the colour, so hue and saturation stay those of the palette entry.
    pub cube_palette: Vec<String>,
    /// Smallest texture detail, in metres (keep it at >= 2 px at the farthest distance).
    pub min_feature_m: f64,
}

impl Default for TextureConfig {
    fn default() -> Self {
        Self {
            object_kinds: vec![
                TextureKind::Noise,
                TextureKind::Stripes,
                TextureKind::Label,
                TextureKind::Checker,
                TextureKind::Speckle,
            ],
            table_kinds: vec![TableTextureKind::Wood, TableTextureKind::Speckle],
            palette: [
                "red", "green", "blue", "yellow", "orange", "purple", "cyan", "white", "black",
                "brown", "grey", "navy", "teal", "pink", "olive",
            ]
            .map(String::from)
            .to_vec(),
            cube_palette: ["red", "green", "blue", "yellow", "magenta", "cyan"]
                .map(String::from)
                .to_vec(),
            min_feature_m: 0.002,
        }
    }
}

/// Ambient light plus one distant (sun-like) light.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LightingConfig {
    /// Ambient term (fraction of the albedo seen everywhere).
    pub ambient: Range,
    /// Strength of the directional light.
    pub diffuse: Range,
    /// Elevation of the light above the horizon, in degrees.
    pub elevation_deg: Range,
    /// Azimuth of the light about world z, in degrees.
    pub azimuth_deg: Range,
    /// Cast shadows of the objects (and of the table on the floor).
    pub shadows: bool,
}

impl Default for LightingConfig {
    fn default() -> Self {
        Self {
            ambient: Range::new(0.25, 0.4),
            diffuse: Range::new(0.55, 0.8),
            elevation_deg: Range::new(35.0, 75.0),
            azimuth_deg: Range::new(0.0, 360.0),
            shadows: true,
        }
    }
}

/// The image sensor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorConfig {
    /// Standard deviation of the additive per-channel noise, in grey levels (0-255).
    pub noise_sigma_grey: f64,
    /// Gaussian optical blur, in pixels (0: none).
    pub blur_sigma_px: f64,
    /// Rays per pixel side for colour: 1 = the pixel centre; n = an n x n grid. Depth and labels
    /// always come from the pixel centre.
    pub supersampling: u32,
}

impl Default for SensorConfig {
    fn default() -> Self {
        Self {
            noise_sigma_grey: 1.5,
            blur_sigma_px: 0.6,
            supersampling: 1,
        }
    }
}

impl SceneConfig {
    /// The wrist-camera tabletop scene: 1280x720, 6 cm baseline with slight toe-in, mounting
    /// errors and mild distortion, camera 0.3-0.8 m from the objects, 3-6 targets of all three
    /// classes and 1-3 distractors.
    pub fn tabletop() -> Self {
        Self {
            name: "tabletop".to_string(),
            description:
                "Wrist stereo camera 0.3-0.8 m from 3-6 targets (cylinders, cones, cubes) \
                          and 1-3 distractors on a table"
                    .to_string(),
            rig_file: None,
            rig: Some(RigConfig::tabletop()),
            camera: CameraConfig::default(),
            table: TableConfig::default(),
            objects: ObjectsConfig::default(),
            textures: TextureConfig::default(),
            lighting: LightingConfig::default(),
            sensor: SensorConfig::default(),
            source: None,
        }
    }

    /// A head-mounted converging rig: 0.12 m baseline, 11 degrees total toe-in (axes crossing at
    /// about 0.62 m), 1280x720, camera 0.45-0.9 m from the objects.
    pub fn converging_rig() -> Self {
        let mut config = Self::tabletop();
        config.name = "converging_rig".to_string();
        config.description =
            "0.12 m baseline, 11 deg total convergence, mounting errors, mild distortion".into();
        config.rig = Some(RigConfig::converging());
        config.camera.distance_m = Range::new(0.45, 0.9);
        config.camera.tilt_from_vertical_deg = Range::new(15.0, 45.0);
        config
    }

    /// An ideal parallel rig (no toe-in, no mounting errors, no distortion, equal intrinsics)
    /// for comparisons with the closed form `z = f b / d`.
    pub fn parallel_rig() -> Self {
        let mut config = Self::tabletop();
        config.name = "parallel_rig".to_string();
        config.description = "Ideal parallel 6 cm rig, 920 px, no distortion".into();
        config.rig = Some(RigConfig {
            focal_length_px: Some(DEFAULT_FOCAL_LENGTH_PX),
            ..RigConfig::default()
        });
        config
    }

    /// Reads a scene config, naming the file (and the key) in errors, and checks it.
    pub fn read(path: &Path) -> Result<Self, SimError> {
        let text = std::fs::read_to_string(path).map_err(|cause| SimError::Io {
            path: path.to_path_buf(),
            action: "read scene config",
            cause,
        })?;
        Self::parse(&text, path)
    }

    /// Parses a scene config; `path` names it in errors and anchors relative paths.
    pub fn parse(text: &str, path: &Path) -> Result<Self, SimError> {
        let mut config: SceneConfig = toml::from_str(text).map_err(|e| SimError::Syntax {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        config.source = Some(path.to_path_buf());
        if config.name.is_empty() {
            config.name = path
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
        }
        config.validate()?;
        Ok(config)
    }

    /// The config as TOML text (what [`SceneConfig::parse`] reads back).
    pub fn to_toml(&self) -> Result<String, SimError> {
        toml::to_string(self).map_err(|e| SimError::Config {
            path: self.source_path(),
            field: "(the whole config)".to_string(),
            problem: format!("cannot be written as TOML: {e}"),
        })
    }

    /// The file the config came from, or a placeholder for in-memory configs.
    pub fn source_path(&self) -> PathBuf {
        self.source
            .clone()
            .unwrap_or_else(|| PathBuf::from("<scene config>"))
    }

    fn field_error(&self, field: &str, problem: impl std::fmt::Display) -> SimError {
        SimError::Config {
            path: self.source_path(),
            field: field.to_string(),
            problem: problem.to_string(),
        }
    }

    /// Checks every value: ranges ordered and inside their physical bounds, palettes parse, the
    /// rig builds, counts fit the label maps.
    pub fn validate(&self) -> Result<(), SimError> {
        let r = |field: &str, range: &Range, lo: f64, hi: f64| -> Result<(), SimError> {
            check_range(range, lo, hi).map_err(|p| self.field_error(field, p))
        };
        let v = |field: &str, value: f64, lo: f64, hi: f64| -> Result<(), SimError> {
            check_value(value, lo, hi).map_err(|p| self.field_error(field, p))
        };
        if self.rig_file.is_some() && self.rig.is_some() {
            return Err(self.field_error(
                "rig_file",
                "give either `rig_file` or a `[rig]` table, not both",
            ));
        }
        if let Some(rig) = &self.rig {
            rig.build_fields()
                .map_err(|(field, p)| self.field_error(&field, p))?;
        }
        let c = &self.camera;
        r("camera.distance_m", &c.distance_m, 0.05, 20.0)?;
        r(
            "camera.tilt_from_vertical_deg",
            &c.tilt_from_vertical_deg,
            0.0,
            85.0,
        )?;
        r("camera.azimuth_deg", &c.azimuth_deg, -720.0, 720.0)?;
        r("camera.roll_deg", &c.roll_deg, -180.0, 180.0)?;
        for (i, h) in c.look_at_half_extent_m.iter().enumerate() {
            v(&format!("camera.look_at_half_extent_m[{i}]"), *h, 0.0, 10.0)?;
        }
        r("camera.look_at_height_m", &c.look_at_height_m, -0.5, 2.0)?;
        v("camera.min_clearance_m", c.min_clearance_m, 0.0, 5.0)?;

        let t = &self.table;
        r("table.width_m", &t.width_m, 0.1, 10.0)?;
        r("table.depth_m", &t.depth_m, 0.1, 10.0)?;
        v("table.thickness_m", t.thickness_m, 0.001, 1.0)?;
        v(
            "table.floor_z_m",
            t.floor_z_m,
            -100.0,
            -t.thickness_m - 1e-3,
        )?;
        let half_table = 0.5 * t.width_m.max.max(t.depth_m.max);
        v(
            "table.room_half_size_m",
            t.room_half_size_m,
            half_table + 0.01,
            1000.0,
        )?;
        v("table.wall_top_z_m", t.wall_top_z_m, 0.0, 1000.0)?;
        v("table.edge_margin_m", t.edge_margin_m, 0.0, 1.0)?;

        let o = &self.objects;
        v(
            "objects.grasp_height_fraction",
            o.grasp_height_fraction,
            0.0,
            1.0,
        )?;
        v("objects.min_gap_m", o.min_gap_m, 0.0, 1.0)?;
        if o.max_placement_attempts == 0 {
            return Err(self.field_error(
                "objects.max_placement_attempts",
                "expected at least 1, found 0",
            ));
        }
        for (name, class) in [("cylinder", &o.cylinder), ("cone", &o.cone)] {
            check_count(&class.count)
                .map_err(|p| self.field_error(&format!("objects.{name}.count"), p))?;
            r(
                &format!("objects.{name}.radius_m"),
                &class.radius_m,
                1e-3,
                2.0,
            )?;
            r(
                &format!("objects.{name}.height_m"),
                &class.height_m,
                1e-3,
                5.0,
            )?;
        }
        check_count(&o.cube.count).map_err(|p| self.field_error("objects.cube.count", p))?;
        r("objects.cube.side_m", &o.cube.side_m, 1e-3, 2.0)?;
        if let Some(h) = &o.cube.height_m {
            r("objects.cube.height_m", h, 1e-3, 5.0)?;
        }
        check_count(&o.distractor.count)
            .map_err(|p| self.field_error("objects.distractor.count", p))?;
        r("objects.distractor.size_m", &o.distractor.size_m, 1e-3, 2.0)?;
        if o.distractor.count.max > 0 && o.distractor.kinds.is_empty() {
            return Err(self.field_error(
                "objects.distractor.kinds",
                "expected at least one of \"sphere\", \"capsule\", \"flat_box\", found []",
            ));
        }
        let total =
            o.cylinder.count.max + o.cone.count.max + o.cube.count.max + o.distractor.count.max;
        if total > MAX_OBJECTS {
            return Err(self.field_error(
                "objects",
                format!(
                    "at most {MAX_OBJECTS} objects fit the 8-bit label maps, counts allow {total}"
                ),
            ));
        }

        let x = &self.textures;
        if x.object_kinds.is_empty() {
            return Err(self.field_error(
                "textures.object_kinds",
                "expected at least one kind, found []",
            ));
        }
        if x.table_kinds.is_empty() {
            return Err(self.field_error(
                "textures.table_kinds",
                "expected at least one kind, found []",
            ));
        }
        for (field, palette) in [
            ("textures.palette", &x.palette),
            ("textures.cube_palette", &x.cube_palette),
        ] {
            if palette.is_empty() {
                return Err(self.field_error(field, "expected at least one colour, found []"));
            }
            for (i, name) in palette.iter().enumerate() {
                parse_colour(name).map_err(|p| self.field_error(&format!("{field}[{i}]"), p))?;
            }
        }
        v("textures.min_feature_m", x.min_feature_m, 1e-4, 0.05)?;

        let l = &self.lighting;
        r("lighting.ambient", &l.ambient, 0.0, 1.0)?;
        r("lighting.diffuse", &l.diffuse, 0.0, 2.0)?;
        r("lighting.elevation_deg", &l.elevation_deg, 1.0, 90.0)?;
        r("lighting.azimuth_deg", &l.azimuth_deg, -720.0, 720.0)?;

        let s = &self.sensor;
        v("sensor.noise_sigma_grey", s.noise_sigma_grey, 0.0, 64.0)?;
        v("sensor.blur_sigma_px", s.blur_sigma_px, 0.0, 20.0)?;
        if !(1..=4).contains(&s.supersampling) {
            return Err(self.field_error(
                "sensor.supersampling",
                format!("expected 1 to 4, found {}", s.supersampling),
            ));
        }
        Ok(())
    }

    /// The rig to render with: the rig file (relative to the config's folder) or the inline rig.
    pub fn build_rig(&self) -> Result<StereoRig, SimError> {
        match (&self.rig_file, &self.rig) {
            (Some(_), Some(_)) => Err(self.field_error(
                "rig_file",
                "give either `rig_file` or a `[rig]` table, not both",
            )),
            (Some(file), None) => {
                let path = self.resolve(file);
                rig_toml::read(&path).map_err(|e| self.field_error("rig_file", e))
            }
            (None, rig) => rig
                .clone()
                .unwrap_or_default()
                .build_fields()
                .map_err(|(field, p)| self.field_error(&field, p)),
        }
    }

    /// A path from the config, resolved against the config file's folder.
    pub fn resolve(&self, path: &Path) -> PathBuf {
        match self.source.as_deref().and_then(Path::parent) {
            Some(dir) if path.is_relative() => dir.join(path),
            _ => path.to_path_buf(),
        }
    }
}

impl RigConfig {
    /// The rig this describes; errors name the `rig.*` field.
    ///
    /// Construction:
    /// `left_from_right = T(b, 0, 0) T(mounting translation) Ry(-convergence) R(mounting rpy)`,
    /// so for zero errors the right camera is at `+b` along the left x axis and turned by the
    /// convergence angle towards the left camera (toe-in).
    pub fn build(&self) -> Result<StereoRig, SimError> {
        self.build_fields()
            .map_err(|(field, problem)| SimError::Config {
                path: PathBuf::from("<rig config>"),
                field,
                problem,
            })
    }

    /// [`RigConfig::build`] with the error as `(field, problem)`, for the caller to name its
    /// file.
    pub(crate) fn build_fields(&self) -> Result<StereoRig, (String, String)> {
        let field = |f: &str, p: String| (format!("rig.{f}"), p);
        let [w, h] = self.image_size_px;
        if w == 0 || h == 0 || w > 16384 || h > 16384 {
            return Err(field(
                "image_size_px",
                format!("expected [width, height] of 1 to 16384 px each, found [{w}, {h}]"),
            ));
        }
        let size = ImageSize::new(w, h);
        let f = match (self.focal_length_px, self.horizontal_fov_deg) {
            (Some(_), Some(_)) => {
                return Err(field(
                    "focal_length_px",
                    "give either `focal_length_px` or `horizontal_fov_deg`, not both".into(),
                ))
            }
            (Some(f), None) => {
                check_value(f, 1.0, 1e6).map_err(|p| field("focal_length_px", p))?;
                f
            }
            (None, Some(fov)) => {
                check_value(fov, 1.0, 170.0).map_err(|p| field("horizontal_fov_deg", p))?;
                0.5 * w as f64 / (0.5 * fov.to_radians()).tan()
            }
            (None, None) => DEFAULT_FOCAL_LENGTH_PX,
        };
        let finite = |name: &str, values: &[f64]| -> Result<(), (String, String)> {
            match values.iter().find(|v| !v.is_finite()) {
                Some(bad) => Err(field(name, format!("expected finite numbers, found {bad}"))),
                None => Ok(()),
            }
        };
        finite("principal_point_offset_px", &self.principal_point_offset_px)?;
        let m = &self.mounting_error;
        finite("mounting_error.rotation_deg", &m.rotation_deg)?;
        finite("mounting_error.translation_mm", &m.translation_mm)?;
        finite(
            "mounting_error.right_focal_offset_px",
            &m.right_focal_offset_px,
        )?;
        finite(
            "mounting_error.right_principal_point_offset_px",
            &m.right_principal_point_offset_px,
        )?;
        check_value(self.baseline_m, 1e-3, 10.0).map_err(|p| field("baseline_m", p))?;
        check_value(self.convergence_deg, -30.0, 30.0).map_err(|p| field("convergence_deg", p))?;
        let left_distortion = Distortion::from_opencv(&self.distortion)
            .map_err(|e| field("distortion", format!("{e}, found {:?}", self.distortion)))?;
        let right_distortion = match &self.right_distortion {
            Some(d) => Distortion::from_opencv(d)
                .map_err(|e| field("right_distortion", format!("{e}, found {d:?}")))?,
            None => left_distortion,
        };
        let cx = 0.5 * (w as f64 - 1.0) + self.principal_point_offset_px[0];
        let cy = 0.5 * (h as f64 - 1.0) + self.principal_point_offset_px[1];
        let left = PinholeCamera::new(f, f, cx, cy, left_distortion, size)
            .map_err(|e| field("focal_length_px", e.to_string()))?;
        let right = PinholeCamera::new(
            f + m.right_focal_offset_px[0],
            f + m.right_focal_offset_px[1],
            cx + m.right_principal_point_offset_px[0],
            cy + m.right_principal_point_offset_px[1],
            right_distortion,
            size,
        )
        .map_err(|e| field("mounting_error.right_focal_offset_px", e.to_string()))?;
        let [roll, pitch, yaw] = m.rotation_deg.map(f64::to_radians);
        let offset_m = Vector3::from(m.translation_mm) * 1e-3;
        let left_from_right = Isometry3::from_parts(
            Translation3::from(Vector3::new(self.baseline_m, 0.0, 0.0) + offset_m),
            rotation_from_rpy(0.0, -self.convergence_deg.to_radians(), 0.0)
                * rotation_from_rpy(roll, pitch, yaw),
        );
        StereoRig::new(left, right, left_from_right.inverse())
            .map_err(|e| field("baseline_m", e.to_string()))
    }
}

fn check_value(value: f64, lo: f64, hi: f64) -> Result<(), String> {
    if !(value >= lo && value <= hi) {
        return Err(format!("expected a value in [{lo}, {hi}], found {value}"));
    }
    Ok(())
}

fn check_range(range: &Range, lo: f64, hi: f64) -> Result<(), String> {
    if !(range.min.is_finite() && range.max.is_finite()) {
        return Err(format!(
            "expected finite [min, max], found [{}, {}]",
            range.min, range.max
        ));
    }
    if range.min > range.max {
        return Err(format!(
            "expected min <= max, found [{}, {}]",
            range.min, range.max
        ));
    }
    if range.min < lo || range.max > hi {
        return Err(format!(
            "expected values in [{lo}, {hi}], found [{}, {}]",
            range.min, range.max
        ));
    }
    Ok(())
}

fn check_count(count: &CountRange) -> Result<(), String> {
    if count.min > count.max {
        return Err(format!(
            "expected min <= max, found [{}, {}]",
            count.min, count.max
        ));
    }
    Ok(())
}

/// Named colours, linear-ish sRGB in [0, 1].
const NAMED_COLOURS: &[(&str, [f32; 3])] = &[
    ("red", [0.85, 0.08, 0.07]),
    ("green", [0.10, 0.70, 0.15]),
    ("blue", [0.08, 0.22, 0.85]),
    ("yellow", [0.95, 0.85, 0.06]),
    ("orange", [0.97, 0.50, 0.05]),
    ("purple", [0.50, 0.15, 0.70]),
    ("magenta", [0.88, 0.08, 0.72]),
    ("cyan", [0.05, 0.78, 0.85]),
    ("white", [0.93, 0.93, 0.91]),
    ("black", [0.08, 0.08, 0.09]),
    ("brown", [0.45, 0.27, 0.13]),
    ("grey", [0.50, 0.50, 0.52]),
    ("navy", [0.07, 0.10, 0.40]),
    ("teal", [0.05, 0.48, 0.45]),
    ("pink", [0.95, 0.55, 0.70]),
    ("olive", [0.50, 0.52, 0.12]),
];

/// A colour from a name (`red green blue yellow orange purple magenta cyan white black brown
/// grey navy teal pink olive`) or `#rrggbb`, as RGB in [0, 1].
pub fn parse_colour(text: &str) -> Result<[f32; 3], String> {
    if let Some(hex) = text.strip_prefix('#') {
        if hex.len() == 6 && hex.is_ascii() {
            let channel = |i: usize| {
                hex.get(i..i + 2)
                    .and_then(|s| u8::from_str_radix(s, 16).ok())
                    .map(|v| v as f32 / 255.0)
            };
            if let (Some(r), Some(g), Some(b)) = (channel(0), channel(2), channel(4)) {
                return Ok([r, g, b]);
            }
        }
        return Err(format!("expected a colour #rrggbb, found \"{text}\""));
    }
    NAMED_COLOURS
        .iter()
        .find(|(name, _)| *name == text)
        .map(|(_, rgb)| *rgb)
        .ok_or_else(|| {
            let names: Vec<&str> = NAMED_COLOURS.iter().map(|(n, _)| *n).collect();
            format!(
                "unknown colour \"{text}\": expected #rrggbb or one of {}",
                names.join(", ")
            )
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_validate_and_round_trip_through_toml() {
        for preset in [
            SceneConfig::tabletop(),
            SceneConfig::converging_rig(),
            SceneConfig::parallel_rig(),
        ] {
            preset.validate().unwrap();
            let text = preset.to_toml().unwrap();
            let back = SceneConfig::parse(&text, Path::new("preset.toml")).unwrap();
            assert_eq!(
                back,
                SceneConfig {
                    source: Some(PathBuf::from("preset.toml")),
                    ..preset
                }
            );
        }
    }

    #[test]
    fn rig_matches_its_description() {
        let rig = SceneConfig::converging_rig().build_rig().unwrap();
        // Mounting rotation of a few tenths of a degree changes the angle by less than that.
        assert!(
            (rig.convergence_deg() - 11.0).abs() < 0.5,
            "{}",
            rig.convergence_deg()
        );
        assert!(rig.axes_converge());
        assert!((rig.baseline_m() - 0.12).abs() < 2e-3);
        let parallel = SceneConfig::parallel_rig().build_rig().unwrap();
        assert!(parallel.convergence_deg().abs() < 1e-9);
        assert!((parallel.baseline_m() - 0.06).abs() < 1e-15);
        assert_eq!(parallel.left, parallel.right);
        // Right camera at +x of the left: T = (-b, 0, 0).
        assert!((parallel.right_from_left.translation.vector + Vector3::x() * 0.06).norm() < 1e-15);
        let fov = RigConfig {
            horizontal_fov_deg: Some(90.0),
            ..RigConfig::default()
        }
        .build()
        .unwrap();
        assert!((fov.left.fx_px - 640.0).abs() < 1e-9);
    }

    #[test]
    fn ranges_read_as_number_or_pair_and_refuse_other_lengths() {
        #[derive(Deserialize)]
        struct T {
            r: Range,
            c: CountRange,
        }
        let t: T = toml::from_str("r = 0.5\nc = 3").unwrap();
        assert_eq!((t.r, t.c), (Range::fixed(0.5), CountRange::new(3, 3)));
        let t: T = toml::from_str("r = [0.1, 0.2]\nc = [1, 4]").unwrap();
        assert_eq!((t.r, t.c), (Range::new(0.1, 0.2), CountRange::new(1, 4)));
        let e = toml::from_str::<T>("r = [0.1, 0.2, 0.3]\nc = 1")
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("found 3 entries"), "{e}");
        assert!(toml::from_str::<T>("r = 1\nc = -1").is_err());
    }

    #[test]
    fn errors_name_file_field_and_value() {
        let path = Path::new("scenes/bad.toml");
        let e = SceneConfig::parse("[objects.cylinder]\nradius_m = [0.05, 0.01]\n", path)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("scenes/bad.toml")
                && e.contains("objects.cylinder.radius_m")
                && e.contains("0.05")
                && e.contains("min <= max"),
            "{e}"
        );
        let e = SceneConfig::parse("[camera]\ndistanse_m = 0.5\n", path)
            .unwrap_err()
            .to_string();
        assert!(e.contains("bad.toml") && e.contains("distanse_m"), "{e}");
        let e = SceneConfig::parse("[rig]\nbaseline_m = -0.1\n", path)
            .unwrap_err()
            .to_string();
        assert!(e.contains("rig.baseline_m") && e.contains("-0.1"), "{e}");
        let e = SceneConfig::parse("[textures]\npalette = [\"chartreuse\"]\n", path)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("textures.palette[0]") && e.contains("chartreuse"),
            "{e}"
        );
        let e = SceneConfig::parse("rig_file = \"r.toml\"\n[rig]\nbaseline_m = 0.1\n", path)
            .unwrap_err()
            .to_string();
        assert!(e.contains("rig_file"), "{e}");
        let e = SceneConfig::parse("[rig]\nimage_size_px = [640, 480, 3]\n", path)
            .unwrap_err()
            .to_string();
        assert!(e.contains("image_size_px") && e.contains("found 3"), "{e}");
        let e = SceneConfig::parse(
            "[rig]\nfocal_length_px = 900\nhorizontal_fov_deg = 60\n",
            path,
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("rig.focal_length_px") && e.contains("not both"),
            "{e}"
        );
    }

    #[test]
    fn rig_file_resolves_against_the_config_folder() {
        let dir = tempfile::tempdir().unwrap();
        let rig = SceneConfig::converging_rig().build_rig().unwrap();
        rig_toml::write(&rig, &dir.path().join("calib/rig.toml"), None).unwrap();
        let scene_path = dir.path().join("scene.toml");
        std::fs::write(&scene_path, "rig_file = \"calib/rig.toml\"\n").unwrap();
        let config = SceneConfig::read(&scene_path).unwrap();
        assert_eq!(config.name, "scene");
        let back = config.build_rig().unwrap();
        assert_eq!(back.left, rig.left);
        std::fs::write(&scene_path, "rig_file = \"missing.toml\"\n").unwrap();
        let e = SceneConfig::read(&scene_path)
            .unwrap()
            .build_rig()
            .unwrap_err()
            .to_string();
        assert!(e.contains("missing.toml"), "{e}");
    }

    #[test]
    fn colours_parse() {
        assert_eq!(parse_colour("#ff0080").unwrap(), [1.0, 0.0, 128.0 / 255.0]);
        assert!(parse_colour("#ff008").is_err());
        assert!(parse_colour("#gg0000").is_err());
        assert!(parse_colour("red").is_ok());
    }
}
