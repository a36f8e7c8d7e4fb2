//! Result files users expect: OpenSim `.mot`/`.sto`, `.trc`, CSV, the JSON summary and the
//! reconstruction bundle (`METHOD.md` §7).

use crate::c3d::{C3dError, Points};
use crate::signal::{SampleState, Trajectories};
use std::io::{self, Write};

/// `x` with `decimals` (≤ 9) digits after the point, as `format!("{x:.decimals$}")` writes
/// it, without the standard library's exact (big-number) path that dominates writing the
/// result files: the value scaled by 10^decimals and rounded in double precision (exact
/// to 0.001 of the last digit: a value that close to a half-way case may round the other
/// way). Values whose scaled magnitude reaches 9e12, and non-finite ones, use the standard
/// formatting.
#[derive(Clone, Copy)]
pub struct Fixed(pub f64, pub usize);

impl std::fmt::Display for Fixed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        const POW: [u64; 10] = [
            1,
            10,
            100,
            1_000,
            10_000,
            100_000,
            1_000_000,
            10_000_000,
            100_000_000,
            1_000_000_000,
        ];
        let Fixed(x, d) = *self;
        // Below 2^53 / 1000 the scaled product is within 0.001 of the exact one.
        if d > 9 || !x.is_finite() || x.abs() * POW[d] as f64 >= 9e12 {
            return write!(f, "{x:.d$}");
        }
        let v = (x.abs() * POW[d] as f64).round_ties_even() as u64;
        // Digits, last first: the fraction (zero-padded to d), the point, the integer part.
        let mut buf = [0u8; 32];
        let mut i = buf.len();
        let (mut int, mut frac) = (v / POW[d], v % POW[d]);
        for _ in 0..d {
            i -= 1;
            buf[i] = b'0' + (frac % 10) as u8;
            frac /= 10;
        }
        if d > 0 {
            i -= 1;
            buf[i] = b'.';
        }
        loop {
            i -= 1;
            buf[i] = b'0' + (int % 10) as u8;
            int /= 10;
            if int == 0 {
                break;
            }
        }
        if x.is_sign_negative() {
            i -= 1;
            buf[i] = b'-';
        }
        // Only ASCII digits, '.' and '-' were written.
        f.write_str(std::str::from_utf8(&buf[i..]).unwrap_or("NaN"))
    }
}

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

use crate::model::{ball_angle_rates, ball_angles, BallCoordinate, JointKind, Model};
use crate::reconstruct::Reconstruction;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// Names of every qpos coordinate in order: `<joint>` for hinges, `<joint>_<k>` for the
/// components of free and ball joints (`qpos.csv`'s columns).
pub fn qpos_names(model: &Model) -> Vec<String> {
    joint_component_names(model, |kind| kind.sizes().0)
}

/// `<joint>` per hinge, `<joint>_0` … `<joint>_{n−1}` for the other joints, `n` = `size(kind)`.
fn joint_component_names(model: &Model, size: impl Fn(JointKind) -> usize) -> Vec<String> {
    let mut out = Vec::new();
    for b in 0..model.nbody {
        let name = &model.joint_name[b];
        match model.joint_kind[b] {
            JointKind::Hinge => out.push(name.clone()),
            kind => out.extend((0..size(kind)).map(|k| format!("{name}_{k}"))),
        }
    }
    out
}

/// A `time` column, then `names`, one row per frame (9 decimals).
fn write_coordinate_rows(
    names: &[String],
    time: &[f64],
    rows: &[Vec<f64>],
    out: &mut impl Write,
) -> io::Result<()> {
    writeln!(out, "time,{}", names.join(","))?;
    for (t, v) in time.iter().zip(rows) {
        let row: Vec<String> = v.iter().map(|x| Fixed(*x, 9).to_string()).collect();
        writeln!(out, "{},{}", Fixed(*t, 6), row.join(","))?;
    }
    Ok(())
}

/// `qpos.csv`: `time` then every qpos coordinate (MuJoCo layout of `model.xml`).
pub fn write_qpos_csv(r: &Reconstruction, out: &mut impl Write) -> io::Result<()> {
    write_coordinate_rows(&qpos_names(&r.model), &r.time, &r.qpos, out)
}

/// Names of every degree of freedom in order (qvel, qacc and generalised forces): `<joint>`
/// for hinges, `<joint>_<k>` for the free joint's six (linear velocity along the world axes,
/// then angular velocity in the pelvis' frame) and a ball joint's three (angular velocity in
/// its child's frame), as MuJoCo orders them for `model.xml`.
pub fn dof_names(model: &Model) -> Vec<String> {
    joint_component_names(model, |kind| kind.sizes().1)
}

/// Which per-DOF quantity [`write_dof_csv`] writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DofQuantity {
    /// `qvel.csv`: q̇ (rad/s, m/s).
    Velocity,
    /// `qacc.csv`: q̈ (rad/s², m/s²).
    Acceleration,
    /// `qfrc_applied.csv`: Γ, the generalised forces the controller applied (N·m; the root's
    /// residual forces N along the world axes, then its moments N·m in the pelvis' frame).
    Force,
}

