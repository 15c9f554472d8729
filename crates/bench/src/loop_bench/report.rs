//! The results of `vsj bench loop` (its `--json` object) and their text.

use std::fmt::Write as _;

use serde::Serialize;
use vsj_bus::WaitReport;
use vsj_stats::Percentiles;

#[derive(Debug, Serialize)]
pub(super) struct Machine {
    pub cpus: usize,
    /// 1-minute load average at the start.
    pub load_average: Option<f64>,
    /// One-way latency of an iceoryx2 event hop between two processes: what waking a
    /// process costs on this machine (without the fault injection).
    pub event_wake_up_us: Option<Percentiles>,
    /// `--slow-wake-us`: added after every blocking wait of the stack.
    pub slow_wake_us: u64,
}

#[derive(Debug, Serialize)]
pub(super) struct ProcessRun {
    pub name: String,
    pub pid: u32,
    pub cpu_percent_of_one_core: f64,
    pub wait: Option<WaitSummary>,
}

/// A process's main wait over the measured window.
#[derive(Debug, Serialize)]
pub(super) struct WaitSummary {
    pub mode: &'static str,
    pub items: u64,
    pub caught_polling_percent: f64,
    pub fallbacks: u64,
    pub polled_us_per_item: f64,
    pub mean_sleep_lateness_us: f64,
    pub lead_us: f64,
    pub jitter_window_us: f64,
}

#[derive(Debug, Serialize)]
pub(super) struct Run {
    /// The wait mode of vsj-io and the controllers (`as configured` without `--wait`).
    pub wait: String,
    pub rate_hz: u32,
    pub seconds: f64,
    pub cycles: u64,
    pub measured_rate_hz: f64,
    pub deadline_us: u32,
    /// Frame read by vsj-io -> command frame written.
    pub latency_us: Option<Percentiles>,
    /// Of that: sample published -> the controller's command in vsj-io's hands.
    pub controller_us: Option<Percentiles>,
    /// Of that: the command frame's write to the serial line (a system call).
    pub write_us: Option<Percentiles>,
    /// The simulator's write of a frame -> vsj-io has read it (the pty's delivery).
    pub delivery_us: Option<Percentiles>,
    /// Frame read by vsj-io -> the sample seen by an event-driven subscriber in another
    /// process (this one).
    pub sample_visible_us: Option<Percentiles>,
    pub missed_deadlines: u64,
    pub missed_per_10k: f64,
    /// Runs of missed cycles (misses at most 10 cycles apart count as one run): a host
    /// that stops the machine for a few ms shows as few long runs, a loop that is late
    /// at random as many short ones.
    pub miss_runs: u64,
    /// The longest run, cycles from its first miss to its last.
    pub longest_miss_run: u64,
    /// CPU time the host took from this machine's CPUs during the run (steal), ms per
    /// CPU.
    pub steal_ms: Vec<f64>,
    pub hold_cycles: u64,
    /// Frames without a cycle: read only together with the next one (published as
    /// stale, not answered), or lost.
    pub seq_gaps: u64,
    pub processes: Vec<ProcessRun>,
    /// Every process of the set, % of one core.
    pub total_cpu_percent_of_one_core: f64,
    /// The same without the simulator (what the stack costs on a real rig).
    pub stack_cpu_percent_of_one_core: f64,
}

#[derive(Debug, Serialize)]
pub(super) struct Ratio {
    pub mode: String,
    pub against: String,
    pub latency_p99: f64,
    pub latency_p99_9: f64,
    pub missed_per_10k: f64,
    pub stack_cpu: f64,
}

#[derive(Debug, Serialize)]
pub(super) struct BenchLoopOut {
    pub machine: Machine,
    pub runs: Vec<Run>,
    /// Each run's figures over the reference run's (hybrid if run, else the first).
    pub ratios: Vec<Ratio>,
}

/// The wait counters between two health reports of one process.
pub(super) fn wait_summary(w0: &WaitReport, w1: &WaitReport) -> Option<WaitSummary> {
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

pub(super) fn ratios(runs: &[Run]) -> Vec<Ratio> {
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

pub(super) fn machine_text(m: &Machine) -> String {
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

pub(super) fn run_text(r: &Run) -> String {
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
        "  missed deadlines          {} ({:.2} per 10^4 cycles) in {} runs, the longest {} cycles; hold cycles {}",
        r.missed_deadlines, r.missed_per_10k, r.miss_runs, r.longest_miss_run, r.hold_cycles
    );
    // A frame vsj-io read only together with the next one is published (flagged stale)
    // but not answered: no cycle, so no deadline to miss, yet the rig got no command
    // for it.
    let frames = r.cycles.saturating_add(r.seq_gaps).max(1);
    let _ = writeln!(
        o,
        "  frames not answered       {} ({:.2} per 10^4 frames): read only with the next one (vsj-io answers the newest), or lost",
        r.seq_gaps,
        1e4 * r.seq_gaps as f64 / frames as f64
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

pub(super) fn ratios_text(ratios: &[Ratio]) -> String {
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
