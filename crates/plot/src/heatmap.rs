//! A heat map of a quantity over a 2-D grid of cells, with a colour bar, a legend for the
//! masked cells and optional overlay lines, rendered with plotters.

use std::path::Path;

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::colormap::ColorScale;
use crate::{FIGURE_SIZE, PlotError};

/// Colour of cells where the quantity does not exist (infeasible configurations).
pub(crate) const INFEASIBLE_GREY: RGBColor = RGBColor(190, 190, 190);
/// Colour of cells where a solver failed although the configuration is feasible.
pub(crate) const FAILED_RED: RGBColor = RGBColor(228, 26, 28);

const FONT: &str = "sans-serif";
const TEXT: RGBColor = RGBColor(20, 20, 20);
const SUBTLE: RGBColor = RGBColor(70, 70, 70);

/// One grid cell: a value, or why there is none.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Cell {
    /// The quantity at the cell centre.
    Value(f64),
    /// No such configuration (slack string, no equilibrium, outside the envelope).
    Infeasible,
    /// The configuration is feasible but the method under test found no answer there.
    Failed,
}

impl Cell {
    /// Whether the cell is drawn as a failure: [`Cell::Failed`], or a value that is not finite.
    pub(crate) fn is_failed(self) -> bool {
        match self {
            Cell::Failed => true,
            Cell::Value(v) => !v.is_finite(),
            Cell::Infeasible => false,
        }
    }

    /// The cell's colour on `scale`.
    pub(crate) fn color(self, scale: &ColorScale) -> RGBColor {
        match self {
            Cell::Value(v) if v.is_finite() => scale.color(v),
            Cell::Value(_) | Cell::Failed => FAILED_RED,
            Cell::Infeasible => INFEASIBLE_GREY,
        }
    }
}

/// One axis of the grid: its label (with unit) and range.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Axis {
    pub label: String,
    pub lo: f64,
    pub hi: f64,
}

impl Axis {
    pub(crate) fn new(label: impl Into<String>, lo: f64, hi: f64) -> Axis {
        Axis {
            label: label.into(),
            lo,
            hi,
        }
    }
}

/// `nx x ny` cells covering `x.lo..x.hi` by `y.lo..y.hi`; `cells[j * nx + i]` is column `i`
/// (along x) of row `j` (along y, upwards).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Grid {
    pub x: Axis,
    pub y: Axis,
    pub nx: usize,
    pub ny: usize,
    pub cells: Vec<Cell>,
}

impl Grid {
    /// Evaluate `f(x, y)` at every cell centre.
    pub(crate) fn build(x: Axis, y: Axis, nx: usize, ny: usize, mut f: impl FnMut(f64, f64) -> Cell) -> Grid {
        let mut cells = Vec::with_capacity(nx * ny);
        for j in 0..ny {
            let yc = centre(&y, ny, j);
            for i in 0..nx {
                cells.push(f(centre(&x, nx, i), yc));
            }
        }
        Grid { x, y, nx, ny, cells }
    }

    /// Smallest and largest finite value, if any cell has one.
    pub(crate) fn value_range(&self) -> Option<(f64, f64)> {
        self.values().fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
    }

    /// Largest finite `|value|`, if any cell has one.
    pub(crate) fn max_abs(&self) -> Option<f64> {
        self.values().map(f64::abs).reduce(f64::max)
    }

    fn values(&self) -> impl Iterator<Item = f64> + '_ {
        self.cells.iter().filter_map(|c| match *c {
            Cell::Value(v) if v.is_finite() => Some(v),
            _ => None,
        })
    }

    fn count(&self, which: Cell) -> usize {
        self.cells.iter().filter(|c| **c == which).count()
    }
}

/// Centre of cell `k` of `n` along `axis`.
fn centre(axis: &Axis, n: usize, k: usize) -> f64 {
    axis.lo + (axis.hi - axis.lo) * (k as f64 + 0.5) / n as f64
}

/// Edge `k` (0..=n) of the cells along `axis`.
fn edge(axis: &Axis, n: usize, k: usize) -> f64 {
    axis.lo + (axis.hi - axis.lo) * k as f64 / n as f64
}

/// Everything on one heat-map figure.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct HeatMap {
    pub title: String,
    /// One or two lines under the title (split at `\n`).
    pub subtitle: String,
    /// The colour bar's label, with unit.
    pub value_label: String,
    pub grid: Grid,
    /// Colour range; `None`: the data's range.
    pub scale: Option<ColorScale>,
    /// Overlay polylines in axis coordinates (each a connected piece).
    pub lines: Vec<Vec<(f64, f64)>>,
    /// Legend text of the overlay lines.
    pub line_label: String,
    /// Legend text of the grey cells.
    pub infeasible_label: String,
    /// Legend text of the red cells (shown only if there are any).
    pub failed_label: String,
}

