//! `vsj-estimator`: the joint stiffness from the force sensors and the model.

use std::path::PathBuf;

use clap::Parser;

/// Estimate the joint stiffness three ways (force sensors + model, eq. 16 from positions,
/// online least squares) and publish them with validity flags.
#[derive(Debug, Parser)]
#[command(name = "vsj-estimator", version, about)]
struct Args {
    /// Instance name.
    #[arg(long, env = "VSJ_INSTANCE")]
    instance: Option<String>,
    /// Rig parameter file.
    #[arg(long, default_value = "config/rig.toml")]
    rig: PathBuf,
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
    vsj_nodes::estimator::run(&instance, &rig)?;
    Ok(())
}
