//! `vsj identify`: the paper's identification experiments (sec. V) on a running stack.
//! The experiments are `vsj-lab`'s; this module parses their options and prints their
//! results. Every command writes a directory with `report.md`, the figures, the raw data
//! as CSV and `result.json`.

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use clap::{Args, Subcommand, ValueEnum};
use vsj_bus::Instance;
use vsj_lab::{Lab, run_safely};
use vsj_model::RigParams;

use crate::args::{Output, parse_angle, parse_finite};

/// Identification experiments (paper sec. V) on the running stack.
#[derive(Debug, Subcommand)]
pub enum IdentifyCommand {
    /// Release test (Fig. 6): hold theta_j = 0 at a stiffness, deflect the link, release
    /// it and fit eq. (19) to the free response: k_j, b_j, w_n, delta.
    Release(ReleaseArgs),
    /// Table I: release tests at several stiffnesses in a row.
    Table(TableArgs),
    /// Frequency response from a chirp: of motor A's position loop (Fig. 7) or of the
    /// joint (Fig. 8), with a second-order low-pass fit and its cut-off.
    Sweep(SweepArgs),
}

/// Options of one release test.
#[derive(Debug, Clone, Args)]
pub struct ReleaseOptions {
    /// Deflection before the release, rad (or `deg`).
    #[arg(long, default_value = "10deg", value_parser = parse_angle, allow_hyphen_values = true)]
    pub deflect: f64,
    /// Free response recorded after the release, s.
    #[arg(long, default_value_t = 2.0, value_parser = parse_finite)]
    pub record: f64,
}

