//! Procedural textures, evaluated in surface coordinates so that both cameras see the same
//! pattern on the same material point (what stereo matching depends on).
//!
//! Every texture is a pure function of the surface point and a per-surface seed: multi-octave
//! value noise, stripes, printed labels (coloured bands, rows of text-like blocks, a barcode, a
//! logo), checkers and speckle on objects; wood grain with planks or granite speckle on the table;
//! tiles on the floor and plaster on the walls. Details are never smaller than the configured
//! `min_feature_m` (2 mm by default, about 2.3 px at 0.8 m with a 920 px focal length), so they
//! are not aliased away.

use nalgebra::{Point3, Vector3};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Textures of objects.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TextureKind {
    /// One colour, no pattern (for ablations: what features find without texture).
    Flat,
    /// Two-colour blobs of multi-octave value noise.
    Noise,
    /// Stripes at a random angle, two colours, each stripe with its own shade.
    Stripes,
    /// A printed label: coloured bands, rows of text-like blocks, a barcode and a logo.
    Label,
    /// A checkerboard with per-cell shades.
    Checker,
    /// Dots of the second colour and of ink on the first.
    Speckle,
}

impl TextureKind {
    /// The name used in configs and truth.json.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Flat => "flat",
            Self::Noise => "noise",
            Self::Stripes => "stripes",
            Self::Label => "label",
            Self::Checker => "checker",
            Self::Speckle => "speckle",
        }
    }
}

/// Textures of the table top.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TableTextureKind {
    /// One colour (for ablations).
    Flat,
    /// Planks with wavy grain lines, low saturation.
    Wood,
    /// Grey granite-like speckle.
    Speckle,
}

impl TableTextureKind {
    pub fn name(&self) -> &'static str {
        match self {
            Self::Flat => "flat",
            Self::Wood => "wood",
            Self::Speckle => "speckle",
        }
    }
}

/// Which part of a surface a point lies on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Face {
    /// The curved side of a cylinder or cone, or the surface of a sphere or capsule.
    Side,
    /// The top cap of a cylinder or the top face of a box.
    Top,
    /// The bottom cap or face.
    Bottom,
    /// A vertical face of a box (`0..4`: +x, -x, +y, -y).
    BoxSide(u8),
}

/// A point of a surface, for texturing: `(u_m, v_m)` are surface coordinates in metres (arc
/// length around the axis and height on round sides; face coordinates on flat faces) and
/// `p_in_object` the point in the object frame (for solid textures).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfacePoint {
    pub face: Face,
    pub u_m: f64,
    pub v_m: f64,
    pub p_in_object: Point3<f64>,
}

pub type Rgb = [f32; 3];

/// Printing ink: near black.
const INK: Rgb = [0.06, 0.06, 0.07];
/// Label paper: near white.
const PAPER: Rgb = [0.92, 0.91, 0.88];

/// The layout of a printed label on a round side, in surface coordinates (metres).
#[derive(Debug, Clone, Copy, PartialEq)]
struct LabelLayout {
    v0_m: f64,
    v1_m: f64,
    band_m: f64,
    barcode_u0_m: f64,
    barcode_width_m: f64,
    barcode_v0_m: f64,
    barcode_v1_m: f64,
    module_m: f64,
    logo_u_m: f64,
    logo_v_m: f64,
    logo_radius_m: f64,
    row_pitch_m: f64,
    glyph_height_m: f64,
    char_pitch_m: f64,
}

/// The texture of one object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjectTexture {
    pub kind: TextureKind,
    /// Main colour, RGB in [0, 1].
    pub primary: Rgb,
    /// Second colour.
    pub secondary: Rgb,
    /// Only darken `primary` (hue and saturation stay those of `primary`): used for cubes,
    /// which are segmented by colour.
    pub monochrome: bool,
    seed: u32,
    /// Main feature size: noise cell, stripe period, checker cell, speckle cell.
    scale_m: f64,
    min_feature_m: f64,
    angle_rad: f64,
    label: LabelLayout,
}

/// The size of the surface a texture is laid out on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TextureFrame {
    /// Height of the labelled side, in metres.
    pub height_m: f64,
    /// Length of the side around the object (perimeter), in metres.
    pub perimeter_m: f64,
}

