//! `vsj bench ipc`: the message pair of one control cycle, ping-ponged between two
//! processes over iceoryx2 (vsj-bus) and over a Unix-domain socket, each both
//! event-driven and polling, in one run, so the middleware's cost is always shown
//! beside a baseline.
//!
//! The parent sends a [`SensorSample`] (120 B, on the Sensors topic) and the peer, the
//! `vsj-ipc-peer` program next to the running executable (it runs [`peer`]), answers
//! with a [`TorqueCommand`] (40 B, on the Torque topic) carrying the same `seq`. Over
//! the socket the same bytes travel: the structs' fields in declaration order,
//! little-endian, padding included (there is none: the types have explicit `reserved`
//! fields where needed and these two need none).
//!
//! Timing: the parent stamps `monotonic_ns()` into the ping (`host_rx_ns`, the field
//! vsj-io stamps before publishing) right before sending; the peer stamps the moment it
//! has the ping and returns that stamp in the pong's `sent_ns` (it sends at once). RTT
//! = parent's stamp on receiving the pong - send stamp; one-way = peer's stamp - send
//! stamp (one `CLOCK_MONOTONIC` for both processes).
//!
//! The parent runs on the first CPU and the peer on the last, so every hop crosses
//! CPUs, as between two processes of the loop on different cores (on one CPU they share
//! it).
//!
//! | mode | send | receive |
//! |---|---|---|
//! | `iox2-event` | `publish_and_notify` | `Waiter::wait`, then `receive` (as vsj's nodes do) |
//! | `iox2-poll` | `publish` | busy `Subscriber::receive` |
//! | `uds-blocking` | `write` | blocking `read` |
//! | `uds-poll` | `write` | busy non-blocking `read` |

use std::io;
use std::os::unix::fs::DirBuilderExt as _;
use std::path::PathBuf;
use std::time::Duration;

use vsj_bus::{Bus, Instance, NodeLiveness, SensorSample, TorqueCommand, monotonic_ns};
use vsj_stats::Percentiles;

mod error;
mod frame;
mod link;
mod parent;
mod peer;
mod report;

pub use error::IpcError;
pub use peer::{PEER_PROGRAM, PeerArgs, peer};
pub use report::{ModeResult, Modes, Ratio, Ratios, Report};

use frame::Frame as _;
use parent::Parent;

/// How long the parent waits for the peer to start and for each answer.
const REPLY_TIMEOUT: Duration = Duration::from_secs(5);
/// How often a blocked wait looks at the clock and for Ctrl-C.
const SLICE: Duration = Duration::from_millis(100);
/// Round trips between two checks for Ctrl-C in the measuring loop (the check is a
/// syscall; it is made between round trips, outside the timed part).
const INTERRUPT_CHECK_EVERY: u64 = 1024;
/// A busy loop looks at the clock every this many attempts.
const SPIN_CHECK_EVERY: u32 = 64;
/// `seq` of the start-up ping that shows both directions are connected.
const HELLO_SEQ: u64 = 0;
/// `seq` that tells the peer to exit.
const STOP_SEQ: u64 = u64::MAX;
/// `controller_id` of the peer's answers (any non-zero id).
const PEER_CONTROLLER_ID: u64 = 0xbe7c;
/// Upper bound of `--round-trips` + `--warmup` (two `u64` per measured round trip are kept).
const MAX_ROUND_TRIPS: usize = 50_000_000;

/// `vsj bench ipc`: latency of one control cycle's message pair between two processes.
#[derive(Debug, Clone, clap::Args)]
pub struct BenchIpcArgs {
    /// Measured round trips per mode.
    #[arg(long, default_value_t = 20_000, value_name = "N")]
    pub round_trips: usize,
    /// Round trips per mode before the measured ones (not counted).
    #[arg(long, default_value_t = 1_000, value_name = "N")]
    pub warmup: usize,
    /// Instance for the benchmark's own shared memory [default: a fresh one,
    /// `t<pid>-0-bench-ipc`]. It must not be a running stack's: its files are removed
    /// at the end.
    #[arg(long, value_name = "NAME")]
    pub instance: Option<String>,
}

