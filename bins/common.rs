//! What every vsj binary's `main` shares: config path resolution, logging, the instance.
//! Included with `#[path = "../common.rs"] mod common;`.

#![allow(dead_code)]

use std::path::{Path, PathBuf};

/// A config path as given, or, when it is relative and does not exist here, the same
/// path in the source tree this binary was built from (so the binaries work from any
/// directory of a checkout).
pub fn resolve_config(p: &Path) -> PathBuf {
    if p.is_relative() && !p.exists() {
        let in_tree = Path::new(env!("CARGO_MANIFEST_DIR")).join(p);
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
pub fn instance(arg: Option<&str>) -> anyhow::Result<vsj_bus::Instance> {
    Ok(vsj_bus::Instance::from_env_or(arg)?)
}

/// Print an error chain as one line and exit non-zero.
pub fn exit_with(e: &anyhow::Error) -> ! {
    eprintln!("error: {}", format!("{e:#}").replace('\n', " "));
    std::process::exit(1)
}
