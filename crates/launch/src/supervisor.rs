//! The launcher: starts the processes of a [`LaunchConfig`] in dependency order,
//! supervises and restarts them, publishes the [`ProcessTable`], and stops them in
//! reverse order.

use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::{self, Write as _};
use std::ops::ControlFlow;
use std::os::unix::process::{CommandExt as _, ExitStatusExt as _};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};
use vsj_bus::ExitKind;
use vsj_bus::HealthState;
use vsj_bus::ProcessState;

use tracing::{debug, error, info, warn};
use vsj_bus::controller::{CONTROLLER_ID_ENV, STANDBY_ENV};
use vsj_bus::{
    ActivateClient, ActivateRequest, Bus, Health, INSTANCE_ENV, Instance, NodeLiveness, ProcessEntry, ProcessTable,
    Publisher, Subscriber, SwapRequest, SwapStatus, WaitOutcome, monotonic_ns,
};

use crate::config::{LaunchConfig, ProcessSpec, Ready, Role, expand};
use crate::policy::{Backoff, RestartBudget, RestartDecision};
use crate::signal::{Signal, is_alive, prepare_child, realtime_priority_of, send_signal, signal_name};

mod error;
mod spawn;
mod swap;
pub use error::LaunchError;
use spawn::{resolve_program, spawn_child, take_lock};
use swap::{Retiring, Swap};

/// The iceoryx2 node name of the launcher (`vsj up`); also the name of its
/// [`Health`]. Two launchers of one instance are refused.
pub const LAUNCHER_NODE: &str = "vsj-up";

/// How often the launcher publishes the [`ProcessTable`] (and at once on a change).
pub const TABLE_PERIOD: Duration = Duration::from_millis(500);

/// Where a process's output goes: `<runtime dir>/logs/<name>.log`.
#[must_use]
pub fn log_file(instance: &Instance, process: &str) -> PathBuf {
    instance.runtime_dir().join("logs").join(format!("{process}.log"))
}

/// The last `n` lines of `file` (empty if it cannot be read), for error reports.
#[must_use]
pub fn log_tail(file: &Path, n: usize) -> Vec<String> {
    let Ok(text) = std::fs::read(file) else {
        return Vec::new();
    };
    // Only the end matters; a long log is not read as a whole string.
    let start = text.len().saturating_sub(64 * 1024);
    let text = String::from_utf8_lossy(&text[start..]);
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(n)..]
        .iter()
        .map(|l| (*l).to_owned())
        .collect()
}

/// Settings of a [`Launcher`] that do not come from the launch file.
#[derive(Debug, Clone)]
pub struct LaunchOptions {
    /// Where bare `bin` names are looked up first: the directory of the running `vsj`.
    pub bin_dir: PathBuf,
    /// The value of `{rig}`.
    pub rig_file: PathBuf,
    /// The value of `{launch_dir}`: the launch file's directory.
    pub launch_dir: PathBuf,
    /// How often children are polled for exits and readiness.
    pub poll_period: Duration,
}

impl LaunchOptions {
    /// Options for programs in `bin_dir`, with polling every 25 ms.
    #[must_use]
    pub fn new(bin_dir: impl Into<PathBuf>, rig_file: impl Into<PathBuf>, launch_dir: impl Into<PathBuf>) -> Self {
        Self {
            bin_dir: bin_dir.into(),
            rig_file: rig_file.into(),
            launch_dir: launch_dir.into(),
            poll_period: Duration::from_millis(25),
        }
    }
}

/// Whether the stack is coming up, up, or going down.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Processes are being started one after the other.
    Starting,
    /// Every process has been started and became ready once.
    Running,
    /// Shutting down, or shut down.
    Stopping,
}

#[derive(Debug)]
struct Proc {
    spec: ProcessSpec,
    program: PathBuf,
    args: Vec<String>,
    env: Vec<(String, String)>,
    /// The CPUs it is pinned to (`cpus` resolved on this machine); `None`: anywhere.
    cpus: Option<Vec<usize>>,
    log: PathBuf,
    state: ProcessState,
    child: Option<Child>,
    started: Option<Instant>,
    started_ns: u64,
    restart_at: Option<Instant>,
    restarts: u32,
    budget: RestartBudget,
    last_exit: Option<ExitStatus>,
    health: Option<u8>,
    ever_ready: bool,
    /// When the launcher last said this process is waiting (for its rig, ...).
    waiting_said_at: Option<Instant>,
}

