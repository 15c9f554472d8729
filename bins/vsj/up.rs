//! `vsj up`: start the stack of a launch file, supervise it, stop it in order.

use std::fmt::Write as _;
use std::io::{IsTerminal as _, Write as _};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use vsj_bus::ProcessState;

use anyhow::Context as _;
use clap::Args;
use serde::Serialize;
use vsj_bus::{Instance, IoStatus, ProcessTable, SensorSample, Subscriber};
use vsj_launch::{LaunchConfig, LaunchOptions, Launcher};

use crate::args::{Output, resolve_config};

#[derive(Debug, Args)]
pub struct UpArgs {
    /// Launch file: which processes to start, in which order, how to restart them.
    #[arg(long, value_name = "FILE", default_value = "config/launch.toml")]
    launch: PathBuf,
    /// No dashboard (for services, scripts and tests): logs go to stderr, and a
    /// plain status line to stdout when a process changes state and every 10 s.
    #[arg(long)]
    headless: bool,
    /// With the dashboard in the foreground: let keys change the setpoint and swap.
    #[arg(long)]
    control: bool,
    /// Record every topic of the run to this MCAP file: `vsj record FILE` as its own
    /// process, started before the stack and stopped after it (`vsj record --help`).
    #[arg(long, value_name = "FILE")]
    record: Option<PathBuf>,
}

/// How often the plain status line is printed when nothing changes.
const PLAIN_PERIOD: Duration = Duration::from_secs(10);

/// While the dashboard owns the terminal, `vsj up`'s own log goes to this file.
static LOG_FILE: std::sync::OnceLock<std::sync::Mutex<std::fs::File>> = std::sync::OnceLock::new();

/// The log writer of `vsj`: stderr, or `vsj up`'s log file while the dashboard owns the
/// terminal.
pub struct LogWriter;

impl<'a> tracing_subscriber::fmt::MakeWriter<'a> for LogWriter {
    type Writer = LogSink;

    fn make_writer(&'a self) -> Self::Writer {
        LogSink
    }
}

/// See [`LogWriter`].
pub struct LogSink;

impl std::io::Write for LogSink {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if let Some(file) = LOG_FILE.get() {
            let mut f = file
                .lock()
                .map_err(|_| std::io::Error::other("log file lock poisoned"))?;
            return f.write(buf);
        }
        std::io::stderr().lock().write(buf)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        std::io::stderr().flush()
    }
}

pub fn up(rig: &Path, instance: &Instance, args: &UpArgs, out: Output) -> anyhow::Result<()> {
    let launch_file = resolve_config(&args.launch);
    let config = LaunchConfig::load(&launch_file)?;
    let exe = std::env::current_exe().context("cannot find the vsj executable")?;
    let bin_dir = exe.parent().map(Path::to_path_buf).unwrap_or_default();
    let launch_dir = launch_file
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .map_or_else(|| PathBuf::from("."), Path::to_path_buf);
    let options = LaunchOptions::new(bin_dir, rig, launch_dir);
    let launcher = Launcher::new(&config, instance, options)?;
    let Some(file) = &args.record else {
        return run_stack(launcher, instance, args, out);
    };
    // After the launcher's checks (another launcher, a missing program), before the
    // first process: the recording holds the whole run, and ends after the last process.
    let recorder = crate::record::RecorderProcess::start(file, rig, instance)?;
    let result = run_stack(launcher, instance, args, out);
    let stopped = recorder.stop();
    result.and(stopped)
}

fn run_stack(mut launcher: Launcher, instance: &Instance, args: &UpArgs, out: Output) -> anyhow::Result<()> {
    let on_terminal = !args.headless && !out.json && std::io::stdout().is_terminal();
    if on_terminal {
        return up_with_dashboard(launcher, instance, args);
    }
    let mut view = StatusView::new(&launcher, out.json)?;
    let result = launcher.run(|l| {
        view.tick(l);
        ControlFlow::Continue(())
    });
    if let Err(e) = &result
        && let Some(log) = e.log_file()
    {
        let tail = vsj_launch::log_tail(log, 12);
        if !tail.is_empty() {
            eprintln!("last lines of {}:", log.display());
            for line in tail {
                eprintln!("  {line}");
            }
        }
    }
    result?;
    Ok(())
}

