//! Periodic [`Health`] reports, so the launcher and the dashboard see each process.

use std::time::{Duration, Instant};

use vsj_bus::{Bus, Health, HealthState, PortError, Publisher, monotonic_ns};

/// Publishes this process's [`Health`] at most every `period`, and at once on a state change.
#[derive(Debug)]
pub struct HealthReporter {
    publisher: Publisher<Health>,
    health: Health,
    period: Duration,
    last: Option<Instant>,
}

impl HealthReporter {
    /// A reporter for process `name` (e.g. `"vsj-io"`), starting in `state`.
    pub fn new(bus: &Bus, name: &str, state: HealthState) -> Result<HealthReporter, PortError> {
        let mut r = HealthReporter {
            publisher: bus.publisher::<Health>()?,
            health: Health::new(name, state),
            period: Duration::from_millis(100),
            last: None,
        };
        r.publish_now();
        Ok(r)
    }

    /// Set the controller id this process reports (controllers only).
    pub fn set_controller_id(&mut self, id: u64) {
        self.health.controller_id = id;
    }

    /// Set the state; publishes at once if it changed.
    pub fn set_state(&mut self, state: HealthState) {
        if self.health.state != state.code() {
            self.health.state = state.code();
            self.publish_now();
        }
    }

    /// Set the report of the process's main wait, published with the next health.
    pub fn set_wait(&mut self, wait: vsj_bus::WaitReport) {
        self.health.wait = wait;
    }

    /// The state last set.
    pub fn state(&self) -> u8 {
        self.health.state
    }

    /// Count one cycle; publishes when the period has passed.
    pub fn cycle(&mut self) {
        self.health.cycles += 1;
        self.tick();
    }

    /// Publish if the period has passed.
    pub fn tick(&mut self) {
        if self.last.is_none_or(|t| t.elapsed() >= self.period) {
            self.publish_now();
        }
    }

    /// Publish now. A failure is logged, never fatal: health is advisory.
    pub fn publish_now(&mut self) {
        self.health.stamp_ns = monotonic_ns();
        if let Err(e) = self.publisher.publish(self.health) {
            tracing::debug!("health publish failed: {e}");
        }
        self.last = Some(Instant::now());
    }
}
