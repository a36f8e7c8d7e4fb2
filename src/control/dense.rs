//! The straightforward form of the control law, kept as the reference the fast one
//! ([`super::marker_space_step`]) is tested and benchmarked against: METHOD.md §2 written out
//! with n × n null-space projectors, A⁻¹J̃ᵀ by triangular solves and Λ from a symmetric
//! eigen-decomposition per level. It allocates per step; do not use it in a loop that matters.

use super::{configuration_difference, ControlSettings, MarkerTarget};
use crate::dynamics::{self, Data};
use crate::model::{JointKind, Model};
use nalgebra::{DMatrix, DVector};

/// Compressed rows, right-hand sides, and the rows of each body: (first, end, markers).
type Compressed = (DMatrix<f64>, DVector<f64>, Vec<(usize, usize, usize)>);

/// Workspace of the reference law.
#[derive(Debug, Clone)]
pub struct DenseControlData {
    null: DMatrix<f64>,
    gamma: DVector<f64>,
    /// Joint torques Γ of the last step.
    pub torque: Vec<f64>,
    /// Rank kept per task at the last step.
    pub rank: Vec<usize>,
}

impl DenseControlData {
    /// Workspace for `model`.
    pub fn new(model: &Model) -> DenseControlData {
        DenseControlData {
            null: DMatrix::identity(model.nv, model.nv),
            gamma: DVector::zeros(model.nv),
            torque: vec![0.0; model.nv],
            rank: Vec::new(),
        }
    }
}

