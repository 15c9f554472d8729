//! The launch file (`config/launch.toml`): which processes make up the stack, in which
//! order they start, how the launcher knows they are ready, and how they are restarted.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;
use vsj_bus::ProcessRole;

use serde::Deserialize;
use vsj_bus::WaitMode;
use vsj_bus::{MAX_PROCESSES, PROCESS_NAME_LEN};
use vsj_model::config::{Checker, ConfigError, load_toml, parse_toml};

/// A whole launch file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaunchConfig {
    /// The processes, one `[[process]]` table each, in file order.
    #[serde(rename = "process", default)]
    pub processes: Vec<ProcessSpec>,
}

/// One `[[process]]` of the launch file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProcessSpec {
    /// Unique name (`[A-Za-z0-9_-]`, at most 32 bytes): used in logs, for the log file
    /// `<runtime dir>/logs/<name>.log`, in `after` lists and in `vsj status`.
    pub name: String,
    /// The program: a bare name is looked up in the directory of the running `vsj`
    /// executable, then on `$PATH`; anything with a `/` is a path (relative to the
    /// current directory).
    pub bin: String,
    /// Command-line arguments; placeholders ([`PLACEHOLDERS`]) are expanded.
    #[serde(default)]
    pub args: Vec<String>,
    /// Extra environment variables for this process (placeholders are expanded in the
    /// values). `VSJ_INSTANCE` is always set by the launcher.
    #[serde(default)]
    pub env: BTreeMap<String, String>,
    /// Names of the processes that must be ready before this one starts. The stack is
    /// stopped in the reverse order.
    #[serde(default)]
    pub after: Vec<String>,
    /// What the process is for (shown by `vsj status` and the dashboard).
    #[serde(default)]
    pub role: Role,
    /// How the launcher knows the process is up.
    #[serde(default)]
    pub ready: Ready,
    /// How long the process may take to become ready, ms.
    #[serde(default = "default_ready_timeout_ms")]
    pub ready_timeout_ms: u64,
    /// When an exited process is started again.
    #[serde(default)]
    pub restart: RestartPolicy,
    /// `[initial, max]` delay before a restart, ms: doubles with every restart within
    /// `restart_window_s`, up to `max`.
    #[serde(default = "default_backoff_ms")]
    pub backoff_ms: [u64; 2],
    /// Restarts allowed within `restart_window_s`; one more and the process is given
    /// up on (`failed`) while the rest of the stack runs on.
    #[serde(default = "default_max_restarts")]
    pub max_restarts: u32,
    /// The sliding window for `max_restarts` and the back-off, s.
    #[serde(default = "default_restart_window_s")]
    pub restart_window_s: f64,
    /// How long the process gets to exit after SIGTERM before it is killed
    /// (SIGKILL), ms.
    #[serde(default = "default_stop_timeout_ms")]
    pub stop_timeout_ms: u64,
    /// Scheduling niceness, -20 (favoured) ..= 19 (yields). On a 2-core machine, giving
    /// the processes off the critical path (estimator, inverter) a positive value keeps
    /// them from delaying the controller when they all wake on the same sample. A
    /// negative value needs privileges; without them it is silently not applied.
    #[serde(default)]
    pub nice: i32,
    /// Real-time priority, 1 (lowest) ..= 99 under `SCHED_FIFO`; 0 (default): the
    /// normal time-sharing scheduler at [`ProcessSpec::nice`]. A real-time process
    /// preempts every normal one the moment it wakes, so a process starting up, a CLI
    /// or a compiler cannot delay a control cycle. It needs root, `CAP_SYS_NICE` or an
    /// `rtprio` limit; refused, the process runs at its niceness and the launcher warns.
    /// Give it only to processes that block between cycles (the loop's): one that spins
    /// takes a whole core.
    #[serde(default)]
    pub realtime_priority: u8,
    /// The CPUs the process may run on: `"loop"` (the loop's core: the highest-numbered
    /// CPU the launcher may use), `"rest"` (every other CPU the launcher may use; the
    /// loop's core too if it is the only one), or a list of CPU numbers. Unset: wherever
    /// the kernel puts it. See [`Cpus`].
    #[serde(default)]
    pub cpus: Option<Cpus>,
    /// How the process waits for its cycle (`VSJ_WAIT`): `"event"`, `"spin"` or
    /// `"hybrid"`, for processes built on vsj-bus's cycle waits (vsj-io, the simulator,
    /// controllers); others ignore it. Unset: the process's default (`hybrid`). An `env`
    /// entry for `VSJ_WAIT` wins over it.
    #[serde(default)]
    pub wait: Option<WaitMode>,
    /// The longest single spin of the process's waits, us (`VSJ_SPIN_LIMIT_US`,
    /// 1..=100000). Unset: 2000.
    #[serde(default)]
    pub spin_limit_us: Option<u64>,
}

