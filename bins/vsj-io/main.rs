//! `vsj-io`: the serial I/O bridge between the rig and the bus.

use std::path::PathBuf;

use anyhow::Context as _;
use clap::Parser;

/// Bridge the rig's serial line and the vsj bus: sensor frames become SensorSamples, the
/// active controller's TorqueCommands become command frames, with a safety hold when a
/// command is late.
#[derive(Debug, Parser)]
#[command(name = "vsj-io", version, about)]
struct Args {
    /// Instance name (isolates this stack's shared memory).
    #[arg(long, env = "VSJ_INSTANCE")]
    instance: Option<String>,
    /// Rig parameter file: calibration, serial port, limits, hold law.
    #[arg(long, default_value = "config/rig.toml")]
    rig: PathBuf,
    /// Serial port, overriding the rig file (`sim`: the simulator's pty of this instance).
    #[arg(long)]
    port: Option<String>,
    /// Command deadline after a sensor frame arrives, us (overrides the rig file).
    #[arg(long)]
    deadline_us: Option<u32>,
}

fn main() {
    vsj_main::main_with(run);
}

fn run(args: Args) -> anyhow::Result<()> {
    let instance = vsj_main::instance(args.instance.as_deref())?;
    let rig = vsj_main::load_rig(&args.rig)?;
    let summary = vsj_nodes::io::run(vsj_nodes::io::IoOptions {
        instance,
        rig,
        port: args.port,
        deadline_us: args.deadline_us,
        wait: vsj_bus::WaitPolicy::from_env()?,
    })
    .context("vsj-io")?;
    tracing::info!(
        "vsj-io stopped: {} frames, {} deadline misses, {} connects",
        summary.frames,
        summary.deadline_misses,
        summary.connects
    );
    Ok(())
}
