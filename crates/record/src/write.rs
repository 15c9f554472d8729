//! Writing a recording: one MCAP channel per topic, JSON messages with a JSON Schema,
//! in zstd-compressed chunks closed at least once a second, so that a recorder killed
//! with SIGKILL leaves a file readable up to its last closed chunk.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use mcap::records::MessageHeader;
use mcap::{Compression, WriteOptions};
use vsj_bus::{AnySample, Topic};

use crate::RecordError;
use crate::schema::{json_schema, schema_name};
use crate::time::{Clocks, sample_stamp_ns};

/// The MCAP profile of vsj's recordings (no ROS: JSON messages with JSON Schemas).
pub const PROFILE: &str = "";
/// The message encoding of every channel.
pub const MESSAGE_ENCODING: &str = "json";
/// The schema encoding of every channel.
pub const SCHEMA_ENCODING: &str = "jsonschema";
/// The name of the metadata record that describes the recording.
pub const METADATA_NAME: &str = "vsj";

/// What a recording says about where it came from, written at its start.
#[derive(Debug, Clone, Default)]
pub struct RecordingInfo {
    /// The instance recorded.
    pub instance: String,
    /// vsj's version.
    pub vsj_version: String,
    /// The rig parameter file the stack ran with, as `(file name, contents)`; attached
    /// to the recording, so that an offline analysis uses the same parameters.
    pub rig_file: Option<(String, Vec<u8>)>,
    /// Anything else to note (`key = value`).
    pub extra: BTreeMap<String, String>,
}

/// Counters of a recording in progress.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct WriteStats {
    /// Messages written.
    pub messages: u64,
    /// Chunks closed (each readable after a SIGKILL).
    pub chunks: u64,
    /// JSON bytes of the messages before compression.
    pub json_bytes: u64,
}

/// A recording being written.
pub struct McapWriter {
    writer: Option<mcap::Writer<BufWriter<File>>>,
    path: PathBuf,
    channels: BTreeMap<Topic, u16>,
    sequence: BTreeMap<Topic, u32>,
    clocks: Clocks,
    chunk_every: Duration,
    last_chunk: Instant,
    stats: WriteStats,
    buf: Vec<u8>,
}

impl std::fmt::Debug for McapWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("McapWriter")
            .field("path", &self.path)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

/// Chunks are closed at this uncompressed size at the latest (zstd compresses a chunk of
/// vsj's JSON about 10:1).
const CHUNK_BYTES: u64 = 4 << 20;

impl McapWriter {
    /// Creates `path` (replacing a file there) and writes the recording's header, its
    /// metadata and the rig file. Chunks are closed every `chunk_every` at the latest
    /// (what a SIGKILL can lose).
    ///
    /// # Errors
    /// [`RecordError::Io`] if the file cannot be created, [`RecordError::Mcap`] if the
    /// header cannot be written.
    pub fn create(path: &Path, info: &RecordingInfo, chunk_every: Duration) -> Result<McapWriter, RecordError> {
        McapWriter::create_with_level(path, info, chunk_every, None)
    }

