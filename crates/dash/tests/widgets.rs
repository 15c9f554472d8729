//! The dashboard rendered into ratatui's `TestBackend` from synthetic samples: what
//! the screen holds at 100x30 and 80x24, in ASCII mode, when the stack is gone, when
//! the link is stale, in each safety state that needs the operator, with the arm
//! question, and that every panel survives a zero-size and a tiny area.

use ratatui::Terminal;
use ratatui::backend::TestBackend;
use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use vsj_bus::HealthState;
use vsj_bus::PortState;
use vsj_bus::ProcessRole;
use vsj_bus::ProcessState;
use vsj_bus::{
    Health, IoStatus, JointSetpoint, MotorReference, ProcessEntry, ProcessTable, SafetyState, SensorSample,
    SetpointReason, SetpointStatus, SimTruth, StiffnessEstimate,
};
use vsj_dash::app::{Action, App, AppConfig, Snapshot};
use vsj_dash::arm::ArmOutcome;
use vsj_dash::ui;
use vsj_wire::StatusFlags;

const MS: u64 = 1_000_000;
/// An arbitrary monotonic start, so nothing depends on 0.
const T0: u64 = 5_000_000 * MS;
/// 2026-12-14 13:04:05 UTC.
const WALL0: u64 = 1_797_253_445_000;
const ACTIVE_ID: u64 = 0xbeef_0001;
const STANDBY_ID: u64 = 0xbeef_0002;

fn config(control: bool, ascii: bool) -> AppConfig {
    AppConfig {
        instance: "bench2".to_owned(),
        control,
        ascii,
        window_s: 10.0,
    }
}

fn entry(name: &str, pid: u32, state: u8, restarts: u32, role: u8) -> ProcessEntry {
    let mut e = ProcessEntry {
        pid,
        state,
        restarts,
        role,
        health: ProcessEntry::NO_HEALTH,
        ..ProcessEntry::default()
    };
    e.set_name(name);
    e
}

fn table() -> ProcessTable {
    let mut t = ProcessTable {
        launcher_pid: 1000,
        ..ProcessTable::default()
    };
    t.push(entry(
        "rig-sim",
        1001,
        ProcessState::Running.code(),
        0,
        ProcessRole::Sim.code(),
    ));
    t.push(entry(
        "io",
        1002,
        ProcessState::Running.code(),
        1,
        ProcessRole::Io.code(),
    ));
    t.push(entry(
        "inverter",
        1003,
        ProcessState::Running.code(),
        0,
        ProcessRole::Tool.code(),
    ));
    t.push(entry(
        "pid",
        1004,
        ProcessState::Running.code(),
        0,
        ProcessRole::Controller.code(),
    ));
    t.push(entry(
        "pid-b",
        1005,
        ProcessState::Running.code(),
        0,
        ProcessRole::Controller.code(),
    ));
    t.push(entry(
        "estimator",
        1006,
        ProcessState::Failed.code(),
        5,
        ProcessRole::Estimator.code(),
    ));
    t
}

fn health(name: &str, pid: u32, state: u8, controller_id: u64) -> Health {
    let mut h = Health {
        pid,
        state,
        controller_id,
        ..Health::default()
    };
    h.set_name(name);
    h
}

fn sensor(seq: u64, t_ns: u64, theta_deg: f64) -> SensorSample {
    SensorSample {
        seq,
        host_rx_ns: t_ns,
        theta_a: 101.234,
        theta_b: 98.765,
        force_a: 12.5,
        force_b: 0.3,
        torque_a: 0.0123,
        torque_b: -0.0111,
        theta_j: theta_deg.to_radians(),
        controller_id: ACTIVE_ID,
        rig_flags: (StatusFlags::MOTOR_A_ENABLED | StatusFlags::MOTOR_B_ENABLED).bits(),
        io_flags: SensorSample::MOTORS_ENABLED,
        ..SensorSample::default()
    }
}