impl ObjectTexture {
    /// Draws the parameters of a texture of `kind` for an object.
    pub fn random<R: Rng + ?Sized>(
        kind: TextureKind,
        colours: (Rgb, Rgb),
        monochrome: bool,
        frame: TextureFrame,
        min_feature_m: f64,
        rng: &mut R,
    ) -> Self {
        let f = min_feature_m;
        let h = frame.height_m.max(4.0 * f);
        let p = frame.perimeter_m.max(4.0 * f);
        let scale_m = match kind {
            TextureKind::Flat => 1.0,
            TextureKind::Noise => rng.gen_range(6.0..12.0) * f,
            TextureKind::Stripes => rng.gen_range(3.0..7.0) * f,
            TextureKind::Label => rng.gen_range(5.0..10.0) * f,
            TextureKind::Checker => rng.gen_range(3.0..6.0) * f,
            TextureKind::Speckle => rng.gen_range(3.0..4.5) * f,
        };
        // The label covers the middle of the side; its parts scale with the feature size.
        let v0_m = h * rng.gen_range(0.12..0.25);
        let v1_m = h * rng.gen_range(0.75..0.9);
        let label_h = v1_m - v0_m;
        let band_m = (label_h * rng.gen_range(0.08..0.14)).max(f);
        let barcode_width_m = (p * rng.gen_range(0.15..0.25)).max(12.0 * f);
        let barcode_u0_m = -0.5 * p + rng.gen_range(0.0..1.0) * (p - barcode_width_m).max(0.0);
        let barcode_v0_m = v0_m + band_m + 1.5 * f;
        let barcode_v1_m = barcode_v0_m + (label_h * rng.gen_range(0.25..0.4)).max(4.0 * f);
        let logo_radius_m = (label_h * rng.gen_range(0.12..0.2)).max(3.0 * f);
        let logo_u_m = -0.5 * p + rng.gen_range(0.0..1.0) * p;
        let logo_v_m = 0.5 * (v0_m + v1_m);
        let glyph_height_m = rng.gen_range(1.2..1.8) * f;
        Self {
            kind,
            primary: colours.0,
            secondary: colours.1,
            monochrome,
            seed: rng.gen(),
            scale_m,
            min_feature_m: f,
            angle_rad: rng.gen_range(0.0..std::f64::consts::PI),
            label: LabelLayout {
                v0_m,
                v1_m,
                band_m,
                barcode_u0_m,
                barcode_width_m,
                barcode_v0_m,
                barcode_v1_m,
                module_m: rng.gen_range(0.75..1.0) * f,
                logo_u_m,
                logo_v_m,
                logo_radius_m,
                row_pitch_m: glyph_height_m + rng.gen_range(0.8..1.2) * f,
                glyph_height_m,
                char_pitch_m: rng.gen_range(1.3..1.8) * f,
            },
        }
    }

    /// The albedo (RGB in [0, 1]) at a surface point.
    pub fn albedo(&self, s: &SurfacePoint) -> Rgb {
        let paint = match self.kind {
            TextureKind::Flat => Paint::plain(),
            TextureKind::Noise => self.noise(s),
            TextureKind::Stripes => self.stripes(s),
            TextureKind::Label => match s.face {
                Face::Side | Face::BoxSide(_) => self.label(s),
                Face::Top | Face::Bottom => self.noise(s),
            },
            TextureKind::Checker => self.checker(s),
            TextureKind::Speckle => self.speckle(s),
        };
        paint.colour(self)
    }

    fn fine_shade(&self, s: &SurfacePoint) -> f32 {
        let p = s.p_in_object.coords / (2.0 * self.min_feature_m);
        0.88 + 0.12 * fbm3(self.seed ^ 0x5bd1_e995, &p, 2)
    }

    /// Two-colour blobs (three octaves from `scale_m` down), darker spots a third of their size,
    /// and a strong fine grain at the minimum feature size.
    fn noise(&self, s: &SurfacePoint) -> Paint {
        let p = s.p_in_object.coords / self.scale_m;
        let n = fbm3(self.seed, &p, 3);
        let spots = fbm3(self.seed ^ 0x3c6e_f372, &(p * 3.0), 1);
        let grain = fbm3(
            self.seed ^ 0xa54f_f53a,
            &(s.p_in_object.coords / (1.5 * self.min_feature_m)),
            1,
        );
        Paint {
            mix: smoothstep(0.44, 0.56, n),
            shade: (0.7 + 0.3 * grain) * (1.0 - 0.35 * smoothstep(0.62, 0.68, spots)),
            ..Paint::plain()
        }
    }

