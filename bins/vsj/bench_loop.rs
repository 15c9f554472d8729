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
use std::fmt::Write as _;
use std::io::IsTerminal as _;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context as _;
use clap::Args;
use serde::Serialize;
use vsj_bus::{CycleTiming, Health, Instance, SLOW_WAKE_ENV, SimTruth, WAIT_ENV, WaitMode, WaitReport};
use vsj_launch::{LaunchConfig, LaunchOptions, Launcher, Phase, Role};
use vsj_stats::{Histogram, Percentiles};

use crate::args::{Output, resolve_config};

#[derive(Debug, Args)]
pub struct BenchLoopArgs {
    /// Sensor frame rate of the simulated rig, Hz.
    #[arg(long, default_value_t = 1000)]
    rate: u32,
    /// Measured duration of each run, s (after a warm-up of `--warmup` s).
    #[arg(long, default_value_t = 60.0)]
    seconds: f64,
    /// Warm-up before measuring, s: start-up winding and first activation are excluded.
    #[arg(long, default_value_t = 5.0)]
    warmup: f64,
    /// Launch file of the process set.
    #[arg(long, default_value = "config/launch.toml")]
    launch: PathBuf,
    /// Wait modes to compare (`event`, `spin`, `hybrid`, comma-separated), one run on a
    /// fresh instance each, in this order; they apply to vsj-io and the controllers (the
    /// simulator keeps its own pacing: it stands for the rig's hardware). Default: one run
    /// as the launch file says.
    #[arg(long, value_delimiter = ',', value_name = "MODES")]
    wait: Vec<WaitMode>,
    /// Fault injection for the stack: every blocking wait returns this much later
    /// (`VSJ_SLOW_WAKE_US`), as on a host that is slow to wake a process.
    #[arg(long, value_name = "US")]
    slow_wake_us: Option<u64>,
    /// Round trips of the wake-up probe in the header (0: no probe).
    #[arg(long, default_value_t = 2000, value_name = "N")]
    probe_round_trips: usize,
}

#[derive(Debug, Serialize)]
struct Machine {
    cpus: usize,
    /// 1-minute load average at the start.
    load_average: Option<f64>,
    /// One-way latency of an iceoryx2 event hop between two processes: what waking a
    /// process costs on this machine (without the fault injection).
    event_wake_up_us: Option<Percentiles>,
    /// `--slow-wake-us`: added after every blocking wait of the stack.
    slow_wake_us: u64,
}

#[derive(Debug, Serialize)]
struct ProcessRun {
    name: String,
    pid: u32,
    cpu_percent_of_one_core: f64,
    wait: Option<WaitSummary>,
}

/// A process's main wait over the measured window.
#[derive(Debug, Serialize)]
struct WaitSummary {
    mode: &'static str,
    items: u64,
    caught_polling_percent: f64,
    fallbacks: u64,
    polled_us_per_item: f64,
    mean_sleep_lateness_us: f64,
    lead_us: f64,
    jitter_window_us: f64,
}

#[derive(Debug, Serialize)]
struct Run {
    /// The wait mode of vsj-io and the controllers (`as configured` without `--wait`).
    wait: String,
    rate_hz: u32,
    seconds: f64,
    cycles: u64,
    measured_rate_hz: f64,
    deadline_us: u32,
    /// Frame read by vsj-io -> command frame written.
    latency_us: Option<Percentiles>,
    /// Of that: sample published -> the controller's command in vsj-io's hands.
    controller_us: Option<Percentiles>,
    /// Of that: the command frame's write to the serial line (a system call).
    write_us: Option<Percentiles>,
    /// The simulator's write of a frame -> vsj-io has read it (the pty's delivery).
    delivery_us: Option<Percentiles>,
    /// Frame read by vsj-io -> the sample seen by an event-driven subscriber in another
    /// process (this one).
    sample_visible_us: Option<Percentiles>,
    missed_deadlines: u64,
    missed_per_10k: f64,
    /// Runs of missed cycles (misses at most 10 cycles apart count as one run): a host
    /// that stops the machine for a few ms shows as few long runs, a loop that is late
    /// at random as many short ones.
    miss_runs: u64,
    /// The longest run, cycles from its first miss to its last.
    longest_miss_run: u64,
    /// CPU time the host took from this machine's CPUs during the run (steal), ms per
    /// CPU.
    steal_ms: Vec<f64>,
    hold_cycles: u64,
    seq_gaps: u64,
    processes: Vec<ProcessRun>,
    /// Every process of the set, % of one core.
    total_cpu_percent_of_one_core: f64,
    /// The same without the simulator (what the stack costs on a real rig).
    stack_cpu_percent_of_one_core: f64,
}

