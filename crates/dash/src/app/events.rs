//! The event log: entries newest first, identical ones merged with a count, and the
//! lines for transitions that need memory (a hold that flaps, a controller swap).

use super::{App, short_id};

/// Entries kept in the event log.
pub const EVENT_CAPACITY: usize = 200;
/// A hold shorter than this is logged as one "briefly" line.
pub const BRIEF_HOLD_NS: u64 = 1_000_000_000;
/// The event-log text of a hold that engaged.
const HOLD_ENGAGED: &str = "hold engaged (vsj-io applies its hold law)";

/// Kind of an event-log entry, for its colour.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Severity {
    /// Normal operation (swaps, accepted setpoints, recoveries).
    Info,
    /// Worth a look (hold engaged, restarts, rejected setpoints).
    Warn,
    /// Something is broken (port lost, a process failed, stack gone).
    Error,
}

/// One line of the event log.
#[derive(Debug, Clone, PartialEq)]
pub struct LogEntry {
    /// Wall clock, ms since the Unix epoch.
    pub wall_ms: u64,
    /// How serious.
    pub severity: Severity,
    /// What happened.
    pub text: String,
    /// How many times in a row it happened (identical consecutive entries merge).
    pub count: u32,
}

impl LogEntry {
    /// `HH:MM:SS` of [`LogEntry::wall_ms`], UTC (the time zone of the process logs).
    #[must_use]
    pub fn clock(&self) -> String {
        clock_utc(self.wall_ms)
    }
}

/// `HH:MM:SS` in UTC of a Unix time in ms.
#[must_use]
pub fn clock_utc(wall_ms: u64) -> String {
    let s = (wall_ms / 1000) % 86_400;
    format!("{:02}:{:02}:{:02}", s / 3600, (s / 60) % 60, s % 60)
}

impl App {
    /// Logs a hold transition. A hold released within [`BRIEF_HOLD_NS`] replaces its
    /// "engaged" line with one "hold engaged briefly", so a flapping hold is one line
    /// with a count instead of a screenful.
    pub(super) fn hold_changed(&mut self, hold: bool) {
        if hold {
            self.hold_since_ns = self.now_ns;
            self.log(Severity::Warn, HOLD_ENGAGED.to_owned());
            return;
        }
        let brief = self.now_ns.saturating_sub(self.hold_since_ns) < BRIEF_HOLD_NS;
        if brief && self.events.front().is_some_and(|e| e.text == HOLD_ENGAGED) {
            if let Some(top) = self.events.front_mut() {
                top.count -= 1;
                if top.count == 0 {
                    self.events.pop_front();
                }
            }
            self.log(Severity::Warn, "hold engaged briefly".to_owned());
        } else {
            self.log(Severity::Info, "hold released".to_owned());
        }
    }

    pub(super) fn controller_changed(&mut self, old: Option<u64>, new: u64) {
        let name = |app: &App, id: u64| -> String {
            app.health
                .iter()
                .find(|(h, _)| h.controller_id == id && id != 0)
                .map(|(h, _)| format!(" ({})", h.name_str()))
                .unwrap_or_default()
        };
        match (old, new) {
            (None, 0) => {}
            (None, id) => {
                let n = name(self, id);
                self.log(Severity::Info, format!("controller {} active{n}", short_id(id)));
            }
            (Some(_), 0) => self.log(Severity::Warn, "no active controller (vsj-io holds)".to_owned()),
            (Some(0), id) => {
                let n = name(self, id);
                self.log(Severity::Info, format!("controller {} active{n}", short_id(id)));
            }
            (Some(a), b) => {
                let (na, nb) = (name(self, a), name(self, b));
                self.log(
                    Severity::Info,
                    format!("swap: controller {}{na} -> {}{nb}", short_id(a), short_id(b)),
                );
            }
        }
    }

    /// Adds an event that happened at monotonic time `stamp_ns` (a sample's stamp):
    /// its wall time is reckoned back from the snapshot's clocks, so an old sample
    /// replayed from a topic's history shows when it happened, not when it was read.
    pub fn log_at(&mut self, stamp_ns: u64, severity: Severity, text: String) {
        let age_ms = self.now_ns.checked_sub(stamp_ns).map(|d| d / 1_000_000);
        self.log(severity, text);
        if let (Some(age_ms), Some(top)) = (age_ms, self.events.front_mut())
            && stamp_ns != 0
            && age_ms < 86_400_000
        {
            top.wall_ms = self.wall_ms.saturating_sub(age_ms);
        }
    }

    /// Adds an event (merging it into the newest one if identical).
    pub fn log(&mut self, severity: Severity, text: String) {
        self.dirty = true;
        if let Some(top) = self.events.front_mut()
            && top.text == text
            && top.severity == severity
        {
            top.count += 1;
            top.wall_ms = self.wall_ms;
            return;
        }
        if self.events.len() >= EVENT_CAPACITY {
            self.events.pop_back();
        }
        self.events.push_front(LogEntry {
            wall_ms: self.wall_ms,
            severity,
            text,
            count: 1,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::app::AppConfig;
    use crate::app::fixtures::{MS, sensor, snap};
    use vsj_bus::SensorSample;

    #[test]
    fn swap_and_hold_events() {
        let mut app = App::new(AppConfig::default());
        let mut s = snap(10 * MS);
        s.sensors.push(sensor(1, 10 * MS, 0.0));
        app.update(s);
        let mut s = snap(20 * MS);
        let mut x = sensor(2, 20 * MS, 0.0);
        x.controller_id = 9;
        x.io_flags |= SensorSample::HOLD_ACTIVE;
        s.sensors.push(x);
        app.update(s);
        let texts: Vec<&str> = app.events.iter().map(|e| e.text.as_str()).collect();
        assert!(
            texts
                .iter()
                .any(|t| t.starts_with("swap: controller 0007") && t.contains("0009")),
            "{texts:?}"
        );
        assert!(texts.iter().any(|t| t.starts_with("hold engaged")), "{texts:?}");
    }

    #[test]
    fn a_flapping_hold_is_one_line() {
        let mut app = App::new(AppConfig::default());
        let mut t = 10 * MS;
        for i in 0..10 {
            let mut s = snap(t);
            let mut x = sensor(i, t, 0.0);
            if i % 2 == 1 {
                x.io_flags |= SensorSample::HOLD_ACTIVE;
            }
            s.sensors.push(x);
            app.update(s);
            t += 100 * MS;
        }
        let holds: Vec<&LogEntry> = app.events.iter().filter(|e| e.text.starts_with("hold")).collect();
        assert_eq!(holds.len(), 2, "{holds:?}");
        assert_eq!(holds[0].text, HOLD_ENGAGED, "the last one is still on");
        assert_eq!((holds[1].text.as_str(), holds[1].count), ("hold engaged briefly", 4));
    }

    #[test]
    fn clock_is_utc() {
        assert_eq!(clock_utc(0), "00:00:00");
        assert_eq!(clock_utc((13 * 3600 + 4 * 60 + 5) * 1000 + 999), "13:04:05");
    }
}
