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

fn get(v: &wasm_bindgen::JsValue, k: &str) -> wasm_bindgen::JsValue {
    js_sys::Reflect::get(v, &k.into()).unwrap()
}

fn message(e: wasm_bindgen::JsError) -> String {
    get(&wasm_bindgen::JsValue::from(e), "message")
        .as_string()
        .unwrap()
}

/// The page's path: the demo's bytes, opened, then reconstructed with progress reports.
#[wasm_bindgen_test]
fn the_page_api_opens_and_reconstructs_a_short_synthetic_trial() {
    use markerspace::web;
    let demo = web::demo_trial(1.0).expect("demo");
    let trial = js_sys::Uint8Array::new(&get(&demo, "trial")).to_vec();
    let st = js_sys::Uint8Array::new(&get(&demo, "static")).to_vec();
    let info = web::open_c3d(&trial, "throw.c3d").expect("opens");
    assert_eq!(js_sys::Array::from(&get(&info, "mapped")).length(), 40);
    assert_eq!(get(&info, "looks_static").as_bool(), Some(false));
    let sinfo = web::open_c3d(&st, "standing.c3d").expect("opens");
    assert_eq!(
        get(&sinfo, "looks_static").as_bool(),
        Some(true),
        "little motion"
    );
    let calls = js_sys::Array::new();
    let progress = js_sys::Function::new_with_args("d, t, e", "this.push(d); return true;");
    let progress = progress.bind0(&calls);
    let r = web::reconstruct_bytes(
        &trial,
        Some(st),
        wasm_bindgen::JsValue::UNDEFINED,
        &progress,
    )
    .expect("reconstructs");
    assert_eq!(r.frames(), 121);
    assert!(
        calls.length() >= 10,
        "progress reported {} times",
        calls.length()
    );
    let errors = r.errors().to_vec();
    assert_eq!(errors.len(), 121 * 40);
    assert!(errors.iter().all(|e| e.is_finite() && *e < 30.0));
    let summary: serde_json::Value = serde_json::from_str(&r.summary_json()).unwrap();
    assert!(
        summary["rms_mm"].as_f64().unwrap() < 5.0,
        "{}",
        summary["rms_mm"]
    );
    assert_eq!(r.angles().length() as usize, 121 * r.angle_names().len());
    let files = r.files().expect("files");
    for f in [
        "summary.json",
        "qpos.csv",
        "qvel.csv",
        "qacc.csv",
        "qfrc_applied.csv",
        "joint_angles.mot",
        "joint_torques.sto",
        "joint_powers.sto",
        "markers.trc",
        "model.xml",
        "settings.json",
    ] {
        assert!(
            get(&files, f).as_string().is_some_and(|t| !t.is_empty()),
            "{f}"
        );
    }
    // The trial's C3D with the results as points: bytes that read back as a C3D holding
    // the demo's points and the added ones.
    let c3d = js_sys::Uint8Array::new(&get(&files, "results.c3d")).to_vec();
    let back = markerspace::c3d::read(&c3d).expect("results.c3d reads back");
    assert!(back.points.labels.iter().any(|l| l == "hip_l_angles"));
    assert!(back.points.labels.iter().any(|l| l == "LASI_model"));
}

#[wasm_bindgen_test]
fn the_page_api_names_what_is_wrong() {
    use markerspace::web;
    let progress = js_sys::Function::new_with_args("d, t, e", "return true;");
    let e = web::reconstruct_bytes(
        &[1, 2, 3],
        None,
        wasm_bindgen::JsValue::UNDEFINED,
        &progress,
    )
    .err()
    .unwrap_or_else(|| panic!("not a C3D"));
    assert!(message(e).starts_with("trial: "));
    let demo = web::demo_trial(0.5).expect("demo");
    let trial = js_sys::Uint8Array::new(&get(&demo, "trial")).to_vec();
    let settings = js_sys::Object::new();
    js_sys::Reflect::set(&settings, &"mass_kg".into(), &5000.0.into()).unwrap();
    let e = web::reconstruct_bytes(&trial, None, settings.into(), &progress)
        .err()
        .unwrap_or_else(|| panic!("absurd mass"));
    assert!(message(e).contains("body mass"), "names the setting");
    let settings = js_sys::Object::new();
    js_sys::Reflect::set(&settings, &"kp_typo".into(), &1.0.into()).unwrap();
    let e = web::reconstruct_bytes(&trial, None, settings.into(), &progress)
        .err()
        .unwrap_or_else(|| panic!("unknown setting"));
    assert!(message(e).contains("kp_typo"));
    let e = web::open_c3d(&[0u8; 600], "x.c3d")
        .err()
        .unwrap_or_else(|| panic!("not a C3D"));
    assert!(message(e).contains("not a C3D file"));
}
