//! The launcher's table of the processes it supervises.

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// Longest process name in a [`ProcessEntry`], bytes.
pub const PROCESS_NAME_LEN: usize = 32;

/// One supervised process in the launcher's [`ProcessTable`].
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("vsj::ProcessEntryV1")]
pub struct ProcessEntry {
    /// The process's name in the launch file, UTF-8, NUL-padded; use
    /// [`ProcessEntry::name_str`] / [`ProcessEntry::set_name`]. Serialized as a string.
    #[serde(with = "name_bytes")]
    pub name: [u8; PROCESS_NAME_LEN],
    /// Operating-system process id of the running child; 0 while none runs.
    pub pid: u32,
    /// Restarts since the launcher started (not counting the first start).
    pub restarts: u32,
    /// How the last run ended: the exit code if [`ProcessEntry::last_exit_kind`] is
    /// [`ExitKind::Code`](crate::ExitKind::Code), the signal number if it is
    /// [`ExitKind::Signal`](crate::ExitKind::Signal), else 0.
    pub last_exit: i32,
    /// A [`ProcessState`](crate::ProcessState) code (see [`ProcessEntry::state()`]).
    pub state: u8,
    /// What the process is for: a [`ProcessRole`](crate::ProcessRole) code (see
    /// [`ProcessEntry::role()`]).
    pub role: u8,
    /// An [`ExitKind`](crate::ExitKind) code.
    pub last_exit_kind: u8,
    /// The [`Health::state`](crate::Health::state) last reported by the running child
    /// (matched by pid), or [`ProcessEntry::NO_HEALTH`] if it has reported none.
    pub health: u8,
    /// `CLOCK_MONOTONIC` when the running child was started, ns (0 while none runs).
    pub started_ns: u64,
}

impl ProcessEntry {
    /// `health`: no health sample seen from the running child.
    pub const NO_HEALTH: u8 = 0xff;

    /// How the last run ended, for people: `exit status 1`, `killed by SIGKILL`; `None`
    /// if it has not exited (or `last_exit_kind` is a code this build does not know).
    #[must_use]
    pub fn last_exit_description(&self) -> Option<String> {
        match crate::ExitKind::try_from(self.last_exit_kind) {
            Ok(crate::ExitKind::Code) => Some(format!("exit status {}", self.last_exit)),
            Ok(crate::ExitKind::Signal) => Some(format!("killed by {}", vsj_rt::signal_name(self.last_exit))),
            _ => None,
        }
    }

    /// Stores `name`, truncated to at most 32 bytes at a character boundary.
    pub fn set_name(&mut self, name: &str) {
        self.name = name_to_bytes(name);
    }

    /// The name up to the first NUL (the valid UTF-8 prefix of a foreign writer's bytes).
    #[must_use]
    pub fn name_str(&self) -> &str {
        name_from_bytes(&self.name)
    }

    /// The state, typed.
    ///
    /// # Errors
    /// [`UnknownCode`](crate::UnknownCode) if `state` holds an unknown value.
    pub fn state(&self) -> Result<crate::ProcessState, crate::UnknownCode> {
        crate::ProcessState::try_from(self.state)
    }

    /// The role, typed.
    ///
    /// # Errors
    /// [`UnknownCode`](crate::UnknownCode) if `role` holds an unknown value.
    pub fn role(&self) -> Result<crate::ProcessRole, crate::UnknownCode> {
        crate::ProcessRole::try_from(self.role)
    }
}

/// Most processes a [`ProcessTable`] holds.
pub const MAX_PROCESSES: usize = 16;

/// The launcher's view of the processes it supervises, on
/// [`Topic::Processes`](crate::Topic::Processes): published twice a second and on every
/// change, for `vsj status` and the dashboard.
///
/// Serialized (JSON, `vsj echo processes`) as
/// `{stamp_ns, launcher_pid, processes: [ProcessEntry; count]}`: only the used entries.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("vsj::ProcessTableV1")]
#[serde(into = "ProcessTableSerde", try_from = "ProcessTableSerde")]
pub struct ProcessTable {
    /// `CLOCK_MONOTONIC` when published, ns.
    pub stamp_ns: u64,
    /// Operating-system process id of the launcher (`vsj up`).
    pub launcher_pid: u32,
    /// Entries in use, at the front of `entries` (at most [`MAX_PROCESSES`]).
    pub count: u32,
    /// The processes, in start order; entries from `count` on are zero.
    pub entries: [ProcessEntry; MAX_PROCESSES],
}

