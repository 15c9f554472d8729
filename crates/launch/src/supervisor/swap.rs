//! The launcher's make-before-break controller swap: a `SwapRequest` starts the new
//! program in standby beside the running one, the launcher asks vsj-io to activate it
//! at a cycle boundary once it reports standby, and stops the old one; each stage is
//! published as a `SwapStatus`. Driven by [`Launcher::step`] (`poll_swaps`), never
//! blocking for more than one short activation attempt.

use super::*;
#[allow(clippy::wildcard_imports)]
use vsj_bus::HealthState;
use vsj_bus::ProcessState;
use vsj_bus::SwapStage;

/// A make-before-break controller swap in progress.
#[derive(Debug)]
pub(super) struct Swap {
    request_id: u64,
    pub(super) slot: usize,
    pub(super) child: Child,
    /// What the slot runs from now on (restarts included).
    program: PathBuf,
    args: Vec<String>,
    env: Vec<(String, String)>,
    controller_id: u64,
    old_pid: u32,
    started: Instant,
    pub(super) health: Option<u8>,
    /// Activation attempts so far.
    attempts: u32,
}

/// A replaced controller: SIGTERM sent, SIGKILL after its stop timeout.
#[derive(Debug)]
pub(super) struct Retiring {
    name: String,
    pub(super) child: Child,
    since: Instant,
    timeout: Duration,
    killed: bool,
    status: SwapStatus,
}

/// How long a swapped-in controller may take to report standby and be activated.
const SWAP_TIMEOUT: Duration = Duration::from_secs(10);

impl Launcher {
    fn swap_status(&self, request_id: u64, stage: SwapStage, message: &str) -> SwapStatus {
        let mut st = SwapStatus {
            request_id,
            stage: stage.code(),
            stamp_ns: monotonic_ns(),
            ..SwapStatus::default()
        };
        st.set_message(message);
        st
    }

    fn publish_swap(&self, st: SwapStatus) {
        match st.stage {
            s if s == SwapStage::Failed.code() => warn!("swap {}: failed: {}", st.request_id, st.message_str()),
            _ => info!(
                "swap {}: {}: {}",
                st.request_id,
                SwapStage::name_of(st.stage),
                st.message_str()
            ),
        }
        if let Err(e) = self.swap_pub.publish_and_notify(st) {
            warn!("publishing swap status: {e}");
        }
    }

    /// Take new swap requests, and move the one in progress along. Never blocks for
    /// more than one short activation attempt.
    pub(super) fn poll_swaps(&mut self, now: Instant) {
        let mut requests = Vec::new();
        if let Err(e) = self.swap_sub.drain(|r| requests.push(r)) {
            debug!("reading swap requests: {e}");
        }
        for r in requests {
            if self.phase != Phase::Running {
                self.publish_swap(self.swap_status(
                    r.id,
                    SwapStage::Failed,
                    "the stack is not running (starting or stopping)",
                ));
            } else if self.swap.is_some() {
                self.publish_swap(self.swap_status(r.id, SwapStage::Failed, "another swap is in progress"));
            } else if let Err(why) = self.start_swap(&r, now) {
                self.publish_swap(self.swap_status(r.id, SwapStage::Failed, &why));
            }
        }
        self.advance_swap(now);
        self.reap_retiring(now);
    }

