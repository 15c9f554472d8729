//! Why the launcher could not start or run the stack.

#[allow(clippy::wildcard_imports)]
use super::*;

/// Why the launcher could not start or run the stack.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    /// The run-time or log directory, or the launcher's lock file, could not be made.
    #[error("cannot prepare {path}")]
    Prepare {
        /// The file or directory.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: io::Error,
    },
    /// Another launcher runs the same instance.
    #[error(
        "a launcher (`vsj up`{}) already runs instance {instance}; stop it first, or use another --instance",
        pid.map(|p| format!(", pid {p}")).unwrap_or_default()
    )]
    AlreadyRunning {
        /// The instance.
        instance: Instance,
        /// The other launcher's pid, if known.
        pid: Option<u32>,
    },
    /// The bus could not be opened, or a port made.
    #[error("cannot {what} on the bus of instance {instance}")]
    Bus {
        /// The instance.
        instance: Instance,
        /// What was being done.
        what: &'static str,
        /// The bus error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A placeholder in a process's command line could not be expanded.
    #[error("process {process}: {reason}")]
    Expand {
        /// The process.
        process: String,
        /// Why.
        reason: String,
    },
    /// A process's program was not found.
    #[error("process {process}: program {bin:?} not found (looked at {})", display_paths(.searched))]
    NotFound {
        /// The process.
        process: String,
        /// The `bin` of the launch file.
        bin: String,
        /// Where the launcher looked.
        searched: Vec<PathBuf>,
    },
    /// A process could not be spawned.
    #[error("process {process}: cannot start {}", program.display())]
    Spawn {
        /// The process.
        process: String,
        /// The program.
        program: PathBuf,
        /// The OS error.
        #[source]
        source: io::Error,
    },
    /// A process did not become ready in time on the first start.
    #[error(
        "process {process} was not ready within {timeout_ms} ms ({what}); see its log {}",
        log.display()
    )]
    NotReady {
        /// The process.
        process: String,
        /// The timeout.
        timeout_ms: u64,
        /// What was awaited.
        what: &'static str,
        /// Its log file.
        log: PathBuf,
    },
    /// A process exited before it became ready on the first start.
    #[error("process {process} exited while starting ({status}); see its log {}", log.display())]
    ExitedWhileStarting {
        /// The process.
        process: String,
        /// How it ended.
        status: String,
        /// Its log file.
        log: PathBuf,
    },
    /// A process cannot start because one it starts after has failed.
    #[error("process {process} cannot start: {dependency}, which it starts after, has failed")]
    DependencyFailed {
        /// The process.
        process: String,
        /// The failed dependency.
        dependency: String,
    },
}

impl LaunchError {
    /// The log file of the process this error is about, if there is one.
    #[must_use]
    pub fn log_file(&self) -> Option<&Path> {
        match self {
            LaunchError::NotReady { log, .. } | LaunchError::ExitedWhileStarting { log, .. } => Some(log),
            _ => None,
        }
    }

    pub(super) fn bus(
        instance: &Instance,
        what: &'static str,
        e: impl std::error::Error + Send + Sync + 'static,
    ) -> Self {
        LaunchError::Bus {
            instance: instance.clone(),
            what,
            source: Box::new(e),
        }
    }
}

pub(super) fn display_paths(paths: &[PathBuf]) -> String {
    paths
        .iter()
        .map(|p| p.display().to_string())
        .collect::<Vec<_>>()
        .join(", ")
}