#[derive(Debug, Serialize)]
struct Ratio {
    mode: String,
    against: String,
    latency_p99: f64,
    latency_p99_9: f64,
    missed_per_10k: f64,
    stack_cpu: f64,
}

#[derive(Debug, Serialize)]
struct BenchLoopOut {
    machine: Machine,
    runs: Vec<Run>,
    /// Each run's figures over the reference run's (hybrid if run, else the first).
    ratios: Vec<Ratio>,
}

/// A process's CPU time at the start of the measured window: name, pid, clock ticks.
type CpuMark = (String, u32, u64);

/// CPU time (user + system) of `pid` in clock ticks.
fn cpu_ticks(pid: u32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let rest = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    Some(f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?)
}

/// Clock ticks per second (`getconf CLK_TCK`; 100 on Linux).
const CLK_TCK: f64 = 100.0;

/// Steal time of each CPU so far, clock ticks (`/proc/stat`).
fn steal_ticks() -> Option<Vec<u64>> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let v: Vec<u64> = stat
        .lines()
        .filter(|l| l.starts_with("cpu") && l.as_bytes().get(3).is_some_and(u8::is_ascii_digit))
        .filter_map(|l| l.split_whitespace().nth(8)?.parse().ok())
        .collect();
    (!v.is_empty()).then_some(v)
}

/// Groups missed cycles into runs.
#[derive(Debug, Default)]
struct MissRuns {
    runs: u64,
    longest: u64,
    current: Option<(u64, u64)>,
}

impl MissRuns {
    /// Misses at most this many cycles apart belong to one run.
    const JOIN: u64 = 10;

    fn note(&mut self, seq: u64) {
        match &mut self.current {
            Some((first, last)) if seq <= *last + Self::JOIN => {
                *last = seq;
                self.longest = self.longest.max(*last - *first + 1);
            }
            _ => {
                self.runs += 1;
                self.current = Some((seq, seq));
                self.longest = self.longest.max(1);
            }
        }
    }
}

