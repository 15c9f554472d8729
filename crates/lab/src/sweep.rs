//! Sweeps (paper Fig. 7 and 8): a logarithmic chirp on motor A's position reference or
//! on the joint angle, its frequency response and a second-order low-pass fit; for the
//! joint, eq. (18) with the identified `k_j`, `b_j` beside it.
//!
//! A sweep publishes the motor references itself; the inverter stands aside meanwhile
//! and resumes from the last one when they stop. A record that a busy or stalled host
//! disturbed (held, torque-limited or unanswered cycles) is measured again, up to
//! [`SWEEP_ATTEMPTS`] times, and the best record is analysed.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde::Serialize;
use vsj_bus::MotorReference;
use vsj_control::{JointTarget, MotorAngles};
use vsj_ident::chirp::{LogChirp, corner_for_acceleration};
use vsj_ident::release::JointParams;
use vsj_ident::sweep::{SweepAnalysis, analyse_sweep, resonance_gain};

use crate::LabError;
use crate::progress::Progress;
use crate::release::{ReleaseOptions, ReleaseResult, run_release, write_release};
use crate::session::{Hold, Lab};
use crate::sweep_run::{SweepData, run_chirp};

/// What a sweep drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SweepTarget {
    /// Motor A's position reference (the motor loop, Fig. 7).
    Motor,
    /// The joint angle setpoint at a fixed stiffness (the joint, Fig. 8).
    Joint,
}

impl SweepTarget {
    /// `motor` or `joint`.
    pub fn name(self) -> &'static str {
        match self {
            SweepTarget::Motor => "motor",
            SweepTarget::Joint => "joint",
        }
    }
}

/// A sweep's options; `None` takes the target's default.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepOptions {
    /// What the chirp drives.
    pub target: SweepTarget,
    /// Start frequency, Hz.
    pub from_hz: f64,
    /// End frequency, Hz [motor 300, joint 30].
    pub to_hz: Option<f64>,
    /// Amplitude below the torque-limit corner, rad [motor 2 rad; joint 10 deg over
    /// eq. (18)'s resonance gain].
    pub amplitude: Option<f64>,
    /// Sweep duration, s (2..600).
    pub seconds: f64,
    /// Joint stiffness during the sweep, N m/rad [joint 13; motor: the one held].
    pub stiffness: Option<f64>,
    /// Share of the torque above the static load that the chirp may use, (0, 1]
    /// [motor 0.15, joint 0.5].
    pub torque_share: Option<f64>,
    /// Joint: take `k_j`, `b_j` for eq. (18) from this release directory's `result.json`
    /// instead of running a release test first.
    pub release_dir: Option<PathBuf>,
    /// The release test's options (joint sweep without `release_dir`).
    pub release: ReleaseOptions,
}

/// Sweeps run at most to get one record that is not disturbed.
pub const SWEEP_ATTEMPTS: usize = 3;
/// Disturbed cycles per 1000 beyond which a record is measured again.
pub const MAX_DISTURBED_PER_1000: usize = 2;
/// The frequency at which a motor sweep reports the measured gain, Hz (the paper's
/// motor-loop bandwidth).
pub const MOTOR_CHECK_HZ: f64 = 90.0;

