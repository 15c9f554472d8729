//! `vsj identify`: the paper's identification experiments (sec. V) on a running stack.
//!
//! - `release`: hold `theta_j = 0` at a stiffness, deflect the link, release it, fit
//!   eq. (19) to the free response (Fig. 6). On the simulator the deflection is an
//!   external torque on the bus; on a real rig the operator deflects and releases by hand.
//! - `table`: release tests at several stiffnesses (Table I).
//! - `sweep motor|joint`: a logarithmic chirp on motor A's position reference or on the
//!   joint angle, the spectra, the frequency response and a second-order low-pass fit
//!   (Fig. 7, Fig. 8); for the joint, eq. (18) with the identified `k_j`, `b_j` beside it.
//!
//! A sweep publishes the motor references itself (`setpoint_id` =
//! [`MotorReference::EXPERIMENT_SETPOINT_ID`]): the inverter must stand aside while such references
//! arrive (see `docs/identification.md`). Every command writes a directory with
//! `report.md`, the figures, the raw data as CSV and `result.json`.

use std::collections::VecDeque;
use std::io::{IsTerminal as _, Write as _};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context as _, bail};
use clap::{Args, Subcommand, ValueEnum};
use serde::Serialize;
use vsj_bench::Interrupted;
use vsj_bus::client::SetpointClient;
use vsj_bus::{
    Bus, CycleWaiter, ExternalTorque, Instance, MotorReference, Publisher, SensorSample, SetpointReason,
    SetpointStatus, SimTruth, Subscriber, TorqueCommand, WaitMode, WaitOutcome, WaitPolicy, WaitSource, Waited, Waiter,
    monotonic_ns,
};
use vsj_control::{ExactInverter, JointTarget, MotorAngles};
use vsj_ident::chirp::{LogChirp, corner_for_acceleration};
use vsj_ident::csv::{Column, write_csv};
use vsj_ident::freq::{FrOptions, FrequencyResponse, frequency_response, spectrum};
use vsj_ident::lowpass::{LowpassFit, LowpassOptions, SecondOrder, fit_lowpass, measured_cutoff_hz};
use vsj_ident::plot::{Figure, SweepLabels, SweepPlotData, release_panel, render, sweep_figures};
use vsj_ident::release::{FreeResponseFit, JointParams, ReleaseDetector, detect_release, fit_free_response};
use vsj_model::RigParams;

use crate::args::{Output, parse_angle, parse_finite};

/// The bus node name.
const NODE: &str = "vsj-identify";

/// Identification experiments (paper sec. V) on the running stack.
#[derive(Debug, Subcommand)]
pub enum IdentifyCommand {
    /// Release test (Fig. 6): hold theta_j = 0 at a stiffness, deflect the link, release
    /// it and fit eq. (19) to the free response: k_j, b_j, w_n, delta.
    Release(ReleaseArgs),
    /// Table I: release tests at several stiffnesses in a row.
    Table(TableArgs),
    /// Frequency response from a chirp: of motor A's position loop (Fig. 7) or of the
    /// joint (Fig. 8), with a second-order low-pass fit and its cut-off.
    Sweep(SweepArgs),
}

/// Options of one release test.
#[derive(Debug, Clone, Args)]
pub struct ReleaseOptions {
    /// Deflection before the release, rad (or `deg`).
    #[arg(long, default_value = "10deg", value_parser = parse_angle, allow_hyphen_values = true)]
    pub deflect: f64,
    /// Free response recorded after the release, s.
    #[arg(long, default_value_t = 2.0, value_parser = parse_finite)]
    pub record: f64,
}

/// `vsj identify release`.
#[derive(Debug, Args)]
pub struct ReleaseArgs {
    /// Commanded joint stiffness, N m/rad.
    #[arg(long, value_parser = parse_finite)]
    pub stiffness: f64,
    #[command(flatten)]
    pub release: ReleaseOptions,
    /// Output directory [default: ident-release-<UTC timestamp>].
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// `vsj identify table`.
#[derive(Debug, Args)]
pub struct TableArgs {
    /// Commanded joint stiffnesses, N m/rad, comma-separated (one experiment each).
    #[arg(long, value_delimiter = ',', default_value = "13,10,7,5", value_parser = parse_finite)]
    pub stiffness: Vec<f64>,
    #[command(flatten)]
    pub release: ReleaseOptions,
    /// Output directory [default: ident-table-<UTC timestamp>].
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// What a sweep drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SweepTarget {
    /// Motor A's position reference (the motor loop, Fig. 7).
    Motor,
    /// The joint angle setpoint at a fixed stiffness (the joint, Fig. 8).
    Joint,
}

/// `vsj identify sweep`.
#[derive(Debug, Args)]
pub struct SweepArgs {
    /// What the chirp drives.
    #[arg(value_enum)]
    pub target: SweepTarget,
    /// Start frequency, Hz.
    #[arg(long, default_value_t = 0.1, value_parser = parse_finite)]
    pub from: f64,
    /// End frequency, Hz [default: motor 300 (the loop's -3 dB crossing must lie inside
    /// the band), joint 30 (above twice the natural frequency)].
    #[arg(long, value_parser = parse_finite)]
    pub to: Option<f64>,
    /// Amplitude below the torque-limit corner, rad (or `deg`) [default: motor 2 rad;
    /// joint 10deg divided by the resonance gain of eq. (18), so the joint's response
    /// stays within 10 deg]. Above the corner the amplitude falls as 1/f^2 so the motor
    /// torque stays within the limit.
    #[arg(long, value_parser = parse_angle)]
    pub amplitude: Option<f64>,
    /// Sweep duration, s.
    #[arg(long, default_value_t = 30.0, value_parser = parse_finite)]
    pub seconds: f64,
    /// Joint stiffness during the sweep, N m/rad [default: joint 13; motor: the stiffness
    /// being held].
    #[arg(long, value_parser = parse_finite)]
    pub stiffness: Option<f64>,
    /// Share of the motor torque left above the static load torque that the chirp's
    /// acceleration may use (sets the corner of the amplitude envelope) [default: motor
    /// 0.15 (the loop's resonance near 150 Hz amplifies the motion about 4 times), joint
    /// 0.5].
    #[arg(long, value_parser = parse_finite)]
    pub torque_share: Option<f64>,
    /// Joint sweep: take k_j, b_j for eq. (18) from this release directory (its
    /// result.json) instead of running a release test first.
    #[arg(long)]
    pub release_dir: Option<PathBuf>,
    #[command(flatten)]
    pub release: ReleaseOptions,
    /// Output directory [default: ident-sweep-<target>-<UTC timestamp>].
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Run an identification command.
pub fn identify(rig: &Path, instance: &Instance, cmd: &IdentifyCommand, out: Output) -> anyhow::Result<()> {
    let params = RigParams::load(rig).with_context(|| format!("rig file {}", rig.display()))?;
    // An experiment takes part in the loop (it publishes each cycle's reference): keep
    // it off the loop's core, where vsj-io and the controller poll at real-time priority
    // (the launch file's "rest" CPUs).
    if let Ok(allowed) = vsj_rt::allowed_cpus() {
        let rest = vsj_launch::Cpus::Group(vsj_launch::CpuGroup::Rest).resolve(&allowed);
        if rest.len() < allowed.len()
            && let Err(e) = vsj_rt::pin_current_thread(&rest)
        {
            tracing::debug!("cannot keep the experiment off the loop's core: {e}");
        }
    }
    let mut lab = Lab::open(instance, params)?;
    let result = match cmd {
        IdentifyCommand::Release(a) => release_cmd(&mut lab, a, out),
        IdentifyCommand::Table(a) => table_cmd(&mut lab, a, out),
        IdentifyCommand::Sweep(a) => sweep_cmd(&mut lab, a, out),
    };
    match result {
        Ok(()) => Ok(()),
        Err(e) => {
            let safe = lab.make_safe();
            if e.is::<Interrupted>() {
                bail!("interrupted: {safe}");
            }
            Err(e.context(format!("experiment stopped ({safe})")))
        }
    }
}

// ---------------------------------------------------------------------------------------
// The bus side: samples in, setpoints, external torque and references out, safety.

/// What to restore when an experiment stops early.
#[derive(Debug, Clone, Copy)]
enum Hold {
    /// Nothing commanded yet.
    Nothing,
    /// This setpoint.
    At { theta_j: f64, stiffness: f64 },
    /// The joint where it is, at this stiffness.
    Here { stiffness: f64 },
}

/// New samples from one wake-up.
#[derive(Debug, Default)]
struct Batch {
    sensors: Vec<SensorSample>,
    truths: Vec<SimTruth>,
}

/// Everything recorded during an experiment.
#[derive(Debug, Default)]
struct Recording {
    sensors: Vec<SensorSample>,
    truths: Vec<SimTruth>,
    /// The external torque commanded when each sensor sample arrived, N m.
    tau_cmd: Vec<f64>,
}

impl Recording {
    fn push(&mut self, b: &Batch, tau: f64) {
        self.sensors.extend_from_slice(&b.sensors);
        self.tau_cmd.extend(std::iter::repeat_n(tau, b.sensors.len()));
        self.truths.extend_from_slice(&b.truths);
    }
}

/// The controller's command for one cycle (or a later one), as a [`WaitSource`]; every
/// command of that controller seen meanwhile goes into `log` as (seq, sent_ns).
struct Answer<'a> {
    commands: &'a Subscriber<TorqueCommand>,
    waiter: &'a mut Waiter,
    controller_id: u64,
    seq: u64,
    log: &'a mut Vec<(u64, u64)>,
}

impl WaitSource for Answer<'_> {
    type Item = ();
    type Error = anyhow::Error;

    fn take(&mut self) -> anyhow::Result<Option<()>> {
        let mut seen = false;
        let (id, seq, log) = (self.controller_id, self.seq, &mut *self.log);
        self.commands.drain(|c| {
            if c.controller_id == id {
                log.push((c.seq, c.sent_ns));
                if c.seq >= seq {
                    seen = true;
                }
            }
        })?;
        Ok(seen.then_some(()))
    }

    fn fds(&mut self) -> &mut [libc::pollfd] {
        self.waiter.fds_mut()
    }

    fn clear(&mut self) -> anyhow::Result<()> {
        Ok(self.waiter.clear()?)
    }
}

