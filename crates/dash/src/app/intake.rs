//! Folding one [`Snapshot`] of bus data into the state: the newest samples, the
//! setpoint in effect and the inverter's verdicts, serial-port and hold transitions,
//! health reports, and whether the stack is live at all.

use vsj_bus::{HealthState, PortState, SensorSample, SetpointReason};

use super::{ActiveSetpoint, App, Link, STALE_AFTER_NS, SendState, Severity, Snapshot, tidy};

/// A health report older than this is from a process that went away.
pub const HEALTH_STALE_NS: u64 = 2_000_000_000;
/// Recent setpoints remembered to describe their verdicts.
const RECENT_SETPOINTS: usize = 32;

impl App {
    pub(super) fn fold_streams(&mut self, snap: &Snapshot) {
        if let Some(r) = snap.references.last() {
            self.reference = Some(*r);
            self.dirty = true;
        }
        if let Some(t) = snap.truth.last() {
            self.truth = Some((*t, snap.now_ns));
            self.dirty = true;
        }
        if let Some(k) = snap.stiffness.last() {
            self.stiffness = Some(*k);
            self.dirty = true;
        }
        for s in &snap.sensors {
            // Controller swaps, seen per cycle.
            if self.controller != Some(s.controller_id) {
                let old = self.controller.replace(s.controller_id);
                self.controller_changed(old, s.controller_id);
            }
            self.record_point(s, snap.now_ns);
        }
        if let Some(s) = snap.sensors.last() {
            let hold = s.has_io_flag(SensorSample::HOLD_ACTIVE);
            if self.hold != Some(hold) {
                let was = self.hold.replace(hold);
                if was.is_some() || hold {
                    self.hold_changed(hold);
                }
            }
            self.sensor = Some(*s);
            self.last_sensor_ns = Some(snap.now_ns);
            self.dirty = true;
        }
    }

    pub(super) fn fold_io(&mut self, snap: &Snapshot) {
        let Some(new) = snap.io.last().copied() else { return };
        if let Some(old) = self.io
            && old.port_state != new.port_state
        {
            let name = PortState::name_of(new.port_state);
            match new.port_state() {
                Ok(PortState::Connected) => self.log(Severity::Info, "serial port recovered (connected)".to_owned()),
                Ok(PortState::Lost) => self.log(Severity::Error, "serial port lost (no valid frame)".to_owned()),
                _ => self.log(Severity::Warn, format!("serial port {name}")),
            }
        } else if self.io.is_none() && new.port_state != PortState::Connected.code() {
            let name = PortState::name_of(new.port_state);
            self.log(Severity::Warn, format!("serial port {name}"));
        }
        if self.hold.is_none() && self.io.is_some_and(|o| o.hold_active != new.hold_active) {
            // No sensor samples to tell: go by the status report.
            self.hold_changed(new.hold_active != 0);
        }
        self.fold_safety(self.io, &new);
        self.io = Some(new);
        self.dirty = true;
    }

    pub(super) fn fold_health(&mut self, snap: &Snapshot) {
        for h in &snap.health {
            match self.health.iter_mut().find(|(o, _)| o.pid == h.pid) {
                Some((o, seen)) => {
                    if o.state != h.state && h.state == HealthState::Fault.code() {
                        let (name, pid) = (h.name_str().to_owned(), h.pid);
                        *o = *h;
                        *seen = snap.now_ns;
                        self.log(Severity::Error, format!("{name} (pid {pid}) reports a fault"));
                        continue;
                    }
                    *o = *h;
                    *seen = snap.now_ns;
                }
                None => {
                    if h.state == HealthState::Fault.code() {
                        self.log(
                            Severity::Error,
                            format!("{} (pid {}) reports a fault", h.name_str(), h.pid),
                        );
                    }
                    self.health.push((*h, snap.now_ns));
                }
            }
            self.dirty = true;
        }
        let now = snap.now_ns;
        let before = self.health.len();
        self.health
            .retain(|(_, seen)| now.saturating_sub(*seen) <= HEALTH_STALE_NS);
        if self.health.len() != before {
            self.dirty = true;
        }
    }

