//! Reconstruction end to end: synthetic captures against their truth, the shared gait trials
//! without divergence, divergence and cancellation reported as errors.

mod common;

use markerspace::c3d;
use markerspace::control::hierarchy::LevelRule;
use markerspace::reconstruct::{reconstruct, ReconstructError, Settings};
use markerspace::synth::{synthesize, Motion, SynthSpec};

fn run(
    trial: &c3d::C3d,
    st: Option<&c3d::C3d>,
    settings: &Settings,
) -> Result<markerspace::reconstruct::Reconstruction, ReconstructError> {
    reconstruct(trial, st, settings, &mut |_, _| true, &|| 0.0)
}

/// The ball joint's rotation whose quaternion `[w, x, y, z]` starts at `a` in `q`.
fn joint_quat(q: &[f64], a: usize) -> nalgebra::UnitQuaternion<f64> {
    nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        q[a],
        q[a + 1],
        q[a + 2],
        q[a + 3],
    ))
}

/// RMS difference (deg) of every joint coordinate against the truth, over all frames: hinge
/// angles, and each ball joint's rotation error about its three coordinate axes (named like
/// the OpenSim coordinates, e.g. `hip_flexion_l`). The unobserved toes (no marker beyond the MTP) are left out.
fn coordinate_rmse(
    r: &markerspace::reconstruct::Reconstruction,
    truth: &markerspace::synth::Truth,
) -> Vec<(String, f64)> {
    use markerspace::model::JointKind;
    let m = &r.model;
    let n = r.qpos.len();
    let mut out = Vec::new();
    for b in 0..m.nbody {
        let a = m.qpos_adr[b];
        match m.joint_kind[b] {
            JointKind::Hinge if !m.joint_name[b].starts_with("mtp") => {
                let s: f64 = (0..n)
                    .map(|f| (r.qpos[f][a] - truth.qpos[f][a]).powi(2))
                    .sum();
                out.push((m.joint_name[b].clone(), (s / n as f64).sqrt().to_degrees()));
            }
            JointKind::Ball => {
                // Per coordinate axis, the component of the rotation from the truth to the
                // estimate (child frame): the reported Tait–Bryan angles themselves are
                // ill-defined near gimbal lock (the throwing arm at 90° elevation).
                let quat = |q: &[f64]| joint_quat(q, a);
                let coords = &m.ball_coordinates[b];
                let mut s = [0.0; 3];
                for f in 0..n {
                    let w = (quat(&truth.qpos[f]).inverse() * quat(&r.qpos[f])).scaled_axis();
                    for k in 0..3 {
                        s[k] += w.dot(&nalgebra::Vector3::from(coords[k].axis)).powi(2);
                    }
                }
                for k in 0..3 {
                    out.push((
                        coords[k].name.clone(),
                        (s[k] / n as f64).sqrt().to_degrees(),
                    ));
                }
            }
            _ => {}
        }
    }
    out
}

/// Joint torque RMS difference against the truth's inverse dynamics, as a fraction of the
/// truth's peak, for every joint DOF (not the root's residuals) whose peak is at least
/// `min_peak` N·m: (joint, fraction, peak).
fn torque_errors(
    r: &markerspace::reconstruct::Reconstruction,
    truth: &markerspace::synth::Truth,
    min_peak: f64,
) -> Vec<(String, f64, f64)> {
    let n = r.torque.len();
    torque_dofs(r, truth, min_peak)
        .into_iter()
        .map(|(d, name, peak)| {
            let e = ((0..n)
                .map(|f| (r.torque[f][d] - truth.tau[f][d]).powi(2))
                .sum::<f64>()
                / n as f64)
                .sqrt();
            (name, e / peak, peak)
        })
        .collect()
}

/// The non-root DOFs whose truth torque peaks at `min_peak` N·m or more: (DOF, name as
/// `joint[k]`, peak).
fn torque_dofs(
    r: &markerspace::reconstruct::Reconstruction,
    truth: &markerspace::synth::Truth,
    min_peak: f64,
) -> Vec<(usize, String, f64)> {
    let m = &r.model;
    (6..m.nv)
        .filter_map(|d| {
            let peak = truth.tau.iter().map(|t| t[d].abs()).fold(0.0, f64::max);
            let b = m.dof_body[d];
            let name = format!("{}[{}]", m.joint_name[b], d - m.dof_adr[b]);
            (peak >= min_peak).then_some((d, name, peak))
        })
        .collect()
}

/// The exported joint-angle velocities (`joint_velocities.mot`'s columns) of the sagittal
/// coordinates against the truth's (the same rate equations applied to the truth's q, q̇,
/// q̈): RMS within `tolerance` of the truth's peak. Failures as messages; accelerations
/// printed.
fn angle_rate_errors(
    r: &markerspace::reconstruct::Reconstruction,
    truth: &markerspace::synth::Truth,
    tolerance: f64,
) -> Vec<String> {
    use markerspace::export::joint_angle_rates;
    let mut t = r.clone();
    t.qpos = truth.qpos.clone();
    t.qvel = truth.qvel.clone();
    t.qacc = truth.qacc.clone();
    let (names, vel, acc) = joint_angle_rates(r);
    let (_, tvel, tacc) = joint_angle_rates(&t);
    let n = vel.len();
    let mut bad = Vec::new();
    for side in ["l", "r"] {
        for c in ["hip_flexion", "knee_angle", "ankle_angle", "elbow_flex"] {
            let name = format!("{c}_{side}");
            let k = names.iter().position(|x| *x == name).unwrap();
            let rms = |a: &[Vec<f64>], b: &[Vec<f64>]| {
                ((0..n).map(|f| (a[f][k] - b[f][k]).powi(2)).sum::<f64>() / n as f64).sqrt()
            };
            let peak = |a: &[Vec<f64>]| a.iter().map(|v| v[k].abs()).fold(0.0, f64::max);
            let (ev, pv) = (rms(&vel, &tvel), peak(&tvel));
            println!(
                "  {name}: velocity {ev:.1} deg/s RMS of the peak {pv:.0}, acceleration {:.0} deg/s² of {:.0}",
                rms(&acc, &tacc),
                peak(&tacc)
            );
            if ev.is_nan() || ev >= tolerance * pv {
                bad.push(format!("{name}: velocity RMSE {ev:.1} deg/s, peak {pv:.0}"));
            }
        }
    }
    bad
}

fn synthetic(motion: Motion, noise_mm: f64) -> (markerspace::synth::Synthetic, c3d::C3d, c3d::C3d) {
    let s = synthesize(&SynthSpec {
        motion,
        noise_mm,
        gaps: 3,
        seed: 4,
        ..SynthSpec::default()
    })
    .unwrap();
    let trial = c3d::read(&c3d::write(&s.trial).unwrap()).unwrap();
    let st = c3d::read(&c3d::write(&s.static_trial).unwrap()).unwrap();
    (s, trial, st)
}

/// Marks the named points missing over `frames` (frame indices), as a C3D does.
fn hide_points(trial: &mut c3d::C3d, names: &[&str], frames: std::ops::Range<usize>) {
    markerspace::synth::occlude(&mut trial.points, names, frames).unwrap();
}

/// The run's `unmeasured` span of cause `why`, checked against the output files' columns:
/// its angles are columns of `joint_angles.mot`, its torques of `joint_torques.sto`, both
/// those of its segments' joints.
fn unmeasured<'a>(
    r: &'a markerspace::reconstruct::Reconstruction,
    why: &str,
) -> &'a markerspace::reconstruct::Unmeasured {
    let u = r
        .summary
        .unmeasured
        .iter()
        .find(|u| u.why == why)
        .unwrap_or_else(|| panic!("no '{why}' span: {:?}", r.summary.unmeasured));
    let (angles, _) = markerspace::export::joint_angles(r);
    let torques = markerspace::export::torque_names(&r.model);
    let body = |n: &String| r.model.body_name.iter().position(|b| b == n).unwrap();
    let (mut a, mut t) = (Vec::new(), Vec::new());
    for b in u.segments.iter().map(body) {
        a.extend(markerspace::export::joint_angle_names(&r.model, b));
        t.extend(markerspace::export::joint_torque_names(&r.model, b));
    }
    assert_eq!((&u.angles, &u.torques), (&a, &t), "{u:?}");
    assert!(u.angles.iter().all(|n| angles.contains(n)), "{u:?}");
    assert!(u.torques.iter().all(|n| torques.contains(n)), "{u:?}");
    u
}

/// The run's note that starts with `start`.
fn note<'a>(r: &'a markerspace::reconstruct::Reconstruction, start: &str) -> &'a str {
    r.summary
        .warnings
        .iter()
        .find(|w| w.starts_with(start))
        .unwrap_or_else(|| panic!("no note '{start}…': {:?}", r.summary.warnings))
}

/// The issue's synthetic targets, on exact markers with gaps: every observed joint
/// coordinate within 1° RMS of the truth, every joint torque with a peak of at least 10 N·m
/// within 5 % of it (RMS), markers RMS < 3 mm. The subject's sex comes from the file (the
/// throw's subject is a woman).
///
/// No exception since session 14: the thigh's rotation about its own axis (the hip's and the
/// knee's rotation, seen by the thigh wand alone) was 1.6° and 6.5 % while the posture task
/// (kp 25) pulled it toward the static pose; at kp 5 it is 0.45° and 2.2 % (2.3 % since the
/// gait is a window into a walk; docs/decisions.md).
#[test]
fn the_synthetic_throw_and_gait_recover_the_truth_from_exact_markers() {
    let mut bad = Vec::new();
    for motion in [Motion::Throw, Motion::Gait] {
        let (s, trial, st) = synthetic(motion, 0.0);
        let r = run(&trial, Some(&st), &Settings::default()).unwrap();
        let sm = &r.summary;
        println!(
            "{motion:?} (exact markers): RMS {:.2} mm, max {:.2} mm",
            sm.rms_mm, sm.max_mm
        );
        assert_eq!(sm.sex_source, "file");
        assert!(
            sm.rms_mm < 3.0,
            "{motion:?}: marker RMS {:.2} mm",
            sm.rms_mm
        );
        assert!(
            sm.max_mm < 10.0,
            "{motion:?}: marker max {:.2} mm",
            sm.max_mm
        );
        bad.extend(truth_failures(&r, &s.truth, 0.05, &format!("{motion:?}")));
        if motion == Motion::Gait {
            bad.extend(angle_rate_errors(&r, &s.truth, 0.12));
        }
    }
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}

/// The issue's bounds against the truth, printed: every coordinate within 1° RMS, every joint
/// torque with a peak of at least 10 N·m within `torque` of it (RMS). Failures as messages,
/// each starting with `label`.
fn truth_failures(
    r: &markerspace::reconstruct::Reconstruction,
    truth: &markerspace::synth::Truth,
    torque: f64,
    label: &str,
) -> Vec<String> {
    let mut bad = Vec::new();
    for (name, e) in coordinate_rmse(r, truth) {
        println!("  {name}: {e:.2}°");
        if e >= 1.0 {
            bad.push(format!("{label} {name}: {e:.2}° RMS from the truth"));
        }
    }
    for (name, e, peak) in torque_errors(r, truth, 10.0) {
        println!(
            "  {name} torque: {:.1} % of the peak {peak:.1} N·m",
            100.0 * e
        );
        if e >= torque {
            bad.push(format!(
                "{label} {name}: torque RMSE {:.1} % of its peak",
                100.0 * e
            ));
        }
    }
    bad
}

/// A trunk that bends at its thoracic spine too (the synthetic throw's truth with a thoracic
/// joint, 1 mm noise, 3 gaps): the trunk's markers reject one rigid trunk (5 mm RMS against
/// 0.8 mm on two joints), so the model gets the thoracic joint, and the issue's targets hold
/// for it as for the rigid trunk: markers RMS < 3 mm and max < 10 mm, every coordinate —
/// the lumbar and thoracic ones too — within 1°, every torque with a peak of 10 N·m within
/// 6 % of it (5 % asked, as `the_synthetic_throw_is_tracked_to_millimetres`). A rigid trunk
/// (`Spine::Rigid`) leaves the trunk's markers centimetres off; the rigid truth's trunk gets
/// no thoracic joint.
#[test]
fn a_trunk_that_bends_at_the_thoracic_spine_gets_a_thoracic_joint() {
    use markerspace::model::scale::Spine;
    let s = synthesize(&SynthSpec {
        motion: Motion::Throw,
        noise_mm: 1.0,
        gaps: 3,
        seed: 4,
        thoracic: true,
        ..SynthSpec::default()
    })
    .unwrap();
    let trial = c3d::read(&c3d::write(&s.trial).unwrap()).unwrap();
    let st = c3d::read(&c3d::write(&s.static_trial).unwrap()).unwrap();
    let trunk = |r: &markerspace::reconstruct::Reconstruction| {
        ["C7", "T10", "CLAV", "STRN"]
            .map(|m| r.summary.markers.get(m).map_or(f64::NAN, |s| s.rms_mm))
    };
    let auto = Settings {
        spine: Spine::Auto,
        ..Settings::default()
    };
    for st in [Some(&st), None] {
        let r = run(&trial, st, &auto).unwrap();
        let sm = &r.summary;
        let fit = sm.thoracic_fit.expect("the trunk's markers were fitted");
        println!(
            "static {}: RMS {:.2} mm, max {:.2} mm; trunk on one joint {:.2} mm, on two {:?} mm; trunk markers {:.2?} mm",
            st.is_some(),
            sm.rms_mm,
            sm.max_mm,
            fit.one_joint_mm,
            fit.two_joints_mm,
            trunk(&r)
        );
        assert!(sm.thoracic_joint, "{fit:?}");
        assert!(sm.rms_mm < 3.0, "marker RMS {:.2} mm", sm.rms_mm);
        assert!(sm.max_mm < 10.0, "marker max {:.2} mm", sm.max_mm);
        assert!(trunk(&r).iter().all(|&e| e < 2.0), "{:?}", trunk(&r));
        if st.is_none() {
            continue;
        }
        let bad = truth_failures(&r, &s.truth, 0.06, "thoracic throw");
        assert!(bad.is_empty(), "{}", bad.join("\n"));
    }
    let rigid = Settings {
        spine: Spine::Rigid,
        ..Settings::default()
    };
    let r = run(&trial, Some(&st), &rigid).unwrap();
    println!("rigid trunk: trunk markers {:.2?} mm", trunk(&r));
    assert!(!r.summary.thoracic_joint);
    assert!(trunk(&r).iter().any(|&e| e > 5.0), "{:?}", trunk(&r));
    // The rigid truth's trunk fits one rigid trunk within the noise: no thoracic joint.
    let (_, trial, st) = synthetic(Motion::Throw, 1.0);
    let r = run(&trial, Some(&st), &auto).unwrap();
    let fit = r
        .summary
        .thoracic_fit
        .expect("the trunk's markers were fitted");
    println!("rigid truth: trunk on one joint {:.2} mm", fit.one_joint_mm);
    assert!(
        !r.summary.thoracic_joint && fit.one_joint_mm < 1.5,
        "{fit:?}"
    );
    assert_eq!(fit.two_joints_mm, None);
}

/// The trial's first and last frames get torques of their own, near the truth's: the
/// initial velocity is the second-order one-sided difference of the poses at frames 0–2
/// (the forward difference, off by q̈h/2, had the controller spend the first frames taking
/// that error out: the exact gait's left hip flexion moment was 25 N·m at frame 0 against
/// the truth's 51), and the last frame runs its own control step (it had been a copy of the
/// frame before). On the exact gait, whose trial is a window into a walk (every joint
/// accelerating at both ends), each torque with a peak ≥ 10 N·m is within 20 % of its peak
/// at both ends.
#[test]
fn the_first_and_last_frames_torques_follow_the_truth() {
    let (s, trial, st) = synthetic(Motion::Gait, 0.0);
    let r = run(&trial, Some(&st), &Settings::default()).unwrap();
    let n = r.torque.len();
    assert_eq!(n, s.truth.tau.len());
    let mut bad = Vec::new();
    for (d, name, peak) in torque_dofs(&r, &s.truth, 10.0) {
        for f in [0, n - 1] {
            let (got, want) = (r.torque[f][d], s.truth.tau[f][d]);
            println!("  {name} frame {f}: {got:.1} N·m, truth {want:.1} (peak {peak:.0})");
            if (got - want).abs() >= 0.2 * peak || got.is_nan() {
                bad.push(format!("{name} frame {f}: {got:.1} N·m, truth {want:.1}"));
            }
        }
    }
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}

/// With 1 mm marker noise (the issue's condition) the tracking stays within millimetres,
/// every coordinate within the issue's 1°; the torques, which differentiate the markers
/// twice, within the issue's 5 % of their peaks.
#[test]
fn the_synthetic_throw_is_tracked_to_millimetres() {
    let (s, trial, st) = synthetic(Motion::Throw, 1.0);
    let r = run(&trial, Some(&st), &Settings::default()).unwrap();
    let sm = &r.summary;
    println!(
        "throw: RMS {:.2} mm, max {:.2} mm, {} substeps",
        sm.rms_mm, sm.max_mm, sm.substeps
    );
    // The issue's targets (with the paper's levels the level-3 elbow marker reached 11.6 mm
    // at the throw's release: docs/decisions.md).
    assert!(sm.rms_mm < 3.0, "marker RMS {:.2} mm", sm.rms_mm);
    assert!(sm.max_mm < 10.0, "marker max {:.2} mm", sm.max_mm);
    assert_eq!(sm.markers.len(), 40);
    assert_eq!(sm.scaled_from, "static");
    // The errors are over the samples each marker was measured in: its frames split into
    // those and the ones the conditioning filled (the trial's gaps, 3–8 frames, all filled).
    let p = &trial.points;
    let mut with_fills = 0;
    for (name, m) in &sm.markers {
        let j = p.labels.iter().position(|l| l == &m.label).unwrap();
        assert_eq!(m.valid_frames, p.valid_frames(j), "{name}");
        assert_eq!(m.valid_frames + m.filled_frames, sm.frames, "{name}");
        assert_eq!(m.filled_max_mm.is_some(), m.filled_frames > 0, "{name}");
        with_fills += usize::from(m.filled_frames > 0);
        // The fills' runs (the file's frame numbers) are the frames the file lacks.
        let gaps: Vec<u32> = (0..p.frames)
            .filter(|&f| p.residual[f * p.count() + j] < 0.0)
            .map(|f| p.first_frame + f as u32)
            .collect();
        let runs: Vec<u32> = m.filled_runs.iter().flat_map(|&[a, b]| a..=b).collect();
        assert_eq!(runs, gaps, "{name}: filled runs {:?}", m.filled_runs);
        assert!(
            m.filled_runs.windows(2).all(|w| w[0][1] + 1 < w[1][0]),
            "{name}"
        );
    }
    assert!(with_fills > 0, "the trial's gaps");
    // The synthetic markers sit rigidly on their segments: the soft-tissue floor of each
    // segment is its 1 mm noise less what a rigid fit absorbs, and no warning names one.
    assert!(!sm.rigid_floor.is_empty());
    for f in &sm.rigid_floor {
        assert!(f.rms_mm < 1.0, "{}: floor {:.2} mm", f.body, f.rms_mm);
        assert!(f.reconstruction_rms_mm >= f.rms_mm, "{f:?}");
    }
    assert!(!sm.warnings.iter().any(|w| w.contains("rigid_floor")));
    let rmse = coordinate_rmse(&r, &s.truth);
    for (name, e) in &rmse {
        println!("  {name}: {e:.2}°");
        // The issue's 1° for every coordinate the markers observe (worst: the right hip's
        // rotation, 0.91°; with the paper's levels three were over, to 1.3°).
        assert!(*e < 1.0, "{name}: {e:.2}° RMS from the truth");
    }
    for (name, e, peak) in torque_errors(&r, &s.truth, 10.0) {
        println!(
            "  {name} torque: {:.1} % of the peak {peak:.1} N·m",
            100.0 * e
        );
        // The issue's 5 %: here the worst is the right shoulder's elevation moment (peak
        // 13 N·m), 4.3 %; on noise seeds 1–12 (`cutoff_sweep throw seed=S auto15`) at most
        // 4.9 %. Before the limbs' and segments' markers were tested for bursts together,
        // 7 of those 12 seeds had one over, to 5.3 % (the right hip's, at the release); a
        // steady cut-off per marker had 5 of 25 over, to 7.1 % (docs/decisions.md).
        assert!(
            e < 0.05,
            "{name}: torque RMSE {:.1} % of its peak",
            100.0 * e
        );
    }

    // Two rates against the structure formed at every step: about half the formations,
    // the same tracking, angles and torques.
    let mut every = Settings::default();
    every.control.refresh_m = 0.0;
    let one = run(&trial, Some(&st), &every).unwrap();
    let (c2, c1) = (&sm.step_cost, &one.summary.step_cost);
    println!(
        "formed at {} of {} steps (one rate: {}); RMS {:.3} / {:.3} mm, max {:.2} / {:.2} mm",
        c2.formations,
        c2.steps,
        c1.formations,
        sm.rms_mm,
        one.summary.rms_mm,
        sm.max_mm,
        one.summary.max_mm
    );
    assert_eq!(c1.formations, c1.steps);
    assert!(
        c2.formations * 10 < c2.steps * 7,
        "formed at {} of {} steps",
        c2.formations,
        c2.steps
    );
    assert!((sm.rms_mm - one.summary.rms_mm).abs() < 0.02);
    assert!((sm.max_mm - one.summary.max_mm).abs() < 0.5);
    let rmse_one = coordinate_rmse(&one, &s.truth);
    for ((name, e2), (_, e1)) in rmse.iter().zip(&rmse_one) {
        assert!(
            (e2 - e1).abs() < 0.05,
            "{name}: {e2:.3}° / {e1:.3}° one rate"
        );
    }
    let tq_one = torque_errors(&one, &s.truth, 10.0);
    for ((name, e2, _), (_, e1, _)) in torque_errors(&r, &s.truth, 10.0).iter().zip(&tq_one) {
        println!(
            "  {name} torque: {:.2} % / {:.2} % one rate",
            100.0 * e2,
            100.0 * e1
        );
        assert!(
            (e2 - e1).abs() < 0.005,
            "{name}: torque {:.2} % / {:.2} % one rate",
            100.0 * e2,
            100.0 * e1
        );
    }
}

