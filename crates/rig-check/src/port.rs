//! The serial port: open it, hand every sensor frame to the [`Script`], write what it
//! returns. No decisions are made here.

use std::io::ErrorKind;
use std::path::Path;
use std::time::{Duration, Instant};

use serial2::SerialPort;
use vsj_wire::{DecodeCounters, Decoder, Frame};

use crate::record::Recording;
use crate::report::Report;
use crate::rules;
use crate::script::{CheckConfig, ConfigError, Script};

/// How long the check waits for sensor frames, at the start and between frames.
pub const NO_FRAMES_LIMIT: Duration = Duration::from_secs(2);
/// The longest a whole session may take (it normally takes about 2 s).
pub const SESSION_LIMIT: Duration = Duration::from_secs(60);
/// How long one read blocks.
const READ_TIMEOUT: Duration = Duration::from_millis(10);
/// How long one write may block.
const WRITE_TIMEOUT: Duration = Duration::from_millis(100);

/// Why the check could not be run (a rig that fails rules is not an error: see
/// [`Report::passed`]).
#[derive(Debug, thiserror::Error)]
pub enum CheckError {
    /// The settings are unusable.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The port could not be opened or set up.
    #[error("cannot open {port} at {baud} baud: {source}")]
    Open {
        /// The port.
        port: String,
        /// The line rate asked for.
        baud: u32,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// No sensor frame arrived in time.
    #[error(
        "no sensor frame from {port} within {} s ({bytes} bytes received, {runs} runs rejected){hint}",
        waited.as_secs_f64()
    )]
    NoFrames {
        /// The port.
        port: String,
        /// How long the check waited.
        waited: Duration,
        /// Bytes received meanwhile.
        bytes: u64,
        /// Runs the decoder rejected meanwhile.
        runs: u64,
        /// What that suggests (wrong baud rate, rig not running).
        hint: &'static str,
    },
    /// Sensor frames stopped arriving during the check.
    #[error("{port} stopped sending sensor frames for {} s after {frames} frames", waited.as_secs_f64())]
    Stalled {
        /// The port.
        port: String,
        /// How long it has been silent.
        waited: Duration,
        /// Frames received before.
        frames: usize,
    },
    /// The port closed (the rig or its adapter went away).
    #[error("{port} was closed by the other end after {frames} frames")]
    Closed {
        /// The port.
        port: String,
        /// Frames received before.
        frames: usize,
    },
    /// Reading or writing failed.
    #[error("{what} {port}: {source}")]
    Io {
        /// `reading` or `writing to`.
        what: &'static str,
        /// The port.
        port: String,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The session did not end in time.
    #[error("the check of {port} did not finish within {} s", SESSION_LIMIT.as_secs())]
    Timeout {
        /// The port.
        port: String,
    },
}

/// A finished check: the verdicts, and what they were judged from.
#[derive(Debug, Clone)]
pub struct Checked {
    /// One verdict per rule.
    pub report: Report,
    /// Every frame received and command sent.
    pub recording: Recording,
}

/// Runs the whole check on the port at `path` (a serial device or a pty), opened at
/// `baud` (8N1, raw), and judges the rules.
///
/// # Errors
/// [`CheckError`] if the settings are unusable, the port cannot be opened, no frames
/// arrive, or the port fails. The motors are left off: if the session ends early after
/// a command was sent, a disable goes out before the error is returned.
pub fn run(path: &Path, baud: u32, cfg: CheckConfig) -> Result<Checked, CheckError> {
    cfg.validate()?;
    let name = path.display().to_string();
    let mut port = SerialPort::open(path, baud).map_err(|source| CheckError::Open {
        port: name.clone(),
        baud,
        source,
    })?;
    let setup = |port: &mut SerialPort| -> std::io::Result<()> {
        port.set_read_timeout(READ_TIMEOUT)?;
        port.set_write_timeout(WRITE_TIMEOUT)?;
        // What waited in the input is old: the check times what it receives.
        port.discard_input_buffer()
    };
    setup(&mut port).map_err(|source| CheckError::Open {
        port: name.clone(),
        baud,
        source,
    })?;
    tracing::info!("rig-check on {name} at {baud} baud, expecting {} Hz", cfg.rate_hz);
    let mut script = Script::new(cfg);
    let t0 = Instant::now();
    let result = session(&port, &name, &mut script, t0);
    if result.is_err() && script.has_sent() {
        let stop = script.safe_stop();
        if !stop.is_empty()
            && let Err(e) = port.write_all(stop)
        {
            tracing::warn!("could not send the final disable to {name}: {e}");
        }
    }
    result?;
    let recording = script.into_recording(elapsed_ns(t0));
    Ok(Checked {
        report: rules::report(&recording, &cfg, &name),
        recording,
    })
}

