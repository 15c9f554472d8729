//! End to end, issue 5: swapping a controller without restarting I/O, and surviving the
//! death of any process, under `vsj up` with real processes on the simulator. The joint
//! is watched through the simulator's ground truth at every cycle and vsj-io's cycle
//! timing.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use serde_json::Value;
use vsj_bus::{Bus, CycleTiming, NodeLiveness, SimTruth};
use vsj_launch::{Signal, send_signal};

mod common;
use common::timing::*;
use common::*;

/// The bus streams a test needs, recorded as they come.
struct Recorder {
    bus: Bus,
    truth: vsj_bus::Subscriber<SimTruth>,
    timing: vsj_bus::Subscriber<CycleTiming>,
    truths: Vec<SimTruth>,
    timings: Vec<CycleTiming>,
}

impl Recorder {
    fn new(stack: &Stack) -> Recorder {
        let bus = Bus::open(&stack.instance, "test-recorder").expect("bus");
        let truth = bus.subscriber::<SimTruth>().expect("truth");
        let timing = bus.subscriber::<CycleTiming>().expect("timing");
        Recorder {
            bus,
            truth,
            timing,
            truths: Vec::new(),
            timings: Vec::new(),
        }
    }

    fn pump(&mut self) {
        self.truth.drain(|t| self.truths.push(t)).expect("truth");
        self.timing.drain(|t| self.timings.push(t)).expect("timing");
    }

    fn pump_for(&mut self, d: Duration) {
        let t0 = Instant::now();
        while t0.elapsed() < d {
            self.pump();
            let _ = self.bus.sleep(Duration::from_millis(10));
        }
        self.pump();
    }

    fn clear(&mut self) {
        self.pump();
        self.truths.clear();
        self.timings.clear();
    }
}