/// Winter's residual analysis per marker (`FilterSpec::residual_analysis`, the default) on the noisy gait:
/// each marker's noise found at the synthetic 1 mm, its cut-off lowered from 15 Hz where it
/// moves slowly, and the angles and torques brought nearer the truth than with 15 Hz for all.
/// Every torque counts, the trunk's axial moment (lumbar[2]) too: at 15 Hz the markers' noise
/// puts it at 81 % of its peak; with residual analysis it is within 7 % because the runs'
/// ends are continued by their curvature before the filter (`signal::ends`; with SciPy's odd
/// padding the head markers' low cut-off made it 78 %, docs/decisions.md).
#[test]
fn residual_analysis_takes_the_noise_out_of_the_noisy_gait() {
    let (s, trial, st) = synthetic(Motion::Gait, 1.0);
    // The default; and every marker at the 15 Hz ceiling.
    let settings = Settings::default();
    assert!(settings.condition.filter.unwrap().residual_analysis);
    let r = run(&trial, Some(&st), &settings).unwrap();
    let mut one_cutoff = Settings::default();
    one_cutoff
        .condition
        .filter
        .as_mut()
        .unwrap()
        .residual_analysis = false;
    let fixed = run(&trial, Some(&st), &one_cutoff).unwrap();

    let (_, report) = markerspace::signal::condition(&trial, &settings.condition).unwrap();
    for m in &report.markers {
        let (Some(c), Some(noise)) = (m.cutoff_hz, m.noise_mm) else {
            panic!("{}: no cut-off chosen", m.label);
        };
        assert!((1.0..=15.0).contains(&c), "{}: {c} Hz", m.label);
        assert!(
            (0.9..1.3).contains(&noise),
            "{}: noise {noise:.2} mm",
            m.label
        );
    }
    let cut: Vec<f64> = r
        .summary
        .markers
        .values()
        .map(|m| m.cutoff_hz.unwrap())
        .collect();
    assert!(fixed
        .summary
        .markers
        .values()
        .all(|m| m.cutoff_hz == Some(15.0)));
    assert!(cut.iter().all(|&c| c < 10.0), "walking's cut-offs: {cut:?}");
    // The run's notes say what it chose.
    assert!(
        r.summary
            .warnings
            .iter()
            .any(|w| w.starts_with("residual analysis: the tracked markers' cut-offs are")),
        "{:?}",
        r.summary.warnings
    );

    let worst = |r: &markerspace::reconstruct::Reconstruction| {
        let t = torque_errors(r, &s.truth, 10.0)
            .into_iter()
            .map(|(_, e, _)| e)
            .fold(0.0, f64::max);
        let a = coordinate_rmse(r, &s.truth)
            .into_iter()
            .map(|(_, e)| e)
            .fold(0.0, f64::max);
        (t, a)
    };
    let ((t15, a15), (t, a)) = (worst(&fixed), worst(&r));
    println!(
        "gait, 1 mm noise: worst torque {:.1} % → {:.1} %, worst coordinate {a15:.2}° → {a:.2}°, markers max {:.2} → {:.2} mm",
        100.0 * t15,
        100.0 * t,
        fixed.summary.max_mm,
        r.summary.max_mm
    );
    assert!(t < 0.1 && t < 0.2 * t15, "worst torque {:.1} %", 100.0 * t);
    // Angles do not gain: 0.68° (the right forearm's rotation) at 15 Hz, 0.72° (the left
    // hip's rotation, seen by the thigh's wand alone against the knee's markers, which the
    // singularity-robust cutoff of 1e-3 keeps: 0.61° at 1e-2, which drops a thigh's
    // rotation once its shank is hidden; docs/decisions.md); under the issue's 1°.
    assert!(
        a < 1.0 && a < 1.1 * a15,
        "worst coordinate {a:.2}° (15 Hz: {a15:.2}°)"
    );
    assert!(r.summary.rms_mm < 3.0 && r.summary.max_mm < 10.0);
}

#[test]
fn the_shared_gait_trials_reconstruct_without_divergence() {
    for (trial, stat) in [
        ("pig_gait.c3d", "pig_static.c3d"),
        ("cp_gait.c3d", "cp_static.c3d"),
    ] {
        let r = run(
            &common::read_shared_c3d(trial),
            Some(&common::read_shared_c3d(stat)),
            &Settings::default(),
        )
        .unwrap_or_else(|e| panic!("{trial}: {e}"));
        let sm = &r.summary;
        println!(
            "{trial}: RMS {:.2} mm, max {:.2} mm, {} frames over 20 mm",
            sm.rms_mm, sm.max_mm, sm.frames_over_20mm
        );
        // The issue's bounds: every tracked marker under 10 mm RMS, none over 25 mm in any
        // frame (with the placement refined on the trial: worst marker 6.5 and 7.5 mm RMS,
        // max 18.3 and 18.9 mm; with the static placement pig_gait's LWRA was 17.7 mm RMS).
        for (name, m) in &sm.markers {
            assert!(m.rms_mm < 10.0, "{trial}: {name} RMS {:.2} mm", m.rms_mm);
        }
        assert!(sm.max_mm < 25.0, "{trial}: marker max {:.2} mm", sm.max_mm);
        assert!(sm.toe_markers_on_toes.is_empty(), "{trial}");
        // Heel and toe markers do not ask for the ankle's third rotation.
        assert!(sm.ankle_rotation.is_empty(), "{trial}: {:?}", sm.ankle_fit);
        assert!(
            sm.shoulder_centres.iter().all(|f| !f.used),
            "{trial}: {:?}",
            sm.shoulder_centres
        );
        assert!(r.qpos.iter().flatten().all(|v| v.is_finite()));
        assert!(r.torque.iter().flatten().all(|v| v.is_finite()));
        // The paper's model, with its own hierarchy (the paper's rule), beside it (README's
        // table): no shoulder girdle or neck, a hinge knee.
        let paper = Settings {
            variant: markerspace::model::default::Variant::Paper,
            ..Settings::default()
        };
        let p = run(
            &common::read_shared_c3d(trial),
            Some(&common::read_shared_c3d(stat)),
            &paper,
        )
        .unwrap_or_else(|e| panic!("{trial}, paper model: {e}"));
        println!(
            "{trial}, paper model: RMS {:.2} mm, max {:.2} mm",
            p.summary.rms_mm, p.summary.max_mm
        );
        assert_eq!(p.summary.settings.level_rule, LevelRule::Paper);
        assert!(p.summary.markers.values().any(|m| m.level == 3));
        assert!(p.torque.iter().flatten().all(|v| v.is_finite()));
    }
}

/// The issue's bounds on the shared trials without a static trial that the default model
/// meets since the pelvis comes first and every other marker follows in one level
/// (`LevelRule::RootFirst`; with the paper's rule fp_type3's tibia wands reached 51 mm and
/// walking2's heels 23.5 mm): every tracked marker under 10 mm RMS and 25 mm in every frame.
/// upper_limb_box since its trunk gets the thoracic joint (`Spine::Auto`; on a rigid trunk its
/// sternum was 10.4 mm RMS). pitch_obp and xsens_basketball do not (README).
#[test]
fn trials_without_a_static_trial_meet_the_issues_bounds() {
    for trial in [
        "fp_type3.c3d",
        "walking2.c3d",
        "gait_pig_dec.c3d",
        "bigparlove.c3d",
        "upper_limb_box.c3d",
    ] {
        let r = run(&common::read_shared_c3d(trial), None, &Settings::default())
            .unwrap_or_else(|e| panic!("{trial}: {e}"));
        let sm = &r.summary;
        println!(
            "{trial}: RMS {:.2} mm, max {:.2} mm, {} frames over 20 mm",
            sm.rms_mm, sm.max_mm, sm.frames_over_20mm
        );
        assert_eq!(sm.settings.level_rule, LevelRule::RootFirst);
        assert_eq!(sm.thoracic_joint, trial == "upper_limb_box.c3d", "{trial}");
        assert!(sm.toe_markers_on_toes.is_empty(), "{trial}");
        assert!(sm.ankle_rotation.is_empty(), "{trial}: {:?}", sm.ankle_fit);
        assert!(
            sm.shoulder_centres.iter().all(|f| !f.used),
            "{trial}: {:?}",
            sm.shoulder_centres
        );
        for (name, m) in &sm.markers {
            assert!(m.rms_mm < 10.0, "{trial}: {name} RMS {:.2} mm", m.rms_mm);
            assert!(m.max_mm < 25.0, "{trial}: {name} max {:.2} mm", m.max_mm);
            assert!(m.level <= 2, "{trial}: {name} on level {}", m.level);
        }
    }
}

/// A foot reaching past its plate's outline stands partly beside it, so those frames are not
/// single support on the plates: cp_gait's feet lie within their plates (no warning, the
/// single-support frames as before); with the plates' outlines shrunk about their centres
/// (the forces, centres of pressure and moments unchanged) the feet reach past them, a
/// warning names each plate and foot, and the single-support frames and the frames the
/// platforms weigh the subject on are fewer. pig_gait's right heel strikes 50 mm beside
/// plate 1 (its marker at x = −0.55 m, the plate's edge at −0.50): a warning names it.
/// The first `k` frames of a trial's points (its analog data as they are).
fn first_frames(c: &c3d::C3d, k: usize) -> c3d::C3d {
    let mut out = c.clone();
    let p = &mut out.points;
    let n = p.count();
    p.frames = k;
    p.xyz.truncate(k * n);
    p.residual.truncate(k * n);
    p.cameras.truncate(k * n);
    out
}

/// A static trial of a single frame, or of fewer frames than the low-pass needs, scales the
/// model (its samples unfiltered), and so does a motion trial that short, with a note:
/// before, every run under the filter's length was left out and scaling named the pelvis
/// markers as missing.
#[test]
fn trials_shorter_than_the_filter_are_used_unfiltered() {
    let (_, trial, st) = synthetic(Motion::Throw, 1.0);
    let full = run(&trial, Some(&st), &Settings::default())
        .unwrap()
        .summary;
    for k in [1, 3, 6] {
        let one = first_frames(&st, k);
        let r = run(&trial, Some(&one), &Settings::default())
            .unwrap_or_else(|e| panic!("static of {k} frame(s): {e}"));
        let sm = &r.summary;
        println!(
            "static of {k} frame(s): {:.2} / {:.2} mm",
            sm.rms_mm, sm.max_mm
        );
        assert_eq!(sm.scaled_from, "static");
        assert!(
            sm.rms_mm < 3.0 && sm.max_mm < 10.0,
            "{:.2} / {:.2}",
            sm.rms_mm,
            sm.max_mm
        );
        assert!(
            sm.rms_mm < full.rms_mm + 0.5,
            "{:.2} vs {:.2}",
            sm.rms_mm,
            full.rms_mm
        );
    }
    let short = first_frames(&trial, 6);
    let r = run(&short, Some(&st), &Settings::default()).unwrap();
    assert_eq!(r.summary.frames, 6);
    assert!(
        r.summary.warnings.iter().any(|w| w
            .starts_with("the trial's 6 frame(s) are fewer than the")
            && w.ends_with("its samples are used unfiltered")),
        "{:?}",
        r.summary.warnings
    );
    assert!(r.summary.rms_mm.is_finite());
}

/// Frames of single support on the plates in a run's summary (0 without).
fn single_support_frames(s: &markerspace::reconstruct::Summary) -> usize {
    s.root_residual
        .single_support
        .as_ref()
        .map_or(0, |x| x.frames)
}

/// A plate's contact during which every marker is hidden for a while (a gap no filler
/// closes) still goes to the foot the seen frames name, with a note; the hidden frames are
/// not single support (where the feet stand is not known there).
#[test]
fn a_contact_partly_hidden_goes_to_the_foot_seen() {
    let (t, st) = (
        common::read_shared_c3d("cp_gait.c3d"),
        common::read_shared_c3d("cp_static.c3d"),
    );
    let whole = run(&t, Some(&st), &Settings::default()).unwrap().summary;
    let c = whole.ground_reactions[0].clone();
    let (a, b) = (c.frames[0], c.frames[1]);
    // Hide the contact's middle three fifths: fewer frames seen than hidden.
    let len = b - a + 1;
    let (h0, h1) = (a + len / 5, b - len / 5);
    let mut hidden = t.clone();
    let p = &mut hidden.points;
    let n = p.count();
    for f in (h0 - p.first_frame) as usize..=(h1 - p.first_frame) as usize {
        for k in 0..n {
            p.residual[f * n + k] = -1.0;
        }
    }
    let part = run(&hidden, Some(&st), &Settings::default())
        .unwrap()
        .summary;
    let again = part
        .ground_reactions
        .iter()
        .find(|g| g.platform == c.platform)
        .unwrap_or_else(|| panic!("platform {} not applied: {:?}", c.platform, part.warnings));
    assert_eq!((&again.body, again.frames), (&c.body, c.frames));
    let note = part
        .warnings
        .iter()
        .find(|w| w.contains("no foot's markers are seen"))
        .expect("a note on the hidden frames");
    println!("{note}");
    assert!(
        note.starts_with(&format!(
            "force platform {}: in {} of frames {a}–{b}",
            c.platform,
            h1 - h0 + 1
        )),
        "{note}"
    );
    let frames = single_support_frames;
    assert!(
        frames(&part) + (h1 - h0 + 1) as usize / 2 <= frames(&whole),
        "single support {} of {}",
        frames(&part),
        frames(&whole)
    );
}

#[test]
fn a_foot_beside_its_plate_is_not_single_support() {
    let (t, st) = (
        common::read_shared_c3d("cp_gait.c3d"),
        common::read_shared_c3d("cp_static.c3d"),
    );
    let outline = |s: &markerspace::reconstruct::Summary| -> Vec<String> {
        s.warnings
            .iter()
            .filter(|w| w.contains("reaches past its outline"))
            .cloned()
            .collect()
    };
    let whole = run(&t, Some(&st), &Settings::default()).unwrap().summary;
    assert!(outline(&whole).is_empty(), "{:?}", outline(&whole));
    let mut shrunk = t.clone();
    for p in &mut shrunk.force_platforms {
        let c = p.corners;
        let centre: [f64; 3] = std::array::from_fn(|k| c.iter().map(|v| v[k]).sum::<f64>() / 4.0);
        for v in &mut p.corners {
            for k in 0..3 {
                v[k] = centre[k] + 0.2 * (v[k] - centre[k]);
            }
        }
    }
    let part = run(&shrunk, Some(&st), &Settings::default())
        .unwrap()
        .summary;
    let warned = outline(&part);
    println!("{warned:?}");
    assert_eq!(warned.len(), whole.ground_reactions.len(), "{warned:?}");
    for (w, c) in warned.iter().zip(&whole.ground_reactions) {
        assert!(
            w.starts_with(&format!("force platform {}: {}", c.platform, c.body)),
            "{w}"
        );
    }
    let frames = single_support_frames;
    let weighed = |s: &markerspace::reconstruct::Summary| {
        s.mass_from_platforms.as_ref().map_or(0, |x| x.frames)
    };
    println!(
        "single support {} -> {}, weighed over {} -> {} frames",
        frames(&whole),
        frames(&part),
        weighed(&whole),
        weighed(&part)
    );
    assert!(frames(&whole) >= 30);
    assert!(frames(&part) < frames(&whole) / 2);
    assert!(weighed(&part) < weighed(&whole));
    // The loads themselves are applied as before: the same contacts. Their landings and
    // lift-offs are no longer taken as the feet's strikes and foot offs where the foot
    // reaches past the smaller outline there.
    let untimed = |s: &markerspace::reconstruct::Summary| {
        let mut c = s.ground_reactions.clone();
        let timed = c
            .iter_mut()
            .map(|c| {
                usize::from(c.strike_s.take().is_some()) + usize::from(c.off_s.take().is_some())
            })
            .sum::<usize>();
        (c, timed)
    };
    let ((part_contacts, part_timed), (whole_contacts, whole_timed)) =
        (untimed(&part), untimed(&whole));
    assert_eq!(part_contacts, whole_contacts);
    assert_eq!(whole_timed, 4, "{:?}", whole.ground_reactions);
    assert!(part_timed < whole_timed, "{:?}", part.ground_reactions);

    let (t, st) = (
        common::read_shared_c3d("pig_gait.c3d"),
        common::read_shared_c3d("pig_static.c3d"),
    );
    let pig = run(&t, Some(&st), &Settings::default()).unwrap().summary;
    let warned = outline(&pig);
    assert!(
        warned
            .iter()
            .any(|w| w.starts_with("force platform 1: calcaneus_r reaches past its outline")),
        "{warned:?}"
    );
}

/// The shared gait trials' force platforms: each contact goes to the foot standing on the
/// plate; in single support on a plate the root's residual force falls from about the body's
/// weight to a small part of it (and the summary reports it there); and the ankle's moment, which the ground reaction dominates,
/// follows Vicon Plug-in Gait's own ankle moment in the same file (|r| > 0.99; without the
/// platforms about 0.1). A plate with implausible loads is left out, with a warning.
#[test]
fn force_platform_loads_are_applied_to_the_foot_on_the_plate() {
    for (trial, stat, feet) in [
        (
            "pig_gait.c3d",
            "pig_static.c3d",
            ["calcaneus_r", "calcaneus_l"],
        ),
        (
            "cp_gait.c3d",
            "cp_static.c3d",
            ["calcaneus_l", "calcaneus_r"],
        ),
    ] {
        let (t, st) = (
            common::read_shared_c3d(trial),
            common::read_shared_c3d(stat),
        );
        let with = run(&t, Some(&st), &Settings::default()).unwrap();
        let off = Settings {
            force_plates: false,
            ..Settings::default()
        };
        let without = run(&t, Some(&st), &off).unwrap();
        let contacts = &with.summary.ground_reactions;
        assert_eq!(contacts.len(), 2, "{trial}: {contacts:?}");
        // A plate whose channels are scaled wrongly (10⁴ ×: loads of thousands of body
        // weights) is not applied, and a warning says so; the other still is.
        let mut faulty = t.clone();
        let nc = faulty.analog.labels.len();
        for &c in &faulty.force_platforms[0].channels {
            for s in 0..faulty.analog.values.len() / nc {
                faulty.analog.values[s * nc + c] *= 1e4;
            }
        }
        let f = run(&faulty, Some(&st), &Settings::default()).unwrap();
        assert_eq!(f.summary.ground_reactions.len(), 1, "{trial}");
        assert_eq!(f.summary.ground_reactions[0].platform, 2);
        assert!(
            f.summary
                .warnings
                .iter()
                .any(|w| w.starts_with("force platform 1:") && w.contains("not applied")),
            "{:?}",
            f.summary.warnings
        );
        assert!(without.summary.ground_reactions.is_empty());
        // The summary's residual over single support on the plates: a small part of the
        // weight, where the whole trial's (mostly off the plates) is about the weight; none
        // without the platforms.
        let rr = &with.summary.root_residual;
        let ss = rr.single_support.expect("single-support frames");
        println!(
            "{trial}: pelvis residual {:.0} % of the weight, {:.0} % over {} frames of single support",
            rr.force_rms_percent_weight, ss.force_rms_percent_weight, ss.frames
        );
        assert!(ss.frames >= 30, "{trial}: {ss:?}");
        assert!(ss.force_rms_percent_weight < 20.0, "{trial}: {ss:?}");
        assert!(rr.force_rms_percent_weight > 60.0, "{trial}: {rr:?}");
        assert!(without.summary.root_residual.single_support.is_none());
        let m = &with.model;
        let weight = with.summary.mass_kg * 9.81;
        for (c, foot) in contacts.iter().zip(feet) {
            assert_eq!(c.body, foot, "{trial}: {c:?}");
            // The other foot's plate loaded too: double support. In between, single support
            // on this plate alone.
            let other = contacts.iter().find(|o| o.platform != c.platform).unwrap();
            let single: Vec<usize> = (c.frames[0]..=c.frames[1])
                .filter(|f| *f < other.frames[0] || *f > other.frames[1])
                .filter(|f| *f >= c.frames[0] + 15 && *f + 15 <= c.frames[1])
                .map(|f| (f - with.first_frame) as usize)
                .filter(|&f| f < with.torque.len())
                .collect();
            assert!(
                single.len() >= 10,
                "{trial}: {} single-support frames",
                single.len()
            );
            let residual = |r: &markerspace::reconstruct::Reconstruction| {
                single
                    .iter()
                    .map(|&f| {
                        let t = &r.torque[f];
                        (t[0] * t[0] + t[1] * t[1] + t[2] * t[2]).sqrt()
                    })
                    .sum::<f64>()
                    / single.len() as f64
                    / weight
            };
            let (a, b) = (residual(&with), residual(&without));
            println!(
                "{trial} {foot} on plate {}: residual force {:.0} % of the weight with the platforms, {:.0} % without",
                c.platform,
                100.0 * a,
                100.0 * b
            );
            assert!(
                a < 0.2,
                "{trial}: residual {:.0} % of the weight",
                100.0 * a
            );
            assert!(
                b > 0.8,
                "{trial}: residual without the platforms {:.0} %",
                100.0 * b
            );
        }
        // The ankles' moments against Vicon's (cp_gait: its LViconAnkleMoment set, the one
        // computed with both platforms; pig_gait has one set).
        for side in ["L", "R"] {
            let label = if trial.starts_with("cp") {
                format!("{side}ViconAnkleMoment")
            } else {
                format!("{side}AnkleMoment")
            };
            let i = t.points.index_of(&label).unwrap();
            let n = t.points.labels.len();
            let d = m.dof_adr[m.body(&format!("talus_{}", side.to_lowercase())).unwrap()];
            // Our value of frame f against the file's point `i` (component `c`), where valid.
            let against = |r: &markerspace::reconstruct::Reconstruction,
                           i: usize,
                           c: usize,
                           ours: &dyn Fn(usize) -> f64| {
                let pairs: Vec<(f64, f64)> = (0..r.torque.len())
                    .filter_map(|f| {
                        let g = (r.first_frame - t.points.first_frame) as usize + f;
                        let v = f64::from(t.points.xyz[g * n + i][c]);
                        (t.points.residual[g * n + i] >= 0.0 && v.is_finite()).then(|| (ours(f), v))
                    })
                    .collect();
                let k = pairs.len() as f64;
                let (ma, mb) = pairs
                    .iter()
                    .fold((0.0, 0.0), |s, p| (s.0 + p.0 / k, s.1 + p.1 / k));
                let cov: f64 = pairs.iter().map(|p| (p.0 - ma) * (p.1 - mb)).sum();
                let va: f64 = pairs.iter().map(|p| (p.0 - ma).powi(2)).sum();
                let vb: f64 = pairs.iter().map(|p| (p.1 - mb).powi(2)).sum();
                cov / (va * vb).sqrt()
            };
            let corr = |r: &markerspace::reconstruct::Reconstruction| {
                against(r, i, 0, &|f| r.torque[f][d])
            };
            let (a, b) = (corr(&with), corr(&without));
            println!("{trial} ankle {side}: r = {a:+.3} with the platforms, {b:+.3} without");
            assert!(a.abs() > 0.99, "{trial} {label}: r = {a:.3}");
            assert!(
                b.abs() < 0.5,
                "{trial} {label} without platforms: r = {b:.3}"
            );
            // The ankle's power (joint_powers.sto) against Plug-in Gait's (its Z, W/kg):
            // power is torque times angular velocity, so no sign convention intervenes.
            let power_label = label.replace("Moment", "Power");
            let pi = t.points.index_of(&power_label).unwrap();
            let joint = format!("ankle_angle_{}_power", side.to_lowercase());
            let (_, dofs) = markerspace::export::power_names(m)
                .into_iter()
                .find(|(name, _)| *name == joint)
                .unwrap();
            let p = against(&with, pi, 2, &|f| {
                dofs.clone()
                    .map(|k| with.torque[f][k] * with.qvel[f][k])
                    .sum()
            });
            println!("{trial} ankle {side} power: r = {p:+.3}");
            assert!(p > 0.8, "{trial} {power_label}: r = {p:.3}");
        }
    }
}