impl HeatMap {
    /// The colour scale used: the given one, or the data's range.
    pub(crate) fn color_scale(&self) -> Option<ColorScale> {
        self.scale
            .or_else(|| self.grid.value_range().map(|(lo, hi)| ColorScale::new(lo, hi)))
    }
}

/// Tick label with a number of decimals suited to ticks spaced about `step` apart, without
/// a "-0".
pub(crate) fn tick_label(v: f64, step: f64) -> String {
    let decimals = if step > 0.0 && step.is_finite() {
        (-(step.log10().floor())).clamp(0.0, 8.0) as usize
    } else {
        2
    };
    let s = format!("{v:.decimals$}");
    if s.trim_start_matches('-').chars().all(|c| c == '0' || c == '.') {
        s.trim_start_matches('-').to_string()
    } else {
        s.replace('-', "\u{2212}")
    }
}

/// The spacing of the `n` (at most) tick marks plotters puts on `lo..hi`.
fn tick_step(lo: f64, hi: f64, n: usize) -> f64 {
    let pts = RangedCoordf64::from(lo..hi).key_points(n);
    match pts.as_slice() {
        [a, b, ..] => b - a,
        _ => (hi - lo).abs(),
    }
}

/// Render `map` as a PNG of [`FIGURE_SIZE`] at `path`.
pub(crate) fn render_png(map: &HeatMap, path: &Path) -> Result<(), PlotError> {
    // Create the file ourselves first, so that the common I/O failures (no such directory,
    // no permission) come back as I/O errors with the path.
    std::fs::File::create(path).map_err(|source| PlotError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let root = BitMapBackend::new(path, FIGURE_SIZE).into_drawing_area();
    draw(map, &root).map_err(|e| PlotError::draw(path, e))?;
    root.present().map_err(|e| PlotError::draw(path, e))
}

/// Draw `map` on `root` (any backend).
pub(crate) fn draw<DB: DrawingBackend>(
    map: &HeatMap,
    root: &DrawingArea<DB, Shift>,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let (w, _) = root.dim_in_pixel();
    let sub_lines: Vec<&str> = map.subtitle.lines().collect();
    let header_h = 44 + 20 * sub_lines.len() as u32;
    let (header, body) = root.split_vertically(header_h);

    let centre_top = Pos::new(HPos::Center, VPos::Top);
    header.draw(&Text::new(
        map.title.as_str(),
        (w as i32 / 2, 12),
        TextStyle::from((FONT, 24).into_font()).color(&TEXT).pos(centre_top),
    ))?;
    for (k, line) in sub_lines.iter().enumerate() {
        header.draw(&Text::new(
            *line,
            (w as i32 / 2, 44 + 20 * k as i32),
            TextStyle::from((FONT, 15).into_font()).color(&SUBTLE).pos(centre_top),
        ))?;
    }

    let side_w = 170;
    let (main, side) = body.split_horizontally(w.saturating_sub(side_w));

    match map.color_scale() {
        Some(scale) => {
            draw_cells(map, &main, &scale)?;
            draw_side(map, &side, &scale)
        }
        None => {
            // Not one cell has a value: still show the axes and the masked cells.
            draw_cells(map, &main, &ColorScale::new(0.0, 1.0))?;
            side.draw(&Text::new(
                "no feasible cell",
                (8, 20),
                TextStyle::from((FONT, 15).into_font()).color(&TEXT),
            ))?;
            Ok(())
        }
    }
}

const TICK_FONT: u32 = 15;
const DESC_FONT: u32 = 17;
const X_LABEL_AREA: u32 = 58;
/// Tick mark length, pixels (labels keep twice this from the axis).
const TICK_SIZE: i32 = 5;
/// The `ab_glyph` text sits about 2 px above the anchor it is centred on: move the y tick
/// labels down by that much so that they line up with their tick marks.
const LABEL_DROP: i32 = 2;
/// Most tick labels per axis.
const N_TICKS: usize = 9;

fn draw_cells<DB: DrawingBackend>(
    map: &HeatMap,
    area: &DrawingArea<DB, Shift>,
    scale: &ColorScale,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let g = &map.grid;
    let (xr, yr) = (g.x.lo..g.x.hi, g.y.lo..g.y.hi);
    let mut chart = ChartBuilder::on(area)
        .margin_top(8)
        .margin_left(12)
        .margin_right(18)
        .margin_bottom(6)
        .x_label_area_size(X_LABEL_AREA)
        .y_label_area_size(78)
        .build_cartesian_2d(xr, yr)?;

    let cells = |pick: fn(Cell) -> bool| {
        (0..g.ny).flat_map(move |j| {
            (0..g.nx).filter_map(move |i| {
                let c = g.cells[j * g.nx + i];
                pick(c).then(|| {
                    Rectangle::new(
                        [
                            (edge(&g.x, g.nx, i), edge(&g.y, g.ny, j)),
                            (edge(&g.x, g.nx, i + 1), edge(&g.y, g.ny, j + 1)),
                        ],
                        c.color(scale).filled(),
                    )
                })
            })
        })
    };
    chart.draw_series(cells(|_| true))?;

    // Overlay lines: a dark casing under a white core reads on every viridis colour and on grey.
    for piece in map.lines.iter().filter(|p| p.len() >= 2) {
        chart.draw_series(LineSeries::new(piece.iter().copied(), BLACK.stroke_width(4)))?;
        chart.draw_series(LineSeries::new(piece.iter().copied(), WHITE.stroke_width(2)))?;
    }
    // Failed cells again on top: they tend to lie along an envelope edge, under its line.
    chart.draw_series(cells(Cell::is_failed))?;

    let (xs, ys) = (tick_step(g.x.lo, g.x.hi, N_TICKS), tick_step(g.y.lo, g.y.hi, N_TICKS));
    let x_fmt = move |v: &f64| tick_label(*v, xs);
    let y_fmt = move |v: &f64| tick_label(*v, ys);
    chart
        .configure_mesh()
        .disable_mesh()
        .x_labels(N_TICKS)
        .y_labels(N_TICKS)
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&y_fmt)
        .x_desc(g.x.label.as_str())
        .y_desc(g.y.label.as_str())
        .label_style((FONT, TICK_FONT).into_font().color(&TEXT))
        .axis_desc_style((FONT, DESC_FONT).into_font().color(&TEXT))
        .axis_style(BLACK.stroke_width(1))
        .set_all_tick_mark_size(TICK_SIZE)
        .y_label_offset(LABEL_DROP)
        .draw()?;

    // Frame the plot area.
    chart.plotting_area().draw(&Rectangle::new(
        [(g.x.lo, g.y.lo), (g.x.hi, g.y.hi)],
        BLACK.stroke_width(1),
    ))?;
    Ok(())
}