    fn start_swap(&mut self, r: &SwapRequest, now: Instant) -> Result<(), String> {
        let name = r.process_str().to_string();
        let slot = self
            .procs
            .iter()
            .position(|p| p.spec.name == name)
            .ok_or_else(|| format!("no process named {name:?} in this stack"))?;
        let p = &self.procs[slot];
        if p.spec.role != crate::config::Role::Controller {
            return Err(format!(
                "{name} is not a controller (role {:?}); only controllers can be swapped",
                p.spec.role
            ));
        }
        if p.state != ProcessState::Running || p.child.is_none() {
            return Err(format!("{name} is not running ({})", p.state));
        }
        let text = r.text_str().ok_or("the request's text is not UTF-8")?;
        let (program, args) = match r.mode {
            SwapRequest::SAME_PROGRAM => {
                let mut args = p.args.clone();
                if !text.is_empty() {
                    let gains = std::path::absolute(text).map_err(|e| format!("gains file {text}: {e}"))?;
                    if !gains.is_file() {
                        return Err(format!("gains file {} does not exist", gains.display()));
                    }
                    match args.iter().position(|a| a == "--gains") {
                        Some(k) if k + 1 < args.len() => args[k + 1] = gains.display().to_string(),
                        _ => args.extend(["--gains".to_string(), gains.display().to_string()]),
                    }
                }
                (p.program.clone(), args)
            }
            SwapRequest::COMMAND => {
                let mut argv = text.split('\0').map(str::to_string);
                let bin = argv.next().filter(|b| !b.is_empty()).ok_or("an empty command")?;
                let program = std::path::absolute(&bin).map_err(|e| format!("{bin}: {e}"))?;
                if !program.is_file() {
                    return Err(format!("{} is not a program", program.display()));
                }
                (program, argv.collect())
            }
            m => return Err(format!("unknown swap mode {m}")),
        };
        let controller_id = vsj_bus::controller::fresh_controller_id();
        let mut start_env = p.env.clone();
        start_env.retain(|(k, _)| k != CONTROLLER_ID_ENV && k != STANDBY_ENV);
        let env = start_env.clone();
        start_env.push((CONTROLLER_ID_ENV.to_string(), controller_id.to_string()));
        start_env.push((STANDBY_ENV.to_string(), "1".to_string()));
        let old_pid = p.pid();
        let child = spawn_child(
            &self.instance,
            &p.spec,
            &program,
            &args,
            &start_env,
            p.cpus.as_deref(),
            &p.log,
        )
        .map_err(|e| e.to_string())?;
        let mut st = self.swap_status(
            r.id,
            SwapStage::Starting,
            &format!(
                "{name}: started {} (pid {}) in standby as controller {controller_id}",
                program.display(),
                child.id()
            ),
        );
        st.new_pid = child.id();
        st.old_pid = old_pid;
        st.new_controller_id = controller_id;
        self.publish_swap(st);
        self.swap = Some(Swap {
            request_id: r.id,
            slot,
            child,
            program,
            args,
            env,
            controller_id,
            old_pid,
            started: now,
            health: None,
            attempts: 0,
        });
        Ok(())
    }

    fn fail_swap(&mut self, why: &str) {
        if let Some(mut sw) = self.swap.take() {
            let _ = send_signal(sw.child.id(), Signal::Kill);
            let _ = sw.child.wait();
            let mut st = self.swap_status(
                sw.request_id,
                SwapStage::Failed,
                &format!("{why}; the old controller stays active"),
            );
            st.old_pid = sw.old_pid;
            st.new_controller_id = sw.controller_id;
            self.publish_swap(st);
            let _ = self.bus.cleanup_dead_nodes();
        }
    }

