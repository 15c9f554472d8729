//! vsj-io's safety state as the dashboard shows it: whether the live values are current,
//! the prominent line under the header ([`Banner`]: motors off and how to arm them, a
//! safety reaction under way, or the arm question), and the events of safety
//! transitions, rig restarts and sequence gaps.

use vsj_bus::{IoStatus, SafetyState};

use super::{App, Severity};
use crate::safety::{self, Freshness};

/// The line under the header, when there is something the operator must see.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Banner {
    /// What it says.
    pub text: String,
    /// How serious ([`Severity::Warn`] for the arm question).
    pub severity: Severity,
    /// It asks a question (`y`/`n`).
    pub question: bool,
}

impl App {
    /// Whether vsj-io's live values (rate, latencies, sensor readings) are current at the
    /// latest snapshot ([`safety::freshness`]).
    #[must_use]
    pub fn freshness(&self) -> Freshness {
        safety::freshness(self.io.as_ref(), self.sensor.map(|s| s.host_rx_ns), self.now_ns)
    }

    /// vsj-io's safety state from its newest status, if known.
    #[must_use]
    pub fn safety_state(&self) -> Option<SafetyState> {
        self.io.and_then(|i| i.safety().ok())
    }

    /// The line under the header: the arm question while it waits for `y`/`n`; else, in a
    /// replay, `replay of FILE (vsj replay, pid N): recorded data, no rig`; else,
    /// when the motors wait for the operator, `motors off: press a to arm (E-stop
    /// released?)` (read-only: `run vsj arm`); else any other safety state than
    /// `normal`, with what it means. The rig's status bits follow by name.
    #[must_use]
    pub fn banner(&self) -> Option<Banner> {
        if let Some(p) = self.prompt {
            return Some(Banner {
                text: p.text().to_owned(),
                severity: Severity::Warn,
                question: true,
            });
        }
        if let Some(r) = &self.replay {
            // Recorded data: the recorded safety state's advice (arm the motors) does
            // not apply; the header and the motors panel still show that state.
            return Some(Banner {
                text: format!("{r}: recorded data, no rig"),
                severity: Severity::Warn,
                question: false,
            });
        }
        let io = self.io?;
        let state = self.safety_state()?;
        let flags = safety::rig_flag_names(io.rig_flags);
        let (text, severity) = if safety::awaits_arm(state) {
            let how = if self.control.is_some() {
                "press a to arm"
            } else {
                "run `vsj arm` to arm"
            };
            (
                format!("motors off: {how} (E-stop released?)   {state}, rig {flags}"),
                Severity::Error,
            )
        } else {
            let hint = safety::safety_hint(state)?;
            let severity = if safety::motors_off(state) && !transitional(state) {
                Severity::Error
            } else {
                Severity::Warn
            };
            (format!("{state}: {hint}   rig {flags}"), severity)
        };
        Some(Banner {
            text,
            severity,
            question: false,
        })
    }

    /// Events of a new vsj-io status against the one before it: safety transitions, rig
    /// restarts, sequence gaps.
    pub(super) fn fold_safety(&mut self, old: Option<IoStatus>, new: &IoStatus) {
        let Some(old) = old else {
            // The first status seen: only a state that needs the operator is news.
            if let Ok(s) = new.safety()
                && s != SafetyState::Normal
                && !transitional(s)
            {
                self.log_safety(s);
            }
            return;
        };
        if old.safety != new.safety {
            match new.safety() {
                Ok(s) => self.log_safety(s),
                Err(e) => self.log(Severity::Warn, format!("safety: {e}")),
            }
        }
        if new.rig_restarts > old.rig_restarts {
            self.log(
                Severity::Warn,
                format!("rig restarted ({} so far; vsj-io's seq continues)", new.rig_restarts),
            );
        }
        if new.seq_gaps > old.seq_gaps {
            // No count in the text: consecutive gaps merge into one line.
            self.log(Severity::Warn, "frames lost (seq gap)".to_owned());
        }
    }