    pub(super) fn fold_setpoints(&mut self, snap: &Snapshot) {
        for sp in &snap.setpoints {
            if self.recent_setpoints.iter().any(|o| o.id == sp.id) {
                continue;
            }
            if self.recent_setpoints.len() >= RECENT_SETPOINTS {
                self.recent_setpoints.pop_front();
            }
            self.recent_setpoints.push_back(*sp);
            if self.active.is_none_or(|a| !a.confirmed) {
                self.active = Some(ActiveSetpoint {
                    theta_j: sp.theta_j,
                    stiffness: sp.stiffness,
                    feasible: None,
                    confirmed: false,
                });
            }
            if let Some(c) = &mut self.control {
                c.tau_e = sp.tau_e;
            }
            self.dirty = true;
        }
        for st in &snap.setpoint_status {
            // A verdict with the same content as one shown is a replay (topic history
            // after a re-subscribe, the inverter re-offering its initial setpoint).
            let key = (
                st.setpoint_id,
                st.active_theta_j.to_bits(),
                st.active_stiffness.to_bits(),
                st.reason,
                st.accepted,
            );
            if self.answered.contains(&key) {
                continue;
            }
            if self.answered.len() >= RECENT_SETPOINTS {
                self.answered.pop_front();
            }
            self.answered.push_back(key);
            self.active = Some(ActiveSetpoint {
                theta_j: st.active_theta_j,
                stiffness: st.active_stiffness,
                feasible: Some((st.feasible_min, st.feasible_max)),
                confirmed: true,
            });
            let requested = self.recent_setpoints.iter().find(|s| s.id == st.setpoint_id).map(|s| {
                format!(
                    "{:+.1} deg, {:.2} N m/rad",
                    tidy(s.theta_j.to_degrees(), 1),
                    s.stiffness
                )
            });
            let reason = SetpointReason::name_of(st.reason);
            if st.setpoint_id == 0 {
                // No setpoint received yet: the inverter offers the one it starts with.
                let what = format!(
                    "{:+.1} deg, {:.2} N m/rad",
                    tidy(st.active_theta_j.to_degrees(), 1),
                    st.active_stiffness
                );
                self.log_at(
                    st.stamp_ns,
                    Severity::Info,
                    format!("inverter holds its initial setpoint {what}"),
                );
            } else if st.is_accepted() {
                let what = requested.unwrap_or_else(|| {
                    format!(
                        "{:+.1} deg, {:.2} N m/rad",
                        tidy(st.active_theta_j.to_degrees(), 1),
                        st.active_stiffness
                    )
                });
                self.log_at(st.stamp_ns, Severity::Info, format!("setpoint accepted: {what}"));
            } else {
                let asked = requested.map(|r| format!(" (asked {r})")).unwrap_or_default();
                self.log_at(
                    st.stamp_ns,
                    Severity::Warn,
                    format!(
                        "setpoint rejected: {reason}; feasible {:.2}..{:.2} N m/rad{asked}",
                        st.feasible_min, st.feasible_max
                    ),
                );
            }
            if let Some(c) = &mut self.control {
                let mine = match c.send {
                    SendState::Waiting { id, .. } => id == st.setpoint_id,
                    _ => false,
                };
                if mine {
                    c.send = if st.is_accepted() {
                        SendState::Accepted { id: st.setpoint_id }
                    } else {
                        SendState::Rejected {
                            id: st.setpoint_id,
                            reason,
                            feasible: (st.feasible_min, st.feasible_max),
                        }
                    };
                }
            }
            self.dirty = true;
        }
    }

    pub(super) fn fold_link(&mut self, snap: &Snapshot) {
        let now = snap.now_ns;
        let link = match self.last_sensor_ns {
            None => Link::Waiting,
            Some(t) if now.saturating_sub(t) > STALE_AFTER_NS => Link::Stale { last_ns: t },
            Some(_) => Link::Live,
        };
        let was = self.link;
        if std::mem::discriminant(&was) != std::mem::discriminant(&link) {
            match (was, link) {
                (Link::Waiting, Link::Live) => {
                    let seq = self.sensor.map_or(0, |s| s.seq);
                    self.log(Severity::Info, format!("stack running (seq {seq})"));
                }
                (Link::Stale { .. }, Link::Live) => {
                    let seq = self.sensor.map_or(0, |s| s.seq);
                    self.log(Severity::Info, format!("stack back (seq {seq})"));
                }
                (_, Link::Stale { .. }) => {
                    self.log(
                        Severity::Error,
                        "stack not running: no sensor sample for 1 s".to_owned(),
                    );
                    // Whatever comes next is a new run: report its first state afresh.
                    self.hold = None;
                    self.controller = None;
                }
                _ => {}
            }
            self.dirty = true;
        }
        self.link = link;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::app::fixtures::{MS, sensor, snap};
    use crate::app::{AppConfig, LogEntry};
    use vsj_bus::{JointSetpoint, SetpointStatus};

    #[test]
    fn stale_after_one_second_and_back() {
        let mut app = App::new(AppConfig::default());
        app.update(snap(1_000 * MS));
        assert_eq!(app.link, Link::Waiting);
        let mut s = snap(1_010 * MS);
        s.sensors.push(sensor(1, 1_009 * MS, 1.0));
        app.update(s);
        assert_eq!(app.link, Link::Live);
        app.update(snap(1_900 * MS));
        assert_eq!(app.link, Link::Live);
        app.update(snap(2_100 * MS));
        assert!(matches!(app.link, Link::Stale { .. }));
        let mut s = snap(5_000 * MS);
        s.sensors.push(sensor(2, 4_999 * MS, 1.0));
        app.update(s);
        assert_eq!(app.link, Link::Live);
        let texts: Vec<&str> = app.events.iter().map(|e| e.text.as_str()).collect();
        let pos = |p: &str| texts.iter().position(|t| t.starts_with(p));
        assert!(pos("stack back").is_some(), "{texts:?}");
        assert!(pos("stack back") < pos("stack not running"), "newest first: {texts:?}");
    }

    #[test]
    fn rejected_setpoint_is_logged_with_reason_and_range_once() {
        let mut app = App::new(AppConfig::default());
        let mut s = snap(10 * MS);
        s.setpoints.push(JointSetpoint {
            id: 42,
            theta_j: 20f64.to_radians(),
            stiffness: 0.2,
            ..JointSetpoint::default()
        });
        let st = SetpointStatus {
            setpoint_id: 42,
            feasible_min: 0.8,
            feasible_max: 6.2,
            reason: SetpointReason::BelowFloor.code(),
            accepted: 0,
            ..SetpointStatus::default()
        };
        s.setpoint_status.push(st);
        app.update(s);
        let mut s = snap(20 * MS);
        s.setpoint_status.push(st); // history replay after a re-subscribe
        app.update(s);
        let rejected: Vec<&LogEntry> = app.events.iter().filter(|e| e.text.contains("rejected")).collect();
        assert_eq!(rejected.len(), 1);
        assert_eq!(rejected[0].count, 1);
        assert!(rejected[0].text.contains("below-floor"), "{}", rejected[0].text);
        assert!(rejected[0].text.contains("0.80..6.20"), "{}", rejected[0].text);
        assert!(rejected[0].text.contains("+20.0 deg"), "{}", rejected[0].text);
    }
}
