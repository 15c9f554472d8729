//! The harness of `inverter_core.rs`: an inverter core fed one sensor cycle at a time by
//! an ideal plant (the motors are where the previous reference put them, the joint at the
//! static equilibrium of those motor angles in the rig file's model).

use std::path::{Path, PathBuf};

use vsj_bus::{JointSetpoint, MotorReference, SensorSample};
use vsj_control::{JointTarget, MotorAngles};
use vsj_model::{JointModel, RigParams};
use vsj_nodes::inverter::{CycleInput, CycleOutput, InverterConfig, InverterCore, InverterEvent};

/// `io_flags` of a sample with the motors enabled and no hold.
pub const ENABLED: u32 = SensorSample::MOTORS_ENABLED;
/// One sensor cycle of the host clock, ns (1 kHz).
pub const CYCLE_NS: u64 = 1_000_000;

/// A file of the repository's `config/`.
pub fn config_file(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config").join(name)
}

/// `config/inverter.toml`.
pub fn inverter_cfg() -> InverterConfig {
    InverterConfig::load(&config_file("inverter.toml")).expect("config/inverter.toml")
}

/// A setpoint at `deg` degrees and `stiffness` N m/rad, no external torque.
pub fn setpoint(id: u64, deg: f64, stiffness: f64) -> JointSetpoint {
    JointSetpoint {
        id,
        theta_j: deg.to_radians(),
        stiffness,
        ..JointSetpoint::default()
    }
}

/// The motor angles of a reference, rad.
pub fn angles(r: &MotorReference) -> MotorAngles {
    MotorAngles {
        theta_a: r.theta_a_ref,
        theta_b: r.theta_b_ref,
    }
}

/// The larger of the two motors' distances, rad.
pub fn distance(a: MotorAngles, b: MotorAngles) -> f64 {
    (a.theta_a - b.theta_a).abs().max((a.theta_b - b.theta_b).abs())
}

/// Both motors of `m` moved by `by_rad`.
pub fn offset(m: MotorAngles, by_rad: f64) -> MotorAngles {
    MotorAngles {
        theta_a: m.theta_a + by_rad,
        theta_b: m.theta_b + by_rad,
    }
}

/// An inverter core fed one sensor cycle at a time.
pub struct Bench {
    /// The core under test.
    pub core: InverterCore,
    /// The rig file's joint model.
    pub joint: JointModel,
    /// `seq` of the last sample fed.
    pub seq: u64,
    /// Host clock, ns.
    pub now_ns: u64,
    /// Where the motors are, rad.
    pub motors: MotorAngles,
    /// Largest motor speed the trajectory limits allow, rad per cycle (with 1 % slack).
    pub max_step_rad: f64,
}

impl Bench {
    /// A bench for `cfg` on `config/rig.toml`, motors at 0 rad, nothing fed yet.
    pub fn with(cfg: InverterConfig) -> Bench {
        let rig = RigParams::load(&config_file("rig.toml")).expect("config/rig.toml");
        Bench {
            core: InverterCore::new(&rig, &cfg, 0).expect("core"),
            joint: rig.joint(),
            seq: 0,
            now_ns: 0,
            motors: MotorAngles {
                theta_a: 0.0,
                theta_b: 0.0,
            },
            max_step_rad: cfg.trajectory.motor_speed_rad_s * 1e-3 * 1.01,
        }
    }

    /// A bench for `config/inverter.toml` on `config/rig.toml`.
    pub fn new() -> Bench {
        Bench::with(inverter_cfg())
    }

    /// A bench whose first sample found the joint held taut at `deg`, `stiffness` (the
    /// inverter restarted under a running stack): the reference is where the motors are.
    pub fn holding(deg: f64, stiffness: f64) -> Bench {
        let mut b = Bench::new();
        b.motors = b.motors_for(deg, stiffness);
        let out = b.cycle(&[], &[]);
        assert!(
            matches!(out.events[..], [InverterEvent::ResumedHeldJoint { .. }]),
            "{out:?}"
        );
        b
    }

    /// The motor angles of the joint at `deg` degrees and `stiffness` N m/rad, rad.
    pub fn motors_for(&self, deg: f64, stiffness: f64) -> MotorAngles {
        let t = JointTarget {
            theta_j: deg.to_radians(),
            stiffness,
            tau_e: 0.0,
        };
        self.core.tracker().exact().invert(&t).expect("feasible")
    }

    /// The sample of the next cycle with the motors at `m`.
    pub fn sample(&self, m: MotorAngles, io_flags: u32) -> SensorSample {
        let theta_j = self
            .joint
            .equilibrium_angle(m.theta_a, m.theta_b, 0.0, self.joint.link.theta_max())
            .unwrap_or(0.0);
        let st = self.joint.state(m.theta_a, m.theta_b, theta_j);
        SensorSample {
            seq: self.seq + 1,
            rig_time_us: (self.seq + 1) * 1000,
            theta_a: m.theta_a,
            theta_b: m.theta_b,
            force_a: st.a.force,
            force_b: st.b.force,
            theta_j,
            io_flags,
            ..SensorSample::default()
        }
    }

    /// One step with `sample` (or none: a wake-up by a setpoint alone).
    pub fn step(
        &mut self,
        sample: Option<SensorSample>,
        setpoints: &[JointSetpoint],
        references: &[MotorReference],
    ) -> CycleOutput {
        if let Some(s) = &sample {
            self.seq = s.seq;
        }
        self.now_ns += CYCLE_NS;
        self.core.step(CycleInput {
            setpoints,
            references,
            sample: sample.as_ref(),
            now_ns: self.now_ns,
        })
    }

    /// One sensor cycle with the motors enabled where they are; they then move to the
    /// reference, if one came out.
    pub fn cycle(&mut self, setpoints: &[JointSetpoint], references: &[MotorReference]) -> CycleOutput {
        let s = self.sample(self.motors, ENABLED);
        let out = self.step(Some(s), setpoints, references);
        if let Some(r) = &out.reference {
            self.motors = angles(r);
        }
        out
    }

    /// Cycles until the reference is still at a target (both velocities zero and no move),
    /// checking that no cycle moves a motor faster than the limits allow. Returns the
    /// references on the way.
    pub fn settle(&mut self) -> Vec<MotorReference> {
        let mut refs: Vec<MotorReference> = Vec::new();
        for _ in 0..20_000 {
            let from = self.motors;
            let out = self.cycle(&[], &[]);
            let r = out.reference.expect("a reference every sensor cycle");
            let step = distance(from, angles(&r));
            assert!(
                step <= self.max_step_rad,
                "a {step} rad step in one cycle at seq {}",
                r.seq
            );
            let still = r.omega_a_ref == 0.0 && r.omega_b_ref == 0.0 && step == 0.0;
            refs.push(r);
            if still {
                return refs;
            }
        }
        panic!("the reference did not settle in 20 s");
    }
}
