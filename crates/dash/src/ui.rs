//! Drawing: `impl Widget for &App`, one `render_*` function per panel.
//!
//! Laid out for 80x24 first: a header line, the safety banner when vsj-io's safety
//! state is not `normal` (or the arm question), the joint chart beside the stiffness
//! numbers, motors beside loop and link health, processes beside the event log, and
//! the key help at the bottom. From 100x30 on, the processes table gains columns, the
//! motors and loop panels show the status bits by name, the safety state and the link
//! counters, and (from 120 columns) a stiffness chart joins the joint chart. Below
//! 64x18 a compact text view remains. Once no frame arrived for 100 ms, the rate,
//! latencies and motor readings are marked stale.
//! In ASCII mode every cell is plain ASCII: borders are `+-|`, the charts use
//! [`Marker::Dot`], and whatever a widget still draws outside ASCII (axis lines) is
//! replaced after rendering.

use ratatui::buffer::Buffer;
use ratatui::layout::{Alignment, Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::symbols::{self, Marker};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Axis, Block, Cell, Chart, Clear, Dataset, GraphType, Paragraph, Row, Table, Widget, Wrap};
use vsj_bus::PortState;

use crate::app::{App, Banner, Link, SendState, Severity, TAUT_FORCE_N, clock_utc, short_id, tidy};
use crate::safety;
use vsj_bus::{SafetyState, StiffnessEstimate};

const HEADER_STYLE: Style = Style::new().fg(Color::Black).bg(Color::Cyan);
const HEADER_NAME_STYLE: Style = Style::new()
    .fg(Color::Black)
    .bg(Color::Cyan)
    .add_modifier(Modifier::BOLD);
const LIVE_STYLE: Style = Style::new()
    .fg(Color::Black)
    .bg(Color::Green)
    .add_modifier(Modifier::BOLD);
const STALE_STYLE: Style = Style::new()
    .fg(Color::White)
    .bg(Color::Red)
    .add_modifier(Modifier::BOLD);
const TITLE_STYLE: Style = Style::new().add_modifier(Modifier::BOLD);
const LABEL_STYLE: Style = Style::new().fg(Color::DarkGray);
const VALUE_STYLE: Style = Style::new();
const OK_STYLE: Style = Style::new().fg(Color::Green);
const WARN_STYLE: Style = Style::new().fg(Color::Yellow);
const BAD_STYLE: Style = Style::new().fg(Color::Red).add_modifier(Modifier::BOLD);
const KEY_STYLE: Style = Style::new().add_modifier(Modifier::BOLD);
const HELP_STYLE: Style = Style::new().fg(Color::DarkGray);
const BORDER_STYLE: Style = Style::new().fg(Color::DarkGray);
const STALE_BORDER_STYLE: Style = Style::new().fg(Color::Red);
const BANNER_ERROR_STYLE: Style = Style::new()
    .fg(Color::White)
    .bg(Color::Red)
    .add_modifier(Modifier::BOLD);
const BANNER_WARN_STYLE: Style = Style::new()
    .fg(Color::Black)
    .bg(Color::Yellow)
    .add_modifier(Modifier::BOLD);
const THETA_COLOR: Color = Color::Cyan;
const SETPOINT_COLOR: Color = Color::Yellow;
const K_COMMANDED_COLOR: Color = Color::Yellow;
const K_FORCE_COLOR: Color = Color::Green;
const K_POSITION_COLOR: Color = Color::Magenta;
const K_ONLINE_COLOR: Color = Color::LightBlue;
const K_TRUTH_COLOR: Color = Color::White;

/// Below this size only the compact text view is drawn.
const FULL_MIN: (u16, u16) = (64, 18);
/// From this size on, the wide layout (more columns and rows).
const WIDE_MIN: (u16, u16) = (100, 30);
/// From this size on, a stiffness chart beside the joint chart.
const STIFFNESS_CHART_MIN: (u16, u16) = (120, 30);

/// ASCII borders.
const ASCII_BORDER: symbols::border::Set<'static> = symbols::border::Set {
    top_left: "+",
    top_right: "+",
    bottom_left: "+",
    bottom_right: "+",
    vertical_left: "|",
    vertical_right: "|",
    horizontal_top: "-",
    horizontal_bottom: "-",
};

impl Widget for &App {
    fn render(self, area: Rect, buf: &mut Buffer) {
        if area.is_empty() {
            return;
        }
        Clear.render(area, buf);
        if area.width < FULL_MIN.0 || area.height < FULL_MIN.1 {
            render_compact(self, area, buf);
        } else {
            render_full(self, area, buf);
        }
        if self.config.ascii {
            asciify(area, buf);
        }
    }
}

