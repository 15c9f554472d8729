//! `vsj arm`: the operator's deliberate action that lets vsj-io enable the motors again
//! after an E-stop (or a watchdog trip the rig file leaves to the operator), through
//! [`vsj_dash::arm`].

use std::time::Duration;

use clap::Args;
use serde::Serialize;
use vsj_bus::Instance;
use vsj_dash::arm::ArmOutcome;

use crate::args::Output;

#[derive(Debug, Args)]
pub struct ArmArgs {
    /// How long to wait for vsj-io's answer, s (it answers between two cycles).
    #[arg(long, default_value_t = 2.0, value_parser = crate::args::parse_finite)]
    timeout: f64,
}

#[derive(Serialize)]
struct ArmOut {
    instance: String,
    outcome: ArmOutcome,
    accepted: bool,
    message: &'static str,
}

pub fn arm(instance: &Instance, a: &ArmArgs, out: Output) -> anyhow::Result<()> {
    if !(0.1..=60.0).contains(&a.timeout) {
        anyhow::bail!("--timeout must be between 0.1 and 60 s, not {}", a.timeout);
    }
    let outcome = vsj_dash::arm::arm(instance, Duration::from_secs_f64(a.timeout))?;
    let v = ArmOut {
        instance: instance.to_string(),
        outcome,
        accepted: outcome.accepted(),
        message: outcome.message(),
    };
    if outcome.accepted() {
        return out.emit(&v, || format!("{}\n", v.message));
    }
    // Refused: the JSON on stdout for scripts, and a non-zero exit with the reason.
    if out.json {
        out.emit(&v, String::new)?;
    }
    anyhow::bail!("{}; release it, then run `vsj arm` again", v.message)
}