impl ProcessTable {
    /// The used entries.
    #[must_use]
    pub fn processes(&self) -> &[ProcessEntry] {
        let n = usize::try_from(self.count).unwrap_or(MAX_PROCESSES).min(MAX_PROCESSES);
        &self.entries[..n]
    }

    /// Appends `entry`; returns false (and changes nothing) if the table is full.
    pub fn push(&mut self, entry: ProcessEntry) -> bool {
        let n = self.processes().len();
        if n >= MAX_PROCESSES {
            return false;
        }
        self.entries[n] = entry;
        self.count = u32::try_from(n + 1).unwrap_or(u32::MAX);
        true
    }

    /// The entry called `name`, if any.
    #[must_use]
    pub fn find(&self, name: &str) -> Option<&ProcessEntry> {
        self.processes().iter().find(|e| e.name_str() == name)
    }
}

/// The serialized shape of a [`ProcessTable`]: only the used entries.
#[derive(Serialize, Deserialize)]
struct ProcessTableSerde {
    stamp_ns: u64,
    launcher_pid: u32,
    processes: Vec<ProcessEntry>,
}

impl From<ProcessTable> for ProcessTableSerde {
    fn from(t: ProcessTable) -> Self {
        Self {
            stamp_ns: t.stamp_ns,
            launcher_pid: t.launcher_pid,
            processes: t.processes().to_vec(),
        }
    }
}

impl TryFrom<ProcessTableSerde> for ProcessTable {
    type Error = String;

    fn try_from(s: ProcessTableSerde) -> Result<Self, Self::Error> {
        if s.processes.len() > MAX_PROCESSES {
            return Err(format!(
                "{} processes, a process table holds at most {MAX_PROCESSES}",
                s.processes.len()
            ));
        }
        let mut table = ProcessTable {
            stamp_ns: s.stamp_ns,
            launcher_pid: s.launcher_pid,
            ..ProcessTable::default()
        };
        for e in s.processes {
            table.push(e);
        }
        Ok(table)
    }
}

/// `name` as NUL-padded bytes, truncated to 32 bytes at a character boundary.
fn name_to_bytes(name: &str) -> [u8; PROCESS_NAME_LEN] {
    let mut end = name.len().min(PROCESS_NAME_LEN);
    while !name.is_char_boundary(end) {
        end -= 1;
    }
    let mut bytes = [0; PROCESS_NAME_LEN];
    bytes[..end].copy_from_slice(&name.as_bytes()[..end]);
    bytes
}

/// The name in NUL-padded `bytes`: up to the first NUL, valid UTF-8 prefix only.
fn name_from_bytes(bytes: &[u8]) -> &str {
    let len = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    let bytes = &bytes[..len];
    match std::str::from_utf8(bytes) {
        Ok(s) => s,
        Err(e) => std::str::from_utf8(&bytes[..e.valid_up_to()]).unwrap_or_default(),
    }
}

/// Serde for a NUL-padded name field: a string.
mod name_bytes {
    use serde::{Deserialize, Deserializer, Serializer};

    use super::{PROCESS_NAME_LEN, name_from_bytes, name_to_bytes};

    pub(super) fn serialize<S: Serializer>(bytes: &[u8; PROCESS_NAME_LEN], s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(name_from_bytes(bytes))
    }

    pub(super) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<[u8; PROCESS_NAME_LEN], D::Error> {
        let name = String::deserialize(d)?;
        if name.len() > PROCESS_NAME_LEN {
            return Err(serde::de::Error::custom(format!(
                "name {name:?} is longer than {PROCESS_NAME_LEN} bytes"
            )));
        }
        Ok(name_to_bytes(&name))
    }
}

// Layout guards: if one of these fails, a field was added, removed or resized.
// Bump the version in that type's `type_name` and update the size here.
const _: () = {
    use core::mem::size_of;
    assert!(size_of::<ProcessEntry>() == 56);
    assert!(size_of::<ProcessTable>() == 912);
};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn process_table_push_and_find() {
        let mut table = ProcessTable {
            launcher_pid: 7,
            ..ProcessTable::default()
        };
        let mut e = ProcessEntry {
            pid: 42,
            state: crate::ProcessState::Running.code(),
            health: ProcessEntry::NO_HEALTH,
            ..ProcessEntry::default()
        };
        e.set_name("rig-sim");
        assert!(table.push(e));
        assert_eq!(table.find("rig-sim").map(|e| e.pid), Some(42));
        assert!(table.find("io").is_none());

        for _ in 1..MAX_PROCESSES {
            assert!(table.push(e));
        }
        assert!(!table.push(e), "a full table refuses more entries");
        assert_eq!(table.processes().len(), MAX_PROCESSES);
    }
}
