//! `vsj-rig-sim`: the simulated rig firmware on a pty, paced in real time.
//!
//! The plant, sensors and firmware are [`vsj_sim::Rig`]; this module puts it on a
//! pseudo-terminal and runs it against a monotonic clock, as firmware on a
//! microcontroller would run against its timer:
//!
//! - **One sensor frame per period** (`timing.frame_rate_hz`). Frame `k` is sampled at
//!   rig time `k * period` and handed to the pty when its last byte would have left a
//!   UART at `serial.baud` (8N1, 10 bits per byte): a pty has no baud rate of its own.
//! - **Commands** are timestamped when their bytes are read and applied, in rig-time
//!   order, at arrival + their own transmission time (`advance_to` then
//!   `receive_command`), before any frame sampled later. The physics therefore does not
//!   depend on when this process happens to run, only the send times jitter.
//! - **The rig clock is kept.** Frame `k` always carries rig time `k * period` and seq
//!   `k`. A loop that wakes late sends the frames it owes back to back, each with its
//!   own time; it never stretches the period. Only a stall of more than
//!   [`MAX_CATCH_UP`] skips slots (`overruns`, a gap in seq that vsj-io counts).
//! - **No host** (every slave fd closed: the master reads EIO): nothing is written, the
//!   rig keeps simulating, and frames flow again as soon as a host opens the slave.
//!   A write that cannot complete within [`WRITE_TIMEOUT`] drops the frame; the loop is
//!   never blocked longer than that. Exception, on purpose:
//!   [`RigSimOptions::buffer_frames_without_host`] frames are written before the first
//!   host opens the pty; the pty keeps them (about 20 KB, some 450 frames) and the host
//!   finds them waiting in its input when it opens the device: *stale frames at
//!   connect*. A frame that no longer fits ends the buffering.
//! - **Fault injection** (`vsj fault`): [`SimFault`] requests on the bus, looked for every
//!   few ms of rig time, each id applied once at a frame boundary ([`vsj_sim::Fault`]:
//!   a sensor fault, the E-stop pressed or released, a rig restart). The transient after
//!   each fault (peak torque, motor motion) is logged when the next one comes and at the
//!   end.
//!
//! # Threads and timing
//! A **reader thread** sleeps on the master's descriptor
//! ([`vsj_bus::wait::wait_readable`], 20 ms at a time to notice a stop request), reads
//! without blocking, stamps each chunk with the rig clock the moment it has it, decodes
//! it and queues the events. The **main thread** waits until the next frame's send time
//! with a [`Pacer`] by the process's wait policy (`VSJ_WAIT`; `hybrid` by default: it
//! sleeps until shortly before the send time and polls the clock for the rest, so the
//! frames leave on time as a firmware timer's would), with 1 ns timer slack, drains the
//! queue and does the frame. The main thread never polls the line: after a frame it
//! sleeps, leaving its core to the kernel worker that moves the bytes through the pty.

use std::collections::VecDeque;
use std::fmt;
use std::io::{ErrorKind, Write};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, sync_channel};
use std::thread::JoinHandle;
use std::time::Duration;
use vsj_bus::HealthState;

use serial2::SerialPort;
use tracing::{debug, error, info, warn};
use vsj_bus::{
    Bus, ExternalTorque, Instance, OpenError, Pacer, PortError, SimFault, SimTruth, WaitPolicy, monotonic_ns,
};
use vsj_model::RigParams;
use vsj_sim::{CommandOutcome, FaultWindow, Rig, SimConfig, Truth};
use vsj_wire::{COMMAND_FRAME_LEN, CommandFrame, DecodeError, Decoder, Frame, Header, SENSOR_FRAME_LEN};

use crate::health::HealthReporter;

/// The longest stall the simulator makes up for by sending the frames it owes back to
/// back; after a longer one (the process was stopped) it skips to the present and counts
/// the skipped slots as `overruns`.
pub const MAX_CATCH_UP: Duration = Duration::from_millis(500);

/// How long a write may wait for room in the pty before the frame is dropped.
pub const WRITE_TIMEOUT: Duration = Duration::from_millis(2);

mod faults;
mod link;
mod lockstep;
mod reader;
mod sim_loop;

use link::LinkGuard;
use lockstep::{Gate, Lockstep};
use reader::{ReaderCtx, RxEvent};
use sim_loop::{RigClock, SimLoop, Timing};
pub use sim_loop::{corrupt_one_data_byte, line_time_us};

/// How long the reader thread blocks in one `read` (bounds how fast it notices a stop).
const READ_TIMEOUT: Duration = Duration::from_millis(20);

