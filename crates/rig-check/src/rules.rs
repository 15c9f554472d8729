//! The rules, judged from a [`Recording`]: pure functions of what was received, when,
//! and what was sent.

use vsj_wire::StatusFlags;

use crate::record::{FrameRec, Purpose, Recording};
use crate::report::{Report, Rule, RuleResult, Verdict};
use crate::script::CheckConfig;

/// Judges every rule of [`Rule::ALL`] from `rec`, for a rig expected to behave as
/// `cfg` says, and names the port in the report.
#[must_use]
pub fn report(rec: &Recording, cfg: &CheckConfig, port: &str) -> Report {
    let rules = evaluate(rec, cfg);
    Report {
        port: port.to_owned(),
        expected_rate_hz: cfg.rate_hz,
        frames: rec.frames.len(),
        duration_s: ns_to_s(rec.end_ns),
        passed: rules.iter().all(|r| r.verdict != Verdict::Fail),
        rules,
    }
}

/// Judges every rule of [`Rule::ALL`], in that order.
#[must_use]
pub fn evaluate(rec: &Recording, cfg: &CheckConfig) -> Vec<RuleResult> {
    Rule::ALL.iter().map(|&rule| judge(rule, rec, cfg)).collect()
}

/// Judges one rule.
#[must_use]
pub fn judge(rule: Rule, rec: &Recording, cfg: &CheckConfig) -> RuleResult {
    match rule {
        Rule::Frames => frames(rec),
        Rule::ReservedBits => reserved_bits(rec),
        Rule::Rate => rate(rec, cfg),
        Rule::Sequence => sequence(rec),
        Rule::DisarmedWhenUnanswered => disarmed_when_unanswered(rec, cfg),
        Rule::RxError => rx_error(rec),
        Rule::EnableRefusedWhileDisarmed => enable_refused(rec),
        Rule::ArmHandshake => arm_handshake(rec),
        Rule::LastCommandSeq => last_command_seq(rec),
        Rule::OutOfOrderIgnored => out_of_order(rec, cfg),
        Rule::Watchdog => watchdog(rec, cfg),
    }
}

#[allow(clippy::cast_precision_loss)]
fn ns_to_s(ns: u64) -> f64 {
    ns as f64 * 1e-9
}

#[allow(clippy::cast_precision_loss)]
fn us_to_ms(us: u64) -> f64 {
    us as f64 * 1e-3
}

/// Rig time from frame `a` to frame `b`, us (0 if it went backwards).
fn rig_us(a: &FrameRec, b: &FrameRec) -> u64 {
    b.header.time_us.saturating_sub(a.header.time_us)
}

/// Frames `b` is after `a` by seq (serial arithmetic; negative if before).
fn seq_diff(a: u32, b: u32) -> i64 {
    i64::from(b.wrapping_sub(a).cast_signed())
}

/// A status word as flag names (`DISARMED|WATCHDOG_TRIPPED`), `-` if empty.
fn names(s: StatusFlags) -> String {
    let mut out: Vec<String> = s.names().map(str::to_owned).collect();
    if s.reserved_bits() != 0 {
        out.push(format!("{:#x}", s.reserved_bits()));
    }
    if out.is_empty() { "-".to_owned() } else { out.join("|") }
}

/// A rate for printing: no decimals when it is a whole number.
fn hz(v: f64) -> String {
    if v.fract() == 0.0 {
        format!("{v:.0}")
    } else {
        format!("{v}")
    }
}

/// The rig's frame period: the median `time_us` step between frames one seq apart, us.
#[must_use]
pub fn median_period_us(frames: &[FrameRec]) -> Option<u64> {
    let mut dts: Vec<u64> = frames
        .windows(2)
        .filter_map(|w| match w {
            [a, b] if b.header.seq.wrapping_sub(a.header.seq) == 1 && b.header.time_us > a.header.time_us => {
                Some(b.header.time_us - a.header.time_us)
            }
            _ => None,
        })
        .collect();
    dts.sort_unstable();
    dts.get(dts.len() / 2).copied()
}

fn frames(rec: &Recording) -> RuleResult {
    let c = rec.counters;
    let n = rec.frames.len();
    if n == 0 {
        return RuleResult::new(Rule::Frames, Verdict::Fail, "no sensor frame decoded");
    }
    let span = match (rec.frames.first(), rec.frames.last()) {
        (Some(a), Some(b)) => us_to_ms(rig_us(a, b)) * 1e-3,
        _ => 0.0,
    };
    let rejected = c.rejected();
    let foreign = if rec.foreign_frames > 0 {
        format!(", {} command frames (type 2) from the rig", rec.foreign_frames)
    } else {
        String::new()
    };
    RuleResult::check(
        Rule::Frames,
        rejected == 0 && rec.foreign_frames == 0,
        format!(
            "{n} sensor frames over {span:.2} s, {rejected} runs rejected (COBS {}, short {}, CRC {}, version {}, \
             type {}, body {}){foreign}",
            c.garbage, c.truncated, c.crc_errors, c.unknown_version, c.unknown_type, c.body_errors
        ),
    )
}

