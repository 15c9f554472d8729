//! The release test (paper sec. V, Fig. 6): hold `theta_j = 0` at a stiffness, deflect
//! the link, release it and fit eq. (19) to the free response: `k_j`, `b_j`, `w_n`, `delta`.

use std::path::Path;
use std::time::{Duration, Instant};

use serde::Serialize;
use vsj_bus::SimTruth;
use vsj_control::{JointTarget, MotorAngles};
use vsj_ident::release::{FreeResponseFit, JointParams, ReleaseDetector, detect_release, fit_free_response};
use vsj_model::RigParams;

use crate::LabError;
use crate::files::{pct, write_json, write_text};
use crate::progress::Progress;
use crate::session::{Hold, Lab, ModelHold, Recording};

/// Options of one release test.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReleaseOptions {
    /// Deflection before the release, rad (non-zero, at most 30 deg).
    pub deflect: f64,
    /// Free response recorded after the release, s (0.2..30).
    pub record_s: f64,
}

impl Default for ReleaseOptions {
    fn default() -> ReleaseOptions {
        ReleaseOptions {
            deflect: 10f64.to_radians(),
            record_s: 2.0,
        }
    }
}

/// Runs one release test at `stiffness` (N m/rad) and writes its directory `dir`:
/// `release.png`, `release.csv`, `report.md`, `result.json`. Progress goes to stderr.
///
/// # Errors
/// Bad options, a rejected setpoint, a joint that does not settle, a failed fit, the bus
/// or a file.
pub fn release(lab: &mut Lab, stiffness: f64, opts: &ReleaseOptions, dir: &Path) -> Result<ReleaseResult, LabError> {
    let mut progress = Progress::new(format!("release {stiffness} N m/rad"));
    let run = run_release(lab, stiffness, opts, &mut progress)?;
    drop(progress);
    write_release(lab, &run, dir, &format!("Release test at {stiffness} N m/rad"))
}

/// Writes a release test's files into `dir` (created if needed) and returns its result.
pub(crate) fn write_release(lab: &Lab, run: &ReleaseRun, dir: &Path, title: &str) -> Result<ReleaseResult, LabError> {
    let ctx = ReportContext {
        instance: lab.instance.to_string(),
        rig: &lab.rig,
        from: None,
    };
    write_release_in(&ctx, run, dir, title)
}

/// Where a release test's data came from, for its report.
pub(crate) struct ReportContext<'a> {
    /// The instance it ran in.
    pub(crate) instance: String,
    /// The rig parameters of the analysis.
    pub(crate) rig: &'a RigParams,
    /// The recording it was re-analysed from (`vsj identify release --from`).
    pub(crate) from: Option<&'a Path>,
}

/// As [`write_release`], for any source of the data.
pub(crate) fn write_release_in(
    ctx: &ReportContext<'_>,
    run: &ReleaseRun,
    dir: &Path,
    title: &str,
) -> Result<ReleaseResult, LabError> {
    std::fs::create_dir_all(dir).map_err(LabError::file(dir))?;
    crate::release_report::write_release_files(run, dir, title)?;
    write_text(
        &dir.join("report.md"),
        &crate::release_report::release_report(run, ctx, dir),
    )?;
    let result = run.result(dir);
    write_json(&dir.join("result.json"), &result)?;
    Ok(result)
}

/// One release test's data and results.
pub(crate) struct ReleaseRun {
    pub(crate) commanded: f64,
    pub(crate) rec: Recording,
    /// Index into `rec.sensors` of the first free-response sample.
    pub(crate) start: usize,
    /// Index one past the last free-response sample.
    pub(crate) end: usize,
    pub(crate) fit: FreeResponseFit,
    pub(crate) params: JointParams,
    pub(crate) truth_k: Option<f64>,
    pub(crate) truth_b: Option<f64>,
    pub(crate) deflection: f64,
    pub(crate) simulator: bool,
}