/// Where a process may run: a named group of the CPUs the launcher may use, or a list.
///
/// The loop of a 2-core machine runs best with vsj-io and its controllers sharing one
/// core (`"loop"`) at one real-time priority, where they hand each cycle to each other
/// without a wake-up, and everything else, the simulator and the kernel's serial workers
/// included, on the other (`"rest"`).
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(untagged)]
pub enum Cpus {
    /// A named group.
    Group(CpuGroup),
    /// These CPU numbers (those the launcher may not use are left out; none left: the
    /// process is not pinned, and the launcher warns).
    List(Vec<usize>),
}

/// A named group of CPUs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CpuGroup {
    /// The loop's core: the highest-numbered CPU the launcher may use.
    Loop,
    /// Every other CPU the launcher may use (the loop's core if it is the only one).
    Rest,
}

impl Cpus {
    /// The CPUs this names on a machine where the launcher may use `allowed`
    /// (ascending); empty if none of them is allowed.
    #[must_use]
    pub fn resolve(&self, allowed: &[usize]) -> Vec<usize> {
        let Some(&last) = allowed.iter().max() else {
            return Vec::new();
        };
        match self {
            Cpus::Group(CpuGroup::Loop) => vec![last],
            Cpus::Group(CpuGroup::Rest) if allowed.len() == 1 => vec![last],
            Cpus::Group(CpuGroup::Rest) => allowed.iter().copied().filter(|&c| c != last).collect(),
            Cpus::List(list) => {
                let mut v: Vec<usize> = list.iter().copied().filter(|c| allowed.contains(c)).collect();
                v.sort_unstable();
                v.dedup();
                v
            }
        }
    }

    /// Whether two placements can share a CPU (on any machine, for groups).
    #[must_use]
    pub fn may_share(a: Option<&Cpus>, b: Option<&Cpus>) -> bool {
        match (a, b) {
            (Some(Cpus::Group(x)), Some(Cpus::Group(y))) => x == y,
            (Some(Cpus::List(x)), Some(Cpus::List(y))) => x.iter().any(|c| y.contains(c)),
            // A group and a list, or an unpinned process: it depends on the machine.
            _ => true,
        }
    }
}

/// Default of [`ProcessSpec::ready_timeout_ms`].
pub const DEFAULT_READY_TIMEOUT_MS: u64 = 10_000;
/// Default of [`ProcessSpec::backoff_ms`].
pub const DEFAULT_BACKOFF_MS: [u64; 2] = [200, 5_000];
/// Default of [`ProcessSpec::max_restarts`].
pub const DEFAULT_MAX_RESTARTS: u32 = 5;
/// Default of [`ProcessSpec::restart_window_s`].
pub const DEFAULT_RESTART_WINDOW_S: f64 = 60.0;
/// Default of [`ProcessSpec::stop_timeout_ms`].
pub const DEFAULT_STOP_TIMEOUT_MS: u64 = 3_000;

fn default_ready_timeout_ms() -> u64 {
    DEFAULT_READY_TIMEOUT_MS
}
fn default_backoff_ms() -> [u64; 2] {
    DEFAULT_BACKOFF_MS
}
fn default_max_restarts() -> u32 {
    DEFAULT_MAX_RESTARTS
}
fn default_restart_window_s() -> f64 {
    DEFAULT_RESTART_WINDOW_S
}
fn default_stop_timeout_ms() -> u64 {
    DEFAULT_STOP_TIMEOUT_MS
}

/// How the launcher knows that a started process is ready.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Ready {
    /// A [`Health`](vsj_bus::Health) sample from the child's pid with state running,
    /// standby or active. For every process written against `vsj-bus`.
    #[default]
    Health,
    /// As soon as it has been spawned (for programs that publish no health).
    Started,
}

