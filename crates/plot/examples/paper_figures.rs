//! Render the paper's figures for a rig file.
//!
//! `cargo run -p vsj-plot --release --example paper_figures -- [RIG.toml] [OUT_DIR] [GRID] [ORDER]`
//! (defaults: `config/rig.toml`, `figures`, 120, 3).

use std::path::PathBuf;
use std::time::Instant;

use vsj_plot::{FigureOptions, paper_figures};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let rig_file = PathBuf::from(args.next().unwrap_or_else(|| "config/rig.toml".into()));
    let out_dir = PathBuf::from(args.next().unwrap_or_else(|| "figures".into()));
    let mut opts = FigureOptions::default();
    if let Some(g) = args.next() {
        opts.grid = g.parse()?;
    }
    if let Some(o) = args.next() {
        opts.poly_order = o.parse()?;
    }
    let rig = vsj_model::RigParams::load(&rig_file)?;
    let t0 = Instant::now();
    let files = paper_figures(&rig, &out_dir, &opts)?;
    let dt = t0.elapsed();
    for f in &files {
        println!("{}", f.display());
    }
    println!("{} figures in {:.2} s", files.len(), dt.as_secs_f64());
    Ok(())
}
