//! The prioritised operational-space marker controller (`METHOD.md` §2): per level, the task
//! inertia Λ = (J̃ A⁻¹ J̃ᵀ)⁺ with a singularity-robust inverse, dynamically consistent null
//! spaces applied recursively, bias-acceleration (J̇q̇) compensation, then a posture and
//! damping task in the remaining null space.
//!
//! # How the step is computed (and why it is fast)
//! With the tree-sparse factor A = Lᵀ D L of the mass matrix, the change of variables
//! u = D^½ L q̈ turns the A-metric into the Euclidean one: a marker row j becomes
//! k = j L⁻¹ D^-½ (one sparse triangular solve along the marker's path), J A⁻¹ Jᵀ = K Kᵀ,
//! the dynamically consistent projector N = I − A⁻¹JᵀΛJ becomes the orthogonal projector
//! I − KᵀΛK, and q̈ = L⁻¹ D^-½ u. The hierarchy then reduces to prioritised least squares:
//! each level's rows are projected on the null space of the levels above (an orthonormal
//! basis grown by modified Gram–Schmidt; rows left with only rounding noise are dropped), and
//! solved with the same damped inverse σ³/(σ⁴ + c²) as Λ = U diag(λ/(λ² + c²)) Uᵀ, through a
//! Cholesky factor of B² + c²I on the level's small Gram matrix B instead of an
//! eigen-decomposition. Γ = Lᵀ D^½ u + b + g. No n × n projector is formed and nothing is
//! allocated per step. [`dense::marker_space_step_dense`] is the same law written out with
//! explicit projectors and eigen-decompositions; tests compare the two.

#![allow(clippy::needless_range_loop)] // matrix code reads best with indices

pub mod dense;
pub mod hierarchy;

use crate::dynamics::Data;
use crate::model::{JointKind, Model};
use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Gains of one level: F* = ẍ_d + kv (ẋ_d − ẋ) + kp (x_d − x).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Gains {
    /// Stiffness (1/s²).
    pub kp: f64,
    /// Damping (1/s).
    pub kv: f64,
}

impl Gains {
    /// Critically damped: kv = 2√kp.
    pub fn critical(kp: f64) -> Gains {
        Gains {
            kp,
            kv: 2.0 * kp.sqrt(),
        }
    }
}

/// Controller settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ControlSettings {
    /// Gains per marker level (the last is reused for deeper levels).
    pub levels: Vec<Gains>,
    /// Posture task gains (toward the reference pose, in the null space of all markers).
    pub posture: Gains,
    /// Joint limits: a hinge within this margin (rad) of a limit and moving toward it gets a
    /// top-priority task that stops it at the margin; `None` turns the task off.
    pub limit_margin: Option<f64>,
    /// Gains of the joint-limit task.
    pub limit_gains: Gains,
    /// Eigenvalues of J̃A⁻¹J̃ᵀ below this fraction of the first level's largest are dropped
    /// (the singularity-robust inverse).
    pub singular_threshold: f64,
}

impl Default for ControlSettings {
    fn default() -> Self {
        ControlSettings {
            // kp = 2500 /s² (ω = 50 rad/s), critically damped: see docs/decisions.md.
            levels: vec![Gains::critical(2500.0)],
            posture: Gains::critical(25.0),
            singular_threshold: 1e-2,
            // Off by default: on the shared gait trials the hard limit task makes the
            // reconstruction unstable (see docs/decisions.md); `--joint-limits` turns it on.
            limit_margin: None,
            limit_gains: Gains::critical(400.0),
        }
    }
}

/// One marker target at a control step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarkerTarget {
    /// Model marker index.
    pub marker: usize,
    /// Desired position, velocity, acceleration (world).
    pub x: [[f64; 3]; 3],
}

/// q ⊖ q_ref as a velocity-space vector (quaternion differences as rotation vectors in the
/// child frame).
pub fn configuration_difference(model: &Model, q: &[f64], q_ref: &[f64], out: &mut [f64]) {
    let quat = |v: &[f64]| {
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(v[0], v[1], v[2], v[3]))
    };
    for b in 0..model.nbody {
        let (a, d) = (model.qpos_adr[b], model.dof_adr[b]);
        match model.joint_kind[b] {
            JointKind::Free => {
                for k in 0..3 {
                    out[d + k] = q[a + k] - q_ref[a + k];
                }
                let w: Vector3<f64> =
                    (quat(&q_ref[a + 3..a + 7]).inverse() * quat(&q[a + 3..a + 7])).scaled_axis();
                out[d + 3..d + 6].copy_from_slice(w.as_slice());
            }
            JointKind::Ball => {
                let w: Vector3<f64> =
                    (quat(&q_ref[a..a + 4]).inverse() * quat(&q[a..a + 4])).scaled_axis();
                out[d..d + 3].copy_from_slice(w.as_slice());
            }
            JointKind::Hinge => out[d] = q[a] - q_ref[a],
        }
    }
}