    fn log_safety(&mut self, s: SafetyState) {
        let (severity, text) = match safety::safety_hint(s) {
            None => (Severity::Info, "safety: normal (the controller drives)".to_owned()),
            Some(hint) => {
                let severity = if transitional(s) {
                    Severity::Info
                } else if safety::motors_off(s) {
                    Severity::Error
                } else {
                    Severity::Warn
                };
                (severity, format!("safety: {s} - {hint}"))
            }
        };
        self.log(severity, text);
    }
}

/// States every start and every re-enable passes through: no alarm.
fn transitional(s: SafetyState) -> bool {
    matches!(
        s,
        SafetyState::Disarmed | SafetyState::CheckingLink | SafetyState::Reenabling | SafetyState::Stopping
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::app::fixtures::{MS, sensor, snap};
    use crate::app::{Action, AppConfig};
    use vsj_bus::PortState;
    use vsj_wire::StatusFlags;

    fn io(safety: SafetyState, rig_flags: StatusFlags, now_ns: u64) -> IoStatus {
        IoStatus {
            safety: safety.code(),
            rig_flags: rig_flags.bits(),
            port_state: PortState::Connected.code(),
            last_frame_ns: now_ns - MS,
            ..IoStatus::default()
        }
    }

    fn app_in(control: bool, state: SafetyState) -> App {
        let mut app = App::new(AppConfig {
            control,
            ..AppConfig::default()
        });
        let mut s = snap(100 * MS);
        s.sensors.push(sensor(1, 99 * MS, 0.0));
        s.io.push(io(SafetyState::Normal, StatusFlags::EMPTY, 100 * MS));
        app.update(s);
        let mut s = snap(200 * MS);
        s.sensors.push(sensor(2, 199 * MS, 0.0));
        s.io.push(io(state, StatusFlags::ESTOP | StatusFlags::DISARMED, 200 * MS));
        app.update(s);
        app
    }

    #[test]
    fn an_estop_says_how_to_arm() {
        let app = app_in(true, SafetyState::Estop);
        let b = app.banner().unwrap_or_else(|| panic!("no banner"));
        assert_eq!(
            b.text,
            "motors off: press a to arm (E-stop released?)   e-stop, rig ESTOP|DISARMED"
        );
        assert_eq!(b.severity, Severity::Error);
        assert!(app.events[0].text.starts_with("safety: e-stop"), "{:?}", app.events);
        let ro = app_in(false, SafetyState::WatchdogAwaitingArm);
        let b = ro.banner().unwrap_or_else(|| panic!("no banner"));
        assert!(b.text.starts_with("motors off: run `vsj arm` to arm"), "{}", b.text);
    }

    #[test]
    fn normal_has_no_banner_and_others_say_what_they_mean() {
        assert_eq!(app_in(true, SafetyState::Normal).banner(), None);
        let b = app_in(true, SafetyState::RateMismatch).banner();
        assert!(
            b.is_some_and(|b| b.text.starts_with("rate-mismatch: the frame rate") && b.severity == Severity::Error)
        );
    }

    #[test]
    fn the_arm_question_replaces_the_banner() {
        let mut app = app_in(true, SafetyState::Estop);
        app.apply(Action::Arm);
        let b = app.banner().unwrap_or_else(|| panic!("no banner"));
        assert_eq!((b.text.as_str(), b.question), ("Arm the motors? y/n", true));
    }

    #[test]
    fn rig_restarts_and_gaps_are_events() {
        let mut app = app_in(true, SafetyState::Normal);
        let mut s = snap(300 * MS);
        let mut st = io(SafetyState::Normal, StatusFlags::EMPTY, 300 * MS);
        st.rig_restarts = 1;
        st.seq_gaps = 4;
        s.io.push(st);
        app.update(s);
        let texts: Vec<&str> = app.events.iter().map(|e| e.text.as_str()).collect();
        assert!(texts.contains(&"frames lost (seq gap)"), "{texts:?}");
        assert!(
            texts.iter().any(|t| t.starts_with("rig restarted (1 so far;")),
            "{texts:?}"
        );
    }
}
