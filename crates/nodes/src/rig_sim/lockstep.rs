//! Lockstep: the simulated plant waits for the host instead of running away from it.
//!
//! A free-running simulator is a rig: its clock runs whatever the host does, so a host
//! that stalls for 60 ms leaves the motors on their last torque until the watchdog trips,
//! exactly as on hardware. That is what vsj must survive, and the free-running mode tests
//! it. But on a loaded machine (a CI runner with CPU steal, a laptop in power saving) the
//! same stalls make every test of the *controller* a test of the host instead.
//!
//! In lockstep (PX4 SITL and Gazebo offer the same), rig time stops while the simulator
//! waits for the host:
//! - before sampling frame `k`, it waits for the command that answers frame `k - 1`;
//!   a late answer is applied just before frame `k` is sampled, as if it had come within
//!   the period, and rig time is paused for as long as it waited;
//! - when the simulator itself wakes late it pauses rig time for the delay instead of
//!   sending the frames it owes back to back;
//! - a host that sends no answer within the timeout is gone (stopped, killed, not yet
//!   started): the simulator runs free, its watchdog trips 50 ms of rig time later as
//!   on a rig, and lockstep resumes when the host answers the newest frame again.
//!
//! Rig time still advances exactly one period per frame, so rates measured on the rig
//! clock are exact; only its relation to the host's clock stretches.

use std::time::Duration;

/// The lockstep state of the simulator's main loop (pure: the loop does the waiting).
#[derive(Debug, Clone)]
pub(super) struct Lockstep {
    /// How long to wait for an answer before running free.
    pub(super) timeout: Duration,
    /// Waiting for answers (false: running free until the host answers again).
    engaged: bool,
    /// Seq of the newest frame a host was sent.
    sent: Option<u32>,
    /// The newest `answers_seq` received since that frame went out.
    answered: bool,
    /// Times rig time was paused, and for how long in all, ns.
    pub(super) pauses: u64,
    pub(super) paused_ns: u64,
    /// Times the host did not answer within the timeout.
    pub(super) timeouts: u64,
}

/// What the loop should do before sampling the next frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Gate {
    /// Go on: the previous frame is answered, or nothing is awaited.
    Go,
    /// Wait for the answer to this seq.
    Wait(u32),
}

impl Lockstep {
    pub(super) fn new(timeout: Duration) -> Lockstep {
        Lockstep {
            timeout,
            engaged: true,
            sent: None,
            answered: true,
            pauses: 0,
            paused_ns: 0,
            timeouts: 0,
        }
    }

    /// Frame `seq` was written to a host (`None`: it went nowhere; nothing to await).
    pub(super) fn sent(&mut self, seq: Option<u32>) {
        self.sent = seq;
        self.answered = seq.is_none();
    }

    /// A command answering `answers_seq` arrived. Returns true when it re-engages
    /// lockstep after a timeout.
    pub(super) fn answer(&mut self, answers_seq: u32) -> bool {
        if self.sent == Some(answers_seq) {
            self.answered = true;
            if !self.engaged {
                self.engaged = true;
                return true;
            }
        }
        false
    }

    /// Whether to wait before the next frame.
    pub(super) fn gate(&self) -> Gate {
        match self.sent {
            Some(seq) if self.engaged && !self.answered => Gate::Wait(seq),
            _ => Gate::Go,
        }
    }

    /// No answer came within the timeout: run free until one does.
    pub(super) fn timed_out(&mut self) {
        self.engaged = false;
        self.timeouts += 1;
    }

    /// Rig time was paused for `ns`.
    pub(super) fn paused(&mut self, ns: u64) {
        self.pauses += 1;
        self.paused_ns = self.paused_ns.saturating_add(ns);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn waits_only_for_a_frame_that_went_to_a_host() {
        let mut l = Lockstep::new(Duration::from_millis(100));
        assert_eq!(l.gate(), Gate::Go, "nothing sent yet");
        l.sent(None);
        assert_eq!(l.gate(), Gate::Go, "no host");
        l.sent(Some(7));
        assert_eq!(l.gate(), Gate::Wait(7));
        assert!(!l.answer(6), "an older answer is not the one awaited");
        assert_eq!(l.gate(), Gate::Wait(7));
        assert!(!l.answer(7));
        assert_eq!(l.gate(), Gate::Go);
    }

    #[test]
    fn a_timeout_runs_free_until_the_host_answers_the_newest_frame() {
        let mut l = Lockstep::new(Duration::from_millis(100));
        l.sent(Some(1));
        l.timed_out();
        assert_eq!(l.gate(), Gate::Go);
        l.sent(Some(2));
        assert_eq!(l.gate(), Gate::Go, "free-running: no waiting");
        l.sent(Some(3));
        assert!(!l.answer(2), "a stale answer does not re-engage");
        assert_eq!(l.gate(), Gate::Go);
        assert!(l.answer(3), "the newest frame answered: lockstep again");
        l.sent(Some(4));
        assert_eq!(l.gate(), Gate::Wait(4));
        assert_eq!(l.timeouts, 1);
    }
}
