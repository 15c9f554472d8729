//! End to end, issue 3's faults on the serial line, under `vsj up` with real processes:
//! corruption counted as CRC errors while samples keep flowing, the simulator killed and
//! restarted (vsj-io reports the port lost, then reconnects by itself), and vsj-io
//! killed (the simulated firmware's watchdog disables the motors within 50 ms, seen in
//! the ground truth), plus the sample stream: consecutive sequence numbers at 1 kHz.

use std::time::{Duration, Instant};
use vsj_bus::PortState;

use serde_json::Value;
use vsj_bus::{Bus, IoStatus, SensorSample, SimTruth};
use vsj_launch::{Signal, send_signal};

mod common;
use common::*;

fn pid_of(status: &Value, name: &str) -> u32 {
    Stack::process(status, name)
        .and_then(|p| p["pid"].as_u64())
        .and_then(|p| u32::try_from(p).ok())
        .unwrap_or_else(|| panic!("no pid for {name} in {status}"))
}

/// Every SensorSample published during `d`, from a fresh subscriber.
fn record_sensors(stack: &Stack, d: Duration) -> Vec<SensorSample> {
    let bus = Bus::open(&stack.instance, "test-sensors").expect("bus");
    let sensors = bus.subscriber::<SensorSample>().expect("sensors");
    let _ = bus.sleep(Duration::from_millis(200));
    sensors.drain(|_| {}).expect("drain");
    let mut got = Vec::new();
    let t0 = Instant::now();
    while t0.elapsed() < d {
        sensors.drain(|s| got.push(s)).expect("drain");
        let _ = bus.sleep(Duration::from_millis(20));
    }
    got
}