fn elapsed_ns(t0: Instant) -> u64 {
    u64::try_from(t0.elapsed().as_nanos()).unwrap_or(u64::MAX)
}

/// `now - base`, field by field.
fn counters_since(base: &DecodeCounters, now: &DecodeCounters) -> DecodeCounters {
    DecodeCounters {
        frames_ok: now.frames_ok.saturating_sub(base.frames_ok),
        garbage: now.garbage.saturating_sub(base.garbage),
        truncated: now.truncated.saturating_sub(base.truncated),
        crc_errors: now.crc_errors.saturating_sub(base.crc_errors),
        unknown_version: now.unknown_version.saturating_sub(base.unknown_version),
        unknown_type: now.unknown_type.saturating_sub(base.unknown_type),
        body_errors: now.body_errors.saturating_sub(base.body_errors),
        resyncs: now.resyncs.saturating_sub(base.resyncs),
    }
}

/// Reads until the script is done, feeding it every frame and writing its answers.
fn session(port: &SerialPort, name: &str, script: &mut Script, t0: Instant) -> Result<(), CheckError> {
    let mut decoder = Decoder::new();
    // Counters at the first good frame: a partial frame before it is not the rig's fault.
    let mut base: Option<DecodeCounters> = None;
    let mut buf = [0u8; 1024];
    let mut bytes = 0u64;
    let mut last_frame = Instant::now();
    while !script.is_done() {
        let n = match port.read(&mut buf) {
            Ok(0) => {
                return Err(CheckError::Closed {
                    port: name.to_owned(),
                    frames: script.recording().frames.len(),
                });
            }
            Ok(n) => n,
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::TimedOut | ErrorKind::WouldBlock | ErrorKind::Interrupted
                ) =>
            {
                0
            }
            Err(source) => {
                return Err(CheckError::Io {
                    what: "reading",
                    port: name.to_owned(),
                    source,
                });
            }
        };
        let host_ns = elapsed_ns(t0);
        bytes += n as u64;
        for &byte in buf.get(..n).unwrap_or(&[]) {
            match decoder.feed(byte) {
                Some(Ok(Frame::Sensor { header, body })) => {
                    last_frame = Instant::now();
                    let base = *base.get_or_insert_with(|| decoder.counters());
                    script.set_counters(counters_since(&base, &decoder.counters()));
                    let out = script.on_sensor(header, body, host_ns);
                    if !out.is_empty() {
                        port.write_all(out).map_err(|source| CheckError::Io {
                            what: "writing to",
                            port: name.to_owned(),
                            source,
                        })?;
                    }
                }
                Some(Ok(Frame::Command { .. })) => script.on_foreign_frame(),
                Some(Err(_)) | None => {}
            }
        }
        if let Some(base) = base {
            script.set_counters(counters_since(&base, &decoder.counters()));
        }
        let frames = script.recording().frames.len();
        if last_frame.elapsed() > NO_FRAMES_LIMIT {
            return Err(if frames == 0 {
                let runs = decoder.counters().rejected();
                CheckError::NoFrames {
                    port: name.to_owned(),
                    waited: NO_FRAMES_LIMIT,
                    bytes,
                    runs,
                    hint: if bytes == 0 {
                        ": is the rig running and connected to this port?"
                    } else {
                        ": bytes but no frames; is the baud rate right?"
                    },
                }
            } else {
                CheckError::Stalled {
                    port: name.to_owned(),
                    waited: NO_FRAMES_LIMIT,
                    frames,
                }
            });
        }
        if t0.elapsed() > SESSION_LIMIT {
            return Err(CheckError::Timeout { port: name.to_owned() });
        }
    }
    Ok(())
}
