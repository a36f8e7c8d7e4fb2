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

/// A model and its workspace for timing the dynamics from JavaScript (the benchmark in
/// `scripts/bench-dynamics-wasm.cjs`).
#[wasm_bindgen]
pub struct DynamicsBench {
    model: crate::model::Model,
    data: crate::dynamics::Data,
    qacc: Vec<f64>,
}

#[wasm_bindgen]
impl DynamicsBench {
    /// The default (`"default"`) or paper (`"paper"`) model of a 75 kg, 1.75 m subject.
    #[wasm_bindgen(constructor)]
    pub fn new(variant: &str) -> Result<DynamicsBench, JsError> {
        use crate::model::default::{generic, Subject, Variant};
        let v = match variant {
            "paper" => Variant::Paper,
            _ => Variant::Default,
        };
        let model = crate::model::Model::build(&generic(v, &Subject::default()))
            .map_err(|e| JsError::new(&e.to_string()))?;
        let mut data = crate::dynamics::Data::new(&model);
        for (k, x) in data.qvel.iter_mut().enumerate() {
            *x = ((k * 7 % 5) as f64 - 2.0) * 0.3;
        }
        let qacc = vec![0.1; model.nv];
        Ok(DynamicsBench { model, data, qacc })
    }

    /// Degrees of freedom.
    pub fn nv(&self) -> usize {
        self.model.nv
    }

    /// Run `algorithm` (`rnea`, `crba`, `crba_ltdl`, `jacobians`, `forward`) `n` times.
    pub fn run(&mut self, algorithm: &str, n: u32) {
        use crate::dynamics as dy;
        let (m, d) = (&self.model, &mut self.data);
        for _ in 0..n {
            match algorithm {
                "rnea" => {
                    dy::kinematics(m, d);
                    dy::velocities(m, d);
                    dy::rnea(m, d, Some(&self.qacc), true);
                }
                "crba" => {
                    dy::kinematics(m, d);
                    dy::crba(m, d);
                }
                "crba_ltdl" => {
                    dy::kinematics(m, d);
                    dy::crba(m, d);
                    dy::factor_ltdl(m, d);
                }
                "jacobians" => {
                    dy::kinematics(m, d);
                    dy::velocities(m, d);
                    dy::marker_jacobians(m, d);
                }
                _ => dy::forward_dynamics(m, d),
            }
        }
    }
}

/// The real-time benchmark in the browser build: [`crate::reconstruct::benchmark_throw`]
/// timed with `performance.now()`; returns the run's summary as a JS object.
#[wasm_bindgen(js_name = benchThrow)]
pub fn bench_throw(duration_s: f64, variant: &str) -> Result<JsValue, JsError> {
    use crate::model::default::Variant;
    let v = match variant {
        "paper" => Variant::Paper,
        _ => Variant::Default,
    };
    let clock = || {
        js_sys::Reflect::get(&js_sys::global(), &JsValue::from_str("performance"))
            .ok()
            .and_then(|p| {
                let now = js_sys::Reflect::get(&p, &JsValue::from_str("now")).ok()?;
                let f: js_sys::Function = now.dyn_into().ok()?;
                f.call0(&p).ok()?.as_f64()
            })
            .map_or(0.0, |ms| ms / 1000.0)
    };
    let s = crate::reconstruct::benchmark_throw(duration_s, v, &clock)
        .map_err(|e| JsError::new(&e.to_string()))?;
    serde_wasm_bindgen::to_value(&s).map_err(|e| JsError::new(&e.to_string()))
}