struct Lab {
    /// The node: kept alive for the ports.
    _bus: Bus,
    instance: Instance,
    sensors: Subscriber<SensorSample>,
    truth: Subscriber<SimTruth>,
    status: Subscriber<SetpointStatus>,
    refs: Subscriber<MotorReference>,
    commands: Subscriber<TorqueCommand>,
    /// Wakes on torque commands.
    cmd_waiter: Waiter,
    /// Polls for the controller's answer to a cycle.
    cmd_wait: CycleWaiter,
    setpoints: SetpointClient,
    torque_pub: Publisher<ExternalTorque>,
    reference_pub: Publisher<MotorReference>,
    waiter: Waiter,
    rig: RigParams,
    inv: ExactInverter,
    /// Whether a simulator publishes its truth (external torque available).
    sim: bool,
    last: SensorSample,
    last_rx: Instant,
    /// The newest reference someone else (the inverter) published, and the sensor seq
    /// when it arrived.
    inverter_ref: Option<(MotorReference, u64)>,
    /// Recent setpoint statuses.
    statuses: VecDeque<SetpointStatus>,
    // Safety state.
    tau_e: f64,
    driving: bool,
    hold: Hold,
}

impl Lab {
    fn open(instance: &Instance, rig: RigParams) -> anyhow::Result<Lab> {
        let bus = Bus::open(instance, NODE).context("cannot open the bus")?;
        let sensors = bus.subscriber::<SensorSample>()?;
        let truth = bus.subscriber::<SimTruth>()?;
        let status = bus.subscriber::<SetpointStatus>()?;
        let refs = bus.subscriber::<MotorReference>()?;
        let commands = bus.subscriber::<TorqueCommand>()?;
        let cmd_waiter = commands.waiter()?;
        let setpoints = SetpointClient::new(&bus)?;
        let torque_pub = bus.publisher::<ExternalTorque>()?;
        let reference_pub = bus.publisher::<MotorReference>()?;
        let mut waiter = Waiter::new()?;
        waiter.watch(&sensors)?;
        let inv = ExactInverter::new(&rig);
        let mut lab = Lab {
            _bus: bus,
            instance: instance.clone(),
            sensors,
            truth,
            status,
            refs,
            commands,
            cmd_waiter,
            cmd_wait: CycleWaiter::new(WaitPolicy::new(WaitMode::Hybrid), Duration::from_millis(1)),
            setpoints,
            torque_pub,
            reference_pub,
            waiter,
            rig,
            inv,
            sim: false,
            last: SensorSample::default(),
            last_rx: Instant::now(),
            inverter_ref: None,
            statuses: VecDeque::new(),
            tau_e: 0.0,
            driving: false,
            hold: Hold::Nothing,
        };
        // Sensor samples must flow; a simulator shows itself by its truth.
        let t0 = Instant::now();
        let mut truths = 0;
        while t0.elapsed() < Duration::from_secs(3) {
            match lab.step_once(Duration::from_millis(100)) {
                Ok(b) => truths += b.truths.len(),
                Err(e) if e.is::<Interrupted>() => return Err(e),
                Err(_) => {}
            }
            if lab.last.seq != 0 && t0.elapsed() > Duration::from_millis(300) {
                break;
            }
        }
        if lab.last.seq == 0 {
            bail!("no sensor samples in instance `{instance}` (is the stack up? `vsj up`)");
        }
        lab.sim = truths > 0;
        if lab.sim {
            // Clear any external torque a previous run may have left.
            lab.set_torque(0.0)?;
        }
        Ok(lab)
    }

    /// One wait for sensor samples (at most `timeout`), then everything new.
    fn step_once(&mut self, timeout: Duration) -> anyhow::Result<Batch> {
        if self.waiter.wait(timeout)? == WaitOutcome::Interrupted || vsj_bus::shutdown_requested() {
            return Err(Interrupted.into());
        }
        let mut b = Batch::default();
        self.sensors.drain(|s| b.sensors.push(s))?;
        self.truth.drain(|t| b.truths.push(t))?;
        let statuses = &mut self.statuses;
        self.status.drain(|s| {
            statuses.push_back(s);
            if statuses.len() > 64 {
                statuses.pop_front();
            }
        })?;
        let mut other = None;
        self.refs.drain(|r| {
            if r.setpoint_id != MotorReference::EXPERIMENT_SETPOINT_ID {
                other = Some(r);
            }
        })?;
        if let Some(s) = b.sensors.last() {
            self.last = *s;
            self.last_rx = Instant::now();
        }
        if let Some(r) = other {
            self.inverter_ref = Some((r, self.last.seq));
        }
        Ok(b)
    }

    /// Waits for the next sensor samples; fails if none come for 2 s.
    fn step(&mut self) -> anyhow::Result<Batch> {
        loop {
            let b = self.step_once(Duration::from_millis(100))?;
            if !b.sensors.is_empty() {
                return Ok(b);
            }
            if self.last_rx.elapsed() > Duration::from_secs(2) {
                bail!("sensor samples stopped arriving (is the stack still up?)");
            }
        }
    }

    fn rig_time(&self) -> f64 {
        self.last.rig_time_us as f64 * 1e-6
    }

    fn set_torque(&mut self, tau_e: f64) -> anyhow::Result<()> {
        self.torque_pub.publish(ExternalTorque {
            stamp_ns: monotonic_ns(),
            tau_e,
        })?;
        self.tau_e = tau_e;
        Ok(())
    }

    /// Sends a setpoint and waits for the inverter's verdict; fails if it is rejected.
    fn send_setpoint(&mut self, theta_j: f64, stiffness: f64) -> anyhow::Result<SetpointStatus> {
        let s = self.setpoints.send(theta_j, stiffness, 0.0, Duration::from_secs(3))?;
        // The experiment's own view of the statuses (and the samples meanwhile).
        self.step()?;
        if !s.is_accepted() {
            bail!(
                "setpoint {:.2} deg, {stiffness} N m/rad rejected ({}); feasible there: {:.3}..{:.3} N m/rad",
                theta_j.to_degrees(),
                SetpointReason::name_of(s.reason),
                s.feasible_min,
                s.feasible_max
            );
        }
        Ok(s)
    }

    /// Waits until the inverter's reference for setpoint `id` has stopped moving for
    /// 0.2 s and the joint angle has stayed within 0.05 deg for 0.3 s.
    fn wait_settled(&mut self, id: Option<u64>, timeout: Duration, progress: &mut Progress) -> anyhow::Result<()> {
        let t0 = Instant::now();
        let mut window: VecDeque<(u64, f64)> = VecDeque::new();
        let mut still_since: Option<u64> = None;
        loop {
            let b = self.step()?;
            for s in &b.sensors {
                window.push_back((s.rig_time_us, s.theta_j));
            }
            let now = self.last.rig_time_us;
            while window.front().is_some_and(|&(t, _)| now - t > 300_000) {
                window.pop_front();
            }
            let ref_ok = match self.inverter_ref {
                Some((r, _)) => {
                    let ours = id.is_none_or(|id| r.setpoint_id == id);
                    let still = r.omega_a_ref == 0.0 && r.omega_b_ref == 0.0;
                    if ours && still {
                        let since = *still_since.get_or_insert(now);
                        now - since >= 200_000
                    } else {
                        still_since = None;
                        false
                    }
                }
                None => true,
            };
            let full = window.front().is_some_and(|&(t, _)| now - t >= 290_000);
            let (lo, hi) = window
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &(_, v)| {
                    (a.min(v), b.max(v))
                });
            if ref_ok && full && (hi - lo) < 0.05f64.to_radians() {
                return Ok(());
            }
            progress.tick(&format!("settling ({:.2} deg)", self.last.theta_j.to_degrees()));
            if t0.elapsed() > timeout {
                bail!(
                    "the joint did not settle within {:.0} s (moving over {:.3} deg)",
                    timeout.as_secs_f64(),
                    (hi - lo).to_degrees()
                );
            }
        }
    }

    /// The latest stiffness the inverter holds, from its status (re-offered a few times a
    /// second), else the model's at the measured angles.
    fn held_stiffness(&self) -> f64 {
        match self.statuses.back() {
            Some(s) if s.active_stiffness > 0.0 => s.active_stiffness,
            _ => self
                .inv
                .joint
                .stiffness(self.last.theta_a, self.last.theta_b, self.last.theta_j),
        }
    }

    /// Waits (at most `timeout`) until the active controller `controller_id` has answered
    /// sensor cycle `seq`: from then on it has read its reference for that cycle, and a
    /// reference published now is the one it uses in the next cycle. Returns whether the
    /// answer was seen.
    /// The active controller's commands seen are appended to `log` as `(seq, sent_ns)`.
    fn wait_command(
        &mut self,
        seq: u64,
        controller_id: u64,
        timeout: Duration,
        log: &mut Vec<(u64, u64)>,
    ) -> anyhow::Result<bool> {
        // Polled: the controller answers within microseconds of the sample, and a
        // wake-up per cycle would cost more than that on a slow host.
        let deadline = monotonic_ns().saturating_add(u64::try_from(timeout.as_nanos()).unwrap_or(u64::MAX));
        let mut source = Answer {
            commands: &self.commands,
            waiter: &mut self.cmd_waiter,
            controller_id,
            seq,
            log,
        };
        match self.cmd_wait.wait_until(&mut source, deadline)? {
            Waited::Item((), _) => Ok(true),
            Waited::Timeout => Ok(false),
            Waited::Interrupted => Err(Interrupted.into()),
        }
    }

    /// Publishes an experiment reference for the motors.
    fn publish_reference(&mut self, angles: MotorAngles, omega: (f64, f64)) -> anyhow::Result<()> {
        let (pa, pb) = self.inv.joint.lengths(self.last.theta_j);
        let strings = &self.inv.joint.strings;
        let r = MotorReference {
            seq: self.last.seq,
            stamp_ns: monotonic_ns(),
            setpoint_id: MotorReference::EXPERIMENT_SETPOINT_ID,
            theta_a_ref: angles.theta_a,
            theta_b_ref: angles.theta_b,
            omega_a_ref: omega.0,
            omega_b_ref: omega.1,
            tau_ff_a: strings.torque(angles.theta_a, pa),
            tau_ff_b: strings.torque(angles.theta_b, pb),
        };
        self.reference_pub.publish_and_notify(r)?;
        self.driving = true;
        Ok(())
    }

    /// Leaves the rig safe after an interruption or an error: no external torque, motor
    /// references handed back to the inverter, and a setpoint that holds the joint.
    /// Returns what it did. Uses no bus waits (they end at once after Ctrl-C).
    fn make_safe(&mut self) -> String {
        let mut done = Vec::new();
        if self.sim || self.tau_e != 0.0 {
            match self.set_torque(0.0) {
                Ok(()) => done.push("external torque removed".to_string()),
                Err(e) => done.push(format!("removing the external torque failed: {e}")),
            }
        }
        if self.driving {
            // Hold the motors where they are, then let the inverter take over.
            let here = MotorAngles {
                theta_a: self.last.theta_a,
                theta_b: self.last.theta_b,
            };
            for _ in 0..5 {
                let _ = self.publish_reference(here, (0.0, 0.0));
                std::thread::sleep(Duration::from_millis(1));
            }
            self.driving = false;
            std::thread::sleep(Duration::from_millis(
                MotorReference::EXPERIMENT_HANDBACK_CYCLES * 3 / 2,
            ));
            done.push("motor references handed back to the inverter".into());
        }
        let _ = self.sensors.drain(|s| self.last = s);
        let limit = self.inv.limits.theta_j_max;
        let target = match self.hold {
            Hold::Nothing => None,
            Hold::At { theta_j, stiffness } => Some((theta_j, stiffness)),
            Hold::Here { stiffness } => Some((self.last.theta_j.clamp(-limit, limit), stiffness)),
        };
        if let Some((theta_j, stiffness)) = target {
            // Also after Ctrl-C: this is how the joint is left safe.
            self.setpoints.set_stop_on_shutdown(false);
            let answer = self
                .setpoints
                .send(theta_j, stiffness, 0.0, Duration::from_secs(1))
                .ok();
            done.push(match answer {
                Some(s) if s.is_accepted() => {
                    format!("joint held at {:.2} deg, {stiffness} N m/rad", theta_j.to_degrees())
                }
                Some(s) => format!("the hold setpoint was rejected ({})", SetpointReason::name_of(s.reason)),
                None => "the inverter did not answer the hold setpoint".into(),
            });
        }
        if done.is_empty() {
            "nothing was commanded".into()
        } else {
            done.join(", ")
        }
    }
}

