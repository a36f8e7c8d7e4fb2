//! Conditioning end to end: every shared file, the up axis, gaps, derivatives of a known
//! trajectory, C² interpolation, and bad input named in warnings or errors.

mod common;

use markerspace::c3d::{self, Analog, C3d, Points};
use markerspace::signal::{condition, ConditionSpec, SampleState};

#[test]
fn every_shared_file_conditions_with_plus_z_up() {
    // All 25 labs record with Z up: POINT:Y_SCREEN is +Z in 24 files and pitch_obp (no screen
    // axes) has its head and pelvis markers above its feet along +Z.
    let mut confirmed_by_data = 0;
    for (stem, bytes) in common::shared_c3d_files() {
        let c = c3d::read(&bytes).unwrap();
        let (t, r) =
            condition(&c, &ConditionSpec::default()).unwrap_or_else(|e| panic!("{stem}: {e}"));
        assert_eq!(r.up_axis.axis, "+Z", "{stem}: {:?}", r.up_axis);
        assert_eq!(t.gravity, [0.0, 0.0, -9.80665], "{stem}");
        if let Some(d) = &r.up_axis.data {
            assert_eq!(d, "+Z", "{stem}: the data points to {d}");
            confirmed_by_data += 1;
        }
        if stem == "pitch_obp" {
            assert_eq!(r.up_axis.source, "data");
        }
        assert_eq!(r.markers.len(), c.points.count());
        for m in &r.markers {
            assert!(m.valid_frames <= c.points.frames);
        }
    }
    assert!(
        confirmed_by_data >= 15,
        "the data confirmed the up axis in only {confirmed_by_data} files"
    );
}

#[test]
fn long_gaps_stay_gaps_and_are_reported() {
    let bytes = std::fs::read(common::shared_dir().join("c3d/pig_gait.c3d")).unwrap();
    let c = c3d::read(&bytes).unwrap();
    let (t, r) = condition(&c, &ConditionSpec::default()).unwrap();
    assert_eq!(
        r.max_gap_frames, 8,
        "10 frames at 120 Hz scale to 8 at 100 Hz"
    );
    let lfhd = r.markers.iter().find(|m| m.label == "LFHD").unwrap();
    assert_eq!(
        lfhd.gaps.iter().map(|g| g.len).sum::<usize>(),
        30,
        "{lfhd:?}"
    );
    assert!(lfhd.filled.is_empty());
    let i = c.points.index_of("LFHD").unwrap();
    let missing = (0..t.frames).filter(|&f| !t.is_valid(f, i)).count();
    assert_eq!(missing, 30);
}

fn capture(
    rate: f64,
    frames: usize,
    f: impl Fn(usize, f64) -> Option<[f32; 3]>,
    labels: &[&str],
) -> C3d {
    let n = labels.len();
    let mut xyz = Vec::new();
    let mut residual = Vec::new();
    for k in 0..frames {
        for p in 0..n {
            match f(p, k as f64 / rate) {
                Some(x) => {
                    xyz.push(x);
                    residual.push(0.5);
                }
                None => {
                    xyz.push([0.0; 3]);
                    residual.push(-1.0);
                }
            }
        }
    }
    let labels = labels.iter().map(|s| s.to_string()).collect();
    let mut points = Points::from_samples(labels, "mm", rate, frames, xyz, residual);
    points.y_screen = Some("+Z".into());
    C3d::new(points, Analog::none(rate))
}

#[test]
fn velocity_and_acceleration_of_a_2_hz_sine_at_120_hz() {
    let w = 2.0 * std::f64::consts::PI * 2.0;
    let amp = 100.0; // mm
    let c = capture(
        120.0,
        600,
        |_, t| Some([(amp * (w * t).sin()) as f32, 0.0, 1000.0]),
        &["M"],
    );
    let (t, _) = condition(&c, &ConditionSpec::default()).unwrap();
    let (mut ev, mut ea) = (0.0f64, 0.0f64);
    for f in 60..540 {
        let s = f as f64 / 120.0;
        ev = ev.max((t.vel[f][0] - amp / 1000.0 * w * (w * s).cos()).abs());
        ea = ea.max((t.acc[f][0] + amp / 1000.0 * w * w * (w * s).sin()).abs());
    }
    let (v_amp, a_amp) = (amp / 1000.0 * w, amp / 1000.0 * w * w);
    // What is left is the filter's own attenuation at 2 Hz (0.03 %) and f32 storage.
    assert!(
        ev / v_amp < 5e-4,
        "velocity error {:.3} %",
        100.0 * ev / v_amp
    );
    assert!(
        ea / a_amp < 5e-4,
        "acceleration error {:.3} %",
        100.0 * ea / a_amp
    );
}