fn reserved_bits(rec: &Recording) -> RuleResult {
    let n = rec.frames.len();
    let bad: Vec<&FrameRec> = rec.frames.iter().filter(|f| f.status().reserved_bits() != 0).collect();
    match bad.first() {
        _ if n == 0 => RuleResult::new(Rule::ReservedBits, Verdict::Skip, "no frames"),
        None => RuleResult::new(
            Rule::ReservedBits,
            Verdict::Pass,
            format!("bits 11..31 are 0 in all {n} frames"),
        ),
        Some(f) => RuleResult::new(
            Rule::ReservedBits,
            Verdict::Fail,
            format!(
                "reserved bits set in {} of {n} frames (first: seq {}, status {:#010x})",
                bad.len(),
                f.header.seq,
                f.status().bits()
            ),
        ),
    }
}

/// The frame rate on the host's clock, Hz: frames (by seq) per second of arrival time.
/// `None` with fewer than 10 frames or no spread in time.
///
/// A frame arrives some transit delay after it is sent, and a stalled reader or rig only
/// ever adds to it (a burst of late frames). So the rate comes from the *least delayed*
/// frames: a least-squares slope first, then the line through the frame with the
/// smallest residual in the first quarter and the one in the last quarter, refined
/// three times (each refinement removes the drift the previous slope left in the
/// residuals).
#[must_use]
pub fn host_rate_hz(frames: &[FrameRec]) -> Option<f64> {
    let first = frames.first()?;
    if frames.len() < 10 {
        return None;
    }
    // x: frames since the first by seq; y: arrival, s since the first.
    let pts: Vec<(f64, f64)> = frames
        .iter()
        .map(|f| {
            #[allow(clippy::cast_precision_loss)]
            let x = seq_diff(first.header.seq, f.header.seq) as f64;
            (x, ns_to_s(f.host_ns.saturating_sub(first.host_ns)))
        })
        .collect();
    #[allow(clippy::cast_precision_loss)]
    let n = pts.len() as f64;
    let (mx, my) = pts.iter().fold((0.0, 0.0), |(a, b), (x, y)| (a + x / n, b + y / n));
    let (sxy, sxx) = pts.iter().fold((0.0, 0.0), |(a, b), (x, y)| {
        (a + (x - mx) * (y - my), b + (x - mx) * (x - mx))
    });
    if sxx <= 0.0 || sxy <= 0.0 {
        return None;
    }
    let mut slope = sxy / sxx; // s per frame
    let quarter = pts.len() / 4;
    let least_delayed = |part: &[(f64, f64)], slope: f64| {
        part.iter()
            .copied()
            .min_by(|a, b| (a.1 - slope * a.0).total_cmp(&(b.1 - slope * b.0)))
    };
    for _ in 0..3 {
        let early = pts.get(..quarter).and_then(|p| least_delayed(p, slope));
        let late = pts.get(pts.len() - quarter..).and_then(|p| least_delayed(p, slope));
        match (early, late) {
            (Some((x1, y1)), Some((x2, y2))) if x2 > x1 && y2 > y1 => slope = (y2 - y1) / (x2 - x1),
            _ => break,
        }
    }
    Some(1.0 / slope)
}

fn rate(rec: &Recording, cfg: &CheckConfig) -> RuleResult {
    let expected = format!("expected {} +-{} %", hz(cfg.rate_hz), hz(cfg.rate_tolerance * 100.0));
    let (Some(a), Some(b)) = (rec.frames.first(), rec.frames.last()) else {
        return RuleResult::new(Rule::Rate, Verdict::Fail, format!("no frames ({expected})"));
    };
    let slots = seq_diff(a.header.seq, b.header.seq);
    let span_us = rig_us(a, b);
    if slots <= 0 || span_us == 0 {
        return RuleResult::new(
            Rule::Rate,
            Verdict::Fail,
            format!(
                "the rig clock does not advance over {} frames ({expected})",
                rec.frames.len()
            ),
        );
    }
    #[allow(clippy::cast_precision_loss)]
    let rig = slots as f64 * 1e6 / span_us as f64;
    let within = |r: f64| (r / cfg.rate_hz - 1.0).abs() <= cfg.rate_tolerance;
    let host_span = ns_to_s(b.host_ns.saturating_sub(a.host_ns));
    match host_rate_hz(&rec.frames) {
        Some(host) => RuleResult::check(
            Rule::Rate,
            within(rig) && within(host),
            format!("rig clock {rig:.1} Hz, host clock {host:.1} Hz over {host_span:.2} s ({expected})"),
        ),
        None => RuleResult::check(
            Rule::Rate,
            false,
            format!("rig clock {rig:.1} Hz; too few frames for the host clock ({expected})"),
        ),
    }
}

