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

/// One shared C3D file (`../shared/c3d/NAME`), read.
pub fn read_shared_c3d(name: &str) -> markerspace::c3d::C3d {
    let path = shared_dir().join("c3d").join(name);
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    markerspace::c3d::read(&bytes).unwrap_or_else(|e| panic!("{name}: {e}"))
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

/// A copy of `p` with one more point, `xyz(frame)` in the file's units.
pub fn with_point(
    p: &markerspace::c3d::Points,
    label: &str,
    xyz: impl Fn(usize) -> [f32; 3],
) -> markerspace::c3d::Points {
    let n = p.labels.len();
    let (mut pos, mut res) = (Vec::new(), Vec::new());
    for f in 0..p.frames {
        pos.extend_from_slice(&p.xyz[f * n..(f + 1) * n]);
        pos.push(xyz(f));
        res.extend_from_slice(&p.residual[f * n..(f + 1) * n]);
        res.push(1.0);
    }
    let mut labels = p.labels.clone();
    labels.push(label.to_string());
    let mut out =
        markerspace::c3d::Points::from_samples(labels, &p.units, p.rate, p.frames, pos, res);
    out.first_frame = p.first_frame;
    out
}

/// The synthetic subject's true static pose: `truth` (the model that made the capture)
/// fitted to the mean of each of its markers over the static trial `st`, which is exact, so
/// the fit is (asserted within 0.1 mm). Returns the posed data (kinematics current) and
/// each marker's mean position.
pub fn truth_static_pose(
    truth: &markerspace::model::Model,
    st: &markerspace::c3d::C3d,
) -> (
    markerspace::dynamics::Data,
    std::collections::BTreeMap<String, nalgebra::Vector3<f64>>,
) {
    use markerspace::dynamics::ik::{solve_pose, Target};
    use markerspace::dynamics::{kinematics, Data};
    use nalgebra::Vector3;
    let (traj, _) = markerspace::signal::condition(st, &Default::default()).unwrap();
    let n = traj.count();
    let targets: Vec<Target> = (0..truth.marker_name.len())
        .filter_map(|m| {
            let i = traj
                .labels
                .iter()
                .position(|l| *l == truth.marker_name[m])?;
            let mean = (0..traj.frames)
                .map(|f| Vector3::from(traj.pos[f * n + i]))
                .sum::<Vector3<f64>>()
                / traj.frames as f64;
            Some(Target {
                marker: m,
                position: mean,
                weight: 1.0,
            })
        })
        .collect();
    let means: std::collections::BTreeMap<String, Vector3<f64>> = targets
        .iter()
        .map(|t| (truth.marker_name[t.marker].clone(), t.position))
        .collect();
    let mut data = Data::new(truth);
    let (p, q) = markerspace::model::scale::root_pose_from_pelvis(|name| means.get(name).copied())
        .expect("pelvis markers");
    data.qpos[0..3].copy_from_slice(p.as_slice());
    data.qpos[3..7].copy_from_slice(&[q.w, q.i, q.j, q.k]);
    let fit = solve_pose(truth, &mut data, &targets, 200, 0.0);
    assert!(fit.rms < 1e-4, "truth pose fit {:.3} mm", fit.rms * 1e3);
    kinematics(truth, &mut data);
    (data, means)
}
