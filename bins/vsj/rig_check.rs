//! `vsj rig-check`: the firmware conformance check (`vsj_rig_check`), run with the stack
//! down against a rig's serial port or the simulator's pty.

use std::path::{Path, PathBuf};

use anyhow::Context as _;

use crate::args::Output;

/// Check a rig's firmware against docs/protocol.md: framing and CRC, rate, sequence,
/// the arm handshake, refusals, out-of-order commands and the watchdog. One line per
/// rule: PASS, FAIL or SKIP, its section, and what was measured. Exits nonzero if a rule
/// fails. Run it with the stack down. It never commands a torque: motors are enabled at
/// 0 N m only.
#[derive(Debug, clap::Args)]
pub struct RigCheckArgs {
    /// The rig's serial device (e.g. /dev/ttyUSB0), a pty, or `sim` for the simulator's
    /// pty link of the instance (/tmp/vsj-run/<instance>/rig.pty).
    #[arg(long, value_name = "DEV")]
    port: String,
    /// The expected sensor frame rate, Hz [default: io.frame_rate_hz of the rig file].
    #[arg(long, value_name = "HZ", value_parser = parse_rate)]
    rate_hz: Option<f64>,
    /// The line rate, baud [default: serial.baud of the rig file].
    #[arg(long, value_name = "BAUD")]
    baud: Option<u32>,
    /// Also write every frame received and command sent to FILE (CSV), to see why a
    /// rule failed.
    #[arg(long, value_name = "FILE")]
    record: Option<PathBuf>,
}

fn parse_rate(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && (1.0..=100_000.0).contains(&v) => Ok(v),
        _ => Err(format!("`{s}` is not a frame rate in 1..=100000 Hz")),
    }
}

/// Runs the check and prints the report; an error if a rule failed.
pub fn rig_check(rig_file: &Path, instance: &Option<String>, args: &RigCheckArgs, out: Output) -> anyhow::Result<()> {
    let rig = match (args.baud, args.rate_hz) {
        (Some(_), Some(_)) => None,
        _ => Some(
            vsj_model::RigParams::load(rig_file)
                .with_context(|| format!("rig file {} (or give --baud and --rate-hz)", rig_file.display()))?,
        ),
    };
    let baud = args
        .baud
        .or(rig.as_ref().map(|r| r.serial.baud))
        .context("no baud rate")?;
    let rate_hz = args
        .rate_hz
        .or(rig.as_ref().map(|r| r.io.frame_rate_hz))
        .context("no frame rate")?;
    let port = if args.port == vsj_nodes::SIM_PORT {
        vsj_nodes::sim_pty_link(&crate::instance(instance)?)
    } else {
        PathBuf::from(&args.port)
    };
    let cfg = vsj_rig_check::CheckConfig::with_rate(rate_hz);
    let vsj_rig_check::Checked { report, recording } = vsj_rig_check::run(&port, baud, cfg)?;
    if let Some(file) = &args.record {
        std::fs::write(file, recording.to_csv()).with_context(|| format!("writing {}", file.display()))?;
    }
    out.emit(&report, || report.to_string())?;
    let failed: Vec<&str> = report.failures().map(|r| r.rule.name()).collect();
    anyhow::ensure!(
        failed.is_empty(),
        "{} of {} rules failed on {}: {}",
        failed.len(),
        report.rules.len(),
        port.display(),
        failed.join(", ")
    );
    Ok(())
}