/// The result of one release test (SI units), as written to `result.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReleaseResult {
    /// `"release"`.
    pub kind: &'static str,
    /// The directory of its files.
    pub out_dir: String,
    /// Whether it ran on the simulator.
    pub simulator: bool,
    /// Commanded stiffness, N m/rad.
    pub commanded_stiffness: f64,
    /// Deflection at the release, rad.
    pub deflection: f64,
    /// Joint inertia (rig file), kg m^2.
    pub j_j: f64,
    /// Identified stiffness, N m/rad.
    pub k_j: f64,
    /// Identified damping, N m s/rad.
    pub b_j: f64,
    /// Standard error of `k_j`, N m/rad.
    pub k_j_std: f64,
    /// Standard error of `b_j`, N m s/rad.
    pub b_j_std: f64,
    /// Natural frequency, rad/s.
    pub omega_n: f64,
    /// Natural frequency, Hz.
    pub natural_hz: f64,
    /// Damping ratio.
    pub delta: f64,
    /// `K = 1/k_j`, rad/(N m).
    pub gain_k: f64,
    /// Equilibrium offset of the fit, rad.
    pub offset: f64,
    /// RMS residual of the fit, rad.
    pub rms_residual: f64,
    /// R^2 of the fit.
    pub r_squared: f64,
    /// Samples fitted.
    pub samples: usize,
    /// Length of the fitted window, s.
    pub window_s: f64,
    /// Simulator truth: stiffness over the window, N m/rad.
    pub true_stiffness: Option<f64>,
    /// Simulator truth: damping over the window, N m s/rad.
    pub true_damping: Option<f64>,
    /// `k_j` against the truth, %.
    pub k_j_error_pct: Option<f64>,
    /// `b_j` against the truth, %.
    pub b_j_error_pct: Option<f64>,
}

impl ReleaseRun {
    pub(crate) fn result(&self, dir: &Path) -> ReleaseResult {
        let p = &self.params;
        let s = &self.rec.sensors;
        ReleaseResult {
            kind: "release",
            out_dir: dir.display().to_string(),
            simulator: self.simulator,
            commanded_stiffness: self.commanded,
            deflection: self.deflection,
            j_j: p.inertia,
            k_j: p.stiffness,
            b_j: p.damping,
            k_j_std: p.std_stiffness,
            b_j_std: p.std_damping,
            omega_n: p.omega_n,
            natural_hz: p.natural_hz(),
            delta: p.delta,
            gain_k: p.gain,
            offset: self.fit.model.offset,
            rms_residual: self.fit.rms_residual,
            r_squared: self.fit.r_squared,
            samples: self.fit.samples,
            window_s: (s[self.end - 1].rig_time_us - s[self.start].rig_time_us) as f64 * 1e-6,
            true_stiffness: self.truth_k,
            true_damping: self.truth_b,
            k_j_error_pct: self.truth_k.map(|t| pct(p.stiffness, t)),
            b_j_error_pct: self.truth_b.map(|t| pct(p.damping, t)),
        }
    }

    /// Seconds since the release for every recorded sample.
    pub(crate) fn times(&self) -> Vec<f64> {
        let t0 = self.rec.sensors[self.start].rig_time_us as f64;
        self.rec
            .sensors
            .iter()
            .map(|s| (s.rig_time_us as f64 - t0) * 1e-6)
            .collect()
    }
}

/// Holds `theta_j = 0` at `k`, deflects the link by `opts.deflect` (external torque on the
/// simulator, by hand on a real rig), releases it and fits the free response.
pub(crate) fn run_release(
    lab: &mut Lab,
    k: f64,
    opts: &ReleaseOptions,
    progress: &mut Progress,
) -> Result<ReleaseRun, LabError> {
    check_options(opts)?;
    settle_at(lab, k, progress)?;
    deflect_release_record(lab, k, opts, progress)
}

/// How long the motors take to move from the inverter's angles to the lab model's.
const MODEL_RAMP: Duration = Duration::from_secs(1);

