//! Output directories and the small helpers every report uses.

use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::LabError;

/// `out`, or `ident-<kind>-<UTC timestamp>` in the working directory; created.
///
/// # Errors
/// The directory cannot be created.
pub fn output_dir(out: Option<&Path>, kind: &str) -> Result<PathBuf, LabError> {
    let dir = out.map_or_else(
        || PathBuf::from(format!("ident-{kind}-{}", vsj_rt::clock::UtcTime::now().compact())),
        Path::to_path_buf,
    );
    std::fs::create_dir_all(&dir).map_err(LabError::file(&dir))?;
    Ok(dir)
}

/// `v` as pretty JSON in `path`.
pub(crate) fn write_json<T: Serialize>(path: &Path, v: &T) -> Result<(), LabError> {
    let text = serde_json::to_string_pretty(v).map_err(|e| LabError::BadFile {
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    std::fs::write(path, text + "\n").map_err(LabError::file(path))
}

/// `text` in `path`.
pub(crate) fn write_text(path: &Path, text: &str) -> Result<(), LabError> {
    std::fs::write(path, text).map_err(LabError::file(path))
}

/// `table` as CSV in `path`.
pub(crate) fn write_table(path: &Path, table: &vsj_ident::table::Table) -> Result<(), LabError> {
    table.write_csv(path).map_err(LabError::file(path))
}

/// The relative error of `got` against `truth`, %.
pub(crate) fn pct(got: f64, truth: f64) -> f64 {
    100.0 * (got - truth) / truth
}

/// The process's command line as `vsj ...`, for the reports.
pub(crate) fn command_line() -> String {
    let mut parts = vec!["vsj".to_string()];
    parts.extend(std::env::args().skip(1));
    parts.join(" ")
}

/// Now in UTC, `YYYYMMDD-HHMMSS`, for the reports.
pub(crate) fn timestamp() -> String {
    vsj_rt::clock::UtcTime::now().compact()
}

/// "on the simulator" or "on a real rig".
pub(crate) fn where_run(simulator: bool) -> &'static str {
    if simulator { "on the simulator" } else { "on a real rig" }
}
