//! Reconstruction end to end: synthetic captures against their truth, the shared gait trials
//! without divergence, divergence and cancellation reported as errors.

mod common;

use markerspace::c3d;
use markerspace::reconstruct::{reconstruct, ReconstructError, Settings};
use markerspace::synth::{synthesize, Motion, SynthSpec};

fn run(
    trial: &c3d::C3d,
    st: Option<&c3d::C3d>,
    settings: &Settings,
) -> Result<markerspace::reconstruct::Reconstruction, ReconstructError> {
    reconstruct(trial, st, settings, &mut |_, _| true, &|| 0.0)
}

/// RMS difference (deg) of each hinge angle against the truth, over all frames.
fn hinge_rmse(
    r: &markerspace::reconstruct::Reconstruction,
    truth: &markerspace::synth::Truth,
) -> Vec<(String, f64)> {
    let m = &r.model;
    (0..m.nbody)
        .filter(|&b| m.joint_kind[b] == markerspace::model::JointKind::Hinge)
        .map(|b| {
            let a = m.qpos_adr[b];
            let n = r.qpos.len();
            let s: f64 = (0..n)
                .map(|f| (r.qpos[f][a] - truth.qpos[f][a]).powi(2))
                .sum();
            (m.joint_name[b].clone(), (s / n as f64).sqrt().to_degrees())
        })
        .collect()
}

#[test]
fn the_synthetic_throw_is_tracked_to_millimetres() {
    let s = synthesize(&SynthSpec {
        motion: Motion::Throw,
        noise_mm: 1.0,
        gaps: 3,
        seed: 4,
        ..SynthSpec::default()
    })
    .unwrap();
    let trial = c3d::read(&c3d::write(&s.trial).unwrap()).unwrap();
    let st = c3d::read(&c3d::write(&s.static_trial).unwrap()).unwrap();
    let r = run(&trial, Some(&st), &Settings::default()).unwrap();
    let sm = &r.summary;
    println!(
        "throw: RMS {:.2} mm, max {:.2} mm, {} substeps",
        sm.rms_mm, sm.max_mm, sm.substeps
    );
    assert!(sm.rms_mm < 3.0, "marker RMS {:.2} mm", sm.rms_mm);
    // The target is 10 mm; the remaining gap is in the level-3 markers (docs/decisions.md).
    assert!(sm.max_mm < 15.0, "marker max {:.2} mm", sm.max_mm);
    assert_eq!(sm.markers.len(), 40);
    assert_eq!(sm.scaled_from, "static");
    // The throwing elbow and the stride knee follow the truth within a few degrees.
    let rmse = hinge_rmse(&r, &s.truth);
    for (name, e) in &rmse {
        println!("  {name}: {e:.2}°");
    }
    // Joint torques against the truth's inverse dynamics, relative to each DOF's peak.
    let m = &r.model;
    for joint in [
        "elbow_flex_l",
        "knee_angle_r",
        "knee_angle_l",
        "ankle_angle_r",
    ] {
        let b = (0..m.nbody).find(|&b| m.joint_name[b] == joint).unwrap();
        let d = m.dof_adr[b];
        let n = r.torque.len();
        let peak = s.truth.tau.iter().map(|t| t[d].abs()).fold(0.0, f64::max);
        let rmse = ((0..n)
            .map(|f| (r.torque[f][d] - s.truth.tau[f][d]).powi(2))
            .sum::<f64>()
            / n as f64)
            .sqrt();
        println!(
            "  {joint} torque: RMSE {rmse:.2} N·m = {:.1} % of the peak {peak:.1} N·m",
            100.0 * rmse / peak
        );
    }
    for joint in [
        "elbow_flex_l",
        "knee_angle_r",
        "knee_angle_l",
        "elbow_flex_r",
    ] {
        let e = rmse.iter().find(|(n, _)| n == joint).unwrap().1;
        assert!(e < 5.0, "{joint}: {e:.2}° RMS from the truth");
    }
}

#[test]
fn the_shared_gait_trials_reconstruct_without_divergence() {
    for (trial, stat) in [
        ("pig_gait.c3d", "pig_static.c3d"),
        ("cp_gait.c3d", "cp_static.c3d"),
    ] {
        let read = |n: &str| {
            c3d::read(&std::fs::read(common::shared_dir().join("c3d").join(n)).unwrap()).unwrap()
        };
        let r = run(&read(trial), Some(&read(stat)), &Settings::default())
            .unwrap_or_else(|e| panic!("{trial}: {e}"));
        let sm = &r.summary;
        println!(
            "{trial}: RMS {:.2} mm, max {:.2} mm, {} frames over 20 mm",
            sm.rms_mm, sm.max_mm, sm.frames_over_20mm
        );
        assert!(sm.rms_mm < 10.0, "{trial}: marker RMS {:.2} mm", sm.rms_mm);
        assert!(sm.max_mm < 40.0, "{trial}: marker max {:.2} mm", sm.max_mm);
        assert!(r.qpos.iter().flatten().all(|v| v.is_finite()));
        assert!(r.torque.iter().flatten().all(|v| v.is_finite()));
    }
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
