//! Headless wasm tests of the core. `scripts/test.sh` runs this binary twice with
//! `wasm-bindgen-test-runner`: in Node, and in headless Chromium (through chromedriver) with
//! `WASM_BINDGEN_USE_BROWSER=1`.
#![cfg(target_arch = "wasm32")]

use wasm_bindgen_test::*;

#[wasm_bindgen_test]
fn core_info_on_wasm32() {
    let info = markerspace::core_info();
    assert_eq!(info.arch, "wasm32");
    assert_eq!(info.version, env!("CARGO_PKG_VERSION"));
}

#[wasm_bindgen_test]
fn core_info_crosses_the_js_boundary() {
    let value = markerspace::web::core_info().expect("serialises");
    let version = js_sys::Reflect::get(&value, &"version".into()).expect("has version");
    assert_eq!(
        version.as_string().as_deref(),
        Some(env!("CARGO_PKG_VERSION"))
    );
}

/// A small capture, written and read back by the wasm build of the core.
fn small_capture() -> Vec<u8> {
    use markerspace::c3d::{Analog, C3d, Points, Storage};
    let frames = 5;
    let points = Points {
        labels: vec!["LASI".into(), "RASI".into()],
        descriptions: vec![String::new(); 2],
        units: "mm".into(),
        scale: -1.0,
        storage: Storage::Float,
        rate: 120.0,
        first_frame: 1,
        frames,
        xyz: (0..frames * 2).map(|i| [i as f32, 0.0, 900.0]).collect(),
        residual: (0..frames * 2)
            .map(|i| if i == 3 { -1.0 } else { 0.0 })
            .collect(),
        cameras: vec![0; frames * 2],
        x_screen: None,
        y_screen: None,
    };
    let analog = Analog {
        labels: vec![],
        descriptions: vec![],
        units: vec![],
        rate: 120.0,
        samples_per_frame: 0,
        values: vec![],
    };
    markerspace::c3d::write(&C3d::new(points, analog)).expect("writes")
}

#[wasm_bindgen_test]
fn c3d_reads_and_writes_on_wasm32() {
    let c = markerspace::c3d::read(&small_capture()).expect("reads");
    assert_eq!(c.points.labels, ["LASI", "RASI"]);
    assert_eq!(c.points.get(1, 1), None, "the invalid sample stays invalid");
    assert_eq!(c.points.get(2, 0), Some([4.0, 0.0, 900.0]));
}

#[wasm_bindgen_test]
fn inspect_c3d_reports_a_summary_or_a_readable_error() {
    let summary = markerspace::web::inspect_c3d(&small_capture()).expect("summary");
    let frames = js_sys::Reflect::get(&summary, &"frames".into()).unwrap();
    assert_eq!(frames.as_f64(), Some(5.0));
    let err = markerspace::web::inspect_c3d(&[0u8; 100]).expect_err("not a C3D file");
    let message =
        js_sys::Reflect::get(&wasm_bindgen::JsValue::from(err), &"message".into()).unwrap();
    assert!(message.as_string().unwrap().contains("not a C3D file"));
}
