//! `vsj-estimator`: the joint stiffness from the force sensors and the model.

use clap::Parser;

/// Estimate the joint stiffness three ways (force sensors + model, eq. 16 from positions,
/// online least squares) and publish them with validity flags.
#[derive(Debug, Parser)]
#[command(name = "vsj-estimator", version, about)]
struct Args {
    #[command(flatten)]
    stack: vsj_main::StackArgs,
}

fn main() {
    vsj_main::main_with(run);
}

fn run(a: Args) -> anyhow::Result<()> {
    let instance = a.stack.instance()?;
    let rig = a.stack.load_rig()?;
    vsj_nodes::estimator::run(&instance, &rig)?;
    Ok(())
}