    fn stripes(&self, s: &SurfacePoint) -> Paint {
        let (sin, cos) = self.angle_rad.sin_cos();
        let t = (s.u_m * cos + s.v_m * sin) / self.scale_m;
        let index = t.floor();
        let frac = t - index;
        let stripe_shade = 0.75 + 0.25 * unit_hash(self.seed, index as i32, 7, 0);
        Paint {
            mix: if frac < 0.5 { 0.0 } else { 1.0 },
            shade: stripe_shade * self.fine_shade(s),
            ..Paint::plain()
        }
    }

    fn checker(&self, s: &SurfacePoint) -> Paint {
        let i = (s.u_m / self.scale_m).floor() as i32;
        let j = (s.v_m / self.scale_m).floor() as i32;
        let cell_shade = 0.7 + 0.3 * unit_hash(self.seed, i, j, 3);
        Paint {
            mix: ((i + j) & 1) as f32,
            shade: cell_shade * self.fine_shade(s),
            ..Paint::plain()
        }
    }

    fn speckle(&self, s: &SurfacePoint) -> Paint {
        let dot = speckle_dot(self.seed, s.u_m, s.v_m, self.scale_m, self.min_feature_m);
        let mut paint = Paint {
            shade: 0.85
                + 0.15
                    * fbm3(
                        self.seed ^ 0x27d4_eb2d,
                        &(s.p_in_object.coords / (4.0 * self.scale_m)),
                        2,
                    ),
            ..Paint::plain()
        };
        if let Some(tone) = dot {
            if tone < 0.55 {
                paint.mix = 1.0;
            } else {
                paint.ink = 0.85;
            }
        }
        paint
    }

    fn label(&self, s: &SurfacePoint) -> Paint {
        let l = &self.label;
        let (u, v) = (s.u_m, s.v_m);
        let body = Paint {
            shade: self.fine_shade(s),
            ..Paint::plain()
        };
        if v < l.v0_m || v > l.v1_m {
            return body;
        }
        let paper = Paint {
            paper: 1.0,
            shade: 0.97 + 0.03 * self.fine_shade(s),
            ..Paint::plain()
        };
        if v < l.v0_m + l.band_m || v > l.v1_m - l.band_m {
            return Paint { mix: 1.0, ..body };
        }
        // Barcode.
        if u >= l.barcode_u0_m
            && u <= l.barcode_u0_m + l.barcode_width_m
            && v >= l.barcode_v0_m
            && v <= l.barcode_v1_m
        {
            // Modules of at least `0.75 min_feature_m`, black or white by hash: bars and gaps
            // of one to a few modules.
            let module = ((u - l.barcode_u0_m) / l.module_m).floor() as i32;
            let black = hash3(self.seed, module, 1, 11) & 1 == 1;
            return Paint {
                ink: if black { 1.0 } else { 0.0 },
                ..paper
            };
        }
        // Logo: a disc of the primary colour with an ink ring.
        let du = u - l.logo_u_m;
        let dv = v - l.logo_v_m;
        let r = (du * du + dv * dv).sqrt();
        if r < l.logo_radius_m {
            let ring =
                r > 0.45 * l.logo_radius_m && r < 0.45 * l.logo_radius_m + self.min_feature_m;
            return Paint {
                paper: 0.0,
                ink: if ring { 1.0 } else { 0.0 },
                ..body
            };
        }
        // Rows of text-like blocks: words of 2-8 characters separated by spaces.
        let lv = v - (l.v0_m + l.band_m);
        let row = (lv / l.row_pitch_m).floor() as i32;
        let in_row = lv - row as f64 * l.row_pitch_m;
        let col = (u / l.char_pitch_m).floor() as i32;
        let in_col = u - col as f64 * l.char_pitch_m;
        let glyph_scale = 0.6 + 0.4 * unit_hash(self.seed, row, col, 5) as f64;
        let glyph = in_row < l.glyph_height_m * glyph_scale && in_col < 0.72 * l.char_pitch_m;
        let is_space =
            hash3(self.seed, row, col, 9) % 5 == 0 || hash3(self.seed, row, 0, 13) % 7 == 0;
        Paint {
            ink: if glyph && !is_space { 1.0 } else { 0.0 },
            ..paper
        }
    }
}

