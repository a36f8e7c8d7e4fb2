//! Inverse kinematics: the pose that best fits marker targets, by damped Gauss–Newton
//! (Levenberg–Marquardt) on the weighted squared marker distances, with hinge angles kept in
//! their ranges. Used for the static pose of scaling and the initial pose of a reconstruction;
//! not part of the control loop (it allocates its small dense matrices).

use super::{integrate_positions, kinematics, marker_jacobians, velocities, Data};
use crate::model::{JointKind, Model};
use nalgebra::{DMatrix, DVector, Vector3};

/// One target: model marker index, where it should be (m, world), weight.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Target {
    /// Marker index in the model.
    pub marker: usize,
    /// Target position.
    pub position: Vector3<f64>,
    /// Weight (1 for markers).
    pub weight: f64,
}

/// Result of a solve.
#[derive(Debug, Clone, PartialEq)]
pub struct Solution {
    /// Iterations used.
    pub iterations: usize,
    /// Root of the weighted mean squared distance (m).
    pub rms: f64,
    /// Distance of each target at the solution (m), in target order.
    pub distances: Vec<f64>,
}

fn cost(model: &Model, data: &mut Data, targets: &[Target]) -> f64 {
    kinematics(model, data);
    targets
        .iter()
        .map(|t| t.weight * (data.marker_pos[t.marker] - t.position).norm_squared())
        .sum()
}

fn clamp_hinges(model: &Model, qpos: &mut [f64]) {
    for b in 0..model.nbody {
        if let (JointKind::Hinge, Some([lo, hi])) = (model.joint_kind[b], model.joint_range[b]) {
            let a = model.qpos_adr[b];
            qpos[a] = qpos[a].clamp(lo, hi);
        }
    }
}

/// Move `data.qpos` to the pose that best fits `targets`, starting from its current value.
/// `posture` weighs a pull of every degree of freedom toward that start (regularisation for
/// degrees of freedom the targets do not observe).
pub fn solve_pose(
    model: &Model,
    data: &mut Data,
    targets: &[Target],
    max_iterations: usize,
    posture: f64,
) -> Solution {
    let nv = model.nv;
    let wsum: f64 = targets.iter().map(|t| t.weight).sum::<f64>().max(1e-12);
    data.qvel.iter_mut().for_each(|v| *v = 0.0);
    let mut mu = 1e-3;
    let mut current = cost(model, data, targets);
    let mut trial = vec![0.0; model.nq];
    let mut iterations = 0;
    let mut offset = vec![0.0; nv]; // accumulated step from the start, for the posture term
    let mut jtj = DMatrix::<f64>::zeros(nv, nv);
    let mut nonzero: Vec<usize> = Vec::with_capacity(nv);
    for it in 0..max_iterations {
        iterations = it + 1;
        velocities(model, data);
        marker_jacobians(model, data);
        // JᵀWJ over each row's nonzeros only (a marker's row is zero off its body's path):
        // the lower triangle, column by column (contiguous), then mirrored.
        jtj.fill(0.0);
        let mut jtr = DVector::<f64>::zeros(nv);
        for t in targets {
            let r = t.position - data.marker_pos[t.marker];
            let base = 3 * nv * t.marker;
            for a in 0..3 {
                let row = &data.marker_jac[base + a * nv..base + (a + 1) * nv];
                nonzero.clear();
                nonzero.extend((0..nv).filter(|&i| row[i] != 0.0));
                for (k, &i) in nonzero.iter().enumerate() {
                    let wi = t.weight * row[i];
                    jtr[i] += wi * r[a];
                    let mut col = jtj.column_mut(i);
                    for &j in &nonzero[k..] {
                        col[j] += wi * row[j];
                    }
                }
            }
        }
        jtj.fill_upper_triangle_with_lower_triangle();
        for i in 0..nv {
            jtr[i] -= posture * offset[i];
        }
        let mut accepted = false;
        let mut converged = false;
        for _ in 0..10 {
            let mut a = jtj.clone();
            for i in 0..nv {
                a[(i, i)] += posture + mu * (1.0 + jtj[(i, i)]);
            }
            let Some(chol) = a.cholesky() else {
                mu *= 10.0;
                continue;
            };
            let step = chol.solve(&jtr);
            let saved = data.qpos.clone();
            integrate_positions(model, &saved, step.as_slice(), 1.0, &mut trial);
            clamp_hinges(model, &mut trial);
            data.qpos.copy_from_slice(&trial);
            let reg: f64 = (0..nv).map(|i| (offset[i] + step[i]).powi(2)).sum::<f64>() * posture;
            let c = cost(model, data, targets);
            let old_reg: f64 = offset.iter().map(|o| o * o).sum::<f64>() * posture;
            if c + reg < current + old_reg {
                for i in 0..nv {
                    offset[i] += step[i];
                }
                let gain = current - c;
                current = c;
                mu = (mu / 3.0).max(1e-9);
                accepted = true;
                // Converged: the step is below 0.01 µm per metre, or the cost fell by less
                // than 1e-8 of itself (the fit's distances by 5e-9 of theirs).
                converged = step.amax() < 1e-8 || gain.abs() <= 1e-8 * current + 1e-14 * wsum;
                break;
            }
            data.qpos.copy_from_slice(&saved);
            mu *= 4.0;
        }
        if !accepted || converged {
            break;
        }
    }
    kinematics(model, data);
    let distances: Vec<f64> = targets
        .iter()
        .map(|t| (data.marker_pos[t.marker] - t.position).norm())
        .collect();
    Solution {
        iterations,
        rms: (current / wsum).sqrt(),
        distances,
    }
}