/// How often the reader thread retries while no host has the slave open.
const NO_HOST_RETRY: Duration = Duration::from_millis(5);

/// Events queued by the reader thread (about one second of commands at 1 kHz).
const RX_QUEUE: usize = 1024;

/// The process name in [`Health`] and of the iceoryx2 node.
pub const NODE_NAME: &str = "vsj-rig-sim";

/// What [`run`] needs.
#[derive(Debug, Clone)]
pub struct RigSimOptions {
    /// The vsj instance (bus and runtime directory).
    pub instance: Instance,
    /// The rig: physics, and `serial.baud` for the pacing.
    pub rig: RigParams,
    /// The simulated hardware: rates, sensors, firmware, faults.
    pub sim: SimConfig,
    /// Where to link the pty's slave device (default [`sim_pty_link`](crate::sim_pty_link)).
    pub link: PathBuf,
    /// Overrides `sim.faults.corrupt_probability` when set.
    pub corrupt_probability: Option<f64>,
    /// How the main thread waits for each frame's send time.
    pub wait: WaitPolicy,
    /// Frames written into the pty before the first host opens it (default 0: none), so
    /// that they wait in the host's input when it connects.
    pub buffer_frames_without_host: u64,
    /// Lockstep with the host ([`lockstep`]): before each frame, wait up to this long for
    /// the answer to the previous one, with rig time paused. `None` (the default): free-
    /// running, as a rig.
    pub lockstep: Option<Duration>,
    /// The simulated plant's physics (strings, link, motors, damping, the initial slack)
    /// when it differs from `rig`'s: the rest of the stack keeps the rig file, so this is
    /// how a calibration is rehearsed. `None`: the plant is the rig file.
    pub plant: Option<(PathBuf, RigParams)>,
}

impl RigSimOptions {
    /// Options with the default link of `instance` and the configured fault rate.
    #[must_use]
    pub fn new(instance: Instance, rig: RigParams, sim: SimConfig) -> RigSimOptions {
        RigSimOptions {
            link: crate::sim_pty_link(&instance),
            instance,
            rig,
            sim,
            corrupt_probability: None,
            wait: WaitPolicy::default(),
            buffer_frames_without_host: 0,
            lockstep: None,
            plant: None,
        }
    }
}

/// What a run did, returned when it stops.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct RigSimSummary {
    /// Sensor frames sampled (sent, dropped, or sampled while no host was connected).
    pub frames_sampled: u64,
    /// Sensor frames written completely to the pty.
    pub frames_sent: u64,
    /// Frames dropped because the pty had no room within [`WRITE_TIMEOUT`] (a host that
    /// does not read) or the write failed.
    pub dropped_frames: u64,
    /// Frames sampled while no host had the pty open (not written).
    pub frames_without_host: u64,
    /// Frames written into the pty before the first host opened it
    /// ([`RigSimOptions::buffer_frames_without_host`]; also counted as sent).
    pub frames_buffered_without_host: u64,
    /// Frame slots skipped because the loop stalled for longer than [`MAX_CATCH_UP`].
    pub overruns: u64,
    /// Frames sent after their send time because the loop woke late (made up for by
    /// sending back to back; their rig times are exact).
    pub late_frames: u64,
    /// Sensor frames corrupted on purpose (fault injection).
    pub corrupted_frames: u64,
    /// Valid command frames handed to the firmware (it refuses enables while disarmed
    /// and ignores out-of-order commands: the next two counts).
    pub commands_applied: u64,
    /// Enable commands the firmware refused because the rig was disarmed.
    pub commands_refused: u64,
    /// Commands the firmware ignored: they answered a frame older than the last applied
    /// command's, or one it had not sent (`docs/protocol.md` section 11).
    pub commands_out_of_order: u64,
    /// Enable commands that answered a frame 2 or more frames behind the newest frame
    /// sent when they arrived (whatever the firmware did with them).
    pub stale_enables: u64,
    /// Received runs the firmware's decoder rejected (COBS, CRC, version, type, length).
    pub rx_errors: u64,
    /// Sensor frames received (an echo of our own output); ignored.
    pub echoes_ignored: u64,
    /// Times a host opened the pty.
    pub host_connects: u64,
    /// Fault requests applied (`vsj fault`).
    pub faults_injected: u64,
    /// Rig restarts among them.
    pub restarts: u64,
    /// Peak |applied torque| of motor A over the run, N m.
    pub peak_torque_a_nm: f64,
    /// Peak |applied torque| of motor B over the run, N m.
    pub peak_torque_b_nm: f64,
    /// Largest |motor A angle change| after a fault, from its angle when the fault came,
    /// over every fault of the run, rad (0 without faults).
    pub max_motion_after_fault_a_rad: f64,
    /// The same for motor B, rad.
    pub max_motion_after_fault_b_rad: f64,
    /// Simulated time at the end, us (since the simulator started: across rig restarts).
    pub rig_time_us: u64,
    /// Lockstep: times rig time was paused for the host or for this process.
    pub lockstep_pauses: u64,
    /// Lockstep: host time rig time spent paused, us.
    pub lockstep_paused_us: u64,
    /// Lockstep: frames the host did not answer within the timeout (then free-running).
    pub lockstep_timeouts: u64,
}

