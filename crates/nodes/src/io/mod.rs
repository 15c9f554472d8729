//! vsj-io: the bridge between the rig's serial line and the bus.
//!
//! Each sensor frame becomes a [`SensorSample`] in SI units, published with an event so
//! the active controller wakes. vsj-io then waits until the command deadline for that
//! controller's [`TorqueCommand`] with the same `seq` and sends it in the command frame;
//! with none in time it applies its hold law for that cycle and counts a miss. It also
//! runs the rig's arm handshake (`docs/protocol.md` section 12), arbitrates between
//! controllers (only the active one is obeyed; others are standby), publishes
//! [`IoStatus`], and survives a lost port: it reconnects with backoff and never exits
//! because of the port.

use std::os::fd::{AsRawFd, RawFd};
use std::path::PathBuf;
use std::time::{Duration, Instant};
use vsj_bus::HealthState;
use vsj_bus::PortState;

use serial2::SerialPort;
use vsj_bus::{
    ActivateServer, Arrival, Bus, CycleTiming, CycleWaiter, Instance, IoStatus, Publisher, SensorSample, Subscriber,
    TorqueCommand, WaitPolicy, WaitSource, Waited, Waiter, monotonic_ns,
};
use vsj_model::RigParams;
use vsj_wire::{Frame, Header, SensorFrame};

use crate::health::HealthReporter;

mod convert;
mod core;
pub mod safety;
mod sources;

pub use self::convert::SampleConverter;
pub use self::core::{Activation, CycleEnd, CycleStart, IoCycle, hold_torque, load_torque_from_force};
use self::sources::{Commands, PortFrames};

/// What vsj-io needs to run.
#[derive(Debug, Clone)]
pub struct IoOptions {
    /// The instance to publish in.
    pub instance: Instance,
    /// The rig: calibration, port, limits, hold law.
    pub rig: RigParams,
    /// Override of `rig.serial.port`.
    pub port: Option<String>,
    /// Override of `rig.io.command_deadline_us`, us.
    pub deadline_us: Option<u32>,
    /// How vsj-io waits for frames and commands (`VSJ_WAIT`; default `hybrid`).
    pub wait: WaitPolicy,
}

/// Totals at exit.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct IoSummary {
    /// Sensor frames decoded.
    pub frames: u64,
    /// Cycles in which the active controller's command missed the deadline.
    pub deadline_misses: u64,
    /// Times the port was (re)opened.
    pub connects: u64,
}

