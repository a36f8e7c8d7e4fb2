//! Scaling to the shared static trials: joint centres, segment lengths, mass and height from
//! the file, the user or the markers, the static fit's residuals (OpenSim's best practice asks
//! RMS < 1 cm, max < 2 cm), and independence from the direction the subject faces.

mod common;

use markerspace::c3d;
use markerspace::model::default::Variant;
use markerspace::model::deleva::Sex;
use markerspace::model::scale::{scale_to_static, ScaleOptions};
use markerspace::signal::{condition, ConditionSpec};

fn load(name: &str) -> (c3d::C3d, markerspace::signal::Trajectories) {
    let bytes = std::fs::read(common::shared_dir().join("c3d").join(name)).unwrap();
    let c = c3d::read(&bytes).unwrap();
    let (t, _) = condition(&c, &ConditionSpec::default()).unwrap();
    (c, t)
}

/// Trajectories and their mapping onto `names`.
fn mapped(
    c: &c3d::C3d,
    t: markerspace::signal::Trajectories,
    names: &[&str],
) -> (
    markerspace::signal::Trajectories,
    markerspace::signal::mapping::Mapping,
) {
    let m = markerspace::signal::mapping::map_labels(
        &t.labels,
        &t.descriptions,
        &c.subject.label_prefixes,
        names,
        &Default::default(),
    );
    (t, m)
}

/// The synthetic throw with `noise_mm`, conditioned and mapped onto `names`.
fn synthetic_throw(
    noise_mm: f64,
    names: &[&str],
) -> (
    markerspace::synth::Synthetic,
    markerspace::signal::Trajectories,
    markerspace::signal::mapping::Mapping,
) {
    use markerspace::synth::{synthesize, Motion, SynthSpec};
    let s = synthesize(&SynthSpec {
        motion: Motion::Throw,
        noise_mm,
        ..SynthSpec::default()
    })
    .unwrap();
    let c = c3d::read(&c3d::write(&s.trial).unwrap()).unwrap();
    let (t, _) = condition(&c, &ConditionSpec::default()).unwrap();
    let (t, m) = mapped(&c, t, names);
    (s, t, m)
}

/// A shared trial mapped onto `names`.
fn shared_mapped(
    file: &str,
    names: &[&str],
) -> (
    markerspace::signal::Trajectories,
    markerspace::signal::mapping::Mapping,
) {
    let (c, t) = load(file);
    mapped(&c, t, names)
}

fn opts(variant: Variant) -> ScaleOptions {
    ScaleOptions {
        variant,
        mass_kg: None,
        height_m: None,
        sex: None,
        mapping: Default::default(),
        spine: Default::default(),
    }
}

#[test]
fn the_shared_static_trials_scale_with_millimetre_residuals() {
    for (file, mass, height, sex_source) in [
        ("pig_static.c3d", 47.5, 1.505, "default"),
        // cp_static.c3d keeps the patient's SEX = "M".
        ("cp_static.c3d", 41.5, 1.61, "file"),
    ] {
        let (c, t) = load(file);
        for variant in [Variant::Default, Variant::Paper] {
            let s = scale_to_static(&c, &t, 0..t.frames, &opts(variant)).unwrap();
            assert_eq!((s.mass_source, s.height_source), ("file", "file"), "{file}");
            // A file that names no sex gets the male table and a warning saying so.
            assert_eq!((s.sex, s.sex_source), (Sex::Male, sex_source), "{file}");
            assert_eq!(
                s.warnings.iter().any(|w| w.contains("no sex given")),
                sex_source == "default",
                "{file}"
            );
            assert!(
                (s.mass_kg - mass).abs() < 1e-6 && (s.height_m - height).abs() < 1e-3,
                "{file}"
            );
            assert!(
                s.markers.len() >= 35,
                "{file}: {} markers placed",
                s.markers.len()
            );
            assert!(
                s.rms_mm < 5.0 && s.max_mm < 10.0,
                "{file} {variant:?}: static fit RMS {:.2} mm, max {:.2} mm",
                s.rms_mm,
                s.max_mm
            );
            let d = &s.dimensions;
            for (name, len, lo, hi) in [
                ("thigh", d.thigh, 0.20, 0.30),
                ("shank", d.shank, 0.20, 0.30),
                ("upper arm", d.upper_arm, 0.14, 0.20),
                ("forearm", d.forearm, 0.12, 0.19),
            ] {
                let r = len / s.height_m;
                assert!(
                    (lo..hi).contains(&r),
                    "{file}: {name} is {r:.3} of the height"
                );
            }
            let model = markerspace::model::Model::build(&s.description).unwrap();
            assert!((model.total_mass() - mass).abs() < 0.1);
        }
    }
}

