//! The prioritised marker-space control law: the fast u-space form against the reference
//! written out with n × n projectors and eigen-decompositions, strict priority (a lower level
//! never changes what a higher level's markers do), the accelerations it reports, the
//! posture task staying in the null space, and no allocation per step.

use markerspace::control::dense::{marker_space_step_dense, DenseControlData};
use markerspace::control::hierarchy::assign_levels;
use markerspace::control::{marker_space_step, ControlData, ControlSettings, MarkerTarget};
use markerspace::dynamics::{self, Data};
use markerspace::model::default::{generic, Subject, Variant};
use markerspace::model::{JointKind, Model};

mod common;

#[global_allocator]
static A: common::alloc::Counting = common::alloc::Counting;

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
}

/// A model at a moderately bent random pose with random velocities, all quantities current.
fn setup(v: Variant, seed: u64) -> (Model, Data, Vec<f64>) {
    let m = Model::build(&generic(v, &Subject::default())).unwrap();
    let mut d = Data::new(&m);
    let mut r = Rng(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1);
    for b in 0..m.nbody {
        let a = m.qpos_adr[b];
        match m.joint_kind[b] {
            JointKind::Free => {
                d.qpos[a..a + 3].copy_from_slice(&[r.next(), r.next(), 1.0]);
                let h = 0.3 * r.next();
                d.qpos[a + 3..a + 7].copy_from_slice(&[h.cos(), 0.0, 0.0, h.sin()]);
            }
            JointKind::Ball => {
                let w = [r.next() * 0.2, r.next() * 0.2, r.next() * 0.2];
                let n = (1.0 + w.iter().map(|x| x * x).sum::<f64>()).sqrt();
                d.qpos[a..a + 4].copy_from_slice(&[1.0 / n, w[0] / n, w[1] / n, w[2] / n]);
            }
            JointKind::Hinge => d.qpos[a] = 0.3 * r.next(),
        }
    }
    for k in 0..m.nv {
        d.qvel[k] = r.next();
    }
    let q_ref = d.qpos.clone();
    // Move the state away from the reference so the posture task acts.
    for k in 7..m.nq {
        d.qpos[k] += 0.01 * r.next();
    }
    for b in 0..m.nbody {
        if m.joint_kind[b] == JointKind::Ball {
            let a = m.qpos_adr[b];
            let n = d.qpos[a..a + 4].iter().map(|x| x * x).sum::<f64>().sqrt();
            d.qpos[a..a + 4].iter_mut().for_each(|x| *x /= n);
        }
    }
    dynamics::state_for_control(&m, &mut d);
    (m, d, q_ref)
}

/// Targets a few cm from every marker, with random desired velocities and accelerations.
fn targets(d: &Data, levels: &[Vec<usize>], seed: u64) -> Vec<Vec<MarkerTarget>> {
    let mut r = Rng(seed | 1);
    levels
        .iter()
        .map(|l| {
            l.iter()
                .map(|&mk| {
                    let p = d.marker_pos[mk];
                    let mut x = [[0.0; 3]; 3];
                    for a in 0..3 {
                        x[0][a] = p[a] + 0.02 * r.next();
                        x[1][a] = 0.5 * r.next();
                        x[2][a] = 5.0 * r.next();
                    }
                    MarkerTarget { marker: mk, x }
                })
                .collect()
        })
        .collect()
}

/// J q̈ + J̇q̇ for marker `mk`.
fn marker_acc(m: &Model, d: &Data, qacc: &[f64], mk: usize) -> [f64; 3] {
    let n = m.nv;
    let mut out = [0.0; 3];
    for (a, o) in out.iter_mut().enumerate() {
        let row = &d.marker_jac[3 * n * mk + a * n..3 * n * mk + (a + 1) * n];
        *o = row.iter().zip(qacc).map(|(j, q)| j * q).sum::<f64>() + d.marker_bias[mk][a];
    }
    out
}

fn rel_diff(a: &[f64], b: &[f64]) -> f64 {
    let num = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt();
    let den = b.iter().map(|y| y * y).sum::<f64>().sqrt().max(1e-12);
    num / den
}

fn run_fast(
    m: &Model,
    d: &Data,
    s: &ControlSettings,
    t: &[Vec<MarkerTarget>],
    q_ref: &[f64],
) -> ControlData {
    let mut cd = ControlData::new(m);
    cd.count_ranks = true;
    marker_space_step(m, d, &mut cd, s, t, q_ref);
    cd
}