/// `vsj identify release`.
#[derive(Debug, Args)]
pub struct ReleaseArgs {
    /// Commanded joint stiffness, N m/rad. With --from: which release test of the
    /// recording to analyse [default: the only one].
    #[arg(long, value_parser = parse_finite, required_unless_present = "from")]
    pub stiffness: Option<f64>,
    /// Re-analyse a recorded release test (a `vsj record` MCAP file) instead of running
    /// one: the same analysis and result as live; the rig parameters are the recording's
    /// attached rig file unless --rig is given on the command line. Give the live run's
    /// --record if it was not the default.
    #[arg(long, value_name = "FILE")]
    pub from: Option<PathBuf>,
    #[command(flatten)]
    pub release: ReleaseOptions,
    /// Output directory [default: ident-release-<UTC timestamp>].
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// `vsj identify table`.
#[derive(Debug, Args)]
pub struct TableArgs {
    /// Commanded joint stiffnesses, N m/rad, comma-separated (one experiment each).
    #[arg(long, value_delimiter = ',', default_value = "13,10,7,5", value_parser = parse_finite)]
    pub stiffness: Vec<f64>,
    #[command(flatten)]
    pub release: ReleaseOptions,
    /// Output directory [default: ident-table-<UTC timestamp>].
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// `vsj calibrate`.
#[derive(Debug, Args)]
pub struct CalibrateArgs {
    /// Commanded joint stiffnesses of the release tests, N m/rad, comma-separated (3 or
    /// more determine the damping and the force sensors too).
    #[arg(long, value_delimiter = ',', default_value = "5,7,10,13", value_parser = parse_finite)]
    pub stiffness: Vec<f64>,
    #[command(flatten)]
    pub release: ReleaseOptions,
    /// The calibrated rig file to write (never the input unless --overwrite).
    #[arg(long, value_name = "FILE")]
    pub rig_out: PathBuf,
    /// Overwrite --rig-out if it exists.
    #[arg(long)]
    pub overwrite: bool,
    /// After the fit, run the release tests again with the motors where the calibrated
    /// file puts them (the stack keeps running on its own file), and report that Table I.
    #[arg(long)]
    pub verify: bool,
    /// Report directory [default: calibrate-<UTC timestamp>].
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// What a sweep drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SweepTarget {
    /// Motor A's position reference (the motor loop, Fig. 7).
    Motor,
    /// The joint angle setpoint at a fixed stiffness (the joint, Fig. 8).
    Joint,
}

/// `vsj identify sweep`.
#[derive(Debug, Args)]
pub struct SweepArgs {
    /// What the chirp drives.
    #[arg(value_enum)]
    pub target: SweepTarget,
    /// Start frequency, Hz.
    #[arg(long, default_value_t = 0.1, value_parser = parse_finite)]
    pub from: f64,
    /// End frequency, Hz [default: motor 300 (the loop's -3 dB crossing must lie inside
    /// the band), joint 30 (above twice the natural frequency)].
    #[arg(long, value_parser = parse_finite)]
    pub to: Option<f64>,
    /// Amplitude below the torque-limit corner, rad (or `deg`) [default: motor 2 rad;
    /// joint 10deg divided by the resonance gain of eq. (18), so the joint's response
    /// stays within 10 deg]. Above the corner the amplitude falls as 1/f^2 so the motor
    /// torque stays within the limit.
    #[arg(long, value_parser = parse_angle)]
    pub amplitude: Option<f64>,
    /// Sweep duration, s.
    #[arg(long, default_value_t = 30.0, value_parser = parse_finite)]
    pub seconds: f64,
    /// Joint stiffness during the sweep, N m/rad [default: joint 13; motor: the stiffness
    /// being held].
    #[arg(long, value_parser = parse_finite)]
    pub stiffness: Option<f64>,
    /// Share of the motor torque left above the static load torque that the chirp's
    /// acceleration may use (sets the corner of the amplitude envelope) [default: motor
    /// 0.15 (the loop's resonance near 150 Hz amplifies the motion about 4 times), joint
    /// 0.5].
    #[arg(long, value_parser = parse_finite)]
    pub torque_share: Option<f64>,
    /// Joint sweep: take k_j, b_j for eq. (18) from this release directory (its
    /// result.json) instead of running a release test first.
    #[arg(long)]
    pub release_dir: Option<PathBuf>,
    #[command(flatten)]
    pub release: ReleaseOptions,
    /// Output directory [default: ident-sweep-<target>-<UTC timestamp>].
    #[arg(long)]
    pub out: Option<PathBuf>,
}

impl From<&ReleaseOptions> for vsj_lab::ReleaseOptions {
    fn from(o: &ReleaseOptions) -> vsj_lab::ReleaseOptions {
        vsj_lab::ReleaseOptions {
            deflect: o.deflect,
            record_s: o.record,
        }
    }
}

impl From<&SweepArgs> for vsj_lab::SweepOptions {
    fn from(a: &SweepArgs) -> vsj_lab::SweepOptions {
        vsj_lab::SweepOptions {
            target: match a.target {
                SweepTarget::Motor => vsj_lab::SweepTarget::Motor,
                SweepTarget::Joint => vsj_lab::SweepTarget::Joint,
            },
            from_hz: a.from,
            to_hz: a.to,
            amplitude: a.amplitude,
            seconds: a.seconds,
            stiffness: a.stiffness,
            torque_share: a.torque_share,
            release_dir: a.release_dir.clone(),
            release: (&a.release).into(),
        }
    }
}

/// Whether `--rig` was given on the command line (not its default or `$VSJ_RIG`).
fn rig_on_command_line() -> bool {
    use clap::CommandFactory as _;
    crate::Cli::command()
        .try_get_matches_from(std::env::args_os())
        .ok()
        .and_then(|m| m.value_source("rig"))
        == Some(clap::parser::ValueSource::CommandLine)
}

/// `vsj identify release --from FILE`: the release test in a recording, re-analysed by
/// the same function as the live run.
fn release_from(rig: &Path, from: &Path, a: &ReleaseArgs, out: Output) -> anyhow::Result<()> {
    crate::export::quiet_mcap_panics();
    let recording = vsj_record::Recording::open(from).context("--from")?;
    let params = if rig_on_command_line() {
        RigParams::load(rig).with_context(|| format!("rig file {}", rig.display()))?
    } else {
        vsj_lab::offline::attached_rig(&recording)?
    };
    let dir = vsj_lab::output_dir(a.out.as_deref(), "release")?;
    let (r, notes) =
        vsj_lab::offline::release_from_recording(&recording, &params, a.stiffness, &(&a.release).into(), &dir)?;
    for n in notes {
        eprintln!("note: {n}");
    }
    out.emit(&r, || format!("{}\nwritten to {}\n", r.summary(), dir.display()))
}

/// `vsj calibrate`: the release tests, the fit, the calibrated rig file and its report.
pub fn calibrate(rig: &Path, instance: &Instance, a: &CalibrateArgs, out: Output) -> anyhow::Result<()> {
    let params = RigParams::load(rig).with_context(|| format!("rig file {}", rig.display()))?;
    let same = match (std::fs::canonicalize(rig), std::fs::canonicalize(&a.rig_out)) {
        (Ok(x), Ok(y)) => x == y,
        _ => false,
    };
    anyhow::ensure!(
        !same || a.overwrite,
        "--rig-out {} is the rig file the stack runs on: pass --overwrite to replace it",
        a.rig_out.display()
    );
    keep_off_the_loops_core();
    let mut lab = Lab::open(instance, params)?;
    let dir = vsj_lab::output_dir(a.out.as_deref(), "calibrate")?;
    let opts = vsj_lab::calibrate::CalibrateOptions {
        stiffnesses: a.stiffness.clone(),
        release: (&a.release).into(),
        rig_file: rig.to_path_buf(),
        out: a.rig_out.clone(),
        overwrite: a.overwrite,
        verify: a.verify,
    };
    let r = run_safely(&mut lab, |lab| vsj_lab::calibrate::calibrate(lab, &opts, &dir))?;
    out.emit(&r, || {
        format!(
            "{}\ncalibrated rig file {}; report in {}\n",
            r.markdown,
            a.rig_out.display(),
            dir.display()
        )
    })
}

/// An experiment takes part in the loop (it publishes each cycle's reference): keep it
/// off the loop's core, where vsj-io and the controller poll at real-time priority (the
/// launch file's "rest" CPUs).
fn keep_off_the_loops_core() {
    if let Ok(allowed) = vsj_rt::allowed_cpus() {
        let rest = vsj_launch::Cpus::Group(vsj_launch::CpuGroup::Rest).resolve(&allowed);
        if rest.len() < allowed.len()
            && let Err(e) = vsj_rt::pin_current_thread(&rest)
        {
            tracing::debug!("cannot keep the experiment off the loop's core: {e}");
        }
    }
}

/// Run an identification command.
pub fn identify(rig: &Path, instance: &Instance, cmd: &IdentifyCommand, out: Output) -> anyhow::Result<()> {
    if let IdentifyCommand::Release(a) = cmd
        && let Some(from) = &a.from
    {
        return release_from(rig, from, a, out);
    }
    let params = RigParams::load(rig).with_context(|| format!("rig file {}", rig.display()))?;
    keep_off_the_loops_core();
    let mut lab = Lab::open(instance, params)?;
    // Each release's line as it completes (the table's and a joint sweep's).
    let each = |r: &vsj_lab::ReleaseResult| {
        if !out.json {
            eprintln!("{}", r.summary());
        }
    };
    match cmd {
        IdentifyCommand::Release(a) => {
            let stiffness = a.stiffness.context("--stiffness is required (unless --from)")?;
            let dir = vsj_lab::output_dir(a.out.as_deref(), "release")?;
            let r = run_safely(&mut lab, |lab| {
                vsj_lab::release::release(lab, stiffness, &(&a.release).into(), &dir)
            })?;
            out.emit(&r, || format!("{}\nwritten to {}\n", r.summary(), dir.display()))
        }
        IdentifyCommand::Table(a) => {
            let dir = vsj_lab::output_dir(a.out.as_deref(), "table")?;
            let r = run_safely(&mut lab, |lab| {
                vsj_lab::table::table(lab, &a.stiffness, &(&a.release).into(), &dir, each)
            })?;
            out.emit(&r, || format!("{}\nwritten to {}\n", r.markdown, dir.display()))
        }
        IdentifyCommand::Sweep(a) => {
            let opts = vsj_lab::SweepOptions::from(a);
            let dir = vsj_lab::output_dir(a.out.as_deref(), &format!("sweep-{}", opts.target.name()))?;
            let r = run_safely(&mut lab, |lab| vsj_lab::sweep::sweep(lab, &opts, &dir, each))?;
            out.emit(&r, || format!("{}\nwritten to {}\n", r.summary, dir.display()))
        }
    }
}
