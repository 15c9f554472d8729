//! The simulator's lockstep (`vsj-rig-sim --lockstep`): a host that stalls slows the
//! simulated rig down instead of leaving its motors unanswered. Every process of the
//! stack is frozen together (SIGSTOP, as a CPU stolen from a VM freezes them), five
//! times for 200 ms, four times the rig's 50 ms watchdog:
//! - in lockstep the rig's watchdog never trips, rig time stands still while the host
//!   does, and the joint stays where it was held;
//! - free-running, the same freezes trip it: the simulator is a rig, and that is what a
//!   rig does (which the watchdog tests of io_faults.rs rely on).

mod common;

use std::path::Path;
use std::time::{Duration, Instant};

use common::{Stack, config, lockstep_launch};
use vsj_bus::{Bus, SimTruth};
use vsj_launch::{Signal, send_signal};

const FREEZES: usize = 5;
const FREEZE: Duration = Duration::from_millis(200);

/// What the freezes did, seen in the simulator's truth.
struct Freezes {
    /// Rising edges of `watchdog_tripped`.
    trips: usize,
    /// Rig time over the run, s.
    rig_s: f64,
    /// Host time over the run, s.
    host_s: f64,
    /// Largest |theta_j - theta_j at the start| over the run, rad.
    max_motion_rad: f64,
}

fn freeze_the_stack(tag: &str, launch: &Path) -> (Stack, Freezes) {
    let mut stack = Stack::start(tag, launch);
    let status = stack.wait_running(
        &[("rig-sim", 0), ("io", 0), ("estimator", 0), ("inverter", 0), ("pid", 0)],
        Duration::from_secs(60),
    );
    let pids: Vec<u32> = status["processes"]
        .as_array()
        .expect("processes")
        .iter()
        .filter_map(|p| p["pid"].as_u64().and_then(|p| u32::try_from(p).ok()))
        .filter(|&p| p != 0)
        .collect();
    assert_eq!(pids.len(), 5, "{status}");
    let bus = Bus::open(&stack.instance, "test-lockstep").expect("bus");
    let truth = bus.subscriber::<SimTruth>().expect("sim-truth");
    // Armed and holding: the first second after start-up settles the strings.
    let _ = bus.sleep(Duration::from_secs(2));
    let mut first: Option<SimTruth> = None;
    let mut last: Option<SimTruth> = None;
    let mut tripped = false;
    let mut trips = 0;
    let mut max_motion_rad: f64 = 0.0;
    let mut take = |s: SimTruth| {
        let start = *first.get_or_insert(s);
        if s.watchdog_tripped != 0 && !tripped {
            trips += 1;
        }
        tripped = s.watchdog_tripped != 0;
        max_motion_rad = max_motion_rad.max((s.theta_j - start.theta_j).abs());
        last = Some(s);
    };
    truth.drain(|_| {}).expect("drain");
    let _ = bus.sleep(Duration::from_millis(50));
    truth.drain(&mut take).expect("drain");
    let t0 = Instant::now();
    for _ in 0..FREEZES {
        for &p in &pids {
            send_signal(p, Signal::Stop).expect("SIGSTOP");
        }
        std::thread::sleep(FREEZE);
        for &p in &pids {
            send_signal(p, Signal::Cont).expect("SIGCONT");
        }
        // A second of running between freezes; the queue (sim-truth keeps 1000+) is
        // drained often enough not to lose a sample.
        for _ in 0..10 {
            let _ = bus.sleep(Duration::from_millis(100));
            truth.drain(&mut take).expect("drain");
        }
    }
    let host_s = t0.elapsed().as_secs_f64();
    truth.drain(&mut take).expect("drain");
    let (start, end) = (first.expect("truth samples"), last.expect("truth samples"));
    let rig_s = end.rig_time_us.saturating_sub(start.rig_time_us) as f64 * 1e-6;
    eprintln!(
        "{tag}: {FREEZES} freezes of {} ms: {trips} watchdog trips; rig time {rig_s:.3} s over {host_s:.3} s of host time; joint moved up to {:.4} deg",
        FREEZE.as_millis(),
        max_motion_rad.to_degrees()
    );
    (
        stack,
        Freezes {
            trips,
            rig_s,
            host_s,
            max_motion_rad,
        },
    )
}

#[test]
fn in_lockstep_a_frozen_host_freezes_the_rig_and_free_running_it_trips_the_watchdog() {
    let (stack, locked) = freeze_the_stack("lockstep", &lockstep_launch());
    drop(stack);
    assert_eq!(locked.trips, 0, "lockstep: the rig's watchdog tripped");
    let frozen_s = FREEZES as f64 * FREEZE.as_secs_f64();
    assert!(
        locked.rig_s < locked.host_s - 0.8 * frozen_s,
        "lockstep: rig time {:.3} s did not stand still for the host's {frozen_s:.1} s frozen (host time {:.3} s)",
        locked.rig_s,
        locked.host_s
    );
    assert!(
        locked.max_motion_rad.to_degrees() < 0.5,
        "lockstep: the held joint moved {:.3} deg",
        locked.max_motion_rad.to_degrees()
    );

    let (stack, free) = freeze_the_stack("freerun", &config("launch.toml"));
    drop(stack);
    assert!(
        free.trips >= 1,
        "free-running: {FREEZES} freezes of {} ms, four watchdog periods each, tripped no watchdog",
        FREEZE.as_millis()
    );
}