#[test]
fn the_facing_direction_does_not_matter() {
    let (c, t) = load("pig_static.c3d");
    let a = scale_to_static(&c, &t, 0..t.frames, &opts(Variant::Default)).unwrap();
    // The same trial with the subject turned by 130° about the vertical (+Z) and moved.
    let mut turned = t.clone();
    let (s, co) = (130f64.to_radians().sin(), 130f64.to_radians().cos());
    for p in turned.pos.iter_mut() {
        *p = [co * p[0] - s * p[1] + 1.3, s * p[0] + co * p[1] - 0.4, p[2]];
    }
    let b = scale_to_static(&c, &turned, 0..t.frames, &opts(Variant::Default)).unwrap();
    assert!(
        (a.rms_mm - b.rms_mm).abs() < 0.05,
        "{} vs {} mm",
        a.rms_mm,
        b.rms_mm
    );
    assert!((a.dimensions.thigh - b.dimensions.thigh).abs() < 1e-9);
    for (x, y) in a.markers.iter().zip(&b.markers) {
        assert!(
            (x.max_mm - y.max_mm).abs() < 0.2,
            "{}: {} vs {} mm",
            x.name,
            x.max_mm,
            y.max_mm
        );
    }
}

#[test]
fn mass_and_height_come_from_the_user_or_the_markers() {
    let (mut c, t) = load("pig_static.c3d");
    let o = ScaleOptions {
        mass_kg: Some(50.0),
        ..opts(Variant::Default)
    };
    let s = scale_to_static(&c, &t, 0..t.frames, &o).unwrap();
    assert_eq!(
        (s.mass_kg, s.mass_source, s.height_source),
        (50.0, "user", "file")
    );
    c.subject.height_m = None;
    c.subject.mass_kg = None;
    let s = scale_to_static(&c, &t, 0..t.frames, &opts(Variant::Default)).unwrap();
    assert_eq!(s.height_source, "markers");
    assert!(
        (s.height_m - 1.505).abs() < 0.06,
        "height from markers {:.3} m",
        s.height_m
    );
    assert_eq!(s.mass_source, "default");
    assert!(s.warnings.iter().any(|w| w.contains("75 kg is assumed")));
}

/// Without head markers (a lower-body set) the height comes from the legs: hip centre to
/// knee and ankle markers in de Leva's proportion. The shared static trials of known height
/// (pig_static 1.505 m, cp_static 1.61 m), their head markers hidden and the file's height
/// dropped, come within 10 % (1.628 m, +8 %: her legs are long for her height, her file's leg
/// length 0.53 of it against cp's 0.51; and 1.627 m, +1 %), nearer than the 1.75 m assumed
/// before (+16 %, +9 %); with the legs hidden too, 1.75 m is assumed.
#[test]
fn without_head_markers_the_height_comes_from_the_legs() {
    for (file, truth) in [("pig_static.c3d", 1.505), ("cp_static.c3d", 1.61)] {
        let (mut c, mut t) = load(file);
        c.subject.height_m = None;
        let n = t.count();
        let hide = |t: &mut markerspace::signal::Trajectories, names: &[&str]| {
            for name in names {
                let i = c.points.index_of(name).unwrap();
                for f in 0..t.frames {
                    t.state[f * n + i] = markerspace::signal::SampleState::Missing;
                }
            }
        };
        hide(&mut t, &["LFHD", "RFHD", "LBHD", "RBHD"]);
        let s = scale_to_static(&c, &t, 0..t.frames, &opts(Variant::Default)).unwrap();
        println!(
            "{file}: {:.3} m from the legs, {truth} m measured",
            s.height_m
        );
        assert_eq!(s.height_source, "legs", "{file}");
        assert!(
            (s.height_m / truth - 1.0).abs() < 0.10 && (s.height_m - truth).abs() < (1.75 - truth),
            "{file}: {:.3} m from the legs against {truth}",
            s.height_m
        );
        assert!(
            s.warnings
                .iter()
                .any(|w| w.contains("m is estimated from the legs")),
            "{:?}",
            s.warnings
        );
        hide(&mut t, &["LANK", "RANK"]);
        let s = scale_to_static(&c, &t, 0..t.frames, &opts(Variant::Default)).unwrap();
        assert_eq!((s.height_source, s.height_m), ("default", 1.75), "{file}");
    }
}

