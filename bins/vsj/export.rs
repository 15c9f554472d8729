//! `vsj export csv FILE`: a recording's topics as CSV files for pandas or a spreadsheet,
//! one per topic, with the field names and units in the header.

use std::collections::{BTreeMap, HashSet};
use std::fs::File;
use std::io::{BufWriter, Write as _};
use std::path::{Path, PathBuf};

use anyhow::{Context as _, bail};
use clap::{Args, Subcommand};
use serde::Serialize;
use serde_json::Value;
use vsj_bus::Topic;
use vsj_record::Recording;
use vsj_record::schema::{example_sample, flatten, unit_of_path};

use crate::args::Output;

/// `vsj export`: a recording in other formats.
#[derive(Debug, Subcommand)]
pub enum ExportCommand {
    /// One CSV file per topic: a header row of field names with units (`theta_a [rad]`,
    /// nested fields dotted: `wait.lead_ns [ns]`), leading `log_time_ns` (when the
    /// recorder took the sample) and `publish_time_ns` (the sample's own stamp), both ns
    /// since the Unix epoch; numbers as they read back exactly.
    Csv(CsvArgs),
}

/// `vsj export csv`.
#[derive(Debug, Args)]
pub struct CsvArgs {
    /// The recording (an MCAP file written by `vsj record`).
    pub file: PathBuf,
    /// A topic to export (`sensors`, `sim-truth`, ...); repeat for several [default:
    /// every topic in the file].
    #[arg(long = "topic", value_name = "NAME")]
    pub topics: Vec<Topic>,
    /// Directory for the CSV files, created if needed [default: the recording's
    /// directory]. Each is named `<file stem>-<topic>.csv`.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// One CSV file written.
#[derive(Debug, Serialize)]
struct Written {
    topic: &'static str,
    path: PathBuf,
    rows: u64,
    columns: usize,
}

/// What `vsj export csv` did, as printed with `--json`.
#[derive(Debug, Serialize)]
struct Exported {
    file: PathBuf,
    files: Vec<Written>,
    /// Why reading stopped before the end of the recording, if it did.
    stopped_early: Option<String>,
}

/// Run `vsj export`.
pub fn export(cmd: &ExportCommand, out: Output) -> anyhow::Result<()> {
    match cmd {
        ExportCommand::Csv(a) => csv(a, out),
    }
}

/// The CSV header name of a field: `path [unit]`, or the bare path without a unit.
fn header_name(topic: Topic, path: &str) -> String {
    match unit_of_path(topic, path) {
        Some(u) if !u.is_empty() => format!("{path} [{u}]"),
        _ => path.to_owned(),
    }
}

/// A field's value as CSV text: numbers so that they read back exactly (integers as
/// they are, floats by Rust's shortest round-trip `{}`), text quoted when it must be,
/// nothing for a missing value.
fn cell(v: Option<&Value>) -> String {
    match v {
        None | Some(Value::Null) => String::new(),
        Some(Value::Number(n)) => {
            if let Some(u) = n.as_u64() {
                u.to_string()
            } else if let Some(i) = n.as_i64() {
                i.to_string()
            } else {
                n.as_f64().map_or_else(String::new, |f| format!("{f}"))
            }
        }
        Some(Value::Bool(b)) => b.to_string(),
        Some(Value::String(s)) => quote(s),
        // flatten() leaves no containers; an empty one has no leaves.
        Some(other) => quote(&other.to_string()),
    }
}

/// RFC 4180 quoting where needed.
fn quote(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_owned()
    }
}

/// The columns of one topic: its schema's fields in order, then any others its
/// messages have (a longer process table), in the order first seen.
#[derive(Debug, Default)]
struct Columns {
    names: Vec<String>,
    seen: HashSet<String>,
    rows: u64,
}

impl Columns {
    fn new(topic: Topic) -> Columns {
        let mut c = Columns::default();
        // The schema's fields, except the example's one process-table entry (a table's
        // columns are those its messages have).
        if topic != Topic::Processes {
            for (path, _) in flatten(&example_sample(topic)) {
                c.add(path);
            }
        }
        c
    }

    fn add(&mut self, path: String) {
        if self.seen.insert(path.clone()) {
            self.names.push(path);
        }
    }
}

/// mcap 0.26's reader panics on some malformed records; vsj-record catches that and
/// ends the reading there, reported as an unreadable record. This keeps the panic's
/// message and backtrace off the terminal for panics inside the mcap crate only; every
/// other panic is reported as before.
pub(crate) fn quiet_mcap_panics() {
    let previous = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let in_mcap = info
            .location()
            .is_some_and(|l| l.file().contains("/mcap-") || l.file().contains("\\mcap-"));
        if !in_mcap {
            previous(info);
        }
    }));
}