fn io_status(hold: bool) -> IoStatus {
    IoStatus {
        frames_ok: 123_456,
        crc_errors: 2,
        resyncs: 1,
        decode_errors: 0,
        deadline_misses: 3,
        cycles: 123_456,
        active_controller_id: ACTIVE_ID,
        latency_p50_ns: 21_000,
        latency_p99_ns: 48_000,
        rate_hz: 1000.0,
        hold_active: u8::from(hold),
        port_state: PortState::Connected.code(),
        expected_rate_hz: 1000.0,
        rig_flags: (StatusFlags::MOTOR_A_ENABLED | StatusFlags::MOTOR_B_ENABLED).bits(),
        ..IoStatus::default()
    }
}

/// vsj-io's status in safety state `state`, the rig reporting `rig`, frames fresh at `now`.
fn io_in(state: SafetyState, rig: StatusFlags, now_ns: u64) -> IoStatus {
    IoStatus {
        safety: state.code(),
        rig_flags: rig.bits(),
        last_frame_ns: now_ns - MS,
        ..io_status(false)
    }
}

/// `app` one tick later in safety state `state`, frames still arriving.
fn enter(app: &mut App, state: SafetyState, rig: StatusFlags) {
    tick(app, 33, |s| {
        let mut x = sensor(6000, s.now_ns - MS, 12.0);
        x.rig_flags = rig.bits();
        x.io_flags = SensorSample::MOTORS_HELD_OFF;
        s.sensors.push(x);
        s.io.push(io_in(state, rig, s.now_ns));
    });
}

/// Two seconds of a running stack at 30 ticks a second, the joint at 12.34 deg
/// tracking a 15 deg setpoint.
fn live_app(control: bool, ascii: bool) -> App {
    let mut app = App::new(config(control, ascii));
    let mut seq = 1000;
    for tick in 0..60u64 {
        let now = T0 + tick * 33 * MS;
        let mut s = Snapshot {
            now_ns: now,
            wall_ms: WALL0 + tick * 33,
            ..Snapshot::default()
        };
        for k in 0..33 {
            seq += 1;
            s.sensors.push(sensor(seq, now - (33 - k) * MS, 12.34));
        }
        s.references.push(MotorReference {
            seq,
            theta_a_ref: 101.3,
            theta_b_ref: 98.7,
            ..MotorReference::default()
        });
        s.stiffness.push(StiffnessEstimate {
            seq,
            force_model: 2.431,
            position_model: 2.470,
            online: 9.99,
            valid: StiffnessEstimate::FORCE_MODEL_VALID | StiffnessEstimate::POSITION_MODEL_VALID,
            ..StiffnessEstimate::default()
        });
        s.truth.push(SimTruth {
            seq,
            stiffness: 2.455,
            ..SimTruth::default()
        });
        if tick % 3 == 0 {
            s.io.push(io_status(false));
            s.health
                .push(health("vsj-pid", 1004, HealthState::Active.code(), ACTIVE_ID));
            s.health
                .push(health("vsj-pid", 1005, HealthState::Standby.code(), STANDBY_ID));
            s.processes = Some(table());
        }
        if tick == 1 {
            s.setpoints.push(JointSetpoint {
                id: 5,
                theta_j: 15f64.to_radians(),
                stiffness: 2.5,
                ..JointSetpoint::default()
            });
            s.setpoint_status.push(SetpointStatus {
                setpoint_id: 5,
                feasible_min: 0.8,
                feasible_max: 6.2,
                active_theta_j: 15f64.to_radians(),
                active_stiffness: 2.5,
                reason: SetpointReason::Ok.code(),
                accepted: 1,
                ..SetpointStatus::default()
            });
        }
        app.update(s);
    }
    app
}

