//! How far the simulation's coordinates are from the synthetic truth, next to a per-frame
//! least-squares pose of the same filtered markers (every tracked marker, weight 1, started
//! from the truth): the mean and RMS error (°) of each coordinate named, and the filtered
//! markers' RMS distance from the truth's model markers. Where the two agree the simulation
//! is as good as the markers allow; where it is worse, the controller adds the error.
//! Numbers for docs/decisions.md ("Session 17: the pelvis first, then every marker").
//!
//! `cargo run --release --example synthetic_pose_floor -- gait|throw NOISE_MM [levels=paper]
//! COORD…`, e.g. `… gait 1 pro_sup_r pro_sup_l arm_rot_l arm_rot_r` (a hinge's joint name,
//! or a ball joint's coordinate name). `levels=paper`: the paper's rule instead of the
//! default levels. Seed 4, 3 gaps, residual analysis at most 15 Hz (as `cutoff_sweep`).

use markerspace::c3d;
use markerspace::control::hierarchy::LevelRule;
use markerspace::dynamics::ik::solve_pose;
use markerspace::dynamics::{self, Data};
use markerspace::model::JointKind;
use markerspace::reconstruct::{frame_targets, reconstruct, Settings};
use markerspace::signal::FilterSpec;
use markerspace::synth::{synthesize, Motion, SynthSpec};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let usage = "usage: synthetic_pose_floor gait|throw NOISE_MM [levels=paper] COORD…";
    let motion = match args.first().map(String::as_str) {
        Some("gait") => Motion::Gait,
        Some("throw") => Motion::Throw,
        _ => return Err(usage.into()),
    };
    let noise_mm: f64 = args.get(1).ok_or(usage)?.parse()?;
    let names: Vec<&str> = args[2..]
        .iter()
        .filter(|a| !a.contains('='))
        .map(String::as_str)
        .collect();
    let s = synthesize(&SynthSpec {
        motion,
        noise_mm,
        gaps: 3,
        seed: 4,
        ..SynthSpec::default()
    })?;
    let trial = c3d::read(&c3d::write(&s.trial)?)?;
    let st = c3d::read(&c3d::write(&s.static_trial)?)?;
    let mut settings = Settings::default();
    settings.condition.filter = Some(FilterSpec {
        cutoff_hz: 15.0,
        residual_analysis: true,
        ..FilterSpec::default()
    });
    if args.iter().any(|a| a == "levels=paper") {
        settings.level_rule = Some(LevelRule::Paper);
    }
    let r = reconstruct(&trial, Some(&st), &settings, &mut |_, _| true, &|| 0.0)?;
    let (m, t) = (&r.model, &r.trajectories);
    // The error (°) of a coordinate of q against the truth's: a hinge's difference, or the
    // relative rotation's component along a ball joint's axis.
    let error = |q: &[f64], truth: &[f64], name: &str| -> Option<f64> {
        (0..m.nbody).find_map(|b| {
            let a = m.qpos_adr[b];
            match m.joint_kind[b] {
                JointKind::Hinge if m.joint_name[b] == name => Some((q[a] - truth[a]).to_degrees()),
                JointKind::Ball => m.ball_coordinates[b]
                    .iter()
                    .find(|c| c.name == name)
                    .map(|c| {
                        let quat = |q: &[f64]| {
                            UnitQuaternion::from_quaternion(Quaternion::new(
                                q[a],
                                q[a + 1],
                                q[a + 2],
                                q[a + 3],
                            ))
                        };
                        (quat(truth).inverse() * quat(q))
                            .scaled_axis()
                            .dot(&Vector3::from(c.axis))
                            .to_degrees()
                    }),
                _ => None,
            }
        })
    };
    for name in &names {
        if error(&s.truth.qpos[0], &s.truth.qpos[0], name).is_none() {
            return Err(format!("{name} is not a coordinate of the model").into());
        }
    }
    let mut data = Data::new(m);
    let mut simulated: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
    let mut posed: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
    let mut marker_sq = (0.0, 0usize);
    let np = t.labels.len();
    for f in 0..r.qpos.len() {
        let targets = frame_targets(&r.tracked, t, f);
        data.qpos.copy_from_slice(&s.truth.qpos[f]);
        dynamics::kinematics(m, &mut data);
        for &(mk, p, _) in &r.tracked {
            if t.is_valid(f, p) {
                let e = data.marker_pos[mk] - Vector3::from(t.pos[f * np + p]);
                marker_sq.0 += e.norm_squared();
                marker_sq.1 += 1;
            }
        }
        solve_pose(m, &mut data, &targets, 300, 1e-6);
        for (k, name) in names.iter().enumerate() {
            simulated[k].extend(error(&r.qpos[f], &s.truth.qpos[f], name));
            posed[k].extend(error(&data.qpos, &s.truth.qpos[f], name));
        }
    }
    let stats = |v: &[f64]| {
        let n = v.len().max(1) as f64;
        let mean = v.iter().sum::<f64>() / n;
        let rms = (v.iter().map(|x| x * x).sum::<f64>() / n).sqrt();
        (mean, rms)
    };
    println!(
        "{motion:?}, {noise_mm} mm noise: filtered markers {:.2} mm RMS from the truth's",
        1000.0 * (marker_sq.0 / marker_sq.1.max(1) as f64).sqrt()
    );
    for (k, name) in names.iter().enumerate() {
        let ((sm, sr), (pm, pr)) = (stats(&simulated[k]), stats(&posed[k]));
        println!(
            "  {name}: simulated mean {sm:+.2}° RMS {sr:.2}° | per-frame pose mean {pm:+.2}° RMS {pr:.2}°"
        );
    }
    Ok(())
}
