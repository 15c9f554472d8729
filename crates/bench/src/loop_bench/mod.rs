//! `vsj bench loop`: the real process set on the simulator, timed per cycle, once per
//! wait mode.
//!
//! Each run starts the launch file's processes in a fresh, isolated instance, with the
//! simulator at `--rate` and vsj-io's command deadline from the rig file (at most 60 %
//! of the period), and records vsj-io's [`CycleTiming`] of every cycle (frame read ->
//! command written), the simulator's send time of every frame ([`SimTruth::sent_ns`]),
//! the processes' [`Health`] wait reports and their CPU time (`/proc/<pid>/stat`) over
//! the measured window. `--wait event,spin,hybrid` runs the modes one after another;
//! the header first measures this machine's wake-up cost (an iceoryx2 event hop), so a
//! reader knows what kind of machine the numbers come from.

use std::collections::BTreeMap;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use clap::Args;
use vsj_bus::wait::slow_wake::SlowWakeError;
use vsj_bus::{
    CycleTiming, Health, Instance, OpenError, PortError, ReceiveError, SLOW_WAKE_ENV, SimTruth, WAIT_ENV, WaitError,
    WaitMode,
};
use vsj_launch::{LaunchConfig, LaunchError, LaunchOptions, Launcher, Phase, Role};
use vsj_model::config::ConfigError;
use vsj_stats::Histogram;

use crate::Chain;
use crate::ipc::IpcError;

mod host;
mod report;

use host::{CLK_TCK, CpuMark, MissRuns, Progress, cpu_ticks, load_average, steal_ticks};
use report::{BenchLoopOut, Machine, ProcessRun, Run, machine_text, ratios, ratios_text, run_text, wait_summary};

/// `vsj bench loop`: the process set on the simulator, per-cycle latency, misses, CPU.
#[derive(Debug, Clone, Args)]
pub struct BenchLoopArgs {
    /// Sensor frame rate of the simulated rig, Hz.
    #[arg(long, default_value_t = 1000)]
    pub rate: u32,
    /// Measured duration of each run, s (after a warm-up of `--warmup` s).
    #[arg(long, default_value_t = 60.0)]
    pub seconds: f64,
    /// Warm-up before measuring, s: start-up winding and first activation are excluded.
    #[arg(long, default_value_t = 5.0)]
    pub warmup: f64,
    /// Launch file of the process set.
    #[arg(long, default_value = "config/launch.toml")]
    pub launch: PathBuf,
    /// Wait modes to compare (`event`, `spin`, `hybrid`, comma-separated), one run on a
    /// fresh instance each, in this order; they apply to vsj-io and the controllers (the
    /// simulator keeps its own pacing: it stands for the rig's hardware). Default: one run
    /// as the launch file says.
    #[arg(long, value_delimiter = ',', value_name = "MODES")]
    pub wait: Vec<WaitMode>,
    /// Fault injection for the stack: every blocking wait returns this much later
    /// (`VSJ_SLOW_WAKE_US`), as on a host that is slow to wake a process.
    #[arg(long, value_name = "US")]
    pub slow_wake_us: Option<u64>,
    /// Round trips of the wake-up probe in the header (0: no probe).
    #[arg(long, default_value_t = 2000, value_name = "N")]
    pub probe_round_trips: usize,
}

