//! The tables an experiment writes: [`Table`], named columns of numbers with units,
//! written as CSV (a header line `name [unit]`, then one row per sample, numbers in Rust's
//! shortest round-trip form), and [`markdown_table`] for the reports.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::Path;

/// Named columns of numbers with units. Columns may differ in length: the missing cells,
/// and values that are not finite (no data), are left empty.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Table {
    columns: Vec<Column>,
}

/// One column of a [`Table`].
#[derive(Debug, Clone, PartialEq)]
struct Column {
    name: String,
    unit: String,
    values: Vec<f64>,
}

impl Table {
    /// An empty table.
    pub fn new() -> Table {
        Table::default()
    }

    /// Adds a column (`unit` is for example `rad`, `N m/rad`, or `1` for a pure number).
    pub fn column(mut self, name: &str, unit: &str, values: impl IntoIterator<Item = f64>) -> Table {
        self.push(name, unit, values);
        self
    }

    /// Adds a column in place; see [`Table::column`].
    pub fn push(&mut self, name: &str, unit: &str, values: impl IntoIterator<Item = f64>) {
        self.columns.push(Column {
            name: name.to_string(),
            unit: unit.to_string(),
            values: values.into_iter().collect(),
        });
    }

    /// The number of rows: the length of the longest column.
    pub fn rows(&self) -> usize {
        self.columns.iter().map(|c| c.values.len()).max().unwrap_or(0)
    }

    /// The header line's cells, `name [unit]`.
    fn header(&self) -> impl Iterator<Item = String> + '_ {
        self.columns.iter().map(|c| format!("{} [{}]", c.name, c.unit))
    }

    /// Row `i`'s cells, formatted by `fmt` (empty where there is no finite value).
    fn row<'a>(&'a self, i: usize, fmt: &'a dyn Fn(f64) -> String) -> impl Iterator<Item = String> + 'a {
        self.columns.iter().map(move |c| {
            c.values
                .get(i)
                .filter(|v| v.is_finite())
                .map_or_else(String::new, |&v| fmt(v))
        })
    }

    /// Writes the table as CSV to `path` (created or truncated).
    pub fn write_csv(&self, path: &Path) -> std::io::Result<()> {
        let mut out = std::io::BufWriter::new(std::fs::File::create(path)?);
        writeln!(out, "{}", self.header().collect::<Vec<_>>().join(","))?;
        let shortest = |v: f64| v.to_string();
        for i in 0..self.rows() {
            writeln!(out, "{}", self.row(i, &shortest).collect::<Vec<_>>().join(","))?;
        }
        out.flush()
    }
}

/// A markdown table of text cells: `header` names the columns, each row has as many
/// cells (missing ones are left empty, extra ones dropped).
pub fn markdown_table(header: &[&str], rows: &[Vec<String>]) -> String {
    let mut md = format!("| {} |\n|{}\n", header.join(" | "), "---|".repeat(header.len()));
    for row in rows {
        let cells: Vec<&str> = (0..header.len())
            .map(|i| row.get(i).map_or("", String::as_str))
            .collect();
        let _ = writeln!(md, "| {} |", cells.join(" | "));
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_header_names_columns_with_units_and_leaves_gaps_empty() {
        let dir = std::env::temp_dir().join(format!("vsj-ident-table-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("x.csv");
        Table::new()
            .column("t", "s", [0.0, 0.001])
            .column("theta_j", "rad", [0.1])
            .column("x", "1", [f64::NAN, 2.5])
            .write_csv(&p)
            .unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        assert_eq!(text, "t [s],theta_j [rad],x [1]\n0,0.1,\n0.001,,2.5\n");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn markdown_tables_have_a_header_and_pad_short_rows() {
        let md = markdown_table(
            &["quantity", "value", "unit"],
            &[
                vec!["k_j".into(), "7.00".into(), "N m/rad".into()],
                vec!["delta".into(), "0.12".into()],
            ],
        );
        assert_eq!(
            md,
            "| quantity | value | unit |\n|---|---|---|\n| k_j | 7.00 | N m/rad |\n| delta | 0.12 |  |\n"
        );
    }
}
