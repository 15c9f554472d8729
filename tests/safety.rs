//! End to end, issue 12: the rig boundary fails safe. Under `vsj up` with real
//! processes, the simulator's fault injection (`vsj fault`) makes the rig do what the
//! protocol allows — a sensor fault with a bogus reading, a restart under a running
//! stack, an E-stop pressed and released — and the simulator is also run with frames
//! waiting in the pty at connect, and at 500 Hz against a rig file of 1000 Hz. For each,
//! the ground truth the simulator publishes (`SimTruth`: applied torques, motor angles)
//! shows that the torque never exceeds the hold law's limit during the transient and no
//! motor is driven more than 0.5 rad from where it was. Each test prints its peak torque
//! and motion (`cargo test --release --test safety -- --nocapture`).
//!
//! The fault tests run the simulator in lockstep (docs/architecture.md): they judge what
//! vsj-io does with the fault, and a host stall during the transient would otherwise
//! add a watchdog trip of its own (CI: full torque in the window after a stall). The
//! watchdog's own timing is io_faults.rs's, on the free-running rig.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use vsj_bus::{Bus, Instance, IoStatus, SafetyState, SensorSample, SimTruth, monotonic_ns};

mod common;
use common::*;

/// The hold law's torque limit of config/rig.toml, N m.
const HOLD_LIMIT_NM: f64 = 0.8;
/// Largest motion of a motor during a transient, rad.
const MOTION_LIMIT_RAD: f64 = 0.5;

/// What the bus carried, each with the host time it was read (ns).
#[derive(Default)]
struct Recorded {
    truths: Vec<(u64, SimTruth)>,
    samples: Vec<(u64, SensorSample)>,
    io: Vec<(u64, IoStatus)>,
}

/// Records SimTruth, SensorSample and IoStatus in a thread until stopped.
struct Recorder {
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<Recorded>>,
}

impl Recorder {
    fn start(instance: &Instance) -> Recorder {
        let stop = Arc::new(AtomicBool::new(false));
        let (stop2, instance) = (stop.clone(), instance.clone());
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let handle = std::thread::spawn(move || {
            let bus = Bus::open(&instance, "test-safety").expect("bus");
            let truth = bus.subscriber::<SimTruth>().expect("truth");
            let sensors = bus.subscriber::<SensorSample>().expect("sensors");
            let io = bus.subscriber::<IoStatus>().expect("io status");
            let mut rec = Recorded::default();
            let _ = ready_tx.send(());
            while !stop2.load(Ordering::Relaxed) {
                let now = monotonic_ns();
                truth.drain(|t| rec.truths.push((now, t))).expect("drain truth");
                sensors.drain(|s| rec.samples.push((now, s))).expect("drain sensors");
                io.drain(|s| rec.io.push((now, s))).expect("drain io");
                std::thread::sleep(Duration::from_millis(3));
            }
            rec
        });
        let _ = ready_rx.recv_timeout(Duration::from_secs(10));
        std::thread::sleep(Duration::from_millis(300));
        Recorder {
            stop,
            handle: Some(handle),
        }
    }

