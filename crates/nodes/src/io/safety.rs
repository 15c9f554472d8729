//! vsj-io's safety policy: what each rig condition and link event does to the motors.
//!
//! [`SafetyPolicy`] sees every sensor frame (its header, its status bits and when it
//! arrived) and decides how the motors are driven for it ([`Drive`]), what the sample
//! tells its consumers (`SensorSample` validity flags) and what the operator is told
//! ([`SafetyState`], [`SafetyEvent`], counters). It is pure: no port, no bus, no clock of
//! its own (rig time comes from the frames, host time from the caller), so every row of
//! the table below is tested without processes (`tests` below).
//!
//! | condition | reaction |
//! |---|---|
//! | new link (connect, reconnect, rig restart) | motors off until [`LINK_CHECK_FRAMES`] frames in a row arrive with consistent timing, then re-enable |
//! | rig restart (`seq` or `time_us` goes back) | counted; a new link |
//! | sequence gap | counted; a gap longer than [`OUTAGE_US`] of rig time is an outage: re-enable |
//! | rate mismatch (median of 16 periods off `io.frame_rate_hz` by > 2 %) | motors off until the rate is right again, then re-enable |
//! | DISARMED | disable commands (they re-arm the rig, protocol section 12); re-enable once armed |
//! | WATCHDOG_TRIPPED | logged; with `io.rearm_after_watchdog = "operator"` motors off until `vsj arm` |
//! | ESTOP | motors off, latched off after release until `vsj arm` |
//! | SENSOR_FAULT | readings flagged invalid; torques frozen at the mean of the last [`FREEZE_WINDOW`] applied, clipped to the hold limit, for at most [`FREEZE_MAX_US`]; then off; re-enable after it clears |
//! | END_STOP | hold law for up to [`END_STOP_HOLD_US`]; if the joint is still at the stop, the controller drives with its torque limited to the hold law's limit (it can move the joint off the stop, not press it hard into it) |
//! | RX_ERROR, COMMAND_REJECTED | counted, logged (rate-limited) |
//! | stopping | motors off |
//! | re-enable | [`REENABLE_US`] of hold law from the measured state, controllers re-initialising |
//!
//! Stale input never gets an enable: vsj-io drops what waited in the port when it opens
//! it, answers only the newest frame of a read, and sends no enable for a frame when a
//! newer one is already waiting (on a rig that keeps its clock, that frame is then at
//! least one period old). See `IoCycle::end_with`.

use std::collections::VecDeque;

use vsj_bus::{SafetyState, SensorSample};
use vsj_model::RearmPolicy;
use vsj_wire::{Header, StatusFlags, seq_at_or_after};

/// Frames in a row with consistent timing a new link needs before the motors are enabled.
pub const LINK_CHECK_FRAMES: u32 = 8;
/// The same after a rig restart under a running link: its frames are read live (nothing
/// waited in the port), so only the new time base is established; the rate meter keeps
/// the rig's rate (and flags a restarted rig that came up at another one).
pub const RESTART_CHECK_FRAMES: u32 = 2;
/// How long the hold law drives after an outage before the controller takes over, us of
/// rig time.
pub const REENABLE_US: u64 = 50_000;
/// Longest torque freeze on a sensor fault before the motors are switched off, us.
pub const FREEZE_MAX_US: u64 = 1_000_000;
/// Applied torques averaged for the freeze (100 ms at 1 kHz).
pub const FREEZE_WINDOW: usize = 100;
/// How long the hold law holds at an end stop before the controller may drive the joint
/// off it (torque-limited), us of rig time.
pub const END_STOP_HOLD_US: u64 = 200_000;
/// A gap in the frames longer than this (rig time, us) is an outage.
pub const OUTAGE_US: u64 = 50_000;
/// Periods the rate is judged on (their median).
pub const RATE_WINDOW: usize = 16;
/// Largest relative difference between the measured and the configured rate.
pub const RATE_TOLERANCE: f64 = 0.02;
/// Rig time between two logs of the same counted condition (RX_ERROR, ...), us.
const COUNTED_LOG_EVERY_US: u64 = 10_000_000;