/// The run's ends: continued by their curvature before the filter (the default), the
/// acceleration of a 2 Hz sine stays within 3 % of its amplitude up to the first and last
/// frames; with `odd_padding` (SciPy's samples, exactly) it is pulled toward zero there.
#[test]
fn the_ends_of_a_run_keep_their_acceleration() {
    use markerspace::signal::butterworth::Butterworth;
    let w = 2.0 * std::f64::consts::PI * 2.0;
    let amp = 100.0; // mm
    let x = |t: f64| amp * (w * t + 0.9).sin();
    let c = capture(120.0, 240, |_, t| Some([x(t) as f32, 0.0, 1000.0]), &["M"]);
    let a_amp = amp / 1000.0 * w * w;
    let worst_end_acc = |spec: &ConditionSpec| {
        let (t, _) = condition(&c, spec).unwrap();
        (2..30)
            .chain(210..238)
            .map(|f| {
                let s = f as f64 / 120.0;
                (t.acc[f][0] + amp / 1000.0 * w * w * (w * s + 0.9).sin()).abs() / a_amp
            })
            .fold(0.0, f64::max)
    };
    let continued = worst_end_acc(&ConditionSpec::default());
    let mut odd = ConditionSpec::default();
    odd.filter.as_mut().unwrap().odd_padding = true;
    let scipy = worst_end_acc(&odd);
    println!(
        "ends' acceleration error: continued {:.2} %, odd padding {:.2} %",
        100.0 * continued,
        100.0 * scipy
    );
    assert!(continued < 0.03, "continued: {:.2} %", 100.0 * continued);
    assert!(
        scipy > 3.0 * continued,
        "odd padding: {:.2} %",
        100.0 * scipy
    );
    // With odd padding the positions are SciPy's filtfilt of the samples (in metres).
    let (t, _) = condition(&c, &odd).unwrap();
    let samples: Vec<f64> = (0..240)
        .map(|f| f64::from(x(f as f64 / 120.0) as f32) / 1000.0)
        .collect();
    let want = Butterworth::low_pass(2, 15.0, 120.0)
        .unwrap()
        .filtfilt(&samples)
        .unwrap();
    for (f, w) in want.iter().enumerate() {
        assert!((t.pos[f][0] - w).abs() < 1e-12, "frame {f}");
    }
}

#[test]
fn interpolation_between_frames_is_c2_continuous() {
    let bytes = std::fs::read(common::shared_dir().join("c3d/pig_gait.c3d")).unwrap();
    let c = c3d::read(&bytes).unwrap();
    let (t, _) = condition(&c, &ConditionSpec::default()).unwrap();
    let p = c.points.index_of("LASI").unwrap();
    let eps = 1e-7;
    for f in 50..60 {
        let tk = f as f64 / t.rate;
        let a = t.sample(p, tk - eps).unwrap();
        let b = t.sample(p, tk + eps).unwrap();
        let at = t.sample(p, tk).unwrap();
        let i = f * t.count() + p;
        for k in 0..3 {
            assert!(
                (a[2][k] - b[2][k]).abs() < 1e-3,
                "acceleration jumps at frame {f}"
            );
            assert!((at[0][k] - t.pos[i][k]).abs() < 1e-12);
            assert!((at[2][k] - t.acc[i][k]).abs() < 1e-6);
        }
        // Mid-interval the interpolated velocity is consistent with the positions around it.
        let m = t.sample(p, tk + 0.5 / t.rate).unwrap();
        let j = (f + 1) * t.count() + p;
        let secant = (t.pos[j][0] - t.pos[i][0]) * t.rate;
        assert!(
            (m[1][0] - secant).abs() < 0.02,
            "frame {f}: {} vs {secant}",
            m[1][0]
        );
    }
    assert!(t.sample(p, -0.1).is_none());
    assert!(t.sample(p, 1e6).is_none());
}

