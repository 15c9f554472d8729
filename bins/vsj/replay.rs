//! `vsj replay FILE`: republish a recording into an instance without a rig, at the
//! recorded rate (or `--speed`), so that `vsj dash`, `vsj echo`, `vsj status`, iox2 and
//! Python subscribers work on it as on a live stack.
//!
//! Only the data topics are republished, never the requests (setpoints, swap
//! requests, simulator faults, external torques), and never the recorded process
//! table or health reports (their pids are gone): the replay reports its own health as
//! `vsj-replay`, and `vsj status` and the dashboard say "replay of FILE". Every
//! `CLOCK_MONOTONIC` stamp of a sample is moved onto this host's clock, to when the
//! sample is republished; all other fields are as recorded.
//!
//! Replayed samples never reach motors: the replay refuses an instance with a live
//! vsj-io, and vsj-io refuses one with a live replay (`vsj_bus::live_replay`).

use std::collections::BTreeMap;
use std::io::IsTerminal as _;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context as _, bail};
use clap::Args;
use serde::Serialize;
use vsj_bus::{AnyPublisher, Bus, Health, HealthState, Instance, NodeLiveness, Publisher, Topic, WaitOutcome};
use vsj_record::Recording;

use crate::args::Output;

/// The topics a replay republishes: the data. Requests (setpoint, swap-request,
/// sim-fault, external-torque) could make a live process act; processes and health
/// would show processes that are gone; swap-status is the launcher's answer.
pub const REPLAYED: [Topic; 8] = [
    Topic::Sensors,
    Topic::Torque,
    Topic::Reference,
    Topic::SetpointStatus,
    Topic::Stiffness,
    Topic::IoStatus,
    Topic::SimTruth,
    Topic::CycleTiming,
];

/// The instance name tried first when none is given; then `replay-2`, `replay-3`, ...
const DEFAULT_INSTANCE: &str = "replay";
/// How often progress is printed, health published and the instance checked for vsj-io.
const TICK: Duration = Duration::from_secs(1);
/// Gap between the end of one pass and the start of the next with `--loop`, ns.
const LOOP_GAP_NS: u64 = 1_000_000;

#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The recording: an MCAP file written by `vsj record`.
    file: PathBuf,
    /// Play this many times faster than recorded (0.5: half speed), 0.01 to 1000.
    #[arg(long, default_value_t = 1.0, value_parser = parse_speed)]
    speed: f64,
    /// Start again from the beginning at the end, until Ctrl-C.
    #[arg(long = "loop")]
    repeat: bool,
}

fn parse_speed(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if (0.01..=1000.0).contains(&v) => Ok(v),
        _ => Err(format!("`{s}` is not a speed factor in 0.01..=1000")),
    }
}

/// What a replay did, for `--json` and the closing line.
#[derive(Debug, Serialize)]
struct ReplayOut {
    instance: String,
    file: String,
    speed: f64,
    /// Passes started (more than 1 with `--loop`).
    passes: u64,
    /// Messages republished.
    messages: u64,
    /// Republished messages per topic.
    per_topic: BTreeMap<&'static str, u64>,
    /// Recorded messages not republished, per topic (requests, processes, health).
    not_replayed: BTreeMap<&'static str, u64>,
    /// Recorded messages that did not decode (skipped).
    undecodable: u64,
    /// The recording's own time span (first to last replayed message), s.
    recording_span_s: f64,
    /// The span of the republished stamps of the last pass (recording span / speed, or
    /// less if interrupted), s.
    replay_span_s: f64,
    /// Wall time the replay took, s.
    wall_s: f64,
    /// Stopped by Ctrl-C or SIGTERM before the end.
    interrupted: bool,
    /// The recording was cut short (its recorder was killed): read to its last chunk.
    truncated: Option<String>,
}