fn setpoint(stack: &Stack, deg: f64, k: f64) {
    let out = vsj(
        &[
            "setpoint",
            "--theta-j",
            &format!("{deg}deg"),
            "--stiffness",
            &k.to_string(),
            "--instance",
            stack.instance.as_str(),
        ],
        Duration::from_secs(20),
    );
    assert!(
        out.status.success(),
        "setpoint: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn swap(stack: &Stack, extra: &[&str]) -> Value {
    let mut args = vec!["swap", "pid", "--json", "--instance", stack.instance.as_str()];
    args.extend_from_slice(extra);
    let out = vsj(&args, Duration::from_secs(60));
    assert!(
        out.status.success(),
        "vsj swap {extra:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("swap json")
}

fn pid_of(status: &Value, name: &str) -> u32 {
    Stack::process(status, name)
        .and_then(|p| p["pid"].as_u64())
        .and_then(|p| u32::try_from(p).ok())
        .unwrap_or_else(|| panic!("no pid for {name}"))
}

/// A held joint: the stack up, at `deg` and `k`, settled.
fn held_stack(tag: &str, deg: f64, k: f64) -> (Stack, Recorder) {
    // In lockstep: these tests judge the joint through kills and swaps, which a host
    // stall of a free-running rig moves by itself (CI: 20.9 deg when the rig's watchdog
    // tripped); the held cycles are judged against the same run's background.
    let mut stack = Stack::start(tag, &lockstep_launch());
    stack.wait_running(
        &[("rig-sim", 0), ("io", 0), ("estimator", 0), ("inverter", 0), ("pid", 0)],
        Duration::from_secs(60),
    );
    let mut rec = Recorder::new(&stack);
    wait_for(Duration::from_secs(30), "motors enabled", || {
        rec.pump_for(Duration::from_millis(100));
        rec.truths.last().filter(|t| t.motors_enabled == 3).map(|_| ())
    });
    setpoint(&stack, deg, k);
    // Settled: within 0.5 deg for a whole half second. It takes about 2 s; a host that
    // steals the CPUs in bursts (CI: the joint at -10.7 deg 3 s after a setpoint of 20)
    // can knock the loop off for a while, and the swaps are judged from a settled joint.
    let t0 = Instant::now();
    loop {
        rec.clear();
        rec.pump_for(Duration::from_millis(500));
        let settled = !rec.truths.is_empty() && rec.truths.iter().all(|t| (t.theta_j.to_degrees() - deg).abs() < 0.5);
        if settled {
            break;
        }
        let t = rec.truths.last().copied().expect("truth");
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "not settled 30 s after the setpoint: at {:.2} deg",
            t.theta_j.to_degrees()
        );
    }
    (stack, rec)
}

/// Cycles vsj-io held (the active controller's command missed the deadline).
#[test]
fn the_background_allowance_at_hand_overs_is_small() {
    // A quiet machine: none in 3000 cycles; 20 hand-overs = 100 cycles around them.
    assert_eq!(allowed_at_switches(0, 3000, 20), 1);
    assert_eq!(allowed_at_switches(0, 3000, 1), 0);
    // Noisy: 3 in 3000.
    assert_eq!(allowed_at_switches(3, 3000, 20), 2);
    // Far below one per hand-over even on a bad machine (1 %).
    assert!(allowed_at_switches(30, 3000, 20) < 10);
}

#[test]
fn a_host_stall_is_one_hold_event() {
    let e = hold_events(&[10, 11, 12, 13, 14, 15, 16, 17, 18, 40, 43, 100]);
    assert_eq!(e, vec![(10..=18).collect::<Vec<u64>>(), vec![40, 43], vec![100]]);
    assert_eq!(event_span(&e[0]), 9);
    assert_eq!(longest_explained_run(&e), 20);
    assert_eq!(events_at_switches(&e, &[20, 60]).len(), 1);
    assert!(hold_events(&[]).is_empty());
    // None in 3000 cycles: a Poisson mean of 2.6 over 2600 cycles, at most 8 in 99.5 %.
    assert_eq!(allowed_events(0, 3000, 2600), 8);
    assert_eq!(poisson_quantile_995(0.0), 0);
}

/// The longest run of held cycles (in cycles) that a host stall explains without the
/// loop having lost its controller: 20 ms, or the longest the same run's background shows
/// if that is longer. A controller lost for good holds until it is back (hundreds of ms).
fn longest_explained_run(background: &[Vec<u64>]) -> u64 {
    background.iter().map(|e| event_span(e)).max().unwrap_or(0).max(20)
}

/// Cycles from an event's first held cycle to its last, inclusive.
fn event_span(event: &[u64]) -> u64 {
    match (event.first(), event.last()) {
        (Some(a), Some(b)) => b - a + 1,
        _ => 0,
    }
}

/// Hold events with a held cycle within two cycles of a hand-over (`switches`: the first
/// cycle of each new controller). Make-before-break adds none; a swap that broke the
/// hand-over would hold at (nearly) every one.
fn events_at_switches(events: &[Vec<u64>], switches: &[u64]) -> Vec<Vec<u64>> {
    events
        .iter()
        .filter(|e| e.iter().any(|&h| switches.iter().any(|&sw| h + 2 >= sw && h <= sw + 2)))
        .cloned()
        .collect()
}

/// Hand-overs at which this machine's background explains a hold event, from a
/// swap-free run (`background` events in `background_cycles`): the smallest count that a
/// Poisson process at the background's 95 % upper rate exceeds with a probability below
/// 0.5 %, over the `switches * 5` cycles around the hand-overs. On a quiet machine that
/// is 0 or 1, far below the one per hand-over a broken hand-over shows.
fn allowed_at_switches(background: usize, background_cycles: usize, switches: usize) -> usize {
    allowed_events(background, background_cycles, switches * 5)
}

/// Largest change of an applied motor torque from one cycle to the next, N m, over the
/// cycles whose torques came from a controller (a held cycle's are the hold law's).
fn max_torque_step(truths: &[SimTruth], held: &[u64]) -> f64 {
    let near_hold = |seq: u64| held.iter().any(|&h| seq + 1 >= h && seq <= h + 1);
    truths
        .windows(2)
        .filter(|w| w[1].seq == w[0].seq + 1 && !near_hold(w[0].seq) && !near_hold(w[1].seq))
        .map(|w| {
            (w[1].torque_a - w[0].torque_a)
                .abs()
                .max((w[1].torque_b - w[0].torque_b).abs())
        })
        .fold(0.0, f64::max)
}

#[test]
fn twenty_swaps_in_a_row_miss_no_cycle_and_do_not_move_the_joint() {
    let (mut stack, mut rec) = held_stack("swap20", 20.0, 9.0);
    rec.clear();
    rec.pump_for(Duration::from_millis(500));
    let base = rec.truths.iter().map(|t| t.theta_j).sum::<f64>() / rec.truths.len() as f64;
    let quiet_step = max_torque_step(&rec.truths, &[]);
    rec.clear();
    let mut ids = Vec::new();
    let mut switches = Vec::new();
    // Each swap's while, then as long again without one: a shared host takes the CPUs
    // away in bursts (seconds of heavy steal, then quiet), so the swaps are judged
    // against windows of the same run interleaved with them, which the bursts hit alike.
    let mut swap_windows = Vec::new();
    let mut quiet_windows = Vec::new();
    let last_seq = |rec: &Recorder| rec.timings.last().map_or(0, |t| t.seq + 1);
    for k in 0..20 {
        rec.pump();
        let (from, t0) = (last_seq(&rec), Instant::now());
        let v = swap(&stack, &[]);
        ids.push(v["new_controller_id"].as_u64().expect("id"));
        switches.push(v["switched_at_seq"].as_u64().expect("seq"));
        assert!(v["switched_at_seq"].as_u64().expect("seq") > 0, "swap {k}: {v}");
        rec.pump_for(Duration::from_millis(100));
        let mid = last_seq(&rec);
        swap_windows.push(from..mid);
        rec.pump_for(t0.elapsed());
        quiet_windows.push(mid..last_seq(&rec));
    }
    rec.pump_for(Duration::from_millis(100));
    ids.sort_unstable();
    ids.dedup();
    assert_eq!(ids.len(), 20, "every swap brought a new controller");
    let within = |windows: &[std::ops::Range<u64>], seq: u64| windows.iter().any(|w| w.contains(&seq));
    let events = hold_events(&held_cycles(&rec.timings));
    let (miss_events, background): (Vec<Vec<u64>>, Vec<Vec<u64>>) =
        events.into_iter().partition(|e| !within(&quiet_windows, e[0]));
    let misses: Vec<u64> = miss_events.iter().flatten().copied().collect();
    let swap_cycles = rec.timings.iter().filter(|t| !within(&quiet_windows, t.seq)).count();
    let quiet_cycles = rec.timings.len() - swap_cycles;
    // The joint's largest deviation in the swap windows, and in the windows without swaps
    // (what the host alone does to the loop in the same run).
    let deviation = |in_quiet: bool| {
        rec.truths
            .iter()
            .filter(|t| within(&quiet_windows, t.seq) == in_quiet)
            .map(|t| (t.theta_j - base).abs())
            .fold(0.0, f64::max)
            .to_degrees()
    };
    let (worst, quiet_worst) = (deviation(false), deviation(true));
    let all_held = held_cycles(&rec.timings);
    let step = max_torque_step(&rec.truths, &all_held);
    // The steps at the hand-overs themselves: the cycle before the switch to the cycle
    // after it. (Elsewhere, encoder quantisation alone moves the torque by up to ~0.04 N m
    // from one cycle to the next while holding.)
    let at_switches: Vec<SimTruth> = rec
        .truths
        .iter()
        .filter(|t| switches.iter().any(|&sw| t.seq + 1 >= sw && t.seq <= sw + 1))
        .copied()
        .collect();
    let switch_step = max_torque_step(&at_switches, &all_held);
    let gaps = rec.truths.windows(2).filter(|w| w[1].seq != w[0].seq + 1).count();
    let at_handovers = events_at_switches(&miss_events, &switches);
    let between = miss_events.len() - at_handovers.len();
    let between_cycles = swap_cycles.saturating_sub(switches.len() * 5);
    eprintln!(
        "20 swaps over {swap_cycles} cycles: {} missed/held cycles in {} events, {} events within two cycles of a hand-over; interleaved without swaps: {} events in {quiet_cycles} cycles; worst joint deviation {worst:.4} deg (between the swaps: {quiet_worst:.4}), largest torque step at a switch {switch_step:.4} N m (anywhere: {step:.4}; holding without swaps: {quiet_step:.4}), {gaps} gaps in the record",
        misses.len(),
        miss_events.len(),
        at_handovers.len(),
        background.len(),
    );
    // A broken hand-over holds at (nearly) every one of the 20; the noise of the swap
    // windows between the hand-overs, or of the windows without swaps if higher,
    // explains a few.
    let allowed_at = allowed_at_switches(between, between_cycles, switches.len()).max(allowed_at_switches(
        background.len(),
        quiet_cycles,
        switches.len(),
    ));
    assert!(
        at_handovers.len() <= allowed_at,
        "held at a hand-over: {at_handovers:?} (the same run's noise explains {allowed_at})"
    );
    let allowed = allowed_events(background.len(), quiet_cycles, swap_cycles);
    assert!(
        miss_events.len() <= allowed,
        "missed cycles during the swaps: {miss_events:?} (without swaps: {} events in {quiet_cycles} cycles, \
         allowed {allowed})",
        background.len()
    );
    let longest = longest_explained_run(&background);
    assert!(
        miss_events.iter().all(|e| event_span(e) <= longest),
        "a hold longer than {longest} cycles during the swaps: {miss_events:?}"
    );
    // Still: within 0.1 deg, or, on a host whose stalls knock the loop about in the same
    // run, no more than it moved between the swaps (CI once saw 23 deg during the
    // swaps with as many hold events without them: 71 against 74).
    assert!(
        worst < 0.1 || worst <= 1.5 * quiet_worst + 0.1,
        "the joint moved {worst} deg during the swaps ({quiet_worst} deg between them)"
    );
    assert!(
        switch_step < 0.05,
        "torque step {switch_step} N m at a switch (limit: 5 % of 1 N m)"
    );
    let status = stack.status().expect("status");
    let p = Stack::process(&status, "pid").expect("pid");
    assert_eq!(p["state"], "running");
    assert_eq!(p["health"], "active");
    assert_eq!(p["restarts"], 0, "swaps are not restarts");
}

#[test]
fn a_users_controller_swaps_in_and_out() {
    let example = PathBuf::from(VSJ)
        .parent()
        .expect("bin dir")
        .join("examples")
        .join("my-controller");
    assert!(
        example.is_file(),
        "the example is built with the tests: {}",
        example.display()
    );
    let (mut stack, mut rec) = held_stack("swapuser", -20.0, 8.0);
    rec.clear();
    let v = swap(&stack, &["--", example.to_str().expect("utf8")]);
    let pid = u32::try_from(v["new_pid"].as_u64().expect("pid")).expect("pid");
    let switch = v["switched_at_seq"].as_u64().expect("seq");
    let cmdline = std::fs::read(format!("/proc/{pid}/cmdline")).expect("cmdline");
    assert!(
        String::from_utf8_lossy(&cmdline).contains("my-controller"),
        "process runs the example"
    );
    rec.pump_for(Duration::from_secs(2));
    let status = stack.status().expect("status");
    assert_eq!(pid_of(&status, "pid"), pid);
    assert_eq!(Stack::process(&status, "pid").expect("pid")["health"], "active");
    let t = rec.truths.last().copied().expect("truth");
    assert!(
        (t.theta_j.to_degrees() + 20.0).abs() < 0.5,
        "the example holds the joint: {:.2} deg",
        t.theta_j.to_degrees()
    );
    let held = held_cycles(&rec.timings);
    assert!(max_torque_step(&rec.truths, &held) < 0.05);
    let cycles = rec.timings.len();
    rec.clear();
    rec.pump_for(Duration::from_secs(2));
    let background = hold_events(&held_cycles(&rec.timings));
    let events = hold_events(&held);
    let at_handover = events_at_switches(&events, &[switch]);
    let allowed_at = allowed_at_switches(background.len(), rec.timings.len(), 1);
    assert!(
        at_handover.len() <= allowed_at,
        "held at the hand-over: {at_handover:?} (the background explains {allowed_at})"
    );
    assert!(
        events.len() <= allowed_events(background.len(), rec.timings.len(), cycles),
        "held cycles with the example: {events:?} (background {background:?})"
    );
    let longest = longest_explained_run(&background);
    assert!(
        events.iter().all(|e| event_span(e) <= longest),
        "a hold longer than {longest} cycles with the example: {events:?}"
    );
    // And back to the stock PID with its gains file.
    swap(&stack, &["--gains", config("pid.toml").to_str().expect("utf8")]);
    let status = stack.status().expect("status");
    assert_ne!(pid_of(&status, "pid"), pid);
    assert!(
        !vsj_launch::is_alive(pid)
            || std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|s| s.contains(") Z"))
    );
}

