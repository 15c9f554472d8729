//! The rules, their verdicts and the report: one line per rule, or one JSON object.

use std::fmt;

use serde::Serialize;

/// One rule of the conformance check, with the section of `docs/protocol.md` it checks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Rule {
    /// Every run on the line decodes into a sensor frame: valid COBS, CRC, version 1,
    /// type 1, 28-byte body.
    Frames,
    /// The reserved status bits (11..31) are sent as 0.
    ReservedBits,
    /// The frame rate, on the rig's clock and on the host's, is the expected one.
    Rate,
    /// `seq` counts +1 per frame with no gap and `time_us` advances by one period.
    Sequence,
    /// With no commands the rig reports DISARMED, motors off.
    DisarmedWhenUnanswered,
    /// A rejected received frame is reported once with RX_ERROR.
    RxError,
    /// Enables are refused while disarmed (COMMAND_REJECTED), and a disable answering a
    /// frame before the disarm frame, or one not sent yet, does not re-arm.
    EnableRefusedWhileDisarmed,
    /// A disable answering a DISARMED frame re-arms from the next frame on, and an
    /// enable answering the first armed frame is applied.
    ArmHandshake,
    /// `last_command_seq` echoes the header seq of the last applied command.
    LastCommandSeq,
    /// A command answering an older frame than the last applied one, or a frame not sent
    /// yet, is ignored: not applied, flagged COMMAND_REJECTED, and a stream of them does
    /// not keep the watchdog from expiring.
    OutOfOrderIgnored,
    /// Without commands an armed rig disarms (WATCHDOG_TRIPPED) no earlier than 50 ms and
    /// no later than 50 ms + one period after the last one; and never sooner while
    /// commands flow.
    Watchdog,
}

impl Rule {
    /// Every rule, in the order the report lists them.
    pub const ALL: [Rule; 11] = [
        Rule::Frames,
        Rule::ReservedBits,
        Rule::Rate,
        Rule::Sequence,
        Rule::DisarmedWhenUnanswered,
        Rule::RxError,
        Rule::EnableRefusedWhileDisarmed,
        Rule::ArmHandshake,
        Rule::LastCommandSeq,
        Rule::OutOfOrderIgnored,
        Rule::Watchdog,
    ];

    /// The rule's name as printed (kebab-case).
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            Rule::Frames => "frames",
            Rule::ReservedBits => "reserved-bits",
            Rule::Rate => "rate",
            Rule::Sequence => "sequence",
            Rule::DisarmedWhenUnanswered => "disarmed-when-unanswered",
            Rule::RxError => "rx-error",
            Rule::EnableRefusedWhileDisarmed => "enable-refused-while-disarmed",
            Rule::ArmHandshake => "arm-handshake",
            Rule::LastCommandSeq => "last-command-seq",
            Rule::OutOfOrderIgnored => "out-of-order-ignored",
            Rule::Watchdog => "watchdog",
        }
    }

    /// The sections of `docs/protocol.md` the rule checks.
    #[must_use]
    pub const fn section(self) -> &'static str {
        match self {
            Rule::Frames => "§2-§7, §9",
            Rule::ReservedBits => "§10, §13",
            Rule::Rate => "§11",
            Rule::Sequence => "§4, §5, §11",
            Rule::DisarmedWhenUnanswered | Rule::Watchdog | Rule::ArmHandshake => "§12",
            Rule::RxError => "§9, §10",
            Rule::EnableRefusedWhileDisarmed => "§10, §12",
            Rule::LastCommandSeq => "§5, §11",
            Rule::OutOfOrderIgnored => "§11",
        }
    }
}

impl fmt::Display for Rule {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A rule's outcome.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Verdict {
    /// The rig behaved as the protocol requires.
    Pass,
    /// The rig did not.
    Fail,
    /// The rule could not be exercised (the detail says why).
    Skip,
}

impl Verdict {
    /// `PASS`, `FAIL` or `SKIP`.
    #[must_use]
    pub const fn label(self) -> &'static str {
        match self {
            Verdict::Pass => "PASS",
            Verdict::Fail => "FAIL",
            Verdict::Skip => "SKIP",
        }
    }
}

/// One rule's verdict and what was measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RuleResult {
    /// The rule.
    pub rule: Rule,
    /// Its section(s) of `docs/protocol.md`.
    pub section: &'static str,
    /// The outcome.
    pub verdict: Verdict,
    /// What was measured, e.g. "rig clock 1000.0 Hz, host clock 999.9 Hz (expected 1000 +-2 %)".
    pub detail: String,
}

impl RuleResult {
    /// A result for `rule`.
    #[must_use]
    pub fn new(rule: Rule, verdict: Verdict, detail: impl Into<String>) -> RuleResult {
        RuleResult {
            rule,
            section: rule.section(),
            verdict,
            detail: detail.into(),
        }
    }

    /// Pass if `ok`, else fail.
    #[must_use]
    pub fn check(rule: Rule, ok: bool, detail: impl Into<String>) -> RuleResult {
        RuleResult::new(rule, if ok { Verdict::Pass } else { Verdict::Fail }, detail)
    }
}

/// The whole check: one result per rule, in [`Rule::ALL`] order.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    /// The port checked.
    pub port: String,
    /// The expected frame rate, Hz.
    pub expected_rate_hz: f64,
    /// Sensor frames received.
    pub frames: usize,
    /// Length of the session on the host's clock, s.
    pub duration_s: f64,
    /// Whether no rule failed.
    pub passed: bool,
    /// One result per rule.
    pub rules: Vec<RuleResult>,
}

impl Report {
    /// The results of the rules that failed.
    pub fn failures(&self) -> impl Iterator<Item = &RuleResult> {
        self.rules.iter().filter(|r| r.verdict == Verdict::Fail)
    }

    /// The result of `rule`, if it was evaluated.
    #[must_use]
    pub fn result(&self, rule: Rule) -> Option<&RuleResult> {
        self.rules.iter().find(|r| r.rule == rule)
    }

    /// How many rules got `verdict`.
    #[must_use]
    pub fn count(&self, verdict: Verdict) -> usize {
        self.rules.iter().filter(|r| r.verdict == verdict).count()
    }
}

impl fmt::Display for Report {
    /// One line per rule (`PASS  rate  §11  rig clock ...`), then a summary line.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let name_width = self.rules.iter().map(|r| r.rule.name().len()).max().unwrap_or(0);
        let section_width = self.rules.iter().map(|r| r.section.chars().count()).max().unwrap_or(0);
        for r in &self.rules {
            writeln!(
                f,
                "{}  {:<name_width$}  {:<section_width$}  {}",
                r.verdict.label(),
                r.rule.name(),
                r.section,
                r.detail
            )?;
        }
        writeln!(
            f,
            "{}: {} rules, {} pass, {} fail, {} skip ({} frames in {:.1} s)",
            self.port,
            self.rules.len(),
            self.count(Verdict::Pass),
            self.count(Verdict::Fail),
            self.count(Verdict::Skip),
            self.frames,
            self.duration_s
        )
    }
}
