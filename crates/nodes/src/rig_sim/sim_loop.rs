//! The simulated rig's loop: its clock, the line timing, one frame per period, the
//! truth it publishes.

#[allow(clippy::wildcard_imports)]
use super::*;

/// Microseconds since start on the monotonic clock, less the time paused: the rig's
/// clock. Shared by the main and the reader thread (clones see the same origin).
#[derive(Debug, Clone)]
pub(super) struct RigClock {
    /// `monotonic_ns()` at rig time 0, moved later by every pause (lockstep).
    origin_ns: Arc<AtomicU64>,
}

impl RigClock {
    pub(super) fn start() -> RigClock {
        RigClock {
            origin_ns: Arc::new(AtomicU64::new(monotonic_ns())),
        }
    }

    fn origin(&self) -> u64 {
        self.origin_ns.load(Ordering::Acquire)
    }

    pub(super) fn now_us(&self) -> u64 {
        monotonic_ns().saturating_sub(self.origin()) / 1_000
    }

    /// The host time (`monotonic_ns()`) of rig time `t_us`.
    pub(super) fn host_ns(&self, t_us: u64) -> u64 {
        self.origin().saturating_add(t_us.saturating_mul(1_000))
    }

    /// Stops rig time for `ns` of host time that has passed: rig time goes on from where
    /// it was `ns` ago (lockstep only; the free-running rig never pauses).
    pub(super) fn pause(&self, ns: u64) {
        self.origin_ns.fetch_add(ns, Ordering::AcqRel);
    }
}

/// Time on an 8N1 line of `len` bytes at `baud`, us, rounded up.
#[must_use]
pub fn line_time_us(len: usize, baud: u32) -> u64 {
    let bits = u64::try_from(len).unwrap_or(u64::MAX).saturating_mul(10);
    bits.saturating_mul(1_000_000).div_ceil(u64::from(baud.max(1)))
}

/// The frame schedule: slot `k` is sampled at `frame_time(k)` and sent at
/// `frame_time(k) + sensor_tx_us`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Timing {
    pub(super) rate_hz: u64,
    pub(super) period_us: u64,
    pub(super) sensor_tx_us: u64,
    pub(super) command_tx_us: u64,
}

impl Timing {
    pub(super) fn new(baud: u32, rate_hz: u32) -> Result<Timing, RigSimError> {
        let rate = u64::from(rate_hz.max(1));
        let period_us = 1_000_000 / rate;
        let sensor_tx_us = line_time_us(SENSOR_FRAME_LEN, baud);
        if sensor_tx_us > period_us {
            return Err(RigSimError::LineTooSlow {
                baud,
                rate: rate_hz,
                len: SENSOR_FRAME_LEN,
                frame_us: sensor_tx_us,
                period_us,
            });
        }
        Ok(Timing {
            rate_hz: rate,
            period_us,
            sensor_tx_us,
            command_tx_us: line_time_us(COMMAND_FRAME_LEN, baud),
        })
    }

    /// Sampling time of slot `k`, us (exact for any rate, no drift).
    pub(super) fn frame_time(&self, k: u64) -> u64 {
        k.saturating_mul(1_000_000) / self.rate_hz
    }

    /// When slot `k`'s last byte would leave the UART.
    pub(super) fn send_time(&self, k: u64) -> u64 {
        self.frame_time(k) + self.sensor_tx_us
    }

    /// The latest slot whose send time is at or before `now`.
    pub(super) fn slot_at(&self, now: u64) -> u64 {
        let t = now.saturating_sub(self.sensor_tx_us);
        // frame_time(k) <= t  <=>  k * 1e6 / rate <= t  <=>  k <= ((t + 1) * rate - 1) / 1e6
        ((t + 1) * self.rate_hz - 1) / 1_000_000
    }
}