#[test]
fn samples_arrive_at_the_rate_without_gaps_and_corruption_is_counted() {
    let dir = std::env::temp_dir().join(format!("vsj-io-faults-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let launch = launch_with_sim_args(&dir, &["--corrupt-probability", "0.02"]);
    let mut stack = Stack::start("iocorrupt", &launch);
    stack.wait_running(&[("rig-sim", 0), ("io", 0)], Duration::from_secs(60));
    let got = record_sensors(&stack, Duration::from_secs(5));
    let _ = std::fs::remove_dir_all(&dir);
    assert!(got.len() > 1000, "{} samples in 5 s", got.len());
    let span_s = (got[got.len() - 1].rig_time_us - got[0].rig_time_us) as f64 * 1e-6;
    let rate = (got.len() - 1) as f64 / span_s;
    // 2 % of frames are corrupted on purpose: those cycles are missing, counted, and
    // the stream resynchronises at once.
    assert!(rate > 950.0 && rate < 1001.0, "rate {rate} Hz");
    let gaps: u64 = got.windows(2).map(|w| w[1].seq - w[0].seq - 1).sum();
    let status = stack.status().expect("status");
    let crc = status["io"]["crc_errors"].as_u64().expect("crc_errors");
    assert!(crc > 0, "corruption counted as CRC errors: {}", status["io"]);
    assert!(status["io"]["resyncs"].as_u64().expect("resyncs") > 0);
    assert!(
        gaps > 0 && gaps < got.len() as u64 / 10,
        "gaps {gaps} from corrupted frames only"
    );
    eprintln!(
        "{} samples at {rate:.1} Hz over {span_s:.2} s; {gaps} corrupted frames dropped; io: {}",
        got.len(),
        status["io"]
    );
}

#[test]
fn clean_line_has_no_sequence_gaps() {
    let mut stack = Stack::start("ioclean", &config("launch.toml"));
    stack.wait_running(&[("rig-sim", 0), ("io", 0)], Duration::from_secs(60));
    let got = record_sensors(&stack, Duration::from_secs(5));
    assert!(got.len() > 4000, "{} samples in 5 s", got.len());
    let gaps: Vec<(u64, u64)> = got
        .windows(2)
        .filter(|w| w[1].seq != w[0].seq + 1)
        .map(|w| (w[0].seq, w[1].seq))
        .collect();
    assert!(gaps.is_empty(), "sequence gaps: {gaps:?}");
    // Frame k at exactly k ms of rig time (1 kHz): the rate on the rig clock is exact.
    assert!(
        got.iter().all(|s| s.rig_time_us == s.seq * 1_000),
        "frames off the rig clock"
    );
}

#[test]
fn a_killed_simulator_is_a_lost_port_and_vsj_io_reconnects_by_itself() {
    let mut stack = Stack::start("iosimkill", &config("launch.toml"));
    let s = stack.wait_running(&[("rig-sim", 0), ("io", 0)], Duration::from_secs(60));
    let (sim, io) = (pid_of(&s, "rig-sim"), pid_of(&s, "io"));
    let bus = Bus::open(&stack.instance, "test-io-status").expect("bus");
    let io_status = bus.subscriber::<IoStatus>().expect("io status");
    let _ = bus.sleep(Duration::from_millis(300));
    io_status.drain(|_| {}).expect("drain");
    send_signal(sim, Signal::Kill).expect("kill -9 rig-sim");
    // vsj-io sees the port go away and says so (IoStatus at 10 Hz), without exiting.
    let mut states = Vec::new();
    wait_for(Duration::from_secs(10), "io reports the port lost", || {
        io_status.drain(|i| states.push(i.port_state)).ok()?;
        let _ = bus.sleep(Duration::from_millis(20));
        states
            .iter()
            .any(|&p| p == PortState::Lost.code() || p == PortState::Reconnecting.code())
            .then_some(())
    });
    // The launcher restarts the simulator; vsj-io reconnects on its own.
    let s = stack.wait_running(&[("rig-sim", 1), ("io", 0)], Duration::from_secs(60));
    assert_eq!(pid_of(&s, "io"), io, "vsj-io never exited");
    let frames0 = wait_for(Duration::from_secs(30), "io connected again", || {
        let s = stack.status()?;
        (s["io"]["port"] == "connected")
            .then(|| s["io"]["frames_ok"].as_u64())
            .flatten()
    });
    wait_for(Duration::from_secs(30), "frames flowing after reconnect", || {
        let s = stack.status()?;
        (s["io"]["frames_ok"].as_u64()? > frames0 + 100).then_some(())
    });
}

/// The simulator's ground truth, recorded from a subscriber of the test's own.
struct TruthLog {
    bus: Bus,
    truth: vsj_bus::Subscriber<SimTruth>,
    log: Vec<SimTruth>,
    /// vsj-io's cycle reports: the seq of every one seen.
    cycles: vsj_bus::Subscriber<vsj_bus::CycleTiming>,
    cycle_seqs: Vec<u64>,
}

impl TruthLog {
    fn new(stack: &Stack) -> TruthLog {
        let bus = Bus::open(&stack.instance, "test-truth").expect("bus");
        let truth = bus.subscriber::<SimTruth>().expect("truth");
        let cycles = bus.subscriber::<vsj_bus::CycleTiming>().expect("cycle timing");
        TruthLog {
            bus,
            truth,
            log: Vec::new(),
            cycles,
            cycle_seqs: Vec::new(),
        }
    }

    /// Records what arrives during `d` (at least one drain, even for zero).
    fn pump_for(&mut self, d: Duration) {
        let t0 = Instant::now();
        loop {
            self.truth.drain(|t| self.log.push(t)).expect("drain");
            let seqs = &mut self.cycle_seqs;
            self.cycles.drain(|c| seqs.push(c.seq)).expect("drain cycle timing");
            if t0.elapsed() >= d {
                return;
            }
            let _ = self.bus.sleep(Duration::from_millis(10));
        }
    }

    fn wait_until(&mut self, what: &str, ok: impl Fn(&SimTruth) -> bool) {
        wait_for(Duration::from_secs(30), what, || {
            self.pump_for(Duration::from_millis(20));
            self.log.last().filter(|t| ok(t)).map(|_| ())
        });
    }
}

/// A stack with the motors on; `signal` goes to vsj-io. Returns the stack, the truth
/// recorded until 400 ms after the signal, the rig time of the last cycle seen before it,
/// and the first cycle after it with the motors off.
fn signal_io_with_motors_on(tag: &str, signal: Signal) -> (Stack, TruthLog, u64, SimTruth) {
    let mut stack = Stack::start(tag, &config("launch.toml"));
    let s = stack.wait_running(&[("rig-sim", 0), ("io", 0), ("pid", 0)], Duration::from_secs(60));
    let mut truth = TruthLog::new(&stack);
    truth.wait_until("motors enabled", |t| t.motors_enabled == 3);
    truth.pump_for(Duration::ZERO);
    let before = truth.log.last().map(|t| t.rig_time_us).expect("truth");
    send_signal(pid_of(&s, "io"), signal).expect("signal io");
    truth.pump_for(Duration::from_millis(400));
    let off = *truth
        .log
        .iter()
        .find(|t| t.rig_time_us > before && t.motors_enabled == 0)
        .expect("motors switched off");
    (stack, truth, before, off)
}

#[test]
fn a_killed_vsj_io_lets_the_firmware_watchdog_disable_the_motors() {
    let (mut stack, mut truth, killed_after, off) = signal_io_with_motors_on("iokill", Signal::Kill);
    assert_ne!(
        off.watchdog_tripped, 0,
        "the watchdog, not a command, switched them off"
    );
    // The watchdog counts from the last command applied: at most one cycle after the
    // last cycle vsj-io reported (it reports each cycle after writing its command), which
    // is at or after the last truth the test saw before the kill (a loaded host may have
    // let vsj-io run on for a while between the two).
    // (The restarted vsj-io's cycles come after the motors went off: left out.)
    let last_cycle_time = truth
        .cycle_seqs
        .iter()
        .copied()
        .filter(|&seq| seq < off.seq)
        .max()
        .and_then(|seq| truth.log.iter().find(|t| t.seq == seq))
        .map_or(killed_after, |t| t.rig_time_us.max(killed_after));
    let off_after_ms = off.rig_time_us.saturating_sub(last_cycle_time) as f64 * 1e-3;
    assert!(
        off_after_ms <= 50.0 + 2.0 + 1.0,
        "motors off {off_after_ms:.1} ms after vsj-io's last cycle"
    );
    eprintln!(
        "motors off {off_after_ms:.1} ms (rig time) after vsj-io's last cycle before kill -9 ({:.1} ms after the last truth the test saw)",
        (off.rig_time_us - killed_after) as f64 * 1e-3
    );
    // vsj-io is restarted and re-arms the rig with the handshake; the motors come back.
    stack.wait_running(&[("io", 1)], Duration::from_secs(60));
    truth.wait_until("motors re-enabled after the handshake", |t| {
        t.motors_enabled == 3 && t.watchdog_tripped == 0
    });
}

#[test]
fn a_stopped_vsj_io_disables_the_motors_itself_before_it_exits() {
    // SIGTERM, as `vsj up` sends on Ctrl-C: vsj-io holds, sends disable commands, exits.
    let (_stack, _truth, stopped_after, off) = signal_io_with_motors_on("iostop", Signal::Term);
    assert_eq!(
        off.watchdog_tripped, 0,
        "vsj-io's disable command, not the watchdog, switched them off"
    );
    let off_after_ms = (off.rig_time_us - stopped_after) as f64 * 1e-3;
    eprintln!("motors off {off_after_ms:.1} ms (rig time) after SIGTERM to vsj-io, by its disable command");
    assert!(off_after_ms < 50.0, "motors off only after {off_after_ms:.1} ms");
}
