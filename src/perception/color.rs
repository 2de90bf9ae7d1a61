//! Colour spaces: RGB to HSV, for background models and colour segmentation.

/// A colour in HSV: hue in degrees [0, 360), saturation and value in [0, 1].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hsv {
    pub hue_deg: f32,
    pub saturation: f32,
    pub value: f32,
}

/// HSV of an 8-bit RGB colour (the hexcone model): `V = max`, `S = (max - min) / max`
/// (0 for black), `H` from the dominant channel, 60 degrees per sextant (0 for greys).
pub fn rgb_to_hsv(rgb: [u8; 3]) -> Hsv {
    let [r, g, b] = rgb.map(|c| c as f32 / 255.0);
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let delta = max - min;
    let hue = if delta <= 0.0 {
        0.0
    } else if max == r {
        60.0 * ((g - b) / delta).rem_euclid(6.0)
    } else if max == g {
        60.0 * ((b - r) / delta + 2.0)
    } else {
        60.0 * ((r - g) / delta + 4.0)
    };
    Hsv {
        hue_deg: hue.rem_euclid(360.0),
        saturation: if max > 0.0 { delta / max } else { 0.0 },
        value: max,
    }
}

/// The smaller angle between two hues, degrees in [0, 180].
pub fn hue_distance_deg(a: f32, b: f32) -> f32 {
    let d = (a - b).rem_euclid(360.0);
    d.min(360.0 - d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn primaries_and_greys() {
        let red = rgb_to_hsv([255, 0, 0]);
        assert_eq!((red.hue_deg, red.saturation, red.value), (0.0, 1.0, 1.0));
        assert!((rgb_to_hsv([0, 255, 0]).hue_deg - 120.0).abs() < 1e-4);
        assert!((rgb_to_hsv([0, 0, 255]).hue_deg - 240.0).abs() < 1e-4);
        assert!((rgb_to_hsv([255, 0, 255]).hue_deg - 300.0).abs() < 1e-4);
        let grey = rgb_to_hsv([128, 128, 128]);
        assert_eq!((grey.hue_deg, grey.saturation), (0.0, 0.0));
        assert_eq!(rgb_to_hsv([0, 0, 0]).saturation, 0.0);
    }

    #[test]
    fn hue_distance_wraps() {
        assert_eq!(hue_distance_deg(350.0, 10.0), 20.0);
        assert_eq!(hue_distance_deg(10.0, 190.0), 180.0);
    }
}
