//! A firmware written from `docs/protocol.md` section 12, on a virtual clock, with
//! switches that break one rule each; the whole check runs against it without a port.

use std::collections::VecDeque;

use vsj_wire::{CommandFrame, Decoder, EnableFlags, Frame, Header, SensorFrame, StatusFlags, seq_at_or_after};

use crate::record::Purpose;
use crate::report::{Report, Rule, Verdict};
use crate::rules;
use crate::script::{CheckConfig, Script};

/// How the fake firmware behaves.
#[derive(Debug, Clone, Copy)]
struct Behaviour {
    period_us: u64,
    /// `None`: no watchdog.
    watchdog_us: Option<u64>,
    /// Ignore out-of-order commands (answering outside [last applied, newest]).
    ignore_out_of_order: bool,
    /// Flag ignored out-of-order commands with COMMAND_REJECTED.
    flag_out_of_order: bool,
    /// Let ignored out-of-order commands restart the watchdog.
    out_of_order_feeds_watchdog: bool,
    /// Re-arm on any disable, whatever it answers.
    rearm_on_any_disable: bool,
    /// The plain re-arm test "answers at or after disarm_seq" (so a frame not sent yet
    /// re-arms), instead of the window [disarm_seq, newest].
    rearm_at_or_after: bool,
    report_rx_errors: bool,
    /// Frames with this seq are lost on the line.
    lose_seq: Option<u32>,
    /// The rig's clock stands still.
    frozen_clock: bool,
    /// Host-to-rig delivery time of a command, us.
    latency_us: u64,
    /// Commands sent after frame `.0` are held up `.1` us more (a stalled link).
    stall: Option<(u32, u64)>,
}

impl Default for Behaviour {
    fn default() -> Behaviour {
        Behaviour {
            period_us: 1000,
            watchdog_us: Some(50_000),
            ignore_out_of_order: true,
            flag_out_of_order: true,
            out_of_order_feeds_watchdog: false,
            rearm_on_any_disable: false,
            rearm_at_or_after: false,
            report_rx_errors: true,
            lose_seq: None,
            frozen_clock: false,
            latency_us: 200,
            stall: None,
        }
    }
}

#[derive(Debug, Default)]
struct Firmware {
    armed: bool,
    disarm_seq: Option<u32>,
    tripped: bool,
    enabled: EnableFlags,
    rejected: bool,
    rx_error: bool,
    last_command_seq: u32,
    /// `answers_seq` of the last applied command.
    last_answers: Option<u32>,
    last_valid_us: u64,
    newest: u32,
}

/// Whether `x` lies in the wrapping window `[lo, hi]`.
fn in_window(x: u32, lo: u32, hi: u32) -> bool {
    x.wrapping_sub(lo) <= hi.wrapping_sub(lo)
}

impl Firmware {
    fn on_command(&mut self, b: &Behaviour, now_us: u64, h: &Header, c: &CommandFrame) {
        let in_order = in_window(c.answers_seq, self.last_answers.unwrap_or(c.answers_seq), self.newest)
            && seq_at_or_after(self.newest, c.answers_seq);
        if b.ignore_out_of_order && !in_order {
            self.rejected |= b.flag_out_of_order;
            if b.out_of_order_feeds_watchdog {
                self.last_valid_us = now_us;
            }
            return;
        }
        self.last_valid_us = now_us;
        if c.enable.is_disable() {
            self.enabled = EnableFlags::EMPTY;
            self.last_command_seq = h.seq;
            self.last_answers = Some(c.answers_seq);
            let answers_disarm = self.disarm_seq.is_some_and(|d| {
                if b.rearm_at_or_after {
                    seq_at_or_after(c.answers_seq, d)
                } else {
                    in_window(c.answers_seq, d, self.newest)
                }
            });
            if !self.armed && (answers_disarm || b.rearm_on_any_disable) {
                self.armed = true;
                self.tripped = false;
            }
        } else if !self.armed {
            self.rejected = true;
        } else {
            assert_eq!((c.torque_a_raw, c.torque_b_raw), (0, 0), "the check commanded a torque");
            self.enabled = c.enable;
            self.last_command_seq = h.seq;
            self.last_answers = Some(c.answers_seq);
        }
    }

