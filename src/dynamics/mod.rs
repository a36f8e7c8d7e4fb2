//! Rigid-body algorithms on a [`Model`] with a preallocated [`Data`] workspace (Featherstone,
//! *Rigid Body Dynamics Algorithms*, 2008). Nothing here allocates: every buffer lives in
//! `Data`, sized once by [`Data::new`].
//!
//! Spatial quantities are expressed in world axes about a reference point `o` (the root body's
//! origin at the current configuration), as MuJoCo expresses them about a subtree centre of
//! mass: motion vectors `(ω, v_o)`, force vectors `(n_o, f)`. The pipeline, in order:
//! [`kinematics`] (poses, motion subspaces, inertias, marker positions) → [`velocities`]
//! (body velocities, Ṡ, velocity-product accelerations) → [`rnea`] / [`bias_forces`] →
//! [`crba`] → [`factor_ltdl`] / [`solve_ltdl`] → [`forward_dynamics`]; [`marker_jacobians`]
//! gives each marker's 3 × nv Jacobian and bias acceleration J̇q̇.

pub mod ik;

use crate::model::{JointKind, Model};
use nalgebra::{Matrix3, Matrix6, Quaternion, UnitQuaternion, Vector3, Vector6};

type V3 = Vector3<f64>;

/// Per-run mutable state and scratch memory for one model.
#[derive(Debug, Clone)]
pub struct Data {
    /// Positions (MuJoCo layout).
    pub qpos: Vec<f64>,
    /// Velocities.
    pub qvel: Vec<f64>,
    /// Accelerations (output of [`forward_dynamics`], input of [`rnea`]).
    pub qacc: Vec<f64>,
    /// Applied generalised forces (input of [`forward_dynamics`]).
    pub tau: Vec<f64>,
    /// Generalised forces from inverse dynamics (output of [`rnea`]).
    pub qfrc_inverse: Vec<f64>,
    /// Gravity in the world (m/s²).
    pub gravity: V3,
    /// World-from-body rotations.
    pub xrot: Vec<Matrix3<f64>>,
    /// Body origins in the world.
    pub xpos: Vec<V3>,
    /// The reference point of spatial quantities (the root's origin).
    pub origin: V3,
    /// Centres of mass relative to `origin` (world axes).
    pub com: Vec<V3>,
    /// Inertias about the centres of mass (world axes).
    pub inertia: Vec<Matrix3<f64>>,
    /// Motion subspace columns (angular, linear at `origin`), one per degree of freedom.
    pub cdof: Vec<(V3, V3)>,
    /// Their time derivatives.
    pub cdof_dot: Vec<(V3, V3)>,
    /// Body spatial velocities.
    pub cvel: Vec<(V3, V3)>,
    /// Body velocity-product accelerations (Σ Ṡ q̇ along the path; no gravity, q̈ = 0).
    pub cacc_bias: Vec<(V3, V3)>,
    cacc: Vec<(V3, V3)>,
    cfrc: Vec<(V3, V3)>,
    crb: Vec<(f64, V3, Matrix3<f64>)>,
    /// Mass matrix A(q), row-major nv × nv (both triangles).
    pub mass_matrix: Vec<f64>,
    /// LTDL factor of the mass matrix (lower triangle: L, diagonal: D), row-major.
    pub qld: Vec<f64>,
    /// The same factor in articulated-body form ([`factor_articulated`]): per DOF k, D_k and
    /// the force vector l_k = U_k / D_k (moment, force at `origin`) with `L[k][j] = l_k · S_j`
    /// for every ancestor j of k.
    pub factor_d: Vec<f64>,
    pub factor_l: Vec<[f64; 6]>,
    /// Articulated inertias per body (scratch of [`factor_articulated`]), 6 × 6 on (ω, v_o).
    articulated: Vec<Matrix6<f64>>,
    /// Bias forces b + g (MuJoCo's `qfrc_bias`).
    pub bias: Vec<f64>,
    /// Marker positions in the world.
    pub marker_pos: Vec<V3>,
    /// Marker Jacobians: marker m's 3 × nv block, row-major, at `3 * nv * m`.
    pub marker_jac: Vec<f64>,
    /// Marker bias accelerations J̇q̇ (the acceleration each marker has when q̈ = 0).
    pub marker_bias: Vec<V3>,
    rk: Vec<f64>,
}

