//! `vsj status`: one snapshot of a running stack ([`vsj_dash::status`]).

use vsj_bus::Instance;

use crate::args::Output;

pub fn status(instance: &Instance, out: Output) -> anyhow::Result<()> {
    let report = vsj_dash::status::snapshot(instance)?;
    out.emit(&report, || report.text())
}