/// A second pass at the force platforms' mass rescales the first pass's model instead of
/// scaling again: for both variants, that is the model scaling at that mass gives (masses and
/// inertias to 1e-12 relative, centres of mass to rounding; the geometry, the markers and the
/// static pose exactly), without the assumed-mass warning.
#[test]
fn rescaling_the_mass_equals_scaling_at_that_mass() {
    let (mut c, t) = load("pig_static.c3d");
    c.subject.mass_kg = None;
    for variant in [Variant::Default, Variant::Paper] {
        let assumed = scale_to_static(&c, &t, 0..t.frames, &opts(variant)).unwrap();
        assert_eq!(assumed.mass_source, "default");
        let o = ScaleOptions {
            mass_kg: Some(52.5),
            ..opts(variant)
        };
        let direct = scale_to_static(&c, &t, 0..t.frames, &o).unwrap();
        let again = assumed.with_mass(52.5, "user");
        assert_eq!((again.mass_kg, again.mass_source), (52.5, "user"));
        assert_eq!(again.warnings, direct.warnings);
        assert_eq!(again.static_qpos, direct.static_qpos);
        assert_eq!(again.description.markers, direct.description.markers);
        assert_eq!(
            again.description.bodies.len(),
            direct.description.bodies.len()
        );
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * b.abs().max(1e-9);
        for (a, d) in again
            .description
            .bodies
            .iter()
            .zip(&direct.description.bodies)
        {
            assert_eq!((&a.name, a.pos), (&d.name, d.pos));
            // A centre of mass is a mass-weighted mean: the same to rounding.
            assert!(
                (0..3).all(|k| (a.com[k] - d.com[k]).abs() < 1e-15),
                "{}",
                a.name
            );
            assert!(
                close(a.mass, d.mass),
                "{}: {} vs {} kg",
                a.name,
                a.mass,
                d.mass
            );
            for k in 0..6 {
                assert!(
                    close(a.inertia[k], d.inertia[k]),
                    "{} inertia[{k}]: {} vs {}",
                    a.name,
                    a.inertia[k],
                    d.inertia[k]
                );
            }
        }
    }
}

#[test]
fn missing_pelvis_markers_are_a_clear_error() {
    let (c, mut t) = load("pig_static.c3d");
    let i = c.points.index_of("LASI").unwrap();
    let n = t.count();
    for f in 0..t.frames {
        t.state[f * n + i] = markerspace::signal::SampleState::Missing;
    }
    let e = scale_to_static(&c, &t, 0..t.frames, &opts(Variant::Default)).unwrap_err();
    assert!(e.to_string().contains("LASI and RASI"), "{e}");
    // Labelled but never seen: the error says which, and lists no label as unmapped.
    let j = c.points.index_of("RASI").unwrap();
    for f in 0..t.frames {
        t.state[f * n + j] = markerspace::signal::SampleState::Missing;
    }
    let e = scale_to_static(&c, &t, 0..t.frames, &opts(Variant::Default))
        .unwrap_err()
        .to_string();
    assert!(
        e.ends_with("LASI and RASI are labelled in the trial but have no valid sample in the frames used for scaling"),
        "{e}"
    );
    // A trial of technical clusters (the C3D foundation's sample: thigh, shank and foot
    // clusters, RTH1…RTH4, and a pelvis cluster) is told so, with what it has.
    let (c, t) = load("eb015pi.c3d");
    let e = scale_to_static(&c, &t, 0..t.frames, &opts(Variant::Default))
        .unwrap_err()
        .to_string();
    for part in [
        "0 of the trial's 26 points map to the model's markers",
        "not mapped: RFT1, RFT2, RFT3, LFT1",
        "technical clusters",
        "--map LASI=<label>",
    ] {
        assert!(e.contains(part), "{part}: {e}");
    }
    // Labels that are not numbered clusters (fp_type4: H, R, B, RF, RK, …) are listed, not
    // called clusters (fp_type4 without the descriptions that map its labels:
    // `fp_type4_maps_its_single_letter_labels_by_their_descriptions`).
    let (c, mut t) = load("fp_type4.c3d");
    t.descriptions.iter_mut().for_each(|d| d.clear());
    let e = scale_to_static(&c, &t, 0..t.frames, &opts(Variant::Default))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("not mapped: H, R, B, RF") && !e.contains("clusters"),
        "{e}"
    );
}

