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
