//! What `vsj bench loop` reads of the host (`/proc`), and its progress bar.

use std::io::IsTerminal as _;

use vsj_bus::Instance;

/// A process's CPU time at the start of the measured window: name, pid, clock ticks.
pub(super) type CpuMark = (String, u32, u64);

/// CPU time (user + system) of `pid` in clock ticks.
pub(super) fn cpu_ticks(pid: u32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let rest = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    Some(f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?)
}

/// Clock ticks per second (`getconf CLK_TCK`; 100 on Linux).
pub(super) const CLK_TCK: f64 = 100.0;

/// Steal time of each CPU so far, clock ticks (`/proc/stat`).
pub(super) fn steal_ticks() -> Option<Vec<u64>> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let v: Vec<u64> = stat
        .lines()
        .filter(|l| l.starts_with("cpu") && l.as_bytes().get(3).is_some_and(u8::is_ascii_digit))
        .filter_map(|l| l.split_whitespace().nth(8)?.parse().ok())
        .collect();
    (!v.is_empty()).then_some(v)
}

/// Groups missed cycles into runs.
#[derive(Debug, Default)]
pub(super) struct MissRuns {
    /// Runs so far.
    pub runs: u64,
    /// The longest run, cycles from its first miss to its last.
    pub longest: u64,
    current: Option<(u64, u64)>,
}

impl MissRuns {
    /// Misses at most this many cycles apart belong to one run.
    const JOIN: u64 = 10;

    /// A missed deadline in cycle `seq`.
    pub(super) fn note(&mut self, seq: u64) {
        match &mut self.current {
            Some((first, last)) if seq <= *last + Self::JOIN => {
                *last = seq;
                self.longest = self.longest.max(*last - *first + 1);
            }
            _ => {
                self.runs += 1;
                self.current = Some((seq, seq));
                self.longest = self.longest.max(1);
            }
        }
    }
}

/// The 1-minute load average (`/proc/loadavg`).
pub(super) fn load_average() -> Option<f64> {
    std::fs::read_to_string("/proc/loadavg")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

/// A progress bar on a terminal (stderr); nothing otherwise.
pub(super) struct Progress {
    bar: Option<indicatif::ProgressBar>,
    run_seconds: f64,
}

impl Progress {
    /// For `runs` runs of `run_seconds` s each.
    pub(super) fn new(runs: usize, run_seconds: f64) -> Progress {
        let bar = std::io::stderr().is_terminal().then(|| {
            let total = (runs as f64 * run_seconds * 10.0).round() as u64;
            let bar = indicatif::ProgressBar::new(total.max(1));
            bar.set_style(
                indicatif::ProgressStyle::with_template("{spinner} [{elapsed_precise}] {bar:40} {msg}")
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
            );
            bar
        });
        Progress { bar, run_seconds }
    }

    /// Run `index` (from 0) starts.
    pub(super) fn start(&self, index: usize, label: &str, instance: &Instance) {
        match &self.bar {
            Some(b) => b.set_message(format!("run {}: {label} (instance {instance})", index + 1)),
            None => eprintln!("vsj bench loop: run {}: {label}, instance {instance}", index + 1),
        }
    }

    /// Run `index` is `seconds_into_run` s old.
    pub(super) fn set(&self, index: usize, seconds_into_run: f64) {
        if let Some(b) = &self.bar {
            let t = index as f64 * self.run_seconds + seconds_into_run.min(self.run_seconds);
            b.set_position((t * 10.0).round() as u64);
        }
    }

    /// Runs `f` (which prints) with the bar hidden.
    pub(super) fn suspend(&self, f: impl FnOnce()) {
        match &self.bar {
            Some(b) => b.suspend(f),
            None => f(),
        }
    }

    /// Removes the bar.
    pub(super) fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::MissRuns;

    #[test]
    fn misses_close_together_are_one_run() {
        let mut m = MissRuns::default();
        for seq in [100, 105, 115, 200, 500, 501] {
            m.note(seq);
        }
        assert_eq!(m.runs, 3);
        assert_eq!(m.longest, 16);
    }
}
