//! `vsj bench loop`: the real process set on the simulator, timed per cycle.
//!
//! Runs the launch file's processes in a fresh, isolated instance, with the simulator at
//! `--rate` and vsj-io's command deadline from the rig file (at most 60 % of the period),
//! and records vsj-io's
//! [`CycleTiming`] of every cycle: the time from a sensor frame arriving at vsj-io to its
//! command frame leaving. Reports percentiles, missed deadlines, and each process's CPU
//! share (from `/proc/<pid>/stat`) over the measured window.

use std::fmt::Write as _;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context as _;
use clap::Args;
use serde::Serialize;
use vsj_bus::{CycleTiming, Instance};
use vsj_launch::{LaunchConfig, LaunchOptions, Launcher, Phase};

use crate::args::{Output, resolve_config};

#[derive(Debug, Args)]
pub struct BenchLoopArgs {
    /// Sensor frame rate of the simulated rig, Hz.
    #[arg(long, default_value_t = 1000)]
    rate: u32,
    /// Measured duration, s (after a warm-up of `--warmup` s).
    #[arg(long, default_value_t = 60.0)]
    seconds: f64,
    /// Warm-up before measuring, s: start-up winding and first activation are excluded.
    #[arg(long, default_value_t = 5.0)]
    warmup: f64,
    /// Launch file of the process set.
    #[arg(long, default_value = "config/launch.toml")]
    launch: PathBuf,
}

/// Percentiles of a set of durations, us.
#[derive(Debug, Serialize)]
pub struct Percentiles {
    p50: f64,
    p90: f64,
    p99: f64,
    p99_9: f64,
    max: f64,
}

fn percentiles(mut v: Vec<u64>) -> Option<Percentiles> {
    if v.is_empty() {
        return None;
    }
    v.sort_unstable();
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize] as f64 * 1e-3;
    Some(Percentiles {
        p50: at(0.5),
        p90: at(0.9),
        p99: at(0.99),
        p99_9: at(0.999),
        max: at(1.0),
    })
}

#[derive(Debug, Serialize)]
struct ProcessCpu {
    name: String,
    pid: u32,
    cpu_percent_of_one_core: f64,
}

#[derive(Debug, Serialize)]
struct BenchLoopOut {
    rate_hz: u32,
    seconds: f64,
    cycles: u64,
    measured_rate_hz: f64,
    deadline_us: u32,
    latency_us: Option<Percentiles>,
    /// Frame read by vsj-io -> the SensorSample seen by an event-driven subscriber in
    /// another process (this one).
    sample_visible_us: Option<Percentiles>,
    missed_deadlines: u64,
    missed_per_10k: f64,
    hold_cycles: u64,
    seq_gaps: u64,
    processes: Vec<ProcessCpu>,
    total_cpu_percent_of_one_core: f64,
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

pub fn bench_loop(rig: &Path, a: &BenchLoopArgs, out: Output) -> anyhow::Result<()> {
    anyhow::ensure!(a.rate >= 10 && a.rate <= 10_000, "--rate must be within 10..=10000 Hz");
    anyhow::ensure!(
        a.seconds > 0.0 && a.warmup >= 0.0,
        "--seconds must be > 0 and --warmup >= 0"
    );
    let launch_file = resolve_config(&a.launch);
    let mut config = LaunchConfig::load(&launch_file)?;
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
    }
    let instance = Instance::unique("bench");
    let exe = std::env::current_exe().context("cannot find the vsj executable")?;
    let bin_dir = exe.parent().map(Path::to_path_buf).unwrap_or_default();
    let launch_dir = launch_file
        .parent()
        .map_or_else(|| PathBuf::from("."), Path::to_path_buf);
    let mut launcher = Launcher::new(&config, &instance, LaunchOptions::new(bin_dir, rig, launch_dir))?;
    let timing = launcher.bus().subscriber::<CycleTiming>()?;
    // A subscriber of its own, woken by vsj-io's event like a controller is.
    let record_flag = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let watcher = {
        let (instance, record_flag, stop) = (instance.clone(), record_flag.clone(), stop.clone());
        std::thread::spawn(move || -> anyhow::Result<Vec<u64>> {
            use std::sync::atomic::Ordering;
            let bus = vsj_bus::Bus::open(&instance, "vsj-bench-watch")?;
            let sensors = bus.subscriber::<vsj_bus::SensorSample>()?;
            let waiter = sensors.waiter()?;
            let mut seen = Vec::new();
            while !stop.load(Ordering::Relaxed) {
                if waiter.wait(Duration::from_millis(100))? == vsj_bus::WaitOutcome::Interrupted {
                    break;
                }
                let now = vsj_bus::monotonic_ns();
                let rec = record_flag.load(Ordering::Relaxed);
                sensors.drain(|s| {
                    if rec {
                        seen.push(now.saturating_sub(s.host_rx_ns));
                    }
                })?;
            }
            Ok(seen)
        })
    };
    eprintln!(
        "vsj bench loop: instance {instance}, {} Hz, deadline {deadline_us} us, {:.0} s warm-up + {:.0} s measured",
        a.rate, a.warmup, a.seconds
    );

