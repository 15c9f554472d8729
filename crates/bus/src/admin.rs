//! Looking at an instance from outside: its nodes, dead-node cleanup, and removing
//! its files (for the launcher, `vsj` tools and test teardown).

use iceoryx2::node::{NodeState, NodeView};
use iceoryx2::prelude::*;

use crate::bus::{Svc, config_for};
use crate::error::{AdminError, src};
use crate::topic::Instance;

/// Whether a node's process is alive.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NodeLiveness {
    /// The process holds its node's lock.
    Alive,
    /// The process is gone without cleaning up (killed or crashed). Its resources stay
    /// until [`cleanup_dead_nodes`] or a new node/service of the instance removes them.
    Dead,
    /// This process may not inspect the node (another user).
    Inaccessible,
    /// The node's files are inconsistent (half created or half removed).
    Undefined,
}

/// One node of an instance, as seen by [`list_nodes`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeInfo {
    /// iceoryx2's unique node id.
    pub id: u128,
    /// The node name given to [`Bus::open`](crate::Bus::open) (empty if unreadable).
    pub name: String,
    /// The owning process (None if unreadable).
    pub pid: Option<u32>,
    /// Whether it is alive.
    pub state: NodeLiveness,
}

fn info_of(view: &impl NodeView, state: NodeLiveness) -> NodeInfo {
    let (name, pid) = match view.details() {
        Some(d) => (d.name().as_str().to_owned(), u32::try_from(d.process_id().value()).ok()),
        None => (String::new(), None),
    };
    NodeInfo {
        id: view.id().value(),
        name,
        pid,
        state,
    }
}

/// All nodes of `instance`, alive or not.
///
/// # Errors
/// [`AdminError::List`] if the node directory cannot be read.
pub fn list_nodes(instance: &Instance) -> Result<Vec<NodeInfo>, AdminError> {
    let config = config_for(instance)?;
    let mut nodes = Vec::new();
    Node::<Svc>::list(&config, |state| {
        nodes.push(match &state {
            NodeState::Alive(view) => info_of(view, NodeLiveness::Alive),
            NodeState::Dead(view) => info_of(view, NodeLiveness::Dead),
            NodeState::Inaccessible(id) => NodeInfo {
                id: id.value(),
                name: String::new(),
                pid: None,
                state: NodeLiveness::Inaccessible,
            },
            NodeState::Undefined(id) => NodeInfo {
                id: id.value(),
                name: String::new(),
                pid: None,
                state: NodeLiveness::Undefined,
            },
        });
        CallbackProgression::Continue
    })
    .map_err(|e| AdminError::List {
        instance: instance.clone(),
        source: src(e),
    })?;
    Ok(nodes)
}

/// Removes the resources (ports, shared memory, node files) of every dead node of
/// `instance`; returns how many nodes were removed. Dead publishers keep their port
/// slot until this (or iceoryx2's automatic cleanup) runs.
///
/// # Errors
/// [`AdminError::List`] if the nodes cannot be listed.
pub fn cleanup_dead_nodes(instance: &Instance) -> Result<usize, AdminError> {
    let config = config_for(instance)?;
    let mut removed = 0;
    Node::<Svc>::list(&config, |state| {
        if let NodeState::Dead(view) = state {
            // Failure (another process is cleaning it up right now, permissions) just
            // means it is not counted.
            if view.try_remove_stale_resources().is_ok() {
                removed += 1;
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| AdminError::List {
        instance: instance.clone(),
        source: src(e),
    })?;
    Ok(removed)
}

/// Removes what an instance leaves behind: dead nodes' resources, the shared-memory
/// objects in `/dev/shm` that start with the instance's prefix (iceoryx2 keeps a
/// 16-byte `global_mgmt` object even after a clean exit) and the instance's root
/// directory. Returns how many `/dev/shm` objects were removed.
///
/// For test teardown and `vsj clean`.
///
/// # Errors
/// [`AdminError::InUse`] if a node of the instance is still alive (nothing is removed
/// then); [`AdminError::Io`] if a file cannot be removed.
pub fn remove_instance_files(instance: &Instance) -> Result<usize, AdminError> {
    let alive = list_nodes(instance)?
        .iter()
        .filter(|n| n.state == NodeLiveness::Alive)
        .count();
    if alive > 0 {
        return Err(AdminError::InUse {
            instance: instance.clone(),
            alive,
        });
    }
    cleanup_dead_nodes(instance)?;

    let io_error = |path: String| {
        let instance = instance.clone();
        move |source| AdminError::Io { instance, path, source }
    };

    let prefix = instance.prefix();
    let mut removed = 0;
    // Instance names cannot contain '_', so `vsj_<name>_` is a prefix of this
    // instance's objects only.
    match std::fs::read_dir("/dev/shm") {
        Ok(entries) => {
            for entry in entries.flatten() {
                let file_name = entry.file_name();
                let Some(name) = file_name.to_str() else {
                    continue;
                };
                if !name.starts_with(&prefix) {
                    continue;
                }
                let path = entry.path();
                match std::fs::remove_file(&path) {
                    Ok(()) => removed += 1,
                    Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                    Err(e) => return Err(io_error(path.display().to_string())(e)),
                }
            }
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(io_error("/dev/shm".to_owned())(e)),
    }

    let root = instance.root_path();
    match std::fs::remove_dir_all(&root) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(io_error(root)(e)),
    }
    Ok(removed)
}
