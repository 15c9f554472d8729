//! The identification figures as PNG files (plotters' bitmap backend, the embedded font of
//! `vsj-plot`): a [`Figure`] is a grid of [`Panel`]s, each a set of [`Trace`]s on linear or
//! logarithmic axes.
//!
//! [`release_panel`] draws one release test like the paper's Fig. 6 (measured response and
//! the fitted model); [`sweep_figures`] draws the three parts of Fig. 7 / Fig. 8: the time
//! response to the sweep, the spectra of reference and response, and the Bode plot with the
//! fitted low-pass (and, for the joint, eq. (18)).

use std::path::Path;

use plotters::prelude::*;
use serde::Serialize;

use crate::IdentError;
use crate::freq::{FrequencyResponse, Spectrum};
use crate::lowpass::SecondOrder;

/// Blue: measured data (as in the paper's figures).
pub const MEASURED: RGBColor = RGBColor(31, 90, 200);
/// Red: the fitted model.
pub const FITTED: RGBColor = RGBColor(215, 38, 38);
/// Green: a reference model (eq. 18 with identified parameters, or a setpoint).
pub const REFERENCE: RGBColor = RGBColor(40, 150, 60);
/// Grey: secondary data (rejected bands, truth).
pub const GREY: RGBColor = RGBColor(140, 140, 140);

const FONT: &str = "sans-serif";

/// How a trace is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Style {
    /// A solid line.
    Solid,
    /// A dashed line.
    Dashed,
    /// Filled circles at the points.
    Markers,
    /// Hollow circles at the points.
    HollowMarkers,
}

/// One data set in a panel.
#[derive(Debug, Clone)]
pub struct Trace {
    /// Legend text (empty: no legend entry).
    pub label: String,
    /// The points `(x, y)`; non-finite points are skipped.
    pub points: Vec<(f64, f64)>,
    /// Colour.
    pub color: RGBColor,
    /// Line or markers.
    pub style: Style,
}

impl Trace {
    /// A trace from its parts.
    #[must_use]
    pub fn new(label: impl Into<String>, points: Vec<(f64, f64)>, color: RGBColor, style: Style) -> Trace {
        Trace {
            label: label.into(),
            points,
            color,
            style,
        }
    }
}

/// One chart.
#[derive(Debug, Clone, Default)]
pub struct Panel {
    /// Title above the chart.
    pub title: String,
    /// X axis label with unit.
    pub x_label: String,
    /// Y axis label with unit.
    pub y_label: String,
    /// Logarithmic x axis.
    pub log_x: bool,
    /// X range (default: the data's).
    pub x_range: Option<(f64, f64)>,
    /// Y range (default: the data's, with a margin).
    pub y_range: Option<(f64, f64)>,
    /// The data.
    pub traces: Vec<Trace>,
    /// Where the legend goes.
    pub legend: Legend,
}

/// Legend position in a panel.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub enum Legend {
    /// Upper right corner.
    #[default]
    UpperRight,
    /// Lower left corner.
    LowerLeft,
    /// Upper left corner.
    UpperLeft,
    /// Lower right corner.
    LowerRight,
}

/// A figure: panels on a grid.
#[derive(Debug, Clone)]
pub struct Figure {
    /// Caption over the whole figure.
    pub caption: String,
    /// `(rows, columns)`.
    pub grid: (usize, usize),
    /// Size in pixels.
    pub size: (u32, u32),
    /// The panels, row by row.
    pub panels: Vec<Panel>,
}

fn finite(p: &(f64, f64)) -> bool {
    p.0.is_finite() && p.1.is_finite()
}

fn data_range(panel: &Panel) -> ((f64, f64), (f64, f64)) {
    let pts = || panel.traces.iter().flat_map(|t| t.points.iter()).filter(|p| finite(p));
    let pts_x = || pts().filter(|p| !panel.log_x || p.0 > 0.0);
    let (mut x0, mut x1) = pts_x().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.0), b.max(p.0)));
    if let Some(r) = panel.x_range {
        (x0, x1) = r;
    }
    if !(x0.is_finite() && x1.is_finite()) {
        (x0, x1) = if panel.log_x { (0.1, 10.0) } else { (0.0, 1.0) };
    }
    if x1 <= x0 {
        x1 = if panel.log_x { x0 * 10.0 } else { x0 + 1.0 };
    }
    let in_x = |p: &&(f64, f64)| p.0 >= x0 && p.0 <= x1;
    let (mut y0, mut y1) = pts()
        .filter(in_x)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.1), b.max(p.1)));
    if let Some(r) = panel.y_range {
        (y0, y1) = r;
    } else if y0.is_finite() && y1.is_finite() {
        let m = 0.06 * (y1 - y0).max(1e-9);
        (y0, y1) = (y0 - m, y1 + m);
    } else {
        (y0, y1) = (-1.0, 1.0);
    }
    if y1 <= y0 {
        (y0, y1) = (y0 - 1.0, y1 + 1.0);
    }
    ((x0, x1), (y0, y1))
}

