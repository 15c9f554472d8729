//! `vsj setpoint`: send one joint setpoint to the inverter and report its verdict.

use std::time::Duration;

use anyhow::{Context as _, bail};
use clap::Args;
use serde::Serialize;
use vsj_bus::client::SetpointClient;
use vsj_bus::{Bus, Instance, SetpointReason};

use crate::args::{Output, parse_angle, parse_finite};

#[derive(Debug, Args)]
pub struct SetpointArgs {
    /// Joint angle, rad (or `deg`).
    #[arg(long, value_parser = parse_angle, allow_hyphen_values = true)]
    theta_j: f64,
    /// Joint stiffness, N m/rad.
    #[arg(long, value_parser = parse_finite, allow_hyphen_values = true)]
    stiffness: f64,
    /// External torque the joint must hold, N m.
    #[arg(long, value_parser = parse_finite, allow_hyphen_values = true, default_value_t = 0.0)]
    tau_e: f64,
    /// How long to wait for the inverter's answer, s.
    #[arg(long, default_value_t = 2.0)]
    timeout: f64,
}

#[derive(Serialize)]
struct SetpointOut {
    id: u64,
    accepted: bool,
    reason: &'static str,
    theta_j: f64,
    stiffness: f64,
    tau_e: f64,
    feasible_min: f64,
    feasible_max: f64,
}

/// Send the setpoint; `Ok` only when the inverter accepted it.
pub fn setpoint(instance: &Instance, a: &SetpointArgs, out: Output) -> anyhow::Result<()> {
    let bus = Bus::open(instance, "vsj-setpoint").context("cannot open the bus")?;
    let client = SetpointClient::new(&bus)?;
    let timeout = Duration::from_secs_f64(a.timeout.clamp(0.1, 60.0));
    let answer = client.send(a.theta_j, a.stiffness, a.tau_e, timeout)?;
    let id = answer.setpoint_id;
    let v = SetpointOut {
        id,
        accepted: answer.is_accepted(),
        reason: SetpointReason::name_of(answer.reason),
        theta_j: a.theta_j,
        stiffness: a.stiffness,
        tau_e: a.tau_e,
        feasible_min: answer.feasible_min,
        feasible_max: answer.feasible_max,
    };
    if v.accepted {
        out.emit(&v, || {
            format!(
                "accepted: {:.2} deg, {} N m/rad, tau_e {} N m (feasible there: {:.3}..{:.3} N m/rad)\n",
                a.theta_j.to_degrees(),
                a.stiffness,
                a.tau_e,
                v.feasible_min,
                v.feasible_max
            )
        })
    } else {
        if out.json {
            println!("{}", serde_json::to_string(&v)?);
        }
        let why = match answer.reason() {
            Ok(SetpointReason::OutOfRange) => format!(
                "joint angle {:.2} deg is outside the joint range",
                a.theta_j.to_degrees()
            ),
            Ok(r @ (SetpointReason::BelowFloor | SetpointReason::AboveCeiling)) => format!(
                "stiffness {} N m/rad is {} at {:.2} deg",
                a.stiffness,
                if r == SetpointReason::BelowFloor {
                    "below the tension floor"
                } else {
                    "above the motor limit"
                },
                a.theta_j.to_degrees()
            ),
            _ => "the setpoint cannot be reached".to_string(),
        };
        bail!(
            "rejected ({}): {why}; feasible range there is {:.3}..{:.3} N m/rad; the joint keeps its last setpoint",
            v.reason,
            v.feasible_min,
            v.feasible_max
        )
    }
}