    fn tick(&mut self, b: &Behaviour, now_us: u64) {
        if let Some(w) = b.watchdog_us
            && self.armed
            && now_us.saturating_sub(self.last_valid_us) > w
        {
            self.armed = false;
            self.tripped = true;
            self.disarm_seq = None;
            self.enabled = EnableFlags::EMPTY;
        }
    }

    fn status(&mut self, seq: u32) -> StatusFlags {
        self.newest = seq;
        let mut s = StatusFlags::EMPTY;
        s.set(
            StatusFlags::MOTOR_A_ENABLED,
            self.enabled.contains(EnableFlags::ENABLE_A),
        );
        s.set(
            StatusFlags::MOTOR_B_ENABLED,
            self.enabled.contains(EnableFlags::ENABLE_B),
        );
        s.set(StatusFlags::WATCHDOG_TRIPPED, self.tripped);
        s.set(StatusFlags::COMMAND_REJECTED, self.rejected);
        s.set(StatusFlags::RX_ERROR, self.rx_error);
        if !self.armed {
            s.insert(StatusFlags::DISARMED);
            self.disarm_seq.get_or_insert(seq);
        }
        self.rejected = false;
        self.rx_error = false;
        s
    }
}

/// Runs the whole check against the fake rig; returns the report and the script's
/// recording's commands.
fn check(b: Behaviour, cfg: CheckConfig) -> (Report, Vec<crate::record::Sent>) {
    let mut fw = Firmware::default();
    let mut script = Script::new(cfg);
    let mut decoder = Decoder::new();
    let mut pending: VecDeque<(u64, Vec<u8>)> = VecDeque::new();
    let mut t_end = 0;
    for k in 0..20_000u32 {
        let t = u64::from(k) * b.period_us;
        while let Some((due, bytes)) = pending.front().cloned() {
            if due > t {
                break;
            }
            pending.pop_front();
            fw.tick(&b, due);
            for byte in bytes {
                match decoder.feed(byte) {
                    Some(Ok(Frame::Command { header, body })) => fw.on_command(&b, due, &header, &body),
                    Some(Err(_)) if b.report_rx_errors => fw.rx_error = true,
                    _ => {}
                }
            }
        }
        fw.tick(&b, t);
        let body = SensorFrame {
            status: fw.status(k),
            last_command_seq: fw.last_command_seq,
            ..SensorFrame::default()
        };
        t_end = t;
        if b.lose_seq == Some(k) {
            continue;
        }
        let rig_time = if b.frozen_clock { 5 } else { t };
        let out = script.on_sensor(Header::sensor(k, rig_time), body, t * 1000 + 50_000);
        if !out.is_empty() {
            let stall = b.stall.filter(|&(at, _)| k == at).map_or(0, |(_, us)| us);
            // A stall holds up everything behind it too.
            let due = (t + b.latency_us + stall).max(pending.back().map_or(0, |p| p.0));
            pending.push_back((due, out.to_vec()));
        }
        if script.is_done() {
            break;
        }
    }
    assert!(script.is_done(), "the script did not finish in 20 s of rig time");
    // The final disable is applied.
    assert!(fw.enabled.is_disable() || pending.is_empty(), "motors left on");
    let rec = script.into_recording(t_end * 1000);
    let sent = rec.sent.clone();
    (rules::report(&rec, &cfg, "fake"), sent)
}

fn verdicts(r: &Report) -> Vec<(Rule, Verdict)> {
    r.rules.iter().map(|x| (x.rule, x.verdict)).collect()
}

fn failed(r: &Report) -> Vec<Rule> {
    r.failures().map(|x| x.rule).collect()
}

