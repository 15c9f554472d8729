//! The simulator keeps the rig clock: sample `k` is taken at exactly `k * period` of rig
//! time and every slot is sent, even on a loaded machine (two CPU hogs). A late
//! simulator catches up by sending frames back to back; it never stretches the period.
//!
//! Alone in its test binary: the hogs load the whole machine for the test's duration.

mod common;

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::{Stack, config};
use vsj_bus::{Bus, SensorSample};
use vsj_launch::{Signal, send_signal};

/// CPU hogs (`yes > /dev/null`), killed by pid when dropped.
struct Hogs(Vec<Child>);

impl Hogs {
    fn start(n: usize) -> Hogs {
        Hogs(
            (0..n)
                .map(|_| {
                    Command::new("yes")
                        .stdout(Stdio::null())
                        .stderr(Stdio::null())
                        .spawn()
                        .expect("start a CPU hog (yes)")
                })
                .collect(),
        )
    }
}

impl Drop for Hogs {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = send_signal(c.id(), Signal::Kill);
            let _ = c.wait();
        }
    }
}

#[test]
fn the_rig_clock_is_kept_exactly_and_no_frame_is_lost_under_load() {
    let mut stack = Stack::start("rigclock", &config("launch.toml"));
    stack.wait_running(&[("rig-sim", 0), ("io", 0)], Duration::from_secs(60));
    let bus = Bus::open(&stack.instance, "test-rig-clock").expect("bus");
    let sensors = bus.subscriber::<SensorSample>().expect("sensors");
    let _ = bus.sleep(Duration::from_millis(200));
    sensors.drain(|_| {}).expect("drain");
    let hogs = Hogs::start(2);
    let mut got = Vec::new();
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(10) {
        sensors.drain(|s| got.push(s)).expect("drain");
        let _ = bus.sleep(Duration::from_millis(20));
    }
    drop(hogs);
    sensors.drain(|s| got.push(s)).expect("drain");
    assert!(got.len() > 9_000, "{} samples in 10 s", got.len());
    // The default rig runs at 1 kHz: frame k at k ms of rig time, from power-up.
    let off_clock: Vec<(u64, u64)> = got
        .iter()
        .filter(|s| s.rig_time_us != s.seq * 1_000)
        .map(|s| (s.seq, s.rig_time_us))
        .take(10)
        .collect();
    assert!(
        off_clock.is_empty(),
        "frames off the rig clock (seq, rig time us): {off_clock:?}"
    );
    let gaps: Vec<(u64, u64)> = got
        .windows(2)
        .filter(|w| w[1].seq != w[0].seq + 1)
        .map(|w| (w[0].seq, w[1].seq))
        .collect();
    assert!(gaps.is_empty(), "sequence gaps under load: {gaps:?}");
    // What the load did to the host side (reported, not judged: it is the machine's).
    let host_gaps: Vec<u64> = got
        .windows(2)
        .map(|w| w[1].host_rx_ns.saturating_sub(w[0].host_rx_ns))
        .collect();
    let longest = host_gaps.iter().copied().max().unwrap_or(0);
    let back_to_back = host_gaps.iter().filter(|&&g| g < 200_000).count();
    eprintln!(
        "{} frames in 10 s under two CPU hogs: every one at seq * 1000 us of rig time, no sequence gap; on the host, the longest gap between two arrivals {:.2} ms, {back_to_back} arrived within 0.2 ms of the one before (catch-up)",
        got.len(),
        longest as f64 * 1e-6
    );
}
