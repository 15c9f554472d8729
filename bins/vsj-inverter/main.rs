//! `vsj-inverter`: joint setpoints -> motor references.

use std::path::PathBuf;

use clap::Parser;

/// Turn joint setpoints (angle, stiffness, external torque) into smooth motor
/// references; reject infeasible ones with the reason and the feasible range.
#[derive(Debug, Parser)]
#[command(name = "vsj-inverter", version, about)]
struct Args {
    /// Instance name.
    #[arg(long, env = "VSJ_INSTANCE")]
    instance: Option<String>,
    /// Rig parameter file.
    #[arg(long, default_value = "config/rig.toml")]
    rig: PathBuf,
    /// Inverter settings.
    #[arg(long, default_value = "config/inverter.toml")]
    config: PathBuf,
}

fn main() {
    vsj_main::init_tracing();
    if let Err(e) = run(Args::parse()) {
        vsj_main::exit_with(&e);
    }
}

fn run(a: Args) -> anyhow::Result<()> {
    let instance = vsj_main::instance(a.instance.as_deref())?;
    let rig = vsj_model::RigParams::load(&vsj_main::resolve_config(&a.rig))?;
    let cfg = vsj_nodes::inverter::InverterConfig::load(&vsj_main::resolve_config(&a.config))?;
    vsj_nodes::inverter::run(&instance, &rig, &cfg)?;
    Ok(())
}