/// The next tick after `app`'s last one, with nothing in it but `f`'s additions.
fn tick(app: &mut App, after_ms: u64, f: impl FnOnce(&mut Snapshot)) {
    let mut s = Snapshot {
        now_ns: app.now_ns + after_ms * MS,
        wall_ms: app.wall_ms + after_ms,
        ..Snapshot::default()
    };
    f(&mut s);
    app.update(s);
}

fn render(app: &App, w: u16, h: u16) -> Buffer {
    let mut terminal = Terminal::new(TestBackend::new(w, h)).expect("test backend");
    terminal.draw(|f| f.render_widget(app, f.area())).expect("draw");
    terminal.backend().buffer().clone()
}

fn lines(buf: &Buffer) -> Vec<String> {
    let a = buf.area;
    (a.top()..a.bottom())
        .map(|y| (a.left()..a.right()).map(|x| buf[(x, y)].symbol()).collect())
        .collect()
}

fn text(buf: &Buffer) -> String {
    lines(buf).join("\n")
}

#[track_caller]
fn assert_shows(screen: &str, what: &[&str]) {
    for w in what {
        assert!(screen.contains(w), "{w:?} is not on the screen:\n{screen}");
    }
}

/// The words of a screen row, borders removed.
fn words(line: &str) -> impl Iterator<Item = &str> {
    line.split(|c: char| c.is_whitespace() || c == '│' || c == '|')
        .filter(|w| !w.is_empty())
}

/// The row of the process `name` in the processes table.
fn process_line<'a>(screen: &'a [String], name: &str) -> &'a str {
    screen
        .iter()
        .find(|l| words(l).any(|w| w == name) && l.contains(" 10"))
        .map_or("", String::as_str)
}

#[test]
fn full_view_at_100x30_shows_every_panel() {
    let app = live_app(false, false);
    let buf = render(&app, 100, 30);
    let screen = text(&buf);
    assert_shows(
        &screen,
        &[
            "bench2",
            "LIVE",
            "seq 2980",
            "hold off",
            "13:04:06Z",
            // joint angle and setpoint
            "+12.34 deg",
            "sp +15.00 deg",
            // stiffness: commanded, estimates with validity, truth, feasible range
            "2.500",
            "2.431",
            "2.470",
            "invalid",
            "2.455",
            "0.80..6.20",
            // motors: angle, reference, torque, force, taut / slack
            "+101.234",
            "+101.300",
            "+98.765",
            "+0.0123",
            "12.50",
            "taut",
            "SLACK",
            "tracking error",
            // loop and link, safety, the status bits by name
            "1000.0 Hz",
            "safety normal",
            "expect 1000 Hz",
            "gaps 0 rx 0 rej 0 stale 0 late 0 rst 0",
            "rig MOTOR_A_ENABLED|MOTOR_B_ENABLED",
            "io  MOTORS_ENABLED",
            "p50 21 us",
            "p99 48 us",
            "misses 3",
            "port connected",
            "frames 123456",
            "crc 2",
            "resync 1",
            // the stiffness chart of the wide layout
            "Stiffness N m/rad",
            // help, read-only
            "q quit  p pause",
            "read-only",
        ],
    );
    assert!(
        !screen.contains("Enter"),
        "read-only mode shows no control keys:\n{screen}"
    );
    for not_now in ["stale:", "STALE", "motors off", "!="] {
        assert!(!screen.contains(not_now), "{not_now:?} on a live screen:\n{screen}");
    }
    let rows = lines(&buf);
    for (name, pid, state, restarts) in [
        ("rig-sim", "1001", "running", "0"),
        ("io", "1002", "running", "1"),
        ("inverter", "1003", "running", "0"),
        ("pid", "1004", "running", "0"),
        ("pid-b", "1005", "running", "0"),
        ("estimator", "1006", "FAILED", "5"),
    ] {
        let line = process_line(&rows, name);
        let words: Vec<&str> = words(line).collect();
        for w in [name, pid, state, restarts] {
            assert!(words.contains(&w), "{name}: {w:?} missing in {line:?}\n{screen}");
        }
    }
    assert!(process_line(&rows, "pid").contains("ACTIVE"), "{screen}");
    assert!(process_line(&rows, "pid-b").contains("standby"), "{screen}");
}

