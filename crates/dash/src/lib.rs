//! The operator's views of a running stack: the terminal dashboard, to watch it over
//! SSH and with `--control` steer its setpoint and start a controller swap; and the
//! one-shot snapshot of `vsj status`, as text or JSON.
//!
//! - [`app`]: the state ([`App`]), folded from one [`Snapshot`] of bus data per tick by
//!   the pure [`App::update`]; user actions through [`App::apply`].
//! - [`ui`]: `impl Widget for &App`, one `render_*` function per panel.
//! - [`feed`]: the bus subscriptions that fill a [`Snapshot`].
//! - [`run`]: the terminal loop: poll the bus, update, draw (at most 30 frames a
//!   second, only when something changed), wait for a key until the next tick.
//! - [`status`]: [`status::snapshot`] of a running stack for `vsj status`, a
//!   [`status::StatusSnapshot`] that serializes to its JSON and renders its text.
//! - [`safety`]: what both tell of vsj-io's safety state and the rig link: stale or
//!   current, status bits by name, the rate check, what each state means.
//! - [`arm`]: the operator's arm ([`arm::arm`]), for `vsj arm` and the dashboard's `a`.
//!
//! # Example: render a synthetic state without a bus or a terminal
//!
//! ```
//! use ratatui::{Terminal, backend::TestBackend};
//! use vsj_dash::{App, AppConfig, Snapshot};
//! use vsj_bus::SensorSample;
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let mut app = App::new(AppConfig::default());
//! let sample = SensorSample { seq: 7, host_rx_ns: 1_000, theta_j: 0.1, ..SensorSample::default() };
//! app.update(Snapshot { now_ns: 1_000, sensors: vec![sample], ..Snapshot::default() });
//! let mut terminal = Terminal::new(TestBackend::new(80, 24))?;
//! terminal.draw(|f| f.render_widget(&app, f.area()))?;
//! let screen: String = terminal.backend().buffer().content().iter().map(|c| c.symbol()).collect();
//! assert!(screen.contains("+5.73 deg"));
//! # Ok(())
//! # }
//! ```

#![warn(missing_docs)]

pub mod app;
pub mod arm;
pub mod feed;
pub mod safety;
pub mod status;
pub mod ui;

use std::sync::mpsc;
use std::time::{Duration, Instant};

use ratatui::DefaultTerminal;
use ratatui::crossterm::event::{self, Event, KeyCode, KeyEvent, KeyEventKind, KeyModifiers};
use vsj_bus::Instance;

pub use app::{Action, App, AppConfig, Command, Link, RunState, Snapshot};
pub use feed::Feed;

/// Frame period: at most 30 redraws (and bus polls) a second.
pub const TICK: Duration = Duration::from_nanos(1_000_000_000 / 30);

/// How `vsj-dash` was started.
#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    /// The instance to attach to.
    pub instance: Instance,
    /// Keys may change the setpoint and start a swap.
    pub control: bool,
    /// Plain characters only (also chosen automatically, see [`wants_ascii`]).
    pub ascii: bool,
    /// Chart time window, s.
    pub window_s: f64,
}

