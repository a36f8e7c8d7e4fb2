//! Cost of one prioritised control step (µs): the fast u-space law against the dense
//! reference (n × n projectors, eigen-decompositions), on the default and paper models with
//! every Plug-in Gait marker in the automatic hierarchy, and in one level:
//! `cargo bench --bench control`. (The whole pipeline: `markerspace bench`.)

use markerspace::control::dense::{marker_space_step_dense, DenseControlData};
use markerspace::control::hierarchy::assign_levels;
use markerspace::control::{marker_space_step, ControlData, ControlSettings, MarkerTarget};
use markerspace::dynamics::{self, Data};
use markerspace::model::default::{generic, Subject, Variant};
use markerspace::model::Model;
use std::hint::black_box;
use std::time::Instant;

fn time(iters: usize, mut f: impl FnMut()) -> f64 {
    for _ in 0..iters / 10 + 1 {
        f();
    }
    let mut best = f64::MAX;
    for _ in 0..5 {
        let t = Instant::now();
        for _ in 0..iters {
            f();
        }
        best = best.min(t.elapsed().as_secs_f64() / iters as f64 * 1e6);
    }
    best
}

fn main() {
    println!("model    hierarchy  DOF  rows  fast µs  dense µs  ratio");
    for v in [Variant::Default, Variant::Paper] {
        let m = Model::build(&generic(v, &Subject::default())).unwrap();
        let mut d = Data::new(&m);
        // A bent pose: every hinge and ball a little off zero.
        for (k, q) in d.qpos.iter_mut().enumerate().skip(7) {
            *q += 0.05 * ((k as f64) * 1.7).sin();
        }
        d.qpos[2] = 1.0;
        for b in 0..m.nbody {
            if m.joint_kind[b] == markerspace::model::JointKind::Ball {
                let a = m.qpos_adr[b];
                let n = d.qpos[a..a + 4].iter().map(|x| x * x).sum::<f64>().sqrt();
                d.qpos[a..a + 4].iter_mut().for_each(|x| *x /= n);
            }
        }
        for (k, w) in d.qvel.iter_mut().enumerate() {
            *w = 0.3 * ((k as f64) * 0.9).cos();
        }
        let q_ref = d.qpos.clone();
        dynamics::state_for_control(&m, &mut d);
        let all: Vec<usize> = (0..m.marker_name.len()).collect();
        for (name, levels) in [
            ("automatic", assign_levels(&m, &all)),
            ("one level", vec![all.clone()]),
        ] {
            let targets: Vec<Vec<MarkerTarget>> = levels
                .iter()
                .map(|l| {
                    l.iter()
                        .map(|&mk| {
                            let p = d.marker_pos[mk];
                            MarkerTarget {
                                marker: mk,
                                x: [
                                    [p.x + 0.005, p.y, p.z - 0.003],
                                    [0.1, 0.0, 0.0],
                                    [0.0, 0.0, 1.0],
                                ],
                            }
                        })
                        .collect()
                })
                .collect();
            let s = ControlSettings::default();
            let mut cd = ControlData::new(&m);
            let fast = time(2000, || {
                marker_space_step(&m, &d, &mut cd, &s, black_box(&targets), &q_ref);
                black_box(&cd.torque);
            });
            let mut dd = DenseControlData::new(&m);
            let dense = time(100, || {
                marker_space_step_dense(&m, &d, &mut dd, &s, black_box(&targets), &q_ref);
                black_box(&dd.torque);
            });
            println!(
                "{:8} {:10} {:4} {:5} {:8.1} {:9.1} {:6.1}×",
                format!("{v:?}").to_lowercase(),
                name,
                m.nv,
                3 * all.len(),
                fast,
                dense,
                dense / fast
            );
        }
    }
}