/// A texture's intermediate result: how much of the second colour, paper and ink, and a shade.
#[derive(Debug, Clone, Copy)]
struct Paint {
    mix: f32,
    paper: f32,
    ink: f32,
    shade: f32,
}

impl Paint {
    fn plain() -> Self {
        Self {
            mix: 0.0,
            paper: 0.0,
            ink: 0.0,
            shade: 1.0,
        }
    }

    fn colour(&self, t: &ObjectTexture) -> Rgb {
        if t.monochrome {
            // Scaling RGB keeps hue and saturation: marks only darken the colour.
            let k = self.shade * (1.0 - 0.45 * self.mix) * (1.0 - 0.6 * self.ink);
            return t.primary.map(|c| c * k);
        }
        let mut c = lerp3(t.primary, t.secondary, self.mix);
        c = lerp3(c, PAPER, self.paper);
        c = lerp3(c, INK, self.ink);
        c.map(|v| v * self.shade)
    }
}

/// The table top's texture, in table coordinates (world x, y on the plane z = 0).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TableTexture {
    pub kind: TableTextureKind,
    light: Rgb,
    dark: Rgb,
    seed: u32,
    grain_period_m: f64,
    plank_width_m: f64,
    min_feature_m: f64,
}

impl TableTexture {
    /// Draws a table texture. Colours stay at low saturation (HSV S <= 0.4) so saturated cubes
    /// stand out.
    pub fn random<R: Rng + ?Sized>(
        kind: TableTextureKind,
        min_feature_m: f64,
        rng: &mut R,
    ) -> Self {
        let (light, dark) = match kind {
            TableTextureKind::Wood => {
                let tint = rng.gen_range(-0.04f32..0.04);
                let l = rng.gen_range(0.55f32..0.7);
                (
                    [l + tint, l * 0.84, l * 0.64],
                    [l * 0.62, l * 0.5, l * 0.38],
                )
            }
            TableTextureKind::Speckle | TableTextureKind::Flat => {
                let l = rng.gen_range(0.5f32..0.72);
                let warm = rng.gen_range(0.0f32..0.04);
                ([l + warm, l, l - warm], [l * 0.35, l * 0.35, l * 0.37])
            }
        };
        Self {
            kind,
            light,
            dark,
            seed: rng.gen(),
            grain_period_m: rng.gen_range(2.0..3.5) * min_feature_m,
            plank_width_m: rng.gen_range(0.08..0.16),
            min_feature_m,
        }
    }

    /// The name written to truth.json.
    pub fn name(&self) -> &'static str {
        self.kind.name()
    }

    /// Albedo of the table top at table coordinates `(x, y)` in metres.
    pub fn albedo_top(&self, x_m: f64, y_m: f64) -> Rgb {
        let f = self.min_feature_m;
        match self.kind {
            TableTextureKind::Flat => self.light,
            TableTextureKind::Wood => {
                let plank = (y_m / self.plank_width_m).floor();
                let in_plank = y_m - plank * self.plank_width_m;
                if in_plank < f {
                    // The seam between planks.
                    return self.dark.map(|c| c * 0.6);
                }
                let p = plank as i32;
                let plank_shade = 0.85 + 0.15 * unit_hash(self.seed, p, 0, 1);
                // Planks are offset along their length so their grain does not line up.
                let x = x_m + 0.37 * p as f64;
                let warp = 4.0
                    * self.grain_period_m
                    * (fbm2(self.seed ^ p as u32, x / 0.06, y_m / 0.02, 3) as f64 - 0.5);
                let ring = (y_m + warp) / self.grain_period_m;
                let g = (ring - ring.floor()) as f32;
                let grain = smoothstep(0.1, 0.45, g) * (1.0 - smoothstep(0.6, 0.95, g));
                let fine = fbm2(self.seed ^ 0x68e3_1da4, x / (2.0 * f), y_m / (2.0 * f), 2);
                let t = (0.55 * grain + 0.45 * fine) * plank_shade;
                lerp3(self.dark, self.light, t.clamp(0.0, 1.0))
            }
            TableTextureKind::Speckle => {
                let base = 0.8 + 0.2 * fbm2(self.seed, x_m / (8.0 * f), y_m / (8.0 * f), 3);
                let mut c = self.light.map(|v| v * base);
                if let Some(tone) = speckle_dot(self.seed, x_m, y_m, 3.0 * f, f) {
                    c = lerp3(self.dark, self.light, tone * 0.8);
                }
                c
            }
        }
    }

    /// Albedo of the table's edges.
    pub fn albedo_edge(&self, p_in_world: &Point3<f64>) -> Rgb {
        let n = fbm3(
            self.seed ^ 0x1b87_3593,
            &(p_in_world.coords / (3.0 * self.min_feature_m)),
            2,
        );
        self.dark.map(|c| c * (0.7 + 0.3 * n))
    }
}

