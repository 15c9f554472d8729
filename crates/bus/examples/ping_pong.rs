//! Round-trip latency of the event-driven path: a "rig" thread publishes a
//! `SensorSample` and notifies, a "controller" thread wakes in a `Waiter`, answers with
//! a `TorqueCommand` carrying the same seq, and the rig wakes on that.
//!
//! ```text
//! cargo run --release -p vsj-bus --example ping_pong -- [rounds]
//! ```
//!
//! Prints percentiles of the round trip for `Waiter::wait` (attach per call) on the
//! rig side and `Waiter::run` (attach once) on the controller side. Uses its own
//! instance and removes it at the end.

use core::ops::ControlFlow;
use std::time::{Duration, Instant};

use vsj_bus::*;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let rounds: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(20_000);
    let instance = Instance::unique("ping-pong");

    let controller = {
        let instance = instance.clone();
        std::thread::spawn(move || -> Result<(), String> {
            let bus = Bus::open(&instance, "pong").map_err(|e| e.to_string())?;
            let sensors = bus.subscriber::<SensorSample>().map_err(|e| e.to_string())?;
            let torque = bus.publisher::<TorqueCommand>().map_err(|e| e.to_string())?;
            let waiter = sensors.waiter().map_err(|e| e.to_string())?;
            let mut result = Ok(());
            waiter
                .run(Duration::from_secs(2), |outcome| match outcome {
                    WaitOutcome::Notified => {
                        while let Ok(Some(s)) = sensors.receive() {
                            if s.seq == u64::MAX {
                                return ControlFlow::Break(());
                            }
                            let cmd = TorqueCommand {
                                seq: s.seq,
                                controller_id: 1,
                                sent_ns: monotonic_ns(),
                                ..Default::default()
                            };
                            if let Err(e) = torque.publish_and_notify(cmd) {
                                result = Err(e.to_string());
                                return ControlFlow::Break(());
                            }
                        }
                        ControlFlow::Continue(())
                    }
                    WaitOutcome::Timeout => ControlFlow::Continue(()),
                    WaitOutcome::Interrupted => ControlFlow::Break(()),
                })
                .map_err(|e| e.to_string())?;
            result
        })
    };

    let bus = Bus::open(&instance, "ping")?;
    let commands = bus.subscriber::<TorqueCommand>()?;
    let sensors = bus.publisher::<SensorSample>()?;
    let waiter = commands.waiter()?;
    // Wait until the controller is subscribed.
    while sensors.publish(SensorSample::default())? == 0 {
        std::thread::sleep(Duration::from_millis(10));
    }
    std::thread::sleep(Duration::from_millis(50));
    while commands.receive()?.is_some() {}

    let mut rtt = Vec::with_capacity(rounds);
    for seq in 1..=rounds as u64 {
        let t0 = Instant::now();
        sensors.publish_and_notify(SensorSample {
            seq,
            ..Default::default()
        })?;
        'answer: loop {
            match waiter.wait(Duration::from_secs(2))? {
                WaitOutcome::Interrupted => return Ok(()),
                WaitOutcome::Timeout => return Err(format!("no answer to {seq}").into()),
                WaitOutcome::Notified => {
                    while let Some(c) = commands.receive()? {
                        if c.seq == seq {
                            break 'answer;
                        }
                    }
                }
            }
        }
        rtt.push(t0.elapsed());
    }
    sensors.publish_and_notify(SensorSample {
        seq: u64::MAX,
        ..Default::default()
    })?;
    controller.join().map_err(|_| "controller panicked")??;

    rtt.sort_unstable();
    let pct = |p: f64| rtt[((rtt.len() - 1) as f64 * p) as usize];
    println!(
        "{} round trips: p50 {:?}  p99 {:?}  p99.9 {:?}  max {:?}",
        rtt.len(),
        pct(0.5),
        pct(0.99),
        pct(0.999),
        rtt[rtt.len() - 1]
    );
    drop((waiter, sensors, commands, bus));
    remove_instance_files(&instance)?;
    Ok(())
}