/// Scratch for the controller, sized for the model (allocated once per run).
#[derive(Debug, Clone)]
pub struct ControlData {
    /// Joint torques Γ of the last step (the root's six are its residual wrench).
    pub torque: Vec<f64>,
    /// The accelerations q̈ = A⁻¹ (Γ − b − g) the torques produce.
    pub qacc: Vec<f64>,
    /// Rank kept per task at the last step (the joint-limit task first when active).
    pub rank: Vec<usize>,
    /// Hinges held at the last step: at a limit, or not observed by any tracked marker.
    pub limits_active: usize,
    ws: Workspace,
}

#[derive(Debug, Clone)]
struct Workspace {
    /// Per body: the DOFs on the path from the root to it (ascending, ancestor-closed).
    paths: Vec<Vec<usize>>,
    /// Per DOF: whether some tracked marker moves with it (scratch).
    observed: Vec<bool>,
    /// 1/√D and √D of the factor.
    dinv_sqrt: Vec<f64>,
    d_sqrt: Vec<f64>,
    /// The current level's rows (row stride nv) and right-hand sides.
    rows: Vec<f64>,
    rhs: Vec<f64>,
    /// Orthonormal bases Q_l of the levels solved so far (row stride nv), and their
    /// projector factors.
    basis: Vec<f64>,
    nbasis: usize,
    levels: Vec<LevelFactor>,
    /// The level's rows in its new basis vectors (m × k, stride nv).
    coef: Vec<f64>,
    /// The level's k × k Gram matrix B; per level its S (packed k × k blocks); k × k
    /// scratch for factorisations.
    gram: Vec<f64>,
    sfac: Vec<f64>,
    ldl: Vec<f64>,
    linv: Vec<f64>,
    y: Vec<f64>,
    g: Vec<f64>,
    z: Vec<f64>,
    /// The solution in u-space, and scratch vectors of length nv.
    u: Vec<f64>,
    v: Vec<f64>,
    dq_ref: Vec<f64>,
    limits: Vec<(usize, f64)>,
    order: Vec<usize>,
    /// The current level's rows per body: (first row, end row, markers); for the joint
    /// task one group of unit "markers".
    groups: Vec<(usize, usize, usize)>,
    /// Per target: F* − J̇q̇ (3 each); lever-arm columns of one body's markers (6 × 3k).
    target_rhs: Vec<f64>,
    lever: Vec<f64>,
    /// Largest squared row norm of the first level (the reference for dropping noise).
    noise_ref: f64,
}

impl ControlData {
    /// Workspace for `model`.
    pub fn new(model: &Model) -> ControlData {
        let n = model.nv;
        let nm = model.marker_name.len();
        let cap = (3 * nm).max(n).max(1);
        let mut paths = vec![Vec::new(); model.nbody];
        for b in 0..model.nbody {
            let mut p = Vec::new();
            let mut c = Some(b);
            while let Some(cb) = c {
                let d = model.dof_adr[cb];
                p.extend(d..d + model.joint_kind[cb].sizes().1);
                c = model.body_parent[cb];
            }
            p.sort_unstable();
            paths[b] = p;
        }
        ControlData {
            torque: vec![0.0; n],
            qacc: vec![0.0; n],
            rank: Vec::with_capacity(nm + 1),
            limits_active: 0,
            ws: Workspace {
                paths,
                observed: vec![false; n],
                dinv_sqrt: vec![0.0; n],
                d_sqrt: vec![0.0; n],
                rows: vec![0.0; cap * n],
                rhs: vec![0.0; cap],
                basis: vec![0.0; (3 * nm + n) * n],
                nbasis: 0,
                levels: Vec::with_capacity(nm + 2),
                coef: vec![0.0; cap * n],
                gram: vec![0.0; n * n],
                sfac: vec![0.0; (3 * nm + n) * n],
                linv: vec![0.0; n * n],
                ldl: vec![0.0; n * n],
                y: vec![0.0; 2 * n],
                g: vec![0.0; n],
                z: vec![0.0; n],
                u: vec![0.0; n],
                v: vec![0.0; n],
                dq_ref: vec![0.0; n],
                limits: Vec::with_capacity(n),
                order: Vec::with_capacity(nm.max(n)),
                groups: Vec::with_capacity(model.nbody.max(1)),
                target_rhs: vec![0.0; 3 * nm],
                lever: vec![0.0; 6 * 3 * nm],
                noise_ref: 0.0,
            },
        }
    }
}