/// The floor: square tiles with grout lines, in world x, y (metres).
pub fn floor_albedo(x_m: f64, y_m: f64, seed: u32) -> Rgb {
    let tile = 0.3;
    let (i, j) = ((x_m / tile).floor(), (y_m / tile).floor());
    let (fx, fy) = (x_m - i * tile, y_m - j * tile);
    if fx < 0.006 || fy < 0.006 {
        return [0.32, 0.32, 0.33];
    }
    let tone = 0.5 + 0.12 * unit_hash(seed, i as i32, j as i32, 2);
    let n = fbm2(seed, x_m / 0.02, y_m / 0.02, 3);
    let k = tone * (0.85 + 0.3 * n);
    [0.62 * k, 0.6 * k, 0.56 * k]
}

/// The walls: light plaster with low-contrast blotches.
pub fn wall_albedo(p_in_world: &Point3<f64>, seed: u32) -> Rgb {
    let n = fbm3(seed, &(p_in_world.coords / 0.05), 3);
    let k = 0.9 + 0.15 * n;
    [0.78 * k, 0.76 * k, 0.7 * k]
}

/// The backdrop seen by rays that leave the room: a vertical gradient (radiance, not albedo).
pub fn backdrop_radiance(dir_in_world: &Vector3<f64>) -> Rgb {
    let t = dir_in_world.z.clamp(0.0, 1.0) as f32;
    lerp3([0.82, 0.84, 0.86], [0.55, 0.68, 0.88], t)
}

// ---------------------------------------------------------------------------------------------
// Noise primitives: integer hashes and value noise, all deterministic and thread independent.

/// A 32-bit integer mix (the "lowbias32" finaliser of C. Wellons' hash prospector).
#[inline]
pub(crate) fn mix32(mut x: u32) -> u32 {
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^= x >> 16;
    x
}

#[inline]
fn hash3(seed: u32, x: i32, y: i32, z: i32) -> u32 {
    mix32(
        seed ^ (x as u32).wrapping_mul(0x8da6_b343)
            ^ (y as u32).wrapping_mul(0xd816_3841)
            ^ (z as u32).wrapping_mul(0xcb1a_b31f),
    )
}

/// A hash of a lattice point as a number in [0, 1).
#[inline]
fn unit_hash(seed: u32, x: i32, y: i32, z: i32) -> f32 {
    (hash3(seed, x, y, z) >> 8) as f32 * (1.0 / 16_777_216.0)
}

#[inline]
fn fade(t: f64) -> f32 {
    (t * t * t * (t * (t * 6.0 - 15.0) + 10.0)) as f32
}

/// Value noise in [0, 1] on the integer lattice, quintic interpolation.
fn value_noise2(seed: u32, x: f64, y: f64) -> f32 {
    let (xi, yi) = (x.floor(), y.floor());
    let (tx, ty) = (fade(x - xi), fade(y - yi));
    let (x0, y0) = (xi as i32, yi as i32);
    let a = unit_hash(seed, x0, y0, 0);
    let b = unit_hash(seed, x0 + 1, y0, 0);
    let c = unit_hash(seed, x0, y0 + 1, 0);
    let d = unit_hash(seed, x0 + 1, y0 + 1, 0);
    let top = a + (b - a) * tx;
    let bottom = c + (d - c) * tx;
    top + (bottom - top) * ty
}

