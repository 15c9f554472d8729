//! The text of a [`StatusSnapshot`], as `vsj status` prints it without `--json`.

use std::fmt::Write as _;

use super::StatusSnapshot;
use crate::safety;

const NO_DATA: &str = "no data";

fn yes_no(b: bool) -> &'static str {
    if b { "yes" } else { "no" }
}

fn names_or_none(names: &[String]) -> String {
    if names.is_empty() {
        "none".to_owned()
    } else {
        names.join("|")
    }
}

impl StatusSnapshot {
    /// The snapshot for a person: one block per part, `no data` for a missing one;
    /// angles in rad and deg, stiffness in N m/rad, latency in µs. Once the link is gone
    /// the live values say `stale: no frame for 3.2 s` instead of passing for current.
    #[must_use]
    pub fn text(&self) -> String {
        let r = self;
        let mut o = String::new();
        let _ = write!(o, "instance    {}", r.instance);
        if let Some(pid) = r.launcher_pid {
            let _ = write!(o, "  (vsj up, pid {pid})");
        }
        o.push('\n');
        if let Some(rp) = &r.replay {
            let _ = writeln!(
                o,
                "replay      of {} (vsj replay, pid {}): recorded data, no rig",
                rp.file.as_deref().unwrap_or("an unknown recording"),
                rp.pid.map_or("?".to_owned(), |p| p.to_string())
            );
        }
        if let Some(rf) = &r.rig_file {
            let _ = writeln!(
                o,
                "rig file    {}{}",
                rf.path,
                rf.calibrated
                    .as_deref()
                    .map_or(String::new(), |at| format!("  (calibrated by vsj calibrate, {at} UTC)"))
            );
        }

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
                let restarts = s
                    .rig_restarts
                    .map(|n| format!(" (rig restarts {n})"))
                    .unwrap_or_default();
                let stale = match r.stale_reason.as_deref() {
                    Some(why) if s.stale => format!("stale: {why}; last sample, not current: "),
                    _ => String::new(),
                };
                let _ = writeln!(
                    o,
                    "sensors     {stale}seq {}{restarts}   rig time {:.3} s",
                    s.seq, s.rig_time_s
                );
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
                    "  flags     motors enabled {}, hold {}, controller lost {}, torque clamped {}, readings valid {}",
                    yes_no(s.motors_enabled),
                    yes_no(s.hold_active),
                    yes_no(s.controller_lost),
                    yes_no(s.torque_clamped),
                    yes_no(s.readings_valid),
                );
                let _ = writeln!(o, "  rig       {}", names_or_none(&s.rig_flag_names));
                let _ = writeln!(o, "  io        {}", names_or_none(&s.io_flag_names));
            }
        }

        match &r.io {
            None => {
                let _ = writeln!(o, "io          {NO_DATA}");
            }
            Some(i) => {
                let _ = writeln!(
                    o,
                    "io          port {}   safety {}   hold {}   active controller {}",
                    i.port,
                    i.safety,
                    yes_no(i.hold),
                    i.active_controller_id
                );
                if let Some(hint) = i.safety_state.and_then(safety::safety_hint) {
                    let action = if i.awaits_arm { "; run `vsj arm`" } else { "" };
                    let _ = writeln!(o, "  note      {hint}{action}");
                }
                let expected = if i.expected_rate_hz > 0.0 {
                    format!("expected {:.1} Hz", i.expected_rate_hz)
                } else {
                    "expected rate not stated".to_owned()
                };
                let stale = if i.stale {
                    r.stale_reason.as_deref().map(|why| format!("stale: {why}"))
                } else {
                    None
                };
                match &stale {
                    Some(label) => {
                        let _ = writeln!(o, "  rate      {label} (last measured {:.1} Hz; {expected})", i.rate_hz);
                    }
                    None => {
                        let _ = write!(o, "  rate      {:.1} Hz ({expected})", i.rate_hz);
                        if let Some(off) = safety::rate_off(i.rate_hz, i.expected_rate_hz) {
                            let _ = write!(
                                o,
                                "   WARNING: {:.1} % off the expected rate (more than {:.0} %)",
                                off * 100.0,
                                safety::RATE_TOLERANCE * 100.0
                            );
                        }
                        o.push('\n');
                    }
                }
                match &stale {
                    Some(label) => {
                        let _ = writeln!(o, "  latency   {label}");
                    }
                    None => {
                        let _ = writeln!(
                            o,
                            "  latency   p50 {:.1} us   p99 {:.1} us (frame in to command out, last 1-2 s)",
                            i.latency_p50_s * 1e6,
                            i.latency_p99_s * 1e6
                        );
                    }
                }
                let age = i
                    .last_frame_age_s
                    .map_or("no frame yet".to_owned(), |a| format!("last frame {a:.3} s ago"));
                let _ = writeln!(o, "  rig       {}   ({age})", names_or_none(&i.rig_flag_names));
                let _ = writeln!(
                    o,
                    "  frames    {} ok, {} crc errors, {} resyncs, {} decode errors; {} cycles, {} deadline misses",
                    i.frames_ok, i.crc_errors, i.resyncs, i.decode_errors, i.cycles, i.deadline_misses
                );
                let _ = writeln!(
                    o,
                    "  link      {} seq gaps, {} rx errors, {} rejected commands, {} stale frames, {} late answers, \
                     {} rig restarts",
                    i.seq_gaps, i.rx_errors, i.commands_rejected, i.stale_frames, i.late_answers, i.rig_restarts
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
                let f = |v: Option<f64>, sd: Option<f64>| match (v, sd) {
                    (Some(v), Some(sd)) => format!("{v:.3} ± {sd:.3}"),
                    (Some(v), None) => format!("{v:.3}"),
                    (None, _) => "invalid".to_string(),
                };
                let online = match k.online {
                    Some(_) => f(k.online, k.online_std),
                    None => format!("invalid ({})", k.online_state),
                };
                let _ = writeln!(
                    o,
                    "stiffness   force model {}   position model {}   online {}   truth {}   (N m/rad, ± 1 sigma)",
                    f(k.force_model, k.force_model_std),
                    f(k.position_model, k.position_model_std),
                    online,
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
}

#[cfg(test)]
mod tests {
    use super::super::tests::{NOW, instance, nodes, samples};
    use super::super::{Samples, assemble};

    #[test]
    fn every_part_has_its_block() {
        let i = instance();
        let log = vsj_launch::log_file(&i, "io").display().to_string();
        let expected = [
            "instance    status-test  (vsj up, pid 41)",
            "processes   name  state           pid  restarts  health    log",
            "            io    running          42         0  active    LOG",
            "sensors     seq 1234 (rig restarts 0)   rig time 2.500 s",
            "  joint     theta_j   +0.2500 rad ( +14.32 deg)   omega_j  +0.0000 rad/s",
            "  motor A   theta      +0.000 rad              omega     +0.000 rad/s   force    3.500 N   torque +0.0000 N m",
            "  motor B   theta      +0.000 rad              omega     +0.000 rad/s   force    0.000 N   torque +0.0000 N m",
            "  flags     motors enabled yes, hold no, controller lost no, torque clamped no, readings valid yes",
            "  rig       MOTOR_A_ENABLED|MOTOR_B_ENABLED",
            "  io        MOTORS_ENABLED",
            "io          port connected   safety normal   hold no   active controller 0",
            "  rate      1000.0 Hz (expected 1000.0 Hz)",
            "  latency   p50 42.0 us   p99 99.0 us (frame in to command out, last 1-2 s)",
            "  rig       MOTOR_A_ENABLED|MOTOR_B_ENABLED   (last frame 0.002 s ago)",
            "  frames    0 ok, 0 crc errors, 0 resyncs, 0 decode errors; 5000 cycles, 0 deadline misses",
            "  link      0 seq gaps, 0 rx errors, 0 rejected commands, 0 stale frames, 0 late answers, 0 rig \
             restarts",
            "setpoint    theta_j  +28.65 deg   stiffness 2.000 N m/rad   (last request 7: accepted, feasible \
             0.500..6.000 N m/rad)",
            "stiffness   force model 1.900 ± 0.004   position model invalid   online invalid (not-excited)   truth 2.000   (N m/rad, ± 1 sigma)",
            "truth       seq 1234   theta_j   +0.0000 rad (  +0.00 deg)   stiffness 2.0000 N m/rad   tau_e +0.0000 N m",
            "  motors    A on     +0.000 rad, B off    +0.000 rad   watchdog tripped no",
            "",
        ]
        .join("\n");
        assert_eq!(
            assemble(&i, nodes(), samples(), NOW).text(),
            expected.replace("LOG", &log)
        );
    }

    #[test]
    fn a_stack_without_launcher_or_data_says_no_data() {
        let text = assemble(&instance(), nodes(), Samples::default(), NOW).text();
        let expected = [
            "instance    status-test",
            "processes   no data (no launcher; live nodes: vsj-io 42)",
            "sensors     no data",
            "io          no data",
            "setpoint    no data",
            "stiffness   no data",
            "truth       no data",
            "",
        ]
        .join("\n");
        assert_eq!(text, expected);
    }
}