/// How vsj-io drives the motors for one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Drive {
    /// Disable command: both motors off.
    Off,
    /// vsj-io's hold law, whatever the controller says.
    Hold,
    /// These torques (N m), whatever the controller says.
    Freeze(f64, f64),
    /// The controller's command, each torque limited to this (N m).
    Limited(f64),
    /// The active controller's command (or the hold law when it is late).
    Controller,
}

/// What the policy decided for one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameVerdict {
    /// How the motors are driven.
    pub drive: Drive,
    /// What status shows.
    pub state: SafetyState,
    /// `SensorSample` io flags to add (validity, re-enabling, held off).
    pub io_flags: u32,
    /// This frame starts a new epoch of the rig (a restart): velocity history and the hold
    /// target must be forgotten.
    pub rig_restarted: bool,
    /// The hold law starts anew here (re-enable): its target is the measured position.
    pub hold_restart: bool,
}

/// Something the operator is told once (logged by vsj-io).
#[derive(Debug, Clone, PartialEq)]
pub enum SafetyEvent {
    /// The link is up: frames arrive with consistent timing.
    LinkUp,
    /// The rig restarted (its `seq` or time went back).
    RigRestarted {
        /// Previous seq and the new one.
        from_seq: u32,
        /// New seq.
        to_seq: u32,
    },
    /// Frames were lost.
    SeqGap {
        /// Frames missing.
        missing: u64,
        /// Rig time the gap spans, us.
        span_us: u64,
    },
    /// The rig reports DISARMED.
    Disarmed,
    /// The rig's watchdog tripped.
    WatchdogTripped {
        /// Whether the operator must re-arm.
        needs_operator: bool,
    },
    /// The rig re-armed (DISARMED cleared).
    Armed,
    /// E-stop pressed.
    EstopPressed,
    /// E-stop released: motors stay off until `vsj arm`.
    EstopReleased,
    /// The operator re-armed.
    OperatorArmed,
    /// A sensor fault began; the torques are frozen.
    SensorFault {
        /// Frozen torques, N m.
        frozen: (f64, f64),
    },
    /// The sensor fault lasted too long: motors off.
    SensorFaultTimeout,
    /// The sensor fault cleared.
    SensorFaultCleared,
    /// End stop reached: hold law.
    EndStop,
    /// End stop left.
    EndStopCleared,
    /// The rig's rate differs from the configured one.
    RateMismatch {
        /// Measured, Hz.
        measured_hz: f64,
        /// Configured, Hz.
        expected_hz: f64,
    },
    /// The rate is right again.
    RateOk {
        /// Measured, Hz.
        measured_hz: f64,
    },
    /// The rig rejected frames (RX_ERROR), counted since the start.
    RxErrors {
        /// Total so far.
        total: u64,
    },
    /// The rig refused commands (COMMAND_REJECTED), counted since the start.
    CommandsRejected {
        /// Total so far.
        total: u64,
    },
    /// Re-enabling: the hold law drives, the controllers re-initialise.
    Reenabling,
}

impl SafetyEvent {
    /// Whether an operator should see this as a warning.
    #[must_use]
    pub fn is_warning(&self) -> bool {
        !matches!(
            self,
            SafetyEvent::LinkUp
                | SafetyEvent::Armed
                | SafetyEvent::OperatorArmed
                | SafetyEvent::SensorFaultCleared
                | SafetyEvent::EndStopCleared
                | SafetyEvent::RateOk { .. }
                | SafetyEvent::Reenabling
        )
    }
}

