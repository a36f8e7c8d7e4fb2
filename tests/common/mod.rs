//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::path::PathBuf;

pub mod alloc;

/// `../shared` beside the repository (or `$MARKERSPACE_SHARED`): the real test files.
pub fn shared_dir() -> PathBuf {
    let dir = std::env::var_os("MARKERSPACE_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared"));
    assert!(
        dir.join("c3d").is_dir(),
        "the shared test data is missing: expected {}/c3d (set MARKERSPACE_SHARED to its location)",
        dir.display()
    );
    dir
}

/// All shared C3D files, sorted by name: (stem, bytes).
pub fn shared_c3d_files() -> Vec<(String, Vec<u8>)> {
    let dir = shared_dir().join("c3d");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .expect("read the c3d folder")
        .filter_map(|e| {
            let p = e.ok()?.path();
            (p.extension()? == "c3d").then_some(p)
        })
        .collect();
    files.sort();
    files
        .into_iter()
        .map(|p| {
            let stem = p.file_stem().unwrap().to_string_lossy().into_owned();
            (stem, std::fs::read(&p).expect("read a c3d file"))
        })
        .collect()
}