impl Data {
    /// Workspace for `model`, at its neutral configuration with gravity (0, 0, −9.80665).
    pub fn new(model: &Model) -> Data {
        let (nb, nv, nm) = (model.nbody, model.nv, model.marker_name.len());
        let z = (V3::zeros(), V3::zeros());
        Data {
            qpos: model.neutral_qpos(),
            qvel: vec![0.0; nv],
            qacc: vec![0.0; nv],
            tau: vec![0.0; nv],
            qfrc_inverse: vec![0.0; nv],
            gravity: V3::new(0.0, 0.0, -crate::signal::GRAVITY),
            xrot: vec![Matrix3::identity(); nb],
            xpos: vec![V3::zeros(); nb],
            origin: V3::zeros(),
            com: vec![V3::zeros(); nb],
            inertia: vec![Matrix3::zeros(); nb],
            cdof: vec![z; nv],
            cdof_dot: vec![z; nv],
            cvel: vec![z; nb],
            cacc_bias: vec![z; nb],
            cacc: vec![z; nb],
            cfrc: vec![z; nb],
            crb: vec![(0.0, V3::zeros(), Matrix3::zeros()); nb],
            mass_matrix: vec![0.0; nv * nv],
            qld: vec![0.0; nv * nv],
            factor_d: vec![0.0; nv],
            factor_l: vec![[0.0; 6]; nv],
            articulated: vec![Matrix6::zeros(); nb],
            bias: vec![0.0; nv],
            marker_pos: vec![V3::zeros(); nm],
            marker_jac: vec![0.0; 3 * nv * nm],
            marker_bias: vec![V3::zeros(); nm],
            // RK4: q0, stage positions, v0, 4 accelerations, 3 stage velocities, mean velocity.
            rk: vec![0.0; 2 * model.nq + 9 * nv],
        }
    }
}

fn quat(q: &[f64]) -> UnitQuaternion<f64> {
    let raw = Quaternion::new(q[0], q[1], q[2], q[3]);
    if raw.norm() < 1e-12 || !raw.norm().is_finite() {
        UnitQuaternion::identity()
    } else {
        UnitQuaternion::from_quaternion(raw)
    }
}

/// Motion cross product v ×ₘ s.
#[inline]
fn cross_motion(v: &(V3, V3), s: &(V3, V3)) -> (V3, V3) {
    (v.0.cross(&s.0), v.0.cross(&s.1) + v.1.cross(&s.0))
}

/// Force cross product v ×* f.
#[inline]
fn cross_force(v: &(V3, V3), f: &(V3, V3)) -> (V3, V3) {
    (v.0.cross(&f.0) + v.1.cross(&f.1), v.0.cross(&f.1))
}

/// Spatial inertia of a body (mass m, centre c relative to the origin, inertia ic about c)
/// times a motion vector: (n_o, f) with f = m(v + ω × c), n_o = ic ω + c × f.
#[inline]
fn inertia_times(m: f64, c: &V3, ic: &Matrix3<f64>, s: &(V3, V3)) -> (V3, V3) {
    let f = m * (s.1 + s.0.cross(c));
    (ic * s.0 + c.cross(&f), f)
}

#[inline]
fn add(a: &(V3, V3), b: &(V3, V3)) -> (V3, V3) {
    (a.0 + b.0, a.1 + b.1)
}

#[inline]
fn scale(a: &(V3, V3), k: f64) -> (V3, V3) {
    (a.0 * k, a.1 * k)
}

#[inline]
fn dot(a: &(V3, V3), b: &(V3, V3)) -> f64 {
    a.0.dot(&b.0) + a.1.dot(&b.1)
}

