//! `vsj fault`: inject one fault into the rig simulator of an instance (a failed sensor,
//! the E-stop, a restart), to rehearse and test how the stack reacts.

use std::time::Duration;

use anyhow::{Context as _, bail};
use clap::{ArgGroup, Args, ValueEnum};
use serde::Serialize;
use vsj_bus::{Bus, Instance, SimFault, WaitOutcome};

use crate::args::Output;

/// How long the request stays published after it reached the simulator's subscriber.
const LINGER: Duration = Duration::from_millis(300);

#[derive(Debug, Args)]
#[command(group(ArgGroup::new("fault").required(true).args(["sensor_ms", "estop", "restart"])))]
pub struct FaultArgs {
    /// A sensor fault for this long, ms: the rig flags SENSOR_FAULT and reports a bogus
    /// encoder_a of 0 counts (0.001 to 60000 ms).
    #[arg(long, value_name = "MS", value_parser = parse_sensor_ms)]
    sensor_ms: Option<f64>,
    /// Press or release the E-stop. Pressed: motors off, DISARMED and ESTOP while
    /// pressed. Released: ESTOP clears, the rig stays DISARMED until re-armed.
    #[arg(long, value_enum, value_name = "ACTION")]
    estop: Option<EstopAction>,
    /// Power-cycle the rig: seq and rig clock restart at 0, the firmware starts disarmed,
    /// the joint stays where it is.
    #[arg(long)]
    restart: bool,
    /// How long to wait for the simulator to take the request, s.
    #[arg(long, default_value_t = 2.0)]
    timeout: f64,
}

/// What `--estop` does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum EstopAction {
    /// Press the button.
    Press,
    /// Release it.
    Release,
}

fn parse_sensor_ms(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(ms) if (0.001..=60_000.0).contains(&ms) => Ok(ms),
        _ => Err(format!("`{s}` is not a duration in 0.001..=60000 ms")),
    }
}

#[derive(Debug, Serialize)]
struct FaultOut {
    id: u64,
    kind: &'static str,
    duration_us: u64,
    instance: String,
}

/// The request `a` asks for, with request id `id`.
fn request(a: &FaultArgs, id: u64) -> (SimFault, &'static str) {
    let (kind, name, duration_us) = if let Some(ms) = a.sensor_ms {
        // Within 1..=60e6 us by the parser; rounded to whole us.
        (SimFault::SENSOR, "sensor", ((ms * 1000.0).round() as u64).max(1))
    } else if let Some(action) = a.estop {
        match action {
            EstopAction::Press => (SimFault::ESTOP_PRESS, "estop_press", 0),
            EstopAction::Release => (SimFault::ESTOP_RELEASE, "estop_release", 0),
        }
    } else {
        (SimFault::RESTART, "restart", 0)
    };
    (
        SimFault {
            id,
            kind,
            reserved: 0,
            duration_us,
        },
        name,
    )
}

/// Publishes one fault request and waits until the simulator's subscriber has it.
pub fn fault(instance: &Instance, a: &FaultArgs, out: Output) -> anyhow::Result<()> {
    let bus = Bus::open(instance, "vsj-fault").context("cannot open the bus")?;
    let publisher = bus.publisher::<SimFault>().context("cannot publish fault requests")?;
    let (req, kind) = request(a, vsj_bus::monotonic_ns().max(1));
    let timeout = Duration::from_secs_f64(a.timeout.clamp(0.1, 60.0));
    let deadline = std::time::Instant::now() + timeout;
    // Published again until a subscriber takes it (a new publisher connects to the
    // simulator's subscriber within a few ms); the simulator applies each id once.
    loop {
        if publisher.publish(req).context("publishing the fault request")? > 0 {
            // A subscriber loses the samples of a publisher that is gone before it
            // received them: stay until the simulator has looked (every 5 ms of rig
            // time), with a margin for a loaded machine.
            bus.sleep(LINGER);
            break;
        }
        if std::time::Instant::now() >= deadline {
            bail!(
                "no rig simulator is running in instance `{instance}`: nobody took the fault request within {:.1} s \
                 (is the stack up on the simulator? `vsj up`)",
                timeout.as_secs_f64()
            );
        }
        if bus.sleep(Duration::from_millis(20)) == WaitOutcome::Interrupted {
            bail!("interrupted before the simulator took the fault request");
        }
    }
    let v = FaultOut {
        id: req.id,
        kind,
        duration_us: req.duration_us,
        instance: instance.to_string(),
    };
    out.emit(&v, || {
        let what = match kind {
            "sensor" => format!(
                "a sensor fault for {} ms (SENSOR_FAULT, encoder_a = 0)",
                req.duration_us as f64 / 1000.0
            ),
            "estop_press" => "E-stop pressed".into(),
            "estop_release" => "E-stop released".into(),
            _ => "rig restart".into(),
        };
        format!(
            "sent to the rig simulator of instance {instance}: {what} (request {})\n",
            req.id
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(sensor_ms: Option<f64>, estop: Option<EstopAction>, restart: bool) -> FaultArgs {
        FaultArgs {
            sensor_ms,
            estop,
            restart,
            timeout: 2.0,
        }
    }

    #[test]
    fn each_option_makes_its_request() {
        let (r, k) = request(&args(Some(550.0), None, false), 7);
        assert_eq!(
            (r.id, r.kind, r.duration_us, k),
            (7, SimFault::SENSOR, 550_000, "sensor")
        );
        let (r, _) = request(&args(Some(0.001), None, false), 7);
        assert_eq!(r.duration_us, 1);
        let (r, _) = request(&args(None, Some(EstopAction::Press), false), 8);
        assert_eq!(r.kind, SimFault::ESTOP_PRESS);
        let (r, _) = request(&args(None, Some(EstopAction::Release), false), 9);
        assert_eq!(r.kind, SimFault::ESTOP_RELEASE);
        let (r, _) = request(&args(None, None, true), 10);
        assert_eq!((r.kind, r.duration_us), (SimFault::RESTART, 0));
        assert!(parse_sensor_ms("0").is_err());
        assert!(parse_sensor_ms("60001").is_err());
        assert!(parse_sensor_ms("NaN").is_err());
        assert_eq!(parse_sensor_ms(" 550 "), Ok(550.0));
    }
}