#[test]
fn the_fast_law_matches_the_dense_reference_split_or_whole() {
    for v in [Variant::Default, Variant::Paper] {
        for seed in 1..4 {
            let (m, d, q_ref) = setup(v, seed);
            let all: Vec<usize> = (0..m.marker_name.len()).collect();
            let hierarchy = assign_levels(&m, &all);
            // The same law, evaluated differently (Gram matrices and one Cholesky factor per
            // level against projectors and eigen-decompositions): equal up to rounding.
            // A first level of the pelvis alone: with the root first it is the exact root
            // task, and the cutoff's reference comes from the next level.
            let pelvis: Vec<usize> = all
                .iter()
                .copied()
                .filter(|&k| m.marker_body[k] == 0)
                .collect();
            let others: Vec<usize> = all
                .iter()
                .copied()
                .filter(|&k| m.marker_body[k] != 0)
                .collect();
            for (levels, root_first) in [
                (vec![all.clone()], false),
                (hierarchy.clone(), false),
                (vec![all.clone()], true),
                (hierarchy.clone(), true),
                (vec![pelvis.clone(), others.clone()], true),
                (vec![pelvis, others], false),
            ] {
                let t = targets(&d, &levels, seed);
                let s = ControlSettings {
                    root_first,
                    ..Default::default()
                };
                let fast = run_fast(&m, &d, &s, &t, &q_ref);
                let mut dense = DenseControlData::new(&m);
                marker_space_step_dense(&m, &d, &mut dense, &s, &t, &q_ref);
                let e = rel_diff(&fast.torque, &dense.torque);
                assert!(
                    e < 1e-10,
                    "{v:?} seed {seed}, {} levels, root first {root_first}: torques differ by {e:.2e} (relative)",
                    levels.len()
                );
                assert_eq!(fast.rank, dense.rank, "ranks kept per level");
                if root_first {
                    // Below the root's exact task the subtrees share no column: split (the
                    // default) or on all DOFs at once, the same law.
                    assert_eq!(fast.rank[0], 6, "the root's task comes first, with rank 6");
                    let mut whole = ControlData::new(&m);
                    whole.count_ranks = true;
                    whole.split_subtrees = false;
                    marker_space_step(&m, &d, &mut whole, &s, &t, &q_ref);
                    let e = rel_diff(&fast.torque, &whole.torque);
                    assert!(
                        e < 1e-10,
                        "{v:?} seed {seed}: split and whole differ by {e:.2e}"
                    );
                    assert_eq!(fast.rank, whole.rank);
                }
            }
        }
    }
}

#[test]
fn the_reported_accelerations_are_those_the_torques_produce() {
    let (m, d, q_ref) = setup(Variant::Default, 7);
    let all: Vec<usize> = (0..m.marker_name.len()).collect();
    let t = targets(&d, &assign_levels(&m, &all), 7);
    let cd = run_fast(&m, &d, &ControlSettings::default(), &t, &q_ref);
    let n = m.nv;
    let a_qacc: Vec<f64> = (0..n)
        .map(|i| {
            (0..n)
                .map(|k| d.mass_matrix[i * n + k] * cd.qacc[k])
                .sum::<f64>()
                + d.bias[i]
        })
        .collect();
    let e = rel_diff(&a_qacc, &cd.torque);
    assert!(e < 1e-10, "A q̈ + b + g differs from Γ by {e:.2e}");
}

/// The state of `d` with the joints moved by `dq` (hinges and the first ball coordinate
/// turned a little, the root translated by `shift`), all quantities current.
fn moved(m: &Model, d: &Data, dq: f64, shift: [f64; 3]) -> Data {
    let mut e = d.clone();
    for (q, s) in e.qpos.iter_mut().zip(shift) {
        *q += s;
    }
    for b in 1..m.nbody {
        let a = m.qpos_adr[b];
        match m.joint_kind[b] {
            JointKind::Hinge => e.qpos[a] += dq,
            JointKind::Ball => {
                let (c, s) = ((dq / 2.0).cos(), (dq / 2.0).sin());
                let q = [e.qpos[a], e.qpos[a + 1], e.qpos[a + 2], e.qpos[a + 3]];
                // q ⊗ (c, s, 0, 0): a turn about the child's x axis.
                e.qpos[a..a + 4].copy_from_slice(&[
                    q[0] * c - q[1] * s,
                    q[0] * s + q[1] * c,
                    q[2] * c + q[3] * s,
                    q[3] * c - q[2] * s,
                ]);
            }
            JointKind::Free => {}
        }
    }
    dynamics::state_for_control(m, &mut e);
    e
}