#[test]
fn a_bad_swap_leaves_the_old_controller_active() {
    let mut stack = Stack::start("swapbad", &config("launch.toml"));
    let s = stack.wait_running(&[("pid", 0)], Duration::from_secs(60));
    let before = pid_of(&s, "pid");
    let out = vsj(
        &["swap", "pid", "--instance", stack.instance.as_str(), "--", "/bin/false"],
        Duration::from_secs(60),
    );
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("old controller stays active"));
    let out = vsj(
        &["swap", "io", "--instance", stack.instance.as_str()],
        Duration::from_secs(60),
    );
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a controller"));
    let s = stack.status().expect("status");
    assert_eq!(pid_of(&s, "pid"), before);
    assert_eq!(Stack::process(&s, "pid").expect("pid")["health"], "active");
}

#[test]
fn a_killed_controller_is_held_within_two_cycles_and_comes_back() {
    let (mut stack, mut rec) = held_stack("swapkill", 30.0, 10.0);
    let s = stack.status().expect("status");
    rec.clear();
    rec.pump_for(Duration::from_millis(1000));
    // The machine's background, before the kill.
    let background = hold_events(&held_cycles(&rec.timings));
    let background_cycles = rec.timings.len();
    rec.clear();
    rec.pump_for(Duration::from_millis(300));
    send_signal(pid_of(&s, "pid"), Signal::Kill).expect("kill -9 pid");
    let t_kill = rec.truths.last().map(|t| t.seq).unwrap_or(0);
    stack.wait_running(&[("pid", 1)], Duration::from_secs(30));
    rec.pump_for(Duration::from_secs(2));
    // The first held cycle, counted from the last cycle the controller answered.
    let first_hold = rec.timings.iter().find(|c| c.hold != 0).expect("the hold engaged").seq;
    let last_answered = rec
        .timings
        .iter()
        .filter(|c| c.hold == 0 && c.seq < first_hold)
        .map(|c| c.seq)
        .max()
        .unwrap_or(t_kill);
    let engage = first_hold - last_answered;
    let worst = rec
        .truths
        .iter()
        .map(|t| (t.theta_j.to_degrees() - 30.0).abs())
        .fold(0.0, f64::max);
    let held = rec.timings.iter().filter(|c| c.hold != 0).count();
    eprintln!(
        "kill -9 vsj-pid: hold engaged {engage} cycle(s) after its last command, {held} held cycles, worst joint deviation {worst:.3} deg"
    );
    // Within two cycles, plus the longest stall the same run's background shows (a host
    // stall at the kill delays the hold as it delays every cycle; CI once saw 3).
    let stall = background.iter().map(|e| event_span(e)).max().unwrap_or(0);
    assert!(
        engage <= 2 + stall,
        "hold engaged {engage} cycles late (the background's longest stall: {stall} cycles)"
    );
    assert!(worst < 1.0, "the joint moved {worst} deg");
    // Back to normal: the restarted controller is active, and the last 500 cycles hold
    // no more often, and no longer, than the machine's background explains.
    let mut tail: Vec<CycleTiming> = rec.timings.iter().rev().take(500).copied().collect();
    tail.reverse();
    let tail_events = hold_events(&held_cycles(&tail));
    let allowed = allowed_events(background.len(), background_cycles, tail.len());
    let longest = longest_explained_run(&background);
    assert!(
        tail_events.len() <= allowed && tail_events.iter().all(|e| event_span(e) <= longest),
        "the loop returned to normal: held {tail_events:?} in the last {} cycles (background {background:?} in {background_cycles}; allowed {allowed} events of at most {longest} cycles)",
        tail.len()
    );
    let s = stack.status().expect("status");
    assert_eq!(Stack::process(&s, "pid").expect("pid")["health"], "active");
}

