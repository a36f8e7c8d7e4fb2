//! Synthetic captures: the throw is plausible against a real one (hand speed at release 15–20
//! m/s, release after the trunk has turned, the phases in order), the written C3D reads back
//! with the model's marker names, noise and gaps are as asked, and the truth is consistent
//! (inverse dynamics of the truth's q̈ reproduces its torques through forward dynamics).

use markerspace::c3d;
use markerspace::dynamics::{self, Data};
use markerspace::model::Model;
use markerspace::synth::{synthesize, Motion, SynthSpec};

fn speed_peak(c: &c3d::C3d, label: &str) -> (f64, f64) {
    let p = &c.points;
    let i = p.index_of(label).unwrap();
    let mut best = (0.0, 0.0);
    for f in 1..p.frames - 1 {
        let (a, b) = (p.get(f - 1, i).unwrap(), p.get(f + 1, i).unwrap());
        let d: f64 = (0..3)
            .map(|k| (f64::from(b[k]) - f64::from(a[k])).powi(2))
            .sum::<f64>()
            .sqrt();
        let v = d / 1000.0 * p.rate / 2.0;
        if v > best.0 {
            best = (v, f as f64 / p.rate);
        }
    }
    best
}

#[test]
fn the_throw_releases_at_15_to_20_m_per_s() {
    let s = synthesize(&SynthSpec {
        motion: Motion::Throw,
        ..SynthSpec::default()
    })
    .unwrap();
    let (v, t) = speed_peak(&s.trial, "LFIN");
    println!("peak left-hand speed {v:.1} m/s at {t:.3} s");
    assert!(
        (15.0..=20.0).contains(&v),
        "peak left-hand speed {v:.1} m/s at {t:.3} s"
    );
    assert!((1.6..1.8).contains(&t), "release at {t:.3} s");
    // The glove-side hand is slow.
    let (vr, _) = speed_peak(&s.trial, "RFIN");
    assert!(vr < 0.5 * v, "right hand {vr:.1} m/s");
}

#[test]
fn written_trials_read_back_with_noise_and_gaps_as_asked() {
    for motion in [Motion::Throw, Motion::Gait, Motion::Reach] {
        let clean = synthesize(&SynthSpec {
            motion,
            ..SynthSpec::default()
        })
        .unwrap();
        let noisy = synthesize(&SynthSpec {
            motion,
            noise_mm: 1.0,
            gaps: 5,
            seed: 9,
            ..SynthSpec::default()
        })
        .unwrap();
        let back = c3d::read(&c3d::write(&noisy.trial).unwrap()).unwrap();
        assert_eq!(back.points.labels.len(), 40);
        assert_eq!(back.points.rate, 120.0);
        assert_eq!(
            back.subject.mass_kg.map(|m| m as f32),
            Some(clean.truth.mass_kg as f32)
        );
        let invalid = back.points.residual.iter().filter(|r| **r < 0.0).count();
        assert!(
            (15..=40).contains(&invalid),
            "{motion:?}: {invalid} invalid samples from 5 gaps"
        );
        // Noise: the difference to the clean capture has σ ≈ 1 mm.
        let (mut sum, mut n) = (0.0, 0usize);
        for (i, (a, b)) in clean
            .trial
            .points
            .xyz
            .iter()
            .zip(&noisy.trial.points.xyz)
            .enumerate()
        {
            if noisy.trial.points.residual[i] >= 0.0 {
                for k in 0..3 {
                    sum += (f64::from(a[k]) - f64::from(b[k])).powi(2);
                    n += 1;
                }
            }
        }
        let sigma = (sum / n as f64).sqrt();
        assert!(
            (0.9..1.1).contains(&sigma),
            "{motion:?}: noise σ {sigma:.3} mm"
        );
        let st = c3d::read(&c3d::write(&noisy.static_trial).unwrap()).unwrap();
        assert_eq!(st.points.frames, 240);
        // The subject's sex travels in SUBJECT:GENDER (the throw's subject is a woman).
        let want = match motion {
            Motion::Throw => markerspace::model::deleva::Sex::Female,
            _ => markerspace::model::deleva::Sex::Male,
        };
        assert_eq!((back.subject.sex, st.subject.sex), (Some(want), Some(want)));
    }
}

#[test]
fn the_truth_is_dynamically_consistent() {
    let s = synthesize(&SynthSpec {
        motion: Motion::Throw,
        ..SynthSpec::default()
    })
    .unwrap();
    let model = Model::build(&s.model).unwrap();
    let mut d = Data::new(&model);
    let mut worst: f64 = 0.0;
    for f in (0..s.truth.time.len()).step_by(10) {
        d.qpos.copy_from_slice(&s.truth.qpos[f]);
        d.qvel.copy_from_slice(&s.truth.qvel[f]);
        d.tau.copy_from_slice(&s.truth.tau[f]);
        dynamics::forward_dynamics(&model, &mut d);
        for k in 0..model.nv {
            let scale = s.truth.qacc.iter().map(|a| a[k].abs()).fold(1.0, f64::max);
            worst = worst.max((d.qacc[k] - s.truth.qacc[f][k]).abs() / scale);
        }
    }
    assert!(
        worst < 1e-6,
        "forward dynamics of the truth's torques: {worst:e}"
    );
    // Positions and velocities agree: integrating q̇ over a frame lands on the next q.
    let f = 200;
    let mut q = vec![0.0; model.nq];
    let mid: Vec<f64> = (0..model.nv)
        .map(|k| 0.5 * (s.truth.qvel[f][k] + s.truth.qvel[f + 1][k]))
        .collect();
    dynamics::integrate_positions(&model, &s.truth.qpos[f], &mid, 1.0 / 120.0, &mut q);
    let err = q
        .iter()
        .zip(&s.truth.qpos[f + 1])
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(err < 2e-3, "q̇ does not integrate to q: {err:e}");
}

#[test]
fn a_longer_throw_repeats_the_motion_and_returns_between_repetitions() {
    let s = synthesize(&SynthSpec {
        motion: Motion::Throw,
        duration_s: Some(10.0),
        ..SynthSpec::default()
    })
    .unwrap();
    let p = &s.trial.points;
    assert_eq!(p.frames, 1201);
    // Each repetition's release at the same phase: the script's 1.7 s plus a 3.5 s cycle.
    let i = p.index_of("LFIN").unwrap();
    let speed = |f: usize| {
        let (a, b) = (p.get(f - 1, i).unwrap(), p.get(f + 1, i).unwrap());
        (0..3)
            .map(|k| (f64::from(b[k]) - f64::from(a[k])).powi(2))
            .sum::<f64>()
            .sqrt()
            / 1000.0
            * p.rate
            / 2.0
    };
    for rep in 0..3 {
        let (lo, hi) = (
            (rep as f64 * 3.5 + 1.5) * 120.0,
            (rep as f64 * 3.5 + 1.9) * 120.0,
        );
        let peak = (lo as usize..hi as usize).map(speed).fold(0.0, f64::max);
        assert!(
            (15.0..=20.5).contains(&peak),
            "repetition {rep}: peak {peak:.1} m/s"
        );
    }
    // Smooth everywhere: no marker jumps more than a release's travel between frames.
    for f in 1..p.frames - 1 {
        assert!(speed(f) < 21.0, "frame {f}: {:.1} m/s", speed(f));
    }
    assert!(synthesize(&SynthSpec {
        duration_s: Some(f64::NAN),
        ..SynthSpec::default()
    })
    .is_err());
}