impl Proc {
    fn pid(&self) -> u32 {
        self.child.as_ref().map_or(0, Child::id)
    }

    fn entry(&self) -> ProcessEntry {
        let (kind, code) = match self.last_exit {
            None => (ExitKind::None.code(), 0),
            Some(s) => match (s.code(), s.signal()) {
                (Some(c), _) => (ExitKind::Code.code(), c),
                (None, Some(sig)) => (ExitKind::Signal.code(), sig),
                (None, None) => (ExitKind::None.code(), 0),
            },
        };
        let mut e = ProcessEntry {
            pid: self.pid(),
            restarts: self.restarts,
            last_exit: code,
            state: self.state.code(),
            role: self.spec.role.code(),
            last_exit_kind: kind,
            health: self.health.unwrap_or(ProcessEntry::NO_HEALTH),
            started_ns: if self.child.is_some() { self.started_ns } else { 0 },
            ..ProcessEntry::default()
        };
        e.set_name(&self.spec.name);
        e
    }
}

/// How a process ended, for logs and errors: `exit status 1`, `killed by SIGKILL`.
#[must_use]
pub fn describe_exit(status: ExitStatus) -> String {
    match (status.code(), status.signal()) {
        (Some(code), _) => format!("exit status {code}"),
        (None, Some(sig)) => format!("killed by {}", signal_name(sig)),
        (None, None) => format!("{status}"),
    }
}

/// How often the launcher repeats that a process is still waiting.
const WAITING_NOTE_EVERY: Duration = Duration::from_secs(10);

fn is_ready_health(state: u8) -> bool {
    HealthState::try_from(state)
        .is_ok_and(|s| matches!(s, HealthState::Running | HealthState::Standby | HealthState::Active))
}

/// Starts, supervises and stops one instance's process set.
///
/// ```no_run
/// use std::ops::ControlFlow;
/// use std::path::Path;
/// use vsj_bus::Instance;
/// use vsj_launch::{LaunchConfig, LaunchOptions, Launcher};
///
/// # fn main() -> Result<(), Box<dyn std::error::Error>> {
/// let config = LaunchConfig::load(Path::new("config/launch.toml"))?;
/// let instance = Instance::from_env_or(None)?;
/// let options = LaunchOptions::new("target/release", "config/rig.toml", "config");
/// let mut launcher = Launcher::new(&config, &instance, options)?;
/// // Until Ctrl-C / SIGTERM; then the stack is stopped in reverse order.
/// launcher.run(|_| ControlFlow::Continue(()))?;
/// # Ok(())
/// # }
/// ```
#[derive(Debug)]
pub struct Launcher {
    instance: Instance,
    procs: Vec<Proc>,
    phase: Phase,
    poll_period: Duration,
    last_publish: Option<Instant>,
    changed: bool,
    started_at: Instant,
    steps: u64,
    health_sub: Subscriber<Health>,
    health_pub: Publisher<Health>,
    table_pub: Publisher<ProcessTable>,
    swap_sub: Subscriber<SwapRequest>,
    swap_pub: Publisher<SwapStatus>,
    activate: Option<ActivateClient>,
    /// The swap in progress, if any (one at a time).
    swap: Option<Swap>,
    /// Replaced controllers being stopped.
    retiring: Vec<Retiring>,
    /// Where the instance's iceoryx2 config was written.
    iceoryx2_config: PathBuf,
    // Dropped last: the bus node outlives its ports; the lock outlives the node.
    bus: Bus,
    _lock: File,
}

