//! `vsj`: the command line of the variable-stiffness joint stack.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod args;
mod arm;
mod echo;
mod export;
mod fault;
mod identify;
mod model_cmd;
mod record;
mod replay;
mod rig_check;
mod setpoint;
mod status;
mod swap;
mod up;

/// Run, inspect and model a variable-stiffness joint driven by two twisted-string actuators.
///
/// Angles are in radians; a value ending in `deg` is in degrees (`20deg`). Other values
/// are SI. `--json` prints one JSON object with snake_case keys in SI units.
#[derive(Debug, Parser)]
#[command(name = "vsj", version, about, long_about = None)]
struct Cli {
    /// Rig parameter file.
    #[arg(long, global = true, env = "VSJ_RIG", default_value = "config/rig.toml")]
    rig: PathBuf,
    /// Print one JSON object instead of text.
    #[arg(long, global = true)]
    json: bool,
    /// Instance: isolates one stack's shared memory, logs and processes from another's
    /// [env: VSJ_INSTANCE] [default: default].
    #[arg(long, global = true, value_name = "NAME")]
    instance: Option<String>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Evaluate the static model.
    #[command(subcommand)]
    Model(model_cmd::ModelCommand),
    /// Motor angles that put the joint at an angle and stiffness (static inversion).
    Invert(model_cmd::InvertArgs),
    /// The feasible stiffness range over the joint range.
    Envelope(model_cmd::EnvelopeArgs),
    /// Write figures.
    #[command(subcommand)]
    Plot(model_cmd::PlotCommand),
    /// Start the process set of a launch file, supervise it until Ctrl-C, stop it in order.
    Up(up::UpArgs),
    /// Record every topic of an instance (or those named with --topic) to an MCAP file
    /// (Foxglove, PlotJuggler, Python's mcap), until Ctrl-C; off the loop's core.
    Record(record::RecordArgs),
    /// One snapshot of the running stack: sensors, I/O link, processes, simulator truth.
    Status,
    /// Print the samples of one topic as they arrive, one line each.
    Echo(echo::EchoArgs),
    /// Republish a recording at its recorded rate (or --speed) into an instance without
    /// a rig (default: a new one, `replay`), for vsj dash, echo, status, iox2, Python.
    /// Never the requests; refused where a vsj-io runs, and vsj-io refuses a replay.
    Replay(replay::ReplayArgs),
    /// Inject a fault into the rig simulator: a failed sensor, the E-stop, a restart.
    Fault(fault::FaultArgs),
    /// Send one joint setpoint; says whether the inverter accepted it, and why not.
    Setpoint(setpoint::SetpointArgs),
    /// Replace a running controller make-before-break: the new one starts in standby,
    /// vsj-io switches to it at a cycle boundary, then the old one is stopped.
    ///
    /// `vsj swap pid --gains my-gains.toml` restarts the stock PID with new gains;
    /// `vsj swap pid -- ./my-controller --my-arg` swaps in your own controller.
    Swap(swap::SwapArgs),
    /// Arm the motors after an E-stop (or a watchdog trip left to the operator): vsj-io
    /// keeps them off until this deliberate action, even once the button is released.
    /// Refused (non-zero exit) while the E-stop is still pressed.
    Arm(arm::ArmArgs),
    /// The terminal dashboard of a running stack (read-only unless --control).
    Dash {
        /// Let keys change the setpoint and start a controller swap.
        #[arg(long)]
        control: bool,
        /// Plain ASCII only (default when TERM is dumb/linux or the locale is not UTF-8).
        #[arg(long)]
        ascii: bool,
        /// Chart time window, s.
        #[arg(long, default_value_t = 10.0)]
        window: f64,
    },
    /// Benchmarks of the running system.
    #[command(subcommand)]
    Bench(BenchCommand),
    /// What this host offers a real-time loop (like cyclictest): scheduling privileges,
    /// wake-up cost, sleep lateness, stalls, and the wait mode it recommends.
    Check(vsj_bench::check::CheckArgs),
    /// Identification experiments (paper sec. V): release tests, Table I, sweeps.
    #[command(subcommand)]
    Identify(identify::IdentifyCommand),
    /// Calibrate the rig model: release tests at several stiffnesses, then the string
    /// stiffness, the damping and the force sensors fitted with confidence intervals;
    /// writes a calibrated rig file (`--rig-out`) and a report.
    Calibrate(identify::CalibrateArgs),
    /// Check a rig's firmware against docs/protocol.md (stack down): PASS/FAIL per rule.
    RigCheck(rig_check::RigCheckArgs),
    /// A recording in other formats: `vsj export csv FILE` (one CSV per topic).
    #[command(subcommand)]
    Export(export::ExportCommand),
}