/// [`run_release`] with the motors held where the *lab's* model puts them for
/// `theta_j = 0` at `k` N m/rad, rather than where the stack's inverter (its own rig
/// file) does: what a stack running on the lab's rig file would hold. `vsj calibrate
/// --verify` measures the calibrated file's Table I this way without restarting the
/// stack. The inverter brings the joint there and settles it first; the lab then ramps
/// the references to its model's angles in [`MODEL_RAMP`], settles again, and hands the
/// references back to the inverter at the end (also on an error).
///
/// # Errors
/// As [`run_release`], or the lab's model cannot hold `k` at 0 deg.
pub(crate) fn run_release_on_lab_model(
    lab: &mut Lab,
    k: f64,
    opts: &ReleaseOptions,
    progress: &mut Progress,
) -> Result<ReleaseRun, LabError> {
    check_options(opts)?;
    settle_at(lab, k, progress)?;
    let target = lab
        .inv
        .invert(&JointTarget {
            theta_j: 0.0,
            stiffness: k,
            tau_e: 0.0,
        })
        .map_err(|source| LabError::Unreachable { theta_j: 0.0, source })?;
    let from = lab.inverter_ref.map_or(
        MotorAngles {
            theta_a: lab.last.theta_a,
            theta_b: lab.last.theta_b,
        },
        |(r, _)| MotorAngles {
            theta_a: r.theta_a_ref,
            theta_b: r.theta_b_ref,
        },
    );
    lab.model_hold = Some(ModelHold::ramp(from, target, MODEL_RAMP));
    let run = (|| {
        while !lab.model_hold.is_some_and(|h| h.arrived()) {
            lab.step()?;
            progress.tick("moving the motors to the calibrated model's angles");
        }
        lab.wait_settled(None, Duration::from_secs(15), progress)?;
        deflect_release_record(lab, k, opts, progress)
    })();
    lab.model_hold = None;
    run
}

fn check_options(opts: &ReleaseOptions) -> Result<(), LabError> {
    if !(opts.record_s >= 0.2 && opts.record_s <= 30.0) {
        return Err(LabError::BadOptions(format!(
            "--record must be 0.2..30 s (got {})",
            opts.record_s
        )));
    }
    if opts.deflect == 0.0 || opts.deflect.is_nan() || opts.deflect.abs() > 30f64.to_radians() {
        return Err(LabError::BadOptions(format!(
            "--deflect must be non-zero and at most 30 deg (got {:.1} deg)",
            opts.deflect.to_degrees()
        )));
    }
    Ok(())
}

/// The setpoint `theta_j = 0` at `k`, through the inverter, settled.
fn settle_at(lab: &mut Lab, k: f64, progress: &mut Progress) -> Result<(), LabError> {
    progress.set(0.0, &format!("setpoint 0 deg, {k} N m/rad"));
    let st = lab.send_setpoint(0.0, k)?;
    lab.hold = Hold::At {
        theta_j: 0.0,
        stiffness: k,
    };
    lab.wait_settled(Some(st.setpoint_id), Duration::from_secs(15), progress)
}

/// Deflects the settled joint, releases it and fits its free response.
fn deflect_release_record(
    lab: &mut Lab,
    k: f64,
    opts: &ReleaseOptions,
    progress: &mut Progress,
) -> Result<ReleaseRun, LabError> {
    let mut rec = Recording::default();
    let release_seq = if lab.sim {
        sim_deflect_and_release(lab, k, opts.deflect, &mut rec, progress)?
    } else {
        hand_release(lab, opts.deflect, &mut rec, progress)?
    };
    // Record the free response: `record_s` from the first sample of the free response
    // (the release sample may arrive after the truth that marks it).
    let mut t_rel: Option<u64> = None;
    loop {
        let b = lab.step()?;
        rec.push(&b, lab.tau_e);
        if t_rel.is_none() {
            t_rel = rec.sensors.iter().find(|s| s.seq >= release_seq).map(|s| s.rig_time_us);
        }
        let t = t_rel.map_or(0.0, |t_rel| (lab.last.rig_time_us.saturating_sub(t_rel)) as f64 * 1e-6);
        progress.set(
            0.55 + 0.45 * t / opts.record_s,
            &format!("recording the free response {t:.1} s"),
        );
        if t >= opts.record_s {
            break;
        }
    }
    // The simulator's truth of every recorded frame (vsj-io and the simulator publish
    // independently: the last truths may come after the last sensor samples), so that
    // the truth over the window is the same as a recording's.
    if lab.sim {
        let last = rec.sensors.last().map_or(0, |s| s.seq);
        for _ in 0..50 {
            if rec.truths.last().is_some_and(|t| t.seq >= last) {
                break;
            }
            let b = lab.step_once(std::time::Duration::from_millis(10))?;
            rec.truths.extend_from_slice(&b.truths);
        }
    }
    let run = analyse_release(
        rec,
        &ReleaseWindow {
            release_seq,
            commanded: k,
            record_s: opts.record_s,
        },
        lab.rig.link.inertia_kg_m2,
        lab.sim,
    )?;
    progress.set(1.0, "done");
    Ok(run)
}