/// A medial knee marker opposite the lateral one (LMKNE, placed through the true knee
/// centre of the synthetic subject's static pose, on a knee 30 mm wider than the default
/// width) puts the scaled knee centre at their midpoint, within a millimetre of the truth;
/// the default knee width (no KneeWidth in the file) leaves it about 15 mm off.
#[test]
fn a_medial_knee_marker_puts_the_knee_centre_between_the_epicondyles() {
    use markerspace::dynamics::{kinematics, Data};
    use markerspace::model::Model;
    use markerspace::synth::{synthesize, Motion, SynthSpec};
    use nalgebra::Vector3;
    let s = synthesize(&SynthSpec {
        motion: Motion::Gait,
        ..SynthSpec::default()
    })
    .unwrap();
    let st = &s.static_trial;
    // The truth's static pose, from its own exact markers.
    let truth = Model::build(&s.model).unwrap();
    let (data, means) = common::truth_static_pose(&truth, st);
    let at = |name: &str| means.get(name).copied();
    let knee = data.xpos[truth.body("tibia_l").unwrap()];
    // A knee 30 mm wider than the model's default width: LKNE 15 mm further out along the
    // line from the centre, LMKNE opposite it.
    let lateral0 = at("LKNE").unwrap();
    let lateral = lateral0 + (lateral0 - knee).normalize() * 0.015;
    let medial = 2.0 * knee - lateral;
    // The static trial with LKNE moved and LMKNE added, mm.
    let mm = |v: Vector3<f64>| [0, 1, 2].map(|a| (v[a] * 1000.0) as f32);
    let mut with = st.clone();
    let k = with.points.labels.len();
    let lkne = with.points.index_of("LKNE").unwrap();
    for f in 0..with.points.frames {
        with.points.xyz[f * k + lkne] = mm(lateral);
    }
    with.points = common::with_point(&with.points, "LMKNE", |_| mm(medial));
    let (traj_with, _) = condition(&with, &ConditionSpec::default()).unwrap();
    let knee_of = |c: &c3d::C3d, t: &markerspace::signal::Trajectories| {
        let sc = scale_to_static(c, t, 0..t.frames, &opts(Variant::Default)).unwrap();
        let m = Model::build(&sc.description).unwrap();
        let mut d = Data::new(&m);
        d.qpos.copy_from_slice(&sc.static_qpos);
        kinematics(&m, &mut d);
        (d.xpos[m.body("tibia_l").unwrap()], sc.warnings)
    };
    let mut moved = with.clone();
    moved.points.labels[k] = "UNUSED".into(); // the same samples without a medial marker
    let (traj_moved, _) = condition(&moved, &ConditionSpec::default()).unwrap();
    let (plain, _) = knee_of(&moved, &traj_moved);
    let (mid, warnings) = knee_of(&with, &traj_with);
    let (e_plain, e_mid) = ((plain - knee).norm() * 1e3, (mid - knee).norm() * 1e3);
    println!("knee centre error: {e_plain:.2} mm from the default width, {e_mid:.2} mm with the medial marker");
    assert!(
        warnings
            .iter()
            .any(|w| w.contains("midpoint") && w.contains("LKnee")),
        "{warnings:?}"
    );
    assert!(e_mid < 2.0, "{e_mid:.2} mm");
    // The same pair as OpenSim's example sets name it (`L.Knee.Lat`, `L.Knee.Med`): the
    // same knee centre.
    let mut dotted = with.clone();
    dotted.points.labels[lkne] = "L.Knee.Lat".into();
    dotted.points.labels[k] = "L.Knee.Med".into();
    let (traj_dotted, _) = condition(&dotted, &ConditionSpec::default()).unwrap();
    let (mid_dotted, _) = knee_of(&dotted, &traj_dotted);
    assert!(
        (mid_dotted - mid).norm() < 1e-9,
        "{:.3} mm apart",
        (mid_dotted - mid).norm() * 1e3
    );
    assert!(
        e_plain > 10.0,
        "{e_plain:.2} mm: the test's knee is not wider"
    );
}