#[test]
fn full_view_at_80x24_keeps_the_essentials() {
    let app = live_app(false, false);
    let buf = render(&app, 80, 24);
    let screen = text(&buf);
    assert_shows(
        &screen,
        &[
            "LIVE",
            "+12.34 deg",
            "sp +15.00 deg",
            "2.500",
            "2.431",
            "2.470",
            "2.455",
            "hold off",
            "misses 3",
            "frames 123456",
            "port connected",
            "taut",
            "SLACK",
            "q quit  p pause",
        ],
    );
    let rows = lines(&buf);
    for name in ["rig-sim", "io", "inverter", "pid", "pid-b", "estimator"] {
        assert!(!process_line(&rows, name).is_empty(), "{name} missing:\n{screen}");
    }
}

#[test]
fn hold_flag_is_shown() {
    let mut app = live_app(false, false);
    tick(&mut app, 33, |s| {
        let mut x = sensor(5000, s.now_ns - MS, 12.0);
        x.io_flags |= SensorSample::HOLD_ACTIVE;
        s.sensors.push(x);
        s.io.push(io_status(true));
    });
    let screen = text(&render(&app, 100, 30));
    assert_shows(&screen, &["HOLD", "hold ON", "hold engaged"]);
}

#[test]
fn rejected_setpoint_appears_in_the_event_log_with_reason_and_range() {
    let mut app = live_app(true, false);
    app.apply(Action::Angle(1));
    app.apply(Action::Stiffness(-4));
    app.apply(Action::Send);
    let cmds = app.take_commands();
    let [vsj_dash::Command::SendSetpoint(sp)] = cmds[..] else {
        panic!("expected one setpoint, got {cmds:?}")
    };
    assert!((sp.theta_j.to_degrees() - 20.0).abs() < 1e-9, "15 deg + one step");
    assert!((sp.stiffness - 0.5).abs() < 1e-12, "2.5 - 4 steps");
    app.setpoint_sent(&sp, Ok(()));
    tick(&mut app, 33, |s| {
        s.setpoints.push(sp);
        s.setpoint_status.push(SetpointStatus {
            setpoint_id: sp.id,
            feasible_min: 0.8,
            feasible_max: 6.2,
            active_theta_j: 15f64.to_radians(),
            active_stiffness: 2.5,
            reason: SetpointReason::BelowFloor.code(),
            accepted: 0,
            ..SetpointStatus::default()
        });
    });
    // Wide enough for the whole event on one line.
    let wide = text(&render(&app, 160, 30));
    let line = wide
        .lines()
        .find(|l| l.contains("setpoint rejected"))
        .unwrap_or_else(|| panic!("no rejection in the event log:\n{wide}"));
    assert!(
        line.contains("setpoint rejected: below-floor; feasible 0.80..6.20 N m/rad (asked +20.0 deg, 0.50 N m/rad)"),
        "{line}"
    );
    // At 100x30 the event wraps, but all of it is there.
    let buf = render(&app, 100, 30);
    let rows = lines(&buf);
    let screen = text(&buf);
    assert_shows(&screen, &["setpoint rejected: below-floor;", "0.80..6.20", "+20.0 deg"]);
    // The control line says it too, and the setpoint in effect is still the old one.
    assert_shows(
        &screen,
        &[
            "REJECTED below-floor",
            "sp +15.00 deg",
            "Enter send",
            "s swap",
            "CONTROL",
        ],
    );
    // Newest first: the rejection is above the "sent" line.
    let pos = |p: &str| rows.iter().position(|l| l.contains(p));
    assert!(pos("setpoint rejected") < pos("sent setpoint"), "{screen}");
}

