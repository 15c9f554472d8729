//! `vsj-pid`: the two motor position PID loops.

use std::path::PathBuf;

use clap::Parser;
use vsj_nodes::pid::{ControllerOptions, PidConfig, fresh_controller_id};

/// Track the inverter's motor references with two PID loops, one TorqueCommand per
/// SensorSample. Starts in standby and asks vsj-io to activate it (unless `--standby`).
#[derive(Debug, Parser)]
#[command(name = "vsj-pid", version, about)]
struct Args {
    /// Instance name.
    #[arg(long, env = "VSJ_INSTANCE")]
    instance: Option<String>,
    /// Rig parameter file: its `control.pid_gains` names the gains, and its motor torque
    /// limit bounds them.
    #[arg(long, env = "VSJ_RIG", default_value = "config/rig.toml")]
    rig: PathBuf,
    /// Gains file (default: the rig file's `control.pid_gains`).
    #[arg(long)]
    gains: Option<PathBuf>,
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
    vsj_main::main_with(run);
}

fn run(a: Args) -> anyhow::Result<()> {
    let instance = vsj_main::instance(a.instance.as_deref())?;
    let rig_file = vsj_main::resolve_config(&a.rig);
    let rig = vsj_model::RigParams::load(&rig_file)?;
    let gains_file = match &a.gains {
        Some(g) => vsj_main::resolve_config(g),
        None => rig.control.pid_gains_path(&rig_file),
    };
    let cfg = PidConfig::load_for(&gains_file, &rig)?;
    tracing::info!(
        "gains {}: kp {} N m/rad, ki {} N m/(rad s), kd {} N m s/rad, torque limit {} N m",
        gains_file.display(),
        cfg.gains.kp,
        cfg.gains.ki,
        cfg.gains.kd,
        cfg.gains.torque_limit
    );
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