impl Launcher {
    /// Prepares a stack: takes the instance's launcher lock (refusing if another
    /// launcher runs it), cleans up what a killed stack left behind, opens the bus and
    /// resolves every program. Starts nothing yet.
    ///
    /// # Errors
    /// [`LaunchError`] if another launcher runs the instance, a program is missing, a
    /// placeholder is unknown, or the bus cannot be opened.
    pub fn new(config: &LaunchConfig, instance: &Instance, options: LaunchOptions) -> Result<Self, LaunchError> {
        let runtime = instance.runtime_dir();
        let log_dir = runtime.join("logs");
        std::fs::create_dir_all(&log_dir).map_err(|source| LaunchError::Prepare {
            path: log_dir.clone(),
            source,
        })?;
        let lock = take_lock(instance, &runtime.join("up.lock"))?;
        // For iox2 and Python, C or C++ clients (docs/data.md), before any process starts.
        let iceoryx2_config = vsj_bus::write_iceoryx2_config(instance).map_err(|e| match e {
            vsj_bus::AdminError::Io { path, source, .. } => LaunchError::Prepare {
                path: path.into(),
                source,
            },
            other => LaunchError::Prepare {
                path: vsj_bus::iceoryx2_config_path(instance),
                source: std::io::Error::other(other.to_string()),
            },
        })?;

        // The lock is authoritative; the node list also catches a launcher that runs
        // with another run-time directory (and names its pid).
        let nodes = vsj_bus::list_nodes(instance).unwrap_or_default();
        if let Some(other) = nodes
            .iter()
            .find(|n| n.state == NodeLiveness::Alive && n.name == LAUNCHER_NODE)
        {
            return Err(LaunchError::AlreadyRunning {
                instance: instance.clone(),
                pid: other.pid,
            });
        }
        let others: Vec<String> = nodes
            .iter()
            .filter(|n| n.state == NodeLiveness::Alive)
            .map(|n| format!("{} (pid {})", n.name, n.pid.map_or("?".into(), |p| p.to_string())))
            .collect();
        if !others.is_empty() {
            warn!(
                "instance {instance} already has live processes that this launcher did not start: {}; \
                 they may conflict with the stack",
                others.join(", ")
            );
        }
        match vsj_bus::cleanup_dead_nodes(instance) {
            Ok(0) => debug!("no dead nodes in instance {instance}"),
            Ok(n) => info!("cleaned up {n} dead node(s) left in instance {instance} by an earlier stack"),
            Err(e) => warn!("cannot clean up dead nodes of instance {instance}: {e}"),
        }

        let absolute = |p: &Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
        let vars: BTreeMap<String, String> = [
            ("instance", instance.to_string()),
            ("runtime_dir", runtime.display().to_string()),
            ("rig", absolute(&options.rig_file).display().to_string()),
            ("launch_dir", absolute(&options.launch_dir).display().to_string()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_owned(), v))
        .collect();

        let allowed = vsj_rt::allowed_cpus().unwrap_or_default();
        let mut procs = Vec::new();
        for spec in config.in_start_order() {
            let expand_for = |s: &str| {
                expand(s, &vars).map_err(|reason| LaunchError::Expand {
                    process: spec.name.clone(),
                    reason,
                })
            };
            let bin = expand_for(&spec.bin)?;
            let program = resolve_program(&bin, &options.bin_dir).map_err(|searched| LaunchError::NotFound {
                process: spec.name.clone(),
                bin: bin.clone(),
                searched,
            })?;
            let args = spec.args.iter().map(|a| expand_for(a)).collect::<Result<_, _>>()?;
            let mut env: Vec<(String, String)> = spec
                .env
                .iter()
                .map(|(k, v)| Ok((k.clone(), expand_for(v)?)))
                .collect::<Result<_, LaunchError>>()?;
            // The wait keys, unless the process's `env` says otherwise.
            let mut set_default = |k: &str, v: Option<String>| {
                if let Some(v) = v
                    && !env.iter().any(|(e, _)| e == k)
                {
                    env.push((k.to_owned(), v));
                }
            };
            set_default(vsj_bus::WAIT_ENV, spec.wait.map(|w| w.to_string()));
            set_default(vsj_bus::SPIN_LIMIT_ENV, spec.spin_limit_us.map(|u| u.to_string()));
            let cpus = spec.cpus.as_ref().and_then(|c| {
                let resolved = c.resolve(&allowed);
                if resolved.is_empty() {
                    warn!(
                        "{}: none of cpus {c:?} is available here (this machine lets vsj use {allowed:?}); \
                         it runs unpinned",
                        spec.name
                    );
                    None
                } else {
                    Some(resolved)
                }
            });
            procs.push(Proc {
                program,
                args,
                env,
                cpus,
                log: log_file(instance, &spec.name),
                state: ProcessState::Pending,
                child: None,
                started: None,
                started_ns: 0,
                restart_at: None,
                restarts: 0,
                budget: RestartBudget::new(
                    spec.max_restarts,
                    spec.restart_window(),
                    Backoff::from_ms(spec.backoff_ms),
                ),
                last_exit: None,
                health: None,
                ever_ready: false,
                waiting_said_at: None,
                spec: spec.clone(),
            });
        }

        let bus = Bus::open(instance, LAUNCHER_NODE).map_err(|e| LaunchError::bus(instance, "open the node", e))?;
        // Subscribe to health before any child exists, so no first report is missed.
        let health_sub = bus
            .subscriber::<Health>()
            .map_err(|e| LaunchError::bus(instance, "subscribe to health", e))?;
        let health_pub = bus
            .publisher::<Health>()
            .map_err(|e| LaunchError::bus(instance, "publish health", e))?;
        let table_pub = bus
            .publisher::<ProcessTable>()
            .map_err(|e| LaunchError::bus(instance, "publish the process table", e))?;
        let swap_sub = bus
            .subscriber::<SwapRequest>()
            .map_err(|e| LaunchError::bus(instance, "subscribe to swap requests", e))?;
        let swap_pub = bus
            .publisher::<SwapStatus>()
            .map_err(|e| LaunchError::bus(instance, "publish swap status", e))?;

        Ok(Self {
            instance: instance.clone(),
            procs,
            phase: Phase::Starting,
            poll_period: options.poll_period,
            last_publish: None,
            changed: true,
            started_at: Instant::now(),
            steps: 0,
            health_sub,
            health_pub,
            table_pub,
            swap_sub,
            swap_pub,
            activate: None,
            swap: None,
            retiring: Vec::new(),
            iceoryx2_config,
            bus,
            _lock: lock,
        })
    }