    /// [`McapWriter::create`] with the chunks' zstd level (1..=19; `None`: the `mcap`
    /// crate's default, 3): a higher level makes a smaller file for more CPU.
    ///
    /// # Errors
    /// As [`McapWriter::create`].
    pub fn create_with_level(
        path: &Path,
        info: &RecordingInfo,
        chunk_every: Duration,
        zstd_level: Option<u32>,
    ) -> Result<McapWriter, RecordError> {
        let file = File::create(path).map_err(|source| RecordError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let mcap_err = |source| RecordError::Mcap {
            path: path.to_path_buf(),
            source,
        };
        let mut writer = WriteOptions::new()
            .profile(PROFILE)
            .library(format!("vsj {}", info.vsj_version))
            .compression(Some(Compression::Zstd))
            .chunk_size(Some(CHUNK_BYTES))
            .compression_level(zstd_level.unwrap_or(0))
            .create(BufWriter::new(file))
            .map_err(mcap_err)?;
        let clocks = Clocks::now();
        let mut metadata = info.extra.clone();
        metadata.insert("instance".into(), info.instance.clone());
        metadata.insert("vsj_version".into(), info.vsj_version.clone());
        metadata.insert("realtime_minus_monotonic_ns".into(), clocks.offset_ns().to_string());
        metadata.insert(
            "log_time".into(),
            "when the recorder took the sample from the bus, ns since the Unix epoch".into(),
        );
        metadata.insert(
            "publish_time".into(),
            "the sample's own stamp (host_rx_ns, sent_ns, stamp_ns or rx_ns, CLOCK_MONOTONIC) on the same \
             clock as log_time; log_time if it has none"
                .into(),
        );
        if let Some((name, _)) = &info.rig_file {
            metadata.insert("rig_file".into(), name.clone());
        }
        writer
            .write_metadata(&mcap::records::Metadata {
                name: METADATA_NAME.into(),
                metadata,
            })
            .map_err(mcap_err)?;
        if let Some((name, data)) = &info.rig_file {
            let now = clocks.realtime_of(vsj_bus::monotonic_ns());
            writer
                .attach(&mcap::Attachment {
                    log_time: now,
                    create_time: now,
                    name: name.clone(),
                    media_type: "application/toml".into(),
                    data: data.as_slice().into(),
                })
                .map_err(mcap_err)?;
        }
        Ok(McapWriter {
            writer: Some(writer),
            path: path.to_path_buf(),
            channels: BTreeMap::new(),
            sequence: BTreeMap::new(),
            clocks,
            chunk_every,
            last_chunk: Instant::now(),
            stats: WriteStats::default(),
            buf: Vec::with_capacity(1024),
        })
    }

    /// The file being written.
    #[must_use]
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The counters so far.
    #[must_use]
    pub fn stats(&self) -> WriteStats {
        self.stats
    }

    fn mcap_err(&self, source: mcap::McapError) -> RecordError {
        RecordError::Mcap {
            path: self.path.clone(),
            source,
        }
    }

    fn channel(&mut self, topic: Topic) -> Result<u16, RecordError> {
        if let Some(&id) = self.channels.get(&topic) {
            return Ok(id);
        }
        let schema = serde_json::to_vec(&json_schema(topic)).map_err(|e| RecordError::Encode {
            topic,
            what: e.to_string(),
        })?;
        let writer = self.writer.as_mut().ok_or(RecordError::Finished)?;
        let result = writer
            .add_schema(&schema_name(topic), SCHEMA_ENCODING, &schema)
            .and_then(|schema_id| {
                let mut meta = BTreeMap::new();
                meta.insert("topic".into(), topic.as_str().to_owned());
                writer.add_channel(schema_id, &topic.service_name(), MESSAGE_ENCODING, &meta)
            });
        let id = result.map_err(|e| self.mcap_err(e))?;
        self.channels.insert(topic, id);
        Ok(id)
    }

    /// Writes `sample`, taken from the bus at `received_ns` (`CLOCK_MONOTONIC`).
    ///
    /// # Errors
    /// [`RecordError::Mcap`] if writing fails (a full disk, say); the file stays
    /// readable up to its last closed chunk.
    pub fn write(&mut self, sample: &AnySample, received_ns: u64) -> Result<(), RecordError> {
        let topic = sample.topic();
        let channel_id = self.channel(topic)?;
        self.buf.clear();
        let mut ser = serde_json::Serializer::new(&mut self.buf);
        sample.serialize_sample(&mut ser).map_err(|e| RecordError::Encode {
            topic,
            what: e.to_string(),
        })?;
        let log_time = self.clocks.realtime_of(received_ns);
        let publish_time = sample_stamp_ns(sample, received_ns).map_or(log_time, |s| self.clocks.realtime_of(s));
        let seq = self.sequence.entry(topic).or_insert(0);
        *seq = seq.wrapping_add(1);
        let header = MessageHeader {
            channel_id,
            sequence: *seq,
            log_time,
            publish_time,
        };
        let writer = self.writer.as_mut().ok_or(RecordError::Finished)?;
        let result = writer.write_to_known_channel(&header, &self.buf);
        result.map_err(|e| self.mcap_err(e))?;
        self.stats.messages += 1;
        self.stats.json_bytes += self.buf.len() as u64;
        if self.last_chunk.elapsed() >= self.chunk_every {
            self.close_chunk()?;
        }
        Ok(())
    }

    /// Closes the current chunk and flushes it to the file: everything written so far
    /// is readable even if the process is killed next.
    ///
    /// # Errors
    /// [`RecordError::Mcap`] if writing fails.
    pub fn close_chunk(&mut self) -> Result<(), RecordError> {
        self.last_chunk = Instant::now();
        let writer = self.writer.as_mut().ok_or(RecordError::Finished)?;
        let result = writer.flush();
        result.map_err(|e| self.mcap_err(e))?;
        self.stats.chunks += 1;
        Ok(())
    }

    /// Closes the recording: the last chunk, the summary (indexes, statistics) and the
    /// footer. Returns the counters.
    ///
    /// # Errors
    /// [`RecordError::Mcap`] if writing fails.
    pub fn finish(mut self) -> Result<WriteStats, RecordError> {
        self.finish_in_place()?;
        Ok(self.stats)
    }

    fn finish_in_place(&mut self) -> Result<(), RecordError> {
        if let Some(mut writer) = self.writer.take() {
            writer.finish().map_err(|e| self.mcap_err(e))?;
            let mut inner = writer.into_inner();
            std::io::Write::flush(&mut inner).map_err(|source| RecordError::Io {
                path: self.path.clone(),
                source,
            })?;
        }
        Ok(())
    }
}

impl Drop for McapWriter {
    fn drop(&mut self) {
        // Best effort: an unfinished recording is still readable to its last chunk.
        let _ = self.finish_in_place();
    }
}
