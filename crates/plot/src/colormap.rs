//! Continuous colour scales for the heat maps.

use plotters::style::RGBColor;

/// Viridis (matplotlib's default colour map) sampled at 10 evenly spaced points, from
/// `t = 0` (dark purple) to `t = 1` (yellow). These are the same colours as R's `viridis(10)`.
/// It is perceptually uniform and still reads in greyscale and for colour-blind readers.
const VIRIDIS: [(u8, u8, u8); 10] = [
    (0x44, 0x01, 0x54),
    (0x48, 0x28, 0x78),
    (0x3e, 0x4a, 0x89),
    (0x31, 0x68, 0x8e),
    (0x26, 0x82, 0x8e),
    (0x1f, 0x9e, 0x89),
    (0x35, 0xb7, 0x79),
    (0x6d, 0xcd, 0x59),
    (0xb4, 0xde, 0x2c),
    (0xfd, 0xe7, 0x25),
];

/// The viridis colour at `t` in `[0, 1]`, linearly interpolated between the table entries.
///
/// `t` is clamped to `[0, 1]`, and NaN maps to the low end.
pub fn viridis(t: f64) -> RGBColor {
    let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
    let last = VIRIDIS.len() - 1;
    let x = t * last as f64;
    // `x` is in [0, last], so the cast cannot wrap.
    let k = (x.floor() as usize).min(last - 1);
    let f = x - k as f64;
    let (a, b) = (VIRIDIS[k], VIRIDIS[k + 1]);
    let mix = |p: u8, q: u8| (f64::from(p) + f * (f64::from(q) - f64::from(p))).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// A linear map from values `lo..=hi` onto [`viridis`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ColorScale {
    /// The value shown as the low end of the map.
    pub lo: f64,
    /// The value shown as the high end of the map.
    pub hi: f64,
}

impl ColorScale {
    /// A scale over `lo..=hi`. If the two are equal, or in the wrong order, the scale widens
    /// to a small interval around them so that every value still gets a colour.
    pub fn new(lo: f64, hi: f64) -> ColorScale {
        let (lo, hi) = if lo <= hi { (lo, hi) } else { (hi, lo) };
        if hi > lo {
            ColorScale { lo, hi }
        } else {
            let pad = if lo == 0.0 { 1.0 } else { lo.abs() * 1e-6 };
            ColorScale {
                lo: lo - pad,
                hi: hi + pad,
            }
        }
    }

    /// The position of `v` on the scale, in `[0, 1]` (clamped).
    pub fn fraction(&self, v: f64) -> f64 {
        ((v - self.lo) / (self.hi - self.lo)).clamp(0.0, 1.0)
    }

    /// The colour of value `v`.
    pub fn color(&self, v: f64) -> RGBColor {
        viridis(self.fraction(v))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn viridis_endpoints_and_clamping() {
        assert_eq!(viridis(0.0), RGBColor(0x44, 0x01, 0x54));
        assert_eq!(viridis(1.0), RGBColor(0xfd, 0xe7, 0x25));
        assert_eq!(viridis(-3.0), viridis(0.0));
        assert_eq!(viridis(7.0), viridis(1.0));
        assert_eq!(viridis(f64::NAN), viridis(0.0));
        // A table entry is hit exactly; the midpoint lies between its neighbours.
        assert_eq!(viridis(5.0 / 9.0), RGBColor(0x1f, 0x9e, 0x89));
        let m = viridis(0.5);
        assert!(m.0 >= 0x1f && m.0 <= 0x26 && m.1 >= 0x82 && m.1 <= 0x9e);
    }

    #[test]
    fn viridis_gets_lighter() {
        // Viridis rises monotonically in lightness: check a luma proxy.
        let luma = |c: RGBColor| 0.299 * f64::from(c.0) + 0.587 * f64::from(c.1) + 0.114 * f64::from(c.2);
        let mut prev = -1.0;
        for k in 0..=100 {
            let l = luma(viridis(f64::from(k) / 100.0));
            assert!(l > prev, "luma falls at t = {}", k);
            prev = l;
        }
    }

    #[test]
    fn scale_maps_ends_and_degenerate_ranges() {
        let s = ColorScale::new(2.0, 4.0);
        assert_eq!(s.color(2.0), viridis(0.0));
        assert_eq!(s.color(4.0), viridis(1.0));
        assert_eq!(s.fraction(3.0), 0.5);
        let flat = ColorScale::new(5.0, 5.0);
        assert!(flat.lo < 5.0 && flat.hi > 5.0);
        assert!((flat.fraction(5.0) - 0.5).abs() < 1e-9);
        let zero = ColorScale::new(0.0, 0.0);
        assert!((zero.fraction(0.0) - 0.5).abs() < 1e-12);
        let swapped = ColorScale::new(4.0, 2.0);
        assert_eq!((swapped.lo, swapped.hi), (2.0, 4.0));
    }
}