/// When an exited process is started again (never during shutdown).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    /// Whenever it exits, even with status 0.
    Always,
    /// When it exits with a non-zero status or is killed by a signal.
    #[default]
    OnFailure,
    /// Never: an exit is final (`stopped` for status 0, else `failed`).
    Never,
}

impl RestartPolicy {
    /// Whether a process that exited (`success`: with status 0) is restarted.
    #[must_use]
    pub fn restarts(self, success: bool) -> bool {
        match self {
            RestartPolicy::Always => true,
            RestartPolicy::OnFailure => !success,
            RestartPolicy::Never => false,
        }
    }
}

/// What a process is for; [`ProcessEntry::role`] on the bus.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Role {
    /// Anything else.
    #[default]
    Other,
    /// The rig simulator.
    Sim,
    /// The serial I/O bridge.
    Io,
    /// A controller.
    Controller,
    /// An estimator.
    Estimator,
    /// A tool or auxiliary process.
    Tool,
}

impl Role {
    /// The [`ProcessEntry::role`] byte.
    #[must_use]
    pub fn code(self) -> u8 {
        match self {
            Role::Other => ProcessRole::Other.code(),
            Role::Sim => ProcessRole::Sim.code(),
            Role::Io => ProcessRole::Io.code(),
            Role::Controller => ProcessRole::Controller.code(),
            Role::Estimator => ProcessRole::Estimator.code(),
            Role::Tool => ProcessRole::Tool.code(),
        }
    }
}

/// Placeholders expanded in `bin`, `args` and `env` values:
/// - `{instance}`: the instance name;
/// - `{runtime_dir}`: the instance's run-time directory (`/tmp/vsj-run/<instance>`);
/// - `{rig}`: the rig file given to `vsj` (`--rig`, `$VSJ_RIG`, default
///   `config/rig.toml`), as an absolute path;
/// - `{launch_dir}`: the directory of the launch file, absolute.
///
/// `{{` and `}}` stand for literal braces.
pub const PLACEHOLDERS: [&str; 4] = ["instance", "runtime_dir", "rig", "launch_dir"];

/// Expands the [`PLACEHOLDERS`] in `text` with the values in `vars`.
///
/// # Errors
/// A message if a `{name}` is not in `vars` or a brace is unmatched.
pub fn expand(text: &str, vars: &BTreeMap<String, String>) -> Result<String, String> {
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    while let Some(i) = rest.find(['{', '}']) {
        out.push_str(&rest[..i]);
        let tail = &rest[i..];
        if let Some(after) = tail.strip_prefix("{{") {
            out.push('{');
            rest = after;
        } else if let Some(after) = tail.strip_prefix("}}") {
            out.push('}');
            rest = after;
        } else if let Some(after) = tail.strip_prefix('{') {
            let Some(end) = after.find('}') else {
                return Err(format!("unmatched `{{` in {text:?}"));
            };
            let name = &after[..end];
            match vars.get(name) {
                Some(value) => out.push_str(value),
                None => {
                    return Err(format!(
                        "unknown placeholder `{{{name}}}` in {text:?}; known: {}",
                        PLACEHOLDERS.map(|p| format!("{{{p}}}")).join(", ")
                    ));
                }
            }
            rest = &after[end + 1..];
        } else {
            return Err(format!("unmatched `}}` in {text:?} (write `}}}}` for a brace)"));
        }
    }
    out.push_str(rest);
    Ok(out)
}

impl ProcessSpec {
    /// A spec with every optional key at its default.
    #[must_use]
    pub fn new(name: &str, bin: &str) -> Self {
        Self {
            name: name.to_owned(),
            bin: bin.to_owned(),
            args: Vec::new(),
            env: BTreeMap::new(),
            after: Vec::new(),
            role: Role::default(),
            ready: Ready::default(),
            ready_timeout_ms: DEFAULT_READY_TIMEOUT_MS,
            restart: RestartPolicy::default(),
            backoff_ms: DEFAULT_BACKOFF_MS,
            max_restarts: DEFAULT_MAX_RESTARTS,
            restart_window_s: DEFAULT_RESTART_WINDOW_S,
            stop_timeout_ms: DEFAULT_STOP_TIMEOUT_MS,
            nice: 0,
            realtime_priority: 0,
            cpus: None,
            wait: None,
            spin_limit_us: None,
        }
    }

