//! `vsj bench ipc`: the message pair of one control cycle, ping-ponged between two
//! processes over iceoryx2 (vsj-bus) and over a Unix-domain socket, each both
//! event-driven and polling, in one run, so the middleware's cost is always shown
//! beside a baseline.
//!
//! The parent sends a [`SensorSample`] (120 B, on the Sensors topic) and the peer, a
//! copy of this program started with the hidden peer subcommand, answers with a
//! [`TorqueCommand`] (40 B, on the Torque topic) carrying the same `seq`. Over the
//! socket the same bytes travel: the structs' fields in declaration order,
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

use std::io::{self, Read as _, Write as _};
use std::marker::PhantomData;
use std::os::unix::fs::DirBuilderExt as _;
use std::os::unix::net::{UnixListener, UnixStream};
use std::os::unix::process::CommandExt as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context as _, bail};
use serde::Serialize;
use vsj_bus::{Bus, Instance, Message, NodeLiveness, SensorSample, TorqueCommand, WaitOutcome, Waiter, monotonic_ns};
use vsj_stats::{Histogram, Percentiles};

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

/// The hidden peer subcommand: answers every ping of one mode until told to stop.
/// Started by [`run`]; not for people.
#[derive(Debug, Clone, clap::Args)]
pub struct PeerArgs {
    /// Transport and waiting strategy.
    #[arg(long, value_enum)]
    pub mode: Mode,
    /// The benchmark's instance (iceoryx2 modes).
    #[arg(long, value_name = "NAME")]
    pub instance: Option<String>,
    /// The parent's listening socket (UDS modes).
    #[arg(long, value_name = "PATH")]
    pub socket: Option<PathBuf>,
    /// Exit with an error after this long without a ping (the parent is gone).
    #[arg(long, default_value_t = 10_000, value_name = "MS")]
    pub idle_timeout_ms: u64,
    /// Run on this CPU.
    #[arg(long, value_name = "N")]
    pub cpu: Option<usize>,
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
    fn name(self) -> &'static str {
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

/// Interrupted by SIGINT/SIGTERM (Ctrl-C).
#[derive(Debug)]
struct Interrupted;

impl std::fmt::Display for Interrupted {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("interrupted (Ctrl-C)")
    }
}

impl std::error::Error for Interrupted {}

/// The peer process ended before it was told to.
#[derive(Debug)]
struct PeerExited(ExitStatus);

impl std::fmt::Display for PeerExited {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "the peer exited ({})", self.0)
    }
}

impl std::error::Error for PeerExited {}

// ---------------------------------------------------------------------------------
// The parent

