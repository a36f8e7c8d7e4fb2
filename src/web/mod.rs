//! The wasm/JS boundary (wasm-bindgen): what the Web Worker calls. Kept thin: it converts
//! arguments and results and calls into the core, which knows nothing about the browser.

use wasm_bindgen::prelude::*;

/// The core's build description as a JS object `{ name, version, arch, release }`.
#[wasm_bindgen(js_name = coreInfo)]
pub fn core_info() -> Result<JsValue, JsError> {
    serde_wasm_bindgen::to_value(&crate::core_info()).map_err(|e| JsError::new(&e.to_string()))
}

/// The core's version string (`Cargo.toml`).
#[wasm_bindgen(js_name = coreVersion)]
pub fn core_version() -> String {
    crate::VERSION.to_string()
}

/// Read a C3D file's bytes and return its summary (`c3d::Summary` as a JS object), or throw
/// an error whose message says what is wrong with the file.
#[wasm_bindgen(js_name = inspectC3d)]
pub fn inspect_c3d(bytes: &[u8]) -> Result<JsValue, JsError> {
    let c3d = crate::c3d::read(bytes).map_err(|e| JsError::new(&e.to_string()))?;
    serde_wasm_bindgen::to_value(&c3d.summary()).map_err(|e| JsError::new(&e.to_string()))
}