fn value_noise3(seed: u32, p: &Vector3<f64>) -> f32 {
    let (xi, yi, zi) = (p.x.floor(), p.y.floor(), p.z.floor());
    let (tx, ty, tz) = (fade(p.x - xi), fade(p.y - yi), fade(p.z - zi));
    let (x0, y0, z0) = (xi as i32, yi as i32, zi as i32);
    let corner = |dx: i32, dy: i32, dz: i32| unit_hash(seed, x0 + dx, y0 + dy, z0 + dz);
    let lerp = |a: f32, b: f32, t: f32| a + (b - a) * t;
    let x00 = lerp(corner(0, 0, 0), corner(1, 0, 0), tx);
    let x10 = lerp(corner(0, 1, 0), corner(1, 1, 0), tx);
    let x01 = lerp(corner(0, 0, 1), corner(1, 0, 1), tx);
    let x11 = lerp(corner(0, 1, 1), corner(1, 1, 1), tx);
    lerp(lerp(x00, x10, ty), lerp(x01, x11, ty), tz)
}

/// Fractal sum of `octaves` octaves of 2D value noise, each twice the frequency and half the
/// amplitude of the previous, normalised to [0, 1].
pub(crate) fn fbm2(seed: u32, x: f64, y: f64, octaves: u32) -> f32 {
    let (mut sum, mut amplitude, mut total, mut scale) = (0.0, 1.0, 0.0, 1.0);
    for o in 0..octaves {
        sum += amplitude
            * value_noise2(
                seed.wrapping_add(o.wrapping_mul(0x9e37_79b9)),
                x * scale,
                y * scale,
            );
        total += amplitude;
        amplitude *= 0.5;
        scale *= 2.0;
    }
    sum / total
}

/// The 3D version of [`fbm2`].
pub(crate) fn fbm3(seed: u32, p: &Vector3<f64>, octaves: u32) -> f32 {
    let (mut sum, mut amplitude, mut total, mut scale) = (0.0, 1.0, 0.0, 1.0);
    for o in 0..octaves {
        sum +=
            amplitude * value_noise3(seed.wrapping_add(o.wrapping_mul(0x9e37_79b9)), &(p * scale));
        total += amplitude;
        amplitude *= 0.5;
        scale *= 2.0;
    }
    sum / total
}

/// Speckle: one dot per square cell of side `cell_m` (jittered, radius between half the minimum
/// feature and a third of the cell, kept inside its cell). `Some(tone in [0, 1))` inside a dot.
fn speckle_dot(seed: u32, u_m: f64, v_m: f64, cell_m: f64, min_feature_m: f64) -> Option<f32> {
    let (i, j) = ((u_m / cell_m).floor(), (v_m / cell_m).floor());
    let (ci, cj) = (i as i32, j as i32);
    let h = hash3(seed, ci, cj, 17);
    if h % 4 == 0 {
        return None; // a quarter of the cells are empty, so the pattern is not a grid
    }
    let r_min = 0.5 * min_feature_m;
    let r_max = (cell_m / 3.0).max(r_min);
    let r = r_min + (r_max - r_min) * unit_hash(seed, ci, cj, 19) as f64;
    let room = (cell_m - 2.0 * r).max(0.0);
    let cx = i * cell_m + r + room * unit_hash(seed, ci, cj, 23) as f64;
    let cy = j * cell_m + r + room * unit_hash(seed, ci, cj, 29) as f64;
    let (du, dv) = (u_m - cx, v_m - cy);
    (du * du + dv * dv <= r * r).then(|| unit_hash(seed, ci, cj, 31))
}

#[inline]
fn smoothstep(e0: f32, e1: f32, x: f32) -> f32 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

