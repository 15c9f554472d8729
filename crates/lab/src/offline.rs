//! `vsj identify release --from FILE`: a release test re-analysed from a recording of
//! the stack (`vsj record`), with the same analysis as the live run
//! ([`crate::release`]'s `analyse_release`), so the two give the same result.
//!
//! The release is found in the recording by what the live experiment leaves on the bus
//! on the simulator: it ramps an external torque onto the link and sets it to zero at
//! once, and the simulator reports the torque it applied at each frame in its truth
//! ([`SimTruth::tau_e`]). The free response starts at the first frame whose truth has
//! zero torque after a run of frames with torque, exactly the frame the live
//! experiment takes. The commanded stiffness is that of the last joint setpoint
//! recorded before the release; the length of the free response is `--record`, as live
//! (the same default). A release by hand on a real rig leaves no such mark and is not
//! re-analysed.

use std::path::Path;

use vsj_bus::{AnySample, JointSetpoint, SensorSample, SimTruth};
use vsj_model::RigParams;
use vsj_record::Recording as McapRecording;

use crate::LabError;
use crate::release::{ReleaseOptions, ReleaseResult, ReleaseWindow, ReportContext, analyse_release, write_release_in};
use crate::session::Recording;

/// One release test found in a recording.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecordedRelease {
    /// Sensor seq of the first sample of the free response.
    pub release_seq: u64,
    /// Sensor seq of the first frame the deflecting torque acted on.
    pub deflect_seq: u64,
    /// The commanded stiffness (the last joint setpoint before the release), N m/rad;
    /// `None` if no setpoint was recorded before it.
    pub commanded: Option<f64>,
    /// The rig clock at the release, s.
    pub rig_time_s: f64,
    /// The sensor samples read before the deflection's first truth (where to look for
    /// the deflection's samples).
    sensors_before: usize,
}

/// The samples of a recording an offline release analysis needs.
#[derive(Debug, Default)]
pub struct RecordedSamples {
    /// Every sensor sample, in the order recorded.
    sensors: Vec<SensorSample>,
    /// The external torque last commanded when each sensor sample was recorded, N m.
    tau_cmd: Vec<f64>,
    /// Every simulator truth, in order.
    truths: Vec<SimTruth>,
    /// The release tests found, in order.
    pub releases: Vec<RecordedRelease>,
    /// Why reading stopped before the end of the file (a recorder killed mid-chunk).
    pub stopped: Option<String>,
}

fn bad(path: &Path, message: impl Into<String>) -> LabError {
    LabError::BadFile {
        path: path.display().to_string(),
        message: message.into(),
    }
}

/// The rig parameters attached to the recording (the rig file the stack ran with,
/// named by the metadata key `rig_file`).
///
/// # Errors
/// No rig file attached, or it is not a valid rig file.
pub fn attached_rig(recording: &McapRecording) -> Result<RigParams, LabError> {
    let path = recording.path();
    let name = recording.metadata().get("rig_file").cloned().ok_or_else(|| {
        bad(
            path,
            "the recording names no rig file (metadata key rig_file): give the rig with --rig",
        )
    })?;
    let data = recording.attachment(&name).ok_or_else(|| {
        bad(
            path,
            format!("the rig file `{name}` is not attached: give the rig with --rig"),
        )
    })?;
    let text =
        String::from_utf8(data).map_err(|_| bad(path, format!("the attached rig file `{name}` is not UTF-8")))?;
    let label = format!("{} (attachment {name})", path.display());
    RigParams::from_toml_str(&text, Path::new(&label)).map_err(|e| bad(path, format!("attached rig file: {e}")))
}

/// Reads the sensor samples, the simulator's truth, the external torques and the joint
/// setpoints of `recording`, and finds its release tests.
///
/// # Errors
/// A recorded message that is not a sample of its topic.
pub fn read_samples(recording: &McapRecording) -> Result<RecordedSamples, LabError> {
    let mut out = RecordedSamples::default();
    // (sensor samples read before it, truth) of every truth; the last setpoint.
    let mut truth_pos: Vec<usize> = Vec::new();
    let mut setpoints: Vec<(usize, JointSetpoint)> = Vec::new();
    let mut tau = 0.0;
    let mut messages = recording.messages();
    for m in messages.by_ref() {
        use vsj_bus::Topic;
        if !matches!(
            m.topic,
            Topic::Sensors | Topic::SimTruth | Topic::ExternalTorque | Topic::Setpoint
        ) {
            continue;
        }
        match m.sample().map_err(|e| bad(recording.path(), e.to_string()))? {
            AnySample::Sensors(s) => {
                out.sensors.push(s);
                out.tau_cmd.push(tau);
            }
            AnySample::SimTruth(t) => {
                truth_pos.push(out.sensors.len());
                out.truths.push(t);
            }
            AnySample::ExternalTorque(e) => tau = e.tau_e,
            AnySample::Setpoint(s) => setpoints.push((out.truths.len(), s)),
            _ => {}
        }
    }
    out.stopped = messages.stopped().map(str::to_owned);
    // A release: the first truth with no torque after truths with torque.
    for i in 1..out.truths.len() {
        if !(out.truths[i].tau_e == 0.0 && out.truths[i - 1].tau_e != 0.0) {
            continue;
        }
        let mut j = i - 1;
        while j > 0 && out.truths[j - 1].tau_e != 0.0 {
            j -= 1;
        }
        let commanded = setpoints
            .iter()
            .rev()
            .find(|(truths_before, _)| *truths_before <= i)
            .map(|(_, s)| s.stiffness);
        out.releases.push(RecordedRelease {
            release_seq: out.truths[i].seq,
            deflect_seq: out.truths[j].seq,
            commanded,
            rig_time_s: out.truths[i].rig_time_us as f64 * 1e-6,
            sensors_before: truth_pos[j],
        });
    }
    Ok(out)
}

