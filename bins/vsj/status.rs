//! `vsj status`: one snapshot of a running stack.

use std::fmt::Write as _;
use std::time::{Duration, Instant};
use vsj_bus::PortState;
use vsj_bus::ProcessRole;
use vsj_bus::ProcessState;

use serde::Serialize;
use vsj_bus::HealthState;
use vsj_bus::{
    Bus, Health, Instance, IoStatus, NodeLiveness, ProcessEntry, ProcessTable, SensorSample, SetpointReason,
    SetpointStatus, SimTruth, StiffnessEstimate, WaitOutcome,
};

use crate::args::Output;

/// The longest `vsj status` waits for data.
const WAIT: Duration = Duration::from_millis(1500);

#[derive(Debug, Serialize)]
struct StatusOut {
    instance: String,
    /// Live bus nodes (processes) of the instance, whoever started them.
    nodes: Vec<NodeOut>,
    sensors: Option<SensorsOut>,
    io: Option<IoOut>,
    processes: Option<Vec<ProcessOut>>,
    launcher_pid: Option<u32>,
    truth: Option<TruthOut>,
    setpoint: Option<SetpointOut>,
    stiffness: Option<StiffnessOut>,
    #[serde(rename = "loop")]
    loop_: Option<LoopOut>,
}

/// The setpoint the inverter holds, and its verdict on the last one it was sent.
#[derive(Debug, Serialize)]
struct SetpointOut {
    theta_j: f64,
    stiffness: f64,
    last_id: u64,
    last_accepted: bool,
    last_reason: &'static str,
    feasible_min: f64,
    feasible_max: f64,
}

/// Joint stiffness, N m/rad: each estimate (None when not valid) and the simulator's truth.
#[derive(Debug, Serialize)]
struct StiffnessOut {
    force_model: Option<f64>,
    position_model: Option<f64>,
    online: Option<f64>,
    truth: Option<f64>,
}

/// The control loop's health, from vsj-io.
#[derive(Debug, Serialize)]
struct LoopOut {
    rate_hz: f64,
    latency_p50_us: f64,
    latency_p99_us: f64,
    deadline_misses: u64,
    cycles: u64,
    hold: bool,
    active_controller_id: u64,
}

#[derive(Debug, Serialize)]
struct NodeOut {
    name: String,
    pid: Option<u32>,
}

#[derive(Debug, Serialize)]
struct SensorsOut {
    seq: u64,
    rig_time_s: f64,
    theta_j: f64,
    omega_j: f64,
    theta_a: f64,
    theta_b: f64,
    omega_a: f64,
    omega_b: f64,
    force_a: f64,
    force_b: f64,
    torque_a: f64,
    torque_b: f64,
    rig_flags: u32,
    io_flags: u32,
    hold_active: bool,
    motors_enabled: bool,
    controller_lost: bool,
    torque_clamped: bool,
}

#[derive(Debug, Serialize)]
struct IoOut {
    port: &'static str,
    rate_hz: f64,
    hold: bool,
    frames_ok: u64,
    crc_errors: u64,
    resyncs: u64,
    decode_errors: u64,
    deadline_misses: u64,
    cycles: u64,
    active_controller_id: u64,
    latency_p50_s: f64,
    latency_p99_s: f64,
}

#[derive(Debug, Serialize)]
struct ProcessOut {
    name: String,
    pid: u32,
    state: &'static str,
    restarts: u32,
    role: &'static str,
    health: Option<&'static str>,
    last_exit: Option<String>,
    log: String,
}

#[derive(Debug, Serialize)]
struct TruthOut {
    seq: u64,
    theta_j: f64,
    omega_j: f64,
    stiffness: f64,
    damping: f64,
    theta_a: f64,
    theta_b: f64,
    omega_a: f64,
    omega_b: f64,
    torque_a: f64,
    torque_b: f64,
    tau_e: f64,
    motor_a_enabled: bool,
    motor_b_enabled: bool,
    watchdog_tripped: bool,
}

