//! `vsj export csv`: a recording written from known samples, exported; the header names
//! every field with its unit, the values read back equal to the samples, nested fields
//! are dotted; a recording cut short exports what is readable and says so; a file that
//! is not a recording is a clear error. pandas reads the files when it is installed.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use vsj_bus::{AnySample, Health, ProcessEntry, ProcessTable, SensorSample, Topic, monotonic_ns};
use vsj_record::schema::flatten;
use vsj_record::{McapWriter, RecordingInfo};

mod common;
use common::*;

fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("vsj-export-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

fn info() -> RecordingInfo {
    RecordingInfo {
        instance: "export-test".into(),
        vsj_version: "test".into(),
        rig_file: Some(("rig.toml".into(), b"# rig\n".to_vec())),
        ..RecordingInfo::default()
    }
}

fn sensors(seq: u64, t0: u64) -> SensorSample {
    SensorSample {
        seq,
        rig_time_us: seq * 1000,
        host_rx_ns: t0 + seq * 1_000_000,
        theta_a: 0.1 * seq as f64 + 1e-13,
        theta_b: -1.0 / (seq as f64 + 3.0),
        theta_j: -0.25 + 1e-9 * seq as f64,
        omega_j: 1e-300 * seq as f64,
        force_a: 12.5,
        force_b: f64::MAX / (seq as f64),
        io_flags: SensorSample::MOTORS_ENABLED,
        ..SensorSample::default()
    }
}

fn health(i: u64, t0: u64) -> Health {
    let mut h = Health {
        pid: 4242,
        cycles: i * 100,
        stamp_ns: t0 + i * 100_000_000,
        ..Health::default()
    };
    h.wait.lead_ns = 1234 + u32::try_from(i).expect("small");
    h.wait.items = i;
    h
}

fn table(t0: u64) -> ProcessTable {
    let mut t = ProcessTable {
        stamp_ns: t0 + 5_000,
        ..ProcessTable::default()
    };
    for (i, name) in ["io", "pid, the controller"].into_iter().enumerate() {
        let mut e = ProcessEntry {
            pid: 100 + u32::try_from(i).expect("small"),
            ..ProcessEntry::default()
        };
        e.set_name(name);
        assert!(t.push(e));
    }
    t
}

/// Writes a recording of 1500 sensor samples, 15 health reports and one process table;
/// returns the samples in the order written.
fn write_recording(path: &Path, chunk_every: Duration) -> (McapWriter, Vec<AnySample>) {
    let t0 = monotonic_ns();
    let mut w = McapWriter::create(path, &info(), chunk_every).expect("create");
    let mut written = Vec::new();
    let s = AnySample::Processes(table(t0));
    w.write(&s, t0 + 6_000).expect("write");
    written.push(s);
    for seq in 1..=1500 {
        let s = AnySample::Sensors(sensors(seq, t0));
        w.write(&s, t0 + seq * 1_000_000 + 40_000).expect("write");
        written.push(s);
        if seq % 100 == 0 {
            let h = AnySample::Health(health(seq / 100, t0));
            w.write(&h, t0 + seq * 1_000_000 + 50_000).expect("write");
            written.push(h);
        }
    }
    (w, written)
}

/// A CSV file as its header and rows of cells (the files have no quoted commas except
/// where a test puts them).
fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let header = split_csv(lines.next().expect("a header"));
    let rows = lines.map(split_csv).collect();
    (header, rows)
}

/// RFC 4180 fields of one line.
fn split_csv(line: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    let mut quoted = false;
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match (c, quoted) {
            ('"', true) if chars.peek() == Some(&'"') => {
                cur.push('"');
                chars.next();
            }
            ('"', _) => quoted = !quoted,
            (',', false) => out.push(std::mem::take(&mut cur)),
            _ => cur.push(c),
        }
    }
    out.push(cur);
    out
}

/// The field name of a header cell (`theta_a [rad]` -> `theta_a`).
fn field(header: &str) -> &str {
    header.split(" [").next().unwrap_or(header)
}

/// Every row equals the sample's JSON fields, read back exactly.
fn assert_rows_equal(header: &[String], rows: &[Vec<String>], samples: &[&AnySample]) {
    assert_eq!(rows.len(), samples.len(), "one row per sample");
    for (i, (row, sample)) in rows.iter().zip(samples).enumerate() {
        assert_eq!(row.len(), header.len(), "row {i}");
        let mut json = Vec::new();
        let mut ser = serde_json::Serializer::new(&mut json);
        sample.serialize_sample(&mut ser).expect("serialize");
        let v: serde_json::Value = serde_json::from_slice(&json).expect("json");
        let want: BTreeMap<String, serde_json::Value> = flatten(&v).into_iter().collect();
        for (h, cell) in header.iter().zip(row).skip(2) {
            let name = field(h);
            let w = &want[name];
            match w {
                serde_json::Value::Number(n) if n.is_f64() => {
                    let got: f64 = cell.parse().unwrap_or_else(|_| panic!("row {i} {name}: `{cell}`"));
                    assert_eq!(got.to_bits(), n.as_f64().expect("f64").to_bits(), "row {i} {name}");
                }
                serde_json::Value::Number(n) => assert_eq!(cell, &n.to_string(), "row {i} {name}"),
                serde_json::Value::String(s) => assert_eq!(cell, s, "row {i} {name}"),
                serde_json::Value::Bool(b) => assert_eq!(cell, &b.to_string(), "row {i} {name}"),
                other => panic!("row {i} {name}: unexpected {other}"),
            }
        }
    }
}

