//! `vsj swap`: replace a running controller make-before-break, through the launcher.

use std::time::Duration;

use anyhow::{Context as _, bail};
use clap::Args;
use serde::Serialize;
use vsj_bus::client::{ClientError, SwapClient};
use vsj_bus::{Bus, Instance, SwapRequest, SwapStatus};

use crate::args::Output;

#[derive(Debug, Args)]
pub struct SwapArgs {
    /// The controller process of the launch file to replace (e.g. `pid`).
    process: String,
    /// Restart the same program with this gains file.
    #[arg(long, value_name = "FILE", conflicts_with = "command")]
    gains: Option<std::path::PathBuf>,
    /// How long to wait for the swap to finish, s.
    #[arg(long, default_value_t = 20.0)]
    timeout: f64,
    /// Your own controller instead: the program and its arguments, after `--`.
    #[arg(last = true, value_name = "COMMAND")]
    command: Vec<String>,
}

#[derive(Serialize)]
struct SwapOut {
    process: String,
    new_controller_id: u64,
    new_pid: u32,
    old_pid: u32,
    switched_at_seq: u64,
    message: String,
}

pub fn swap(instance: &Instance, a: &SwapArgs, out: Output) -> anyhow::Result<()> {
    let bus = Bus::open(instance, "vsj-swap").context("cannot open the bus")?;
    let client = SwapClient::new(&bus)?;
    let timeout = Duration::from_secs_f64(a.timeout.clamp(1.0, 600.0));
    let progress = |s: &SwapStatus| tracing::debug!("swap: {}", s.message_str());
    let result = if a.command.is_empty() {
        let gains = match &a.gains {
            Some(g) => Some(
                std::path::absolute(g)
                    .with_context(|| format!("gains file {}", g.display()))?
                    .display()
                    .to_string(),
            ),
            None => None,
        };
        client.same_program(&a.process, gains.as_deref(), timeout, progress)
    } else {
        let mut argv = a.command.clone();
        if let Some(bin) = argv.first_mut() {
            // A relative program path is resolved here, where the user typed it.
            if bin.contains('/') {
                *bin = std::path::absolute(&*bin)?.display().to_string();
            }
        }
        let request = SwapRequest::command(SwapClient::fresh_id(), &a.process, &argv)
            .context("the process name or the command is too long for a swap request")?;
        client.swap(request, timeout, progress)
    };
    let s = match result {
        Ok(s) => s,
        Err(ClientError::Failed(why)) => bail!("swap of {} failed: {why}", a.process),
        Err(ClientError::Interrupted { .. }) => {
            bail!("interrupted (the launcher finishes or abandons the swap on its own)")
        }
        Err(e) => return Err(e.into()),
    };
    let v = SwapOut {
        process: a.process.clone(),
        new_controller_id: s.new_controller_id,
        new_pid: s.new_pid,
        old_pid: s.old_pid,
        switched_at_seq: s.switched_at_seq,
        message: s.message_str().to_string(),
    };
    out.emit(&v, || format!("swapped {}: {}\n", a.process, v.message))
}