fn sequence(rec: &Recording) -> RuleResult {
    let n = rec.frames.len();
    if n < 2 {
        return RuleResult::new(Rule::Sequence, Verdict::Fail, format!("{n} frames: nothing to compare"));
    }
    let period = median_period_us(&rec.frames);
    let (mut gaps, mut lost, mut backwards, mut not_increasing, mut off_period) = (0u64, 0i64, 0u64, 0u64, 0u64);
    let (mut min_dt, mut max_dt) = (u64::MAX, 0u64);
    let mut first_problem: Option<String> = None;
    for w in rec.frames.windows(2) {
        let [a, b] = w else { continue };
        let d = seq_diff(a.header.seq, b.header.seq);
        if d > 1 {
            gaps += 1;
            lost += d - 1;
            first_problem.get_or_insert_with(|| format!("seq {} -> {}", a.header.seq, b.header.seq));
        } else if d < 1 {
            backwards += 1;
            first_problem.get_or_insert_with(|| format!("seq {} -> {}", a.header.seq, b.header.seq));
        }
        if b.header.time_us <= a.header.time_us {
            not_increasing += 1;
            first_problem.get_or_insert_with(|| {
                format!(
                    "time {} -> {} us at seq {}",
                    a.header.time_us, b.header.time_us, b.header.seq
                )
            });
            continue;
        }
        if d == 1 {
            let dt = b.header.time_us - a.header.time_us;
            min_dt = min_dt.min(dt);
            max_dt = max_dt.max(dt);
            if let Some(p) = period {
                // A firmware's timer may jitter the sampling by a few us; 5 % of the period.
                if dt.abs_diff(p) > (p / 20).max(2) {
                    off_period += 1;
                    first_problem.get_or_insert_with(|| format!("time step {dt} us at seq {}", b.header.seq));
                }
            }
        }
    }
    let ok = gaps == 0 && backwards == 0 && not_increasing == 0 && off_period == 0;
    let steps = match period {
        Some(p) if min_dt <= max_dt => format!("rig time +{p} us each (min {min_dt}, max {max_dt})"),
        _ => "rig time never advanced by one seq".to_owned(),
    };
    let mut detail =
        format!("{n} frames: {gaps} seq gaps ({lost} frames lost), {backwards} repeats or steps back; {steps}");
    if not_increasing + off_period > 0 {
        detail.push_str(&format!(
            ", {not_increasing} steps not forward, {off_period} steps off the period by more than 5 %"
        ));
    }
    if let Some(p) = first_problem.filter(|_| !ok) {
        detail.push_str(&format!(" (first: {p})"));
    }
    RuleResult::check(Rule::Sequence, ok, detail)
}

fn disarmed_when_unanswered(rec: &Recording, cfg: &CheckConfig) -> RuleResult {
    let listen = rec.frames.get(..rec.listen_frames).unwrap_or(&rec.frames);
    let Some(first) = listen.first() else {
        return RuleResult::new(
            Rule::DisarmedWhenUnanswered,
            Verdict::Skip,
            "no frames before the first command",
        );
    };
    // A host may have armed it just before we opened the port: from one watchdog
    // timeout and one period after the first frame, it must be disarmed.
    let grace_us = (cfg.watchdog_s * 1e6 + cfg.period_us()).ceil();
    let must: Vec<&FrameRec> = listen
        .iter()
        .filter(|f| {
            #[allow(clippy::cast_precision_loss)]
            let t = rig_us(first, f) as f64;
            t >= grace_us
        })
        .collect();
    let unanswered_s = listen.last().map_or(0.0, |l| us_to_ms(rig_us(first, l)) * 1e-3);
    if must.is_empty() {
        return RuleResult::new(
            Rule::DisarmedWhenUnanswered,
            Verdict::Skip,
            format!("listened only {unanswered_s:.3} s"),
        );
    }
    let bad: Vec<&&FrameRec> = must.iter().filter(|f| !f.disarmed() || f.any_motor_enabled()).collect();
    let from_start = if listen.iter().all(FrameRec::disarmed) {
        ", DISARMED from the first"
    } else {
        ""
    };
    match bad.first() {
        None => RuleResult::new(
            Rule::DisarmedWhenUnanswered,
            Verdict::Pass,
            format!(
                "DISARMED with motors off in all {} frames from {:.0} ms without commands on (of {} frames in \
                 {unanswered_s:.2} s{from_start})",
                must.len(),
                grace_us / 1e3,
                listen.len()
            ),
        ),
        Some(f) => RuleResult::new(
            Rule::DisarmedWhenUnanswered,
            Verdict::Fail,
            format!(
                "{} of {} frames after {:.0} ms without commands were not DISARMED with motors off (first: seq {}, \
                 status {})",
                bad.len(),
                must.len(),
                grace_us / 1e3,
                f.header.seq,
                names(f.status())
            ),
        ),
    }
}

fn rx_error(rec: &Recording) -> RuleResult {
    let Some(probe) = rec.sent_for(Purpose::RxErrorProbe).next() else {
        return RuleResult::new(Rule::RxError, Verdict::Skip, "no invalid frame was sent");
    };
    let window = rec.window(probe);
    let flagged = window
        .iter()
        .filter(|f| f.status().contains(StatusFlags::RX_ERROR))
        .count();
    let after = rec.sent.get(probe).map_or(0, |s| s.after_frame);
    let outside = rec
        .frames
        .iter()
        .enumerate()
        .filter(|&(i, f)| !(after..after + window.len()).contains(&i) && f.status().contains(StatusFlags::RX_ERROR))
        .count();
    let first_at = window
        .iter()
        .position(|f| f.status().contains(StatusFlags::RX_ERROR))
        .map_or(String::new(), |i| format!(" +{}", i + 1));
    let mut problems = Vec::new();
    if flagged == 0 {
        problems.push(format!(
            "no RX_ERROR in the {} frames after a command frame cut short",
            window.len()
        ));
    } else if flagged > 1 {
        problems.push(format!(
            "RX_ERROR in {flagged} frames for one rejected frame (it is cleared once reported)"
        ));
    }
    if outside > 0 {
        problems.push(format!(
            "RX_ERROR in {outside} frames while the host sent only valid frames"
        ));
    }
    if problems.is_empty() {
        RuleResult::new(
            Rule::RxError,
            Verdict::Pass,
            format!(
                "a command frame cut short was reported once (frame{first_at}), and in none of the other {} frames",
                rec.frames.len().saturating_sub(flagged)
            ),
        )
    } else {
        RuleResult::new(Rule::RxError, Verdict::Fail, problems.join("; "))
    }
}