/// Two rates: a step between formations solves the structure formed before for its own
/// state. At the state it was formed in, that is the formed step itself; the structure is
/// formed again when the targets change or a marker moves `refresh_m` relative to the root,
/// not when the whole body moves along; its torques are those of its own state's dynamics,
/// A q̈ + b + g = Γ; and a solve that would miss the first level's accelerations by more
/// than the tolerance is rejected for a formed step.
#[test]
fn a_structure_formed_before_serves_until_the_markers_move() {
    let (m, d, q_ref) = setup(Variant::Default, 4);
    let all: Vec<usize> = (0..m.marker_name.len()).collect();
    let levels = assign_levels(&m, &all);
    // Targets the model is near, as in a tracked capture: its own markers where they are
    // and as they move (moderate accelerations).
    let t: Vec<Vec<MarkerTarget>> = levels
        .iter()
        .map(|l| {
            l.iter()
                .map(|&mk| {
                    let p = d.marker_pos[mk];
                    let (w, v) = d.cvel[m.marker_body[mk]];
                    let pv = v + w.cross(&(p - d.origin));
                    MarkerTarget {
                        marker: mk,
                        x: [[p.x, p.y, p.z], [pv.x, pv.y, pv.z], [0.0; 3]],
                    }
                })
                .collect()
        })
        .collect();
    let s = ControlSettings::default();
    assert!(s.refresh_m > 0.0);
    let every = ControlSettings {
        refresh_m: 0.0,
        ..s.clone()
    };
    let mut cd = ControlData::new(&m);
    marker_space_step(&m, &d, &mut cd, &s, &t, &q_ref);
    assert_eq!(cd.formations, 1);
    let formed = (cd.qacc.clone(), cd.torque.clone());
    marker_space_step(&m, &d, &mut cd, &s, &t, &q_ref);
    assert_eq!(cd.formations, 1, "the same state formed it again");
    assert_eq!(
        cd.qacc, formed.0,
        "q̈ from the formed structure at its own state"
    );
    let e = rel_diff(&cd.torque, &formed.1);
    assert!(
        e < 1e-12,
        "Γ differs by {e:.2e} at the state it was formed in"
    );

    // The whole body carried 0.5 m along: the same structure, and the result of forming it
    // there (the law's quantities are about the root's origin).
    let along = moved(&m, &d, 0.0, [0.5, -0.3, 0.0]);
    let shift = |t: &[Vec<MarkerTarget>]| -> Vec<Vec<MarkerTarget>> {
        t.iter()
            .map(|l| {
                l.iter()
                    .map(|tg| {
                        let mut x = tg.x;
                        x[0][0] += 0.5;
                        x[0][1] -= 0.3;
                        MarkerTarget { x, ..*tg }
                    })
                    .collect()
            })
            .collect()
    };
    let t_along = shift(&t);
    marker_space_step(&m, &along, &mut cd, &s, &t_along, &q_ref);
    assert_eq!(cd.formations, 1, "a translation formed it again");
    let fresh = run_fast(&m, &along, &every, &t_along, &q_ref);
    let e = rel_diff(&cd.torque, &fresh.torque);
    assert!(
        e < 1e-9,
        "translated: Γ differs from the formed step's by {e:.2e}"
    );

    // Bent a little (the markers move well under `refresh_m`): solved with the old
    // structure, close to the formed step, and consistent with this state's dynamics.
    let bent = moved(&m, &d, 0.002, [0.0; 3]);
    let most = (0..m.marker_name.len())
        .map(|k| (bent.marker_pos[k] - bent.origin - (d.marker_pos[k] - d.origin)).norm())
        .fold(0.0, f64::max);
    assert!(
        most > 1e-3 && most < s.refresh_m,
        "markers moved {most:.4} m"
    );
    marker_space_step(&m, &bent, &mut cd, &s, &t, &q_ref);
    assert_eq!((cd.formations, cd.rejected), (1, 0));
    let n = m.nv;
    let a_qacc: Vec<f64> = (0..n)
        .map(|i| {
            (0..n)
                .map(|k| bent.mass_matrix[i * n + k] * cd.qacc[k])
                .sum::<f64>()
                + bent.bias[i]
        })
        .collect();
    let e = rel_diff(&a_qacc, &cd.torque);
    assert!(e < 1e-10, "A q̈ + b + g differs from Γ by {e:.2e}");
    let fresh = run_fast(&m, &bent, &every, &t, &q_ref);
    let e = rel_diff(&cd.qacc, &fresh.qacc);
    assert!(
        e > 1e-9 && e < 0.05,
        "q̈ differs from the formed step's by {e:.2e}"
    );

    // The same markers asked for large accelerations there: the old rows would miss the
    // first level's by more than the tolerance, so that solve is rejected and the structure
    // formed, with the formed step's result.
    let hard = targets(&bent, &levels, 4);
    marker_space_step(&m, &bent, &mut cd, &s, &hard, &q_ref);
    assert_eq!((cd.formations, cd.rejected), (2, 1));
    let fresh = run_fast(&m, &bent, &every, &hard, &q_ref);
    assert_eq!(cd.qacc, fresh.qacc);

    // Bent further (markers move more than `refresh_m`), or a target dropped: formed again.
    let far = moved(&m, &d, 0.05, [0.0; 3]);
    marker_space_step(&m, &far, &mut cd, &s, &t, &q_ref);
    assert_eq!(cd.formations, 3, "markers moved far, not formed again");
    let mut fewer = t.clone();
    fewer[1].pop();
    marker_space_step(&m, &far, &mut cd, &s, &fewer, &q_ref);
    assert_eq!(cd.formations, 4, "a target dropped, not formed again");
    let fresh = run_fast(&m, &far, &every, &fewer, &q_ref);
    assert_eq!(cd.qacc, fresh.qacc);
}