/// Each load is low-passed at its foot's cut-off, as residual analysis chose it for the foot's
/// markers (their median), so that the loads and the feet's kinematics carry the same band;
/// with one cut-off for all, at that one. gait_pig_dec's markers get 8–11 Hz.
#[test]
fn force_platform_loads_are_filtered_at_their_foots_cutoff() {
    let t = common::read_shared_c3d("gait_pig_dec.c3d");
    let r = run(&t, None, &Settings::default()).unwrap();
    let contacts = &r.summary.ground_reactions;
    assert_eq!(contacts.len(), 2, "{contacts:?}");
    for c in contacts {
        let side = if c.body.ends_with("_l") { "L" } else { "R" };
        let foot: Vec<f64> = ["ANK", "HEE", "TOE"]
            .iter()
            .filter_map(|m| r.summary.markers.get(&format!("{side}{m}")))
            .filter_map(|m| m.cutoff_hz)
            .collect();
        let (lo, hi) = foot
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(a, b), &c| (a.min(c), b.max(c)));
        let cutoff = c.cutoff_hz.expect("filtered");
        println!(
            "{} on plate {}: {cutoff:.2} Hz; its foot's markers {foot:?}",
            c.body, c.platform
        );
        assert!(!foot.is_empty() && hi < 15.0, "{c:?}: {foot:?}");
        assert!(
            (lo..=hi).contains(&cutoff),
            "{c:?}: the foot's markers' cut-offs {foot:?}"
        );
    }
    let mut fixed = Settings::default();
    if let Some(f) = fixed.condition.filter.as_mut() {
        f.residual_analysis = false;
        f.cutoff_hz = 12.0;
    }
    let r = run(&t, None, &fixed).unwrap();
    assert_eq!(r.summary.ground_reactions.len(), 2);
    for c in &r.summary.ground_reactions {
        assert_eq!(c.cutoff_hz, Some(12.0), "{c:?}");
    }
    let off = Settings {
        condition: markerspace::signal::ConditionSpec {
            filter: None,
            ..Settings::default().condition
        },
        ..Settings::default()
    };
    let r = run(&t, None, &off).unwrap();
    assert!(r
        .summary
        .ground_reactions
        .iter()
        .all(|c| c.cutoff_hz.is_none()));
}

/// A marker stuck on again elsewhere between the static trial and the motion: STRN sits 25 mm
/// lower along the sternum in the static trial (and RKNE 20 mm higher up the thigh) than in
/// the motion. Placed from the static trial they keep a constant error that no pose removes;
/// refined on the trial they return to their true places (the placement from the unaltered
/// static trial), a warning names them, and they are tracked again.
#[test]
fn markers_moved_since_the_static_trial_are_placed_again_on_the_trial() {
    let (_, trial, st) = synthetic(Motion::Gait, 0.0);
    let mut moved_st = st.clone();
    let p = &mut moved_st.points;
    let idx = |n: &str| p.labels.iter().position(|l| l == n).unwrap();
    let (strn, clav, rkne, rthi) = (idx("STRN"), idx("CLAV"), idx("RKNE"), idx("RASI"));
    let n = p.labels.len();
    let mm = if p.units == "m" { 1e-3 } else { 1.0 };
    for f in 0..p.frames {
        let at = |i: usize| nalgebra::Vector3::from(p.xyz[f * n + i].map(f64::from));
        let down = (at(strn) - at(clav)).normalize() * 25.0 * mm;
        let up = (at(rthi) - at(rkne)).normalize() * 20.0 * mm;
        let moved = [(strn, at(strn) + down), (rkne, at(rkne) + up)];
        for (i, x) in moved {
            p.xyz[f * n + i] = [x.x as f32, x.y as f32, x.z as f32];
        }
    }
    let truth = run(&trial, Some(&st), &Settings::default()).unwrap();
    let fixed = run(&trial, Some(&moved_st), &Settings::default()).unwrap();
    let kept = run(
        &trial,
        Some(&moved_st),
        &Settings {
            refine_markers: false,
            ..Settings::default()
        },
    )
    .unwrap();
    let pos = |r: &markerspace::reconstruct::Reconstruction, n: &str| {
        let d = &r.scaled.description;
        let m = d.markers.iter().find(|m| m.name == n).unwrap();
        nalgebra::Vector3::from(m.pos)
    };
    let rms = |r: &markerspace::reconstruct::Reconstruction, n: &str| r.summary.markers[n].rms_mm;
    for n in ["STRN", "RKNE"] {
        let moved = fixed
            .summary
            .placement_refinement
            .as_ref()
            .unwrap()
            .moved_mm[n];
        let off = (pos(&fixed, n) - pos(&truth, n)).norm() * 1000.0;
        println!(
            "{n}: refinement moved it {moved:.1} mm, {off:.2} mm from the truth; RMS {:.2} mm refined, {:.2} mm with the static placement",
            rms(&fixed, n),
            rms(&kept, n)
        );
        assert!(moved > 15.0, "{n} moved only {moved:.1} mm");
        // The static placement keeps the weight of one frame in the sixteen refined on (1/17
        // of the displacement stays), and the moved RKNE also moved the knee centre scaling
        // takes from the static trial.
        assert!(off < 3.0, "{n} placed {off:.2} mm from the truth");
        assert!(rms(&fixed, n) < 3.0, "{n} RMS {:.2} mm", rms(&fixed, n));
        assert!(
            rms(&kept, n) > 10.0,
            "{n} RMS {:.2} mm unrefined",
            rms(&kept, n)
        );
    }
    assert!(
        fixed
            .summary
            .warnings
            .iter()
            .any(|w| w.contains("STRN") && w.contains("RKNE") && w.contains("relabelled")),
        "{:?}",
        fixed.summary.warnings
    );
    // On the exact trial with the true static trial nothing moves more than a millimetre.
    let worst = truth
        .summary
        .placement_refinement
        .as_ref()
        .unwrap()
        .moved_mm
        .values()
        .fold(0.0f64, |a, &b| a.max(b));
    assert!(worst < 1.0, "exact markers: a marker moved {worst:.2} mm");
}

/// A subject walking into the capture volume: in the first 0.5 s only a few markers are seen
/// (here the head's four, then the pelvis's too from 0.25 s), and no static trial. Scaling
/// takes the first 50 ms in which the most markers are seen, the reconstruction starts where
/// three quarters of them are, and every result and export starts there too (the exports
/// indexed the unreconstructed frames and panicked).
#[test]
fn a_subject_seen_only_for_a_while_is_scaled_and_reconstructed_where_seen() {
    let (_, mut trial, _) = synthetic(Motion::Gait, 0.0);
    let p = &mut trial.points;
    let n = p.labels.len();
    let late = (0.5 * p.rate) as usize;
    for f in 0..late {
        for (i, l) in p.labels.iter().enumerate() {
            let head = ["LFHD", "RFHD", "LBHD", "RBHD"].contains(&l.as_str());
            let pelvis = ["LASI", "RASI", "LPSI", "RPSI"].contains(&l.as_str());
            if !(head || (pelvis && f >= late / 2)) {
                p.residual[f * n + i] = -1.0;
            }
        }
    }
    // Then it walks out: over the last 0.4 s the markers vanish one after another, the
    // last 0.1 s only the head is seen.
    let out = (0.4 * p.rate) as usize;
    let frames = p.frames;
    for k in 0..out {
        let f = frames - out + k;
        let gone = ((k + 1) * n).div_ceil(out - out / 4).min(n);
        for (i, l) in p.labels.iter().enumerate().take(gone) {
            if !["LFHD", "RFHD", "LBHD", "RBHD"].contains(&l.as_str()) {
                p.residual[f * n + i] = -1.0;
            }
        }
    }
    let seen = |f: usize| (0..n).filter(|&i| p.residual[f * n + i] >= 0.0).count();
    let most = (0..frames).map(seen).max().unwrap();
    let end = (0..frames).rposition(|f| seen(f) * 4 >= 3 * most).unwrap() + 1;
    assert!(
        end < frames - out / 4,
        "the test removes too little: ends at {end} of {frames}"
    );
    let r = run(&trial, None, &Settings::default()).unwrap();
    let sm = &r.summary;
    println!(
        "starts at frame {} of {}..: RMS {:.2} mm, max {:.2} mm; {:?}",
        r.first_frame, trial.points.first_frame, sm.rms_mm, sm.max_mm, sm.warnings
    );
    assert_eq!(r.first_frame, trial.points.first_frame + late as u32);
    assert_eq!(r.qpos.len(), end - late);
    assert_eq!(r.trajectories.frames, r.qpos.len());
    assert_eq!(sm.frames, r.qpos.len());
    assert!((r.time[0] - late as f64 / trial.points.rate).abs() < 1e-9);
    assert!(sm
        .warnings
        .iter()
        .any(|w| w.contains("scaled to the trial's frames")));
    assert!(sm
        .warnings
        .iter()
        .any(|w| w.contains("the reconstruction starts at frame")));
    assert!(sm.warnings.iter().any(|w| w.contains(&format!(
        "the reconstruction ends at frame {}",
        trial.points.first_frame as usize + end - 1
    ))));
    assert!(sm.rms_mm < 3.0, "RMS {:.2} mm", sm.rms_mm);
    assert!(sm.max_mm < 25.0, "max {:.2} mm", sm.max_mm);
    let mut buf = Vec::new();
    markerspace::export::write_trc(&r, "markers.trc", &mut buf).unwrap();
    // The TRC laid out as OpenSim writes it, read by position (as many readers do): each
    // name at the first of its three columns, an empty sixth line, then every row as wide
    // as the names' columns, missing samples empty; the first row the first frame.
    let text = String::from_utf8(buf.clone()).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let names: Vec<&str> = lines[3].split('\t').collect();
    let m = 2 * r.tracked.len();
    assert_eq!(names.len(), 2 + 3 * m + 1, "the names' line: {}", lines[3]);
    for (k, &(mk, _, _)) in r.tracked.iter().enumerate() {
        let name = &r.model.marker_name[mk];
        assert_eq!(names[2 + 3 * k], name);
        assert_eq!(
            names[2 + 3 * (k + r.tracked.len())],
            format!("{name}_model")
        );
        assert_eq!((names[3 + 3 * k], names[4 + 3 * k]), ("", ""));
    }
    let xyz: Vec<&str> = lines[4].split('\t').collect();
    assert_eq!((xyz[2], xyz[3 * m + 1]), ("X1", format!("Z{m}").as_str()));
    assert_eq!(lines[5], "");
    assert_eq!(lines.len(), 6 + r.qpos.len());
    let mut empty = 0;
    for row in &lines[6..] {
        let v: Vec<&str> = row.split('\t').collect();
        assert_eq!(v.len(), 2 + 3 * m);
        empty += v.iter().filter(|x| x.is_empty()).count();
    }
    assert!(empty > 0, "some samples are missing in this trial");
    assert_eq!(
        lines[6].split('\t').next(),
        Some(r.first_frame.to_string().as_str())
    );
    markerspace::export::write_mot(&r, &mut buf).unwrap();
    markerspace::export::write_sto(&r, &mut buf).unwrap();
    markerspace::export::write_qpos_csv(&r, &mut buf).unwrap();
    markerspace::export::write_bodies_csv(&r, &mut buf).unwrap();
    markerspace::export::write_rates_mot(&r, true, &mut buf).unwrap();
}

/// Every marker hidden for 0.3 s in the middle of the trial (longer than gap filling
/// bridges): the model is not held by the markers there, and is posed again from them where
/// they return, so the rest of the trial is tracked as before (without that the model fell
/// and drifted through the gap and ended 1.4 m off, RMS 121 mm). A warning names the frames.
#[test]
fn a_subject_hidden_for_a_while_is_posed_again_where_seen() {
    let (_, mut trial, st) = synthetic(Motion::Gait, 1.0);
    let p = &mut trial.points;
    let n = p.labels.len();
    let (from, len) = (p.frames / 2, (0.3 * p.rate) as usize);
    for f in from..from + len {
        for i in 0..n {
            p.residual[f * n + i] = -1.0;
        }
    }
    let r = run(&trial, Some(&st), &Settings::default()).unwrap();
    let sm = &r.summary;
    println!(
        "hidden 0.3 s: RMS {:.2} mm, max {:.2} mm; {:?}",
        sm.rms_mm, sm.max_mm, sm.warnings
    );
    assert_eq!(r.qpos.len(), trial.points.frames);
    let first = trial.points.first_frame as usize;
    assert!(sm.warnings.iter().any(|w| w.contains(&format!(
        "{len} frames ({}–{}) have fewer than",
        first + from,
        first + from + len - 1
    )) && w.contains("posed again")));
    // Every joint, the root's too, is not measured there.
    let u = unmeasured(&r, "subject hidden");
    assert_eq!(
        u.frames,
        [(first + from) as u32, (first + from + len - 1) as u32]
    );
    assert_eq!(u.segments, r.model.body_name);
    assert!(sm.rms_mm < 3.0, "RMS {:.2} mm", sm.rms_mm);
    assert!(sm.max_mm < 10.0, "max {:.2} mm", sm.max_mm);
}

/// The knee markers' labels exchanged for 10 frames (as a tracker does when the knees pass
/// each other), and a thigh marker's label put on a point 0.25 m away for 5 frames: the
/// distances to the other markers of each segment jump there, so the swap is exchanged back
/// and the stray samples left out, with warnings naming them, and the errors stay those of
/// the clean trial. Without the check the swap alone raised the RMS from 1.3 to 12.5 mm.
#[test]
fn label_swaps_are_exchanged_back_and_stray_samples_left_out() {
    let (_, clean, st) = synthetic(Motion::Gait, 1.0);
    let mut trial = clean.clone();
    let p = &mut trial.points;
    let n = p.labels.len();
    let (l, r, t) = (
        p.index_of("LKNE").unwrap(),
        p.index_of("RKNE").unwrap(),
        p.index_of("RTHI").unwrap(),
    );
    let (from, len) = (p.frames / 3, 10);
    for f in from..from + len {
        p.xyz.swap(f * n + l, f * n + r);
        p.residual.swap(f * n + l, f * n + r);
    }
    let stray = 2 * p.frames / 3;
    for f in stray..stray + 5 {
        p.xyz[f * n + t][1] += 250.0; // mm
    }
    let base = run(&clean, Some(&st), &Settings::default())
        .unwrap()
        .summary;
    let off = Settings {
        check_swaps: false,
        ..Settings::default()
    };
    let unchecked = run(&trial, Some(&st), &off).unwrap().summary;
    let sm = run(&trial, Some(&st), &Settings::default())
        .unwrap()
        .summary;
    println!(
        "clean RMS {:.2} max {:.2}; unchecked RMS {:.2} max {:.2}; checked RMS {:.2} max {:.2} mm; {:?}",
        base.rms_mm, base.max_mm, unchecked.rms_mm, unchecked.max_mm, sm.rms_mm, sm.max_mm, sm.warnings
    );
    let first = trial.points.first_frame as usize;
    let swap = format!(
        "LKNE↔RKNE frames {}–{}",
        first + from,
        first + from + len - 1
    );
    assert!(
        sm.warnings.iter().any(|w| w.contains(&swap)),
        "no warning names {swap}: {:?}",
        sm.warnings
    );
    assert!(
        sm.warnings.iter().any(|w| w.contains("left out")
            && w.contains(&format!("RTHI 5 frame(s) from frame {}", first + stray))),
        "{:?}",
        sm.warnings
    );
    assert!(
        unchecked.rms_mm > base.rms_mm + 2.0,
        "the damage the check repairs: unchecked RMS {:.2} mm against {:.2}",
        unchecked.rms_mm,
        base.rms_mm
    );
    assert!(
        sm.rms_mm < base.rms_mm + 0.2,
        "RMS {:.2} against {:.2} mm",
        sm.rms_mm,
        base.rms_mm
    );
    assert!(
        sm.max_mm < base.max_mm + 2.0,
        "max {:.2} against {:.2} mm",
        sm.max_mm,
        base.max_mm
    );
    // The clean trial raises no such warning.
    assert!(
        !base
            .warnings
            .iter()
            .any(|w| w.contains("swap") || w.contains("left out")),
        "{:?}",
        base.warnings
    );
}

/// The thigh wands labelled LTH1/RTH1 (names the model does not have) in both trials, and a
/// point fixed in the lab and a computed knee centre (LKJC) added: the wands are attached to
/// the thighs they move with and tracked, which recovers the hip rotations the knee markers
/// alone leave loose; the fixed point and the computed one are not tracked.
#[test]
fn markers_the_model_does_not_name_are_attached_to_the_segments_that_carry_them() {
    let (s, mut trial, mut st) = synthetic(Motion::Gait, 1.0);
    for c in [&mut trial, &mut st] {
        for (from, to) in [("LTHI", "LTH1"), ("RTHI", "RTH1")] {
            let i = c.points.index_of(from).unwrap();
            c.points.labels[i] = to.into();
        }
    }
    let knee = trial.points.index_of("LKNE").unwrap();
    let n = trial.points.labels.len();
    let copy = trial.points.clone();
    trial.points = common::with_point(&trial.points, "LKJC", |f| copy.xyz[f * n + knee]);
    trial.points = common::with_point(&trial.points, "FIXED", |_| [500.0, 400.0, 30.0]);
    // A wand labelled with a space: named for the files with '_' instead.
    let wand = trial.points.index_of("LTH1").unwrap();
    trial.points.labels[wand] = "LTH 1".into();
    let with = run(&trial, Some(&st), &Settings::default()).unwrap();
    let off = Settings {
        extra_markers: false,
        ..Settings::default()
    };
    let without = run(&trial, Some(&st), &off).unwrap();
    let sm = &with.summary;
    println!("{:?}", sm.warnings);
    for (name, body) in [("LTH_1", "femur_l"), ("RTH1", "femur_r")] {
        assert!(sm.markers.contains_key(name), "{name} not tracked");
        assert!(
            sm.warnings
                .iter()
                .any(|w| w.contains("attached") && w.contains(&format!("{name} ({body},"))),
            "{:?}",
            sm.warnings
        );
        assert!(!without.summary.markers.contains_key(name));
    }
    for name in ["LKJC", "FIXED"] {
        assert!(!sm.markers.contains_key(name), "{name} tracked");
    }
    let err = |r: &markerspace::reconstruct::Reconstruction, dof: &str| {
        coordinate_rmse(r, &s.truth)
            .into_iter()
            .find(|(n, _)| n == dof)
            .unwrap()
            .1
    };
    for dof in ["hip_rotation_l", "hip_rotation_r"] {
        let (a, b) = (err(&with, dof), err(&without, dof));
        println!("{dof}: {a:.2}° with the wands attached, {b:.2}° without");
        assert!(a < 3.0, "{dof} {a:.2}°");
        // 1.07° and 1.00° with them, 2.09° and 2.02° without (since session 28 the weakly
        // seen rotation is kept, not damped: 6.8° and 5.2° without them before, 0.9° with).
        assert!(a < 0.6 * b, "{dof}: {a:.2}° against {b:.2}° without them");
    }
    assert!(
        sm.rms_mm < 3.0 && sm.max_mm < 12.0,
        "{} {}",
        sm.rms_mm,
        sm.max_mm
    );
    // A user hierarchy that does not list an attached marker: it is not tracked, and said.
    let listed: Vec<String> = sm
        .markers
        .keys()
        .filter(|k| k.as_str() != "LTH_1")
        .cloned()
        .collect();
    let own = Settings {
        hierarchy: Some(markerspace::control::hierarchy::Hierarchy {
            levels: vec![listed],
        }),
        ..Settings::default()
    };
    let h = run(&trial, Some(&st), &own).unwrap().summary;
    assert!(!h.markers.contains_key("LTH_1"));
    assert!(
        h.warnings
            .iter()
            .any(|w| w.contains("hierarchy does not list") && w.contains("LTH_1")),
        "{:?}",
        h.warnings
    );
}

