//! Rigid-body algorithms: finite-difference checks of the marker Jacobians and bias
//! accelerations, inverse vs forward dynamics, the sparse LTDL solve against a dense one,
//! energy conservation of an unactuated free-floating fall, and no allocation in the
//! algorithms. (Agreement with MuJoCo is checked by `tests/mujoco/check_dynamics.py`.)

use markerspace::dynamics::{self, Data};
use markerspace::model::default::{generic, Subject, Variant};
use markerspace::model::{JointKind, Model};

mod common;

#[global_allocator]
static A: common::alloc::Counting = common::alloc::Counting;

fn model(v: Variant) -> Model {
    Model::build(&generic(v, &Subject::default())).unwrap()
}

/// A deterministic pseudo-random state.
fn random_state(m: &Model, d: &mut Data, seed: u64) {
    let mut s = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    let mut r = || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    for b in 0..m.nbody {
        let a = m.qpos_adr[b];
        let quat = |d: &mut Data, at: usize, r: &mut dyn FnMut() -> f64| {
            let q = [r(), r(), r(), r()];
            let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
            for (k, x) in q.iter().enumerate() {
                d.qpos[at + k] = x / n;
            }
        };
        match m.joint_kind[b] {
            JointKind::Free => {
                for k in 0..3 {
                    d.qpos[a + k] = r();
                }
                quat(d, a + 3, &mut r);
            }
            JointKind::Ball => quat(d, a, &mut r),
            JointKind::Hinge => d.qpos[a] = 1.5 * r(),
        }
    }
    for k in 0..m.nv {
        d.qvel[k] = 2.0 * r();
    }
}

#[test]
fn marker_jacobians_and_bias_accelerations_match_finite_differences() {
    for v in [Variant::Default, Variant::Paper] {
        let m = model(v);
        let mut d = Data::new(&m);
        random_state(&m, &mut d, 7);
        dynamics::kinematics(&m, &mut d);
        dynamics::velocities(&m, &mut d);
        dynamics::marker_jacobians(&m, &mut d);
        let (q0, v0) = (d.qpos.clone(), d.qvel.clone());
        let (jac, bias, x0) = (
            d.marker_jac.clone(),
            d.marker_bias.clone(),
            d.marker_pos.clone(),
        );
        let nv = m.nv;
        let h = 1e-6;
        let mut q = vec![0.0; m.nq];
        let mut worst_j: f64 = 0.0;
        for k in 0..nv {
            let mut e = vec![0.0; nv];
            e[k] = 1.0;
            dynamics::integrate_positions(&m, &q0, &e, h, &mut q);
            d.qpos.copy_from_slice(&q);
            dynamics::kinematics(&m, &mut d);
            let plus = d.marker_pos.clone();
            dynamics::integrate_positions(&m, &q0, &e, -h, &mut q);
            d.qpos.copy_from_slice(&q);
            dynamics::kinematics(&m, &mut d);
            for mk in 0..m.marker_name.len() {
                for a in 0..3 {
                    let fd = (plus[mk][a] - d.marker_pos[mk][a]) / (2.0 * h);
                    worst_j = worst_j.max((fd - jac[3 * nv * mk + a * nv + k]).abs());
                }
            }
        }
        assert!(
            worst_j < 1e-7,
            "{v:?}: Jacobian vs finite differences {worst_j:e}"
        );
        // J̇q̇: the marker acceleration along q(t) = q0 ⊕ v0 t (q̈ = 0), by central differences
        // of positions: x(t) ≈ x0 + J v0 t + ½ J̇q̇ t².
        let h = 1e-4;
        let mut at = |t: f64| {
            dynamics::integrate_positions(&m, &q0, &v0, t, &mut q);
            d.qpos.copy_from_slice(&q);
            dynamics::kinematics(&m, &mut d);
            d.marker_pos.clone()
        };
        let (p, n) = (at(h), at(-h));
        let mut worst_b: f64 = 0.0;
        for mk in 0..m.marker_name.len() {
            let fd = (p[mk] + n[mk] - 2.0 * x0[mk]) / (h * h);
            worst_b = worst_b.max((fd - bias[mk]).amax());
        }
        // q0 ⊕ v0·t keeps every qvel constant (body-frame ω for quaternions): q̈ = 0 exactly.
        assert!(
            worst_b < 2e-4,
            "{v:?}: bias acceleration vs finite differences {worst_b:e} m/s²"
        );
    }
}

