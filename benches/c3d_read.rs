//! Parse throughput of the C3D reader (MB/s), natively: `cargo bench --bench c3d_read -- FILE`
//! (default: the largest file in ../shared/c3d). Prints the best and median of repeated reads
//! from memory. `scripts/bench-c3d.sh` runs this beside the wasm build (Node) and ezc3d.

use std::path::PathBuf;
use std::time::Instant;

fn largest_shared_file() -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/c3d");
    std::fs::read_dir(dir)
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "c3d"))
        .max_by_key(|p| p.metadata().map(|m| m.len()).unwrap_or(0))
}

fn main() {
    let arg = std::env::args().skip(1).find(|a| !a.starts_with("--"));
    let path = arg
        .map(PathBuf::from)
        .or_else(largest_shared_file)
        .expect("give a C3D file");
    let bytes = std::fs::read(&path).expect("read the file");
    let mb = bytes.len() as f64 / 1e6;
    // Warm up, then time enough reads for about two seconds.
    let c = markerspace::c3d::read(&bytes).expect("the file reads");
    let t = Instant::now();
    let _ = markerspace::c3d::read(&bytes);
    let once = t.elapsed().as_secs_f64().max(1e-6);
    let repeats = ((2.0 / once) as usize).clamp(5, 2000);
    let mut times: Vec<f64> = (0..repeats)
        .map(|_| {
            let t = Instant::now();
            std::hint::black_box(markerspace::c3d::read(std::hint::black_box(&bytes)).is_ok());
            t.elapsed().as_secs_f64()
        })
        .collect();
    times.sort_by(f64::total_cmp);
    println!(
        "native: {} ({:.2} MB, {} points × {} frames): best {:.0} MB/s, median {:.0} MB/s over {repeats} reads",
        path.file_name().unwrap().to_string_lossy(),
        mb,
        c.points.count(),
        c.points.frames,
        mb / times[0],
        mb / times[repeats / 2],
    );
}