/// The colour bar and, under it, the legend of grey (and red) cells and overlay lines.
fn draw_side<DB: DrawingBackend>(
    map: &HeatMap,
    area: &DrawingArea<DB, Shift>,
    scale: &ColorScale,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let g = &map.grid;
    let mut items: Vec<(Swatch, String)> = Vec::new();
    if g.count(Cell::Infeasible) > 0 {
        items.push((Swatch::Box(INFEASIBLE_GREY), map.infeasible_label.clone()));
    }
    // Failed cells can be few and thin (a row along an edge): give their number.
    let failed = g.cells.iter().filter(|c| c.is_failed()).count();
    if failed > 0 {
        let cells = if failed == 1 { "cell" } else { "cells" };
        items.push((
            Swatch::Box(FAILED_RED),
            format!("{}: {failed}\u{a0}{cells}", map.failed_label),
        ));
    }
    if map.lines.iter().any(|p| p.len() >= 2) {
        items.push((Swatch::Line, map.line_label.clone()));
    }
    let style = TextStyle::from((FONT, 14).into_font()).color(&TEXT);
    let (w, h) = area.dim_in_pixel();
    let text_x = 32;
    let max_w = w.saturating_sub(text_x as u32 + 4);
    let mut rows: Vec<Vec<String>> = Vec::with_capacity(items.len());
    for (_, text) in &items {
        rows.push(wrap(text, |s| {
            area.estimate_text_size(s, &style).map(|(tw, _)| tw <= max_w)
        })?);
    }
    let line_h = 18;
    let legend_h: u32 = rows.iter().map(|r| r.len() as u32 * line_h + 8).sum::<u32>() + 6;
    let (bar_area, legend) = area.split_vertically(h.saturating_sub(legend_h.max(X_LABEL_AREA)));

    let mut bar = ChartBuilder::on(&bar_area)
        .margin_top(8)
        .margin_left(34)
        .margin_right(8)
        .margin_bottom(8)
        .set_label_area_size(LabelAreaPosition::Right, 92)
        .build_cartesian_2d(0.0..1.0, scale.lo..scale.hi)?;
    let steps = 256;
    bar.draw_series((0..steps).map(|k| {
        let v0 = scale.lo + (scale.hi - scale.lo) * k as f64 / steps as f64;
        let v1 = scale.lo + (scale.hi - scale.lo) * (k + 1) as f64 / steps as f64;
        Rectangle::new([(0.0, v0), (1.0, v1)], scale.color(0.5 * (v0 + v1)).filled())
    }))?;
    let vs = tick_step(scale.lo, scale.hi, N_TICKS);
    let v_fmt = move |v: &f64| tick_label(*v, vs);
    bar.configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_labels(N_TICKS)
        .y_label_formatter(&v_fmt)
        .y_desc(map.value_label.as_str())
        .label_style((FONT, TICK_FONT).into_font().color(&TEXT))
        .axis_desc_style((FONT, DESC_FONT).into_font().color(&TEXT))
        .set_all_tick_mark_size(TICK_SIZE)
        .y_label_offset(LABEL_DROP)
        .draw()?;
    bar.plotting_area().draw(&Rectangle::new(
        [(0.0, scale.lo), (1.0, scale.hi)],
        BLACK.stroke_width(1),
    ))?;

    let mut y = 6;
    for ((swatch, _), lines) in items.iter().zip(&rows) {
        match swatch {
            Swatch::Box(c) => {
                legend.draw(&Rectangle::new([(6, y + 1), (24, y + 15)], c.filled()))?;
                legend.draw(&Rectangle::new([(6, y + 1), (24, y + 15)], BLACK.stroke_width(1)))?;
            }
            Swatch::Line => {
                legend.draw(&PathElement::new([(4, y + 8), (26, y + 8)], BLACK.stroke_width(4)))?;
                legend.draw(&PathElement::new([(4, y + 8), (26, y + 8)], WHITE.stroke_width(2)))?;
            }
        }
        for l in lines {
            legend.draw(&Text::new(l.as_str(), (text_x, y), style.clone()))?;
            y += line_h as i32;
        }
        y += 8;
    }
    Ok(())
}

