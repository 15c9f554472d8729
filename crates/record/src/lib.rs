//! vsj's recordings: every topic of an instance in one [MCAP](https://mcap.dev) file,
//! which Foxglove, PlotJuggler, the `mcap` CLI and its Python package open as they are.
//!
//! - One channel per topic, named by its service (`vsj/sensors`), with the topic's
//!   JSON Schema ([`schema::json_schema`]: every field by name, its unit in its
//!   description) and JSON messages, exactly what `vsj echo <topic> --json` prints.
//! - Each message's `log_time` is when the recorder took it from the bus and its
//!   `publish_time` the sample's own stamp, both in ns since the Unix epoch
//!   ([`time::Clocks`]).
//! - zstd-compressed chunks, closed at least once a second ([`McapWriter`]): a
//!   recorder killed with SIGKILL leaves a file that reads up to its last closed chunk
//!   ([`Recording`]).
//! - The rig parameter file is attached, and a `vsj` metadata record names the
//!   instance, the version and the clock offset.
//!
//! Pure file work: the recorder process (`vsj record`) owns the bus side.

#![warn(missing_docs)]

use std::path::PathBuf;

use vsj_bus::Topic;

pub mod read;
pub mod schema;
pub mod time;
pub mod write;

pub use read::{Messages, RecordedMessage, Recording, decode_sample, topic_of_channel};
pub use write::{McapWriter, RecordingInfo, WriteStats};

/// Why a recording could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file could not be created, written or read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The MCAP library refused a write or a read.
    #[error("{}: {source}", path.display())]
    Mcap {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: mcap::McapError,
    },
    /// The file is not an MCAP file.
    #[error("{}: not an MCAP file (it does not start with MCAP's magic bytes)", path.display())]
    NotMcap {
        /// The file.
        path: PathBuf,
    },
    /// A sample could not be encoded.
    #[error("topic {topic}: cannot encode a sample: {what}")]
    Encode {
        /// The topic.
        topic: Topic,
        /// Why.
        what: String,
    },
    /// A recorded message is not a sample of its topic.
    #[error("topic {topic}: a recorded message is not a sample of it: {what}")]
    Decode {
        /// The topic.
        topic: Topic,
        /// Why.
        what: String,
    },
    /// The topic's messages are recorded for reading, never published again.
    #[error("topic {topic}: recorded for reading only, never replayed")]
    NotReplayable {
        /// The topic.
        topic: Topic,
    },
    /// The recording was already closed.
    #[error("the recording is already closed")]
    Finished,
}