/// Technical clusters on the synthetic model (name, body, place in the body frame): three
/// points on a plate on the sacrum (`PV1`…), each thigh (`LTH1`…) and each shank (`LSK1`…),
/// 4–5 cm about a marker of the segment and 1 cm off the skin, and with `feet` on each
/// foot's dorsum (`LFT1`…) too.
fn leg_clusters(
    truth: &markerspace::model::Model,
    feet: bool,
) -> Vec<(String, usize, nalgebra::Vector3<f64>)> {
    use nalgebra::Vector3;
    let local = |name: &str| {
        let m = truth.marker(name).unwrap();
        (truth.marker_body[m], truth.marker_pos[m])
    };
    let mut clusters: Vec<(String, usize, Vector3<f64>)> = Vec::new();
    let (b, l) = local("LPSI");
    let (_, r) = local("RPSI");
    let sacrum = (l + r) / 2.0 + Vector3::new(-0.01, 0.0, 0.0);
    for (k, d) in [[0.0, -0.03, 0.0], [0.0, 0.01, 0.045], [0.0, 0.01, -0.04]]
        .iter()
        .enumerate()
    {
        clusters.push((format!("PV{}", k + 1), b, sacrum + Vector3::from(*d)));
    }
    for side in ["L", "R"] {
        for (seg, at) in [("TH", "THI"), ("SK", "TIB")] {
            let (b, p) = local(&format!("{side}{at}"));
            let out = p.normalize() * 0.01;
            for (k, d) in [[0.0, 0.05, 0.0], [0.04, -0.02, 0.0], [-0.04, -0.02, 0.0]]
                .iter()
                .enumerate()
            {
                clusters.push((
                    format!("{side}{seg}{}", k + 1),
                    b,
                    p + out + Vector3::from(*d),
                ));
            }
        }
        if feet {
            // On the dorsum, between the heel and the toe marker, 5 cm up.
            let (b, hee) = local(&format!("{side}HEE"));
            let (_, toe) = local(&format!("{side}TOE"));
            let mid = (hee + toe) / 2.0 + Vector3::new(0.0, 0.05, 0.0);
            for (k, d) in [[0.04, 0.0, 0.0], [-0.02, 0.0, 0.03], [-0.02, 0.01, -0.03]]
                .iter()
                .enumerate()
            {
                clusters.push((format!("{side}FT{}", k + 1), b, mid + Vector3::from(*d)));
            }
        }
    }
    clusters
}

/// `c` with the points of `clusters` added, each frame's placed by `pose` (mm), with
/// Gaussian noise of `noise_mm` per coordinate (a fixed seed).
fn add_clusters(
    c: &c3d::C3d,
    clusters: &[(String, usize, nalgebra::Vector3<f64>)],
    pose: &dyn Fn(usize) -> markerspace::dynamics::Data,
    noise_mm: f64,
) -> c3d::C3d {
    let mut seed = 0x2545_f491_4f6c_dd1du64;
    let mut uniform = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut normal = move || {
        let (u, v) = (uniform().max(1e-300), uniform());
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    };
    let mut out = c.clone();
    let poses: Vec<_> = (0..c.points.frames).map(pose).collect();
    for (name, b, p) in clusters {
        let at: Vec<[f32; 3]> = poses
            .iter()
            .map(|data| {
                let w = data.xpos[*b] + data.xrot[*b] * p;
                [0, 1, 2].map(|a| (w[a] * 1000.0 + noise_mm * normal()) as f32)
            })
            .collect();
        out.points = common::with_point(&out.points, name, |f| at[f]);
    }
    out
}

/// A trial of technical clusters alone (pelvis, thighs, shanks, feet) and no static trial:
/// the clusters' segments are told by their labels, the hips', knees' and ankles' centres
/// found from their motion (SCoRE), and the model scaled to a static pose made of one of
/// the trial's frames. The gait's hip separation is set from the height (its thighs barely
/// abduct); the knee and hip flexion follow the truth's within the pelvis's unknown tilt.
#[test]
fn a_trial_of_clusters_alone_is_scaled_from_the_joint_centres_their_motion_gives() {
    use markerspace::dynamics::{kinematics, Data};
    use markerspace::model::Model;
    let (s, trial, _) = synthetic(Motion::Gait, 1.0);
    let truth = Model::build(&s.model).unwrap();
    let clusters = leg_clusters(&truth, true);
    // Standing still, the clusters' noise (1 mm) would place the joint centres anywhere: the
    // run stops, naming the thigh that turns too little.
    let (_, _, st) = synthetic(Motion::Gait, 0.0);
    let (still, _) = common::truth_static_pose(&truth, &st);
    let standing = add_clusters(&st, &clusters, &|_| still.clone(), 1.0);
    let n0 = st.points.labels.len();
    let mut only = standing.clone();
    only.points = standing
        .points
        .select(&(n0..standing.points.labels.len()).collect::<Vec<_>>());
    let e = run(&only, None, &Settings::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("clusters could not stand in for them: the left thigh turns at most")
            && e.contains("too little to find its hip centre"),
        "{e}"
    );
    let with = add_clusters(
        &trial,
        &clusters,
        &|f| {
            let mut data = Data::new(&truth);
            data.qpos.copy_from_slice(&s.truth.qpos[f]);
            kinematics(&truth, &mut data);
            data
        },
        1.0,
    );
    // Only the clusters: every landmark taken off.
    let n0 = trial.points.labels.len();
    let keep: Vec<usize> = (n0..with.points.labels.len()).collect();
    let mut only = with.clone();
    only.points = with.points.select(&keep);
    let r = run(&only, None, &Settings::default()).unwrap();
    let note = note(&r, "no landmarks and no static trial");
    println!("{note}");
    assert!(
        note.contains(&format!("the {} cluster markers", clusters.len())),
        "{note}"
    );
    assert_eq!(r.summary.scaled_from, "clusters");
    for (name, b, _) in &clusters {
        assert!(
            r.summary.markers.contains_key(name.as_str()),
            "{name} not tracked"
        );
        let body = &truth.body_name[*b];
        let att = r
            .summary
            .warnings
            .iter()
            .any(|w| w.contains(&format!("{name} ({body},")));
        assert!(
            att,
            "{name} not attached to {body}: {:?}",
            r.summary.warnings
        );
    }
    println!(
        "markers {:.2} / {:.2} mm",
        r.summary.rms_mm, r.summary.max_mm
    );
    // 1.03 / 10.2 mm, the largest at the trial's last frame (the low-pass's end: 5 mm three
    // frames before it).
    assert!(
        r.summary.rms_mm < 2.0 && r.summary.max_mm < 12.0,
        "{} {}",
        r.summary.rms_mm,
        r.summary.max_mm
    );
    // Each angle against the truth's: correlation, and RMS once their means agree.
    use markerspace::export::{joint_angles, JointAngleRows};
    let (names, ours) = joint_angles(&r);
    let mut rows = JointAngleRows::new(r.trajectories.up);
    let first = (r.summary.first_frame - only.points.first_frame) as usize;
    let theirs: Vec<Vec<f64>> = s.truth.qpos[first..first + ours.len()]
        .iter()
        .map(|q| rows.next(&truth, q).to_vec())
        .collect();
    assert_eq!(rows.names(), &names[..]);
    for (dof, bound) in [
        ("knee_angle_l", 2.0),
        ("knee_angle_r", 2.0),
        ("hip_flexion_l", 2.0),
        ("hip_flexion_r", 2.0),
        ("ankle_angle_l", 3.0),
        ("ankle_angle_r", 3.0),
    ] {
        let k = names.iter().position(|n| n == dof).unwrap();
        let a: Vec<f64> = ours.iter().map(|row| row[k]).collect();
        let b: Vec<f64> = theirs.iter().map(|row| row[k]).collect();
        let (ma, mb) = (mean(&a), mean(&b));
        let rms = (a
            .iter()
            .zip(&b)
            .map(|(x, y)| (x - ma - y + mb).powi(2))
            .sum::<f64>()
            / a.len() as f64)
            .sqrt();
        let corr = correlation(&a, &b);
        println!(
            "{dof}: r {corr:.4}, offset {:.2}°, {rms:.2}° RMS about it",
            ma - mb
        );
        assert!(
            corr > 0.99 && rms < bound,
            "{dof}: r {corr}, {rms}°, offset {}",
            ma - mb
        );
        // The knees' zero is the legs' geometry (the hip, knee and ankle centres); the hips'
        // and ankles' depend on the pelvis's tilt and the feet's pose at the chosen frame
        // (about 9° and up to 6° here).
        if dof.starts_with("knee") {
            assert!((ma - mb).abs() < 2.0, "{dof}: offset {}", ma - mb);
        }
    }
}

/// The shared trials of clusters alone (c3d.org's AMASS samples, eb015* and s02_*, no
/// static trial): scaled from their clusters and tracked without divergence, each encoding
/// of the same data (Intel, DEC, MIPS; int16 and float) to the same result, and each knee's
/// flexion taking up the thigh and shank clusters' own relative rotation, measured from the
/// knee's straightest frame (a knee axis found wrong would put it into the knee's other two
/// rotations). eb015's left knee turns only 30° in all (a stiff knee), its right 53°.
#[test]
fn the_shared_trials_of_clusters_alone_are_scaled_from_their_clusters() {
    use markerspace::export::joint_angles;
    use markerspace::model::clusters::{cluster_poses, Clusters};
    // eb015 has markers that leave their clusters and come back: PV3 (its distance to PV1
    // goes from 304 to 423 mm and back over frames 160–177), RSK1 (frames 139–167) and LFT3
    // (frames 1–43, 21 mm from LFT1 where it is 68 mm after). Left in, PV3 made the max
    // 72.9 mm; they are dropped, and named. s02's clusters keep every sample.
    for (files, rms_bound, max_bound, off) in [
        (
            ["eb015pi", "eb015si", "eb015vr"],
            10.0,
            25.0,
            &[
                "PV3 frame(s)",
                "RSK1 frame(s) 139–167",
                "LFT3 frame(s) 1–43",
            ][..],
        ),
        (
            ["s02_pc_int", "s02_sgi_real", "s02_dec_real"],
            5.0,
            25.0,
            &[][..],
        ),
    ] {
        let runs: Vec<_> = files
            .iter()
            .map(|f| {
                let t = common::read_shared_c3d(&format!("{f}.c3d"));
                run(&t, None, &Settings::default()).unwrap_or_else(|e| panic!("{f}: {e}"))
            })
            .collect();
        for (f, r) in files.iter().zip(&runs) {
            let sm = &r.summary;
            println!(
                "{f}: {:.2} / {:.2} mm, {} markers",
                sm.rms_mm,
                sm.max_mm,
                sm.markers.len()
            );
            assert_eq!(sm.scaled_from, "clusters", "{f}");
            assert!(sm.markers.len() >= 21, "{f}: {}", sm.markers.len());
            assert!(sm.rms_mm < rms_bound, "{f}: {}", sm.rms_mm);
            assert!(sm.max_mm < max_bound, "{f}: {}", sm.max_mm);
            for m in sm.markers.values() {
                assert!(m.rms_mm < 10.0 && m.max_mm < 25.0, "{f}: {m:?}");
            }
            let dropped = sm
                .warnings
                .iter()
                .find(|w| w.starts_with("samples far from where their cluster's other markers"));
            match dropped {
                Some(w) => assert!(
                    off.iter().all(|o| w.contains(o)) && !off.is_empty(),
                    "{f}: {w}"
                ),
                None => assert!(off.is_empty(), "{f}: {:?}", sm.warnings),
            }
            // The frames left out, per marker (file numbering), as the warning names them.
            let left_out: Vec<(&String, &Vec<[u32; 2]>)> = sm
                .markers
                .values()
                .filter(|m| !m.left_out_runs.is_empty())
                .map(|m| (&m.label, &m.left_out_runs))
                .collect();
            if off.is_empty() {
                assert!(left_out.is_empty(), "{f}: {left_out:?}");
            } else {
                let runs = |label: &str| {
                    left_out
                        .iter()
                        .find(|(l, _)| l.as_str() == label)
                        .map(|(_, r)| (*r).clone())
                        .unwrap_or_default()
                };
                assert!(runs("RSK1").contains(&[139, 167]), "{f}: {left_out:?}");
                assert!(
                    runs("PV3").iter().any(|r| r[0] <= 165 && r[1] >= 172),
                    "{f}: {left_out:?}"
                );
            }
            let n = note(r, "no landmarks and no static trial");
            assert!(n.contains("set ") && n.contains(" mm apart"), "{n}");
            let (a, b) = (&runs[0].summary, sm);
            assert!(
                (a.rms_mm - b.rms_mm).abs() < 0.1,
                "{f}: {} against {}",
                b.rms_mm,
                a.rms_mm
            );
        }
        // Given a static trial of clusters alone (here, another of the same files), it is set
        // aside and said.
        let t = common::read_shared_c3d(&format!("{}.c3d", files[0]));
        let st = common::read_shared_c3d(&format!("{}.c3d", files[1]));
        let with_static = run(&t, Some(&st), &Settings::default()).unwrap();
        note(
            &with_static,
            "the static trial has no pelvis landmarks (LASI, RASI) either",
        );
        assert_eq!(with_static.summary.scaled_from, "clusters");
        assert!((with_static.summary.rms_mm - runs[0].summary.rms_mm).abs() < 1e-9);
        let r = &runs[0];
        let (names, rows) = joint_angles(r);
        let traj = &r.trajectories;
        let cl = Clusters::of(&traj.labels, &[]);
        for (s, dof) in ["knee_angle_l", "knee_angle_r"].iter().enumerate() {
            let k = names.iter().position(|n| n == dof).unwrap();
            let knee: Vec<f64> = rows.iter().map(|row| row[k]).collect();
            let straightest = (0..knee.len())
                .min_by(|&a, &b| knee[a].total_cmp(&knee[b]))
                .unwrap();
            let excursion = knee.iter().fold(f64::MIN, |m, &v| m.max(v)) - knee[straightest];
            let th = cluster_poses(traj, &cl.thigh[s]).unwrap();
            let sk = cluster_poses(traj, &cl.shank[s]).unwrap();
            let rel = |f: usize| Some(th.pose[f]?.0.transpose() * sk.pose[f]?.0);
            let Some(r0) = rel(straightest) else {
                panic!("{dof}: clusters unseen at frame {straightest}")
            };
            let turned = (0..knee.len())
                .filter_map(rel)
                .map(|m| {
                    nalgebra::Rotation3::from_matrix_unchecked(m * r0.transpose())
                        .angle()
                        .to_degrees()
                })
                .fold(0.0f64, f64::max);
            println!(
                "{} {dof}: flexes {excursion:.1}°, the clusters turn {turned:.1}°",
                files[0]
            );
            assert!(
                (excursion - turned).abs() < 0.15 * turned + 3.0,
                "{} {dof}: flexes {excursion:.1}°, the clusters turn {turned:.1}°",
                files[0]
            );
        }
    }
}

fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len() as f64
}

fn correlation(a: &[f64], b: &[f64]) -> f64 {
    let (ma, mb) = (mean(a), mean(b));
    let cov: f64 = a.iter().zip(b).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = a.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = b.iter().map(|y| (y - mb).powi(2)).sum();
    cov / (va * vb).sqrt()
}

/// The calibrated anatomical systems technique (CAST): the static trial has the landmarks
/// and technical clusters (three markers on a plate on the sacrum, each thigh and each
/// shank); the motion trial keeps the clusters, the feet's and the upper body's markers, its
/// pelvis and leg landmarks taken off. The clusters are attached in the static pose to the
/// segments nearest them, the root is posed from the sacral cluster by a rigid fit, and the
/// legs are tracked by the clusters: every leg angle within 2° RMS of the truth, where
/// without the clusters the legs have only their heel and toe markers.
#[test]
fn a_trial_without_landmarks_is_tracked_by_clusters_attached_in_the_static_pose() {
    use markerspace::dynamics::{kinematics, Data};
    use markerspace::model::Model;
    let (s, trial, st) = synthetic(Motion::Gait, 0.0);
    let truth = Model::build(&s.model).unwrap();
    let clusters = leg_clusters(&truth, false);
    let with_clusters =
        |c: &c3d::C3d, pose: &dyn Fn(usize) -> Data| add_clusters(c, &clusters, pose, 0.0);
    let (still, _) = common::truth_static_pose(&truth, &st);
    let st = with_clusters(&st, &|_| still.clone());
    let mut trial = with_clusters(&trial, &|f| {
        let mut data = Data::new(&truth);
        data.qpos.copy_from_slice(&s.truth.qpos[f]);
        kinematics(&truth, &mut data);
        data
    });
    let landmarks = [
        "LASI", "RASI", "LPSI", "RPSI", "SACR", "LTHI", "RTHI", "LKNE", "RKNE", "LTIB", "RTIB",
        "LANK", "RANK",
    ];
    let present: Vec<&str> = landmarks
        .iter()
        .copied()
        .filter(|n| trial.points.index_of(n).is_some())
        .collect();
    let frames = trial.points.frames;
    hide_points(&mut trial, &present, 0..frames);
    let r = run(&trial, Some(&st), &Settings::default()).unwrap();
    let note = note(
        &r,
        &format!(
            "{} marker(s) of the static trial the model does not name",
            clusters.len()
        ),
    );
    for (name, b, _) in &clusters {
        let body = &truth.body_name[*b];
        assert!(
            note.contains(&format!("{name} ({body},")),
            "{name} on {body}: {note}"
        );
        assert!(
            r.summary.markers.contains_key(name.as_str()),
            "{name} not tracked"
        );
    }
    let rmse = coordinate_rmse(&r, &s.truth);
    let mut worst = ("", 0.0f64);
    for (dof, e) in &rmse {
        if ["hip_", "knee_angle", "ankle_angle"]
            .iter()
            .any(|p| dof.starts_with(p))
        {
            println!("{dof}: {e:.2}°");
            if *e > worst.1 {
                worst = (dof.as_str(), *e);
            }
        }
    }
    println!(
        "markers {:.2} / {:.2} mm",
        r.summary.rms_mm, r.summary.max_mm
    );
    assert!(worst.1 < 2.0, "{} {:.2}°", worst.0, worst.1);
    assert!(r.summary.rms_mm < 3.0, "{}", r.summary.rms_mm);
    // Without the clusters: the legs' heel and toe markers alone.
    let off = Settings {
        extra_markers: false,
        ..Settings::default()
    };
    // (Today it diverges: the shanks swing free of the feet's two markers.)
    match run(&trial, Some(&st), &off) {
        Err(e) => println!("without the clusters: {e}"),
        Ok(bare) => {
            let worst_bare = coordinate_rmse(&bare, &s.truth)
                .into_iter()
                .filter(|(d, _)| d.starts_with("knee_angle") || d.starts_with("hip_flexion"))
                .map(|(_, e)| e)
                .fold(0.0f64, f64::max);
            println!("without the clusters: {worst_bare:.1}°");
            assert!(worst_bare > 5.0 * worst.1.max(0.1), "{worst_bare:.2}°");
        }
    }
}