#[derive(Debug, Clone, Copy)]
enum Swatch {
    Box(RGBColor),
    Line,
}

/// Split `text` at ASCII spaces (not at no-break spaces) into lines that `fits` (greedy; a
/// single word too long for a line gets a line of its own).
fn wrap<E>(text: &str, mut fits: impl FnMut(&str) -> Result<bool, E>) -> Result<Vec<String>, E> {
    let mut out: Vec<String> = Vec::new();
    let mut cur = String::new();
    for word in text.split(' ').filter(|w| !w.is_empty()) {
        if cur.is_empty() {
            cur.push_str(word);
            continue;
        }
        let longer = format!("{cur} {word}");
        if fits(&longer)? {
            cur = longer;
        } else {
            out.push(std::mem::replace(&mut cur, word.to_string()));
        }
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tick_labels() {
        assert_eq!(tick_label(500.0, 20.0), "500");
        assert_eq!(tick_label(4.5, 0.5), "4.5");
        assert_eq!(tick_label(-0.0001, 0.02), "0.00");
        assert_eq!(tick_label(-0.04, 0.02), "\u{2212}0.04");
        assert!((tick_step(456.0, 668.0, 9) - 50.0).abs() < 1e-9);
        assert!((tick_step(-0.3, 0.3, 9) - 0.1).abs() < 1e-12);
    }

    #[test]
    fn wrap_splits_at_spaces() {
        let by_chars = |s: &str| Ok::<_, ()>(s.chars().count() <= 15);
        assert_eq!(
            wrap("infeasible: a string is slack", by_chars),
            Ok(vec!["infeasible: a".to_string(), "string is slack".into()])
        );
        assert_eq!(wrap("x", by_chars), Ok(vec!["x".to_string()]));
        assert_eq!(wrap("", by_chars), Ok(vec![]));
        assert_eq!(
            wrap("abcdefghij 16\u{a0}cells", by_chars),
            Ok(vec!["abcdefghij".to_string(), "16\u{a0}cells".into()])
        );
    }

    #[test]
    fn grid_centres_and_ranges() {
        let g = Grid::build(Axis::new("x", 0.0, 2.0), Axis::new("y", 10.0, 20.0), 2, 2, |x, y| {
            if x < 1.0 { Cell::Value(x + y) } else { Cell::Infeasible }
        });
        // Centres: x = 0.5, 1.5; y = 12.5, 17.5 (row 0 at the bottom).
        assert_eq!(
            g.cells,
            [Cell::Value(13.0), Cell::Infeasible, Cell::Value(18.0), Cell::Infeasible]
        );
        assert_eq!(g.value_range(), Some((13.0, 18.0)));
        assert_eq!(g.max_abs(), Some(18.0));
    }
}
