//! `vsj swap`: replace a running controller make-before-break, through the launcher.

use std::time::{Duration, Instant};

use anyhow::{Context as _, bail};
use clap::Args;
use serde::Serialize;
use vsj_bus::{Bus, Instance, SwapRequest, SwapStatus, WaitOutcome, monotonic_ns};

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
    let id = monotonic_ns().max(1);
    let request = if a.command.is_empty() {
        let gains = match &a.gains {
            Some(g) => Some(
                std::path::absolute(g)
                    .with_context(|| format!("gains file {}", g.display()))?
                    .display()
                    .to_string(),
            ),
            None => None,
        };
        SwapRequest::same_program(id, &a.process, gains.as_deref())
    } else {
        let mut argv = a.command.clone();
        if let Some(bin) = argv.first_mut() {
            // A relative program path is resolved here, where the user typed it.
            if bin.contains('/') {
                *bin = std::path::absolute(&*bin)?.display().to_string();
            }
        }
        SwapRequest::command(id, &a.process, &argv)
    }
    .context("the process name or the command is too long for a swap request")?;
    let bus = Bus::open(instance, "vsj-swap").context("cannot open the bus")?;
    let status = bus.subscriber::<SwapStatus>()?;
    let publisher = bus.publisher::<SwapRequest>()?;
    let deadline = Instant::now() + Duration::from_secs_f64(a.timeout.clamp(1.0, 600.0));
    let mut sent = false;
    loop {
        if !sent {
            sent = publisher.publish(request)? > 0;
        }
        let mut last = None;
        status.drain(|s| {
            if s.request_id == id {
                last = Some(s);
            }
        })?;
        if let Some(s) = last {
            match s.stage {
                SwapStatus::DONE => {
                    let v = SwapOut {
                        process: a.process.clone(),
                        new_controller_id: s.new_controller_id,
                        new_pid: s.new_pid,
                        old_pid: s.old_pid,
                        switched_at_seq: s.switched_at_seq,
                        message: s.message_str().to_string(),
                    };
                    return out.emit(&v, || format!("swapped {}: {}\n", a.process, v.message));
                }
                SwapStatus::FAILED => bail!("swap of {} failed: {}", a.process, s.message_str()),
                _ => tracing::debug!("swap: {}", s.message_str()),
            }
        }
        if Instant::now() >= deadline {
            if sent {
                bail!("the launcher did not finish the swap within {:.0} s", a.timeout);
            }
            bail!("no launcher is running instance `{instance}` (start the stack with `vsj up`)");
        }
        if bus.sleep(Duration::from_millis(5)) == WaitOutcome::Interrupted {
            bail!("interrupted (the launcher finishes or abandons the swap on its own)");
        }
    }
}