/// Dot product with four independent partial sums (a single running sum is one long
/// dependency chain that the compiler may not reorder; this one vectorises).
#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let len = a.len().min(b.len());
    let (a, b) = (&a[..len], &b[..len]);
    let mut acc = [0.0f64; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..4 {
            acc[l] += x[l] * y[l];
        }
    }
    let mut s = (acc[0] + acc[2]) + (acc[1] + acc[3]);
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

#[inline]
fn axpy(y: &mut [f64], s: f64, x: &[f64]) {
    for (a, b) in y.iter_mut().zip(x) {
        *a += s * b;
    }
}

/// row ← row L⁻¹ (the transpose of the first half of an LTDL solve), along `path`.
fn solve_row_by_l(model: &Model, qld: &[f64], path: &[usize], row: &mut [f64]) {
    let n = model.nv;
    for &i in path.iter().rev() {
        let yi = row[i];
        if yi == 0.0 {
            continue;
        }
        let mut j = model.dof_parent[i];
        while let Some(jj) = j {
            row[jj] -= qld[i * n + jj] * yi;
            j = model.dof_parent[jj];
        }
    }
}

/// The marker-space control law for one step: Γ = Σ_levels J̃ᵀ F + N_pᵀ A (posture), from
/// the state in `data` (kinematics, velocities, bias forces, mass matrix and its factor, and
/// marker Jacobians must be current). `levels[i]` lists the targets of level i; `q_ref` is
/// the posture reference. Writes Γ to `cd.torque` and the resulting q̈ to `cd.qacc`.
pub fn marker_space_step(
    model: &Model,
    data: &Data,
    cd: &mut ControlData,
    settings: &ControlSettings,
    levels: &[Vec<MarkerTarget>],
    q_ref: &[f64],
) {
    let n = model.nv;
    let qld = &data.qld;
    let ws = &mut cd.ws;
    cd.rank.clear();
    ws.nbasis = 0;
    ws.levels.clear();
    for i in 0..n {
        let d = qld[i * n + i];
        ws.d_sqrt[i] = d.sqrt();
        ws.dinv_sqrt[i] = 1.0 / ws.d_sqrt[i];
    }
    // Free fall: u₀ = D^-½ L⁻ᵀ (0 − b − g).
    for k in 0..n {
        ws.u[k] = -data.bias[k];
    }
    for i in (0..n).rev() {
        let ui = ws.u[i];
        let mut j = model.dof_parent[i];
        while let Some(jj) = j {
            ws.u[jj] -= qld[i * n + jj] * ui;
            j = model.dof_parent[jj];
        }
    }
    for i in 0..n {
        ws.u[i] *= ws.dinv_sqrt[i];
    }
    configuration_difference(model, &data.qpos, q_ref, &mut ws.dq_ref);

    // Top priority: hinges at a limit, and hinges no tracked marker observes (e.g. the toes
    // without toe markers), which would otherwise drift: held at the reference pose.
    joint_limit_rows_into(model, data, settings, &mut ws.limits);
    ws.observed.fill(false);
    for t in levels.iter().flatten() {
        let base = 3 * n * t.marker;
        for &d in &ws.paths[model.marker_body[t.marker]] {
            if !ws.observed[d] && (0..3).any(|a| data.marker_jac[base + a * n + d] != 0.0) {
                ws.observed[d] = true;
            }
        }
    }
    for b in 0..model.nbody {
        if model.joint_kind[b] != JointKind::Hinge {
            continue;
        }
        let d = model.dof_adr[b];
        if !ws.observed[d] && !ws.limits.iter().any(|&(k, _)| k == d) {
            let g = settings.limit_gains;
            ws.limits
                .push((d, -g.kp * ws.dq_ref[d] - g.kv * data.qvel[d]));
        }
    }
    cd.limits_active = ws.limits.len();
    if !ws.limits.is_empty() {
        let m = ws.limits.len();
        for r in 0..m {
            let (d, acc) = ws.limits[r];
            let row = &mut ws.rows[r * n..(r + 1) * n];
            row.fill(0.0);
            row[d] = 1.0;
            solve_row_by_l(model, qld, &ws.paths[model.dof_body[d]], row);
            for (x, s) in row.iter_mut().zip(&ws.dinv_sqrt) {
                *x *= s;
            }
            ws.rhs[r] = acc;
        }
        ws.groups.clear();
        ws.groups.push((0, m, m.div_ceil(3)));
        let noise = (0..m)
            .map(|r| dot(&ws.rows[r * n..(r + 1) * n], &ws.rows[r * n..(r + 1) * n]))
            .fold(0.0, f64::max);
        // Unit rows on distinct hinges are independent: solved exactly.
        let rank = prioritised_level(ws, n, m, 1e-12 * noise, None);
        cd.rank.push(rank);
    }

    let mut cutoff: Option<f64> = None;
    for (li, targets) in levels.iter().enumerate() {
        if targets.is_empty() {
            continue;
        }
        let gains = settings.levels[li.min(settings.levels.len() - 1)];
        let m = level_rows(model, data, ws, targets, gains);
        if cutoff.is_none() {
            ws.noise_ref = (0..m)
                .map(|r| dot(&ws.rows[r * n..(r + 1) * n], &ws.rows[r * n..(r + 1) * n]))
                .fold(0.0, f64::max);
        }
        let noise = 1e-10 * ws.noise_ref;
        let rank = prioritised_level(ws, n, m, noise, Some((&mut cutoff, settings)));
        cd.rank.push(rank);
    }

    // Posture and damping: Δu = Pᵀ D^½ L (−kp (q ⊖ q_ref) − kv q̇).
    let p = settings.posture;
    for k in 0..n {
        ws.v[k] = -p.kp * ws.dq_ref[k] - p.kv * data.qvel[k];
    }
    for i in (0..n).rev() {
        let mut s = ws.v[i];
        let mut j = model.dof_parent[i];
        while let Some(jj) = j {
            s += qld[i * n + jj] * ws.v[jj];
            j = model.dof_parent[jj];
        }
        ws.v[i] = s * ws.d_sqrt[i];
    }
    // Pᵀ = F_L ⋯ F_1 (each factor symmetric): F_1 first.
    for l in &ws.levels {
        apply_factor(l, &ws.basis, &ws.sfac, n, &mut ws.v, &mut ws.y);
    }
    for k in 0..n {
        ws.u[k] += ws.v[k];
    }
    // q̈ = L⁻¹ D^-½ u; Γ = Lᵀ D^½ u + b + g.
    for i in 0..n {
        cd.qacc[i] = ws.u[i] * ws.dinv_sqrt[i];
        cd.torque[i] = ws.u[i] * ws.d_sqrt[i];
    }
    for i in 0..n {
        let mut s = cd.qacc[i];
        let ti = cd.torque[i];
        let mut j = model.dof_parent[i];
        while let Some(jj) = j {
            s -= qld[i * n + jj] * cd.qacc[jj];
            cd.torque[jj] += qld[i * n + jj] * ti;
            j = model.dof_parent[jj];
        }
        cd.qacc[i] = s;
    }
    for k in 0..n {
        cd.torque[k] += data.bias[k];
    }
}