/// Forward kinematics from `qpos`: body poses, motion subspace columns, world inertias and
/// marker positions.
pub fn kinematics(model: &Model, data: &mut Data) {
    for b in 0..model.nbody {
        let a = model.qpos_adr[b];
        let q = &data.qpos;
        let (rot, pos) = match model.body_parent[b] {
            None => (
                quat(&q[a + 3..a + 7]).to_rotation_matrix().into_inner(),
                V3::new(q[a], q[a + 1], q[a + 2]),
            ),
            Some(p) => {
                let local = match model.joint_kind[b] {
                    JointKind::Ball => quat(&q[a..a + 4]).to_rotation_matrix().into_inner(),
                    JointKind::Hinge => nalgebra::Rotation3::from_axis_angle(
                        &nalgebra::Unit::new_unchecked(model.joint_axis[b]),
                        q[a] - model.joint_ref[b],
                    )
                    .into_inner(),
                    JointKind::Free => Matrix3::identity(),
                };
                (
                    data.xrot[p] * local,
                    data.xpos[p] + data.xrot[p] * model.body_pos[b],
                )
            }
        };
        data.xrot[b] = rot;
        data.xpos[b] = pos;
    }
    data.origin = data.xpos[0];
    let o = data.origin;
    for b in 0..model.nbody {
        let r = data.xrot[b];
        let p = data.xpos[b] - o;
        data.com[b] = p + r * model.body_com[b];
        data.inertia[b] = r * model.body_inertia[b] * r.transpose();
        let d = model.dof_adr[b];
        match model.joint_kind[b] {
            JointKind::Free => {
                for k in 0..3 {
                    let e = V3::ith(k, 1.0);
                    data.cdof[d + k] = (V3::zeros(), e);
                    let w = r * e;
                    data.cdof[d + 3 + k] = (w, p.cross(&w));
                }
            }
            JointKind::Ball => {
                for k in 0..3 {
                    let w = r * V3::ith(k, 1.0);
                    data.cdof[d + k] = (w, p.cross(&w));
                }
            }
            JointKind::Hinge => {
                let w = r * model.joint_axis[b];
                data.cdof[d] = (w, p.cross(&w));
            }
        }
    }
    for m in 0..model.marker_name.len() {
        let b = model.marker_body[m];
        data.marker_pos[m] = data.xpos[b] + data.xrot[b] * model.marker_pos[m];
    }
}

/// Body velocities, Ṡ of every column, and the velocity-product accelerations Σ Ṡ q̇ (after
/// [`kinematics`]).
pub fn velocities(model: &Model, data: &mut Data) {
    for b in 0..model.nbody {
        let (mut v, mut a) = match model.body_parent[b] {
            None => ((V3::zeros(), V3::zeros()), (V3::zeros(), V3::zeros())),
            Some(p) => (data.cvel[p], data.cacc_bias[p]),
        };
        let d = model.dof_adr[b];
        let nv = model.joint_kind[b].sizes().1;
        for k in d..d + nv {
            v = add(&v, &scale(&data.cdof[k], data.qvel[k]));
        }
        // Columns fixed in the body move with its full velocity; the free joint's
        // translations are fixed in the world.
        for k in d..d + nv {
            let fixed_in_world = model.joint_kind[b] == JointKind::Free && k < d + 3;
            data.cdof_dot[k] = if fixed_in_world {
                (V3::zeros(), V3::zeros())
            } else {
                cross_motion(&v, &data.cdof[k])
            };
            a = add(&a, &scale(&data.cdof_dot[k], data.qvel[k]));
        }
        data.cvel[b] = v;
        data.cacc_bias[b] = a;
    }
}

/// Recursive Newton–Euler inverse dynamics (RBDA §5.3): `qfrc_inverse = A(q) q̈ + b(q, q̇)
/// + g(q)` for the given `qacc` (after [`kinematics`] and [`velocities`]). With
/// `gravity = false` the gravity term is left out.
pub fn rnea(model: &Model, data: &mut Data, qacc: Option<&[f64]>, gravity: bool) {
    let g = if gravity { -data.gravity } else { V3::zeros() };
    for b in 0..model.nbody {
        let mut a = match model.body_parent[b] {
            None => (V3::zeros(), g),
            Some(p) => data.cacc[p],
        };
        let d = model.dof_adr[b];
        for k in d..d + model.joint_kind[b].sizes().1 {
            a = add(&a, &scale(&data.cdof_dot[k], data.qvel[k]));
            if let Some(qa) = qacc {
                a = add(&a, &scale(&data.cdof[k], qa[k]));
            }
        }
        data.cacc[b] = a;
        let (m, c, ic) = (model.body_mass[b], data.com[b], data.inertia[b]);
        let iv = inertia_times(m, &c, &ic, &data.cvel[b]);
        data.cfrc[b] = add(
            &inertia_times(m, &c, &ic, &a),
            &cross_force(&data.cvel[b], &iv),
        );
    }
    for b in (0..model.nbody).rev() {
        let f = data.cfrc[b];
        let d = model.dof_adr[b];
        for k in d..d + model.joint_kind[b].sizes().1 {
            data.qfrc_inverse[k] = dot(&data.cdof[k], &f);
        }
        if let Some(p) = model.body_parent[b] {
            data.cfrc[p] = add(&data.cfrc[p], &f);
        }
    }
}