#[test]
fn lower_levels_and_posture_do_not_disturb_higher_levels() {
    // With a negligible damping threshold the projections are exact: what level 1's markers
    // do cannot depend on level 2 or on the posture task.
    for seed in [3, 11] {
        let (m, d, q_ref) = setup(Variant::Default, seed);
        let all: Vec<usize> = (0..m.marker_name.len()).collect();
        let levels = assign_levels(&m, &all);
        let t = targets(&d, &levels, seed);
        let s = ControlSettings {
            singular_threshold: 1e-9,
            ..Default::default()
        };
        let full = run_fast(&m, &d, &s, &t, &q_ref);
        let top = run_fast(&m, &d, &s, &t[..1], &q_ref);
        let stiff = ControlSettings {
            posture: markerspace::control::Gains::critical(900.0),
            ..s.clone()
        };
        let other_posture = run_fast(&m, &d, &stiff, &t, &q_ref);
        for tg in &t[0] {
            let want = marker_acc(&m, &d, &top.qacc, tg.marker);
            for (what, cd) in [("level 2", &full), ("the posture gains", &other_posture)] {
                let got = marker_acc(&m, &d, &cd.qacc, tg.marker);
                let e = rel_diff(&got, &want);
                assert!(
                    e < 1e-6,
                    "seed {seed}: {what} changed {}'s acceleration by {e:.2e}",
                    m.marker_name[tg.marker]
                );
            }
        }
        // And the levels do act: the full run differs from level 1 alone.
        assert!(rel_diff(&full.torque, &top.torque) > 1e-3);
    }
}

#[test]
fn a_full_rank_level_follows_its_desired_accelerations() {
    // The pelvis markers alone (twelve rows, six DOFs): adding 1 m/s² upward to every
    // marker's desired acceleration — a rigid translation, inside the level's range — must
    // add exactly that to each marker's acceleration (to the damping λ²/(λ² + c²), c = 1e-6
    // of the reference here).
    let (m, d, q_ref) = setup(Variant::Default, 5);
    let pelvis: Vec<usize> = ["LASI", "RASI", "LPSI", "RPSI"]
        .iter()
        .map(|n| m.marker(n).unwrap())
        .collect();
    let t = targets(&d, &[pelvis], 5);
    let s = ControlSettings {
        singular_threshold: 1e-6,
        ..Default::default()
    };
    let cd = run_fast(&m, &d, &s, &t, &q_ref);
    let mut shifted = t.clone();
    for tg in shifted[0].iter_mut() {
        tg.x[2][2] += 1.0;
    }
    let cd2 = run_fast(&m, &d, &s, &shifted, &q_ref);
    for tg in &t[0] {
        let a1 = marker_acc(&m, &d, &cd.qacc, tg.marker);
        let a2 = marker_acc(&m, &d, &cd2.qacc, tg.marker);
        let moved = [a2[0] - a1[0], a2[1] - a1[1], a2[2] - a1[2]];
        assert!(
            moved[0].abs() < 1e-6 && moved[1].abs() < 1e-6 && (moved[2] - 1.0).abs() < 1e-6,
            "{} moved by {moved:?}",
            m.marker_name[tg.marker]
        );
    }
}

