//! Argument parsing shared by the subcommands.

use serde::Serialize;

/// How results are printed.
#[derive(Debug, Clone, Copy)]
pub struct Output {
    /// One JSON object instead of text.
    pub json: bool,
}

impl Output {
    /// Print `value` as one JSON object, or `text()` for a person.
    pub fn emit<T: Serialize>(&self, value: &T, text: impl FnOnce() -> String) -> anyhow::Result<()> {
        if self.json {
            println!("{}", serde_json::to_string(value)?);
        } else {
            print!("{}", text());
        }
        Ok(())
    }
}

/// Parse an angle: radians, or degrees with a `deg` suffix (`20deg`, `-40 deg`); an
/// optional `rad` suffix is accepted too.
pub fn parse_angle(s: &str) -> Result<f64, String> {
    let t = s.trim();
    let (num, deg) = if let Some(n) = t.strip_suffix("deg") {
        (n, true)
    } else if let Some(n) = t.strip_suffix("rad") {
        (n, false)
    } else {
        (t, false)
    };
    let v: f64 = num
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not an angle (radians, or degrees with a `deg` suffix: 20deg)"))?;
    if !v.is_finite() {
        return Err(format!("`{s}` is not a finite angle"));
    }
    Ok(if deg { v.to_radians() } else { v })
}

/// Parse a finite number.
pub fn parse_finite(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(format!("`{s}` is not a finite number")),
    }
}

pub use vsj_main::resolve_config;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn angles_parse_in_radians_and_degrees() {
        assert_eq!(parse_angle("0.5"), Ok(0.5));
        assert_eq!(parse_angle("0.5rad"), Ok(0.5));
        assert!((parse_angle("20deg").unwrap() - 20f64.to_radians()).abs() < 1e-15);
        assert!((parse_angle("-40 deg").unwrap() + 40f64.to_radians()).abs() < 1e-15);
        assert!(parse_angle("twenty").is_err());
        assert!(parse_angle("NaN").is_err());
        assert!(parse_angle("deg").is_err());
    }
}