/// The main thread's state.
pub(super) struct SimLoop {
    pub(super) pacer: Pacer,
    pub(super) rig: Rig,
    pub(super) timing: Timing,
    pub(super) clock: RigClock,
    pub(super) master: SerialPort,
    pub(super) rx: Receiver<RxEvent>,
    pub(super) host: Arc<AtomicBool>,
    /// The host state the main loop last acted on.
    pub(super) host_seen: bool,
    /// Commands read but not yet applied, in arrival (= due) order.
    pub(super) pending: VecDeque<(u64, Header, CommandFrame)>,
    /// Start the next write with a 0x00, ending whatever partial frame the host holds.
    pub(super) need_delimiter: bool,
    /// The last write timed out: try the next ones without waiting until one succeeds.
    pub(super) stalled: bool,
    /// Frames still to write into the pty before the first host opens it.
    pub(super) buffer_left: u64,
    /// Fault requests taken so far.
    pub(super) faults: super::faults::FaultIntake,
    /// Simulated time of the next look for fault requests, us.
    pub(super) next_fault_poll_us: u64,
    /// The transient after the latest fault.
    pub(super) window: Option<FaultWindow>,
    /// Wait for the host before each frame (`--lockstep`); `None`: free-running.
    pub(super) lockstep: Option<Lockstep>,
    pub(super) summary: RigSimSummary,
}

/// The bus ports of the loop.
pub(super) struct Ports<'a> {
    pub(super) bus: &'a Bus,
    pub(super) truth: &'a vsj_bus::Publisher<SimTruth>,
    pub(super) external_torque: &'a vsj_bus::Subscriber<ExternalTorque>,
    pub(super) faults: &'a vsj_bus::Subscriber<SimFault>,
}

impl SimLoop {
    pub(super) fn run(&mut self, ports: &Ports<'_>, health: &mut HealthReporter) {
        let bus = ports.bus;
        let mut k: u64 = 0;
        let max_behind = (u64::try_from(MAX_CATCH_UP.as_micros()).unwrap_or(u64::MAX) / self.timing.period_us).max(1);
        loop {
            // Wait until slot k's send time (at once if the loop is behind).
            match self.pacer.sleep_until(self.clock.host_ns(self.timing.send_time(k))) {
                Ok(true) => {}
                Ok(false) => return,
                Err(e) => {
                    warn!("pacing: {e}");
                    if bus.sleep(Duration::from_micros(self.timing.period_us)) == vsj_bus::WaitOutcome::Interrupted {
                        return;
                    }
                }
            }
            if bus.shutdown_requested() {
                return;
            }
            if self.lockstep.is_some() {
                self.lockstep_gate(k, bus);
            }
            let now = self.clock.now_us();
            let newest = self.timing.slot_at(now);
            if newest > k + max_behind {
                debug!(
                    "stalled {} us: skipping {} frame slots ({k}..{newest})",
                    now - self.timing.send_time(k),
                    newest - k
                );
                self.summary.overruns += newest - k;
                self.rig.skip_frames(newest - k);
                k = newest;
            } else if newest > k {
                // Late: this frame and the ones owed go out back to back.
                self.summary.late_frames += 1;
            }
            self.drain_rx();
            let frame_time = self.timing.frame_time(k);
            self.apply_commands_until(frame_time);
            self.rig.advance_to(frame_time);
            if let Ok(Some(ext)) = ports.external_torque.latest() {
                self.rig.set_external_torque(ext.tau_e);
            }
            if frame_time >= self.next_fault_poll_us {
                self.next_fault_poll_us = frame_time + super::faults::FAULT_POLL_US;
                self.poll_faults(ports.faults);
            }
            let (header, body) = self.rig.sample();
            self.summary.frames_sampled += 1;
            let sent = self.send_frame(&header, &body);
            if let Some(lockstep) = &mut self.lockstep {
                lockstep.sent((sent && self.host_seen).then_some(header.seq));
            }
            let t = self.rig.truth();
            self.observe(frame_time, &t);
            let mut truth = sim_truth(header.seq, &t);
            truth.sent_ns = if sent { monotonic_ns() } else { 0 };
            if let Err(e) = ports.truth.publish(truth) {
                debug!("sim-truth publish failed: {e}");
            }
            health.set_wait(self.pacer.report());
            health.cycle();
            k += 1;
        }
    }