#[test]
fn the_step_allocates_nothing() {
    let (m, d, q_ref) = setup(Variant::Default, 2);
    let all: Vec<usize> = (0..m.marker_name.len()).collect();
    let t = targets(&d, &assign_levels(&m, &all), 2);
    // Steps that form the task structure, and steps that solve the one formed before.
    for refresh_m in [0.0, 0.01] {
        let s = ControlSettings {
            refresh_m,
            ..ControlSettings::default()
        };
        let mut cd = ControlData::new(&m);
        marker_space_step(&m, &d, &mut cd, &s, &t, &q_ref);
        let n = common::alloc::allocations_in(|| {
            for _ in 0..3 {
                marker_space_step(&m, &d, &mut cd, &s, &t, &q_ref);
            }
        });
        assert_eq!(
            n, 0,
            "allocations in the control step (refresh {refresh_m} m)"
        );
        assert_eq!(cd.formations, if refresh_m > 0.0 { 1 } else { 4 });
    }
}

/// With joint limits on: a hinge (the elbow) and a ball joint's coordinate (the knee's
/// flexion, three rotations in the default model) past their margins and moving out get the
/// top-priority task that stops them — the coordinate's acceleration is the one asked — and
/// the fast law still equals the dense reference.
#[test]
fn joint_limits_stop_hinges_and_ball_coordinates_at_their_margins() {
    use markerspace::model::ball_angles;
    let (m, mut d, q_ref) = setup(Variant::Default, 3);
    let elbow = m.body("ulna_l").unwrap();
    let knee = m.body("tibia_r").unwrap();
    assert_eq!(m.joint_kind[knee], JointKind::Ball);
    // The elbow over-extended (range 0°…150°) and extending; the knee hyperextended
    // (flexion −10°…150°, flexion about −Z) and extending further.
    d.qpos[m.qpos_adr[elbow]] = -0.05;
    d.qvel[m.dof_adr[elbow]] = -1.0;
    let h = -15f64.to_radians() / 2.0;
    let a = m.qpos_adr[knee];
    d.qpos[a..a + 4].copy_from_slice(&[h.cos(), 0.0, 0.0, -h.sin()]);
    let dk = m.dof_adr[knee];
    d.qvel[dk..dk + 3].copy_from_slice(&[0.0, 0.0, 2.0]);
    dynamics::state_for_control(&m, &mut d);
    let theta = ball_angles(
        &m.ball_coordinates[knee],
        [d.qpos[a], d.qpos[a + 1], d.qpos[a + 2], d.qpos[a + 3]],
    );
    assert!(
        (theta[0] + 15f64.to_radians()).abs() < 1e-9,
        "knee flexion {:.2}°",
        theta[0].to_degrees()
    );
    let all: Vec<usize> = (0..m.marker_name.len()).collect();
    let t = targets(&d, &assign_levels(&m, &all), 3);
    let s = ControlSettings {
        limit_margin: Some(0.05),
        ..Default::default()
    };
    let fast = run_fast(&m, &d, &s, &t, &q_ref);
    let mut dense = DenseControlData::new(&m);
    marker_space_step_dense(&m, &d, &mut dense, &s, &t, &q_ref);
    let e = rel_diff(&fast.torque, &dense.torque);
    assert!(e < 1e-10, "torques differ by {e:.2e} (relative)");
    assert!(fast.limits_active >= 2, "{} joint rows", fast.limits_active);
    let g = s.limit_gains;
    // Elbow: q̈ = kp (margin − q) − kv q̇.
    let (q, v) = (d.qpos[m.qpos_adr[elbow]], d.qvel[m.dof_adr[elbow]]);
    let want = g.kp * (0.05 - q) - g.kv * v;
    let got = fast.qacc[m.dof_adr[elbow]];
    assert!(
        (got - want).abs() < 1e-6 * want.abs(),
        "elbow q̈ {got} vs {want}"
    );
    // Knee flexion: about −Z with the other two angles zero, θ̇ = −ω_z and θ̈ = −ω̇_z.
    let lo_m = -10f64.to_radians() + 0.05;
    let rate = -d.qvel[dk + 2];
    let want = g.kp * (lo_m - theta[0]) - g.kv * rate;
    let got = -fast.qacc[dk + 2];
    assert!(
        (got - want).abs() < 1e-6 * want.abs(),
        "knee flexion θ̈ {got} vs {want}"
    );
}

