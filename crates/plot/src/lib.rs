//! PNG figures of the paper (Figs. 2-4) and of the polynomial method's error, drawn with
//! plotters. No system libraries are used: the bitmap backend writes the PNG, and the text
//! font (DejaVu Sans, see `assets/README.md`) is compiled into the crate.
//!
//! [`paper_figures`] writes these files into a directory:
//!
//! | file | shows |
//! |---|---|
//! | `fig2_stiffness.png` | Fig. 2: joint stiffness `S_j` over the motor angles `(theta_A, theta_B)` at the static equilibrium with no external load |
//! | `fig3_external_torque.png` | Fig. 3: the external torque `tau_e = -tau_net(theta_A, theta_B, 0)` that holds the joint at `theta_j = 0` |
//! | `fig4a_motor_a.png`, `fig4b_motor_b.png` | Fig. 4: motor reference angles from the exact inversion over `(theta_jd, S_jd)`, with the envelope edges |
//! | `poly_error.png` | static joint angle error (deg) of the paper's polynomial inversion against the exact model |
//! | `poly_stiffness_error.png` | relative stiffness error (%) of the polynomial inversion |
//!
//! Each is a heat map on a viridis colour scale with a labelled colour bar. Grey cells are
//! infeasible (a slack string, no equilibrium in the joint range, or a setpoint outside
//! the envelope).
//!
//! ```no_run
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let rig = vsj_model::RigParams::load("config/rig.toml".as_ref())?;
//! let files = vsj_plot::paper_figures(&rig, "figures".as_ref(), &vsj_plot::FigureOptions::default())?;
//! for f in &files {
//!     println!("{}", f.display());
//! }
//! # Ok(()) }
//! ```
#![warn(missing_docs)]
#![forbid(unsafe_code)]

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::prelude::DrawingAreaErrorKind;
use plotters::style::FontStyle;
use vsj_control::FitError;
use vsj_model::RigParams;

pub mod colormap;
mod figures;
mod heatmap;

/// Width and height of every figure, pixels.
pub const FIGURE_SIZE: (u32, u32) = (900, 700);

/// The files [`paper_figures`] writes, in the order it returns them.
pub const FIGURE_FILES: [&str; 6] = [
    "fig2_stiffness.png",
    "fig3_external_torque.png",
    "fig4a_motor_a.png",
    "fig4b_motor_b.png",
    "poly_error.png",
    "poly_stiffness_error.png",
];

/// Largest grid accepted by [`paper_figures`] (cells per axis).
pub const MAX_GRID: usize = 1000;

/// What to compute for the figures.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FigureOptions {
    /// Cells per axis of every heat map (`2..=MAX_GRID`). Default 120.
    pub grid: usize,
    /// Total order of the polynomial fit of the paper's method
    /// (`1..=vsj_control::poly::MAX_ORDER`, i.e. 1..=7). Default 3, as in the paper.
    pub poly_order: usize,
}

impl Default for FigureOptions {
    fn default() -> Self {
        FigureOptions {
            grid: 120,
            poly_order: 3,
        }
    }
}

/// Why the figures could not be made.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// A file or directory could not be created or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// plotters failed to draw or encode a figure. (The file is created before drawing,
    /// so a missing directory or a permission problem is an [`PlotError::Io`]; a failure
    /// while the encoder writes the PNG comes here, with the encoder's message.)
    #[error("{}: drawing failed: {message}", path.display())]
    Draw {
        /// The figure file.
        path: PathBuf,
        /// plotters' message.
        message: String,
    },
    /// The embedded font was rejected by the text renderer.
    #[error("the embedded DejaVu Sans font could not be registered")]
    Font,
    /// The options are out of range.
    #[error("invalid figure options: {0}")]
    Options(String),
    /// The paper's polynomial could not be fitted for this rig.
    #[error("polynomial fit of order {order} failed: {source}")]
    Fit {
        /// The requested order.
        order: usize,
        /// Why.
        source: FitError,
    },
    /// A figure would have no feasible cell at all.
    #[error("{figure}: rig {rig} has no feasible configuration to plot")]
    NoData {
        /// The figure file name.
        figure: String,
        /// The rig name.
        rig: String,
    },
}

impl PlotError {
    /// A drawing or PNG encoding failure of the figure at `path`.
    fn draw<E: std::error::Error + Send + Sync>(path: &Path, e: DrawingAreaErrorKind<E>) -> PlotError {
        PlotError::Draw {
            path: path.to_path_buf(),
            message: e.to_string(),
        }
    }
}

/// DejaVu Sans, registered with plotters as `"sans-serif"`.
static FONT_BYTES: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Register the embedded font once; the `ab_glyph` text backend has no other fonts.
fn ensure_font() -> Result<(), PlotError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    if *REGISTERED.get_or_init(|| plotters::style::register_font("sans-serif", FontStyle::Normal, FONT_BYTES).is_ok()) {
        Ok(())
    } else {
        Err(PlotError::Font)
    }
}

/// Register the embedded DejaVu Sans with plotters as `"sans-serif"` (idempotent), for
/// other crates that draw with plotters' `ab_glyph` text backend.
pub fn register_font() -> Result<(), PlotError> {
    ensure_font()
}

/// Render the paper's figures for `rig` into `out_dir` (created if missing) and return the
/// paths written, in the order of [`FIGURE_FILES`]. Existing files of those names are
/// overwritten.
///
/// Every figure is a [`FIGURE_SIZE`] PNG heat map of `opts.grid` x `opts.grid` cells; see
/// the crate documentation for what each shows.
pub fn paper_figures(rig: &RigParams, out_dir: &Path, opts: &FigureOptions) -> Result<Vec<PathBuf>, PlotError> {
    if !(2..=MAX_GRID).contains(&opts.grid) {
        return Err(PlotError::Options(format!(
            "grid must be 2..={MAX_GRID} cells per axis (got {})",
            opts.grid
        )));
    }
    let max_order = vsj_control::poly::MAX_ORDER;
    if !(1..=max_order).contains(&opts.poly_order) {
        return Err(PlotError::Options(format!(
            "poly_order must be 1..={max_order} (got {})",
            opts.poly_order
        )));
    }
    ensure_font()?;
    std::fs::create_dir_all(out_dir).map_err(|source| PlotError::Io {
        path: out_dir.to_path_buf(),
        source,
    })?;
    let maps = figures::all(rig, opts)?;
    let mut written = Vec::with_capacity(maps.len());
    for (file, map) in &maps {
        let path = out_dir.join(file);
        heatmap::render_png(map, &path)?;
        written.push(path);
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_options_are_rejected_before_any_work() {
        let rig =
            RigParams::from_toml_str(include_str!("../../../config/rig.toml"), "rig.toml".as_ref()).expect("rig loads");
        let dir = std::env::temp_dir().join("vsj-plot-never-created");
        for grid in [0, 1, MAX_GRID + 1] {
            let opts = FigureOptions { grid, poly_order: 3 };
            assert!(matches!(paper_figures(&rig, &dir, &opts), Err(PlotError::Options(_))));
        }
        for poly_order in [0, 8] {
            let opts = FigureOptions { grid: 10, poly_order };
            assert!(matches!(paper_figures(&rig, &dir, &opts), Err(PlotError::Options(_))));
        }
        assert!(!dir.exists());
    }

    #[test]
    fn font_registers() {
        assert!(ensure_font().is_ok());
        assert!(ensure_font().is_ok());
    }
}
