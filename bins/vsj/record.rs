//! `vsj record FILE`: every topic of an instance (or those named) into an MCAP file, off
//! the loop's path; and the recorder `vsj up --record FILE` runs beside its stack.
//!
//! The file format is vsj-record's ([`vsj_record::McapWriter`]): one channel per topic,
//! JSON messages with a JSON Schema, zstd chunks closed every second, so a recorder
//! killed with SIGKILL leaves a file readable up to its last closed chunk.

use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context as _;
use clap::Args;
use serde::Serialize;
use tracing::{info, warn};
use vsj_bus::{AnySample, Bus, Instance, Topic, WaitOutcome, monotonic_ns};
use vsj_record::{McapWriter, RecordingInfo};

use crate::args::Output;

#[derive(Debug, Args)]
pub struct RecordArgs {
    /// The MCAP file to write (replaced if it exists).
    file: PathBuf,
    /// Record only this topic (repeat for several; default: every topic). Names as for
    /// `vsj echo`: sensors, torque, reference, setpoint, setpoint-status, stiffness,
    /// io-status, sim-truth, health, external-torque, processes, cycle-timing,
    /// swap-request, swap-status, sim-fault.
    #[arg(long = "topic", value_name = "NAME")]
    topics: Vec<String>,
    /// Stop after this long, s (default: until Ctrl-C or SIGTERM).
    #[arg(long, value_name = "S", value_parser = crate::args::parse_finite)]
    duration: Option<f64>,
    /// zstd level of the chunks (1..=19; default: the mcap crate's).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=19), hide = true)]
    zstd_level: Option<u32>,
    /// Close a chunk this often, s (what a SIGKILL can lose; default 1).
    #[arg(long, value_name = "S", value_parser = crate::args::parse_finite, hide = true)]
    chunk_s: Option<f64>,
}

/// The recorder's iceoryx2 node name.
pub const NODE_NAME: &str = "vsj-record";

/// How often the recorder takes what is waiting from the bus. The stream topics buffer
/// 1024 samples per subscriber (about 1 s at 1 kHz), so 50 ms leaves 20 times the
/// margin for a recorder the host does not schedule for a while.
const DRAIN_PERIOD: Duration = Duration::from_millis(50);

/// How often a chunk is closed: what a SIGKILL can lose.
const CHUNK_PERIOD: Duration = Duration::from_secs(1);

/// How often the progress is printed.
const PROGRESS_PERIOD: Duration = Duration::from_secs(1);

/// Seq gaps of the sensor stream as the recorder saw it: samples it lost (its buffer
/// overflowed) or that the stack never published. A seq that goes back is a new run
/// (the stack restarted), not a gap.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct SeqWatch {
    /// Samples seen.
    pub samples: u64,
    /// Samples missing between consecutive ones of a run.
    pub missing: u64,
    /// Places where seq jumped forward by more than one.
    pub gaps: u64,
    /// Runs seen (1 + times seq went back).
    pub runs: u64,
    /// The last seq seen.
    pub last_seq: Option<u64>,
}

impl SeqWatch {
    /// Takes the next sample's seq.
    pub fn observe(&mut self, seq: u64) {
        self.samples += 1;
        match self.last_seq {
            None => self.runs = 1,
            Some(last) if seq > last + 1 => {
                self.gaps += 1;
                self.missing += seq - last - 1;
            }
            Some(last) if seq <= last => self.runs += 1,
            Some(_) => {}
        }
        self.last_seq = Some(seq);
    }
}

/// What a recording holds so far.
#[derive(Debug, Clone, Default, Serialize)]
struct Summary {
    file: PathBuf,
    instance: String,
    duration_s: f64,
    messages: u64,
    bytes: u64,
    chunks: u64,
    json_bytes: u64,
    messages_per_s: f64,
    topics: BTreeMap<&'static str, u64>,
    sensors: SeqWatch,
}

impl Summary {
    fn progress_line(&self, rate: f64) -> String {
        format!(
            "vsj record: {:6.1} s  {} messages  {} on disk  {:.0} msg/s  sensors {} (seq gaps {}, missing {})",
            self.duration_s,
            self.messages,
            human_bytes(self.bytes),
            rate,
            self.sensors.samples,
            self.sensors.gaps,
            self.sensors.missing
        )
    }