/// Why the dashboard could not run.
#[derive(Debug, thiserror::Error)]
pub enum DashError {
    /// The terminal could not be set up (not a terminal?), drawn to, or read.
    #[error("terminal: {0}")]
    Terminal(#[from] std::io::Error),
    /// The window is not a positive number of seconds.
    #[error("the chart window must be between 1 and 3600 s, not {0}")]
    Window(f64),
}

/// Whether the terminal should get plain ASCII: `TERM` is `dumb` or `linux`, or the
/// locale (`LC_ALL`, else `LC_CTYPE`, else `LANG`) is not UTF-8.
#[must_use]
pub fn wants_ascii(term: Option<&str>, lc_all: Option<&str>, lc_ctype: Option<&str>, lang: Option<&str>) -> bool {
    if matches!(term, Some("dumb" | "linux")) {
        return true;
    }
    let locale = [lc_all, lc_ctype, lang]
        .into_iter()
        .flatten()
        .find(|s| !s.is_empty())
        .unwrap_or("C");
    let l = locale.to_ascii_lowercase();
    !(l.contains("utf-8") || l.contains("utf8"))
}

/// [`wants_ascii`] for this process's environment.
#[must_use]
pub fn env_wants_ascii() -> bool {
    let var = |k| std::env::var(k).ok();
    let (term, all, ctype, lang) = (var("TERM"), var("LC_ALL"), var("LC_CTYPE"), var("LANG"));
    wants_ascii(term.as_deref(), all.as_deref(), ctype.as_deref(), lang.as_deref())
}

/// The action of a key, if it has one.
#[must_use]
pub fn action_for(key: &KeyEvent) -> Option<Action> {
    if key.kind == KeyEventKind::Release {
        return None;
    }
    let ctrl = key.modifiers.contains(KeyModifiers::CONTROL);
    Some(match key.code {
        KeyCode::Char('c') if ctrl => Action::Quit,
        KeyCode::Char('q' | 'Q') | KeyCode::Esc => Action::Quit,
        KeyCode::Char('p' | 'P' | ' ') => Action::TogglePause,
        KeyCode::Left => Action::Angle(-1),
        KeyCode::Right => Action::Angle(1),
        KeyCode::Up => Action::Stiffness(1),
        KeyCode::Down => Action::Stiffness(-1),
        KeyCode::Enter => Action::Send,
        KeyCode::Char('t' | 'T') => Action::ToggleAuto,
        KeyCode::Char('s' | 'S') => Action::Swap,
        KeyCode::Char('a' | 'A') => Action::Arm,
        KeyCode::Char('y' | 'Y') => Action::Yes,
        KeyCode::Char('n' | 'N') => Action::No,
        _ => return None,
    })
}

/// Runs the dashboard until `q`, Ctrl-C, SIGINT or SIGTERM. The terminal is put into
/// raw mode and the alternate screen, and restored on return and on a panic.
///
/// # Errors
/// [`DashError`] if the terminal cannot be used. A stack that is not running is no
/// error: the dashboard says so and waits for it.
pub fn run(opts: &Options) -> Result<(), DashError> {
    if !(1.0..=3600.0).contains(&opts.window_s) {
        return Err(DashError::Window(opts.window_s));
    }
    let mut app = App::new(AppConfig {
        instance: opts.instance.to_string(),
        control: opts.control,
        ascii: opts.ascii,
        window_s: opts.window_s,
    });
    let mut feed = Feed::new(opts.instance.clone(), opts.control);
    let mut terminal = match ratatui::try_init() {
        Ok(t) => t,
        Err(e) => {
            ratatui::restore();
            return Err(e.into());
        }
    };
    let result = run_loop(&mut terminal, &mut app, &mut feed, &opts.instance);
    let _ = terminal.show_cursor();
    ratatui::restore();
    result
}

/// The loop: poll, update, carry out commands, draw if needed, wait for input.
fn run_loop(
    terminal: &mut DefaultTerminal,
    app: &mut App,
    feed: &mut Feed,
    instance: &Instance,
) -> Result<(), DashError> {
    let mut swap: Option<mpsc::Receiver<Result<String, String>>> = None;
    let mut arming: Option<mpsc::Receiver<Result<arm::ArmOutcome, String>>> = None;
    let mut next = Instant::now();
    while app.state == RunState::Running {
        if feed.shutdown_requested() {
            break;
        }
        app.update(feed.poll(app.frames));
        if let Some(rx) = &swap
            && let Ok(result) = rx.try_recv()
        {
            app.swap_finished(result);
            swap = None;
        }
        if let Some(rx) = &arming
            && let Ok(result) = rx.try_recv()
        {
            app.arm_finished(result);
            arming = None;
        }
        for cmd in app.take_commands() {
            match cmd {
                Command::SendSetpoint(sp) => {
                    let r = feed.send_setpoint(sp);
                    app.setpoint_sent(&sp, r);
                }
                Command::Swap => swap = Some(start_swap(instance)),
                Command::Arm => arming = Some(start_arm(instance)),
            }
        }
        if app.dirty {
            app.dirty = false;
            app.frames += 1;
            terminal.draw(|f| f.render_widget(&*app, f.area()))?;
        }
        // Wait for input until the next tick; never spin.
        next += TICK;
        let now = Instant::now();
        if next <= now {
            next = now + TICK;
        }
        let mut timeout = next - now;
        while event::poll(timeout)? {
            match event::read()? {
                Event::Key(key) => {
                    if let Some(a) = action_for(&key) {
                        app.apply(a);
                    }
                }
                Event::Resize(..) => app.dirty = true,
                _ => {}
            }
            if app.state != RunState::Running {
                break;
            }
            timeout = next.saturating_duration_since(Instant::now());
        }
    }
    Ok(())
}

/// How long the dashboard waits for a swap it started.
const SWAP_TIMEOUT: Duration = Duration::from_secs(20);

/// Swaps the `pid` controller (same program, same gains) through the launcher, in a
/// thread with its own bus node (iceoryx2 ports stay on the thread that made them).
/// The result is the launcher's last message, or why it failed.
fn start_swap(instance: &Instance) -> mpsc::Receiver<Result<String, String>> {
    let (tx, rx) = mpsc::channel();
    let instance = instance.clone();
    std::thread::spawn(move || {
        let result = (|| {
            let bus =
                vsj_bus::Bus::open(&instance, "vsj-dash-swap").map_err(|e| format!("cannot open the bus: {e}"))?;
            let client = vsj_bus::client::SwapClient::new(&bus).map_err(|e| e.to_string())?;
            client
                .same_program("pid", None, SWAP_TIMEOUT, |_| {})
                .map(|s| s.message_str().to_string())
                .map_err(|e| e.to_string())
        })();
        let _ = tx.send(result);
    });
    rx
}

/// Sends the operator arm ([`arm::arm`]) in a thread with its own bus node; the result
/// is vsj-io's outcome, or why there was none.
fn start_arm(instance: &Instance) -> mpsc::Receiver<Result<arm::ArmOutcome, String>> {
    let (tx, rx) = mpsc::channel();
    let instance = instance.clone();
    std::thread::spawn(move || {
        let result = arm::arm(&instance, arm::ARM_TIMEOUT).map_err(|e| e.to_string());
        let _ = tx.send(result);
    });
    rx
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ascii_is_chosen_for_dumb_terminals_and_non_utf8_locales() {
        assert!(wants_ascii(Some("dumb"), Some("en_US.UTF-8"), None, None));
        assert!(wants_ascii(Some("linux"), None, None, Some("en_US.UTF-8")));
        assert!(!wants_ascii(Some("xterm-256color"), None, None, Some("en_US.UTF-8")));
        assert!(!wants_ascii(Some("tmux-256color"), None, Some("C.utf8"), Some("C")));
        assert!(
            wants_ascii(Some("xterm"), Some("C"), None, Some("en_US.UTF-8")),
            "LC_ALL wins"
        );
        assert!(
            !wants_ascii(Some("xterm"), Some(""), None, Some("de_DE.UTF-8")),
            "empty is unset"
        );
        assert!(wants_ascii(Some("xterm"), None, None, None), "no locale is C");
        assert!(wants_ascii(Some("xterm"), None, None, Some("POSIX")));
    }

    #[test]
    fn keys_map_to_actions() {
        let k = |code| KeyEvent::new(code, KeyModifiers::NONE);
        assert_eq!(action_for(&k(KeyCode::Char('q'))), Some(Action::Quit));
        assert_eq!(
            action_for(&KeyEvent::new(KeyCode::Char('c'), KeyModifiers::CONTROL)),
            Some(Action::Quit)
        );
        assert_eq!(action_for(&k(KeyCode::Char('c'))), None);
        assert_eq!(action_for(&k(KeyCode::Left)), Some(Action::Angle(-1)));
        assert_eq!(action_for(&k(KeyCode::Up)), Some(Action::Stiffness(1)));
        assert_eq!(action_for(&k(KeyCode::Enter)), Some(Action::Send));
        assert_eq!(action_for(&k(KeyCode::Char('s'))), Some(Action::Swap));
        assert_eq!(action_for(&k(KeyCode::Char('p'))), Some(Action::TogglePause));
        assert_eq!(action_for(&k(KeyCode::Char('t'))), Some(Action::ToggleAuto));
        assert_eq!(action_for(&k(KeyCode::Char('a'))), Some(Action::Arm));
        assert_eq!(action_for(&k(KeyCode::Char('y'))), Some(Action::Yes));
        assert_eq!(action_for(&k(KeyCode::Char('n'))), Some(Action::No));
        let mut release = k(KeyCode::Char('q'));
        release.kind = KeyEventKind::Release;
        assert_eq!(action_for(&release), None);
    }
}
