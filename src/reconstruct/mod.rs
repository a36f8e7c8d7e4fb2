//! The reconstruction pipeline: initial static solve, control steps with interpolated desired
//! marker trajectories, forward-dynamics integration, divergence detection and per-run results.