#[test]
fn inverse_dynamics_inverts_forward_dynamics_and_ltdl_solves_like_dense() {
    let m = model(Variant::Default);
    let mut d = Data::new(&m);
    random_state(&m, &mut d, 11);
    for k in 0..m.nv {
        d.tau[k] = ((k * 37 % 11) as f64 - 5.0) * 3.0;
    }
    dynamics::forward_dynamics(&m, &mut d);
    let qacc = d.qacc.clone();
    dynamics::rnea(&m, &mut d, Some(&qacc), true);
    let worst = (0..m.nv)
        .map(|k| (d.qfrc_inverse[k] - d.tau[k]).abs())
        .fold(0.0, f64::max);
    assert!(
        worst < 1e-8,
        "RNEA(forward dynamics) differs from τ by {worst:e}"
    );
    // Dense check: A · qacc = τ − b.
    let nv = m.nv;
    for i in 0..nv {
        let s: f64 = (0..nv).map(|j| d.mass_matrix[i * nv + j] * qacc[j]).sum();
        assert!((s - (d.tau[i] - d.bias[i])).abs() < 1e-8);
    }
}

/// A(q) v by RNEA without velocities or gravity (`mass_times`) is the CRBA's mass matrix
/// times v, on both variants.
#[test]
fn the_mass_matrix_times_a_vector_by_rnea_is_the_crba_product() {
    for v in [Variant::Default, Variant::Paper] {
        let m = model(v);
        let mut d = Data::new(&m);
        let n = m.nv;
        for seed in [5, 23] {
            random_state(&m, &mut d, seed);
            dynamics::state_for_control(&m, &mut d);
            let x: Vec<f64> = (0..n).map(|k| ((k * 13 % 7) as f64 - 3.0) * 0.7).collect();
            let mut scratch = vec![Default::default(); m.nbody];
            let mut out = vec![0.0; n];
            dynamics::mass_times(&m, &d, &x, &mut scratch, &mut out);
            let scale = d.mass_matrix.iter().fold(0.0f64, |a, y| a.max(y.abs()));
            for (i, got) in out.iter().enumerate() {
                let want: f64 = (0..n).map(|j| d.mass_matrix[i * n + j] * x[j]).sum();
                assert!(
                    (got - want).abs() < 1e-12 * scale,
                    "{v:?} seed {seed}, DOF {i}: {got} against {want}"
                );
            }
        }
    }
}

/// The articulated-body form of the factor (D, and L[k][j] = l_k · S_j) is the LTDL factor
/// of the mass matrix the CRBA forms, on both variants and at several random states.
#[test]
fn the_articulated_factor_is_the_ltdl_factor_of_the_mass_matrix() {
    for v in [Variant::Default, Variant::Paper] {
        let m = model(v);
        let mut d = Data::new(&m);
        let n = m.nv;
        for seed in [3, 17, 29] {
            random_state(&m, &mut d, seed);
            dynamics::state_for_control(&m, &mut d);
            let mut worst = 0.0f64;
            for k in 0..n {
                let dk = d.qld[k * n + k];
                worst = worst.max((d.factor_d[k] - dk).abs() / dk);
                let mut j = m.dof_parent[k];
                while let Some(jj) = j {
                    let (w, s) = d.cdof[jj];
                    let l = &d.factor_l[k];
                    let ljk =
                        l[0] * w.x + l[1] * w.y + l[2] * w.z + l[3] * s.x + l[4] * s.y + l[5] * s.z;
                    // L scaled as it enters the solves (√(D_j / D_k)).
                    let scale = (d.qld[jj * n + jj] / dk).sqrt();
                    worst = worst.max((ljk - d.qld[k * n + jj]).abs() * scale);
                    j = m.dof_parent[jj];
                }
            }
            assert!(
                worst < 1e-9,
                "{v:?} seed {seed}: articulated factor off by {worst:e}"
            );
        }
    }
}