fn render_full(app: &App, area: Rect, buf: &mut Buffer) {
    let wide = area.width >= WIDE_MIN.0 && area.height >= WIDE_MIN.1;
    let stiffness_chart = area.width >= STIFFNESS_CHART_MIN.0 && area.height >= STIFFNESS_CHART_MIN.1;
    let side = if area.width >= WIDE_MIN.0 { 42 } else { 34 };
    let control_h = u16::from(app.control.is_some());
    let banner = app.banner();
    let banner_h = u16::from(banner.is_some());
    let mid_h = if wide { 8 } else { 6 };
    let [header, banner_area, top, mid, bottom, control, help] = Layout::vertical([
        Constraint::Length(1),
        Constraint::Length(banner_h),
        Constraint::Fill(1),
        Constraint::Length(mid_h),
        Constraint::Fill(1),
        Constraint::Length(control_h),
        Constraint::Length(1),
    ])
    .areas(area);
    let [top_left, top_right] = Layout::horizontal([Constraint::Fill(1), Constraint::Length(side)]).areas(top);
    let [mid_left, mid_right] = Layout::horizontal([Constraint::Fill(1), Constraint::Length(side)]).areas(mid);
    let processes_w = if wide { 56 } else { 42 };
    let [bottom_left, bottom_right] =
        Layout::horizontal([Constraint::Length(processes_w), Constraint::Fill(1)]).areas(bottom);

    render_header(app, header, buf);
    if let Some(b) = &banner {
        render_banner_line(b, banner_area, buf);
    }
    if stiffness_chart {
        let [joint, stiffness] = Layout::horizontal([Constraint::Fill(3), Constraint::Fill(2)]).areas(top_left);
        render_joint(app, joint, buf);
        render_stiffness_chart(app, stiffness, buf);
    } else {
        render_joint(app, top_left, buf);
    }
    render_stiffness(app, top_right, buf);
    render_motors(app, mid_left, buf);
    render_loop(app, mid_right, buf);
    render_processes(app, bottom_left, buf);
    render_events(app, bottom_right, buf);
    render_control(app, control, buf);
    render_help(app, help, buf);
    if app.stale() {
        render_stale(app, top.union(mid), buf);
    }
}

/// A bordered block in the dashboard's style.
fn block<'a>(app: &App, title: impl Into<Line<'a>>) -> Block<'a> {
    let b = Block::bordered()
        .border_style(BORDER_STYLE)
        .title(title.into().style(TITLE_STYLE));
    if app.config.ascii {
        b.border_set(ASCII_BORDER)
    } else {
        b
    }
}

fn label(s: &str) -> Span<'_> {
    Span::styled(s, LABEL_STYLE)
}

fn value(s: String) -> Span<'static> {
    Span::styled(s, VALUE_STYLE)
}

fn opt(v: Option<f64>, f: impl Fn(f64) -> String) -> String {
    v.filter(|x| x.is_finite()).map_or_else(|| "-".to_owned(), f)
}

/// The header: name, instance, link state, sequence number, hold, modes, clock.
pub fn render_header(app: &App, area: Rect, buf: &mut Buffer) {
    if area.is_empty() {
        return;
    }
    buf.set_style(area, HEADER_STYLE);
    let (state, style) = match app.link {
        Link::Live => (" LIVE ", LIVE_STYLE),
        Link::Waiting => (" WAITING ", STALE_STYLE),
        Link::Stale { .. } => (" STALE ", STALE_STYLE),
    };
    let mut spans = vec![
        Span::styled(" vsj-dash ", HEADER_NAME_STYLE),
        Span::styled(format!(" {} ", app.config.instance), HEADER_STYLE),
        Span::styled(state, style),
    ];
    if app.replay.is_some() {
        spans.push(Span::styled(" REPLAY ", STALE_STYLE));
    }
    if let Some(s) = app.sensor {
        spans.push(Span::styled(format!("  seq {}", s.seq), HEADER_STYLE));
    }
    match app.hold_active() {
        Some(true) => spans.push(Span::styled("  HOLD ", STALE_STYLE)),
        Some(false) => spans.push(Span::styled("  hold off", HEADER_STYLE)),
        None => {}
    }
    if let Some(s) = app.safety_state()
        && s != SafetyState::Normal
    {
        spans.push(Span::raw(" "));
        spans.push(Span::styled(format!(" {} ", s.name().to_uppercase()), STALE_STYLE));
    }
    if app.paused() {
        spans.push(Span::styled("  PAUSED", HEADER_NAME_STYLE));
    }
    spans.push(Span::styled(
        if app.control.is_some() {
            "  CONTROL"
        } else {
            "  read-only"
        },
        HEADER_STYLE,
    ));
    let line = Line::from(spans);
    let left = line.width();
    line.render(area, buf);
    let clock = format!("{}Z ", clock_utc(app.wall_ms));
    if usize::from(area.width) > left + clock.len() {
        Line::from(Span::styled(clock, HEADER_STYLE))
            .alignment(Alignment::Right)
            .render(area, buf);
    }
}

/// The visible time window of the charts: `[end - window, end]`, s.
fn window(app: &App) -> [f64; 2] {
    let end = app.shown_charts().end_s;
    [end - app.config.window_s, end]
}