pub fn status(instance: &Instance, out: Output) -> anyhow::Result<()> {
    // Nodes before opening our own: an instance with no live node is not running.
    let nodes: Vec<NodeOut> = vsj_bus::list_nodes(instance)
        .unwrap_or_default()
        .into_iter()
        .filter(|n| n.state == NodeLiveness::Alive)
        .map(|n| NodeOut {
            name: n.name,
            pid: n.pid,
        })
        .collect();
    if nodes.is_empty() {
        anyhow::bail!(
            "nothing is running in instance {instance} (no live vsj process; start a stack with `vsj up`, \
             or pick the instance with --instance)"
        );
    }
    let has = |name: &str| nodes.iter().any(|n| n.name == name);
    let (want_io, want_table, want_truth) = (has("vsj-io"), has(vsj_launch::LAUNCHER_NODE), has("vsj-rig-sim"));

    let bus = Bus::open(instance, "vsj-status")?;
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
            break;
        }
        if bus.sleep(Duration::from_millis(20)) == WaitOutcome::Interrupted {
            break;
        }
    }

    let report = StatusOut {
        instance: instance.to_string(),
        nodes: nodes
            .into_iter()
            .filter(|n| n.pid != Some(std::process::id()))
            .collect(),
        sensors: s.map(sensors_out),
        io: i.map(io_out),
        launcher_pid: t.map(|t: ProcessTable| t.launcher_pid),
        processes: t.map(|t| {
            t.processes()
                .iter()
                .map(|e| process_out(instance, e, &healths))
                .collect()
        }),
        truth: tr.map(truth_out),
        setpoint: sp.map(|p: SetpointStatus| SetpointOut {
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
            StiffnessOut {
                force_model: valid(StiffnessEstimate::FORCE_MODEL_VALID, e.force_model),
                position_model: valid(StiffnessEstimate::POSITION_MODEL_VALID, e.position_model),
                online: valid(StiffnessEstimate::ONLINE_VALID, e.online),
                truth: tr.map(|t: SimTruth| t.stiffness),
            }
        }),
        loop_: i.map(|i: IoStatus| LoopOut {
            rate_hz: i.rate_hz,
            latency_p50_us: i.latency_p50_ns as f64 * 1e-3,
            latency_p99_us: i.latency_p99_ns as f64 * 1e-3,
            deadline_misses: i.deadline_misses,
            cycles: i.cycles,
            hold: i.hold_active != 0,
            active_controller_id: i.active_controller_id,
        }),
    };
    out.emit(&report, || text(&report))
}

fn sensors_out(s: SensorSample) -> SensorsOut {
    SensorsOut {
        seq: s.seq,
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
        io_flags: s.io_flags,
        hold_active: s.has_io_flag(SensorSample::HOLD_ACTIVE),
        motors_enabled: s.has_io_flag(SensorSample::MOTORS_ENABLED),
        controller_lost: s.has_io_flag(SensorSample::CONTROLLER_LOST),
        torque_clamped: s.has_io_flag(SensorSample::TORQUE_CLAMPED),
    }
}

fn io_out(s: IoStatus) -> IoOut {
    IoOut {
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
    }
}

