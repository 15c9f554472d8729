//! Starting one process: its program found, its log opened, its own process group and
//! environment; the instance's launcher lock.

#[allow(clippy::wildcard_imports)]
use super::*;

/// Starts one process of `spec` with its output appended to `log`, in its own process
/// group, with `VSJ_INSTANCE` set, pinned to `cpus` if given.
pub(super) fn spawn_child(
    instance: &Instance,
    spec: &ProcessSpec,
    program: &Path,
    args: &[String],
    env: &[(String, String)],
    cpus: Option<&[usize]>,
    log_path: &Path,
) -> Result<Child, LaunchError> {
    let spawn_error = |source| LaunchError::Spawn {
        process: spec.name.clone(),
        program: program.to_path_buf(),
        source,
    };
    let mut log = OpenOptions::new()
        .create(true)
        .append(true)
        .open(log_path)
        .map_err(|source| LaunchError::Prepare {
            path: log_path.to_path_buf(),
            source,
        })?;
    let command_line = std::iter::once(program.display().to_string())
        .chain(args.iter().cloned())
        .collect::<Vec<_>>()
        .join(" ");
    // Best effort: a log header that cannot be written must not stop the process.
    let _ = writeln!(
        log,
        "--- {} vsj up (instance {instance}): starting {}: {command_line}",
        utc_timestamp(),
        spec.name
    );
    let stdout = log.try_clone().map_err(spawn_error)?;
    let mut command = Command::new(program);
    command
        .args(args)
        .envs(env.iter().map(|(k, v)| (k, v)))
        .env(INSTANCE_ENV, instance.as_str())
        .stdin(Stdio::null())
        .stdout(stdout)
        .stderr(log)
        // Its own process group: a Ctrl-C in the terminal reaches only the
        // launcher, which then stops the stack in order.
        .process_group(0);
    // A controller takes its real-time priority itself once its loop starts
    // (`VSJ_REALTIME_PRIORITY`, vsj-bus's ControllerNode): it shares vsj-io's core, and
    // its start-up and shut-down at that priority would keep vsj-io from the rig.
    let controller_rt = spec.role == Role::Controller && spec.realtime_priority > 0;
    if controller_rt {
        command.env(
            vsj_bus::controller::REALTIME_PRIORITY_ENV,
            spec.realtime_priority.to_string(),
        );
    }
    // A controller pinned to the loop's core starts beside it and moves there itself
    // once vsj-io obeys it (`VSJ_LOOP_CPUS`): its start-up, its standby cycles and its
    // shut-down stay off vsj-io's core.
    let start_cpus = match cpus {
        Some(loop_cpus) if spec.role == Role::Controller => {
            command.env(
                vsj_bus::controller::LOOP_CPUS_ENV,
                loop_cpus.iter().map(ToString::to_string).collect::<Vec<_>>().join(","),
            );
            let beside: Vec<usize> = vsj_rt::allowed_cpus()
                .unwrap_or_default()
                .into_iter()
                .filter(|c| !loop_cpus.contains(c))
                .collect();
            Some(if beside.is_empty() { loop_cpus.to_vec() } else { beside })
        }
        other => other.map(<[usize]>::to_vec),
    };
    prepare_child(
        &mut command,
        spec.nice,
        if controller_rt { 0 } else { spec.realtime_priority },
        start_cpus.as_deref().map(vsj_rt::CpuSet::from_cpus),
    );
    let child = command.spawn().map_err(spawn_error)?;
    info!(
        "started {} (pid {}): {command_line}; log {}",
        spec.name,
        child.id(),
        log_path.display()
    );
    if let Some(cpus) = start_cpus.as_deref()
        && vsj_rt::affinity_of(child.id()).is_ok_and(|got| got != cpus)
    {
        warn!(
            "{}: could not pin it to CPUs {cpus:?}; it runs where the kernel puts it",
            spec.name
        );
    }
    if spec.realtime_priority > 0 && !controller_rt && realtime_priority_of(child.id()) != Some(spec.realtime_priority)
    {
        warn!(
            "{}: real-time priority {} (SCHED_FIFO) refused: it needs root, CAP_SYS_NICE or an rtprio \
             limit (limits.conf); it runs at nice {} and may miss deadlines under load",
            spec.name, spec.realtime_priority, spec.nice
        );
    }
    Ok(child)
}

/// Opens and locks `<runtime dir>/up.lock`; the lock is held as long as the file is
/// open and released by the kernel when the launcher dies, however it dies.
pub(super) fn take_lock(instance: &Instance, path: &Path) -> Result<File, LaunchError> {
    let prepare = |source| LaunchError::Prepare {
        path: path.to_path_buf(),
        source,
    };
    let mut file = OpenOptions::new()
        .create(true)
        .truncate(false)
        .read(true)
        .write(true)
        .open(path)
        .map_err(prepare)?;
    match file.try_lock() {
        Ok(()) => {}
        Err(std::fs::TryLockError::WouldBlock) => {
            let pid = std::fs::read_to_string(path).ok().and_then(|s| s.trim().parse().ok());
            return Err(LaunchError::AlreadyRunning {
                instance: instance.clone(),
                pid,
            });
        }
        Err(std::fs::TryLockError::Error(e)) => return Err(prepare(e)),
    }
    file.set_len(0).map_err(prepare)?;
    writeln!(file, "{}", std::process::id()).map_err(prepare)?;
    Ok(file)
}

/// A bare name in `bin_dir`, then on `$PATH`; a name with a `/` as a path. On failure,
/// the places looked at.
pub(super) fn resolve_program(bin: &str, bin_dir: &Path) -> Result<PathBuf, Vec<PathBuf>> {
    let is_program = |p: &Path| p.is_file();
    if bin.contains('/') {
        let p = PathBuf::from(bin);
        return if is_program(&p) { Ok(p) } else { Err(vec![p]) };
    }
    let mut searched = vec![bin_dir.join(bin)];
    if let Some(path) = std::env::var_os("PATH") {
        searched.extend(std::env::split_paths(&path).map(|d| d.join(bin)));
    }
    match searched.iter().find(|p| is_program(p)) {
        Some(p) => Ok(p.clone()),
        None => {
            // Name the directory of vsj and only the fact that PATH was searched.
            searched.truncate(1);
            searched.push(PathBuf::from("$PATH"));
            Err(searched)
        }
    }
}

/// Now as `YYYY-MM-DDTHH:MM:SSZ` (UTC), for log headers.
fn utc_timestamp() -> String {
    vsj_rt::clock::UtcTime::now().rfc3339()
}