#[test]
fn every_topic_exports_with_units_and_exact_values() {
    let dir = temp_dir("all");
    let file = dir.join("run.mcap");
    let (w, written) = write_recording(&file, Duration::from_secs(1));
    w.finish().expect("finish");
    let out = vsj(
        &["export", "csv", file.to_str().expect("utf-8")],
        Duration::from_secs(60),
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "vsj export csv failed: {stderr}");
    assert!(!stderr.contains("stopped early"), "{stderr}");
    eprintln!("{stdout}");
    // Every topic in the file, next to it, each named in the printout with its rows.
    for (topic, rows) in [("sensors", 1500), ("health", 15), ("processes", 1)] {
        let path = dir.join(format!("run-{topic}.csv"));
        assert!(path.exists(), "{} missing", path.display());
        assert!(stdout.contains(&format!("{}: {rows} rows", path.display())), "{stdout}");
    }
    assert_eq!(
        std::fs::read_dir(&dir).expect("dir").count(),
        4,
        "3 CSV files and the recording"
    );

    let of = |t: Topic| -> Vec<&AnySample> { written.iter().filter(|s| s.topic() == t).collect() };
    // Sensors: units in the header, exact values.
    let (header, rows) = read_csv(&dir.join("run-sensors.csv"));
    assert_eq!(header[0], "log_time_ns [ns]");
    assert_eq!(header[1], "publish_time_ns [ns]");
    for h in [
        "seq",
        "rig_time_us [us]",
        "host_rx_ns [ns]",
        "theta_a [rad]",
        "theta_j [rad]",
        "omega_j [rad/s]",
        "force_a [N]",
        "io_flags",
    ] {
        assert!(header.iter().any(|x| x == h), "`{h}` not in {header:?}");
    }
    assert_rows_equal(&header, &rows, &of(Topic::Sensors));
    // The sample's own stamp and the recorder's time, 40 us apart.
    let (log, publish): (u64, u64) = (rows[0][0].parse().expect("log"), rows[0][1].parse().expect("publish"));
    assert_eq!(log - publish, 40_000);
    // Health: nested fields dotted, with units.
    let (header, rows) = read_csv(&dir.join("run-health.csv"));
    assert!(header.iter().any(|x| x == "wait.lead_ns [ns]"), "{header:?}");
    assert!(header.iter().any(|x| x == "stamp_ns [ns]"), "{header:?}");
    assert!(header.iter().any(|x| x == "cycles"), "{header:?}");
    assert_rows_equal(&header, &rows, &of(Topic::Health));
    // Processes: one column per entry's field, text quoted where it must be.
    let (header, rows) = read_csv(&dir.join("run-processes.csv"));
    assert!(header.iter().any(|x| x == "processes.1.name"), "{header:?}");
    assert!(header.iter().any(|x| x == "processes.0.started_ns [ns]"), "{header:?}");
    assert_rows_equal(&header, &rows, &of(Topic::Processes));
    assert!(rows[0].iter().any(|c| c == "pid, the controller"), "{:?}", rows[0]);

    pandas_reads(&dir.join("run-sensors.csv"), 1500, &of(Topic::Sensors));
    let _ = std::fs::remove_dir_all(&dir);
}

/// If pandas is installed: it reads the file, the columns by their headers, and the
/// values equal (not required: CI may not have pandas).
fn pandas_reads(path: &Path, rows: usize, samples: &[&AnySample]) {
    let script = "import pandas as pd, sys\n\
         df = pd.read_csv(sys.argv[1], float_precision='round_trip')\n\
         print(len(df))\n\
         print(repr(float(df['theta_a [rad]'].iloc[0])))\n\
         print(repr(float(df['theta_j [rad]'].iloc[-1])))\n\
         print(int(df['seq'].iloc[-1]))\n";
    let out = Command::new("python3")
        .args(["-c", script, path.to_str().expect("utf-8")])
        .output();
    let Ok(out) = out else {
        eprintln!("no python3: pandas check skipped");
        return;
    };
    let stderr = String::from_utf8_lossy(&out.stderr);
    if !out.status.success() {
        if stderr.contains("No module named 'pandas'") {
            eprintln!("pandas not installed: pandas check skipped");
            return;
        }
        panic!("pandas failed on {}: {stderr}", path.display());
    }
    let stdout = String::from_utf8_lossy(&out.stdout);
    let lines: Vec<&str> = stdout.lines().collect();
    let (AnySample::Sensors(first), AnySample::Sensors(last)) = (samples[0], samples[samples.len() - 1]) else {
        panic!("sensor samples expected");
    };
    assert_eq!(lines[0].parse::<usize>().ok(), Some(rows), "{stdout}");
    assert_eq!(lines[1].parse::<f64>().ok(), Some(first.theta_a), "{stdout}");
    assert_eq!(lines[2].parse::<f64>().ok(), Some(last.theta_j), "{stdout}");
    assert_eq!(lines[3].parse::<u64>().ok(), Some(last.seq), "{stdout}");
    eprintln!("pandas read {} rows, the values equal", rows);
}