/// out = A(q) v, the mass matrix times `v`, by RNEA without velocities or gravity (after
/// [`kinematics`]; the matrix is not formed): body accelerations from v root first, their
/// inertial forces summed leaf first. `scratch` holds one spatial vector per body.
#[allow(clippy::needless_range_loop)] // bodies and DOFs index several arrays alike
pub fn mass_times(
    model: &Model,
    data: &Data,
    v: &[f64],
    scratch: &mut [(V3, V3)],
    out: &mut [f64],
) {
    let zero = (V3::zeros(), V3::zeros());
    for b in 0..model.nbody {
        let mut a = model.body_parent[b].map_or(zero, |p| scratch[p]);
        let d = model.dof_adr[b];
        for k in d..d + model.joint_kind[b].sizes().1 {
            a = add(&a, &scale(&data.cdof[k], v[k]));
        }
        scratch[b] = a;
    }
    // scratch[b] turns from body b's acceleration into the force its subtree needs: a
    // child's comes after (and is added to) its parent's own.
    for b in 0..model.nbody {
        let (m, c, ic) = (model.body_mass[b], data.com[b], data.inertia[b]);
        scratch[b] = inertia_times(m, &c, &ic, &scratch[b]);
    }
    for b in (0..model.nbody).rev() {
        let f = scratch[b];
        let d = model.dof_adr[b];
        for k in d..d + model.joint_kind[b].sizes().1 {
            out[k] = dot(&data.cdof[k], &f);
        }
        if let Some(p) = model.body_parent[b] {
            scratch[p] = add(&scratch[p], &f);
        }
    }
}

/// Bias forces b + g (Coriolis, centrifugal and gravity: MuJoCo's `qfrc_bias`) into
/// `data.bias`: RNEA with q̈ = 0.
pub fn bias_forces(model: &Model, data: &mut Data) {
    rnea(model, data, None, true);
    data.bias.copy_from_slice(&data.qfrc_inverse);
}

/// Body b's rotational inertia about the spatial origin (world axes): its inertia about
/// its centre of mass plus the parallel-axis term m (|c|² I − c cᵀ).
fn inertia_about_origin(model: &Model, data: &Data, b: usize) -> Matrix3<f64> {
    let (m, c) = (model.body_mass[b], data.com[b]);
    data.inertia[b] + m * (Matrix3::identity() * c.norm_squared() - c * c.transpose())
}

/// Composite-rigid-body algorithm (RBDA §6.2): the joint-space inertia matrix A(q) into
/// `data.mass_matrix` (after [`kinematics`]).
pub fn crba(model: &Model, data: &mut Data) {
    let nv = model.nv;
    for b in 0..model.nbody {
        let (m, c) = (model.body_mass[b], data.com[b]);
        data.crb[b] = (m, m * c, inertia_about_origin(model, data, b));
    }
    for b in (1..model.nbody).rev() {
        if let Some(p) = model.body_parent[b] {
            let (m, h, j) = data.crb[b];
            let e = &mut data.crb[p];
            e.0 += m;
            e.1 += h;
            e.2 += j;
        }
    }
    data.mass_matrix.iter_mut().for_each(|x| *x = 0.0);
    for k in 0..nv {
        let (m, h, j) = data.crb[model.dof_body[k]];
        let s = data.cdof[k];
        // Composite inertia times the column: f = m v + ω × h, n = J ω + h × v.
        let f = (j * s.0 + h.cross(&s.1), m * s.1 + s.0.cross(&h));
        let mut i = Some(k);
        while let Some(jj) = i {
            let v = dot(&data.cdof[jj], &f);
            data.mass_matrix[k * nv + jj] = v;
            data.mass_matrix[jj * nv + k] = v;
            i = model.dof_parent[jj];
        }
    }
}