impl fmt::Display for RigSimSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{:.3} s: {} frames sampled, {} sent, {} dropped, {} without host, {} late, {} overruns, \
             {} corrupted, {} buffered before the first host; {} commands received ({} refused, {} out of \
             order), stale_enables {}, {} rx errors, {} echoes ignored; {} host connects; {} faults injected \
             ({} restarts); peak |torque| A {:.3} B {:.3} N m; max |motor motion| after a fault A {:.3} B {:.3} rad; \
             lockstep: {} pauses ({:.3} s), {} timeouts",
            self.rig_time_us as f64 * 1e-6,
            self.frames_sampled,
            self.frames_sent,
            self.dropped_frames,
            self.frames_without_host,
            self.late_frames,
            self.overruns,
            self.corrupted_frames,
            self.frames_buffered_without_host,
            self.commands_applied,
            self.commands_refused,
            self.commands_out_of_order,
            self.stale_enables,
            self.rx_errors,
            self.echoes_ignored,
            self.host_connects,
            self.faults_injected,
            self.restarts,
            self.peak_torque_a_nm,
            self.peak_torque_b_nm,
            self.max_motion_after_fault_a_rad,
            self.max_motion_after_fault_b_rad,
            self.lockstep_pauses,
            self.lockstep_paused_us as f64 * 1e-6,
            self.lockstep_timeouts,
        )
    }
}

