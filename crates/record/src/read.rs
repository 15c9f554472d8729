//! Reading a recording back: its messages in file order, decoded to vsj's types, and
//! what it says about itself. A recording whose writer was killed has no summary and
//! may end in a half-written chunk; it is read up to its last complete chunk, and
//! [`Recording::truncated`] says why it stopped there.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use vsj_bus::{AnySample, Topic};
use vsj_bus::{
    CycleTiming, ExternalTorque, Health, IoStatus, JointSetpoint, MotorReference, ProcessTable, SensorSample,
    SetpointStatus, SimFault, SimTruth, StiffnessEstimate, TorqueCommand,
};

use crate::RecordError;
use crate::write::{MESSAGE_ENCODING, METADATA_NAME};

/// A recording, read into memory.
#[derive(Debug)]
pub struct Recording {
    path: PathBuf,
    bytes: Vec<u8>,
}

/// One recorded message.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedMessage<'a> {
    /// The topic (from the channel's service name).
    pub topic: Topic,
    /// When the recorder took it from the bus, ns since the Unix epoch.
    pub log_time_ns: u64,
    /// The sample's own stamp on the same clock (`log_time_ns` if it had none).
    pub publish_time_ns: u64,
    /// The per-topic message counter of the recorder (1, 2, ...).
    pub sequence: u32,
    /// The message: the sample's JSON.
    pub json: Cow<'a, [u8]>,
}

impl RecordedMessage<'_> {
    /// The sample, decoded.
    ///
    /// # Errors
    /// [`RecordError::Decode`] if the JSON is not a sample of its topic.
    pub fn sample(&self) -> Result<AnySample, RecordError> {
        decode_sample(self.topic, &self.json)
    }

    /// The sample's JSON, parsed.
    ///
    /// # Errors
    /// [`RecordError::Decode`] if it is not JSON.
    pub fn value(&self) -> Result<serde_json::Value, RecordError> {
        serde_json::from_slice(&self.json).map_err(|e| RecordError::Decode {
            topic: self.topic,
            what: e.to_string(),
        })
    }
}

/// Decodes a sample of `topic` from its JSON.
///
/// # Errors
/// [`RecordError::Decode`] if the JSON is not one, [`RecordError::NotReplayable`] for
/// the swap topics, whose requests and answers are the launcher's business and are
/// recorded for reading only.
pub fn decode_sample(topic: Topic, json: &[u8]) -> Result<AnySample, RecordError> {
    fn de<T: serde::de::DeserializeOwned>(topic: Topic, json: &[u8]) -> Result<T, RecordError> {
        serde_json::from_slice(json).map_err(|e| RecordError::Decode {
            topic,
            what: e.to_string(),
        })
    }
    Ok(match topic {
        Topic::Sensors => AnySample::Sensors(de::<SensorSample>(topic, json)?),
        Topic::Torque => AnySample::Torque(de::<TorqueCommand>(topic, json)?),
        Topic::Reference => AnySample::Reference(de::<MotorReference>(topic, json)?),
        Topic::Setpoint => AnySample::Setpoint(de::<JointSetpoint>(topic, json)?),
        Topic::SetpointStatus => AnySample::SetpointStatus(de::<SetpointStatus>(topic, json)?),
        Topic::Stiffness => AnySample::Stiffness(de::<StiffnessEstimate>(topic, json)?),
        Topic::IoStatus => AnySample::IoStatus(de::<IoStatus>(topic, json)?),
        Topic::SimTruth => AnySample::SimTruth(de::<SimTruth>(topic, json)?),
        Topic::Health => AnySample::Health(de::<Health>(topic, json)?),
        Topic::ExternalTorque => AnySample::ExternalTorque(de::<ExternalTorque>(topic, json)?),
        Topic::Processes => AnySample::Processes(de::<ProcessTable>(topic, json)?),
        Topic::CycleTiming => AnySample::CycleTiming(de::<CycleTiming>(topic, json)?),
        Topic::SimFault => AnySample::SimFault(de::<SimFault>(topic, json)?),
        Topic::SwapRequest | Topic::SwapStatus => return Err(RecordError::NotReplayable { topic }),
    })
}

/// The topic of an MCAP channel name (`vsj/sensors`), if it is one of vsj's.
#[must_use]
pub fn topic_of_channel(name: &str) -> Option<Topic> {
    let short = name.trim_start_matches('/').strip_prefix("vsj/")?;
    Topic::ALL.into_iter().find(|t| t.as_str() == short)
}

