//! End to end: the real `vsj-rig-sim` process, a real pty opened with serial2, real
//! iceoryx2, an isolated instance per test. The test is a minimal host: it reads sensor
//! frames, answers with command frames and watches `SimTruth` on the bus.
//!
//! Timing assertions are on the rig clock (`time_us` in the frames), never on latency;
//! wall-clock bounds are generous. The tests take a lock so that only one simulator runs
//! at a time (2-core machines).

use std::collections::{HashMap, VecDeque};
use std::io::{BufRead, BufReader, ErrorKind};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Mutex, MutexGuard, mpsc};
use std::time::{Duration, Instant};

use serial2::SerialPort;
use vsj_bus::{Bus, ExternalTorque, Instance, SimTruth, Subscriber};
use vsj_model::RigParams;
use vsj_sim::SimConfig;
use vsj_wire::{
    CommandFrame, DecodeCounters, Decoder, EnableFlags, Frame, Header, MAX_FRAME_LEN, SensorFrame, StatusFlags,
    encode_command,
};

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn one_at_a_time() -> MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

fn config(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("config").join(name)
}

/// A running `vsj-rig-sim`; killed (by pid) and cleaned up on drop.
struct Sim {
    child: Child,
    instance: Instance,
    dir: PathBuf,
    link: PathBuf,
    pty: PathBuf,
    /// Its stderr at info level, if started with [`Sim::start_logged`].
    log: Option<PathBuf>,
}

impl Sim {
    fn start(tag: &str, extra: &[&str]) -> Sim {
        Sim::spawn(tag, extra, false)
    }

    /// Like [`Sim::start`], with its log (info level) in a file: [`Sim::log`].
    fn start_logged(tag: &str, extra: &[&str]) -> Sim {
        Sim::spawn(tag, extra, true)
    }

    fn spawn(tag: &str, extra: &[&str], logged: bool) -> Sim {
        let instance = Instance::unique(tag);
        let dir = std::env::temp_dir().join(format!("vsj-test-{instance}"));
        let link = dir.join("rig.pty");
        std::fs::create_dir_all(&dir).expect("test dir");
        let log = logged.then(|| dir.join("rig-sim.log"));
        let (stderr, level) = match &log {
            Some(path) => (
                Stdio::from(std::fs::File::create(path).expect("log file")),
                "info".to_string(),
            ),
            None => (
                Stdio::inherit(),
                std::env::var("VSJ_LOG").unwrap_or_else(|_| "warn".into()),
            ),
        };
        // VSJ_RIG_SIM_EXE: measure another build (e.g. target/release/vsj-rig-sim).
        let exe = std::env::var_os("VSJ_RIG_SIM_EXE").unwrap_or_else(|| env!("CARGO_BIN_EXE_vsj-rig-sim").into());
        let child = Command::new(exe)
            .arg("--instance")
            .arg(instance.as_str())
            .arg("--link")
            .arg(&link)
            .arg("--rig")
            .arg(config("rig.toml"))
            .arg("--sim")
            .arg(config("sim.toml"))
            .args(extra)
            .env("VSJ_LOG", level)
            .env("NO_COLOR", "1")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(stderr)
            .spawn()
            .expect("spawn vsj-rig-sim");
        let mut sim = Sim {
            child,
            instance,
            dir,
            link,
            pty: PathBuf::new(),
            log,
        };
        let stdout = sim.child.stdout.take().expect("piped stdout");
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let mut lines = BufReader::new(stdout).lines();
            if let Some(Ok(line)) = lines.next() {
                let _ = tx.send(line);
            }
            for _ in lines {}
        });
        let line = rx
            .recv_timeout(Duration::from_secs(30))
            .expect("vsj-rig-sim printed no `pty ... link ...` line within 30 s");
        let words: Vec<&str> = line.split(' ').collect();
        assert!(
            words.len() == 4 && words[0] == "pty" && words[2] == "link",
            "unexpected first line {line:?}"
        );
        assert_eq!(Path::new(words[3]), sim.link, "announced link");
        sim.pty = PathBuf::from(words[1]);
        assert_eq!(
            std::fs::read_link(&sim.link).expect("the link exists"),
            sim.pty,
            "the link points to the announced pty"
        );
        sim
    }

    fn pid(&self) -> u32 {
        self.child.id()
    }

    /// What it logged so far (started with [`Sim::start_logged`]).
    fn log(&self) -> String {
        let path = self.log.as_ref().expect("started with start_logged");
        std::fs::read_to_string(path).unwrap_or_default()
    }

    /// SIGTERM (by pid), then the exit status if it exits within `limit`.
    fn terminate(&mut self, limit: Duration) -> Option<ExitStatus> {
        let ok = Command::new("kill")
            .arg("-TERM")
            .arg(self.pid().to_string())
            .status()
            .expect("run kill")
            .success();
        assert!(ok, "kill -TERM {} failed", self.pid());
        let start = Instant::now();
        while start.elapsed() < limit {
            if let Some(status) = self.child.try_wait().expect("try_wait") {
                return Some(status);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        None
    }
}

impl Drop for Sim {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self.dir);
        if let Err(e) = vsj_bus::remove_instance_files(&self.instance) {
            eprintln!("cleaning up instance {}: {e}", self.instance);
        }
    }
}

