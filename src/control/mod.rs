//! The prioritised operational-space marker controller (`METHOD.md` §2): per level, the task
//! inertia Λ = (J̃ A⁻¹ J̃ᵀ)⁺ with a singularity-robust inverse, dynamically consistent null
//! spaces applied recursively, bias-acceleration (J̇q̇) compensation, then a posture and
//! damping task in the remaining null space.

pub mod hierarchy;

use crate::dynamics::{self, Data};
use crate::model::{JointKind, Model};
use nalgebra::{DMatrix, DVector, UnitQuaternion, Vector3};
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

/// Scratch for the controller, sized for the model.
#[derive(Debug, Clone)]
pub struct ControlData {
    null: DMatrix<f64>,
    gamma: DVector<f64>,
    /// Joint torques Γ of the last step (the root's six are its residual wrench).
    pub torque: Vec<f64>,
    /// Rank kept per task at the last step (the joint-limit task first when active).
    pub rank: Vec<usize>,
    /// Hinges held at the last step: at a limit, or not observed by any tracked marker.
    pub limits_active: usize,
}

impl ControlData {
    /// Workspace for `model`.
    pub fn new(model: &Model) -> ControlData {
        ControlData {
            null: DMatrix::identity(model.nv, model.nv),
            gamma: DVector::zeros(model.nv),
            torque: vec![0.0; model.nv],
            rank: Vec::new(),
            limits_active: 0,
        }
    }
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

/// The marker-space control law for one step: Γ = Σ_levels J̃ᵀ F + N_pᵀ A (posture), from
/// the state in `data` (kinematics, velocities, bias forces, mass matrix and its factor, and
/// marker Jacobians must be current). `levels[i]` lists the targets of level i; `q_ref` is
/// the posture reference. Writes Γ to `cd.torque`.
#[allow(clippy::needless_range_loop)] // matrix code reads best with indices
pub fn marker_space_step(
    model: &Model,
    data: &Data,
    cd: &mut ControlData,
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
    let mut scale: Option<f64> = None;
    // Tasks in priority order: joint limits (hinges near a limit and moving toward it),
    // then the marker levels. Each is (J, F* − J̇q̇).
    let mut tasks: Vec<(DMatrix<f64>, DVector<f64>, bool)> = Vec::with_capacity(levels.len() + 1);
    let mut limits = joint_limit_rows(model, data, settings);
    // Hinges no tracked marker observes (e.g. the toes without toe markers) would drift: hold
    // them at the reference pose with the same top-priority mechanism.
    let mut dq_ref = vec![0.0; n];
    configuration_difference(model, &data.qpos, q_ref, &mut dq_ref);
    for b in 0..model.nbody {
        if model.joint_kind[b] != JointKind::Hinge {
            continue;
        }
        let d = model.dof_adr[b];
        let observed = levels.iter().flatten().any(|t| {
            let base = 3 * n * t.marker;
            (0..3).any(|a| data.marker_jac[base + a * n + d] != 0.0)
        });
        if !observed && !limits.iter().any(|&(k, _)| k == d) {
            let g = settings.limit_gains;
            limits.push((d, -g.kp * dq_ref[d] - g.kv * data.qvel[d]));
        }
    }
    if !limits.is_empty() {
        let mut j = DMatrix::<f64>::zeros(limits.len(), n);
        let mut rhs = DVector::<f64>::zeros(limits.len());
        for (r, &(dof, acc)) in limits.iter().enumerate() {
            j[(r, dof)] = 1.0;
            rhs[r] = acc;
        }
        tasks.push((j, rhs, true));
    }
    cd.limits_active = limits.len();
    for (li, targets) in levels.iter().enumerate() {
        if targets.is_empty() {
            continue;
        }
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
        let (j, rhs) = compress_rows(model, data, targets, j, rhs);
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
        if let Some(sc) = scale {
            if !is_limit && mm.trace() < 1e-9 * sc * settings.singular_threshold {
                cd.rank.push(0);
                continue;
            }
        }
        let eig = nalgebra::SymmetricEigen::new(mm);
        // Thresholds are relative to the first level's largest eigenvalue: a lower level whose
        // task lies entirely in the range of the levels above has only rounding noise left.
        let largest = eig.eigenvalues.iter().fold(0.0f64, |a, &b| a.max(b));
        let cutoff = if is_limit {
            // Unit rows on distinct hinges: well conditioned, invert exactly.
            largest * 1e-12
        } else {
            *scale.get_or_insert(largest) * settings.singular_threshold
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

/// Hinges beyond `limit_margin` inside their range and moving further out: (dof, desired
/// acceleration back to the margin).
fn joint_limit_rows(model: &Model, data: &Data, settings: &ControlSettings) -> Vec<(usize, f64)> {
    let mut rows = Vec::new();
    let g = settings.limit_gains;
    let Some(margin) = settings.limit_margin else {
        return rows;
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
    rows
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
) -> (DMatrix<f64>, DVector<f64>) {
    let n = j.ncols();
    let mut bodies: Vec<usize> = targets
        .iter()
        .map(|t| model.marker_body[t.marker])
        .collect();
    bodies.sort_unstable();
    bodies.dedup();
    if bodies.len() == targets.len() {
        return (j, rhs); // one marker per body: nothing to compress
    }
    let mut out_rows: Vec<(Vec<f64>, f64)> = Vec::with_capacity(rhs.len());
    for b in bodies {
        let idx: Vec<usize> = (0..targets.len())
            .filter(|&t| model.marker_body[targets[t].marker] == b)
            .collect();
        if idx.len() == 1 {
            for a in 0..3 {
                let r = 3 * idx[0] + a;
                out_rows.push((j.row(r).iter().copied().collect(), rhs[r]));
            }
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
    (jc, rc)
}