#[test]
fn a_conforming_firmware_passes_every_rule() {
    let (report, sent) = check(Behaviour::default(), CheckConfig::default());
    for r in &report.rules {
        assert_eq!(r.verdict, Verdict::Pass, "{} {}: {}", r.rule, r.section, r.detail);
    }
    assert!(report.passed);
    assert_eq!(report.rules.len(), Rule::ALL.len());
    assert!(
        sent.iter()
            .all(|s| s.body.torque_a_raw == 0 && s.body.torque_b_raw == 0),
        "only zero torques"
    );
    assert_eq!(sent.last().map(|s| s.purpose), Some(Purpose::FinalDisable));
    let rate = report.result(Rule::Rate).map(|r| r.detail.clone()).unwrap_or_default();
    assert!(rate.contains("rig clock 1000.0 Hz"), "{rate}");
    let wd = report
        .result(Rule::Watchdog)
        .map(|r| r.detail.clone())
        .unwrap_or_default();
    assert!(wd.contains("50.0 ms after the frame echoing the last command"), "{wd}");
}

#[test]
fn the_same_rig_at_500_hz_passes_when_500_hz_is_expected_and_fails_the_rate_otherwise() {
    let slow = Behaviour {
        period_us: 2000,
        ..Behaviour::default()
    };
    let (report, _) = check(slow, CheckConfig::with_rate(500.0));
    assert!(report.passed, "{report}");
    let (report, _) = check(slow, CheckConfig::default());
    assert_eq!(failed(&report), [Rule::Rate], "{report}");
}

#[test]
fn without_a_watchdog_only_the_watchdog_rule_fails() {
    let b = Behaviour {
        watchdog_us: None,
        ..Behaviour::default()
    };
    let (report, sent) = check(b, CheckConfig::default());
    assert_eq!(failed(&report), [Rule::Watchdog], "{report}");
    let wd = report
        .result(Rule::Watchdog)
        .map(|r| r.detail.clone())
        .unwrap_or_default();
    assert!(wd.starts_with("still armed 50"), "{wd}");
    // Nothing after the trip was tried, and the rig is left with its motors off.
    assert!(!sent.iter().any(|s| s.purpose == Purpose::Rearm));
    assert_eq!(sent.last().map(|s| s.purpose), Some(Purpose::FinalDisable));
    assert!(
        verdicts(&report)
            .iter()
            .all(|&(rule, v)| v == Verdict::Pass || rule == Rule::Watchdog)
    );
}

#[test]
fn a_late_watchdog_fails_the_watchdog_rule() {
    let b = Behaviour {
        watchdog_us: Some(60_000),
        ..Behaviour::default()
    };
    let (report, _) = check(b, CheckConfig::default());
    assert_eq!(failed(&report), [Rule::Watchdog], "{report}");
    let wd = report
        .result(Rule::Watchdog)
        .map(|r| r.detail.clone())
        .unwrap_or_default();
    assert!(wd.starts_with("tripped late"), "{wd}");
}

#[test]
fn applying_out_of_order_commands_fails_only_that_rule() {
    let b = Behaviour {
        ignore_out_of_order: false,
        ..Behaviour::default()
    };
    let (report, _) = check(b, CheckConfig::default());
    assert_eq!(failed(&report), [Rule::OutOfOrderIgnored], "{report}");
    let d = report
        .result(Rule::OutOfOrderIgnored)
        .map(|r| r.detail.clone())
        .unwrap_or_default();
    assert!(d.contains("a delayed disable") && d.contains("was applied"), "{d}");
    assert!(
        d.contains("a disable with a new seq answering a frame 1 older than the applied command's was applied"),
        "{d}"
    );
}

#[test]
fn re_arming_on_a_stale_disable_fails_the_refusal_rule() {
    let b = Behaviour {
        rearm_on_any_disable: true,
        ..Behaviour::default()
    };
    let (report, _) = check(b, CheckConfig::default());
    assert!(failed(&report).contains(&Rule::EnableRefusedWhileDisarmed), "{report}");
    let d = report
        .result(Rule::EnableRefusedWhileDisarmed)
        .map(|r| r.detail.clone())
        .unwrap_or_default();
    assert!(
        d.contains("before the disarm frame") && d.contains("re-armed the rig"),
        "{d}"
    );
}

#[test]
fn a_firmware_silent_about_rx_errors_fails_that_rule() {
    let b = Behaviour {
        report_rx_errors: false,
        ..Behaviour::default()
    };
    let (report, _) = check(b, CheckConfig::default());
    assert_eq!(failed(&report), [Rule::RxError], "{report}");
}