/// One transport with one way of waiting.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Mode {
    /// iceoryx2: `publish_and_notify`, the receiver sleeps in a `Waiter`.
    Iox2Event,
    /// iceoryx2: `publish`, the receiver spins on `receive`.
    Iox2Poll,
    /// Unix-domain stream socket, blocking `read`.
    UdsBlocking,
    /// Unix-domain stream socket, non-blocking `read` in a busy loop.
    UdsPoll,
}

impl Mode {
    /// The mode's name on the command line and in the report (`iox2-event`, ...).
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Mode::Iox2Event => "iox2-event",
            Mode::Iox2Poll => "iox2-poll",
            Mode::UdsBlocking => "uds-blocking",
            Mode::UdsPoll => "uds-poll",
        }
    }

    fn is_poll(self) -> bool {
        matches!(self, Mode::Iox2Poll | Mode::UdsPoll)
    }
}

// ---------------------------------------------------------------------------------
// The parent

/// Runs `vsj bench ipc`: every mode in turn, each against a freshly started peer
/// process, then prints the table (or, with `json`, one JSON object) on stdout.
///
/// The peer is [`PEER_PROGRAM`] in the directory of the running executable (the
/// package's binaries are built side by side), so parent and peer are one build.
///
/// # Errors
/// Bad arguments, an instance in use, no peer program, a peer that fails to start or
/// does not answer within 5 s, any I/O or bus error, or Ctrl-C. The peer is killed and
/// the instance's files and the socket directory are removed in every case.
pub fn run(args: &BenchIpcArgs, json: bool) -> Result<(), IpcError> {
    if args.round_trips == 0 {
        return Err(IpcError::NoRoundTrips);
    }
    if args.round_trips.saturating_add(args.warmup) > MAX_ROUND_TRIPS {
        return Err(IpcError::TooManyRoundTrips { max: MAX_ROUND_TRIPS });
    }
    let instance = match &args.instance {
        Some(name) => Instance::new(name).map_err(IpcError::InstanceName)?,
        None => Instance::unique("bench-ipc"),
    };
    let alive = vsj_bus::list_nodes(&instance)
        .map_err(|source| IpcError::ListNodes {
            instance: instance.clone(),
            source,
        })?
        .iter()
        .filter(|n| n.state == NodeLiveness::Alive)
        .count();
    if alive > 0 {
        return Err(IpcError::InstanceInUse { instance, alive });
    }
    let program = parent::peer_program()?;

    let scratch = Scratch::create(instance)?;
    let result = measure_all(args, &program, &scratch);
    let cleanup = scratch.finish();
    let report = result?;
    cleanup?;

    if json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print!("{}", report.table());
    }
    Ok(())
}

/// This machine's cost of waking a process: the one-way latency (us) of an iceoryx2
/// event hop (`iox2-event` mode, `round_trips` measured after `warmup`) between this
/// process and a peer ([`PEER_PROGRAM`], as for [`run`]), in a fresh instance of its
/// own. For the headers of `vsj bench loop` and `vsj check`.
///
/// # Errors
/// As [`run`].
pub fn event_wake_up(round_trips: usize, warmup: usize) -> Result<Percentiles, IpcError> {
    let program = parent::peer_program()?;
    let scratch = Scratch::create(Instance::unique("wake-up"))?;
    let result = (|| {
        let bus = Bus::open(&scratch.instance, "bench-wake-up").map_err(|source| IpcError::OpenBus {
            what: "opening the probe's bus",
            source,
        })?;
        let parent = Parent {
            bus: &bus,
            scratch: &scratch,
            program: &program,
            warmup,
            round_trips,
        };
        parent.measure(Mode::Iox2Event)
    })();
    let cleanup = scratch.finish();
    let r = result?;
    cleanup?;
    Ok(r.one_way_us)
}