#[derive(Debug, Subcommand)]
enum BenchCommand {
    /// The real process set on the simulator: per-cycle latency, missed deadlines, CPU.
    Loop(vsj_bench::loop_bench::BenchLoopArgs),
    /// The same payload ping-pong between two processes over iceoryx2 and over a Unix
    /// socket, event-driven and polling: the middleware's cost beside a baseline.
    Ipc(vsj_bench::ipc::BenchIpcArgs),
}

/// The instance from `--instance`, else `$VSJ_INSTANCE`, else `default`.
fn instance(arg: &Option<String>) -> anyhow::Result<vsj_bus::Instance> {
    use anyhow::Context as _;
    vsj_bus::Instance::from_env_or(arg.as_deref()).context("--instance")
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("VSJ_LOG")
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        // Logs go to stderr, or to `vsj up`'s log file while its dashboard owns the terminal.
        .with_writer(up::LogWriter)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    let cli = Cli::parse();
    let out = args::Output { json: cli.json };
    let rig = args::resolve_config(&cli.rig);
    let result = match cli.command {
        Command::Model(c) => model_cmd::model(&rig, &c, out),
        Command::Invert(a) => model_cmd::invert(&rig, &a, out),
        Command::Envelope(a) => model_cmd::envelope(&rig, &a, out),
        Command::Plot(c) => model_cmd::plot(&rig, &c, out),
        Command::Up(a) => instance(&cli.instance).and_then(|i| up::up(&rig, &i, &a, out)),
        Command::Record(a) => instance(&cli.instance).and_then(|i| record::record(&rig, &i, &a, out)),
        Command::Status => instance(&cli.instance).and_then(|i| status::status(&i, out)),
        Command::Echo(a) => instance(&cli.instance).and_then(|i| echo::echo(&i, &a, out)),
        Command::Replay(a) => replay::replay(cli.instance.as_deref(), &a, out),
        Command::Fault(a) => instance(&cli.instance).and_then(|i| fault::fault(&i, &a, out)),
        Command::Swap(a) => instance(&cli.instance).and_then(|i| swap::swap(&i, &a, out)),
        Command::Arm(a) => instance(&cli.instance).and_then(|i| arm::arm(&i, &a, out)),
        Command::Dash { control, ascii, window } => instance(&cli.instance).and_then(|instance| {
            let opts = vsj_dash::Options {
                instance,
                control,
                ascii: ascii || vsj_dash::env_wants_ascii(),
                window_s: window,
            };
            vsj_dash::run(&opts).map_err(anyhow::Error::from)
        }),
        Command::Bench(BenchCommand::Loop(mut a)) => {
            a.launch = args::resolve_config(&a.launch);
            vsj_bench::loop_bench::run(&rig, &a, out.json).map_err(anyhow::Error::from)
        }
        Command::Bench(BenchCommand::Ipc(mut a)) => {
            a.instance = a.instance.or(cli.instance.clone());
            vsj_bench::ipc::run(&a, out.json).map_err(anyhow::Error::from)
        }
        Command::Check(a) => vsj_bench::check::run(&a, out.json).map_err(anyhow::Error::from),
        Command::Setpoint(a) => instance(&cli.instance).and_then(|i| setpoint::setpoint(&i, &a, out)),
        Command::Identify(c) => instance(&cli.instance).and_then(|i| identify::identify(&rig, &i, &c, out)),
        Command::Calibrate(a) => instance(&cli.instance).and_then(|i| identify::calibrate(&rig, &i, &a, out)),
        Command::RigCheck(a) => rig_check::rig_check(&rig, &cli.instance, &a, out),
        Command::Export(c) => export::export(&c, out),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line: the chain of causes, most specific last.
            eprintln!("error: {}", format!("{e:#}").replace('\n', " "));
            ExitCode::FAILURE
        }
    }
}