/// One level's rows in u-space: per target F* − J̇q̇, markers of one body compressed to at most
/// six rows (see below), each row k = j L⁻¹ D^-½. Returns the row count.
///
/// The rows of markers on one rigid body span at most its six spatial velocity components:
/// J_b = G S_b with G (3k × 6) the markers' lever arms. With G = Q R (thin QR), the task
/// (Qᵀ J_b, Qᵀ rhs_b) has the same least-squares solution and null space as the 3k-row one
/// (Q has orthonormal columns), in at most six rows.
fn level_rows(
    model: &Model,
    data: &Data,
    ws: &mut Workspace,
    targets: &[MarkerTarget],
    g: Gains,
) -> usize {
    let n = model.nv;
    for (t, tg) in targets.iter().enumerate() {
        let base = 3 * n * tg.marker;
        for a in 0..3 {
            let row = &data.marker_jac[base + a * n..base + (a + 1) * n];
            let xdot = dot(row, &data.qvel);
            let f_star = tg.x[2][a]
                + g.kv * (tg.x[1][a] - xdot)
                + g.kp * (tg.x[0][a] - data.marker_pos[tg.marker][a]);
            ws.target_rhs[3 * t + a] = f_star - data.marker_bias[tg.marker][a];
        }
    }
    ws.order.clear();
    ws.order.extend(0..targets.len());
    ws.order
        .sort_unstable_by_key(|&t| (model.marker_body[targets[t].marker], t));
    let mut m = 0;
    let mut start = 0;
    ws.groups.clear();
    while start < ws.order.len() {
        let body = model.marker_body[targets[ws.order[start]].marker];
        let mut end = start + 1;
        while end < ws.order.len() && model.marker_body[targets[ws.order[end]].marker] == body {
            end += 1;
        }
        let first_row = m;
        let k = end - start;
        if k == 1 {
            let t = ws.order[start];
            let base = 3 * n * targets[t].marker;
            for a in 0..3 {
                ws.rows[m * n..(m + 1) * n]
                    .copy_from_slice(&data.marker_jac[base + a * n..base + (a + 1) * n]);
                ws.rhs[m] = ws.target_rhs[3 * t + a];
                m += 1;
            }
        } else {
            // Lever-arm columns (translation first), orthonormalised by modified Gram–Schmidt
            // (twice, for orthogonality to rounding); a column left with nothing is the
            // rotation about the line through two markers, which they do not observe.
            let len = 3 * k;
            let lever = &mut ws.lever[..6 * len];
            for (ii, &t) in ws.order[start..end].iter().enumerate() {
                let d = data.marker_pos[targets[t].marker] - data.origin;
                let skew = [[0.0, -d.z, d.y], [d.z, 0.0, -d.x], [-d.y, d.x, 0.0]];
                for a in 0..3 {
                    for c in 0..3 {
                        lever[c * len + 3 * ii + a] = if a == c { 1.0 } else { 0.0 };
                        lever[(3 + c) * len + 3 * ii + a] = -skew[a][c];
                    }
                }
            }
            let tol = 1e-9 * (k as f64).sqrt();
            let mut kept = 0;
            for c in 0..6 {
                for _ in 0..2 {
                    for p in 0..kept {
                        let (done, rest) = lever.split_at_mut(c * len);
                        let qp = &done[p * len..(p + 1) * len];
                        let col = &mut rest[..len];
                        let s = dot(col, qp);
                        axpy(col, -s, qp);
                    }
                }
                let col_start = c * len;
                let nrm = dot(
                    &lever[col_start..col_start + len],
                    &lever[col_start..col_start + len],
                )
                .sqrt();
                if nrm < tol {
                    continue;
                }
                // Move the normalised column to slot `kept`.
                for x in 0..len {
                    lever[kept * len + x] = lever[col_start + x] / nrm;
                }
                kept += 1;
            }
            for c in 0..kept {
                let row = &mut ws.rows[m * n..(m + 1) * n];
                row.fill(0.0);
                let mut r = 0.0;
                for (ii, &t) in ws.order[start..end].iter().enumerate() {
                    let base = 3 * n * targets[t].marker;
                    for a in 0..3 {
                        let w = lever[c * len + 3 * ii + a];
                        if w != 0.0 {
                            axpy(row, w, &data.marker_jac[base + a * n..base + (a + 1) * n]);
                            r += w * ws.target_rhs[3 * t + a];
                        }
                    }
                }
                ws.rhs[m] = r;
                m += 1;
            }
        }
        ws.groups.push((first_row, m, k));
        let path = &ws.paths[body];
        for r in first_row..m {
            let row = &mut ws.rows[r * n..(r + 1) * n];
            solve_row_by_l(model, &data.qld, path, row);
            for &i in path {
                row[i] *= ws.dinv_sqrt[i];
            }
        }
        start = end;
    }
    m
}

