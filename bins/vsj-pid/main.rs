//! `vsj-pid`: the two motor position PID loops.

use std::path::PathBuf;

use clap::Parser;
use vsj_nodes::pid::{ControllerOptions, PidConfig, fresh_controller_id};

#[path = "../common.rs"]
mod common;

/// Track the inverter's motor references with two PID loops, one TorqueCommand per
/// SensorSample. Starts in standby and asks vsj-io to activate it (unless `--standby`).
#[derive(Debug, Parser)]
#[command(name = "vsj-pid", version, about)]
struct Args {
    /// Instance name.
    #[arg(long, env = "VSJ_INSTANCE")]
    instance: Option<String>,
    /// Gains file.
    #[arg(long, default_value = "config/pid.toml")]
    gains: PathBuf,
    /// Controller id (default: unique per start).
    #[arg(long, env = "VSJ_CONTROLLER_ID")]
    id: Option<u64>,
    /// Stay in standby: do not ask to become the active controller (`vsj swap` activates).
    #[arg(long, env = "VSJ_STANDBY", value_parser = clap::builder::BoolishValueParser::new(), action = clap::ArgAction::SetTrue)]
    standby: bool,
    /// Name in the process list.
    #[arg(long, default_value = "vsj-pid")]
    name: String,
}

fn main() {
    common::init_tracing();
    if let Err(e) = run(Args::parse()) {
        common::exit_with(&e);
    }
}

fn run(a: Args) -> anyhow::Result<()> {
    let instance = common::instance(a.instance.as_deref())?;
    let cfg = PidConfig::load(&common::resolve_config(&a.gains))?;
    let id = match a.id {
        Some(0) => anyhow::bail!("--id 0 is reserved for \"no controller\""),
        Some(id) => id,
        None => fresh_controller_id(),
    };
    let opts = ControllerOptions {
        instance,
        id,
        standby: a.standby,
        name: a.name,
    };
    vsj_nodes::pid::run(opts, cfg.gains)?;
    Ok(())
}