/// What a first pass over the file tells.
struct Scan {
    first_ns: u64,
    last_ns: u64,
    counts: BTreeMap<Topic, u64>,
    skipped: BTreeMap<Topic, u64>,
    truncated: Option<String>,
}

fn scan(rec: &Recording) -> Scan {
    let mut s = Scan {
        first_ns: u64::MAX,
        last_ns: 0,
        counts: BTreeMap::new(),
        skipped: BTreeMap::new(),
        truncated: None,
    };
    let mut messages = rec.messages();
    for m in messages.by_ref() {
        if REPLAYED.contains(&m.topic) {
            *s.counts.entry(m.topic).or_default() += 1;
            s.first_ns = s.first_ns.min(m.publish_time_ns);
            s.last_ns = s.last_ns.max(m.publish_time_ns);
        } else {
            *s.skipped.entry(m.topic).or_default() += 1;
        }
    }
    s.truncated = messages.stopped().map(str::to_owned);
    s
}

/// The instance: `--instance`, else the first of `replay`, `replay-2`, ... with no live
/// node. `$VSJ_INSTANCE` is not used: a replay goes to an instance of its own unless
/// told otherwise.
fn choose_instance(arg: Option<&str>) -> anyhow::Result<Instance> {
    if let Some(name) = arg {
        return Instance::new(name).context("--instance");
    }
    for n in 1..=99 {
        let name = if n == 1 {
            DEFAULT_INSTANCE.to_owned()
        } else {
            format!("{DEFAULT_INSTANCE}-{n}")
        };
        let instance = Instance::new(&name)?;
        let busy = vsj_bus::list_nodes(&instance)
            .map(|nodes| nodes.iter().any(|n| n.state == NodeLiveness::Alive))
            .unwrap_or(false);
        if !busy {
            return Ok(instance);
        }
    }
    bail!("instances {DEFAULT_INSTANCE} to {DEFAULT_INSTANCE}-99 are all in use; pick one with --instance")
}

/// Fails if a vsj-io runs in the instance.
fn refuse_live_io(instance: &Instance, now: bool) -> anyhow::Result<()> {
    let io = vsj_bus::live_nodes_named(instance, vsj_bus::IO_NODE)
        .with_context(|| format!("cannot check instance {instance} for a live vsj-io"))?;
    if let Some(node) = io.first() {
        let pid = node.pid.map_or("?".to_owned(), |p| p.to_string());
        if now {
            bail!(
                "instance {instance} has a live vsj-io (pid {pid}): a replay never shares an instance with a rig's \
                 I/O, so that replayed samples cannot reach motors (replay into a fresh instance: leave out \
                 --instance)"
            );
        }
        bail!(
            "a vsj-io (pid {pid}) started in instance {instance}: replay stopped, replayed samples must never reach motors"
        );
    }
    Ok(())
}