#[test]
fn stale_data_says_the_stack_is_not_running() {
    let mut app = live_app(false, false);
    tick(&mut app, 1500, |_| {});
    for (w, h) in [(100, 30), (80, 24), (40, 10)] {
        let screen = text(&render(&app, w, h));
        assert_shows(&screen, &["stack not running"]);
        if w >= 80 {
            assert_shows(
                &screen,
                &["waiting for instance bench2", "STALE", "stack not running: no"],
            );
        }
    }
    // And it comes back.
    tick(&mut app, 33, |s| s.sensors.push(sensor(9000, s.now_ns - MS, 1.0)));
    let screen = text(&render(&app, 100, 30));
    assert!(!screen.contains("stack not running -"), "{screen}");
    assert_shows(&screen, &["LIVE", "stack back (seq 9000)"]);
}

#[test]
fn a_dash_that_never_saw_data_waits() {
    let mut app = App::new(config(false, false));
    tick(&mut app, 10, |_| {});
    let screen = text(&render(&app, 80, 24));
    assert_shows(
        &screen,
        &[
            "stack not running - waiting for instance bench2",
            "WAITING",
            "no sensor sample yet",
        ],
    );
}

#[test]
fn ascii_mode_draws_only_ascii() {
    for control in [false, true] {
        let mut app = live_app(control, true);
        app.apply(Action::TogglePause);
        for (w, h) in [(120, 40), (100, 30), (80, 24), (70, 20), (50, 12)] {
            let buf = render(&app, w, h);
            let screen = text(&buf);
            assert!(screen.is_ascii(), "non-ASCII at {w}x{h}:\n{screen}");
            if w >= 80 {
                assert_shows(&screen, &["+12.34 deg", "PAUSED", "+---"]);
            }
        }
        tick(&mut app, 2000, |_| {});
        let screen = text(&render(&app, 80, 24));
        assert!(screen.is_ascii(), "{screen}");
        assert_shows(&screen, &["stack not running"]);
    }
}

#[test]
fn unicode_mode_draws_braille_and_box_lines() {
    let app = live_app(false, false);
    let screen = text(&render(&app, 100, 30));
    assert!(screen.contains('─') && screen.contains('│'), "{screen}");
    assert!(
        screen.chars().any(|c| ('\u{2800}'..='\u{28ff}').contains(&c)),
        "no Braille chart:\n{screen}"
    );
}

#[test]
fn every_panel_survives_zero_and_tiny_areas() {
    type Panel = fn(&App, Rect, &mut Buffer);
    let panels: [(&str, Panel); 13] = [
        ("header", ui::render_header),
        ("banner", ui::render_banner),
        ("joint", ui::render_joint),
        ("stiffness_chart", ui::render_stiffness_chart),
        ("stiffness", ui::render_stiffness),
        ("motors", ui::render_motors),
        ("loop", ui::render_loop),
        ("processes", ui::render_processes),
        ("events", ui::render_events),
        ("control", ui::render_control),
        ("help", ui::render_help),
        ("stale", ui::render_stale),
        ("compact", ui::render_compact),
    ];
    let mut estop = live_app(true, false);
    enter(
        &mut estop,
        SafetyState::Estop,
        StatusFlags::ESTOP | StatusFlags::DISARMED,
    );
    let mut asking = estop.clone();
    asking.apply(Action::Arm);
    let apps = [
        App::new(config(true, false)),
        live_app(true, false),
        live_app(false, true),
        estop,
        asking,
    ];
    for app in &apps {
        for (name, panel) in panels {
            for (w, h) in [
                (0, 0),
                (0, 5),
                (5, 0),
                (1, 1),
                (2, 2),
                (3, 1),
                (1, 3),
                (7, 3),
                (12, 4),
                (20, 6),
            ] {
                let mut buf = Buffer::empty(Rect::new(0, 0, w.max(1), h.max(1)));
                panel(app, Rect::new(0, 0, w, h), &mut buf);
                // And at an offset inside a bigger buffer.
                let mut buf = Buffer::empty(Rect::new(0, 0, 40, 12));
                panel(app, Rect::new(3, 2, w, h), &mut buf);
                let _ = name;
            }
        }
        for (w, h) in [(0, 0), (1, 1), (2, 2), (10, 3), (63, 17), (64, 18), (99, 29), (200, 60)] {
            let mut buf = Buffer::empty(Rect::new(0, 0, w.max(1), h.max(1)));
            Widget::render(app, Rect::new(0, 0, w, h), &mut buf);
        }
    }
}