/// Sparse LTDL factorisation A = Lᵀ D L exploiting the tree (RBDA §6.5): fill-in stays on
/// each degree of freedom's path to the root. Reads `mass_matrix`, writes `qld`.
pub fn factor_ltdl(model: &Model, data: &mut Data) {
    data.qld.copy_from_slice(&data.mass_matrix);
    ltdl_in_place(model, &mut data.qld);
}

/// [`factor_ltdl`] of any symmetric nv × nv matrix `h` (row-major) with the tree's sparsity
/// — entry (i, j) nonzero only where one DOF is an ancestor of the other, as for the mass
/// matrix or a JᵀJ of marker rows — in place: reads and writes the lower triangle (row k,
/// its ancestors' columns) and the diagonal. Returns whether every pivot was positive (the
/// matrix positive definite); the factorisation runs to the end either way.
pub fn ltdl_in_place(model: &Model, h: &mut [f64]) -> bool {
    let nv = model.nv;
    let mut positive = true;
    for k in (0..nv).rev() {
        let d = h[k * nv + k];
        positive &= d > 0.0 && d.is_finite();
        let inv = 1.0 / d;
        let anc = &model.dof_ancestors[k];
        for (idx, &ii) in anc.iter().enumerate() {
            let a = h[k * nv + ii] * inv;
            // Row ii's entries on ii's own path: ii itself, then the ancestors after it.
            h[ii * nv + ii] -= a * h[k * nv + ii];
            for &jj in &anc[idx + 1..] {
                h[ii * nv + jj] -= a * h[k * nv + jj];
            }
            h[k * nv + ii] = a;
        }
    }
    positive
}

/// The LTDL factor of the mass matrix (A = Lᵀ D L, as [`factor_ltdl`] gives it) in
/// articulated-body form, straight from the bodies' inertias in O(nv) 6 × 6 operations
/// instead of the mass matrix (after [`kinematics`]). Eliminating the DOFs leaf first, as
/// [`ltdl_in_place`] does, is the articulated-body inertia recursion (RBDA §7.3, with a
/// multi-DOF joint taken as a chain of one-DOF joints): at DOF k, with I_k the articulated
/// inertia of everything it moves (its later DOFs and its descendants already eliminated),
/// U_k = I_k S_k, D_k = S_kᵀ U_k, and every entry of row k of L is `L[k][j] = U_kᵀ S_j / D_k`
/// for the ancestors j; then I_k − U_k U_kᵀ / D_k passes on up the chain. Writes
/// `factor_d` (D) and `factor_l` (l_k = U_k / D_k), which the control law's triangular
/// solves use as O(path) recursions over 6-vectors. Equal to [`factor_ltdl`]'s to rounding
/// (`tests/dynamics.rs`).
pub fn factor_articulated(model: &Model, data: &mut Data) {
    for b in 0..model.nbody {
        let (m, c) = (model.body_mass[b], data.com[b]);
        // Spatial inertia about the origin: n = J ω + h × v, f = m v − h × ω (h = m c).
        let j = inertia_about_origin(model, data, b);
        let h = (m * c).cross_matrix();
        let i = &mut data.articulated[b];
        i.fixed_view_mut::<3, 3>(0, 0).copy_from(&j);
        i.fixed_view_mut::<3, 3>(0, 3).copy_from(&h);
        i.fixed_view_mut::<3, 3>(3, 0).copy_from(&h.transpose());
        i.fixed_view_mut::<3, 3>(3, 3)
            .copy_from(&(Matrix3::identity() * m));
    }
    for b in (0..model.nbody).rev() {
        let mut i = data.articulated[b];
        let a = model.dof_adr[b];
        for k in (a..a + model.joint_kind[b].sizes().1).rev() {
            let (w, v) = data.cdof[k];
            let s = Vector6::new(w.x, w.y, w.z, v.x, v.y, v.z);
            let u = i * s;
            let d = s.dot(&u);
            let l = u / d;
            i -= u * l.transpose();
            data.factor_d[k] = d;
            data.factor_l[k] = [l[0], l[1], l[2], l[3], l[4], l[5]];
        }
        if let Some(p) = model.body_parent[b] {
            data.articulated[p] += i;
        }
    }
}