/// How a refused enable went: problems, and the frame (counted from the command) that
/// showed COMMAND_REJECTED.
fn refused(rec: &Recording, i: usize) -> (Vec<String>, Option<usize>) {
    let w = rec.window(i);
    let Some(s) = rec.sent.get(i) else {
        return (Vec::new(), None);
    };
    let mut problems = Vec::new();
    let rejected = w
        .iter()
        .filter(|f| f.status().contains(StatusFlags::COMMAND_REJECTED))
        .count();
    if w.iter().any(|f| f.body.last_command_seq == s.header.seq) {
        problems.push(format!("applied (last_command_seq = its seq {})", s.header.seq));
    }
    if w.iter().any(FrameRec::any_motor_enabled) {
        problems.push("a motor was enabled".to_owned());
    }
    if w.iter().any(|f| !f.disarmed()) {
        problems.push("the rig armed".to_owned());
    }
    if rejected == 0 {
        problems.push(format!("no COMMAND_REJECTED in the {} frames after it", w.len()));
    } else if rejected > 1 {
        problems.push(format!(
            "COMMAND_REJECTED in {rejected} frames for one command (it is cleared once reported)"
        ));
    }
    let at = w
        .iter()
        .position(|f| f.status().contains(StatusFlags::COMMAND_REJECTED))
        .map(|p| p + 1);
    (problems, at)
}

fn enable_refused(rec: &Recording) -> RuleResult {
    let mut problems = Vec::new();
    let mut passed = Vec::new();
    let start = rec.sent_for(Purpose::RefusedProbe).next();
    if let Some(i) = start {
        let (p, at) = refused(rec, i);
        if p.is_empty() {
            passed.push(format!(
                "an enable while disarmed was refused (COMMAND_REJECTED once, frame +{})",
                at.unwrap_or(0)
            ));
        } else {
            problems.push(format!("an enable while disarmed: {}", p.join(", ")));
        }
    }
    let stale = rec.sent_for(Purpose::StaleDisable).next();
    if let Some(i) = stale {
        let answers = rec.sent.get(i).map_or(0, |s| s.body.answers_seq);
        let disarm = answers.wrapping_add(1);
        if rec.window(i).iter().any(|f| !f.disarmed()) {
            problems.push(format!(
                "a disable answering frame {answers}, before the disarm frame {disarm}, re-armed the rig"
            ));
        } else {
            passed.push(format!(
                "after the trip a disable answering frame {answers} (the disarm frame is {disarm}) did not re-arm"
            ));
        }
    }
    if let Some(i) = rec.sent_for(Purpose::FutureAnswer).next() {
        let ahead = rec.sent.get(i).map_or(0, |s| {
            let newest = s
                .after_frame
                .checked_sub(1)
                .and_then(|n| rec.frames.get(n))
                .map_or(0, |f| f.header.seq);
            seq_diff(newest, s.body.answers_seq)
        });
        if rec.window(i).iter().any(|f| !f.disarmed()) {
            problems.push(format!(
                "a disable answering a frame not sent yet (+{ahead}) re-armed the rig"
            ));
        } else {
            passed.push(format!("nor did one answering a frame not sent yet (+{ahead})"));
        }
    }
    if let Some(i) = rec.sent_for(Purpose::RefusedAfterTrip).next() {
        let (p, _) = refused(rec, i);
        if p.is_empty() {
            passed.push("the enable after it was refused".to_owned());
        } else {
            problems.push(format!("an enable after the stale disable: {}", p.join(", ")));
        }
    }
    if start.is_none() && stale.is_none() {
        return RuleResult::new(
            Rule::EnableRefusedWhileDisarmed,
            Verdict::Skip,
            "the rig was never disarmed when an enable could be tried",
        );
    }
    if stale.is_none() {
        passed.push("stale answers not tried (no watchdog trip)".to_owned());
    }
    if problems.is_empty() {
        RuleResult::new(Rule::EnableRefusedWhileDisarmed, Verdict::Pass, passed.join("; "))
    } else {
        RuleResult::new(Rule::EnableRefusedWhileDisarmed, Verdict::Fail, problems.join("; "))
    }
}

