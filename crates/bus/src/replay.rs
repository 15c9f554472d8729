//! Replay instances: the rule that keeps replayed samples away from motors, and how a
//! tool tells that an instance is a replay and of which recording.
//!
//! `vsj replay` opens its bus as [`REPLAY_NODE`], then refuses to go on if the
//! instance has a live [`IO_NODE`]; vsj-io opens its bus, then refuses to go on if the
//! instance has a live replay ([`live_replay`]). Each registers before it looks, so
//! of two that start at the same moment at least one sees the other. The replay also
//! looks again every second and stops if a vsj-io appears (one built before this rule).
//!
//! The replay leaves a marker in the instance's run-time directory
//! ([`replay_marker_path`]) naming its recording; it counts only while the replay node
//! of the pid it names is alive, so a marker left by a killed replay says nothing.

use std::path::{Path, PathBuf};

use crate::admin::{NodeInfo, NodeLiveness, list_nodes};
use crate::error::AdminError;
use crate::topic::Instance;

/// The node name of `vsj replay`.
pub const REPLAY_NODE: &str = "vsj-replay";

/// The node name of vsj-io, the only process that writes to the rig.
pub const IO_NODE: &str = "vsj-io";

/// A replay running in an instance.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LiveReplay {
    /// The replay's process (None if its node does not say).
    pub pid: Option<u32>,
    /// The recording it replays, as given to `vsj replay` (made absolute), if its
    /// marker could be read.
    pub file: Option<String>,
}

impl LiveReplay {
    /// `replay of FILE (vsj replay, pid N)`, for people.
    #[must_use]
    pub fn describe(&self) -> String {
        let file = self.file.as_deref().unwrap_or("an unknown recording");
        match self.pid {
            Some(pid) => format!("replay of {file} (vsj replay, pid {pid})"),
            None => format!("replay of {file} (vsj replay)"),
        }
    }
}

/// Where `vsj replay` writes its marker: `<runtime dir>/replay`.
#[must_use]
pub fn replay_marker_path(instance: &Instance) -> PathBuf {
    instance.runtime_dir().join("replay")
}

/// Writes the marker of a replay of `file` by this process (atomically) and returns its
/// path.
///
/// # Errors
/// [`AdminError::Io`] if the directory or file cannot be written.
pub fn write_replay_marker(instance: &Instance, file: &Path) -> Result<PathBuf, AdminError> {
    let path = replay_marker_path(instance);
    let io_error = |p: &Path| {
        let instance = instance.clone();
        let path = p.display().to_string();
        move |source| AdminError::Io { instance, path, source }
    };
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(io_error(dir))?;
    }
    let tmp = path.with_extension(format!("{}.tmp", std::process::id()));
    let text = format!("pid {}\nfile {}\n", std::process::id(), file.display());
    std::fs::write(&tmp, text).map_err(io_error(&tmp))?;
    std::fs::rename(&tmp, &path).map_err(io_error(&path))?;
    Ok(path)
}

/// Removes this process's replay marker, if it is still this process's.
pub fn remove_replay_marker(instance: &Instance) {
    let path = replay_marker_path(instance);
    if read_marker(&path).is_some_and(|(pid, _)| pid == std::process::id()) {
        let _ = std::fs::remove_file(&path);
    }
}

/// `(pid, file)` of a marker.
fn read_marker(path: &Path) -> Option<(u32, String)> {
    let text = std::fs::read_to_string(path).ok()?;
    let mut pid = None;
    let mut file = None;
    for line in text.lines() {
        if let Some(p) = line.strip_prefix("pid ") {
            pid = p.trim().parse().ok();
        } else if let Some(f) = line.strip_prefix("file ") {
            file = Some(f.to_owned());
        }
    }
    Some((pid?, file?))
}

/// The live nodes of `instance` called `name`, this process's own left out.
///
/// # Errors
/// As [`list_nodes`].
pub fn live_nodes_named(instance: &Instance, name: &str) -> Result<Vec<NodeInfo>, AdminError> {
    let own = std::process::id();
    Ok(list_nodes(instance)?
        .into_iter()
        .filter(|n| n.state == NodeLiveness::Alive && n.name == name && n.pid != Some(own))
        .collect())
}

/// The replay running in `instance` (another process's), if any: a live
/// [`REPLAY_NODE`], with the recording its marker names.
///
/// # Errors
/// As [`list_nodes`].
pub fn live_replay(instance: &Instance) -> Result<Option<LiveReplay>, AdminError> {
    let Some(node) = live_nodes_named(instance, REPLAY_NODE)?.into_iter().next() else {
        return Ok(None);
    };
    let file = read_marker(&replay_marker_path(instance))
        .filter(|(pid, _)| node.pid == Some(*pid))
        .map(|(_, file)| file);
    Ok(Some(LiveReplay { pid: node.pid, file }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_marker_names_its_pid_and_file() {
        let instance = Instance::unique("replay-marker");
        let path = write_replay_marker(&instance, Path::new("/data/run 1.mcap")).unwrap();
        assert_eq!(
            read_marker(&path),
            Some((std::process::id(), "/data/run 1.mcap".to_owned()))
        );
        // No live replay node: the marker alone is no replay.
        assert_eq!(live_replay(&instance).unwrap(), None);
        remove_replay_marker(&instance);
        assert!(!path.exists());
        let _ = std::fs::remove_dir_all(instance.runtime_dir());
        let _ = crate::remove_instance_files(&instance);
    }

    #[test]
    fn a_replay_describes_itself() {
        let r = LiveReplay {
            pid: Some(7),
            file: Some("/tmp/a.mcap".into()),
        };
        assert_eq!(r.describe(), "replay of /tmp/a.mcap (vsj replay, pid 7)");
        let r = LiveReplay { pid: None, file: None };
        assert_eq!(r.describe(), "replay of an unknown recording (vsj replay)");
    }
}