/// The marker-space control law for one step: Γ = Σ_levels J̃ᵀ F + N_pᵀ A (posture), from
/// the state in `data` (kinematics, velocities, bias forces, mass matrix and its factor, and
/// marker Jacobians must be current). `levels[i]` lists the targets of level i; `q_ref` is
/// the posture reference. Writes Γ to `cd.torque`.
#[allow(clippy::needless_range_loop)] // matrix code reads best with indices
pub fn marker_space_step_dense(
    model: &Model,
    data: &Data,
    cd: &mut DenseControlData,
    settings: &ControlSettings,
    levels: &[Vec<MarkerTarget>],
    q_ref: &[f64],
) {
    let n = model.nv;
    cd.null.fill_with_identity();
    cd.gamma.fill(0.0);
    cd.rank.clear();
    let solve = |v: &mut [f64]| dynamics::solve_ltdl(model, data, v);
    let mut col = vec![0.0; n];
    // A level's rows (J, F* − J̇q̇), compressed per body.
    let level_task = |li: usize, targets: &[MarkerTarget]| -> Compressed {
        let g = settings.levels[li.min(settings.levels.len() - 1)];
        let m = 3 * targets.len();
        let mut j = DMatrix::<f64>::zeros(m, n);
        let mut rhs = DVector::<f64>::zeros(m);
        for (t, tg) in targets.iter().enumerate() {
            let base = 3 * n * tg.marker;
            for a in 0..3 {
                let row = &data.marker_jac[base + a * n..base + (a + 1) * n];
                for k in 0..n {
                    j[(3 * t + a, k)] = row[k];
                }
                let xdot: f64 = (0..n).map(|k| row[k] * data.qvel[k]).sum();
                let f_star = tg.x[2][a]
                    + g.kv * (tg.x[1][a] - xdot)
                    + g.kp * (tg.x[0][a] - data.marker_pos[tg.marker][a]);
                rhs[3 * t + a] = f_star - data.marker_bias[tg.marker][a];
            }
        }
        compress_rows(model, data, targets, j, rhs)
    };
    // The cutoff's reference: the largest mean over one body's markers of the diagonal of
    // J A⁻¹ Jᵀ (trace of its rows / 3 per marker) at the reference level, unprojected.
    let root_level = super::root_first_level(model, data, settings, levels);
    let reference = match super::reference_level(model, levels, root_level) {
        None => 0.0,
        Some(li) => {
            let (j, _, groups) = level_task(li, &levels[li]);
            let mut diag = vec![0.0; j.nrows()];
            for (r, d) in diag.iter_mut().enumerate() {
                col.copy_from_slice(j.row(r).transpose().as_slice());
                solve(&mut col);
                *d = (0..n).map(|k| j[(r, k)] * col[k]).sum();
            }
            groups
                .iter()
                .map(|&(a, b, k)| diag[a..b].iter().sum::<f64>() / (3 * k) as f64)
                .fold(0.0f64, f64::max)
        }
    };
    // Tasks in priority order: the root's pose when its markers fix it (exactly), joint
    // limits and unobserved hinges (exactly), then the marker levels. Each is
    // (J, F* − J̇q̇, exact).
    let mut tasks: Vec<(DMatrix<f64>, DVector<f64>, bool)> = Vec::with_capacity(levels.len() + 2);
    if let Some(li) = root_level {
        let root: Vec<MarkerTarget> = levels[li]
            .iter()
            .filter(|t| model.marker_body[t.marker] == 0)
            .copied()
            .collect();
        let (j, rhs, _) = level_task(li, &root);
        tasks.push((j, rhs, true));
    }
    let mut limits = super::joint_limit_rows(model, data, settings);
    // Hinges no tracked marker observes (e.g. the toes without toe markers) would drift: hold
    // them at the reference pose with the same top-priority mechanism.
    let mut dq_ref = vec![0.0; n];
    configuration_difference(model, &data.qpos, q_ref, &mut dq_ref);
    // So would ball joints no marker observes (a lower-body marker set's trunk and arms):
    // held the same way, one row per axis, unless a limit row holds one of their coordinates.
    let observed = |d: usize| {
        levels.iter().flatten().any(|t| {
            let base = 3 * n * t.marker;
            (0..3).any(|a| data.marker_jac[base + a * n + d] != 0.0)
        })
    };
    let limited = limits.len();
    let g = settings.limit_gains;
    let hold = |k: usize| super::JointRow::hinge(k, -g.kp * dq_ref[k] - g.kv * data.qvel[k]);
    for b in 0..model.nbody {
        let d = model.dof_adr[b];
        match model.joint_kind[b] {
            JointKind::Hinge => {
                if !observed(d) && !limits.iter().any(|l| l.dof == d) {
                    limits.push(hold(d));
                }
            }
            JointKind::Ball => {
                if !(d..d + 3).any(observed) && !limits[..limited].iter().any(|l| l.dof == d) {
                    limits.extend((d..d + 3).map(hold));
                }
            }
            JointKind::Free => {}
        }
    }
    if !limits.is_empty() {
        let mut j = DMatrix::<f64>::zeros(limits.len(), n);
        let mut rhs = DVector::<f64>::zeros(limits.len());
        for (r, l) in limits.iter().enumerate() {
            let nd = model.joint_kind[model.dof_body[l.dof]].sizes().1;
            for k in 0..nd {
                j[(r, l.dof + k)] = l.coef[k];
            }
            rhs[r] = l.acc;
        }
        tasks.push((j, rhs, true));
    }
    for (li, targets) in levels.iter().enumerate() {
        let targets: Vec<MarkerTarget> = targets
            .iter()
            .filter(|t| Some(li) != root_level || model.marker_body[t.marker] != 0)
            .copied()
            .collect();
        if targets.is_empty() {
            continue;
        }
        let (j, rhs, _) = level_task(li, &targets);
        tasks.push((j, rhs, false));
    }
    for (j, mut rhs, is_limit) in tasks {
        let m = j.nrows();
        // − J A⁻¹ (Γ_p − b − g)
        for k in 0..n {
            col[k] = cd.gamma[k] - data.bias[k];
        }
        solve(&mut col);
        let c = DVector::from_column_slice(&col);
        rhs -= &j * &c;
        let jt = &j * &cd.null; // J̃ = J N_p
                                // Y = A⁻¹ J̃ᵀ (n × m).
        let mut y = jt.transpose();
        for r in 0..m {
            for k in 0..n {
                col[k] = y[(k, r)];
            }
            solve(&mut col);
            for k in 0..n {
                y[(k, r)] = col[k];
            }
        }
        let mm = &jt * &y;
        // A level whose task lies entirely in the range of the levels above has only rounding
        // noise left (trace ~1e-26 of the first level's scale): it can act on nothing.
        if !is_limit && mm.trace() < 1e-9 * reference * settings.singular_threshold {
            cd.rank.push(0);
            continue;
        }
        let eig = nalgebra::SymmetricEigen::new(mm);
        let largest = eig.eigenvalues.iter().fold(0.0f64, |a, &b| a.max(b));
        let cutoff = if is_limit {
            // Unit rows on distinct hinges, the root's pose: well conditioned, invert exactly.
            largest * 1e-12
        } else {
            reference * settings.singular_threshold
        };
        let mut rank = 0;
        // Damped inverse: 1/σ for σ ≫ δ, σ/δ² → 0 for σ ≪ δ, smooth in between, so a
        // direction fades out as it nears a singularity instead of switching off.
        // Λ = U diag(w) Uᵀ, as one product.
        let mut uw = eig.eigenvectors.clone();
        for (i, &ev) in eig.eigenvalues.iter().enumerate() {
            let w = if ev > 0.0 {
                ev / (ev * ev + cutoff * cutoff)
            } else {
                0.0
            };
            if ev > cutoff {
                rank += 1;
            }
            uw.column_mut(i).scale_mut(w);
        }
        let lambda = &uw * eig.eigenvectors.transpose();
        cd.rank.push(rank);
        let f = &lambda * &rhs;
        cd.gamma += jt.transpose() * &f;
        // N ← N (I − J̄ J̃), J̄ = Y Λ.
        let jbar = &y * &lambda;
        let update = &cd.null * (&jbar * &jt);
        cd.null -= update;
    }
    // Posture and damping: Γ += N_pᵀ A (−kp (q ⊖ q_ref) − kv q̇).
    let p = settings.posture;
    let want: Vec<f64> = (0..n)
        .map(|k| -p.kp * dq_ref[k] - p.kv * data.qvel[k])
        .collect();
    let a_want = DVector::from_iterator(
        n,
        (0..n).map(|i| {
            (0..n)
                .map(|k| data.mass_matrix[i * n + k] * want[k])
                .sum::<f64>()
        }),
    );
    cd.gamma += cd.null.transpose() * a_want;
    cd.torque.copy_from_slice(cd.gamma.as_slice());
}