/// How far back from a truth to look for the sensor sample of the same frame (vsj-io
/// publishes it after the simulator's truth; the recorder may take either first).
const SENSOR_LAG: usize = 5_000;

impl RecordedSamples {
    /// The samples of release `r` as the live experiment recorded them: from the frame
    /// the deflecting torque first acted on to `record_s` after the release.
    fn recording_of(&self, r: &RecordedRelease, record_s: f64) -> Option<(Recording, bool)> {
        let from = r.sensors_before.saturating_sub(SENSOR_LAG);
        let a = from + self.sensors[from..].iter().position(|s| s.seq >= r.deflect_seq)?;
        let rel = a + self.sensors[a..].iter().position(|s| s.seq >= r.release_seq)?;
        let limit = self.sensors[rel].rig_time_us + (record_s * 1e6) as u64;
        let past = self.sensors[rel..].iter().position(|s| s.rig_time_us > limit);
        let (end, complete) = match past {
            Some(p) => (rel + p, true),
            None => (self.sensors.len(), false),
        };
        let (first, last) = (self.sensors[a].seq, self.sensors[end - 1].seq);
        let rec = Recording {
            sensors: self.sensors[a..end].to_vec(),
            tau_cmd: self.tau_cmd[a..end].to_vec(),
            truths: self
                .truths
                .iter()
                .filter(|t| t.seq >= first && t.seq <= last)
                .copied()
                .collect(),
        };
        Some((rec, complete))
    }
}

/// Re-analyses the release test at `stiffness` in `recording` (the only one if
/// `stiffness` is `None`; the last if several match) with the rig parameters `rig`, and
/// writes its directory `dir` as the live `vsj identify release` does. Returns the
/// result and notes for the user (a recording read only in part, a free response cut
/// short).
///
/// # Errors
/// No release test in the recording, several and none chosen, a failed fit, a file.
pub fn release_from_recording(
    recording: &McapRecording,
    rig: &RigParams,
    stiffness: Option<f64>,
    opts: &ReleaseOptions,
    dir: &Path,
) -> Result<(ReleaseResult, Vec<String>), LabError> {
    if !(opts.record_s >= 0.2 && opts.record_s <= 30.0) {
        return Err(LabError::BadOptions(format!(
            "--record must be 0.2..30 s (got {})",
            opts.record_s
        )));
    }
    let path = recording.path();
    let samples = read_samples(recording)?;
    let mut notes = Vec::new();
    if let Some(why) = &samples.stopped {
        notes.push(format!(
            "{}: read up to its last complete chunk ({why}): the recorder was stopped before it closed the file",
            path.display()
        ));
    }
    if samples.releases.is_empty() {
        let why = if samples.truths.is_empty() {
            "it has no simulator truth (vsj/sim_truth): only release tests on the simulator are marked in a \
             recording"
        } else {
            "no external torque was released in it"
        };
        return Err(bad(path, format!("no release test found: {why}")));
    }
    let list = || {
        samples
            .releases
            .iter()
            .map(|r| {
                format!(
                    "{} N m/rad at rig time {:.3} s",
                    r.commanded.map_or("?".into(), |k| k.to_string()),
                    r.rig_time_s
                )
            })
            .collect::<Vec<_>>()
            .join(", ")
    };
    let chosen = match stiffness {
        Some(k) => samples
            .releases
            .iter()
            .rev()
            .find(|r| r.commanded.is_none_or(|c| (c - k).abs() <= 1e-9 * k.abs().max(1.0)))
            .ok_or_else(|| bad(path, format!("no release test at {k} N m/rad; it has: {}", list())))?,
        None if samples.releases.len() == 1 => &samples.releases[0],
        None => {
            return Err(bad(
                path,
                format!(
                    "{} release tests in it ({}): choose one with --stiffness",
                    samples.releases.len(),
                    list()
                ),
            ));
        }
    };
    let commanded = stiffness.or(chosen.commanded).ok_or_else(|| {
        bad(
            path,
            "no joint setpoint recorded before the release: give the commanded stiffness with --stiffness",
        )
    })?;
    let (rec, complete) = samples
        .recording_of(chosen, opts.record_s)
        .ok_or_else(|| bad(path, "the sensor samples of the release are not in the recording"))?;
    if !complete {
        notes.push(format!(
            "the recording ends before {} s of free response: fitted what it has",
            opts.record_s
        ));
    }
    let window = ReleaseWindow {
        release_seq: chosen.release_seq,
        commanded,
        record_s: opts.record_s,
    };
    let run = analyse_release(rec, &window, rig.link.inertia_kg_m2, true)?;
    let ctx = ReportContext {
        instance: recording
            .metadata()
            .get("instance")
            .cloned()
            .unwrap_or_else(|| "?".into()),
        rig,
        from: Some(path),
    };
    let title = format!("Release test at {commanded} N m/rad");
    let result = write_release_in(&ctx, &run, dir, &title)?;
    Ok((result, notes))
}