/// A joint swung fast at its range (the elbow at 20 rad/s, a throwing arm's speed, driven
/// toward a reference pose beyond the range) is braked before the margin's edge and stops
/// there, at either end of the range; the spring–damper alone, started at the edge, let it
/// through by 0.18 rad (10°, past the range itself). The rest of the body is held meanwhile (no marker task here).
#[test]
fn joint_limits_hold_a_fast_joint_within_its_range() {
    let (m, mut d, _) = setup(Variant::Default, 5);
    let elbow = m.body("ulna_l").unwrap();
    let (a, k) = (m.qpos_adr[elbow], m.dof_adr[elbow]);
    let [lo, hi] = m.joint_range[elbow].unwrap();
    let margin = 0.05;
    let s = ControlSettings {
        limit_margin: Some(margin),
        ..Default::default()
    };
    let no_markers: Vec<Vec<MarkerTarget>> = vec![Vec::new()];
    let dt = 2e-4;
    for (start, speed, beyond) in [(lo + 0.6, -20.0, lo - 0.5), (hi - 0.6, 20.0, hi + 0.5)] {
        d.qpos[a] = start;
        d.qvel.fill(0.0);
        d.qvel[k] = speed;
        let mut q_ref = d.qpos.clone();
        q_ref[a] = beyond;
        let mut cd = ControlData::new(&m);
        let (mut lowest, mut highest) = (f64::INFINITY, f64::NEG_INFINITY);
        let mut qtmp = d.qpos.clone();
        for _ in 0..1000 {
            dynamics::state_for_control(&m, &mut d);
            marker_space_step(&m, &d, &mut cd, &s, &no_markers, &q_ref);
            for j in 0..m.nv {
                d.qvel[j] += cd.qacc[j] * dt;
            }
            qtmp.copy_from_slice(&d.qpos);
            dynamics::integrate_positions(&m, &qtmp, &d.qvel, dt, &mut d.qpos);
            lowest = lowest.min(d.qpos[a]);
            highest = highest.max(d.qpos[a]);
        }
        // Stopped at the margin's edge (within 0.02 rad, 1.1°: the braking's last
        // stretch is capped), inside the range, and held there.
        let (lo_m, hi_m) = (lo + margin, hi - margin);
        assert!(
            lowest > lo_m - 0.02 && highest < hi_m + 0.02,
            "elbow from {start:.2} rad at {speed} rad/s: reached {lowest:.3}…{highest:.3} rad, range with margin {lo_m:.3}…{hi_m:.3}"
        );
        let end = d.qpos[a];
        let edge = if speed < 0.0 { lo_m } else { hi_m };
        assert!(
            (end - edge).abs() < 0.02,
            "elbow at {end:.3} rad after 0.2 s, not held at the margin's edge {edge:.3}"
        );
    }
}

/// The root's task comes first only where its markers fix its pose: at least three of them,
/// their second principal spread above 5 mm. Three pelvis markers moved onto a line with the
/// third 2 mm off it do not (spread ≈ 0.9 mm); 20 mm off it they do; two never do.
#[test]
fn the_root_goes_first_only_where_its_markers_fix_its_pose() {
    use markerspace::control::root_first_level;
    let (m, mut d, _) = setup(Variant::Default, 7);
    let settings = ControlSettings::default();
    let on_root: Vec<usize> = ["LASI", "RASI", "SACR"]
        .iter()
        .map(|n| m.marker(n).unwrap())
        .collect();
    let target = |mk: usize| MarkerTarget {
        marker: mk,
        x: [[0.0; 3]; 3],
    };
    let three = vec![on_root.iter().map(|&k| target(k)).collect::<Vec<_>>()];
    let two = vec![on_root[..2].iter().map(|&k| target(k)).collect::<Vec<_>>()];
    let place = |d: &mut Data, off: f64| {
        // LASI and RASI 0.2 m apart along x, SACR midway and `off` beside the line.
        d.marker_pos[on_root[0]] = nalgebra::Vector3::new(0.0, 0.0, 1.0);
        d.marker_pos[on_root[1]] = nalgebra::Vector3::new(0.2, 0.0, 1.0);
        d.marker_pos[on_root[2]] = nalgebra::Vector3::new(0.1, off, 1.0);
    };
    place(&mut d, 0.002);
    assert_eq!(root_first_level(&m, &d, &settings, &three), None);
    place(&mut d, 0.02);
    assert_eq!(root_first_level(&m, &d, &settings, &three), Some(0));
    assert_eq!(root_first_level(&m, &d, &settings, &two), None);
    let off = ControlSettings {
        root_first: false,
        ..ControlSettings::default()
    };
    assert_eq!(root_first_level(&m, &d, &off, &three), None);
}