/// `qvel.csv`, `qacc.csv` or `qfrc_applied.csv`: `time` then every DOF of `model.xml`
/// ([`dof_names`]), per frame: the state the frame starts with and its first control step's
/// q̈ and Γ, so that in MuJoCo `mj_inverse` of (qpos, qvel, qacc) equals qfrc_applied plus the
/// ground reactions of `grf.mot` on the feet (`tests/mujoco/check_reconstruction.py`).
pub fn write_dof_csv(
    r: &Reconstruction,
    what: DofQuantity,
    out: &mut impl Write,
) -> io::Result<()> {
    let rows = match what {
        DofQuantity::Velocity => &r.qvel,
        DofQuantity::Acceleration => &r.qacc,
        DofQuantity::Force => &r.torque,
    };
    write_coordinate_rows(&dof_names(&r.model), &r.time, rows, out)
}

/// The rotation taking the model's frame (Y up, OpenSim's ground convention) to the lab.
fn lab_from_opensim(up: [f64; 3]) -> UnitQuaternion<f64> {
    UnitQuaternion::rotation_between(&Vector3::y(), &Vector3::from(up)).unwrap_or_else(|| {
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    })
}

/// The pelvis' columns in `joint_angles.mot`: its rotations, then its translations.
const PELVIS_ANGLES: [&str; 6] = [
    "pelvis_tilt",
    "pelvis_list",
    "pelvis_rotation",
    "pelvis_tx",
    "pelvis_ty",
    "pelvis_tz",
];

/// Body `b`'s joint's columns in `joint_angles.mot` (OpenSim coordinate names; a ball joint
/// without three named coordinates has none).
pub fn joint_angle_names(model: &Model, b: usize) -> Vec<String> {
    match model.joint_kind[b] {
        JointKind::Free => PELVIS_ANGLES.map(String::from).to_vec(),
        JointKind::Ball if model.ball_coordinates[b].len() == 3 => model.ball_coordinates[b]
            .iter()
            .map(|c| c.name.clone())
            .collect(),
        JointKind::Ball => Vec::new(),
        JointKind::Hinge => vec![model.joint_name[b].clone()],
    }
}

/// Body `b`'s joint's columns in `joint_torques.sto` ([`torque_names`]).
pub fn joint_torque_names(model: &Model, b: usize) -> Vec<String> {
    let n = &model.joint_name[b];
    match model.joint_kind[b] {
        JointKind::Free => ["Fx_force", "Fy_force", "Fz_force"]
            .into_iter()
            .chain(["Mx_moment", "My_moment", "Mz_moment"])
            .map(|a| format!("{n}_{a}"))
            .collect(),
        JointKind::Ball => ["x", "y", "z"].map(|a| format!("{n}_{a}_moment")).to_vec(),
        JointKind::Hinge => vec![format!("{n}_moment")],
    }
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
        names.extend(joint_angle_names(model, b));
        match model.joint_kind[b] {
            JointKind::Free => {
                // Pelvis in OpenSim's ground (Y up): tilt (Z), list (X), rotation (Y), then
                // translations.
                let r = lab.inverse() * quat(&q[a + 3..a + 7]);
                let c = r.into_inner().coords;
                let e = ball_angles(&pelvis_coordinates(), [c.w, c.x, c.y, c.z]);
                let p = lab.inverse() * Vector3::new(q[a], q[a + 1], q[a + 2]);
                values.extend(e.map(f64::to_degrees));
                values.extend([p.x, p.y, p.z]);
            }
            JointKind::Ball => {
                let coords = &model.ball_coordinates[b];
                if coords.len() == 3 {
                    let e = ball_angles(coords, [q[a], q[a + 1], q[a + 2], q[a + 3]]);
                    values.extend(e.map(f64::to_degrees));
                }
            }
            JointKind::Hinge => values.push(q[a].to_degrees()),
        }
    }
}

/// Joint angles frame by frame, as [`joint_angles`] gives them (OpenSim coordinate names;
/// deg, pelvis translations m): each row continues the one before it, a Tait–Bryan angle
/// leaving ±180° going on past it instead of jumping by a turn. For rows made while a run
/// goes on (the page's streamed frames), identical to the finished run's.
#[derive(Debug, Clone)]
pub struct JointAngleRows {
    lab: UnitQuaternion<f64>,
    names: Vec<String>,
    row: Vec<f64>,
}

impl JointAngleRows {
    /// Rows for a trial whose up axis (lab) is `up`.
    pub fn new(up: [f64; 3]) -> Self {
        JointAngleRows {
            lab: lab_from_opensim(up),
            names: Vec::new(),
            row: Vec::new(),
        }
    }

