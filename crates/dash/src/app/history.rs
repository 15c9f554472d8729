//! The chart histories: one [`Series`] per trace, filled from the sensor stream at
//! most every [`CHART_POINT_NS`], trimmed to the window, frozen by `p`.

use vsj_bus::{SensorSample, StiffnessEstimate};

use super::App;

/// Chart points are kept at most this often (the streams arrive at 1 kHz; a chart is
/// at most a few hundred dots wide).
pub const CHART_POINT_NS: u64 = 20_000_000;

/// One time series of a chart: (seconds since the dashboard started, value), oldest
/// first, no older than the window plus some slack.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Series {
    points: Vec<(f64, f64)>,
}

impl Series {
    /// The points, oldest first.
    #[must_use]
    pub fn points(&self) -> &[(f64, f64)] {
        &self.points
    }

    fn push(&mut self, t: f64, v: f64) {
        if v.is_finite() {
            self.points.push((t, v));
        }
    }

    /// Drops points older than `oldest`; in bulk, so the cost per point stays O(1).
    fn trim(&mut self, oldest: f64) {
        let n = self.points.partition_point(|p| p.0 < oldest);
        if n > 0 && n * 4 >= self.points.len() {
            self.points.drain(..n);
        }
    }
}

/// The chart histories.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Charts {
    /// Measured joint angle, deg.
    pub theta_deg: Series,
    /// Joint angle setpoint in effect, deg.
    pub setpoint_deg: Series,
    /// Commanded stiffness, N m/rad.
    pub k_commanded: Series,
    /// Force-model estimate (when valid).
    pub k_force: Series,
    /// Position-model estimate (when valid).
    pub k_position: Series,
    /// Online estimate (when valid).
    pub k_online: Series,
    /// The simulator's true stiffness.
    pub k_truth: Series,
    /// Right end of the time axis, s since start.
    pub end_s: f64,
}

impl Charts {
    fn all_mut(&mut self) -> [&mut Series; 7] {
        [
            &mut self.theta_deg,
            &mut self.setpoint_deg,
            &mut self.k_commanded,
            &mut self.k_force,
            &mut self.k_position,
            &mut self.k_online,
            &mut self.k_truth,
        ]
    }
}

impl App {
    /// Seconds since the dashboard's first snapshot of a monotonic time.
    fn secs(&self, ns: u64) -> f64 {
        let t0 = self.t0_ns.unwrap_or(ns);
        (ns as i128 - t0 as i128) as f64 * 1e-9
    }

    /// The charts to draw: frozen ones while paused.
    #[must_use]
    pub fn shown_charts(&self) -> &Charts {
        self.frozen.as_ref().unwrap_or(&self.charts)
    }

    /// Whether the charts are paused.
    #[must_use]
    pub fn paused(&self) -> bool {
        self.frozen.is_some()
    }

    /// Adds a chart point for the sensor sample `s` (stamped with its host receive
    /// time, else `now_ns`) unless the last point is less than [`CHART_POINT_NS`] older.
    pub(super) fn record_point(&mut self, s: &SensorSample, now_ns: u64) {
        let stamp = if s.host_rx_ns != 0 { s.host_rx_ns } else { now_ns };
        if stamp >= self.last_point_ns + CHART_POINT_NS || stamp < self.last_point_ns {
            self.last_point_ns = stamp;
            let t = self.secs(stamp);
            self.charts.theta_deg.push(t, s.theta_j.to_degrees());
            if let Some(a) = self.active {
                self.charts.setpoint_deg.push(t, a.theta_j.to_degrees());
                self.charts.k_commanded.push(t, a.stiffness);
            }
            if let Some(k) = self.stiffness {
                if k.valid & StiffnessEstimate::FORCE_MODEL_VALID != 0 {
                    self.charts.k_force.push(t, k.force_model);
                }
                if k.valid & StiffnessEstimate::POSITION_MODEL_VALID != 0 {
                    self.charts.k_position.push(t, k.position_model);
                }
                if k.valid & StiffnessEstimate::ONLINE_VALID != 0 {
                    self.charts.k_online.push(t, k.online);
                }
            }
            if let Some((tr, _)) = self.truth {
                self.charts.k_truth.push(t, tr.stiffness);
            }
        }
    }

    /// Moves the right end of the time axis to `now_ns` and drops the points that fell
    /// out of the window (plus 1 s of slack).
    pub(super) fn trim_charts(&mut self, now_ns: u64) {
        let end = self.secs(now_ns);
        self.charts.end_s = end;
        let oldest = end - self.config.window_s - 1.0;
        for s in self.charts.all_mut() {
            s.trim(oldest);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::app::AppConfig;
    use crate::app::fixtures::{MS, sensor, snap};

    #[test]
    fn chart_points_are_decimated_and_trimmed() {
        let mut app = App::new(AppConfig::default());
        let mut t = 0;
        for tick in 0..(30 * 30) {
            let mut s = snap(t + 33 * MS);
            for _ in 0..33 {
                t += MS;
                s.sensors.push(sensor(t / MS, t, 0.0));
            }
            app.update(s);
            let _ = tick;
        }
        let n = app.charts.theta_deg.points().len();
        // 10 s window + 1 s slack at one point per 20 ms, trimmed in bulk.
        assert!(n <= (11 * 50) * 4 / 3 + 2, "{n} points kept");
        assert!(n >= 10 * 50, "{n} points kept");
    }
}