/// The benchmark's instance and socket directory, removed at the end (by
/// [`Scratch::finish`], or by `Drop` if that is never reached).
struct Scratch {
    instance: Instance,
    dir: PathBuf,
    armed: bool,
    /// (this process's CPU, the peer's) while measuring: a hop always crosses CPUs (the
    /// case of processes on different cores, the usual one); `None` on a 1-CPU machine.
    cpus: Option<(usize, usize)>,
    /// The CPUs this thread could use before it was pinned, to restore.
    allowed: Vec<usize>,
}

impl Scratch {
    fn create(instance: Instance) -> Result<Self, IpcError> {
        let dir = std::env::temp_dir().join(format!("vsj-bench-ipc-{}-{}", std::process::id(), monotonic_ns()));
        std::fs::DirBuilder::new()
            .mode(0o700)
            .create(&dir)
            .map_err(|source| IpcError::CreateDir {
                path: dir.clone(),
                source,
            })?;
        let allowed = vsj_rt::allowed_cpus().unwrap_or_default();
        let cpus = match (allowed.first(), allowed.last()) {
            (Some(&a), Some(&b)) if a != b => Some((a, b)),
            _ => None,
        };
        if let Some((mine, _)) = cpus
            && let Err(e) = vsj_rt::pin_current_thread(&[mine])
        {
            tracing::debug!("cannot pin the benchmark to CPU {mine}: {e}");
        }
        Ok(Self {
            instance,
            dir,
            armed: true,
            cpus,
            allowed,
        })
    }

    fn socket(&self, mode: Mode) -> PathBuf {
        self.dir.join(format!("{}.sock", mode.name()))
    }

    /// Removes everything; call after every bus port and node of this process is gone.
    fn finish(mut self) -> Result<(), IpcError> {
        self.armed = false;
        self.unpin();
        let dir = match std::fs::remove_dir_all(&self.dir) {
            Err(e) if e.kind() != io::ErrorKind::NotFound => Err(IpcError::RemoveDir {
                path: self.dir.clone(),
                source: e,
            }),
            _ => Ok(()),
        };
        let files = vsj_bus::remove_instance_files(&self.instance).map_err(|source| IpcError::RemoveFiles {
            instance: self.instance.clone(),
            source,
        });
        dir?;
        files?;
        Ok(())
    }

    fn unpin(&self) {
        if self.cpus.is_some() && !self.allowed.is_empty() {
            let _ = vsj_rt::pin_current_thread(&self.allowed);
        }
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        if self.armed {
            self.unpin();
            let _ = std::fs::remove_dir_all(&self.dir);
            let _ = vsj_bus::remove_instance_files(&self.instance);
        }
    }
}

fn measure_all(args: &BenchIpcArgs, program: &std::path::Path, scratch: &Scratch) -> Result<Report, IpcError> {
    // Opening the bus also makes SIGINT/SIGTERM end waits instead of the process, for
    // the whole run (the UDS modes too): Ctrl-C always gets to clean up.
    let bus = Bus::open(&scratch.instance, "bench-ipc").map_err(|source| IpcError::OpenBus {
        what: "opening the benchmark's bus",
        source,
    })?;
    let parent = Parent {
        bus: &bus,
        scratch,
        program,
        warmup: args.warmup,
        round_trips: args.round_trips,
    };
    // Each pair back to back, so both of a pair see about the same machine.
    let iox2_event = parent.measure(Mode::Iox2Event)?;
    let uds_blocking = parent.measure(Mode::UdsBlocking)?;
    let iox2_poll = parent.measure(Mode::Iox2Poll)?;
    let uds_poll = parent.measure(Mode::UdsPoll)?;
    Ok(Report::new(
        args.round_trips,
        args.warmup,
        SensorSample::LEN,
        TorqueCommand::LEN,
        Modes {
            iox2_event,
            iox2_poll,
            uds_blocking,
            uds_poll,
        },
    ))
}
