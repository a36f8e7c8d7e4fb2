//! The immutable, subject-scaled skeleton: bodies, joints, ranges of motion, de Leva inertial
//! parameters, markers and the marker priority hierarchy; built from a serde description and
//! exported to MJCF (`METHOD.md` §3–§5).