macro_rules! draw_panel {
    ($area:expr, $panel:expr, $xspec:expr, $yr:expr, $map_err:expr) => {{
        let panel: &Panel = $panel;
        let mut chart = ChartBuilder::on($area)
            .caption(&panel.title, (FONT, 19))
            .margin(12)
            .x_label_area_size(44)
            .y_label_area_size(64)
            .build_cartesian_2d($xspec, $yr.0..$yr.1)
            .map_err($map_err)?;
        chart
            .configure_mesh()
            .x_desc(panel.x_label.as_str())
            .y_desc(panel.y_label.as_str())
            .label_style((FONT, 14))
            .axis_desc_style((FONT, 15))
            .light_line_style(RGBColor(235, 235, 235))
            .bold_line_style(RGBColor(205, 205, 205))
            .draw()
            .map_err($map_err)?;
        let mut any_label = false;
        for t in &panel.traces {
            let pts: Vec<(f64, f64)> = t.points.iter().copied().filter(finite).collect();
            let color = t.color;
            let legend = move |(x, y): (i32, i32)| PathElement::new(vec![(x, y), (x + 22, y)], color.stroke_width(2));
            match t.style {
                Style::Solid => {
                    let s = chart
                        .draw_series(LineSeries::new(pts, color.stroke_width(2)))
                        .map_err($map_err)?;
                    if !t.label.is_empty() {
                        s.label(t.label.as_str()).legend(legend);
                    }
                }
                Style::Dashed => {
                    let s = chart
                        .draw_series(DashedLineSeries::new(pts, 8, 5, color.stroke_width(2)))
                        .map_err($map_err)?;
                    if !t.label.is_empty() {
                        s.label(t.label.as_str()).legend(legend);
                    }
                }
                Style::Markers | Style::HollowMarkers => {
                    let filled = t.style == Style::Markers;
                    let style = if filled { color.filled() } else { color.stroke_width(1) };
                    let s = chart
                        .draw_series(pts.iter().map(|&p| Circle::new(p, 3, style)))
                        .map_err($map_err)?;
                    if !t.label.is_empty() {
                        s.label(t.label.as_str())
                            .legend(move |(x, y)| Circle::new((x + 11, y), 3, style));
                    }
                }
            }
            any_label |= !t.label.is_empty();
        }
        if any_label {
            chart
                .configure_series_labels()
                .position(match panel.legend {
                    Legend::UpperRight => SeriesLabelPosition::UpperRight,
                    Legend::LowerLeft => SeriesLabelPosition::LowerLeft,
                    Legend::UpperLeft => SeriesLabelPosition::UpperLeft,
                    Legend::LowerRight => SeriesLabelPosition::LowerRight,
                })
                .label_font((FONT, 14))
                .background_style(WHITE.mix(0.85))
                .border_style(RGBColor(160, 160, 160))
                .draw()
                .map_err($map_err)?;
        }
    }};
}