/// A minimal host on the pty.
struct Host {
    port: SerialPort,
    decoder: Decoder,
    frames: VecDeque<(Header, SensorFrame)>,
    seqs: Vec<u32>,
    next_seq: u32,
}

impl Host {
    fn open(pty: &Path) -> Host {
        let mut port = SerialPort::open(pty, 4_000_000).expect("open the pty with serial2");
        port.set_read_timeout(Duration::from_millis(100)).expect("read timeout");
        port.set_write_timeout(Duration::from_millis(500))
            .expect("write timeout");
        Host {
            port,
            decoder: Decoder::new(),
            frames: VecDeque::new(),
            seqs: Vec::new(),
            next_seq: 0,
        }
    }

    /// The next sensor frame, if one arrives within `timeout`.
    fn next(&mut self, timeout: Duration) -> Option<(Header, SensorFrame)> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(f) = self.frames.pop_front() {
                return Some(f);
            }
            if Instant::now() >= deadline {
                return None;
            }
            let mut buf = [0u8; 4096];
            match self.port.read(&mut buf) {
                Ok(n) => {
                    let (frames, seqs) = (&mut self.frames, &mut self.seqs);
                    self.decoder.push(&buf[..n], |f| {
                        if let Frame::Sensor { header, body } = f {
                            seqs.push(header.seq);
                            frames.push_back((header, body));
                        }
                    });
                }
                Err(e) if e.kind() == ErrorKind::TimedOut => {}
                Err(e) => panic!("reading the pty: {e}"),
            }
        }
    }

    fn expect_next(&mut self) -> (Header, SensorFrame) {
        self.next(Duration::from_secs(3)).expect("no sensor frame within 3 s")
    }

    /// Sends `cmd` (answering sensor frame `to`); returns the command's header seq.
    fn send(&mut self, to: &Header, cmd: CommandFrame) -> u32 {
        let seq = self.next_seq;
        self.next_seq = self.next_seq.wrapping_add(1);
        let mut buf = [0u8; MAX_FRAME_LEN];
        let n = encode_command(&Header::command(seq, to.time_us), &cmd, &mut buf).expect("encode");
        self.port.write_all(&buf[..n]).expect("write a command frame");
        seq
    }

    fn counters(&self) -> DecodeCounters {
        self.decoder.counters()
    }
}

fn enable_a(to: &Header, torque_a_raw: i32) -> CommandFrame {
    CommandFrame {
        answers_seq: to.seq,
        torque_a_raw,
        torque_b_raw: 0,
        enable: EnableFlags::ENABLE_A,
    }
}

/// `SimTruth` samples by frame seq.
struct Truths {
    sub: Subscriber<SimTruth>,
    by_seq: HashMap<u64, SimTruth>,
}

impl Truths {
    fn pump(&mut self) {
        let by_seq = &mut self.by_seq;
        self.sub
            .drain(|t| {
                by_seq.insert(t.seq, t);
            })
            .expect("receive SimTruth");
    }

