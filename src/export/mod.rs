//! Result files users expect: OpenSim `.mot`/`.sto`, `.trc`, CSV, the JSON summary and the
//! reconstruction bundle (`METHOD.md` §7).

use crate::c3d::{C3dError, Points};
use crate::signal::{SampleState, Trajectories};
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

/// Length unit of exported coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LengthUnit {
    /// Millimetres.
    Mm,
    /// Metres.
    M,
}

impl LengthUnit {
    fn per_metre(self) -> f64 {
        match self {
            Self::Mm => 1000.0,
            Self::M => 1.0,
        }
    }
}

/// Conditioned trajectories as CSV, the layout of [`write_markers_csv`] in `unit`; with
/// `with_state` each marker gets a fourth column `<label>_state` (`measured`, `filled`, or
/// empty where missing) so filled samples can be told apart.
pub fn write_trajectories_csv(
    t: &Trajectories,
    unit: LengthUnit,
    with_state: bool,
    out: &mut impl Write,
) -> io::Result<()> {
    let k = unit.per_metre();
    let mut header = String::from("frame,time");
    for l in &t.labels {
        let axes: &[&str] = if with_state {
            &["x", "y", "z", "state"]
        } else {
            &["x", "y", "z"]
        };
        for axis in axes {
            header.push(',');
            header.push_str(&csv_field(&format!("{l}_{axis}")));
        }
    }
    writeln!(out, "{header}")?;
    let n = t.count();
    let mut row = String::new();
    for f in 0..t.frames {
        row.clear();
        let frame = u64::from(t.first_frame) + f as u64;
        row.push_str(&format!("{frame},{}", (frame as f64 - 1.0) / t.rate));
        for p in 0..n {
            let i = f * n + p;
            match t.state[i] {
                SampleState::Missing => row.push_str(if with_state { ",,,," } else { ",,," }),
                s => {
                    for v in t.pos[i] {
                        // 0.1 µm resolution; drops the f64 noise of filtering.
                        let scaled = (v * k * 1e4).round() / 1e4;
                        row.push_str(&format!(",{scaled}"));
                    }
                    if with_state {
                        row.push_str(if s == SampleState::Filled {
                            ",filled"
                        } else {
                            ",measured"
                        });
                    }
                }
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