    /// [`ProcessSpec::ready_timeout_ms`] as a duration.
    #[must_use]
    pub fn ready_timeout(&self) -> Duration {
        Duration::from_millis(self.ready_timeout_ms)
    }

    /// [`ProcessSpec::stop_timeout_ms`] as a duration.
    #[must_use]
    pub fn stop_timeout(&self) -> Duration {
        Duration::from_millis(self.stop_timeout_ms)
    }

    /// [`ProcessSpec::restart_window_s`] as a duration (zero if invalid; validation
    /// rejects that).
    #[must_use]
    pub fn restart_window(&self) -> Duration {
        Duration::try_from_secs_f64(self.restart_window_s).unwrap_or_default()
    }
}

impl LaunchConfig {
    /// Loads and validates a launch file.
    ///
    /// # Errors
    /// [`ConfigError`] naming the file, and the key and reason of every problem.
    pub fn load(file: &Path) -> Result<Self, ConfigError> {
        let config: Self = load_toml(file)?;
        config.validate(file)?;
        Ok(config)
    }

    /// Parses and validates launch-file text; `file` is used in error messages.
    ///
    /// # Errors
    /// As [`LaunchConfig::load`].
    pub fn from_toml_str(text: &str, file: &Path) -> Result<Self, ConfigError> {
        let config: Self = parse_toml(text, file)?;
        config.validate(file)?;
        Ok(config)
    }

