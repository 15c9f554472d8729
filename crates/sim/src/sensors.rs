//! The simulated sensors: quantisation, noise, offsets and saturation, into raw counts.

use rand::RngExt;
use rand::rngs::SmallRng;
use rand_distr::{Distribution, Normal};

use crate::config::SimConfig;

/// Raw readings of one sample, as the hardware gives them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RawReadings {
    /// Motor A encoder, counts.
    pub encoder_a: i32,
    /// Motor B encoder, counts.
    pub encoder_b: i32,
    /// Force sensor A, counts.
    pub force_a: i32,
    /// Force sensor B, counts.
    pub force_b: i32,
    /// Joint sensor, counts.
    pub joint: i32,
}

/// `v` rounded to i32, saturating (NaN gives 0).
fn to_i32(v: f64) -> i32 {
    if v.is_nan() {
        0
    } else {
        v.round().clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
    }
}

/// Turns true physical values into raw readings.
#[derive(Debug, Clone)]
pub struct Sensors {
    cfg: SimConfig,
    noise: Option<Normal<f64>>,
}

impl Sensors {
    /// Sensors as `cfg` describes them.
    pub fn new(cfg: &SimConfig) -> Sensors {
        let std = cfg.force_sensor.noise_std_n;
        Sensors {
            cfg: cfg.clone(),
            noise: (std > 0.0).then(|| Normal::new(0.0, std).ok()).flatten(),
        }
    }

    /// Read every sensor: motor angles `theta_a`, `theta_b` (rad), string forces
    /// `force_a`, `force_b` (N) and joint angle `theta_j` (rad).
    pub fn read(
        &self,
        rng: &mut SmallRng,
        theta_a: f64,
        theta_b: f64,
        force_a: f64,
        force_b: f64,
        theta_j: f64,
    ) -> RawReadings {
        let c = &self.cfg;
        let enc = |th: f64| to_i32(th * c.encoder.counts_per_rev / std::f64::consts::TAU);
        let fs = &c.force_sensor;
        let mut force = |f: f64, gain: f64, bias: f64| {
            let n = self.noise.map_or(0.0, |d| d.sample(rng));
            let raw = f64::from(fs.zero_counts) + ((gain * f + bias + n) / fs.newtons_per_count).round();
            to_i32(raw.clamp(0.0, f64::from(fs.full_scale_counts)))
        };
        let fa = force(force_a, fs.gain_a, fs.bias_a_n);
        let fb = force(force_b, fs.gain_b, fs.bias_b_n);
        let js = &c.joint_sensor;
        let range = js.range_deg.to_radians();
        let joint = to_i32(theta_j.clamp(-range, range) / js.rad_per_count) + js.zero_counts;
        RawReadings {
            encoder_a: enc(theta_a),
            encoder_b: enc(theta_b),
            force_a: fa,
            force_b: fb,
            joint,
        }
    }

    /// Whether the next frame should be corrupted on the line.
    pub fn corrupt_next(&self, rng: &mut SmallRng) -> bool {
        let p = self.cfg.faults.corrupt_probability;
        p > 0.0 && rng.random::<f64>() < p
    }
}
