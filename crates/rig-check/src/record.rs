//! What a session recorded: every sensor frame with its host arrival time, and every
//! command sent with the reason it was sent. The rules are judged from this alone.

use vsj_wire::{CommandFrame, DecodeCounters, Header, SensorFrame, StatusFlags};

/// A sensor frame as received.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameRec {
    /// Its header (`seq`, rig time `time_us` in us).
    pub header: Header,
    /// Its body.
    pub body: SensorFrame,
    /// When its bytes were read, host monotonic clock, ns since the session started.
    pub host_ns: u64,
}

impl FrameRec {
    /// Its status word.
    #[must_use]
    pub const fn status(&self) -> StatusFlags {
        self.body.status
    }

    /// Whether it reports DISARMED.
    #[must_use]
    pub const fn disarmed(&self) -> bool {
        self.body.status.contains(StatusFlags::DISARMED)
    }

    /// Whether it reports either motor enabled.
    #[must_use]
    pub const fn any_motor_enabled(&self) -> bool {
        self.body
            .status
            .intersects(StatusFlags::MOTOR_A_ENABLED.union(StatusFlags::MOTOR_B_ENABLED))
    }

    /// Whether it reports both motors enabled.
    #[must_use]
    pub const fn both_motors_enabled(&self) -> bool {
        self.body
            .status
            .contains(StatusFlags::MOTOR_A_ENABLED.union(StatusFlags::MOTOR_B_ENABLED))
    }
}

/// Why the check sent something.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Purpose {
    /// A command frame cut short (not a valid frame): the rig should report RX_ERROR.
    RxErrorProbe,
    /// A zero-torque enable while the rig is disarmed: must be refused.
    RefusedProbe,
    /// A disable answering a DISARMED frame: re-arms the rig.
    Arm,
    /// A zero-torque enable answering the first armed frame: must be applied.
    FirstEnable,
    /// A zero-torque enable answering each frame while armed.
    Stream,
    /// A disable that arrives late: its seq and `answers_seq` are older than those of
    /// the command before it. Must be ignored.
    DelayedCommand,
    /// A disable with a new seq answering an older frame than the command before it.
    /// Must be ignored.
    StaleAnswer,
    /// After a watchdog trip: a disable answering the frame before the disarm frame.
    /// Applied, but must not re-arm.
    StaleDisable,
    /// After a watchdog trip: a disable answering a frame the rig has not sent yet.
    /// Out of order: must be ignored, and must not re-arm.
    FutureAnswer,
    /// After a watchdog trip: a zero-torque enable. Must be refused.
    RefusedAfterTrip,
    /// After a watchdog trip: a disable answering the disarm frame itself. Re-arms.
    Rearm,
    /// A zero-torque enable answering the first frame armed again.
    RearmEnable,
    /// After re-arming: disables answering the frame before the one the last applied
    /// command answered, one per frame. Out of order: must be ignored, and must not keep
    /// the watchdog from expiring.
    OutOfOrderStream,
    /// The last command: a disable, leaving the motors off.
    FinalDisable,
}

impl Purpose {
    /// Whether the protocol requires the rig to apply this command (and so to echo it in
    /// `last_command_seq`): every disable that is not out of order, and the enables sent
    /// while the rig is armed.
    #[must_use]
    pub const fn applied(self) -> bool {
        matches!(
            self,
            Purpose::Arm
                | Purpose::FirstEnable
                | Purpose::Stream
                | Purpose::StaleDisable
                | Purpose::Rearm
                | Purpose::RearmEnable
                | Purpose::FinalDisable
        )
    }

    /// Whether this is one of the out-of-order probes.
    #[must_use]
    pub const fn out_of_order(self) -> bool {
        matches!(
            self,
            Purpose::DelayedCommand | Purpose::StaleAnswer | Purpose::FutureAnswer | Purpose::OutOfOrderStream
        )
    }
}

/// Something the check wrote to the rig.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sent {
    /// Why.
    pub purpose: Purpose,
    /// The command frame (for [`Purpose::RxErrorProbe`]: the frame that was cut short).
    pub header: Header,
    /// Its body.
    pub body: CommandFrame,
    /// How many sensor frames had been received when it was sent: frames from this index
    /// on came after it.
    pub after_frame: usize,
    /// When it was written, host clock, ns since the session started.
    pub host_ns: u64,
}