    /// The columns' names (empty before the first row).
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// The next frame's row, from its coordinates `q` of `model`.
    pub fn next(&mut self, model: &Model, q: &[f64]) -> &[f64] {
        let mut values = Vec::with_capacity(self.row.len());
        angles(model, q, &self.lab, &mut self.names, &mut values);
        // Continued from the row before (none before the first: `row` is empty then).
        if values.len() == self.row.len() {
            for (k, v) in values.iter_mut().enumerate() {
                let prev = self.row[k];
                if !matches!(
                    self.names[k].as_str(),
                    "pelvis_tx" | "pelvis_ty" | "pelvis_tz"
                ) && v.is_finite()
                    && prev.is_finite()
                {
                    *v -= 360.0 * ((*v - prev) / 360.0).round();
                }
            }
        }
        self.row = values;
        &self.row
    }
}

/// Joint angles per frame, named like OpenSim coordinates (deg; pelvis translations m):
/// (names, rows). Each angle is continuous over the frames (unwrapped past ±180°).
pub fn joint_angles(r: &Reconstruction) -> (Vec<String>, Vec<Vec<f64>>) {
    let mut rows = JointAngleRows::new(r.trajectories.up);
    let values: Vec<Vec<f64>> = r
        .qpos
        .iter()
        .map(|q| rows.next(&r.model, q).to_vec())
        .collect();
    (rows.names, values)
}

/// The pelvis's reported rotation: tilt (Z), list (X), rotation (Y) of OpenSim's ground.
fn pelvis_coordinates() -> [BallCoordinate; 3] {
    [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]].map(|axis| BallCoordinate {
        name: String::new(),
        axis,
        range: [0.0; 2],
    })
}

/// The time derivatives of [`angles`]' columns for one frame, in the same order: velocities
/// (deg/s; pelvis translations m/s) and accelerations (deg/s², m/s²), from q, q̇ and q̈
/// exactly (the Tait–Bryan rate equations, [`ball_angle_rates`]) rather than by
/// differentiating the sampled angles.
fn angle_rates(
    model: &Model,
    q: &[f64],
    qvel: &[f64],
    qacc: &[f64],
    lab: &UnitQuaternion<f64>,
    vel: &mut Vec<f64>,
    acc: &mut Vec<f64>,
) {
    vel.clear();
    acc.clear();
    let v3 = |v: &[f64]| [v[0], v[1], v[2]];
    for b in 0..model.nbody {
        let (a, d) = (model.qpos_adr[b], model.dof_adr[b]);
        match model.joint_kind[b] {
            JointKind::Free => {
                // The constant lab rotation leaves the child-frame ω unchanged.
                let r = lab.inverse()
                    * UnitQuaternion::from_quaternion(Quaternion::new(
                        q[a + 3],
                        q[a + 4],
                        q[a + 5],
                        q[a + 6],
                    ));
                let c = r.into_inner().coords;
                let (w, wd) = ball_angle_rates(
                    &pelvis_coordinates(),
                    [c.w, c.x, c.y, c.z],
                    v3(&qvel[d + 3..]),
                    v3(&qacc[d + 3..]),
                );
                vel.extend(w.map(f64::to_degrees));
                acc.extend(wd.map(f64::to_degrees));
                let (lv, la) = (
                    lab.inverse() * Vector3::from(v3(&qvel[d..])),
                    lab.inverse() * Vector3::from(v3(&qacc[d..])),
                );
                vel.extend(lv.iter());
                acc.extend(la.iter());
            }
            JointKind::Ball => {
                let coords = &model.ball_coordinates[b];
                if coords.len() == 3 {
                    let (w, wd) = ball_angle_rates(
                        coords,
                        [q[a], q[a + 1], q[a + 2], q[a + 3]],
                        v3(&qvel[d..]),
                        v3(&qacc[d..]),
                    );
                    vel.extend(w.map(f64::to_degrees));
                    acc.extend(wd.map(f64::to_degrees));
                }
            }
            JointKind::Hinge => {
                vel.push(qvel[d].to_degrees());
                acc.push(qacc[d].to_degrees());
            }
        }
    }
}

/// Joint angle velocities and accelerations per frame, columns as [`joint_angles`]:
/// (names, velocity rows in deg/s, acceleration rows in deg/s²; pelvis translations m/s,
/// m/s²). NaN where a ball joint is at gimbal lock.
pub fn joint_angle_rates(r: &Reconstruction) -> (Vec<String>, Vec<Vec<f64>>, Vec<Vec<f64>>) {
    let lab = lab_from_opensim(r.trajectories.up);
    let names = joint_angles_names(r);
    let (mut v, mut a) = (Vec::new(), Vec::new());
    let (mut vel, mut acc) = (
        Vec::with_capacity(r.qpos.len()),
        Vec::with_capacity(r.qpos.len()),
    );
    for f in 0..r.qpos.len() {
        angle_rates(
            &r.model, &r.qpos[f], &r.qvel[f], &r.qacc[f], &lab, &mut v, &mut a,
        );
        vel.push(v.clone());
        acc.push(a.clone());
    }
    (names, vel, acc)
}