/// Draw `fig` into a PNG at `path`.
pub fn render(fig: &Figure, path: &Path) -> Result<(), IdentError> {
    vsj_plot::register_font().map_err(|e| IdentError::Plot {
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    let err = |e: &dyn std::fmt::Display| IdentError::Plot {
        path: path.display().to_string(),
        message: e.to_string(),
    };
    let root = BitMapBackend::new(path, fig.size).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let body = if fig.caption.is_empty() {
        root.clone()
    } else {
        root.titled(&fig.caption, (FONT, 22)).map_err(|e| err(&e))?
    };
    let areas = body.split_evenly(fig.grid);
    for (area, panel) in areas.iter().zip(&fig.panels) {
        let (xr, yr) = data_range(panel);
        let map_err = |e: DrawingAreaErrorKind<_>| err(&e);
        if panel.log_x {
            draw_panel!(area, panel, (xr.0..xr.1).log_scale(), yr, map_err);
        } else {
            draw_panel!(area, panel, xr.0..xr.1, yr, map_err);
        }
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

/// One release test like the paper's Fig. 6: the measured joint angle and the fitted
/// model after the release, in degrees over seconds since the release.
#[must_use]
pub fn release_panel(title: &str, t: &[f64], measured: &[f64], fitted: &[f64]) -> Panel {
    let deg = |v: &[f64]| -> Vec<(f64, f64)> { t.iter().zip(v).map(|(&t, &v)| (t, v.to_degrees())).collect() };
    Panel {
        title: title.to_string(),
        x_label: "time since release (s)".into(),
        y_label: "joint angle θ_j (deg)".into(),
        traces: vec![
            Trace::new("measured", deg(measured), MEASURED, Style::Solid),
            Trace::new("fitted eq. (18)", deg(fitted), FITTED, Style::Dashed),
        ],
        ..Panel::default()
    }
}

/// What a sweep figure shows: names and units of the signals.
#[derive(Debug, Clone)]
pub struct SweepLabels {
    /// Figure caption prefix, e.g. `"Motor A response"`.
    pub what: String,
    /// The reference signal's name with unit, e.g. `"θ_A ref (rad)"`.
    pub reference: String,
    /// The response's name with unit.
    pub response: String,
    /// Unit of both signals for the spectra, e.g. `"rad"`.
    pub unit: String,
}

/// The data of the three sweep figures.
#[derive(Debug, Clone)]
pub struct SweepPlotData<'a> {
    /// Sample times, s.
    pub t: &'a [f64],
    /// Reference (input), about its base value.
    pub u: &'a [f64],
    /// Response (output), about the same base.
    pub y: &'a [f64],
    /// Their spectra.
    pub u_spectrum: &'a Spectrum,
    /// Response spectrum.
    pub y_spectrum: &'a Spectrum,
    /// The frequency response.
    pub fr: &'a FrequencyResponse,
    /// The fitted low-pass.
    pub fit: &'a SecondOrder,
    /// A reference model to draw beside it (eq. 18), with its legend text.
    pub model: Option<(&'a SecondOrder, String)>,
    /// Frequency axis range, Hz.
    pub band_hz: (f64, f64),
    /// Convert signal values for display (e.g. rad to deg) with this factor.
    pub display_scale: f64,
}

/// Fig. 7 / Fig. 8: (a) time response, (b) spectra, (c) Bode plot. Written to
/// `<prefix>_time.png`, `<prefix>_spectra.png`, `<prefix>_bode.png` in `dir`; returns the
/// file names.
pub fn sweep_figures(
    dir: &Path,
    prefix: &str,
    labels: &SweepLabels,
    d: &SweepPlotData<'_>,
) -> Result<Vec<String>, IdentError> {
    let k = d.display_scale;
    let series = |v: &[f64]| -> Vec<(f64, f64)> { d.t.iter().zip(v).map(|(&t, &v)| (t, v * k)).collect() };
    let t_end = d.t.last().copied().unwrap_or(1.0);
    let time = Figure {
        caption: format!("{} to the {}..{} Hz sweep", labels.what, d.band_hz.0, d.band_hz.1),
        grid: (2, 1),
        size: (1100, 800),
        panels: vec![
            Panel {
                title: "reference".into(),
                x_label: "time (s)".into(),
                y_label: labels.reference.clone(),
                x_range: Some((0.0, t_end)),
                traces: vec![Trace::new("", series(d.u), MEASURED, Style::Solid)],
                ..Panel::default()
            },
            Panel {
                title: "response".into(),
                x_label: "time (s)".into(),
                y_label: labels.response.clone(),
                x_range: Some((0.0, t_end)),
                traces: vec![Trace::new("", series(d.y), FITTED, Style::Solid)],
                ..Panel::default()
            },
        ],
    };
    let spec = |s: &Spectrum| -> Vec<(f64, f64)> {
        s.freq_hz
            .iter()
            .zip(&s.amplitude)
            .filter(|(f, a)| **f > 0.0 && **a > 0.0)
            .map(|(&f, &a)| (f, 20.0 * (a * k).log10()))
            .collect()
    };
    let (f_lo, f_hi) = (
        d.band_hz.0 * 0.5,
        (d.band_hz.1 * 2.0).min(d.u_spectrum.freq_hz.last().copied().unwrap_or(500.0)),
    );
    let spectra = Figure {
        caption: format!("{}: spectra of reference and response", labels.what),
        grid: (1, 1),
        size: (1100, 700),
        panels: vec![Panel {
            title: "single-sided amplitude spectrum (DFT of the whole record)".into(),
            x_label: "frequency (Hz)".into(),
            y_label: format!("amplitude (dB re 1 {})", labels.unit),
            log_x: true,
            x_range: Some((f_lo, f_hi)),
            traces: vec![
                Trace::new("reference", spec(d.u_spectrum), MEASURED, Style::Solid),
                Trace::new("response", spec(d.y_spectrum), FITTED, Style::Solid),
            ],
            legend: Legend::LowerLeft,
            ..Panel::default()
        }],
    };
    let phases = d.fr.phase_deg_unwrapped();
    let (mut mag_ok, mut mag_bad, mut ph_ok, mut ph_bad) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for (p, ph) in d.fr.points.iter().zip(&phases) {
        if p.freq_hz < f_lo || p.freq_hz > f_hi {
            continue;
        }
        if p.valid {
            mag_ok.push((p.freq_hz, p.magnitude_db()));
            ph_ok.push((p.freq_hz, *ph));
        } else {
            mag_bad.push((p.freq_hz, p.magnitude_db()));
            ph_bad.push((p.freq_hz, *ph));
        }
    }
    // The measured phase may start a turn away from the model's; shift it to match at the
    // first valid band.
    if let Some(&(f0, p0)) = ph_ok.first() {
        let turn = 360.0 * ((p0 - d.fit.phase_deg(f0)) / 360.0).round();
        for p in ph_ok.iter_mut().chain(ph_bad.iter_mut()) {
            p.1 -= turn;
        }
    }
    let grid: Vec<f64> = (0..400)
        .map(|i| f_lo * (f_hi / f_lo).powf(f64::from(i) / 399.0))
        .collect();
    let curve = |m: &SecondOrder, phase: bool| -> Vec<(f64, f64)> {
        grid.iter()
            .map(|&f| (f, if phase { m.phase_deg(f) } else { m.magnitude_db(f) }))
            .collect()
    };
    let fit_label = format!(
        "2nd-order fit: f_n {:.1} Hz, δ {:.2}, cut-off {:.1} Hz",
        d.fit.natural_hz(),
        d.fit.delta,
        d.fit.cutoff_hz()
    );
    let mut mag = vec![
        Trace::new("measured", mag_ok, MEASURED, Style::Markers),
        Trace::new("rejected bands", mag_bad, GREY, Style::HollowMarkers),
        Trace::new(fit_label, curve(d.fit, false), FITTED, Style::Solid),
    ];
    let mut ph = vec![
        Trace::new("measured", ph_ok, MEASURED, Style::Markers),
        Trace::new("", ph_bad, GREY, Style::HollowMarkers),
        Trace::new("", curve(d.fit, true), FITTED, Style::Solid),
    ];
    if let Some((m, label)) = &d.model {
        mag.push(Trace::new(label.clone(), curve(m, false), REFERENCE, Style::Dashed));
        ph.push(Trace::new("", curve(m, true), REFERENCE, Style::Dashed));
    }
    let mag_min = mag
        .iter()
        .flat_map(|t| t.points.iter())
        .filter(|p| p.1.is_finite())
        .map(|p| p.1)
        .fold(f64::INFINITY, f64::min);
    let mag_max = mag
        .iter()
        .flat_map(|t| t.points.iter())
        .filter(|p| p.1.is_finite())
        .map(|p| p.1)
        .fold(f64::NEG_INFINITY, f64::max);
    let bode = Figure {
        caption: format!("{}: Bode plot", labels.what),
        grid: (2, 1),
        size: (1100, 900),
        panels: vec![
            Panel {
                title: "magnitude".into(),
                x_label: "frequency (Hz)".into(),
                y_label: "|H| (dB)".into(),
                log_x: true,
                x_range: Some((f_lo, f_hi)),
                y_range: Some(((mag_min - 2.0).max(-60.0), mag_max + 2.0)),
                traces: mag,
                legend: Legend::LowerLeft,
            },
            Panel {
                title: "phase".into(),
                x_label: "frequency (Hz)".into(),
                y_label: "arg H (deg)".into(),
                log_x: true,
                x_range: Some((f_lo, f_hi)),
                traces: ph,
                legend: Legend::LowerLeft,
                ..Panel::default()
            },
        ],
    };
    let names = [
        format!("{prefix}_time.png"),
        format!("{prefix}_spectra.png"),
        format!("{prefix}_bode.png"),
    ];
    for (fig, name) in [time, spectra, bode].iter().zip(&names) {
        render(fig, &dir.join(name))?;
    }
    Ok(names.to_vec())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn png_size(path: &Path) -> (u32, u32) {
        let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).expect("png")));
        let reader = decoder.read_info().expect("png header");
        let info = reader.info();
        (info.width, info.height)
    }

    #[test]
    fn figures_render_to_png() {
        let dir = std::env::temp_dir().join(format!("vsj-ident-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let t: Vec<f64> = (0..500).map(|i| f64::from(i) * 1e-3).collect();
        let y: Vec<f64> = t.iter().map(|t| 0.17 * (-5.0 * t).exp() * (50.0 * t).cos()).collect();
        let fig = Figure {
            caption: "release".into(),
            grid: (1, 2),
            size: (1200, 500),
            panels: vec![
                release_panel("k 7", &t, &y, &y),
                Panel {
                    title: "log".into(),
                    log_x: true,
                    traces: vec![Trace::new(
                        "m",
                        vec![(0.1, 1.0), (1.0, 0.0), (10.0, -3.0), (0.0, 5.0)],
                        MEASURED,
                        Style::Markers,
                    )],
                    ..Panel::default()
                },
            ],
        };
        let p = dir.join("fig.png");
        render(&fig, &p).expect("render");
        assert_eq!(png_size(&p), (1200, 500));
        std::fs::remove_dir_all(&dir).expect("cleanup");
    }
}