/// Runs `vsj bench ipc`: every mode in turn, each against a freshly started peer
/// process, then prints the table (or, with `json`, one JSON object).
///
/// `peer_command` is the argument list, after the program, that reaches
/// [`peer`] with a [`PeerArgs`] (for `vsj`: `&["bench", "ipc-peer"]`); the peer is
/// this same executable (`/proc/self/exe`, so even if `cargo build` replaces the file
/// meanwhile, parent and peer are the same build).
///
/// # Errors
/// Bad arguments, an instance in use, a peer that fails to start or does not answer
/// within 5 s, any I/O or bus error, or Ctrl-C. The peer is killed and the instance's
/// files and the socket directory are removed in every case.
pub fn run(args: &BenchIpcArgs, json: bool, peer_command: &[&str]) -> anyhow::Result<()> {
    if args.round_trips == 0 {
        bail!("--round-trips must be at least 1");
    }
    if args.round_trips.saturating_add(args.warmup) > MAX_ROUND_TRIPS {
        bail!("--round-trips + --warmup must be at most {MAX_ROUND_TRIPS}");
    }
    let instance = match &args.instance {
        Some(name) => Instance::new(name).context("--instance")?,
        None => Instance::unique("bench-ipc"),
    };
    let alive = vsj_bus::list_nodes(&instance)
        .with_context(|| format!("looking at instance {instance}"))?
        .iter()
        .filter(|n| n.state == NodeLiveness::Alive)
        .count();
    if alive > 0 {
        bail!(
            "instance {instance} has {alive} live process(es); the benchmark needs an instance of its own \
             (leave out --instance for a fresh one)"
        );
    }

    let scratch = Scratch::create(instance)?;
    let result = measure_all(args, peer_command, &scratch);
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

/// This machine's cost of waking a process: the one-way latency of an iceoryx2 event hop
/// (`iox2-event` mode, `round_trips` measured after `warmup`) between this process and a
/// peer, in a fresh instance of its own. For the headers of `vsj bench loop` and
/// `vsj check`.
///
/// # Errors
/// As [`run`].
pub fn event_wake_up(round_trips: usize, warmup: usize, peer_command: &[&str]) -> anyhow::Result<Percentiles> {
    let scratch = Scratch::create(Instance::unique("wake-up"))?;
    let result = (|| {
        let bus = Bus::open(&scratch.instance, "bench-wake-up").context("opening the probe's bus")?;
        let parent = Parent {
            bus: &bus,
            scratch: &scratch,
            peer_command,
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
    fn create(instance: Instance) -> anyhow::Result<Self> {
        let dir = std::env::temp_dir().join(format!("vsj-bench-ipc-{}-{}", std::process::id(), monotonic_ns()));
        std::fs::DirBuilder::new()
            .mode(0o700)
            .create(&dir)
            .with_context(|| format!("creating {}", dir.display()))?;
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
    fn finish(mut self) -> anyhow::Result<()> {
        self.armed = false;
        self.unpin();
        let dir = match std::fs::remove_dir_all(&self.dir) {
            Err(e) if e.kind() != io::ErrorKind::NotFound => {
                Err(e).with_context(|| format!("removing {}", self.dir.display()))
            }
            _ => Ok(()),
        };
        let files = vsj_bus::remove_instance_files(&self.instance)
            .with_context(|| format!("removing the files of instance {}", self.instance));
        dir?;
        files?;
        Ok(())
    }
}

impl Scratch {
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

/// Everything the parent's modes share.
struct Parent<'a> {
    bus: &'a Bus,
    scratch: &'a Scratch,
    peer_command: &'a [&'a str],
    warmup: usize,
    round_trips: usize,
}

fn measure_all(args: &BenchIpcArgs, peer_command: &[&str], scratch: &Scratch) -> anyhow::Result<Report> {
    // Opening the bus also makes SIGINT/SIGTERM end waits instead of the process, for
    // the whole run (the UDS modes too): Ctrl-C always gets to clean up.
    let bus = Bus::open(&scratch.instance, "bench-ipc").context("opening the benchmark's bus")?;
    let parent = Parent {
        bus: &bus,
        scratch,
        peer_command,
        warmup: args.warmup,
        round_trips: args.round_trips,
    };
    // Each pair back to back, so both of a pair see about the same machine.
    let iox2_event = parent.measure(Mode::Iox2Event)?;
    let uds_blocking = parent.measure(Mode::UdsBlocking)?;
    let iox2_poll = parent.measure(Mode::Iox2Poll)?;
    let uds_poll = parent.measure(Mode::UdsPoll)?;
    let ratio = |iox2: &ModeResult, uds: &ModeResult| Ratio {
        rtt_p50: round3(iox2.rtt_us.p50_us / uds.rtt_us.p50_us),
        rtt_p99: round3(iox2.rtt_us.p99_us / uds.rtt_us.p99_us),
    };
    Ok(Report {
        round_trips: args.round_trips,
        warmup: args.warmup,
        ping_bytes: SensorSample::LEN,
        pong_bytes: TorqueCommand::LEN,
        iox2_over_uds: Ratios {
            event: ratio(&iox2_event, &uds_blocking),
            poll: ratio(&iox2_poll, &uds_poll),
        },
        modes: Modes {
            iox2_event,
            iox2_poll,
            uds_blocking,
            uds_poll,
        },
    })
}

impl Parent<'_> {
    fn interrupted(&self) -> bool {
        self.bus.shutdown_requested()
    }

    /// What a long wait checks about every [`SLICE`]: Ctrl-C, and the peer alive.
    fn check(&self, peer: &mut Peer) -> anyhow::Result<()> {
        if self.interrupted() {
            return Err(Interrupted.into());
        }
        if let Some(status) = peer.try_wait()? {
            return Err(PeerExited(status).into());
        }
        Ok(())
    }

    fn measure(&self, mode: Mode) -> anyhow::Result<ModeResult> {
        self.measure_inner(mode)
            .with_context(|| format!("mode {}", mode.name()))
    }

    fn measure_inner(&self, mode: Mode) -> anyhow::Result<ModeResult> {
        match mode {
            Mode::Iox2Event | Mode::Iox2Poll => {
                // Ports before the peer, so its first answers find a subscriber.
                let mut link = Iox2Link::<SensorSample, TorqueCommand>::open(self.bus, mode.is_poll())?;
                let mut peer = Peer::spawn(self.peer_command, mode, self.scratch, None)?;
                self.exchange(&mut link, &mut peer)
            }
            Mode::UdsBlocking | Mode::UdsPoll => {
                let path = self.scratch.socket(mode);
                let listener = UnixListener::bind(&path).with_context(|| format!("binding {}", path.display()))?;
                let mut peer = Peer::spawn(self.peer_command, mode, self.scratch, Some(&path))?;
                let stream = self.accept(&listener, &mut peer)?;
                drop(listener);
                let _ = std::fs::remove_file(&path);
                let mut link = UdsLink::<SensorSample, TorqueCommand>::new(stream, mode.is_poll())?;
                self.exchange(&mut link, &mut peer)
            }
        }
    }

    /// The peer's connection, within [`REPLY_TIMEOUT`].
    fn accept(&self, listener: &UnixListener, peer: &mut Peer) -> anyhow::Result<UnixStream> {
        listener.set_nonblocking(true)?;
        let deadline = Instant::now() + REPLY_TIMEOUT;
        loop {
            match listener.accept() {
                Ok((stream, _)) => return Ok(stream),
                Err(e) if matches!(e.kind(), io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted) => {}
                Err(e) => return Err(e).context("accepting the peer's connection"),
            }
            self.check(peer).context("waiting for the peer to connect")?;
            if Instant::now() >= deadline {
                bail!("the peer did not connect within {} s", REPLY_TIMEOUT.as_secs());
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Hello, warm-up, measured round trips, stop; then the peer must exit cleanly.
    fn exchange<L: Link<SensorSample, TorqueCommand>>(
        &self,
        link: &mut L,
        peer: &mut Peer,
    ) -> anyhow::Result<ModeResult> {
        let result = self.exchange_inner(link, peer);
        match result {
            // A broken pipe or a bus error is explained by the peer's end, if it has
            // ended (give it a moment to become reapable).
            Err(e)
                if !peer.finished
                    && e.downcast_ref::<Interrupted>().is_none()
                    && e.downcast_ref::<PeerExited>().is_none() =>
            {
                let until = Instant::now() + Duration::from_millis(200);
                while Instant::now() < until {
                    if let Ok(Some(status)) = peer.try_wait() {
                        return Err(e.context(PeerExited(status)));
                    }
                    std::thread::sleep(Duration::from_millis(5));
                }
                Err(e)
            }
            result => result,
        }
    }

    fn exchange_inner<L: Link<SensorSample, TorqueCommand>>(
        &self,
        link: &mut L,
        peer: &mut Peer,
    ) -> anyhow::Result<ModeResult> {
        self.hello(link, peer)?;

        let total = self.warmup + self.round_trips;
        let mut rtt = Histogram::new();
        let mut one_way = Histogram::new();
        for seq in 1..=total as u64 {
            if seq.is_multiple_of(INTERRUPT_CHECK_EVERY) && self.interrupted() {
                return Err(Interrupted.into());
            }
            let t0 = monotonic_ns();
            link.send(&ping(seq, t0))?;
            let deadline = Instant::now() + REPLY_TIMEOUT;
            let (pong, t1) = loop {
                match link.recv(deadline, &mut || self.check(peer))? {
                    Some((pong, t1)) if pong.seq == seq => break (pong, t1),
                    Some(_) => {} // a late answer to a hello
                    None => bail!("no answer to ping {seq} within {} s", REPLY_TIMEOUT.as_secs()),
                }
            };
            if seq > self.warmup as u64 {
                rtt.record_ns(t1.saturating_sub(t0));
                one_way.record_ns(pong.sent_ns.saturating_sub(t0));
            }
        }

        link.send(&ping(STOP_SEQ, monotonic_ns()))?;
        peer.finish(REPLY_TIMEOUT)?;
        Ok(ModeResult {
            count: usize::try_from(rtt.len()).unwrap_or(usize::MAX),
            rtt_us: percentiles_of(&rtt),
            one_way_us: percentiles_of(&one_way),
        })
    }

    /// Sends hellos until one is answered: then the peer is up and both directions
    /// are connected.
    fn hello<L: Link<SensorSample, TorqueCommand>>(&self, link: &mut L, peer: &mut Peer) -> anyhow::Result<()> {
        let deadline = Instant::now() + REPLY_TIMEOUT;
        loop {
            self.check(peer).context("starting the peer")?;
            let now = Instant::now();
            if now >= deadline {
                bail!(
                    "the peer did not answer within {} s of its start",
                    REPLY_TIMEOUT.as_secs()
                );
            }
            link.send(&ping(HELLO_SEQ, monotonic_ns()))?;
            let retry = (now + Duration::from_millis(10)).min(deadline);
            while let Some((pong, _)) = link.recv(retry, &mut || self.check(peer))? {
                if pong.seq == HELLO_SEQ {
                    return Ok(());
                }
            }
        }
    }
}

/// A ping as vsj-io would publish it: plausible values, the send stamp in `host_rx_ns`.
fn ping(seq: u64, sent_ns: u64) -> SensorSample {
    SensorSample {
        seq,
        rig_time_us: seq.wrapping_mul(1000),
        host_rx_ns: sent_ns,
        theta_a: 12.5,
        theta_b: 11.25,
        omega_a: 0.5,
        omega_b: -0.5,
        force_a: 40.0,
        force_b: 38.0,
        theta_j: 0.1,
        omega_j: 0.01,
        torque_a: 0.02,
        torque_b: -0.02,
        controller_id: PEER_CONTROLLER_ID,
        rig_flags: 0,
        io_flags: SensorSample::MOTORS_ENABLED,
    }
}

/// The peer process, killed (by pid) and reaped when dropped unless it has exited.
struct Peer {
    child: Option<Child>,
    /// Exited successfully after the stop message.
    finished: bool,
}

impl Peer {
    fn spawn(peer_command: &[&str], mode: Mode, scratch: &Scratch, socket: Option<&Path>) -> anyhow::Result<Self> {
        let exe = std::env::current_exe().context("finding this program's path to start the peer")?;
        // The running binary itself, even if its file has been replaced or deleted
        // since it started (current_exe() then names a file that is gone or newer).
        let self_exe = Path::new("/proc/self/exe");
        let mut command = Command::new(if self_exe.exists() { self_exe } else { &exe });
        command
            .arg0(&exe)
            .args(peer_command)
            .args(["--mode", mode.name(), "--instance", scratch.instance.as_str()]);
        if let Some((_, peer_cpu)) = scratch.cpus {
            command.arg("--cpu").arg(peer_cpu.to_string());
        }
        if let Some(socket) = socket {
            command.arg("--socket").arg(socket);
        }
        command
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            // Its own process group: Ctrl-C in the terminal reaches only the parent,
            // which then stops the peer itself.
            .process_group(0);
        let child = command
            .spawn()
            .with_context(|| format!("starting the peer {} {}", exe.display(), peer_command.join(" ")))?;
        Ok(Self {
            child: Some(child),
            finished: false,
        })
    }

    /// The peer's exit status once it has exited.
    fn try_wait(&mut self) -> anyhow::Result<Option<ExitStatus>> {
        match &mut self.child {
            Some(child) => Ok(child.try_wait().context("checking on the peer")?),
            None => Ok(None),
        }
    }

    /// Waits up to `timeout` for the peer to exit; it must exit successfully.
    fn finish(&mut self, timeout: Duration) -> anyhow::Result<()> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(status) = self.try_wait()? {
                if status.success() {
                    self.finished = true;
                    return Ok(());
                }
                bail!("the peer failed ({status})");
            }
            if Instant::now() >= deadline {
                bail!(
                    "the peer did not exit within {} s of the stop message",
                    timeout.as_secs()
                );
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        if let Some(mut child) = self.child.take() {
            // Harmless if it has exited: std does not signal a reaped child.
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

// ---------------------------------------------------------------------------------
// The peer

/// Runs the hidden peer subcommand: answers every ping of `args.mode` with a
/// [`TorqueCommand`] carrying the ping's `seq` and, in `sent_ns`, the moment the ping
/// was received, until the stop ping.
///
/// # Errors
/// Missing `--instance`/`--socket` for the mode, a bus or socket error, the parent
/// closing the connection, or no ping for `--idle-timeout-ms`.
pub fn peer(args: &PeerArgs) -> anyhow::Result<()> {
    let idle = Duration::from_millis(args.idle_timeout_ms);
    if let Some(cpu) = args.cpu {
        vsj_rt::pin_current_thread(&[cpu]).with_context(|| format!("pinning the peer to CPU {cpu}"))?;
    }
    // The parent's death re-parents this process: then there is no one to answer.
    let parent = std::os::unix::process::parent_id();
    let parent_alive = move || -> anyhow::Result<()> {
        if std::os::unix::process::parent_id() != parent {
            bail!("the benchmark (pid {parent}) is gone");
        }
        Ok(())
    };
    match args.mode {
        Mode::Iox2Event | Mode::Iox2Poll => {
            let Some(name) = &args.instance else {
                bail!("--instance is required for mode {}", args.mode.name());
            };
            let instance = Instance::new(name).context("--instance")?;
            let bus = Bus::open(&instance, "bench-ipc-peer").context("opening the bus")?;
            let mut link = Iox2Link::<TorqueCommand, SensorSample>::open(&bus, args.mode.is_poll())?;
            serve(&mut link, idle, &mut || {
                if bus.shutdown_requested() {
                    return Err(Interrupted.into());
                }
                parent_alive()
            })
        }
        Mode::UdsBlocking | Mode::UdsPoll => {
            let Some(path) = &args.socket else {
                bail!("--socket is required for mode {}", args.mode.name());
            };
            let stream = UnixStream::connect(path).with_context(|| format!("connecting to {}", path.display()))?;
            let mut link = UdsLink::<TorqueCommand, SensorSample>::new(stream, args.mode.is_poll())?;
            // No bus here: SIGINT/SIGTERM keep their default action and end the peer.
            serve(&mut link, idle, &mut || parent_alive())
        }
    }
}

fn serve<L: Link<TorqueCommand, SensorSample>>(link: &mut L, idle: Duration, check: Check<'_>) -> anyhow::Result<()> {
    loop {
        let deadline = Instant::now() + idle;
        let Some((ping, received_ns)) = link.recv(deadline, check)? else {
            bail!("no ping for {} ms: is the parent gone?", idle.as_millis());
        };
        if ping.seq == STOP_SEQ {
            return Ok(());
        }
        // What a controller would answer (the work is negligible next to the hop).
        link.send(&TorqueCommand {
            seq: ping.seq,
            controller_id: PEER_CONTROLLER_ID,
            torque_a: 0.5 * (12.0 - ping.theta_a),
            torque_b: 0.5 * (12.0 - ping.theta_b),
            sent_ns: received_ns,
        })?;
    }
}

// ---------------------------------------------------------------------------------
// Transports

/// One end of a ping-pong: sends `Out`, receives `In`.
trait Link<Out, In> {
    fn send(&mut self, value: &Out) -> anyhow::Result<()>;

    /// The next `In` and the `monotonic_ns()` right after it was received; `None` if
    /// `deadline` passed first. While waiting, `check` is called about every
    /// [`SLICE`]; its error ends the wait. [`Interrupted`] if a bus wait says so.
    fn recv(&mut self, deadline: Instant, check: Check<'_>) -> anyhow::Result<Option<(In, u64)>>;
}

/// What a long wait checks now and then (Ctrl-C, the other process alive).
type Check<'a> = &'a mut dyn FnMut() -> anyhow::Result<()>;

/// iceoryx2 through vsj-bus; with a [`Waiter`] (event-driven) or busy `receive`.
struct Iox2Link<Out: Message, In: Message> {
    publisher: vsj_bus::Publisher<Out>,
    subscriber: vsj_bus::Subscriber<In>,
    waiter: Option<Waiter>,
}

impl<Out: Message, In: Message> Iox2Link<Out, In> {
    fn open(bus: &Bus, poll: bool) -> anyhow::Result<Self> {
        let publisher = bus.publisher::<Out>().context("creating the publisher")?;
        let subscriber = bus.subscriber::<In>().context("creating the subscriber")?;
        let waiter = if poll {
            None
        } else {
            Some(subscriber.waiter().context("creating the waiter")?)
        };
        Ok(Self {
            publisher,
            subscriber,
            waiter,
        })
    }
}

impl<Out: Message, In: Message> Link<Out, In> for Iox2Link<Out, In> {
    fn send(&mut self, value: &Out) -> anyhow::Result<()> {
        if self.waiter.is_some() {
            self.publisher.publish_and_notify(*value)?;
        } else {
            self.publisher.publish(*value)?;
        }
        Ok(())
    }

    fn recv(&mut self, deadline: Instant, check: Check<'_>) -> anyhow::Result<Option<(In, u64)>> {
        let mut spin = Spin::new(deadline);
        match &self.waiter {
            // As vsj's nodes do: wait, then take what arrived.
            Some(waiter) => loop {
                if let Some(value) = self.subscriber.receive()? {
                    return Ok(Some((value, monotonic_ns())));
                }
                let now = Instant::now();
                if now >= deadline {
                    return Ok(None);
                }
                spin.check_if_due(now, check)?;
                match waiter.wait((deadline - now).min(SLICE))? {
                    WaitOutcome::Interrupted => return Err(Interrupted.into()),
                    WaitOutcome::Notified | WaitOutcome::Timeout => {}
                }
            },
            None => loop {
                if let Some(value) = self.subscriber.receive()? {
                    return Ok(Some((value, monotonic_ns())));
                }
                if spin.expired(check)? {
                    return Ok(None);
                }
            },
        }
    }
}

/// The deadline and the [`Check`] of a wait, kept off most iterations of a busy loop.
struct Spin {
    deadline: Instant,
    next_check: Instant,
    count: u32,
}

impl Spin {
    fn new(deadline: Instant) -> Self {
        Self {
            deadline,
            next_check: Instant::now() + SLICE,
            count: 0,
        }
    }

    /// Calls `check` if a [`SLICE`] has passed since the last call.
    fn check_if_due(&mut self, now: Instant, check: Check<'_>) -> anyhow::Result<()> {
        if now >= self.next_check {
            check()?;
            self.next_check = now + SLICE;
        }
        Ok(())
    }

    /// Call after each failed attempt of a busy loop: whether the deadline has passed.
    fn expired(&mut self, check: Check<'_>) -> anyhow::Result<bool> {
        std::hint::spin_loop();
        self.count = self.count.wrapping_add(1);
        if !self.count.is_multiple_of(SPIN_CHECK_EVERY) {
            return Ok(false);
        }
        let now = Instant::now();
        self.check_if_due(now, check)?;
        Ok(now >= self.deadline)
    }
}

/// A Unix-domain stream socket carrying fixed-size frames: blocking (reads time out
/// every [`SLICE`] to look at the deadline) or non-blocking with busy reads.
struct UdsLink<Out: Frame, In: Frame> {
    stream: UnixStream,
    poll: bool,
    rx: [u8; MAX_FRAME],
    filled: usize,
    _types: PhantomData<(Out, In)>,
}

impl<Out: Frame, In: Frame> UdsLink<Out, In> {
    fn new(stream: UnixStream, poll: bool) -> anyhow::Result<Self> {
        if poll {
            stream.set_nonblocking(true)?;
        } else {
            stream.set_nonblocking(false)?;
            stream.set_read_timeout(Some(SLICE))?;
            stream.set_write_timeout(Some(REPLY_TIMEOUT))?;
        }
        Ok(Self {
            stream,
            poll,
            rx: [0; MAX_FRAME],
            filled: 0,
            _types: PhantomData,
        })
    }
}

fn would_block(e: &io::Error) -> bool {
    matches!(e.kind(), io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut)
}

impl<Out: Frame, In: Frame> Link<Out, In> for UdsLink<Out, In> {
    fn send(&mut self, value: &Out) -> anyhow::Result<()> {
        let mut frame = [0; MAX_FRAME];
        value.encode(&mut frame[..Out::LEN]);
        let mut sent = 0;
        let mut spin = Spin::new(Instant::now() + REPLY_TIMEOUT);
        while sent < Out::LEN {
            match self.stream.write(&frame[sent..Out::LEN]) {
                Ok(0) => bail!("the connection was closed"),
                Ok(n) => sent += n,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                // Only in non-blocking mode: the socket buffer is full.
                Err(e) if would_block(&e) && self.poll => {
                    if spin.expired(&mut || Ok(()))? {
                        bail!("the socket stayed full for {} s", REPLY_TIMEOUT.as_secs());
                    }
                }
                Err(e) => return Err(e).context("writing to the socket"),
            }
        }
        Ok(())
    }

    fn recv(&mut self, deadline: Instant, check: Check<'_>) -> anyhow::Result<Option<(In, u64)>> {
        let mut spin = Spin::new(deadline);
        loop {
            match self.stream.read(&mut self.rx[self.filled..In::LEN]) {
                Ok(0) => bail!("the connection was closed by the other side"),
                Ok(n) => {
                    self.filled += n;
                    if self.filled == In::LEN {
                        let received_ns = monotonic_ns();
                        self.filled = 0;
                        return Ok(Some((In::decode(&self.rx[..In::LEN]), received_ns)));
                    }
                }
                Err(e) if would_block(&e) && self.poll => {
                    if spin.expired(check)? {
                        return Ok(None);
                    }
                }
                Err(e) if would_block(&e) || e.kind() == io::ErrorKind::Interrupted => {
                    // A blocking read's time slice ended, or a signal cut it short.
                    check()?;
                    if Instant::now() >= deadline {
                        return Ok(None);
                    }
                }
                Err(e) => return Err(e).context("reading from the socket"),
            }
        }
    }
}

// ---------------------------------------------------------------------------------
// The socket's byte layout: the structs' fields in order, little-endian.

const MAX_FRAME: usize = 128;

/// A message with a fixed byte encoding for the socket.
trait Frame: Copy {
    /// Bytes on the wire: the struct's size.
    const LEN: usize;
    /// Writes the fields into `out` (exactly `LEN` bytes).
    fn encode(&self, out: &mut [u8]);
    /// Reads the fields from `bytes` (exactly `LEN` bytes).
    fn decode(bytes: &[u8]) -> Self;
}

// The wire frames are exactly the shared-memory payloads.
const _: () = assert!(size_of::<SensorSample>() == SensorSample::LEN);
const _: () = assert!(size_of::<TorqueCommand>() == TorqueCommand::LEN);
const _: () = assert!(SensorSample::LEN <= MAX_FRAME && TorqueCommand::LEN <= MAX_FRAME);

struct Writer<'a> {
    out: &'a mut [u8],
    at: usize,
}

impl Writer<'_> {
    fn put(&mut self, bytes: &[u8]) -> &mut Self {
        self.out[self.at..self.at + bytes.len()].copy_from_slice(bytes);
        self.at += bytes.len();
        self
    }
    fn u64(&mut self, v: u64) -> &mut Self {
        self.put(&v.to_le_bytes())
    }
    fn f64(&mut self, v: f64) -> &mut Self {
        self.put(&v.to_le_bytes())
    }
    fn u32(&mut self, v: u32) -> &mut Self {
        self.put(&v.to_le_bytes())
    }
}

struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut a = [0; N];
        a.copy_from_slice(&self.bytes[self.at..self.at + N]);
        self.at += N;
        a
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take())
    }
    fn f64(&mut self) -> f64 {
        f64::from_le_bytes(self.take())
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }
}

impl Frame for SensorSample {
    const LEN: usize = 120;

    fn encode(&self, out: &mut [u8]) {
        let mut w = Writer { out, at: 0 };
        w.u64(self.seq).u64(self.rig_time_us).u64(self.host_rx_ns);
        w.f64(self.theta_a)
            .f64(self.theta_b)
            .f64(self.omega_a)
            .f64(self.omega_b);
        w.f64(self.force_a)
            .f64(self.force_b)
            .f64(self.theta_j)
            .f64(self.omega_j);
        w.f64(self.torque_a).f64(self.torque_b);
        w.u64(self.controller_id).u32(self.rig_flags).u32(self.io_flags);
        debug_assert_eq!(w.at, Self::LEN);
    }

    fn decode(bytes: &[u8]) -> Self {
        let mut r = Reader { bytes, at: 0 };
        Self {
            seq: r.u64(),
            rig_time_us: r.u64(),
            host_rx_ns: r.u64(),
            theta_a: r.f64(),
            theta_b: r.f64(),
            omega_a: r.f64(),
            omega_b: r.f64(),
            force_a: r.f64(),
            force_b: r.f64(),
            theta_j: r.f64(),
            omega_j: r.f64(),
            torque_a: r.f64(),
            torque_b: r.f64(),
            controller_id: r.u64(),
            rig_flags: r.u32(),
            io_flags: r.u32(),
        }
    }
}

impl Frame for TorqueCommand {
    const LEN: usize = 40;

    fn encode(&self, out: &mut [u8]) {
        let mut w = Writer { out, at: 0 };
        w.u64(self.seq).u64(self.controller_id);
        w.f64(self.torque_a).f64(self.torque_b).u64(self.sent_ns);
        debug_assert_eq!(w.at, Self::LEN);
    }

    fn decode(bytes: &[u8]) -> Self {
        let mut r = Reader { bytes, at: 0 };
        Self {
            seq: r.u64(),
            controller_id: r.u64(),
            torque_a: r.f64(),
            torque_b: r.f64(),
            sent_ns: r.u64(),
        }
    }
}

// ---------------------------------------------------------------------------------
// Results

#[derive(Debug, Serialize)]
struct ModeResult {
    count: usize,
    rtt_us: Percentiles,
    one_way_us: Percentiles,
}

/// Percentiles of a histogram that has samples (an empty one gives zeros).
fn percentiles_of(h: &Histogram) -> Percentiles {
    h.percentiles().unwrap_or(Percentiles {
        count: 0,
        p50_us: 0.0,
        p90_us: 0.0,
        p99_us: 0.0,
        p99_9_us: 0.0,
        max_us: 0.0,
    })
}

#[derive(Debug, Serialize)]
struct Modes {
    iox2_event: ModeResult,
    iox2_poll: ModeResult,
    uds_blocking: ModeResult,
    uds_poll: ModeResult,
}

fn round3(x: f64) -> f64 {
    (x * 1000.0).round() / 1000.0
}

/// iox2's percentile over UDS's.
#[derive(Debug, Serialize)]
struct Ratio {
    rtt_p50: f64,
    rtt_p99: f64,
}

#[derive(Debug, Serialize)]
struct Ratios {
    /// iox2-event / uds-blocking.
    event: Ratio,
    /// iox2-poll / uds-poll.
    poll: Ratio,
}

#[derive(Debug, Serialize)]
struct Report {
    round_trips: usize,
    warmup: usize,
    ping_bytes: usize,
    pong_bytes: usize,
    modes: Modes,
    iox2_over_uds: Ratios,
}

impl Report {
    fn table(&self) -> String {
        use std::fmt::Write as _;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "IPC ping-pong between two processes: SensorSample ({} B) out, TorqueCommand ({} B) back",
            self.ping_bytes, self.pong_bytes
        );
        let _ = writeln!(
            s,
            "{} round trips per mode after {} warm-up\n",
            self.round_trips, self.warmup
        );
        let _ = writeln!(s, "{:22}{:-^45}  {:-^19}", "", " round trip (µs) ", " one-way (µs) ");
        let _ = writeln!(
            s,
            "{:<12} {:>7}  {:>8} {:>8} {:>8} {:>8} {:>9}  {:>9} {:>9}",
            "mode", "count", "p50", "p90", "p99", "p99.9", "max", "p50", "p99"
        );
        let m = &self.modes;
        for (mode, r) in [
            (Mode::Iox2Event, &m.iox2_event),
            (Mode::Iox2Poll, &m.iox2_poll),
            (Mode::UdsBlocking, &m.uds_blocking),
            (Mode::UdsPoll, &m.uds_poll),
        ] {
            let _ = writeln!(
                s,
                "{:<12} {:>7}  {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>9.2}  {:>9.2} {:>9.2}",
                mode.name(),
                r.count,
                r.rtt_us.p50_us,
                r.rtt_us.p90_us,
                r.rtt_us.p99_us,
                r.rtt_us.p99_9_us,
                r.rtt_us.max_us,
                r.one_way_us.p50_us,
                r.one_way_us.p99_us
            );
        }
        let ratios = &self.iox2_over_uds;
        let _ = writeln!(
            s,
            "\niox2/UDS round trip: event-driven p50 {:.2}x p99 {:.2}x; polling p50 {:.2}x p99 {:.2}x",
            ratios.event.rtt_p50, ratios.event.rtt_p99, ratios.poll.rtt_p50, ratios.poll.rtt_p99
        );
        let _ = writeln!(
            s,
            "note: event-driven = the receiver sleeps and is woken each hop (on an idle VM mostly the cost of \
             waking a vCPU); polling = it spins on a core, so a hop costs only the transport, but each waiting \
             process burns a core."
        );
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_round_trip_every_field() {
        let mut s = ping(7, 123_456_789);
        s.rig_flags = 0xdead_beef;
        s.omega_j = -3.25;
        let mut buf = [0; MAX_FRAME];
        s.encode(&mut buf[..SensorSample::LEN]);
        assert_eq!(SensorSample::decode(&buf[..SensorSample::LEN]), s);
        assert_eq!(buf[..8], 7u64.to_le_bytes());

        let t = TorqueCommand {
            seq: 9,
            controller_id: 3,
            torque_a: 0.25,
            torque_b: -1.5,
            sent_ns: 42,
        };
        t.encode(&mut buf[..TorqueCommand::LEN]);
        assert_eq!(TorqueCommand::decode(&buf[..TorqueCommand::LEN]), t);
        assert_eq!(buf[32..40], 42u64.to_le_bytes());
    }
}