impl Recording {
    /// Reads the file at `path`.
    ///
    /// # Errors
    /// [`RecordError::Io`] if it cannot be read, [`RecordError::NotMcap`] if it does not
    /// start with MCAP's magic.
    pub fn open(path: &Path) -> Result<Recording, RecordError> {
        let bytes = std::fs::read(path).map_err(|source| RecordError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        if !bytes.starts_with(mcap::MAGIC) {
            return Err(RecordError::NotMcap {
                path: path.to_path_buf(),
            });
        }
        Ok(Recording {
            path: path.to_path_buf(),
            bytes,
        })
    }

    /// The file.
    #[must_use]
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Its size, bytes.
    #[must_use]
    pub fn len_bytes(&self) -> u64 {
        self.bytes.len() as u64
    }

    /// Whether the recording was closed (it has its summary and footer); one whose
    /// recorder was killed is not, and is read up to its last complete chunk.
    #[must_use]
    pub fn is_complete(&self) -> bool {
        self.bytes.len() >= 2 * mcap::MAGIC.len() && self.bytes.ends_with(mcap::MAGIC)
    }

    /// Every vsj message, in file order (the order recorded), until the end or the
    /// first unreadable record. Messages on channels that are not vsj topics or not
    /// JSON are skipped.
    pub fn messages(&self) -> Messages<'_> {
        Messages {
            inner: mcap::MessageStream::new_with_options(&self.bytes, mcap::read::Options::ValidateChunkCrcs.into())
                .map_err(|e| e.to_string()),
            stopped: None,
        }
    }

    /// The recording's `vsj` metadata (instance, version, clocks), empty if it has none.
    #[must_use]
    pub fn metadata(&self) -> BTreeMap<String, String> {
        self.records()
            .find_map(|r| match r {
                mcap::records::Record::Metadata(m) if m.name == METADATA_NAME => Some(m.metadata),
                _ => None,
            })
            .unwrap_or_default()
    }

    /// The attachment called `name` (the rig file, for one), if any.
    #[must_use]
    pub fn attachment(&self, name: &str) -> Option<Vec<u8>> {
        self.records().find_map(|r| match r {
            mcap::records::Record::Attachment { header, data, .. } if header.name == name => Some(data.into_owned()),
            _ => None,
        })
    }

    /// The attachments' names.
    #[must_use]
    pub fn attachment_names(&self) -> Vec<String> {
        self.records()
            .filter_map(|r| match r {
                mcap::records::Record::Attachment { header, .. } => Some(header.name),
                _ => None,
            })
            .collect()
    }

    /// The top-level records until the end or the first unreadable one.
    fn records(&self) -> impl Iterator<Item = mcap::records::Record<'_>> {
        let mut reader = mcap::read::LinearReader::new(&self.bytes).ok();
        std::iter::from_fn(move || {
            let r = reader.as_mut()?;
            // As in `Messages::next`: a panic of the reader on a malformed record ends it.
            match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| r.next())) {
                Ok(Some(Ok(record))) => Some(record),
                _ => {
                    reader = None;
                    None
                }
            }
        })
    }
}

/// The messages of a [`Recording`]; see [`Messages::stopped`] for how they ended.
pub struct Messages<'a> {
    inner: Result<mcap::MessageStream<'a>, String>,
    stopped: Option<String>,
}

impl std::fmt::Debug for Messages<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Messages")
            .field("stopped", &self.stopped)
            .finish_non_exhaustive()
    }
}

impl Messages<'_> {
    /// Why reading stopped before the end of the file (a recorder killed in the middle
    /// of a chunk), once the iterator is done; `None` if it read to the end.
    #[must_use]
    pub fn stopped(&self) -> Option<&str> {
        self.stopped.as_deref()
    }
}

impl<'a> Iterator for Messages<'a> {
    type Item = RecordedMessage<'a>;

    fn next(&mut self) -> Option<RecordedMessage<'a>> {
        let stream = match &mut self.inner {
            Ok(s) => s,
            Err(e) => {
                if self.stopped.is_none() {
                    self.stopped = Some(e.clone());
                }
                return None;
            }
        };
        if self.stopped.is_some() {
            return None;
        }
        loop {
            // mcap 0.26 panics on some malformed lengths (an overflow in its linear
            // reader) instead of returning an error: a file is input, so that is caught
            // here and ends the reading like any other unreadable record.
            let next = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| stream.next()));
            let Ok(next) = next else {
                self.stopped = Some("a malformed record (the MCAP reader gave up on it)".into());
                self.inner = Err("a malformed record".into());
                return None;
            };
            match next? {
                Err(e) => {
                    self.stopped = Some(e.to_string());
                    return None;
                }
                Ok(m) => {
                    if m.channel.message_encoding != MESSAGE_ENCODING {
                        continue;
                    }
                    let Some(topic) = topic_of_channel(&m.channel.topic) else {
                        continue;
                    };
                    return Some(RecordedMessage {
                        topic,
                        log_time_ns: m.log_time,
                        publish_time_ns: m.publish_time,
                        sequence: m.sequence,
                        json: m.data,
                    });
                }
            }
        }
    }
}