/// Solve one level in u-space and extend the projector chain.
///
/// rhs ← rhs − K u; the rows are multiplied by the projector P of the levels above; modified
/// Gram–Schmidt gives rows = C Q_l (Q_l orthonormal, k × nv; a row left with rounding noise,
/// below `noise` in squared norm, adds no direction). With B = CᵀC (its eigenvalues are
/// those of J̃ A⁻¹ J̃ᵀ) and the cutoff c: z = B (B² + c² I)⁻¹ Cᵀ rhs, the damped inverse
/// λ/(λ² + c²) of Λ without an eigen-decomposition, u += Q_lᵀ z, and the level's projector
/// factor I − Q_lᵀ S_l Q_l with S_l = B² (B² + c² I)⁻¹ = I − c² (B² + c² I)⁻¹ — the image of
/// the damped N = I − J̄ J̃, which leaves a near-singular direction to the levels below
/// instead of blocking it. `damping`: the cutoff (set from this level when still `None`:
/// `singular_threshold` × the largest diagonal of J̃ A⁻¹ J̃ᵀ) and the settings; `None`
/// solves exactly (S = I). Returns the number of eigenvalues of B above c (by Sylvester's
/// inertia of B − c I).
fn prioritised_level(
    ws: &mut Workspace,
    n: usize,
    m: usize,
    noise: f64,
    damping: Option<(&mut Option<f64>, &ControlSettings)>,
) -> usize {
    for r in 0..m {
        let row = &ws.rows[r * n..(r + 1) * n];
        ws.rhs[r] -= dot(row, &ws.u);
    }
    // x ← x P: the factors of the levels above, in order.
    for r in 0..m {
        let row = &mut ws.rows[r * n..(r + 1) * n];
        for l in &ws.levels {
            apply_factor(l, &ws.basis, &ws.sfac, n, row, &mut ws.y);
        }
    }
    // The diagonal of J̃ A⁻¹ J̃ᵀ: its trace, and the cutoff's reference — the largest mean
    // over one body's markers of their 3 × 3 blocks' traces / 3 (invariant to the lab axes
    // and to the row compression, unlike a single diagonal entry).
    let mut trace = 0.0;
    let mut reference = 0.0f64;
    for &(start, end, markers) in &ws.groups {
        let t: f64 = (start..end)
            .map(|r| dot(&ws.rows[r * n..(r + 1) * n], &ws.rows[r * n..(r + 1) * n]))
            .sum();
        trace += t;
        reference = reference.max(t / (3 * markers.max(1)) as f64);
    }
    if trace <= noise {
        return 0; // entirely in the range of the levels above: rounding noise only
    }
    let c = match damping {
        None => 0.0,
        Some((cutoff, settings)) => {
            *cutoff.get_or_insert_with(|| reference * settings.singular_threshold)
        }
    };
    // A direction whose eigenvalue λ is far below the cutoff moves u by ~λ^1.5/c² and
    // projects ~λ²/c² of itself: a row whose remainder is below 1e-4 c in squared norm (its
    // directions' λ are at most a few 1e-4 c) adds nothing measurable and is dropped —
    // with the soft projection every lower-level row keeps a small remainder, and this is
    // what keeps the level small. (tests/control.rs bounds the effect against the dense law.)
    let noise = noise.max(1e-4 * c);
    // Modified Gram–Schmidt within the level.
    let k0 = ws.nbasis;
    let mut k = 0;
    for r in 0..m {
        let row = &mut ws.rows[r * n..(r + 1) * n];
        let coef = &mut ws.coef[r * n..(r + 1) * n];
        coef.fill(0.0);
        for j in 0..k {
            let q = &ws.basis[(k0 + j) * n..(k0 + j + 1) * n];
            let s = dot(row, q);
            coef[j] = s;
            axpy(row, -s, q);
        }
        let nrm2 = dot(row, row);
        if nrm2 > noise && k < n && k0 + k < ws.basis.len() / n {
            let nrm = nrm2.sqrt();
            coef[k] = nrm;
            let q = &mut ws.basis[(k0 + k) * n..(k0 + k + 1) * n];
            for (x, y) in q.iter_mut().zip(row.iter()) {
                *x = y / nrm;
            }
            k += 1;
        }
    }
    if k == 0 {
        return 0;
    }
    // B = CᵀC (accumulated row by row), g = Cᵀ rhs; B and everything below are k × k with
    // stride k.
    let gram = &mut ws.gram[..k * k];
    gram.fill(0.0);
    ws.g[..k].fill(0.0);
    for r in 0..m {
        let cr = &ws.coef[r * n..r * n + k];
        axpy(&mut ws.g[..k], ws.rhs[r], cr);
        for i in 0..k {
            if cr[i] != 0.0 {
                axpy(&mut gram[i * k..(i + 1) * k], cr[i], cr);
            }
        }
    }
    let rank = if c == 0.0 {
        k
    } else {
        count_above(gram, k, c, &mut ws.ldl)
    };
    let off = ws.levels.last().map_or(0, |l| l.s_off + l.k * l.k);
    if off + k * k > ws.sfac.len() {
        return 0; // cannot happen with the capacity reserved in `ControlData::new`
    }
    if c == 0.0 {
        // Exact: z = B⁻¹ g, S = I (a hard projection).
        let f = &mut ws.ldl[..k * k];
        f.copy_from_slice(gram);
        cholesky_in_place(f, k);
        ws.z[..k].copy_from_slice(&ws.g[..k]);
        cholesky_solve(f, k, &mut ws.z[..k]);
    } else {
        // F = B² + c² I; F⁻¹ through its Cholesky factor; S = I − c² F⁻¹; z = B F⁻¹ g.
        let f = &mut ws.ldl[..k * k];
        f.fill(0.0);
        for i in 0..k {
            for l in 0..k {
                let b = gram[i * k + l];
                if b != 0.0 {
                    axpy(&mut f[i * k..(i + 1) * k], b, &gram[l * k..(l + 1) * k]);
                }
            }
            f[i * k + i] += c * c;
        }
        cholesky_in_place(f, k);
        let sf = &mut ws.sfac[off..off + k * k];
        inverse_from_cholesky(f, k, &mut ws.linv[..k * k], sf);
        // w = F⁻¹ g, z = B w, then S = I − c² F⁻¹ in place.
        for i in 0..k {
            ws.v[i] = dot(&sf[i * k..(i + 1) * k], &ws.g[..k]);
        }
        for i in 0..k {
            ws.z[i] = dot(&gram[i * k..(i + 1) * k], &ws.v[..k]);
        }
        let c2 = c * c;
        for i in 0..k {
            for j in 0..k {
                let x = -c2 * sf[i * k + j];
                sf[i * k + j] = if i == j { 1.0 + x } else { x };
            }
        }
    }
    for j in 0..k {
        let s = ws.z[j];
        let (u, q) = (&mut ws.u, &ws.basis[(k0 + j) * n..(k0 + j + 1) * n]);
        axpy(u, s, q);
    }
    ws.nbasis = k0 + k;
    ws.levels.push(LevelFactor {
        basis_off: k0,
        k,
        s_off: off,
        exact: c == 0.0,
    });
    rank
}