/// y bounds that hold the visible points of `series`, padded, at least `min_span` tall.
fn y_bounds(series: &[&[(f64, f64)]], x: [f64; 2], min_span: f64) -> [f64; 2] {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for s in series {
        let start = s.partition_point(|p| p.0 < x[0]);
        for &(_, v) in &s[start..] {
            lo = lo.min(v);
            hi = hi.max(v);
        }
    }
    if !lo.is_finite() || !hi.is_finite() {
        return [-min_span / 2.0, min_span / 2.0];
    }
    let pad = ((hi - lo) * 0.1).max(1e-9);
    let (mut lo, mut hi) = (lo - pad, hi + pad);
    if hi - lo < min_span {
        let mid = 0.5 * (lo + hi);
        lo = mid - min_span / 2.0;
        hi = mid + min_span / 2.0;
    }
    [lo, hi]
}

/// Three y labels: bottom, middle, top, with as many decimals as the span needs.
fn y_labels(b: [f64; 2]) -> [String; 3] {
    let span = b[1] - b[0];
    let d = if span < 1.0 {
        2
    } else if span < 10.0 {
        1
    } else {
        0
    };
    [b[0], 0.5 * (b[0] + b[1]), b[1]].map(|v| {
        let s = format!("{v:.d$}");
        // No "-0.0": a label that rounds to zero has no sign.
        match s.strip_prefix('-') {
            Some(rest) if rest.bytes().all(|c| c == b'0' || c == b'.') => rest.to_owned(),
            _ => s,
        }
    })
}

fn marker(app: &App) -> Marker {
    if app.config.ascii { Marker::Dot } else { Marker::Braille }
}

fn x_axis(app: &App, inner_height: u16) -> Axis<'static> {
    let axis = Axis::default().bounds(window(app)).style(LABEL_STYLE);
    if inner_height >= 8 {
        let w = app.config.window_s;
        axis.labels([format!("-{w:.0}s"), format!("-{:.0}s", w / 2.0), "now".to_owned()])
    } else {
        axis
    }
}

/// Joint angle and its setpoint over the window.
pub fn render_joint(app: &App, area: Rect, buf: &mut Buffer) {
    if area.is_empty() {
        return;
    }
    let theta = app.sensor.map(|s| tidy(s.theta_j.to_degrees(), 2));
    let sp = app.active.map(|a| tidy(a.theta_j.to_degrees(), 2));
    let title = Line::from(vec![
        Span::styled(" Joint ", TITLE_STYLE),
        Span::styled(opt(theta, |v| format!("{v:+.2} deg")), Style::new().fg(THETA_COLOR)),
        Span::raw("  "),
        Span::styled(
            format!("sp {}", opt(sp, |v| format!("{v:+.2} deg"))),
            Style::new().fg(SETPOINT_COLOR),
        ),
        Span::styled(format!("  {:.0} s ", app.config.window_s), LABEL_STYLE),
    ]);
    let b = block(app, title);
    let inner = b.inner(area);
    let charts = app.shown_charts();
    let x = window(app);
    let y = y_bounds(&[charts.theta_deg.points(), charts.setpoint_deg.points()], x, 2.0);
    let datasets = vec![
        Dataset::default()
            .name("setpoint")
            .marker(marker(app))
            .graph_type(GraphType::Line)
            .style(Style::new().fg(SETPOINT_COLOR))
            .data(charts.setpoint_deg.points()),
        Dataset::default()
            .name("joint")
            .marker(marker(app))
            .graph_type(GraphType::Line)
            .style(Style::new().fg(THETA_COLOR))
            .data(charts.theta_deg.points()),
    ];
    Chart::new(datasets)
        .block(b)
        .legend_position(None)
        .x_axis(x_axis(app, inner.height))
        .y_axis(Axis::default().bounds(y).labels(y_labels(y)).style(LABEL_STYLE))
        .render(area, buf);
}

/// Commanded stiffness, the estimates and the truth over the window (wide layout).
pub fn render_stiffness_chart(app: &App, area: Rect, buf: &mut Buffer) {
    if area.is_empty() {
        return;
    }
    let b = block(app, " Stiffness N m/rad ");
    let inner = b.inner(area);
    let c = app.shown_charts();
    let x = window(app);
    let all = [
        (c.k_commanded.points(), K_COMMANDED_COLOR, "commanded"),
        (c.k_force.points(), K_FORCE_COLOR, "force"),
        (c.k_position.points(), K_POSITION_COLOR, "position"),
        (c.k_online.points(), K_ONLINE_COLOR, "online"),
        (c.k_truth.points(), K_TRUTH_COLOR, "truth"),
    ];
    let y = y_bounds(&all.map(|(p, _, _)| p), x, 0.5);
    let datasets = all
        .iter()
        .map(|(p, color, name)| {
            Dataset::default()
                .name(*name)
                .marker(marker(app))
                .graph_type(GraphType::Line)
                .style(Style::new().fg(*color))
                .data(p)
        })
        .collect();
    Chart::new(datasets)
        .block(b)
        .legend_position(None)
        .x_axis(x_axis(app, inner.height))
        .y_axis(Axis::default().bounds(y).labels(y_labels(y)).style(LABEL_STYLE))
        .render(area, buf);
}