/// Solve A x = b in place with the LTDL factor (b is overwritten with x).
pub fn solve_ltdl(model: &Model, data: &Data, x: &mut [f64]) {
    ltdl_solve(model, &data.qld, x);
}

/// Solve A x = b in place with a factor from [`ltdl_in_place`].
pub fn ltdl_solve(model: &Model, h: &[f64], x: &mut [f64]) {
    let nv = model.nv;
    for i in (0..nv).rev() {
        let xi = x[i];
        for &jj in &model.dof_ancestors[i] {
            x[jj] -= h[i * nv + jj] * xi;
        }
    }
    for i in 0..nv {
        x[i] /= h[i * nv + i];
    }
    for i in 0..nv {
        let mut s = x[i];
        for &jj in &model.dof_ancestors[i] {
            s -= h[i * nv + jj] * x[jj];
        }
        x[i] = s;
    }
}

/// Forward dynamics: q̈ = A⁻¹ (τ − b − g) into `qacc`, computing everything from `qpos`,
/// `qvel` and `tau`.
pub fn forward_dynamics(model: &Model, data: &mut Data) {
    kinematics(model, data);
    velocities(model, data);
    bias_forces(model, data);
    crba(model, data);
    factor_ltdl(model, data);
    for k in 0..model.nv {
        data.qacc[k] = data.tau[k] - data.bias[k];
    }
    let mut qacc = std::mem::take(&mut data.qacc);
    solve_ltdl(model, data, &mut qacc);
    data.qacc = qacc;
}

/// Everything the control law reads at a state: [`kinematics`], [`velocities`],
/// [`bias_forces`], [`crba`] with its [`factor_ltdl`], and [`marker_jacobians`], in order.
pub fn state_for_control(model: &Model, data: &mut Data) {
    kinematics(model, data);
    velocities(model, data);
    bias_forces(model, data);
    crba(model, data);
    factor_ltdl(model, data);
    factor_articulated(model, data);
    marker_jacobians(model, data);
}

/// Marker Jacobians (3 × nv each) and bias accelerations J̇q̇ (after [`kinematics`] and
/// [`velocities`]).
pub fn marker_jacobians(model: &Model, data: &mut Data) {
    let nv = model.nv;
    // Only the entries on each marker's path (its body's DOFs and its ancestors') are
    // written: the others are zero from `Data::new` and stay so (the path depends on the
    // tree alone), so the 3·nv·markers block is not cleared per call.
    for m in 0..model.marker_name.len() {
        let b = model.marker_body[m];
        let r = data.marker_pos[m] - data.origin;
        let base = 3 * nv * m;
        let mut dof = Some(model.dof_adr[b] + model.joint_kind[b].sizes().1 - 1);
        while let Some(k) = dof {
            let (w, v) = data.cdof[k];
            let col = v + w.cross(&r);
            for a in 0..3 {
                data.marker_jac[base + a * nv + k] = col[a];
            }
            dof = model.dof_parent[k];
        }
    }
    marker_bias_accelerations(model, data);
}

/// The markers' bias accelerations J̇q̇ alone (after [`kinematics`] and [`velocities`]): what
/// the control law needs of [`marker_jacobians`].
pub fn marker_bias_accelerations(model: &Model, data: &mut Data) {
    for m in 0..model.marker_name.len() {
        let b = model.marker_body[m];
        let r = data.marker_pos[m] - data.origin;
        let (w, v) = data.cvel[b];
        let (aw, av) = data.cacc_bias[b];
        let xdot = v + w.cross(&r);
        data.marker_bias[m] = av + aw.cross(&r) + w.cross(&xdot);
    }
}

