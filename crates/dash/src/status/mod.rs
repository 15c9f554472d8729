//! One snapshot of a running stack, as `vsj status` prints it: the live bus nodes,
//! the newest sensor sample, the serial link and loop health from vsj-io, the
//! launcher's process table, the setpoint in effect, the stiffness estimates and the
//! simulator's truth.
//!
//! [`snapshot`] reads the bus for at most [`WAIT`]; the [`StatusSnapshot`] it returns
//! serializes to the JSON of `vsj status --json` (snake_case keys, SI units except
//! where a key names another) and renders as its text with [`StatusSnapshot::text`].
//! [`StatusSnapshot::from_samples`] builds one from samples read elsewhere (tests).
//!
//! The live values (sensor readings, rate, latencies) are marked stale, not shown as
//! current, once the link is gone ([`crate::safety::freshness`]): `stale`,
//! `stale_reason` and `last_frame_age_s` in JSON, `stale: no frame for 3.2 s` in the text.
//! vsj-io's safety state, the rig's status bits (by name) and the link counters are in
//! the `io` part.

mod text;

use std::time::{Duration, Instant};
use vsj_bus::PortState;
use vsj_bus::ProcessRole;
use vsj_bus::ProcessState;

use serde::Serialize;
use vsj_bus::HealthState;
use vsj_bus::{
    Bus, Health, Instance, IoStatus, NodeLiveness, OpenError, PortError, ProcessEntry, ProcessTable, SafetyState,
    SensorSample, SetpointReason, SetpointStatus, SimTruth, StiffnessEstimate, WaitOutcome,
};

use crate::safety::{self, Freshness};

/// The longest [`snapshot`] waits for data.
pub const WAIT: Duration = Duration::from_millis(1500);

/// Node name of the snapshot's own bus connection.
pub const NODE_NAME: &str = "vsj-status";