pub fn replay(instance_arg: Option<&str>, args: &ReplayArgs, out: Output) -> anyhow::Result<()> {
    let rec = Recording::open(&args.file).with_context(|| format!("cannot replay {}", args.file.display()))?;
    let offset_ns: i128 = rec
        .metadata()
        .get("realtime_minus_monotonic_ns")
        .and_then(|v| v.parse().ok())
        .with_context(|| {
            format!(
                "{}: not a vsj recording (no realtime_minus_monotonic_ns in its vsj metadata)",
                args.file.display()
            )
        })?;
    let clocks = vsj_record::time::Clocks::with_offset(offset_ns);
    let scan = scan(&rec);
    let total: u64 = scan.counts.values().sum();
    if total == 0 {
        bail!(
            "{}: nothing to replay (no messages on {})",
            args.file.display(),
            REPLAYED.map(Topic::as_str).join(", ")
        );
    }
    let span_ns = scan.last_ns.saturating_sub(scan.first_ns);
    if let Some(why) = &scan.truncated {
        tracing::warn!(
            "{} was cut short (its recorder was killed?): replaying up to its last complete chunk ({why})",
            args.file.display()
        );
    }

    let instance = choose_instance(instance_arg)?;
    // Register first, then look: a vsj-io starting at the same moment sees this node.
    let bus = Bus::open(&instance, vsj_bus::REPLAY_NODE)?;
    refuse_live_io(&instance, true)?;
    if let Some(other) = vsj_bus::live_replay(&instance)? {
        bail!("instance {instance} already has a {}", other.describe());
    }
    let file = std::path::absolute(&args.file).unwrap_or_else(|_| args.file.clone());
    vsj_bus::write_replay_marker(&instance, &file)?;
    let _marker = MarkerGuard(instance.clone());
    // For iox2 and Python clients, as `vsj up` writes it (docs/data.md).
    let iox2_config = vsj_bus::write_iceoryx2_config(&instance)?;

    let mut publishers: BTreeMap<Topic, AnyPublisher> = BTreeMap::new();
    for &topic in scan.counts.keys() {
        publishers.insert(topic, bus.publisher_any(topic)?);
    }
    let health_out: Publisher<Health> = bus.publisher()?;
    let mut health = Health::new(vsj_bus::REPLAY_NODE, HealthState::Running);

    eprintln!(
        "replaying {} into instance {instance}: {:.1} s, {total} messages ({}), x{}{}",
        file.display(),
        span_ns as f64 * 1e-9,
        scan.counts
            .iter()
            .map(|(t, n)| format!("{t} {n}"))
            .collect::<Vec<_>>()
            .join(", "),
        args.speed,
        if args.repeat { ", looped" } else { "" }
    );
    eprintln!("  watch it: vsj dash --instance {instance}   (vsj status / vsj echo sensors --instance {instance})");
    eprintln!("  iceoryx2 config for iox2 and Python: {}", iox2_config.display());

    let mut result = ReplayOut {
        instance: instance.to_string(),
        file: file.display().to_string(),
        speed: args.speed,
        passes: 0,
        messages: 0,
        per_topic: BTreeMap::new(),
        not_replayed: scan.skipped.iter().map(|(t, n)| (t.as_str(), *n)).collect(),
        undecodable: 0,
        recording_span_s: span_ns as f64 * 1e-9,
        replay_span_s: 0.0,
        wall_s: 0.0,
        interrupted: false,
        truncated: scan.truncated.clone(),
    };
    let progress_in_place = std::io::stderr().is_terminal();
    let t_wall = Instant::now();
    let mut next_tick = Instant::now() + TICK;
    let mut pass_start = vsj_bus::monotonic_ns();
    let mut warned: Vec<Topic> = Vec::new();
    // The republished schedule of the current pass: first and last message, ns.
    let mut first_target: Option<u64>;
    let mut last_target: u64;
    'passes: loop {
        result.passes += 1;
        first_target = None;
        last_target = pass_start;
        for m in rec.messages() {
            let Some(publisher) = publishers.get(&m.topic) else {
                continue;
            };
            let rel_ns = m.publish_time_ns.saturating_sub(scan.first_ns);
            // Absolute schedule: a replayer that fell behind catches up instead of
            // stretching the recording; never back in time.
            let target = (pass_start + (rel_ns as f64 / args.speed) as u64).max(last_target);
            last_target = target;
            first_target.get_or_insert(target);
            loop {
                let now = vsj_bus::monotonic_ns();
                if now >= target {
                    break;
                }
                if bus.sleep(Duration::from_nanos(target - now)) == WaitOutcome::Interrupted {
                    result.interrupted = true;
                    break 'passes;
                }
            }
            let mut sample = match m.sample() {
                Ok(s) => s,
                Err(e) => {
                    result.undecodable += 1;
                    if !warned.contains(&m.topic) {
                        warned.push(m.topic);
                        tracing::warn!("skipping a recorded message that does not decode: {e}");
                    }
                    continue;
                }
            };
            let recorded_mono = clocks.monotonic_of(m.publish_time_ns);
            let delta = i128::from(target) - i128::from(recorded_mono);
            sample.shift_stamps(i64::try_from(delta).unwrap_or(0));
            publisher
                .publish_and_notify(sample)
                .with_context(|| format!("republishing on {}", m.topic))?;
            result.messages += 1;
            *result.per_topic.entry(m.topic.as_str()).or_default() += 1;
            if Instant::now() >= next_tick {
                next_tick += TICK;
                tick(
                    &instance,
                    &health_out,
                    &mut health,
                    &result,
                    rel_ns,
                    span_ns,
                    progress_in_place,
                )?;
            }
        }
        if !args.repeat || bus.shutdown_requested() {
            result.interrupted = bus.shutdown_requested();
            break;
        }
        pass_start = last_target + LOOP_GAP_NS;
    }
    result.replay_span_s = last_target.saturating_sub(first_target.unwrap_or(last_target)) as f64 * 1e-9;
    result.wall_s = t_wall.elapsed().as_secs_f64();
    if progress_in_place {
        eprintln!();
    }
    out.emit(&result, || {
        format!(
            "replay of {} in instance {} {}: {} messages in {} pass(es), recording {:.3} s, replayed over {:.3} s \
             (x{}), took {:.3} s\n",
            result.file,
            result.instance,
            if result.interrupted { "interrupted" } else { "done" },
            result.messages,
            result.passes,
            result.recording_span_s,
            result.replay_span_s,
            result.speed,
            result.wall_s
        )
    })
}