#[test]
fn killed_inverter_and_estimator_are_restarted_while_the_loop_runs_on() {
    let (mut stack, mut rec) = held_stack("swapaux", -30.0, 9.0);
    let (mut events, mut cycles_total) = (Vec::new(), 0);
    for (name, restarts) in [("inverter", 1), ("estimator", 1)] {
        let s = stack.status().expect("status");
        rec.clear();
        send_signal(pid_of(&s, name), Signal::Kill).expect("kill -9");
        stack.wait_running(&[(name, restarts)], Duration::from_secs(30));
        rec.pump_for(Duration::from_secs(1));
        assert!(rec.timings.len() > 500, "the loop kept running");
        let held = held_cycles(&rec.timings);
        let worst = rec
            .truths
            .iter()
            .map(|t| (t.theta_j.to_degrees() + 30.0).abs())
            .fold(0.0, f64::max);
        eprintln!(
            "kill -9 {name}: {} held cycles in {}, worst joint deviation {worst:.3} deg",
            held.len(),
            rec.timings.len()
        );
        assert!(worst < 0.2, "{name} down: the joint moved {worst} deg");
        events.extend(hold_events(&held));
        cycles_total += rec.timings.len();
    }
    // The controller kept answering: no more hold events than this machine's background
    // explains, none as long as a lost controller's (vsj-io's hold until it is back).
    rec.clear();
    rec.pump_for(Duration::from_secs(3));
    let background = hold_events(&held_cycles(&rec.timings));
    let allowed = allowed_events(background.len(), rec.timings.len(), cycles_total);
    let longest = longest_explained_run(&background);
    assert!(
        events.len() <= allowed && events.iter().all(|e| event_span(e) <= longest),
        "held while restarting: {events:?} (background {background:?}; allowed {allowed} events of at most {longest} cycles)"
    );
    // The restarted inverter resumed the held setpoint; a new one works.
    setpoint(&stack, 0.0, 7.0);
    rec.pump_for(Duration::from_secs(3));
    let t = rec.truths.last().copied().expect("truth");
    assert!(t.theta_j.to_degrees().abs() < 0.5);
}