    fn text(&self) -> String {
        let mut s = format!(
            "recorded {} messages in {:.1} s ({:.0} msg/s) to {}: {} on disk ({} of JSON), {} chunks\n",
            self.messages,
            self.duration_s,
            self.messages_per_s,
            self.file.display(),
            human_bytes(self.bytes),
            human_bytes(self.json_bytes),
            self.chunks
        );
        for (topic, n) in &self.topics {
            s.push_str(&format!("  {topic:<16} {n}\n"));
        }
        let w = &self.sensors;
        s.push_str(&format!(
            "sensors: {} samples in {} run(s), {} seq gaps ({} samples missing: lost by the recorder or never \
             published)\n",
            w.samples, w.runs, w.gaps, w.missing
        ));
        s
    }
}

fn human_bytes(b: u64) -> String {
    if b >= 1 << 20 {
        format!("{:.1} MB", b as f64 / 1e6)
    } else {
        format!("{:.1} kB", b as f64 / 1e3)
    }
}

/// Moves the calling thread (and the threads it starts) off the loop's core: the
/// highest-numbered CPU vsj may use (`cpus = "loop"` in the launch file), unless there
/// is no other.
fn leave_the_loops_core() {
    let allowed = vsj_rt::allowed_cpus().unwrap_or_default();
    let Some(&last) = allowed.iter().max() else {
        return;
    };
    let rest: Vec<usize> = allowed.iter().copied().filter(|&c| c != last).collect();
    if rest.is_empty() {
        return;
    }
    if let Err(e) = vsj_rt::pin_current_thread(&rest) {
        warn!("cannot move the recorder off the loop's CPU {last} (to {rest:?}): {e}");
    }
}

fn parse_topics(names: &[String]) -> anyhow::Result<Vec<Topic>> {
    if names.is_empty() {
        return Ok(Topic::ALL.to_vec());
    }
    let mut topics = Vec::new();
    for n in names {
        let t: Topic = n.parse().map_err(|_| {
            anyhow::anyhow!(
                "unknown topic {n:?}; valid topics: {}",
                Topic::ALL.map(Topic::as_str).join(", ")
            )
        })?;
        if !topics.contains(&t) {
            topics.push(t);
        }
    }
    Ok(topics)
}

/// The rig file to attach: `(file name, contents)`, or `None` with a warning if it
/// cannot be read (a recording is still worth having).
fn rig_attachment(rig: &Path) -> Option<(String, Vec<u8>)> {
    match std::fs::read(rig) {
        Ok(data) => {
            let name = rig
                .file_name()
                .map_or_else(|| "rig.toml".to_owned(), |n| n.to_string_lossy().into_owned());
            Some((name, data))
        }
        Err(e) => {
            warn!(
                "cannot read the rig file {} ({e}); recording without it (--rig names it)",
                rig.display()
            );
            None
        }
    }
}