    /// The instance.
    #[must_use]
    pub fn instance(&self) -> &Instance {
        &self.instance
    }

    /// Where the instance's iceoryx2 config was written for other tools
    /// ([`vsj_bus::iceoryx2_config_path`]).
    #[must_use]
    pub fn iceoryx2_config(&self) -> &Path {
        &self.iceoryx2_config
    }

    /// The launcher's bus (to subscribe to the stack's topics from the same thread).
    #[must_use]
    pub fn bus(&self) -> &Bus {
        &self.bus
    }

    /// Where the stack is.
    #[must_use]
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The process table as it would be published now.
    #[must_use]
    pub fn table(&self) -> ProcessTable {
        let mut table = ProcessTable {
            stamp_ns: monotonic_ns(),
            launcher_pid: std::process::id(),
            ..ProcessTable::default()
        };
        for p in &self.procs {
            table.push(p.entry());
        }
        table
    }

    /// Starts the stack and supervises it until SIGINT/SIGTERM arrives or `tick`
    /// (called after every poll, about every 25 ms) returns `Break`; then stops it in
    /// reverse start order. A Ctrl-C while starting stops what was started and
    /// returns `Ok`.
    ///
    /// # Errors
    /// [`LaunchError`] if a process cannot be started or does not become ready on its
    /// first start; what was started is stopped before returning.
    pub fn run(&mut self, mut tick: impl FnMut(&Launcher) -> ControlFlow<()>) -> Result<(), LaunchError> {
        let result = self.supervise(&mut tick);
        self.shutdown();
        result
    }