/// A ball joint's angles are judged against its ranges in the representation nearer them:
/// the shoulder abducted to 120° (adduction −120°, inside its −180°…45° range) with 30° of
/// flexion reads as flexion −150°, 60° past its −90° limit, in `ball_angles`' own
/// representation (|middle angle| ≤ 90°), and the
/// joint-limit task held that arm as if it were past its limit (upper_limb_box with
/// `--joint-limits`: 8.79 / 40.24 mm, 5.52 / 33.30 mm without the false rows). The same arm
/// flexing away from its range at 1 rad/s gets no row; past its real flexion range it does.
#[test]
fn joint_limits_judge_a_ball_joint_in_the_representation_nearer_its_ranges() {
    use markerspace::model::{ball_angles, ball_quat};
    let (m, mut d, _) = setup(Variant::Default, 6);
    // Every other coordinate inside its range and at rest.
    for b in 0..m.nbody {
        let a = m.qpos_adr[b];
        match m.joint_kind[b] {
            JointKind::Free => {}
            JointKind::Ball => d.qpos[a..a + 4].copy_from_slice(&[1.0, 0.0, 0.0, 0.0]),
            JointKind::Hinge => {
                let [lo, hi] = m.joint_range[b].unwrap();
                d.qpos[a] = 0.5 * (lo + hi);
            }
        }
    }
    d.qvel.fill(0.0);
    let shoulder = m.joint_name.iter().position(|j| j == "shoulder_l").unwrap();
    let coords = m.ball_coordinates[shoulder].clone();
    assert_eq!(coords[0].name, "arm_flex_l");
    assert_eq!(coords[1].name, "arm_add_l");
    let q_ref = d.qpos.clone();
    let all: Vec<usize> = (0..m.marker_name.len()).collect();
    let s = ControlSettings {
        limit_margin: Some(0.05),
        ..Default::default()
    };
    let rows_with = |flex: f64, d: &mut Data| {
        let angles = [flex, -120f64.to_radians(), 0.0];
        let (a, k) = (m.qpos_adr[shoulder], m.dof_adr[shoulder]);
        d.qpos[a..a + 4].copy_from_slice(&ball_quat(&coords, angles));
        // Flexing toward its lower limit at 1 rad/s: ω = E θ̇ with θ̇ = (−1, 0, 0), E's first
        // column R₃ᵀR₂ᵀa₁ (θ₃ = 0).
        let r2 = nalgebra::Rotation3::from_axis_angle(
            &nalgebra::Unit::new_normalize(nalgebra::Vector3::from(coords[1].axis)),
            angles[1],
        );
        let w = -(r2.inverse() * nalgebra::Vector3::from(coords[0].axis));
        d.qvel[k..k + 3].copy_from_slice(w.as_slice());
        dynamics::state_for_control(&m, d);
        let t = targets(d, &assign_levels(&m, &all), 6);
        run_fast(&m, d, &s, &t, &q_ref).limits_active
    };
    // The joint rows besides: the toes, which no marker observes.
    let mut rest = d.clone();
    dynamics::state_for_control(&m, &mut rest);
    let t = targets(&rest, &assign_levels(&m, &all), 6);
    let toes = run_fast(&m, &rest, &s, &t, &q_ref).limits_active;
    assert_eq!(toes, 2);
    // Flexion 30°: inside its range (−90°…180°), though `ball_angles` reads it past.
    let raw = ball_angles(&coords, {
        let a = m.qpos_adr[shoulder];
        rows_with(30f64.to_radians(), &mut d);
        [d.qpos[a], d.qpos[a + 1], d.qpos[a + 2], d.qpos[a + 3]]
    });
    assert!(
        raw[0] < coords[0].range[0] - 0.5,
        "the first representation's flexion {:.0}°",
        raw[0].to_degrees()
    );
    assert_eq!(rows_with(30f64.to_radians(), &mut d), toes);
    // Flexion −100°: past its range (−90°) and moving out: held.
    assert_eq!(rows_with(-100f64.to_radians(), &mut d), toes + 1);
}