/// The JSON of a sweep (SI units; frequencies in Hz where the name says so), as written
/// to `result.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SweepResult {
    /// `"sweep"`.
    pub kind: &'static str,
    /// What the chirp drove.
    pub target: SweepTarget,
    /// The directory of its files.
    pub out_dir: String,
    /// Whether it ran on the simulator.
    pub simulator: bool,
    /// Joint stiffness during the sweep, N m/rad.
    pub stiffness: f64,
    /// Swept band start, Hz.
    pub from_hz: f64,
    /// Swept band end, Hz.
    pub to_hz: f64,
    /// Chirp duration, s.
    pub seconds: f64,
    /// Amplitude below the corner, rad.
    pub amplitude: f64,
    /// Above this the amplitude falls as 1/f^2, Hz.
    pub corner_hz: f64,
    /// Torque the chirp's acceleration may use, N m.
    pub torque_budget: f64,
    /// Fitted natural frequency, Hz.
    pub fit_natural_hz: f64,
    /// Fitted damping ratio.
    pub fit_delta: f64,
    /// Fitted static gain.
    pub fit_gain: f64,
    /// Fitted pure delay, s.
    pub fit_delay_s: f64,
    /// The fit's -3 dB cut-off, Hz.
    pub fit_cutoff_hz: f64,
    /// RMS magnitude misfit, dB.
    pub fit_rms_db: f64,
    /// RMS phase misfit, deg.
    pub fit_rms_phase_deg: f64,
    /// Where the measured bands cross -3 dB, Hz.
    pub measured_cutoff_hz: Option<f64>,
    /// Motor sweep: the measured gain at [`MOTOR_CHECK_HZ`], dB.
    pub gain_db_at_90_hz: Option<f64>,
    /// Bands valid (coherent and precise enough).
    pub valid_bands: usize,
    /// Missing samples filled in by interpolation.
    pub filled_samples: usize,
    /// Cycles whose applied motor torque was at the torque limit (the loop saturated).
    pub torque_limit_cycles: usize,
    /// Largest motor torque, N m.
    pub peak_torque: f64,
    /// Cycles whose controller answer was not seen within 0.7 ms.
    pub unanswered_cycles: usize,
    /// Cycles whose controller used an older reference than the one meant for them.
    pub stale_reference_cycles: usize,
    /// Cycles where a reference became visible while the controller was reading.
    pub ambiguous_reference_cycles: usize,
    /// Cycles with vsj-io's hold law or a lost controller.
    pub hold_cycles: usize,
    /// Held, torque-limited or unanswered cycles of the analysed record.
    pub disturbed_cycles: usize,
    /// Cycles in the analysed record.
    pub record_cycles: usize,
    /// Whether the analysed record is still disturbed after the repeats: more than
    /// [`MAX_DISTURBED_PER_1000`] disturbed cycles, any cycle at the torque limit, or some
    /// disturbed cycles and no result.
    /// Its numbers are then not those of the linear loop (the report warns).
    pub disturbed: bool,
    /// Sweeps run to get this one (more than one: the others were disturbed).
    pub attempts: usize,
    /// Joint sweep: the comparison with eq. (18).
    pub eq18: Option<Eq18Result>,
    /// One line for a terminal.
    #[serde(skip)]
    pub summary: String,
}

/// The joint's measured response against eq. (18), in `result.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Eq18Result {
    /// Stiffness used, N m/rad.
    pub k_j: f64,
    /// Damping used, N m s/rad.
    pub b_j: f64,
    /// Inertia used, kg m^2.
    pub j_j: f64,
    /// Eq. (18)'s natural frequency, Hz.
    pub natural_hz: f64,
    /// Eq. (18)'s damping ratio.
    pub delta: f64,
    /// Where `k_j`, `b_j` came from.
    pub source: String,
    /// Compared up to, Hz.
    pub compared_up_to_hz: f64,
    /// Largest deviation, dB.
    pub max_deviation_db: f64,
    /// RMS deviation, dB.
    pub rms_deviation_db: f64,
    /// Bands compared.
    pub bands_compared: usize,
    /// Every band within 1 dB, up to 0.95 of `compared_up_to_hz`.
    pub within_1_db: bool,
}

/// One record and its analysis.
pub(crate) struct Measured {
    pub(crate) data: SweepData,
    pub(crate) analysis: SweepAnalysis,
    /// How many sweeps were run.
    pub(crate) attempts: usize,
    /// Still disturbed after them (see [`SweepResult::disturbed`]).
    pub(crate) disturbed: bool,
}

/// Whether an analysis has what the sweep is for: a motor sweep the gain at
/// [`MOTOR_CHECK_HZ`] (when that is in the band), a joint sweep eq. (18) within 1 dB.
fn has_its_result(target: SweepTarget, chirp: &LogChirp, a: &SweepAnalysis) -> bool {
    match target {
        SweepTarget::Motor => {
            !(chirp.f0_hz..=chirp.f1_hz).contains(&MOTOR_CHECK_HZ) || a.magnitude_db_at(MOTOR_CHECK_HZ).is_some()
        }
        SweepTarget::Joint => a.eq18.as_ref().is_none_or(|e| e.within_1_db),
    }
}

