//! What every vsj binary's `main` shares: config path resolution, logging, the
//! instance, and the one-line error exit. The top of the stack, so errors are
//! `anyhow`'s.

#![warn(missing_docs)]

use std::path::{Path, PathBuf};

/// The source tree vsj was built from (this crate sits at `crates/main` in it).
fn source_root() -> PathBuf {
    let here = Path::new(env!("CARGO_MANIFEST_DIR"));
    here.parent().and_then(Path::parent).unwrap_or(here).to_path_buf()
}

/// A config path as given, or, when it is relative and does not exist here, the same
/// path in the source tree vsj was built from (so the binaries work from any directory
/// of a checkout).
#[must_use]
pub fn resolve_config(p: &Path) -> PathBuf {
    if p.is_relative() && !p.exists() {
        let in_tree = source_root().join(p);
        if in_tree.exists() {
            return in_tree;
        }
    }
    p.to_path_buf()
}

/// Log to stderr with the filter in `VSJ_LOG` (default `info`).
pub fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_env("VSJ_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
}

/// The instance from `--instance`, else `VSJ_INSTANCE`, else `default`.
///
/// # Errors
/// If the name is not a valid instance name.
pub fn instance(arg: Option<&str>) -> anyhow::Result<vsj_bus::Instance> {
    Ok(vsj_bus::Instance::from_env_or(arg)?)
}

/// A binary's whole `main`: logging, the arguments `A`, then `run`; an error is printed
/// as one line and the process exits with status 1.
pub fn main_with<A: clap::Parser>(run: impl FnOnce(A) -> anyhow::Result<()>) {
    init_tracing();
    if let Err(e) = run(A::parse()) {
        exit_with(&e);
    }
}

/// The options of a stack process that needs no more than its instance and rig file.
#[derive(Debug, Clone, clap::Args)]
pub struct StackArgs {
    /// Instance name.
    #[arg(long, env = "VSJ_INSTANCE")]
    pub instance: Option<String>,
    /// Rig parameter file.
    #[arg(long, default_value = "config/rig.toml")]
    pub rig: PathBuf,
}

impl StackArgs {
    /// The instance (see [`instance`]).
    ///
    /// # Errors
    /// If the name is not a valid instance name.
    pub fn instance(&self) -> anyhow::Result<vsj_bus::Instance> {
        instance(self.instance.as_deref())
    }

    /// The rig file, loaded (see [`load_rig`]).
    ///
    /// # Errors
    /// If it cannot be read or is not a valid rig file.
    pub fn load_rig(&self) -> anyhow::Result<vsj_model::RigParams> {
        load_rig(&self.rig)
    }
}

/// The rig file `path` (resolved by [`resolve_config`]), loaded.
///
/// # Errors
/// If it cannot be read or is not a valid rig file.
pub fn load_rig(path: &Path) -> anyhow::Result<vsj_model::RigParams> {
    Ok(vsj_model::RigParams::load(&resolve_config(path))?)
}

/// Print an error chain as one line (`error: ...`) and exit with status 1.
pub fn exit_with(e: &anyhow::Error) -> ! {
    eprintln!("error: {}", format!("{e:#}").replace('\n', " "));
    std::process::exit(1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn configs_resolve_in_the_source_tree() {
        let p = resolve_config(Path::new("config/rig.toml"));
        assert!(p.exists(), "{}", p.display());
        let absent = Path::new("config/no-such-file.toml");
        assert_eq!(resolve_config(absent), absent);
    }
}