    fn advance_swap(&mut self, now: Instant) {
        let Some(sw) = self.swap.as_mut() else { return };
        match sw.child.try_wait() {
            Ok(Some(status)) => {
                let why = format!("the new controller exited while starting ({})", describe_exit(status));
                return self.fail_swap(&why);
            }
            Ok(None) => {}
            Err(e) => return self.fail_swap(&format!("cannot poll the new controller: {e}")),
        }
        if now.saturating_duration_since(sw.started) > SWAP_TIMEOUT {
            let why = format!(
                "the new controller was not ready within {} s (health {:?}; see {})",
                SWAP_TIMEOUT.as_secs(),
                sw.health.map(HealthState::name_of),
                self.procs[sw.slot].log.display()
            );
            return self.fail_swap(&why);
        }
        if !sw
            .health
            .is_some_and(|h| matches!(HealthState::try_from(h), Ok(HealthState::Standby | HealthState::Active)))
        {
            return;
        }
        if self.activate.is_none() {
            match self.bus.activate_client() {
                Ok(c) => self.activate = Some(c),
                Err(e) => return self.fail_swap(&format!("cannot reach vsj-io's activation service: {e}")),
            }
        }
        let (Some(client), Some(sw)) = (self.activate.as_ref(), self.swap.as_mut()) else {
            return;
        };
        sw.attempts += 1;
        let req = ActivateRequest {
            controller_id: sw.controller_id,
            from_seq: 0,
        };
        let response = match client.activate(req, Duration::from_millis(20)) {
            Ok(r) => r,
            Err(e) => {
                debug!("swap: activation attempt {}: {e}", sw.attempts);
                return;
            }
        };
        if !response.is_accepted() {
            debug!(
                "swap: activation attempt {}: not yet (reason {})",
                sw.attempts, response.reason
            );
            return;
        }
        // vsj-io obeys the new controller from `switched_at_seq` on: retire the old one.
        let Some(sw) = self.swap.take() else { return };
        let p = &mut self.procs[sw.slot];
        let name = p.spec.name.clone();
        let old = p.child.replace(sw.child);
        p.program = sw.program;
        p.args = sw.args;
        p.env = sw.env;
        p.state = ProcessState::Running;
        p.health = sw.health;
        p.started = Some(now);
        p.started_ns = monotonic_ns();
        let new_pid = p.pid();
        let timeout = p.spec.stop_timeout();
        self.changed = true;
        let message = format!(
            "{name}: controller {} (pid {new_pid}) active from cycle {}; stopping the old one (pid {})",
            sw.controller_id, response.switched_at_seq, sw.old_pid
        );
        let mut st = self.swap_status(sw.request_id, SwapStage::Switched, &message);
        st.new_pid = new_pid;
        st.old_pid = sw.old_pid;
        st.new_controller_id = sw.controller_id;
        st.switched_at_seq = response.switched_at_seq;
        self.publish_swap(st);
        if let Some(child) = old {
            if let Err(e) = send_signal(child.id(), Signal::Term) {
                warn!(
                    "{name}: cannot send SIGTERM to the old controller (pid {}): {e}",
                    child.id()
                );
            }
            let mut done = st;
            done.stage = SwapStage::Done.code();
            self.retiring.push(Retiring {
                name,
                child,
                since: now,
                timeout,
                killed: false,
                status: done,
            });
        }
    }

    fn reap_retiring(&mut self, now: Instant) {
        let mut finished = Vec::new();
        for (k, r) in self.retiring.iter_mut().enumerate() {
            match r.child.try_wait() {
                Ok(Some(status)) => {
                    info!(
                        "{}: old controller (pid {}) stopped: {}",
                        r.name,
                        r.child.id(),
                        describe_exit(status)
                    );
                    finished.push(k);
                }
                Ok(None) if !r.killed && now.saturating_duration_since(r.since) > r.timeout => {
                    warn!(
                        "{}: old controller (pid {}) ignored SIGTERM: SIGKILL",
                        r.name,
                        r.child.id()
                    );
                    let _ = send_signal(r.child.id(), Signal::Kill);
                    r.killed = true;
                }
                Ok(None) => {}
                Err(_) => finished.push(k),
            }
        }
        for k in finished.into_iter().rev() {
            let r = self.retiring.remove(k);
            let mut st = r.status;
            st.stamp_ns = monotonic_ns();
            let msg = format!(
                "{} (old pid {} stopped)",
                st.message_str().replace("; stopping the old one", ""),
                st.old_pid
            );
            st.set_message(&msg);
            self.publish_swap(st);
            let _ = self.bus.cleanup_dead_nodes();
        }
    }
}