/// Stiffness numbers: commanded, each estimate with its validity, the truth, the
/// feasible range.
pub fn render_stiffness(app: &App, area: Rect, buf: &mut Buffer) {
    if area.is_empty() {
        return;
    }
    let k = app.stiffness;
    let est = |v: Option<(f64, f64, bool)>, color: Color| -> Vec<Span<'static>> {
        match v {
            Some((x, sd, true)) => vec![
                Span::styled(format!("{x:8.3}"), Style::new().fg(color)),
                Span::raw(format!(" ±{sd:6.3}")),
                Span::styled("  valid", OK_STYLE),
            ],
            Some((_, _, false)) => vec![
                Span::raw(format!("{:>8}", "-")),
                Span::raw(format!("{:8}", "")),
                Span::styled("  invalid", WARN_STYLE),
            ],
            None => vec![Span::raw(format!("{:>8}", "-"))],
        }
    };
    let pick = |f: fn(&StiffnessEstimate) -> (f64, f64), bit: u32| {
        k.map(|k| {
            let (v, sd) = f(&k);
            (v, sd, k.valid & bit != 0)
        })
    };
    let line = |name: &'static str, mut rest: Vec<Span<'static>>| {
        let mut spans = vec![label(name)];
        spans.append(&mut rest);
        Line::from(spans)
    };
    let commanded = app.active.map(|a| a.stiffness);
    let truth = app.truth_live().map(|t| t.stiffness);
    let feasible = app.active.and_then(|a| a.feasible);
    let lines = vec![
        line(
            "commanded ",
            vec![Span::styled(
                format!("{:>8}", opt(commanded, |v| format!("{v:.3}"))),
                Style::new().fg(K_COMMANDED_COLOR),
            )],
        ),
        line(
            "force     ",
            est(
                pick(
                    |k| (k.force_model, k.force_model_std),
                    StiffnessEstimate::FORCE_MODEL_VALID,
                ),
                K_FORCE_COLOR,
            ),
        ),
        line(
            "position  ",
            est(
                pick(
                    |k| (k.position_model, k.position_model_std),
                    StiffnessEstimate::POSITION_MODEL_VALID,
                ),
                K_POSITION_COLOR,
            ),
        ),
        line("online    ", {
            let mut spans = est(
                pick(|k| (k.online, k.online_std), StiffnessEstimate::ONLINE_VALID),
                K_ONLINE_COLOR,
            );
            if let Some(k) = k.filter(|k| k.valid & StiffnessEstimate::ONLINE_VALID == 0) {
                spans.push(Span::raw(format!(" ({})", k.online_state_name())));
            }
            spans
        }),
        line(
            "rig file  ",
            vec![Span::raw(app.rig_file.as_ref().map_or("-".to_string(), |(_, f)| {
                let name = std::path::Path::new(&f.path)
                    .file_name()
                    .map_or(f.path.clone(), |n| n.to_string_lossy().into_owned());
                match &f.calibrated {
                    Some(at) => format!("{name} (calibrated {at})"),
                    None => format!("{name} (not calibrated)"),
                }
            }))],
        ),
        line(
            "sim truth ",
            vec![Span::styled(
                format!("{:>8}", opt(truth, |v| format!("{v:.3}"))),
                Style::new().fg(K_TRUTH_COLOR),
            )],
        ),
        line(
            "feasible  ",
            vec![value(match feasible {
                Some((lo, hi)) => format!("{lo:.2}..{hi:.2}"),
                None => "-".to_owned(),
            })],
        ),
    ];
    Paragraph::new(lines)
        .block(block(app, " Stiffness N m/rad "))
        .render(area, buf);
}