/// One level's projector factor I − Qᵀ S Q: Q at `basis_off` (k rows), S = I − c² (B² +
/// c² I)⁻¹ at `s_off` (k × k), or S = I when `exact`.
#[derive(Debug, Clone, Copy)]
struct LevelFactor {
    basis_off: usize,
    k: usize,
    s_off: usize,
    exact: bool,
}

/// x ← x (I − Qᵀ S Q) (also Pᵀ's factor, S being symmetric); `y` holds 2k scratch.
fn apply_factor(
    l: &LevelFactor,
    basis: &[f64],
    sfac: &[f64],
    n: usize,
    x: &mut [f64],
    y: &mut [f64],
) {
    let k = l.k;
    let q = &basis[l.basis_off * n..(l.basis_off + k) * n];
    let (yq, ys) = y.split_at_mut(k);
    for j in 0..k {
        yq[j] = dot(x, &q[j * n..(j + 1) * n]);
    }
    let w: &[f64] = if l.exact {
        yq
    } else {
        let s = &sfac[l.s_off..l.s_off + k * k];
        ys[..k].fill(0.0);
        for j in 0..k {
            if yq[j] != 0.0 {
                axpy(&mut ys[..k], yq[j], &s[j * k..(j + 1) * k]);
            }
        }
        &ys[..k]
    };
    for j in 0..k {
        axpy(x, -w[j], &q[j * n..(j + 1) * n]);
    }
}