/// `vsj up` on a terminal: the dashboard in the foreground while the launcher supervises
/// the stack; quitting the dashboard (`q`, Ctrl-C) stops the stack in order. The
/// launcher's log goes to `<runtime dir>/logs/vsj-up.log` meanwhile.
fn up_with_dashboard(mut launcher: Launcher, instance: &Instance, args: &UpArgs) -> anyhow::Result<()> {
    let log = instance.runtime_dir().join("logs").join("vsj-up.log");
    let file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log)
        .with_context(|| format!("cannot open {}", log.display()))?;
    println!(
        "vsj up: instance {instance}; starting the stack (log {}; iceoryx2 config {})",
        log.display(),
        launcher.iceoryx2_config().display()
    );
    let _ = LOG_FILE.set(std::sync::Mutex::new(file));
    let opts = vsj_dash::Options {
        instance: instance.clone(),
        control: args.control,
        ascii: vsj_dash::env_wants_ascii(),
        window_s: 10.0,
    };
    let mut dash: Option<std::thread::JoinHandle<Result<(), vsj_dash::DashError>>> = None;
    let result = launcher.run(|l| {
        match &dash {
            None if l.phase() == vsj_launch::Phase::Running => {
                let opts = opts.clone();
                dash = Some(std::thread::spawn(move || vsj_dash::run(&opts)));
            }
            Some(h) if h.is_finished() => return ControlFlow::Break(()),
            _ => {}
        }
        ControlFlow::Continue(())
    });
    // The stack stopped (or failed to start): make sure the dashboard leaves too.
    vsj_bus::request_shutdown();
    let dash_result = dash.map(|h| h.join());
    if let Err(e) = &result
        && let Some(log) = e.log_file()
    {
        for line in vsj_launch::log_tail(log, 12) {
            eprintln!("  {line}");
        }
    }
    result?;
    match dash_result {
        Some(Ok(Err(e))) => anyhow::bail!("dashboard: {e} (the stack was stopped; use --headless without a terminal)"),
        Some(Err(_)) => anyhow::bail!("the dashboard panicked (the stack was stopped)"),
        _ => {}
    }
    println!("vsj up: instance {instance} stopped");
    Ok(())
}

/// The headless foreground status: a plain line on every state change and every 10 s.
struct StatusView {
    sensors: Subscriber<SensorSample>,
    io: Subscriber<IoStatus>,
    last_sensor: Option<SensorSample>,
    last_io: Option<IoStatus>,
    json: bool,
    last_draw: Option<Instant>,
    last_states: Vec<(String, u8, u32)>,
}

#[derive(Serialize)]
struct UpLine<'a> {
    processes: Vec<ProcLine<'a>>,
    seq: Option<u64>,
    rate_hz: Option<f64>,
    hold: Option<bool>,
    deadline_misses: Option<u64>,
}

#[derive(Serialize)]
struct ProcLine<'a> {
    name: &'a str,
    state: &'static str,
    pid: u32,
    restarts: u32,
}

impl StatusView {
    fn new(launcher: &Launcher, json: bool) -> anyhow::Result<Self> {
        let bus = launcher.bus();
        Ok(Self {
            // Only the newest sample matters here.
            sensors: bus.subscriber_with_buffer::<SensorSample>(1)?,
            io: bus.subscriber_with_buffer::<IoStatus>(1)?,
            last_sensor: None,
            last_io: None,
            json,
            last_draw: None,
            last_states: Vec::new(),
        })
    }

    fn tick(&mut self, launcher: &Launcher) {
        let now = Instant::now();
        let table = launcher.table();
        let states: Vec<(String, u8, u32)> = table
            .processes()
            .iter()
            .map(|e| (e.name_str().to_owned(), e.state, e.restarts))
            .collect();
        let changed = states != self.last_states;
        let due = self.last_draw.is_none_or(|t| now.duration_since(t) >= PLAIN_PERIOD);
        if !(due || changed) {
            return;
        }
        self.last_states = states;
        self.last_draw = Some(now);
        if let Ok(Some(s)) = self.sensors.latest() {
            self.last_sensor = Some(s);
        }
        if let Ok(Some(s)) = self.io.latest() {
            self.last_io = Some(s);
        }
        let mut stdout = std::io::stdout().lock();
        let result = if self.json {
            writeln!(stdout, "{}", self.json_line(&table))
        } else {
            writeln!(stdout, "{}", self.text_line(&table))
        };
        // stdout closed (a pipe whose reader went away): keep supervising silently.
        if result.is_err() {
            self.json = false;
        }
    }

    fn text_line(&self, table: &ProcessTable) -> String {
        let mut line = String::new();
        for (i, e) in table.processes().iter().enumerate() {
            if i > 0 {
                line.push_str(" | ");
            }
            let state = ProcessState::name_of(e.state);
            let state = if e.state == ProcessState::Failed.code() {
                "FAILED"
            } else {
                state
            };
            let _ = write!(line, "{} {state}", e.name_str());
            if e.restarts > 0 {
                let _ = write!(line, " (restarts {})", e.restarts);
            }
        }
        match self.last_sensor {
            Some(s) => {
                let _ = write!(line, " | seq {}", s.seq);
            }
            None => line.push_str(" | seq -"),
        }
        if let Some(io) = self.last_io {
            let _ = write!(
                line,
                " | {:.0} Hz | hold {} | misses {}",
                io.rate_hz,
                if io.hold_active != 0 { "ON" } else { "off" },
                io.deadline_misses
            );
        }
        line
    }

    fn json_line(&self, table: &ProcessTable) -> String {
        let line = UpLine {
            processes: table
                .processes()
                .iter()
                .map(|e| ProcLine {
                    name: e.name_str(),
                    state: ProcessState::name_of(e.state),
                    pid: e.pid,
                    restarts: e.restarts,
                })
                .collect(),
            seq: self.last_sensor.map(|s| s.seq),
            rate_hz: self.last_io.map(|s| s.rate_hz),
            hold: self.last_io.map(|s| s.hold_active != 0),
            deadline_misses: self.last_io.map(|s| s.deadline_misses),
        };
        serde_json::to_string(&line).unwrap_or_default()
    }
}