use ratatui::widgets::Widget;

#[test]
fn resize_between_sizes_renders_each_time() {
    let app = live_app(true, false);
    let mut terminal = Terminal::new(TestBackend::new(100, 30)).expect("test backend");
    for (w, h) in [(100, 30), (80, 24), (132, 43), (80, 24), (30, 8), (100, 30)] {
        terminal.backend_mut().resize(w, h);
        terminal.draw(|f| f.render_widget(&app, f.area())).expect("draw");
        let buf = terminal.backend().buffer();
        assert_eq!((buf.area.width, buf.area.height), (w, h));
        assert!(text(buf).contains("+12.34"), "{w}x{h}:\n{}", text(buf));
    }
}

#[test]
fn paused_charts_stay_while_numbers_move() {
    let mut app = live_app(false, false);
    app.apply(Action::TogglePause);
    let frozen = app.shown_charts().clone();
    tick(&mut app, 33, |s| s.sensors.push(sensor(7000, s.now_ns - MS, -30.0)));
    assert_eq!(app.shown_charts(), &frozen);
    let screen = text(&render(&app, 80, 24));
    assert_shows(&screen, &["-30.00 deg", "PAUSED", "p resume"]);
    app.apply(Action::TogglePause);
    assert_ne!(app.shown_charts(), &frozen);
}

#[test]
fn an_estop_says_motors_off_press_a_to_arm() {
    let mut app = live_app(true, false);
    enter(&mut app, SafetyState::Estop, StatusFlags::ESTOP | StatusFlags::DISARMED);
    for (w, h) in [(100, 30), (80, 24)] {
        let screen = text(&render(&app, w, h));
        assert_shows(
            &screen,
            &[
                "motors off: press a to arm (E-stop released?)",
                "E-STOP",
                "rig ESTOP|DISARMED",
            ],
        );
    }
    let screen = text(&render(&app, 100, 30));
    assert_shows(&screen, &["safety e-stop", "io  MOTORS_HELD_OFF", "safety: e-stop"]);
    // Read-only: the way to arm is `vsj arm`.
    let mut ro = live_app(false, false);
    enter(&mut ro, SafetyState::WatchdogAwaitingArm, StatusFlags::DISARMED);
    let screen = text(&render(&ro, 80, 24));
    assert_shows(
        &screen,
        &[
            "motors off: run `vsj arm` to arm (E-stop released?)",
            "WATCHDOG-AWAITING-ARM",
        ],
    );
    // Once armed and back to normal, the banner goes.
    enter(&mut app, SafetyState::Normal, StatusFlags::MOTOR_A_ENABLED);
    assert_eq!(app.banner(), None);
    assert!(!text(&render(&app, 80, 24)).contains("press a to arm"));
}

#[test]
fn a_asks_y_arms_and_the_answer_is_logged() {
    let mut app = live_app(true, false);
    enter(&mut app, SafetyState::Estop, StatusFlags::DISARMED);
    app.apply(Action::Arm);
    let screen = text(&render(&app, 80, 24));
    assert_shows(&screen, &["Arm the motors? y/n"]);
    assert!(
        !screen.contains("press a to arm"),
        "the question replaces the banner:\n{screen}"
    );
    app.apply(Action::Yes);
    assert_eq!(app.take_commands(), vec![vsj_dash::Command::Arm]);
    app.arm_finished(Ok(ArmOutcome::Armed));
    // Wide enough for each event on one line.
    let screen = text(&render(&app, 160, 30));
    assert_shows(&screen, &["armed: re-enabling"]);
    assert!(!screen.contains("Arm the motors?"), "{screen}");

    app.apply(Action::Arm);
    app.apply(Action::Yes);
    let _ = app.take_commands();
    app.arm_finished(Ok(ArmOutcome::EstopActive));
    assert_shows(
        &text(&render(&app, 160, 30)),
        &["arm refused: the E-stop is still pressed"],
    );
}