/// F⁻¹ = L⁻ᵀ L⁻¹ from the Cholesky factor L (lower, k × k) into `out`; `linv` is scratch.
fn inverse_from_cholesky(l: &[f64], k: usize, linv: &mut [f64], out: &mut [f64]) {
    // L⁻¹ row by row: row i of L⁻¹ = (e_i − Σ_{j<i} L_ij row_j) / L_ii.
    linv.fill(0.0);
    for i in 0..k {
        let (done, rest) = linv.split_at_mut(i * k);
        let row = &mut rest[..k];
        row[i] = 1.0;
        for j in 0..i {
            let lij = l[i * k + j];
            if lij != 0.0 {
                axpy(&mut row[..=j], -lij, &done[j * k..j * k + j + 1]);
            }
        }
        let d = 1.0 / l[i * k + i];
        row[..=i].iter_mut().for_each(|x| *x *= d);
    }
    // F⁻¹ = Σ_l (row l of L⁻¹)ᵀ (row l of L⁻¹).
    out.fill(0.0);
    for r in 0..k {
        let row = &linv[r * k..r * k + r + 1];
        for i in 0..=r {
            if row[i] != 0.0 {
                axpy(&mut out[i * k..i * k + r + 1], row[i], row);
            }
        }
    }
}

/// The number of eigenvalues of the symmetric k × k matrix `a` above `c`: the
/// positive pivots of an LDLᵀ factorisation of a − c I (Sylvester's law of inertia).
fn count_above(a: &[f64], k: usize, c: f64, w: &mut [f64]) -> usize {
    for i in 0..k {
        for j in 0..k {
            w[i * k + j] = a[i * k + j] - if i == j { c } else { 0.0 };
        }
    }
    let mut count = 0;
    for j in 0..k {
        let mut d = w[j * k + j];
        if d == 0.0 {
            d = -1e-300; // an eigenvalue exactly at c is not above it
        }
        if d > 0.0 {
            count += 1;
        }
        // Schur complement: a_il −= a_ij a_lj / d for j < l ≤ i (column j still unscaled).
        for i in j + 1..k {
            let lij = w[i * k + j] / d;
            for l in j + 1..=i {
                w[i * k + l] -= lij * w[l * k + j];
            }
        }
        w[j * k + j] = d;
    }
    count
}