fn load_average() -> Option<f64> {
    std::fs::read_to_string("/proc/loadavg")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

pub fn bench_loop(rig: &Path, a: &BenchLoopArgs, out: Output) -> anyhow::Result<()> {
    anyhow::ensure!(a.rate >= 10 && a.rate <= 10_000, "--rate must be within 10..=10000 Hz");
    anyhow::ensure!(
        a.seconds > 0.0 && a.seconds.is_finite() && a.warmup >= 0.0 && a.warmup.is_finite(),
        "--seconds must be > 0 and --warmup >= 0"
    );
    if let Some(d) = a.slow_wake_us {
        vsj_bus::wait::slow_wake::parse_slow_wake(&d.to_string()).context("--slow-wake-us")?;
    }
    let launch_file = resolve_config(&a.launch);
    let config = LaunchConfig::load(&launch_file)?;
    let machine = Machine {
        cpus: std::thread::available_parallelism().map_or(1, std::num::NonZero::get),
        load_average: load_average(),
        event_wake_up_us: if a.probe_round_trips > 0 {
            eprintln!(
                "vsj bench loop: measuring this machine's wake-up cost ({} event hops)",
                a.probe_round_trips
            );
            Some(
                crate::bench_ipc::event_wake_up(a.probe_round_trips, a.probe_round_trips / 10, &["bench", "ipc-peer"])
                    .context("wake-up probe")?,
            )
        } else {
            None
        },
        slow_wake_us: a.slow_wake_us.unwrap_or(0),
    };
    if !out.json {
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
        let run = run_once(rig, a, &launch_file, &config, *mode, &progress, i).with_context(|| {
            format!(
                "run {} ({})",
                i + 1,
                mode.map_or("as configured".to_string(), |m| m.to_string())
            )
        })?;
        if !out.json {
            progress.suspend(|| print!("{}", run_text(&run)));
        }
        runs.push(run);
    }
    progress.finish();
    let ratios = ratios(&runs);
    let report = BenchLoopOut { machine, runs, ratios };
    if out.json {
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
) -> anyhow::Result<Run> {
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
    let exe = std::env::current_exe().context("cannot find the vsj executable")?;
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
            tracing::warn!("sample watcher: {e:#}");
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
        anyhow::bail!("the run ended before its measured window did (see the logs above)");
    };
    anyhow::ensure!(
        !latency.is_empty(),
        "no cycles were recorded (did the stack come up? see its logs)"
    );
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
) -> std::thread::JoinHandle<anyhow::Result<Histogram>> {
    let (instance, recording, stop) = (instance.clone(), Arc::clone(recording), Arc::clone(stop));
    std::thread::spawn(move || -> anyhow::Result<Histogram> {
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

/// The wait counters between two health reports of one process.
fn wait_summary(w0: &WaitReport, w1: &WaitReport) -> Option<WaitSummary> {
    let mode = w1.mode()?;
    let items = w1.items.saturating_sub(w0.items);
    let sleeps = w1.timed_sleeps.saturating_sub(w0.timed_sleeps);
    let per = |v: u64, n: u64| if n == 0 { 0.0 } else { v as f64 / n as f64 };
    Some(WaitSummary {
        mode: mode.name(),
        items,
        caught_polling_percent: 100.0 * per(w1.caught_polling.saturating_sub(w0.caught_polling), items),
        fallbacks: w1.fallbacks.saturating_sub(w0.fallbacks),
        polled_us_per_item: per(w1.spin_ns.saturating_sub(w0.spin_ns), items) * 1e-3,
        mean_sleep_lateness_us: per(w1.lateness_ns.saturating_sub(w0.lateness_ns), sleeps) * 1e-3,
        lead_us: f64::from(w1.lead_ns) * 1e-3,
        jitter_window_us: f64::from(w1.jitter_ns) * 1e-3,
    })
}

fn ratios(runs: &[Run]) -> Vec<Ratio> {
    if runs.len() < 2 {
        return Vec::new();
    }
    let reference = runs.iter().find(|r| r.wait == "hybrid").unwrap_or(&runs[0]);
    let div = |a: f64, b: f64| {
        if b > 0.0 {
            (a / b * 100.0).round() / 100.0
        } else {
            f64::NAN
        }
    };
    let p = |r: &Run, f: fn(&Percentiles) -> f64| r.latency_us.as_ref().map_or(f64::NAN, f);
    runs.iter()
        .filter(|r| !std::ptr::eq(*r, reference))
        .map(|r| Ratio {
            mode: r.wait.clone(),
            against: reference.wait.clone(),
            latency_p99: div(p(r, |p| p.p99_us), p(reference, |p| p.p99_us)),
            latency_p99_9: div(p(r, |p| p.p99_9_us), p(reference, |p| p.p99_9_us)),
            missed_per_10k: div(r.missed_per_10k, reference.missed_per_10k),
            stack_cpu: div(r.stack_cpu_percent_of_one_core, reference.stack_cpu_percent_of_one_core),
        })
        .collect()
}

fn machine_text(m: &Machine) -> String {
    let mut o = String::new();
    let _ = write!(o, "machine: {} CPUs", m.cpus);
    if let Some(l) = m.load_average {
        let _ = write!(o, ", load {l:.2}");
    }
    if let Some(w) = &m.event_wake_up_us {
        let _ = write!(
            o,
            ", event wake-up (one-way hop) p50 {:.1} us p99 {:.1} us",
            w.p50_us, w.p99_us
        );
    }
    if m.slow_wake_us > 0 {
        let _ = write!(o, "; fault injection: +{} us after every blocking wait", m.slow_wake_us);
    }
    o.push('\n');
    o
}

fn run_text(r: &Run) -> String {
    let mut o = String::new();
    let _ = writeln!(
        o,
        "\n{}: loop at {} Hz for {:.1} s: {} cycles ({:.1} Hz measured), deadline {} us",
        r.wait, r.rate_hz, r.seconds, r.cycles, r.measured_rate_hz, r.deadline_us
    );
    if let Some(p) = &r.latency_us {
        let _ = writeln!(o, "  frame in -> command out   {p}");
    }
    if let Some(p) = &r.controller_us {
        let _ = writeln!(
            o,
            "    of which the controller {p}  (sample published -> command in vsj-io)"
        );
    }
    if let Some(p) = &r.write_us {
        let _ = writeln!(
            o,
            "    and the line write      {p}  (the command frame's write system call)"
        );
    }
    if let Some(p) = &r.delivery_us {
        let _ = writeln!(
            o,
            "  frame sent -> frame in    {p}  (simulator's write -> vsj-io's read)"
        );
    }
    if let Some(p) = &r.sample_visible_us {
        let _ = writeln!(o, "  frame in -> sample seen   {p}  (an event-driven subscriber)");
    }
    let _ = writeln!(
        o,
        "  missed deadlines          {} ({:.2} per 10^4 cycles) in {} runs, the longest {} cycles; hold cycles {}; sequence gaps {}",
        r.missed_deadlines, r.missed_per_10k, r.miss_runs, r.longest_miss_run, r.hold_cycles, r.seq_gaps
    );
    if !r.steal_ms.is_empty() {
        let steal: Vec<String> = r.steal_ms.iter().map(|s| format!("{s:.0}")).collect();
        let _ = writeln!(
            o,
            "  host steal                {} ms per CPU (time the host took the CPUs away)",
            steal.join(", ")
        );
    }
    let _ = writeln!(
        o,
        "  CPU, % of one core: {:.1} for the set, {:.1} without the simulator",
        r.total_cpu_percent_of_one_core, r.stack_cpu_percent_of_one_core
    );
    for p in &r.processes {
        let _ = write!(o, "    {:<12} {:>6.2} %", p.name, p.cpu_percent_of_one_core);
        if let Some(w) = &p.wait {
            let _ = write!(
                o,
                "   {:<6} {:>5.1} % caught polling, {:>5.1} us polled per item, lead {:.0} us, window {:.0} us, {} fallbacks",
                w.mode, w.caught_polling_percent, w.polled_us_per_item, w.lead_us, w.jitter_window_us, w.fallbacks
            );
        }
        o.push('\n');
    }
    o
}

fn ratios_text(ratios: &[Ratio]) -> String {
    let mut o = String::from("\nratios (each mode over the reference):\n");
    for r in ratios {
        let _ = writeln!(
            o,
            "  {} / {}: latency p99 {:.2}x, p99.9 {:.2}x; misses {:.2}x; stack CPU {:.2}x",
            r.mode, r.against, r.latency_p99, r.latency_p99_9, r.missed_per_10k, r.stack_cpu
        );
    }
    o
}

/// A progress bar on a terminal (stderr); nothing otherwise.
struct Progress {
    bar: Option<indicatif::ProgressBar>,
    run_seconds: f64,
}

impl Progress {
    fn new(runs: usize, run_seconds: f64) -> Progress {
        let bar = std::io::stderr().is_terminal().then(|| {
            let total = (runs as f64 * run_seconds * 10.0).round() as u64;
            let bar = indicatif::ProgressBar::new(total.max(1));
            bar.set_style(
                indicatif::ProgressStyle::with_template("{spinner} [{elapsed_precise}] {bar:40} {msg}")
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
            );
            bar
        });
        Progress { bar, run_seconds }
    }

    fn start(&self, index: usize, label: &str, instance: &Instance) {
        match &self.bar {
            Some(b) => b.set_message(format!("run {}: {label} (instance {instance})", index + 1)),
            None => eprintln!("vsj bench loop: run {}: {label}, instance {instance}", index + 1),
        }
    }

    fn set(&self, index: usize, seconds_into_run: f64) {
        if let Some(b) = &self.bar {
            let t = index as f64 * self.run_seconds + seconds_into_run.min(self.run_seconds);
            b.set_position((t * 10.0).round() as u64);
        }
    }

    fn suspend(&self, f: impl FnOnce()) {
        match &self.bar {
            Some(b) => b.suspend(f),
            None => f(),
        }
    }

    fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}