/// One arming round: a disable (`arm`) answering a DISARMED frame, then an enable
/// (`enable`) answering the first armed frame. `Ok(detail)` or `Err(problem)`; `None` if
/// the round was not run.
fn arm_round(rec: &Recording, arm: Purpose, enable: Purpose) -> Option<Result<String, String>> {
    let i = rec.sent_for(arm).next()?;
    let s = rec.sent.get(i)?;
    let answered = s.body.answers_seq;
    let answered_frame = rec
        .frames
        .get(..s.after_frame)?
        .iter()
        .rev()
        .find(|f| f.header.seq == answered);
    if answered_frame.is_some_and(|f| !f.disarmed()) {
        return Some(Ok(format!("the rig was already armed at frame {answered}")));
    }
    let w = rec.window(i);
    let Some(armed_at) = w.iter().position(|f| !f.disarmed()) else {
        let span = match (w.first(), w.last()) {
            (Some(a), Some(b)) => us_to_ms(rig_us(a, b)),
            _ => 0.0,
        };
        return Some(Err(format!(
            "still DISARMED {} frames ({span:.1} ms) after a disable answering DISARMED frame {answered}",
            w.len()
        )));
    };
    let armed = w.get(armed_at)?;
    if let Some(echo) = w.iter().position(|f| f.body.last_command_seq == s.header.seq)
        && echo < armed_at
    {
        return Some(Err(format!(
            "frame {} echoes the disable answering {answered} but still shows DISARMED (the re-arm takes effect \
             from the next frame on)",
            w.get(echo).map_or(0, |f| f.header.seq)
        )));
    }
    if armed.status().contains(StatusFlags::WATCHDOG_TRIPPED) {
        return Some(Err(format!(
            "frame {} is armed but still shows WATCHDOG_TRIPPED",
            armed.header.seq
        )));
    }
    // Frames after the newest one when the command went out (the host's own delay
    // counts, so a prompt host sees +1 for each).
    let newest_at = |sent: &crate::record::Sent| {
        sent.after_frame
            .checked_sub(1)
            .and_then(|n| rec.frames.get(n))
            .map_or(0, |f| f.header.seq)
    };
    let armed_after = seq_diff(newest_at(s), armed.header.seq);
    let Some(j) = rec.sent_for(enable).next() else {
        return Some(Err("no enable was sent after arming".to_owned()));
    };
    let we = rec.window(j);
    if let Some(f) = we.iter().find(|f| f.status().contains(StatusFlags::COMMAND_REJECTED)) {
        return Some(Err(format!(
            "the enable answering the first armed frame {} was refused (frame {})",
            armed.header.seq, f.header.seq
        )));
    }
    let Some(on) = we.iter().find(|f| f.both_motors_enabled()) else {
        return Some(Err(format!(
            "motors not enabled in the {} frames after an enable answering the first armed frame {}",
            we.len(),
            armed.header.seq
        )));
    };
    let on_after = rec.sent.get(j).map_or(0, |e| seq_diff(newest_at(e), on.header.seq));
    Some(Ok(format!(
        "disable answering DISARMED frame {answered}: armed at +{armed_after} frame; enable answering the first \
         armed frame: motors on (0 N m) at +{on_after}"
    )))
}

fn arm_handshake(rec: &Recording) -> RuleResult {
    let first = arm_round(rec, Purpose::Arm, Purpose::FirstEnable);
    let again = arm_round(rec, Purpose::Rearm, Purpose::RearmEnable);
    let mut parts = Vec::new();
    let mut failed = false;
    for (label, round) in [
        ("at start", &first),
        ("after the trip, answering the disarm frame itself", &again),
    ] {
        match round {
            Some(Ok(d)) => parts.push(format!("{label}: {d}")),
            Some(Err(e)) => {
                failed = true;
                parts.push(format!("{label}: {e}"));
            }
            None => {}
        }
    }
    if first.is_none() {
        return RuleResult::new(Rule::ArmHandshake, Verdict::Skip, "the rig was never armed");
    }
    if again.is_none() {
        parts.push("not repeated (no watchdog trip)".to_owned());
    }
    RuleResult::check(Rule::ArmHandshake, !failed, parts.join("; "))
}

fn last_command_seq(rec: &Recording) -> RuleResult {
    let Some(first_valid) = rec.sent.iter().position(|s| s.purpose != Purpose::RxErrorProbe) else {
        return RuleResult::new(Rule::LastCommandSeq, Verdict::Skip, "no command was sent");
    };
    let mut problems = Vec::new();
    // Disables are always applied (section 12): each one the check waited on must be
    // echoed before the next command went out.
    let mut awaited = 0;
    for p in [
        Purpose::Arm,
        Purpose::StaleDisable,
        Purpose::Rearm,
        Purpose::FinalDisable,
    ] {
        for i in rec.sent_for(p) {
            awaited += 1;
            let Some(s) = rec.sent.get(i) else { continue };
            if !rec.window(i).iter().any(|f| f.body.last_command_seq == s.header.seq) {
                problems.push(format!(
                    "the disable with seq {} ({p:?}) was not echoed in the {} frames after it",
                    s.header.seq,
                    rec.window(i).len()
                ));
            }
        }
    }
    // Every value shown must be the seq of a command the rig should have applied, or
    // the value before the first command; refused and out-of-order ones are judged by
    // their own rules. Applied values never go back.
    let applied: std::collections::HashSet<u32> = rec
        .sent
        .iter()
        .filter(|s| s.purpose.applied())
        .map(|s| s.header.seq)
        .collect();
    let others: std::collections::HashSet<u32> = rec
        .sent
        .iter()
        .filter(|s| !s.purpose.applied())
        .map(|s| s.header.seq)
        .collect();
    let start = rec.sent.get(first_valid).map_or(0, |s| s.after_frame);
    let baseline = start
        .checked_sub(1)
        .and_then(|i| rec.frames.get(i))
        .map(|f| f.body.last_command_seq);
    let mut last: Option<u32> = None;
    let (mut unknown, mut back) = (0usize, 0usize);
    for f in rec.frames.get(start..).unwrap_or(&[]) {
        let v = f.body.last_command_seq;
        if applied.contains(&v) {
            if last.is_some_and(|l| seq_diff(l, v) < 0) {
                back += 1;
            }
            last = Some(v);
        } else if !others.contains(&v) && Some(v) != baseline {
            unknown += 1;
        }
    }
    if unknown > 0 {
        problems.push(format!("{unknown} frames show a seq the host never sent"));
    }
    if back > 0 {
        problems.push(format!("{back} frames show an older applied seq than the frame before"));
    }
    // How far the echo trails the frame a streamed command answered.
    let mut lags: Vec<i64> = Vec::new();
    let streamed: Vec<usize> = rec.sent_for(Purpose::Stream).collect();
    for &i in &streamed {
        let Some(s) = rec.sent.get(i) else { continue };
        if let Some(e) = rec.echo_of(i, 10).and_then(|e| rec.frames.get(e)) {
            lags.push(seq_diff(s.body.answers_seq, e.header.seq));
        }
    }
    if !streamed.is_empty() && lags.is_empty() {
        problems.push(format!("none of the {} streamed enables was echoed", streamed.len()));
    }
    lags.sort_unstable();
    let lag = match (lags.get(lags.len() / 2), lags.last()) {
        (Some(m), Some(x)) => format!(" (lag {m} frame, max {x})"),
        _ => String::new(),
    };
    if problems.is_empty() {
        RuleResult::new(
            Rule::LastCommandSeq,
            Verdict::Pass,
            format!(
                "echoed {awaited} awaited disables and {} of {} streamed enables{lag}; never an unsent seq, never back",
                lags.len(),
                streamed.len()
            ),
        )
    } else {
        RuleResult::new(Rule::LastCommandSeq, Verdict::Fail, problems.join("; "))
    }
}