/// Cholesky factor (lower) of the SPD k × k matrix `a` in place (its lower triangle is
/// read). A pivot that rounding made non-positive is floored, so the solve stays finite.
fn cholesky_in_place(a: &mut [f64], k: usize) {
    for j in 0..k {
        let (head, tail) = a.split_at_mut(j * k);
        let rowj = &mut tail[..k];
        // Row j: L_jl for l < j from the rows above.
        for l in 0..j {
            let s = rowj[l] - dot(&rowj[..l], &head[l * k..l * k + l]);
            rowj[l] = s / head[l * k + l];
        }
        let d = rowj[j] - dot(&rowj[..j], &rowj[..j]);
        rowj[j] = d.max(1e-300).sqrt();
        for x in rowj[j + 1..].iter_mut() {
            *x = 0.0;
        }
    }
}

/// Solve (L Lᵀ) x = b in place with the factor from [`cholesky_in_place`].
fn cholesky_solve(l: &[f64], k: usize, x: &mut [f64]) {
    for i in 0..k {
        let s = x[i] - dot(&l[i * k..i * k + i], &x[..i]);
        x[i] = s / l[i * k + i];
    }
    for i in (0..k).rev() {
        let xi = x[i] / l[i * k + i];
        x[i] = xi;
        for j in 0..i {
            x[j] -= l[i * k + j] * xi;
        }
    }
}

/// Hinges beyond `limit_margin` inside their range and moving further out: (dof, desired
/// acceleration back to the margin).
fn joint_limit_rows(model: &Model, data: &Data, settings: &ControlSettings) -> Vec<(usize, f64)> {
    let mut rows = Vec::new();
    joint_limit_rows_into(model, data, settings, &mut rows);
    rows
}

/// [`joint_limit_rows`] into a reused vector.
fn joint_limit_rows_into(
    model: &Model,
    data: &Data,
    settings: &ControlSettings,
    rows: &mut Vec<(usize, f64)>,
) {
    rows.clear();
    let g = settings.limit_gains;
    let Some(margin) = settings.limit_margin else {
        return;
    };
    for b in 0..model.nbody {
        if let (JointKind::Hinge, Some([lo, hi])) = (model.joint_kind[b], model.joint_range[b]) {
            let (q, d) = (data.qpos[model.qpos_adr[b]], model.dof_adr[b]);
            let v = data.qvel[d];
            let (lo_m, hi_m) = (lo + margin, hi - margin);
            if q < lo_m && v < 0.0 {
                rows.push((d, g.kp * (lo_m - q) - g.kv * v));
            } else if q > hi_m && v > 0.0 {
                rows.push((d, g.kp * (hi_m - q) - g.kv * v));
            }
        }
    }
}
