//! Cost of one prioritised control step (µs): the fast u-space law (forming its task
//! structure; and solving the structure formed, as a step between formations does) against
//! the dense reference (n × n projectors, eigen-decompositions), on the default and paper models with
//! every Plug-in Gait marker in the default hierarchy (the root first, then all others), in
//! the paper's rule's levels, and in one level; then the law's small dense kernels at the
//! sizes of the paper's rule's trunk levels (12, 16 and 20 rows on 24 columns):
//! `cargo bench --bench control`. (The whole pipeline: `markerspace bench`.)

use markerspace::control::dense::{marker_space_step_dense, DenseControlData};
use markerspace::control::hierarchy::{assign_levels, root_first_levels};
use markerspace::control::linalg::{
    cholesky_in_place, cholesky_solve, cholesky_solve_many, gemm, gemm_symmetric, Mat,
};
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
    println!("model    hierarchy            DOF  rows  fast µs  (solve only)  dense µs  ratio");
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
            ("root first (default)", root_first_levels(&m, &all)),
            ("paper's rule", assign_levels(&m, &all)),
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
            // The fast law forming its task structure at every step, and solving the one
            // formed (a step between formations: the same state again).
            let s = ControlSettings {
                refresh_m: 0.0,
                ..ControlSettings::default()
            };
            let two_rates = ControlSettings::default();
            let mut cd = ControlData::new(&m);
            let fast = time(2000, || {
                marker_space_step(&m, &d, &mut cd, &s, black_box(&targets), &q_ref);
                black_box(&cd.torque);
            });
            let solve = time(2000, || {
                marker_space_step(&m, &d, &mut cd, &two_rates, black_box(&targets), &q_ref);
                black_box(&cd.torque);
            });
            let mut dd = DenseControlData::new(&m);
            let dense = time(100, || {
                marker_space_step_dense(&m, &d, &mut dd, &s, black_box(&targets), &q_ref);
                black_box(&dd.torque);
            });
            println!(
                "{:8} {:20} {:4} {:5} {:8.1} {:13.1} {:9.1} {:6.1}×",
                format!("{v:?}").to_lowercase(),
                name,
                m.nv,
                3 * all.len(),
                fast,
                solve,
                dense,
                dense / fast
            );
        }
    }
    kernels();
}

/// The kernels at the trunk's sizes: µs per call and multiply-adds per ns.
fn kernels() {
    println!();
    println!("kernel                    µs    G multiply-adds/s");
    let val = |i: usize| ((i * 7919) % 1000) as f64 * 1e-3 - 0.5;
    let a: Vec<f64> = (0..2000).map(val).collect();
    let mut c = vec![0.0; 2000];
    let report = |name: String, madds: f64, us: f64| {
        println!("{name:24} {us:6.3}  {:6.2}", madds / us * 1e-3);
    };
    // The projections of a level by the one above (rows × 24 columns × the other's rows).
    for (m, k, p) in [(20, 24, 12), (16, 24, 20), (16, 20, 24)] {
        let us = time(20000, || {
            let (x, y) = (
                Mat {
                    data: black_box(&a),
                    stride: k,
                },
                Mat {
                    data: &a[500..],
                    stride: p,
                },
            );
            gemm(m, k, p, 1.0, x, y, &mut c, p, false);
            black_box(&c);
        });
        report(format!("product {m}×{k}×{p}"), (m * k * p) as f64, us);
    }
    for m in [12usize, 16, 20] {
        let us = time(20000, || {
            let (x, xt) = (
                Mat {
                    data: black_box(&a),
                    stride: 24,
                },
                Mat {
                    data: &a[500..],
                    stride: m,
                },
            );
            gemm_symmetric(m, 24, x, xt, &mut c, m);
            black_box(&c);
        });
        report(format!("Gram {m}×24"), (m * m * 24) as f64 / 2.0, us);
        // An SPD matrix of that size.
        let mut h = vec![0.0; m * m];
        for i in 0..m {
            for j in 0..m {
                h[i * m + j] = 0.1 * a[i * m + j] * a[j * m + i];
            }
            h[i * m + i] += m as f64;
        }
        let mut f = h.clone();
        let us = time(20000, || {
            f.copy_from_slice(black_box(&h));
            cholesky_in_place(&mut f, m);
            black_box(&f);
        });
        report(format!("Cholesky {m}"), (m * m * m) as f64 / 6.0, us);
        let mut w = vec![0.0; m * m];
        let us = time(20000, || {
            w.copy_from_slice(black_box(&h));
            cholesky_solve_many(&f, m, &mut w, m, m);
            black_box(&w);
        });
        report(format!("solve, {m} right sides"), (m * m * m) as f64, us);
        let mut x = vec![0.0; m];
        let us = time(20000, || {
            x.copy_from_slice(black_box(&a[..m]));
            cholesky_solve(&f, m, &mut x);
            black_box(&x);
        });
        report(format!("solve, one vector {m}"), (m * m) as f64, us);
    }
}
