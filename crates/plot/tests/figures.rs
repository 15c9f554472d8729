//! Render every figure for the default rig and check the PNG files.

use std::collections::HashSet;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::time::{Instant, SystemTime, UNIX_EPOCH};

use vsj_model::RigParams;
use vsj_plot::{FIGURE_FILES, FIGURE_SIZE, FigureOptions, PlotError, paper_figures};

const RIG: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/rig.toml");

/// A fresh directory under the system temp dir, removed on drop.
struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str) -> TempDir {
        let nanos = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos());
        TempDir(std::env::temp_dir().join(format!("vsj-plot-{tag}-{}-{nanos}", std::process::id())))
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Width and height from the IHDR chunk, after checking the PNG signature.
fn ihdr_size(bytes: &[u8]) -> (u32, u32) {
    assert!(bytes.len() > 33, "too short for a PNG: {} bytes", bytes.len());
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "PNG signature");
    assert_eq!(&bytes[8..12], &13u32.to_be_bytes(), "IHDR length");
    assert_eq!(&bytes[12..16], b"IHDR", "first chunk is IHDR");
    let be = |i: usize| u32::from_be_bytes([bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]]);
    (be(16), be(20))
}

/// Decoded RGB pixels.
fn decode(path: &Path) -> (u32, u32, Vec<[u8; 3]>) {
    let file = File::open(path).expect("figure opens");
    let mut reader = png::Decoder::new(file).read_info().expect("PNG header decodes");
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).expect("PNG image decodes");
    assert_eq!(info.bit_depth, png::BitDepth::Eight);
    let bpp = match info.color_type {
        png::ColorType::Rgb => 3,
        png::ColorType::Rgba => 4,
        other => panic!("unexpected colour type {other:?}"),
    };
    let pixels = buf[..info.buffer_size()]
        .chunks_exact(bpp)
        .map(|p| [p[0], p[1], p[2]])
        .collect();
    (info.width, info.height, pixels)
}

#[test]
fn renders_every_figure_for_set_m() {
    let rig = RigParams::load(Path::new(RIG)).unwrap();
    let dir = TempDir::new("figs");
    let t0 = Instant::now();
    let files = paper_figures(&rig, &dir.0, &FigureOptions::default()).unwrap();
    eprintln!(
        "rendered {} figures in {:.2} s",
        files.len(),
        t0.elapsed().as_secs_f64()
    );

    let expected: Vec<PathBuf> = FIGURE_FILES.iter().map(|f| dir.0.join(f)).collect();
    assert_eq!(files, expected);
    for path in &files {
        let bytes = std::fs::read(path).unwrap();
        assert_eq!(ihdr_size(&bytes), FIGURE_SIZE, "{}", path.display());
        let (w, h, pixels) = decode(path);
        assert_eq!((w, h), FIGURE_SIZE);
        assert_eq!(pixels.len(), (w * h) as usize);
        // A heat map on a continuous scale, text and a colour bar: many colours, and far
        // from all white. (A blank figure has 1 colour.)
        let distinct: HashSet<[u8; 3]> = pixels.iter().copied().collect();
        assert!(
            distinct.len() > 500,
            "{}: only {} colours",
            path.display(),
            distinct.len()
        );
        let white = pixels.iter().filter(|p| **p == [255, 255, 255]).count();
        let inked = 1.0 - white as f64 / pixels.len() as f64;
        assert!(
            inked > 0.4,
            "{}: only {:.0} % of the pixels are drawn",
            path.display(),
            100.0 * inked
        );
        // The two ends of the colour bar are there.
        for end in [[0x44, 0x01, 0x54], [0xfd, 0xe7, 0x25]] {
            let near = |p: &[u8; 3]| p.iter().zip(end).all(|(a, b)| a.abs_diff(b) <= 3);
            assert!(pixels.iter().any(near), "{}: no colour near {end:?}", path.display());
        }
    }
    // Figs. 2 and 3 have an infeasible region, drawn grey.
    for f in &files[..2] {
        let (_, _, pixels) = decode(f);
        let grey = pixels.iter().filter(|p| **p == [190, 190, 190]).count();
        assert!(grey > 10_000, "{}: {grey} grey pixels", f.display());
    }
}

#[test]
fn rerendering_overwrites_and_a_small_grid_works() {
    let rig = RigParams::load(Path::new(RIG)).unwrap();
    let dir = TempDir::new("small");
    let opts = FigureOptions {
        grid: 12,
        poly_order: 4,
    };
    let first = paper_figures(&rig, &dir.0, &opts).unwrap();
    let again = paper_figures(&rig, &dir.0, &opts).unwrap();
    assert_eq!(first, again);
    for f in &again {
        assert_eq!(ihdr_size(&std::fs::read(f).unwrap()), FIGURE_SIZE);
    }
}

#[test]
fn an_unwritable_output_dir_is_an_io_error_with_the_path() {
    let rig = RigParams::load(Path::new(RIG)).unwrap();
    let dir = TempDir::new("io");
    std::fs::create_dir_all(&dir.0).unwrap();
    // A regular file where the output directory should be.
    let blocker = dir.0.join("not-a-dir");
    std::fs::write(&blocker, b"x").unwrap();
    let out = blocker.join("figs");
    match paper_figures(&rig, &out, &FigureOptions { grid: 4, poly_order: 3 }) {
        Err(PlotError::Io { path, .. }) => assert_eq!(path, out),
        other => panic!("expected an I/O error, got {other:?}"),
    }
    let msg = paper_figures(&rig, &out, &FigureOptions { grid: 4, poly_order: 3 })
        .unwrap_err()
        .to_string();
    assert!(msg.contains("not-a-dir"), "{msg}");
}