fn joint_angles_names(r: &Reconstruction) -> Vec<String> {
    let lab = lab_from_opensim(r.trajectories.up);
    let (mut names, mut values) = (Vec::new(), Vec::new());
    if let Some(q) = r.qpos.first() {
        angles(&r.model, q, &lab, &mut names, &mut values);
    }
    names
}

/// `joint_velocities.mot` and `joint_accelerations.mot` (OpenSim storage in degrees, like
/// `joint_angles.mot`; the time derivatives of its columns).
pub fn write_rates_mot(
    r: &Reconstruction,
    accelerations: bool,
    out: &mut impl Write,
) -> io::Result<()> {
    let (names, vel, acc) = joint_angle_rates(r);
    let rows = if accelerations { acc } else { vel };
    let title = if accelerations {
        "Accelerations"
    } else {
        "Speeds"
    };
    storage_header(out, title, rows.len(), names.len() + 1, true)?;
    writeln!(out, "time\t{}", names.join("\t"))?;
    for (t, row) in r.time.iter().zip(&rows) {
        let v: Vec<String> = row.iter().map(|x| Fixed(*x, 6).to_string()).collect();
        writeln!(out, "{}\t{}", Fixed(*t, 6), v.join("\t"))?;
    }
    Ok(())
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
        let v: Vec<String> = row.iter().map(|x| Fixed(*x, 6).to_string()).collect();
        writeln!(out, "{}\t{}", Fixed(*t, 6), v.join("\t"))?;
    }
    Ok(())
}

/// Generalised-force column names: hinge `<coordinate>_moment`; ball `<joint>_<x|y|z>_moment`
/// (about the child frame's axes); the root's residual `pelvis_F<x|y|z>_force` (lab axes, N)
/// and `pelvis_M<x|y|z>_moment` (pelvis axes, N·m).
pub fn torque_names(model: &Model) -> Vec<String> {
    (0..model.nbody)
        .flat_map(|b| joint_torque_names(model, b))
        .collect()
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
        let v: Vec<String> = row.iter().map(|x| Fixed(*x, 6).to_string()).collect();
        writeln!(out, "{}\t{}", Fixed(*t, 6), v.join("\t"))?;
    }
    Ok(())
}

/// The side letter (`l`, `r`) of a foot body (`calcaneus_l`), else its name.
fn foot_side(r: &Reconstruction, body: usize) -> String {
    let name = &r.model.body_name[body];
    match name.rsplit('_').next() {
        Some(s @ ("l" | "r")) => s.to_string(),
        _ => name.clone(),
    }
}

/// `grf.mot`: the ground reactions applied to the feet (OpenSim's external-loads layout,
/// lab axes as `markers.trc`; N, m, N·m): per foot `ground_force_<s>_vx|vy|vz` (the force),
/// `ground_force_<s>_px|py|pz` (its centre of pressure) and `ground_torque_<s>_x|y|z` (the free
/// moment, about the vertical), `<s>` the foot's side (`l`, `r`), summed over the plates under
/// it. Where the vertical force is under 20 N the centre of pressure is held at its nearest
/// defined value in the same contact; with no load, every column is 0. Header only (the
/// time column) where the model has no loaded foot.
pub fn write_grf_mot(r: &Reconstruction, out: &mut impl Write) -> io::Result<()> {
    let g = &r.ground;
    let frames = r.time.len();
    let sides: Vec<String> = g.feet.iter().map(|&b| foot_side(r, b)).collect();
    let mut names = Vec::new();
    for s in &sides {
        for (what, axes) in [
            ("ground_force", ["vx", "vy", "vz"]),
            ("ground_force", ["px", "py", "pz"]),
            ("ground_torque", ["x", "y", "z"]),
        ] {
            names.extend(axes.iter().map(|a| format!("{what}_{s}_{a}")));
        }
    }
    storage_header(out, "GroundReactions", frames, names.len() + 1, false)?;
    writeln!(out, "time	{}", names.join("	"))?;
    // Each foot's centre of pressure with the under-20 N frames of a contact held at the
    // nearest defined one (a frame with no force at all ends a contact).
    let cops: Vec<Vec<[f64; 3]>> = (0..g.feet.len())
        .map(|k| {
            let load = |f: usize| g.loads.get(f).and_then(|l| l.get(k));
            let loaded = |f: usize| load(f).is_some_and(|l| l.force.iter().any(|v| *v != 0.0));
            let mut cop: Vec<Option<[f64; 3]>> =
                (0..frames).map(|f| load(f).and_then(|l| l.cop)).collect();
            for order in [false, true] {
                let mut held: Option<[f64; 3]> = None;
                let idx: Vec<usize> = if order {
                    (0..frames).rev().collect()
                } else {
                    (0..frames).collect()
                };
                for f in idx {
                    if !loaded(f) {
                        held = None;
                    } else if let Some(p) = cop[f] {
                        held = Some(p);
                    } else {
                        cop[f] = held;
                    }
                }
            }
            cop.into_iter().map(|p| p.unwrap_or([0.0; 3])).collect()
        })
        .collect();
    for (f, t) in r.time.iter().enumerate() {
        let mut row = format!("{}", Fixed(*t, 6));
        for (k, cop) in cops.iter().enumerate() {
            let l = g.loads.get(f).and_then(|l| l.get(k));
            let force = l.map_or([0.0; 3], |l| l.force);
            let torque = l.map_or(0.0, |l| l.free_moment);
            let up = r.trajectories.up;
            for v in force
                .iter()
                .chain(&cop[f])
                .chain(&up.map(|u| u * torque + 0.0))
            {
                row.push('\t');
                row.push_str(&Fixed(*v, 6).to_string());
            }
        }
        writeln!(out, "{row}")?;
    }
    Ok(())
}

