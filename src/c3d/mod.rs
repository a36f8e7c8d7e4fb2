//! C3D files: read from a byte slice (Intel, DEC and MIPS; integer and float data; parameters,
//! analog channels, force platforms, events) and write Intel-float files. Units are converted
//! to SI at this boundary.