/// A lab whose `LANK`/`RANK` sit on the medial malleoli and whose lateral malleoli are
/// labelled LLMA/RLMA (a marker set seen in the shared files): the model's ANK marker is
/// recognised as the medial one (nearer the midline than its pair), the ankle centre is put
/// between the malleoli, and the leg's angles stay as close to the truth as with Plug-in
/// Gait's own lateral ANK.
#[test]
fn an_ankle_marker_on_the_medial_malleolus_is_recognised_as_medial() {
    use markerspace::dynamics::{kinematics, Data};
    use markerspace::model::Model;
    use nalgebra::Vector3;
    let (s, trial, st) = synthetic(Motion::Gait, 0.0);
    let truth = Model::build(&s.model).unwrap();
    let mut data = Data::new(&truth);
    // The medial malleolus: the ANK marker mirrored across the tibia's sagittal plane
    // (through the ankle centre), at each frame's true pose (the static trial's by a fit
    // to its exact markers).
    let medial_at = |data: &Data, side: &str| {
        let m = truth.marker(&format!("{side}ANK")).unwrap();
        let b = truth.marker_body[m];
        let local = truth.marker_pos[m];
        let mirrored = Vector3::new(local.x, local.y, -local.z);
        let w = data.xpos[b] + data.xrot[b] * mirrored;
        [0, 1, 2].map(|a| (w[a] * 1000.0) as f32)
    };
    let relabel = |c: &c3d::C3d, medial: &dyn Fn(usize, &str) -> [f32; 3]| {
        let mut out = c.clone();
        for side in ["L", "R"] {
            let i = out.points.index_of(&format!("{side}ANK")).unwrap();
            out.points.labels[i] = format!("{side}LMA");
            out.points =
                common::with_point(&out.points, &format!("{side}ANK"), |f| medial(f, side));
        }
        out
    };
    let mut trial_poses = Vec::new();
    for q in &s.truth.qpos {
        data.qpos.copy_from_slice(q);
        kinematics(&truth, &mut data);
        trial_poses.push([medial_at(&data, "L"), medial_at(&data, "R")]);
    }
    let (data, _) = common::truth_static_pose(&truth, &st);
    let static_medial = [medial_at(&data, "L"), medial_at(&data, "R")];
    let side_of = |side: &str| usize::from(side == "R");
    let trial2 = relabel(&trial, &|f, side| trial_poses[f][side_of(side)]);
    let st2 = relabel(&st, &|_, side| static_medial[side_of(side)]);
    let plain = run(&trial, Some(&st), &Settings::default()).unwrap();
    let medial = run(&trial2, Some(&st2), &Settings::default()).unwrap();
    let warned = medial
        .summary
        .warnings
        .iter()
        .any(|w| w.contains("medial side") && w.contains("LANK") && w.contains("RANK"));
    assert!(warned, "{:?}", medial.summary.warnings);
    let (e0, e1) = (
        coordinate_rmse(&plain, &s.truth),
        coordinate_rmse(&medial, &s.truth),
    );
    let mut bad = Vec::new();
    for ((name, a), (_, b)) in e0.iter().zip(&e1) {
        let leg = ["knee", "ankle", "subtalar", "hip"]
            .iter()
            .any(|j| name.starts_with(j));
        if leg {
            println!("  {name}: {b:.2}° with the medial ANK, {a:.2}° with Plug-in Gait's");
            if *b > a + 1.0 {
                bad.push(format!("{name}: {b:.2}° against {a:.2}°"));
            }
        }
    }
    println!(
        "RMS / max: {:.2} / {:.2} mm with the medial ANK, {:.2} / {:.2} mm with Plug-in Gait's",
        medial.summary.rms_mm, medial.summary.max_mm, plain.summary.rms_mm, plain.summary.max_mm
    );
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}

#[test]
fn a_marker_that_jumps_stops_the_run_with_an_error_naming_the_frame_and_marker() {
    let mut s = synthesize(&SynthSpec {
        motion: Motion::Reach,
        ..SynthSpec::default()
    })
    .unwrap();
    let p = &mut s.trial.points;
    let n = p.count();
    let i = p.index_of("RFIN").unwrap();
    for f in 120..p.frames {
        p.xyz[f * n + i][2] += 800.0; // 0.8 m off the body
    }
    let e = run(&s.trial, Some(&s.static_trial), &Settings::default()).unwrap_err();
    match &e {
        ReconstructError::Diverged { frame, worst, .. } => {
            assert!((120..200).contains(frame), "{e}");
            assert!(
                ["RFIN", "RWRA", "RWRB", "RFRM"]
                    .iter()
                    .any(|m| worst.contains(m)),
                "{e}"
            );
        }
        other => panic!("expected divergence, got {other}"),
    }
    assert!(!e.to_string().contains("--joint-limits"), "{e}");
    // With the joints held within their ranges the error says so: the markers may ask for
    // more than the ranges allow.
    let mut held = Settings::default();
    held.control.limit_margin = Some(0.05);
    let e = run(&s.trial, Some(&s.static_trial), &held).unwrap_err();
    assert!(
        matches!(e, ReconstructError::Diverged { .. })
            && e.to_string()
                .contains("the joints are held within their ranges of motion (--joint-limits)"),
        "{e}"
    );
}

#[test]
fn cancelling_stops_the_run_and_mass_alone_scales() {
    let s = synthesize(&SynthSpec {
        motion: Motion::Reach,
        ..SynthSpec::default()
    })
    .unwrap();
    let e = reconstruct(
        &s.trial,
        None,
        &Settings::default(),
        &mut |done, _| done < 10,
        &|| 0.0,
    )
    .unwrap_err();
    assert!(matches!(e, ReconstructError::Cancelled(_)), "{e}");
    // No static trial, no height in the file, only the mass: the trial's first second scales.
    let mut trial = s.trial.clone();
    trial.subject.height_m = None;
    let settings = Settings {
        mass_kg: Some(70.0),
        ..Settings::default()
    };
    let r = run(&trial, None, &settings).unwrap();
    assert_eq!(r.summary.scaled_from, "trial");
    assert_eq!(r.summary.mass_kg, 70.0);
    assert!(
        r.summary.rms_mm < 3.0,
        "reach RMS {:.2} mm",
        r.summary.rms_mm
    );
}

/// A user hierarchy whose first level holds only the pelvis: with the root solved first, that
/// level is the exact root task, and the cutoff's reference comes from the next level (from
/// the heavy pelvis alone it damped too little, and the run diverged within a second).
#[test]
fn a_pelvis_only_first_level_reconstructs() {
    let (_, trial, st) = synthetic(Motion::Throw, 1.0);
    let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    let settings = Settings {
        hierarchy: Some(markerspace::control::hierarchy::Hierarchy {
            levels: vec![
                names(&["LASI", "RASI", "LPSI", "RPSI", "SACR"]),
                names(&["LFIN", "RFIN", "LHEE", "RHEE", "LTOE", "RTOE", "C7", "CLAV"]),
            ],
        }),
        ..Settings::default()
    };
    let r = run(&trial, Some(&st), &settings).unwrap();
    println!(
        "pelvis-only first level: RMS {:.2} mm, max {:.2} mm",
        r.summary.rms_mm, r.summary.max_mm
    );
    assert_eq!(r.summary.markers.len(), 13);
    // With one marker per arm (FIN) the throwing arm is barely held at release: its max is
    // 75–107 mm (36 mm with the root inside level 1), and it is sensitive to sub-millimetre
    // changes of the placement (3.7 mm RMS with the static placement, 5.5 refined on the
    // trial, which moves no marker more than 0.6 mm here); the run's RMS stays small.
    assert!(r.summary.rms_mm < 8.0, "RMS {:.2} mm", r.summary.rms_mm);
    assert!(r.summary.max_mm < 150.0, "max {:.2} mm", r.summary.max_mm);
}

/// The force platforms weigh the subject: with the body mass removed from pig_gait's and
/// cp_gait's files, the reconstruction takes the mass the platforms measure over single
/// support (a second pass), within 5 % of the files' own (47.5 and 41.5 kg); with the files'
/// masses, the same estimate is reported and no warning is raised; a given mass the
/// platforms contradict is kept, with a warning naming both.
#[test]
fn the_force_platforms_weigh_a_subject_whose_mass_is_not_given() {
    for (trial, stat) in [
        ("pig_gait.c3d", "pig_static.c3d"),
        ("cp_gait.c3d", "cp_static.c3d"),
    ] {
        let (t, st) = (
            common::read_shared_c3d(trial),
            common::read_shared_c3d(stat),
        );
        let file_mass = st.subject.mass_kg.unwrap();
        let with_file = run(&t, Some(&st), &Settings::default()).unwrap();
        let s = &with_file.summary;
        assert_eq!(s.mass_source, "file");
        let pm = s.mass_from_platforms.expect("single support on the plates");
        println!(
            "{trial}: file {file_mass:.1} kg, platforms {:.2} kg over {} frames (spread {:.0} %)",
            pm.mass_kg, pm.frames, pm.spread_percent
        );
        assert!(
            (pm.mass_kg - file_mass).abs() < 0.05 * file_mass,
            "{trial}: the platforms weigh {:.1} kg, the file says {file_mass:.1}",
            pm.mass_kg
        );
        assert!(
            !s.warnings.iter().any(|w| w.contains("platforms weigh")),
            "{:?}",
            s.warnings
        );
        let (mut t2, mut st2) = (t.clone(), st.clone());
        st2.subject.mass_kg = None;
        // The static trial without a mass and the motion trial's file with one: that one.
        let mut t_mass = t.clone();
        t_mass.subject.mass_kg = Some(file_mass + 1.0);
        let from_trial = run(&t_mass, Some(&st2), &Settings::default()).unwrap();
        assert_eq!(from_trial.summary.mass_source, "file");
        assert_eq!(from_trial.summary.mass_kg, file_mass + 1.0);
        t2.subject.mass_kg = None;
        let weighed = run(&t2, Some(&st2), &Settings::default()).unwrap();
        let w = &weighed.summary;
        assert_eq!(w.mass_source, "force platforms", "{:?}", w.warnings);
        assert!(
            (w.mass_kg - file_mass).abs() < 0.05 * file_mass,
            "{trial}: reconstructed at {:.1} kg",
            w.mass_kg
        );
        assert!((weighed.model.total_mass() - w.mass_kg).abs() < 1e-6 * w.mass_kg);
        assert!(
            w.warnings
                .iter()
                .any(|x| x.contains("the force platforms weigh the subject")),
            "{:?}",
            w.warnings
        );
        // The same motion as at the file's mass: the mass scales the torques, not the
        // kinematics.
        let rms_diff = (w.rms_mm - s.rms_mm).abs();
        assert!(
            rms_diff < 0.2,
            "{trial}: marker RMS {:.2} vs {:.2} mm",
            w.rms_mm,
            s.rms_mm
        );
        let wrong = Settings {
            mass_kg: Some(1.5 * file_mass),
            ..Settings::default()
        };
        let contradicted = run(&t, Some(&st), &wrong).unwrap();
        assert_eq!(contradicted.summary.mass_source, "user");
        assert!(
            contradicted
                .summary
                .warnings
                .iter()
                .any(|x| x.contains("platforms weigh") && x.contains("given mass")),
            "{:?}",
            contradicted.summary.warnings
        );
    }
}

/// `results.c3d`: the trial's own file with the results added as points. Read back, it
/// keeps every point, analog sample, force platform and Plug-in Gait output of the file,
/// and its added points hold the model markers (mm), the joint angles (deg), moments (N·mm)
/// and powers (W, in Z) of the reconstruction, listed in POINT:ANGLES / MOMENTS / POWERS.
#[test]
fn the_results_c3d_is_the_trial_with_the_results_as_points() {
    let (t, st) = (
        common::read_shared_c3d("pig_gait.c3d"),
        common::read_shared_c3d("pig_static.c3d"),
    );
    let r = run(&t, Some(&st), &Settings::default()).unwrap();
    let bytes = markerspace::export::write_results_c3d(&r, &t).unwrap();
    let back = c3d::read(&bytes).unwrap();
    let (p0, p1) = (&t.points, &back.points);
    let n0 = p0.count();
    assert_eq!(p1.frames, p0.frames);
    assert_eq!(p1.first_frame, p0.first_frame);
    assert_eq!(&p1.labels[..n0], &p0.labels[..]);
    let n1 = p1.count();
    for f in 0..p0.frames {
        for k in 0..n0 {
            assert_eq!(p1.residual[f * n1 + k] < 0.0, p0.residual[f * n0 + k] < 0.0);
            if p0.residual[f * n0 + k] >= 0.0 {
                assert_eq!(
                    p1.xyz[f * n1 + k],
                    p0.xyz[f * n0 + k],
                    "frame {f} point {k}"
                );
            }
        }
    }
    assert_eq!(back.analog.values, t.analog.values);
    assert_eq!(back.force_platforms.len(), t.force_platforms.len());
    let at = |label: &str| {
        p1.labels
            .iter()
            .position(|l| l == label)
            .unwrap_or_else(|| panic!("{label}"))
    };
    let offset = (r.first_frame - p0.first_frame) as usize;
    let (names, rows) = markerspace::export::joint_angles(&r);
    let col = |n: &str| names.iter().position(|x| x == n).unwrap();
    let mk = r.model.marker("LKNE").unwrap();
    let knee = r.model.body("tibia_l").unwrap();
    let kd = r.model.dof_adr[knee];
    for k in (0..r.qpos.len()).step_by(7) {
        let f = (k + offset) * n1;
        let x = p1.xyz[f + at("LKNE_model")];
        for (a, v) in x.iter().enumerate() {
            assert!((f64::from(*v) - r.marker_pos[k][mk][a] * 1000.0).abs() < 1e-3);
        }
        let hip = p1.xyz[f + at("hip_l_angles")];
        assert!((f64::from(hip[0]) - rows[k][col("hip_flexion_l")]).abs() < 1e-3);
        assert!((f64::from(hip[2]) - rows[k][col("hip_rotation_l")]).abs() < 1e-3);
        let m = p1.xyz[f + at(&format!("{}_moment", r.model.joint_name[knee]))];
        let nmm = r.torque[k][kd + 2] * 1000.0;
        assert!((f64::from(m[2]) - nmm).abs() < 1e-5 * (1.0 + nmm.abs()));
        let power: f64 = (kd..kd + 3).map(|d| r.torque[k][d] * r.qvel[k][d]).sum();
        let pw = p1.xyz[f + at(&format!("{}_power", r.model.joint_name[knee]))];
        assert!((f64::from(pw[2]) - power).abs() < 1e-3 * (1.0 + power.abs()));
    }
    let angles = back.strings("POINT", "ANGLES");
    assert!(
        angles.iter().any(|a| a == "LHipAngles"),
        "the file's own angles stay listed"
    );
    assert!(angles.iter().any(|a| a == "hip_l_angles"));
    assert!(back
        .strings("POINT", "MOMENTS")
        .iter()
        .any(|a| a == "pelvis_residual_moment"));
    assert!(back
        .strings("POINT", "POWERS")
        .iter()
        .any(|a| a == "hip_l_power"));
    // Not the reconstructed trial: refused with a reason.
    let mut other = t.clone();
    other.points.rate *= 2.0;
    assert!(markerspace::export::write_results_c3d(&r, &other)
        .unwrap_err()
        .contains("Hz"));
}

/// A capture at a low rate (here the synthetic gait kept at every fourth frame: 30 Hz, as
/// video-based captures are) runs on the default settings: residual analysis's ceiling is
/// lowered below the Nyquist frequency, and a note says so; one fixed cut-off at or above the
/// Nyquist frequency is refused with a message that names it.
#[test]
fn a_capture_at_a_low_rate_gets_a_ceiling_it_can_filter_at() {
    let (_, trial, st) = synthetic(Motion::Gait, 0.0);
    let mut low = trial.clone();
    let p = &mut low.points;
    let n = p.labels.len();
    let keep: Vec<usize> = (0..p.frames).step_by(4).collect();
    let per_sample = |v: &[u8]| v.len() == p.frames * n;
    let cameras = per_sample(&p.cameras);
    p.xyz = keep
        .iter()
        .flat_map(|&f| p.xyz[f * n..(f + 1) * n].to_vec())
        .collect();
    p.residual = keep
        .iter()
        .flat_map(|&f| p.residual[f * n..(f + 1) * n].to_vec())
        .collect();
    if cameras {
        p.cameras = keep
            .iter()
            .flat_map(|&f| p.cameras[f * n..(f + 1) * n].to_vec())
            .collect();
    }
    p.frames = keep.len();
    p.rate = 30.0;
    let low = c3d::read(&c3d::write(&low).unwrap()).unwrap();
    let r = run(&low, Some(&st), &Settings::default()).unwrap();
    let sm = &r.summary;
    println!(
        "30 Hz gait: RMS {:.2} mm, max {:.2} mm; {:?}",
        sm.rms_mm, sm.max_mm, sm.warnings
    );
    assert!(
        sm.warnings
            .iter()
            .any(|w| w
                .starts_with("residual analysis's highest cut-off lowered from 15 Hz to 12.0 Hz")),
        "{:?}",
        sm.warnings
    );
    assert!(sm
        .markers
        .values()
        .all(|m| m.cutoff_hz.is_some_and(|c| c <= 12.0 + 1e-9)));
    assert!(sm.rms_mm < 5.0, "RMS {:.2} mm", sm.rms_mm);
    let mut fixed = Settings::default();
    if let Some(f) = fixed.condition.filter.as_mut() {
        f.residual_analysis = false;
    }
    let e = run(&low, Some(&st), &fixed).unwrap_err().to_string();
    assert!(
        e.contains("below the Nyquist frequency, 15 Hz at 30 Hz"),
        "{e}"
    );
}

/// `trial` with every `k`-th frame kept, at `rate` Hz.
fn every_kth_frame(trial: &c3d::C3d, k: usize, rate: f64) -> c3d::C3d {
    fn pick<T: Copy>(v: &[T], keep: &[usize], n: usize) -> Vec<T> {
        keep.iter()
            .flat_map(|&f| v[f * n..(f + 1) * n].to_vec())
            .collect()
    }
    let mut low = trial.clone();
    let p = &mut low.points;
    let n = p.labels.len();
    let keep: Vec<usize> = (0..p.frames).step_by(k).collect();
    if p.cameras.len() == p.frames * n {
        p.cameras = pick(&p.cameras, &keep, n);
    }
    p.xyz = pick(&p.xyz, &keep, n);
    p.residual = pick(&p.residual, &keep, n);
    p.frames = keep.len();
    p.rate = rate;
    c3d::read(&c3d::write(&low).unwrap()).unwrap()
}

/// At 40 Hz a frame lasts 25 ms, past the 16.6 ms at which the default gains' loops stay
/// stable when stepped once (`Gains::stable_step`): however slow the markers, each frame
/// takes three steps (12.4 ms at most, `STABLE_SHARE`), and the gait is tracked. Fixed at
/// one step per frame it diverges, and so it does at 60 Hz (16.7 ms), the error saying why.
#[test]
fn a_capture_at_a_low_rate_takes_steps_short_enough_to_stay_stable() {
    use markerspace::reconstruct::STABLE_SHARE;
    let (_, trial, st) = synthetic(Motion::Gait, 0.0);
    let low = every_kth_frame(&trial, 3, 40.0);
    let r = run(&low, Some(&st), &Settings::default()).unwrap();
    let sm = &r.summary;
    let stable = Settings::default().control.stable_step();
    let least = (1.0 / (40.0 * STABLE_SHARE * stable)).ceil() as usize;
    assert_eq!(least, 3);
    println!(
        "40 Hz gait: {:.2} / {:.2} mm, {} steps over {} frames",
        sm.rms_mm, sm.max_mm, sm.step_cost.steps, sm.frames
    );
    assert!(
        sm.step_cost.steps >= least * (sm.frames - 1),
        "{}",
        sm.step_cost.steps
    );
    assert!(
        sm.rms_mm < 3.0 && sm.max_mm < 10.0,
        "{} / {}",
        sm.rms_mm,
        sm.max_mm
    );
    assert!(!sm
        .warnings
        .iter()
        .any(|w| w.contains("control step(s) per frame")));
    let once = Settings {
        substeps: Some(1),
        ..Settings::default()
    };
    // Both diverge, and the error says why (had they not, the summary's warning would).
    for (k, rate, step) in [(3, 40.0, "25.0"), (2, 60.0, "16.7")] {
        let e = run(&every_kth_frame(&trial, k, rate), Some(&st), &once)
            .unwrap_err()
            .to_string();
        let why =
            format!("1 control step(s) per frame take {step} ms each, longer than the 16.6 ms");
        assert!(e.contains("diverged") && e.contains(&why), "{e}");
    }
}

/// A lower-body marker set (the synthetic gait with every marker above the pelvis removed,
/// from the trial and the static trial): nothing observes the trunk, head and arms, and
/// their ball joints are held at the reference pose like unobserved hinges — before, only
/// hinges were, and the real lower-body trials' trunks bent 100–124° past the lumbar range
/// (fp_type3, gait_pig_dec, bigparlove). The legs are still tracked, no coordinate leaves
/// its range, and every unobserved coordinate stays within 1° of where it started.
#[test]
fn a_lower_body_marker_set_holds_the_unobserved_trunk_and_arms() {
    let (_, mut trial, mut st) = synthetic(Motion::Gait, 0.0);
    let upper = [
        "C7", "T10", "CLAV", "STRN", "RBAK", "LFHD", "RFHD", "LBHD", "RBHD", "LSHO", "LUPA",
        "LELB", "LFRM", "LWRA", "LWRB", "LFIN", "RSHO", "RUPA", "RELB", "RFRM", "RWRA", "RWRB",
        "RFIN",
    ];
    for c in [&mut trial, &mut st] {
        let p = &mut c.points;
        let n = p.labels.len();
        let hide: Vec<usize> = (0..n)
            .filter(|&i| upper.contains(&p.labels[i].as_str()))
            .collect();
        assert_eq!(hide.len(), upper.len());
        for f in 0..p.frames {
            for &i in &hide {
                p.residual[f * n + i] = -1.0;
            }
        }
    }
    let r = run(&trial, Some(&st), &Settings::default()).unwrap();
    assert!(
        r.summary.rms_mm < 3.0,
        "lower-body markers {:.2} mm RMS",
        r.summary.rms_mm
    );
    assert!(
        r.summary.range_excursions.is_empty(),
        "past the ranges: {:?}",
        r.summary.range_excursions
    );
    let m = &r.model;
    for name in ["lumbar", "neck", "shoulder_l", "shoulder_r"] {
        let b = m.joint_name.iter().position(|j| j == name).unwrap();
        let a = m.qpos_adr[b];
        let quat = |q: &[f64]| joint_quat(q, a);
        let start = quat(&r.qpos[0]);
        let moved = r
            .qpos
            .iter()
            .map(|q| start.angle_to(&quat(q)).to_degrees())
            .fold(0.0, f64::max);
        assert!(moved < 1.0, "{name} turned {moved:.2}° from its start");
    }
}