/// Where the free response of a release test is in its samples.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ReleaseWindow {
    /// Sensor seq of the first sample of the free response.
    pub(crate) release_seq: u64,
    /// The commanded stiffness, N m/rad.
    pub(crate) commanded: f64,
    /// Length of the free response fitted, s.
    pub(crate) record_s: f64,
}

/// The analysis of a release test, the same for the live experiment and a recording of
/// it (`vsj identify release --from`): the free response is every sample from the first
/// with seq `release_seq` to `record_s` of rig time after it; eq. (19) is fitted to it
/// and eq. (21) gives `k_j`, `b_j` with the joint inertia `inertia` (kg m^2); the
/// simulator's truth is averaged over the same samples' seqs.
///
/// # Errors
/// No sample of the free response, or a failed fit.
pub(crate) fn analyse_release(
    rec: Recording,
    w: &ReleaseWindow,
    inertia: f64,
    simulator: bool,
) -> Result<ReleaseRun, LabError> {
    let start = rec
        .sensors
        .iter()
        .position(|s| s.seq >= w.release_seq)
        .ok_or(LabError::SamplesStopped)?;
    let t_rel = rec.sensors[start].rig_time_us;
    let end = rec
        .sensors
        .iter()
        .rposition(|s| s.rig_time_us <= t_rel + (w.record_s * 1e6) as u64)
        .map_or(rec.sensors.len(), |i| i + 1);
    if end <= start {
        return Err(LabError::SamplesStopped);
    }
    let t: Vec<f64> = rec.sensors[start..end]
        .iter()
        .map(|s| (s.rig_time_us.saturating_sub(t_rel)) as f64 * 1e-6)
        .collect();
    let theta: Vec<f64> = rec.sensors[start..end].iter().map(|s| s.theta_j).collect();
    let fit = fit_free_response(&t, &theta).map_err(LabError::ident("fitting the free response"))?;
    let params = fit.joint(inertia);
    let (first_seq, last_seq) = (rec.sensors[start].seq, rec.sensors[end - 1].seq);
    let window: Vec<&SimTruth> = rec
        .truths
        .iter()
        .filter(|t| t.seq >= first_seq && t.seq <= last_seq)
        .collect();
    let mean = |f: fn(&SimTruth) -> f64| {
        (!window.is_empty()).then(|| window.iter().map(|t| f(t)).sum::<f64>() / window.len() as f64)
    };
    let (truth_k, truth_b) = (mean(|t| t.stiffness), mean(|t| t.damping));
    Ok(ReleaseRun {
        commanded: w.commanded,
        deflection: rec.sensors[start].theta_j,
        start,
        end,
        rec,
        fit,
        params,
        truth_k,
        truth_b,
        simulator,
    })
}