/// Why `vsj bench loop` failed.
#[derive(Debug, thiserror::Error)]
pub enum LoopError {
    /// `--rate` is outside 10..=10000 Hz.
    #[error("--rate must be within 10..=10000 Hz")]
    Rate,
    /// `--seconds` is not positive or `--warmup` is negative (or either is not finite).
    #[error("--seconds must be > 0 and --warmup >= 0")]
    Seconds,
    /// `--slow-wake-us` is out of range.
    #[error("--slow-wake-us")]
    SlowWake(#[source] SlowWakeError),
    /// The launch file or the rig file could not be loaded.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The wake-up probe of the header failed.
    #[error("wake-up probe")]
    Probe(#[source] IpcError),
    /// One run failed; `index` counts from 1.
    #[error("run {index} ({label})")]
    Run {
        /// The run, from 1.
        index: usize,
        /// Its wait mode (`as configured` without `--wait`).
        label: String,
        /// Why.
        #[source]
        source: Box<LoopError>,
    },
    /// The running executable's path (the directory of the stack's programs) is unknown.
    #[error("cannot find the vsj executable")]
    CurrentExe(#[source] std::io::Error),
    /// The launcher failed.
    #[error(transparent)]
    Launch(#[from] LaunchError),
    /// A subscriber could not be created.
    #[error(transparent)]
    Port(#[from] PortError),
    /// The sample watcher could not open its bus.
    #[error(transparent)]
    Open(#[from] OpenError),
    /// The sample watcher could not wait.
    #[error(transparent)]
    Wait(#[from] WaitError),
    /// The sample watcher could not receive.
    #[error(transparent)]
    Receive(#[from] ReceiveError),
    /// The stack stopped before the measured window ended.
    #[error("the run ended before its measured window did (see the logs above)")]
    NoWindow,
    /// vsj-io reported no cycle timing.
    #[error("no cycles were recorded (did the stack come up? see its logs)")]
    NoCycles,
    /// The report could not be written as JSON.
    #[error(transparent)]
    Json(#[from] serde_json::Error),
}

/// Runs `vsj bench loop` with the rig file `rig`: the wake-up probe, then one run per
/// wait mode, each printed (text) as it ends, then the ratios; or, with `json`, one
/// JSON object at the end. `a.launch` is used as given (resolve it first). A progress
/// bar goes to stderr when it is a terminal.
///
/// # Errors
/// Bad arguments, a launch or rig file that does not load, the probe failing, a stack
/// that does not come up or stops early, or no cycles recorded.
pub fn run(rig: &Path, a: &BenchLoopArgs, json: bool) -> Result<(), LoopError> {
    if !(10..=10_000).contains(&a.rate) {
        return Err(LoopError::Rate);
    }
    if !(a.seconds > 0.0 && a.seconds.is_finite() && a.warmup >= 0.0 && a.warmup.is_finite()) {
        return Err(LoopError::Seconds);
    }
    if let Some(d) = a.slow_wake_us {
        vsj_bus::wait::slow_wake::parse_slow_wake(&d.to_string()).map_err(LoopError::SlowWake)?;
    }
    let launch_file = &a.launch;
    let config = LaunchConfig::load(launch_file)?;
    let machine = Machine {
        cpus: std::thread::available_parallelism().map_or(1, std::num::NonZero::get),
        load_average: load_average(),
        event_wake_up_us: if a.probe_round_trips > 0 {
            eprintln!(
                "vsj bench loop: measuring this machine's wake-up cost ({} event hops)",
                a.probe_round_trips
            );
            Some(crate::ipc::event_wake_up(a.probe_round_trips, a.probe_round_trips / 10).map_err(LoopError::Probe)?)
        } else {
            None
        },
        slow_wake_us: a.slow_wake_us.unwrap_or(0),
    };
    if !json {
        print!("{}", machine_text(&machine));
    }
    let modes: Vec<Option<WaitMode>> = if a.wait.is_empty() {
        vec![None]
    } else {
        a.wait.iter().copied().map(Some).collect()
    };
    let progress = Progress::new(modes.len(), a.warmup + a.seconds);
    let mut runs = Vec::new();
    for (i, mode) in modes.iter().enumerate() {
        let run = run_once(rig, a, launch_file, &config, *mode, &progress, i).map_err(|e| LoopError::Run {
            index: i + 1,
            label: mode.map_or("as configured".to_string(), |m| m.to_string()),
            source: Box::new(e),
        })?;
        if !json {
            progress.suspend(|| print!("{}", run_text(&run)));
        }
        runs.push(run);
    }
    progress.finish();
    let ratios = ratios(&runs);
    let report = BenchLoopOut { machine, runs, ratios };
    if json {
        println!("{}", serde_json::to_string(&report)?);
    } else if !report.ratios.is_empty() {
        print!("{}", ratios_text(&report.ratios));
    }
    Ok(())
}

/// One run on a fresh instance with vsj-io and the controllers in `mode` (`None`: as the
/// launch file says).
fn run_once(
    rig: &Path,
    a: &BenchLoopArgs,
    launch_file: &Path,
    config: &LaunchConfig,
    mode: Option<WaitMode>,
    progress: &Progress,
    index: usize,
) -> Result<Run, LoopError> {
    let mut config = config.clone();
    let period_us = 1_000_000 / a.rate;
    // The rig file's deadline, shortened to 60 % of the period at higher rates.
    let configured = vsj_model::RigParams::load(rig)?.io.command_deadline_us;
    let deadline_us = configured.min(period_us * 6 / 10).max(50);
    for p in &mut config.processes {
        match p.name.as_str() {
            "rig-sim" => p.args.extend(["--frame-rate".to_string(), a.rate.to_string()]),
            "io" => p.args.extend(["--deadline-us".to_string(), deadline_us.to_string()]),
            _ => {}
        }
        if let Some(m) = mode
            && matches!(p.role, Role::Io | Role::Controller)
        {
            p.env.insert(WAIT_ENV.to_string(), m.to_string());
        }
        if let Some(d) = a.slow_wake_us {
            p.env.insert(SLOW_WAKE_ENV.to_string(), d.to_string());
        }
    }
    let instance = Instance::unique("bench");
    let exe = std::env::current_exe().map_err(LoopError::CurrentExe)?;
    let bin_dir = exe.parent().map(Path::to_path_buf).unwrap_or_default();
    let launch_dir = launch_file
        .parent()
        .map_or_else(|| PathBuf::from("."), Path::to_path_buf);
    let label = mode.map_or("as configured".to_string(), |m| m.to_string());
    progress.start(index, &label, &instance);
    let mut launcher = Launcher::new(&config, &instance, LaunchOptions::new(bin_dir, rig, launch_dir))?;
    let timing = launcher.bus().subscriber::<CycleTiming>()?;
    let truth = launcher.bus().subscriber::<SimTruth>()?;
    let health = launcher.bus().subscriber::<Health>()?;
    let recording = Arc::new(AtomicBool::new(false));
    let stop = Arc::new(AtomicBool::new(false));
    let watcher = spawn_watcher(&instance, &recording, &stop);

    let mut latency = Histogram::new();
    let mut controller = Histogram::new();
    let mut write = Histogram::new();
    let mut sent: BTreeMap<u64, u64> = BTreeMap::new();
    let mut received: Vec<(u64, u64)> = Vec::new();
    let (mut missed, mut hold, mut gaps, mut last_seq) = (0u64, 0u64, 0u64, None::<u64>);
    let mut misses = MissRuns::default();
    let mut steal0: Option<Vec<u64>> = None;
    let mut steal_ms = Vec::new();
    let mut latest_health: BTreeMap<u32, Health> = BTreeMap::new();
    let mut running_since: Option<Instant> = None;
    let mut window: Option<(Instant, Vec<CpuMark>, BTreeMap<u32, Health>)> = None;
    let mut result_window: Option<(Duration, Vec<ProcessRun>)> = None;
    let result = launcher.run(|l| {
        let rec = window.is_some();
        let _ = timing.drain(|c| {
            if !rec {
                return;
            }
            latency.record_ns(c.tx_ns.saturating_sub(c.rx_ns));
            if c.command_ns != 0 {
                controller.record_ns(c.command_ns.saturating_sub(c.published_ns));
            }
            if c.encoded_ns != 0 {
                write.record_ns(c.tx_ns.saturating_sub(c.encoded_ns));
            }
            received.push((c.seq, c.rx_ns));
            missed += u64::from(c.missed);
            if c.missed != 0 {
                misses.note(c.seq);
            }
            hold += u64::from(c.hold);
            if let Some(s) = last_seq
                && c.seq > s + 1
            {
                gaps += c.seq - s - 1;
            }
            last_seq = Some(c.seq);
        });
        let _ = truth.drain(|t| {
            if rec && t.sent_ns != 0 {
                sent.insert(t.seq, t.sent_ns);
            }
        });
        let _ = health.drain(|h| {
            latest_health.insert(h.pid, h);
        });
        if l.phase() != Phase::Running {
            return ControlFlow::Continue(());
        }
        let since = *running_since.get_or_insert_with(Instant::now);
        progress.set(index, since.elapsed().as_secs_f64());
        match &window {
            None if since.elapsed().as_secs_f64() >= a.warmup => {
                let procs = l
                    .table()
                    .processes()
                    .iter()
                    .filter_map(|e| cpu_ticks(e.pid).map(|t| (e.name_str().to_string(), e.pid, t)))
                    .collect();
                window = Some((Instant::now(), procs, latest_health.clone()));
                steal0 = steal_ticks();
                recording.store(true, Ordering::Relaxed);
            }
            Some((t0, procs, health0)) if t0.elapsed().as_secs_f64() >= a.seconds => {
                let measured = t0.elapsed();
                let secs = measured.as_secs_f64();
                let processes = procs
                    .iter()
                    .map(|(name, pid, t)| ProcessRun {
                        name: name.clone(),
                        pid: *pid,
                        cpu_percent_of_one_core: cpu_ticks(*pid)
                            .map_or(f64::NAN, |t1| 100.0 * t1.saturating_sub(*t) as f64 / CLK_TCK / secs),
                        wait: match (health0.get(pid), latest_health.get(pid)) {
                            (Some(h0), Some(h1)) => wait_summary(&h0.wait, &h1.wait),
                            _ => None,
                        },
                    })
                    .collect();
                result_window = Some((measured, processes));
                if let (Some(t0), Some(t1)) = (&steal0, steal_ticks()) {
                    steal_ms = t0
                        .iter()
                        .zip(&t1)
                        .map(|(a, b)| b.saturating_sub(*a) as f64 * 1000.0 / CLK_TCK)
                        .collect();
                }
                recording.store(false, Ordering::Relaxed);
                return ControlFlow::Break(());
            }
            _ => {}
        }
        ControlFlow::Continue(())
    });
    stop.store(true, Ordering::Relaxed);
    let visible = match watcher.join() {
        Ok(Ok(v)) => Some(v),
        Ok(Err(e)) => {
            tracing::warn!("sample watcher: {}", Chain(&e));
            None
        }
        Err(_) => None,
    };
    let cleanup = vsj_bus::remove_instance_files(&instance);
    let _ = std::fs::remove_dir_all(instance.runtime_dir());
    result?;
    if let Err(e) = cleanup {
        tracing::debug!("cleanup of {instance}: {e}");
    }
    let Some((measured, processes)) = result_window else {
        return Err(LoopError::NoWindow);
    };
    if latency.is_empty() {
        return Err(LoopError::NoCycles);
    }
    let mut delivery = Histogram::new();
    for (seq, rx) in &received {
        if let Some(s) = sent.get(seq) {
            delivery.record_ns(rx.saturating_sub(*s));
        }
    }
    let cycles = latency.len();
    let cpu_sum = |with_sim: bool| -> f64 {
        processes
            .iter()
            .filter(|p| with_sim || p.name != "rig-sim")
            .map(|p| p.cpu_percent_of_one_core)
            .filter(|v| v.is_finite())
            .sum()
    };
    Ok(Run {
        wait: label,
        rate_hz: a.rate,
        seconds: measured.as_secs_f64(),
        cycles,
        measured_rate_hz: cycles as f64 / measured.as_secs_f64().max(1e-9),
        deadline_us,
        latency_us: latency.percentiles(),
        controller_us: controller.percentiles(),
        write_us: write.percentiles(),
        delivery_us: delivery.percentiles(),
        sample_visible_us: visible.and_then(|v| v.percentiles()),
        missed_deadlines: missed,
        missed_per_10k: 1e4 * missed as f64 / cycles as f64,
        miss_runs: misses.runs,
        longest_miss_run: misses.longest,
        steal_ms,
        hold_cycles: hold,
        seq_gaps: gaps,
        total_cpu_percent_of_one_core: cpu_sum(true),
        stack_cpu_percent_of_one_core: cpu_sum(false),
        processes,
    })
}

/// A subscriber of the benchmark's own, woken by vsj-io's event like an event-mode
/// controller: how soon a sample is seen by a process that sleeps.
fn spawn_watcher(
    instance: &Instance,
    recording: &Arc<AtomicBool>,
    stop: &Arc<AtomicBool>,
) -> std::thread::JoinHandle<Result<Histogram, LoopError>> {
    let (instance, recording, stop) = (instance.clone(), Arc::clone(recording), Arc::clone(stop));
    std::thread::spawn(move || -> Result<Histogram, LoopError> {
        let bus = vsj_bus::Bus::open(&instance, "vsj-bench-watch")?;
        let sensors = bus.subscriber::<vsj_bus::SensorSample>()?;
        let waiter = sensors.waiter()?;
        let mut seen = Histogram::new();
        while !stop.load(Ordering::Relaxed) {
            if waiter.wait(Duration::from_millis(100))? == vsj_bus::WaitOutcome::Interrupted {
                break;
            }
            let now = vsj_bus::monotonic_ns();
            let rec = recording.load(Ordering::Relaxed);
            sensors.drain(|s| {
                if rec {
                    seen.record_ns(now.saturating_sub(s.host_rx_ns));
                }
            })?;
        }
        Ok(seen)
    })
}