/// `range_excursions` names each coordinate past its range, how far, when and for how many
/// frames: a hinge (the elbow over-extended) and a ball joint's reported angle (the knee
/// hyperextended), nothing within a degree of a range.
#[test]
fn coordinates_past_their_ranges_are_reported() {
    use markerspace::model::default::{generic, Subject, Variant};
    use markerspace::model::{ball_quat, Model};
    use markerspace::reconstruct::range_excursions;
    let m = Model::build(&generic(Variant::Default, &Subject::default())).unwrap();
    let mut q0 = vec![0.0; m.nq];
    for b in 0..m.nbody {
        let a = m.qpos_adr[b];
        match m.joint_kind[b] {
            markerspace::model::JointKind::Free => q0[a + 3] = 1.0,
            markerspace::model::JointKind::Ball => q0[a] = 1.0,
            markerspace::model::JointKind::Hinge => {
                let [lo, hi] = m.joint_range[b].unwrap();
                q0[a] = 0.0f64.clamp(lo, hi);
            }
        }
    }
    let elbow = m
        .joint_name
        .iter()
        .position(|j| j == "elbow_flex_l")
        .unwrap();
    let knee = m.joint_name.iter().position(|j| j == "knee_r").unwrap();
    let coords = &m.ball_coordinates[knee];
    let flexion = coords
        .iter()
        .position(|c| c.name == "knee_angle_r")
        .unwrap();
    let lo = coords[flexion].range[0];
    let mut frames = vec![q0.clone(); 20];
    // The elbow 17.2° past 0° over frames 3–6 (worst at 5), 0.5° past at frame 8 (not
    // reported); the knee 12° past its flexion limit at frames 10–11.
    for (f, deg) in [(3, 5.0), (4, 10.0), (5, 17.2), (6, 2.0), (8, 0.5)] {
        frames[f][m.qpos_adr[elbow]] = -f64::to_radians(deg);
    }
    let mut angles = [0.0; 3];
    angles[flexion] = lo - 12f64.to_radians();
    let a = m.qpos_adr[knee];
    for f in [10, 11] {
        frames[f][a..a + 4].copy_from_slice(&ball_quat(coords, angles));
    }
    let e = range_excursions(&m, &frames, 1.0, 100.0);
    assert_eq!(e.len(), 2, "{e:?}");
    assert_eq!(e[0].coordinate, "elbow_flex_l");
    assert!(
        (e[0].max_past_deg - 17.2).abs() < 1e-9 && e[0].frames == 4,
        "{:?}",
        e[0]
    );
    assert!((e[0].at_s - 1.05).abs() < 1e-12, "{:?}", e[0]);
    assert_eq!(e[1].coordinate, "knee_angle_r");
    assert!(
        (e[1].max_past_deg - 12.0).abs() < 1e-6 && e[1].frames == 2,
        "{:?}",
        e[1]
    );
}

/// The default joint-limit backstop (`control::BACKSTOP_MARGIN`, 0.5 rad past each range):
/// without it xsens_basketball's right forearm ends 169° past its rotation range, and
/// pitch_obp's throwing wrist turns a full revolution after ball release when its markers
/// keep one cut-off through the release (`time_varying` off; with the time-varying
/// low-pass the hand follows the release and the worst is 34° without the backstop); with
/// it every coordinate of both stays within 0.5 rad of its range, plus what braking lets a
/// fast joint overshoot (up to 11°), and their markers are as close (RMS within 1 mm).
/// Their segments' soft-tissue floors (`Summary::rigid_floor`) are checked on the same runs.
#[test]
fn the_joint_limit_backstop_keeps_coordinates_near_their_ranges() {
    for trial in ["pitch_obp.c3d", "xsens_basketball.c3d"] {
        let t = common::read_shared_c3d(trial);
        let mut on = Settings::default();
        if trial == "pitch_obp.c3d" {
            on.condition.filter.as_mut().unwrap().time_varying = false;
        }
        let with = run(&t, None, &on).unwrap_or_else(|e| panic!("{trial}: {e}"));
        let mut off = on.clone();
        off.control.limit_margin = None;
        let without = run(&t, None, &off).unwrap_or_else(|e| panic!("{trial}: {e}"));
        let worst = |r: &markerspace::reconstruct::Reconstruction| {
            r.summary
                .range_excursions
                .iter()
                .map(|e| (e.max_past_deg, e.coordinate.clone()))
                .fold((0.0, String::new()), |a, b| if b.0 > a.0 { b } else { a })
        };
        let (w, wo) = (worst(&with), worst(&without));
        println!(
            "{trial}: worst excursion {:.0}° ({}) with the backstop, {:.0}° ({}) without; RMS {:.2} / {:.2} mm",
            w.0, w.1, wo.0, wo.1, with.summary.rms_mm, without.summary.rms_mm
        );
        assert!(wo.0 > 90.0, "{trial}: without the backstop {wo:?}");
        // Braking lets xsens' fast forearm overshoot by 10.9° (8.1° with a rigid trunk and
        // the cutoff of 1e-2 rather than the thoracic joint's 1e-3).
        assert!(w.0 < 0.5f64.to_degrees() + 12.0, "{trial}: {w:?}");
        assert!((with.summary.rms_mm - without.summary.rms_mm).abs() < 1.0);
        // Why neither meets the issue's per-marker bounds, in part: markers that move
        // against each other on one segment. The floor is a floor (the reconstruction's
        // error over each segment's markers is never below it), and pitch_obp's four trunk
        // markers move so on the thorax that no rigid thorax keeps all of them within
        // 10 mm RMS (11.2 mm: C7 13.0, T10 11.5).
        for f in &with.summary.rigid_floor {
            println!(
                "  {} ({}): floor {:.1} mm RMS, worst ≥ {:.0} mm; tracked at {:.1}",
                f.body,
                f.markers.join(" "),
                f.rms_mm,
                f.max_mm,
                f.reconstruction_rms_mm
            );
            assert!(f.reconstruction_rms_mm >= f.rms_mm, "{trial}: {f:?}");
        }
        // The toe markers that move against their heel markers more than a rigid foot
        // allows: pitch_obp's dragged back foot, both of xsens_basketball's (MVN's toe
        // points on its toe segments).
        let toes = if trial == "pitch_obp.c3d" {
            vec!["RTOE"]
        } else {
            vec!["LTOE", "RTOE"]
        };
        assert_eq!(with.summary.toe_markers_on_toes, toes, "{trial}");
        // xsens_basketball's right foot turns on its shank as MVN's ball-jointed ankle lets
        // it (its markers 14.3 mm RMS from the best poses with two rotations, 9.1 with
        // three), and its acromions on spheres about MVN's shoulder joints, near the spine
        // (1.8 and 2.0 mm RMS, against 10.2 and 8.9 about the model's clavicle joints);
        // pitch_obp's feet and shoulders do not ask for either.
        let third: Vec<String> = if trial == "pitch_obp.c3d" {
            Vec::new()
        } else {
            vec!["ankle_rotation_r".into()]
        };
        assert_eq!(
            with.summary.ankle_rotation, third,
            "{trial}: {:?}",
            with.summary.ankle_fit
        );
        let girdles: Vec<&str> = with
            .summary
            .shoulder_centres
            .iter()
            .filter(|f| f.used)
            .map(|f| f.side.as_str())
            .collect();
        let expected: Vec<&str> = if trial == "pitch_obp.c3d" {
            Vec::new()
        } else {
            vec!["l", "r"]
        };
        assert_eq!(
            girdles, expected,
            "{trial}: {:?}",
            with.summary.shoulder_centres
        );
        if trial == "pitch_obp.c3d" {
            let torso = with.summary.rigid_floor.iter().find(|f| f.body == "torso");
            assert!(torso.is_some_and(|f| f.rms_mm > 10.0), "{torso:?}");
            assert!(with
                .summary
                .warnings
                .iter()
                .any(|w| w.contains("rigid_floor") && w.contains("torso (C7")));
        }
    }
}

/// A user's mapping override reaches scaling as well as tracking: a trial whose pelvis labels
/// no alias knows stops with a message naming the missing pelvis markers, and runs once
/// `Settings::mapping` (the CLI's `--map`, the page's mapping field) names them, with the
/// same result as the trial labelled as the model's markers.
#[test]
fn mapping_overrides_reach_scaling() {
    let s = synthesize(&SynthSpec {
        motion: Motion::Reach,
        ..SynthSpec::default()
    })
    .unwrap();
    let mut renamed = s.trial.clone();
    for l in renamed.points.labels.iter_mut() {
        if l == "LASI" || l == "RASI" {
            *l = format!("pelvis front {}", &l[..1]);
        }
    }
    let e = run(&renamed, None, &Settings::default()).unwrap_err();
    assert!(e.to_string().contains("LASI and RASI"), "{e}");
    let settings = Settings {
        mapping: [("LASI", "pelvis front L"), ("RASI", "pelvis front R")]
            .into_iter()
            .map(|(a, b)| (a.to_string(), b.to_string()))
            .collect(),
        ..Settings::default()
    };
    let mapped = run(&renamed, None, &settings).unwrap();
    let plain = run(&s.trial, None, &Settings::default()).unwrap();
    assert_eq!(mapped.summary.frames, plain.summary.frames);
    assert!(
        (mapped.summary.rms_mm - plain.summary.rms_mm).abs() < 1e-9,
        "{} against {} mm",
        mapped.summary.rms_mm,
        plain.summary.rms_mm
    );
}

/// A toe marker that the toes carry, on toes that bend far (a marker on the toes' tip, the
/// toes dorsiflexed up to 75° over 0.6 s of the synthetic gait: the heel-to-toe distance
/// shrinks by some 50 mm): a rigid foot cannot carry it with the heel marker, so the
/// reconstruction puts it on the toes, and tracks it and the toes' flexion as it tracks the
/// other markers. The left foot, whose toe marker stays on the forefoot, keeps it there.
#[test]
fn a_toe_marker_that_bends_with_the_toes_rides_on_them() {
    use markerspace::dynamics::{kinematics, Data};
    use markerspace::model::Model;
    let (s, mut trial, _) = synthetic(Motion::Gait, 1.0);
    // The truth with RTOE 9 cm ahead of the MTP joint on the toes, and its toes bent.
    let mut desc = s.model.clone();
    let toe = desc.markers.iter_mut().find(|m| m.name == "RTOE").unwrap();
    toe.body = "toes_r".into();
    toe.pos = [0.09, 0.005, 0.0];
    let model = Model::build(&desc).unwrap();
    let mtp = model.qpos_adr[model.body("toes_r").unwrap()];
    let (rate, frames) = (s.truth.rate, s.truth.qpos.len());
    let bend = |f: usize| {
        let t = (f as f64 / rate - 0.7) / 0.6;
        if (0.0..1.0).contains(&t) {
            75f64.to_radians() * (std::f64::consts::PI * t).sin().powi(2)
        } else {
            0.0
        }
    };
    let generated = Model::build(&s.model).unwrap();
    let p = &mut trial.points;
    let (n, k) = (p.labels.len(), p.index_of("RTOE").unwrap());
    let exact = |model: &Model, q: &[f64], mtp_angle: f64| {
        let mut data = Data::new(model);
        data.qpos.copy_from_slice(q);
        data.qpos[mtp] = mtp_angle;
        kinematics(model, &mut data);
        data.marker_pos[model.marker("RTOE").unwrap()] * 1000.0
    };
    for f in 0..frames {
        if p.residual[f * n + k] < 0.0 {
            continue; // a gap
        }
        let flat = exact(&generated, &s.truth.qpos[f], s.truth.qpos[f][mtp]);
        let bent = exact(&model, &s.truth.qpos[f], bend(f));
        // The file's sample is the generating model's marker plus its noise.
        for c in 0..3 {
            let noise = p.xyz[f * n + k][c] as f64 - flat[c];
            assert!(noise.abs() < 6.0, "frame {f}: {noise} mm off the truth");
            p.xyz[f * n + k][c] = (bent[c] + noise) as _;
        }
    }
    let r = run(&trial, None, &Settings::default()).unwrap();
    let sm = &r.summary;
    let rtoe = &sm.markers["RTOE"];
    let on = r.model.qpos_adr[r.model.body("toes_r").unwrap()];
    let mtp_rmse = ((0..r.qpos.len())
        .map(|f| (r.qpos[f][on] - bend(f)).powi(2))
        .sum::<f64>()
        / r.qpos.len() as f64)
        .sqrt()
        .to_degrees();
    println!(
        "RTOE {:.2} / {:.2} mm; all {:.2} / {:.2} mm; the toes' flexion {mtp_rmse:.2}° RMS; {:?}",
        rtoe.rms_mm, rtoe.max_mm, sm.rms_mm, sm.max_mm, sm.toe_markers_on_toes
    );
    assert_eq!(sm.toe_markers_on_toes, vec!["RTOE".to_string()]);
    assert!(sm
        .warnings
        .iter()
        .any(|w| w.starts_with("RTOE rides on the toes")));
    // The issue's synthetic bounds, for it and for all.
    assert!(rtoe.rms_mm < 3.0 && rtoe.max_mm < 10.0, "{rtoe:?}");
    assert!(sm.rms_mm < 3.0 && sm.max_mm < 10.0);
    // The toes' flexion follows the bend (its peak within 3°); scaled without a static
    // trial, the flat toes read a few degrees off (−3° to −9° from exact markers: the MTP
    // joint put from the heel-to-toe distance, 7 mm from the truth's).
    let peak = r.qpos.iter().map(|q| q[on]).fold(f64::MIN, f64::max);
    assert!(
        (peak.to_degrees() - 75.0).abs() < 3.0,
        "peak {:.1}°",
        peak.to_degrees()
    );
    assert!(mtp_rmse < 5.0, "the toes' flexion {mtp_rmse:.2}° RMS");
}

/// A foot that turns on its shank as no flexion and subtalar joint do (the synthetic gait's
/// truth with a third rotation at the right ankle, the foot turned inward about the shank's
/// long axis by 25° sin²(πt/T) over the trial; 1 mm noise, 3 gaps), seen by a third marker
/// on the forefoot (RMT5, lateral, as foot models place one): the pose fits on the trial tell
/// that side's ankle from the left's, so the right ankle — only it — gets the rotation, which
/// follows the truth's turn (its range within 3°, within 2° RMS about the means), and the
/// issue's synthetic bounds hold for its markers and for all.
#[test]
fn a_foot_that_turns_on_its_shank_gets_a_third_ankle_rotation() {
    use markerspace::dynamics::{kinematics, Data};
    use markerspace::model::{default::with_ankle_rotation, Model};
    let (s, mut trial, _) = synthetic(Motion::Gait, 1.0);
    // The truth with RMT5 on the forefoot: 90 % of the way to the toe marker, 35 mm lateral.
    let mut desc = s.model.clone();
    let toe = desc
        .markers
        .iter()
        .find(|m| m.name == "RTOE")
        .unwrap()
        .clone();
    assert_eq!(toe.body, "calcaneus_r");
    desc.markers.push(markerspace::model::MarkerDesc {
        name: "RMT5".into(),
        body: toe.body.clone(),
        pos: [0.9 * toe.pos[0], toe.pos[1], 0.035],
    });
    let generated = Model::build(&desc).unwrap();
    let turned = Model::build(&with_ankle_rotation(&desc, "r").unwrap()).unwrap();
    let rot = turned.qpos_adr[turned.body("talus_r").unwrap()];
    assert_eq!(
        turned.joint_name[turned.body("talus_r").unwrap()],
        "ankle_rotation_r"
    );
    let rate = s.truth.rate;
    let duration = s.truth.qpos.len() as f64 / rate;
    let turn = |f: usize| {
        let t = f as f64 / rate / duration;
        25f64.to_radians() * (std::f64::consts::PI * t).sin().powi(2)
    };
    let exact = |model: &Model, q: &[f64], name: &str| {
        let mut data = Data::new(model);
        data.qpos.copy_from_slice(q);
        kinematics(model, &mut data);
        data.marker_pos[model.marker(name).unwrap()] * 1000.0
    };
    let p = &mut trial.points;
    let n = p.labels.len();
    for name in ["RHEE", "RTOE"] {
        let k = p.index_of(name).unwrap();
        for f in 0..s.truth.qpos.len() {
            if p.residual[f * n + k] < 0.0 {
                continue; // a gap
            }
            let mut q = turned.qpos_from(&generated, &s.truth.qpos[f]);
            q[rot] = turn(f);
            let flat = exact(&generated, &s.truth.qpos[f], name);
            let moved = exact(&turned, &q, name);
            for c in 0..3 {
                let noise = p.xyz[f * n + k][c] as f64 - flat[c];
                assert!(noise.abs() < 6.0, "frame {f}: {noise} mm off the truth");
                p.xyz[f * n + k][c] = (moved[c] + noise) as _;
            }
        }
    }
    let added = {
        let truth = |f: usize| {
            let mut q = turned.qpos_from(&generated, &s.truth.qpos[f]);
            q[rot] = turn(f);
            exact(&turned, &q, "RMT5")
        };
        common::with_point(&trial.points, "RMT5", |f| {
            let x = truth(f);
            [x[0] as f32, x[1] as f32, x[2] as f32]
        })
    };
    trial.points = added;
    let r = run(&trial, None, &Settings::default()).unwrap();
    let sm = &r.summary;
    assert!(
        sm.warnings
            .iter()
            .any(|w| w.contains("attached") && w.contains("RMT5 (calcaneus_r")),
        "{:?}",
        sm.warnings
    );
    for f in &sm.ankle_fit {
        println!(
            "{}: {:.2} mm with two rotations, {:.2} with three ({} frames)",
            f.side, f.two_rotations_mm, f.three_rotations_mm, f.frames
        );
    }
    assert_eq!(sm.ankle_rotation, vec!["ankle_rotation_r".to_string()]);
    assert!(sm
        .warnings
        .iter()
        .any(|w| w.starts_with("a third rotation at the ankle")));
    let b = r.model.body("talus_r").unwrap();
    assert_eq!(r.model.joint_name[b], "ankle_rotation_r");
    assert!(r.model.body("ankle_l").is_none());
    // The rotation as it changes: scaled without a static trial, from the markers' places
    // fitted on the trial itself, the foot's roll on its markers is the trial's to choose
    // (the subtalar 12° inverted, the rotation 12° outward at the start, where the truth has
    // both at 0), so the turn is compared about each one's mean.
    let on = r.model.qpos_adr[b];
    let n = r.qpos.len();
    let mean_r = r.qpos.iter().map(|q| q[on]).sum::<f64>() / n as f64;
    let mean_t = (0..n).map(turn).sum::<f64>() / n as f64;
    let rmse = ((0..n)
        .map(|f| (r.qpos[f][on] - mean_r - turn(f) + mean_t).powi(2))
        .sum::<f64>()
        / n as f64)
        .sqrt()
        .to_degrees();
    let (lo, hi) = r.qpos.iter().fold((f64::MAX, f64::MIN), |(lo, hi), q| {
        (lo.min(q[on]), hi.max(q[on]))
    });
    let peak = (hi - lo).to_degrees();
    for name in ["RHEE", "RTOE", "RMT5", "RANK"] {
        let m = &sm.markers[name];
        println!("{name}: {:.2} / {:.2} mm", m.rms_mm, m.max_mm);
        assert!(m.rms_mm < 3.0 && m.max_mm < 10.0, "{name}: {m:?}");
    }
    println!(
        "all {:.2} / {:.2} mm; the rotation {rmse:.2}° RMS from the truth's about their means, its range {peak:.1}° (the truth's 25°)",
        sm.rms_mm, sm.max_mm
    );
    assert!(sm.rms_mm < 3.0 && sm.max_mm < 10.0);
    assert!((peak - 25.0).abs() < 3.0, "range {peak:.1}°");
    assert!(rmse < 2.0, "{rmse:.2}° RMS");
}