/// Once a second: progress to stderr, the replay's own health, and the rule that a
/// vsj-io starting in the instance stops the replay.
fn tick(
    instance: &Instance,
    health_out: &Publisher<Health>,
    health: &mut Health,
    r: &ReplayOut,
    rel_ns: u64,
    span_ns: u64,
    in_place: bool,
) -> anyhow::Result<()> {
    refuse_live_io(instance, false)?;
    health.cycles = r.messages;
    health.stamp_ns = vsj_bus::monotonic_ns();
    // Advisory: a failure shows nowhere but in the dashboard's process list.
    let _ = health_out.publish(*health);
    let line = format!(
        "replay: {:7.1} s of {:.1} s (pass {}), {} messages",
        rel_ns as f64 * 1e-9,
        span_ns as f64 * 1e-9,
        r.passes,
        r.messages
    );
    if in_place {
        eprint!("\r{line}");
    } else {
        eprintln!("{line}");
    }
    Ok(())
}

/// Removes the replay marker when the replay ends, however it ends (but a kill).
struct MarkerGuard(Instance);

impl Drop for MarkerGuard {
    fn drop(&mut self) {
        vsj_bus::remove_replay_marker(&self.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn speeds_parse_in_range() {
        assert_eq!(parse_speed("2"), Ok(2.0));
        assert!(parse_speed("0").is_err());
        assert!(parse_speed("-1").is_err());
        assert!(parse_speed("NaN").is_err());
        assert!(parse_speed("fast").is_err());
    }

    #[test]
    fn requests_are_never_replayed() {
        for t in [
            Topic::Setpoint,
            Topic::SwapRequest,
            Topic::SimFault,
            Topic::ExternalTorque,
            Topic::SwapStatus,
            Topic::Processes,
            Topic::Health,
        ] {
            assert!(!REPLAYED.contains(&t), "{t}");
        }
    }

    #[test]
    fn a_missing_file_is_a_clear_error() {
        let args = ReplayArgs {
            file: PathBuf::from("/nonexistent/run.mcap"),
            speed: 1.0,
            repeat: false,
        };
        let e = replay(Some("t-replay-missing"), &args, Output { json: false }).unwrap_err();
        assert!(format!("{e:#}").contains("/nonexistent/run.mcap"), "{e:#}");
    }
}