#[test]
fn markers_without_data_short_runs_and_zero_rates_are_named() {
    let c = capture(
        120.0,
        240,
        |p, t| match p {
            0 => Some([1.0, 2.0, 900.0 + (t as f32)]),
            1 => None,
            _ => ((t * 120.0).round() as usize % 100 < 5).then_some([5.0, 5.0, 5.0]),
        },
        &["GOOD", "EMPTY", "FLICKER"],
    );
    let (t, r) = condition(&c, &ConditionSpec::default()).unwrap();
    assert_eq!(r.no_data, vec!["EMPTY"]);
    assert!(
        r.warnings
            .iter()
            .any(|w| w.contains("marker EMPTY has no valid frame")),
        "{:?}",
        r.warnings
    );
    assert!(
        r.warnings
            .iter()
            .any(|w| w.contains("shorter than 10 frames")
                && w.contains("marker FLICKER (3 from frame 1)")),
        "{:?}",
        r.warnings
    );
    let flicker = &r.markers[2];
    assert_eq!(flicker.dropped.len(), 3);
    assert!((0..t.frames).all(|f| t.state[f * 3 + 2] == SampleState::Missing));
    assert!((0..t.frames).all(|f| t.state[f * 3] == SampleState::Measured));
    // All zeros are invalid: "FLICKER"'s samples are not, an all-zero sample is.
    let zero = capture(120.0, 50, |_, _| Some([0.0, 0.0, 0.0]), &["Z"]);
    let (_, r) = condition(&zero, &ConditionSpec::default()).unwrap();
    assert_eq!(r.no_data, vec!["Z"]);

    let mut bad = capture(120.0, 50, |_, _| Some([1.0, 1.0, 1.0]), &["A"]);
    bad.points.rate = 0.0;
    let e = condition(&bad, &ConditionSpec::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("POINT:RATE is 0 Hz"), "{e}");
}

#[test]
fn short_gaps_are_filled_and_flagged() {
    let c = capture(
        120.0,
        200,
        |_, t| {
            let f = (t * 120.0).round() as usize;
            (!(100..106).contains(&f)).then(|| [(200.0 * t.sin()) as f32, 0.0, 1000.0])
        },
        &["M"],
    );
    let (t, r) = condition(&c, &ConditionSpec::default()).unwrap();
    assert_eq!(r.markers[0].filled.len(), 1);
    assert_eq!(r.markers[0].filled[0].len, 6);
    assert_eq!(r.markers[0].filled[0].frame, 101);
    assert!((100..106).all(|f| t.state[f] == SampleState::Filled));
    for f in 100..106 {
        let truth = 0.2 * (f as f64 / 120.0).sin();
        assert!((t.pos[f][0] - truth).abs() < 1e-4, "frame {f}");
    }
}

/// The time-varying low-pass (`FilterSpec::time_varying`, the default with residual
/// analysis) on the noisy synthetic throw: the throwing (left) hand's markers are raised
/// through the release, well above their own cut-offs; nothing is raised with it off; and
/// every marker the rule left alone has the steady filter's samples exactly.
#[test]
fn the_throws_release_is_smoothed_less_than_its_quiet_phases() {
    use markerspace::synth::{synthesize, Motion, SynthSpec};
    let s = synthesize(&SynthSpec {
        motion: Motion::Throw,
        noise_mm: 1.0,
        seed: 3,
        ..SynthSpec::default()
    })
    .unwrap();
    let trial = c3d::read(&c3d::write(&s.trial).unwrap()).unwrap();
    let on = ConditionSpec::default();
    assert!(on.filter.unwrap().time_varying && on.filter.unwrap().residual_analysis);
    let mut off = on.clone();
    off.filter.as_mut().unwrap().time_varying = false;
    let (t_on, r_on) = condition(&trial, &on).unwrap();
    let (t_off, r_off) = condition(&trial, &off).unwrap();
    assert!(r_off.markers.iter().all(|m| m.raised.is_none()));
    for (a, b) in r_on.markers.iter().zip(&r_off.markers) {
        // The rule changes the samples, never the cut-off residual analysis chose.
        assert_eq!(a.cutoff_hz, b.cutoff_hz, "{}", a.label);
    }
    // The pelvis, whose residual-analysis cut-offs are 4.2–4.4 Hz for the slow walk-up, gets
    // 5.9–8.9 Hz through its fast turn; the throwing hand, at the 15 Hz ceiling, 20 Hz; and
    // the raise is local: under a third of the trial for every marker.
    let raise = |label: &str| {
        let m = r_on.markers.iter().find(|m| m.label == label).unwrap();
        let r = m.raised.unwrap_or_else(|| panic!("{label} not raised"));
        println!(
            "{label}: {:.1} Hz, raised to {:.1} Hz over {} frames",
            m.cutoff_hz.unwrap(),
            r.max_cutoff_hz,
            r.frames
        );
        r.max_cutoff_hz / m.cutoff_hz.unwrap()
    };
    for label in ["LASI", "RASI", "LPSI", "RPSI", "SACR"] {
        assert!(raise(label) > 1.3, "{label}");
    }
    for label in ["LWRA", "LWRB", "LFIN"] {
        assert!(raise(label) > 1.1, "{label}");
    }
    for m in &r_on.markers {
        if let Some(r) = m.raised {
            assert!(r.frames < trial.points.frames / 3, "{}: {r:?}", m.label);
        }
    }
    let n = t_on.labels.len();
    for (p, m) in r_on.markers.iter().enumerate() {
        if m.raised.is_none() {
            for f in 0..t_on.frames {
                assert_eq!(t_on.pos[f * n + p], t_off.pos[f * n + p], "{}", m.label);
            }
        }
    }
}