/// How one out-of-order probe went.
enum Probe {
    Ignored(String),
    Failed(String),
    Unclear(String),
}

fn ooo_probe(rec: &Recording, i: usize) -> Option<Probe> {
    let p = rec.sent.get(i)?;
    let before = rec.sent.get(i.checked_sub(1)?)?;
    let newest = p.after_frame.checked_sub(1).and_then(|n| rec.frames.get(n))?;
    // The command the newest frame before the probe shows applied.
    let applied = rec
        .sent
        .get(..i)?
        .iter()
        .rev()
        .find(|s| s.purpose.applied() && s.header.seq == newest.body.last_command_seq);
    let what = match p.purpose {
        Purpose::DelayedCommand => format!(
            "a delayed disable (seq {} older, answering a frame {} older)",
            seq_diff(p.header.seq, before.header.seq),
            seq_diff(p.body.answers_seq, before.body.answers_seq)
        ),
        Purpose::StaleAnswer => format!(
            "a disable with a new seq answering a frame {} older than the applied command's",
            seq_diff(
                p.body.answers_seq,
                applied.map_or(before.body.answers_seq, |a| a.body.answers_seq)
            )
        ),
        _ => format!(
            "a disable answering a frame not sent yet (+{})",
            seq_diff(newest.header.seq, p.body.answers_seq)
        ),
    };
    // A probe is out of order only if the rig had applied a command answering a newer
    // frame when it arrived: the newest frame before it must show one. (An answer to a
    // frame not sent yet is out of order whatever was applied.)
    if p.purpose != Purpose::FutureAnswer
        && applied.is_none_or(|a| seq_diff(p.body.answers_seq, a.body.answers_seq) <= 0)
    {
        return Some(Probe::Unclear(format!(
            "{what}: frame {} did not show a command answering a newer frame applied",
            newest.header.seq
        )));
    }
    let w = rec.window(i);
    if let Some(f) = w.iter().find(|f| f.body.last_command_seq == p.header.seq) {
        return Some(Probe::Failed(format!(
            "{what} was applied (frame {} shows its seq)",
            f.header.seq
        )));
    }
    // A disable applied switches the motors off; a trip meanwhile would too.
    if newest.both_motors_enabled() && w.iter().any(|f| !f.both_motors_enabled() && !f.disarmed()) {
        return Some(Probe::Failed(format!("{what} switched the motors off")));
    }
    // Sent right after `before`, so processed once `before` shows.
    if !w.iter().any(|f| f.body.last_command_seq == before.header.seq) {
        return Some(Probe::Unclear(format!(
            "{what}: the command before it was not echoed either, so its effect cannot be told"
        )));
    }
    if !w.iter().any(|f| f.status().contains(StatusFlags::COMMAND_REJECTED)) {
        return Some(Probe::Failed(format!(
            "{what} was ignored but not flagged with COMMAND_REJECTED"
        )));
    }
    Some(Probe::Ignored(what))
}

/// The out-of-order stream after re-arming: the rig must still trip 50 ms (+ one
/// period) after the last in-order command. `None` if it was not run.
fn ooo_stream(rec: &Recording, cfg: &CheckConfig) -> Option<Result<String, String>> {
    let first = rec.sent_for(Purpose::OutOfOrderStream).next()?;
    let stream: Vec<usize> = rec.sent_for(Purpose::OutOfOrderStream).collect();
    let last_in_order = first.checked_sub(1)?;
    let s = rec.sent.get(first)?;
    let frames = rec.frames.get(s.after_frame..)?;
    let stream_seqs: std::collections::HashSet<u32> = stream
        .iter()
        .filter_map(|&i| rec.sent.get(i))
        .map(|x| x.header.seq)
        .collect();
    if let Some(f) = frames.iter().find(|f| stream_seqs.contains(&f.body.last_command_seq)) {
        return Some(Err(format!(
            "{} out-of-order disables were applied (frame {} shows one)",
            stream.len(),
            f.header.seq
        )));
    }
    let echo = rec.echo_of(last_in_order, usize::MAX).and_then(|e| rec.frames.get(e))?;
    let wd_us = cfg.watchdog_s * 1e6;
    #[allow(clippy::cast_precision_loss)]
    let period_us = median_period_us(&rec.frames).map_or(cfg.period_us(), |p| p as f64);
    let Some(d) = frames.iter().find(|f| f.disarmed()) else {
        let waited = frames.last().map_or(0.0, |f| us_to_ms(rig_us(echo, f)));
        return Some(Err(format!(
            "{} out-of-order disables, one per frame, kept the rig armed {waited:.1} ms after the last in-order \
             command (they must not restart the watchdog)",
            stream.len()
        )));
    };
    #[allow(clippy::cast_precision_loss)]
    let after = rig_us(echo, d) as f64;
    // Against the rig's own watchdog as measured without commands (a late watchdog is
    // the watchdog rule's finding, not this one's).
    let limit = silent_trip_us(rec).unwrap_or(wd_us).max(wd_us) + period_us;
    if after > limit {
        return Some(Err(format!(
            "with out-of-order disables streaming, the rig disarmed only {:.1} ms after the last in-order command \
             (limit {:.1} ms): they restart the watchdog",
            after / 1e3,
            limit / 1e3
        )));
    }
    Some(Ok(format!(
        "{} out-of-order disables, one per frame, did not hold off the watchdog (tripped {:.1} ms after the last \
         in-order command)",
        stream.len(),
        after / 1e3
    )))
}