    fn finish(mut self) -> Recorded {
        self.stop.store(true, Ordering::Relaxed);
        self.handle.take().expect("running").join().expect("recorder thread")
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

/// Peak applied torque and largest motor motion in the host-time window `[from, to]` ns,
/// motion measured from the last truth before `from`.
#[derive(Debug, Clone, Copy)]
struct Transient {
    peak_torque_nm: f64,
    motion_rad: f64,
    frames: usize,
}

impl Recorded {
    fn transient(&self, from_ns: u64, to_ns: u64) -> Transient {
        let start = self
            .truths
            .iter()
            .rev()
            .find(|(t, _)| *t < from_ns)
            .map(|(_, s)| *s)
            .expect("a truth before the transient");
        let window: Vec<&SimTruth> = self
            .truths
            .iter()
            .filter(|(t, _)| (from_ns..=to_ns).contains(t))
            .map(|(_, s)| s)
            .collect();
        let peak_torque_nm = window
            .iter()
            .map(|s| s.torque_a.abs().max(s.torque_b.abs()))
            .fold(0.0, f64::max);
        let motion_rad = window
            .iter()
            .map(|s| (s.theta_a - start.theta_a).abs().max((s.theta_b - start.theta_b).abs()))
            .fold(0.0, f64::max);
        Transient {
            peak_torque_nm,
            motion_rad,
            frames: window.len(),
        }
    }

    fn safety_states(&self, from_ns: u64, to_ns: u64) -> Vec<SafetyState> {
        let mut v: Vec<SafetyState> = self
            .io
            .iter()
            .filter(|(t, _)| (from_ns..=to_ns).contains(t))
            .filter_map(|(_, s)| s.safety().ok())
            .collect();
        v.dedup();
        v
    }

    /// A timeline in 50 ms bins from `from_ns`: safety state, motors on, peak torque,
    /// motor angles (for a failure's message).
    fn timeline(&self, from_ns: u64, to_ns: u64) -> String {
        let mut out = String::new();
        let mut t = from_ns.saturating_sub(100_000_000);
        while t < to_ns {
            let end = t + 50_000_000;
            let bin: Vec<&SimTruth> = self
                .truths
                .iter()
                .filter(|(h, _)| (t..end).contains(h))
                .map(|(_, s)| s)
                .collect();
            let state = self
                .io
                .iter()
                .filter(|(h, _)| (t..end).contains(h))
                .filter_map(|(_, s)| s.safety().ok())
                .map(|s| s.to_string())
                .collect::<Vec<_>>()
                .join(",");
            let flags: u32 = self
                .samples
                .iter()
                .filter(|(h, _)| (t..end).contains(h))
                .fold(0, |f, (_, s)| f | s.io_flags);
            if let (Some(a), Some(b)) = (bin.first(), bin.last()) {
                let peak = bin
                    .iter()
                    .map(|s| s.torque_a.abs().max(s.torque_b.abs()))
                    .fold(0.0, f64::max);
                let on = bin.iter().filter(|s| s.motors_enabled != 0).count();
                out += &format!(
                    "{:+6} ms  {:>4} frames  on {:>3}  peak {:.3} N m  theta_a {:+9.3}..{:+9.3}  theta_b {:+9.3}..{:+9.3}  io_flags {flags:#x}  [{state}]\n",
                    (t as i64 - from_ns as i64) / 1_000_000,
                    bin.len(),
                    on,
                    peak,
                    a.theta_a,
                    b.theta_a,
                    a.theta_b,
                    b.theta_b
                );
            }
            t = end;
        }
        out
    }

    fn motors_on(&self, from_ns: u64, to_ns: u64) -> usize {
        self.truths
            .iter()
            .filter(|(t, s)| (from_ns..=to_ns).contains(t) && s.motors_enabled != 0)
            .count()
    }
}

fn assert_gentle_in(what: &str, r: &Recorded, from_ns: u64, to_ns: u64) {
    let t = r.transient(from_ns, to_ns);
    if t.peak_torque_nm > HOLD_LIMIT_NM + 1e-9 || t.motion_rad > MOTION_LIMIT_RAD {
        eprintln!("{what}: timeline\n{}", r.timeline(from_ns, to_ns));
    }
    assert_gentle(what, t);
}

fn assert_gentle(what: &str, t: Transient) {
    eprintln!(
        "{what}: peak torque {:.3} N m, motion {:.3} rad over {} frames",
        t.peak_torque_nm, t.motion_rad, t.frames
    );
    assert!(t.frames >= 50, "{what}: the truth kept flowing ({} frames)", t.frames);
    assert!(
        t.peak_torque_nm <= HOLD_LIMIT_NM + 1e-9,
        "{what}: torque {:.3} N m beyond the hold limit {HOLD_LIMIT_NM}",
        t.peak_torque_nm
    );
    assert!(
        t.motion_rad <= MOTION_LIMIT_RAD,
        "{what}: a motor moved {:.3} rad",
        t.motion_rad
    );
}

fn fault(stack: &Stack, args: &[&str]) {
    let mut all = vec!["fault", "--instance", stack.instance.as_str()];
    all.extend_from_slice(args);
    let out = vsj(&all, Duration::from_secs(20));
    assert!(
        out.status.success(),
        "vsj {all:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn io_log(stack: &Stack) -> String {
    std::fs::read_to_string(stack.instance.runtime_dir().join("logs/io.log")).unwrap_or_default()
}

/// A running stack whose controller drives (safety normal).
fn driving_stack(tag: &str, launch: &std::path::Path) -> Stack {
    let mut stack = Stack::start(tag, launch);
    stack.wait_running(&[("rig-sim", 0), ("io", 0), ("pid", 0)], Duration::from_secs(60));
    wait_for(Duration::from_secs(30), "safety normal", || {
        let s = stack.status()?;
        (s["io"]["safety"] == "normal").then_some(())
    });
    stack
}

fn sleep_ms(ms: u64) {
    std::thread::sleep(Duration::from_millis(ms));
}

#[test]
fn a_sensor_fault_with_a_bogus_reading_freezes_then_re_enables_gently() {
    let stack = driving_stack("safesensor", &lockstep_launch());
    let rec = Recorder::start(&stack.instance);
    let t0 = monotonic_ns();
    // The rig flags SENSOR_FAULT and reports encoder_a = 0 for 0.55 s.
    fault(&stack, &["--sensor-ms", "550"]);
    sleep_ms(1500);
    let t1 = monotonic_ns();
    let r = rec.finish();
    // The transient: the fault (550 ms, torques frozen) and the re-enable after it (50 ms
    // of hold law) with the controller's first cycles; the rest of the window is the
    // loop as usual on this host (printed, not judged). It starts with the first frame
    // the rig flagged: `vsj fault` is a process of its own, and on a loaded host the
    // request reaches the simulator a while after the test started it (CI: the window
    // from the call held 50 ms of the controller's ordinary full-torque driving).
    let t_fault = r
        .samples
        .iter()
        .find(|(t, s)| *t >= t0 && s.rig_flags & vsj_wire::StatusFlags::SENSOR_FAULT.bits() != 0)
        .map(|(t, _)| *t)
        .expect("a frame flagged SENSOR_FAULT");
    assert_gentle_in("sensor fault (700 ms)", &r, t_fault, t_fault + 700_000_000);
    let rest = r.transient(t_fault + 700_000_000, t1);
    eprintln!(
        "after it: peak torque {:.3} N m, motion {:.3} rad",
        rest.peak_torque_nm, rest.motion_rad
    );
    let faulty: Vec<&SensorSample> = r
        .samples
        .iter()
        .filter(|(t, _)| (t0..=t1).contains(t))
        .map(|(_, s)| s)
        .filter(|s| s.rig_flags & vsj_wire::StatusFlags::SENSOR_FAULT.bits() != 0)
        .collect();
    assert!(faulty.len() > 400, "{} faulty frames seen", faulty.len());
    assert!(
        faulty.iter().all(|s| !s.readings_valid() && !s.controller_drives()),
        "every faulty reading is flagged invalid"
    );
    let states = r.safety_states(t0, t1);
    assert!(states.contains(&SafetyState::SensorFault), "{states:?}");
    assert_eq!(states.last(), Some(&SafetyState::Normal), "{states:?}");
    let log = io_log(&stack);
    assert!(
        log.contains("SENSOR_FAULT") && log.contains("sensor fault cleared"),
        "{log}"
    );
}

#[test]
fn a_rig_restart_under_a_running_stack_re_enables_from_the_hold_law() {
    let stack = driving_stack("saferestart", &lockstep_launch());
    let rec = Recorder::start(&stack.instance);
    let t0 = monotonic_ns();
    fault(&stack, &["--restart"]);
    sleep_ms(1500);
    let t1 = monotonic_ns();
    let r = rec.finish();
    // The transient: the restart, the new link's check and the re-enable (50 ms of hold
    // law) with the controller's first cycles; the rest is the loop as usual.
    assert_gentle_in("rig restart (300 ms)", &r, t0, t0 + 300_000_000);
    let rest = r.transient(t0 + 300_000_000, t1);
    eprintln!(
        "after it: peak torque {:.3} N m, motion {:.3} rad",
        rest.peak_torque_nm, rest.motion_rad
    );
    let seqs: Vec<u64> = r.samples.iter().map(|(_, s)| s.seq).collect();
    assert!(
        seqs.windows(2).all(|w| w[1] > w[0]),
        "the published seq goes on across the restart"
    );
    let last = r.io.last().map(|(_, s)| *s).expect("io status");
    assert!(last.rig_restarts >= 1, "restart counted: {last:?}");
    // The re-enable went through the hold law (the samples say so, frame by frame).
    let reenabling = r
        .samples
        .iter()
        .filter(|(t, s)| (t0..=t1).contains(t) && s.has_io_flag(SensorSample::REENABLING))
        .count();
    assert!(reenabling >= 40, "{reenabling} re-enabling frames");
    let states = r.safety_states(t0, t1);
    assert_eq!(states.last(), Some(&SafetyState::Normal), "{states:?}");
    assert!(io_log(&stack).contains("rig restarted"));
}

#[test]
fn an_e_stop_keeps_the_motors_off_after_release_until_vsj_arm() {
    let stack = driving_stack("safeestop", &lockstep_launch());
    let rec = Recorder::start(&stack.instance);
    let t_press = monotonic_ns();
    fault(&stack, &["--estop", "press"]);
    sleep_ms(500);
    let t_release = monotonic_ns();
    fault(&stack, &["--estop", "release"]);
    // Released: the rig re-arms by the handshake, but vsj-io keeps the motors off.
    sleep_ms(1500);
    let t_arm = monotonic_ns();
    let out = vsj(&["arm", "--instance", stack.instance.as_str()], Duration::from_secs(20));
    assert!(
        out.status.success(),
        "vsj arm: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    sleep_ms(1000);
    let t_end = monotonic_ns();
    let r = rec.finish();
    // Motors off from shortly after the rig reports the press until the arm (a frame or
    // two in flight). The press is a `vsj fault` process: on a loaded host it reaches the
    // simulator a while after the test started it (CI: more than 50 ms).
    let pressed = r
        .samples
        .iter()
        .find(|(t, s)| *t >= t_press && s.rig_flags & vsj_wire::StatusFlags::ESTOP.bits() != 0)
        .map(|(t, _)| *t)
        .expect("a frame flagged ESTOP");
    let off_from = pressed + 5_000_000;
    let on_before_arm = r.motors_on(off_from, t_arm);
    eprintln!(
        "e-stop: reported {:.1} ms after the request; motors on in {on_before_arm} frames between that + 5 ms and `vsj arm` ({:.1} s after release)",
        (pressed - t_press) as f64 * 1e-6,
        (t_arm - t_release) as f64 * 1e-9
    );
    assert_eq!(
        on_before_arm, 0,
        "motors stay off after release until the operator arms"
    );
    let states = r.safety_states(t_release, t_arm);
    assert!(states.iter().all(|s| *s == SafetyState::Estop), "{states:?}");
    assert!(r.motors_on(t_arm, t_end) > 500, "armed: the motors are driven again");
    let press = r.transient(t_press, t_release);
    eprintln!("e-stop press: peak torque {:.3} N m", press.peak_torque_nm);
    assert!(press.peak_torque_nm <= HOLD_LIMIT_NM + 1e-9);
    // After the arm: the hold law from where the motors are, then the controller.
    // After the arm: the hold law from where the motors are (they unwound while off),
    // then the controller, from there: the transient is the re-enable (50 ms of hold law)
    // and the first 50 ms of the controller. The way back to the setpoint is planned
    // from there, at the inverter's limits (printed, not judged here).
    let enabled_ns = r
        .truths
        .iter()
        .find(|(t, s)| *t >= t_arm && s.motors_enabled != 0)
        .map(|(t, _)| *t)
        .expect("enabled after the arm");
    assert_gentle_in(
        "re-enable after vsj arm (100 ms)",
        &r,
        enabled_ns,
        enabled_ns + 100_000_000,
    );
    let back = r.transient(enabled_ns, t_end);
    eprintln!(
        "after vsj arm, whole second: peak torque {:.3} N m, motion {:.3} rad (the planned way back)",
        back.peak_torque_nm, back.motion_rad
    );

    let log = io_log(&stack);
    assert!(
        log.contains("E-STOP pressed") && log.contains("until `vsj arm`"),
        "{log}"
    );
}

#[test]
fn stale_frames_waiting_at_connect_are_never_answered() {
    let dir = std::env::temp_dir().join(format!("vsj-safety-stale-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    // The simulator writes frames into the pty before any host opens it.
    let launch = launch_with_sim_args(&dir, &["--buffer-frames-without-host", "500"]);
    let mut stack = Stack::start("safestale", &launch);
    // Record from the start: the first frames vsj-io publishes are the ones it read.
    let rec = Recorder::start(&stack.instance);
    let t0 = monotonic_ns();
    stack.wait_running(&[("rig-sim", 0), ("io", 0), ("pid", 0)], Duration::from_secs(60));
    sleep_ms(1500);
    let t1 = monotonic_ns();
    let r = rec.finish();
    let _ = std::fs::remove_dir_all(&dir);
    // Each published frame's age when vsj-io read it: its arrival minus when the
    // simulator wrote it (SimTruth.sent_ns, same host clock). A frame that had waited in
    // the pty would be as old as the wait.
    let sent: std::collections::HashMap<u64, u64> = r
        .truths
        .iter()
        .filter(|(_, t)| t.sent_ns != 0)
        .map(|(_, t)| (t.seq, t.sent_ns))
        .collect();
    let ages: Vec<u64> = r
        .samples
        .iter()
        .filter_map(|(_, s)| sent.get(&s.seq).map(|&w| s.host_rx_ns.saturating_sub(w)))
        .collect();
    let first_seq = r.samples.first().map(|(_, s)| s.seq).expect("samples");
    let max_age_ms = ages.iter().copied().max().unwrap_or(0) as f64 * 1e-6;
    eprintln!(
        "stale at connect: first frame vsj-io published: seq {first_seq}; {} frames, oldest {max_age_ms:.2} ms old when read",
        ages.len()
    );
    assert!(ages.len() > 1000, "{} frames matched", ages.len());
    assert!(max_age_ms < 20.0, "vsj-io read a frame {max_age_ms:.1} ms old");
    assert!(
        first_seq > 0,
        "the frames written before it opened the port were dropped"
    );
    // The connect's transient is the re-enable: the hold law, from where the motors are,
    // for 50 ms (the frames vsj-io flagged REENABLING). After it the inverter's start-up
    // trajectory winds the strings to the setpoint (planned motion, printed only).
    let reenable: std::collections::HashSet<u64> = r
        .samples
        .iter()
        .filter(|(_, s)| s.has_io_flag(SensorSample::REENABLING))
        .map(|(_, s)| s.seq)
        .collect();
    assert!(reenable.len() >= 40, "{} re-enable frames recorded", reenable.len());
    let hold: Vec<&SimTruth> = r
        .truths
        .iter()
        .map(|(_, t)| t)
        .filter(|t| reenable.contains(&t.seq))
        .collect();
    let first = hold.first().expect("truth of the re-enable");
    let t = Transient {
        peak_torque_nm: hold
            .iter()
            .map(|s| s.torque_a.abs().max(s.torque_b.abs()))
            .fold(0.0, f64::max),
        motion_rad: hold
            .iter()
            .map(|s| (s.theta_a - first.theta_a).abs().max((s.theta_b - first.theta_b).abs()))
            .fold(0.0, f64::max),
        frames: hold.len(),
    };
    assert_gentle("connect with stale input (re-enable)", t);
    let whole = r.transient(t0, t1);
    eprintln!(
        "after connect, whole run: peak torque {:.3} N m, motion {:.3} rad (the start-up trajectory)",
        whole.peak_torque_nm, whole.motion_rad
    );
    assert!(io_log(&stack).contains("discarded the input that waited"));
}

#[test]
fn a_rig_at_500_hz_is_never_enabled_against_a_rig_file_of_1000_hz() {
    let dir = std::env::temp_dir().join(format!("vsj-safety-500-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let launch = launch_with_sim_args(&dir, &["--frame-rate", "500"]);
    let mut stack = Stack::start("safe500", &launch);
    stack.wait_running(&[("rig-sim", 0), ("io", 0)], Duration::from_secs(60));
    let rec = Recorder::start(&stack.instance);
    let t0 = monotonic_ns();
    sleep_ms(2000);
    let t1 = monotonic_ns();
    let r = rec.finish();
    let _ = std::fs::remove_dir_all(&dir);
    let t = r.transient(t0, t1);
    eprintln!(
        "500 Hz rig: peak torque {:.3} N m, motion {:.3} rad, motors on in {} of {} frames",
        t.peak_torque_nm,
        t.motion_rad,
        r.motors_on(t0, t1),
        t.frames
    );
    assert!(t.frames > 500, "{} frames", t.frames);
    assert_eq!(r.motors_on(t0, t1), 0, "never enabled");
    assert_eq!(t.peak_torque_nm, 0.0);
    let states = r.safety_states(t0, t1);
    assert_eq!(states, vec![SafetyState::RateMismatch]);
    let last = r.io.last().map(|(_, s)| *s).expect("io status");
    assert!((last.expected_rate_hz - 1000.0).abs() < 1e-9);
    let log = io_log(&stack);
    assert!(log.contains("500.0 Hz differs from io.frame_rate_hz"), "{log}");
}
