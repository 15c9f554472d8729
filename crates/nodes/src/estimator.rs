//! vsj-estimator: the joint stiffness from the sensors, three ways, each filtered and
//! flagged valid or not (see `vsj_control::estimator`).

use std::time::Duration;
use vsj_bus::HealthState;

use vsj_bus::{Bus, Instance, SensorSample, StiffnessEstimate, WaitOutcome, monotonic_ns};
use vsj_control::{LowPass, OnlineConfig, OnlineStiffness, force_model_stiffness, position_model_stiffness};
use vsj_model::{JointModel, RigParams};

use crate::health::HealthReporter;

/// Cut-off of the filters on the model-based estimates, Hz.
pub const FILTER_HZ: f64 = 5.0;

/// The three estimators, stepped once per sample. Pure: no bus.
#[derive(Debug, Clone)]
pub struct Estimators {
    joint: JointModel,
    force: LowPass,
    position: LowPass,
    online: OnlineStiffness,
    fresh: [bool; 2],
    /// Seq of the previous sample (a gap empties the online fit's window).
    last_seq: Option<u64>,
}

impl Estimators {
    /// Estimators for a rig sampled every `dt` seconds.
    pub fn new(rig: &RigParams, dt: f64) -> Estimators {
        Estimators {
            joint: rig.joint(),
            force: LowPass::new(FILTER_HZ, dt),
            position: LowPass::new(FILTER_HZ, dt),
            online: OnlineStiffness::new(OnlineConfig::for_period(dt)),
            fresh: [false; 2],
            last_seq: None,
        }
    }

    /// One sample in, one estimate out.
    pub fn step(&mut self, s: &SensorSample) -> StiffnessEstimate {
        let mut e = StiffnessEstimate {
            seq: s.seq,
            stamp_ns: monotonic_ns(),
            theta_j: s.theta_j,
            ..StiffnessEstimate::default()
        };
        match force_model_stiffness(&self.joint, s.theta_a, s.theta_b, s.force_a, s.force_b) {
            Some(v) => {
                e.force_model = self.force.update(v).unwrap_or(v);
                e.force_model_std = self.force.output_std();
                e.valid |= StiffnessEstimate::FORCE_MODEL_VALID;
                self.fresh[0] = true;
            }
            None => {
                self.force.reset();
                self.fresh[0] = false;
            }
        }
        match position_model_stiffness(&self.joint, s.theta_a, s.theta_b, s.theta_j) {
            Some(v) => {
                e.position_model = self.position.update(v).unwrap_or(v);
                e.position_model_std = self.position.output_std();
                e.valid |= StiffnessEstimate::POSITION_MODEL_VALID;
                self.fresh[1] = true;
            }
            None => {
                self.position.reset();
                self.fresh[1] = false;
            }
        }
        if self.last_seq.is_some_and(|last| s.seq != last.wrapping_add(1)) {
            self.online.reset();
        }
        self.last_seq = Some(s.seq);
        let rj = self.joint.link.pulley_radius_m;
        let on = self
            .online
            .update(s.theta_j, s.theta_a, s.theta_b, rj * (s.force_a - s.force_b));
        e.online = if on.stiffness.is_finite() { on.stiffness } else { 0.0 };
        e.online_std = if on.std.is_finite() { on.std } else { 0.0 };
        e.online_state = on.state.code();
        if on.valid {
            e.valid |= StiffnessEstimate::ONLINE_VALID;
        }
        e
    }

    /// Forget the online fit's window (readings flagged invalid came in between).
    pub fn interrupt(&mut self) {
        self.online.reset();
        self.last_seq = None;
    }
}

/// Run the estimator until SIGINT/SIGTERM.
pub fn run(instance: &Instance, rig: &RigParams) -> Result<(), crate::NodeError> {
    let bus = Bus::open(instance, "vsj-estimator")?;
    let sensors = bus.subscriber::<SensorSample>()?;
    let out = bus.publisher::<StiffnessEstimate>()?;
    let mut health = HealthReporter::new(&bus, "vsj-estimator", HealthState::Running)?;
    let mut est = Estimators::new(rig, rig.io.frame_period_s());
    // Off the critical path: wake every 10 ms and process the batch, rather than waking
    // with the controller on every sample (the sensor topic buffers ~1 s).
    let period = Duration::from_millis(10);
    loop {
        if bus.sleep(period) == WaitOutcome::Interrupted {
            break;
        }
        let mut n = 0u64;
        sensors.drain(|s| {
            if !s.readings_valid() {
                // The rig flagged the readings faulty: no estimate from them.
                est.interrupt();
                return;
            }
            let e = est.step(&s);
            if let Err(err) = out.publish(e) {
                tracing::warn!("estimate publish failed: {err}");
            }
            n += 1;
        })?;
        for _ in 0..n {
            health.cycle();
        }
        health.tick();
    }
    health.set_state(HealthState::Stopping);
    Ok(())
}

#[cfg(test)]
mod tests {
    use vsj_bus::StiffnessEstimate;
    use vsj_control::OnlineState;

    /// The estimator's states and the bus's codes and names are one table.
    #[test]
    fn online_states_have_the_bus_codes_and_names() {
        for (state, code, name) in [
            (OnlineState::Filling, StiffnessEstimate::ONLINE_FILLING, "filling"),
            (OnlineState::Valid, StiffnessEstimate::ONLINE_OK, "valid"),
            (
                OnlineState::MotorsMoving,
                StiffnessEstimate::ONLINE_MOTORS_MOVING,
                "motors-moving",
            ),
            (
                OnlineState::RangeTooWide,
                StiffnessEstimate::ONLINE_RANGE_TOO_WIDE,
                "range-too-wide",
            ),
            (
                OnlineState::NotExcited,
                StiffnessEstimate::ONLINE_NOT_EXCITED,
                "not-excited",
            ),
        ] {
            assert_eq!(state.code(), code, "{state:?}");
            let e = StiffnessEstimate {
                online_state: code,
                ..StiffnessEstimate::default()
            };
            assert_eq!(e.online_state_name(), name);
        }
    }
}
