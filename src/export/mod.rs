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

use crate::model::{ball_angles, JointKind, Model};
use crate::reconstruct::Reconstruction;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// Names of every qpos coordinate in order: `<joint>` for hinges, `<joint>_<k>` for the
/// components of free and ball joints (`qpos.csv`'s columns).
pub fn qpos_names(model: &Model) -> Vec<String> {
    let mut out = Vec::with_capacity(model.nq);
    for b in 0..model.nbody {
        let name = &model.joint_name[b];
        match model.joint_kind[b] {
            JointKind::Hinge => out.push(name.clone()),
            kind => out.extend((0..kind.sizes().0).map(|k| format!("{name}_{k}"))),
        }
    }
    out
}

/// `qpos.csv`: `time` then every qpos coordinate (MuJoCo layout of `model.xml`).
pub fn write_qpos_csv(r: &Reconstruction, out: &mut impl Write) -> io::Result<()> {
    writeln!(out, "time,{}", qpos_names(&r.model).join(","))?;
    for (t, q) in r.time.iter().zip(&r.qpos) {
        let row: Vec<String> = q.iter().map(|v| format!("{v:.9}")).collect();
        writeln!(out, "{t:.6},{}", row.join(","))?;
    }
    Ok(())
}

/// The rotation taking the model's frame (Y up, OpenSim's ground convention) to the lab.
fn lab_from_opensim(up: [f64; 3]) -> UnitQuaternion<f64> {
    UnitQuaternion::rotation_between(&Vector3::y(), &Vector3::from(up)).unwrap_or_else(|| {
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    })
}

/// Joint angle columns (OpenSim coordinate names; degrees, pelvis translations in m) for
/// one frame.
fn angles(
    model: &Model,
    q: &[f64],
    lab: &UnitQuaternion<f64>,
    names: &mut Vec<String>,
    values: &mut Vec<f64>,
) {
    names.clear();
    values.clear();
    let quat = |v: &[f64]| UnitQuaternion::from_quaternion(Quaternion::new(v[0], v[1], v[2], v[3]));
    for b in 0..model.nbody {
        let a = model.qpos_adr[b];
        match model.joint_kind[b] {
            JointKind::Free => {
                // Pelvis in OpenSim's ground (Y up): tilt (Z), list (X), rotation (Y), then
                // translations.
                let r = lab.inverse() * quat(&q[a + 3..a + 7]);
                let coords = [
                    crate::model::BallCoordinate {
                        name: String::new(),
                        axis: [0.0, 0.0, 1.0],
                        range: [0.0; 2],
                    },
                    crate::model::BallCoordinate {
                        name: String::new(),
                        axis: [1.0, 0.0, 0.0],
                        range: [0.0; 2],
                    },
                    crate::model::BallCoordinate {
                        name: String::new(),
                        axis: [0.0, 1.0, 0.0],
                        range: [0.0; 2],
                    },
                ];
                let c = r.into_inner().coords;
                let e = ball_angles(&coords, [c.w, c.x, c.y, c.z]);
                let p = lab.inverse() * Vector3::new(q[a], q[a + 1], q[a + 2]);
                for (n, v) in [
                    ("pelvis_tilt", e[0].to_degrees()),
                    ("pelvis_list", e[1].to_degrees()),
                    ("pelvis_rotation", e[2].to_degrees()),
                    ("pelvis_tx", p.x),
                    ("pelvis_ty", p.y),
                    ("pelvis_tz", p.z),
                ] {
                    names.push(n.into());
                    values.push(v);
                }
            }
            JointKind::Ball => {
                let coords = &model.ball_coordinates[b];
                if coords.len() == 3 {
                    let e = ball_angles(coords, [q[a], q[a + 1], q[a + 2], q[a + 3]]);
                    for (c, v) in coords.iter().zip(e) {
                        names.push(c.name.clone());
                        values.push(v.to_degrees());
                    }
                }
            }
            JointKind::Hinge => {
                names.push(model.joint_name[b].clone());
                values.push(q[a].to_degrees());
            }
        }
    }
}

/// Joint angles per frame, named like OpenSim coordinates (deg; pelvis translations m):
/// (names, rows).
pub fn joint_angles(r: &Reconstruction) -> (Vec<String>, Vec<Vec<f64>>) {
    let lab = lab_from_opensim(r.trajectories.up);
    let (mut names, mut values) = (Vec::new(), Vec::new());
    let mut rows = Vec::with_capacity(r.qpos.len());
    for q in &r.qpos {
        angles(&r.model, q, &lab, &mut names, &mut values);
        rows.push(values.clone());
    }
    (names, rows)
}

fn storage_header(
    out: &mut impl Write,
    name: &str,
    rows: usize,
    columns: usize,
    in_degrees: bool,
) -> io::Result<()> {
    writeln!(out, "{name}")?;
    writeln!(out, "version=1")?;
    writeln!(out, "nRows={rows}")?;
    writeln!(out, "nColumns={columns}")?;
    writeln!(out, "inDegrees={}", if in_degrees { "yes" } else { "no" })?;
    writeln!(out, "endheader")
}

/// `joint_angles.mot` (OpenSim motion: coordinates in degrees, translations in m).
pub fn write_mot(r: &Reconstruction, out: &mut impl Write) -> io::Result<()> {
    let (names, rows) = joint_angles(r);
    storage_header(out, "Coordinates", rows.len(), names.len() + 1, true)?;
    writeln!(out, "time\t{}", names.join("\t"))?;
    for (t, row) in r.time.iter().zip(&rows) {
        let v: Vec<String> = row.iter().map(|x| format!("{x:.6}")).collect();
        writeln!(out, "{t:.6}\t{}", v.join("\t"))?;
    }
    Ok(())
}

