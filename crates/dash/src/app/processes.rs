//! The processes panel: the launcher's process table joined with the health reports
//! (or the health reports alone), and the events of a table that changed.

use vsj_bus::{Health, HealthState, ProcessEntry, ProcessRole, ProcessState};

use super::{App, Severity, Snapshot};

/// A process table older than this is from a launcher that went away.
pub const TABLE_STALE_NS: u64 = 2_000_000_000;

/// A process as shown: from the launcher's table, or from health reports alone.
#[derive(Debug, Clone, PartialEq)]
pub struct ProcessRow {
    /// Name (launch-file name, or the health report's name).
    pub name: String,
    /// Pid, 0 while none runs.
    pub pid: u32,
    /// Launcher state name, or the health state without a launcher.
    pub state: &'static str,
    /// The launcher state is [`ProcessState::Failed`] or the health is FAULT.
    pub bad: bool,
    /// Restarts (launcher only).
    pub restarts: Option<u32>,
    /// Role name (launcher only).
    pub role: Option<&'static str>,
    /// Health state name from the process's own report.
    pub health: Option<&'static str>,
    /// Controller id if it is a controller.
    pub controller_id: u64,
    /// It is the controller vsj-io obeys.
    pub active: bool,
    /// It is a controller in standby.
    pub standby: bool,
}

impl App {
    pub(super) fn fold_processes(&mut self, snap: &Snapshot) {
        let Some(new) = snap.processes else { return };
        if let Some((old, _)) = &self.processes {
            let old = *old;
            if old.launcher_pid != new.launcher_pid {
                self.log(
                    Severity::Warn,
                    format!("launcher restarted (vsj up, pid {})", new.launcher_pid),
                );
            }
            for e in new.processes() {
                let name = e.name_str();
                match old.find(name) {
                    None => self.log(Severity::Info, format!("process {name} added")),
                    Some(o) => self.process_changed(o, e),
                }
            }
        }
        if let Some(io) = new
            .processes()
            .iter()
            .find(|e| e.role() == Ok(vsj_bus::ProcessRole::Io) && e.pid != 0)
            && self.rig_file.as_ref().is_none_or(|(pid, _)| *pid != io.pid)
        {
            self.rig_file = crate::status::rig_file_of(io.pid).map(|f| (io.pid, f));
        }
        self.processes = Some((new, snap.now_ns));
        self.dirty = true;
    }

    fn process_changed(&mut self, old: &ProcessEntry, new: &ProcessEntry) {
        let name = new.name_str();
        if new.restarts > old.restarts {
            self.log(
                Severity::Warn,
                format!("{name} restarted (pid {}, {} restart(s))", new.pid, new.restarts),
            );
        }
        if old.state == new.state {
            return;
        }
        let exit = describe_exit(new);
        match new.state() {
            Ok(ProcessState::Failed) => self.log(Severity::Error, format!("{name} FAILED, given up{exit}")),
            Ok(ProcessState::Restarting) => self.log(Severity::Error, format!("{name} died{exit}")),
            Ok(ProcessState::Stopped) if old.state() != Ok(ProcessState::Stopping) => {
                self.log(Severity::Warn, format!("{name} stopped{exit}"));
            }
            Ok(ProcessState::Stopping) => self.log(Severity::Info, format!("{name} stopping")),
            _ => {}
        }
    }

    /// The processes to show: the launcher's table joined with the health reports, or
    /// the health reports alone when no launcher publishes.
    #[must_use]
    pub fn process_rows(&self) -> Vec<ProcessRow> {
        let active = self.active_controller().unwrap_or(0);
        let health_of = |pid: u32| {
            self.health
                .iter()
                .find(|(h, _)| pid != 0 && h.pid == pid)
                .map(|(h, _)| *h)
        };
        let controller = |h: Option<Health>| -> (u64, bool, bool) {
            match h {
                Some(h) if h.controller_id != 0 => (
                    h.controller_id,
                    h.controller_id == active || h.state == HealthState::Active.code(),
                    h.controller_id != active && h.state == HealthState::Standby.code(),
                ),
                _ => (0, false, false),
            }
        };
        if let Some((table, _)) = &self.processes {
            return table
                .processes()
                .iter()
                .map(|e| {
                    let h = health_of(e.pid);
                    let health_state = h
                        .map(|h| h.state)
                        .or((e.health != ProcessEntry::NO_HEALTH).then_some(e.health));
                    let (controller_id, is_active, standby) = controller(h);
                    ProcessRow {
                        name: e.name_str().to_owned(),
                        pid: e.pid,
                        state: ProcessState::name_of(e.state),
                        bad: e.state == ProcessState::Failed.code() || health_state == Some(HealthState::Fault.code()),
                        restarts: Some(e.restarts),
                        role: Some(ProcessRole::name_of(e.role)),
                        health: health_state.map(HealthState::name_of),
                        controller_id,
                        active: is_active,
                        standby,
                    }
                })
                .collect();
        }
        let mut rows: Vec<ProcessRow> = self
            .health
            .iter()
            .map(|(h, _)| {
                let (controller_id, is_active, standby) = controller(Some(*h));
                ProcessRow {
                    name: h.name_str().to_owned(),
                    pid: h.pid,
                    state: HealthState::name_of(h.state),
                    bad: h.state == HealthState::Fault.code(),
                    restarts: None,
                    role: None,
                    health: Some(HealthState::name_of(h.state)),
                    controller_id,
                    active: is_active,
                    standby,
                }
            })
            .collect();
        rows.sort_by(|a, b| a.name.cmp(&b.name).then(a.pid.cmp(&b.pid)));
        rows
    }

    /// Whether the process table is from a launcher that stopped publishing.
    #[must_use]
    pub fn table_stale(&self) -> bool {
        self.processes
            .as_ref()
            .is_some_and(|(_, at)| self.now_ns.saturating_sub(*at) > TABLE_STALE_NS)
    }
}

/// `" (exit status 1)"`, `" (killed by SIGKILL)"`, or `""`.
fn describe_exit(e: &ProcessEntry) -> String {
    e.last_exit_description().map(|d| format!(" ({d})")).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::app::AppConfig;
    use crate::app::fixtures::{MS, snap};
    use vsj_bus::ProcessTable;

    #[test]
    fn process_restart_and_failure_events() {
        let mut app = App::new(AppConfig::default());
        let mut table = ProcessTable {
            launcher_pid: 1,
            ..ProcessTable::default()
        };
        let mut e = ProcessEntry {
            pid: 100,
            state: ProcessState::Running.code(),
            ..ProcessEntry::default()
        };
        e.set_name("io");
        table.push(e);
        let mut s = snap(MS);
        s.processes = Some(table);
        app.update(s);
        assert!(app.events.is_empty());
        table.entries[0].state = ProcessState::Restarting.code();
        table.entries[0].last_exit_kind = vsj_bus::ExitKind::Signal.code();
        table.entries[0].last_exit = 9;
        let mut s = snap(2 * MS);
        s.processes = Some(table);
        app.update(s);
        table.entries[0].state = ProcessState::Running.code();
        table.entries[0].restarts = 1;
        table.entries[0].pid = 101;
        let mut s = snap(3 * MS);
        s.processes = Some(table);
        app.update(s);
        let texts: Vec<&str> = app.events.iter().map(|e| e.text.as_str()).collect();
        assert_eq!(
            texts,
            ["io restarted (pid 101, 1 restart(s))", "io died (killed by SIGKILL)"]
        );
    }
}