#[test]
fn an_unactuated_free_floating_fall_conserves_energy() {
    let m = model(Variant::Default);
    let mut d = Data::new(&m);
    random_state(&m, &mut d, 3);
    for v in d.qvel.iter_mut() {
        *v *= 0.5;
    }
    let energy = |d: &mut Data| {
        dynamics::kinematics(&m, d);
        dynamics::crba(&m, d);
        let (k, p) = dynamics::energy(&m, d);
        k + p
    };
    let e0 = energy(&mut d);
    let (dt, steps) = (1e-3, 2000);
    let mut scale = 0.0f64;
    for _ in 0..steps {
        dynamics::step_rk4(&m, &mut d, dt);
        dynamics::kinematics(&m, &mut d);
        dynamics::crba(&m, &mut d);
        let (k, _) = dynamics::energy(&m, &d);
        scale = scale.max(k);
    }
    let e1 = energy(&mut d);
    let drift = (e1 - e0).abs() / scale.max(e0.abs());
    assert!(drift < 1e-6, "relative energy drift {drift:e} over 2 s");
}

#[test]
fn the_algorithms_allocate_nothing() {
    let m = model(Variant::Default);
    let mut d = Data::new(&m);
    random_state(&m, &mut d, 5);
    let n = common::alloc::allocations_in(|| {
        for _ in 0..3 {
            dynamics::kinematics(&m, &mut d);
            dynamics::velocities(&m, &mut d);
            dynamics::bias_forces(&m, &mut d);
            dynamics::crba(&m, &mut d);
            dynamics::factor_ltdl(&m, &mut d);
            dynamics::factor_articulated(&m, &mut d);
            dynamics::marker_jacobians(&m, &mut d);
            dynamics::forward_dynamics(&m, &mut d);
            dynamics::step_semi_implicit(&m, &mut d, 1e-3);
            dynamics::step_rk4(&m, &mut d, 1e-3);
        }
    });
    assert_eq!(n, 0, "allocations inside the algorithms");
}

/// A positive angle means the same movement on both sides (the model's convention, and
/// OpenSim's): each left hinge turned by an angle gives the mirror image, through the
/// sagittal plane, of the right one turned by the same angle (an axis of rotation mirrors
/// with its X and Y components flipped).
#[test]
fn every_hinge_means_the_same_movement_on_both_sides() {
    for v in [Variant::Default, Variant::Paper] {
        let m = model(v);
        let mirror = nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(1.0, 1.0, -1.0));
        let mut pairs = 0;
        for b in 0..m.nbody {
            let name = &m.joint_name[b];
            let Some(stem) = name.strip_suffix("_l") else {
                continue;
            };
            if m.joint_kind[b] != JointKind::Hinge {
                continue;
            }
            let r = m.body(&m.body_name[b].replace("_l", "_r")).unwrap();
            assert_eq!(m.joint_name[r], format!("{stem}_r"));
            let mut d = Data::new(&m);
            d.qpos[3] = 1.0;
            d.qpos[m.qpos_adr[b]] = 0.4;
            d.qpos[m.qpos_adr[r]] = 0.4;
            dynamics::kinematics(&m, &mut d);
            let relative = |c: usize| {
                let p = m.body_parent[c].unwrap();
                d.xrot[p].transpose() * d.xrot[c]
            };
            let (left, right) = (relative(b), relative(r));
            let e = (left - mirror * right * mirror).norm();
            assert!(
                e < 1e-12,
                "{v:?} {name}: not the mirror of {stem}_r ({e:.3})"
            );
            pairs += 1;
        }
        assert!(pairs >= 5, "{v:?}: {pairs} hinge pairs");
    }
}