/// Motor angles against their references, torques, string forces and tautness.
pub fn render_motors(app: &App, area: Rect, buf: &mut Buffer) {
    if area.is_empty() {
        return;
    }
    let wide = area.width >= 56;
    let s = app.sensor;
    let r = app.reference;
    let row =
        |name: &'static str, th: Option<f64>, re: Option<f64>, om: Option<f64>, tq: Option<f64>, f: Option<f64>| {
            let taut = f.map(|f| f > TAUT_FORCE_N);
            let mut cells = vec![
                Cell::from(name).style(TITLE_STYLE),
                Cell::from(opt(th, |v| format!("{v:+9.3}"))),
                Cell::from(opt(re, |v| format!("{v:+9.3}"))).style(Style::new().fg(SETPOINT_COLOR)),
            ];
            if wide {
                cells.push(Cell::from(opt(om, |v| format!("{v:+8.2}"))));
            }
            cells.push(Cell::from(opt(tq, |v| format!("{v:+8.4}"))));
            cells.push(Cell::from(opt(f, |v| format!("{v:7.2}"))));
            cells.push(match taut {
                Some(true) => Cell::from("taut").style(OK_STYLE),
                Some(false) => Cell::from("SLACK").style(BAD_STYLE),
                None => Cell::from(""),
            });
            Row::new(cells)
        };
    let mut header = vec!["", "angle", "ref"];
    let mut widths = vec![Constraint::Length(1), Constraint::Length(9), Constraint::Length(9)];
    if wide {
        header.push("omega");
        widths.push(Constraint::Length(8));
    }
    header.extend(["torque", "force", ""]);
    widths.extend([Constraint::Length(8), Constraint::Length(7), Constraint::Length(5)]);
    let rows = vec![
        row(
            "A",
            s.map(|s| s.theta_a),
            r.map(|r| r.theta_a_ref),
            s.map(|s| s.omega_a),
            s.map(|s| s.torque_a),
            s.map(|s| s.force_a),
        ),
        row(
            "B",
            s.map(|s| s.theta_b),
            r.map(|r| r.theta_b_ref),
            s.map(|s| s.omega_b),
            s.map(|s| s.torque_b),
            s.map(|s| s.force_b),
        ),
    ];
    let header = Row::new(header.into_iter().map(|h| Cell::from(h).style(LABEL_STYLE)));
    let fresh = app.freshness();
    let title = match fresh.label() {
        Some(stale) if s.is_some() => Line::from(vec![
            Span::styled(" Motors ", TITLE_STYLE),
            Span::styled(format!(" {} ", stale.to_uppercase()), BAD_STYLE),
        ]),
        _ => Line::from(" Motors  rad, rad/s, N m, N "),
    };
    let table = Table::new(rows, widths)
        .header(header)
        .column_spacing(1)
        .block(block(app, title));
    Widget::render(&table, area, buf);
    // The status bits by name, when there is room (the wide layout).
    let inner = block(app, "").inner(area);
    if inner.height >= 6
        && let Some(s) = s
    {
        let valid = if s.readings_valid() {
            Span::styled("", VALUE_STYLE)
        } else {
            Span::styled("  READINGS INVALID", BAD_STYLE)
        };
        let rig = Line::from(vec![label("  rig "), value(safety::rig_flag_names(s.rig_flags)), valid]);
        rig.render(Rect::new(inner.x, inner.y + 4, inner.width, 1), buf);
        let io = Line::from(vec![label("  io  "), value(safety::io_flag_names(s.io_flags))]);
        io.render(Rect::new(inner.x, inner.y + 5, inner.width, 1), buf);
    }
    // The tracking error, under the table, over the full width.
    if let (Some(s), Some(r)) = (s, r) {
        let inner = block(app, "").inner(area);
        if inner.height >= 4 {
            let y = inner.y + 3;
            let line = Line::from(vec![
                label("  tracking error  A "),
                value(format!("{:+.3}", s.theta_a - r.theta_a_ref)),
                label("  B "),
                value(format!("{:+.3}", s.theta_b - r.theta_b_ref)),
                label(" rad"),
            ]);
            line.render(Rect::new(inner.x, y, inner.width, 1), buf);
        }
    }
}

/// Loop health and serial link: rate, latency, misses, hold, port, frame counters.
pub fn render_loop(app: &App, area: Rect, buf: &mut Buffer) {
    if area.is_empty() {
        return;
    }
    let fresh = app.freshness();
    let lines = match app.io {
        None => vec![Line::from(label("no io status yet"))],
        Some(io) => {
            let hold = if io.hold_active != 0 {
                Span::styled("ON", BAD_STYLE)
            } else {
                Span::styled("off", OK_STYLE)
            };
            let port_style = match io.port_state() {
                Ok(PortState::Connected) => OK_STYLE,
                Ok(PortState::Lost) => BAD_STYLE,
                _ => WARN_STYLE,
            };
            let misses_style = if io.deadline_misses > 0 {
                WARN_STYLE
            } else {
                VALUE_STYLE
            };
            let bad = |n: u64| if n > 0 { WARN_STYLE } else { VALUE_STYLE };
            let long = area.width >= 38;
            let rate = match (fresh.label(), safety::rate_off(io.rate_hz, io.expected_rate_hz)) {
                (Some(stale), _) => Line::from(vec![label("rate "), Span::styled(stale, BAD_STYLE)]),
                (None, Some(_)) => Line::from(vec![
                    label("rate "),
                    Span::styled(format!("{:.1}!={:.0} Hz", io.rate_hz, io.expected_rate_hz), BAD_STYLE),
                    label("  misses "),
                    Span::styled(io.deadline_misses.to_string(), misses_style),
                ]),
                (None, None) => Line::from(vec![
                    label("rate "),
                    value(format!("{:.1} Hz", io.rate_hz)),
                    label("  misses "),
                    Span::styled(io.deadline_misses.to_string(), misses_style),
                ]),
            };
            let latency = if fresh.is_stale() {
                Line::from(vec![label("p50 -  p99 -  "), Span::styled("(stale)", WARN_STYLE)])
            } else {
                Line::from(vec![
                    label("p50 "),
                    value(micros(io.latency_p50_ns)),
                    label("  p99 "),
                    value(micros(io.latency_p99_ns)),
                ])
            };
            let state = io.safety().ok();
            let state_style = match state {
                Some(SafetyState::Normal) => OK_STYLE,
                Some(s) if safety::motors_off(s) => BAD_STYLE,
                _ => WARN_STYLE,
            };
            let expected = if io.expected_rate_hz > 0.0 {
                format!("{:.0} Hz", io.expected_rate_hz)
            } else {
                "-".to_owned()
            };
            let mut lines = vec![
                rate,
                latency,
                Line::from(vec![
                    label("hold "),
                    hold,
                    label("  port "),
                    Span::styled(PortState::name_of(io.port_state), port_style),
                ]),
                Line::from(vec![
                    label("frames "),
                    value(io.frames_ok.to_string()),
                    label(" crc "),
                    Span::styled(io.crc_errors.to_string(), bad(io.crc_errors)),
                    label(if long { " resync " } else { " rs " }),
                    Span::styled(io.resyncs.to_string(), bad(io.resyncs)),
                    label(if long { " dec " } else { " de " }),
                    Span::styled(io.decode_errors.to_string(), bad(io.decode_errors)),
                ]),
            ];
            if block(app, "").inner(area).height >= 6 {
                lines.push(Line::from(vec![
                    label("safety "),
                    Span::styled(SafetyState::name_of(io.safety), state_style),
                    label("  expect "),
                    value(expected),
                ]));
                lines.push(Line::from(vec![
                    label("gaps "),
                    Span::styled(io.seq_gaps.to_string(), bad(io.seq_gaps)),
                    label(" rx "),
                    Span::styled(io.rx_errors.to_string(), bad(io.rx_errors)),
                    label(" rej "),
                    Span::styled(io.commands_rejected.to_string(), bad(io.commands_rejected)),
                    label(" stale "),
                    Span::styled(io.stale_frames.to_string(), bad(io.stale_frames)),
                    label(" late "),
                    Span::styled(io.late_answers.to_string(), bad(io.late_answers)),
                    label(" rst "),
                    Span::styled(io.rig_restarts.to_string(), bad(io.rig_restarts)),
                ]));
            }
            lines
        }
    };
    Paragraph::new(lines)
        .block(block(app, " Loop & serial link "))
        .render(area, buf);
}