/// A lower-body marker set: the trunk's, head's and arms' ball joints (and hinges) that no
/// marker observes are held by the joint task, each held axis's acceleration the one asked
/// (−kp (q ⊖ q_ref) − kv q̇ at the limit gains), and the fast law equals the dense reference.
#[test]
fn unobserved_ball_joints_are_held_and_the_fast_law_equals_the_dense_one() {
    let (m, d, q_ref) = setup(Variant::Default, 8);
    let lower: Vec<usize> = (0..m.marker_name.len())
        .filter(|&k| {
            let n = &m.marker_name[k];
            [
                "ASI", "PSI", "SACR", "THI", "KNE", "TIB", "ANK", "HEE", "TOE",
            ]
            .iter()
            .any(|s| n.ends_with(s))
        })
        .collect();
    assert!(lower.len() >= 15, "{} lower-body markers", lower.len());
    let t = targets(&d, &assign_levels(&m, &lower), 8);
    let s = ControlSettings::default();
    let fast = run_fast(&m, &d, &s, &t, &q_ref);
    let mut dense = DenseControlData::new(&m);
    marker_space_step_dense(&m, &d, &mut dense, &s, &t, &q_ref);
    let e = rel_diff(&fast.torque, &dense.torque);
    assert!(e < 1e-10, "torques differ by {e:.2e} (relative)");
    let mut dq = vec![0.0; m.nv];
    markerspace::control::configuration_difference(&m, &d.qpos, &q_ref, &mut dq);
    let g = s.limit_gains;
    for name in ["lumbar", "neck", "shoulder_l", "shoulder_r"] {
        let b = m.joint_name.iter().position(|j| j == name).unwrap();
        assert_eq!(m.joint_kind[b], JointKind::Ball);
        let k = m.dof_adr[b];
        let held = dq[k..k + 3].iter().zip(&d.qvel[k..k + 3]);
        for (axis, ((dq, v), got)) in held.zip(&fast.qacc[k..k + 3]).enumerate() {
            let want = -g.kp * dq - g.kv * v;
            assert!(
                (got - want).abs() < 1e-6 * (1.0 + want.abs()),
                "{name} axis {axis}: q̈ {got} vs {want}"
            );
        }
    }
}

/// The error loop ë = −kp e − kv ė stepped as the simulation steps it (semi-implicit Euler:
/// ė first, then e with the new ė) shrinks just below `Gains::stable_step` and grows just
/// above it, for critically damped, over- and under-damped gains; the defaults' (2500,
/// critically damped) is 16.6 ms, past one step per frame at 50 Hz.
#[test]
fn the_stable_step_is_where_the_stepped_error_loop_stops_shrinking() {
    use markerspace::control::Gains;
    let grows = |g: Gains, h: f64| {
        let (mut e, mut v) = (1.0f64, 0.0f64);
        for _ in 0..20_000 {
            v += h * (-g.kp * e - g.kv * v);
            e += h * v;
            if e.is_nan() || e.abs() >= 1e3 {
                return true;
            }
        }
        e.abs() > 1e-3
    };
    for g in [
        Gains::critical(2500.0),
        Gains::critical(5.0),
        Gains {
            kp: 400.0,
            kv: 40.0,
        },
        Gains {
            kp: 2500.0,
            kv: 20.0,
        },
        Gains {
            kp: 100.0,
            kv: 300.0,
        },
    ] {
        let h = g.stable_step();
        assert!(!grows(g, 0.99 * h), "{g:?}: {h} s");
        assert!(grows(g, 1.01 * h), "{g:?}: {h} s");
    }
    let h = ControlSettings::default().stable_step();
    assert!((h - 0.016569).abs() < 1e-5, "{h}");
    assert!(h < 1.0 / 50.0);
}
