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
