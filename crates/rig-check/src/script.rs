//! The check's script: what to send to the rig, frame by frame. Pure: it is handed each
//! sensor frame as it arrives and returns the bytes to write, and records both; the
//! port loop only moves bytes ([`crate::port`]), and the rules judge the recording
//! ([`crate::rules`]).
//!
//! Every command it sends has zero torque. The steps:
//!
//! 1. **Listen** for [`CheckConfig::listen_s`] without sending anything.
//! 2. **RX error probe**: a command frame cut short; the rig should flag RX_ERROR.
//! 3. **Refused probe** (if the rig is disarmed): a zero-torque enable, to be refused.
//! 4. **Arm**: a disable answering the newest (DISARMED) frame; then a zero-torque
//!    enable answering the first armed frame.
//! 5. **Stream** zero-torque enables answering every frame for [`CheckConfig::stream_s`],
//!    with two out-of-order probes (a delayed command, and a stale answer), each sent once
//!    the rig shows a command answering a newer frame applied, and followed by a short
//!    pause to see whether the rig applied it. If the rig disarms meanwhile (a host or
//!    rig that stalled past the watchdog, or a watchdog that is too short), the trip is
//!    recorded and the script re-arms and streams again, at most three times.
//! 6. **Watchdog**: stop sending and wait for the rig to disarm.
//! 7. After a trip: a disable answering the frame *before* the disarm frame (must not
//!    re-arm), one answering a frame not sent yet (out of order: ignored, and must not
//!    re-arm), a zero-torque enable (must be refused), a disable answering the disarm
//!    frame itself (re-arms) and a zero-torque enable.
//! 8. **Out-of-order stream**: disables answering an older frame than the last applied
//!    command, one per frame: ignored, they must not keep the watchdog from expiring.
//! 9. **Final** disable: the motors are left off.
//!
//! Waits are measured on the rig's clock (`time_us`), and never shorter than the frame
//! count at the expected rate, so the script ends even if the rig's clock does not move.

use vsj_wire::{
    CommandFrame, EnableFlags, Header, MAX_FRAME_LEN, SensorFrame, StatusFlags, encode_command, seq_at_or_after,
};

use crate::record::{FrameRec, Purpose, Recording, Sent, Silence};

/// What the check expects of the rig, and how long each step lasts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CheckConfig {
    /// The expected sensor frame rate, Hz.
    pub rate_hz: f64,
    /// How far the measured rate may be from `rate_hz`, as a fraction (0.02 = 2 %).
    pub rate_tolerance: f64,
    /// The command watchdog's timeout (`docs/protocol.md` section 12), s.
    pub watchdog_s: f64,
    /// How long to listen before sending anything, s.
    pub listen_s: f64,
    /// How long to stream zero-torque enables before the watchdog test, s.
    pub stream_s: f64,
    /// How long to wait for the watchdog to trip before judging that it did not, s.
    pub trip_wait_s: f64,
}

impl Default for CheckConfig {
    fn default() -> CheckConfig {
        CheckConfig {
            rate_hz: 1000.0,
            rate_tolerance: 0.02,
            watchdog_s: 0.05,
            listen_s: 1.0,
            stream_s: 0.3,
            trip_wait_s: 0.5,
        }
    }
}

/// A [`CheckConfig`] that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// The expected rate is not a finite number in 1 Hz ..= 100 kHz.
    #[error("the expected frame rate must be within 1..=100000 Hz (got {0})")]
    Rate(f64),
    /// A duration or tolerance is not finite and positive.
    #[error("{what} must be finite and positive (got {value})")]
    NotPositive {
        /// Which setting.
        what: &'static str,
        /// Its value.
        value: f64,
    },
}

impl CheckConfig {
    /// The defaults with another expected rate, Hz.
    #[must_use]
    pub fn with_rate(rate_hz: f64) -> CheckConfig {
        CheckConfig {
            rate_hz,
            ..CheckConfig::default()
        }
    }