    /// Applies the fault requests that came in since the last look, each id once.
    fn poll_faults(&mut self, sub: &vsj_bus::Subscriber<SimFault>) {
        let mut requests = Vec::new();
        if let Err(e) = sub.drain(|r| requests.push(r)) {
            debug!("receiving fault requests: {e}");
        }
        for req in requests {
            match self.faults.accept(&req) {
                None => debug!("fault request {} again: already applied", req.id),
                Some(Err(e)) => warn!("fault request {} refused: {e}", req.id),
                Some(Ok(fault)) => {
                    self.close_window();
                    let now = self.rig.now_us();
                    info!(
                        "fault injected (request {}): {} at rig time {:.3} s, frame {}",
                        req.id,
                        fault.describe(),
                        self.rig.rig_time_us() as f64 * 1e-6,
                        self.rig.firmware().newest_seq().map_or(0, |s| s.wrapping_add(1)),
                    );
                    self.window = Some(FaultWindow::open(fault, now, &self.rig.truth()));
                    self.rig.inject(fault);
                    self.summary.faults_injected += 1;
                    if fault == vsj_sim::Fault::Restart {
                        self.summary.restarts += 1;
                    }
                }
            }
        }
    }

    /// Takes the truth of the frame sampled at simulated time `now_us` into the peaks.
    fn observe(&mut self, now_us: u64, t: &Truth) {
        let s = &mut self.summary;
        s.peak_torque_a_nm = s.peak_torque_a_nm.max(t.torque_a.abs());
        s.peak_torque_b_nm = s.peak_torque_b_nm.max(t.torque_b.abs());
        if let Some(w) = &mut self.window {
            w.observe(now_us, t);
        }
    }

    /// Logs the transient after the latest fault and keeps its motion in the summary.
    fn close_window(&mut self) {
        if let Some(w) = self.window.take() {
            info!("after the {w}");
            let s = &mut self.summary;
            s.max_motion_after_fault_a_rad = s.max_motion_after_fault_a_rad.max(w.max_motion_rad.0);
            s.max_motion_after_fault_b_rad = s.max_motion_after_fault_b_rad.max(w.max_motion_rad.1);
        }
    }

    /// Moves what the reader thread found into the pending queue.
    pub(super) fn drain_rx(&mut self) {
        while let Ok(event) = self.rx.try_recv() {
            self.take(event);
        }
    }

    /// One event from the reader thread.
    fn take(&mut self, event: RxEvent) {
        match event {
            RxEvent::Command { due_us, header, body } => {
                if let Some(lockstep) = &mut self.lockstep
                    && lockstep.answer(body.answers_seq)
                {
                    info!("lockstep: the host answers again (frame {})", body.answers_seq);
                }
                self.pending.push_back((due_us, header, body));
            }
            RxEvent::Echo => self.summary.echoes_ignored += 1,
            RxEvent::Rejected(e) => {
                debug!("rejected a received run: {e}");
                self.summary.rx_errors += 1;
                self.rig.note_rx_error();
            }
        }
    }

    /// Stops rig time for the `ns` just passed (lockstep).
    fn pause(&mut self, ns: u64) {
        self.clock.pause(ns);
        if let Some(lockstep) = &mut self.lockstep {
            lockstep.paused(ns);
        }
    }

    /// Lockstep, before slot `k`: rig time does not run while this process was late or
    /// while the host has not answered the previous frame (up to the timeout).
    fn lockstep_gate(&mut self, k: u64, bus: &Bus) {
        let Some(timeout) = self.lockstep.as_ref().map(|l| l.timeout) else {
            return;
        };
        let period_ns = self.timing.period_us.saturating_mul(1_000);
        let late = monotonic_ns().saturating_sub(self.clock.host_ns(self.timing.send_time(k)));
        if late > 2 * period_ns {
            self.pause(late);
        }
        self.drain_rx();
        let Some(Gate::Wait(seq)) = self.lockstep.as_ref().map(Lockstep::gate) else {
            return;
        };
        let start = monotonic_ns();
        let deadline = start.saturating_add(u64::try_from(timeout.as_nanos()).unwrap_or(u64::MAX));
        let answered = loop {
            if self.lockstep.as_ref().map(Lockstep::gate) != Some(Gate::Wait(seq)) {
                break true;
            }
            let now = monotonic_ns();
            if now >= deadline || bus.shutdown_requested() {
                break false;
            }
            let slice = Duration::from_nanos(deadline - now).min(Duration::from_millis(20));
            match self.rx.recv_timeout(slice) {
                Ok(event) => self.take(event),
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => break false,
            }
        };
        self.pause(monotonic_ns().saturating_sub(start));
        if answered {
            // As if it had come within the period: applied before frame k is sampled.
            let frame_time = self.timing.frame_time(k);
            for (due, _, _) in &mut self.pending {
                *due = (*due).min(frame_time);
            }
        } else if let Some(lockstep) = &mut self.lockstep {
            lockstep.timed_out();
            warn!(
                "lockstep: frame {seq} not answered within {} ms; running in real time until the host answers again",
                timeout.as_millis()
            );
        }
    }

