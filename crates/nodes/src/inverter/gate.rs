//! Whether an identification experiment drives the motor references.

use vsj_bus::MotorReference;
use vsj_control::MotorAngles;

/// What the experiment references seen on the bus mean at a sensor cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Experiment {
    /// No experiment: the inverter publishes the references.
    Idle,
    /// An experiment publishes the references: the inverter stands aside.
    Running,
    /// The experiment just stopped; continue from its last reference.
    Ended(MotorAngles),
}

/// Tracks experiment references ([`MotorReference::EXPERIMENT_SETPOINT_ID`]) on the reference topic.
#[derive(Debug, Clone, Copy, Default)]
pub struct ExperimentGate {
    last: Option<MotorReference>,
}

impl ExperimentGate {
    /// Note a reference read from the bus (any publisher, the inverter's own included).
    pub fn observe(&mut self, r: &MotorReference) {
        if r.setpoint_id == MotorReference::EXPERIMENT_SETPOINT_ID {
            self.last = Some(*r);
        }
    }

    /// Whether an experiment still drives the references at sensor cycle `seq`.
    pub fn running(&self, seq: u64) -> bool {
        self.last
            .is_some_and(|r| seq <= r.seq.saturating_add(MotorReference::EXPERIMENT_HANDBACK_CYCLES))
    }

    /// The state at sensor cycle `seq`; [`Experiment::Ended`] is reported once.
    pub fn poll(&mut self, seq: u64) -> Experiment {
        match self.last {
            None => Experiment::Idle,
            Some(_) if self.running(seq) => Experiment::Running,
            Some(r) => {
                self.last = None;
                Experiment::Ended(MotorAngles {
                    theta_a: r.theta_a_ref,
                    theta_b: r.theta_b_ref,
                })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn experiment_references_pause_the_inverter_and_hand_back_once() {
        let mut gate = ExperimentGate::default();
        assert_eq!(gate.poll(10), Experiment::Idle);
        gate.observe(&MotorReference {
            seq: 10,
            setpoint_id: 7,
            ..MotorReference::default()
        });
        assert_eq!(gate.poll(11), Experiment::Idle);
        gate.observe(&MotorReference {
            seq: 12,
            setpoint_id: MotorReference::EXPERIMENT_SETPOINT_ID,
            theta_a_ref: 500.0,
            theta_b_ref: 501.0,
            ..MotorReference::default()
        });
        assert!(gate.running(12 + MotorReference::EXPERIMENT_HANDBACK_CYCLES));
        assert_eq!(
            gate.poll(12 + MotorReference::EXPERIMENT_HANDBACK_CYCLES),
            Experiment::Running
        );
        let last = MotorAngles {
            theta_a: 500.0,
            theta_b: 501.0,
        };
        assert_eq!(
            gate.poll(13 + MotorReference::EXPERIMENT_HANDBACK_CYCLES),
            Experiment::Ended(last)
        );
        assert_eq!(
            gate.poll(14 + MotorReference::EXPERIMENT_HANDBACK_CYCLES),
            Experiment::Idle
        );
    }
}