/// Why no snapshot could be taken.
#[derive(Debug, thiserror::Error)]
pub enum StatusError {
    /// No live bus node in the instance: no stack runs there.
    #[error(
        "nothing is running in instance {instance} (no live vsj process; start a stack with `vsj up`, \
         or pick the instance with --instance)"
    )]
    NotRunning {
        /// The instance looked at.
        instance: Instance,
    },
    /// The bus of the instance could not be opened.
    #[error(transparent)]
    Open(#[from] OpenError),
    /// A subscription could not be made.
    #[error(transparent)]
    Port(#[from] PortError),
}

/// One snapshot of a running stack. A part is `None` when nothing published it within
/// [`WAIT`] (its process does not run, or has not published yet).
#[derive(Debug, Clone, Serialize)]
pub struct StatusSnapshot {
    /// The instance.
    pub instance: String,
    /// The instance is a replay of a recording (`vsj replay`): its samples are recorded
    /// data, no rig runs. Left out of the JSON when not a replay.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub replay: Option<Replay>,
    /// The rig file vsj-io runs on (from its command line), and whether `vsj calibrate`
    /// wrote it. Left out of the JSON when unknown.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rig_file: Option<RigFile>,
    /// The live values (`sensors`, `io.rate_hz` and latencies, `loop`) are not current:
    /// no sensor frame for more than 100 ms, none yet, the port not connected, or
    /// vsj-io reporting no link.
    pub stale: bool,
    /// Why they are stale (`no frame for 3.2 s`), if they are.
    pub stale_reason: Option<String>,
    /// Seconds since the newest sensor frame arrived (None: none yet).
    pub last_frame_age_s: Option<f64>,
    /// Live bus nodes (processes) of the instance, whoever started them.
    pub nodes: Vec<Node>,
    /// The newest sensor sample.
    pub sensors: Option<Sensors>,
    /// The newest vsj-io status report.
    pub io: Option<IoLink>,
    /// The launcher's process table.
    pub processes: Option<Vec<Process>>,
    /// Pid of the launcher (`vsj up`).
    pub launcher_pid: Option<u32>,
    /// The simulator's ground truth.
    pub truth: Option<Truth>,
    /// The setpoint the inverter holds.
    pub setpoint: Option<Setpoint>,
    /// The stiffness estimates.
    pub stiffness: Option<Stiffness>,
    /// The control loop's health.
    #[serde(rename = "loop")]
    pub loop_: Option<LoopHealth>,
}

/// The rig file in use.
#[derive(Debug, Clone, Serialize)]
pub struct RigFile {
    /// Its path, as vsj-io was given it.
    pub path: String,
    /// When `vsj calibrate` wrote it (`YYYYMMDD-HHMMSS` UTC), from its header; `None`:
    /// not a calibrated file.
    pub calibrated: Option<String>,
}

/// The rig file process `pid` was started with (`--rig FILE` on its command line), and
/// whether its first line is `vsj calibrate`'s header. Read-only, bounded: only the
/// first 4 KiB of the file are read.
#[must_use]
pub fn rig_file_of(pid: u32) -> Option<RigFile> {
    use std::io::Read as _;
    let cmdline = std::fs::read(format!("/proc/{pid}/cmdline")).ok()?;
    let args: Vec<&[u8]> = cmdline.split(|&b| b == 0).collect();
    let i = args.iter().position(|a| *a == b"--rig")?;
    let path = String::from_utf8_lossy(args.get(i + 1)?).into_owned();
    let mut head = Vec::new();
    if let Ok(f) = std::fs::File::open(&path) {
        let _ = f.take(4096).read_to_end(&mut head);
    }
    let head = String::from_utf8_lossy(&head);
    let calibrated = head
        .lines()
        .next()
        .and_then(|l| l.strip_prefix("# Calibrated by `vsj calibrate` at "))
        .and_then(|rest| rest.split_whitespace().next())
        .map(str::to_owned);
    Some(RigFile { path, calibrated })
}

/// The replay an instance is ([`vsj_bus::live_replay`]).
#[derive(Debug, Clone, Serialize)]
pub struct Replay {
    /// The recording replayed (None if its marker could not be read).
    pub file: Option<String>,
    /// The `vsj replay` process.
    pub pid: Option<u32>,
}

/// The setpoint the inverter holds, and its verdict on the last one it was sent.
#[derive(Debug, Clone, Serialize)]
pub struct Setpoint {
    /// Joint angle in effect, rad.
    pub theta_j: f64,
    /// Stiffness in effect, N m/rad.
    pub stiffness: f64,
    /// Id of the last setpoint received (0: none yet).
    pub last_id: u64,
    /// Whether the last one was accepted.
    pub last_accepted: bool,
    /// Why it was accepted or rejected ([`SetpointReason::name_of`]).
    pub last_reason: &'static str,
    /// Lowest feasible stiffness at the requested angle, N m/rad.
    pub feasible_min: f64,
    /// Highest feasible stiffness at the requested angle, N m/rad.
    pub feasible_max: f64,
}

/// Joint stiffness, N m/rad: each estimate (None when not valid) with its standard
/// deviation (1 sigma, from the sensors' noise or the online fit), and the simulator's
/// truth.
#[derive(Debug, Clone, Serialize)]
pub struct Stiffness {
    /// From the string forces, N m/rad.
    pub force_model: Option<f64>,
    /// Its standard deviation, N m/rad.
    pub force_model_std: Option<f64>,
    /// From the motor and joint angles, N m/rad.
    pub position_model: Option<f64>,
    /// Its standard deviation, N m/rad.
    pub position_model_std: Option<f64>,
    /// Online estimate, N m/rad (only when the data determine it).
    pub online: Option<f64>,
    /// Its standard error, N m/rad.
    pub online_std: Option<f64>,
    /// Why the online estimate is valid or not (`valid`, `filling`, `motors-moving`,
    /// `range-too-wide`, `not-excited`).
    pub online_state: &'static str,
    /// The simulator's true stiffness, N m/rad.
    pub truth: Option<f64>,
}

/// The control loop's health, from vsj-io.
#[derive(Debug, Clone, Serialize)]
pub struct LoopHealth {
    /// Sensor frame rate, Hz (the last measured when `stale`).
    pub rate_hz: f64,
    /// The frame rate the rig file states (`io.frame_rate_hz`), Hz (0: not stated).
    pub expected_rate_hz: f64,
    /// The rate and latencies are the last known, not current.
    pub stale: bool,
    /// Median frame-in to command-out latency, µs.
    pub latency_p50_us: f64,
    /// 99th percentile of the same, µs.
    pub latency_p99_us: f64,
    /// Cycles in which the controller's command came too late.
    pub deadline_misses: u64,
    /// Control cycles run.
    pub cycles: u64,
    /// The hold law is applied.
    pub hold: bool,
    /// The controller vsj-io obeys (0: none).
    pub active_controller_id: u64,
}

/// A live bus node.
#[derive(Debug, Clone, Serialize)]
pub struct Node {
    /// Its node name.
    pub name: String,
    /// Its process, if readable.
    pub pid: Option<u32>,
}

/// The newest sensor sample ([`SensorSample`]).
#[derive(Debug, Clone, Serialize)]
pub struct Sensors {
    /// Frame sequence number: vsj-io's 64-bit seq, continuous across rig restarts.
    pub seq: u64,
    /// Times the rig restarted under vsj-io (from its status; None without one).
    pub rig_restarts: Option<u64>,
    /// Rig clock, s since rig power-up.
    pub rig_time_s: f64,
    /// Joint angle, rad.
    pub theta_j: f64,
    /// Joint angular velocity, rad/s.
    pub omega_j: f64,
    /// Motor A angle, rad.
    pub theta_a: f64,
    /// Motor B angle, rad.
    pub theta_b: f64,
    /// Motor A angular velocity, rad/s.
    pub omega_a: f64,
    /// Motor B angular velocity, rad/s.
    pub omega_b: f64,
    /// String force of actuator A, N.
    pub force_a: f64,
    /// String force of actuator B, N.
    pub force_b: f64,
    /// Torque applied to motor A, N m.
    pub torque_a: f64,
    /// Torque applied to motor B, N m.
    pub torque_b: f64,
    /// Rig status bits as the firmware sent them.
    pub rig_flags: u32,
    /// The rig status bits set, by name (`vsj_wire::StatusFlags`), lowest bit first.
    pub rig_flag_names: Vec<String>,
    /// vsj-io state bits.
    pub io_flags: u32,
    /// The vsj-io state bits set, by name ([`safety::IO_FLAGS`]).
    pub io_flag_names: Vec<String>,
    /// The readings may be used ([`SensorSample::readings_valid`]).
    pub readings_valid: bool,
    /// This sample is the last received, not current (see [`StatusSnapshot::stale`]).
    pub stale: bool,
    /// [`SensorSample::HOLD_ACTIVE`] is set.
    pub hold_active: bool,
    /// [`SensorSample::MOTORS_ENABLED`] is set.
    pub motors_enabled: bool,
    /// [`SensorSample::CONTROLLER_LOST`] is set.
    pub controller_lost: bool,
    /// [`SensorSample::TORQUE_CLAMPED`] is set.
    pub torque_clamped: bool,
}

/// The serial link and loop counters of vsj-io ([`IoStatus`]).
#[derive(Debug, Clone, Serialize)]
pub struct IoLink {
    /// Serial port state ([`PortState::name_of`]).
    pub port: &'static str,
    /// Sensor frame rate, Hz.
    pub rate_hz: f64,
    /// The hold law is applied.
    pub hold: bool,
    /// Frames decoded correctly.
    pub frames_ok: u64,
    /// Frames dropped for a bad CRC.
    pub crc_errors: u64,
    /// Resynchronisations at a frame delimiter.
    pub resyncs: u64,
    /// Frames dropped for other decode errors.
    pub decode_errors: u64,
    /// Cycles in which the controller's command came too late.
    pub deadline_misses: u64,
    /// Control cycles run.
    pub cycles: u64,
    /// The controller vsj-io obeys (0: none).
    pub active_controller_id: u64,
    /// Median frame-in to command-out latency, s.
    pub latency_p50_s: f64,
    /// 99th percentile of the same, s.
    pub latency_p99_s: f64,
    /// vsj-io's safety state ([`SafetyState::name_of`]): why the motors are (not)
    /// driven by the controller.
    pub safety: &'static str,
    /// The motors stay off until the operator arms them (`vsj arm`): after an E-stop,
    /// or a watchdog trip the rig file leaves to the operator.
    pub awaits_arm: bool,
    /// The frame rate the rig file states (`io.frame_rate_hz`), Hz (0: not stated).
    pub expected_rate_hz: f64,
    /// The measured rate differs from the expected one by more than 2 %.
    pub rate_mismatch: bool,
    /// The rate and latencies are the last known, not current.
    pub stale: bool,
    /// Seconds since the last sensor frame arrived (None: none yet): the later of vsj-io's
    /// `last_frame_ns` and the newest sample's arrival.
    pub last_frame_age_s: Option<f64>,
    /// The rig status bits of the last frame.
    pub rig_flags: u32,
    /// The same, by name.
    pub rig_flag_names: Vec<String>,
    /// Frames missing in the rig's sequence.
    pub seq_gaps: u64,
    /// Frames with RX_ERROR: the firmware's decoder rejected a command.
    pub rx_errors: u64,
    /// Frames with COMMAND_REJECTED.
    pub commands_rejected: u64,
    /// Frames not answered because a newer one had arrived, or they waited in the port.
    pub stale_frames: u64,
    /// Commands not sent because their frame was older than one period.
    pub late_answers: u64,
    /// Times the rig restarted under vsj-io.
    pub rig_restarts: u64,
    /// The safety state, typed (None: a code this build does not know).
    #[serde(skip)]
    pub safety_state: Option<SafetyState>,
}

/// A process of the launcher's table.
#[derive(Debug, Clone, Serialize)]
pub struct Process {
    /// Launch-file name.
    pub name: String,
    /// Pid, 0 while none runs.
    pub pid: u32,
    /// Launcher state ([`ProcessState::name_of`]).
    pub state: &'static str,
    /// Restarts so far.
    pub restarts: u32,
    /// Role ([`ProcessRole::name_of`]).
    pub role: &'static str,
    /// Health state ([`HealthState::name_of`]): the launcher's view, else a report seen.
    pub health: Option<&'static str>,
    /// How the last run ended, if one did.
    pub last_exit: Option<String>,
    /// Its log file.
    pub log: String,
}

/// The simulator's ground truth ([`SimTruth`]).
#[derive(Debug, Clone, Serialize)]
pub struct Truth {
    /// Sequence number of the sensor frame sent for this state.
    pub seq: u64,
    /// Joint angle, rad.
    pub theta_j: f64,
    /// Joint angular velocity, rad/s.
    pub omega_j: f64,
    /// Small-signal joint stiffness, N m/rad.
    pub stiffness: f64,
    /// Joint damping, N m s/rad.
    pub damping: f64,
    /// Motor A angle, rad.
    pub theta_a: f64,
    /// Motor B angle, rad.
    pub theta_b: f64,
    /// Motor A angular velocity, rad/s.
    pub omega_a: f64,
    /// Motor B angular velocity, rad/s.
    pub omega_b: f64,
    /// Torque applied to motor A, N m.
    pub torque_a: f64,
    /// Torque applied to motor B, N m.
    pub torque_b: f64,
    /// External torque on the joint, N m.
    pub tau_e: f64,
    /// Motor A is powered.
    pub motor_a_enabled: bool,
    /// Motor B is powered.
    pub motor_b_enabled: bool,
    /// The firmware watchdog has tripped.
    pub watchdog_tripped: bool,
}

/// The newest sample of each topic, before it is turned into a [`StatusSnapshot`]
/// ([`StatusSnapshot::from_samples`]); `None` for a topic nothing was read from.
#[derive(Debug, Clone, Default)]
pub struct Samples {
    /// The newest sensor sample.
    pub sensors: Option<SensorSample>,
    /// The newest vsj-io status.
    pub io: Option<IoStatus>,
    /// The launcher's process table.
    pub table: Option<ProcessTable>,
    /// The simulator's truth.
    pub truth: Option<SimTruth>,
    /// The inverter's setpoint status.
    pub setpoint: Option<SetpointStatus>,
    /// The stiffness estimates.
    pub stiffness: Option<StiffnessEstimate>,
    /// The newest health report of each process seen.
    pub healths: Vec<Health>,
}

/// Takes one snapshot of the stack running in `instance`: lists its live nodes, then
/// reads the newest sample of each topic, waiting up to [`WAIT`] for the ones whose
/// publishers run (returning early once it has them all, or on SIGINT/SIGTERM).
///
/// # Errors
/// [`StatusError::NotRunning`] when the instance has no live node; [`StatusError::Open`]
/// or [`StatusError::Port`] when its bus cannot be read.
pub fn snapshot(instance: &Instance) -> Result<StatusSnapshot, StatusError> {
    // Nodes before opening our own: an instance with no live node is not running.
    let nodes: Vec<Node> = vsj_bus::list_nodes(instance)
        .inspect_err(|e| tracing::debug!("cannot list the nodes of {instance}: {e}"))
        .unwrap_or_default()
        .into_iter()
        .filter(|n| n.state == NodeLiveness::Alive)
        .map(|n| Node {
            name: n.name,
            pid: n.pid,
        })
        .collect();
    if nodes.is_empty() {
        return Err(StatusError::NotRunning {
            instance: instance.clone(),
        });
    }
    let has = |name: &str| nodes.iter().any(|n| n.name == name);
    let replay = if has(vsj_bus::REPLAY_NODE) {
        vsj_bus::live_replay(instance).ok().flatten()
    } else {
        None
    };
    let (want_io, want_table, want_truth) = (
        has(vsj_bus::IO_NODE) || replay.is_some(),
        has(vsj_launch::LAUNCHER_NODE),
        has("vsj-rig-sim"),
    );

    let bus = Bus::open(instance, NODE_NAME)?;
    let sensors = bus.subscriber_with_buffer::<SensorSample>(1)?;
    let io = bus.subscriber_with_buffer::<IoStatus>(1)?;
    let table = bus.subscriber_with_buffer::<ProcessTable>(1)?;
    let truth = bus.subscriber_with_buffer::<SimTruth>(1)?;
    let setpoint = bus.subscriber_with_buffer::<SetpointStatus>(1)?;
    let stiffness = bus.subscriber_with_buffer::<StiffnessEstimate>(1)?;
    let health = bus.subscriber::<Health>()?;
    let (want_setpoint, want_stiffness) = (has("vsj-inverter"), has("vsj-estimator"));

    let (mut s, mut i, mut t, mut tr, mut sp, mut st) = (None, None, None, None, None, None);
    let mut healths: Vec<Health> = Vec::new();
    let t0 = Instant::now();
    loop {
        s = sensors.latest().ok().flatten().or(s);
        i = io.latest().ok().flatten().or(i);
        t = table.latest().ok().flatten().or(t);
        tr = truth.latest().ok().flatten().or(tr);
        sp = setpoint.latest().ok().flatten().or(sp);
        st = stiffness.latest().ok().flatten().or(st);
        let _ = health.drain(|h| {
            healths.retain(|o| o.pid != h.pid);
            healths.push(h);
        });
        let expected = want_io || want_table || want_truth;
        let complete = (!want_io || (s.is_some() && i.is_some()))
            && (!want_table || t.is_some())
            && (!want_truth || tr.is_some())
            && (!want_stiffness || st.is_some())
            && (!want_setpoint || sp.is_some());
        if (expected && complete) || t0.elapsed() >= WAIT {
            tracing::debug!(
                complete,
                elapsed_s = t0.elapsed().as_secs_f64(),
                "status of {instance} read"
            );
            break;
        }
        if bus.sleep(Duration::from_millis(20)) == WaitOutcome::Interrupted {
            break;
        }
    }

    let samples = Samples {
        sensors: s,
        io: i,
        table: t,
        truth: tr,
        setpoint: sp,
        stiffness: st,
        healths,
    };
    let mut report = StatusSnapshot::from_samples(instance, nodes, samples, vsj_bus::monotonic_ns());
    report.replay = replay.map(|r| Replay {
        file: r.file,
        pid: r.pid,
    });
    report.rig_file = report
        .nodes
        .iter()
        .find(|n| n.name == vsj_bus::IO_NODE)
        .and_then(|n| n.pid)
        .and_then(rig_file_of);
    Ok(report)
}

impl StatusSnapshot {
    /// The snapshot of `samples` read from `instance` at `now_ns` (`CLOCK_MONOTONIC`,
    /// [`vsj_bus::monotonic_ns`]: it dates the last frame); `nodes` are the live bus
    /// nodes, this process's own left out.
    #[must_use]
    pub fn from_samples(instance: &Instance, nodes: Vec<Node>, samples: Samples, now_ns: u64) -> StatusSnapshot {
        assemble(instance, nodes, samples, now_ns)
    }
}

fn assemble(instance: &Instance, nodes: Vec<Node>, samples: Samples, now_ns: u64) -> StatusSnapshot {
    let fresh = safety::freshness(samples.io.as_ref(), samples.sensors.map(|s| s.host_rx_ns), now_ns);
    let stale = fresh.is_stale();
    let Samples {
        sensors: s,
        io: i,
        table: t,
        truth: tr,
        setpoint: sp,
        stiffness: st,
        healths,
    } = samples;
    let Freshness {
        last_frame_age_s,
        stale: stale_reason,
    } = fresh;
    StatusSnapshot {
        instance: instance.to_string(),
        replay: None,
        rig_file: None,
        stale,
        stale_reason,
        last_frame_age_s,
        nodes: nodes
            .into_iter()
            .filter(|n| n.pid != Some(std::process::id()))
            .collect(),
        sensors: s.map(|s| sensors_out(s, i.map(|i| i.rig_restarts), stale)),
        io: i.map(|i| io_out(i, last_frame_age_s, stale)),
        launcher_pid: t.map(|t: ProcessTable| t.launcher_pid),
        processes: t.map(|t| {
            t.processes()
                .iter()
                .map(|e| process_out(instance, e, &healths))
                .collect()
        }),
        truth: tr.map(truth_out),
        setpoint: sp.map(|p: SetpointStatus| Setpoint {
            theta_j: p.active_theta_j,
            stiffness: p.active_stiffness,
            last_id: p.setpoint_id,
            last_accepted: p.is_accepted(),
            last_reason: SetpointReason::name_of(p.reason),
            feasible_min: p.feasible_min,
            feasible_max: p.feasible_max,
        }),
        stiffness: st.map(|e: StiffnessEstimate| {
            let valid = |bit: u32, v: f64| (e.valid & bit != 0).then_some(v);
            Stiffness {
                force_model: valid(StiffnessEstimate::FORCE_MODEL_VALID, e.force_model),
                force_model_std: valid(StiffnessEstimate::FORCE_MODEL_VALID, e.force_model_std),
                position_model: valid(StiffnessEstimate::POSITION_MODEL_VALID, e.position_model),
                position_model_std: valid(StiffnessEstimate::POSITION_MODEL_VALID, e.position_model_std),
                online: valid(StiffnessEstimate::ONLINE_VALID, e.online),
                online_std: valid(StiffnessEstimate::ONLINE_VALID, e.online_std),
                online_state: e.online_state_name(),
                truth: tr.map(|t: SimTruth| t.stiffness),
            }
        }),
        loop_: i.map(|i: IoStatus| LoopHealth {
            rate_hz: i.rate_hz,
            expected_rate_hz: i.expected_rate_hz,
            stale,
            latency_p50_us: i.latency_p50_ns as f64 * 1e-3,
            latency_p99_us: i.latency_p99_ns as f64 * 1e-3,
            deadline_misses: i.deadline_misses,
            cycles: i.cycles,
            hold: i.hold_active != 0,
            active_controller_id: i.active_controller_id,
        }),
    }
}

fn sensors_out(s: SensorSample, rig_restarts: Option<u64>, stale: bool) -> Sensors {
    Sensors {
        seq: s.seq,
        rig_restarts,
        rig_time_s: s.rig_time_us as f64 / 1e6,
        theta_j: s.theta_j,
        omega_j: s.omega_j,
        theta_a: s.theta_a,
        theta_b: s.theta_b,
        omega_a: s.omega_a,
        omega_b: s.omega_b,
        force_a: s.force_a,
        force_b: s.force_b,
        torque_a: s.torque_a,
        torque_b: s.torque_b,
        rig_flags: s.rig_flags,
        rig_flag_names: safety::rig_flag_list(s.rig_flags),
        io_flags: s.io_flags,
        io_flag_names: safety::io_flag_list(s.io_flags),
        readings_valid: s.readings_valid(),
        stale,
        hold_active: s.has_io_flag(SensorSample::HOLD_ACTIVE),
        motors_enabled: s.has_io_flag(SensorSample::MOTORS_ENABLED),
        controller_lost: s.has_io_flag(SensorSample::CONTROLLER_LOST),
        torque_clamped: s.has_io_flag(SensorSample::TORQUE_CLAMPED),
    }
}

fn io_out(s: IoStatus, last_frame_age_s: Option<f64>, stale: bool) -> IoLink {
    let safety_state = s.safety().ok();
    IoLink {
        port: PortState::name_of(s.port_state),
        rate_hz: s.rate_hz,
        hold: s.hold_active != 0,
        frames_ok: s.frames_ok,
        crc_errors: s.crc_errors,
        resyncs: s.resyncs,
        decode_errors: s.decode_errors,
        deadline_misses: s.deadline_misses,
        cycles: s.cycles,
        active_controller_id: s.active_controller_id,
        latency_p50_s: s.latency_p50_ns as f64 / 1e9,
        latency_p99_s: s.latency_p99_ns as f64 / 1e9,
        safety: SafetyState::name_of(s.safety),
        awaits_arm: safety_state.is_some_and(safety::awaits_arm),
        expected_rate_hz: s.expected_rate_hz,
        rate_mismatch: !stale && safety::rate_off(s.rate_hz, s.expected_rate_hz).is_some(),
        stale,
        last_frame_age_s,
        rig_flags: s.rig_flags,
        rig_flag_names: safety::rig_flag_list(s.rig_flags),
        seq_gaps: s.seq_gaps,
        rx_errors: s.rx_errors,
        commands_rejected: s.commands_rejected,
        stale_frames: s.stale_frames,
        late_answers: s.late_answers,
        rig_restarts: s.rig_restarts,
        safety_state,
    }
}

fn process_out(instance: &Instance, e: &ProcessEntry, healths: &[Health]) -> Process {
    // The launcher's own view of the child's health, else a report seen here.
    let health = if e.health != ProcessEntry::NO_HEALTH {
        Some(e.health)
    } else {
        healths.iter().find(|h| e.pid != 0 && h.pid == e.pid).map(|h| h.state)
    };
    let last_exit = e.last_exit_description();
    Process {
        name: e.name_str().to_owned(),
        pid: e.pid,
        state: ProcessState::name_of(e.state),
        restarts: e.restarts,
        role: ProcessRole::name_of(e.role),
        health: health.map(HealthState::name_of),
        last_exit,
        log: vsj_launch::log_file(instance, e.name_str()).display().to_string(),
    }
}

fn truth_out(s: SimTruth) -> Truth {
    Truth {
        seq: s.seq,
        theta_j: s.theta_j,
        omega_j: s.omega_j,
        stiffness: s.stiffness,
        damping: s.damping,
        theta_a: s.theta_a,
        theta_b: s.theta_b,
        omega_a: s.omega_a,
        omega_b: s.omega_b,
        torque_a: s.torque_a,
        torque_b: s.torque_b,
        tau_e: s.tau_e,
        motor_a_enabled: s.motors_enabled & SimTruth::MOTOR_A_ENABLED != 0,
        motor_b_enabled: s.motors_enabled & SimTruth::MOTOR_B_ENABLED != 0,
        watchdog_tripped: s.watchdog_tripped != 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The monotonic clock of the snapshots, ns.
    pub(super) const NOW: u64 = 10_000_000_000;

    pub(super) fn instance() -> Instance {
        Instance::new("status-test").unwrap()
    }

    /// One sample of every topic, with values that survive the text's rounding.
    pub(super) fn samples() -> Samples {
        let mut table = ProcessTable {
            launcher_pid: 41,
            ..ProcessTable::default()
        };
        let mut io = ProcessEntry {
            pid: 42,
            state: ProcessState::Running.code(),
            role: ProcessRole::Io.code(),
            health: ProcessEntry::NO_HEALTH,
            ..ProcessEntry::default()
        };
        io.set_name("io");
        table.push(io);
        Samples {
            sensors: Some(SensorSample {
                seq: 1234,
                rig_time_us: 2_500_000,
                host_rx_ns: NOW - 2_000_000,
                rig_flags: 0x3,
                theta_j: 0.25,
                force_a: 3.5,
                io_flags: SensorSample::MOTORS_ENABLED,
                ..SensorSample::default()
            }),
            io: Some(IoStatus {
                rate_hz: 1000.0,
                latency_p50_ns: 42_000,
                latency_p99_ns: 99_000,
                cycles: 5000,
                port_state: PortState::Connected.code(),
                last_frame_ns: NOW - 4_000_000,
                rig_flags: 0x3,
                expected_rate_hz: 1000.0,
                ..IoStatus::default()
            }),
            table: Some(table),
            truth: Some(SimTruth {
                seq: 1234,
                stiffness: 2.0,
                motors_enabled: SimTruth::MOTOR_A_ENABLED,
                ..SimTruth::default()
            }),
            setpoint: Some(SetpointStatus {
                setpoint_id: 7,
                active_theta_j: 0.5,
                active_stiffness: 2.0,
                accepted: 1,
                feasible_min: 0.5,
                feasible_max: 6.0,
                ..SetpointStatus::default()
            }),
            stiffness: Some(StiffnessEstimate {
                force_model: 1.9,
                force_model_std: 0.004,
                position_model: 2.1,
                online_state: StiffnessEstimate::ONLINE_NOT_EXCITED,
                valid: StiffnessEstimate::FORCE_MODEL_VALID,
                ..StiffnessEstimate::default()
            }),
            // No health in the table: the report of the same pid is shown.
            healths: vec![Health {
                pid: 42,
                state: HealthState::Active.code(),
                ..Health::default()
            }],
        }
    }

    pub(super) fn nodes() -> Vec<Node> {
        vec![
            Node {
                name: "vsj-io".to_owned(),
                pid: Some(42),
            },
            Node {
                name: NODE_NAME.to_owned(),
                pid: Some(std::process::id()),
            },
        ]
    }

    #[test]
    fn not_running_says_how_to_start_a_stack() {
        let e = StatusError::NotRunning { instance: instance() };
        assert_eq!(
            e.to_string(),
            "nothing is running in instance status-test (no live vsj process; start a stack with `vsj up`, \
             or pick the instance with --instance)"
        );
    }

    #[test]
    fn own_node_is_left_out() {
        let r = assemble(&instance(), nodes(), Samples::default(), NOW);
        assert_eq!(r.nodes.len(), 1);
        assert_eq!(r.nodes[0].name, "vsj-io");
    }

    #[test]
    fn json_keys_and_values_are_those_of_vsj_status() {
        let i = instance();
        let r = assemble(&i, nodes(), samples(), NOW);
        let log = vsj_launch::log_file(&i, "io").display().to_string();
        let json = serde_json::to_string(&r).unwrap();
        let expected = r#"{"instance":"status-test","stale":false,"stale_reason":null,"last_frame_age_s":0.002,"nodes":[{"name":"vsj-io","pid":42}],"sensors":{"seq":1234,"rig_restarts":0,"rig_time_s":2.5,"theta_j":0.25,"omega_j":0.0,"theta_a":0.0,"theta_b":0.0,"omega_a":0.0,"omega_b":0.0,"force_a":3.5,"force_b":0.0,"torque_a":0.0,"torque_b":0.0,"rig_flags":3,"rig_flag_names":["MOTOR_A_ENABLED","MOTOR_B_ENABLED"],"io_flags":2,"io_flag_names":["MOTORS_ENABLED"],"readings_valid":true,"stale":false,"hold_active":false,"motors_enabled":true,"controller_lost":false,"torque_clamped":false},"io":{"port":"connected","rate_hz":1000.0,"hold":false,"frames_ok":0,"crc_errors":0,"resyncs":0,"decode_errors":0,"deadline_misses":0,"cycles":5000,"active_controller_id":0,"latency_p50_s":0.000042,"latency_p99_s":0.000099,"safety":"normal","awaits_arm":false,"expected_rate_hz":1000.0,"rate_mismatch":false,"stale":false,"last_frame_age_s":0.002,"rig_flags":3,"rig_flag_names":["MOTOR_A_ENABLED","MOTOR_B_ENABLED"],"seq_gaps":0,"rx_errors":0,"commands_rejected":0,"stale_frames":0,"late_answers":0,"rig_restarts":0},"processes":[{"name":"io","pid":42,"state":"running","restarts":0,"role":"io","health":"active","last_exit":null,"log":"LOG"}],"launcher_pid":41,"truth":{"seq":1234,"theta_j":0.0,"omega_j":0.0,"stiffness":2.0,"damping":0.0,"theta_a":0.0,"theta_b":0.0,"omega_a":0.0,"omega_b":0.0,"torque_a":0.0,"torque_b":0.0,"tau_e":0.0,"motor_a_enabled":true,"motor_b_enabled":false,"watchdog_tripped":false},"setpoint":{"theta_j":0.5,"stiffness":2.0,"last_id":7,"last_accepted":true,"last_reason":"ok","feasible_min":0.5,"feasible_max":6.0},"stiffness":{"force_model":1.9,"force_model_std":0.004,"position_model":null,"position_model_std":null,"online":null,"online_std":null,"online_state":"not-excited","truth":2.0},"loop":{"rate_hz":1000.0,"expected_rate_hz":1000.0,"stale":false,"latency_p50_us":42.0,"latency_p99_us":99.0,"deadline_misses":0,"cycles":5000,"hold":false,"active_controller_id":0}}"#;
        assert_eq!(json, expected.replace("LOG", &log));
    }
}
