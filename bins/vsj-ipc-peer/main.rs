//! `vsj-ipc-peer`: the peer process of `vsj bench ipc` (and of the wake-up probe of
//! `vsj bench loop` and `vsj check`), which start it from the directory of `vsj`.

use clap::Parser;

/// The peer of `vsj bench ipc`: answers every ping of one mode until told to stop.
/// Started by `vsj bench ipc`; not for people.
#[derive(Debug, Parser)]
#[command(name = "vsj-ipc-peer", version)]
struct Cli {
    #[command(flatten)]
    args: vsj_bench::ipc::PeerArgs,
}

fn main() {
    vsj_main::init_tracing();
    let cli = Cli::parse();
    if let Err(e) = vsj_bench::ipc::peer(&cli.args) {
        vsj_main::exit_with(&e.into());
    }
}