#[test]
fn after_a_kill_9_of_the_whole_stack_vsj_up_just_works() {
    let mut stack = Stack::start("swapcrash", &config("launch.toml"));
    let s = stack.wait_running(
        &[("rig-sim", 0), ("io", 0), ("estimator", 0), ("inverter", 0), ("pid", 0)],
        Duration::from_secs(60),
    );
    let instance = stack.instance.clone();
    // kill -9 everything: the launcher first (its children get no order), then each child.
    let _ = send_signal(stack.up.id(), Signal::Kill);
    for p in s["processes"].as_array().expect("processes") {
        if let Some(pid) = p["pid"].as_u64().and_then(|p| u32::try_from(p).ok()) {
            let _ = send_signal(pid, Signal::Kill);
        }
    }
    let _ = stack.up.wait();
    std::thread::sleep(Duration::from_millis(500));
    // A fresh `vsj up` on the same instance cleans what the killed one left.
    let mut again = Stack::start_instance(instance.clone(), &config("launch.toml"));
    again.wait_running(
        &[("rig-sim", 0), ("io", 0), ("estimator", 0), ("inverter", 0), ("pid", 0)],
        Duration::from_secs(60),
    );
    let nodes = vsj_bus::list_nodes(&instance).expect("list nodes");
    let dead: Vec<_> = nodes.iter().filter(|n| n.state != NodeLiveness::Alive).collect();
    assert!(dead.is_empty(), "dead nodes after restart: {dead:?}");
    let s = again.status().expect("status");
    assert_eq!(s["io"]["port"], "connected");
    // The killed stack's pids are gone (and may be reused by the new one): forget them.
    stack.children.clear();
    stack.keep_files = true;
    drop(stack);
}
