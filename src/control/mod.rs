//! The prioritised operational-space marker controller (`METHOD.md` §2): task inertia with a
//! singularity-robust inverse, dynamically consistent null spaces, posture and damping.