    /// Checks that every setting is usable.
    ///
    /// # Errors
    /// [`ConfigError`] naming the first setting out of range.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !(self.rate_hz.is_finite() && (1.0..=100_000.0).contains(&self.rate_hz)) {
            return Err(ConfigError::Rate(self.rate_hz));
        }
        for (what, value) in [
            ("rate_tolerance", self.rate_tolerance),
            ("watchdog_s", self.watchdog_s),
            ("listen_s", self.listen_s),
            ("stream_s", self.stream_s),
            ("trip_wait_s", self.trip_wait_s),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(ConfigError::NotPositive { what, value });
            }
        }
        Ok(())
    }

    /// The expected frame period, us.
    #[must_use]
    pub fn period_us(&self) -> f64 {
        1e6 / self.rate_hz
    }
}

/// A duration in s as us on the rig clock.
fn us(s: f64) -> u64 {
    // Saturating float-to-int conversion; the config is validated positive and finite.
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    let v = (s * 1e6).round() as u64;
    v
}

/// How long the script waits for the rig to show a command's effect, s.
const REACTION_WAIT_S: f64 = 0.1;
/// How long it waits for the echo of the first enable after arming, s (well inside the
/// watchdog's 50 ms: nothing else is sent meanwhile).
const ENABLE_WAIT_S: f64 = 0.03;
/// How long it pauses at most after an out-of-order probe, s: well inside the watchdog's
/// 50 ms, so that a rig (or host) that is late by a few ms now and then does not trip.
const HOLD_S: f64 = 0.02;
/// How far ahead of the newest frame the future answer is, frames.
const FUTURE_BY: u32 = 1000;
/// How long it waits for the final disable's echo, s.
const FINAL_WAIT_S: f64 = 0.05;
/// Frames between reserving the delayed command's seq and sending it.
const DELAY_FRAMES: usize = 5;
/// How many frames an out-of-order probe waits for the rig to show (in
/// `last_command_seq`) that it applied a command answering a newer frame: only then is
/// the probe surely out of order.
const PROBE_PATIENCE_FRAMES: usize = 200;
/// How many times the stream is restarted after the rig disarmed during it (a host or
/// rig stalled for more than the watchdog's 50 ms, or a watchdog that is too short).
const MAX_STREAM_RESTARTS: usize = 3;
/// Frames to keep watching after an awaited effect showed, before the next step.
const SETTLE_FRAMES: usize = 2;

/// Which arming: the first one, or the one after the watchdog trip.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Round {
    First,
    AfterTrip,
}

