//! `vsj-rig-sim`: the simulated rig (plant, sensors, firmware) on a pty, paced in real
//! time. Prints `pty <slave path> link <link path>` on stdout once the device is ready;
//! stops on SIGINT/SIGTERM. The loop is `vsj_nodes::rig_sim::run`.

use std::path::PathBuf;

use anyhow::Context;
use clap::Parser;
use vsj_nodes::rig_sim::{self, RigSimOptions};

/// The simulated rig firmware on a pseudo-terminal: one sensor frame per cycle, paced at
/// the rig file's baud rate; command frames drive the simulated motors.
#[derive(Debug, Parser)]
#[command(name = "vsj-rig-sim", version)]
struct Cli {
    /// Instance name [env: VSJ_INSTANCE] [default: default].
    #[arg(long, value_name = "NAME")]
    instance: Option<String>,
    /// Rig parameter file (physics, serial.baud).
    #[arg(long, value_name = "FILE", default_value = "config/rig.toml")]
    rig: PathBuf,
    /// Simulator file (rates, sensors, firmware, faults).
    #[arg(long, value_name = "FILE", default_value = "config/sim.toml")]
    sim: PathBuf,
    /// Where to link the pty [default: /tmp/vsj-run/<instance>/rig.pty].
    #[arg(long, value_name = "PATH")]
    link: Option<PathBuf>,
    /// Chance that a sensor frame gets one byte flipped on the line (overrides
    /// faults.corrupt_probability of the simulator file).
    #[arg(long, value_name = "P", value_parser = parse_probability)]
    corrupt_probability: Option<f64>,
    /// Sensor frames per second (overrides timing.frame_rate_hz; the integration rate
    /// is raised to a multiple of it if needed).
    #[arg(long, value_name = "HZ")]
    frame_rate: Option<u32>,
    /// No command watchdog (firmware.watchdog_ms = 0): a deliberately non-conforming
    /// firmware that keeps the motors on without commands, for `vsj rig-check` tests.
    #[arg(long)]
    no_watchdog: bool,
    /// Apply out-of-order commands instead of ignoring them (docs/protocol.md section
    /// 11): a deliberately non-conforming firmware, for `vsj rig-check` tests.
    #[arg(long)]
    accept_out_of_order: bool,
    /// Before the first host opens the pty, write up to N frames into it anyway, so that
    /// they wait in the host's input when it connects ("stale frames at connect"; the pty
    /// holds about 450).
    #[arg(long, value_name = "N", default_value_t = 0)]
    buffer_frames_without_host: u64,
    /// Lockstep with the host: before each frame, wait up to MS milliseconds for the
    /// answer to the previous one, with rig time paused, so a loaded host slows the
    /// simulation instead of leaving the motors unanswered (for tests on shared machines;
    /// a rig runs free, as this does by default). Without a value, 100 ms.
    #[arg(long, value_name = "MS", num_args = 0..=1, default_missing_value = "100",
          value_parser = clap::value_parser!(u64).range(1..=10_000))]
    lockstep: Option<u64>,
    /// A rig file for the simulated plant's physics (strings, link, motors, damping),
    /// when it should differ from --rig's, which the rest of the stack uses: how a
    /// calibration is tested and rehearsed. The serial line and the rates stay --rig's.
    #[arg(long, value_name = "FILE")]
    plant: Option<PathBuf>,
}

fn parse_probability(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(p) if (0.0..=1.0).contains(&p) => Ok(p),
        _ => Err(format!("`{s}` is not a probability in [0, 1]")),
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    let instance = vsj_main::instance(cli.instance.as_deref()).context("--instance")?;
    let rig = vsj_model::RigParams::load(&vsj_main::resolve_config(&cli.rig)).context("rig file")?;
    let sim_file = vsj_main::resolve_config(&cli.sim);
    let mut sim = vsj_sim::SimConfig::load(&sim_file).context("simulator file")?;
    if let Some(rate) = cli.frame_rate {
        anyhow::ensure!(
            (1..=100_000).contains(&rate),
            "--frame-rate must be within 1..=100000 Hz"
        );
        let t = &mut sim.timing;
        t.frame_rate_hz = rate;
        t.physics_rate_hz = t.physics_rate_hz.max(10_000).div_ceil(rate) * rate;
        sim.validate(&sim_file).context("--frame-rate")?;
    }
    if cli.no_watchdog {
        sim.firmware.watchdog_ms = 0;
    }
    sim.firmware.accept_out_of_order |= cli.accept_out_of_order;
    let mut opts = RigSimOptions::new(instance, rig, sim);
    if let Some(link) = cli.link {
        opts.link = link;
    }
    opts.corrupt_probability = cli.corrupt_probability;
    opts.wait = vsj_bus::WaitPolicy::from_env()?;
    opts.buffer_frames_without_host = cli.buffer_frames_without_host;
    opts.lockstep = cli.lockstep.map(std::time::Duration::from_millis);
    if let Some(path) = cli.plant {
        let path = vsj_main::resolve_config(&path);
        let plant = vsj_model::RigParams::load(&path).context("--plant")?;
        opts.plant = Some((path, plant));
    }
    let summary = rig_sim::run(opts)?;
    tracing::info!("stopped: {summary}");
    Ok(())
}

fn main() {
    vsj_main::init_tracing();
    if let Err(e) = run(Cli::parse()) {
        vsj_main::exit_with(&e);
    }
}