    fn supervise(&mut self, tick: &mut impl FnMut(&Launcher) -> ControlFlow<()>) -> Result<(), LaunchError> {
        info!(
            "starting instance {} ({} processes; logs in {}; iceoryx2 config for iox2 and other clients in {})",
            self.instance,
            self.procs.len(),
            self.instance.runtime_dir().join("logs").display(),
            self.iceoryx2_config.display()
        );
        loop {
            if self.bus.shutdown_requested() {
                info!("shutdown requested");
                return Ok(());
            }
            self.step(Instant::now())?;
            if tick(self).is_break() {
                info!("stop requested");
                return Ok(());
            }
            if self.bus.sleep(self.poll_period) == WaitOutcome::Interrupted {
                info!("shutdown requested");
                return Ok(());
            }
        }
    }

    /// One supervision step at `now`: reads health, reaps exited children and
    /// restarts them per policy, checks readiness, starts the next process while the
    /// stack comes up, and publishes the table when due.
    ///
    /// # Errors
    /// [`LaunchError`] for a failure on a process's first start.
    pub fn step(&mut self, now: Instant) -> Result<(), LaunchError> {
        self.steps += 1;
        self.read_health();
        for i in 0..self.procs.len() {
            self.reap(i, now)?;
        }
        for i in 0..self.procs.len() {
            self.check_ready(i, now)?;
        }
        for i in 0..self.procs.len() {
            let p = &self.procs[i];
            if p.state == ProcessState::Restarting && p.restart_at.is_some_and(|t| now >= t) {
                self.procs[i].restarts += 1;
                if let Err(e) = self.spawn(i, now) {
                    error!("{e}");
                    self.after_exit(i, None, now)?;
                }
            }
        }
        if self.phase == Phase::Starting {
            self.start_next(now)?;
        }
        self.poll_swaps(now);
        self.publish_if_due(now);
        Ok(())
    }

    /// Stops every process in reverse start order (SIGTERM, then SIGKILL after its
    /// `stop_timeout_ms`), cleans up dead nodes and publishes the final table.
    pub fn shutdown(&mut self) {
        let running = self.procs.iter().any(|p| p.child.is_some());
        if self.phase == Phase::Stopping && !running {
            return;
        }
        self.phase = Phase::Stopping;
        if running {
            info!("stopping instance {}", self.instance);
        }
        if let Some(mut sw) = self.swap.take() {
            warn!(
                "stopping: abandoning the swap of {} (new pid {})",
                self.procs[sw.slot].spec.name,
                sw.child.id()
            );
            let _ = send_signal(sw.child.id(), Signal::Kill);
            let _ = sw.child.wait();
        }
        for mut r in std::mem::take(&mut self.retiring) {
            let _ = send_signal(r.child.id(), Signal::Kill);
            let _ = r.child.wait();
        }
        for i in (0..self.procs.len()).rev() {
            self.stop(i);
        }
        match self.bus.cleanup_dead_nodes() {
            0 => {}
            n => info!("cleaned up {n} dead node(s)"),
        }
        self.changed = true;
        self.publish_if_due(Instant::now());
        info!("instance {} stopped", self.instance);
    }

    fn read_health(&mut self) {
        let procs = &mut self.procs;
        let mut changed = false;
        let swap = &mut self.swap;
        let result = self.health_sub.drain(|h| {
            if let Some(sw) = swap.as_mut()
                && sw.child.id() == h.pid
            {
                sw.health = Some(h.state);
            }
            if let Some(p) = procs.iter_mut().find(|p| p.child.is_some() && p.pid() == h.pid)
                && p.health != Some(h.state)
            {
                debug!(
                    "{}: health {} ({})",
                    p.spec.name,
                    HealthState::name_of(h.state),
                    h.name_str()
                );
                p.health = Some(h.state);
                changed = true;
            }
        });
        if let Err(e) = result {
            debug!("reading health: {e}");
        }
        self.changed |= changed;
    }

    fn reap(&mut self, i: usize, now: Instant) -> Result<(), LaunchError> {
        let p = &mut self.procs[i];
        let Some(child) = p.child.as_mut() else {
            return Ok(());
        };
        match child.try_wait() {
            Ok(None) => Ok(()),
            Ok(Some(status)) => self.after_exit(i, Some(status), now),
            Err(e) => {
                // Should not happen for our own child; treat it as gone.
                warn!("{}: cannot poll pid {}: {e}", p.spec.name, child.id());
                self.after_exit(i, None, now)
            }
        }
    }