/// The standing foot is the subtalar's zero: after `zero_at_static` the static pose reads 0
/// on both subtalar joints, each joint's reference angle carries what the fit found (the
/// foot's toe-out, taken up as eversion: −10° to −20° on pig_static), and the static pose
/// places every marker and body exactly where it did before (the same geometry, the
/// coordinate counted from the standing foot).
#[test]
fn the_static_pose_is_the_subtalar_zero() {
    use markerspace::dynamics::{kinematics, Data};
    use markerspace::model::scale::zero_at_static;
    use markerspace::model::Model;
    let (c, t) = load("pig_static.c3d");
    let mut s = scale_to_static(&c, &t, 0..t.frames, &opts(Variant::Default)).unwrap();
    let pose = |s: &markerspace::model::scale::Scaled| {
        let m = Model::build(&s.description).unwrap();
        let mut d = Data::new(&m);
        d.qpos.copy_from_slice(&s.static_qpos);
        kinematics(&m, &mut d);
        (m, d.marker_pos.clone(), d.xpos.clone())
    };
    let (m0, markers0, bodies0) = pose(&s);
    let moved = zero_at_static(&mut s).unwrap();
    let (m1, markers1, bodies1) = pose(&s);
    assert_eq!(moved.len(), 2, "{moved:?}");
    for (name, theta) in &moved {
        println!("{name}: {:.2}° at the static pose", theta.to_degrees());
        assert!(
            (-25.0..-8.0).contains(&theta.to_degrees()),
            "{name}: {:.1}°",
            theta.to_degrees()
        );
        let b = m1.joint_name.iter().position(|j| j == name).unwrap();
        assert_eq!(s.static_qpos[m1.qpos_adr[b]], 0.0);
        assert!((m1.joint_ref[b] + theta).abs() < 1e-12);
        let (r0, r1) = (m0.joint_range[b].unwrap(), m1.joint_range[b].unwrap());
        assert!((r1[0] - (r0[0] - theta)).abs() < 1e-12 && (r1[1] - (r0[1] - theta)).abs() < 1e-12);
    }
    let worst = markers0
        .iter()
        .zip(&markers1)
        .chain(bodies0.iter().zip(&bodies1))
        .map(|(a, b)| (a - b).norm())
        .fold(0.0, f64::max);
    assert!(worst < 1e-9, "the static pose moved by {worst:e} m");
    // Twice is the same as once: nothing is left to move.
    assert!(zero_at_static(&mut s).unwrap().is_empty());
}