#[test]
fn a_lost_frame_fails_the_sequence_rule() {
    let b = Behaviour {
        lose_seq: Some(300),
        ..Behaviour::default()
    };
    let (report, _) = check(b, CheckConfig::default());
    assert_eq!(failed(&report), [Rule::Sequence], "{report}");
    let d = report
        .result(Rule::Sequence)
        .map(|r| r.detail.clone())
        .unwrap_or_default();
    assert!(
        d.contains("1 seq gaps (1 frames lost)") && d.contains("seq 299 -> 301"),
        "{d}"
    );
}

#[test]
fn a_slow_host_link_still_passes() {
    // Commands take 1.5 periods to arrive: every echo comes a frame later.
    let b = Behaviour {
        latency_us: 1500,
        ..Behaviour::default()
    };
    let (report, _) = check(b, CheckConfig::default());
    assert!(report.passed, "{report}");
}

#[test]
fn a_frozen_rig_clock_ends_the_script_and_fails_rate_and_sequence() {
    let b = Behaviour {
        frozen_clock: true,
        ..Behaviour::default()
    };
    let (report, _) = check(b, CheckConfig::default());
    let f = failed(&report);
    assert!(f.contains(&Rule::Rate) && f.contains(&Rule::Sequence), "{report}");
}

#[test]
fn a_rig_that_never_arms_ends_the_script_and_fails_the_handshake() {
    // A watchdog of 0 us disarms it again before every frame: it never shows armed.
    let b = Behaviour {
        watchdog_us: Some(0),
        ..Behaviour::default()
    };
    let (report, sent) = check(b, CheckConfig::default());
    assert_eq!(failed(&report), [Rule::ArmHandshake], "{report}");
    for rule in [Rule::OutOfOrderIgnored, Rule::Watchdog] {
        assert_eq!(report.result(rule).map(|r| r.verdict), Some(Verdict::Skip), "{report}");
    }
    assert_eq!(sent.last().map(|s| s.purpose), Some(Purpose::FinalDisable));
}

#[test]
fn ignoring_out_of_order_commands_silently_fails_that_rule() {
    let b = Behaviour {
        flag_out_of_order: false,
        ..Behaviour::default()
    };
    let (report, _) = check(b, CheckConfig::default());
    assert_eq!(failed(&report), [Rule::OutOfOrderIgnored], "{report}");
    let d = report
        .result(Rule::OutOfOrderIgnored)
        .map(|r| r.detail.clone())
        .unwrap_or_default();
    assert!(d.contains("not flagged with COMMAND_REJECTED"), "{d}");
}

#[test]
fn out_of_order_commands_that_feed_the_watchdog_fail_that_rule() {
    let b = Behaviour {
        out_of_order_feeds_watchdog: true,
        ..Behaviour::default()
    };
    let (report, _) = check(b, CheckConfig::default());
    assert_eq!(failed(&report), [Rule::OutOfOrderIgnored], "{report}");
    let d = report
        .result(Rule::OutOfOrderIgnored)
        .map(|r| r.detail.clone())
        .unwrap_or_default();
    assert!(
        d.contains("kept the rig armed") && d.contains("must not restart the watchdog"),
        "{d}"
    );
}

#[test]
fn the_plain_re_arm_test_lets_a_future_answer_re_arm_and_fails_the_refusal_rule() {
    let b = Behaviour {
        rearm_at_or_after: true,
        // Judge the re-arm alone: with the window of section 11 the future answer would
        // be ignored before the re-arm test.
        ignore_out_of_order: false,
        ..Behaviour::default()
    };
    let (report, _) = check(b, CheckConfig::default());
    assert!(failed(&report).contains(&Rule::EnableRefusedWhileDisarmed), "{report}");
    let d = report
        .result(Rule::EnableRefusedWhileDisarmed)
        .map(|r| r.detail.clone())
        .unwrap_or_default();
    assert!(d.contains("a frame not sent yet (+1000) re-armed the rig"), "{d}");
}

