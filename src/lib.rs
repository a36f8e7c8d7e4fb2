//! markerspace: motion dynamics from optical motion-capture markers by direct marker-space
//! (operational-space) control of a subject-scaled skeleton.
//!
//! The module tree reads as the pipeline of `docs/ARCHITECTURE.md`:
//! [`c3d`] (read/write files) → [`signal`] (condition markers) → [`model`] (scaled skeleton,
//! markers, hierarchy) → [`dynamics`] (rigid-body algorithms) → [`control`] (prioritised
//! marker-space control law) → [`reconstruct`] (the simulation loop) → [`export`] (files).
//! [`web`] is the thin wasm/JS boundary and [`render`] the wgpu 3D view; the core modules know
//! nothing about the browser.

pub mod c3d;
pub mod control;
pub mod dynamics;
pub mod export;
pub mod model;
pub mod reconstruct;
pub mod render;
pub mod signal;
pub mod synth;
#[cfg(target_arch = "wasm32")]
pub mod web;

use serde::Serialize;

/// The core's version, as in `Cargo.toml`.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");

/// What a build of the core is: shown by the CLI (`markerspace info`) and the page.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct CoreInfo {
    /// Crate name.
    pub name: &'static str,
    /// Crate version (`Cargo.toml`).
    pub version: &'static str,
    /// Target architecture the core was compiled for (`x86_64`, `wasm32`, …).
    pub arch: &'static str,
    /// Whether this is an optimised build.
    pub release: bool,
}

/// Describe this build of the core.
pub fn core_info() -> CoreInfo {
    CoreInfo {
        name: env!("CARGO_PKG_NAME"),
        version: VERSION,
        arch: std::env::consts::ARCH,
        release: !cfg!(debug_assertions),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn core_info_reports_the_cargo_version_and_target() {
        let info = core_info();
        assert_eq!(info.name, "markerspace");
        assert_eq!(info.version, env!("CARGO_PKG_VERSION"));
        assert_eq!(info.arch, std::env::consts::ARCH);
        let json = serde_json::to_value(&info).unwrap();
        assert_eq!(json["version"], VERSION);
    }
}
