//! Per-call cost (µs) of the rigid-body algorithms on the default model (44 DOF, 40 markers)
//! and the paper model (37 DOF): `cargo bench --bench dynamics`. Each figure includes the
//! kinematics the algorithm needs from (q, q̇), as Pinocchio's functions do.
//! `scripts/bench-dynamics.sh` runs this beside Pinocchio on the exported MJCF.

use markerspace::dynamics::{self, Data};
use markerspace::model::default::{generic, Subject, Variant};
use markerspace::model::Model;
use std::hint::black_box;
use std::time::Instant;

fn time(mut f: impl FnMut()) -> f64 {
    for _ in 0..200 {
        f();
    }
    let mut best = f64::MAX;
    for _ in 0..7 {
        let n = 2000;
        let t = Instant::now();
        for _ in 0..n {
            f();
        }
        best = best.min(t.elapsed().as_secs_f64() / n as f64 * 1e6);
    }
    best
}

fn main() {
    for v in [Variant::Default, Variant::Paper] {
        let m = Model::build(&generic(v, &Subject::default())).unwrap();
        let mut d = Data::new(&m);
        for (k, x) in d.qvel.iter_mut().enumerate() {
            *x = ((k * 7 % 5) as f64 - 2.0) * 0.3;
        }
        for b in 1..m.nbody {
            if m.joint_kind[b] == markerspace::model::JointKind::Hinge {
                d.qpos[m.qpos_adr[b]] = 0.2;
            }
        }
        let qacc = vec![0.1; m.nv];
        let rnea = time(|| {
            dynamics::kinematics(&m, &mut d);
            dynamics::velocities(&m, &mut d);
            dynamics::rnea(&m, &mut d, Some(black_box(&qacc)), true);
        });
        let crba = time(|| {
            dynamics::kinematics(&m, &mut d);
            dynamics::crba(&m, &mut d);
        });
        let crba_factor = time(|| {
            dynamics::kinematics(&m, &mut d);
            dynamics::crba(&m, &mut d);
            dynamics::factor_ltdl(&m, &mut d);
        });
        let jac = time(|| {
            dynamics::kinematics(&m, &mut d);
            dynamics::velocities(&m, &mut d);
            dynamics::marker_jacobians(&m, &mut d);
        });
        let fd = time(|| dynamics::forward_dynamics(&m, &mut d));
        black_box(&d.qacc);
        let _ = std::fs::create_dir_all("target");
        let _ = std::fs::write(
            format!(
                "target/bench-dynamics-{}.json",
                format!("{v:?}").to_lowercase()
            ),
            format!(r#"{{"rnea": {rnea}, "crba": {crba}, "jacobians": {jac}, "forward": {fd}}}"#),
        );

        println!(
            "{:8} nv {:2}, {} markers: RNEA {rnea:.2} µs | CRBA {crba:.2} µs, + LTDL {crba_factor:.2} µs | {} marker Jacobians + J̇q̇ {jac:.2} µs | forward dynamics {fd:.2} µs",
            format!("{v:?}"),
            m.nv,
            m.marker_name.len(),
            m.marker_name.len()
        );
    }
}