#[test]
fn the_text_report_has_one_line_per_rule_and_a_summary() {
    let (report, _) = check(Behaviour::default(), CheckConfig::default());
    let text = report.to_string();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), Rule::ALL.len() + 1, "{text}");
    for (line, rule) in lines.iter().zip(Rule::ALL) {
        assert!(line.starts_with("PASS  "), "{line}");
        assert!(line.contains(rule.name()) && line.contains(rule.section()), "{line}");
    }
    assert!(
        lines.last().is_some_and(|l| l.contains("11 pass, 0 fail, 0 skip")),
        "{text}"
    );
    let json = serde_json::to_value(&report).unwrap_or_default();
    assert_eq!(json["rules"][10]["rule"], "watchdog");
    assert_eq!(json["rules"][10]["section"], "§12");
    assert_eq!(json["rules"][10]["verdict"], "pass");
    assert_eq!(json["passed"], true);
}

#[test]
fn bad_settings_are_refused() {
    assert!(CheckConfig::with_rate(0.0).validate().is_err());
    assert!(CheckConfig::with_rate(f64::NAN).validate().is_err());
    assert!(CheckConfig::with_rate(1000.0).validate().is_ok());
    let cfg = CheckConfig {
        listen_s: -1.0,
        ..CheckConfig::default()
    };
    assert!(cfg.validate().is_err());
}

#[test]
fn the_host_clock_rate_ignores_bursts_of_late_frames() {
    use crate::record::FrameRec;
    // 1500 frames at 1 kHz, 80 us transit, jitter up to 50 us; frames 1200..1240 held up
    // 40 ms (a stalled reader) and frames 10..30 by 20 ms.
    let frames: Vec<FrameRec> = (0..1500u32)
        .map(|k| {
            let t = u64::from(k) * 1000;
            let jitter = u64::from(k * 7919 % 50);
            let stall = match k {
                10..30 => 20_000,
                1200..1240 => 40_000 - 1000 * u64::from(k - 1200),
                _ => 0,
            };
            FrameRec {
                header: Header::sensor(k + 77, t),
                body: SensorFrame::default(),
                host_ns: (t + 80 + jitter + stall) * 1000,
            }
        })
        .collect();
    let rate = rules::host_rate_hz(&frames).unwrap_or_default();
    assert!((rate - 1000.0).abs() < 0.2, "{rate}");
    // A host clock 3 % fast is seen.
    let fast: Vec<FrameRec> = frames
        .iter()
        .map(|f| FrameRec {
            host_ns: f.host_ns * 103 / 100,
            ..*f
        })
        .collect();
    let rate = rules::host_rate_hz(&fast).unwrap_or_default();
    assert!((rate - 1000.0 / 1.03).abs() < 0.2, "{rate}");
}

#[test]
fn a_stall_that_trips_the_rig_mid_stream_is_recovered_and_reported() {
    // Frame 1100 is inside the stream (which starts at about frame 1005): commands are
    // held up 60 ms, the rig trips, the check re-arms it and streams again.
    let b = Behaviour {
        stall: Some((1100, 60_000)),
        ..Behaviour::default()
    };
    let (report, sent) = check(b, CheckConfig::default());
    assert!(report.passed, "{report}");
    assert_eq!(
        sent.iter().filter(|s| s.purpose == Purpose::Arm).count(),
        2,
        "armed again after the stall"
    );
    let d = report
        .result(Rule::Watchdog)
        .map(|r| r.detail.clone())
        .unwrap_or_default();
    assert!(
        d.contains("disarmed once while commands streamed") && d.contains("frame 1150"),
        "{d}"
    );
}

#[test]
fn a_watchdog_that_trips_while_commands_flow_fails_as_early() {
    let b = Behaviour {
        watchdog_us: Some(20_000),
        ..Behaviour::default()
    };
    let (report, _) = check(b, CheckConfig::default());
    assert!(failed(&report).contains(&Rule::Watchdog), "{report}");
    let d = report
        .result(Rule::Watchdog)
        .map(|r| r.detail.clone())
        .unwrap_or_default();
    assert!(d.starts_with("tripped early"), "{d}");
}