#[inline]
fn lerp3(a: Rgb, b: Rgb, t: f32) -> Rgb {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn hsv_saturation(c: Rgb) -> f32 {
        let max = c[0].max(c[1]).max(c[2]);
        let min = c[0].min(c[1]).min(c[2]);
        if max > 0.0 {
            (max - min) / max
        } else {
            0.0
        }
    }

    fn hue_deg(c: Rgb) -> f32 {
        let max = c[0].max(c[1]).max(c[2]);
        let min = c[0].min(c[1]).min(c[2]);
        let d = max - min;
        let h = if max == c[0] {
            ((c[1] - c[2]) / d).rem_euclid(6.0)
        } else if max == c[1] {
            (c[2] - c[0]) / d + 2.0
        } else {
            (c[0] - c[1]) / d + 4.0
        };
        60.0 * h
    }

    fn frame() -> TextureFrame {
        TextureFrame {
            height_m: 0.12,
            perimeter_m: 0.2,
        }
    }

    fn sample_points() -> Vec<SurfacePoint> {
        let mut points = Vec::new();
        for i in 0..60 {
            for j in 0..60 {
                let (u, v) = (-0.1 + i as f64 * 0.0033, j as f64 * 0.002);
                points.push(SurfacePoint {
                    face: Face::Side,
                    u_m: u,
                    v_m: v,
                    p_in_object: Point3::new(u, 0.03, v),
                });
            }
        }
        points
    }

    #[test]
    fn noise_is_in_unit_interval_and_deterministic() {
        for i in 0..2000 {
            let x = i as f64 * 0.173 - 100.0;
            let n = fbm2(3, x, -x * 0.7, 4);
            assert!((0.0..=1.0).contains(&n));
            assert_eq!(n, fbm2(3, x, -x * 0.7, 4));
            let m = fbm3(9, &Vector3::new(x, 0.3 * x, -x), 3);
            assert!((0.0..=1.0).contains(&m));
        }
        assert_ne!(fbm2(3, 0.5, 0.5, 1), fbm2(4, 0.5, 0.5, 1));
    }

    /// Cube textures keep the palette's hue and saturation (marks only darken), which is what a
    /// later hue segmentation relies on.
    #[test]
    fn monochrome_textures_keep_hue_and_saturation() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let red = [0.85, 0.08, 0.07];
        for kind in [
            TextureKind::Noise,
            TextureKind::Stripes,
            TextureKind::Label,
            TextureKind::Checker,
            TextureKind::Speckle,
        ] {
            let t = ObjectTexture::random(
                kind,
                (red, [0.1, 0.7, 0.15]),
                true,
                frame(),
                0.002,
                &mut rng,
            );
            for s in sample_points() {
                let c = t.albedo(&s);
                assert!(
                    (hsv_saturation(c) - hsv_saturation(red)).abs() < 1e-4,
                    "{kind:?}"
                );
                assert!((hue_deg(c) - hue_deg(red)).abs() < 0.1, "{kind:?}");
            }
        }
    }

    /// Each textured kind varies across the surface (a feature detector has something to find)
    /// and stays within [0, 1].
    #[test]
    fn textures_vary_and_stay_in_range() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        for kind in [
            TextureKind::Noise,
            TextureKind::Stripes,
            TextureKind::Label,
            TextureKind::Checker,
            TextureKind::Speckle,
        ] {
            let t = ObjectTexture::random(
                kind,
                ([0.85, 0.08, 0.07], [0.95, 0.85, 0.06]),
                false,
                frame(),
                0.002,
                &mut rng,
            );
            let grey: Vec<f32> = sample_points()
                .iter()
                .map(|s| {
                    let c = t.albedo(s);
                    assert!(c.iter().all(|v| (0.0..=1.0).contains(v)), "{kind:?} {c:?}");
                    (c[0] + c[1] + c[2]) / 3.0
                })
                .collect();
            let mean = grey.iter().sum::<f32>() / grey.len() as f32;
            let sd =
                (grey.iter().map(|g| (g - mean).powi(2)).sum::<f32>() / grey.len() as f32).sqrt();
            assert!(sd > 0.05, "{kind:?}: grey sd {sd}");
        }
    }

    #[test]
    fn table_colours_are_unsaturated() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for kind in [TableTextureKind::Wood, TableTextureKind::Speckle] {
            for _ in 0..20 {
                let t = TableTexture::random(kind, 0.002, &mut rng);
                for i in 0..400 {
                    let c = t.albedo_top(i as f64 * 0.0031, (i * 7 % 400) as f64 * 0.0017);
                    assert!(hsv_saturation(c) <= 0.42, "{kind:?} {c:?}");
                }
            }
        }
    }
}