/// A latency in ns as `21 us` (or `12.3 ms` when long).
fn micros(ns: u64) -> String {
    if ns >= 10_000_000 {
        format!("{:.1} ms", ns as f64 * 1e-6)
    } else {
        format!("{} us", (ns + 500) / 1000)
    }
}

/// Processes: name, pid, state, restarts, and which controller is active / standby.
pub fn render_processes(app: &App, area: Rect, buf: &mut Buffer) {
    if area.is_empty() {
        return;
    }
    let wide = area.width >= 54;
    let rows_data = app.process_rows();
    let mut title = vec![Span::styled(" Processes ", TITLE_STYLE)];
    if app.processes.is_none() {
        title.push(Span::styled("(no launcher) ", LABEL_STYLE));
    } else if app.table_stale() {
        title.push(Span::styled("launcher gone ", BAD_STYLE));
    }
    if let Some(id) = app.active_controller() {
        title.push(Span::styled(
            if id == 0 {
                "ctl none ".to_owned()
            } else {
                format!("ctl {} ", short_id(id))
            },
            LABEL_STYLE,
        ));
    }
    let rows = rows_data.iter().map(|p| {
        let state_style = if p.bad {
            BAD_STYLE
        } else if p.state == "running" || p.state == "active" || p.state == "standby" {
            OK_STYLE
        } else {
            WARN_STYLE
        };
        let ctl = if p.active {
            Cell::from("ACTIVE").style(OK_STYLE.add_modifier(Modifier::BOLD))
        } else if p.standby {
            Cell::from("standby").style(WARN_STYLE)
        } else {
            Cell::from("")
        };
        let mut cells = vec![
            Cell::from(p.name.clone()),
            Cell::from(if p.pid == 0 { "-".to_owned() } else { p.pid.to_string() }),
            Cell::from(if p.bad && p.state == "failed" {
                "FAILED"
            } else {
                p.state
            })
            .style(state_style),
            Cell::from(p.restarts.map_or_else(|| "-".to_owned(), |r| r.to_string())).style(
                if p.restarts.unwrap_or(0) > 0 {
                    WARN_STYLE
                } else {
                    VALUE_STYLE
                },
            ),
            ctl,
        ];
        if wide {
            cells.push(Cell::from(if p.controller_id != 0 {
                short_id(p.controller_id)
            } else {
                p.health.unwrap_or("-").to_owned()
            }));
        }
        Row::new(cells)
    });
    let mut header = vec!["name", "pid", "state", "rst", "ctl"];
    let mut widths = vec![
        Constraint::Min(6),
        Constraint::Length(7),
        Constraint::Length(10),
        Constraint::Length(3),
        Constraint::Length(7),
    ];
    if wide {
        header.push("health/id");
        widths.push(Constraint::Length(9));
    }
    let b = block(app, Line::from(title));
    let mut table = Table::new(rows, widths).column_spacing(1);
    // Rather every process than the column names when space is short.
    if rows_data.len() < usize::from(b.inner(area).height) {
        table = table.header(Row::new(header.into_iter().map(|h| Cell::from(h).style(LABEL_STYLE))));
    }
    let table = table.block(b);
    Widget::render(&table, area, buf);
}

