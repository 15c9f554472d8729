//! `vsj-dash`: the terminal dashboard of a running vsj stack.

use clap::Parser;

/// Watch a running vsj stack: joint angle and setpoint, stiffness estimates, motors,
/// loop health, serial link, processes and events. Read-only unless `--control`.
///
/// Keys: q quit, p pause the charts; with --control also Left/Right joint angle -/+5
/// deg, Up/Down stiffness +/-0.5 N m/rad, Enter send, a auto-send, s swap controllers.
#[derive(Debug, Parser)]
#[command(name = "vsj-dash", version, about, long_about)]
struct Args {
    /// Instance to attach to [env: VSJ_INSTANCE] [default: default].
    #[arg(long, value_name = "NAME")]
    instance: Option<String>,
    /// Let keys change the setpoint and start a controller swap.
    #[arg(long)]
    control: bool,
    /// Plain ASCII only (default when TERM is dumb/linux or the locale is not UTF-8).
    #[arg(long, conflicts_with = "unicode")]
    ascii: bool,
    /// Unicode borders and Braille charts even where ASCII would be chosen.
    #[arg(long)]
    unicode: bool,
    /// Chart time window, s.
    #[arg(long, value_name = "SECONDS", default_value_t = 10.0)]
    window: f64,
}

fn main() -> std::process::ExitCode {
    let a = Args::parse();
    let instance = match vsj_bus::Instance::from_env_or(a.instance.as_deref()) {
        Ok(i) => i,
        Err(e) => {
            eprintln!("error: --instance: {e}");
            return std::process::ExitCode::FAILURE;
        }
    };
    let opts = vsj_dash::Options {
        instance,
        control: a.control,
        ascii: a.ascii || (!a.unicode && vsj_dash::env_wants_ascii()),
        window_s: a.window,
    };
    match vsj_dash::run(&opts) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