/// Why the simulator could not start (once running, it only stops on a signal).
#[derive(Debug, thiserror::Error)]
pub enum RigSimError {
    /// The corrupt probability override is outside [0, 1].
    #[error("corrupt probability must be in [0, 1] (got {0})")]
    CorruptProbability(f64),
    /// The line is too slow for the frame rate: a frame would not finish before the next.
    #[error(
        "serial.baud = {baud} is too slow for timing.frame_rate_hz = {rate}: a {len}-byte sensor \
         frame takes {frame_us} us on an 8N1 line, the frame period is {period_us} us"
    )]
    LineTooSlow {
        /// The configured baud rate.
        baud: u32,
        /// The configured frame rate, Hz.
        rate: u32,
        /// Sensor frame length on the wire.
        len: usize,
        /// Its transmission time, us.
        frame_us: u64,
        /// The frame period, us.
        period_us: u64,
    },
    /// The pty pair could not be created or configured.
    #[error("cannot set up the pty: {what}")]
    Pty {
        /// What was being done.
        what: &'static str,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The directory of the link could not be created.
    #[error("cannot create directory {}", path.display())]
    RuntimeDir {
        /// The directory.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The link to the slave device could not be made.
    #[error("cannot link {} to {}", link.display(), target.display())]
    Link {
        /// The link.
        link: PathBuf,
        /// The slave device.
        target: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The bus could not be opened.
    #[error(transparent)]
    Bus(#[from] OpenError),
    /// A bus port could not be created.
    #[error(transparent)]
    Port(#[from] PortError),
    /// The serial reader thread could not be started.
    #[error("cannot start the serial reader thread")]
    Thread(#[source] std::io::Error),
}

/// Runs the simulated rig until SIGINT/SIGTERM; see the [module docs](self).
///
/// Prints one line `pty <slave path> link <link path>` on stdout once the device is
/// ready, and removes the link on the way out (if it still points to this pty).
///
/// # Errors
/// [`RigSimError`] if the options are inconsistent or the pty, link, bus or reader
/// thread cannot be set up.
pub fn run(opts: RigSimOptions) -> Result<RigSimSummary, RigSimError> {
    let RigSimOptions {
        instance,
        rig: rig_params,
        mut sim,
        link,
        corrupt_probability,
        wait,
        buffer_frames_without_host,
        lockstep,
        plant,
    } = opts;
    if let Some(p) = corrupt_probability {
        if !(0.0..=1.0).contains(&p) {
            return Err(RigSimError::CorruptProbability(p));
        }
        sim.faults.corrupt_probability = p;
    }
    let timing = Timing::new(rig_params.serial.baud, sim.timing.frame_rate_hz)?;
    // The simulator stands for the rig's hardware (a firmware's timer and UART
    // interrupts), which a host slow to wake does not slow: the slow-wake fault injection
    // is for the stack, and applied here it would change the simulated plant itself
    // (commands taking effect later).
    if std::env::var(vsj_bus::SLOW_WAKE_ENV)
        .ok()
        .and_then(|v| vsj_bus::wait::slow_wake::parse_slow_wake(&v).ok())
        .is_some_and(|d| !d.is_zero())
    {
        info!("the slow-wake fault injection does not apply to the simulator (it stands for the rig's hardware)");
    }
    vsj_bus::wait::slow_wake::set_slow_wake(Duration::ZERO);

    // 1 ns timer slack for this thread and the ones it starts (default 50 us), so
    // sleeps end close to their deadline.
    let slack = vsj_rt::set_timer_slack_ns(1).is_ok();
    let (mut master, slave) = SerialPort::pair().map_err(|source| RigSimError::Pty {
        what: "creating the pty pair",
        source,
    })?;
    let slave_path =
        std::fs::read_link(format!("/proc/self/fd/{}", slave.as_raw_fd())).map_err(|source| RigSimError::Pty {
            what: "reading the slave's name",
            source,
        })?;
    // From here on only a host holds the slave open, so the master sees its open/close.
    drop(slave);
    master
        .set_write_timeout(WRITE_TIMEOUT)
        .map_err(|source| RigSimError::Pty {
            what: "setting the write timeout",
            source,
        })?;
    let mut reader_port = master.try_clone().map_err(|source| RigSimError::Pty {
        what: "cloning the master",
        source,
    })?;
    reader_port
        .set_read_timeout(Duration::ZERO)
        .map_err(|source| RigSimError::Pty {
            what: "setting the read timeout",
            source,
        })?;

    let bus = Bus::open(&instance, NODE_NAME)?;
    let truth_pub = bus.publisher::<SimTruth>()?;
    let ext_sub = bus.subscriber::<ExternalTorque>()?;
    let fault_sub = bus.subscriber::<SimFault>()?;
    let mut health = HealthReporter::new(&bus, NODE_NAME, HealthState::Starting)?;

    let link_guard = LinkGuard::install(&link, &slave_path)?;
    announce(&slave_path, &link);
    info!(
        instance = %instance,
        "rig simulator on {} (link {}): {} Hz frames, {} baud ({} us per sensor frame, {} us per command), \
         corrupt probability {}{}, paced by {}",
        slave_path.display(),
        link.display(),
        sim.timing.frame_rate_hz,
        rig_params.serial.baud,
        timing.sensor_tx_us,
        timing.command_tx_us,
        sim.faults.corrupt_probability,
        if slack { "" } else { " (timer slack unchanged)" },
        wait.mode,
    );

    for rule in sim.firmware.non_conforming() {
        warn!("deliberately non-conforming firmware: {rule}");
    }
    let rig = match &plant {
        Some((path, params)) => {
            warn!(
                "the simulated plant is {}, not the rig file: the stack's model differs from it on purpose",
                path.display()
            );
            Rig::new(params, &sim)
        }
        None => Rig::new(&rig_params, &sim),
    };
    let clock = RigClock::start();
    let stop = Arc::new(AtomicBool::new(false));
    let host = Arc::new(AtomicBool::new(false));
    let (tx, rx) = sync_channel(RX_QUEUE);
    let reader = {
        let ctx = ReaderCtx {
            port: reader_port,
            clock: clock.clone(),
            events: tx,
            host: Arc::clone(&host),
            stop: Arc::clone(&stop),
            command_tx_us: timing.command_tx_us,
        };
        std::thread::Builder::new()
            .name("rig-sim-serial".into())
            .spawn(move || ctx.run())
            .map_err(RigSimError::Thread)?
    };

    let mut sim_loop = SimLoop {
        pacer: Pacer::new(wait, Duration::from_micros(timing.period_us)),
        rig,
        timing,
        clock,
        master,
        rx,
        host,
        host_seen: false,
        pending: VecDeque::new(),
        need_delimiter: false,
        stalled: false,
        buffer_left: buffer_frames_without_host,
        faults: faults::FaultIntake::default(),
        next_fault_poll_us: 0,
        window: None,
        lockstep: lockstep.map(Lockstep::new),
        summary: RigSimSummary::default(),
    };
    if let Some(timeout) = lockstep {
        info!(
            "lockstep: each frame waits up to {} ms for the host's answer to the previous one, rig time paused",
            timeout.as_millis()
        );
    }
    if buffer_frames_without_host > 0 {
        info!("writing up to {buffer_frames_without_host} frames into the pty before a host opens it");
    }
    health.set_state(HealthState::Running);
    let ports = sim_loop::Ports {
        bus: &bus,
        truth: &truth_pub,
        external_torque: &ext_sub,
        faults: &fault_sub,
    };
    sim_loop.run(&ports, &mut health);
    health.set_state(HealthState::Stopping);

    let summary = sim_loop.finish(&stop, reader);
    drop(link_guard);
    Ok(summary)
}

/// Prints the device line for whoever started us (stdout, flushed).
fn announce(slave: &Path, link: &Path) {
    let mut out = std::io::stdout().lock();
    let written = writeln!(out, "pty {} link {}", slave.display(), link.display()).and_then(|()| out.flush());
    if let Err(e) = written {
        warn!("cannot print the pty line on stdout: {e}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vsj_wire::decode_frame;

    fn sample_frame() -> [u8; SENSOR_FRAME_LEN] {
        let (header, body) = vsj_wire::examples::example_sensor();
        let mut out = [0u8; SENSOR_FRAME_LEN];
        let n = vsj_wire::encode_sensor(&header, &body, &mut out).expect("fits");
        assert_eq!(n, SENSOR_FRAME_LEN);
        out
    }

    /// Positions of the code bytes of the protocol.md worked example.
    fn code_positions(frame: &[u8]) -> Vec<usize> {
        let mut codes = Vec::new();
        let mut i = 0;
        while frame[i] != 0 {
            codes.push(i);
            i += usize::from(frame[i]);
        }
        codes
    }

    #[test]
    fn every_data_byte_flip_is_a_crc_error_and_codes_are_never_touched() {
        let clean = sample_frame();
        let codes = code_positions(&clean);
        let data_count = SENSOR_FRAME_LEN - 1 - codes.len();
        for pick in 0..data_count {
            for shift in [0, 1, 100, 253] {
                let mut f = clean;
                let mut calls = 0;
                let pos = corrupt_one_data_byte(&mut f, |n| {
                    calls += 1;
                    if calls == 1 {
                        assert_eq!(n, data_count);
                        pick
                    } else {
                        assert_eq!(n, 254);
                        shift
                    }
                })
                .expect("has data bytes");
                assert!(!codes.contains(&pos), "position {pos} is a code byte");
                assert_ne!(f[pos], clean[pos]);
                assert_ne!(f[pos], 0);
                let changed: Vec<usize> = (0..f.len()).filter(|&i| f[i] != clean[i]).collect();
                assert_eq!(changed, [pos]);
                assert!(
                    matches!(decode_frame(&f), Err(DecodeError::Crc { .. })),
                    "flip at {pos} by {shift}: {:?}",
                    decode_frame(&f)
                );
            }
        }
    }

    #[test]
    fn corrupting_reaches_every_data_byte_and_value() {
        let clean = sample_frame();
        let mut seen = std::collections::BTreeSet::new();
        for v in 0..255usize {
            let mut f = clean;
            let pos = corrupt_one_data_byte(&mut f, |n| if n == 254 { v % 254 } else { 0 }).expect("data");
            seen.insert(f[pos]);
        }
        assert!(!seen.contains(&0));
        assert!(!seen.contains(&clean[1]));
        assert_eq!(seen.len(), 254, "every other non-zero value is reachable");
        assert!(corrupt_one_data_byte(&mut [0x01, 0x00], |_| 0).is_none());
    }

    #[test]
    fn line_times_and_the_schedule() {
        assert_eq!(line_time_us(46, 4_000_000), 115);
        assert_eq!(line_time_us(34, 4_000_000), 85);
        assert_eq!(line_time_us(46, 921_600), 500);
        let t = Timing::new(4_000_000, 1000).expect("fast enough");
        assert_eq!((t.period_us, t.sensor_tx_us, t.command_tx_us), (1000, 115, 85));
        assert_eq!(t.send_time(3), 3115);
        assert_eq!(t.slot_at(3115), 3);
        assert_eq!(t.slot_at(3114), 2);
        assert_eq!(t.slot_at(0), 0);
        let t3 = Timing::new(4_000_000, 3000).expect("fast enough");
        for now in 0..20_000 {
            let k = t3.slot_at(now);
            assert!(t3.send_time(k) <= now || k == 0, "now {now} k {k}");
            assert!(t3.send_time(k + 1) > now, "now {now} k {k}");
        }
        assert!(matches!(
            Timing::new(115_200, 1000),
            Err(RigSimError::LineTooSlow { frame_us: 3994, .. })
        ));
    }
}
