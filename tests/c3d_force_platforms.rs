//! Ground reaction forces and centres of pressure of every force platform in the shared files
//! are physically plausible in the lab frame: while a plate is loaded the force points up
//! (+Z, the up axis of all these labs), the centre of pressure lies on the plate, and where the
//! file gives the body mass the summed vertical force peaks between 0.4 (one foot on a plate)
//! and 2.5 body weights. (90 % of loaded samples within 2 cm of the plate: light heel-strike
//! samples at a plate edge and uncorrected Kistler COP non-linearity stray further.)

mod common;

use markerspace::c3d;

#[test]
fn every_loaded_plate_reports_an_upward_force_with_the_cop_on_the_plate() {
    let mut plates_checked = 0;
    let mut with_mass = 0;
    let mut types_seen = std::collections::BTreeSet::new();
    for (stem, bytes) in common::shared_c3d_files() {
        let c = c3d::read(&bytes).unwrap();
        let mut total = vec![0.0f64; c.analog.samples()];
        for (i, fp) in c.force_platforms.iter().enumerate() {
            let d = c.force_platform_data(i).unwrap();
            assert_eq!(d.force.len(), c.analog.samples(), "{stem} plate {}", i + 1);
            let (xmin, xmax, ymin, ymax) = fp.corners.iter().fold(
                (f64::MAX, f64::MIN, f64::MAX, f64::MIN),
                |(a, b, c, e), p| (a.min(p[0]), b.max(p[0]), c.min(p[1]), e.max(p[1])),
            );
            let loaded: Vec<usize> = (0..d.force.len())
                .filter(|&k| d.force[k][2].abs() > 200.0)
                .collect();
            if loaded.len() < 20 {
                continue; // an unused plate (static trials, plates nobody stepped on)
            }
            plates_checked += 1;
            types_seen.insert(fp.kind);
            let up = loaded.iter().filter(|&&k| d.force[k][2] > 0.0).count();
            assert!(
                up * 100 >= loaded.len() * 99,
                "{stem} plate {}: force points down in {} of {} loaded samples",
                i + 1,
                loaded.len() - up,
                loaded.len()
            );
            let on_plate = loaded
                .iter()
                .filter(|&&k| {
                    let p = d.cop[k];
                    p[0] >= xmin - 0.02
                        && p[0] <= xmax + 0.02
                        && p[1] >= ymin - 0.02
                        && p[1] <= ymax + 0.02
                })
                .count();
            assert!(
                on_plate * 100 >= loaded.len() * 90,
                "{stem} plate {}: the centre of pressure is on the plate in only {on_plate} of {} loaded samples",
                i + 1,
                loaded.len()
            );
            for (k, f) in d.force.iter().enumerate() {
                total[k] += f[2];
            }
        }
        if let (Some(mass), true) = (c.subject.mass_kg, total.iter().any(|&f| f > 200.0)) {
            let peak = total.iter().copied().fold(0.0, f64::max);
            let bw = peak / (mass * 9.81);
            assert!(
                (0.4..2.5).contains(&bw),
                "{stem}: peak vertical force on all plates {peak:.0} N is {bw:.2} body weights"
            );
            with_mass += 1;
        }
    }
    assert!(
        with_mass >= 8,
        "body weight checked in only {with_mass} files"
    );
    assert!(
        plates_checked >= 15,
        "only {plates_checked} loaded plates were checked"
    );
    assert_eq!(
        types_seen.into_iter().collect::<Vec<_>>(),
        vec![2, 3, 4],
        "plate types covered"
    );
}

#[test]
fn moments_labelled_newton_metres_but_stored_in_newton_millimetres_are_detected() {
    let bytes = std::fs::read(common::shared_dir().join("c3d/gait_pig_dec.c3d")).unwrap();
    let c = c3d::read(&bytes).unwrap();
    let d = c.force_platform_data(0).unwrap();
    assert!(
        d.warnings.iter().any(|w| w.contains("N·mm")),
        "{:?}",
        d.warnings
    );
}