    /// Applies every pending command due at or before `t_us`, each at its own time.
    pub(super) fn apply_commands_until(&mut self, t_us: u64) {
        while let Some(&(due, header, body)) = self.pending.front() {
            if due > t_us {
                break;
            }
            self.pending.pop_front();
            self.rig.advance_to(due);
            let receipt = self.rig.receive_command(&header, &body);
            self.summary.commands_applied += 1;
            match receipt.outcome {
                CommandOutcome::Applied | CommandOutcome::Rearmed => {}
                CommandOutcome::Refused => self.summary.commands_refused += 1,
                CommandOutcome::OutOfOrder => {
                    self.summary.commands_out_of_order += 1;
                    debug!(
                        "ignored command {} answering frame {} (out of order or not sent)",
                        header.seq, body.answers_seq
                    );
                }
            }
            if receipt.is_stale_enable() {
                self.summary.stale_enables += 1;
            }
        }
    }

    /// Encodes, maybe corrupts, and writes one sensor frame (if a host is there); returns
    /// whether it went out whole.
    pub(super) fn send_frame(&mut self, header: &Header, body: &vsj_wire::SensorFrame) -> bool {
        let mut buf = [0u8; SENSOR_FRAME_LEN + 1];
        let (lead, frame) = buf.split_at_mut(1);
        let len = match vsj_wire::encode_sensor(header, body, frame) {
            Ok(n) => n,
            Err(e) => {
                error!("cannot encode sensor frame {}: {e}", header.seq);
                return false;
            }
        };
        if self.rig.corrupt_next() {
            let rig = &mut self.rig;
            if corrupt_one_data_byte(frame.get_mut(..len).unwrap_or_default(), |n| rig.random_index(n)).is_some() {
                self.summary.corrupted_frames += 1;
            }
        }

        let host = self.host.load(Ordering::Relaxed);
        if host != self.host_seen {
            self.host_seen = host;
            if host {
                info!("a host opened the pty");
                self.summary.host_connects += 1;
                self.need_delimiter = true;
            } else {
                info!("no host has the pty open: holding frames back");
            }
        }
        if !host {
            if self.summary.host_connects == 0 && self.buffer_left > 0 {
                return self.buffer_frame(frame.get(..len).unwrap_or_default(), header.seq);
            }
            self.summary.frames_without_host += 1;
            return false;
        }
        lead[0] = 0;
        let out = if self.need_delimiter {
            buf.get(..=len)
        } else {
            buf.get(1..=len)
        }
        .unwrap_or_default();
        match self.write_all(out) {
            Ok(()) => {
                self.summary.frames_sent += 1;
                self.need_delimiter = false;
                if self.stalled {
                    self.stalled = false;
                    self.set_write_timeout(WRITE_TIMEOUT);
                    debug!("pty writable again");
                }
                true
            }
            Err((written, e)) => {
                self.summary.dropped_frames += 1;
                if written > 0 {
                    // The host holds part of a frame: end it before the next one.
                    self.need_delimiter = true;
                }
                if e.kind() == ErrorKind::TimedOut {
                    if !self.stalled {
                        self.stalled = true;
                        self.set_write_timeout(Duration::ZERO);
                        debug!("pty full (the host is not reading): dropping frames");
                    }
                } else if e.raw_os_error() == Some(libc::EIO) {
                    // The host closed the slave between our check and the write.
                    self.host.store(false, Ordering::Relaxed);
                } else {
                    warn!("writing sensor frame {}: {e}", header.seq);
                }
                false
            }
        }
    }

    /// Writes one frame into the pty before any host has opened it (it waits in the
    /// slave's input); the first that does not fit ends the buffering.
    fn buffer_frame(&mut self, frame: &[u8], seq: u32) -> bool {
        match self.write_all(frame) {
            Ok(()) => {
                self.buffer_left -= 1;
                self.summary.frames_buffered_without_host += 1;
                self.summary.frames_sent += 1;
                if self.buffer_left == 0 {
                    info!(
                        "{} frames wait in the pty for its first host",
                        self.summary.frames_buffered_without_host
                    );
                }
                true
            }
            Err((written, e)) => {
                self.buffer_left = 0;
                self.summary.dropped_frames += 1;
                if written > 0 {
                    self.need_delimiter = true;
                }
                info!(
                    "the pty took {} frames before a host opened it (frame {seq}: {e}); buffering ends",
                    self.summary.frames_buffered_without_host
                );
                false
            }
        }
    }