/// The watchdog test: when the check stopped sending.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Silence {
    /// Index in [`Recording::sent`] of the last command before the silence.
    pub last_sent: usize,
    /// Index in [`Recording::frames`] of the frame that command answered.
    pub answered_frame: usize,
}

/// Everything a session saw and did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Recording {
    /// The sensor frames, in arrival order.
    pub frames: Vec<FrameRec>,
    /// What was sent, in order.
    pub sent: Vec<Sent>,
    /// Frames received before the first command (the unanswered listening window).
    pub listen_frames: usize,
    /// The watchdog test's silence, if the rig was armed and streaming when it began.
    pub silence: Option<Silence>,
    /// Indices in [`Recording::frames`] of the first DISARMED frame of each time the rig
    /// disarmed while the check was streaming commands (then it re-armed the rig and
    /// streamed again).
    pub stream_trips: Vec<usize>,
    /// Runs the decoder rejected or counted after the first good frame (a partial frame
    /// at the start of the session is not counted).
    pub counters: DecodeCounters,
    /// Frames of the wrong type (command frames) received from the rig.
    pub foreign_frames: u64,
    /// Host clock at the end of the session, ns since it started.
    pub end_ns: u64,
}

impl Recording {
    /// Frames received after `sent` was written and before the next thing was written.
    #[must_use]
    pub fn window(&self, sent_index: usize) -> &[FrameRec] {
        let Some(s) = self.sent.get(sent_index) else {
            return &[];
        };
        let end = self
            .sent
            .get(sent_index + 1)
            .map_or(self.frames.len(), |next| next.after_frame);
        self.frames.get(s.after_frame..end.max(s.after_frame)).unwrap_or(&[])
    }

    /// The index of the first frame after `sent` that echoes its seq in
    /// `last_command_seq`, looking at most `limit` frames on.
    #[must_use]
    pub fn echo_of(&self, sent_index: usize, limit: usize) -> Option<usize> {
        let s = self.sent.get(sent_index)?;
        let frames = self.frames.get(s.after_frame..)?;
        frames
            .iter()
            .take(limit)
            .position(|f| f.body.last_command_seq == s.header.seq)
            .map(|i| s.after_frame + i)
    }

    /// Indices of the commands sent for `purpose`.
    pub fn sent_for(&self, purpose: Purpose) -> impl Iterator<Item = usize> + '_ {
        self.sent
            .iter()
            .enumerate()
            .filter(move |(_, s)| s.purpose == purpose)
            .map(|(i, _)| i)
    }
}

impl Recording {
    /// The session as CSV, in the order things happened: one line per sensor frame
    /// (`frame,index,seq,time_us,host_us,status,last_command_seq`) and per command sent
    /// (`sent,purpose,seq,answers_seq,enable,host_us`), after a `#` line naming both.
    #[must_use]
    pub fn to_csv(&self) -> String {
        use std::fmt::Write as _;
        let mut out = String::from(
            "# frame,index,seq,time_us,host_us,status,last_command_seq | sent,purpose,seq,answers_seq,enable,host_us\n",
        );
        let mut sent = self.sent.iter().peekable();
        for (i, f) in self.frames.iter().enumerate() {
            while let Some(s) = sent.next_if(|s| s.after_frame <= i) {
                let _ = writeln!(out, "{}", sent_line(s));
            }
            let _ = writeln!(
                out,
                "frame,{i},{},{},{},{:#06x},{}",
                f.header.seq,
                f.header.time_us,
                f.host_ns / 1000,
                f.status().bits(),
                f.body.last_command_seq
            );
        }
        for s in sent {
            let _ = writeln!(out, "{}", sent_line(s));
        }
        out
    }
}

fn sent_line(s: &Sent) -> String {
    format!(
        "sent,{:?},{},{},{:#x},{}",
        s.purpose,
        s.header.seq,
        s.body.answers_seq,
        s.body.enable.bits(),
        s.host_ns / 1000
    )
}