    /// Bookkeeping after process `i` ended with `status` (None: it could not be
    /// started or polled).
    fn after_exit(&mut self, i: usize, status: Option<ExitStatus>, now: Instant) -> Result<(), LaunchError> {
        let phase = self.phase;
        let p = &mut self.procs[i];
        let pid = p.pid();
        p.child = None;
        p.health = None;
        p.last_exit = status;
        self.changed = true;
        let what = status.map_or_else(|| "could not be started".to_owned(), describe_exit);
        let success = status.is_some_and(|s| s.success());
        // A killed process leaves its iceoryx2 resources; free its port slots before
        // a new one starts.
        let cleaned = self.bus.cleanup_dead_nodes();
        if cleaned > 0 {
            debug!("cleaned up {cleaned} dead node(s) after {} exited", p.spec.name);
        }
        if phase == Phase::Starting && !p.ever_ready {
            p.state = ProcessState::Failed;
            return Err(LaunchError::ExitedWhileStarting {
                process: p.spec.name.clone(),
                status: what,
                log: p.log.clone(),
            });
        }
        if !p.spec.restart.restarts(success) {
            if success {
                p.state = ProcessState::Stopped;
                info!(
                    "{} (pid {pid}) exited ({what}); restart policy {:?}: not restarted",
                    p.spec.name, p.spec.restart
                );
            } else {
                p.state = ProcessState::Failed;
                error!(
                    "{} (pid {pid}) FAILED ({what}); restart policy {:?}: not restarted; \
                     the stack runs on without it; see its log {}",
                    p.spec.name,
                    p.spec.restart,
                    p.log.display()
                );
            }
            return Ok(());
        }
        match p.budget.on_exit(now) {
            RestartDecision::Restart { attempt, delay } => {
                p.state = ProcessState::Restarting;
                p.restart_at = Some(now + delay);
                warn!(
                    "{} (pid {pid}) exited ({what}); restarting in {} ms (restart {attempt} of at most {} \
                     within {} s); log {}",
                    p.spec.name,
                    delay.as_millis(),
                    p.spec.max_restarts,
                    p.spec.restart_window_s,
                    p.log.display()
                );
            }
            RestartDecision::GiveUp { restarts_in_window } => {
                p.state = ProcessState::Failed;
                error!(
                    "{} (pid {pid}) exited ({what}) after {restarts_in_window} restart(s) within {} s: \
                     giving up, it is FAILED; the stack runs on without it; see its log {}",
                    p.spec.name,
                    p.spec.restart_window_s,
                    p.log.display()
                );
            }
        }
        Ok(())
    }

    fn check_ready(&mut self, i: usize, now: Instant) -> Result<(), LaunchError> {
        let p = &mut self.procs[i];
        if p.state != ProcessState::Starting || p.child.is_none() {
            return Ok(());
        }
        let ready = match p.spec.ready {
            Ready::Started => true,
            Ready::Health => p.health.is_some_and(is_ready_health),
        };
        let since = p.started.map_or(Duration::ZERO, |t| now.saturating_duration_since(t));
        if ready {
            p.state = ProcessState::Running;
            p.ever_ready = true;
            self.changed = true;
            info!("{} is ready (pid {}, {} ms)", p.spec.name, p.pid(), since.as_millis());
            return Ok(());
        }
        let waiting = p.health == Some(HealthState::Waiting.code());
        if since < p.spec.ready_timeout() {
            // A process waiting for something outside the stack (vsj-io for its rig's
            // port): say so now and then, and go on waiting up to its ready_timeout_ms.
            if waiting
                && p.waiting_said_at
                    .is_none_or(|t| now.saturating_duration_since(t) >= WAITING_NOTE_EVERY)
            {
                p.waiting_said_at = Some(now);
                warn!(
                    "{} is waiting (for its rig's serial port: powered and plugged in?), {} s so far; it may \
                     wait up to ready_timeout_ms = {} ms; see its log {}",
                    p.spec.name,
                    since.as_secs(),
                    p.spec.ready_timeout_ms,
                    p.log.display()
                );
            }
            return Ok(());
        }
        let what = match (p.spec.ready, waiting) {
            (Ready::Health, true) => "it was still waiting for its rig's serial port",
            (Ready::Health, false) => "a health report running, standby or active from its pid",
            (Ready::Started, _) => "started",
        };
        if self.phase == Phase::Starting && !p.ever_ready {
            p.state = ProcessState::Failed;
            return Err(LaunchError::NotReady {
                process: p.spec.name.clone(),
                timeout_ms: p.spec.ready_timeout_ms,
                what,
                log: p.log.clone(),
            });
        }
        error!(
            "{} (pid {}) was not ready within {} ms after a restart ({what}); stopping it; see its log {}",
            p.spec.name,
            p.pid(),
            p.spec.ready_timeout_ms,
            p.log.display()
        );
        let status = self.terminate(i);
        self.after_exit(i, status, now)
    }

