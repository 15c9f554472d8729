//! `vsj check`: what cyclictest and rt-tests tell a robotics user about a host, and the
//! wait mode this host wants for the loop.

use std::fmt::Write as _;
use std::time::Duration;

use clap::Args;
use serde::Serialize;
use vsj_rt::probe;
use vsj_stats::{Histogram, Percentiles};

use crate::ipc::IpcError;

/// `vsj check`: what this host offers a real-time loop.
#[derive(Debug, Clone, Args)]
pub struct CheckArgs {
    /// How long to measure sleep lateness, s (at 1 kHz, as the loop sleeps).
    #[arg(long, default_value_t = 3.0)]
    pub seconds: f64,
    /// Event hops for the wake-up cost.
    #[arg(long, default_value_t = 3000, value_name = "N")]
    pub hops: usize,
}

/// Why `vsj check` failed.
#[derive(Debug, thiserror::Error)]
pub enum CheckError {
    /// `--seconds` is outside (0, 600].
    #[error("--seconds must be within (0, 600]")]
    Seconds,
    /// `--hops` is 0.
    #[error("--hops must be at least 1")]
    Hops,
    /// This process's CPU set could not be read.
    #[error("reading this process's CPUs")]
    AllowedCpus(#[source] std::io::Error),
    /// The wake-up probe failed.
    #[error("measuring the wake-up cost")]
    WakeUp(#[source] IpcError),
    /// The sleep probe's thread panicked.
    #[error("the sleep probe panicked")]
    SleepProbePanicked,
    /// The sleep probe measured nothing.
    #[error("no sleeps measured")]
    NoSleeps,
    /// The report could not be written as JSON.
    #[error(transparent)]
    Json(#[from] serde_json::Error),
}

#[derive(Debug, Serialize)]
struct Allowed {
    allowed: bool,
    /// Why not (the OS error), when not.
    #[serde(skip_serializing_if = "Option::is_none")]
    error: Option<String>,
}

impl Allowed {
    fn of(r: Result<(), String>) -> Allowed {
        Allowed {
            allowed: r.is_ok(),
            error: r.err(),
        }
    }
}

#[derive(Debug, Serialize)]
struct Kernel {
    release: Option<String>,
    /// `PREEMPT_RT`, `PREEMPT_DYNAMIC`, ... as the kernel's version string says.
    preemption: Option<String>,
    /// CPUs kept from the scheduler (`isolcpus`), as the kernel lists them.
    isolated_cpus: Option<String>,
    /// Real-time throttling: `sched_rt_runtime_us` of `sched_rt_period_us`.
    rt_runtime_us: Option<String>,
    rt_period_us: Option<String>,
    cpuidle_driver: Option<String>,
    cpuidle_governor: Option<String>,
    /// How long an idle virtual CPU polls before it halts, ns (haltpoll; 0: at once).
    guest_halt_poll_ns: Option<String>,
    /// The CPUs unbound kernel workers (the serial line's among them) may run on.
    workqueue_cpumask: Option<String>,
}

#[derive(Debug, Serialize)]
struct Stalls {
    cpu: usize,
    /// Gaps of more than 50 us seen by a thread that never sleeps.
    over_50_us: usize,
    over_1_ms: usize,
    max_us: f64,
}

#[derive(Debug, Serialize)]
struct Recommendation {
    wait: &'static str,
    why: String,
    notes: Vec<String>,
}

#[derive(Debug, Serialize)]
struct Report {
    cpus: usize,
    allowed_cpus: Vec<usize>,
    sched_fifo: Allowed,
    negative_nice: Allowed,
    rtprio_limit: u64,
    /// This process's timer slack, ns (vsj's loop processes set theirs to 1 ns).
    timer_slack_ns: u64,
    kernel: Kernel,
    /// One-way latency of an iceoryx2 event hop between processes on two CPUs: what
    /// waking a process costs here.
    event_wake_up_us: Percentiles,
    /// How late a 1 kHz sleep ends (timer slack 1 ns, SCHED_FIFO if allowed, on the
    /// loop's core).
    sleep_lateness_us: Percentiles,
    /// What a thread that never sleeps saw on each CPU over a second.
    stalls: Vec<Stalls>,
    /// Steal time over the check, ms per CPU (time the host took the CPUs away).
    steal_ms: Vec<f64>,
    recommendation: Recommendation,
}

/// Runs `vsj check`: about `a.seconds` + 2 s of measurements, then the report on
/// stdout (text, or with `json` one JSON object).
///
/// # Errors
/// Bad arguments, this process's CPUs unreadable, or the wake-up probe failing (see
/// [`ipc::event_wake_up`](crate::ipc::event_wake_up)).
pub fn run(a: &CheckArgs, json: bool) -> Result<(), CheckError> {
    if !(a.seconds > 0.0 && a.seconds <= 600.0) {
        return Err(CheckError::Seconds);
    }
    if a.hops == 0 {
        return Err(CheckError::Hops);
    }
    let allowed_cpus = vsj_rt::allowed_cpus().map_err(CheckError::AllowedCpus)?;
    let steal0 = probe::steal_ticks();
    if !json {
        eprintln!("vsj check: measuring for about {:.0} s", a.seconds + 2.0);
    }
    let fifo = probe::fifo_allowed(1);
    let event_wake_up_us = crate::ipc::event_wake_up(a.hops, a.hops / 10).map_err(CheckError::WakeUp)?;
    let loop_cpu = allowed_cpus.last().copied();
    let seconds = a.seconds;
    let use_fifo = fifo.is_ok();
    let lateness = std::thread::spawn(move || {
        if let Some(c) = loop_cpu {
            let _ = vsj_rt::pin_current_thread(&[c]);
        }
        let _ = vsj_rt::set_timer_slack_ns(1);
        if use_fifo {
            let _ = vsj_rt::set_fifo(0, 50);
        }
        let n = (seconds * 1000.0).round() as usize;
        probe::sleep_lateness(Duration::from_millis(1), n.max(1))
    })
    .join()
    .map_err(|_| CheckError::SleepProbePanicked)?;
    let mut h = Histogram::new();
    for l in &lateness {
        h.record_ns(*l);
    }
    let sleep_lateness_us = h.percentiles().ok_or(CheckError::NoSleeps)?;
    let stalls: Vec<Stalls> = {
        let handles: Vec<_> = allowed_cpus
            .iter()
            .map(|&cpu| {
                std::thread::spawn(move || {
                    let _ = vsj_rt::pin_current_thread(&[cpu]);
                    (cpu, probe::stalls(Duration::from_secs(1), Duration::from_micros(50)))
                })
            })
            .collect();
        handles
            .into_iter()
            .filter_map(|t| t.join().ok())
            .map(|(cpu, gaps)| Stalls {
                cpu,
                over_50_us: gaps.len(),
                over_1_ms: gaps.iter().filter(|&&g| g > 1_000_000).count(),
                max_us: gaps.iter().max().map_or(0.0, |&g| g as f64 * 1e-3),
            })
            .collect()
    };
    let steal_ms = probe::steal_ticks()
        .iter()
        .zip(&steal0)
        .map(|(b, a)| b.saturating_sub(*a) as f64 * 10.0)
        .collect();
    let version = probe::read_setting("/proc/version");
    let preemption = version.as_deref().and_then(|v| {
        ["PREEMPT_RT", "PREEMPT_DYNAMIC", "PREEMPT "]
            .iter()
            .find(|p| v.contains(**p))
            .map(|p| p.trim().to_string())
    });
    let kernel = Kernel {
        release: probe::read_setting("/proc/sys/kernel/osrelease"),
        preemption,
        isolated_cpus: probe::read_setting("/sys/devices/system/cpu/isolated"),
        rt_runtime_us: probe::read_setting("/proc/sys/kernel/sched_rt_runtime_us"),
        rt_period_us: probe::read_setting("/proc/sys/kernel/sched_rt_period_us"),
        cpuidle_driver: probe::read_setting("/sys/devices/system/cpu/cpuidle/current_driver"),
        cpuidle_governor: probe::read_setting("/sys/devices/system/cpu/cpuidle/current_governor"),
        guest_halt_poll_ns: probe::read_setting("/sys/module/haltpoll/parameters/guest_halt_poll_ns"),
        workqueue_cpumask: probe::read_setting("/sys/devices/virtual/workqueue/cpumask"),
    };
    let report = Report {
        cpus: std::thread::available_parallelism().map_or(1, std::num::NonZero::get),
        negative_nice: Allowed::of(probe::negative_nice_allowed(-1)),
        sched_fifo: Allowed::of(fifo),
        rtprio_limit: vsj_rt::rtprio_limit(),
        timer_slack_ns: vsj_rt::timer_slack_ns(),
        recommendation: recommend(
            &allowed_cpus,
            &event_wake_up_us,
            &sleep_lateness_us,
            &stalls,
            &kernel,
            use_fifo,
        ),
        allowed_cpus,
        kernel,
        event_wake_up_us,
        sleep_lateness_us,
        stalls,
        steal_ms,
    };
    if json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print!("{}", text(&report));
    }
    Ok(())
}

/// A sysfs CPU mask (hex words separated by commas, `3` or `00000000,00000003`) as bits,
/// for the first 128 CPUs; `None` if it is not one.
fn parse_cpumask(mask: &str) -> Option<u128> {
    let hex: String = mask.trim().chars().filter(|c| *c != ',').collect();
    let tail = hex.get(hex.len().saturating_sub(32)..)?;
    if tail.is_empty() {
        return None;
    }
    u128::from_str_radix(tail, 16).ok()
}

/// The wait mode for the loop, and why.
fn recommend(
    cpus: &[usize],
    wake: &Percentiles,
    late: &Percentiles,
    stalls: &[Stalls],
    kernel: &Kernel,
    fifo: bool,
) -> Recommendation {
    let mut notes = Vec::new();
    if !fifo {
        notes.push(
            "SCHED_FIFO is refused: the loop then runs time-shared and a busy machine delays it; run as root, \
             give CAP_SYS_NICE, or add `@realtime - rtprio 98` to /etc/security/limits.conf"
                .to_string(),
        );
    }
    if kernel.guest_halt_poll_ns.as_deref() == Some("0") {
        notes.push(
            "idle virtual CPUs halt at once (haltpoll guest_halt_poll_ns = 0): every wake-up of an idle CPU \
             goes through the host, which is what makes waking slow here"
                .to_string(),
        );
    }
    let worst_stall = stalls.iter().map(|s| s.max_us).fold(0.0, f64::max);
    let long_stalls: usize = stalls.iter().map(|s| s.over_1_ms).sum();
    if long_stalls > 0 {
        notes.push(format!(
            "the CPUs were taken away from a running thread for more than 1 ms {long_stalls} time(s) in a second \
             (longest {worst_stall:.0} us): no wait mode hides that; expect missed deadlines (the hold law) \
             while it lasts"
        ));
    }
    // The loop's core is the highest-numbered CPU vsj may use (launch.toml's "loop").
    if cpus.len() >= 2
        && let (Some(&loop_cpu), Some(mask)) = (cpus.iter().max(), kernel.workqueue_cpumask.as_deref())
        && let Some(bits) = parse_cpumask(mask)
        && bits & (1u128 << loop_cpu.min(127)) != 0
        && bits & !(1u128 << loop_cpu.min(127)) != 0
    {
        notes.push(format!(
            "the kernel's unbound workers, which move the pty's (and a USB serial adapter's) bytes, may run on \
             the loop's core (CPU {loop_cpu}), where a real-time poller keeps them waiting; as root, `echo {:x} > \
             /sys/devices/virtual/workqueue/cpumask` keeps them on the other CPUs (docs/benchmarks.md: the \
             pty's delivery p99 went from 284 to 111 us in one run)",
            bits & !(1u128 << loop_cpu.min(127))
        ));
    }
    if kernel.isolated_cpus.as_deref().is_some_and(|s| !s.is_empty()) {
        notes.push(format!(
            "isolated CPUs {}: pin vsj-io and the controller there (`cpus` in launch.toml)",
            kernel.isolated_cpus.as_deref().unwrap_or_default()
        ));
    }
    let (wait, why) = if cpus.len() < 2 {
        (
            "event",
            "one CPU: a process that polls there keeps the kernel's serial worker from delivering the very frames \
             it polls for; sleep until woken instead"
                .to_string(),
        )
    } else if wake.p99_us <= 20.0 && late.p99_us <= 50.0 {
        (
            "event",
            format!(
                "waking a process costs only {:.1} us here (p99 {:.1} us) and a sleep ends {:.1} us late (p99): \
                 the loop's wake-ups fit its 250 us deadline; hybrid would buy a little latency for more CPU",
                wake.p50_us, wake.p99_us, late.p99_us
            ),
        )
    } else {
        (
            "hybrid",
            format!(
                "waking a process costs {:.1} us here (p99 {:.1} us) and a sleep ends {:.1} us late (p99 {:.1} us); \
                 every cycle chains several wake-ups within a 250 us deadline. hybrid sleeps until shortly before \
                 each frame and polls, so no wake-up is on the loop's path, for about {:.0} us of polling per \
                 process and cycle",
                wake.p50_us,
                wake.p99_us,
                late.p50_us,
                late.p99_us,
                late.p99_us + 20.0
            ),
        )
    };
    Recommendation { wait, why, notes }
}

fn text(r: &Report) -> String {
    let mut o = String::new();
    let yes_no = |a: &Allowed| {
        if a.allowed {
            "allowed".to_string()
        } else {
            format!("refused ({})", a.error.as_deref().unwrap_or("?"))
        }
    };
    let k = &r.kernel;
    let opt = |v: &Option<String>| v.clone().unwrap_or_else(|| "-".into());
    let _ = writeln!(o, "CPUs                 {} (vsj may use {:?})", r.cpus, r.allowed_cpus);
    let _ = writeln!(
        o,
        "SCHED_FIFO           {}; rtprio limit {}",
        yes_no(&r.sched_fifo),
        r.rtprio_limit
    );
    let _ = writeln!(o, "negative nice        {}", yes_no(&r.negative_nice));
    let _ = writeln!(
        o,
        "timer slack          {} ns (vsj's loop processes set 1 ns)",
        r.timer_slack_ns
    );
    let _ = writeln!(
        o,
        "kernel               {} {}; isolated CPUs [{}]; RT throttling {} of {} us",
        opt(&k.release),
        opt(&k.preemption),
        opt(&k.isolated_cpus),
        opt(&k.rt_runtime_us),
        opt(&k.rt_period_us)
    );
    let _ = writeln!(
        o,
        "idle                 {} / {}; guest halt poll {} ns; kernel workers' CPU mask {}",
        opt(&k.cpuidle_driver),
        opt(&k.cpuidle_governor),
        opt(&k.guest_halt_poll_ns),
        opt(&k.workqueue_cpumask)
    );
    let w = &r.event_wake_up_us;
    let _ = writeln!(
        o,
        "event wake-up        p50 {:.1} us   p99 {:.1} us   max {:.1} us  (one iceoryx2 event hop between two CPUs)",
        w.p50_us, w.p99_us, w.max_us
    );
    let l = &r.sleep_lateness_us;
    let _ = writeln!(
        o,
        "sleep lateness       p50 {:.1} us   p99 {:.1} us   max {:.1} us  ({} sleeps at 1 kHz)",
        l.p50_us, l.p99_us, l.max_us, l.count
    );
    for s in &r.stalls {
        let _ = writeln!(
            o,
            "stalls on CPU {:<6} {} over 50 us, {} over 1 ms, longest {:.0} us  (a thread that never sleeps, 1 s)",
            s.cpu, s.over_50_us, s.over_1_ms, s.max_us
        );
    }
    let steal: Vec<String> = r.steal_ms.iter().map(|s| format!("{s:.0}")).collect();
    let _ = writeln!(
        o,
        "host steal           {} ms per CPU during the check",
        steal.join(", ")
    );
    let _ = writeln!(
        o,
        "\nrecommended wait     {}: {}",
        r.recommendation.wait, r.recommendation.why
    );
    for n in &r.recommendation.notes {
        let _ = writeln!(o, "  note: {n}");
    }
    o
}

#[cfg(test)]
mod tests {
    use super::parse_cpumask;

    #[test]
    fn cpumasks_parse_as_sysfs_writes_them() {
        assert_eq!(parse_cpumask("3\n"), Some(3));
        assert_eq!(parse_cpumask("00000000,00000003"), Some(3));
        assert_eq!(parse_cpumask("ff"), Some(255));
        assert_eq!(parse_cpumask(""), None);
        assert_eq!(parse_cpumask("xyz"), None);
    }
}
