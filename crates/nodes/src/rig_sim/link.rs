//! The pty link: created for this instance, removed when the simulator ends.

#[allow(clippy::wildcard_imports)]
use super::*;

/// The symlink `link` -> the slave device, removed on drop if it still points there.
pub(super) struct LinkGuard {
    pub(super) link: PathBuf,
    pub(super) target: PathBuf,
}

impl LinkGuard {
    /// Makes `link` point to `target` atomically (temporary symlink, then rename), so a
    /// reader never sees a missing or half-made link, and a stale one is replaced.
    pub(super) fn install(link: &Path, target: &Path) -> Result<LinkGuard, RigSimError> {
        if let Some(dir) = link.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|source| RigSimError::RuntimeDir {
                path: dir.to_path_buf(),
                source,
            })?;
        }
        let link_error = |source| RigSimError::Link {
            link: link.to_path_buf(),
            target: target.to_path_buf(),
            source,
        };
        let mut tmp_name = link.file_name().unwrap_or_default().to_os_string();
        tmp_name.push(format!(".tmp{}", std::process::id()));
        let tmp = link.with_file_name(tmp_name);
        let _ = std::fs::remove_file(&tmp);
        std::os::unix::fs::symlink(target, &tmp).map_err(link_error)?;
        if let Err(e) = std::fs::rename(&tmp, link) {
            let _ = std::fs::remove_file(&tmp);
            return Err(link_error(e));
        }
        Ok(LinkGuard {
            link: link.to_path_buf(),
            target: target.to_path_buf(),
        })
    }
}

impl Drop for LinkGuard {
    fn drop(&mut self) {
        match std::fs::read_link(&self.link) {
            Ok(t) if t == self.target => {
                if let Err(e) = std::fs::remove_file(&self.link) {
                    warn!("cannot remove {}: {e}", self.link.display());
                }
            }
            Ok(t) => info!(
                "{} now points to {} (another simulator?): left in place",
                self.link.display(),
                t.display()
            ),
            Err(_) => {}
        }
    }
}