/// Functional hip joint centres (`functional_hip_centres`, what `scale_to_trial` uses without
/// a static trial): on the synthetic throw the thighs' markers (THI, KNE) lie on spheres about
/// the model's own hips, whose centres the fit finds to a millimetre on exact markers; with
/// 1 mm noise each is within the uncertainty the fit reports (the throw's left hip moves
/// little: 8 mm off, 37 mm uncertain), and both are refused for that little motion;
/// xsens_basketball's virtual landmarks are accepted, a gait trial's skin markers, which
/// mostly flex the hip, refused.
#[test]
fn functional_hip_centres_are_found_where_the_thighs_move_rigidly() {
    use markerspace::dynamics::{kinematics, Data};
    use markerspace::model::scale::{functional_hip_centres, pelvis_axes};
    use markerspace::model::Model;
    use nalgebra::Vector3;
    let names = [
        "LASI", "RASI", "LPSI", "RPSI", "SACR", "LTHI", "LKNE", "RTHI", "RKNE", "LTIB", "LANK",
        "RTIB", "RANK",
    ];
    for noise_mm in [0.0, 1.0] {
        let (s, t, m) = synthetic_throw(noise_mm, &names);
        let h = functional_hip_centres(&t, &m).unwrap();
        // The truth: the model's hip centres in its pelvis markers' frame.
        let model = Model::build(&s.model).unwrap();
        let mut data = Data::new(&model);
        data.qpos.copy_from_slice(&s.truth.qpos[0]);
        kinematics(&model, &mut data);
        let marker =
            |n: &str| data.marker_pos[model.marker_name.iter().position(|x| x == n).unwrap()];
        let body = |n: &str| data.xpos[model.body_name.iter().position(|x| x == n).unwrap()];
        let (la, ra) = (marker("LASI"), marker("RASI"));
        let back = (marker("LPSI") + marker("RPSI")) / 2.0;
        let (x, y, z) = pelvis_axes(la, ra, back);
        let o = (la + ra) / 2.0;
        let local =
            |p: Vector3<f64>| Vector3::new((p - o).dot(&x), (p - o).dot(&y), (p - o).dot(&z));
        for (k, femur) in ["femur_l", "femur_r"].into_iter().enumerate() {
            let err = (Vector3::from(h.hips[k].centre) - local(body(femur))).norm() * 1000.0;
            println!(
                "{noise_mm} mm noise, {femur}: {err:.2} mm from the model's hip; sphere residual {:.2} mm, uncertainty {:.1} mm, spread {:.1}°",
                h.hips[k].residual_mm, h.hips[k].uncertainty_mm, h.hips[k].spread_deg
            );
            // Exact: found; noisy: no farther off than its own uncertainty says.
            let bound = if noise_mm == 0.0 {
                1.0
            } else {
                h.hips[k].uncertainty_mm
            };
            assert!(err < bound, "{femur}: {err:.2} mm");
        }
        // The throw's left thigh turns less than 1° RMS about one direction: refused, as
        // a centre that little motion fixes would be with real markers.
        assert!(!h.usable(), "{h:?}");
    }
    let fit = |file: &str| {
        let (t, m) = shared_mapped(file, &names);
        functional_hip_centres(&t, &m).unwrap()
    };
    // Xsens MVN's virtual landmarks on a basketball player: accepted.
    let h = fit("xsens_basketball.c3d");
    println!("xsens_basketball: {:?}", h.hips);
    assert!(
        h.usable() && h.hips.iter().all(|j| j.residual_mm < 1.0),
        "{h:?}"
    );
    // Its knees too: the shank's landmarks on spheres about one point in each femur's frame.
    let knees = h.knees.unwrap();
    for (k, j) in knees.iter().enumerate() {
        println!("xsens_basketball knee {k}: {j:?}");
        assert!(j.usable() && j.residual_mm < 1.0, "{j:?}");
    }
    // pig_gait's thighs: wands and skin over a walk, refused.
    let h = fit("pig_gait.c3d");
    println!("pig_gait: {:?}", h.hips);
    assert!(!h.usable(), "{h:?}");
}