/// `external_loads.xml`: OpenSim's `ExternalLoads` for `grf.mot`, one `ExternalForce` per foot
/// applied to the OpenSim gait models' foot body (`calcn_l`, `calcn_r`), force and point
/// expressed in ground. OpenSim's inverse dynamics then takes the loads this reconstruction
/// applied (the lab axes of `markers.trc`: rotate both alike for a Y-up model).
pub fn write_external_loads_xml(r: &Reconstruction, out: &mut impl Write) -> io::Result<()> {
    writeln!(out, r#"<?xml version="1.0" encoding="UTF-8" ?>"#)?;
    writeln!(out, r#"<OpenSimDocument Version="40000">"#)?;
    writeln!(
        out,
        r#"  <ExternalLoads name="markerspace_ground_reactions">"#
    )?;
    writeln!(out, "    <objects>")?;
    for &b in &r.ground.feet {
        let s = foot_side(r, b);
        writeln!(out, r#"      <ExternalForce name="ground_reaction_{s}">"#)?;
        writeln!(out, "        <applied_to_body>calcn_{s}</applied_to_body>")?;
        writeln!(
            out,
            "        <force_expressed_in_body>ground</force_expressed_in_body>"
        )?;
        writeln!(
            out,
            "        <point_expressed_in_body>ground</point_expressed_in_body>"
        )?;
        writeln!(
            out,
            "        <force_identifier>ground_force_{s}_v</force_identifier>"
        )?;
        writeln!(
            out,
            "        <point_identifier>ground_force_{s}_p</point_identifier>"
        )?;
        writeln!(
            out,
            "        <torque_identifier>ground_torque_{s}_</torque_identifier>"
        )?;
        writeln!(
            out,
            "        <data_source_name>GroundReactions</data_source_name>"
        )?;
        writeln!(out, "      </ExternalForce>")?;
    }
    writeln!(out, "    </objects>")?;
    writeln!(out, "    <groups />")?;
    writeln!(out, "    <datafile>grf.mot</datafile>")?;
    writeln!(out, "  </ExternalLoads>")?;
    writeln!(out, "</OpenSimDocument>")
}

/// `gait_cycles.csv`: every joint angle (deg; pelvis translations m) and torque (N·m; the
/// root's residual forces N) over each stride of the trial's gait events
/// ([`crate::reconstruct::cycles`]), at 0, 1, …, 100 % of it — the clinical gait plot's
/// curves. Columns `side,cycle,start_s,percent`, then `joint_angles.mot`'s and
/// `joint_torques.sto`'s; a side's cycles numbered from 1. Header only where the trial has
/// no stride.
pub fn write_gait_cycles_csv(r: &Reconstruction, out: &mut impl Write) -> io::Result<()> {
    use crate::reconstruct::cycles::{normalise_to_cycle, CYCLE_POINTS};
    let (angle_names, angle_rows) = joint_angles(r);
    let torque_names = torque_names(&r.model);
    writeln!(
        out,
        "side,cycle,start_s,percent,{},{}",
        angle_names.join(","),
        torque_names.join(",")
    )?;
    let t_first = r.time.first().copied().unwrap_or(0.0);
    let column =
        |rows: &[Vec<f64>], k: usize| -> Vec<f64> { rows.iter().map(|row| row[k]).collect() };
    let mut count = std::collections::BTreeMap::new();
    for c in &r.summary.gait_cycles {
        let n = count.entry(c.side.as_str()).or_insert(0);
        *n += 1;
        let curves: Vec<Vec<f64>> = (0..angle_names.len())
            .map(|k| column(&angle_rows, k))
            .chain((0..torque_names.len()).map(|k| column(&r.torque, k)))
            .map(|v| normalise_to_cycle(&v, t_first, r.rate, c))
            .collect();
        for p in 0..CYCLE_POINTS {
            let v: Vec<String> = curves.iter().map(|c| Fixed(c[p], 6).to_string()).collect();
            writeln!(
                out,
                "{},{n},{},{p},{}",
                c.side,
                Fixed(c.start_s, 6),
                v.join(",")
            )?;
        }
    }
    Ok(())
}

/// Joint power names and the DOFs each sums: every joint but the root, `<joint>_power`.
pub fn power_names(model: &Model) -> Vec<(String, std::ops::Range<usize>)> {
    (0..model.nbody)
        .filter(|&b| model.joint_kind[b] != JointKind::Free)
        .map(|b| {
            let d = model.dof_adr[b];
            (
                format!("{}_power", model.joint_name[b]),
                d..d + model.joint_kind[b].sizes().1,
            )
        })
        .collect()
}

/// `joint_powers.sto` (W): each joint's power Γᵀ q̇ over its DOFs (a ball joint's three
/// together), positive where the joint's torque does work on the motion (concentric),
/// negative where it absorbs it — what clinical gait reports plot (Plug-in Gait's
/// `…Power`, there per kilogram).
pub fn write_powers_sto(r: &Reconstruction, out: &mut impl Write) -> io::Result<()> {
    let (names, rows) = joint_powers(r);
    storage_header(out, "Joint powers", rows.len(), names.len() + 1, false)?;
    writeln!(out, "time\t{}", names.join("\t"))?;
    for (t, row) in r.time.iter().zip(&rows) {
        let v: Vec<String> = row.iter().map(|p| Fixed(*p, 6).to_string()).collect();
        writeln!(out, "{}\t{}", Fixed(*t, 6), v.join("\t"))?;
    }
    Ok(())
}

/// Each joint's power Γᵀ q̇ per frame (W), with `joint_powers.sto`'s column names.
pub fn joint_powers(r: &Reconstruction) -> (Vec<String>, Vec<Vec<f64>>) {
    let joints = power_names(&r.model);
    let rows = r
        .torque
        .iter()
        .zip(&r.qvel)
        .map(|(tau, qd)| power_row(&joints, tau, qd).collect())
        .collect();
    (joints.into_iter().map(|(n, _)| n).collect(), rows)
}

/// One frame's joint powers (W) for `joints` ([`power_names`]): Γᵀ q̇ over each joint's DOFs.
pub fn power_row<'a>(
    joints: &'a [(String, std::ops::Range<usize>)],
    tau: &'a [f64],
    qvel: &'a [f64],
) -> impl Iterator<Item = f64> + 'a {
    joints
        .iter()
        .map(|(_, dofs)| dofs.clone().map(|d| tau[d] * qvel[d]).sum())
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
    // As OpenSim's own TRC writer lays it out: each name over its three columns (the name,
    // then two empty), the X/Y/Z line, an empty line, then the data — a reader that takes the
    // names by position, or skips six lines, finds them where they belong.
    let header: Vec<String> = names.iter().map(|n| format!("{n}\t\t\t")).collect();
    writeln!(out, "Frame#\tTime\t{}", header.join(""))?;
    let sub: Vec<String> = (1..=names.len())
        .map(|i| format!("X{i}\tY{i}\tZ{i}"))
        .collect();
    writeln!(out, "\t\t{}", sub.join("\t"))?;
    writeln!(out)?;
    let n = t.count();
    for f in 0..frames {
        let mut row = format!("{}\t{}", r.first_frame as usize + f, Fixed(r.time[f], 6));
        for &(_, p) in &tracked {
            if t.is_valid(f, p) {
                let x = t.pos[f * n + p];
                push_mm(&mut row, x);
            } else {
                row.push_str("\t\t\t");
            }
        }
        for &(m, _) in &tracked {
            let x = r.marker_pos[f][m];
            push_mm(&mut row, [x[0], x[1], x[2]]);
        }
        writeln!(out, "{row}")?;
    }
    Ok(())
}

/// Append a position in m as three tab-led mm columns with 4 decimals.
fn push_mm(row: &mut String, x: [f64; 3]) {
    use std::fmt::Write as _;
    for v in x {
        let _ = write!(row, "\t{}", Fixed(v * 1e3, 4));
    }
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
        write!(out, "{}", Fixed(*t, 6))?;
        for p in bodies {
            write!(
                out,
                ",{},{},{}",
                Fixed(p[0], 6),
                Fixed(p[1], 6),
                Fixed(p[2], 6)
            )?;
        }
        writeln!(out)?;
    }
    Ok(())
}