    fn get(&mut self, seq: u32) -> SimTruth {
        let start = Instant::now();
        loop {
            self.pump();
            if let Some(t) = self.by_seq.get(&u64::from(seq)) {
                return *t;
            }
            assert!(
                start.elapsed() < Duration::from_secs(3),
                "no SimTruth for frame {seq} within 3 s"
            );
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}

#[test]
fn frames_arrive_paced_at_1khz_without_gaps_and_sigterm_exits_cleanly() {
    let _one = one_at_a_time();
    let mut sim = Sim::start("rigsim-rate", &[]);
    let mut host = Host::open(&sim.pty);

    let (first, body) = host.expect_next();
    assert!(body.status.contains(StatusFlags::DISARMED), "{:?}", body.status);
    let start = Instant::now();
    let mut prev = first;
    let mut count = 0u32;
    while start.elapsed() < Duration::from_secs(2) {
        let left = Duration::from_secs(2).saturating_sub(start.elapsed());
        if let Some((h, _)) = host.next(left) {
            assert_eq!(h.seq, prev.seq.wrapping_add(1), "sequence gap after frame {}", prev.seq);
            assert!(h.time_us > prev.time_us, "rig time goes forward");
            prev = h;
            count += 1;
        }
    }
    let c = host.counters();
    eprintln!(
        "{count} frames in 2 s; rig time advanced {} us over them; decoder {c:?}",
        prev.time_us - first.time_us
    );
    assert!((1500..=2500).contains(&count), "{count} frames in 2 s");
    assert_eq!(c.rejected(), 0, "every run decodes (CRC-valid frames only): {c:?}");

    let status = sim
        .terminate(Duration::from_secs(2))
        .expect("exits within 2 s of SIGTERM");
    assert_eq!(status.code(), Some(0), "{status}");
    assert!(
        std::fs::symlink_metadata(&sim.link).is_err(),
        "the link {} is removed on exit",
        sim.link.display()
    );
}

#[test]
fn a_host_that_stops_reading_or_reopens_the_pty_does_not_stall_the_rig() {
    let _one = one_at_a_time();
    let sim = Sim::start("rigsim-stall", &[]);
    let mut host = Host::open(&sim.pty);
    let (before, _) = host.expect_next();

    // Stop reading long enough for the pty buffer (tens of KB) to fill: the rig drops
    // frames instead of blocking, and keeps time.
    std::thread::sleep(Duration::from_millis(2500));
    let resumed = Instant::now();
    let mut prev = before;
    let mut jumped = None;
    let mut newest = before;
    while resumed.elapsed() < Duration::from_millis(1500) {
        if let Some((h, _)) = host.next(Duration::from_millis(100)) {
            if h.seq != prev.seq.wrapping_add(1) {
                assert!(jumped.is_none(), "a second gap, after frame {}", prev.seq);
                jumped = Some((prev, h));
            }
            prev = h;
            newest = h;
        }
    }
    let (last_buffered, first_after) = jumped.expect("frames were dropped while the host did not read");
    eprintln!(
        "stalled host: frames {}..={} buffered, then {} (rig time {} -> {} us); newest {} at {} us; {:?}",
        before.seq,
        last_buffered.seq,
        first_after.seq,
        last_buffered.time_us,
        first_after.time_us,
        newest.seq,
        newest.time_us,
        host.counters()
    );
    // The rig clock went on while frames were dropped (the loop was not blocked): the
    // newest frame is about 4 s of rig time after the first.
    assert!(
        newest.time_us - before.time_us > 3_000_000,
        "rig time advanced only {} us in 4 s",
        newest.time_us - before.time_us
    );
    // At most one partial frame was cut off when the buffer filled.
    assert!(host.counters().rejected() <= 1, "{:?}", host.counters());

    // Close the pty and open it again: frames flow again, cleanly from the first byte.
    drop(host);
    std::thread::sleep(Duration::from_millis(200));
    let mut host = Host::open(&sim.pty);
    let (h, _) = host.expect_next();
    assert!(h.seq > newest.seq, "seq {} after {}", h.seq, newest.seq);
    let mut prev = h;
    for _ in 0..200 {
        let (h, _) = host.expect_next();
        assert_eq!(h.seq, prev.seq.wrapping_add(1), "sequence gap after frame {}", prev.seq);
        prev = h;
    }
    assert_eq!(host.counters().rejected(), 0, "{:?}", host.counters());
}

/// theta(t) of a motor with inertia `j`, viscous friction `b` and no load under a
/// constant torque `tau`, from `theta0`, `omega0` at t = 0.
fn motor_angle(j: f64, b: f64, tau: f64, theta0: f64, omega0: f64, t: f64) -> f64 {
    if b <= 0.0 {
        return theta0 + omega0 * t + 0.5 * tau / j * t * t;
    }
    let tc = j / b;
    let decay = tc * (1.0 - (-t / tc).exp());
    theta0 + omega0 * decay + tau / b * (t - decay)
}

/// Least-squares `y = c0 + c1 x + c2 x^2`; returns `c2`.
fn quadratic_coefficient(xs: &[f64], ys: &[f64]) -> f64 {
    let mean = xs.iter().sum::<f64>() / xs.len() as f64;
    let mut s = [0.0f64; 5];
    let mut t = [0.0f64; 3];
    for (&x, &y) in xs.iter().zip(ys) {
        let x = x - mean;
        let mut p = 1.0;
        for (k, sk) in s.iter_mut().enumerate() {
            *sk += p;
            if k < 3 {
                t[k] += p * y;
            }
            p *= x;
        }
    }
    let det3 = |m: [[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let a = [[s[0], s[1], s[2]], [s[1], s[2], s[3]], [s[2], s[3], s[4]]];
    let mut a2 = a;
    for r in 0..3 {
        a2[r][2] = t[r];
    }
    det3(a2) / det3(a)
}

#[test]
fn a_commanded_torque_moves_the_motor_as_the_model_predicts_and_the_watchdog_disarms() {
    let _one = one_at_a_time();
    let rig = RigParams::load(&config("rig.toml")).expect("rig file");
    let cfg = SimConfig::load(&config("sim.toml")).expect("sim file");
    let sim = Sim::start("rigsim-drive", &[]);
    let bus = Bus::open(&sim.instance, "rigsim-test-host").expect("open the bus");
    let mut truths = Truths {
        sub: bus.subscriber::<SimTruth>().expect("SimTruth subscriber"),
        by_seq: HashMap::new(),
    };
    let mut host = Host::open(&sim.pty);

    // (2) Disarmed at start; a disable answering a DISARMED frame re-arms.
    let mut last = host.expect_next();
    assert!(last.1.status.contains(StatusFlags::DISARMED), "{:?}", last.1.status);
    assert!(
        !last.1.status.contains(StatusFlags::WATCHDOG_TRIPPED),
        "{:?}",
        last.1.status
    );
    assert!(!last.1.status.contains(StatusFlags::MOTOR_A_ENABLED));
    let mut answers = 0;
    while last.1.status.contains(StatusFlags::DISARMED) {
        host.send(&last.0, CommandFrame::disable(last.0.seq));
        answers += 1;
        assert!(answers < 100, "still DISARMED after {answers} disable answers");
        last = host.expect_next();
    }

    // Enable motor A with a torque that unwinds it (away from the taut onset at 484 rad,
    // so the strings stay slack and the load torque is 0).
    let raw = -500;
    let tau = f64::from(raw) * cfg.motor_driver.nm_per_count;
    let (j, b) = (rig.motor.inertia_kg_m2, rig.motor.viscous_friction_nms);
    let rad_per_count = std::f64::consts::TAU / cfg.encoder.counts_per_rev;
    let mut run = Vec::new();
    let mut last_answered = last.0;
    let mut last_cmd = 0;
    for _ in 0..60 {
        last_cmd = host.send(&last.0, enable_a(&last.0, raw));
        last_answered = last.0;
        last = host.expect_next();
        truths.pump();
        run.push(last);
    }
    let i0 = run
        .iter()
        .position(|(_, f)| f.status.contains(StatusFlags::MOTOR_A_ENABLED))
        .expect("motor A gets enabled");
    assert!(
        i0 + 21 < run.len(),
        "motor A enabled only at frame {i0} of {}",
        run.len()
    );
    let (h0, _) = run[i0];
    let t0 = truths.get(h0.seq);
    assert_eq!(t0.rig_time_us, h0.time_us);
    assert!(
        (t0.torque_a - tau).abs() < 1e-12,
        "SimTruth.torque_a {} != {tau}",
        t0.torque_a
    );
    assert_eq!(t0.motors_enabled, SimTruth::MOTOR_A_ENABLED);

    let mut xs = Vec::new();
    let mut ys = Vec::new();
    for (h, f) in &run[i0 + 1..=i0 + 20] {
        assert!(f.status.contains(StatusFlags::MOTOR_A_ENABLED));
        let t = truths.get(h.seq);
        assert!(
            (t.torque_a - tau).abs() < 1e-12,
            "frame {}: torque_a {}",
            h.seq,
            t.torque_a
        );
        assert!(t.theta_a < 484.0, "strings stay slack");
        let dt = (h.time_us - h0.time_us) as f64 * 1e-6;
        let predicted = motor_angle(j, b, tau, t0.theta_a, t0.omega_a, dt) - t0.theta_a;
        let measured = f64::from(f.encoder_a) * rad_per_count - t0.theta_a;
        let tol = 0.03 * predicted.abs() + 2.0 * rad_per_count;
        assert!(
            (measured - predicted).abs() <= tol,
            "frame {} at {dt:.4} s: encoder says {measured:.5} rad moved, model {predicted:.5} rad",
            h.seq
        );
        xs.push(dt);
        ys.push(f64::from(f.encoder_a) * rad_per_count);
    }
    let span = ys[ys.len() - 1] - ys[0];
    assert!(span.abs() > 0.5, "the motor moved {span} rad: too little to compare");
    // The acceleration seen in the encoder counts alone: tau / J_m, less a little friction.
    let accel = 2.0 * quadratic_coefficient(&xs, &ys);
    eprintln!(
        "motor A: {:.4} rad in 20 ms, acceleration {accel:.1} rad/s^2 (tau/J_m = {:.1})",
        span,
        tau / j
    );
    assert!(
        (accel - tau / j).abs() <= 0.05 * (tau / j).abs(),
        "encoder acceleration {accel} vs tau/J_m = {}",
        tau / j
    );

    // (3) Stop commanding: the watchdog disarms 50 ms after the last command.
    let mut applied_at = None;
    let mut silent = 0;
    let (trip_h, trip_f) = loop {
        let (h, f) = host.expect_next();
        truths.pump();
        if applied_at.is_none() && f.last_command_seq == last_cmd {
            applied_at = Some(h.time_us);
        }
        if f.status.contains(StatusFlags::DISARMED) {
            break (h, f);
        }
        assert!(
            f.status.contains(StatusFlags::MOTOR_A_ENABLED),
            "frame {}: {:?}",
            h.seq,
            f.status
        );
        silent += 1;
        assert!(silent < 500, "no watchdog trip after {silent} silent frames");
    };
    let applied_at = applied_at.expect("the last command was applied before the trip");
    assert!(
        trip_f
            .status
            .contains(StatusFlags::DISARMED | StatusFlags::WATCHDOG_TRIPPED),
        "{:?}",
        trip_f.status
    );
    assert!(!trip_f.status.contains(StatusFlags::MOTOR_A_ENABLED));
    let trip_delay = trip_h.time_us - applied_at;
    eprintln!(
        "watchdog: tripped in frame at {} us, {trip_delay} us after the frame that first reported the \
         last command, {} us after the frame it answered",
        trip_h.time_us,
        trip_h.time_us - last_answered.time_us
    );
    assert!(
        trip_h.time_us >= last_answered.time_us + 50_000,
        "tripped before 50 ms of silence"
    );
    assert!(
        trip_delay <= 50_000 + 2 * 1_000,
        "tripped {trip_delay} us after the last command"
    );
    let t = truths.get(trip_h.seq);
    assert_eq!((t.motors_enabled, t.watchdog_tripped, t.torque_a), (0, 1, 0.0), "{t:?}");

    // Streaming enables without re-arming does not switch the motors back on.
    let mut last = (trip_h, trip_f);
    let mut rejected = 0;
    for _ in 0..30 {
        host.send(&last.0, enable_a(&last.0, raw));
        last = host.expect_next();
        let (h, f) = last;
        assert!(
            f.status.contains(StatusFlags::DISARMED | StatusFlags::WATCHDOG_TRIPPED),
            "frame {}: {:?}",
            h.seq,
            f.status
        );
        assert!(!f.status.contains(StatusFlags::MOTOR_A_ENABLED));
        if f.status.contains(StatusFlags::COMMAND_REJECTED) {
            rejected += 1;
        }
        let t = truths.get(h.seq);
        assert_eq!((t.motors_enabled, t.watchdog_tripped, t.torque_a), (0, 1, 0.0), "{t:?}");
    }
    assert!(rejected > 0, "the refused enables are reported as COMMAND_REJECTED");

    // An external torque published on the bus reaches the simulated link.
    let push = bus.publisher::<ExternalTorque>().expect("ExternalTorque publisher");
    push.publish(ExternalTorque {
        stamp_ns: vsj_bus::monotonic_ns(),
        tau_e: 0.25,
    })
    .expect("publish ExternalTorque");
    let mut frames = 0;
    loop {
        let (h, _) = host.expect_next();
        if truths.get(h.seq).tau_e == 0.25 {
            break;
        }
        frames += 1;
        assert!(frames < 500, "SimTruth.tau_e never became 0.25");
    }
    drop(push);
    drop(truths);
    drop(bus);
}

#[test]
fn corrupted_frames_fail_the_crc_and_good_frames_keep_arriving() {
    let _one = one_at_a_time();
    let sim = Sim::start("rigsim-corrupt", &["--corrupt-probability", "0.2"]);
    let mut host = Host::open(&sim.pty);
    host.expect_next();
    let start = Instant::now();
    while start.elapsed() < Duration::from_millis(1500) {
        host.next(Duration::from_millis(100));
    }
    let c = host.counters();
    let (lo, hi) = (host.seqs[0], host.seqs[host.seqs.len() - 1]);
    let span = u64::from(hi - lo) + 1;
    let lost_inside = span - c.frames_ok;
    eprintln!("{span} frames, {c:?}");
    assert!(c.crc_errors > 0, "{c:?}");
    assert!(c.resyncs > 0, "good frames after corrupted ones: {c:?}");
    assert_eq!(
        c.rejected(),
        c.crc_errors,
        "a flipped data byte is a CRC error, nothing else: {c:?}"
    );
    // Every missing seq between the first and last good frame was a CRC error (plus
    // possibly corrupted frames before the first or after the last good one).
    assert!(
        (lost_inside..=lost_inside + 10).contains(&c.crc_errors),
        "{lost_inside} frames missing, {} CRC errors",
        c.crc_errors
    );
    let rate = c.crc_errors as f64 / span as f64;
    assert!((0.1..=0.3).contains(&rate), "corruption rate {rate}");
    assert!(c.frames_ok > 500, "{c:?}");
}

/// CPU use of the simulator at 1 kHz over 10 s with a host answering every frame.
/// `cargo test --test rig_sim -- --ignored --nocapture` (set `VSJ_RIG_SIM_EXE` to measure
/// a release build).
#[test]
#[ignore = "measurement, 12 s"]
fn cpu_use_at_1khz() {
    let _one = one_at_a_time();
    let sim = Sim::start("rigsim-cpu", &[]);
    let mut host = Host::open(&sim.pty);
    let ticks = || -> u64 {
        let stat = std::fs::read_to_string(format!("/proc/{}/stat", sim.pid())).expect("stat");
        let rest = &stat[stat.rfind(')').expect("comm") + 2..];
        let f: Vec<&str> = rest.split(' ').collect();
        f[11].parse::<u64>().expect("utime") + f[12].parse::<u64>().expect("stime")
    };
    let hz: f64 = String::from_utf8(Command::new("getconf").arg("CLK_TCK").output().expect("getconf").stdout)
        .expect("utf8")
        .trim()
        .parse()
        .expect("CLK_TCK");
    let mut last = host.expect_next();
    let (t0, c0, s0) = (Instant::now(), ticks(), last.0.seq);
    while t0.elapsed() < Duration::from_secs(10) {
        host.send(&last.0, CommandFrame::disable(last.0.seq));
        last = host.expect_next();
    }
    let (dt, dc, ds) = (t0.elapsed().as_secs_f64(), ticks() - c0, last.0.seq - s0);
    println!(
        "vsj-rig-sim: {:.1} % of a core, {:.1} frames/s over {dt:.1} s",
        100.0 * dc as f64 / hz / dt,
        f64::from(ds) / dt
    );
}

/// Arms the rig by the section-12 handshake; returns the first frame without DISARMED.
fn arm(host: &mut Host) -> (Header, SensorFrame) {
    let mut last = host.expect_next();
    let mut answers = 0;
    while last.1.status.contains(StatusFlags::DISARMED) {
        host.send(&last.0, CommandFrame::disable(last.0.seq));
        answers += 1;
        assert!(answers < 100, "still DISARMED after {answers} disable answers");
        last = host.expect_next();
    }
    last
}

/// Enables motor A three times, then sends an enable answering the frame the first one
/// answered: out of order. Returns its seq and the next 10 frames.
fn send_out_of_order(host: &mut Host) -> (u32, Vec<SensorFrame>) {
    let mut last = arm(host);
    let first = last.0;
    for _ in 0..3 {
        host.send(&last.0, enable_a(&last.0, 100));
        last = host.expect_next();
    }
    // Answers `first`, older than the last command's frame: out of order.
    let late = host.send(&first, enable_a(&first, 300));
    // Then 10 frames without commands (well within the watchdog), so that
    // `last_command_seq` shows whether it was applied.
    let frames = (0..10).map(|_| host.expect_next().1).collect();
    (late, frames)
}

#[test]
fn out_of_order_commands_are_ignored_unless_the_firmware_is_told_to_accept_them() {
    let _one = one_at_a_time();
    {
        let sim = Sim::start("rigsim-ooo", &[]);
        let mut host = Host::open(&sim.pty);
        let (late, frames) = send_out_of_order(&mut host);
        assert!(
            frames.iter().any(|f| f.status.contains(StatusFlags::COMMAND_REJECTED)),
            "the out-of-order command is reported as COMMAND_REJECTED"
        );
        assert!(frames.iter().all(|f| f.last_command_seq != late), "and never applied");
        let newest = frames.last().expect("frames");
        assert!(
            newest.status.contains(StatusFlags::MOTOR_A_ENABLED),
            "{:?}",
            newest.status
        );
    }
    let sim = Sim::start("rigsim-ooo-accept", &["--accept-out-of-order"]);
    let mut host = Host::open(&sim.pty);
    let (late, frames) = send_out_of_order(&mut host);
    assert!(
        frames.iter().any(|f| f.last_command_seq == late),
        "--accept-out-of-order applies it"
    );
    assert!(frames.iter().all(|f| !f.status.contains(StatusFlags::COMMAND_REJECTED)));
}

#[test]
fn without_a_watchdog_the_motors_stay_on_when_the_commands_stop() {
    let _one = one_at_a_time();
    let sim = Sim::start("rigsim-nowd", &["--no-watchdog"]);
    let mut host = Host::open(&sim.pty);
    let last = arm(&mut host);
    host.send(&last.0, enable_a(&last.0, 100));
    let first = host.expect_next();
    let mut last = first;
    // 300 ms of silence: six watchdog periods.
    while last.0.time_us < first.0.time_us + 300_000 || !last.1.status.contains(StatusFlags::MOTOR_A_ENABLED) {
        last = host.expect_next();
        assert!(
            !last.1.status.contains(StatusFlags::DISARMED),
            "frame {} at {} us: {:?}",
            last.0.seq,
            last.0.time_us,
            last.1.status
        );
        assert!(
            last.0.time_us < first.0.time_us + 2_000_000,
            "motor A never reported enabled"
        );
    }
}

/// A host that keeps the rig armed: it answers every frame, with a disable while the
/// frame shows DISARMED (the section-12 handshake) and an enable of motor A at zero
/// torque otherwise.
fn answer(host: &mut Host, frame: &(Header, SensorFrame)) {
    let cmd = if frame.1.status.contains(StatusFlags::DISARMED) {
        CommandFrame::disable(frame.0.seq)
    } else {
        enable_a(&frame.0, 0)
    };
    host.send(&frame.0, cmd);
}

/// Answers frames until one satisfies `pred` (returned), failing after `max` frames.
fn answer_until(
    host: &mut Host,
    what: &str,
    max: usize,
    mut pred: impl FnMut(&(Header, SensorFrame)) -> bool,
) -> (Header, SensorFrame) {
    let mut seen = Vec::new();
    for _ in 0..max {
        let f = host.expect_next();
        if pred(&f) {
            return f;
        }
        answer(host, &f);
        seen.push(f);
    }
    let tail: Vec<String> = seen
        .iter()
        .rev()
        .take(5)
        .map(|(h, f)| format!("{} {:?} last_command_seq {}", h.seq, f.status, f.last_command_seq))
        .collect();
    panic!("no frame with {what} within {max} frames; the last ones, newest first: {tail:#?}");
}

/// `vsj fault <args> --instance <sim's>` started in the background (the host must keep
/// answering frames meanwhile).
fn vsj_fault(sim: &Sim, args: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_vsj"))
        .arg("fault")
        .args(args)
        .arg("--instance")
        .arg(sim.instance.as_str())
        .env("VSJ_LOG", "warn")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn vsj fault")
}

/// Waits for a `vsj fault` to exit, answering frames meanwhile; its stdout, which must
/// say what it sent.
fn fault_sent(host: &mut Host, mut child: Child) -> String {
    while child.try_wait().expect("poll vsj fault").is_none() {
        let f = host.expect_next();
        answer(host, &f);
    }
    let out = child.wait_with_output().expect("vsj fault output");
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        out.status.success(),
        "vsj fault failed: {}{}",
        stdout,
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.starts_with("sent to the rig simulator of instance"), "{stdout}");
    stdout
}

#[test]
fn faults_injected_over_the_bus_sensor_estop_and_restart() {
    let _one = one_at_a_time();
    let sim = Sim::start_logged("rigsim-faults", &[]);
    let mut host = Host::open(&sim.pty);
    let armed = answer_until(&mut host, "the rig armed", 5_000, |f| {
        f.1.status.contains(StatusFlags::MOTOR_A_ENABLED)
    });
    let encoder_a = armed.1.encoder_a;
    assert_ne!(encoder_a, 0);

    // A sensor fault of 100 ms: SENSOR_FAULT and encoder_a = 0 in every frame sampled
    // within it, nothing before or after.
    let cli = vsj_fault(&sim, &["--sensor-ms", "100"]);
    let first = answer_until(&mut host, "SENSOR_FAULT", 5_000, |f| {
        f.1.status.contains(StatusFlags::SENSOR_FAULT)
    });
    let mut faulty = vec![first];
    answer(&mut host, &first);
    let after = loop {
        let f = host.expect_next();
        answer(&mut host, &f);
        if !f.1.status.contains(StatusFlags::SENSOR_FAULT) {
            break f;
        }
        faulty.push(f);
        assert!(faulty.len() <= 100, "more than 100 ms of frames flagged");
    };
    assert!(fault_sent(&mut host, cli).contains("sensor fault for 100 ms"));
    let span = faulty.last().expect("flagged").0.time_us - first.0.time_us;
    eprintln!(
        "sensor fault: {} frames flagged over {span} us of rig time",
        faulty.len()
    );
    assert_eq!(
        span, 99_000,
        "flagged for 100 ms of rig time (frames sampled each 1 ms)"
    );
    for (h, f) in &faulty {
        assert_eq!(f.encoder_a, 0, "frame {}: the bogus reading", h.seq);
        // A sensor fault does not disarm the rig (only a host too slow for the watchdog
        // would).
        assert!(
            !f.status.contains(StatusFlags::DISARMED) || f.status.contains(StatusFlags::WATCHDOG_TRIPPED),
            "frame {}: {:?}",
            h.seq,
            f.status
        );
    }
    assert_eq!(
        after.1.encoder_a, encoder_a,
        "the encoder reads again (the motor did not move)"
    );

    // E-stop pressed: DISARMED and ESTOP, motors off, the handshake refused.
    let cli = vsj_fault(&sim, &["--estop", "press"]);
    let pressed = answer_until(&mut host, "ESTOP", 5_000, |f| f.1.status.contains(StatusFlags::ESTOP));
    assert!(
        pressed.1.status.contains(StatusFlags::DISARMED),
        "{:?}",
        pressed.1.status
    );
    assert!(!pressed.1.status.contains(StatusFlags::MOTOR_A_ENABLED));
    fault_sent(&mut host, cli);
    for _ in 0..100 {
        let f = host.expect_next();
        assert!(
            f.1.status.contains(StatusFlags::ESTOP | StatusFlags::DISARMED),
            "frame {}: re-armed while the E-stop is pressed: {:?}",
            f.0.seq,
            f.1.status
        );
        answer(&mut host, &f);
    }
    // Released: ESTOP clears, still DISARMED; the handshake re-arms it.
    let cli = vsj_fault(&sim, &["--estop", "release"]);
    let released = answer_until(&mut host, "ESTOP cleared", 5_000, |f| {
        !f.1.status.contains(StatusFlags::ESTOP)
    });
    assert!(
        released.1.status.contains(StatusFlags::DISARMED),
        "released: {:?}",
        released.1.status
    );
    answer(&mut host, &released);
    fault_sent(&mut host, cli);
    answer_until(&mut host, "re-armed after the release", 5_000, |f| {
        f.1.status.contains(StatusFlags::MOTOR_A_ENABLED)
    });

    // Restart: seq and rig time back to 0, disarmed, motors off.
    let mut prev = host.expect_next();
    answer(&mut host, &prev);
    let cli = vsj_fault(&sim, &["--restart"]);
    let restarted = loop {
        let f = host.expect_next();
        if f.0.seq < prev.0.seq {
            break f;
        }
        answer(&mut host, &f);
        prev = f;
        assert!(prev.0.time_us < 60_000_000, "no restart");
    };
    eprintln!(
        "restart: frame {} at {} us, then frame {} at {} us: {:?}",
        prev.0.seq, prev.0.time_us, restarted.0.seq, restarted.0.time_us, restarted.1.status
    );
    assert_eq!((restarted.0.seq, restarted.0.time_us), (0, 0));
    assert!(restarted.1.status.contains(StatusFlags::DISARMED));
    assert!(
        !restarted
            .1
            .status
            .intersects(StatusFlags::MOTOR_A_ENABLED | StatusFlags::WATCHDOG_TRIPPED)
    );
    assert_eq!(restarted.1.last_command_seq, 0);
    assert_eq!(restarted.1.encoder_a, after.1.encoder_a, "the joint stays where it was");
    fault_sent(&mut host, cli);
    answer(&mut host, &restarted);
    let rearmed = answer_until(&mut host, "re-armed after the restart", 5_000, |f| {
        f.1.status.contains(StatusFlags::MOTOR_A_ENABLED)
    });
    assert!(rearmed.0.seq < 5_000, "seq counts from 0: {}", rearmed.0.seq);
    assert_eq!(host.counters().rejected(), 0, "{:?}", host.counters());
    let log = sim.log();
    assert_eq!(log.matches("fault injected").count(), 4, "{log}");
}

#[test]
fn frames_written_before_a_host_connects_wait_in_the_pty() {
    let _one = one_at_a_time();
    let sim = Sim::start("rigsim-buffered", &["--buffer-frames-without-host", "40"]);
    // Let the rig run well past the 40 frames before a host opens the pty.
    std::thread::sleep(Duration::from_millis(500));
    let mut host = Host::open(&sim.pty);
    for k in 0..40u32 {
        let (h, f) = host.expect_next();
        assert_eq!((h.seq, h.time_us), (k, u64::from(k) * 1_000), "buffered frame {k}");
        assert!(f.status.contains(StatusFlags::DISARMED));
    }
    let (fresh, _) = host.expect_next();
    eprintln!(
        "after the 40 waiting frames: frame {} at {} us",
        fresh.seq, fresh.time_us
    );
    assert!(fresh.seq > 200, "then the current frames: {}", fresh.seq);
    let mut prev = fresh;
    for _ in 0..50 {
        let (h, _) = host.expect_next();
        assert_eq!(h.seq, prev.seq.wrapping_add(1));
        prev = h;
    }
    assert_eq!(host.counters().rejected(), 0, "{:?}", host.counters());
}

#[test]
fn without_the_option_no_frame_waits_for_the_first_host() {
    let _one = one_at_a_time();
    let sim = Sim::start("rigsim-nobuffer", &[]);
    std::thread::sleep(Duration::from_millis(500));
    let mut host = Host::open(&sim.pty);
    let (h, _) = host.expect_next();
    assert!(h.seq > 200, "the first frame a host reads is a current one: {}", h.seq);
}

#[test]
fn enables_answering_old_frames_are_counted_in_the_exit_summary() {
    let _one = one_at_a_time();
    let mut sim = Sim::start_logged("rigsim-stale", &[]);
    let mut host = Host::open(&sim.pty);
    arm(&mut host);
    let old = host.expect_next();
    // Four newer frames arrive unanswered; then three enables answer `old`.
    for _ in 0..4 {
        host.expect_next();
    }
    for _ in 0..3 {
        host.send(&old.0, enable_a(&old.0, 0));
    }
    // Disables from here on (never counted).
    for _ in 0..20 {
        let f = host.expect_next();
        host.send(&f.0, CommandFrame::disable(f.0.seq));
    }
    let status = sim.terminate(Duration::from_secs(5)).expect("exits on SIGTERM");
    assert!(status.success(), "{status}");
    let log = sim.log();
    let line = log
        .lines()
        .find(|l| l.contains("stopped: "))
        .unwrap_or_else(|| panic!("no summary line in {log}"));
    assert!(line.contains("stale_enables 3,"), "{line}");
}