// ---------------------------------------------------------------------------------------
// Progress on stderr.

struct Progress {
    label: String,
    tty: bool,
    fraction: f64,
    last_draw: Option<Instant>,
    drawn: bool,
}

impl Progress {
    fn new(label: impl Into<String>) -> Progress {
        Progress {
            label: label.into(),
            tty: std::io::stderr().is_terminal(),
            fraction: 0.0,
            last_draw: None,
            drawn: false,
        }
    }

    fn set(&mut self, fraction: f64, status: &str) {
        self.fraction = fraction.clamp(0.0, 1.0);
        self.tick(status);
    }

    /// Redraws at most 10 times a second on a terminal, once a second otherwise.
    fn tick(&mut self, status: &str) {
        let every = if self.tty {
            Duration::from_millis(100)
        } else {
            Duration::from_secs(1)
        };
        if self.last_draw.is_some_and(|t| t.elapsed() < every) {
            return;
        }
        self.last_draw = Some(Instant::now());
        let pct = (self.fraction * 100.0).round();
        let mut err = std::io::stderr().lock();
        if self.tty {
            let filled = (self.fraction * 30.0).round() as usize;
            let bar: String = "#".repeat(filled) + &"-".repeat(30 - filled.min(30));
            let _ = write!(err, "\r\x1b[2K{} [{bar}] {pct:3}% {status}", self.label);
            let _ = err.flush();
            self.drawn = true;
        } else {
            let _ = writeln!(err, "{}: {pct:3}% {status}", self.label);
        }
    }

    /// A line of its own (clears the bar first).
    fn note(&mut self, msg: &str) {
        let mut err = std::io::stderr().lock();
        if self.drawn {
            let _ = write!(err, "\r\x1b[2K");
            self.drawn = false;
        }
        let _ = writeln!(err, "{}: {msg}", self.label);
        self.last_draw = None;
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        if self.drawn {
            let _ = write!(std::io::stderr(), "\r\x1b[2K");
        }
    }
}

// ---------------------------------------------------------------------------------------
// Output directories and small helpers.

/// `YYYYMMDD-HHMMSS` in UTC.
fn timestamp() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let days = i64::try_from(secs / 86_400).unwrap_or(0);
    let rem = secs % 86_400;
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        rem / 3600,
        (rem % 3600) / 60,
        rem % 60
    )
}

fn output_dir(out: &Option<PathBuf>, kind: &str) -> anyhow::Result<PathBuf> {
    let dir = out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("ident-{kind}-{}", timestamp())));
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    Ok(dir)
}

fn write_json<T: Serialize>(path: &Path, v: &T) -> anyhow::Result<()> {
    std::fs::write(path, serde_json::to_string_pretty(v)? + "\n").with_context(|| path.display().to_string())
}

fn write_text(path: &Path, text: &str) -> anyhow::Result<()> {
    std::fs::write(path, text).with_context(|| path.display().to_string())
}

fn pct(got: f64, truth: f64) -> f64 {
    100.0 * (got - truth) / truth
}

/// Values `v` sampled at `seqs`, on the gap-free grid `seqs[0]..=seqs[last]` (missing
/// samples linearly interpolated). Returns the grid values and how many were filled in.
fn fill_gaps(seqs: &[u64], v: &[f64]) -> (Vec<f64>, usize) {
    let (Some(&first), Some(&last)) = (seqs.first(), seqs.last()) else {
        return (Vec::new(), 0);
    };
    let n = usize::try_from(last - first + 1).unwrap_or(0);
    let mut out = Vec::with_capacity(n);
    let mut filled = 0;
    for i in 0..seqs.len() {
        out.push(v[i]);
        if let Some(&next) = seqs.get(i + 1) {
            let gap = next.saturating_sub(seqs[i]);
            for k in 1..gap {
                let u = k as f64 / gap as f64;
                out.push(v[i] + u * (v[i + 1] - v[i]));
                filled += 1;
            }
        }
    }
    (out, filled)
}

/// The command line, for the reports.
fn command_line() -> String {
    let args: Vec<String> = std::env::args().collect();
    let mut parts = vec!["vsj".to_string()];
    parts.extend(args.into_iter().skip(1));
    parts.join(" ")
}

// ---------------------------------------------------------------------------------------
// Release tests.

/// One release test's data and results.
struct ReleaseRun {
    commanded: f64,
    rec: Recording,
    /// Index into `rec.sensors` of the first free-response sample.
    start: usize,
    /// Index one past the last free-response sample.
    end: usize,
    fit: FreeResponseFit,
    params: JointParams,
    truth_k: Option<f64>,
    truth_b: Option<f64>,
    deflection: f64,
    simulator: bool,
}

/// The JSON of one release test (SI units).
#[derive(Debug, Clone, Serialize)]
struct ReleaseJson {
    kind: &'static str,
    out_dir: String,
    simulator: bool,
    commanded_stiffness: f64,
    deflection: f64,
    j_j: f64,
    k_j: f64,
    b_j: f64,
    k_j_std: f64,
    b_j_std: f64,
    omega_n: f64,
    natural_hz: f64,
    delta: f64,
    gain_k: f64,
    offset: f64,
    rms_residual: f64,
    r_squared: f64,
    samples: usize,
    window_s: f64,
    true_stiffness: Option<f64>,
    true_damping: Option<f64>,
    k_j_error_pct: Option<f64>,
    b_j_error_pct: Option<f64>,
}

