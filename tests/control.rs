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
    let s = ControlSettings::default();
    let mut cd = ControlData::new(&m);
    marker_space_step(&m, &d, &mut cd, &s, &t, &q_ref);
    let n = common::alloc::allocations_in(|| {
        for _ in 0..3 {
            marker_space_step(&m, &d, &mut cd, &s, &t, &q_ref);
        }
    });
    assert_eq!(n, 0, "allocations in the control step");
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