impl std::fmt::Display for SafetyEvent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SafetyEvent::LinkUp => write!(f, "link up: frames arrive with consistent timing"),
            SafetyEvent::RigRestarted { from_seq, to_seq } => {
                write!(
                    f,
                    "rig restarted (seq {from_seq} -> {to_seq}): new link, motors off until it is checked"
                )
            }
            SafetyEvent::SeqGap { missing, span_us } => {
                write!(
                    f,
                    "sequence gap: {missing} frames lost over {:.1} ms",
                    *span_us as f64 / 1e3
                )
            }
            SafetyEvent::Disarmed => write!(f, "rig DISARMED: answering with disables to re-arm it"),
            SafetyEvent::WatchdogTripped { needs_operator } => {
                if *needs_operator {
                    write!(
                        f,
                        "rig watchdog tripped: motors off until `vsj arm` (io.rearm_after_watchdog = operator)"
                    )
                } else {
                    write!(f, "rig watchdog tripped: re-arming")
                }
            }
            SafetyEvent::Armed => write!(f, "rig armed"),
            SafetyEvent::EstopPressed => write!(f, "E-STOP pressed: motors off"),
            SafetyEvent::EstopReleased => write!(f, "E-stop released: motors stay off until `vsj arm`"),
            SafetyEvent::OperatorArmed => write!(f, "operator armed (`vsj arm`): re-enabling"),
            SafetyEvent::SensorFault { frozen: (a, b) } => write!(
                f,
                "rig SENSOR_FAULT: readings invalid; torques frozen at ({a:.3}, {b:.3}) N m for at most {} s",
                FREEZE_MAX_US / 1_000_000
            ),
            SafetyEvent::SensorFaultTimeout => {
                write!(f, "sensor fault lasted {} s: motors off", FREEZE_MAX_US / 1_000_000)
            }
            SafetyEvent::SensorFaultCleared => write!(f, "sensor fault cleared"),
            SafetyEvent::EndStop => write!(
                f,
                "rig END_STOP: hold law; after {} ms at the stop the controller drives, its torques limited to the hold limit",
                END_STOP_HOLD_US / 1000
            ),
            SafetyEvent::EndStopCleared => write!(f, "end stop cleared"),
            SafetyEvent::RateMismatch {
                measured_hz,
                expected_hz,
            } => write!(
                f,
                "rig frame rate {measured_hz:.1} Hz differs from io.frame_rate_hz = {expected_hz} Hz by more than {} %: \
                 motors not enabled (the gains are checked for the configured rate)",
                RATE_TOLERANCE * 100.0
            ),
            SafetyEvent::RateOk { measured_hz } => write!(f, "rig frame rate {measured_hz:.1} Hz: as configured"),
            SafetyEvent::RxErrors { total } => write!(f, "rig reports RX_ERROR (frames it rejected): {total} so far"),
            SafetyEvent::CommandsRejected { total } => {
                write!(f, "rig reports COMMAND_REJECTED: {total} commands refused so far")
            }
            SafetyEvent::Reenabling => write!(
                f,
                "re-enabling: hold law for {} ms from the measured state",
                REENABLE_US / 1000
            ),
        }
    }
}

/// The outcome of an operator's arm request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArmOutcome {
    /// A latch (E-stop, watchdog) was cleared: re-enabling.
    Armed,
    /// Nothing was latched.
    NotRequired,
    /// The E-stop is still pressed.
    EstopActive,
}

/// Settings of the policy, from the rig file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafetyConfig {
    /// Configured frame rate, Hz.
    pub frame_rate_hz: f64,
    /// Who re-arms after a watchdog trip.
    pub rearm_after_watchdog: RearmPolicy,
    /// The hold law's torque limit, N m (the freeze is clipped to it).
    pub hold_limit_nm: f64,
}

impl SafetyConfig {
    /// The policy's settings for `rig`.
    #[must_use]
    pub fn from_rig(rig: &vsj_model::RigParams) -> SafetyConfig {
        SafetyConfig {
            frame_rate_hz: rig.io.frame_rate_hz,
            rearm_after_watchdog: rig.io.rearm_after_watchdog,
            hold_limit_nm: rig.io.hold.torque_limit_nm,
        }
    }

    fn period_us(&self) -> f64 {
        1e6 / self.frame_rate_hz
    }
}

