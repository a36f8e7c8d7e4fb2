//! Inverse kinematics: the pose that best fits marker targets, by damped Gauss–Newton
//! (Levenberg–Marquardt) on the weighted squared marker distances, with hinge angles kept in
//! their ranges (a hinge pinned at a limit it is pushed against is left out of the step:
//! projected Gauss–Newton). JᵀWJ has the tree's sparsity and is factored by the same LTDL
//! as the mass matrix. Used for the static pose of scaling, the placement refinement and the
//! initial pose of a reconstruction; not part of the control loop (its workspace is
//! allocated once per solve).

use super::{integrate_positions, kinematics, ltdl_in_place, ltdl_solve, Data};
use crate::model::{JointKind, Model};
use nalgebra::{Matrix3, Vector3};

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
    solve_pose_weighted(
        model,
        data,
        targets,
        max_iterations,
        &vec![posture; model.nv],
    )
}

/// [`solve_pose`] with a posture weight per degree of freedom: a large one holds that DOF
/// where it starts (the thoracic joint in a static pose, which the trunk's markers do not
/// tell from the lumbar joint's).
pub fn solve_pose_weighted(
    model: &Model,
    data: &mut Data,
    targets: &[Target],
    max_iterations: usize,
    posture: &[f64],
) -> Solution {
    let nv = model.nv;
    let wsum: f64 = targets.iter().map(|t| t.weight).sum::<f64>().max(1e-12);
    data.qvel.iter_mut().for_each(|v| *v = 0.0);
    // Hinges with a range: (DOF, lower, upper, qpos address), kept in it by each step.
    let hinges: Vec<(usize, f64, f64, usize)> = (0..model.nbody)
        .filter_map(|b| match (model.joint_kind[b], model.joint_range[b]) {
            (JointKind::Hinge, Some([lo, hi])) => {
                Some((model.dof_adr[b], lo, hi, model.qpos_adr[b]))
            }
            _ => None,
        })
        .collect();
    // A start past a range (a simulated pose the joint limits' backstop let go there) is
    // first put back into it: every step is clamped into the ranges, so from outside each
    // one would also carry that jump, and where the jump costs more than the step gains no
    // step is ever accepted (the solve returned its start unchanged).
    for &(_, lo, hi, adr) in &hinges {
        data.qpos[adr] = data.qpos[adr].clamp(lo, hi);
    }
    let mut mu = 1e-3;
    let mut current = cost(model, data, targets);
    let mut trial = vec![0.0; model.nq];
    let mut iterations = 0;
    // The step accumulated from the start, for the posture term.
    let mut offset = vec![0.0; nv];
    let mut jtj = vec![0.0; nv * nv];
    let mut a = vec![0.0; nv * nv];
    let mut jtr = vec![0.0; nv];
    let mut step = vec![0.0; nv];
    let mut saved = vec![0.0; model.nq];
    // Per body: its targets as point masses (weight, first moment, rotational inertia about
    // the origin) and their weighted residuals as a spatial force; then summed over subtrees.
    let mut composite = vec![(0.0, Vector3::zeros(), Matrix3::zeros()); model.nbody];
    let mut pull = vec![(Vector3::zeros(), Vector3::zeros()); model.nbody];
    for it in 0..max_iterations {
        iterations = it + 1;
        // JᵀWJ and JᵀW r as the composite-rigid-body algorithm forms the mass matrix: a
        // marker's Jacobian column of DOF k is v_k + ω_k × r, so Σ w J_kᵀ J_j = S_kᵀ I S_j
        // with I the spatial inertia of the targets as point masses w at their markers, summed
        // over the subtree of k's body; and JᵀW r is S_k · the subtree's (Σ w r × res, Σ w res).
        // The lower triangle (row k, its ancestors' columns): the tree's sparsity, which the
        // LTDL factorisation keeps without fill-in. O(nv · depth) instead of O(targets · path²).
        composite.fill((0.0, Vector3::zeros(), Matrix3::zeros()));
        pull.fill((Vector3::zeros(), Vector3::zeros()));
        for t in targets {
            let b = model.marker_body[t.marker];
            let r = data.marker_pos[t.marker] - data.origin;
            let res = t.position - data.marker_pos[t.marker];
            let w = t.weight;
            let c = &mut composite[b];
            c.0 += w;
            c.1 += w * r;
            c.2 += w * (Matrix3::identity() * r.norm_squared() - r * r.transpose());
            let f = &mut pull[b];
            f.0 += w * r.cross(&res);
            f.1 += w * res;
        }
        for b in (1..model.nbody).rev() {
            if let Some(p) = model.body_parent[b] {
                let (c, f) = (composite[b], pull[b]);
                let e = &mut composite[p];
                e.0 += c.0;
                e.1 += c.1;
                e.2 += c.2;
                pull[p].0 += f.0;
                pull[p].1 += f.1;
            }
        }
        jtj.fill(0.0);
        for k in 0..nv {
            let body = model.dof_body[k];
            let (m, h, j) = composite[body];
            let (w, v) = data.cdof[k];
            // The composite inertia times the column: f = m v + ω × h, n = J ω + h × v.
            let (fn_, ff) = (j * w + h.cross(&v), m * v + w.cross(&h));
            for &jj in std::iter::once(&k).chain(&model.dof_ancestors[k]) {
                let (wj, vj) = data.cdof[jj];
                jtj[k * nv + jj] = wj.dot(&fn_) + vj.dot(&ff);
            }
            let (pn, pf) = pull[body];
            jtr[k] = w.dot(&pn) + v.dot(&pf);
        }
        for i in 0..nv {
            jtr[i] -= posture[i] * offset[i];
        }
        let mut accepted = false;
        let mut converged = false;
        for _ in 0..10 {
            a.copy_from_slice(&jtj);
            for i in 0..nv {
                a[i * nv + i] += posture[i] + mu * (1.0 + jtj[i * nv + i]);
            }
            // Hinges held at a limit they are pushed against are left out of the step
            // (projected Gauss–Newton): a step clamped there afterwards is no longer the
            // solved one, and would be rejected again and again.
            step.copy_from_slice(&jtr);
            for &(d, lo, hi, adr) in &hinges {
                let q = data.qpos[adr];
                if (q <= lo && jtr[d] < 0.0) || (q >= hi && jtr[d] > 0.0) {
                    for j in 0..d {
                        a[d * nv + j] = 0.0;
                    }
                    for i in d + 1..nv {
                        a[i * nv + d] = 0.0;
                    }
                    a[d * nv + d] = 1.0;
                    step[d] = 0.0;
                }
            }
            if !ltdl_in_place(model, &mut a) {
                mu *= 10.0;
                continue;
            }
            ltdl_solve(model, &a, &mut step);
            saved.copy_from_slice(&data.qpos);
            integrate_positions(model, &saved, &step, 1.0, &mut trial);
            for &(_, lo, hi, adr) in &hinges {
                trial[adr] = trial[adr].clamp(lo, hi);
            }
            data.qpos.copy_from_slice(&trial);
            let reg: f64 = (0..nv)
                .map(|i| (offset[i] + step[i]).powi(2) * posture[i])
                .sum::<f64>();
            let c = cost(model, data, targets);
            let old_reg: f64 = (0..nv).map(|i| offset[i].powi(2) * posture[i]).sum::<f64>();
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
                let largest = step.iter().fold(0.0f64, |m, s| m.max(s.abs()));
                converged = largest < 1e-8 || gain.abs() <= 1e-8 * current + 1e-14 * wsum;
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::default::{generic, Subject, Variant};

    /// Every marker as a target of weight 1 where the posed `data` has it.
    fn every_marker_where_it_is(model: &Model, data: &Data) -> Vec<Target> {
        (0..model.marker_name.len())
            .map(|m| Target {
                marker: m,
                position: data.marker_pos[m],
                weight: 1.0,
            })
            .collect()
    }

    /// Targets from a pose with the left elbow hyperextended 20° past its range: the fit
    /// holds the elbow at its limit and converges in a few steps (each step leaves the
    /// pinned hinge out instead of being clamped there and rejected), to the markers within
    /// the centimetre the elbow cannot follow.
    #[test]
    fn a_hinge_pushed_against_its_limit_is_held_there_and_the_fit_converges() {
        let model = Model::build(&generic(Variant::Default, &Subject::default())).unwrap();
        let mut data = Data::new(&model);
        let b = (0..model.nbody)
            .find(|&b| model.joint_name[b] == "elbow_flex_l")
            .unwrap();
        let adr = model.qpos_adr[b];
        let [lo, _] = model.joint_range[b].unwrap();
        data.qpos[adr] = lo - 20f64.to_radians();
        kinematics(&model, &mut data);
        let targets = every_marker_where_it_is(&model, &data);
        data.qpos[adr] = lo + 30f64.to_radians();
        let sol = solve_pose(&model, &mut data, &targets, 100, 1e-6);
        assert_eq!(
            data.qpos[adr],
            lo,
            "elbow at {:.2}°",
            data.qpos[adr].to_degrees()
        );
        assert!(sol.iterations < 30, "{} iterations", sol.iterations);
        let worst = sol.distances.iter().fold(0.0f64, |m, d| m.max(*d));
        assert!(
            sol.rms < 0.01 && worst < 0.05,
            "RMS {:.1} mm, worst {:.1} mm",
            sol.rms * 1e3,
            worst * 1e3
        );
    }

    /// A start with a hinge past its range (the elbow 20° hyperextended, where the targets
    /// want it) and the ankle 5° from the targets' pose: the solve puts the elbow at its
    /// limit and still finds the ankle — before, every step carried the elbow's clamp back
    /// into its range, cost more than the ankle gained and was rejected, and the solve
    /// returned its start.
    #[test]
    fn a_start_past_a_range_is_put_back_into_it_and_the_rest_is_solved() {
        let model = Model::build(&generic(Variant::Default, &Subject::default())).unwrap();
        let mut data = Data::new(&model);
        let hinge = |name: &str| {
            let b = (0..model.nbody)
                .find(|&b| model.joint_name[b] == name)
                .unwrap();
            (model.qpos_adr[b], model.joint_range[b].unwrap())
        };
        let (elbow, [lo, _]) = hinge("elbow_flex_l");
        let (ankle, _) = hinge("ankle_angle_l");
        data.qpos[elbow] = lo - 20f64.to_radians();
        data.qpos[ankle] = -0.4;
        kinematics(&model, &mut data);
        let targets = every_marker_where_it_is(&model, &data);
        data.qpos[ankle] = -0.4 + 5f64.to_radians();
        let sol = solve_pose(&model, &mut data, &targets, 100, 1e-6);
        assert_eq!(data.qpos[elbow], lo);
        assert!(
            (data.qpos[ankle] + 0.4).abs() < 0.2f64.to_radians(),
            "ankle {:.2}° from the targets' pose",
            (data.qpos[ankle] + 0.4).to_degrees()
        );
        assert!(sol.iterations > 1);
    }
}