/// Why vsj-io stopped.
#[derive(Debug, thiserror::Error)]
pub enum IoError {
    /// The bus could not be opened.
    #[error("cannot open the bus: {0}")]
    Open(#[from] vsj_bus::OpenError),
    /// A bus port could not be created.
    #[error("cannot create a bus port: {0}")]
    Port(#[from] vsj_bus::PortError),
    /// The activation service could not be created.
    #[error("cannot create the controller activation service: {0}")]
    Rpc(#[from] vsj_bus::RpcError),
    /// The event waiter could not be created.
    #[error("cannot create the event waiter: {0}")]
    Wait(#[from] vsj_bus::WaitError),
    /// The instance is a replay: its samples are recorded, and must never reach motors.
    #[error(
        "instance {instance} has a {replay}: vsj-io never shares an instance with a replay \
         (stop the replay, or run the stack in another instance)"
    )]
    ReplayInInstance {
        /// The instance.
        instance: Instance,
        /// The replay, described (`replay of FILE (vsj replay, pid N)`).
        replay: String,
    },
}

/// Refuses an instance with a live replay in it (docs/recording.md, "Replaying"). Called
/// once vsj-io's own node exists, so a replay that starts at the same moment sees it.
fn refuse_replay(instance: &Instance) -> Result<(), IoError> {
    match vsj_bus::live_replay(instance) {
        Ok(Some(replay)) => Err(IoError::ReplayInInstance {
            instance: instance.clone(),
            replay: replay.describe(),
        }),
        Ok(None) => Ok(()),
        // The replay looks for vsj-io too, at its start and every second after.
        Err(e) => {
            tracing::warn!("cannot check instance {instance} for a replay: {e}");
            Ok(())
        }
    }
}

/// Where the port is: a device path, or the simulator's pty link.
fn port_path(instance: &Instance, port: &str) -> PathBuf {
    if port == crate::SIM_PORT {
        crate::sim_pty_link(instance)
    } else {
        PathBuf::from(port)
    }
}

/// How long vsj-io's own bus operations of one cycle normally take; beyond this they
/// are connection set-ups (new subscribers or publishers), which extend the deadline.
pub(crate) const HOUSEKEEPING_ALLOWANCE_NS: u64 = 20_000;

/// vsj-io polls for a command for twice the 99th percentile of the answer times it
/// caught by polling, plus this, ns ...
const ANSWER_MARGIN_NS: u64 = 20_000;
/// ... and at least this long, ns.
const MIN_ANSWER_POLL_NS: u64 = 50_000;
/// Slow answers in a row after which vsj-io warns that its controller cannot run.
const SLOW_ANSWERS_WARNING: u64 = 1_000;

/// Reconnect delays: 50 ms doubling to 1 s.
fn reconnect_backoff() -> vsj_rt::backoff::BackoffSchedule {
    vsj_rt::backoff::Backoff::from_ms([50, 1000]).schedule()
}

/// The I/O bridge's state between frames.
struct Bridge {
    instance: Instance,
    /// The decisions: see [`IoCycle`].
    core: IoCycle,
    /// The rig's command deadline after a frame's arrival.
    deadline: Duration,
    baud: u32,
    sensors: Publisher<SensorSample>,
    /// The latest sample is published but its waiters are not woken yet.
    notify_pending: bool,

    status: Publisher<IoStatus>,
    timing: Publisher<CycleTiming>,
    /// This cycle's timing record (rx set on arrival, tx after the write).
    cycle: CycleTiming,
    torque: Subscriber<TorqueCommand>,
    waiter: Waiter,
    /// Waits for the sensor frames.
    frame_wait: CycleWaiter,
    /// Waits for the controller's command, up to the deadline.
    command_wait: CycleWaiter,
    /// How long after the sample's publication the commands caught by polling came
    /// (their 99th percentile), ns.
    answer_time: vsj_bus::wait::cadence::QuantileTracker,
    /// When this cycle's sample was published, ns.
    cycle_published_ns: u64,
    /// Answers in a row found only after vsj-io stopped polling.
    slow_answers: u64,
    warned_slow_answers: bool,
    /// The last frame's (seq, rig time us), for the frame cadence.
    last_frame: Option<(u32, u64)>,
    /// Raises vsj-io over a controller that keeps its core past a cycle.
    guard: Option<crate::guard::DeadlineGuard>,
    /// When the guard last had to step in (for a rate-limited warning).
    last_boost_warning: Option<Instant>,
    activate: ActivateServer,
    health: HealthReporter,
    decoder: vsj_wire::Decoder,
    frames: Vec<Frame>,
    out: [u8; vsj_wire::MAX_FRAME_LEN],
    /// Frame in -> command out over the last 1-2 s (fixed memory, no sorting).
    latencies: vsj_stats::Windowed,
    summary: IoSummary,
    cycles: u64,
    port_state: PortState,
    rate: (Instant, u64, f64),
    last_status: Instant,
    /// When the last sensor frame arrived (`CLOCK_MONOTONIC` ns, 0: none yet).
    last_frame_ns: u64,
    /// The last sensor frame's status bits.
    last_rig_flags: u32,
    /// `io.frame_rate_hz`.
    expected_rate_hz: f64,
}

/// No frame for this long: the link is shown as gone (live values stale).
const LINK_STALE_NS: u64 = 100_000_000;

impl Bridge {
    /// The safety state to show: the policy's, or no link when frames stopped coming.
    fn safety_shown(&self) -> vsj_bus::SafetyState {
        if self.port_state != PortState::Connected
            || self.last_frame_ns == 0
            || monotonic_ns().saturating_sub(self.last_frame_ns) > LINK_STALE_NS
        {
            vsj_bus::SafetyState::NoLink
        } else {
            self.core.safety_state()
        }
    }

    /// Log each safety event once, with its cause.
    fn log_safety_events(&mut self) {
        for e in self.core.drain_safety_events() {
            if e.is_warning() {
                tracing::warn!("{e}");
            } else {
                tracing::info!("{e}");
            }
        }
    }

    fn publish_status(&mut self) {
        let recent = self.latencies.recent();
        let (p50, p99) = (recent.quantile_ns(0.5), recent.quantile_ns(0.99));
        let c = self.decoder.counters();
        let counters = self.core.safety_counters();
        let st = IoStatus {
            stamp_ns: monotonic_ns(),
            frames_ok: c.frames_ok,
            crc_errors: c.crc_errors,
            resyncs: c.resyncs,
            decode_errors: c.garbage + c.truncated + c.unknown_version + c.unknown_type + c.body_errors,
            deadline_misses: self.core.deadline_misses(),
            cycles: self.cycles,
            active_controller_id: self.core.active_controller(),
            latency_p50_ns: p50,
            latency_p99_ns: p99,
            rate_hz: self.rate.2,
            hold_active: u8::from(self.core.hold_active()),
            port_state: self.port_state.code(),
            safety: self.safety_shown().code(),
            seq_gaps: counters.seq_gaps,
            rx_errors: counters.rx_errors,
            commands_rejected: counters.commands_rejected,
            stale_frames: counters.stale_frames,
            late_answers: counters.late_answers,
            rig_restarts: counters.rig_restarts,
            last_frame_ns: self.last_frame_ns,
            rig_flags: self.last_rig_flags,
            expected_rate_hz: self.expected_rate_hz,
            ..IoStatus::default()
        };
        if let Err(e) = self.status.publish(st) {
            tracing::debug!("io status publish failed: {e}");
        }
        self.last_status = Instant::now();
    }

    fn maybe_publish_status(&mut self) {
        let now = Instant::now();
        let (t0, n0, _) = self.rate;
        let dt = now.duration_since(t0).as_secs_f64();
        if dt >= 1.0 {
            let frames = self.core.frames();
            self.rate = (now, frames, frames.saturating_sub(n0) as f64 / dt);
            self.latencies.rotate();
        }
        if now.duration_since(self.last_status) >= Duration::from_millis(100) {
            self.publish_status();
        }
    }

    /// Wait until the deadline (`monotonic_ns()`) for the active controller's command
    /// answering `seq`: polled (`hybrid`, `spin`) or slept on (`event`).
    fn await_command(&mut self, in_handover: bool, mut deadline_ns: u64) -> Option<TorqueCommand> {
        let mut source = Commands {
            torque: &self.torque,
            waiter: &mut self.waiter,
            cycle: &mut self.core,
            own_work_ns: 0,
        };
        // The sample is published but nobody is woken yet. A controller that polls on
        // this core gets it now (the yield hands it the core), and answers before the
        // wake-ups of the event-driven subscribers (one system call each, and on a slow
        // host a wake-up of another core each) are paid; a controller that sleeps gets
        // its wake-up right after.
        std::thread::yield_now();
        let early = source.take().ok().flatten();
        if early.is_some() {
            self.answer_time
                .observe(monotonic_ns().saturating_sub(self.cycle_published_ns));
        }
        if early.is_some() || source.cycle.active_controller() == 0 {
            // The notification goes out after the command frame (`after_cycle`).
            return early;
        }
        self.notify_pending = false;
        if let Err(e) = self.sensors.notify() {
            tracing::debug!("sensor notify failed: {e}");
        }
        // Poll only as long as answers usually take: a controller that cannot run while
        // vsj-io polls (time-shared beside a real-time vsj-io on its core) then still
        // gets the core, and its answer wakes vsj-io.
        // At a hand-over, up to the deadline: the new controller answers its first cycles
        // from beside the loop's core, woken by an event (see vsj-bus's ControllerNode),
        // and the core is not needed by it meanwhile.
        let poll_for = if in_handover {
            Duration::from_nanos(deadline_ns.saturating_sub(monotonic_ns()))
        } else {
            Duration::from_nanos(
                (2 * self.answer_time.value_ns() + ANSWER_MARGIN_NS).clamp(MIN_ANSWER_POLL_NS, u64::MAX),
            )
        };
        loop {
            match self.command_wait.wait_until_polling(&mut source, poll_for, deadline_ns) {
                Ok(Waited::Item(c, arrival)) => {
                    if arrival.caught == vsj_bus::Caught::Polling {
                        self.answer_time
                            .observe(arrival.at_ns.saturating_sub(self.cycle_published_ns));
                        self.slow_answers = 0;
                    } else {
                        self.note_slow_answer();
                    }
                    return Some(c);
                }
                // As for the publish: connecting a new controller's publisher is our work.
                Ok(Waited::Timeout) if source.own_work_ns > 0 => {
                    deadline_ns += std::mem::take(&mut source.own_work_ns);
                }
                Ok(Waited::Timeout | Waited::Interrupted) => return None,
                Err(e) => {
                    tracing::warn!("waiting for the controller failed: {e}");
                    return None;
                }
            }
        }
    }

    /// Reads the pending commands once, without waiting: they mark their controllers as
    /// standby (ready to be activated).
    fn read_commands(&mut self) {
        let mut source = Commands {
            torque: &self.torque,
            waiter: &mut self.waiter,
            cycle: &mut self.core,
            own_work_ns: 0,
        };
        let _ = source.take();
    }

    /// Publishes a frame that is not answered (an older one of a read), without waking
    /// anyone: its sample is flagged stale.
    fn on_skipped_sensor(&mut self, header: &Header, body: &SensorFrame, host_rx_ns: u64) {
        let sample = self.core.skip(header, body, host_rx_ns);
        match self.sensors.publish(sample) {
            Ok(_) => self.notify_pending = true,
            Err(e) => tracing::warn!("sensor publish failed: {e}"),
        }
    }

    /// An answer that came only after vsj-io stopped polling for it. Many in a row mean
    /// the controller cannot run while vsj-io polls: say so, once.
    fn note_slow_answer(&mut self) {
        self.slow_answers += 1;
        if self.slow_answers == SLOW_ANSWERS_WARNING && !self.warned_slow_answers {
            self.warned_slow_answers = true;
            tracing::warn!(
                "controller {}: its last {SLOW_ANSWERS_WARNING} commands came only after vsj-io stopped polling for \
                 them: it seems unable to run while vsj-io polls (a time-shared process on vsj-io's core?). Run it \
                 at vsj-io's real-time priority (vsj-bus's ControllerNode takes VSJ_REALTIME_PRIORITY), on another \
                 core, or give vsj-io `wait = \"event\"`",
                self.core.active_controller()
            );
        }
    }

    /// Serve pending activation requests at this cycle boundary.
    fn serve_activations(&mut self, current_seq: u64) {
        loop {
            let incoming = match self.activate.receive() {
                Ok(Some(i)) => i,
                Ok(None) => return,
                Err(e) => {
                    tracing::warn!("activation receive failed: {e}");
                    return;
                }
            };
            let req = incoming.request();
            let activation = self.core.activate(req.controller_id, current_seq);
            let resp = activation.response;
            if req.controller_id == vsj_bus::ActivateRequest::OPERATOR_ARM {
                tracing::info!(
                    "operator arm request: {}",
                    match resp.reason {
                        vsj_bus::ActivateResponse::ARMED => "latch cleared, re-enabling",
                        vsj_bus::ActivateResponse::ARM_NOT_REQUIRED => "nothing to re-arm",
                        _ => "refused: the E-stop is still pressed",
                    }
                );
            }
            if let Some(old) = activation.switched_from {
                tracing::info!(
                    "controller {} active from cycle {} (was {})",
                    req.controller_id,
                    resp.switched_at_seq,
                    if old == 0 { "none".to_string() } else { old.to_string() }
                );
            }
            if let Err(e) = incoming.respond(resp) {
                tracing::warn!("activation response failed: {e}");
            }
        }
    }

    /// Handle one sensor frame; returns the command frame bytes to send.
    fn on_sensor(&mut self, header: &Header, body: &SensorFrame, host_rx_ns: u64, port_fd: RawFd) -> usize {
        let start = self.core.begin(header, body, host_rx_ns);
        let t_publish = monotonic_ns();
        match self.sensors.publish(start.sample) {
            Ok(_) => self.notify_pending = true,
            Err(e) => tracing::warn!("sensor publish failed: {e}"),
        }
        let published_ns = monotonic_ns();
        self.cycle_published_ns = published_ns;
        // The deadline bounds the controller's lateness, not vsj-io's own bus work: when
        // iceoryx2 connected a new subscriber inside this publish (a tool or a controller
        // that just started), the time it took is added to the deadline.
        let own_work = (published_ns - t_publish).saturating_sub(HOUSEKEEPING_ALLOWANCE_NS);
        self.cycles += 1;
        let cmd = if start.await_command && start.controller_drives {
            self.await_command(start.in_handover, start.deadline_ns.saturating_add(own_work))
        } else {
            if start.await_command {
                // Not driving (safety): read the commands only to see who stands by.
                self.read_commands();
            }
            None
        };
        let command_ns = if cmd.is_some() { monotonic_ns() } else { 0 };
        let Some(end) = self.core.end_with(cmd, input_waiting(port_fd)) else {
            return 0;
        };
        if end.hold_engaged {
            tracing::debug!("hold engaged at cycle {}", start.sample.seq);
        }
        self.cycle = CycleTiming {
            seq: start.sample.seq,
            rx_ns: host_rx_ns,
            published_ns,
            command_ns,
            hold: u8::from(end.hold),
            missed: u8::from(end.missed),
            ..CycleTiming::default()
        };
        if !end.send {
            return 0;
        }
        match vsj_wire::encode_command(&end.header, &end.frame, &mut self.out) {
            Ok(n) => n,
            Err(e) => {
                tracing::error!("cannot encode a command frame: {e}");
                0
            }
        }
    }

    /// Work that must not delay a command frame, done after it is written: serve
    /// controller activations (the switch takes effect from the next cycle), and let
    /// iceoryx2 connect new subscribers and publishers now rather than inside the next
    /// cycle's critical path (a process that just started, e.g. a swapped-in controller).
    fn after_cycle(&mut self) {
        if let Some(g) = &self.guard {
            if g.settle() {
                tracing::debug!("cycle {}: the deadline guard had raised vsj-io", self.cycle.seq);
                if self
                    .last_boost_warning
                    .is_none_or(|t| t.elapsed() >= Duration::from_secs(10))
                {
                    tracing::info!(
                        "cycle {}: a cycle was overdue by more than two periods (a late frame, a stalled host, or \
                         a controller keeping vsj-io's core); the deadline guard raised vsj-io over the \
                         controller for it ({} times since start)",
                        self.cycle.seq,
                        g.boosts()
                    );
                    self.last_boost_warning = Some(Instant::now());
                }
            }
            // The next cycle should be done within two periods and a deadline.
            let period = self.frame_wait.period_ns();
            let deadline = u64::try_from(self.deadline.as_nanos()).unwrap_or(u64::MAX);
            g.expect_by(monotonic_ns().saturating_add(2 * period).saturating_add(deadline));
        }
        if std::mem::take(&mut self.notify_pending)
            && let Err(e) = self.sensors.notify()
        {
            tracing::debug!("sensor notify failed: {e}");
        }
        self.serve_activations(self.cycle.seq);
        self.log_safety_events();
        if let Err(e) = self.sensors.update_connections() {
            tracing::debug!("sensor connections: {e}");
        }
        if let Err(e) = self.torque.has_samples() {
            tracing::debug!("torque connections: {e}");
        }
    }

    fn reset_link_state(&mut self) {
        self.decoder.reset();
        self.core.reset_link();
        self.frame_wait.reset();
        self.last_frame = None;
    }

    /// Tells the frame waiter when the newest frame of a read came, how many rig periods
    /// after the previous one, and the period on the rig's clock.
    fn note_frame_arrival(&mut self, header: &Header, arrival: Arrival) {
        let slots = match self.last_frame {
            Some((seq, t_us)) => {
                let slots = u64::from(header.seq.wrapping_sub(seq));
                if slots > 0 && slots < 1_000 && header.time_us > t_us {
                    let per_slot = (header.time_us - t_us) / slots;
                    if (1..=100_000).contains(&per_slot) {
                        self.frame_wait.set_period(Duration::from_micros(per_slot));
                    }
                    slots
                } else {
                    // A restarted rig: start the cadence anew.
                    self.frame_wait.reset();
                    1
                }
            }
            None => 1,
        };
        self.frame_wait.arrived(arrival, slots);
        self.last_frame = Some((header.seq, header.time_us));
    }
}

/// Open the port, or explain why not.
/// The port's reads never block: vsj-io sleeps on its descriptor (or polls it) itself.
fn open_port(path: &PathBuf, baud: u32) -> std::io::Result<SerialPort> {
    let mut port = SerialPort::open(path, baud)?;
    port.set_read_timeout(Duration::ZERO)?;
    port.set_write_timeout(Duration::from_millis(5))?;
    Ok(port)
}

/// Whether bytes wait to be read on `fd` (a newer frame came in), without blocking.
fn input_waiting(fd: RawFd) -> bool {
    use vsj_bus::wait::WaitClock as _;
    let mut fds = [vsj_bus::wait::pollfd(fd)];
    // A deadline already passed: a poll with a zero timeout.
    vsj_bus::wait::SystemClock.block(&mut fds, Some(0)).is_ok() && fds[0].revents & libc::POLLIN != 0
}

/// Drops what waited in the port's input (frames sent before vsj-io opened it): the
/// driver's buffer, then whatever a non-blocking read still finds.
fn drain_input(port: &SerialPort, path: &std::path::Path) {
    if let Err(e) = port.discard_input_buffer() {
        tracing::debug!("cannot discard the input of {}: {e}", path.display());
    }
    let mut buf = [0u8; 4096];
    let mut dropped = 0usize;
    // Bounded: a rig that streams faster than we read cannot keep us here.
    for _ in 0..64 {
        match port.read(&mut buf) {
            Ok(n) if n > 0 => dropped += n,
            _ => break,
        }
    }
    tracing::info!(
        "discarded the input that waited in {} (never answered){}",
        path.display(),
        if dropped > 0 {
            format!("; {dropped} bytes more came in meanwhile, dropped too")
        } else {
            String::new()
        }
    );
}

/// How long a frame wait lasts before vsj-io publishes its status and health anyway.
const IDLE_TICK: Duration = Duration::from_millis(20);

/// Run vsj-io until SIGINT/SIGTERM.
pub fn run(opts: IoOptions) -> Result<IoSummary, IoError> {
    let bus = Bus::open(&opts.instance, vsj_bus::IO_NODE)?;
    refuse_replay(&opts.instance)?;
    let torque = bus.subscriber::<TorqueCommand>()?;
    let mut waiter = Waiter::new()?;
    waiter.watch(&torque)?;
    let port_name = opts.port.clone().unwrap_or_else(|| opts.rig.serial.port.clone());
    let path = port_path(&opts.instance, &port_name);
    let deadline = Duration::from_micros(u64::from(opts.deadline_us.unwrap_or(opts.rig.io.command_deadline_us)));
    let mut b = Bridge {
        core: IoCycle::new(&opts.rig, deadline),
        deadline,
        baud: opts.rig.serial.baud,
        sensors: bus.publisher::<SensorSample>()?,
        notify_pending: false,

        status: bus.publisher::<IoStatus>()?,
        timing: bus.publisher::<CycleTiming>()?,
        cycle: CycleTiming::default(),
        torque,
        waiter,
        frame_wait: CycleWaiter::new(opts.wait, NOMINAL_PERIOD),
        command_wait: CycleWaiter::new(opts.wait, NOMINAL_PERIOD),
        answer_time: vsj_bus::wait::cadence::QuantileTracker::new(0.99, 30_000, 1_000, 1_000, 10_000_000),
        cycle_published_ns: 0,
        slow_answers: 0,
        warned_slow_answers: false,
        last_frame: None,
        guard: crate::guard::DeadlineGuard::start(),
        last_boost_warning: None,
        activate: bus.activate_server()?,
        health: HealthReporter::new(&bus, "vsj-io", HealthState::Waiting)?,
        decoder: vsj_wire::Decoder::new(),
        frames: Vec::with_capacity(64),
        out: [0; vsj_wire::MAX_FRAME_LEN],
        latencies: vsj_stats::Windowed::default(),
        summary: IoSummary::default(),
        cycles: 0,
        port_state: PortState::Reconnecting,
        rate: (Instant::now(), 0, 0.0),
        last_status: Instant::now(),
        last_frame_ns: 0,
        last_rig_flags: 0,
        expected_rate_hz: opts.rig.io.frame_rate_hz,
        instance: opts.instance.clone(),
    };
    tracing::info!(
        "vsj-io: instance {}, port {} ({}), waits for frames and commands by {}",
        b.instance,
        port_name,
        path.display(),
        opts.wait.mode
    );
    let mut backoff = reconnect_backoff();
    'outer: loop {
        // (Re)connect.
        let port = loop {
            if bus.shutdown_requested() {
                break 'outer;
            }
            match open_port(&path, b.baud) {
                Ok(p) => break p,
                Err(e) => {
                    b.port_state = if b.summary.connects == 0 {
                        PortState::Reconnecting
                    } else {
                        PortState::Lost
                    };
                    let wait = backoff.next_delay();
                    tracing::debug!("cannot open {}: {e}; retrying in {wait:?}", path.display());
                    b.publish_status();
                    b.health.tick();
                    let _ = bus.sleep(wait);
                }
            }
        };
        b.summary.connects += 1;
        b.port_state = PortState::Connected;
        b.reset_link_state();
        // What waited in the port's input is old: never answer it.
        drain_input(&port, &path);
        b.health.set_state(HealthState::Running);
        tracing::info!("port {} open", path.display());
        b.publish_status();
        let mut last_frame = Instant::now();
        let port_fd = vsj_bus::wait::pollfd(port.as_raw_fd());
        loop {
            if bus.shutdown_requested() && !b.core.is_stopping() {
                // Shutdown order: controllers are stopped first; vsj-io holds, then sends
                // a few disable commands so the rig switches the motors off.
                tracing::info!("stopping: disabling the motors");
                b.core.stop(3);
                // Go on reading frames to answer them with disables.
                b.frame_wait.set_stop_on_shutdown(false);
                b.command_wait.set_stop_on_shutdown(false);
            }
            if b.core.stop_done() {
                break 'outer;
            }
            if b.core.is_stopping() && last_frame.elapsed() > Duration::from_millis(200) {
                break 'outer;
            }
            let mut frames = std::mem::take(&mut b.frames);
            frames.clear();
            let waited = {
                let mut source = PortFrames {
                    port: &port,
                    decoder: &mut b.decoder,
                    frames: &mut frames,
                    fds: [port_fd],
                    buf: [0; 512],
                    sensors: &b.sensors,
                    torque: &b.torque,
                };
                b.frame_wait.wait(&mut source, IDLE_TICK)
            };
            let arrival = match waited {
                Ok(Waited::Item((), arrival)) => arrival,
                Ok(Waited::Timeout | Waited::Interrupted) => {
                    if let Some(g) = &b.guard {
                        g.idle();
                    }
                    b.frames = frames;
                    b.maybe_publish_status();
                    b.health.tick();
                    if last_frame.elapsed() > Duration::from_millis(500) && b.core.frames() > 0 {
                        tracing::debug!("no frames for 500 ms");
                    }
                    continue;
                }
                Err(e) => {
                    b.frames = frames;
                    tracing::warn!("port {} lost: {e}", path.display());
                    break;
                }
            };
            let rx_ns = arrival.at_ns;
            last_frame = Instant::now();
            b.last_frame_ns = rx_ns;
            let mut write_failed = false;
            let mut newest = None;
            // Every frame is published (none is lost to the record); only the newest of a
            // read is answered: the older ones are stale (docs/protocol.md section 11).
            let newest_index = frames.iter().rposition(|f| matches!(f, Frame::Sensor { .. }));
            for (i, f) in frames.iter().enumerate() {
                if let Frame::Sensor { header, body } = f {
                    b.last_rig_flags = body.status.bits();
                    if Some(i) != newest_index {
                        b.on_skipped_sensor(header, body, rx_ns);
                        continue;
                    }
                    newest = Some(*header);
                    let len = b.on_sensor(header, body, rx_ns, port.as_raw_fd());
                    b.cycle.encoded_ns = monotonic_ns();
                    if len > 0
                        && let Err(e) = port.write_all(b.out.get(..len).unwrap_or(&[]))
                    {
                        tracing::warn!("write to {} failed: {e}", path.display());
                        write_failed = true;
                        break;
                    }
                    let tx_ns = monotonic_ns();
                    b.latencies.record_ns(tx_ns.saturating_sub(rx_ns));
                    b.cycle.tx_ns = tx_ns;
                    if let Err(e) = b.timing.publish(b.cycle) {
                        tracing::debug!("cycle timing publish failed: {e}");
                    }
                    b.after_cycle();
                    b.health.set_wait(b.frame_wait.report());
                    b.health.cycle();
                }
            }
            if let Some(h) = newest {
                b.note_frame_arrival(&h, arrival);
            }
            b.frames = frames;
            b.maybe_publish_status();
            if write_failed {
                break;
            }
        }
        if let Some(g) = &b.guard {
            g.idle();
        }
        // The port is gone: safe state. Nothing can reach the rig; its watchdog disarms
        // it. Forget the hold target: positions will be re-read after reconnecting.
        b.port_state = PortState::Lost;
        b.core.reset_link();
        b.health.set_state(HealthState::Fault);
        b.publish_status();
        backoff = reconnect_backoff();
        let _ = bus.sleep(backoff.next_delay());
    }
    b.health.set_state(HealthState::Stopping);
    b.publish_status();
    tracing::info!(
        "frame waits ({}): {}; command waits: {}; deadline guard raised vsj-io {} times",
        b.frame_wait.policy().mode,
        b.frame_wait.stats(),
        b.command_wait.stats(),
        b.guard.as_ref().map_or(0, crate::guard::DeadlineGuard::boosts)
    );
    b.summary.frames = b.core.frames();
    b.summary.deadline_misses = b.core.deadline_misses();
    Ok(b.summary)
}

/// The frame period assumed until the rig's clock tells the real one.
const NOMINAL_PERIOD: Duration = Duration::from_millis(1);