    fn start_next(&mut self, now: Instant) -> Result<(), LaunchError> {
        if self.procs.iter().any(|p| p.state == ProcessState::Starting) {
            return Ok(());
        }
        let Some(i) = self.procs.iter().position(|p| p.state == ProcessState::Pending) else {
            self.phase = Phase::Running;
            info!(
                "instance {} is up: {} process(es) in {} ms",
                self.instance,
                self.procs.len(),
                self.started_at.elapsed().as_millis()
            );
            return Ok(());
        };
        for dep in &self.procs[i].spec.after {
            let Some(d) = self.procs.iter().find(|p| p.spec.name == *dep) else {
                continue;
            };
            match d.state {
                ProcessState::Running => {}
                ProcessState::Failed | ProcessState::Stopped => {
                    return Err(LaunchError::DependencyFailed {
                        process: self.procs[i].spec.name.clone(),
                        dependency: dep.clone(),
                    });
                }
                // Restarting: wait until it is back.
                _ => return Ok(()),
            }
        }
        self.spawn(i, now)
    }

    fn spawn(&mut self, i: usize, now: Instant) -> Result<(), LaunchError> {
        let instance = self.instance.clone();
        let p = &mut self.procs[i];
        let child = spawn_child(
            &instance,
            &p.spec,
            &p.program,
            &p.args,
            &p.env,
            p.cpus.as_deref(),
            &p.log,
        )?;
        p.child = Some(child);
        p.state = ProcessState::Starting;
        p.started = Some(now);
        p.started_ns = monotonic_ns();
        p.restart_at = None;
        p.health = None;
        self.changed = true;
        // Publish at once: `vsj status` and tests see the new pid.
        self.publish_if_due(now);
        Ok(())
    }

    /// SIGTERM, wait up to the stop timeout, SIGKILL; returns how it ended.
    fn terminate(&mut self, i: usize) -> Option<ExitStatus> {
        let p = &mut self.procs[i];
        let child = p.child.as_mut()?;
        let pid = child.id();
        if let Ok(Some(status)) = child.try_wait() {
            return Some(status);
        }
        let t0 = Instant::now();
        if let Err(e) = send_signal(pid, Signal::Term) {
            warn!("{}: cannot send SIGTERM to pid {pid}: {e}", p.spec.name);
        }
        let timeout = p.spec.stop_timeout();
        loop {
            match child.try_wait() {
                Ok(Some(status)) => {
                    info!(
                        "stopped {} (pid {pid}, {}) in {} ms",
                        p.spec.name,
                        describe_exit(status),
                        t0.elapsed().as_millis()
                    );
                    return Some(status);
                }
                Ok(None) if t0.elapsed() < timeout => std::thread::sleep(Duration::from_millis(5)),
                Ok(None) => break,
                Err(e) => {
                    warn!("{}: cannot poll pid {pid}: {e}", p.spec.name);
                    break;
                }
            }
        }
        warn!(
            "{} (pid {pid}) did not exit within {} ms of SIGTERM: sending SIGKILL",
            p.spec.name, p.spec.stop_timeout_ms
        );
        if let Err(e) = send_signal(pid, Signal::Kill)
            && is_alive(pid)
        {
            error!("{}: cannot kill pid {pid}: {e}", p.spec.name);
        }
        child.wait().ok()
    }