#[test]
fn read_only_refuses_to_arm_with_a_message() {
    let mut app = live_app(false, false);
    enter(&mut app, SafetyState::Estop, StatusFlags::ESTOP);
    app.apply(Action::Arm);
    app.apply(Action::Yes);
    assert!(app.take_commands().is_empty());
    let screen = text(&render(&app, 160, 30));
    assert_shows(
        &screen,
        &["read-only: arming needs vsj-dash --control (or run `vsj arm`)"],
    );
    assert!(!screen.contains("Arm the motors?"), "{screen}");
}

#[test]
fn live_values_are_stale_100_ms_after_the_last_frame() {
    let mut app = live_app(false, false);
    // 300 ms without a frame: not yet "stack not running" (1 s), but not current either.
    tick(&mut app, 300, |s| {
        let mut io = io_status(false);
        io.last_frame_ns = s.now_ns - 300 * MS;
        s.io.push(io);
    });
    let screen = text(&render(&app, 100, 30));
    assert_shows(
        &screen,
        &["rate stale: no frame for 0.3 s", "(stale)", "STALE: NO FRAME FOR 0.3 S"],
    );
    assert!(!screen.contains("p50 21 us"), "latency shown as current:\n{screen}");
    assert!(!screen.contains("stack not running"), "{screen}");
    let screen = text(&render(&app, 80, 24));
    assert_shows(&screen, &["rate stale: no frame for 0.3 s"]);
    // A lost port is stale at once.
    tick(&mut app, 33, |s| {
        s.sensors.push(sensor(9000, s.now_ns - MS, 1.0));
        let mut io = io_status(false);
        io.port_state = PortState::Lost.code();
        s.io.push(io);
    });
    assert_shows(&text(&render(&app, 100, 30)), &["rate stale: port lost"]);
}

#[test]
fn a_rate_off_the_expected_one_is_flagged() {
    let mut app = live_app(false, false);
    tick(&mut app, 33, |s| {
        s.sensors.push(sensor(9000, s.now_ns - MS, 1.0));
        let mut io = io_in(SafetyState::RateMismatch, StatusFlags::DISARMED, s.now_ns);
        io.rate_hz = 500.0;
        s.io.push(io);
    });
    for (w, h) in [(100, 30), (80, 24)] {
        let screen = text(&render(&app, w, h));
        assert_shows(&screen, &["rate 500.0!=1000 Hz", "rate-mismatch: the frame rate"]);
    }
}

/// `cargo test -p vsj-dash --test widgets print_screens -- --ignored --nocapture`
#[test]
#[ignore = "prints screens for a look"]
fn print_screens() {
    let mut app = live_app(true, false);
    app.apply(Action::Angle(1));
    for (w, h) in [(100, 30), (80, 24), (120, 40), (60, 16)] {
        println!("{w}x{h}:\n{}\n", text(&render(&app, w, h)));
    }
    let mut app = live_app(false, true);
    tick(&mut app, 1500, |_| {});
    println!("ascii stale 80x24:\n{}\n", text(&render(&app, 80, 24)));
    let mut app = live_app(true, false);
    enter(&mut app, SafetyState::Estop, StatusFlags::ESTOP | StatusFlags::DISARMED);
    println!("e-stop 100x30:\n{}\n", text(&render(&app, 100, 30)));
    app.apply(Action::Arm);
    println!("arm question 80x24:\n{}\n", text(&render(&app, 80, 24)));
}
