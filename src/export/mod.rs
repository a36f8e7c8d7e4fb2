//! Result files users expect: OpenSim `.mot`/`.sto`, `.trc`, CSV, the JSON summary and the
//! reconstruction bundle (`METHOD.md` §7).

use crate::c3d::{C3dError, Points};
use std::io::{self, Write};

/// Quote a CSV field when it holds a comma, quote or line break (RFC 4180).
fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// Marker trajectories as CSV: `frame,time,<label>_x,<label>_y,<label>_z,…`, one row per
/// frame, coordinates in millimetres, empty cells where a sample is invalid (negative
/// residual) or not finite. `time` is (frame − 1) / rate in seconds, the clock C3D event
/// times use.
pub fn write_markers_csv(points: &Points, out: &mut impl Write) -> Result<(), CsvError> {
    let to_mm = points.unit_to_metres()? * 1000.0;
    let mut header = String::from("frame,time");
    for l in &points.labels {
        for axis in ["x", "y", "z"] {
            header.push(',');
            header.push_str(&csv_field(&format!("{l}_{axis}")));
        }
    }
    writeln!(out, "{header}")?;
    let mut row = String::new();
    for f in 0..points.frames {
        row.clear();
        let frame = u64::from(points.first_frame) + f as u64;
        let time = (frame as f64 - 1.0) / points.rate;
        row.push_str(&format!("{frame},{time}"));
        for p in 0..points.count() {
            match points.get(f, p) {
                Some(xyz) if xyz.iter().all(|v| v.is_finite()) => {
                    for v in xyz {
                        let mm = f64::from(v) * to_mm;
                        // f32 precision: round away the f64 noise of the unit conversion.
                        row.push_str(&format!(",{}", (mm as f32)));
                    }
                }
                _ => row.push_str(",,,"),
            }
        }
        writeln!(out, "{row}")?;
    }
    Ok(())
}

/// Failure writing a CSV file.
#[derive(Debug, thiserror::Error)]
pub enum CsvError {
    /// The data cannot be expressed (e.g. an unknown length unit).
    #[error(transparent)]
    Data(#[from] C3dError),
    /// Writing failed.
    #[error("writing failed: {0}")]
    Io(#[from] io::Error),
}