impl ReleaseRun {
    fn json(&self, dir: &Path) -> ReleaseJson {
        let p = &self.params;
        let s = &self.rec.sensors;
        ReleaseJson {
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
    fn times(&self) -> Vec<f64> {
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
fn run_release(lab: &mut Lab, k: f64, opts: &ReleaseOptions, progress: &mut Progress) -> anyhow::Result<ReleaseRun> {
    if !(opts.record >= 0.2 && opts.record <= 30.0) {
        bail!("--record must be 0.2..30 s (got {})", opts.record);
    }
    if opts.deflect == 0.0 || opts.deflect.abs() > 30f64.to_radians() {
        bail!(
            "--deflect must be non-zero and at most 30 deg (got {:.1} deg)",
            opts.deflect.to_degrees()
        );
    }
    progress.set(0.0, &format!("setpoint 0 deg, {k} N m/rad"));
    let st = lab.send_setpoint(0.0, k)?;
    lab.hold = Hold::At {
        theta_j: 0.0,
        stiffness: k,
    };
    lab.wait_settled(Some(st.setpoint_id), Duration::from_secs(15), progress)?;
    let mut rec = Recording::default();
    let release_seq = if lab.sim {
        sim_deflect_and_release(lab, k, opts.deflect, &mut rec, progress)?
    } else {
        hand_release(lab, opts.deflect, &mut rec, progress)?
    };
    // Record the free response.
    let t_rel = rec
        .sensors
        .iter()
        .find(|s| s.seq >= release_seq)
        .map_or(lab.last.rig_time_us, |s| s.rig_time_us);
    loop {
        let b = lab.step()?;
        rec.push(&b, lab.tau_e);
        let t = (lab.last.rig_time_us.saturating_sub(t_rel)) as f64 * 1e-6;
        progress.set(
            0.55 + 0.45 * t / opts.record,
            &format!("recording the free response {t:.1} s"),
        );
        if t >= opts.record {
            break;
        }
    }
    let start = rec
        .sensors
        .iter()
        .position(|s| s.seq >= release_seq)
        .context("no sample after the release")?;
    let end = rec
        .sensors
        .iter()
        .rposition(|s| s.rig_time_us <= t_rel + (opts.record * 1e6) as u64)
        .map_or(rec.sensors.len(), |i| i + 1);
    let t: Vec<f64> = rec.sensors[start..end]
        .iter()
        .map(|s| (s.rig_time_us - t_rel) as f64 * 1e-6)
        .collect();
    let theta: Vec<f64> = rec.sensors[start..end].iter().map(|s| s.theta_j).collect();
    let fit = fit_free_response(&t, &theta).context("fitting the free response")?;
    let params = fit.joint(lab.rig.link.inertia_kg_m2);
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
    progress.set(1.0, "done");
    Ok(ReleaseRun {
        commanded: k,
        deflection: rec.sensors[start].theta_j,
        start,
        end,
        rec,
        fit,
        params,
        truth_k,
        truth_b,
        simulator: lab.sim,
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
) -> anyhow::Result<u64> {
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
    lab.set_torque(0.0)?;
    loop {
        let b = lab.step()?;
        rec.push(&b, 0.0);
        // The simulator applies the new torque at a frame and reports it in that frame's
        // truth; that frame's sensor sample is the first of the free response.
        if let Some(t) = rec
            .truths
            .iter()
            .rev()
            .take(64)
            .rev()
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
fn hand_release(lab: &mut Lab, deflect: f64, rec: &mut Recording, progress: &mut Progress) -> anyhow::Result<u64> {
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
            bail!("no release detected within 120 s");
        }
    }
}

/// release.png, release.csv, report section; returns the markdown of the results table.
fn write_release_files(run: &ReleaseRun, dir: &Path, title: &str) -> anyhow::Result<()> {
    let t = run.times();
    let s = &run.rec.sensors;
    let fitted: Vec<f64> = t
        .iter()
        .enumerate()
        .map(|(i, &ti)| {
            if i >= run.start {
                run.fit.model.eval(ti)
            } else {
                f64::NAN
            }
        })
        .collect();
    // The figure: from 0.1 s before the release.
    let from = t.iter().position(|&x| x >= -0.1).unwrap_or(0);
    let theta: Vec<f64> = s.iter().map(|s| s.theta_j).collect();
    let panel = release_panel(title, &t[from..run.end], &theta[from..run.end], &fitted[from..run.end]);
    render(
        &Figure {
            caption: String::new(),
            grid: (1, 1),
            size: (1000, 620),
            panels: vec![panel],
        },
        &dir.join("release.png"),
    )?;
    // Raw data, with the truth of the same frame on the simulator.
    let truth_of = |f: fn(&SimTruth) -> f64| -> Vec<f64> {
        let mut j = 0;
        s.iter()
            .map(|x| {
                while j < run.rec.truths.len() && run.rec.truths[j].seq < x.seq {
                    j += 1;
                }
                run.rec.truths.get(j).filter(|t| t.seq == x.seq).map_or(f64::NAN, f)
            })
            .collect()
    };
    let col = |f: fn(&SensorSample) -> f64| -> Vec<f64> { s.iter().map(f).collect() };
    let seq: Vec<f64> = s.iter().map(|x| x.seq as f64).collect();
    let (th, om, ta, tb, fa, fb) = (
        col(|x| x.theta_j),
        col(|x| x.omega_j),
        col(|x| x.theta_a),
        col(|x| x.theta_b),
        col(|x| x.force_a),
        col(|x| x.force_b),
    );
    let (tt, tk, tbj, te) = (
        truth_of(|t| t.theta_j),
        truth_of(|t| t.stiffness),
        truth_of(|t| t.damping),
        truth_of(|t| t.tau_e),
    );
    let in_window: Vec<f64> = (0..s.len())
        .map(|i| if (run.start..run.end).contains(&i) { 1.0 } else { 0.0 })
        .collect();
    let mut cols = vec![
        Column {
            name: "t_since_release",
            unit: "s",
            values: &t,
        },
        Column {
            name: "seq",
            unit: "1",
            values: &seq,
        },
        Column {
            name: "theta_j",
            unit: "rad",
            values: &th,
        },
        Column {
            name: "omega_j",
            unit: "rad/s",
            values: &om,
        },
        Column {
            name: "theta_a",
            unit: "rad",
            values: &ta,
        },
        Column {
            name: "theta_b",
            unit: "rad",
            values: &tb,
        },
        Column {
            name: "force_a",
            unit: "N",
            values: &fa,
        },
        Column {
            name: "force_b",
            unit: "N",
            values: &fb,
        },
        Column {
            name: "tau_e_commanded",
            unit: "N m",
            values: &run.rec.tau_cmd,
        },
        Column {
            name: "fitted",
            unit: "rad",
            values: &fitted,
        },
        Column {
            name: "in_fit_window",
            unit: "1",
            values: &in_window,
        },
    ];
    if run.simulator {
        cols.extend([
            Column {
                name: "truth_theta_j",
                unit: "rad",
                values: &tt,
            },
            Column {
                name: "truth_stiffness",
                unit: "N m/rad",
                values: &tk,
            },
            Column {
                name: "truth_damping",
                unit: "N m s/rad",
                values: &tbj,
            },
            Column {
                name: "truth_tau_e",
                unit: "N m",
                values: &te,
            },
        ]);
    }
    write_csv(&dir.join("release.csv"), &cols).context("release.csv")?;
    Ok(())
}

/// The markdown table of one release test.
fn release_table_md(run: &ReleaseRun) -> String {
    let p = &run.params;
    let mut md = String::new();
    let truth = |v: Option<f64>, got: f64, digits: usize| match v {
        Some(t) => format!("{t:.digits$} | {:+.2} %", pct(got, t)),
        None => "– | –".into(),
    };
    md += "| quantity | identified | simulator truth | error |\n|---|---|---|---|\n";
    md += &format!(
        "| k_j (N m/rad) | {:.4} ± {:.1e} | {} |\n",
        p.stiffness,
        p.std_stiffness,
        truth(run.truth_k, p.stiffness, 4)
    );
    md += &format!(
        "| b_j (N m s/rad) | {:.5} ± {:.1e} | {} |\n",
        p.damping,
        p.std_damping,
        truth(run.truth_b, p.damping, 5)
    );
    md += &format!(
        "| ω_n (rad/s) | {:.3} | | |\n| f_n (Hz) | {:.3} | | |\n| δ | {:.4} | | |\n",
        p.omega_n,
        p.natural_hz(),
        p.delta
    );
    md += &format!(
        "| K = 1/k_j (rad/(N m)) | {:.5} | | |\n| J_j (kg m², rig file) | {:.3e} | | |\n",
        p.gain, p.inertia
    );
    md += &format!("| commanded k_j* (N m/rad) | {} | | |\n", run.commanded);
    md
}

fn release_quality_md(run: &ReleaseRun) -> String {
    let f = &run.fit;
    format!(
        "Fit: {} samples over {:.2} s from the release (deflection there {:.2} deg), damped sinusoid \
         `A e^(-δ ω_n t) cos(ω_d t + φ) + c` by Levenberg-Marquardt: RMS residual {:.4} deg, R² = {:.6}, \
         equilibrium offset c = {:.3} deg, {} iterations. The ± are formal standard errors \
         (white independent residuals assumed; quantisation makes them optimistic).\n",
        f.samples,
        (run.rec.sensors[run.end - 1].rig_time_us - run.rec.sensors[run.start].rig_time_us) as f64 * 1e-6,
        run.deflection.to_degrees(),
        f.rms_residual.to_degrees(),
        f.r_squared,
        f.model.offset.to_degrees(),
        f.iterations
    )
}

fn release_summary(run: &ReleaseRun) -> String {
    let p = &run.params;
    let mut s = format!(
        "release at {} N m/rad: k_j {:.4} N m/rad, b_j {:.5} N m s/rad, w_n {:.2} rad/s ({:.2} Hz), delta {:.4}, K {:.5} rad/(N m); fit RMS {:.4} deg, R^2 {:.6}",
        run.commanded,
        p.stiffness,
        p.damping,
        p.omega_n,
        p.natural_hz(),
        p.delta,
        p.gain,
        run.fit.rms_residual.to_degrees(),
        run.fit.r_squared
    );
    if let (Some(k), Some(b)) = (run.truth_k, run.truth_b) {
        s += &format!(
            "; simulator truth k {k:.4} ({:+.2} %), b {b:.5} ({:+.2} %)",
            pct(p.stiffness, k),
            pct(p.damping, b)
        );
    }
    s
}

fn release_report(run: &ReleaseRun, lab: &Lab, dir: &Path) -> String {
    format!(
        "# Release test at {k} N m/rad\n\n\
         Command: `{cmd}` — instance `{inst}`, rig `{rig}` ({desc}), {where_}, {ts} UTC.\n\n\
         Procedure (paper sec. V): the joint is held at θ_j = 0 with the commanded stiffness; {how}; \
         the free response is recorded at 1 kHz from the vsj-io sensor samples and eq. (19), \
         J θ'' + b θ' + k θ = 0 about an equilibrium offset, is fitted to it; eq. (21) gives \
         k_j = J ω_n², b_j = 2 J δ ω_n, K = 1/k_j with J_j from the rig file.{truth_note}\n\n\
         {table}\n{quality}\n![release test](release.png)\n\n\
         Files: `release.png` (measured and fitted response, like Fig. 6), `release.csv` (every \
         recorded sample from the deflection on; columns with units in the header, `in_fit_window` \
         marks the fitted samples), `result.json` (the numbers, SI). Directory: `{dir}`.\n",
        k = run.commanded,
        cmd = command_line(),
        inst = lab.instance,
        rig = lab.rig.name,
        desc = lab.rig.description,
        where_ = if run.simulator {
            "on the simulator"
        } else {
            "on a real rig"
        },
        ts = timestamp(),
        how = if run.simulator {
            "an external torque k·deflection is ramped onto the link over 0.5 s (corrected once to reach the \
             deflection), held until the link is still, and set to zero at once (the release)"
        } else {
            "the operator deflects the link by hand and lets go; the release is detected from the joint \
             moving back toward rest after being held away"
        },
        truth_note = if run.simulator {
            " The simulator's truth (small-signal stiffness S_j and damping b_j) is averaged over the fitted window."
        } else {
            ""
        },
        table = release_table_md(run),
        quality = release_quality_md(run),
        dir = dir.display()
    )
}

fn release_cmd(lab: &mut Lab, a: &ReleaseArgs, out: Output) -> anyhow::Result<()> {
    let dir = output_dir(&a.out, "release")?;
    let mut progress = Progress::new(format!("release {} N m/rad", a.stiffness));
    let run = run_release(lab, a.stiffness, &a.release, &mut progress)?;
    drop(progress);
    write_release_files(&run, &dir, &format!("Release test at {} N m/rad", a.stiffness))?;
    write_text(&dir.join("report.md"), &release_report(&run, lab, &dir))?;
    let json = run.json(&dir);
    write_json(&dir.join("result.json"), &json)?;
    out.emit(&json, || {
        format!("{}\nwritten to {}\n", release_summary(&run), dir.display())
    })
}

#[derive(Serialize)]
struct TableJson {
    kind: &'static str,
    out_dir: String,
    simulator: bool,
    experiments: Vec<ReleaseJson>,
}

fn table_cmd(lab: &mut Lab, a: &TableArgs, out: Output) -> anyhow::Result<()> {
    if a.stiffness.is_empty() {
        bail!("--stiffness needs at least one value");
    }
    let dir = output_dir(&a.out, "table")?;
    let mut runs = Vec::new();
    let n = a.stiffness.len();
    for (i, &k) in a.stiffness.iter().enumerate() {
        let mut progress = Progress::new(format!("table {}/{n}: release {k} N m/rad", i + 1));
        let run = run_release(lab, k, &a.release, &mut progress)?;
        drop(progress);
        let sub = dir.join(format!("k{k}"));
        std::fs::create_dir_all(&sub).with_context(|| sub.display().to_string())?;
        write_release_files(&run, &sub, &format!("Exp. {}: {k} N m/rad", i + 1))?;
        write_text(&sub.join("report.md"), &release_report(&run, lab, &sub))?;
        write_json(&sub.join("result.json"), &run.json(&sub))?;
        if !out.json {
            eprintln!("{}", release_summary(&run));
        }
        runs.push((run, sub));
    }
    // Fig. 6: all experiments.
    let panels = runs
        .iter()
        .enumerate()
        .map(|(i, (r, _))| {
            let t = r.times();
            let from = t.iter().position(|&x| x >= -0.05).unwrap_or(0);
            let theta: Vec<f64> = r.rec.sensors.iter().map(|s| s.theta_j).collect();
            let fitted: Vec<f64> = t
                .iter()
                .map(|&x| if x >= 0.0 { r.fit.model.eval(x) } else { f64::NAN })
                .collect();
            let end = r.end.min(r.start + 1000);
            release_panel(
                &format!(
                    "({}) k* {} N m/rad: k_j {:.2}, b_j {:.3}",
                    char::from(b'a' + u8::try_from(i % 26).unwrap_or(0)),
                    r.commanded,
                    r.params.stiffness,
                    r.params.damping
                ),
                &t[from..end],
                &theta[from..end],
                &fitted[from..end],
            )
        })
        .collect::<Vec<_>>();
    let cols = if n == 1 { 1 } else { 2 };
    let rows = n.div_ceil(cols);
    render(
        &Figure {
            caption: "Identification of the joint characteristics (release tests)".into(),
            grid: (rows, cols),
            size: (1300, u32::try_from(rows * 430 + 60).unwrap_or(1000)),
            panels,
        },
        &dir.join("fig6.png"),
    )?;
    let table = table_text(&runs.iter().map(|(r, _)| r).collect::<Vec<_>>());
    // CSV of the table.
    let get = |f: &dyn Fn(&ReleaseRun) -> f64| -> Vec<f64> { runs.iter().map(|(r, _)| f(r)).collect() };
    let (kc, kj, bj, ks, bs, tk, tb, wn, dl) = (
        get(&|r| r.commanded),
        get(&|r| r.params.stiffness),
        get(&|r| r.params.damping),
        get(&|r| r.params.std_stiffness),
        get(&|r| r.params.std_damping),
        get(&|r| r.truth_k.unwrap_or(f64::NAN)),
        get(&|r| r.truth_b.unwrap_or(f64::NAN)),
        get(&|r| r.params.omega_n),
        get(&|r| r.params.delta),
    );
    write_csv(
        &dir.join("table.csv"),
        &[
            Column {
                name: "commanded_stiffness",
                unit: "N m/rad",
                values: &kc,
            },
            Column {
                name: "k_j",
                unit: "N m/rad",
                values: &kj,
            },
            Column {
                name: "k_j_std",
                unit: "N m/rad",
                values: &ks,
            },
            Column {
                name: "b_j",
                unit: "N m s/rad",
                values: &bj,
            },
            Column {
                name: "b_j_std",
                unit: "N m s/rad",
                values: &bs,
            },
            Column {
                name: "omega_n",
                unit: "rad/s",
                values: &wn,
            },
            Column {
                name: "delta",
                unit: "1",
                values: &dl,
            },
            Column {
                name: "true_stiffness",
                unit: "N m/rad",
                values: &tk,
            },
            Column {
                name: "true_damping",
                unit: "N m s/rad",
                values: &tb,
            },
        ],
    )
    .context("table.csv")?;
    let mut md = format!(
        "# Table I: release tests\n\nCommand: `{}` — instance `{}`, rig `{}` ({}), {}, {} UTC.\n\n\
         Each column is one release test (deflection {:.1} deg, {:.1} s of free response); see the \
         sub-directories for each test's report, figure and raw data.\n\n{table}\n![Fig. 6](fig6.png)\n\n",
        command_line(),
        lab.instance,
        lab.rig.name,
        lab.rig.description,
        if lab.sim { "on the simulator" } else { "on a real rig" },
        timestamp(),
        a.release.deflect.to_degrees(),
        a.release.record
    );
    for (r, sub) in &runs {
        let name = sub
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        md += &format!(
            "- [{name}]({name}/report.md): fit RMS {:.4} deg, R² {:.6}\n",
            r.fit.rms_residual.to_degrees(),
            r.fit.r_squared
        );
    }
    md += "\nFiles: `fig6.png`, `table.csv`, `result.json`, and one directory per test.\n";
    write_text(&dir.join("report.md"), &md)?;
    let json = TableJson {
        kind: "table",
        out_dir: dir.display().to_string(),
        simulator: lab.sim,
        experiments: runs.iter().map(|(r, sub)| r.json(sub)).collect(),
    };
    write_json(&dir.join("result.json"), &json)?;
    out.emit(&json, || format!("{table}\nwritten to {}\n", dir.display()))
}

/// Table I as markdown (one column per experiment, as in the paper).
fn table_text(runs: &[&ReleaseRun]) -> String {
    let mut s = String::from("| symbol | unit |");
    for i in 0..runs.len() {
        s += &format!(" Exp. {} |", i + 1);
    }
    s += "\n|---|---|";
    s += &"---|".repeat(runs.len());
    s += "\n";
    let row = |name: &str, unit: &str, f: &dyn Fn(&ReleaseRun) -> String| {
        let mut r = format!("| {name} | {unit} |");
        for run in runs {
            r += &format!(" {} |", f(run));
        }
        r + "\n"
    };
    s += &row("J_j", "kg m^2", &|r| format!("{:.3e}", r.params.inertia));
    s += &row("k_j*", "N m/rad", &|r| format!("{}", r.commanded));
    s += &row("k_j", "N m/rad", &|r| format!("{:.3}", r.params.stiffness));
    s += &row("b_j", "N m s/rad", &|r| format!("{:.4}", r.params.damping));
    s += &row("delta", "1", &|r| format!("{:.3}", r.params.delta));
    s += &row("f_n", "Hz", &|r| format!("{:.2}", r.params.natural_hz()));
    if runs.iter().all(|r| r.truth_k.is_some()) {
        let t = |v: Option<f64>| v.unwrap_or(f64::NAN);
        s += &row("k_j true (sim)", "N m/rad", &|r| format!("{:.3}", t(r.truth_k)));
        s += &row("k_j error", "%", &|r| {
            format!("{:+.2}", pct(r.params.stiffness, t(r.truth_k)))
        });
        s += &row("b_j true (sim)", "N m s/rad", &|r| format!("{:.4}", t(r.truth_b)));
        s += &row("b_j error", "%", &|r| {
            format!("{:+.2}", pct(r.params.damping, t(r.truth_b)))
        });
    }
    s
}

// ---------------------------------------------------------------------------------------
// Sweeps.

/// The JSON of a sweep (SI units; frequencies in Hz where the name says so).
#[derive(Debug, Serialize)]
struct SweepJson {
    kind: &'static str,
    target: SweepTarget,
    out_dir: String,
    simulator: bool,
    stiffness: f64,
    from_hz: f64,
    to_hz: f64,
    seconds: f64,
    amplitude: f64,
    corner_hz: f64,
    torque_budget: f64,
    fit_natural_hz: f64,
    fit_delta: f64,
    fit_gain: f64,
    fit_delay_s: f64,
    fit_cutoff_hz: f64,
    fit_rms_db: f64,
    fit_rms_phase_deg: f64,
    measured_cutoff_hz: Option<f64>,
    gain_db_at_90_hz: Option<f64>,
    valid_bands: usize,
    filled_samples: usize,
    /// Cycles whose applied motor torque was at the torque limit (the loop saturated).
    torque_limit_cycles: usize,
    peak_torque: f64,
    unanswered_cycles: usize,
    stale_reference_cycles: usize,
    ambiguous_reference_cycles: usize,
    hold_cycles: usize,
    /// Sweeps run to get this one (more than one: the others were disturbed).
    attempts: usize,
    eq18: Option<Eq18Json>,
}

#[derive(Debug, Clone, Serialize)]
struct Eq18Json {
    k_j: f64,
    b_j: f64,
    j_j: f64,
    natural_hz: f64,
    delta: f64,
    source: String,
    compared_up_to_hz: f64,
    max_deviation_db: f64,
    rms_deviation_db: f64,
    bands_compared: usize,
    within_1_db: bool,
}

/// The sweep's recorded signals on a gap-free grid.
struct SweepData {
    t: Vec<f64>,
    u: Vec<f64>,
    y: Vec<f64>,
    theta_a_ref: Vec<f64>,
    theta_b_ref: Vec<f64>,
    theta_a: Vec<f64>,
    theta_b: Vec<f64>,
    theta_j: Vec<f64>,
    torque_a: Vec<f64>,
    torque_b: Vec<f64>,
    clamped: Vec<f64>,
    filled: usize,
    /// The chirp at each sample's time (what was intended; `u` is what the loop used).
    chirp: Vec<f64>,
    /// Cycles in which the controller's answer was not seen within 0.7 ms.
    unanswered: usize,
    /// Cycles whose controller used an older reference than the one meant for them.
    stale: usize,
    /// Cycles where a reference became visible while the controller was reading.
    ambiguous: usize,
    /// Cycles with vsj-io's hold law or a lost controller.
    hold: usize,
    /// Sweeps run to get this one (the others were disturbed by held cycles).
    attempts: usize,
    /// How the amplitude was chosen (for the report).
    amplitude_note: String,
    /// Per sample: 1 if vsj-io held or had lost the controller.
    held: Vec<f64>,
}

/// One experiment reference as published.
#[derive(Debug, Clone, Copy)]
struct Published {
    /// `CLOCK_MONOTONIC` right after the publish: visible to readers from then on, ns.
    visible_ns: u64,
    /// The sensor cycle it was meant for.
    for_seq: u64,
    /// The chirp value it realises (motor sweep: rad of motor A; joint: theta_jd), rad.
    u: f64,
    /// Its motor angles.
    angles: MotorAngles,
}

fn load_release_params(dir: &Path) -> anyhow::Result<(JointParams, String)> {
    let path = dir.join("result.json");
    let text = std::fs::read_to_string(&path).with_context(|| path.display().to_string())?;
    let v: serde_json::Value = serde_json::from_str(&text).with_context(|| path.display().to_string())?;
    let get = |k: &str| {
        v[k].as_f64()
            .with_context(|| format!("{}: no number `{k}`", path.display()))
    };
    let p = JointParams::from_physical(get("j_j")?, get("k_j")?, get("b_j")?);
    Ok((p, format!("release test in {}", dir.display())))
}

/// Sweeps run at most to get one that vsj-io held in few enough cycles.
const SWEEP_ATTEMPTS: usize = 3;
/// Held cycles per 1000 beyond which a sweep counts as disturbed.
const MAX_HELD_PER_1000: usize = 2;

fn sweep_cmd(lab: &mut Lab, a: &SweepArgs, out: Output) -> anyhow::Result<()> {
    let kind = match a.target {
        SweepTarget::Motor => "motor",
        SweepTarget::Joint => "joint",
    };
    let to = a.to.unwrap_or(match a.target {
        SweepTarget::Motor => 300.0,
        SweepTarget::Joint => 30.0,
    });
    let share = a.torque_share.unwrap_or(match a.target {
        SweepTarget::Motor => 0.15,
        SweepTarget::Joint => 0.5,
    });
    if !(a.from > 0.0 && to > a.from && to < 450.0) {
        bail!(
            "the band must satisfy 0 < --from < --to < 450 Hz (got {}..{to})",
            a.from
        );
    }
    if !(a.seconds >= 2.0 && a.seconds <= 600.0) {
        bail!("--seconds must be 2..600 (got {})", a.seconds);
    }
    if !(a.amplitude.is_none_or(|x| x > 0.0) && share > 0.0 && share <= 1.0) {
        bail!("--amplitude must be positive and --torque-share in (0, 1]");
    }
    let dir = output_dir(&a.out, &format!("sweep-{kind}"))?;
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
            std::fs::create_dir_all(&sub).with_context(|| sub.display().to_string())?;
            write_release_files(&run, &sub, &format!("Release test at {stiffness} N m/rad"))?;
            write_text(&sub.join("report.md"), &release_report(&run, lab, &sub))?;
            write_json(&sub.join("result.json"), &run.json(&sub))?;
            if !out.json {
                eprintln!("{}", release_summary(&run));
            }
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
        bail!("no motor references on the bus: is the inverter running?");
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
        lab.inv.invert(&JointTarget {
            theta_j,
            stiffness,
            tau_e: 0.0,
        })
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
                let (p, mid, q) = (
                    invert(th - h).with_context(|| format!("the sweep reaches {:.1} deg", (th - h).to_degrees()))?,
                    invert(th)?,
                    invert(th + h)?,
                );
                ratio = ratio
                    .max(((q.theta_a - p.theta_a) / (2.0 * h)).abs())
                    .max(((q.theta_b - p.theta_b) / (2.0 * h)).abs());
                load = load.max(load_at(mid, th));
            }
            let budget = share * (m.torque_max_nm - load);
            (load, budget / m.inertia_kg_m2 / ratio)
        }
    };
    if accel_limit <= 0.0 {
        bail!(
            "no torque left for the sweep: the static load is {static_load:.3} N m of {:.3} N m",
            m.torque_max_nm
        );
    }
    let torque_budget = share * (m.torque_max_nm - static_load);
    let corner = corner_for_acceleration(amplitude, accel_limit);
    let chirp = LogChirp {
        f0_hz: a.from,
        f1_hz: to,
        duration_s: a.seconds,
        amplitude,
        corner_hz: Some(corner),
        fade_in_s: (0.5f64).min(0.1 * a.seconds),
        fade_out_s: (0.25f64).min(0.1 * a.seconds),
    };
    progress.note(&format!(
        "{kind} sweep {}..{to} Hz over {} s, amplitude {amplitude:.4} rad, falling as 1/f^2 above {corner:.2} Hz (torque budget {torque_budget:.3} N m over a static load of {static_load:.3} N m)",
        a.from, a.seconds
    ));
    // Interrupted mid-sweep: hold the joint where it is.
    let after = lab.hold;
    lab.hold = Hold::Here { stiffness };
    // A sweep that vsj-io had to hold in too many cycles (a stalled or busy host) is
    // measured again, up to SWEEP_ATTEMPTS times; the least disturbed one is analysed.
    let mut data = run_chirp(
        lab,
        a.target,
        &chirp,
        base,
        stiffness,
        &dir.join("timing.csv"),
        &mut progress,
    )?;
    let mut attempts = 1;
    while attempts < SWEEP_ATTEMPTS && data.hold * 1000 > data.t.len() * MAX_HELD_PER_1000 {
        progress.note(&format!(
            "vsj-io held the motors in {} of {} cycles of that sweep (more than {MAX_HELD_PER_1000} in 1000): \
             measuring again",
            data.hold,
            data.t.len()
        ));
        attempts += 1;
        let again = run_chirp(
            lab,
            a.target,
            &chirp,
            base,
            stiffness,
            &dir.join("timing.csv"),
            &mut progress,
        )?;
        if again.hold * data.t.len() < data.hold * again.t.len() {
            data = again;
        }
    }
    data.attempts = attempts;
    if a.target == SweepTarget::Joint && a.amplitude.is_none() {
        data.amplitude_note = format!(
            " The amplitude is 10 deg divided by eq. (18)'s resonance gain {peak_gain:.2}, so the joint's \
             response stays within about 10 deg (and the strings taut)."
        );
    }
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
    analyse_sweep(lab, a, &dir, &chirp, &data, model, stiffness, torque_budget, out)
}

/// The peak of `|w_n^2 / (s^2 + 2 delta w_n s + w_n^2)|`: `1/(2 delta sqrt(1 - delta^2))`
/// below `delta = 1/sqrt(2)`, else 1.
fn resonance_gain(delta: f64) -> f64 {
    if delta > 0.0 && delta < std::f64::consts::FRAC_1_SQRT_2 {
        1.0 / (2.0 * delta * (1.0 - delta * delta).sqrt())
    } else {
        1.0
    }
}

/// Runs the chirp: publishes the experiment references, records the signals.
fn run_chirp(
    lab: &mut Lab,
    target: SweepTarget,
    chirp: &LogChirp,
    base: MotorAngles,
    stiffness: f64,
    timing_csv: &Path,
    progress: &mut Progress,
) -> anyhow::Result<SweepData> {
    let (lead_in, lead_out) = (0.3, 0.7);
    let total = lead_in + chirp.duration_s + lead_out;
    // Joint: our own inversion of theta_j = 0 may differ from the inverter's reference by
    // rounding; blend from the inverter's reference over the lead-in.
    let joint_angles = |theta_j: f64| {
        lab.inv.invert(&JointTarget {
            theta_j,
            stiffness,
            tau_e: 0.0,
        })
    };
    let offset = match target {
        SweepTarget::Motor => (0.0, 0.0),
        SweepTarget::Joint => {
            let z = joint_angles(0.0)?;
            (base.theta_a - z.theta_a, base.theta_b - z.theta_b)
        }
    };
    let inv = lab.inv;
    let reference = move |tau: f64| -> anyhow::Result<(MotorAngles, (f64, f64))> {
        let blend = 1.0 - 0.5 * (1.0 - (std::f64::consts::PI * ((tau + lead_in) / lead_in).clamp(0.0, 1.0)).cos());
        let (oa, ob) = (offset.0 * blend, offset.1 * blend);
        match target {
            SweepTarget::Motor => Ok((
                MotorAngles {
                    theta_a: base.theta_a + chirp.value(tau),
                    theta_b: base.theta_b,
                },
                (chirp.derivative(tau), 0.0),
            )),
            SweepTarget::Joint => {
                let inv_at = |th: f64| {
                    inv.invert(&JointTarget {
                        theta_j: th,
                        stiffness,
                        tau_e: 0.0,
                    })
                };
                let th = chirp.value(tau);
                let h = 1e-4;
                let (m, p, q) = (inv_at(th)?, inv_at(th - h)?, inv_at(th + h)?);
                let w = chirp.derivative(tau) / (2.0 * h);
                Ok((
                    MotorAngles {
                        theta_a: m.theta_a + oa,
                        theta_b: m.theta_b + ob,
                    },
                    ((q.theta_a - p.theta_a) * w, (q.theta_b - p.theta_b) * w),
                ))
            }
        }
    };
    let t0 = lab.last.rig_time_us;
    let period = 1e-3;
    let torque_max = lab.rig.motor.torque_max_nm;
    let mut samples: Vec<SensorSample> = Vec::new();
    let mut published: Vec<Published> = Vec::new();
    let mut commands: Vec<(u64, u64)> = Vec::new();
    let mut unanswered = 0usize;
    loop {
        let b = lab.step()?;
        let newest = lab.last;
        samples.extend_from_slice(&b.sensors);
        let tau_now = (newest.rig_time_us - t0) as f64 * 1e-6 - lead_in;
        // The reference for the next cycle, published once the controller has answered
        // this one (it has read this cycle's reference then). Which reference each cycle
        // really used is worked out afterwards from the time stamps.
        if !lab.wait_command(
            newest.seq,
            newest.controller_id,
            Duration::from_micros(700),
            &mut commands,
        )? {
            unanswered += 1;
        }
        let (angles, omega) = reference(tau_now + period)?;
        lab.publish_reference(angles, omega)?;
        published.push(Published {
            visible_ns: monotonic_ns(),
            for_seq: newest.seq + 1,
            u: chirp.value(tau_now + period),
            angles,
        });
        // The inverter must have stood aside by the end of the lead-in.
        if tau_now > -lead_in + 0.15
            && let Some((r, at)) = lab.inverter_ref
            && at + 5 >= newest.seq
        {
            bail!(
                "the inverter keeps publishing motor references (setpoint {}) while the experiment does: \
                 it must pause for references with setpoint_id {} (docs/identification.md)",
                r.setpoint_id,
                MotorReference::EXPERIMENT_SETPOINT_ID
            );
        }
        let done = tau_now + lead_in;
        progress.set(
            done / total,
            &format!(
                "{:.1}/{total:.1} s, {:.2} Hz",
                done,
                if tau_now < 0.0 {
                    chirp.f0_hz
                } else {
                    chirp.frequency_hz(tau_now)
                }
            ),
        );
        if done >= total {
            break;
        }
    }
    // Hold the base for the hand-back (the references end at rest).
    let (end_angles, _) = reference(chirp.duration_s + lead_out)?;
    lab.publish_reference(end_angles, (0.0, 0.0))?;
    lab.driving = false;
    // The reference each cycle used: the newest one visible when the controller read it,
    // between the sample's arrival (host_rx_ns) and the controller's command (sent_ns).
    commands.sort_unstable();
    let sent_of = |seq: u64| commands.binary_search_by(|c| c.0.cmp(&seq)).ok().map(|i| commands[i].1);
    let (mut stale, mut ambiguous) = (0usize, 0usize);
    let mut hl = Vec::new();
    let mut next = 0usize;
    let (mut seqs, mut t, mut u, mut y, mut chirp_u) = (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut ra, mut rb, mut ta, mut tb, mut tj, mut qa, mut qb, mut cl) = (
        Vec::new(),
        Vec::new(),
        Vec::new(),
        Vec::new(),
        Vec::new(),
        Vec::new(),
        Vec::new(),
        Vec::new(),
    );
    let ns0 = samples.first().map_or(0, |s| s.host_rx_ns);
    let rel = |ns: u64| ns.saturating_sub(ns0) as f64 * 1e-9;
    let mut timing: [Vec<f64>; 4] = Default::default();
    let mut meant = published.iter().peekable();
    for s in &samples {
        let lo = s.host_rx_ns;
        let hi = sent_of(s.seq).unwrap_or(lo + 50_000).max(lo);
        while meant.peek().is_some_and(|p| p.for_seq < s.seq) {
            meant.next();
        }
        timing[0].push(s.seq as f64);
        timing[1].push(rel(lo));
        timing[2].push(sent_of(s.seq).map_or(f64::NAN, rel));
        timing[3].push(
            meant
                .peek()
                .filter(|p| p.for_seq == s.seq)
                .map_or(f64::NAN, |p| rel(p.visible_ns)),
        );
        let read = lo + (hi - lo) / 2;
        while next < published.len() && published[next].visible_ns <= read {
            next += 1;
        }
        if published
            .iter()
            .skip(next.saturating_sub(1))
            .take(2)
            .any(|p| p.visible_ns > lo && p.visible_ns <= hi)
        {
            ambiguous += 1;
        }
        let used = next.checked_sub(1).map(|i| published[i]);
        if used.is_some_and(|p| p.for_seq != s.seq) {
            stale += 1;
        }
        let tau = (s.rig_time_us - t0) as f64 * 1e-6 - lead_in;
        let (u_used, angles_used) = used.map_or((0.0, base), |p| (p.u, p.angles));
        seqs.push(s.seq);
        t.push(tau + lead_in);
        chirp_u.push(chirp.value(tau));
        match target {
            SweepTarget::Motor => {
                u.push(angles_used.theta_a - base.theta_a);
                y.push(s.theta_a - base.theta_a);
            }
            SweepTarget::Joint => {
                u.push(u_used);
                y.push(s.theta_j);
            }
        }
        ra.push(angles_used.theta_a);
        rb.push(angles_used.theta_b);
        ta.push(s.theta_a);
        tb.push(s.theta_b);
        tj.push(s.theta_j);
        qa.push(s.torque_a);
        qb.push(s.torque_b);
        let at_limit =
            s.has_io_flag(SensorSample::TORQUE_CLAMPED) || s.torque_a.abs().max(s.torque_b.abs()) >= 0.995 * torque_max;
        cl.push(if at_limit { 1.0 } else { 0.0 });
        let held = s.has_io_flag(SensorSample::HOLD_ACTIVE) || s.has_io_flag(SensorSample::CONTROLLER_LOST);
        hl.push(if held { 1.0 } else { 0.0 });
    }
    let fill = |v: &[f64]| fill_gaps(&seqs, v).0;
    let (tt, filled) = fill_gaps(&seqs, &t);
    write_csv(
        timing_csv,
        &[
            Column {
                name: "seq",
                unit: "1",
                values: &timing[0],
            },
            Column {
                name: "sample_rx",
                unit: "s",
                values: &timing[1],
            },
            Column {
                name: "command_sent",
                unit: "s",
                values: &timing[2],
            },
            Column {
                name: "reference_visible",
                unit: "s",
                values: &timing[3],
            },
        ],
    )?;
    Ok(SweepData {
        u: fill(&u),
        y: fill(&y),
        theta_a_ref: fill(&ra),
        theta_b_ref: fill(&rb),
        theta_a: fill(&ta),
        theta_b: fill(&tb),
        theta_j: fill(&tj),
        torque_a: fill(&qa),
        torque_b: fill(&qb),
        clamped: fill(&cl),
        hold: hl.iter().filter(|&&h| h > 0.0).count(),
        attempts: 1,
        amplitude_note: String::new(),
        held: fill(&hl),
        chirp: fill(&chirp_u),
        t: tt,
        filled,
        unanswered,
        stale,
        ambiguous,
    })
}

/// The measured magnitude at `f_hz`, interpolated between the valid bands around it.
fn magnitude_at(fr: &FrequencyResponse, f_hz: f64) -> Option<f64> {
    let pts: Vec<(f64, f64)> = fr.valid().map(|p| (p.freq_hz, p.magnitude_db())).collect();
    pts.windows(2).find_map(|w| {
        let ((f0, m0), (f1, m1)) = (w[0], w[1]);
        (f0 <= f_hz && f_hz <= f1).then(|| {
            let u = (f_hz.ln() - f0.ln()) / (f1.ln() - f0.ln());
            m0 + u * (m1 - m0)
        })
    })
}

#[allow(clippy::too_many_arguments)]
fn analyse_sweep(
    lab: &Lab,
    a: &SweepArgs,
    dir: &Path,
    chirp: &LogChirp,
    d: &SweepData,
    model: Option<(JointParams, String)>,
    stiffness: f64,
    torque_budget: f64,
    out: Output,
) -> anyhow::Result<()> {
    let dt = 1e-3;
    let opts = FrOptions {
        band_hz: (chirp.f0_hz, chirp.f1_hz),
        ..FrOptions::default()
    };
    let fr = frequency_response(&d.u, &d.y, dt, &opts).context("frequency response")?;
    let fit: LowpassFit = fit_lowpass(&fr, &LowpassOptions::default()).context("low-pass fit")?;
    let measured_cutoff = measured_cutoff_hz(&fr, 0.0);
    let (us, ys) = (spectrum(&d.u, dt), spectrum(&d.y, dt));
    let kind = match a.target {
        SweepTarget::Motor => "motor",
        SweepTarget::Joint => "joint",
    };
    let eq18 = model.as_ref().map(|(p, source)| {
        let m = SecondOrder::eq18_normalised(p);
        let up_to = 2.0 * p.natural_hz();
        let dev: Vec<f64> = fr
            .valid()
            .filter(|q| q.freq_hz <= up_to)
            .map(|q| q.magnitude_db() - m.magnitude_db(q.freq_hz))
            .collect();
        let max = dev.iter().fold(0.0f64, |acc, v| acc.max(v.abs()));
        let rms = (dev.iter().map(|v| v * v).sum::<f64>() / dev.len().max(1) as f64).sqrt();
        Eq18Json {
            k_j: p.stiffness,
            b_j: p.damping,
            j_j: p.inertia,
            natural_hz: p.natural_hz(),
            delta: p.delta,
            source: source.clone(),
            compared_up_to_hz: up_to,
            max_deviation_db: max,
            rms_deviation_db: rms,
            bands_compared: dev.len(),
            within_1_db: !dev.is_empty() && max <= 1.0 && fr.valid().any(|q| q.freq_hz >= 0.95 * up_to),
        }
    });
    // Figures.
    let eq18_model = model.as_ref().map(|(p, _)| SecondOrder::eq18_normalised(p));
    let labels = match a.target {
        SweepTarget::Motor => SweepLabels {
            what: "Motor A response".into(),
            reference: "θ_A ref − base (rad)".into(),
            response: "θ_A − base (rad)".into(),
            unit: "rad".into(),
        },
        SweepTarget::Joint => SweepLabels {
            what: format!("Joint response at {stiffness} N m/rad"),
            reference: "θ_jd (deg)".into(),
            response: "θ_j (deg)".into(),
            unit: "deg".into(),
        },
    };
    let figures = sweep_figures(
        dir,
        "sweep",
        &labels,
        &SweepPlotData {
            t: &d.t,
            u: &d.u,
            y: &d.y,
            u_spectrum: &us,
            y_spectrum: &ys,
            fr: &fr,
            fit: &fit.model,
            model: eq18_model
                .as_ref()
                .map(|m| (m, "eq. (18), identified k_j, b_j".to_string())),
            band_hz: (chirp.f0_hz, chirp.f1_hz),
            display_scale: if a.target == SweepTarget::Joint {
                180.0 / std::f64::consts::PI
            } else {
                1.0
            },
        },
    )?;
    // Raw data and the frequency response.
    write_csv(
        &dir.join("sweep.csv"),
        &[
            Column {
                name: "t",
                unit: "s",
                values: &d.t,
            },
            Column {
                name: "chirp",
                unit: "rad",
                values: &d.chirp,
            },
            Column {
                name: "reference_used",
                unit: "rad",
                values: &d.u,
            },
            Column {
                name: "response",
                unit: "rad",
                values: &d.y,
            },
            Column {
                name: "theta_a_ref",
                unit: "rad",
                values: &d.theta_a_ref,
            },
            Column {
                name: "theta_b_ref",
                unit: "rad",
                values: &d.theta_b_ref,
            },
            Column {
                name: "theta_a",
                unit: "rad",
                values: &d.theta_a,
            },
            Column {
                name: "theta_b",
                unit: "rad",
                values: &d.theta_b,
            },
            Column {
                name: "theta_j",
                unit: "rad",
                values: &d.theta_j,
            },
            Column {
                name: "torque_a",
                unit: "N m",
                values: &d.torque_a,
            },
            Column {
                name: "torque_b",
                unit: "N m",
                values: &d.torque_b,
            },
            Column {
                name: "torque_at_limit",
                unit: "1",
                values: &d.clamped,
            },
            Column {
                name: "io_hold",
                unit: "1",
                values: &d.held,
            },
        ],
    )
    .context("sweep.csv")?;
    let phases = fr.phase_deg_unwrapped();
    let col = |f: &dyn Fn(usize) -> f64| -> Vec<f64> { (0..fr.points.len()).map(f).collect() };
    let p = &fr.points;
    let rel = col(&|i| p[i].relative_error);
    let (f, mag, ph, coh, valid, bins, fit_db, fit_ph, m18) = (
        col(&|i| p[i].freq_hz),
        col(&|i| p[i].magnitude_db()),
        col(&|i| phases[i]),
        col(&|i| p[i].coherence),
        col(&|i| if p[i].valid { 1.0 } else { 0.0 }),
        col(&|i| p[i].bins as f64),
        col(&|i| fit.model.magnitude_db(p[i].freq_hz)),
        col(&|i| fit.model.phase_deg(p[i].freq_hz)),
        col(&|i| eq18_model.map_or(f64::NAN, |m| m.magnitude_db(p[i].freq_hz))),
    );
    write_csv(
        &dir.join("frequency_response.csv"),
        &[
            Column {
                name: "frequency",
                unit: "Hz",
                values: &f,
            },
            Column {
                name: "magnitude",
                unit: "dB",
                values: &mag,
            },
            Column {
                name: "phase",
                unit: "deg",
                values: &ph,
            },
            Column {
                name: "coherence",
                unit: "1",
                values: &coh,
            },
            Column {
                name: "relative_error",
                unit: "1",
                values: &rel,
            },
            Column {
                name: "valid",
                unit: "1",
                values: &valid,
            },
            Column {
                name: "bins",
                unit: "1",
                values: &bins,
            },
            Column {
                name: "fit_magnitude",
                unit: "dB",
                values: &fit_db,
            },
            Column {
                name: "fit_phase",
                unit: "deg",
                values: &fit_ph,
            },
            Column {
                name: "eq18_magnitude",
                unit: "dB",
                values: &m18,
            },
        ],
    )
    .context("frequency_response.csv")?;
    let clamped = d.clamped.iter().filter(|&&c| c > 0.0).count();
    let json = SweepJson {
        kind: "sweep",
        target: a.target,
        out_dir: dir.display().to_string(),
        simulator: lab.sim,
        stiffness,
        from_hz: chirp.f0_hz,
        to_hz: chirp.f1_hz,
        seconds: chirp.duration_s,
        amplitude: chirp.amplitude,
        corner_hz: chirp.corner_hz.unwrap_or(f64::INFINITY),
        torque_budget,
        fit_natural_hz: fit.model.natural_hz(),
        fit_delta: fit.model.delta,
        fit_gain: fit.model.gain,
        fit_delay_s: fit.model.delay_s,
        fit_cutoff_hz: fit.model.cutoff_hz(),
        fit_rms_db: fit.rms_db,
        fit_rms_phase_deg: fit.rms_phase_deg,
        measured_cutoff_hz: measured_cutoff,
        gain_db_at_90_hz: if a.target == SweepTarget::Motor {
            magnitude_at(&fr, 90.0)
        } else {
            None
        },
        valid_bands: fr.valid().count(),
        filled_samples: d.filled,
        torque_limit_cycles: clamped,
        peak_torque: d.torque_a.iter().chain(&d.torque_b).fold(0.0f64, |m, t| m.max(t.abs())),
        unanswered_cycles: d.unanswered,
        stale_reference_cycles: d.stale,
        ambiguous_reference_cycles: d.ambiguous,
        hold_cycles: d.hold,
        attempts: d.attempts,
        eq18: eq18.clone(),
    };
    write_json(&dir.join("result.json"), &json)?;
    // The report.
    let mut md = format!(
        "# Sweep of the {what}\n\nCommand: `{cmd}` — instance `{inst}`, rig `{rig}` ({desc}), {where_}, {ts} UTC.\n\n",
        what = if a.target == SweepTarget::Motor {
            "motor A position loop (Fig. 7)"
        } else {
            "joint (Fig. 8)"
        },
        cmd = command_line(),
        inst = lab.instance,
        rig = lab.rig.name,
        desc = lab.rig.description,
        where_ = if lab.sim { "on the simulator" } else { "on a real rig" },
        ts = timestamp()
    );
    md += &format!(
        "Input: a logarithmic chirp {} → {} Hz over {} s, amplitude {:.4} rad ({:.2} deg) up to {:.2} Hz and \
         falling as 1/f² above (peak acceleration held to what a torque budget of {:.3} N m allows: the \
         motor torque limit is {} N m), with raised-cosine fades, 0.3 s of rest before and 0.7 s after; \
         stiffness {stiffness:.3} N m/rad.{} {}\n\n",
        chirp.f0_hz,
        chirp.f1_hz,
        chirp.duration_s,
        chirp.amplitude,
        chirp.amplitude.to_degrees(),
        chirp.corner_hz.unwrap_or(f64::INFINITY),
        torque_budget,
        lab.rig.motor.torque_max_nm,
        d.amplitude_note,
        if a.target == SweepTarget::Motor {
            "The experiment publishes motor A's position reference (motor B held at its reference) with the \
             chirp's velocity and the model's static load torque as feed-forward, as the inverter does; each \
             cycle's reference goes out once the controller has answered the cycle before, so it is used in \
             exactly its cycle. The response is the measured motor A angle."
        } else {
            "The experiment publishes the motor references of the exact static inversion of the chirp \
             θ_jd(t) at the fixed stiffness, with their velocities and the static load torques as \
             feed-forward; each cycle's reference goes out once the controller has answered the cycle \
             before. The response is the measured joint angle."
        }
    );
    md += &format!(
        "Estimate: H(f) = Y/U from one DFT of the whole record ({:.2} s, {:.3} Hz resolution), averaged \
         (H1) in {} log-spaced bands per decade; a band is used where it lies in the swept band, its \
         coherence γ² is at least {} and the random error of its estimate, sqrt((1 − γ²)/(2 n γ²)) for n DFT \
         bins, is at most {} %. {} of {} bands valid; {} samples were missing and interpolated; the \
         motor torque was at its limit in {} cycles{}; vsj-io held or lost the controller in {} cycles; \
         the controller's answer was not seen within 0.7 ms in {} cycles. The input U is the reference \
         each cycle really used (from the time stamps of the references and of the controller's commands): \
         {} cycles used the previous cycle's reference because the experiment was late, {} were \
         ambiguous.\n\n",
        fr.record_s,
        fr.resolution_hz,
        opts.bands_per_decade,
        opts.min_coherence,
        100.0 * opts.max_relative_error,
        fr.valid().count(),
        fr.points.len(),
        d.filled,
        clamped,
        if clamped > 0 {
            " (the loop saturated there: the response is not linear; lower --amplitude or --torque-share)"
        } else {
            ""
        },
        d.hold,
        d.unanswered,
        d.stale,
        d.ambiguous
    );
    if d.attempts > 1 {
        md += &format!(
            "This is sweep {} of {} run: vsj-io held the motors in more than {MAX_HELD_PER_1000} of 1000 \
             cycles of the others (a busy or stalled host); the least disturbed one is analysed.\n\n",
            d.attempts, d.attempts
        );
    }
    let disturbed = disturbance(d, clamped);
    if let Some(w) = &disturbed {
        md += &format!("**Warning: {w}.**\n\n");
    }
    md += "| quantity | value |\n|---|---|\n";
    md += &format!(
        "| fitted low-pass g ω_n²/(s² + 2δω_n s + ω_n²) e^(−sτ) | f_n {:.2} Hz, δ {:.3}, g {:.4}, τ {:.3} ms |\n",
        fit.model.natural_hz(),
        fit.model.delta,
        fit.model.gain,
        fit.model.delay_s * 1e3
    );
    md += &format!("| cut-off of the fit (−3 dB) | **{:.1} Hz** |\n", fit.model.cutoff_hz());
    md += &format!(
        "| measured −3 dB crossing | {} |\n",
        measured_cutoff.map_or(format!("not reached up to {} Hz", chirp.f1_hz), |f| format!(
            "{f:.1} Hz"
        ))
    );
    md += &format!(
        "| fit misfit (RMS) | {:.3} dB, {:.2} deg over {} bands |\n",
        fit.rms_db, fit.rms_phase_deg, fit.bands
    );
    if let Some(g) = json.gain_db_at_90_hz {
        md += &format!("| measured gain at 90 Hz | {g:.2} dB |\n");
    }
    if let Some(e) = &eq18 {
        md += &format!(
            "| eq. (18) with k_j {:.3} N m/rad, b_j {:.4} N m s/rad ({}) | f_n {:.2} Hz, δ {:.3} |\n",
            e.k_j, e.b_j, e.source, e.natural_hz, e.delta
        );
        md += &format!(
            "| measured − eq. (18) up to 2 f_n = {:.1} Hz | max {:.2} dB, RMS {:.2} dB over {} bands: {} |\n",
            e.compared_up_to_hz,
            e.max_deviation_db,
            e.rms_deviation_db,
            e.bands_compared,
            if e.within_1_db {
                "within 1 dB"
            } else {
                "NOT within 1 dB"
            }
        );
    }
    md += &format!(
        "\n![time response]({})\n\n![spectra]({})\n\n![Bode plot]({})\n\n",
        figures[0], figures[1], figures[2]
    );
    md += "Files: `sweep_time.png` (reference and response, Fig. 7a/8a), `sweep_spectra.png` (their spectra, \
           Fig. 7b/8b), `sweep_bode.png` (Bode plot with the fit, Fig. 7c/8c), `sweep.csv` (the record, 1 kHz), \
           `frequency_response.csv` (every band), `timing.csv` (per cycle: when the sample arrived, when the \
           controller answered, when the reference meant for the cycle became visible; seconds from the first \
           sample), `result.json`.\n";
    write_text(&dir.join("report.md"), &md)?;
    out.emit(&json, || {
        let mut s = format!(
            "{kind} sweep {}..{} Hz: 2nd-order fit f_n {:.2} Hz, delta {:.3}, gain {:.4}, delay {:.3} ms, cut-off {:.1} Hz; measured -3 dB {}",
            chirp.f0_hz,
            chirp.f1_hz,
            fit.model.natural_hz(),
            fit.model.delta,
            fit.model.gain,
            fit.model.delay_s * 1e3,
            fit.model.cutoff_hz(),
            measured_cutoff.map_or(format!("not reached up to {} Hz", chirp.f1_hz), |f| format!("at {f:.1} Hz"))
        );
        if let Some(g) = json.gain_db_at_90_hz {
            s += &format!("; {g:.2} dB at 90 Hz");
        }
        if let Some(e) = &eq18 {
            s += &format!(
                "; vs eq. (18) (f_n {:.2} Hz, delta {:.3}) up to {:.1} Hz: max {:.2} dB ({})",
                e.natural_hz,
                e.delta,
                e.compared_up_to_hz,
                e.max_deviation_db,
                if e.within_1_db { "within 1 dB" } else { "NOT within 1 dB" }
            );
        }
        if let Some(w) = &disturbed {
            s += &format!("\nwarning: {w}");
        }
        format!("{s}\nwritten to {}\n", dir.display())
    })
}

/// Why a sweep's record may not show the linear loop, if it may not.
fn disturbance(d: &SweepData, at_limit: usize) -> Option<String> {
    let n = d.t.len().max(1);
    let mut why = Vec::new();
    if d.hold > 0 {
        why.push(format!("vsj-io held the motors (controller late) in {} cycles", d.hold));
    }
    if at_limit > 0 {
        why.push(format!("the motor torque was at its limit in {at_limit} cycles"));
    }
    if d.stale * 100 > n {
        why.push(format!(
            "{} % of the cycles used a stale reference",
            (100 * d.stale).div_ceil(n)
        ));
    }
    (!why.is_empty()).then(|| {
        format!(
            "{}; the record is not all linear response (a loaded machine delays the loop and this \
             experiment: repeat when it is quieter; see docs/identification.md)",
            why.join(", ")
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_are_filled_linearly() {
        let (v, n) = fill_gaps(&[5, 6, 9, 10], &[0.0, 1.0, 4.0, 5.0]);
        assert_eq!(v, vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0]);
        assert_eq!(n, 2);
        assert_eq!(fill_gaps(&[], &[]).0, Vec::<f64>::new());
    }

    #[test]
    fn timestamps_are_utc_dates() {
        let s = timestamp();
        assert_eq!(s.len(), 15);
        assert!(s.starts_with("20"));
        assert_eq!(&s[8..9], "-");
    }
}
