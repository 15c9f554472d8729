//! The slow-wake knob delays every blocking wait of vsj-bus, in every mode, and never a
//! poll. (Its own test binary: the knob is process-wide.)

use std::time::{Duration, Instant};

use vsj_bus::wait::slow_wake::{set_slow_wake, slow_wake};
use vsj_bus::{Bus, Instance, Pacer, WaitMode, WaitPolicy, monotonic_ns};

#[test]
fn every_blocking_wait_returns_at_least_the_knob_late() {
    let instance = Instance::unique("slowwake");
    let bus = Bus::open(&instance, "slow-wake-test").expect("bus");
    set_slow_wake(Duration::from_micros(2_000));
    assert_eq!(slow_wake(), Duration::from_micros(2_000));
    // A sleep.
    let t0 = Instant::now();
    let _ = bus.sleep(Duration::from_millis(1));
    assert!(
        t0.elapsed() >= Duration::from_millis(3),
        "sleep took {:?}",
        t0.elapsed()
    );
    // A waiter's wait that times out.
    let sensors = bus.subscriber::<vsj_bus::SensorSample>().expect("subscriber");
    let waiter = sensors.waiter().expect("waiter");
    let t0 = Instant::now();
    let _ = waiter.wait(Duration::from_millis(1)).expect("wait");
    assert!(t0.elapsed() >= Duration::from_millis(3), "wait took {:?}", t0.elapsed());
    // A pacer in event mode sleeps (and is delayed); in spin mode, a time within its
    // spin limit is reached by polling alone (not delayed).
    let mut event = Pacer::new(WaitPolicy::new(WaitMode::Event), Duration::from_millis(10));
    let t0 = monotonic_ns();
    assert!(event.sleep_until(t0 + 1_000_000).expect("sleep"));
    assert!(
        monotonic_ns() - t0 >= 3_000_000,
        "event pacer: {} ns",
        monotonic_ns() - t0
    );
    let mut spin = Pacer::new(WaitPolicy::new(WaitMode::Spin), Duration::from_millis(10));
    assert!(spin.sleep_until(monotonic_ns() + 500_000).expect("sleep"));
    assert_eq!(spin.stats().timed_sleeps, 0, "the spin pacer slept: {:?}", spin.stats());
    set_slow_wake(Duration::ZERO);
    drop(waiter);
    drop(sensors);
    drop(bus);
    let _ = vsj_bus::remove_instance_files(&instance);
}