fn csv(a: &CsvArgs, out: Output) -> anyhow::Result<()> {
    quiet_mcap_panics();
    let recording = Recording::open(&a.file).context("vsj export csv")?;
    let wanted: Option<HashSet<Topic>> = (!a.topics.is_empty()).then(|| a.topics.iter().copied().collect());
    // Pass 1: which topics the file has, and their columns.
    let mut columns: BTreeMap<Topic, Columns> = BTreeMap::new();
    if let Some(w) = &wanted {
        for &t in w {
            columns.insert(t, Columns::new(t));
        }
    }
    let mut messages = recording.messages();
    let mut read = 0u64;
    for m in messages.by_ref() {
        read += 1;
        if wanted.as_ref().is_some_and(|w| !w.contains(&m.topic)) {
            continue;
        }
        let v = m
            .value()
            .with_context(|| format!("{}: message {} of {}", a.file.display(), m.sequence, m.topic))?;
        let c = columns.entry(m.topic).or_insert_with(|| Columns::new(m.topic));
        for (path, _) in flatten(&v) {
            c.add(path);
        }
    }
    let stopped = messages.stopped().map(str::to_owned);
    if read == 0 {
        match &stopped {
            Some(why) => bail!("{}: no message could be read ({why})", a.file.display()),
            None => bail!("{}: the recording has no vsj messages", a.file.display()),
        }
    }
    let dir = match &a.out {
        Some(d) => d.clone(),
        None => a
            .file
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .map_or_else(|| PathBuf::from("."), Path::to_path_buf),
    };
    std::fs::create_dir_all(&dir).with_context(|| format!("--out {}", dir.display()))?;
    let stem = a
        .file
        .file_stem()
        .map_or_else(|| "recording".into(), |s| s.to_string_lossy().into_owned());
    // Pass 2: the rows.
    let mut files: BTreeMap<Topic, (PathBuf, BufWriter<File>)> = BTreeMap::new();
    for (&topic, c) in &columns {
        let path = dir.join(format!("{stem}-{topic}.csv"));
        let file = File::create(&path).with_context(|| format!("cannot create {}", path.display()))?;
        let mut w = BufWriter::new(file);
        let mut header = vec!["log_time_ns [ns]".to_owned(), "publish_time_ns [ns]".to_owned()];
        header.extend(c.names.iter().map(|p| quote(&header_name(topic, p))));
        writeln!(w, "{}", header.join(",")).with_context(|| path.display().to_string())?;
        files.insert(topic, (path, w));
    }
    let mut row = String::new();
    for m in recording.messages() {
        let (Some((path, w)), Some(c)) = (files.get_mut(&m.topic), columns.get_mut(&m.topic)) else {
            continue;
        };
        let v = m
            .value()
            .with_context(|| format!("{}: message {} of {}", a.file.display(), m.sequence, m.topic))?;
        let fields: BTreeMap<String, Value> = flatten(&v).into_iter().collect();
        row.clear();
        row.push_str(&m.log_time_ns.to_string());
        row.push(',');
        row.push_str(&m.publish_time_ns.to_string());
        for name in &c.names {
            row.push(',');
            row.push_str(&cell(fields.get(name)));
        }
        writeln!(w, "{row}").with_context(|| path.display().to_string())?;
        c.rows += 1;
    }
    let mut written = Vec::new();
    for (topic, (path, mut w)) in files {
        w.flush().with_context(|| path.display().to_string())?;
        let c = &columns[&topic];
        written.push(Written {
            topic: topic.as_str(),
            path,
            rows: c.rows,
            columns: c.names.len() + 2,
        });
    }
    if let Some(why) = &stopped {
        eprintln!(
            "warning: {}: stopped early after {read} messages ({why}): the recorder did not close the file \
             (killed?); exported what was readable, up to its last complete chunk",
            a.file.display()
        );
    }
    let result = Exported {
        file: a.file.clone(),
        files: written,
        stopped_early: stopped,
    };
    out.emit(&result, || {
        let mut s = String::new();
        for f in &result.files {
            s += &format!(
                "{}: {} rows, {} columns ({})\n",
                f.path.display(),
                f.rows,
                f.columns,
                f.topic
            );
        }
        s
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cells_read_back_exactly() {
        for f in [0.1, 1e-9, -0.25 + 1e-9, 1.0 / 3.0, f64::MAX, f64::MIN_POSITIVE, 12.5] {
            let text = cell(Some(&serde_json::json!(f)));
            assert_eq!(text.parse::<f64>().ok(), Some(f), "{text}");
        }
        assert_eq!(cell(Some(&serde_json::json!(u64::MAX))), u64::MAX.to_string());
        assert_eq!(cell(Some(&serde_json::json!(-3))), "-3");
        assert_eq!(cell(Some(&serde_json::json!("a,\"b\""))), "\"a,\"\"b\"\"\"");
        assert_eq!(cell(None), "");
        assert_eq!(header_name(Topic::Sensors, "theta_a"), "theta_a [rad]");
        assert_eq!(header_name(Topic::Sensors, "seq"), "seq");
        assert_eq!(header_name(Topic::Health, "wait.lead_ns"), "wait.lead_ns [ns]");
    }
}