    fn stop(&mut self, i: usize) {
        let p = &mut self.procs[i];
        match p.state {
            ProcessState::Pending | ProcessState::Restarting => {
                p.state = ProcessState::Stopped;
                self.changed = true;
            }
            _ if p.child.is_some() => {
                p.state = ProcessState::Stopping;
                self.changed = true;
                self.publish_if_due(Instant::now());
                let status = self.terminate(i);
                let p = &mut self.procs[i];
                p.child = None;
                p.health = None;
                p.last_exit = status;
                p.state = ProcessState::Stopped;
                self.changed = true;
                self.publish_if_due(Instant::now());
            }
            _ => {}
        }
    }

    fn publish_if_due(&mut self, now: Instant) {
        let due = self.changed
            || self
                .last_publish
                .is_none_or(|t| now.saturating_duration_since(t) >= TABLE_PERIOD);
        if !due {
            return;
        }
        if let Err(e) = self.table_pub.publish_and_notify(self.table()) {
            debug!("publishing the process table: {e}");
        }
        let mut health = Health::new(
            LAUNCHER_NODE,
            if self.phase == Phase::Stopping {
                HealthState::Stopping
            } else if self.phase == Phase::Starting {
                HealthState::Starting
            } else {
                HealthState::Running
            },
        );
        health.cycles = self.steps;
        if let Err(e) = self.health_pub.publish(health) {
            debug!("publishing health: {e}");
        }
        self.last_publish = Some(now);
        self.changed = false;
    }
}

impl Drop for Launcher {
    fn drop(&mut self) {
        // Never leave children behind, even on a panic or an early return.
        self.shutdown();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn programs_resolve_in_bin_dir_then_path() {
        let dir = std::env::temp_dir();
        assert!(resolve_program("sh", &dir).is_ok_and(|p| p.ends_with("sh")));
        let missing = resolve_program("vsj-no-such-program", Path::new("/nonexistent")).unwrap_err();
        assert_eq!(
            missing,
            [
                PathBuf::from("/nonexistent/vsj-no-such-program"),
                PathBuf::from("$PATH")
            ]
        );
        assert!(resolve_program("/bin/sh", &dir).is_ok());
        assert!(resolve_program("./nope/x", &dir).is_err());
    }

    #[test]
    fn exits_are_described() {
        assert_eq!(describe_exit(ExitStatus::from_raw(0)), "exit status 0");
        assert_eq!(describe_exit(ExitStatus::from_raw(2 << 8)), "exit status 2");
        assert_eq!(describe_exit(ExitStatus::from_raw(9)), "killed by SIGKILL");
    }

    #[test]
    fn published_table_serializes_used_entries_with_string_names() {
        let mut table = ProcessTable {
            launcher_pid: 7,
            ..ProcessTable::default()
        };
        let mut e = ProcessEntry {
            pid: 42,
            state: ProcessState::Running.code(),
            role: crate::Role::Io.code(),
            health: ProcessEntry::NO_HEALTH,
            ..ProcessEntry::default()
        };
        e.set_name("io");
        assert!(table.push(e));
        let json = serde_json::to_value(table).unwrap();
        assert_eq!(json["launcher_pid"], 7);
        assert_eq!(json["processes"].as_array().map(Vec::len), Some(1));
        assert_eq!(json["processes"][0]["name"], "io");
        assert_eq!(json["processes"][0]["role"], vsj_bus::ProcessRole::Io.code());
        let back: ProcessTable = serde_json::from_value(json).unwrap();
        assert_eq!(back, table);
        assert_eq!(vsj_bus::ProcessRole::name_of(back.entries[0].role), "io");
    }

    #[test]
    fn log_tail_returns_last_lines() {
        let file = std::env::temp_dir().join(format!("vsj-launch-tail-{}.log", std::process::id()));
        std::fs::write(&file, "a\nb\nc\n").unwrap();
        assert_eq!(log_tail(&file, 2), ["b", "c"]);
        assert_eq!(log_tail(&file, 10), ["a", "b", "c"]);
        std::fs::remove_file(&file).unwrap();
        assert!(log_tail(&file, 2).is_empty());
    }
}