/// The rows of markers on one rigid body span at most its six spatial velocity components:
/// J_b = G S_b with G (3k × 6) the markers' lever arms. With G = Q R (thin QR), the task
/// (Qᵀ J_b, Qᵀ rhs_b) has the same J̃ᵀΛJ̃ and J̃ᵀΛ·rhs as the 3k-row one (Q has orthonormal
/// columns, so (Q X Qᵀ)⁺ = Q X⁺ Qᵀ), in at most six rows: the eigen-decomposition and the
/// products shrink with it.
fn compress_rows(
    model: &Model,
    data: &Data,
    targets: &[MarkerTarget],
    j: DMatrix<f64>,
    rhs: DVector<f64>,
) -> Compressed {
    let n = j.ncols();
    let mut bodies: Vec<usize> = targets
        .iter()
        .map(|t| model.marker_body[t.marker])
        .collect();
    bodies.sort_unstable();
    bodies.dedup();
    if bodies.len() == targets.len() {
        // One marker per body: nothing to compress.
        let groups = (0..targets.len()).map(|t| (3 * t, 3 * t + 3, 1)).collect();
        return (j, rhs, groups);
    }
    let mut out_rows: Vec<(Vec<f64>, f64)> = Vec::with_capacity(rhs.len());
    let mut groups = Vec::new();
    for b in bodies {
        let first = out_rows.len();
        let idx: Vec<usize> = (0..targets.len())
            .filter(|&t| model.marker_body[targets[t].marker] == b)
            .collect();
        if idx.len() == 1 {
            for a in 0..3 {
                let r = 3 * idx[0] + a;
                out_rows.push((j.row(r).iter().copied().collect(), rhs[r]));
            }
            groups.push((first, out_rows.len(), 1));
            continue;
        }
        let k = idx.len();
        let mut g = DMatrix::<f64>::zeros(3 * k, 6);
        for (ii, &t) in idx.iter().enumerate() {
            let d = data.marker_pos[targets[t].marker] - data.origin;
            // v_marker = v_o + ω × d = v_o − [d]× ω.
            let skew = [[0.0, -d.z, d.y], [d.z, 0.0, -d.x], [-d.y, d.x, 0.0]];
            for a in 0..3 {
                for c in 0..3 {
                    g[(3 * ii + a, c)] = -skew[a][c];
                }
                g[(3 * ii + a, 3 + a)] = 1.0;
            }
        }
        let qr = g.qr();
        let (q, r) = (qr.q(), qr.r());
        let scale = (0..r.nrows())
            .map(|i| r[(i, i)].abs())
            .fold(0.0f64, f64::max);
        for c in 0..q.ncols() {
            // Two markers leave the rotation about their common line unobserved: its row is
            // zero up to rounding and is dropped.
            if r[(c, c)].abs() < 1e-9 * scale {
                continue;
            }
            let mut row = vec![0.0; n];
            let mut r = 0.0;
            for (ii, &t) in idx.iter().enumerate() {
                for a in 0..3 {
                    let w = q[(3 * ii + a, c)];
                    if w != 0.0 {
                        let src = 3 * t + a;
                        for (x, v) in row.iter_mut().zip(j.row(src).iter()) {
                            *x += w * v;
                        }
                        r += w * rhs[src];
                    }
                }
            }
            out_rows.push((row, r));
        }
        groups.push((first, out_rows.len(), k));
    }
    let m = out_rows.len();
    let mut jc = DMatrix::<f64>::zeros(m, n);
    let mut rc = DVector::<f64>::zeros(m);
    for (i, (row, r)) in out_rows.into_iter().enumerate() {
        for k in 0..n {
            jc[(i, k)] = row[k];
        }
        rc[i] = r;
    }
    (jc, rc, groups)
}