    /// Checks names, dependencies (unknown, duplicate, cycles) and values; every
    /// problem is reported at once.
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] with the problems.
    pub fn validate(&self, file: &Path) -> Result<(), ConfigError> {
        let mut c = Checker::default();
        self.check(&mut c);
        c.finish(file)
    }

    /// vsj-io polls for its controller's command (unless it waits by `event`): a
    /// controller pinned where vsj-io is pinned must share its real-time priority, or it
    /// could not run while vsj-io polls (and every cycle would miss its deadline).
    fn check_loop_core(&self, c: &mut Checker) {
        let by_role = |r: Role| self.processes.iter().enumerate().filter(move |(_, p)| p.role == r);
        for (_, io) in by_role(Role::Io) {
            if io.wait == Some(WaitMode::Event) || io.cpus.is_none() {
                continue;
            }
            for (k, ctl) in by_role(Role::Controller) {
                if ctl.cpus.is_some()
                    && Cpus::may_share(io.cpus.as_ref(), ctl.cpus.as_ref())
                    && ctl.realtime_priority != io.realtime_priority
                {
                    c.fail(
                        &format!("process[{k}].realtime_priority"),
                        format!(
                            "{} may share a core with {} (`cpus`), so it needs {}'s realtime_priority {} \
                             (got {}): vsj-io polls for the command and a lower-priority controller on its \
                             core could not run; give them the same priority or other cores",
                            ctl.name, io.name, io.name, io.realtime_priority, ctl.realtime_priority
                        ),
                    );
                }
            }
        }
    }

    fn check(&self, c: &mut Checker) {
        if self.processes.is_empty() {
            c.fail("process", "no [[process]] tables: nothing to launch");
        }
        if self.processes.len() > MAX_PROCESSES {
            c.fail(
                "process",
                format!(
                    "{} processes; at most {MAX_PROCESSES} are supported (the process table's size)",
                    self.processes.len()
                ),
            );
        }
        self.check_loop_core(c);
        let dummy: BTreeMap<String, String> = PLACEHOLDERS.iter().map(|p| ((*p).to_owned(), String::new())).collect();
        for (i, p) in self.processes.iter().enumerate() {
            let key = |k: &str| format!("process[{i}].{k}");
            check_name(c, &key("name"), &p.name);
            if let Some(first) = self.processes[..i].iter().position(|q| q.name == p.name) {
                c.fail(
                    &key("name"),
                    format!("duplicate name {:?} (also process[{first}])", p.name),
                );
            }
            if !(-20..=19).contains(&p.nice) {
                c.fail(&key("nice"), format!("must be within -20..=19 (got {})", p.nice));
            }
            if p.realtime_priority > 99 {
                c.fail(
                    &key("realtime_priority"),
                    format!("must be within 0..=99 (got {})", p.realtime_priority),
                );
            }
            if p.bin.trim().is_empty() {
                c.fail(&key("bin"), "must name a program");
            }
            if let Some(us) = p.spin_limit_us
                && !(1..=100_000).contains(&us)
            {
                c.fail(&key("spin_limit_us"), format!("must be within 1..=100000 (got {us})"));
            }
            if let Some(Cpus::List(list)) = &p.cpus {
                if list.is_empty() {
                    c.fail(&key("cpus"), "an empty list: leave `cpus` out to run anywhere");
                }
                if let Some(bad) = list.iter().find(|&&cpu| cpu >= vsj_rt::MAX_CPUS) {
                    c.fail(&key("cpus"), format!("CPU {bad} is beyond {}", vsj_rt::MAX_CPUS - 1));
                }
            }
            if let Err(e) = expand(&p.bin, &dummy) {
                c.fail(&key("bin"), e);
            }
            for (j, arg) in p.args.iter().enumerate() {
                if let Err(e) = expand(arg, &dummy) {
                    c.fail(&format!("process[{i}].args[{j}]"), e);
                }
            }
            for (var, value) in &p.env {
                if var.is_empty() || var.contains(['=', '\0']) {
                    c.fail(&key("env"), format!("{var:?} is not a valid environment variable name"));
                }
                if var == vsj_bus::INSTANCE_ENV {
                    c.fail(
                        &key("env"),
                        format!("{var} is set by the launcher (use `vsj up --instance`)"),
                    );
                }
                if let Err(e) = expand(value, &dummy) {
                    c.fail(&format!("process[{i}].env.{var}"), e);
                }
            }
            for (j, dep) in p.after.iter().enumerate() {
                if *dep == p.name {
                    c.fail(
                        &format!("process[{i}].after[{j}]"),
                        "a process cannot start after itself",
                    );
                } else if !self.processes.iter().any(|q| q.name == *dep) {
                    c.fail(
                        &format!("process[{i}].after[{j}]"),
                        format!("unknown process {dep:?}; known: {}", self.names().join(", ")),
                    );
                }
            }
            if p.ready_timeout_ms == 0 {
                c.fail(&key("ready_timeout_ms"), "must be > 0");
            }
            if p.stop_timeout_ms == 0 {
                c.fail(&key("stop_timeout_ms"), "must be > 0");
            }
            let [initial, max] = p.backoff_ms;
            if initial == 0 || initial > max {
                c.fail(
                    &key("backoff_ms"),
                    format!("must be [initial, max] with 0 < initial <= max (got [{initial}, {max}])"),
                );
            }
            if !(p.restart_window_s.is_finite() && p.restart_window_s > 0.0 && p.restart_window_s <= 1.0e6) {
                c.fail(
                    &key("restart_window_s"),
                    format!("must be a number of seconds > 0 (got {})", p.restart_window_s),
                );
            }
        }
        if c.ok()
            && let Err(cycle) = start_order(&self.processes)
        {
            c.fail("process.after", format!("dependency cycle: {}", cycle.join(" -> ")));
        }
    }

    /// The process names in file order.
    #[must_use]
    pub fn names(&self) -> Vec<&str> {
        self.processes.iter().map(|p| p.name.as_str()).collect()
    }

    /// The processes in start order (see [`start_order`]). The config must be valid.
    #[must_use]
    pub fn in_start_order(&self) -> Vec<&ProcessSpec> {
        match start_order(&self.processes) {
            Ok(order) => order.into_iter().map(|i| &self.processes[i]).collect(),
            // Invalid configs are refused on load; fall back to file order.
            Err(_) => self.processes.iter().collect(),
        }
    }
}

fn check_name(c: &mut Checker, key: &str, name: &str) {
    if name.is_empty() {
        c.fail(key, "must not be empty");
    } else if name.len() > PROCESS_NAME_LEN {
        c.fail(key, format!("{name:?} is longer than {PROCESS_NAME_LEN} bytes"));
    } else if let Some(ch) = name
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || *c == '-' || *c == '_'))
    {
        c.fail(key, format!("{name:?} contains {ch:?}; use A-Z, a-z, 0-9, '-' and '_'"));
    }
}