fn out_of_order(rec: &Recording, cfg: &CheckConfig) -> RuleResult {
    let probes: Vec<usize> = rec
        .sent
        .iter()
        .enumerate()
        .filter(|(_, s)| s.purpose.out_of_order() && s.purpose != Purpose::OutOfOrderStream)
        .map(|(i, _)| i)
        .collect();
    if probes.is_empty() {
        return RuleResult::new(
            Rule::OutOfOrderIgnored,
            Verdict::Skip,
            "no probe could be sent: the rig never showed a command applied while armed and streaming",
        );
    }
    let (mut failed, mut ignored, mut unclear) = (Vec::new(), Vec::new(), Vec::new());
    for &i in &probes {
        match ooo_probe(rec, i) {
            Some(Probe::Ignored(w)) => ignored.push(w),
            Some(Probe::Failed(w)) => failed.push(w),
            Some(Probe::Unclear(w)) => unclear.push(w),
            None => {}
        }
    }
    let stream = ooo_stream(rec, cfg);
    if let Some(Err(e)) = &stream {
        failed.push(e.clone());
    }
    if !failed.is_empty() {
        return RuleResult::new(Rule::OutOfOrderIgnored, Verdict::Fail, failed.join("; "));
    }
    if ignored.is_empty() {
        return RuleResult::new(Rule::OutOfOrderIgnored, Verdict::Skip, unclear.join("; "));
    }
    let mut detail = format!(
        "ignored with COMMAND_REJECTED, last_command_seq and motors unchanged: {}",
        ignored.join(", ")
    );
    if !unclear.is_empty() {
        detail.push_str(&format!(" (inconclusive: {})", unclear.join("; ")));
    }
    match stream {
        Some(Ok(s)) => detail.push_str(&format!("; {s}")),
        _ => detail.push_str("; watchdog with out-of-order commands not tried (no re-arm after a trip)"),
    }
    RuleResult::new(Rule::OutOfOrderIgnored, Verdict::Pass, detail)
}

/// The watchdog silence's trip: rig time from the frame echoing the last command to the
/// first DISARMED frame, us.
fn silent_trip_us(rec: &Recording) -> Option<f64> {
    let silence = rec.silence?;
    let last = rec.sent.get(silence.last_sent)?;
    let after = rec.frames.get(last.after_frame..)?;
    let d_at = after.iter().position(FrameRec::disarmed)?;
    let echo = after
        .get(..d_at)?
        .iter()
        .find(|f| f.body.last_command_seq == last.header.seq)?;
    #[allow(clippy::cast_precision_loss)]
    let us = rig_us(echo, after.get(d_at)?) as f64;
    Some(us)
}

/// How late each frame arrived, us: its offset (host arrival minus rig time) minus the
/// smallest offset of the session.
fn lateness_us(rec: &Recording) -> Vec<u64> {
    let offsets: Vec<i128> = rec
        .frames
        .iter()
        .map(|f| i128::from(f.host_ns / 1000) - i128::from(f.header.time_us))
        .collect();
    let min = offsets.iter().copied().min().unwrap_or(0);
    offsets
        .iter()
        .map(|o| u64::try_from(o - min).unwrap_or(u64::MAX))
        .collect()
}

/// The times the rig disarmed while commands were streaming: `Err` for one that came
/// less than the watchdog's timeout after a command the rig showed applied (a watchdog
/// that is too short), `Ok` for the others (nothing reached the rig for that long: a
/// stalled host or rig), each with a description.
fn stream_trips(rec: &Recording, cfg: &CheckConfig) -> Vec<Result<String, String>> {
    let late = lateness_us(rec);
    let wd_us = cfg.watchdog_s * 1e6;
    rec.stream_trips
        .iter()
        .filter_map(|&d_at| {
            let d = rec.frames.get(d_at)?;
            let x = d.body.last_command_seq;
            // The first frame showing the last command applied: it arrived after the
            // frame before that was sampled.
            let f_at = rec.frames.get(..d_at)?.iter().position(|f| f.body.last_command_seq == x)?;
            let before = rec.frames.get(f_at.checked_sub(1)?)?;
            #[allow(clippy::cast_precision_loss)]
            let quiet = rig_us(before, d) as f64;
            let window_start = rec.frames.get(..d_at)?.iter().rposition(|f| rig_us(f, d) > 100_000).unwrap_or(0);
            let worst = late.get(window_start..=d_at).and_then(|l| l.iter().max()).copied().unwrap_or(0);
            Some(if quiet < wd_us {
                Err(format!(
                    "frame {} is DISARMED less than {:.1} ms after a command it shows applied (the watchdog is {:.0} ms)",
                    d.header.seq,
                    quiet / 1e3,
                    wd_us / 1e3
                ))
            } else {
                Ok(format!(
                    "frame {} ({:.0} ms without a command applied; frames up to {:.1} ms late)",
                    d.header.seq,
                    quiet / 1e3,
                    us_to_ms(worst)
                ))
            })
        })
        .collect()
}