/// Runs a sweep and writes `dir`: `sweep_time.png`, `sweep_spectra.png`,
/// `sweep_bode.png`, `sweep.csv`, `frequency_response.csv`, `timing.csv`, `report.md`,
/// `result.json` (and `release/` for a joint sweep's release test, whose result goes to
/// `on_release`). Progress goes to stderr.
///
/// # Errors
/// Bad options, a rejected setpoint, no inverter, a failed analysis, the bus or a file.
pub fn sweep(
    lab: &mut Lab,
    a: &SweepOptions,
    dir: &Path,
    mut on_release: impl FnMut(&ReleaseResult),
) -> Result<SweepResult, LabError> {
    let to = a.to_hz.unwrap_or(match a.target {
        SweepTarget::Motor => 300.0,
        SweepTarget::Joint => 30.0,
    });
    let share = a.torque_share.unwrap_or(match a.target {
        SweepTarget::Motor => 0.15,
        SweepTarget::Joint => 0.5,
    });
    if !(a.from_hz > 0.0 && to > a.from_hz && to < 450.0) {
        return Err(LabError::BadOptions(format!(
            "the band must satisfy 0 < --from < --to < 450 Hz (got {}..{to})",
            a.from_hz
        )));
    }
    if !(a.seconds >= 2.0 && a.seconds <= 600.0) {
        return Err(LabError::BadOptions(format!(
            "--seconds must be 2..600 (got {})",
            a.seconds
        )));
    }
    if !(a.amplitude.is_none_or(|x| x > 0.0) && share > 0.0 && share <= 1.0) {
        return Err(LabError::BadOptions(
            "--amplitude must be positive and --torque-share in (0, 1]".into(),
        ));
    }
    if a.stiffness.is_some_and(|k| !(k.is_finite() && k > 0.0)) {
        return Err(LabError::BadOptions("--stiffness must be positive".into()));
    }
    let kind = a.target.name();
    // Joint: the parameters of eq. (18) first (a release test at the same stiffness).
    let stiffness = match (a.target, a.stiffness) {
        (_, Some(k)) => k,
        (SweepTarget::Joint, None) => 13.0,
        (SweepTarget::Motor, None) => lab.held_stiffness(),
    };
    let model = match (a.target, &a.release_dir) {
        (SweepTarget::Motor, _) => None,
        (SweepTarget::Joint, Some(d)) => Some(load_release_params(d)?),
        (SweepTarget::Joint, None) => {
            let mut progress = Progress::new(format!("release {stiffness} N m/rad (for eq. 18)"));
            let run = run_release(lab, stiffness, &a.release, &mut progress)?;
            drop(progress);
            let sub = dir.join("release");
            let result = write_release(lab, &run, &sub, &format!("Release test at {stiffness} N m/rad"))?;
            on_release(&result);
            Some((run.params, "release test in release/".to_string()))
        }
    };
    // The joint's resonance multiplies the setpoint's amplitude by up to
    // 1/(2 delta sqrt(1 - delta^2)): by default the response stays within 10 deg.
    let peak_gain = model.as_ref().map_or(1.0, |(p, _)| resonance_gain(p.delta));
    let amplitude = a.amplitude.unwrap_or(match a.target {
        SweepTarget::Motor => 2.0,
        SweepTarget::Joint => 10f64.to_radians() / peak_gain,
    });
    let mut progress = Progress::new(format!("sweep {kind}"));
    if a.target == SweepTarget::Joint && amplitude * peak_gain > 20f64.to_radians() {
        progress.note(&format!(
            "warning: at the resonance the joint will swing about {:.0} deg ({:.1} x {:.1} deg)",
            (amplitude * peak_gain).to_degrees(),
            peak_gain,
            amplitude.to_degrees()
        ));
    }
    // Hold the configuration the sweep runs about.
    let hold_theta = match a.target {
        SweepTarget::Joint => 0.0,
        SweepTarget::Motor => lab.statuses.back().map_or(lab.last.theta_j, |s| s.active_theta_j),
    };
    if a.target == SweepTarget::Joint || a.stiffness.is_some() {
        let st = lab.send_setpoint(hold_theta, stiffness)?;
        lab.hold = Hold::At {
            theta_j: hold_theta,
            stiffness,
        };
        lab.wait_settled(Some(st.setpoint_id), Duration::from_secs(15), &mut progress)?;
    } else {
        lab.hold = Hold::At {
            theta_j: hold_theta,
            stiffness,
        };
        lab.wait_settled(None, Duration::from_secs(15), &mut progress)?;
    }
    let Some((base_ref, _)) = lab.inverter_ref else {
        return Err(LabError::NoReferences);
    };
    let base = MotorAngles {
        theta_a: base_ref.theta_a_ref,
        theta_b: base_ref.theta_b_ref,
    };
    // The torque budget: what is left above the static load torque, shared.
    let m = &lab.rig.motor;
    let strings = lab.inv.joint.strings;
    let load_at = |angles: MotorAngles, theta_j: f64| {
        let (pa, pb) = lab.inv.joint.lengths(theta_j);
        strings
            .torque(angles.theta_a, pa)
            .abs()
            .max(strings.torque(angles.theta_b, pb).abs())
    };
    let invert = |theta_j: f64| {
        lab.inv
            .invert(&JointTarget {
                theta_j,
                stiffness,
                tau_e: 0.0,
            })
            .map_err(|source| LabError::Unreachable { theta_j, source })
    };
    let (static_load, accel_limit) = match a.target {
        SweepTarget::Motor => {
            let load = load_at(
                MotorAngles {
                    theta_a: base.theta_a + amplitude,
                    theta_b: base.theta_b,
                },
                lab.last.theta_j,
            )
            .max(load_at(base, lab.last.theta_j));
            let budget = share * (m.torque_max_nm - load);
            (load, budget / m.inertia_kg_m2)
        }
        SweepTarget::Joint => {
            // Motor angles per joint angle, and the load, over the swing.
            let mut ratio: f64 = 0.0;
            let mut load: f64 = 0.0;
            for x in [-1.0, -0.5, 0.0, 0.5, 1.0] {
                let th = x * amplitude;
                let h = 1e-4;
                let (p, mid, q) = (invert(th - h)?, invert(th)?, invert(th + h)?);
                ratio = ratio
                    .max(((q.theta_a - p.theta_a) / (2.0 * h)).abs())
                    .max(((q.theta_b - p.theta_b) / (2.0 * h)).abs());
                load = load.max(load_at(mid, th));
            }
            let budget = share * (m.torque_max_nm - load);
            (load, budget / m.inertia_kg_m2 / ratio)
        }
    };
    if accel_limit.is_nan() || accel_limit <= 0.0 {
        return Err(LabError::NoTorqueBudget {
            load: static_load,
            limit: m.torque_max_nm,
        });
    }
    let torque_budget = share * (m.torque_max_nm - static_load);
    let corner = corner_for_acceleration(amplitude, accel_limit);
    let chirp = LogChirp {
        f0_hz: a.from_hz,
        f1_hz: to,
        duration_s: a.seconds,
        amplitude,
        corner_hz: Some(corner),
        fade_in_s: (0.5f64).min(0.1 * a.seconds),
        fade_out_s: (0.25f64).min(0.1 * a.seconds),
    };
    progress.note(&format!(
        "{kind} sweep {}..{to} Hz over {} s, amplitude {amplitude:.4} rad, falling as 1/f^2 above {corner:.2} Hz (torque budget {torque_budget:.3} N m over a static load of {static_load:.3} N m)",
        a.from_hz, a.seconds
    ));
    // Interrupted mid-sweep: hold the joint where it is.
    let after = lab.hold;
    lab.hold = Hold::Here { stiffness };
    let measured = measure(
        lab,
        a.target,
        &chirp,
        base,
        stiffness,
        dir,
        model.as_ref().map(|(p, _)| p),
        &mut progress,
    )?;
    let amplitude_note = if a.target == SweepTarget::Joint && a.amplitude.is_none() {
        format!(
            " The amplitude is 10 deg divided by eq. (18)'s resonance gain {peak_gain:.2}, so the joint's \
             response stays within about 10 deg (and the strings taut)."
        )
    } else {
        String::new()
    };
    lab.hold = after;
    drop(progress);
    // Hand the joint back: the inverter resumes from the last reference (the base), then
    // the hold setpoint.
    let t_hand = Instant::now();
    while t_hand.elapsed() < Duration::from_millis(MotorReference::EXPERIMENT_HANDBACK_CYCLES * 3 / 2) {
        lab.step()?;
    }
    if let Hold::At { theta_j, stiffness } = lab.hold {
        lab.send_setpoint(theta_j, stiffness)?;
    }
    crate::sweep_report::write_sweep(
        lab,
        &crate::sweep_report::SweepPlan {
            target: a.target,
            chirp,
            stiffness,
            torque_budget,
            amplitude_note,
            model_source: model.map(|(_, source)| source),
        },
        &measured,
        dir,
    )
}