/// `out = qpos ⊕ qvel·dt`: positions and angles add, quaternions rotate by ω·dt (body-frame
/// ω, so q ← q ⊗ exp(ω dt / 2)) and are renormalised.
pub fn integrate_positions(model: &Model, qpos: &[f64], qvel: &[f64], dt: f64, out: &mut [f64]) {
    out.copy_from_slice(qpos);
    let rotate = |q: &[f64], w: &[f64], out: &mut [f64]| {
        let dq = UnitQuaternion::from_scaled_axis(V3::new(w[0], w[1], w[2]) * dt);
        let r = quat(q) * dq;
        let c = r.into_inner().coords;
        out.copy_from_slice(&[c.w, c.x, c.y, c.z]);
    };
    for b in 0..model.nbody {
        let (a, d) = (model.qpos_adr[b], model.dof_adr[b]);
        match model.joint_kind[b] {
            JointKind::Free => {
                for k in 0..3 {
                    out[a + k] = qpos[a + k] + qvel[d + k] * dt;
                }
                rotate(
                    &qpos[a + 3..a + 7],
                    &qvel[d + 3..d + 6],
                    &mut out[a + 3..a + 7],
                );
            }
            JointKind::Ball => rotate(&qpos[a..a + 4], &qvel[d..d + 3], &mut out[a..a + 4]),
            JointKind::Hinge => out[a] = qpos[a] + qvel[d] * dt,
        }
    }
}

/// One semi-implicit Euler step: v ← v + q̈ dt, then q ← q ⊕ v dt (with `tau` held).
pub fn step_semi_implicit(model: &Model, data: &mut Data, dt: f64) {
    forward_dynamics(model, data);
    for k in 0..model.nv {
        data.qvel[k] += data.qacc[k] * dt;
    }
    let mut q = std::mem::take(&mut data.rk);
    let nq = model.nq;
    q[..nq].copy_from_slice(&data.qpos);
    integrate_positions(model, &q[..nq], &data.qvel, dt, &mut data.qpos);
    data.rk = q;
}

/// One classical Runge–Kutta step (RK4) with `tau` held; positions are integrated on the
/// quaternion manifold from the step's start with the stage velocities, as MuJoCo does.
pub fn step_rk4(model: &Model, data: &mut Data, dt: f64) {
    let (nq, nv) = (model.nq, model.nv);
    let mut rk = std::mem::take(&mut data.rk);
    let (q0, rest) = rk.split_at_mut(nq);
    let (qs, rest) = rest.split_at_mut(nq);
    let (v0, rest) = rest.split_at_mut(nv);
    let (acc, rest) = rest.split_at_mut(4 * nv);
    let (vel, rest) = rest.split_at_mut(3 * nv);
    let (v_mean, _) = rest.split_at_mut(nv);
    q0.copy_from_slice(&data.qpos);
    v0.copy_from_slice(&data.qvel);
    let weights = [0.5, 0.5, 1.0];
    forward_dynamics(model, data);
    acc[..nv].copy_from_slice(&data.qacc);
    for stage in 0..3 {
        let h = weights[stage] * dt;
        for k in 0..nv {
            vel[stage * nv + k] = v0[k] + acc[stage * nv + k] * h;
        }
        let v_prev = if stage == 0 {
            &v0[..]
        } else {
            &vel[(stage - 1) * nv..stage * nv]
        };
        integrate_positions(model, q0, v_prev, h, qs);
        data.qpos.copy_from_slice(qs);
        data.qvel
            .copy_from_slice(&vel[stage * nv..(stage + 1) * nv]);
        forward_dynamics(model, data);
        acc[(stage + 1) * nv..(stage + 2) * nv].copy_from_slice(&data.qacc);
    }
    for k in 0..nv {
        v_mean[k] = (v0[k] + 2.0 * vel[k] + 2.0 * vel[nv + k] + vel[2 * nv + k]) / 6.0;
        data.qvel[k] = v0[k]
            + dt * (acc[k] + 2.0 * acc[nv + k] + 2.0 * acc[2 * nv + k] + acc[3 * nv + k]) / 6.0;
    }
    integrate_positions(model, q0, v_mean, dt, qs);

    data.qpos.copy_from_slice(qs);
    data.rk = rk;
}

/// Kinetic and potential energy (J) at the current state (after [`kinematics`] and
/// [`crba`]).
pub fn energy(model: &Model, data: &Data) -> (f64, f64) {
    let nv = model.nv;
    let mut kinetic = 0.0;
    for i in 0..nv {
        for j in 0..nv {
            kinetic += 0.5 * data.qvel[i] * data.mass_matrix[i * nv + j] * data.qvel[j];
        }
    }
    let potential = (0..model.nbody)
        .map(|b| -model.body_mass[b] * data.gravity.dot(&(data.com[b] + data.origin)))
        .sum();
    (kinetic, potential)
}