/// The event log, newest first.
pub fn render_events(app: &App, area: Rect, buf: &mut Buffer) {
    if area.is_empty() {
        return;
    }
    let b = block(app, " Events  newest first, UTC ");
    let n = usize::from(b.inner(area).height);
    let lines: Vec<Line> = app
        .events
        .iter()
        .take(n)
        .map(|e| {
            let style = match e.severity {
                Severity::Info => VALUE_STYLE,
                Severity::Warn => WARN_STYLE,
                Severity::Error => BAD_STYLE,
            };
            let mut spans = vec![label(""), Span::styled(e.clock(), LABEL_STYLE), Span::raw(" ")];
            spans.push(Span::styled(e.text.clone(), style));
            if e.count > 1 {
                spans.push(Span::styled(format!(" (x{})", e.count), LABEL_STYLE));
            }
            Line::from(spans)
        })
        .collect();
    Paragraph::new(lines)
        .wrap(Wrap { trim: false })
        .block(b)
        .render(area, buf);
}

/// Control mode: the target the keys edit and the inverter's last answer.
pub fn render_control(app: &App, area: Rect, buf: &mut Buffer) {
    if area.is_empty() {
        return;
    }
    let Some(text) = app.control_line() else { return };
    let style = match app.control.as_ref().map(|c| &c.send) {
        Some(SendState::Rejected { .. } | SendState::Failed(_)) => BAD_STYLE,
        Some(SendState::Accepted { .. }) => OK_STYLE,
        _ => VALUE_STYLE,
    };
    Line::from(vec![Span::styled(" ", style), Span::styled(text, style)]).render(area, buf);
}

/// The key help.
pub fn render_help(app: &App, area: Rect, buf: &mut Buffer) {
    if area.is_empty() {
        return;
    }
    let mut keys: Vec<(&str, &str)> = vec![("q", "quit"), ("p", if app.paused() { "resume" } else { "pause" })];
    if app.control.is_some() {
        if app.config.ascii {
            keys.extend([("<- ->", "angle"), ("^ v", "stiffness")]);
        } else {
            keys.extend([("←→", "angle ±5°"), ("↑↓", "stiffness ±0.5")]);
        }
        keys.extend([("Enter", "send"), ("s", "swap"), ("a", "arm"), ("t", "auto")]);
    }
    let mut spans = vec![Span::raw(" ")];
    for (i, (k, what)) in keys.into_iter().enumerate() {
        if i > 0 {
            spans.push(Span::raw("  "));
        }
        spans.push(Span::styled(k, KEY_STYLE));
        spans.push(Span::styled(format!(" {what}"), HELP_STYLE));
    }
    Line::from(spans).render(area, buf);
}

/// The safety banner or the arm question, over the full width of `area` (one line).
pub fn render_banner(app: &App, area: Rect, buf: &mut Buffer) {
    if let Some(b) = app.banner() {
        render_banner_line(&b, area, buf);
    }
}

fn render_banner_line(b: &Banner, area: Rect, buf: &mut Buffer) {
    if area.is_empty() {
        return;
    }
    let style = if b.question || b.severity != Severity::Error {
        BANNER_WARN_STYLE
    } else {
        BANNER_ERROR_STYLE
    };
    buf.set_style(area, style);
    Line::from(Span::styled(format!(" {} ", b.text), style)).render(area, buf);
}

/// The "stack not running" notice, over `area`.
pub fn render_stale(app: &App, area: Rect, buf: &mut Buffer) {
    if area.is_empty() {
        return;
    }
    let mut lines = vec![Line::from(Span::styled(
        format!("stack not running - waiting for instance {}", app.config.instance),
        BAD_STYLE,
    ))];
    let age = match app.data_age_s() {
        Some(age) => format!("last sensor sample {age:.0} s ago; the values shown are the last known"),
        None => "no sensor sample yet; start the stack with `vsj up`".to_owned(),
    };
    lines.push(Line::from(Span::styled(age, LABEL_STYLE)));
    if let Some(e) = &app.feed_error {
        lines.push(Line::from(Span::styled(e.clone(), WARN_STYLE)));
    }
    let w = lines.iter().map(Line::width).max().unwrap_or(0) as u16 + 4;
    let h = lines.len() as u16 + 2;
    let popup = area.centered(
        Constraint::Length(w.min(area.width)),
        Constraint::Length(h.min(area.height)),
    );
    Clear.render(popup, buf);
    let mut b = block(app, "").border_style(STALE_BORDER_STYLE);
    if app.config.ascii {
        b = b.border_set(ASCII_BORDER);
    }
    Paragraph::new(lines)
        .alignment(Alignment::Center)
        .block(b)
        .render(popup, buf);
}