/// `<trial>_results.c3d`: the trial's own file — every point, analog channel, force platform,
/// event and parameter as read — with the reconstruction added as points, the way Plug-in
/// Gait stores its outputs, so Vicon Nexus/Polygon, Mokka, Visual3D or ezc3d read them next
/// to the markers:
/// - `<marker>_model`: each tracked model marker (the file's point units);
/// - `<joint>_angles` (POINT:ANGLES, deg): a ball joint's three coordinates in its order
///   (flexion, ad/abduction, rotation), a hinge's angle in X; `pelvis_angles` the pelvis'
///   tilt, list and rotation in OpenSim's ground;
/// - `<joint>_moment` (POINT:MOMENTS, N·mm as Plug-in Gait; about the child frame's axes, a
///   hinge's in X), `pelvis_residual_moment`, and `pelvis_residual_force` (POINT:FORCES, N);
/// - `<joint>_power` (POINT:POWERS, W): the joint's power Γᵀ q̇ in Z, as Plug-in Gait keeps
///   its total there.
///
/// Frames outside the reconstructed span are invalid (residual −1). Written as float storage
/// on an Intel processor (`c3d::write`). Fails if the trial is not the one reconstructed
/// (another rate, or frames that do not cover the results).
pub fn write_results_c3d(r: &Reconstruction, trial: &crate::c3d::C3d) -> Result<Vec<u8>, String> {
    let src = &trial.points;
    let n_src = src.count();
    let frames = src.frames;
    if (src.rate - r.rate).abs() > 1e-6 * r.rate.max(1.0) {
        return Err(format!(
            "the trial's points run at {} Hz, the reconstruction at {} Hz",
            src.rate, r.rate
        ));
    }
    let offset = i64::from(r.first_frame) - i64::from(src.first_frame);
    if offset < 0 || offset as usize + r.qpos.len() > frames {
        return Err(format!(
            "the reconstruction's frames {}–{} are not all in the trial's {}–{}",
            r.first_frame,
            r.first_frame as usize + r.qpos.len().saturating_sub(1),
            src.first_frame,
            src.first_frame as usize + frames.saturating_sub(1)
        ));
    }
    let offset = offset as usize;
    if src.xyz.len() != frames * n_src || src.residual.len() != frames * n_src {
        return Err("the trial's point samples do not match its frames and labels".into());
    }
    // Moments in N·mm as Plug-in Gait writes them, or in the unit the file already names.
    let moment_unit = trial
        .strings("POINT", "MOMENT_UNITS")
        .first()
        .map(|u| u.trim().to_string())
        .unwrap_or_else(|| "Nmm".to_string());
    let per_nm = match moment_unit.to_ascii_lowercase().as_str() {
        "nm" | "n.m" | "n m" => 1.0,
        _ => 1000.0,
    };
    let unit = match src.units.to_ascii_lowercase().as_str() {
        "m" => 1.0,
        "cm" => 100.0,
        _ => 1000.0,
    };
    let m = &r.model;
    // The added points: label, kind, and per result frame its three values.
    type Series = Vec<[f64; 3]>;
    let mut added: Vec<(String, &str, Series)> = Vec::new();
    for &(mk, _, _) in &r.tracked {
        let s: Series = r
            .marker_pos
            .iter()
            .map(|p| {
                let x = p[mk];
                [x[0] * unit, x[1] * unit, x[2] * unit]
            })
            .collect();
        added.push((format!("{}_model", m.marker_name[mk]), "", s));
    }
    let (names, rows) = joint_angles(r);
    let col = |n: &str| names.iter().position(|x| x == n);
    let pick = |cols: &[Option<usize>]| -> Series {
        rows.iter()
            .map(|row| {
                std::array::from_fn(|k| cols.get(k).copied().flatten().map_or(0.0, |c| row[c]))
            })
            .collect()
    };
    let torque = |dofs: &[usize], scale: f64| -> Series {
        r.torque
            .iter()
            .map(|t| std::array::from_fn(|k| dofs.get(k).map_or(0.0, |&d| t[d] * scale)))
            .collect()
    };
    for b in 0..m.nbody {
        let j = &m.joint_name[b];
        let d = m.dof_adr[b];
        match m.joint_kind[b] {
            JointKind::Free => {
                let cols = ["pelvis_tilt", "pelvis_list", "pelvis_rotation"].map(col);
                added.push((format!("{j}_angles"), "ANGLES", pick(&cols)));
                added.push((
                    format!("{j}_residual_force"),
                    "FORCES",
                    torque(&[d, d + 1, d + 2], 1.0),
                ));
                added.push((
                    format!("{j}_residual_moment"),
                    "MOMENTS",
                    torque(&[d + 3, d + 4, d + 5], per_nm),
                ));
                continue;
            }
            JointKind::Ball => {
                let cols: Vec<Option<usize>> =
                    m.ball_coordinates[b].iter().map(|c| col(&c.name)).collect();
                added.push((format!("{j}_angles"), "ANGLES", pick(&cols)));
                added.push((
                    format!("{j}_moment"),
                    "MOMENTS",
                    torque(&[d, d + 1, d + 2], per_nm),
                ));
            }
            JointKind::Hinge => {
                added.push((format!("{j}_angles"), "ANGLES", pick(&[col(j)])));
                added.push((format!("{j}_moment"), "MOMENTS", torque(&[d], per_nm)));
            }
        }
        let nd = m.joint_kind[b].sizes().1;
        let power: Series = r
            .torque
            .iter()
            .zip(&r.qvel)
            .map(|(t, v)| [0.0, 0.0, (d..d + nd).map(|k| t[k] * v[k]).sum()])
            .collect();
        added.push((format!("{j}_power"), "POWERS", power));
    }
    // Labels the file has already get a suffix rather than a duplicate.
    for a in &mut added {
        while src.labels.iter().any(|l| l.eq_ignore_ascii_case(&a.0)) {
            a.0.push_str("_ms");
        }
    }
    let n = n_src + added.len();
    let mut points = src.clone();
    points.labels.extend(added.iter().map(|a| a.0.clone()));
    points.descriptions.extend(added.iter().map(|a| match a.1 {
        "ANGLES" => "markerspace joint angles (deg)".to_string(),
        "MOMENTS" => "markerspace joint moment (POINT:MOMENT_UNITS)".to_string(),
        "FORCES" => "markerspace root residual force (N)".to_string(),
        "POWERS" => "markerspace joint power (W, in Z)".to_string(),
        _ => "markerspace model marker".to_string(),
    }));
    points.xyz = Vec::with_capacity(frames * n);
    points.residual = Vec::with_capacity(frames * n);
    points.cameras = Vec::with_capacity(frames * n);
    for f in 0..frames {
        let base = f * n_src;
        points.xyz.extend_from_slice(&src.xyz[base..base + n_src]);
        points
            .residual
            .extend_from_slice(&src.residual[base..base + n_src]);
        match src.cameras.get(base..base + n_src) {
            Some(c) => points.cameras.extend_from_slice(c),
            None => points.cameras.extend(std::iter::repeat_n(0, n_src)),
        }
        let k = f.checked_sub(offset).filter(|&k| k < r.qpos.len());
        for (_, _, s) in &added {
            match k.map(|k| s[k]).filter(|v| v.iter().all(|x| x.is_finite())) {
                Some(v) => {
                    points.xyz.push([v[0] as f32, v[1] as f32, v[2] as f32]);
                    points.residual.push(0.0);
                }
                None => {
                    points.xyz.push([0.0; 3]);
                    points.residual.push(-1.0);
                }
            }
            points.cameras.push(0);
        }
    }
    let mut out = trial.clone();
    out.points = points;
    for (kind, units, unit_name) in [
        ("ANGLES", "ANGLE_UNITS", "deg"),
        ("MOMENTS", "MOMENT_UNITS", "Nmm"),
        ("FORCES", "FORCE_UNITS", "N"),
        ("POWERS", "POWER_UNITS", "W"),
    ] {
        let mut list = trial.strings("POINT", kind);
        list.extend(added.iter().filter(|a| a.1 == kind).map(|a| a.0.clone()));
        out.parameters.set_strings("POINT", kind, &list);
        if trial.parameters.get("POINT", units).is_none() {
            out.parameters
                .set_strings("POINT", units, &[unit_name.to_string()]);
        }
    }
    crate::c3d::write(&out).map_err(|e| e.to_string())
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

#[cfg(test)]
mod tests {
    use super::Fixed;

    /// Against the standard formatting over values of every magnitude and sign, all decimal
    /// counts the files use: equal, except in the last digit where the scaled value is within
    /// rounding of a half-way case.
    #[test]
    fn fixed_formatting_matches_the_standard_library() {
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed
        };
        let (mut total, mut last_digit) = (0, 0);
        for _ in 0..200_000 {
            let m = (next() >> 11) as f64 / (1u64 << 53) as f64;
            let e = (next() % 16) as i32 - 9;
            let sign = if next() % 2 == 0 { 1.0 } else { -1.0 };
            let x = sign * m * 10f64.powi(e);
            for d in [0, 4, 6, 9] {
                let (ours, std) = (Fixed(x, d).to_string(), format!("{x:.d$}"));
                total += 1;
                if ours != std {
                    let (a, b): (f64, f64) = (ours.parse().unwrap(), std.parse().unwrap());
                    assert!(
                        (a - b).abs() <= 1.5 * 10f64.powi(-(d as i32)) && ours.len() == std.len(),
                        "{x:e} at {d}: {ours} vs {std}"
                    );
                    last_digit += 1;
                }
            }
        }
        assert!(
            last_digit * 10_000 < total,
            "{last_digit} of {total} differ"
        );
        for (x, d, s) in [
            (0.0, 6, "0.000000"),
            (-0.0, 2, "-0.00"),
            (-1e-9, 6, "-0.000000"),
            (2.5, 0, "2"),
            (1234.56789, 4, "1234.5679"),
            (f64::NAN, 3, "NaN"),
            (-f64::INFINITY, 3, "-inf"),
            (3e7, 2, "30000000.00"),
        ] {
            assert_eq!(Fixed(x, d).to_string(), s);
        }
    }
}