    let mut latencies: Vec<u64> = Vec::with_capacity((a.seconds * f64::from(a.rate) * 1.1) as usize);
    let (mut missed, mut hold, mut gaps, mut last_seq) = (0u64, 0u64, 0u64, None::<u64>);
    let mut running_since: Option<Instant> = None;
    let mut window: Option<(Instant, Vec<CpuMark>)> = None;
    let mut cpu: Vec<ProcessCpu> = Vec::new();
    let mut measured = Duration::ZERO;
    let result = launcher.run(|l| {
        let recording = window.is_some();
        let _ = timing.drain(|c| {
            if !recording {
                return;
            }
            latencies.push(c.tx_ns.saturating_sub(c.rx_ns));
            missed += u64::from(c.missed);
            hold += u64::from(c.hold);
            if let Some(s) = last_seq
                && c.seq > s + 1
            {
                gaps += c.seq - s - 1;
            }
            last_seq = Some(c.seq);
        });
        if l.phase() != Phase::Running {
            return ControlFlow::Continue(());
        }
        let since = *running_since.get_or_insert_with(Instant::now);
        match &window {
            None if since.elapsed().as_secs_f64() >= a.warmup => {
                let procs = l
                    .table()
                    .processes()
                    .iter()
                    .filter_map(|e| cpu_ticks(e.pid).map(|t| (e.name_str().to_string(), e.pid, t)))
                    .collect();
                window = Some((Instant::now(), procs));
                record_flag.store(true, std::sync::atomic::Ordering::Relaxed);
            }
            Some((t0, procs)) if t0.elapsed().as_secs_f64() >= a.seconds => {
                measured = t0.elapsed();
                let secs = measured.as_secs_f64();
                cpu = procs
                    .iter()
                    .map(|(name, pid, t)| ProcessCpu {
                        name: name.clone(),
                        pid: *pid,
                        cpu_percent_of_one_core: cpu_ticks(*pid)
                            .map_or(f64::NAN, |t1| 100.0 * t1.saturating_sub(*t) as f64 / CLK_TCK / secs),
                    })
                    .collect();
                record_flag.store(false, std::sync::atomic::Ordering::Relaxed);
                return ControlFlow::Break(());
            }
            _ => {}
        }
        ControlFlow::Continue(())
    });
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let visible = match watcher.join() {
        Ok(Ok(v)) => v,
        Ok(Err(e)) => {
            tracing::warn!("sample watcher: {e:#}");
            Vec::new()
        }
        Err(_) => Vec::new(),
    };
    let cleanup = vsj_bus::remove_instance_files(&instance);
    let _ = std::fs::remove_dir_all(instance.runtime_dir());
    result?;
    if let Err(e) = cleanup {
        tracing::debug!("cleanup of {instance}: {e}");
    }
    anyhow::ensure!(
        !latencies.is_empty(),
        "no cycles were recorded (did the stack come up? see its logs)"
    );
    let cycles = latencies.len() as u64;
    let report = BenchLoopOut {
        rate_hz: a.rate,
        seconds: measured.as_secs_f64(),
        cycles,
        measured_rate_hz: cycles as f64 / measured.as_secs_f64().max(1e-9),
        deadline_us,
        latency_us: percentiles(latencies),
        sample_visible_us: percentiles(visible),
        missed_deadlines: missed,
        missed_per_10k: 1e4 * missed as f64 / cycles as f64,
        hold_cycles: hold,
        seq_gaps: gaps,
        total_cpu_percent_of_one_core: cpu
            .iter()
            .map(|c| c.cpu_percent_of_one_core)
            .filter(|v| v.is_finite())
            .sum(),
        processes: cpu,
    };
    out.emit(&report, || text(&report))
}

fn text(r: &BenchLoopOut) -> String {
    let mut o = String::new();
    let _ = writeln!(
        o,
        "loop at {} Hz for {:.1} s: {} cycles ({:.1} Hz measured), deadline {} us",
        r.rate_hz, r.seconds, r.cycles, r.measured_rate_hz, r.deadline_us
    );
    if let Some(p) = &r.latency_us {
        let _ = writeln!(
            o,
            "  frame in -> command out   p50 {:.1} us   p90 {:.1} us   p99 {:.1} us   p99.9 {:.1} us   max {:.1} us",
            p.p50, p.p90, p.p99, p.p99_9, p.max
        );
    }
    if let Some(p) = &r.sample_visible_us {
        let _ = writeln!(
            o,
            "  frame in -> sample seen   p50 {:.1} us   p90 {:.1} us   p99 {:.1} us   p99.9 {:.1} us   max {:.1} us  (event-driven subscriber, other process)",
            p.p50, p.p90, p.p99, p.p99_9, p.max
        );
    }
    let _ = writeln!(
        o,
        "  missed deadlines          {} ({:.2} per 10^4 cycles); hold cycles {}; sequence gaps {}",
        r.missed_deadlines, r.missed_per_10k, r.hold_cycles, r.seq_gaps
    );
    let _ = writeln!(o, "  CPU (% of one core)");
    for p in &r.processes {
        let _ = writeln!(o, "    {:<12} {:>6.2} %", p.name, p.cpu_percent_of_one_core);
    }
    let _ = writeln!(o, "    {:<12} {:>6.2} %", "total", r.total_cpu_percent_of_one_core);
    o
}
