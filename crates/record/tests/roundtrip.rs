//! A recording reads back as written: every sample equal, the times as stamped, the
//! rig file attached; and a recording cut short (its writer killed) reads up to its
//! last closed chunk.

use std::time::Duration;

use vsj_bus::{AnySample, SensorSample, SimTruth, Topic, monotonic_ns};
use vsj_record::{McapWriter, Recording, RecordingInfo};

fn info() -> RecordingInfo {
    RecordingInfo {
        instance: "test".into(),
        vsj_version: "0.0.0-test".into(),
        rig_file: Some(("rig.toml".into(), b"[rig]\nk = 1\n".to_vec())),
        ..RecordingInfo::default()
    }
}

fn sensors(seq: u64, t0: u64) -> SensorSample {
    SensorSample {
        seq,
        rig_time_us: seq * 1000,
        host_rx_ns: t0 + seq * 1_000_000,
        theta_a: 0.1 * seq as f64,
        theta_j: -0.25 + 1e-9 * seq as f64,
        force_a: 12.5,
        io_flags: SensorSample::MOTORS_ENABLED,
        ..SensorSample::default()
    }
}

#[test]
fn a_recording_reads_back_as_written() {
    let dir = std::env::temp_dir().join(format!("vsj-record-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let path = dir.join("roundtrip.mcap");
    let t0 = monotonic_ns();
    let mut w = McapWriter::create(&path, &info(), Duration::from_secs(1)).expect("create");
    let mut written = Vec::new();
    for seq in 1..=2000 {
        let s = AnySample::Sensors(sensors(seq, t0));
        w.write(&s, t0 + seq * 1_000_000 + 50_000).expect("write");
        written.push(s);
        if seq % 10 == 0 {
            let t = AnySample::SimTruth(SimTruth {
                seq,
                theta_j: 0.5,
                ..SimTruth::default()
            });
            w.write(&t, t0 + seq * 1_000_000 + 60_000).expect("write");
            written.push(t);
        }
    }
    let stats = w.finish().expect("finish");
    assert_eq!(stats.messages, 2200);
    let rec = Recording::open(&path).expect("open");
    assert!(rec.is_complete());
    let mut msgs = rec.messages();
    let read: Vec<AnySample> = msgs.by_ref().map(|m| m.sample().expect("decode")).collect();
    assert_eq!(msgs.stopped(), None);
    assert_eq!(read.len(), written.len());
    let first_difference = read.iter().zip(&written).position(|(r, w)| r != w);
    assert_eq!(first_difference, None, "every sample reads back equal");
    let meta = rec.metadata();
    assert_eq!(meta.get("instance").map(String::as_str), Some("test"));
    let offset: i128 = meta["realtime_minus_monotonic_ns"].parse().expect("offset");
    let first = rec.messages().next().expect("a message");
    assert_eq!(first.topic, Topic::Sensors);
    // publish_time is the sample's own stamp, log_time when it was taken from the bus.
    assert_eq!(i128::from(first.publish_time_ns) - offset, i128::from(t0 + 1_000_000));
    assert_eq!(first.log_time_ns - first.publish_time_ns, 50_000);
    assert_eq!(rec.attachment("rig.toml").as_deref(), Some(&b"[rig]\nk = 1\n"[..]));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_recording_cut_short_reads_up_to_its_last_closed_chunk() {
    let dir = std::env::temp_dir().join(format!("vsj-record-cut-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let path = dir.join("cut.mcap");
    let t0 = monotonic_ns();
    let mut w = McapWriter::create(&path, &info(), Duration::from_secs(3600)).expect("create");
    for seq in 1..=500 {
        w.write(&AnySample::Sensors(sensors(seq, t0)), t0 + seq * 1_000_000)
            .expect("write");
    }
    w.close_chunk().expect("chunk");
    let closed = std::fs::metadata(&path).expect("meta").len();
    for seq in 501..=800 {
        w.write(&AnySample::Sensors(sensors(seq, t0)), t0 + seq * 1_000_000)
            .expect("write");
    }
    // What a SIGKILL leaves: the bytes on disk now, never finished. Cut into the middle
    // of what follows the closed chunk, as a kill in the middle of a write would.
    w.close_chunk().expect("chunk");
    let bytes = std::fs::read(&path).expect("read");
    drop(w);
    let cut = dir.join("cut-killed.mcap");
    let at = usize::try_from(closed).expect("size") + (bytes.len() - usize::try_from(closed).expect("size")) / 2;
    std::fs::write(&cut, &bytes[..at]).expect("write cut");
    let rec = Recording::open(&cut).expect("open");
    assert!(!rec.is_complete());
    let mut msgs = rec.messages();
    let seqs: Vec<u64> = msgs
        .by_ref()
        .map(|m| match m.sample().expect("decode") {
            AnySample::Sensors(s) => s.seq,
            other => panic!("unexpected {other:?}"),
        })
        .collect();
    assert_eq!(seqs, (1..=500).collect::<Vec<u64>>(), "the first chunk, whole");
    assert!(msgs.stopped().is_some(), "it says why it stopped");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn garbage_is_refused_not_read() {
    let dir = std::env::temp_dir().join(format!("vsj-record-garbage-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let path = dir.join("not.mcap");
    std::fs::write(&path, b"hello, this is not mcap").expect("write");
    assert!(matches!(
        Recording::open(&path),
        Err(vsj_record::RecordError::NotMcap { .. })
    ));
    let mut bad = mcap::MAGIC.to_vec();
    bad.extend_from_slice(&[0xff; 64]);
    std::fs::write(&path, &bad).expect("write");
    let rec = Recording::open(&path).expect("magic is there");
    let mut msgs = rec.messages();
    assert_eq!(msgs.by_ref().count(), 0);
    assert!(msgs.stopped().is_some());
    assert!(vsj_record::decode_sample(Topic::Sensors, b"{\"seq\": \"x\"}").is_err());
    let _ = std::fs::remove_dir_all(&dir);
}