fn watchdog(rec: &Recording, cfg: &CheckConfig) -> RuleResult {
    let trips = stream_trips(rec, cfg);
    let premature: Vec<String> = trips.iter().filter_map(|t| t.as_ref().err().cloned()).collect();
    if !premature.is_empty() {
        return RuleResult::new(
            Rule::Watchdog,
            Verdict::Fail,
            format!("tripped early: {}", premature.join("; ")),
        );
    }
    let stalls: Vec<String> = trips.iter().filter_map(|t| t.as_ref().ok().cloned()).collect();
    let mut result = watchdog_silence(rec, cfg);
    if !stalls.is_empty() {
        result.detail.push_str(&format!(
            "; the rig disarmed {} while commands streamed, after a stalled host or rig: {}",
            match stalls.len() {
                1 => "once".to_owned(),
                n => format!("{n} times"),
            },
            stalls.join(", ")
        ));
    }
    result
}

fn watchdog_silence(rec: &Recording, cfg: &CheckConfig) -> RuleResult {
    let Some(silence) = rec.silence else {
        return RuleResult::new(
            Rule::Watchdog,
            Verdict::Skip,
            "the rig was never armed and streaming, so nothing could time out",
        );
    };
    let (Some(last), Some(k)) = (rec.sent.get(silence.last_sent), rec.frames.get(silence.answered_frame)) else {
        return RuleResult::new(Rule::Watchdog, Verdict::Skip, "the silence has no command before it");
    };
    if k.disarmed() {
        return RuleResult::new(
            Rule::Watchdog,
            Verdict::Skip,
            "the rig was not armed when the commands stopped",
        );
    }
    let wd_us = cfg.watchdog_s * 1e6;
    #[allow(clippy::cast_precision_loss)]
    let period_us = median_period_us(&rec.frames).map_or(cfg.period_us(), |p| p as f64);
    let after = rec.frames.get(last.after_frame..).unwrap_or(&[]);
    let Some(d_at) = after.iter().position(FrameRec::disarmed) else {
        let waited = after.last().map_or(0.0, |f| us_to_ms(rig_us(k, f)));
        return RuleResult::new(
            Rule::Watchdog,
            Verdict::Fail,
            format!(
                "still armed {waited:.1} ms after the last command ({} frames without DISARMED; limit {:.0} ms + 1 \
                 period)",
                after.len(),
                wd_us / 1e3
            ),
        );
    };
    let Some(d) = after.get(d_at) else {
        return RuleResult::new(Rule::Watchdog, Verdict::Skip, "no frame after the silence");
    };
    // The last command reached the rig after frame k was sampled and before the first
    // frame that echoes it: the trip must come 50 ms after that, within one period.
    let echo = after
        .get(..d_at)
        .and_then(|fs| fs.iter().find(|f| f.body.last_command_seq == last.header.seq));
    #[allow(clippy::cast_precision_loss)]
    let from_answered = rig_us(k, d) as f64;
    #[allow(clippy::cast_precision_loss)]
    let from_echo = echo.map_or(from_answered - period_us, |e| rig_us(e, d) as f64);
    // No earlier than 50 ms after the command, which came after frame k was sampled.
    let (lo, hi) = (wd_us, wd_us + period_us);
    let mut problems = Vec::new();
    if from_echo > hi {
        problems.push(format!(
            "tripped late: first DISARMED frame {:.1} ms after the last command was applied (limit {:.1} ms)",
            from_echo / 1e3,
            hi / 1e3
        ));
    }
    if from_answered < lo {
        problems.push(format!(
            "tripped early: first DISARMED frame {:.1} ms after the frame the last command answered (the watchdog is \
             {:.0} ms)",
            from_answered / 1e3,
            wd_us / 1e3
        ));
    }
    if !d.status().contains(StatusFlags::WATCHDOG_TRIPPED) {
        problems.push(format!("frame {} is DISARMED without WATCHDOG_TRIPPED", d.header.seq));
    }
    if d.any_motor_enabled() {
        problems.push(format!("frame {} is DISARMED with a motor enabled", d.header.seq));
    }
    if problems.is_empty() {
        RuleResult::new(
            Rule::Watchdog,
            Verdict::Pass,
            format!(
                "{} with motors off {:.1} ms after the frame echoing the last command (limit {:.1} ms = {:.0} ms + 1 \
                 period), {:.1} ms after the frame it answered (at least {:.1} ms)",
                names(d.status() & (StatusFlags::WATCHDOG_TRIPPED | StatusFlags::DISARMED)),
                from_echo / 1e3,
                hi / 1e3,
                wd_us / 1e3,
                from_answered / 1e3,
                lo / 1e3
            ),
        )
    } else {
        RuleResult::new(Rule::Watchdog, Verdict::Fail, problems.join("; "))
    }
}