/// A gap at the throw's release in a trunk marker (C7, 8 frames about its fastest frame) of
/// the exact synthetic throw: filled from three rigid neighbours (the trunk's other markers,
/// or the acromion's, which the synthetic motion keeps on the thorax), its conditioned samples there are within 1 mm of the complete trial's. With the
/// trunk's other markers gone over the same frames, the spline fills them all, and is
/// several times further off. (A limb segment of Plug-in Gait has three markers or fewer,
/// and its markers lie near a line: a gap there is left to the spline.)
#[test]
fn a_gap_at_the_release_is_filled_from_the_markers_rigid_neighbours() {
    use markerspace::synth::{synthesize, Motion, SynthSpec};
    let s = synthesize(&SynthSpec {
        motion: Motion::Throw,
        noise_mm: 0.0,
        gaps: 0,
        ..SynthSpec::default()
    })
    .unwrap();
    let full = c3d::read(&c3d::write(&s.trial).unwrap()).unwrap();
    let p = &full.points;
    let n = p.labels.len();
    let index = |l: &str| p.labels.iter().position(|x| x == l).unwrap();
    let marker = index("C7");
    // The marker's fastest frame.
    let speed = |f: usize| {
        let (a, b) = (p.xyz[(f - 1) * n + marker], p.xyz[(f + 1) * n + marker]);
        (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f32>()
    };
    let fastest = (20..p.frames - 20)
        .max_by(|&a, &b| speed(a).total_cmp(&speed(b)))
        .unwrap();
    let gap = fastest - 4..fastest + 4;
    let knock_out = |labels: &[&str]| {
        let mut c = full.clone();
        for l in labels {
            let i = index(l);
            for f in gap.clone() {
                c.points.xyz[f * n + i] = [0.0; 3];
                c.points.residual[f * n + i] = -1.0;
            }
        }
        c
    };
    let spec = ConditionSpec::default();
    let (reference, _) = condition(&full, &spec).unwrap();
    let off_at_gap = |t: &markerspace::signal::Trajectories| {
        gap.clone()
            .map(|f| {
                let (a, b) = (t.pos[f * n + marker], reference.pos[f * n + marker]);
                (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>().sqrt()
            })
            .fold(0.0, f64::max)
    };
    let (t, r) = condition(&knock_out(&["C7"]), &spec).unwrap();
    let m = &r.markers[marker];
    assert_eq!(m.filled.len(), 1);
    assert_eq!(m.filled_from_neighbours.len(), 1, "{m:?}");
    assert_eq!(m.filled_from_neighbours[0].gap.len, 8);
    let from = &m.filled_from_neighbours[0].from;
    println!("C7 filled from {from:?}");
    assert!(!from.contains(&"C7".to_string()));
    assert!((gap.clone()).all(|f| t.state[f * n + marker] == SampleState::Filled));
    let by_neighbours = off_at_gap(&t);
    let (t, r) = condition(&knock_out(&["C7", "T10", "CLAV", "STRN", "RBAK"]), &spec).unwrap();
    assert_eq!(r.markers[marker].filled.len(), 1);
    assert!(r.markers[marker].filled_from_neighbours.is_empty());
    let by_spline = off_at_gap(&t);
    println!(
        "frames {gap:?}: from the neighbours {:.3} mm, by the spline {:.3} mm",
        1e3 * by_neighbours,
        1e3 * by_spline
    );
    assert!(by_neighbours < 1e-3);
    assert!(by_spline > 3.0 * by_neighbours);
}
