//! `vsj-inverter`: joint setpoints -> motor references.

use std::path::PathBuf;

use clap::Parser;

/// Turn joint setpoints (angle, stiffness, external torque) into smooth motor
/// references; reject infeasible ones with the reason and the feasible range.
#[derive(Debug, Parser)]
#[command(name = "vsj-inverter", version, about)]
struct Args {
    #[command(flatten)]
    stack: vsj_main::StackArgs,
    /// Inverter settings.
    #[arg(long, default_value = "config/inverter.toml")]
    config: PathBuf,
}

fn main() {
    vsj_main::main_with(run);
}

fn run(a: Args) -> anyhow::Result<()> {
    let instance = a.stack.instance()?;
    let rig = a.stack.load_rig()?;
    let cfg = vsj_nodes::inverter::InverterConfig::load(&vsj_main::resolve_config(&a.config))?;
    vsj_nodes::inverter::run(&instance, &rig, &cfg)?;
    Ok(())
}