/// Link counters shown in status.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SafetyCounters {
    /// Frames missing in the sequence.
    pub seq_gaps: u64,
    /// Frames with RX_ERROR.
    pub rx_errors: u64,
    /// Frames with COMMAND_REJECTED.
    pub commands_rejected: u64,
    /// Frames published but not answered (an older frame of a read).
    pub stale_frames: u64,
    /// Enables not sent because a newer frame was already waiting.
    pub late_answers: u64,
    /// Rig restarts seen.
    pub rig_restarts: u64,
}

/// The median period of the last [`RATE_WINDOW`] frame intervals, us: a ring of fixed
/// size and a median kept up to date on each push (nothing allocated per frame).
#[derive(Debug, Clone, Default)]
struct RateMeter {
    periods: [f64; RATE_WINDOW],
    len: usize,
    next: usize,
    median: Option<f64>,
}

impl RateMeter {
    fn push(&mut self, period_us: f64) {
        self.periods[self.next] = period_us;
        self.next = (self.next + 1) % RATE_WINDOW;
        self.len = (self.len + 1).min(RATE_WINDOW);
        self.median = (self.len == RATE_WINDOW).then(|| {
            let mut v = self.periods;
            v.sort_unstable_by(f64::total_cmp);
            v[RATE_WINDOW / 2]
        });
    }

    fn median_us(&self) -> Option<f64> {
        self.median
    }

    fn clear(&mut self) {
        *self = RateMeter::default();
    }
}

/// The link's check after a (re)connect: frames in a row whose arrival offsets stay
/// within two periods of each other.
#[derive(Debug, Clone, Copy, Default)]
struct LinkCheck {
    /// Frames needed.
    needed: u32,
    frames: u32,
    min: i128,
    max: i128,
}

/// vsj-io's safety policy: see the module docs.
#[derive(Debug, Clone)]
pub struct SafetyPolicy {
    cfg: SafetyConfig,
    /// `None`: the link is up; `Some`: being checked.
    checking: Option<LinkCheck>,
    last: Option<(u32, u64)>,
    rate: RateMeter,
    rate_bad: bool,
    estop_latched: bool,
    estop_pressed: bool,
    watchdog_latched: bool,
    watchdog_seen: bool,
    disarmed: bool,
    end_stop: bool,
    /// Rig time the end stop was reached, us.
    end_stop_since: u64,
    /// Rig time the sensor fault began, us.
    sensor_fault_since: Option<u64>,
    freeze: (f64, f64),
    freeze_timed_out: bool,
    /// Rig time until which the hold law re-enables, us (`None`: not re-enabling).
    reenable_until: Option<u64>,
    /// A re-enable is to start at the next frame that may drive.
    reenable_pending: bool,
    applied: VecDeque<(f64, f64)>,
    stopping: bool,
    counters: SafetyCounters,
    last_rx_log_us: Option<u64>,
    last_rejected_log_us: Option<u64>,
    events: Vec<SafetyEvent>,
    state: SafetyState,
}

impl SafetyPolicy {
    /// A policy for a link not yet up.
    #[must_use]
    pub fn new(cfg: SafetyConfig) -> SafetyPolicy {
        SafetyPolicy {
            cfg,
            checking: Some(LinkCheck {
                needed: LINK_CHECK_FRAMES,
                ..LinkCheck::default()
            }),
            last: None,
            rate: RateMeter::default(),
            rate_bad: false,
            estop_latched: false,
            estop_pressed: false,
            watchdog_latched: false,
            watchdog_seen: false,
            disarmed: false,
            end_stop: false,
            end_stop_since: 0,
            sensor_fault_since: None,
            freeze: (0.0, 0.0),
            freeze_timed_out: false,
            reenable_until: None,
            reenable_pending: true,
            applied: VecDeque::with_capacity(FREEZE_WINDOW),
            stopping: false,
            counters: SafetyCounters::default(),
            last_rx_log_us: None,
            last_rejected_log_us: None,
            events: Vec::new(),
            state: SafetyState::NoLink,
        }
    }

