//! The Butterworth design and zero-lag filter match SciPy (`scipy.signal.butter` +
//! `scipy.signal.filtfilt`, odd padding) on every case of `../shared/reference/butterworth.json`,
//! and the marker default (15 Hz, 4th-order zero-lag) has the frequency response it promises.

mod common;

use markerspace::signal::butterworth::Butterworth;
use markerspace::signal::{condition, ConditionSpec, FilterSpec};
use serde_json::Value;

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

/// Largest |got − want| / |want| over the elements (elements are never near zero here except
/// where noted: the relative error is taken against max(|want|, 1e-3 · max|want|)).
fn relative_error(got: &[f64], want: &[f64]) -> f64 {
    assert_eq!(got.len(), want.len());
    let scale = want.iter().fold(0.0f64, |m, w| m.max(w.abs()));
    got.iter()
        .zip(want)
        .map(|(g, w)| (g - w).abs() / w.abs().max(1e-3 * scale))
        .fold(0.0, f64::max)
}

#[test]
fn design_and_filtfilt_match_scipy_to_1e_9() {
    let path = common::shared_dir().join("reference/butterworth.json");
    let r: Value = serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();
    let cases = r["cases"].as_array().unwrap();
    assert!(cases.len() >= 6);
    for c in cases {
        let name = c["name"].as_str().unwrap();
        let order = c["order"].as_u64().unwrap() as usize;
        let bw = Butterworth::low_pass(
            order,
            c["cutoff_hz"].as_f64().unwrap(),
            c["rate_hz"].as_f64().unwrap(),
        )
        .unwrap();
        let eb = relative_error(&bw.b, &floats(&c["b"]));
        let ea = relative_error(&bw.a, &floats(&c["a"]));
        let y = bw.filtfilt(&floats(&c["x"])).unwrap();
        let ey = relative_error(&y, &floats(&c["filtfilt"]));
        println!("{name}: b {eb:.1e}, a {ea:.1e}, filtfilt {ey:.1e}");
        assert!(
            eb < 1e-9 && ea < 1e-9 && ey < 1e-9,
            "{name}: b {eb:.1e}, a {ea:.1e}, filtfilt {ey:.1e}"
        );
    }
}

fn amplitude(x: &[f64]) -> f64 {
    // Middle half: away from the padded edges.
    let n = x.len();
    x[n / 4..3 * n / 4]
        .iter()
        .fold(0.0f64, |m, v| m.max(v.abs()))
}

#[test]
fn the_15_hz_default_removes_40_hz_by_40_db_and_passes_3_hz_within_half_a_percent() {
    let f = FilterSpec::default();
    assert_eq!(
        (f.cutoff_hz, f.order, f.winter_correction),
        (15.0, 4, false)
    );
    let rate = 120.0;
    let bw = Butterworth::low_pass(f.order / 2, f.cutoff_hz, rate).unwrap();
    let sine = |hz: f64| -> Vec<f64> {
        (0..1200)
            .map(|i| (2.0 * std::f64::consts::PI * hz * i as f64 / rate).sin())
            .collect()
    };
    let high = amplitude(&bw.filtfilt(&sine(40.0)).unwrap());
    let low = amplitude(&bw.filtfilt(&sine(3.0)).unwrap());
    let db = 20.0 * high.log10();
    assert!(db <= -40.0, "40 Hz attenuated by only {:.1} dB", -db);
    assert!((low - 1.0).abs() <= 0.005, "3 Hz amplitude {low}");
}

#[test]
fn winter_correction_keeps_minus_3_db_at_the_cut_off_after_two_passes() {
    let rate = 1000.0;
    let design = markerspace::signal::butterworth::winter_corrected_cutoff(15.0, 2, 2);
    let bw = Butterworth::low_pass(2, design, rate).unwrap();
    let x: Vec<f64> = (0..20000)
        .map(|i| (2.0 * std::f64::consts::PI * 15.0 * i as f64 / rate).sin())
        .collect();
    let gain = amplitude(&bw.filtfilt(&x).unwrap());
    assert!(
        (gain - std::f64::consts::FRAC_1_SQRT_2).abs() < 0.01,
        "gain at the cut-off {gain}"
    );
    // Without the correction two passes give −6 dB at the cut-off.
    let plain = Butterworth::low_pass(2, 15.0, rate).unwrap();
    assert!((amplitude(&plain.filtfilt(&x).unwrap()) - 0.5).abs() < 0.01);
}

#[test]
fn bad_filter_parameters_are_named() {
    let e = Butterworth::low_pass(2, 60.0, 120.0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("cut-off 60 Hz") && e.contains("Nyquist"), "{e}");
    assert!(Butterworth::low_pass(0, 10.0, 120.0)
        .unwrap_err()
        .to_string()
        .contains("order 0"));
    assert!(Butterworth::low_pass(2, 10.0, 0.0)
        .unwrap_err()
        .to_string()
        .contains("sample rate 0"));
    let short = Butterworth::low_pass(2, 10.0, 120.0)
        .unwrap()
        .filtfilt(&[1.0; 9])
        .unwrap_err();
    assert!(
        short.to_string().contains("9 samples are too few"),
        "{short}"
    );
    // Through conditioning: the cut-off at Nyquist and an odd zero-lag order.
    let bytes = std::fs::read(common::shared_dir().join("c3d/eb015pi.c3d")).unwrap();
    let c = markerspace::c3d::read(&bytes).unwrap();
    let spec = |cutoff_hz: f64, order: usize| ConditionSpec {
        filter: Some(FilterSpec {
            cutoff_hz,
            order,
            winter_correction: false,
            residual_analysis: false,
            odd_padding: false,
            time_varying: false,
        }),
        ..ConditionSpec::default()
    };
    let e = condition(&c, &spec(25.0, 4)).unwrap_err().to_string();
    assert!(
        e.contains("filter cut-off 25 Hz") && e.contains("Nyquist frequency, 25 Hz at 50 Hz"),
        "{e}"
    );
    let e = condition(&c, &spec(6.0, 3)).unwrap_err().to_string();
    assert!(e.contains("filter order 3"), "{e}");
}