/// The order in which `processes` start: every process after the ones in its `after`
/// list; among processes that could start next, file order decides. Returns indices
/// into `processes`.
///
/// Unknown names in `after` are ignored here (validation reports them).
///
/// # Errors
/// The names along one dependency cycle, first name repeated at the end
/// (`["a", "b", "a"]`).
pub fn start_order(processes: &[ProcessSpec]) -> Result<Vec<usize>, Vec<String>> {
    let index = |name: &str| processes.iter().position(|p| p.name == name);
    let deps: Vec<Vec<usize>> = processes
        .iter()
        .map(|p| p.after.iter().filter_map(|d| index(d)).collect())
        .collect();
    let mut placed = vec![false; processes.len()];
    let mut order = Vec::with_capacity(processes.len());
    while order.len() < processes.len() {
        let next = (0..processes.len()).find(|&i| !placed[i] && deps[i].iter().all(|&d| placed[d]));
        match next {
            Some(i) => {
                placed[i] = true;
                order.push(i);
            }
            None => return Err(find_cycle(processes, &deps, &placed)),
        }
    }
    Ok(order)
}

/// A cycle among the unplaced processes (each of them has an unplaced dependency, so
/// following dependencies from any of them must come back round).
fn find_cycle(processes: &[ProcessSpec], deps: &[Vec<usize>], placed: &[bool]) -> Vec<String> {
    let Some(start) = (0..processes.len()).find(|&i| !placed[i]) else {
        return Vec::new();
    };
    let mut path = vec![start];
    let mut current = start;
    loop {
        let Some(&next) = deps[current].iter().find(|&&d| !placed[d]) else {
            return Vec::new();
        };
        if let Some(pos) = path.iter().position(|&p| p == next) {
            let mut cycle: Vec<String> = path[pos..].iter().map(|&i| processes[i].name.clone()).collect();
            cycle.push(processes[next].name.clone());
            return cycle;
        }
        path.push(next);
        current = next;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<LaunchConfig, ConfigError> {
        LaunchConfig::from_toml_str(text, Path::new("launch.toml"))
    }

    fn message(text: &str) -> String {
        parse(text).expect_err("config should be refused").to_string()
    }

    #[test]
    fn minimal_process_gets_defaults() {
        let c = parse("[[process]]\nname = \"a\"\nbin = \"vsj-a\"\n").unwrap();
        assert_eq!(c.processes, vec![ProcessSpec::new("a", "vsj-a")]);
        let p = &c.processes[0];
        assert_eq!(p.ready, Ready::Health);
        assert_eq!(p.restart, RestartPolicy::OnFailure);
        assert_eq!(p.restart_window(), Duration::from_secs(60));
    }

    #[test]
    fn full_process_parses() {
        let c = parse(
            r#"
            [[process]]
            name = "sim"
            bin = "vsj-rig-sim"
            args = ["--rig", "{rig}"]
            env = { VSJ_LOG = "debug" }
            role = "sim"
            ready = "started"
            ready_timeout_ms = 500
            restart = "always"
            backoff_ms = [10, 100]
            max_restarts = 2
            restart_window_s = 5.5
            stop_timeout_ms = 700
            "#,
        )
        .unwrap();
        let p = &c.processes[0];
        assert_eq!(p.args, ["--rig", "{rig}"]);
        assert_eq!(p.env.get("VSJ_LOG").map(String::as_str), Some("debug"));
        assert_eq!(
            (p.role, p.ready, p.restart),
            (Role::Sim, Ready::Started, RestartPolicy::Always)
        );
        assert_eq!((p.ready_timeout_ms, p.backoff_ms, p.max_restarts), (500, [10, 100], 2));
        assert_eq!(p.restart_window(), Duration::from_millis(5500));
        assert_eq!(p.stop_timeout(), Duration::from_millis(700));
    }

    #[test]
    fn unknown_key_is_refused_with_file_and_line() {
        let m = message("[[process]]\nname = \"a\"\nbin = \"x\"\nrestrat = \"always\"\n");
        assert!(m.starts_with("launch.toml: line 4"), "{m}");
        assert!(m.contains("restrat"), "{m}");
    }

    #[test]
    fn bad_values_are_refused_with_key_and_reason() {
        let m = message("[[process]]\nname = \"a\"\nbin = \"x\"\nrestart = \"sometimes\"\n");
        assert!(m.contains("sometimes"), "{m}");

        let m = message(
            "[[process]]\nname = \"a b\"\nbin = \"\"\nbackoff_ms = [500, 100]\nrestart_window_s = 0.0\nready_timeout_ms = 0\n",
        );
        for key in [
            "process[0].name",
            "process[0].bin",
            "process[0].backoff_ms",
            "process[0].restart_window_s",
            "process[0].ready_timeout_ms",
        ] {
            assert!(m.contains(&format!("key `{key}`")), "{key} missing in {m}");
        }
    }

    #[test]
    fn empty_file_is_refused() {
        assert!(message("").contains("nothing to launch"));
    }

    #[test]
    fn unknown_dependency_is_refused() {
        let m = message("[[process]]\nname = \"io\"\nbin = \"x\"\nafter = [\"rig-sim\"]\n");
        assert!(m.contains("key `process[0].after[0]`"), "{m}");
        assert!(m.contains("unknown process \"rig-sim\""), "{m}");
    }

    #[test]
    fn self_dependency_and_duplicates_are_refused() {
        let m = message("[[process]]\nname = \"a\"\nbin = \"x\"\nafter = [\"a\"]\n");
        assert!(m.contains("after itself"), "{m}");
        let m = message("[[process]]\nname = \"a\"\nbin = \"x\"\n[[process]]\nname = \"a\"\nbin = \"y\"\n");
        assert!(m.contains("key `process[1].name`: duplicate name \"a\""), "{m}");
    }

    #[test]
    fn cycle_is_refused_and_named() {
        let m = message(
            r#"
            [[process]]
            name = "a"
            bin = "x"
            [[process]]
            name = "b"
            bin = "x"
            after = ["a", "d"]
            [[process]]
            name = "c"
            bin = "x"
            after = ["b"]
            [[process]]
            name = "d"
            bin = "x"
            after = ["c"]
            "#,
        );
        assert!(m.contains("dependency cycle: b -> d -> c -> b"), "{m}");
    }

    #[test]
    fn placeholders_expand_and_unknown_ones_are_refused() {
        let vars: BTreeMap<String, String> = [("rig", "/r.toml"), ("instance", "t1")]
            .map(|(k, v)| (k.to_owned(), v.to_owned()))
            .into();
        assert_eq!(expand("--rig={rig}", &vars).unwrap(), "--rig=/r.toml");
        assert_eq!(expand("{instance}-{{x}}", &vars).unwrap(), "t1-{x}");
        assert!(
            expand("{nope}", &vars)
                .unwrap_err()
                .contains("unknown placeholder `{nope}`")
        );
        assert!(expand("{rig", &vars).is_err());
        assert!(expand("a}b", &vars).is_err());

        let m = message("[[process]]\nname = \"a\"\nbin = \"x\"\nargs = [\"--sim\", \"{sim}\"]\n");
        assert!(
            m.contains("key `process[0].args[1]`: unknown placeholder `{sim}`"),
            "{m}"
        );
    }

    #[test]
    fn start_order_follows_dependencies_then_file_order() {
        let mut io = ProcessSpec::new("io", "x");
        io.after = vec!["sim".into()];
        let mut pid = ProcessSpec::new("pid", "x");
        pid.after = vec!["io".into(), "inverter".into()];
        let mut inverter = ProcessSpec::new("inverter", "x");
        inverter.after = vec!["io".into()];
        let estimator = ProcessSpec::new("estimator", "x");
        let sim = ProcessSpec::new("sim", "x");
        let all = vec![pid, io, inverter, estimator, sim];
        let order: Vec<&str> = start_order(&all)
            .unwrap()
            .into_iter()
            .map(|i| all[i].name.as_str())
            .collect();
        assert_eq!(order, ["estimator", "sim", "io", "inverter", "pid"]);

        let config = LaunchConfig { processes: all.clone() };
        let names: Vec<&str> = config.in_start_order().iter().map(|p| p.name.as_str()).collect();
        assert_eq!(names, order);
    }

    #[test]
    fn restart_policies() {
        assert!(RestartPolicy::Always.restarts(true));
        assert!(RestartPolicy::Always.restarts(false));
        assert!(!RestartPolicy::OnFailure.restarts(true));
        assert!(RestartPolicy::OnFailure.restarts(false));
        assert!(!RestartPolicy::Never.restarts(false));
    }

    #[test]
    fn shipped_launch_file_is_valid() {
        let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/launch.toml");
        let config = LaunchConfig::load(&file).unwrap();
        let names: Vec<&str> = config.in_start_order().iter().map(|p| p.name.as_str()).collect();
        assert_eq!(names[..2], ["rig-sim", "io"]);
    }
}