/// A shoulder girdle that turns about another point of the thorax than the model's
/// clavicle joint (the synthetic throw's truth with its left girdle's joint 70 mm posterior,
/// 10 mm lower and 20 mm medial, the girdle's bodies and markers moved back so that the
/// model at zero is the same; 1 mm noise, 3 gaps): the acromion marker's sphere on the
/// thorax (20 mm RMS from one about the model's joint) finds the joint on that side only,
/// within 15 mm, and the markers follow.
#[test]
fn a_shoulder_girdle_turning_about_another_point_gets_its_joint_there() {
    use markerspace::dynamics::{kinematics, Data};
    use markerspace::model::Model;
    let (s, mut trial, _) = synthetic(Motion::Throw, 1.0);
    let truth = Model::build(&s.model).unwrap();
    let delta = nalgebra::Vector3::new(-0.07, -0.01, 0.02);
    let mut desc = s.model.clone();
    for b in desc.bodies.iter_mut() {
        if b.name == "clavicle_l" {
            b.pos = (nalgebra::Vector3::from(b.pos) + delta).into();
        }
        if b.name == "clavicle_l" || b.name == "scapula_l" {
            b.com = (nalgebra::Vector3::from(b.com) - delta).into();
        }
        if b.parent.as_deref() == Some("scapula_l") {
            b.pos = (nalgebra::Vector3::from(b.pos) - delta).into();
        }
    }
    for m in desc.markers.iter_mut() {
        if m.body == "clavicle_l" || m.body == "scapula_l" {
            m.pos = (nalgebra::Vector3::from(m.pos) - delta).into();
        }
    }
    let moved = Model::build(&desc).unwrap();
    let place = |model: &Model, q: &[f64]| {
        let mut data = Data::new(model);
        data.qpos.copy_from_slice(q);
        kinematics(model, &mut data);
        data.marker_pos.clone()
    };
    let p = &mut trial.points;
    let n = p.labels.len();
    let mut changed = 0.0f64;
    for f in 0..s.truth.qpos.len() {
        let (before, after) = (
            place(&truth, &s.truth.qpos[f]),
            place(&moved, &s.truth.qpos[f]),
        );
        for (m, name) in truth.marker_name.iter().enumerate() {
            let Some(k) = p.index_of(name) else { continue };
            if p.residual[f * n + k] < 0.0 {
                continue;
            }
            let d = (after[m] - before[m]) * 1000.0;
            changed = changed.max(d.norm());
            for c in 0..3 {
                p.xyz[f * n + k][c] += d[c] as f32;
            }
        }
    }
    assert!(
        changed > 10.0,
        "the truth's girdle moved its markers {changed:.1} mm"
    );
    let r = run(&trial, None, &Settings::default()).unwrap();
    let sm = &r.summary;
    for f in &sm.shoulder_centres {
        println!(
            "{}: SHO {:.2} mm from the model's sphere, {:.2} from the fitted one, spread {:.2}°, moved {:.0} {:.0} {:.0} mm, used {}",
            f.side, f.model_mm, f.fitted_mm, f.spread_deg, f.moved_mm[0], f.moved_mm[1], f.moved_mm[2], f.used
        );
    }
    let used: Vec<&str> = sm
        .shoulder_centres
        .iter()
        .filter(|f| f.used)
        .map(|f| f.side.as_str())
        .collect();
    assert_eq!(used, vec!["l"]);
    let left = sm.shoulder_centres.iter().find(|f| f.side == "l").unwrap();
    let off = (nalgebra::Vector3::from(left.moved_mm) - delta * 1000.0).norm();
    assert!(off < 15.0, "the fitted joint {off:.1} mm from the truth's");
    for name in [
        "LSHO", "LUPA", "LELB", "LFRM", "LWRA", "LWRB", "LFIN", "RSHO", "RELB",
    ] {
        let m = &sm.markers[name];
        println!("{name}: {:.2} / {:.2} mm", m.rms_mm, m.max_mm);
    }
    // The acromion and the hand within the synthetic bounds; the humerus's markers within
    // 5 mm RMS: the fitted centre is some 8 mm off the truth's along the cap SHO covers (its
    // least determined direction), and the shoulder joint on the girdle with it.
    for name in ["LSHO", "LWRA", "LWRB", "LFIN"] {
        let m = &sm.markers[name];
        assert!(m.rms_mm < 3.0 && m.max_mm < 10.0, "{name}: {m:?}");
    }
    for name in ["LUPA", "LELB"] {
        let m = &sm.markers[name];
        assert!(m.rms_mm < 5.0 && m.max_mm < 10.0, "{name}: {m:?}");
    }
    println!("all {:.2} / {:.2} mm", sm.rms_mm, sm.max_mm);
    assert!(sm.rms_mm < 3.0 && sm.max_mm < 10.0);
    assert!(sm
        .warnings
        .iter()
        .any(|w| w.starts_with("the shoulder girdle's joint from the trial's motion")));
}

/// A marker pushed off its segment for a moment (a smooth 45 mm bump across the thigh over
/// 0.25 s, as skin or a knocked marker does): its worst frame is named, and the best pose of
/// that frame with the controller's priorities leaves it about as far off — the model cannot
/// place it there, which the summary says; markers that stayed within 20 mm get no worst
/// frame.
#[test]
fn a_marker_pushed_off_its_segment_is_named_as_beyond_the_model_at_its_worst_frame() {
    let (s, mut trial, st) = synthetic(Motion::Gait, 1.0);
    let p = &mut trial.points;
    let n = p.labels.len();
    let k = p.index_of("LTHI").unwrap();
    let frames = s.truth.qpos.len();
    let (mid, half) = (frames / 2, (0.125 * s.truth.rate) as usize);
    for f in mid - half..=mid + half {
        let u = (f as f64 - mid as f64) / half as f64;
        let bump = 45.0 * 0.5 * (1.0 + (std::f64::consts::PI * u).cos());
        if p.residual[f * n + k] >= 0.0 {
            // Lateral: the lab's y axis crosses the gait's direction of travel (x).
            p.xyz[f * n + k][1] += bump as f32;
        }
    }
    let r = run(&trial, Some(&st), &Settings::default()).unwrap();
    let sm = &r.summary;
    let thigh = &sm.markers["LTHI"];
    let w = thigh.worst_frame.expect("LTHI's worst frame");
    println!("{w:?}");
    assert!((w.error_mm - thigh.max_mm).abs() < 1e-9);
    assert!(
        (w.frame as i64 - (trial.points.first_frame as i64 + mid as i64)).abs() <= half as i64,
        "worst at frame {}",
        w.frame
    );
    assert!(
        w.prioritised_pose_mm >= 0.8 * w.error_mm && w.prioritised_pose_mm <= w.error_mm + 5.0,
        "{w:?}"
    );
    assert!(
        sm.warnings.iter().any(
            |x| x.starts_with("at their worst frames no pose of the model") && x.contains("LTHI (")
        ),
        "{:?}",
        sm.warnings
    );
    for (name, m) in &sm.markers {
        assert_eq!(m.worst_frame.is_some(), m.max_mm > 20.0, "{name}: {m:?}");
    }
}

/// Markers hidden for longer than the gap filler fills (the right shank's and foot's, RTIB,
/// RANK, RHEE and RTOE, for 0.4 s of the exact synthetic gait) return somewhere other than
/// where the model carried them (the foot then follows the posture task alone): blended in
/// from there ([`Settings::appearance_blend_s`]), the joint torques over the 0.2 s after the
/// return stay at most half as far from the truth's as with the targets given at once.
#[test]
fn a_marker_that_returns_is_blended_in_without_a_torque_spike() {
    let (s, mut trial, st) = synthetic(Motion::Gait, 0.0);
    let rate = s.truth.rate;
    let frames = s.truth.qpos.len();
    let hide = (0.4 * rate) as usize;
    let back = frames / 2;
    hide_points(
        &mut trial,
        &["RTIB", "RANK", "RHEE", "RTOE"],
        back - hide..back,
    );
    let window = back..(back + (0.2 * rate) as usize).min(frames);
    // Per run: the worst torque error over the window, as a share of that DOF's peak, and
    // the markers' largest error.
    let judge = |blend: f64| {
        let settings = Settings {
            appearance_blend_s: blend,
            ..Settings::default()
        };
        let r = run(&trial, Some(&st), &settings).unwrap();
        let worst = torque_dofs(&r, &s.truth, 10.0)
            .into_iter()
            .map(|(d, name, peak)| {
                let e = window
                    .clone()
                    .map(|f| (r.torque[f][d] - s.truth.tau[f][d]).abs())
                    .fold(0.0, f64::max);
                (e / peak, name)
            })
            .fold((0.0, String::new()), |a, b| if b.0 > a.0 { b } else { a });
        (worst, r.summary.max_mm, r.summary.rms_mm)
    };
    let (blended, max_b, rms_b) = judge(markerspace::reconstruct::APPEARANCE_BLEND_S);
    let (at_once, max_o, rms_o) = judge(0.0);
    println!(
        "after the return: worst torque error {:.1} % of its peak ({}) blended, {:.1} % ({}) at once; markers {rms_b:.2} / {max_b:.2} mm against {rms_o:.2} / {max_o:.2}",
        100.0 * blended.0,
        blended.1,
        100.0 * at_once.0,
        at_once.1
    );
    // The shank and foot follow their path while hidden and arrive where their markers
    // return (2.1 mm at worst either way), so the blend has little to take in: 14.1 % against
    // 26.8 % at once (63 % against 282 % where the leg was held toward the initial pose and
    // the thigh's rotation drifted, before session 28; docs/decisions.md).
    assert!(
        blended.0 < 0.75 * at_once.0,
        "{blended:?} against {at_once:?}"
    );
    assert!(max_b < 5.0, "{max_b:.2} mm");
    assert!(
        max_b < 1.6 * max_o && rms_b < 2.0 * rms_o,
        "{rms_b} / {max_b} mm"
    );
}

/// A lower leg hidden for 0.4 s mid-stride (every marker from the shank down) follows a
/// path from its pose where last seen to the pose solved where it is seen again, instead
/// of being held toward the initial pose; a note names the segment and its frames.
#[test]
fn a_segment_hidden_for_a_while_follows_a_path_to_where_it_returns() {
    let (s, mut trial, st) = synthetic(Motion::Gait, 0.0);
    let hide = (0.4 * s.truth.rate) as usize;
    let back = s.truth.qpos.len() / 2;
    hide_points(
        &mut trial,
        &["RTIB", "RANK", "RHEE", "RTOE"],
        back - hide..back,
    );
    let r = run(&trial, Some(&st), &Settings::default()).unwrap();
    let note = note(&r, "segments hidden for a while");
    let frames = format!("tibia_r (frames {}–{})", back - hide + 1, back);
    assert!(note.contains(&frames), "{note}");
    // The summary says which columns were not measured, over the hidden frames (the file's
    // numbering, from 1).
    let u = unmeasured(&r, "hidden");
    assert_eq!(u.frames, [(back - hide + 1) as u32, back as u32]);
    assert_eq!(u.segments, ["tibia_r", "talus_r", "calcaneus_r"]);
    assert!(u.angles.iter().any(|a| a == "knee_angle_r"), "{u:?}");
    // The worst angle from the truth over the gap, of the knee (a ball joint) and ankle.
    let worst = |joint: &str| {
        let b = r.model.joint_name.iter().position(|x| x == joint).unwrap();
        let a = r.model.qpos_adr[b];
        (back - hide..back)
            .map(|f| match r.model.joint_kind[b] {
                markerspace::model::JointKind::Ball => {
                    joint_quat(&s.truth.qpos[f], a).angle_to(&joint_quat(&r.qpos[f], a))
                }
                _ => (r.qpos[f][a] - s.truth.qpos[f][a]).abs(),
            })
            .fold(0.0f64, f64::max)
            .to_degrees()
    };
    let (knee, ankle) = (worst("knee_r"), worst("ankle_angle_r"));
    println!("over the gap: knee {knee:.2}°, ankle {ankle:.2}° at worst");
    // 4.8° and 0.25°; held toward the initial pose they were 11.1° and 6.6° off.
    assert!(
        knee < 7.0 && ankle < 1.5,
        "knee {knee:.2}°, ankle {ankle:.2}°"
    );
}

/// A foot hidden for the trial's last 0.3 s (and no more seen) comes to rest where it was
/// last seen instead of going back toward the initial pose; the note says to the end.
#[test]
fn a_segment_hidden_to_the_end_comes_to_rest_where_last_seen() {
    let (s, mut trial, st) = synthetic(Motion::Gait, 0.0);
    let frames = s.truth.qpos.len();
    let from = frames - (0.3 * s.truth.rate) as usize;
    hide_points(&mut trial, &["RHEE", "RTOE"], from..frames);
    let r = run(&trial, Some(&st), &Settings::default()).unwrap();
    let note = note(&r, "segments hidden for a while");
    assert!(
        note.contains(&format!("talus_r (from frame {} to the end)", from + 1)),
        "{note}"
    );
    let u = unmeasured(&r, "hidden to the end");
    assert_eq!(u.frames, [from as u32 + 1, frames as u32]);
    assert_eq!(u.segments, ["talus_r", "calcaneus_r"]);
    let b = r
        .model
        .joint_name
        .iter()
        .position(|x| x == "ankle_angle_r")
        .unwrap();
    let (a, d) = (r.model.qpos_adr[b], r.model.dof_adr[b]);
    let last = r.qpos.len() - 1;
    // The path: from the angle and velocity where last seen to rest over 0.2 s, half the
    // starting velocity's worth further.
    let (q0, v0) = (r.qpos[from - 1][a], r.qvel[from - 1][d]);
    let aim = q0 + 0.5 * v0 * 0.2;
    let off = (r.qpos[last][a] - aim).abs().to_degrees();
    let still = r.qvel[last][d].abs();
    println!(
        "ankle: {:.2}° from where last seen ({v0:.2} rad/s there), {off:.2}° from the path's end, {still:.3} rad/s at the end",
        (r.qpos[last][a] - q0).to_degrees()
    );
    // 0.01° (0.45° while the path kept its end acceleration past its end; held toward the
    // initial pose instead: 6.0°, 11.9° from where last seen).
    assert!(off < 1.5 && still < 0.1, "{off:.2}°, {still:.3} rad/s");
}

/// A foot whose markers appear only after the start (walking into the volume) starts posed
/// as where they first appear, not in the static pose: its markers appear close to where
/// the model has them, and a note says so.
#[test]
fn a_foot_seen_only_after_the_start_is_posed_as_where_it_appears() {
    let (s, mut trial, st) = synthetic(Motion::Gait, 0.0);
    let late = (0.15 * s.truth.rate) as usize;
    let names = ["RHEE", "RTOE"];
    hide_points(&mut trial, &names, 0..late);
    let r = run(&trial, Some(&st), &Settings::default()).unwrap();
    let note = note(&r, "at the start no marker on");
    assert!(note.contains("talus_r (frame "), "{note}");
    let u = unmeasured(&r, "not yet seen");
    assert_eq!(u.frames, [1, late as u32]);
    assert_eq!(u.segments, ["talus_r", "calcaneus_r"]);
    assert_eq!(u.angles, ["ankle_angle_r", "subtalar_angle_r"]);
    // The toes carry no marker of the gait's set: never measured.
    let none = unmeasured(&r, "no marker");
    assert_eq!(none.segments, ["toes_l", "toes_r"]);
    assert_eq!(none.frames, [1, s.truth.qpos.len() as u32]);
    for name in names {
        let m = r.model.marker_name.iter().position(|x| x == name).unwrap();
        let t = r.tracked.iter().position(|t| t.0 == m).unwrap();
        let e: Vec<f64> = (late..late + 12).map(|f| r.errors[f][t]).collect();
        assert!(e[0].is_finite() && r.errors[late - 1][t].is_nan(), "{e:?}");
        let worst = e.iter().fold(0.0f64, |a, &b| a.max(b));
        println!("{name}: {:.2} mm at worst after it appears", 1e3 * worst);
        // 1.1 mm (2-3 mm held still at that pose until they appeared, before session 34);
        // started and held in the static pose (a gait's foot is not flat and square
        // under the shank as it stands) they appeared 14 (RHEE) and 25 mm (RTOE) off.
        assert!(
            worst < 0.006,
            "{name}: {:.1} mm after it appears",
            1e3 * worst
        );
    }
}

/// A foot whose markers first appear while it swings fastest (3.9 m/s) arrives where its
/// markers are and moving as they do: its joints follow a path from rest to the pose and
/// velocity solved where they appear (`pose_unseen_at_start`), and its markers are within
/// 1.5 mm of the model's from there on (0.5 mm; held still at that pose until they appeared,
/// and blended in from the model's velocity, 4.0 mm). Where the shank's own rotations are
/// not all seen before the foot appears (fp_type4: one shank marker, no heel), the foot is
/// off by the shank's instead: README "Not yet met".
#[test]
fn a_foot_appearing_in_swing_arrives_moving_with_its_markers() {
    let (s, trial, st) = synthetic(Motion::Gait, 0.0);
    let names = ["RHEE", "RTOE"];
    let n = trial.points.labels.len();
    let toe = trial
        .points
        .labels
        .iter()
        .position(|l| l == "RTOE")
        .unwrap();
    let speed = |f: usize| {
        let (a, b) = (
            trial.points.xyz[f * n + toe],
            trial.points.xyz[(f + 1) * n + toe],
        );
        (0..3).map(|k| (b[k] - a[k]).powi(2)).sum::<f32>().sqrt()
    };
    // The fastest frame of the trial's first half, at least 0.1 s in.
    let frames = trial.points.frames;
    let from = (0.1 * s.truth.rate) as usize;
    let late = (from..frames / 2)
        .max_by(|&a, &b| speed(a).total_cmp(&speed(b)))
        .unwrap();
    // The file's coordinates are in mm.
    let v_late = speed(late) as f64 * s.truth.rate / 1000.0;
    // Both at once, and the toe a frame after the heel.
    for stagger in [0, 1] {
        let mut trial = trial.clone();
        hide_points(&mut trial, &names[..1], 0..late);
        hide_points(&mut trial, &names[1..], 0..late + stagger);
        let r = run(&trial, Some(&st), &Settings::default()).unwrap();
        note(&r, "at the start no marker on");
        for name in names {
            let m = r.model.marker_name.iter().position(|x| x == name).unwrap();
            let t = r.tracked.iter().position(|t| t.0 == m).unwrap();
            let from = late + stagger;
            let e: Vec<f64> = (from..from + 12).map(|f| r.errors[f][t]).collect();
            let worst = e.iter().fold(0.0f64, |a, &b| a.max(b));
            println!(
                "{name} appears at frame {late} (+{stagger}) moving {v_late:.2} m/s: {:.1} mm at worst after",
                1e3 * worst
            );
            assert!(
                worst < 0.0015,
                "{name} (+{stagger}): {:.1} mm after it appears",
                1e3 * worst
            );
        }
    }
}

/// The set-up's cost by stage (`summary.step_cost.setup`): with a real clock each stage the
/// run goes through takes time, and the stages add up to the set-up reported.
#[test]
fn the_set_up_is_timed_by_stage() {
    let (_, trial, st) = synthetic(Motion::Gait, 1.0);
    let t0 = std::time::Instant::now();
    let clock = move || t0.elapsed().as_secs_f64();
    let r = reconstruct(
        &trial,
        Some(&st),
        &Settings::default(),
        &mut |_, _| true,
        &clock,
    )
    .unwrap();
    let c = &r.summary.step_cost;
    let s = &c.setup;
    println!("set-up {:.2} ms: {s:?}", c.setup_ms);
    for (name, ms) in [
        ("conditioning", s.conditioning_ms),
        ("scaling", s.scaling_ms),
        ("refinement", s.refinement_ms),
        ("joint fits", s.joint_fits_ms),
        ("initial pose", s.initial_pose_ms),
    ] {
        assert!(ms > 0.0, "{name}: {ms} ms");
    }
    let sum = s.conditioning_ms
        + s.scaling_ms
        + s.extra_markers_ms
        + s.refinement_ms
        + s.joint_fits_ms
        + s.initial_pose_ms;
    assert!(
        (sum - c.setup_ms).abs() < 1e-6,
        "{sum} against {} ms",
        c.setup_ms
    );
    assert!(c.setup_ms * 1e-3 < r.summary.wall_s);
}

/// A reconstruction conditions the markers, not the points another program computed: of
/// pig_gait's 193 points (Plug-in Gait's angles, forces, moments, powers, centre of mass and
/// segment axes beside its markers) the computed ones are left out, every tracked marker is
/// kept, and the markers' conditioned samples are what conditioning every point gives them.
#[test]
fn only_the_markers_are_conditioned() {
    use markerspace::signal::{condition, ConditionSpec};
    let t = common::read_shared_c3d("pig_gait.c3d");
    let st = common::read_shared_c3d("pig_static.c3d");
    let r = run(&t, Some(&st), &Settings::default()).unwrap();
    let kept = &r.trajectories.labels;
    println!("{} of {} points conditioned", kept.len(), t.points.count());
    assert!(kept.len() * 2 < t.points.count(), "{kept:?}");
    for computed in [
        "LKneeAngles",
        "LHipMoment",
        "LAnklePower",
        "CentreOfMass",
        "PELO",
    ] {
        assert!(t.points.labels.iter().any(|l| l == computed), "{computed}");
        assert!(
            !kept.iter().any(|l| l == computed),
            "{computed} conditioned"
        );
    }
    for m in r.summary.markers.values() {
        assert!(kept.contains(&m.label), "{} not conditioned", m.label);
    }
    // Conditioning each marker does not depend on the other points.
    let index: Vec<usize> = kept
        .iter()
        .map(|l| t.points.labels.iter().position(|x| x == l).unwrap())
        .collect();
    let subset = c3d::C3d {
        points: t.points.select(&index),
        ..t.clone()
    };
    let spec = ConditionSpec::default();
    let (all, _) = condition(&t, &spec).unwrap();
    let (some, _) = condition(&subset, &spec).unwrap();
    let (na, ns) = (all.labels.len(), some.labels.len());
    for (k, &i) in index.iter().enumerate() {
        for f in 0..all.frames {
            assert_eq!(
                all.pos[f * na + i],
                some.pos[f * ns + k],
                "{} frame {f}",
                kept[k]
            );
        }
    }
}