    /// Writes all of `bytes`; on failure returns how many went out.
    pub(super) fn write_all(&self, bytes: &[u8]) -> Result<(), (usize, std::io::Error)> {
        let mut written = 0;
        while written < bytes.len() {
            match self.master.write(bytes.get(written..).unwrap_or_default()) {
                Ok(0) => return Err((written, ErrorKind::WriteZero.into())),
                Ok(n) => written += n,
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) => return Err((written, e)),
            }
        }
        Ok(())
    }

    pub(super) fn set_write_timeout(&mut self, t: Duration) {
        if let Err(e) = self.master.set_write_timeout(t) {
            warn!("setting the pty write timeout: {e}");
        }
    }

    /// Stops the reader thread and returns the summary.
    pub(super) fn finish(mut self, stop: &AtomicBool, reader: JoinHandle<()>) -> RigSimSummary {
        self.close_window();
        stop.store(true, Ordering::Relaxed);
        // Also unblocks a reader waiting for room in the queue: its send fails.
        drop(self.rx);
        if reader.join().is_err() {
            error!("the serial reader thread panicked");
        }
        self.summary.rig_time_us = self.rig.now_us();
        if let Some(l) = &self.lockstep {
            self.summary.lockstep_pauses = l.pauses;
            self.summary.lockstep_paused_us = l.paused_ns / 1_000;
            self.summary.lockstep_timeouts = l.timeouts;
        }
        info!("frame pacing: {}", self.pacer.stats());
        self.summary
    }
}

/// The bus sample of the ground truth for sensor frame `seq`.
pub(super) fn sim_truth(seq: u32, t: &Truth) -> SimTruth {
    let mut motors = 0;
    if t.enabled_a {
        motors |= SimTruth::MOTOR_A_ENABLED;
    }
    if t.enabled_b {
        motors |= SimTruth::MOTOR_B_ENABLED;
    }
    SimTruth {
        seq: u64::from(seq),
        rig_time_us: t.time_us,
        sent_ns: 0,
        theta_j: t.state.theta_j,
        omega_j: t.state.omega_j,
        stiffness: t.stiffness,
        damping: t.damping,
        theta_a: t.state.theta_a,
        theta_b: t.state.theta_b,
        omega_a: t.state.omega_a,
        omega_b: t.state.omega_b,
        torque_a: t.torque_a,
        torque_b: t.torque_b,
        tau_e: t.tau_e,
        motors_enabled: motors,
        watchdog_tripped: u8::from(t.watchdog_tripped),
        reserved: [0; 6],
    }
}

/// Flips one COBS **data** byte of the encoded frame `frame` (code bytes and the 0x00
/// delimiter are left alone, so the framing survives and the receiver sees a CRC error)
/// to another non-zero value. `random(n)` must return an index below `n`. Returns the
/// position changed, or `None` if the frame has no data byte.
pub fn corrupt_one_data_byte(frame: &mut [u8], mut random: impl FnMut(usize) -> usize) -> Option<usize> {
    // Walk the blocks: a code byte c is followed by c - 1 data bytes.
    let data_positions = |frame: &[u8]| {
        let mut positions = Vec::with_capacity(frame.len());
        let mut i = 0;
        while let Some(&code) = frame.get(i) {
            if code == 0 {
                break; // the delimiter
            }
            let end = (i + usize::from(code)).min(frame.len());
            positions.extend(i + 1..end);
            i = end;
        }
        positions
    };
    let positions = data_positions(frame);
    if positions.is_empty() {
        return None;
    }
    let pos = *positions.get(random(positions.len()).min(positions.len() - 1))?;
    let byte = frame.get_mut(pos)?;
    // Another value in 1..=255: shift by 1..=254 within the 255 non-zero values.
    let shift = 1 + random(254).min(253);
    let old = usize::from(*byte - 1);
    *byte = u8::try_from((old + shift) % 255 + 1).ok()?;
    Some(pos)
}
