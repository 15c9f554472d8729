//! Raw data as CSV: one header line naming each column with its unit (`t [s]`), then one
//! row per sample, numbers in Rust's shortest round-trip form.

use std::io::Write as _;
use std::path::Path;

/// One column: name, unit and values.
#[derive(Debug, Clone, Copy)]
pub struct Column<'a> {
    /// Column name (no commas).
    pub name: &'a str,
    /// Unit, for example `rad`, `N m/rad`, `1` for a pure number.
    pub unit: &'a str,
    /// Values, one per row.
    pub values: &'a [f64],
}

/// Write `columns` to `path` (created or truncated). Columns shorter than the longest,
/// and values that are not finite (no data), leave empty cells.
pub fn write_csv(path: &Path, columns: &[Column<'_>]) -> std::io::Result<()> {
    let mut out = std::io::BufWriter::new(std::fs::File::create(path)?);
    let header: Vec<String> = columns.iter().map(|c| format!("{} [{}]", c.name, c.unit)).collect();
    writeln!(out, "{}", header.join(","))?;
    let rows = columns.iter().map(|c| c.values.len()).max().unwrap_or(0);
    let mut line = String::new();
    for i in 0..rows {
        line.clear();
        for (j, c) in columns.iter().enumerate() {
            if j > 0 {
                line.push(',');
            }
            if let Some(v) = c.values.get(i).filter(|v| v.is_finite()) {
                line.push_str(&v.to_string());
            }
        }
        writeln!(out, "{line}")?;
    }
    out.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_names_columns_with_units() {
        let dir = std::env::temp_dir().join(format!("vsj-ident-csv-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("x.csv");
        write_csv(
            &p,
            &[
                Column {
                    name: "t",
                    unit: "s",
                    values: &[0.0, 0.001],
                },
                Column {
                    name: "theta_j",
                    unit: "rad",
                    values: &[0.1],
                },
                Column {
                    name: "x",
                    unit: "1",
                    values: &[f64::NAN, 2.5],
                },
            ],
        )
        .unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        assert_eq!(text, "t [s],theta_j [rad],x [1]\n0,0.1,\n0.001,,2.5\n");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