/// Runs the chirp until a record is not disturbed, at most [`SWEEP_ATTEMPTS`] times, and
/// analyses each; returns the best: one with the sweep's result, then the least disturbed.
#[allow(clippy::too_many_arguments)]
fn measure(
    lab: &mut Lab,
    target: SweepTarget,
    chirp: &LogChirp,
    base: MotorAngles,
    stiffness: f64,
    dir: &Path,
    joint: Option<&JointParams>,
    progress: &mut Progress,
) -> Result<Measured, LabError> {
    let dt = crate::sweep_run::SAMPLE_PERIOD_S;
    let mut best: Option<Measured> = None;
    for attempt in 1..=SWEEP_ATTEMPTS {
        let data = run_chirp(lab, target, chirp, base, stiffness, &dir.join("timing.csv"), progress)?;
        let analysis = analyse_sweep(&data.u, &data.y, dt, (chirp.f0_hz, chirp.f1_hz), joint)
            .map_err(LabError::ident("analysing the sweep"))?;
        let rank = |m: &Measured| {
            (
                has_its_result(target, chirp, &m.analysis),
                std::cmp::Reverse(m.data.disturbed_cycles() * 1_000_000 / m.data.t.len().max(1)),
            )
        };
        let this = Measured {
            data,
            analysis,
            attempts: attempt,
            disturbed: false,
        };
        if best.as_ref().is_none_or(|b| rank(&this) > rank(b)) {
            best = Some(this);
        }
        let Some(b) = best.as_mut() else { break };
        b.attempts = attempt;
        let (disturbed, n) = (b.data.disturbed_cycles(), b.data.t.len());
        let complete = has_its_result(target, chirp, &b.analysis);
        let too_disturbed = disturbed * 1000 > n * MAX_DISTURBED_PER_1000;
        // A cycle at the torque limit makes the loop non-linear: such a record does not
        // give the linear loop's response either.
        let saturated = b.data.torque_limit_cycles() > 0;
        b.disturbed = too_disturbed || saturated || (!complete && disturbed > 0);
        if attempt == SWEEP_ATTEMPTS || !b.disturbed {
            break;
        }
        progress.note(&format!(
            "{disturbed} of {n} cycles of that sweep were disturbed (held, at the torque limit or unanswered){}: \
             measuring again",
            if complete { "" } else { " and it lacks its result" }
        ));
    }
    best.ok_or(LabError::SamplesStopped)
}

/// `k_j`, `b_j`, `J_j` from a release directory's `result.json`, and where they came from.
fn load_release_params(dir: &Path) -> Result<(JointParams, String), LabError> {
    let path = dir.join("result.json");
    let text = std::fs::read_to_string(&path).map_err(LabError::file(&path))?;
    let bad = |message: String| LabError::BadFile {
        path: path.display().to_string(),
        message,
    };
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
    let get = |k: &str| {
        v[k].as_f64()
            .filter(|x| x.is_finite() && *x > 0.0)
            .ok_or_else(|| bad(format!("no positive number `{k}`")))
    };
    let p = JointParams::from_physical(get("j_j")?, get("k_j")?, get("b_j")?);
    Ok((p, format!("release test in {}", dir.display())))
}