fn process_out(instance: &Instance, e: &ProcessEntry, healths: &[Health]) -> ProcessOut {
    // The launcher's own view of the child's health, else a report seen here.
    let health = if e.health != ProcessEntry::NO_HEALTH {
        Some(e.health)
    } else {
        healths.iter().find(|h| e.pid != 0 && h.pid == e.pid).map(|h| h.state)
    };
    let last_exit = e.last_exit_description();
    ProcessOut {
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

fn truth_out(s: SimTruth) -> TruthOut {
    TruthOut {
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

const NO_DATA: &str = "no data";

fn yes_no(b: bool) -> &'static str {
    if b { "yes" } else { "no" }
}

fn text(r: &StatusOut) -> String {
    let mut o = String::new();
    let _ = write!(o, "instance    {}", r.instance);
    if let Some(pid) = r.launcher_pid {
        let _ = write!(o, "  (vsj up, pid {pid})");
    }
    o.push('\n');

    match &r.processes {
        None => {
            let _ = writeln!(
                o,
                "processes   {NO_DATA} (no launcher; live nodes: {})",
                r.nodes
                    .iter()
                    .map(|n| format!("{} {}", n.name, n.pid.map_or("?".into(), |p| p.to_string())))
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        }
        Some(ps) => {
            let w = ps.iter().map(|p| p.name.len()).max().unwrap_or(4).max(4);
            let _ = writeln!(
                o,
                "processes   {:<w$}  {:<10}  {:>7}  {:>8}  {:<8}  log",
                "name", "state", "pid", "restarts", "health"
            );
            for p in ps {
                let pid = if p.pid == 0 { "-".to_owned() } else { p.pid.to_string() };
                let mut state = p.state.to_owned();
                if p.state == "failed" {
                    state = "FAILED".to_owned();
                }
                let _ = write!(
                    o,
                    "            {:<w$}  {:<10}  {:>7}  {:>8}  {:<8}  {}",
                    p.name,
                    state,
                    pid,
                    p.restarts,
                    p.health.unwrap_or("-"),
                    p.log
                );
                if let Some(exit) = &p.last_exit
                    && p.state != "running"
                {
                    let _ = write!(o, "  (last: {exit})");
                }
                o.push('\n');
            }
        }
    }

    match &r.sensors {
        None => {
            let _ = writeln!(o, "sensors     {NO_DATA}");
        }
        Some(s) => {
            let _ = writeln!(o, "sensors     seq {}   rig time {:.3} s", s.seq, s.rig_time_s);
            let _ = writeln!(
                o,
                "  joint     theta_j {:+9.4} rad ({:+7.2} deg)   omega_j {:+8.4} rad/s",
                s.theta_j,
                s.theta_j.to_degrees(),
                s.omega_j
            );
            for (m, th, om, f, tq) in [
                ("A", s.theta_a, s.omega_a, s.force_a, s.torque_a),
                ("B", s.theta_b, s.omega_b, s.force_b, s.torque_b),
            ] {
                let _ = writeln!(
                    o,
                    "  motor {m}   theta   {th:+9.3} rad              omega   {om:+8.3} rad/s   force {f:8.3} N   torque {tq:+7.4} N m"
                );
            }
            let _ = writeln!(
                o,
                "  flags     motors enabled {}, hold {}, controller lost {}, torque clamped {}   (io 0x{:x}, rig 0x{:x})",
                yes_no(s.motors_enabled),
                yes_no(s.hold_active),
                yes_no(s.controller_lost),
                yes_no(s.torque_clamped),
                s.io_flags,
                s.rig_flags
            );
        }
    }

    match &r.io {
        None => {
            let _ = writeln!(o, "io          {NO_DATA}");
        }
        Some(i) => {
            let _ = writeln!(
                o,
                "io          port {}   rate {:.1} Hz   hold {}   active controller {}",
                i.port,
                i.rate_hz,
                yes_no(i.hold),
                i.active_controller_id
            );
            let _ = writeln!(
                o,
                "  frames    {} ok, {} crc errors, {} resyncs, {} decode errors; {} cycles, {} deadline misses",
                i.frames_ok, i.crc_errors, i.resyncs, i.decode_errors, i.cycles, i.deadline_misses
            );
            let _ = writeln!(
                o,
                "  latency   p50 {:.1} us   p99 {:.1} us (frame in to command out, last 1-2 s)",
                i.latency_p50_s * 1e6,
                i.latency_p99_s * 1e6
            );
        }
    }

    match &r.setpoint {
        None => {
            let _ = writeln!(o, "setpoint    {NO_DATA}");
        }
        Some(p) => {
            let _ = writeln!(
                o,
                "setpoint    theta_j {:+7.2} deg   stiffness {:.3} N m/rad   (last request {}: {}, feasible {:.3}..{:.3} N m/rad)",
                p.theta_j.to_degrees(),
                p.stiffness,
                p.last_id,
                if p.last_accepted {
                    "accepted".to_string()
                } else {
                    format!("rejected, {}", p.last_reason)
                },
                p.feasible_min,
                p.feasible_max
            );
        }
    }
    match &r.stiffness {
        None => {
            let _ = writeln!(o, "stiffness   {NO_DATA}");
        }
        Some(k) => {
            let f = |v: Option<f64>| v.map_or("invalid".to_string(), |v| format!("{v:.3}"));
            let _ = writeln!(
                o,
                "stiffness   force model {}   position model {}   online {}   truth {}   (N m/rad)",
                f(k.force_model),
                f(k.position_model),
                f(k.online),
                k.truth.map_or("-".to_string(), |v| format!("{v:.3}"))
            );
        }
    }

    match &r.truth {
        None => {
            let _ = writeln!(o, "truth       {NO_DATA}");
        }
        Some(t) => {
            let _ = writeln!(
                o,
                "truth       seq {}   theta_j {:+9.4} rad ({:+7.2} deg)   stiffness {:.4} N m/rad   tau_e {:+.4} N m",
                t.seq,
                t.theta_j,
                t.theta_j.to_degrees(),
                t.stiffness,
                t.tau_e
            );
            let _ = writeln!(
                o,
                "  motors    A {} {:+9.3} rad, B {} {:+9.3} rad   watchdog tripped {}",
                if t.motor_a_enabled { "on " } else { "off" },
                t.theta_a,
                if t.motor_b_enabled { "on " } else { "off" },
                t.theta_b,
                yes_no(t.watchdog_tripped)
            );
        }
    }
    o
}
