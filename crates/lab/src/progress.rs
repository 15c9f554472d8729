//! Progress of an experiment on stderr: a bar on a terminal, a line a second otherwise.

use std::io::{IsTerminal as _, Write as _};
use std::time::{Duration, Instant};

/// One experiment's progress line.
pub(crate) struct Progress {
    label: String,
    tty: bool,
    fraction: f64,
    last_draw: Option<Instant>,
    drawn: bool,
}

impl Progress {
    pub(crate) fn new(label: impl Into<String>) -> Progress {
        Progress {
            label: label.into(),
            tty: std::io::stderr().is_terminal(),
            fraction: 0.0,
            last_draw: None,
            drawn: false,
        }
    }

    pub(crate) fn set(&mut self, fraction: f64, status: &str) {
        self.fraction = fraction.clamp(0.0, 1.0);
        self.tick(status);
    }

    /// Redraws at most 10 times a second on a terminal, once a second otherwise.
    pub(crate) fn tick(&mut self, status: &str) {
        let every = if self.tty {
            Duration::from_millis(100)
        } else {
            Duration::from_secs(1)
        };
        if self.last_draw.is_some_and(|t| t.elapsed() < every) {
            return;
        }
        self.last_draw = Some(Instant::now());
        let pct = (self.fraction * 100.0).round();
        let mut err = std::io::stderr().lock();
        if self.tty {
            let filled = (self.fraction * 30.0).round() as usize;
            let bar: String = "#".repeat(filled) + &"-".repeat(30 - filled.min(30));
            let _ = write!(err, "\r\x1b[2K{} [{bar}] {pct:3}% {status}", self.label);
            let _ = err.flush();
            self.drawn = true;
        } else {
            let _ = writeln!(err, "{}: {pct:3}% {status}", self.label);
        }
    }

    /// A line of its own (clears the bar first).
    pub(crate) fn note(&mut self, msg: &str) {
        let mut err = std::io::stderr().lock();
        if self.drawn {
            let _ = write!(err, "\r\x1b[2K");
            self.drawn = false;
        }
        let _ = writeln!(err, "{}: {msg}", self.label);
        self.last_draw = None;
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        if self.drawn {
            let _ = write!(std::io::stderr(), "\r\x1b[2K");
        }
    }
}