    /// The port was (re)opened or lost: the next frames start a new link, checked before
    /// the motors are enabled. Latches (E-stop, watchdog) are kept.
    pub fn new_link(&mut self) {
        // `last` is kept: a rig that restarted while the port was gone is still seen.
        self.checking = Some(LinkCheck {
            needed: LINK_CHECK_FRAMES,
            ..LinkCheck::default()
        });
        self.rate.clear();
        self.reenable_pending = true;
        self.reenable_until = None;
        self.applied.clear();
        self.state = SafetyState::NoLink;
    }

    /// vsj-io is stopping: motors off from now on.
    pub fn stop(&mut self) {
        self.stopping = true;
    }

    /// The operator's `vsj arm`: clears the E-stop and watchdog latches.
    pub fn operator_arm(&mut self) -> ArmOutcome {
        if self.estop_pressed {
            return ArmOutcome::EstopActive;
        }
        if !self.estop_latched && !self.watchdog_latched {
            return ArmOutcome::NotRequired;
        }
        self.estop_latched = false;
        self.watchdog_latched = false;
        self.reenable_pending = true;
        self.events.push(SafetyEvent::OperatorArmed);
        ArmOutcome::Armed
    }

    /// The torques applied for the last answered frame, N m (for the freeze's mean).
    pub fn note_applied(&mut self, torques: (f64, f64)) {
        if self.applied.len() == FREEZE_WINDOW {
            self.applied.pop_front();
        }
        self.applied.push_back(torques);
    }

    /// A frame published but not answered (an older frame of a read).
    pub fn note_stale(&mut self) {
        self.counters.stale_frames += 1;
    }

    /// An enable not sent because a newer frame was already waiting.
    pub fn note_late_answer(&mut self) {
        self.counters.late_answers += 1;
    }