/// Simulator: ramp an external torque that deflects the link, hold, release. Returns the
/// seq of the first sample of the free response.
fn sim_deflect_and_release(
    lab: &mut Lab,
    k: f64,
    deflect: f64,
    rec: &mut Recording,
    progress: &mut Progress,
) -> Result<u64, LabError> {
    let mut tau = k * deflect;
    let mut from = 0.0;
    for (attempt, ramp_s) in [(0, 0.5), (1, 0.2)] {
        // Raised-cosine ramp of the torque.
        let t0 = lab.rig_time();
        loop {
            let b = lab.step()?;
            let u = ((lab.rig_time() - t0) / ramp_s).clamp(0.0, 1.0);
            let now = from + (tau - from) * 0.5 * (1.0 - (std::f64::consts::PI * u).cos());
            lab.set_torque(now)?;
            rec.push(&b, now);
            progress.set(
                0.2 + 0.2 * u,
                &format!("deflecting: {now:.3} N m, {:.2} deg", lab.last.theta_j.to_degrees()),
            );
            if u >= 1.0 {
                break;
            }
        }
        // Hold until still: 0.02 deg over 0.2 s, at least 0.3 s, at most 3 s.
        let t0 = lab.rig_time();
        let held = loop {
            let b = lab.step()?;
            rec.push(&b, tau);
            let now = lab.rig_time();
            let recent: Vec<f64> = rec
                .sensors
                .iter()
                .rev()
                .take_while(|s| now - s.rig_time_us as f64 * 1e-6 <= 0.2)
                .map(|s| s.theta_j)
                .collect();
            let (lo, hi) = recent
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
            progress.set(
                0.4 + 0.15 * ((now - t0) / 3.0).min(1.0),
                &format!("holding at {:.2} deg", lab.last.theta_j.to_degrees()),
            );
            let still = now - t0 >= 0.3 && (hi - lo) < 0.02f64.to_radians();
            if still || now - t0 >= 3.0 {
                break recent.iter().sum::<f64>() / recent.len().max(1) as f64;
            }
        };
        // One correction for the stiffness's nonlinearity and the commanded-vs-true gap.
        if attempt == 0 && held.abs() > 1e-4 && ((held / deflect) - 1.0).abs() > 0.01 {
            from = tau;
            tau *= deflect / held;
            continue;
        }
        break;
    }
    // The release: the torque goes to zero at once.
    let seq_before = lab.last.seq;
    // Truths of frames after `seq_before` may have arrived already (the simulator
    // publishes a frame's truth before vsj-io its sensor sample); they still have torque.
    let truths_before = rec.truths.len().saturating_sub(64);
    lab.set_torque(0.0)?;
    loop {
        let b = lab.step()?;
        rec.push(&b, 0.0);
        // The simulator applies the new torque at a frame and reports it in that frame's
        // truth; that frame's sensor sample is the first of the free response. Every
        // truth since the command is searched: after a stall of the host one wake-up can
        // bring many, and the first with zero torque is the release (the recording's
        // mark, `vsj identify release --from`).
        if let Some(t) = rec.truths[truths_before..]
            .iter()
            .find(|t| t.seq > seq_before && t.tau_e == 0.0)
        {
            return Ok(t.seq);
        }
        if lab.last.seq > seq_before + 200 {
            // No truth seen: take the next sample after the command.
            return Ok(seq_before + 1);
        }
    }
}

/// Real rig: ask the operator to deflect and release; detect the release.
fn hand_release(lab: &mut Lab, deflect: f64, rec: &mut Recording, progress: &mut Progress) -> Result<u64, LabError> {
    let rest = lab.last.theta_j;
    progress.note(&format!(
        "deflect the link by about {:.0} deg by hand (either way), hold it still for a second, then let go",
        deflect.abs().to_degrees()
    ));
    let det = ReleaseDetector {
        min_deflection: (0.3 * deflect.abs()).max(2f64.to_radians()),
        ..ReleaseDetector::default()
    };
    let t0 = Instant::now();
    let mut since_check = 0;
    loop {
        let b = lab.step()?;
        since_check += b.sensors.len();
        rec.push(&b, 0.0);
        progress.tick(&format!(
            "waiting for the release: {:+.2} deg",
            (lab.last.theta_j - rest).to_degrees()
        ));
        if since_check >= 20 {
            since_check = 0;
            let t: Vec<f64> = rec.sensors.iter().map(|s| s.rig_time_us as f64 * 1e-6).collect();
            let y: Vec<f64> = rec.sensors.iter().map(|s| s.theta_j).collect();
            if let Some(i) = detect_release(&t, &y, rest, &det) {
                progress.note(&format!(
                    "release detected at {:.2} deg",
                    (rec.sensors[i].theta_j - rest).to_degrees()
                ));
                return Ok(rec.sensors[i].seq);
            }
        }
        if t0.elapsed() > Duration::from_secs(120) {
            return Err(LabError::NoRelease);
        }
    }
}

impl ReleaseResult {
    /// One line: the identified parameters, the fit's quality, and on the simulator the
    /// truth with the errors.
    pub fn summary(&self) -> String {
        let mut s = format!(
            "release at {} N m/rad: k_j {:.4} N m/rad, b_j {:.5} N m s/rad, w_n {:.2} rad/s ({:.2} Hz), delta {:.4}, K {:.5} rad/(N m); fit RMS {:.4} deg, R^2 {:.6}",
            self.commanded_stiffness,
            self.k_j,
            self.b_j,
            self.omega_n,
            self.natural_hz,
            self.delta,
            self.gain_k,
            self.rms_residual.to_degrees(),
            self.r_squared
        );
        if let (Some(k), Some(b)) = (self.true_stiffness, self.true_damping) {
            s += &format!(
                "; simulator truth k {k:.4} ({:+.2} %), b {b:.5} ({:+.2} %)",
                pct(self.k_j, k),
                pct(self.b_j, b)
            );
        }
        s
    }
}