pub fn record(rig: &Path, instance: &Instance, args: &RecordArgs, out: Output) -> anyhow::Result<()> {
    let topics = parse_topics(&args.topics)?;
    if let Some(d) = args.duration
        && d <= 0.0
    {
        anyhow::bail!("--duration must be positive, got {d}");
    }
    let chunk_period = match args.chunk_s {
        None => CHUNK_PERIOD,
        Some(s) if (0.01..=3600.0).contains(&s) => Duration::from_secs_f64(s),
        Some(s) => anyhow::bail!("--chunk-s must be within 0.01..=3600, got {s}"),
    };
    leave_the_loops_core();
    let bus = Bus::open(instance, NODE_NAME)?;
    // Every subscriber before the file: once the file exists (what `vsj up --record`
    // waits for), nothing published from then on is missed.
    let subscribers = topics
        .iter()
        .map(|&t| bus.subscribe_any(t).with_context(|| format!("subscribe to {t}")))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let info = RecordingInfo {
        instance: instance.to_string(),
        vsj_version: env!("CARGO_PKG_VERSION").to_owned(),
        rig_file: rig_attachment(rig),
        extra: [(
            "topics".to_owned(),
            topics.iter().map(|t| t.as_str()).collect::<Vec<_>>().join(","),
        )]
        .into_iter()
        .collect(),
    };
    let mut writer = McapWriter::create_with_level(&args.file, &info, chunk_period, args.zstd_level)?;
    info!(
        "recording {} topic(s) of instance {instance} to {}",
        topics.len(),
        args.file.display()
    );
    let started = Instant::now();
    let stop_at = args.duration.map(|d| started + Duration::from_secs_f64(d));
    let mut summary = Summary {
        file: args.file.clone(),
        instance: instance.to_string(),
        ..Summary::default()
    };
    let mut batch: Vec<(u64, u64, AnySample)> = Vec::with_capacity(4096);
    let mut last_chunk = Instant::now();
    let mut last_progress = (Instant::now(), 0u64);
    let mut stderr = std::io::stderr();
    loop {
        let stopping = bus.shutdown_requested() || stop_at.is_some_and(|t| Instant::now() >= t);
        for sub in &subscribers {
            sub.drain(|sample| {
                let now = monotonic_ns();
                let stamp = vsj_record::time::sample_stamp_ns(&sample, now).unwrap_or(now);
                batch.push((stamp, now, sample));
            })?;
        }
        // In stamp order within a drain, so a linear reader sees the topics interleaved
        // as they happened.
        batch.sort_by_key(|(stamp, _, _)| *stamp);
        for (_, received, sample) in batch.drain(..) {
            if let AnySample::Sensors(s) = &sample {
                summary.sensors.observe(s.seq);
            }
            *summary.topics.entry(sample.topic().as_str()).or_insert(0) += 1;
            writer.write(&sample, received)?;
        }
        if last_chunk.elapsed() >= chunk_period {
            writer.close_chunk()?;
            last_chunk = Instant::now();
        }
        if last_progress.0.elapsed() >= PROGRESS_PERIOD {
            let stats = writer.stats();
            summary.messages = stats.messages;
            summary.duration_s = started.elapsed().as_secs_f64();
            summary.bytes = std::fs::metadata(&args.file).map_or(0, |m| m.len());
            let (t, n) = last_progress;
            let rate = (stats.messages - n) as f64 / t.elapsed().as_secs_f64().max(1e-3);
            last_progress = (Instant::now(), stats.messages);
            // stderr gone (a closed pipe): keep recording.
            let _ = writeln!(stderr, "{}", summary.progress_line(rate));
        }
        if stopping {
            break;
        }
        if bus.sleep(DRAIN_PERIOD) == WaitOutcome::Interrupted {
            // One more drain and write, then the file is finished.
            continue;
        }
    }
    let stats = writer.finish()?;
    summary.messages = stats.messages;
    summary.chunks = stats.chunks;
    summary.json_bytes = stats.json_bytes;
    summary.duration_s = started.elapsed().as_secs_f64();
    summary.messages_per_s = stats.messages as f64 / summary.duration_s.max(1e-3);
    summary.bytes = std::fs::metadata(&args.file).map_or(0, |m| m.len());
    if out.json {
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        let _ = write!(stderr, "{}", summary.text());
    }
    Ok(())
}

/// The recorder of `vsj up --record FILE`: `vsj record FILE` in its own process group
/// (a Ctrl-C in the terminal reaches only the launcher), its output in
/// `<runtime dir>/logs/record.log`.
pub struct RecorderProcess {
    child: Child,
    log: PathBuf,
}

/// How long `vsj up` waits for its recorder to have subscribed and created the file.
const RECORDER_READY_TIMEOUT: Duration = Duration::from_secs(20);

/// How long the recorder may take to finish its file after SIGTERM.
const RECORDER_STOP_TIMEOUT: Duration = Duration::from_secs(20);