#[test]
fn chosen_topics_go_to_the_out_directory() {
    let dir = temp_dir("topic");
    let file = dir.join("run.mcap");
    let (w, written) = write_recording(&file, Duration::from_secs(1));
    w.finish().expect("finish");
    let out_dir = dir.join("csv");
    let out = vsj(
        &[
            "export",
            "csv",
            file.to_str().expect("utf-8"),
            "--topic",
            "health",
            "--out",
            out_dir.to_str().expect("utf-8"),
            "--json",
        ],
        Duration::from_secs(60),
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    let files = v["files"].as_array().expect("files");
    assert_eq!(files.len(), 1, "{v}");
    assert_eq!(files[0]["topic"], "health");
    assert_eq!(files[0]["rows"], 15);
    assert_eq!(v["stopped_early"], serde_json::Value::Null);
    let (header, rows) = read_csv(&out_dir.join("run-health.csv"));
    let samples: Vec<&AnySample> = written.iter().filter(|s| s.topic() == Topic::Health).collect();
    assert_rows_equal(&header, &rows, &samples);
    assert!(!dir.join("run-sensors.csv").exists());
    // An unknown topic is refused by name.
    let out = vsj(
        &["export", "csv", file.to_str().expect("utf-8"), "--topic", "nonsense"],
        Duration::from_secs(60),
    );
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("nonsense"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_recording_cut_short_exports_what_is_readable_and_says_so() {
    let dir = temp_dir("cut");
    let file = dir.join("full.mcap");
    // One chunk per write batch: close a chunk after the first 1000 sensor samples.
    let t0 = monotonic_ns();
    let mut w = McapWriter::create(&file, &info(), Duration::from_secs(3600)).expect("create");
    for seq in 1..=1000 {
        w.write(&AnySample::Sensors(sensors(seq, t0)), t0 + seq * 1_000_000)
            .expect("write");
    }
    w.close_chunk().expect("chunk");
    let closed = std::fs::metadata(&file).expect("meta").len();
    for seq in 1001..=1500 {
        w.write(&AnySample::Sensors(sensors(seq, t0)), t0 + seq * 1_000_000)
            .expect("write");
    }
    w.close_chunk().expect("chunk");
    let bytes = std::fs::read(&file).expect("read");
    drop(w);
    // What a kill in the middle of writing the second chunk leaves.
    let closed = usize::try_from(closed).expect("size");
    let cut = dir.join("killed.mcap");
    std::fs::write(&cut, &bytes[..closed + (bytes.len() - closed) / 2]).expect("write");
    let out = vsj(
        &["export", "csv", cut.to_str().expect("utf-8")],
        Duration::from_secs(60),
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("stopped early"), "it says it stopped early: {stderr}");
    let (header, rows) = read_csv(&dir.join("killed-sensors.csv"));
    assert_eq!(rows.len(), 1000, "the first chunk, whole");
    let samples: Vec<AnySample> = (1..=1000).map(|s| AnySample::Sensors(sensors(s, t0))).collect();
    let refs: Vec<&AnySample> = samples.iter().collect();
    assert_rows_equal(&header, &rows, &refs);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_file_that_is_not_a_recording_is_a_clear_error() {
    let dir = temp_dir("bad");
    let file = dir.join("notes.mcap");
    std::fs::write(&file, "this is not an MCAP file\n").expect("write");
    let out = vsj(
        &["export", "csv", file.to_str().expect("utf-8")],
        Duration::from_secs(60),
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains("not an MCAP file"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    let missing = dir.join("missing.mcap");
    let out = vsj(
        &["export", "csv", missing.to_str().expect("utf-8")],
        Duration::from_secs(60),
    );
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("missing.mcap"));
    // MCAP's magic, then garbage: nothing readable.
    let mut bad = b"\x89MCAP0\r\n".to_vec();
    bad.extend_from_slice(&[0xff; 64]);
    std::fs::write(&file, &bad).expect("write");
    let out = vsj(
        &["export", "csv", file.to_str().expect("utf-8")],
        Duration::from_secs(60),
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(stderr.contains("no message could be read"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}