/// The functional lumbar joint (`functional_lumbar_centre`, used by `scale_to_trial` where
/// the model's joint explains the trunk's motion much worse): on the exact synthetic throw
/// the trunk's markers lie on spheres about the model's own lumbar joint, which the fit finds
/// to a millimetre, and which it then has no reason to move; placed 10 cm off, the model's
/// joint leaves a residual many times the fit's, and is replaced. xsens_basketball's suit,
/// whose spine bends at four joints, is accepted; a walk's skin markers, whose trunk hardly
/// turns on its pelvis, refused.
#[test]
fn functional_lumbar_centre_is_found_where_the_trunk_turns_on_the_pelvis() {
    use markerspace::dynamics::{kinematics, Data};
    use markerspace::model::default::{lumbar_position, Dimensions};
    use markerspace::model::scale::{functional_lumbar_centre, hip_joint_centres, pelvis_axes};
    use markerspace::model::Model;
    use nalgebra::Vector3;
    let names = [
        "LASI", "RASI", "LPSI", "RPSI", "SACR", "C7", "T10", "CLAV", "STRN",
    ];
    let (s, t, m) = synthetic_throw(0.0, &names);
    // The truth: the model's lumbar joint in its pelvis markers' frame, and relative to the
    // regression's mid hip joint centre there.
    let model = Model::build(&s.model).unwrap();
    let mut data = Data::new(&model);
    data.qpos.copy_from_slice(&s.truth.qpos[0]);
    kinematics(&model, &mut data);
    let marker = |n: &str| data.marker_pos[model.marker_name.iter().position(|x| x == n).unwrap()];
    let torso = data.xpos[model.body_name.iter().position(|x| x == "torso").unwrap()];
    let (la, ra) = (marker("LASI"), marker("RASI"));
    let back = (marker("LPSI") + marker("RPSI")) / 2.0;
    let (x, y, z) = pelvis_axes(la, ra, back);
    let o = (la + ra) / 2.0;
    let local = |p: Vector3<f64>| Vector3::new((p - o).dot(&x), (p - o).dot(&y), (p - o).dot(&z));
    let (hl, hr) = hip_joint_centres(la, ra, back);
    let truth = local(torso);
    let rel = truth - local((hl + hr) / 2.0);
    let exact = functional_lumbar_centre(&t, &m, [rel.x, rel.y]).unwrap();
    let err = (Vector3::from(exact.joint.centre) - truth).norm() * 1000.0;
    println!("synthetic throw: {err:.2} mm from the model's lumbar joint; {exact:?}");
    assert!(
        err < 1.0 && exact.joint.residual_mm < 0.5,
        "{err} mm, {exact:?}"
    );
    assert!(
        exact.model_residual_mm < 0.5 && !exact.usable(),
        "{exact:?}"
    );
    let off = functional_lumbar_centre(&t, &m, [rel.x, rel.y + 0.1]).unwrap();
    println!("the model's joint 10 cm up: {off:?}");
    assert!(off.model_residual_mm > 5.0 && off.usable(), "{off:?}");

    let fit = |file: &str| {
        let (t, m) = shared_mapped(file, &names);
        let dims = Dimensions::from_height(markerspace::model::deleva::Sex::Male, 1.75);
        functional_lumbar_centre(&t, &m, lumbar_position(&dims)).unwrap()
    };
    let l = fit("xsens_basketball.c3d");
    println!("xsens_basketball: {l:?}");
    assert!(l.usable() && l.joint.residual_mm < 8.0, "{l:?}");
    let l = fit("pig_gait.c3d");
    println!("pig_gait: {l:?}");
    assert!(!l.usable(), "{l:?}");
}

/// fp_type4 (c3d.org's TYPE-4 sample, the Helen Hayes set) labels its markers H, R, B, RF,
/// RK, …, and describes them "Sacrum", "Right ASIS", "Left ASIS", "Right thigh wand",
/// "Right knee", …: its labels name no model marker, its descriptions do, and the trial
/// scales (a note lists what was assumed).
#[test]
fn fp_type4_maps_its_single_letter_labels_by_their_descriptions() {
    let (c, t) = load("fp_type4.c3d");
    let generic = markerspace::model::Model::build(&markerspace::model::default::generic(
        Variant::Default,
        &Default::default(),
    ))
    .unwrap();
    let names: Vec<&str> = generic.marker_name.iter().map(String::as_str).collect();
    let (t, m) = mapped(&c, t, &names);
    let got: Vec<(&str, &str, &str)> = m
        .mapped
        .iter()
        .map(|x| (x.label.as_str(), x.model.as_str(), x.how))
        .collect();
    for (label, model) in [
        ("H", "SACR"),
        ("R", "RASI"),
        ("B", "LASI"),
        ("RF", "RTHI"),
        ("RK", "RKNE"),
        ("RB", "RTIB"),
        ("RA", "RANK"),
        ("RD", "RTOE"),
        ("LF", "LTHI"),
        ("LK", "LKNE"),
        ("LB", "LTIB"),
        ("LA", "LANK"),
        ("LD", "LTOE"),
    ] {
        assert!(
            got.contains(&(label, model, "description")),
            "{label} → {model}: {got:?}"
        );
    }
    assert_eq!(got.len(), 13, "{got:?}");
    assert!(
        m.warnings.iter().any(
            |w| w.starts_with("13 markers mapped by the points' descriptions")
                && w.contains("R ('Right ASIS') → RASI")
        ),
        "{:?}",
        m.warnings
    );
    let s = scale_to_static(&c, &t, 0..t.frames, &opts(Variant::Default)).unwrap();
    assert!(s.mass_kg > 0.0);
}