    /// Events since the last call, oldest first.
    pub fn drain_events(&mut self) -> std::vec::Drain<'_, SafetyEvent> {
        self.events.drain(..)
    }

    /// The counters.
    #[must_use]
    pub fn counters(&self) -> SafetyCounters {
        self.counters
    }

    /// The state of the last frame.
    #[must_use]
    pub fn state(&self) -> SafetyState {
        self.state
    }

    /// The measured frame rate on the rig's clock (median of the last periods), Hz.
    #[must_use]
    pub fn measured_rate_hz(&self) -> Option<f64> {
        self.rate.median_us().map(|p| 1e6 / p)
    }

    /// Decides sensor frame (`header`, `status`) that arrived at `host_rx_ns`.
    pub fn on_frame(&mut self, header: &Header, status: StatusFlags, host_rx_ns: u64) -> FrameVerdict {
        let (seq, t_us) = (header.seq, header.time_us);
        let mut rig_restarted = false;
        if let Some((last_seq, last_t)) = self.last {
            let forward = seq != last_seq && seq_at_or_after(seq, last_seq) && t_us > last_t;
            if !forward {
                let rate_before = self.rate.clone();
                self.counters.rig_restarts += 1;
                self.events.push(SafetyEvent::RigRestarted {
                    from_seq: last_seq,
                    to_seq: seq,
                });
                self.new_link();
                self.checking = Some(LinkCheck {
                    needed: RESTART_CHECK_FRAMES,
                    ..LinkCheck::default()
                });
                self.rate = rate_before;
                rig_restarted = true;
            } else {
                let slots = u64::from(seq.wrapping_sub(last_seq));
                let span = t_us - last_t;
                if slots > 1 {
                    self.counters.seq_gaps += slots - 1;
                    self.events.push(SafetyEvent::SeqGap {
                        missing: slots - 1,
                        span_us: span,
                    });
                }
                if span > OUTAGE_US {
                    self.reenable_pending = true;
                    self.reenable_until = None;
                }
                self.rate.push(span as f64 / slots as f64);
            }
        }
        self.last = Some((seq, t_us));
        let offset = i128::from(host_rx_ns) - i128::from(t_us) * 1000;
        self.check_link(offset);
        self.check_rate();
        self.note_status(status, t_us);

        let mut io_flags = 0;
        let mut hold_restart = false;
        let (drive, state) = if self.stopping {
            (Drive::Off, SafetyState::Stopping)
        } else if self.checking.is_some() || self.rate.median_us().is_none() {
            // Enabled only once the link is checked and the rate is known.
            (Drive::Off, SafetyState::CheckingLink)
        } else if self.estop_pressed || self.estop_latched {
            (Drive::Off, SafetyState::Estop)
        } else if self.rate_bad {
            (Drive::Off, SafetyState::RateMismatch)
        } else if self.watchdog_latched {
            (Drive::Off, SafetyState::WatchdogAwaitingArm)
        } else if self.disarmed {
            (Drive::Off, SafetyState::Disarmed)
        } else if let Some(since) = self.sensor_fault_since {
            io_flags |= SensorSample::SENSOR_INVALID;
            // The fault's end re-enables gently, whether it froze or switched off.
            self.reenable_pending = true;
            self.reenable_until = None;
            if t_us.saturating_sub(since) < FREEZE_MAX_US {
                (Drive::Freeze(self.freeze.0, self.freeze.1), SafetyState::SensorFault)
            } else {
                if !self.freeze_timed_out {
                    self.freeze_timed_out = true;
                    self.events.push(SafetyEvent::SensorFaultTimeout);
                }
                (Drive::Off, SafetyState::SensorFaultOff)
            }
        } else {
            if self.reenable_pending {
                self.reenable_pending = false;
                self.reenable_until = Some(t_us.saturating_add(REENABLE_US));
                hold_restart = true;
                self.events.push(SafetyEvent::Reenabling);
            }
            match self.reenable_until {
                Some(until) if t_us < until => {
                    io_flags |= SensorSample::REENABLING;
                    (Drive::Hold, SafetyState::Reenabling)
                }
                _ => {
                    self.reenable_until = None;
                    if self.end_stop && t_us.saturating_sub(self.end_stop_since) < END_STOP_HOLD_US {
                        io_flags |= SensorSample::REENABLING;
                        (Drive::Hold, SafetyState::EndStop)
                    } else if self.end_stop {
                        (Drive::Limited(self.cfg.hold_limit_nm), SafetyState::EndStop)
                    } else {
                        (Drive::Controller, SafetyState::Normal)
                    }
                }
            }
        };
        if drive == Drive::Off {
            io_flags |= SensorSample::MOTORS_HELD_OFF;
            // Whatever ends the reason for Off re-enables gently.
            self.reenable_pending = true;
            self.reenable_until = None;
        }
        if status.contains(StatusFlags::SENSOR_FAULT) {
            io_flags |= SensorSample::SENSOR_INVALID;
        }
        self.state = state;
        FrameVerdict {
            drive,
            state,
            io_flags,
            rig_restarted,
            hold_restart,
        }
    }

    fn check_link(&mut self, offset: i128) {
        let Some(check) = self.checking.as_mut() else {
            return;
        };
        let spread_limit = (2.0 * self.cfg.period_us() * 1e3) as i128;
        let needed = check.needed;
        let (min, max) = (check.min.min(offset), check.max.max(offset));
        *check = if check.frames == 0 || max - min > spread_limit {
            // The first frame, or frames that waited (a burst) or a clock that jumps:
            // start again here.
            LinkCheck {
                needed,
                frames: 1,
                min: offset,
                max: offset,
            }
        } else {
            LinkCheck {
                needed,
                frames: check.frames + 1,
                min,
                max,
            }
        };
        if self.checking.is_some_and(|c| c.frames >= c.needed) {
            self.checking = None;
            self.events.push(SafetyEvent::LinkUp);
        }
    }

    fn check_rate(&mut self) {
        let Some(median) = self.rate.median_us() else {
            return;
        };
        let measured = 1e6 / median;
        let expected = self.cfg.frame_rate_hz;
        let bad = ((measured - expected) / expected).abs() > RATE_TOLERANCE;
        if bad && !self.rate_bad {
            self.events.push(SafetyEvent::RateMismatch {
                measured_hz: measured,
                expected_hz: expected,
            });
        } else if !bad && self.rate_bad {
            self.events.push(SafetyEvent::RateOk { measured_hz: measured });
        }
        self.rate_bad = bad;
    }

    fn note_status(&mut self, status: StatusFlags, t_us: u64) {
        let estop = status.contains(StatusFlags::ESTOP);
        if estop && !self.estop_pressed {
            self.estop_latched = true;
            self.events.push(SafetyEvent::EstopPressed);
        } else if !estop && self.estop_pressed {
            self.events.push(SafetyEvent::EstopReleased);
        }
        self.estop_pressed = estop;

        let tripped = status.contains(StatusFlags::WATCHDOG_TRIPPED);
        if tripped && !self.watchdog_seen {
            let needs_operator = self.cfg.rearm_after_watchdog == RearmPolicy::Operator;
            self.watchdog_latched |= needs_operator;
            self.events.push(SafetyEvent::WatchdogTripped { needs_operator });
        }
        self.watchdog_seen = tripped;

        let disarmed = status.contains(StatusFlags::DISARMED);
        if disarmed && !self.disarmed {
            self.events.push(SafetyEvent::Disarmed);
        } else if !disarmed && self.disarmed {
            self.events.push(SafetyEvent::Armed);
        }
        self.disarmed = disarmed;

        let fault = status.contains(StatusFlags::SENSOR_FAULT);
        match (fault, self.sensor_fault_since) {
            (true, None) => {
                self.sensor_fault_since = Some(t_us);
                self.freeze_timed_out = false;
                self.freeze = self.freeze_torques();
                self.events.push(SafetyEvent::SensorFault { frozen: self.freeze });
            }
            (false, Some(_)) => {
                self.sensor_fault_since = None;
                self.events.push(SafetyEvent::SensorFaultCleared);
            }
            _ => {}
        }

        let end_stop = status.contains(StatusFlags::END_STOP);
        if end_stop && !self.end_stop {
            self.end_stop_since = t_us;
            self.events.push(SafetyEvent::EndStop);
        } else if !end_stop && self.end_stop {
            self.events.push(SafetyEvent::EndStopCleared);
        }
        self.end_stop = end_stop;

        if status.contains(StatusFlags::RX_ERROR) {
            self.counters.rx_errors += 1;
            if Self::due(&mut self.last_rx_log_us, t_us) {
                self.events.push(SafetyEvent::RxErrors {
                    total: self.counters.rx_errors,
                });
            }
        }
        if status.contains(StatusFlags::COMMAND_REJECTED) {
            self.counters.commands_rejected += 1;
            if Self::due(&mut self.last_rejected_log_us, t_us) {
                self.events.push(SafetyEvent::CommandsRejected {
                    total: self.counters.commands_rejected,
                });
            }
        }
    }

    /// Whether a rate-limited log is due at rig time `t_us` (and note it).
    fn due(last: &mut Option<u64>, t_us: u64) -> bool {
        let due = last.is_none_or(|l| t_us < l || t_us - l >= COUNTED_LOG_EVERY_US);
        if due {
            *last = Some(t_us);
        }
        due
    }

    /// The mean of the recently applied torques, clipped to the hold limit, N m.
    fn freeze_torques(&self) -> (f64, f64) {
        if self.applied.is_empty() {
            return (0.0, 0.0);
        }
        let n = self.applied.len() as f64;
        let (sa, sb) = self.applied.iter().fold((0.0, 0.0), |(a, b), &(x, y)| (a + x, b + y));
        let lim = self.cfg.hold_limit_nm;
        let clip = |t: f64| if t.is_finite() { t.clamp(-lim, lim) } else { 0.0 };
        (clip(sa / n), clip(sb / n))
    }
}

#[cfg(test)]
mod tests;