/// Generalised-force column names: hinge `<coordinate>_moment`; ball `<joint>_<x|y|z>_moment`
/// (about the child frame's axes); the root's residual `pelvis_F<x|y|z>_force` (lab axes, N)
/// and `pelvis_M<x|y|z>_moment` (pelvis axes, N·m).
pub fn torque_names(model: &Model) -> Vec<String> {
    let mut out = Vec::with_capacity(model.nv);
    for b in 0..model.nbody {
        let n = &model.joint_name[b];
        match model.joint_kind[b] {
            JointKind::Free => {
                out.extend(["x", "y", "z"].map(|a| format!("{n}_F{a}_force")));
                out.extend(["x", "y", "z"].map(|a| format!("{n}_M{a}_moment")));
            }
            JointKind::Ball => out.extend(["x", "y", "z"].map(|a| format!("{n}_{a}_moment"))),
            JointKind::Hinge => out.push(format!("{n}_moment")),
        }
    }
    out
}

/// `joint_torques.sto` (N·m; the root's residual forces in N).
pub fn write_sto(r: &Reconstruction, out: &mut impl Write) -> io::Result<()> {
    let names = torque_names(&r.model);
    storage_header(
        out,
        "Inverse Dynamics",
        r.torque.len(),
        names.len() + 1,
        false,
    )?;
    writeln!(out, "time\t{}", names.join("\t"))?;
    for (t, row) in r.time.iter().zip(&r.torque) {
        let v: Vec<String> = row.iter().map(|x| format!("{x:.6}")).collect();
        writeln!(out, "{t:.6}\t{}", v.join("\t"))?;
    }
    Ok(())
}

/// `markers.trc`: the measured (filtered) markers under their model names, then the model's
/// as `<name>_model`, in mm.
pub fn write_trc(r: &Reconstruction, file_name: &str, out: &mut impl Write) -> io::Result<()> {
    let t = &r.trajectories;
    let tracked: Vec<(usize, usize)> = r.tracked.iter().map(|&(m, p, _)| (m, p)).collect();
    let names: Vec<String> = tracked
        .iter()
        .map(|&(m, _)| r.model.marker_name[m].clone())
        .chain(
            tracked
                .iter()
                .map(|&(m, _)| format!("{}_model", r.model.marker_name[m])),
        )
        .collect();
    let frames = r.qpos.len();
    writeln!(out, "PathFileType\t4\t(X/Y/Z)\t{file_name}")?;
    writeln!(out, "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames")?;
    writeln!(
        out,
        "{}\t{}\t{frames}\t{}\tmm\t{}\t{}\t{frames}",
        r.rate,
        r.rate,
        names.len(),
        r.rate,
        r.first_frame
    )?;
    let header: Vec<String> = names.iter().map(|n| format!("{n}\t\t")).collect();
    writeln!(out, "Frame#\tTime\t{}", header.join(""))?;
    let sub: Vec<String> = (1..=names.len())
        .map(|i| format!("X{i}\tY{i}\tZ{i}"))
        .collect();
    writeln!(out, "\t\t{}", sub.join("\t"))?;
    let n = t.count();
    for f in 0..frames {
        let mut row = format!("{}\t{:.6}", r.first_frame as usize + f, r.time[f]);
        for &(_, p) in &tracked {
            if t.is_valid(f, p) {
                let x = t.pos[f * n + p];
                row.push_str(&format!(
                    "\t{:.4}\t{:.4}\t{:.4}",
                    x[0] * 1e3,
                    x[1] * 1e3,
                    x[2] * 1e3
                ));
            } else {
                row.push_str("\t\t\t");
            }
        }
        for &(m, _) in &tracked {
            let x = r.marker_pos[f][m];
            row.push_str(&format!(
                "\t{:.4}\t{:.4}\t{:.4}",
                x[0] * 1e3,
                x[1] * 1e3,
                x[2] * 1e3
            ));
        }
        writeln!(out, "{row}")?;
    }
    Ok(())
}

/// `bodies.csv`: per frame the origin of every body (its joint centre with the parent), m:
/// `time`, then `<body>_x`, `<body>_y`, `<body>_z` in body order.
pub fn write_bodies_csv(r: &Reconstruction, out: &mut impl Write) -> io::Result<()> {
    let names: Vec<String> = r
        .model
        .body_name
        .iter()
        .flat_map(|b| ["x", "y", "z"].map(|a| format!("{b}_{a}")))
        .collect();
    writeln!(out, "time,{}", names.join(","))?;
    for (t, bodies) in r.time.iter().zip(&r.bodies) {
        write!(out, "{t:.6}")?;
        for p in bodies {
            write!(out, ",{:.6},{:.6},{:.6}", p[0], p[1], p[2])?;
        }
        writeln!(out)?;
    }
    Ok(())
}

/// `skeleton.json`: what the 3D view needs besides per-frame positions — body names and
/// parents (−1 for the root), the tracked markers in `markers.trc` order with their bodies,
/// and the lab's up axis.
pub fn skeleton_json(r: &Reconstruction) -> String {
    let m = &r.model;
    serde_json::json!({
        "bodies": m.body_name,
        "parents": m.body_parent.iter().map(|p| p.map_or(-1, |x| x as i64)).collect::<Vec<_>>(),
        "markers": r.tracked.iter().map(|&(k, _, _)| m.marker_name[k].clone()).collect::<Vec<_>>(),
        "marker_bodies": r.tracked.iter().map(|&(k, _, _)| m.marker_body[k]).collect::<Vec<_>>(),
        "up": r.trajectories.up,
    })
    .to_string()
}