impl RecorderProcess {
    /// Starts `vsj record file` on `instance` and waits until it has subscribed to every
    /// topic (it creates the file then), so the recording holds the whole run.
    ///
    /// # Errors
    /// If it cannot be started, exits, or does not get ready in time.
    pub fn start(file: &Path, rig: &Path, instance: &Instance) -> anyhow::Result<RecorderProcess> {
        use std::os::unix::process::CommandExt as _;
        let exe = std::env::current_exe().context("cannot find the vsj executable")?;
        let log = vsj_launch::log_file(instance, "record");
        let log_file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&log)
            .with_context(|| format!("cannot open {}", log.display()))?;
        let before = std::time::SystemTime::now();
        let child = Command::new(exe)
            .arg("record")
            .arg(file)
            .arg("--instance")
            .arg(instance.as_str())
            .arg("--rig")
            .arg(rig)
            .env(vsj_bus::INSTANCE_ENV, instance.as_str())
            .stdin(Stdio::null())
            .stdout(log_file.try_clone().context("recorder log")?)
            .stderr(log_file)
            .process_group(0)
            .spawn()
            .context("cannot start the recorder (vsj record)")?;
        let mut recorder = RecorderProcess { child, log };
        info!(
            "recording to {} (recorder pid {}, log {})",
            file.display(),
            recorder.child.id(),
            recorder.log.display()
        );
        let t0 = Instant::now();
        // Filesystem times are coarse (a few ms behind the clock): a file replaced just now
        // may carry a time slightly before `before`.
        let since = before.checked_sub(Duration::from_millis(50)).unwrap_or(before);
        loop {
            if let Some(status) = recorder.child.try_wait().context("recorder")? {
                let tail = vsj_launch::log_tail(&recorder.log, 5).join(" | ");
                anyhow::bail!("the recorder exited at start ({status}): {tail}");
            }
            let created = std::fs::metadata(file)
                .and_then(|m| m.modified())
                .is_ok_and(|m| m >= since);
            if created {
                return Ok(recorder);
            }
            if t0.elapsed() > RECORDER_READY_TIMEOUT {
                recorder.kill();
                anyhow::bail!(
                    "the recorder did not create {} within {RECORDER_READY_TIMEOUT:?} (log {})",
                    file.display(),
                    recorder.log.display()
                );
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Stops the recorder with SIGTERM and waits for it to finish the file (SIGKILL after
    /// a long while: the file then reads up to its last closed chunk).
    ///
    /// # Errors
    /// If it had to be killed or exited with an error.
    pub fn stop(mut self) -> anyhow::Result<()> {
        let pid = self.child.id();
        if self.child.try_wait().ok().flatten().is_none() {
            let _ = vsj_launch::send_signal(pid, vsj_launch::Signal::Term);
        }
        let t0 = Instant::now();
        loop {
            match self.child.try_wait().context("recorder")? {
                Some(status) if status.success() => {
                    info!("recorder (pid {pid}) finished its file");
                    return Ok(());
                }
                Some(status) => {
                    let tail = vsj_launch::log_tail(&self.log, 5).join(" | ");
                    anyhow::bail!("the recorder failed ({status}): {tail}");
                }
                None if t0.elapsed() > RECORDER_STOP_TIMEOUT => {
                    self.kill();
                    anyhow::bail!(
                        "the recorder did not finish within {RECORDER_STOP_TIMEOUT:?} and was killed; the file reads \
                         up to its last closed chunk"
                    );
                }
                None => std::thread::sleep(Duration::from_millis(20)),
            }
        }
    }

    fn kill(&mut self) {
        let _ = vsj_launch::send_signal(self.child.id(), vsj_launch::Signal::Kill);
        let _ = self.child.wait();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seq_gaps_and_runs() {
        let mut w = SeqWatch::default();
        for s in [5, 6, 7, 10, 11, 13] {
            w.observe(s);
        }
        assert_eq!((w.samples, w.gaps, w.missing, w.runs), (6, 2, 3, 1));
        // The stack restarted: seq from the start again, a new run and no gap.
        for s in [0, 1, 2] {
            w.observe(s);
        }
        assert_eq!((w.samples, w.gaps, w.missing, w.runs), (9, 2, 3, 2));
        assert_eq!(w.last_seq, Some(2));
    }

    #[test]
    fn topics_parse_or_are_refused() {
        assert_eq!(parse_topics(&[]).expect("all").len(), Topic::ALL.len());
        let t = parse_topics(&["sensors".into(), "io_status".into(), "sensors".into()]).expect("two");
        assert_eq!(t, vec![Topic::Sensors, Topic::IoStatus]);
        let e = parse_topics(&["nope".into()]).expect_err("unknown");
        assert!(e.to_string().contains("valid topics"), "{e}");
    }
}
