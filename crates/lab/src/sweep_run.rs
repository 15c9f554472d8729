//! Running one chirp: the experiment publishes each cycle's motor reference and records
//! what the loop did with it.

use std::path::Path;
use std::time::Duration;

use vsj_bus::{SensorSample, monotonic_ns};
use vsj_control::{JointTarget, MotorAngles};
use vsj_ident::chirp::LogChirp;
use vsj_ident::sweep::fill_gaps;
use vsj_ident::table::Table;

use crate::LabError;
use crate::files::write_table;
use crate::progress::Progress;
use crate::session::Lab;
use crate::sweep::SweepTarget;

/// The rig's frame period the sweeps assume (the stock rigs run at 1 kHz), s.
pub(crate) const SAMPLE_PERIOD_S: f64 = 1e-3;

/// The sweep's recorded signals on a gap-free grid.
pub(crate) struct SweepData {
    pub(crate) t: Vec<f64>,
    pub(crate) u: Vec<f64>,
    pub(crate) y: Vec<f64>,
    pub(crate) theta_a_ref: Vec<f64>,
    pub(crate) theta_b_ref: Vec<f64>,
    pub(crate) theta_a: Vec<f64>,
    pub(crate) theta_b: Vec<f64>,
    pub(crate) theta_j: Vec<f64>,
    pub(crate) torque_a: Vec<f64>,
    pub(crate) torque_b: Vec<f64>,
    pub(crate) clamped: Vec<f64>,
    pub(crate) filled: usize,
    /// The chirp at each sample's time (what was intended; `u` is what the loop used).
    pub(crate) chirp: Vec<f64>,
    /// Cycles in which the controller's answer was not seen within 0.7 ms.
    pub(crate) unanswered: usize,
    /// Cycles whose controller used an older reference than the one meant for them.
    pub(crate) stale: usize,
    /// Cycles where a reference became visible while the controller was reading.
    pub(crate) ambiguous: usize,
    /// Cycles with vsj-io's hold law or a lost controller.
    pub(crate) hold: usize,
    /// Per sample: 1 if vsj-io held or had lost the controller.
    pub(crate) held: Vec<f64>,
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

impl SweepData {
    /// Cycles whose record may not show the linear loop: vsj-io held the motors or had
    /// lost the controller, the motor torque was at its limit, or the controller's answer
    /// was not seen in time (each cycle counted once per cause).
    pub(crate) fn disturbed_cycles(&self) -> usize {
        let flagged = self
            .held
            .iter()
            .zip(&self.clamped)
            .filter(|&(&h, &c)| h > 0.0 || c > 0.0)
            .count();
        flagged + self.unanswered
    }

    /// Cycles at the torque limit.
    pub(crate) fn torque_limit_cycles(&self) -> usize {
        self.clamped.iter().filter(|&&c| c > 0.0).count()
    }
}

/// Runs the chirp: publishes the experiment references, records the signals.
pub(crate) fn run_chirp(
    lab: &mut Lab,
    target: SweepTarget,
    chirp: &LogChirp,
    base: MotorAngles,
    stiffness: f64,
    timing_csv: &Path,
    progress: &mut Progress,
) -> Result<SweepData, LabError> {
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
            let z = joint_angles(0.0).map_err(|source| LabError::Unreachable { theta_j: 0.0, source })?;
            (base.theta_a - z.theta_a, base.theta_b - z.theta_b)
        }
    };
    let inv = lab.inv;
    let reference = move |tau: f64| -> Result<(MotorAngles, (f64, f64)), LabError> {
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
                    .map_err(|source| LabError::Unreachable { theta_j: th, source })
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
    let period = SAMPLE_PERIOD_S;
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
            return Err(LabError::InverterNotStandingAside {
                setpoint_id: r.setpoint_id,
            });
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
    let [seq_col, rx_col, sent_col, visible_col] = timing;
    write_table(
        timing_csv,
        &Table::new()
            .column("seq", "1", seq_col)
            .column("sample_rx", "s", rx_col)
            .column("command_sent", "s", sent_col)
            .column("reference_visible", "s", visible_col),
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
        held: fill(&hl),
        chirp: fill(&chirp_u),
        t: tt,
        filled,
        unanswered,
        stale,
        ambiguous,
    })
}