/// The out-of-order probes of the stream step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Probes {
    /// Probe A not started.
    Idle,
    /// Probe A's seq `seq` is reserved at frame `at` (answering frame seq `answers`,
    /// rig time `time_us`); it goes out [`DELAY_FRAMES`] later.
    Reserved {
        seq: u32,
        answers: u32,
        time_us: u64,
        at: usize,
    },
    /// Probe A done; probe B not yet.
    DelayedDone,
    /// Both done.
    Done,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Step {
    Listen,
    /// Waiting for the effect of `self.sent[sent]`.
    Await {
        kind: AwaitKind,
        sent: usize,
        deadline_us: u64,
        start: usize,
        seen: Option<usize>,
    },
    Stream {
        start: usize,
        probes: Probes,
    },
    /// Paused after an out-of-order probe: `regular` is the command just before it.
    Hold {
        regular: usize,
        probe: usize,
        start: usize,
        seen: Option<usize>,
        probes: Probes,
        stream_start: usize,
    },
    Watchdog {
        silence: Silence,
        start: usize,
        seen: Option<usize>,
    },
    /// Sending only out-of-order disables (answering `answers`) since frame `start`.
    OutOfOrderStream {
        start: usize,
        answers: u32,
        seen: Option<usize>,
    },
    Done,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum AwaitKind {
    RxError,
    Refused,
    Arm(Round),
    FirstEnable(Round),
    StaleDisable,
    FutureAnswer,
    RefusedAfterTrip,
    Final,
}

impl AwaitKind {
    /// Whether `f`, received after command `s`, shows what this step waits for.
    fn shows(self, s: &Sent, f: &FrameRec) -> bool {
        let echo = f.body.last_command_seq == s.header.seq;
        match self {
            AwaitKind::RxError => f.status().contains(StatusFlags::RX_ERROR),
            AwaitKind::Refused | AwaitKind::RefusedAfterTrip => {
                f.status().contains(StatusFlags::COMMAND_REJECTED) || echo || f.any_motor_enabled()
            }
            AwaitKind::Arm(_) => !f.disarmed(),
            AwaitKind::FirstEnable(_) => echo || f.status().contains(StatusFlags::COMMAND_REJECTED),
            AwaitKind::FutureAnswer => f.status().contains(StatusFlags::COMMAND_REJECTED) || echo || !f.disarmed(),
            AwaitKind::StaleDisable | AwaitKind::Final => echo,
        }
    }

    /// Frames to keep watching after it showed.
    const fn settle(self) -> usize {
        match self {
            AwaitKind::Arm(_) | AwaitKind::FirstEnable(_) | AwaitKind::Final => 0,
            AwaitKind::RxError | AwaitKind::Refused | AwaitKind::RefusedAfterTrip | AwaitKind::FutureAnswer => 1,
            AwaitKind::StaleDisable => SETTLE_FRAMES,
        }
    }
}

/// The check's script; see the [module docs](self).
#[derive(Debug, Clone)]
pub struct Script {
    cfg: CheckConfig,
    rec: Recording,
    step: Step,
    next_seq: u32,
    out: Vec<u8>,
    /// Index of the first DISARMED frame after the watchdog silence.
    trip_frame: Option<usize>,
    /// Where the out-of-order probes stand when the stream restarts.
    resume: Probes,
}

impl Script {
    /// A script for a rig expected to behave as `cfg` says.
    #[must_use]
    pub fn new(cfg: CheckConfig) -> Script {
        Script {
            cfg,
            rec: Recording::default(),
            step: Step::Listen,
            next_seq: 0,
            out: Vec::with_capacity(4 * MAX_FRAME_LEN),
            trip_frame: None,
            resume: Probes::Idle,
        }
    }

    /// The configuration.
    #[must_use]
    pub const fn config(&self) -> &CheckConfig {
        &self.cfg
    }

    /// Whether the script has sent its final command and seen its effect (or waited
    /// long enough for it).
    #[must_use]
    pub const fn is_done(&self) -> bool {
        matches!(self.step, Step::Done)
    }

    /// Whether anything was sent yet.
    #[must_use]
    pub fn has_sent(&self) -> bool {
        !self.rec.sent.is_empty()
    }

    /// What has been recorded so far.
    #[must_use]
    pub const fn recording(&self) -> &Recording {
        &self.rec
    }

    /// The recording, with the end time and the decoder's counters.
    #[must_use]
    pub fn into_recording(mut self, end_ns: u64) -> Recording {
        self.rec.end_ns = end_ns;
        self.rec
    }

    /// Notes the decoder's counters since the first good frame.
    pub fn set_counters(&mut self, counters: vsj_wire::DecodeCounters) {
        self.rec.counters = counters;
    }

    /// Notes a frame of the wrong type (a command frame) from the rig.
    pub fn on_foreign_frame(&mut self) {
        self.rec.foreign_frames = self.rec.foreign_frames.saturating_add(1);
    }

    /// A disable answering the newest frame, for leaving the rig safe when the session
    /// ends early (not recorded). Empty if no frame arrived yet.
    pub fn safe_stop(&mut self) -> &[u8] {
        self.out.clear();
        if let Some(f) = self.rec.frames.last().copied() {
            let seq = self.alloc_seq();
            encode_into(&mut self.out, seq, &f.header, &CommandFrame::disable(f.header.seq));
        }
        &self.out
    }

    /// A sensor frame arrived (read at `host_ns`, host clock, ns since the session
    /// started): records it and returns the bytes to write now (often none).
    pub fn on_sensor(&mut self, header: Header, body: SensorFrame, host_ns: u64) -> &[u8] {
        self.out.clear();
        let idx = self.rec.frames.len();
        self.rec.frames.push(FrameRec { header, body, host_ns });
        self.step = self.advance(self.step, idx, host_ns);
        &self.out
    }

    fn alloc_seq(&mut self) -> u32 {
        let s = self.next_seq;
        self.next_seq = self.next_seq.wrapping_add(1);
        s
    }

    fn frame(&self, idx: usize) -> FrameRec {
        self.rec.frames.get(idx).copied().unwrap_or(FrameRec {
            header: Header::sensor(0, 0),
            body: SensorFrame::default(),
            host_ns: 0,
        })
    }

    /// Rig time from frame `from` to frame `to`, us: the rig's clock, but at least the
    /// frame count at the expected rate (so that waits end on a rig whose clock stalls).
    fn elapsed_us(&self, from: usize, to: usize) -> u64 {
        let rig = self
            .frame(to)
            .header
            .time_us
            .saturating_sub(self.frame(from).header.time_us);
        let frames = to.saturating_sub(from) as f64;
        // Non-negative and far below 2^53.
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        let by_count = (frames * self.cfg.period_us()) as u64;
        rig.max(by_count)
    }

    /// Sends `body` answering frame `answered` (its seq and time), with a new seq.
    fn send(&mut self, purpose: Purpose, answered: usize, body: CommandFrame, host_ns: u64) -> usize {
        let seq = self.alloc_seq();
        let time_us = self.frame(answered).header.time_us;
        self.send_with(purpose, Header::command(seq, time_us), body, host_ns)
    }

    fn send_with(&mut self, purpose: Purpose, header: Header, body: CommandFrame, host_ns: u64) -> usize {
        encode_into(&mut self.out, header.seq, &header, &body);
        self.record(purpose, header, body, host_ns)
    }

    fn record(&mut self, purpose: Purpose, header: Header, body: CommandFrame, host_ns: u64) -> usize {
        self.rec.sent.push(Sent {
            purpose,
            header,
            body,
            after_frame: self.rec.frames.len(),
            host_ns,
        });
        self.rec.sent.len() - 1
    }

    /// A zero-torque enable of both motors answering frame `idx`.
    fn zero_enable(&self, idx: usize) -> CommandFrame {
        CommandFrame {
            answers_seq: self.frame(idx).header.seq,
            torque_a_raw: 0,
            torque_b_raw: 0,
            enable: EnableFlags::BOTH,
        }
    }

    fn disable(&self, idx: usize) -> CommandFrame {
        CommandFrame::disable(self.frame(idx).header.seq)
    }

    fn await_step(&self, kind: AwaitKind, sent: usize, idx: usize, wait_s: f64) -> Step {
        Step::Await {
            kind,
            sent,
            deadline_us: us(wait_s),
            start: idx,
            seen: None,
        }
    }

    /// Starts step `kind` at frame `idx` (the newest): sends its command.
    fn start(&mut self, kind: AwaitKind, idx: usize, host_ns: u64) -> Step {
        match kind {
            AwaitKind::RxError => {
                // A command frame cut short after 20 of its 34 bytes, between two
                // delimiters (the first also ends anything the rig's receiver holds).
                let header = Header::command(self.next_seq, self.frame(idx).header.time_us);
                let body = self.disable(idx);
                let mut full = Vec::with_capacity(MAX_FRAME_LEN);
                encode_into(&mut full, header.seq, &header, &body);
                self.out.push(vsj_wire::DELIMITER);
                self.out.extend(full.iter().take(20));
                self.out.push(vsj_wire::DELIMITER);
                let sent = self.record(Purpose::RxErrorProbe, header, body, host_ns);
                self.await_step(kind, sent, idx, REACTION_WAIT_S)
            }
            AwaitKind::Refused => {
                let body = self.zero_enable(idx);
                let sent = self.send(Purpose::RefusedProbe, idx, body, host_ns);
                self.await_step(kind, sent, idx, REACTION_WAIT_S)
            }
            AwaitKind::Arm(round) => {
                // The first arming answers the newest frame; the one after the trip
                // answers the disarm frame itself (at or after `disarm_seq`: inclusive).
                let answered = match round {
                    Round::First => idx,
                    Round::AfterTrip => self.trip_frame.unwrap_or(idx),
                };
                let purpose = match round {
                    Round::First => Purpose::Arm,
                    Round::AfterTrip => Purpose::Rearm,
                };
                let body = self.disable(answered);
                let sent = self.send(purpose, answered, body, host_ns);
                self.await_step(kind, sent, idx, REACTION_WAIT_S)
            }
            AwaitKind::FirstEnable(round) => {
                let purpose = match round {
                    Round::First => Purpose::FirstEnable,
                    Round::AfterTrip => Purpose::RearmEnable,
                };
                let body = self.zero_enable(idx);
                let sent = self.send(purpose, idx, body, host_ns);
                self.await_step(kind, sent, idx, ENABLE_WAIT_S)
            }
            AwaitKind::StaleDisable => {
                let trip = self.trip_frame.unwrap_or(idx);
                let before = trip.saturating_sub(1);
                let disarm_seq = self.frame(trip).header.seq;
                let seq = self.alloc_seq();
                let header = Header::command(seq, self.frame(before).header.time_us);
                let sent = self.send_with(
                    Purpose::StaleDisable,
                    header,
                    CommandFrame::disable(disarm_seq.wrapping_sub(1)),
                    host_ns,
                );
                self.await_step(kind, sent, idx, REACTION_WAIT_S)
            }
            AwaitKind::FutureAnswer => {
                let f = self.frame(idx);
                let body = CommandFrame::disable(f.header.seq.wrapping_add(FUTURE_BY));
                let seq = self.alloc_seq();
                let sent = self.send_with(
                    Purpose::FutureAnswer,
                    Header::command(seq, f.header.time_us),
                    body,
                    host_ns,
                );
                self.await_step(kind, sent, idx, REACTION_WAIT_S)
            }
            AwaitKind::RefusedAfterTrip => {
                let body = self.zero_enable(idx);
                let sent = self.send(Purpose::RefusedAfterTrip, idx, body, host_ns);
                self.await_step(kind, sent, idx, REACTION_WAIT_S)
            }
            AwaitKind::Final => {
                let body = self.disable(idx);
                let sent = self.send(Purpose::FinalDisable, idx, body, host_ns);
                self.await_step(kind, sent, idx, FINAL_WAIT_S)
            }
        }
    }

    /// What follows step `kind`, started at frame `idx`; `shown` says whether its
    /// awaited effect showed (else it timed out).
    fn next(&mut self, kind: AwaitKind, shown: bool, idx: usize, host_ns: u64) -> Step {
        match kind {
            AwaitKind::RxError => {
                if self.frame(idx).disarmed() {
                    self.start(AwaitKind::Refused, idx, host_ns)
                } else {
                    self.start(AwaitKind::Arm(Round::First), idx, host_ns)
                }
            }
            AwaitKind::Refused => self.start(AwaitKind::Arm(Round::First), idx, host_ns),
            AwaitKind::Arm(round) => {
                if shown {
                    self.start(AwaitKind::FirstEnable(round), idx, host_ns)
                } else {
                    // Never armed: nothing more can be exercised.
                    self.start(AwaitKind::Final, idx, host_ns)
                }
            }
            AwaitKind::FirstEnable(Round::First) => self.stream_frame(idx, idx, self.resume, host_ns),
            AwaitKind::FirstEnable(Round::AfterTrip) => {
                let enable = self.rec.sent.last().copied();
                match enable {
                    Some(e) if shown && !self.frame(idx).disarmed() => {
                        // Answer the frame before the one the enable answered: older than
                        // the last applied command's, so out of order.
                        let answers = e.body.answers_seq.wrapping_sub(1);
                        self.out_of_order_frame(idx, idx, answers, None, host_ns)
                    }
                    _ => self.start(AwaitKind::Final, idx, host_ns),
                }
            }
            AwaitKind::StaleDisable => self.start(AwaitKind::FutureAnswer, idx, host_ns),
            AwaitKind::FutureAnswer => self.start(AwaitKind::RefusedAfterTrip, idx, host_ns),
            AwaitKind::RefusedAfterTrip => self.start(AwaitKind::Arm(Round::AfterTrip), idx, host_ns),
            AwaitKind::Final => Step::Done,
        }
    }

    fn advance(&mut self, step: Step, idx: usize, host_ns: u64) -> Step {
        match step {
            Step::Listen => {
                if self.elapsed_us(0, idx) >= us(self.cfg.listen_s) {
                    self.rec.listen_frames = idx + 1;
                    // Start after the seq the rig shows, so that no command of ours has
                    // the value `last_command_seq` already holds (0 after power-up).
                    self.next_seq = self.frame(idx).body.last_command_seq.wrapping_add(1);
                    self.start(AwaitKind::RxError, idx, host_ns)
                } else {
                    step
                }
            }
            Step::Await {
                kind,
                sent,
                deadline_us,
                start,
                seen,
            } => {
                let f = self.frame(idx);
                let shows = self.rec.sent.get(sent).is_some_and(|s| kind.shows(s, &f));
                let seen = seen.or(shows.then_some(idx));
                match seen {
                    Some(at) if idx - at >= kind.settle() => self.next(kind, true, idx, host_ns),
                    _ if self.elapsed_us(start, idx) >= deadline_us => self.next(kind, seen.is_some(), idx, host_ns),
                    _ => Step::Await {
                        kind,
                        sent,
                        deadline_us,
                        start,
                        seen,
                    },
                }
            }
            Step::Stream { start, probes } => self.stream_frame(start, idx, probes, host_ns),
            Step::Hold {
                regular,
                probe,
                start,
                seen,
                probes,
                stream_start,
            } => {
                let f = self.frame(idx);
                let seqs = [regular, probe].map(|i| self.rec.sent.get(i).map(|s| s.header.seq));
                let shows = seqs.contains(&Some(f.body.last_command_seq));
                let seen = seen.or(shows.then_some(idx));
                let settled = seen.is_some_and(|at| idx - at >= SETTLE_FRAMES);
                if settled || self.elapsed_us(start, idx) >= us(HOLD_S) {
                    self.stream_frame(stream_start, idx, probes, host_ns)
                } else {
                    Step::Hold {
                        regular,
                        probe,
                        start,
                        seen,
                        probes,
                        stream_start,
                    }
                }
            }
            Step::Watchdog { silence, start, seen } => {
                let seen = seen.or(self.frame(idx).disarmed().then_some(idx));
                if self.trip_frame.is_none()
                    && let Some(at) = seen
                {
                    // The disarm frame is the first of the run of DISARMED frames this one
                    // is in: the rig may have disarmed before the commands stopped.
                    let mut d = at;
                    while d > 0 && self.frame(d - 1).disarmed() {
                        d -= 1;
                    }
                    self.trip_frame = Some(d);
                }
                match seen {
                    Some(at) if idx - at > SETTLE_FRAMES => self.start(AwaitKind::StaleDisable, idx, host_ns),
                    None if self.elapsed_us(start, idx) >= us(self.cfg.trip_wait_s) => {
                        self.start(AwaitKind::Final, idx, host_ns)
                    }
                    _ => Step::Watchdog { silence, start, seen },
                }
            }
            Step::OutOfOrderStream { start, answers, seen } => {
                self.out_of_order_frame(start, idx, answers, seen, host_ns)
            }
            Step::Done => Step::Done,
        }
    }

    /// One frame of the out-of-order stream (started at frame `start`): until the rig
    /// disarms (or [`CheckConfig::trip_wait_s`] passes), answer every frame with an
    /// out-of-order disable answering `answers`.
    fn out_of_order_frame(
        &mut self,
        start: usize,
        idx: usize,
        answers: u32,
        seen: Option<usize>,
        host_ns: u64,
    ) -> Step {
        let seen = seen.or(self.frame(idx).disarmed().then_some(idx));
        let done = match seen {
            Some(at) => idx - at >= 1,
            None => self.elapsed_us(start, idx) >= us(self.cfg.trip_wait_s),
        };
        if done {
            return self.start(AwaitKind::Final, idx, host_ns);
        }
        if seen.is_none() {
            let seq = self.alloc_seq();
            let time_us = self.frame(idx).header.time_us;
            self.send_with(
                Purpose::OutOfOrderStream,
                Header::command(seq, time_us),
                CommandFrame::disable(answers),
                host_ns,
            );
        }
        Step::OutOfOrderStream { start, answers, seen }
    }

    /// The `answers_seq` of the command frame `idx` shows applied (its
    /// `last_command_seq`), if it is one of ours that the rig must apply.
    fn applied_answer(&self, idx: usize) -> Option<u32> {
        let shown = self.frame(idx).body.last_command_seq;
        self.rec
            .sent
            .iter()
            .rev()
            .find(|s| s.header.seq == shown && s.purpose.applied())
            .map(|s| s.body.answers_seq)
    }

    /// One frame of the stream step (started at frame `start`): answers it, runs the
    /// out-of-order probes, and ends in the watchdog silence.
    fn stream_frame(&mut self, start: usize, idx: usize, probes: Probes, host_ns: u64) -> Step {
        if self.frame(idx).disarmed() && self.rec.stream_trips.len() < MAX_STREAM_RESTARTS {
            // Disarmed while commands flowed: note where, re-arm and stream again.
            let mut d = idx;
            while d > 0 && self.frame(d - 1).disarmed() {
                d -= 1;
            }
            self.rec.stream_trips.push(d);
            self.resume = probes;
            return self.start(AwaitKind::Arm(Round::First), idx, host_ns);
        }
        let elapsed = self.elapsed_us(start, idx);
        let stream_us = us(self.cfg.stream_s);
        if probes == Probes::Done && elapsed >= stream_us {
            // The silence: answer nothing from here on.
            let Some(last_sent) = self.rec.sent.len().checked_sub(1) else {
                return self.start(AwaitKind::Final, idx, host_ns);
            };
            let answered_frame = self
                .rec
                .sent
                .get(last_sent)
                .map_or(idx, |s| s.after_frame.saturating_sub(1));
            let silence = Silence {
                last_sent,
                answered_frame,
            };
            self.rec.silence = Some(silence);
            return Step::Watchdog {
                silence,
                start: answered_frame,
                seen: None,
            };
        }
        match probes {
            Probes::Idle if elapsed >= stream_us / 3 => {
                // Reserve the delayed command's seq now; the regular answer gets the next.
                let f = self.frame(idx);
                let reserved = Probes::Reserved {
                    seq: self.alloc_seq(),
                    answers: f.header.seq,
                    time_us: f.header.time_us,
                    at: idx,
                };
                let body = self.zero_enable(idx);
                self.send(Purpose::Stream, idx, body, host_ns);
                Step::Stream {
                    start,
                    probes: reserved,
                }
            }
            Probes::Reserved {
                seq,
                answers,
                time_us,
                at,
            } if idx - at >= DELAY_FRAMES
                && self
                    .applied_answer(idx)
                    .is_some_and(|a| a != answers && seq_at_or_after(a, answers)) =>
            {
                let body = self.zero_enable(idx);
                let regular = self.send(Purpose::Stream, idx, body, host_ns);
                let probe = self.send_with(
                    Purpose::DelayedCommand,
                    Header::command(seq, time_us),
                    CommandFrame::disable(answers),
                    host_ns,
                );
                Step::Hold {
                    regular,
                    probe,
                    start: idx,
                    seen: None,
                    probes: Probes::DelayedDone,
                    stream_start: start,
                }
            }
            Probes::Reserved { at, .. } if idx - at >= PROBE_PATIENCE_FRAMES => {
                // The rig never showed a newer command applied: the probe could not be
                // judged, so it is not sent.
                let body = self.zero_enable(idx);
                self.send(Purpose::Stream, idx, body, host_ns);
                Step::Stream {
                    start,
                    probes: Probes::DelayedDone,
                }
            }
            Probes::DelayedDone if elapsed >= 2 * stream_us / 3 && self.applied_answer(idx).is_some() => {
                let body = self.zero_enable(idx);
                let regular = self.send(Purpose::Stream, idx, body, host_ns);
                let f = self.frame(idx);
                // One frame older than the last command the rig shows it applied: the
                // tightest out-of-order answer.
                let answers = self.applied_answer(idx).unwrap_or(f.header.seq).wrapping_sub(1);
                let stale = CommandFrame::disable(answers);
                let seq = self.alloc_seq();
                let probe = self.send_with(
                    Purpose::StaleAnswer,
                    Header::command(seq, f.header.time_us),
                    stale,
                    host_ns,
                );
                Step::Hold {
                    regular,
                    probe,
                    start: idx,
                    seen: None,
                    probes: Probes::Done,
                    stream_start: start,
                }
            }
            _ => {
                let body = self.zero_enable(idx);
                self.send(Purpose::Stream, idx, body, host_ns);
                // Out of patience for the stale answer's premise: go on without it.
                let probes = match probes {
                    Probes::DelayedDone
                        if elapsed >= stream_us + us(PROBE_PATIENCE_FRAMES as f64 / self.cfg.rate_hz) =>
                    {
                        Probes::Done
                    }
                    other => other,
                };
                Step::Stream { start, probes }
            }
        }
    }
}

/// Appends the encoded command frame to `out` (a full frame always fits a
/// [`MAX_FRAME_LEN`] buffer, so encoding cannot fail; if it did, nothing is appended).
fn encode_into(out: &mut Vec<u8>, seq: u32, header: &Header, body: &CommandFrame) {
    let mut buf = [0u8; MAX_FRAME_LEN];
    match encode_command(header, body, &mut buf) {
        Ok(n) => out.extend(buf.iter().take(n)),
        Err(e) => tracing::error!("cannot encode command {seq}: {e}"),
    }
}