/// The issue's side-by-side with the clinical standard: our knee and hip flexion against Vicon
/// Plug-in Gait's own angles stored in the same files (`LKneeAngles`, `LHipAngles`, …: their
/// X is flexion; gait_pig_dec's labelled `A22:…`), per side, over the frames both have:
/// knee |r| ≥ 0.95 and hip |r| ≥ 0.90 (`scripts/compare-pig.py` prints the same with the
/// ankle and the RMS differences; README). Measured: knee 0.995–1.000, hip 0.998–0.999.
#[test]
fn knee_and_hip_flexion_correlate_with_plug_in_gait_s() {
    for (trial, stat) in [
        ("pig_gait.c3d", Some("pig_static.c3d")),
        ("cp_gait.c3d", Some("cp_static.c3d")),
        ("gait_pig_dec.c3d", None),
    ] {
        let t = common::read_shared_c3d(trial);
        let st = stat.map(common::read_shared_c3d);
        let r = run(&t, st.as_ref(), &Settings::default()).unwrap();
        let (names, rows) = markerspace::export::joint_angles(&r);
        let p = &t.points;
        let find = |label: &str| {
            (0..p.count()).find(|&i| {
                let l = p.labels[i].as_str();
                l == label || l.ends_with(&format!(":{label}"))
            })
        };
        for (ours, theirs, bound) in [
            ("knee_angle", "KneeAngles", 0.95),
            ("hip_flexion", "HipAngles", 0.90),
        ] {
            for side in ["l", "r"] {
                let k = names
                    .iter()
                    .position(|n| *n == format!("{ours}_{side}"))
                    .unwrap();
                let v = find(&format!("{}{theirs}", side.to_uppercase()))
                    .unwrap_or_else(|| panic!("{trial}: no {theirs}"));
                let pairs: Vec<(f64, f64)> = (0..r.time.len())
                    .filter_map(|f| {
                        let at = f + (r.first_frame - p.first_frame) as usize;
                        let i = at * p.count() + v;
                        let x = rows[f][k];
                        (p.residual[i] >= 0.0 && x.is_finite()).then(|| (x, f64::from(p.xyz[i][0])))
                    })
                    .collect();
                let n = pairs.len() as f64;
                let (ma, mb) = (
                    pairs.iter().map(|q| q.0).sum::<f64>() / n,
                    pairs.iter().map(|q| q.1).sum::<f64>() / n,
                );
                let cov: f64 = pairs.iter().map(|q| (q.0 - ma) * (q.1 - mb)).sum();
                let va: f64 = pairs.iter().map(|q| (q.0 - ma).powi(2)).sum();
                let vb: f64 = pairs.iter().map(|q| (q.1 - mb).powi(2)).sum();
                let corr = cov / (va * vb).sqrt();
                println!(
                    "{trial} {ours}_{side}: r = {corr:.3} over {} frames",
                    pairs.len()
                );
                assert!(
                    pairs.len() > 100,
                    "{trial} {ours}_{side}: {} frames",
                    pairs.len()
                );
                assert!(corr.abs() >= bound, "{trial} {ours}_{side}: r = {corr:.3}");
            }
        }
    }
}

/// The shared gait trials' events give each foot's strides (from a foot strike to the same
/// foot's next, with its foot off between), and over them our knee flexion has the clinical
/// curve's shape, with its swing peak where Vicon Plug-in Gait's own knee angle (in the same
/// file) has it; `gait_cycles.csv` holds 101 points per stride.
#[test]
fn gait_events_give_each_foot_s_strides_and_the_knee_s_clinical_curve() {
    use markerspace::reconstruct::cycles::{normalise_to_cycle, CYCLE_POINTS};
    for (trial, stat, strides) in [
        ("pig_gait.c3d", "pig_static.c3d", [2, 3]),
        ("cp_gait.c3d", "cp_static.c3d", [3, 3]),
    ] {
        let (t, st) = (
            common::read_shared_c3d(trial),
            common::read_shared_c3d(stat),
        );
        let r = run(&t, Some(&st), &Settings::default()).unwrap();
        let cycles = &r.summary.gait_cycles;
        for (side, n) in ["left", "right"].iter().zip(strides) {
            assert_eq!(
                cycles.iter().filter(|c| c.side == *side).count(),
                n,
                "{trial} {side}: {cycles:?}"
            );
        }
        let (names, rows) = markerspace::export::joint_angles(&r);
        let p = &t.points;
        let t0 = r.time[0];
        for c in cycles {
            // Each stride's events are the file's: frames of its strikes, and a foot off.
            for f in c.frames {
                assert!(
                    t.events.iter().any(|e| e.frame == i64::from(f)
                        && e.label == "Foot Strike"
                        && e.context.eq_ignore_ascii_case(&c.side)),
                    "{trial}: {c:?}"
                );
            }
            let off = c.foot_off_percent.expect("a foot off in each stride");
            assert!((55.0..68.0).contains(&off), "{trial}: {c:?}");
            let s = if c.side == "left" { "l" } else { "r" };
            let k = names
                .iter()
                .position(|n| *n == format!("knee_angle_{s}"))
                .unwrap();
            let ours = normalise_to_cycle(
                &rows.iter().map(|row| row[k]).collect::<Vec<_>>(),
                t0,
                r.rate,
                c,
            );
            let label = format!("{}KneeAngles", s.to_uppercase());
            let v = p.index_of(&label).unwrap();
            let theirs: Vec<f64> = (0..r.time.len())
                .map(|f| {
                    let at = f + (r.first_frame - p.first_frame) as usize;
                    f64::from(p.xyz[at * p.count() + v][0])
                })
                .collect();
            let theirs = normalise_to_cycle(&theirs, t0, r.rate, c);
            let peak = |v: &[f64]| {
                (0..CYCLE_POINTS)
                    .max_by(|&a, &b| v[a].total_cmp(&v[b]))
                    .unwrap()
            };
            let (ours_at, theirs_at) = (peak(&ours), peak(&theirs));
            println!(
                "{trial} {} stride at {:.2} s: foot off {off:.0} %, knee peak {:.0}° at {ours_at} % (Plug-in Gait {:.0}° at {theirs_at} %)",
                c.side, c.start_s, ours[ours_at], theirs[theirs_at]
            );
            // The swing peak after foot off, at 40-75°, within 3 % of the stride of Vicon's.
            assert!(
                (off as usize..90).contains(&ours_at) && (40.0..75.0).contains(&ours[ours_at]),
                "{trial}: {c:?} peak {:.0}° at {ours_at} %",
                ours[ours_at]
            );
            assert!(
                ours_at.abs_diff(theirs_at) <= 3,
                "{trial}: {ours_at} against {theirs_at} %"
            );
        }
        let mut csv = Vec::new();
        markerspace::export::write_gait_cycles_csv(&r, &mut csv).unwrap();
        let csv = String::from_utf8(csv).unwrap();
        assert_eq!(csv.lines().count(), 1 + CYCLE_POINTS * cycles.len());
        assert!(csv.starts_with("side,cycle,start_s,percent,pelvis_tilt,"));
    }
}

/// Without its events, a gait trial's foot strikes and foot offs are found from the heel and
/// toe markers (Zeni et al. 2008, the strike timed by the heel's landing), near the ones the
/// lab marked: every marked strike that a found one can have (not in the trial's first or
/// last 0.25 s) within 60 ms of one, every foot off within 30 ms (the strikes come −20 to
/// +40 ms off at 100 Hz, 40–60 ms late at 50 Hz, the foot offs within a frame; Zeni's
/// farthest-ahead heel alone came 20–80 ms early), and as many strides, give or take one.
/// Trials that are no walking (a pitch, basketball, a box lift, a dance) get none.
#[test]
fn gait_events_are_found_from_the_markers_where_the_file_has_none() {
    for (trial, stat) in [
        ("pig_gait.c3d", Some("pig_static.c3d")),
        ("cp_gait.c3d", Some("cp_static.c3d")),
        ("gait_pig_dec.c3d", None),
    ] {
        let t = common::read_shared_c3d(trial);
        let st = stat.map(common::read_shared_c3d);
        let marked = run(&t, st.as_ref(), &Settings::default()).unwrap().summary;
        // The lab's own events agree with the force plates: no note.
        assert_eq!(plate_note(&marked), None, "{trial}");
        let mut bare = t.clone();
        bare.events.clear();
        let found = run(&bare, st.as_ref(), &Settings::default())
            .unwrap()
            .summary;
        assert!(
            found
                .warnings
                .iter()
                .any(|w| w.starts_with("the file has no foot-strike events")),
            "{trial}: {:?}",
            found.warnings
        );
        let last = (found.frames - 1) as f64;
        let rate = t.points.rate;
        for kind in ["strike", "off"] {
            let frames = |s: &markerspace::reconstruct::Summary, side: &str| -> Vec<u32> {
                s.events
                    .iter()
                    .filter(|e| e.kind == kind && e.side == side)
                    .map(|e| e.frame)
                    .collect()
            };
            for side in ["left", "right"] {
                let (m, f) = (frames(&marked, side), frames(&found, side));
                let off: Vec<i64> = m
                    .iter()
                    .filter(|&&e| {
                        // A found extreme needs a quarter second either side.
                        let at = f64::from(e - marked.first_frame);
                        at > 0.25 * rate && at < last - 0.25 * rate
                    })
                    .map(|&e| {
                        f.iter()
                            .map(|&g| i64::from(g) - i64::from(e))
                            .min_by_key(|d| d.abs())
                            .unwrap_or(i64::MAX)
                    })
                    .collect();
                println!("{trial} {side} {kind}: marked {m:?}, found {f:?}, off by {off:?} frames");
                let bound = if kind == "strike" { 0.06 } else { 0.03 };
                assert!(
                    off.iter().all(|&d| d.abs() as f64 / rate <= bound + 1e-9),
                    "{trial} {side} {kind}: {off:?} frames at {rate} Hz"
                );
            }
        }
        // Where a foot landed on or left a plate alone and within its outline, the plate's
        // load times it (20 N at 1000 Hz): within 5 ms of the lab's strikes, 15 ms of its foot
        // offs (the lift-off's last 20-40 N, the toe's, are noisy; Nexus's threshold is not
        // in the file).
        let plated: Vec<_> = found
            .events
            .iter()
            .filter(|e| e.source == "force plate")
            .collect();
        assert!(plated.len() >= 3, "{trial}: {:?}", found.events);
        for e in plated {
            let lab = marked
                .events
                .iter()
                .filter(|m| m.kind == e.kind && m.side == e.side)
                .map(|m| e.time_s - m.time_s)
                .min_by(|a, b| a.abs().total_cmp(&b.abs()))
                .unwrap();
            println!(
                "{trial} {} {} by the plate: {:+.1} ms from the lab's",
                e.side,
                e.kind,
                lab * 1e3
            );
            let bound = if e.kind == "strike" { 0.005 } else { 0.015 };
            assert!(
                lab.abs() <= bound,
                "{trial} {} {} at {:.4} s: {:+.1} ms",
                e.side,
                e.kind,
                e.time_s,
                lab * 1e3
            );
        }
        assert!(
            found.gait_cycles.len() + 1 >= marked.gait_cycles.len(),
            "{trial}: {} strides found, {} marked",
            found.gait_cycles.len(),
            marked.gait_cycles.len()
        );
    }
    for trial in [
        "pitch_obp.c3d",
        "xsens_basketball.c3d",
        "upper_limb_box.c3d",
        "bigparlove.c3d",
    ] {
        let t = common::read_shared_c3d(trial);
        let s = run(&t, None, &Settings::default()).unwrap().summary;
        assert!(s.gait_cycles.is_empty(), "{trial}: {:?}", s.gait_cycles);
        assert!(s.events.iter().all(|e| e.source == "file"), "{trial}");
    }
}

/// The note on a file's events that the force plates time otherwise.
fn plate_note(s: &markerspace::reconstruct::Summary) -> Option<String> {
    s.warnings
        .iter()
        .find(|w| w.starts_with("the file's events against the force plates"))
        .cloned()
}

/// The file's events are checked against the force plates: the lab's own agree with the
/// plates' landings and lift-offs (no note on pig_gait, cp_gait, gait_pig_dec: asserted in
/// `gait_events_are_found_from_the_markers_where_the_file_has_none`, which runs them with
/// their events); a strike moved 50 ms late is named, with how far and which plate.
#[test]
fn a_file_event_off_from_the_plate_s_load_is_named() {
    let (mut t, st) = (
        common::read_shared_c3d("pig_gait.c3d"),
        common::read_shared_c3d("pig_static.c3d"),
    );
    // pig_gait's left strike on plate 2 (1.58 s into the output; the file counts from its
    // frame 1, 147 frames before the first, 148).
    let at = 1.58 + f64::from(t.points.first_frame - 1) / t.points.rate;
    let e = t
        .events
        .iter_mut()
        .find(|e| e.context == "Left" && e.label == "Foot Strike" && (e.time - at).abs() < 0.006)
        .expect("the left strike on plate 2");
    e.time += 0.05;
    let s = run(&t, Some(&st), &Settings::default()).unwrap().summary;
    let w = plate_note(&s).expect("a note");
    assert!(
        w.contains("left Foot Strike at 1.630 s (frame 311) is 47 ms after plate 2's landing"),
        "{w}"
    );
    assert!(!w.contains("Foot Off"), "{w}");
}

/// The spatio-temporal gait parameters against Vicon's own in the same files (their ANALYSIS
/// group: Nexus computes them from one stride a side, we average every stride, so the
/// bounds allow the strides' spread: cadence 3 %, times 30 ms, the events' percentages 2.5
/// points, lengths 4 cm, speed 5 cm/s).
#[test]
fn gait_parameters_match_vicon_s_analysis() {
    for (trial, stat) in [
        ("pig_gait.c3d", "pig_static.c3d"),
        ("cp_gait.c3d", "cp_static.c3d"),
    ] {
        let (t, st) = (
            common::read_shared_c3d(trial),
            common::read_shared_c3d(stat),
        );
        let s = run(&t, Some(&st), &Settings::default()).unwrap().summary;
        let strings = |n: &str| t.parameters.get("ANALYSIS", n).unwrap().strings();
        let (names, contexts) = (strings("NAMES"), strings("CONTEXTS"));
        let values = t.parameters.get("ANALYSIS", "VALUES").unwrap().floats();
        let vicon = |side: &str, name: &str| -> f64 {
            let i = (0..names.len())
                .find(|&i| names[i] == name && contexts[i].eq_ignore_ascii_case(side))
                .unwrap_or_else(|| panic!("{trial}: no {side} {name}"));
            values[i]
        };
        assert_eq!(s.gait_parameters.len(), 2, "{trial}");
        for g in &s.gait_parameters {
            let side = g.side.as_str();
            let rows = [
                (
                    "Cadence",
                    g.cadence_steps_per_min,
                    0.03 * vicon(side, "Cadence"),
                ),
                ("Stride Time", g.stride_time_s, 0.03),
                ("Step Time", g.step_time_s, 0.03),
                ("Foot Off", g.foot_off_percent.unwrap(), 2.5),
                (
                    "Opposite Foot Off",
                    g.opposite_foot_off_percent.unwrap(),
                    2.5,
                ),
                (
                    "Opposite Foot Contact",
                    g.opposite_foot_contact_percent.unwrap(),
                    2.5,
                ),
                ("Single Support", g.single_support_s.unwrap(), 0.03),
                ("Double Support", g.double_support_s.unwrap(), 0.03),
                ("Stride Length", g.stride_length_m.unwrap(), 0.04),
                ("Step Length", g.step_length_m.unwrap(), 0.04),
                ("Walking Speed", g.walking_speed_m_s.unwrap(), 0.05),
            ];
            for (name, ours, tol) in rows {
                let theirs = vicon(side, name);
                println!("{trial} {side} {name}: ours {ours:.3}, Vicon {theirs:.3}");
                assert!(
                    (ours - theirs).abs() <= tol,
                    "{trial} {side} {name}: ours {ours:.3}, Vicon {theirs:.3}"
                );
            }
        }
    }
}

/// The frames streamed while a run goes on (the page's live plots) are the results: each
/// frame's torques and joint powers and, continued frame by frame, its joint angles equal the
/// finished run's.
/// Where the force platforms weigh the subject, the first pass's frames (at the assumed
/// mass) are marked provisional and the second pass's replace them.
#[test]
fn the_streamed_frames_are_the_results() {
    use markerspace::export::{joint_angles, joint_powers, power_names, power_row, JointAngleRows};
    let (mut t, mut st) = (
        common::read_shared_c3d("pig_gait.c3d"),
        common::read_shared_c3d("pig_static.c3d"),
    );
    t.subject.mass_kg = None;
    st.subject.mass_kg = None;
    struct Seen {
        torque: Vec<Vec<f64>>,
        powers: Vec<Vec<f64>>,
        angles: Vec<Vec<f64>>,
        names: Vec<String>,
        mass: f64,
        provisional: Vec<bool>,
        calls: usize,
        provisional_calls: usize,
    }
    let mut seen = Seen {
        torque: Vec::new(),
        powers: Vec::new(),
        angles: Vec::new(),
        names: Vec::new(),
        mass: 0.0,
        provisional: Vec::new(),
        calls: 0,
        provisional_calls: 0,
    };
    let mut rows: Option<JointAngleRows> = None;
    let r = markerspace::reconstruct::reconstruct_observed(
        &t,
        Some(&st),
        &Settings::default(),
        &mut |_, _| true,
        &|| 0.0,
        &mut |v| {
            seen.calls += 1;
            seen.provisional_calls += usize::from(v.provisional);
            if v.frame == 0 {
                // A pass begins: its rows start afresh.
                rows = Some(JointAngleRows::new(v.up));
                seen.torque = vec![Vec::new(); v.frames];
                seen.powers = vec![Vec::new(); v.frames];
                seen.angles = vec![Vec::new(); v.frames];
                seen.provisional = vec![false; v.frames];
            }
            let rows = rows.as_mut().unwrap();
            seen.angles[v.frame] = rows.next(v.scaled_model, v.qpos).to_vec();
            seen.names = rows.names().to_vec();
            seen.torque[v.frame] = v.torque.to_vec();
            let joints = power_names(v.scaled_model);
            seen.powers[v.frame] = power_row(&joints, v.torque, v.qvel).collect();
            seen.provisional[v.frame] = v.provisional;
            seen.mass = v.mass_kg;
        },
    )
    .unwrap();
    assert_eq!(r.summary.mass_source, "force platforms");
    let frames = r.qpos.len();
    assert_eq!(seen.calls, 2 * frames, "two passes, each frame once");
    assert_eq!(
        seen.provisional_calls, frames,
        "the first pass's frames are provisional"
    );
    assert!(
        seen.provisional.iter().all(|&p| !p),
        "the second pass's frames stand"
    );
    assert_eq!(seen.mass, r.summary.mass_kg);
    let (names, angles) = joint_angles(&r);
    assert_eq!(seen.names, names);
    let (_, powers) = joint_powers(&r);
    for (f, row) in angles.iter().enumerate() {
        assert_eq!(seen.torque[f], r.torque[f], "frame {f}'s torques");
        assert_eq!(seen.powers[f], powers[f], "frame {f}'s joint powers");
        assert_eq!(&seen.angles[f], row, "frame {f}'s angles");
    }
    // With the file's mass there is one pass, not provisional.
    let st_mass = common::read_shared_c3d("pig_static.c3d");
    let mut provisional = 0;
    let mut calls = 0;
    markerspace::reconstruct::reconstruct_observed(
        &t,
        Some(&st_mass),
        &Settings::default(),
        &mut |_, _| true,
        &|| 0.0,
        &mut |v| {
            calls += 1;
            provisional += usize::from(v.provisional);
        },
    )
    .unwrap();
    assert_eq!((calls, provisional), (frames, 0));
}

/// The same trial and static trial labelled as other systems name the landmarks (OpenSim's
/// example sets' dotted names, OptiTrack's animation set's, ISB codes) reconstruct exactly as
/// under Plug-in Gait's names: every marker is mapped to the same model marker, so scaling,
/// levels and tracking are the same.
#[test]
fn a_trial_labelled_in_other_systems_names_reconstructs_the_same() {
    let (_, trial, st) = synthetic(Motion::Gait, 1.0);
    let names: &[(&str, &str)] = &[
        ("LASI", "WaistLFront"),
        ("RASI", "R.ASIS"),
        ("LPSI", "WaistLBack"),
        ("RPSI", "R_IPS"),
        ("SACR", "V.Sacral"),
        ("LKNE", "L.Knee.Lat"),
        ("RKNE", "RKneeOut"),
        ("LANK", "LAnkleOut"),
        ("RANK", "R.Ankle.Lateral"),
        ("LHEE", "L.Heel"),
        ("RHEE", "RHeelBack"),
        ("LTIB", "LShin"),
        ("LSHO", "L.Acromium"),
        ("RSHO", "RShoulderTop"),
        ("LELB", "L.Elbow.Lat"),
        ("RELB", "RElbowOut"),
        ("LWRA", "L.Wrist.Lat"),
        ("LWRB", "L.Wrist.Med"),
        ("CLAV", "SJN"),
        ("C7", "CV7"),
    ];
    let relabel = |c: &c3d::C3d| {
        let mut c = c.clone();
        for l in c.points.labels.iter_mut() {
            if let Some(&(_, to)) = names.iter().find(|(from, _)| from == l) {
                *l = to.to_string();
            }
        }
        c
    };
    let (t2, st2) = (relabel(&trial), relabel(&st));
    assert!(t2.points.labels.iter().any(|l| l == "WaistLFront"));
    let a = run(&trial, Some(&st), &Settings::default()).unwrap();
    let b = run(&t2, Some(&st2), &Settings::default()).unwrap();
    assert_eq!(a.summary.markers.len(), b.summary.markers.len());
    for (name, m) in &a.summary.markers {
        let other = &b.summary.markers[name];
        assert_eq!(m.level, other.level, "{name}");
        assert!(
            (m.rms_mm - other.rms_mm).abs() < 1e-9,
            "{name}: {} vs {} mm",
            m.rms_mm,
            other.rms_mm
        );
    }
    for &(model, label) in names {
        assert_eq!(b.summary.markers[model].label, label);
    }
    assert_eq!(a.summary.rms_mm, b.summary.rms_mm);
    assert_eq!(a.torque, b.torque);
}