/// The view for terminals below 64x18: the essentials as text.
pub fn render_compact(app: &App, area: Rect, buf: &mut Buffer) {
    if area.is_empty() {
        return;
    }
    let state = match app.link {
        Link::Live => Span::styled("LIVE", OK_STYLE),
        _ => Span::styled("STALE", BAD_STYLE),
    };
    let theta = app.sensor.map(|s| tidy(s.theta_j.to_degrees(), 2));
    let sp = app.active.map(|a| tidy(a.theta_j.to_degrees(), 2));
    let mut lines = vec![Line::from(vec![
        Span::styled("vsj-dash ", TITLE_STYLE),
        Span::raw(format!("{} ", app.config.instance)),
        state,
    ])];
    if app.replay.is_some() {
        lines.push(Line::from(Span::styled("REPLAY", WARN_STYLE)));
    }
    if app.stale() {
        lines.push(Line::from(Span::styled(
            format!("stack not running - waiting for instance {}", app.config.instance),
            BAD_STYLE,
        )));
    }
    lines.push(Line::from(format!(
        "joint {} sp {}",
        opt(theta, |v| format!("{v:+.2}")),
        opt(sp, |v| format!("{v:+.2} deg"))
    )));
    lines.push(Line::from(format!(
        "K cmd {} pos {}",
        opt(app.active.map(|a| a.stiffness), |v| format!("{v:.2}")),
        opt(
            app.stiffness
                .filter(|k| k.valid & StiffnessEstimate::POSITION_MODEL_VALID != 0)
                .map(|k| k.position_model),
            |v| format!("{v:.2}")
        )
    )));
    if let Some(b) = app.banner() {
        let style = if b.question { WARN_STYLE } else { BAD_STYLE };
        lines.push(Line::from(Span::styled(b.text, style)));
    }
    if let Some(io) = app.io {
        let rate = app
            .freshness()
            .label()
            .unwrap_or_else(|| format!("{:.0} Hz", io.rate_hz));
        lines.push(Line::from(format!(
            "{rate} hold {} miss {}",
            if io.hold_active != 0 { "ON" } else { "off" },
            io.deadline_misses
        )));
    }
    if let Some(e) = app.events.front() {
        lines.push(Line::from(format!("{} {}", e.clock(), e.text)));
    }
    lines.push(Line::from(label("enlarge to 80x24; q quit")));
    Paragraph::new(lines).render(area, buf);
}

/// Replaces every non-ASCII symbol in `area` with an ASCII look-alike.
pub fn asciify(area: Rect, buf: &mut Buffer) {
    let area = area.intersection(*buf.area());
    for y in area.top()..area.bottom() {
        for x in area.left()..area.right() {
            let cell = &mut buf[(x, y)];
            if !cell.symbol().is_ascii() {
                let c = cell.symbol().chars().next().unwrap_or(' ');
                cell.set_symbol(ascii_for(c));
            }
        }
    }
}

/// An ASCII stand-in for `c`.
fn ascii_for(c: char) -> &'static str {
    match c {
        '─' | '━' | '═' | '╌' | '╍' | '┄' | '┅' | '┈' | '┉' | '▔' | '▁' | '⎯' => "-",
        '│' | '┃' | '║' | '╎' | '╏' | '┆' | '┇' | '┊' | '┋' | '▏' | '▕' => "|",
        '\u{2500}'..='\u{257f}' => "+",
        '•' | '\u{2800}'..='\u{28ff}' => "*",
        '\u{2580}'..='\u{259f}' | '\u{1fb00}'..='\u{1fbff}' => "#",
        '←' => "<",
        '→' => ">",
        '↑' => "^",
        '↓' => "v",
        '±' => "+",
        '°' => "d",
        '…' => ".",
        _ => "?",
    }
}

#[cfg(test)]
mod replay_tests {
    use super::*;
    use crate::app::{AppConfig, Snapshot};
    use vsj_bus::SensorSample;

    #[test]
    fn a_replay_says_so_in_the_header_the_banner_and_the_events() {
        let mut app = App::new(AppConfig::default());
        app.update(Snapshot {
            now_ns: 1_000,
            sensors: vec![SensorSample {
                seq: 1,
                host_rx_ns: 1_000,
                ..SensorSample::default()
            }],
            replay: Some("replay of /tmp/run.mcap (vsj replay, pid 42)".to_owned()),
            ..Snapshot::default()
        });
        for (w, h) in [(100, 30), (40, 12)] {
            let mut buf = Buffer::empty(Rect::new(0, 0, w, h));
            (&app).render(buf.area, &mut buf);
            let screen: String = buf.content().iter().map(ratatui::buffer::Cell::symbol).collect();
            assert!(screen.contains("REPLAY"), "{w}x{h}: {screen}");
        }
        let mut buf = Buffer::empty(Rect::new(0, 0, 100, 30));
        (&app).render(buf.area, &mut buf);
        let screen: String = buf.content().iter().map(ratatui::buffer::Cell::symbol).collect();
        assert!(
            screen.contains("replay of /tmp/run.mcap (vsj replay, pid 42): recorded data, no rig"),
            "{screen}"
        );
        assert!(app.events.iter().any(|e| e.text.contains("replay of /tmp/run.mcap")));
    }
}
