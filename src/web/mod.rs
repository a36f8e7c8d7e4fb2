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
    let clock = performance_now();
    // "default-no-root-first": the root task inside level 1's solve (slower);
    // "default-every-step": the task structure formed at every step (no two rates).
    let root_first = variant != "default-no-root-first";
    let refresh = (variant == "default-every-step").then_some(0.0);
    let s = crate::reconstruct::benchmark_throw(duration_s, v, root_first, refresh, &clock)
        .map_err(|e| JsError::new(&e.to_string()))?;
    serde_wasm_bindgen::to_value(&s).map_err(|e| JsError::new(&e.to_string()))
}

/// Report a Rust panic to the page instead of dying silently: the hook keeps the message,
/// which [`last_panic`] returns after the JS side caught the `RuntimeError`. Called once by
/// the worker at start.
#[wasm_bindgen(js_name = installPanicHook)]
pub fn install_panic_hook() {
    std::panic::set_hook(Box::new(|info| {
        if let Ok(mut m) = LAST_PANIC.lock() {
            *m = info.to_string();
        }
    }));
}

static LAST_PANIC: std::sync::Mutex<String> = std::sync::Mutex::new(String::new());

/// The message of the last panic (empty if none).
#[wasm_bindgen(js_name = lastPanic)]
pub fn last_panic() -> String {
    LAST_PANIC.lock().map(|m| m.clone()).unwrap_or_default()
}

fn js_err(e: impl std::fmt::Display) -> JsError {
    JsError::new(&e.to_string())
}

/// What the trial panel shows about one C3D file.
#[derive(serde::Serialize)]
struct Opened {
    summary: crate::c3d::Summary,
    /// Model markers found, and the labels they map to.
    mapped: Vec<(String, String)>,
    /// Model markers the file lacks.
    missing: Vec<String>,
    /// Labels that map to no model marker.
    unmapped: Vec<String>,
    /// Where the file has no pelvis landmarks but technical clusters enough to scale from,
    /// the clusters by segment (`model::clusters::describe`): what the reconstruction scales
    /// the model from.
    clusters: Option<String>,
    /// Gaps filled / left, over all mapped markers, and of those filled, how many from the
    /// marker's rigid neighbours (the rest by the spline).
    gaps_filled: usize,
    gaps_left: usize,
    gaps_from_neighbours: usize,
    up_axis: crate::signal::axes::UpAxis,
    /// Subject mass (kg) and height (m) from the file, if it has them.
    mass_kg: Option<f64>,
    height_m: Option<f64>,
    /// The subject's sex from a GENDER parameter, when the file has one.
    sex: Option<crate::model::deleva::Sex>,
    /// Median over mapped markers of their path length per second (m/s): small for a static
    /// trial.
    motion_m_per_s: f64,
    /// Whether this looks like a static trial: little motion, or a name saying so.
    looks_static: bool,
    warnings: Vec<String>,
}

/// Read a C3D file (`bytes`, file `name`) and report what the trial panel needs: the
/// summary, the label mapping to the default model's markers, gaps, the up axis, the subject
/// parameters and whether it looks like a static trial. Throws with the reader's message.
#[wasm_bindgen(js_name = openC3d)]
pub fn open_c3d(bytes: &[u8], name: &str) -> Result<JsValue, JsError> {
    use crate::model::default::{generic, Subject, Variant};
    let c3d = crate::c3d::read(bytes).map_err(js_err)?;
    let model = crate::model::Model::build(&generic(Variant::Default, &Subject::default()))
        .map_err(js_err)?;
    let names: Vec<&str> = model.marker_name.iter().map(String::as_str).collect();
    // The markers only, as the reconstruction conditions them: a Plug-in Gait file's model
    // outputs (angles, moments, segment axes: most of its points) are left out.
    let in_file = crate::signal::mapping::map_labels(
        &c3d.points.labels,
        &c3d.points.descriptions,
        &c3d.subject.label_prefixes,
        &names,
        &Default::default(),
    );
    let keep = crate::reconstruct::marker_points(&c3d, &c3d.points, &in_file);
    let points = match &keep {
        Some(keep) => std::borrow::Cow::Owned(c3d.points.select(keep)),
        None => std::borrow::Cow::Borrowed(&c3d.points),
    };
    let (traj, report) = crate::signal::condition_points(
        &points,
        &c3d.subject.label_prefixes,
        &crate::signal::ConditionSpec::default(),
    )
    .map_err(js_err)?;
    drop(points);
    // A mapped point's index among the conditioned ones (every mapped point is kept).
    let conditioned = |i: usize| keep.as_ref().map_or(Some(i), |k| k.binary_search(&i).ok());
    let clusters =
        crate::model::clusters::Clusters::of(&c3d.points.labels, &c3d.subject.label_prefixes);
    let scaled_by_clusters = crate::reconstruct::scales_from_clusters(&c3d, &clusters);
    // The points whose motion tells a static trial: the mapped markers, or where the
    // clusters stand in for them, the clusters' (a trial of clusters alone maps nothing,
    // and with no motion measured it looked static).
    let moving: Vec<usize> = if scaled_by_clusters {
        clusters.rigid_sets().concat()
    } else {
        in_file.mapped.iter().map(|m| m.index).collect()
    };
    let mut speeds: Vec<f64> = moving
        .iter()
        .filter_map(|&index| {
            let i = conditioned(index)?;
            let n = traj.count();
            let (mut path, mut valid) = (0.0, 0usize);
            for f in 1..traj.frames {
                if traj.is_valid(f, i) && traj.is_valid(f - 1, i) {
                    let (a, b) = (traj.pos[f * n + i], traj.pos[(f - 1) * n + i]);
                    path += ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2))
                        .sqrt();
                    valid += 1;
                }
            }
            (valid > 0).then(|| path / (valid as f64 / traj.rate))
        })
        .collect();
    speeds.sort_by(f64::total_cmp);
    let motion = speeds.get(speeds.len() / 2).copied().unwrap_or(0.0);
    let lower = name.to_lowercase();
    let named_static = lower.contains("static") || lower.contains("cal");
    let in_map = |label: &str| {
        in_file.mapped.iter().any(|m| m.label == label)
            || moving.iter().any(|&i| c3d.points.labels[i] == label)
    };
    let (mut filled, mut left, mut from_neighbours) = (0, 0, 0);
    for m in &report.markers {
        if in_map(&m.label) {
            filled += m.filled.len();
            left += m.gaps.len();
            from_neighbours += m.filled_from_neighbours.len();
        }
    }
    let mut warnings = report.warnings.clone();
    warnings.extend(in_file.warnings.iter().cloned());
    let out = Opened {
        summary: c3d.summary(),
        mapped: in_file
            .mapped
            .iter()
            .map(|m| (m.model.clone(), m.label.clone()))
            .collect(),
        missing: in_file.missing.clone(),
        unmapped: in_file.unmapped.clone(),
        clusters: scaled_by_clusters
            .then(|| crate::model::clusters::describe(&clusters, &c3d.points.labels)),
        gaps_filled: filled,
        gaps_left: left,
        gaps_from_neighbours: from_neighbours,
        up_axis: report.up_axis.clone(),
        mass_kg: c3d.subject.mass_kg,
        height_m: c3d.subject.height_m,
        sex: c3d.subject.sex,
        motion_m_per_s: motion,
        // A standing subject's markers drift by a few mm/s; walking moves them ~1 m/s.
        looks_static: named_static || motion < 0.05,
        warnings,
    };
    serde_wasm_bindgen::to_value(&out).map_err(js_err)
}

/// The built-in demo: the synthetic left-handed throw (`seconds` long; 1 mm noise, 3 gaps)
/// and its static trial, as C3D bytes `{ trial: Uint8Array, static: Uint8Array }`.
#[wasm_bindgen(js_name = demoTrial)]
pub fn demo_trial(seconds: f64) -> Result<JsValue, JsError> {
    let s = crate::synth::synthesize(&crate::synth::SynthSpec {
        noise_mm: 1.0,
        gaps: 3,
        duration_s: Some(seconds),
        ..Default::default()
    })
    .map_err(js_err)?;
    let trial = crate::c3d::write(&s.trial).map_err(js_err)?;
    let st = crate::c3d::write(&s.static_trial).map_err(js_err)?;
    let o = js_sys::Object::new();
    let set = |k: &str, v: &[u8]| {
        js_sys::Reflect::set(
            &o,
            &JsValue::from_str(k),
            &js_sys::Uint8Array::from(v).into(),
        )
    };
    set("trial", &trial).map_err(|_| JsError::new("cannot build the demo object"))?;
    set("static", &st).map_err(|_| JsError::new("cannot build the demo object"))?;
    Ok(o.into())
}

/// Settings from the page (every field optional; units in the names).
#[derive(serde::Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
struct WebSettings {
    variant: Option<String>,
    sex: Option<String>,
    mass_kg: Option<f64>,
    height_m: Option<f64>,
    cutoff_hz: Option<f64>,
    filter: Option<bool>,
    /// Each marker's cut-off by Winter's residual analysis, at most `cutoff_hz` (the
    /// default); `false` filters every marker at `cutoff_hz`.
    residual_analysis: Option<bool>,
    /// With residual analysis, raise a marker's cut-off through bursts (the default);
    /// `false` keeps each marker's one cut-off through the trial.
    time_varying: Option<bool>,
    kp: Option<f64>,
    /// Per level, `KP` or `KP:KV`, comma-separated (wins over `kp`).
    gains: Option<String>,
    /// The posture task's `KP` or `KP:KV`.
    posture: Option<String>,
    singular_threshold: Option<f64>,
    max_step_mm: Option<f64>,
    /// How long an appearing marker is blended in (s).
    appearance_blend_s: Option<f64>,
    /// Two rates: the task structure formed again after this much marker travel (0: every
    /// step).
    refresh_mm: Option<f64>,
    /// Refine the markers' placement on the trial (default on).
    refine_markers: Option<bool>,
    /// The trunk: `rigid` (default), `auto` or `thoracic`.
    spine: Option<String>,
    /// Look for label swaps by the distances within segments (default on).
    check_swaps: Option<bool>,
    /// Attach the trial's other markers to segments (default on).
    extra_markers: Option<bool>,
    /// Apply the force platforms' loads to the feet (default on).
    force_plates: Option<bool>,
    /// `"auto"` (the model's rule), `"root-first"`, `"paper"`, `"one-level"`, or
    /// `{ "levels": [[names…], …] }`.
    hierarchy: Option<serde_json::Value>,
    /// Model marker → C3D label.
    mapping: std::collections::BTreeMap<String, String>,
}

fn settings_from(v: JsValue) -> Result<crate::reconstruct::Settings, JsError> {
    use crate::reconstruct::Settings;
    let w: WebSettings = if v.is_undefined() || v.is_null() {
        WebSettings::default()
    } else {
        // Through JSON: serde-wasm-bindgen reads only a struct's known fields, so a misspelt
        // setting would be ignored silently; serde_json rejects it by name.
        let text = js_sys::JSON::stringify(&v)
            .map_err(|_| JsError::new("settings: not a plain object"))?
            .as_string()
            .unwrap_or_default();
        serde_json::from_str(&text).map_err(|e| JsError::new(&format!("settings: {e}")))?
    };
    let mut s = Settings::default();
    let range = |what: &str, x: f64, lo: f64, hi: f64| {
        if x.is_finite() && x >= lo && x <= hi {
            Ok(x)
        } else {
            Err(JsError::new(&format!("{what} {x}: expected {lo} to {hi}")))
        }
    };
    if let Some(v) = &w.variant {
        s.variant = match v.as_str() {
            "default" => crate::model::default::Variant::Default,
            "paper" => crate::model::default::Variant::Paper,
            other => {
                return Err(JsError::new(&format!(
                    "model variant '{other}': expected default or paper"
                )))
            }
        };
    }
    if let Some(x) = &w.sex {
        s.sex = match x.as_str() {
            "auto" | "" => None,
            "male" => Some(crate::model::deleva::Sex::Male),
            "female" => Some(crate::model::deleva::Sex::Female),
            other => {
                return Err(JsError::new(&format!(
                    "sex '{other}': expected auto, male or female"
                )))
            }
        };
    }
    if let Some(m) = w.mass_kg {
        s.mass_kg = Some(range("body mass (kg)", m, 10.0, 300.0)?);
    }
    if let Some(h) = w.height_m {
        s.height_m = Some(range("height (m)", h, 0.5, 2.5)?);
    }
    if w.filter == Some(false) {
        s.condition.filter = None;
    } else if let Some(fc) = w.cutoff_hz {
        if let Some(f) = s.condition.filter.as_mut() {
            f.cutoff_hz = range("filter cut-off (Hz)", fc, 0.5, 200.0)?;
        }
    }
    if let (Some(f), Some(on)) = (s.condition.filter.as_mut(), w.residual_analysis) {
        f.residual_analysis = on;
    }
    if let (Some(f), Some(on)) = (s.condition.filter.as_mut(), w.time_varying) {
        f.time_varying = on;
    }
    if let Some(kp) = w.kp {
        let kp = range("marker stiffness kp (1/s²)", kp, 1.0, 1e5)?;
        s.control.levels = vec![crate::control::Gains::critical(kp)];
    }
    if let Some(g) = w.gains.as_deref().filter(|g| !g.trim().is_empty()) {
        s.control.levels = crate::control::Gains::parse_levels(g).map_err(|e| JsError::new(&e))?;
    }
    if let Some(p) = w.posture.as_deref().filter(|p| !p.trim().is_empty()) {
        s.control.posture =
            crate::control::Gains::parse(p).map_err(|e| JsError::new(&format!("posture {e}")))?;
    }
    if let Some(t) = w.singular_threshold {
        s.singular_threshold = Some(range("singular threshold", t, 1e-8, 0.5)?);
    }
    if let Some(ms) = w.max_step_mm {
        s.max_step_mm = range("largest marker step (mm)", ms, 0.1, 1000.0)?;
    }
    if let Some(b) = w.appearance_blend_s {
        s.appearance_blend_s = range("appearing markers' blend (s)", b, 0.0, 2.0)?;
    }
    if let Some(r) = w.refresh_mm {
        s.control.refresh_m = range("task structure refresh (mm)", r, 0.0, 1000.0)? / 1000.0;
    }
    if let Some(r) = w.refine_markers {
        s.refine_markers = r;
    }
    if let Some(sp) = &w.spine {
        s.spine = crate::model::scale::Spine::parse(sp).map_err(|e| JsError::new(&e))?;
    }
    if let Some(c) = w.check_swaps {
        s.check_swaps = c;
    }
    if let Some(x) = w.extra_markers {
        s.extra_markers = x;
    }
    if let Some(x) = w.force_plates {
        s.force_plates = x;
    }
    match &w.hierarchy {
        None => {}
        Some(serde_json::Value::String(h)) if h == "auto" => {}
        Some(serde_json::Value::String(h)) if h == "root-first" || h == "paper" => {
            s.level_rule = Some(
                crate::control::hierarchy::LevelRule::parse(h).map_err(|e| JsError::new(&e))?,
            );
        }
        Some(serde_json::Value::String(h)) if h == "one-level" => {
            s.hierarchy = Some(crate::control::hierarchy::Hierarchy {
                levels: vec![crate::model::default::generic(
                    s.variant,
                    &crate::model::default::Subject::default(),
                )
                .markers
                .iter()
                .map(|m| m.name.clone())
                .collect()],
            });
        }
        Some(v @ serde_json::Value::Object(_)) => {
            s.hierarchy = Some(
                serde_json::from_value(v.clone())
                    .map_err(|e| JsError::new(&format!("hierarchy: {e}")))?,
            );
        }
        Some(other) => {
            return Err(JsError::new(&format!(
                "hierarchy {other}: expected \"auto\", \"root-first\", \"paper\", \"one-level\" or {{\"levels\": [[…]]}}"
            )))
        }
    }
    s.mapping = w.mapping;
    Ok(s)
}

/// Reconstruct a trial (`trial` bytes, optional `static_trial` bytes) with `settings` (a JS
/// object, see `WebSettings`), calling `progress(framesDone, framesTotal, elapsedSeconds)`
/// every percent or so (returning `false` cancels). Throws with a message naming the
/// problem; returns a [`Results`].
#[wasm_bindgen(js_name = reconstruct)]
pub fn reconstruct_bytes(
    trial: &[u8],
    static_trial: Option<Vec<u8>>,
    settings: JsValue,
    progress: &js_sys::Function,
) -> Result<Results, JsError> {
    reconstruct_streaming(trial, static_trial, settings, progress, None)
}

/// [`reconstruct_bytes`], also calling `chunk({ first, count, total, names, model,
/// measured, errors, filled, bodies, grf, grfFeet, angleNames, angles, torqueNames, torques,
/// massKg, provisional })` with the frames simulated since the last call (every
/// 5 % of the trial): `model`/`measured` are Float32Arrays count × markers × 3 (m), `errors`
/// count × markers (mm), `filled` a Uint8Array count × markers (1 where the sample is the
/// conditioning's fill, not a measurement), `names` the tracked markers, `grf` the ground
/// reactions applied (count × feet × 6, as [`Results::grf`]; empty where none are) on the feet
/// `grfFeet`, `angles` and `torques` count × columns as [`Results::angles`] and
/// [`Results::torques`] with their `angleNames` and `torqueNames`, the torques at body mass
/// `massKg` and `provisional` where a second pass at the force platforms' weighed mass may
/// follow (its frames then come again, from the first). For results that fill in while it
/// runs.
#[wasm_bindgen(js_name = reconstructStreaming)]
pub fn reconstruct_streaming(
    trial: &[u8],
    static_trial: Option<Vec<u8>>,
    settings: JsValue,
    progress: &js_sys::Function,
    chunk: Option<js_sys::Function>,
) -> Result<Results, JsError> {
    let settings = settings_from(settings)?;
    let t = crate::c3d::read(trial).map_err(|e| JsError::new(&format!("trial: {e}")))?;
    let st = match static_trial {
        Some(b) => {
            Some(crate::c3d::read(&b).map_err(|e| JsError::new(&format!("static trial: {e}")))?)
        }
        None => None,
    };
    let now = performance_now();
    let t0 = now();
    let mut last = usize::MAX;
    let mut cb = |done: usize, total: usize| {
        let pct = done * 100 / total.max(1);
        if pct == last && done != total {
            return true;
        }
        last = pct;
        let r = progress.call3(
            &JsValue::NULL,
            &JsValue::from(done as u32),
            &JsValue::from(total as u32),
            &JsValue::from(now() - t0),
        );
        !matches!(r, Ok(v) if v == JsValue::FALSE)
    };
    let mut buf = ChunkBuffer::default();
    let mut on_frame = |v: crate::reconstruct::FrameView<'_>| {
        let Some(f) = &chunk else { return };
        if buf.count == 0 {
            buf.first = v.frame;
        }
        buf.count += 1;
        buf.model
            .extend(v.model.iter().flatten().map(|&x| x as f32));
        buf.measured
            .extend(v.measured.iter().flatten().map(|&x| x as f32));
        buf.errors
            .extend(v.errors.iter().map(|&x| (x * 1000.0) as f32));
        buf.filled.extend(v.filled.iter().map(|&x| u8::from(x)));
        buf.bodies
            .extend(v.bodies.iter().flatten().map(|&x| x as f32));
        buf.grf.extend(v.loads.iter().flat_map(grf_row));
        // A pass begins at frame 0 (a second one at the platforms' mass starts over).
        let rows = match &mut buf.angle_rows {
            Some(rows) if v.frame > 0 => rows,
            slot => {
                buf.power_joints = crate::export::power_names(v.scaled_model);
                slot.insert(crate::export::JointAngleRows::new(v.up))
            }
        };
        let angles = rows.next(v.scaled_model, v.qpos);
        buf.angles.extend(angles.iter().map(|&x| x as f32));
        buf.torques.extend(v.torque.iter().map(|&x| x as f32));
        buf.powers.extend(
            crate::export::power_row(&buf.power_joints, v.torque, v.qvel).map(|x| x as f32),
        );
        let every = (v.frames / 20).max(10);
        if buf.count >= every || v.frame + 1 == v.frames {
            buf.flush(f, &v);
        }
    };
    let r = crate::reconstruct::reconstruct_observed(
        &t,
        st.as_ref(),
        &settings,
        &mut cb,
        &now,
        &mut on_frame,
    )
    .map_err(js_err)?;
    Ok(Results {
        settings_json: settings_json(&settings),
        r,
        trial: t,
    })
}

/// One foot's ground reaction as [`Results::grf`] and the chunks lay it out: the force (N),
/// then its centre of pressure (m; NaN where the vertical force is under 20 N).
fn grf_row(l: &crate::reconstruct::ground::FootLoad) -> [f32; 6] {
    let p = l.cop.unwrap_or([f64::NAN; 3]);
    [l.force[0], l.force[1], l.force[2], p[0], p[1], p[2]].map(|x| x as f32)
}

#[derive(Default)]
struct ChunkBuffer {
    first: usize,
    count: usize,
    model: Vec<f32>,
    measured: Vec<f32>,
    errors: Vec<f32>,
    filled: Vec<u8>,
    bodies: Vec<f32>,
    grf: Vec<f32>,
    angles: Vec<f32>,
    torques: Vec<f32>,
    powers: Vec<f32>,
    /// The pass's joint angles, continued frame by frame.
    angle_rows: Option<crate::export::JointAngleRows>,
    /// The joints whose powers the chunks carry, with their DOFs (the pass's, as the rows).
    power_joints: Vec<(String, std::ops::Range<usize>)>,
}

impl ChunkBuffer {
    /// Send the frames gathered, with the names and tree of `v` (the frame just added).
    fn flush(&mut self, f: &js_sys::Function, v: &crate::reconstruct::FrameView<'_>) {
        let strings = |names: &[String]| {
            let arr = js_sys::Array::new();
            for n in names {
                arr.push(&JsValue::from_str(n));
            }
            JsValue::from(arr)
        };
        let o = js_sys::Object::new();
        let set = |k: &str, v: JsValue| {
            let _ = js_sys::Reflect::set(&o, &JsValue::from_str(k), &v);
        };
        set("first", JsValue::from(self.first as u32));
        set("count", JsValue::from(self.count as u32));
        set("total", JsValue::from(v.frames as u32));
        set("names", strings(v.names));
        set("parents", js_sys::Int32Array::from(v.parents).into());
        set(
            "markerBodies",
            js_sys::Int32Array::from(v.marker_bodies).into(),
        );
        // The ground reactions: count × feet × 6 (as `Results::grf`; empty where none are
        // applied), the feet as `Results::grfFeet`.
        set("grfFeet", strings(v.feet));
        set("grf", js_sys::Float32Array::from(&self.grf[..]).into());
        set("model", js_sys::Float32Array::from(&self.model[..]).into());
        set(
            "measured",
            js_sys::Float32Array::from(&self.measured[..]).into(),
        );
        set(
            "errors",
            js_sys::Float32Array::from(&self.errors[..]).into(),
        );
        set("filled", js_sys::Uint8Array::from(&self.filled[..]).into());
        set(
            "bodies",
            js_sys::Float32Array::from(&self.bodies[..]).into(),
        );
        // The joint angles and torques, as `Results::angles`/`torques` (count × columns); the
        // torques (and powers) at `massKg`, provisional where a pass at the platforms' mass
        // may follow.
        let angle_names = self.angle_rows.as_ref().map_or(&[][..], |r| r.names());
        set("angleNames", strings(angle_names));
        set(
            "angles",
            js_sys::Float32Array::from(&self.angles[..]).into(),
        );
        set(
            "torqueNames",
            strings(&crate::export::torque_names(v.scaled_model)),
        );
        set(
            "torques",
            js_sys::Float32Array::from(&self.torques[..]).into(),
        );
        // The joints' powers Γᵀ q̇, as `Results::powers` (count × joints, W).
        let power_names: Vec<String> = self.power_joints.iter().map(|(n, _)| n.clone()).collect();
        set("powerNames", strings(&power_names));
        set(
            "powers",
            js_sys::Float32Array::from(&self.powers[..]).into(),
        );
        set("massKg", JsValue::from(v.mass_kg));
        set("provisional", JsValue::from(v.provisional));
        let _ = f.call1(&JsValue::NULL, &o);
        self.count = 0;
        self.angles.clear();
        self.torques.clear();
        self.powers.clear();
        self.model.clear();
        self.measured.clear();
        self.errors.clear();
        self.filled.clear();
        self.bodies.clear();
        self.grf.clear();
    }
}

/// Seconds from `performance.now()` (0 where there is none). The object and its function are
/// looked up once: the reconstruction reads the clock several times per control step, and each
/// lookup by name costs more than the call.
fn performance_now() -> impl Fn() -> f64 {
    let perf = js_sys::Reflect::get(&js_sys::global(), &JsValue::from_str("performance")).ok();
    let now: Option<js_sys::Function> = perf
        .as_ref()
        .and_then(|p| js_sys::Reflect::get(p, &JsValue::from_str("now")).ok())
        .and_then(|f| f.dyn_into().ok());
    move || match (&perf, &now) {
        (Some(p), Some(f)) => f
            .call0(p)
            .ok()
            .and_then(|v| v.as_f64())
            .map_or(0.0, |ms| ms / 1000.0),
        _ => 0.0,
    }
}

fn settings_json(s: &crate::reconstruct::Settings) -> String {
    serde_json::json!({
        "variant": s.variant,
        "sex": s.sex.map_or("auto".to_string(), |x| format!("{x:?}").to_lowercase()),
        "mass_kg": s.mass_kg,
        "height_m": s.height_m,
        "condition": s.condition,
        "control": s.control,
        "hierarchy": s.hierarchy,
        "substeps": s.substeps,
        "max_step_mm": s.max_step_mm,
        "appearance_blend_s": s.appearance_blend_s,
        "refine_markers": s.refine_markers,
        "spine": s.spine,
        "check_swaps": s.check_swaps,
        "extra_markers": s.extra_markers,
        "force_plates": s.force_plates,
        "mapping": s.mapping,
    })
    .to_string()
}

/// A finished reconstruction, read by the page as typed arrays (frame-major).
#[wasm_bindgen]
pub struct Results {
    r: crate::reconstruct::Reconstruction,
    settings_json: String,
    /// The trial as read (`results.c3d` is it with the results added).
    trial: crate::c3d::C3d,
}

#[wasm_bindgen]
impl Results {
    /// `summary.json`'s text.
    #[wasm_bindgen(js_name = summaryJson)]
    pub fn summary_json(&self) -> String {
        serde_json::to_string_pretty(&self.r.summary).unwrap_or_default()
    }
    /// Frames.
    pub fn frames(&self) -> usize {
        self.r.time.len()
    }
    /// Frame rate (Hz).
    pub fn rate(&self) -> f64 {
        self.r.rate
    }
    /// Time of each frame (s from the first).
    pub fn time(&self) -> js_sys::Float64Array {
        js_sys::Float64Array::from(&self.r.time[..])
    }
    /// Tracked markers' model names, in the order of the marker arrays.
    #[wasm_bindgen(js_name = markerNames)]
    pub fn marker_names(&self) -> Vec<String> {
        self.r
            .tracked
            .iter()
            .map(|&(m, _, _)| self.r.model.marker_name[m].clone())
            .collect()
    }
    /// Measured (conditioned) positions, frames × markers × 3 (m; NaN where missing).
    pub fn measured(&self) -> js_sys::Float32Array {
        let tr = &self.r.trajectories;
        let n = tr.count();
        let mut out = Vec::with_capacity(self.frames() * self.r.tracked.len() * 3);
        for f in 0..self.frames() {
            for &(_, p, _) in &self.r.tracked {
                let x = if tr.is_valid(f, p) {
                    tr.pos[f * n + p]
                } else {
                    [f64::NAN; 3]
                };
                out.extend(x.iter().map(|&v| v as f32));
            }
        }
        js_sys::Float32Array::from(&out[..])
    }
    /// Which samples of [`Results::measured`] the conditioning filled (a gap closed from the
    /// rigid neighbours or by a spline) rather than measured, frames × markers (1 filled, 0
    /// measured or missing). The summary's errors leave them out; the page draws them apart.
    pub fn filled(&self) -> js_sys::Uint8Array {
        let tr = &self.r.trajectories;
        let mut out = Vec::with_capacity(self.frames() * self.r.tracked.len());
        for f in 0..self.frames() {
            for &(_, p, _) in &self.r.tracked {
                out.push(u8::from(tr.is_filled(f, p)));
            }
        }
        js_sys::Uint8Array::from(&out[..])
    }
    /// Model marker positions of the tracked markers, frames × markers × 3 (m).
    pub fn model(&self) -> js_sys::Float32Array {
        let mut out = Vec::with_capacity(self.frames() * self.r.tracked.len() * 3);
        for f in 0..self.frames() {
            for &(m, _, _) in &self.r.tracked {
                let x = self.r.marker_pos[f]
                    .get(m)
                    .copied()
                    .unwrap_or([f64::NAN; 3]);
                out.extend(x.iter().map(|&v| v as f32));
            }
        }
        js_sys::Float32Array::from(&out[..])
    }
    /// Marker errors, frames × markers (mm; NaN where not measured).
    pub fn errors(&self) -> js_sys::Float32Array {
        let out: Vec<f32> = self
            .r
            .errors
            .iter()
            .flat_map(|e| e.iter().map(|&x| (x * 1000.0) as f32))
            .collect();
        js_sys::Float32Array::from(&out[..])
    }
    /// Joint coordinate names (OpenSim's), in the order of [`Results::angles`].
    #[wasm_bindgen(js_name = angleNames)]
    pub fn angle_names(&self) -> Vec<String> {
        crate::export::joint_angles(&self.r).0
    }
    /// Joint angles, frames × coordinates (deg; pelvis translations m).
    pub fn angles(&self) -> js_sys::Float32Array {
        let (_, rows) = crate::export::joint_angles(&self.r);
        let out: Vec<f32> = rows.iter().flatten().map(|&x| x as f32).collect();
        js_sys::Float32Array::from(&out[..])
    }
    /// Body origins (joint centres), frames × bodies × 3 (m).
    pub fn bodies(&self) -> js_sys::Float32Array {
        let out: Vec<f32> = self
            .r
            .bodies
            .iter()
            .flatten()
            .flatten()
            .map(|&x| x as f32)
            .collect();
        js_sys::Float32Array::from(&out[..])
    }
    /// Joint power names (`joint_powers.sto`'s columns), in the order of [`Results::powers`].
    #[wasm_bindgen(js_name = powerNames)]
    pub fn power_names(&self) -> Vec<String> {
        crate::export::power_names(&self.r.model)
            .into_iter()
            .map(|(n, _)| n)
            .collect()
    }
    /// Joint powers Γᵀ q̇, frames × joints (W).
    pub fn powers(&self) -> js_sys::Float32Array {
        let (_, rows) = crate::export::joint_powers(&self.r);
        let out: Vec<f32> = rows.iter().flatten().map(|&x| x as f32).collect();
        js_sys::Float32Array::from(&out[..])
    }
    /// The ground reactions applied, frames × feet × 6: the force (N) then its centre of
    /// pressure (m, NaN where the vertical force is under 20 N), lab axes; empty where no
    /// load was applied. The feet in the order of [`Results::grf_feet`].
    pub fn grf(&self) -> js_sys::Float32Array {
        let out: Vec<f32> = self
            .r
            .ground
            .loads
            .iter()
            .flatten()
            .flat_map(grf_row)
            .collect();
        js_sys::Float32Array::from(&out[..])
    }
    /// The foot bodies of [`Results::grf`], in its order.
    #[wasm_bindgen(js_name = grfFeet)]
    pub fn grf_feet(&self) -> Vec<String> {
        self.r.ground.foot_names(&self.r.model)
    }
    /// `skeleton.json` (body names and parents, tracked markers' bodies, up axis).
    pub fn skeleton(&self) -> String {
        crate::export::skeleton_json(&self.r)
    }
    /// Generalised force names (`.sto` columns), in the order of [`Results::torques`].
    #[wasm_bindgen(js_name = torqueNames)]
    pub fn torque_names(&self) -> Vec<String> {
        crate::export::torque_names(&self.r.model)
    }
    /// Joint torques, frames × DOF (N·m; the root's residual forces N then moments N·m).
    pub fn torques(&self) -> js_sys::Float32Array {
        let out: Vec<f32> = self.r.torque.iter().flatten().map(|&x| x as f32).collect();
        js_sys::Float32Array::from(&out[..])
    }
    /// The reconstruction's files, `{ name: text }`: summary.json, qpos.csv, qvel.csv,
    /// qacc.csv, qfrc_applied.csv, joint_angles.mot, joint_velocities.mot,
    /// joint_accelerations.mot, joint_torques.sto, joint_powers.sto, gait_cycles.csv (where
    /// the trial has strides), grf.mot and external_loads.xml (where ground reactions were
    /// applied), markers.trc, model.xml, settings.json, bodies.csv, skeleton.json — and
    /// `results.c3d`, a Uint8Array (the trial's C3D with the results as points).
    pub fn files(&self) -> Result<JsValue, JsError> {
        let o = js_sys::Object::new();
        for name in self.file_names() {
            let bytes = self.file_bytes(&name)?;
            let v: JsValue = if name.ends_with(".c3d") {
                js_sys::Uint8Array::from(&bytes[..]).into()
            } else {
                String::from_utf8(bytes).map_err(js_err)?.into()
            };
            js_sys::Reflect::set(&o, &JsValue::from_str(&name), &v)
                .map_err(|_| JsError::new("cannot build the files object"))?;
        }
        Ok(o.into())
    }

    /// The names of [`Results::files`], in order.
    #[wasm_bindgen(js_name = fileNames)]
    pub fn file_names(&self) -> Vec<String> {
        let mut names = vec![
            "summary.json",
            "qpos.csv",
            "qvel.csv",
            "qacc.csv",
            "qfrc_applied.csv",
            "joint_angles.mot",
            "joint_velocities.mot",
            "joint_accelerations.mot",
            "joint_torques.sto",
            "joint_powers.sto",
        ];
        if !self.r.summary.gait_cycles.is_empty() {
            names.push("gait_cycles.csv");
        }
        if !self.r.summary.ground_reactions.is_empty() {
            names.extend(["grf.mot", "external_loads.xml"]);
        }
        names.extend([
            "markers.trc",
            "model.xml",
            "settings.json",
            "bodies.csv",
            "skeleton.json",
            "results.c3d",
        ]);
        names.into_iter().map(String::from).collect()
    }

    /// One of [`Results::files`] packed for a zip: `{ method: 8, data, size, crc }`, `data`
    /// its bytes deflated (miniz_oxide, level 1: the fastest, about half the size of the
    /// numeric text), `size` and `crc` (CRC-32) the bytes' own. The page keeps the files so,
    /// and writes them into the bundle as they are (`www/zip.js`).
    #[wasm_bindgen(js_name = packedFile)]
    pub fn packed_file(&self, name: &str) -> Result<JsValue, JsError> {
        let bytes = self.file_bytes(name)?;
        let data = miniz_oxide::deflate::compress_to_vec(&bytes, 1);
        let o = js_sys::Object::new();
        let set = |k: &str, v: JsValue| {
            js_sys::Reflect::set(&o, &JsValue::from_str(k), &v)
                .map(|_| ())
                .map_err(|_| JsError::new("cannot build the packed file"))
        };
        set("method", JsValue::from(8))?;
        set("data", js_sys::Uint8Array::from(&data[..]).into())?;
        set("size", JsValue::from(bytes.len() as f64))?;
        set("crc", JsValue::from(crc32fast::hash(&bytes)))?;
        Ok(o.into())
    }
}

impl Results {
    /// The bytes of the file `name` of [`Results::file_names`].
    fn file_bytes(&self, name: &str) -> Result<Vec<u8>, JsError> {
        use crate::export;
        let r = &self.r;
        let mut b = Vec::new();
        let written = match name {
            "summary.json" => {
                b = self.summary_json().into_bytes();
                Ok(())
            }
            "qpos.csv" => export::write_qpos_csv(r, &mut b),
            "qvel.csv" => export::write_dof_csv(r, export::DofQuantity::Velocity, &mut b),
            "qacc.csv" => export::write_dof_csv(r, export::DofQuantity::Acceleration, &mut b),
            "qfrc_applied.csv" => export::write_dof_csv(r, export::DofQuantity::Force, &mut b),
            "joint_angles.mot" => export::write_mot(r, &mut b),
            "joint_velocities.mot" => export::write_rates_mot(r, false, &mut b),
            "joint_accelerations.mot" => export::write_rates_mot(r, true, &mut b),
            "joint_torques.sto" => export::write_sto(r, &mut b),
            "joint_powers.sto" => export::write_powers_sto(r, &mut b),
            "gait_cycles.csv" => export::write_gait_cycles_csv(r, &mut b),
            "grf.mot" => export::write_grf_mot(r, &mut b),
            "external_loads.xml" => export::write_external_loads_xml(r, &mut b),
            "markers.trc" => export::write_trc(r, "markers.trc", &mut b),
            "model.xml" => {
                b = crate::model::mjcf::to_mjcf(&r.model, r.trajectories.gravity).into_bytes();
                Ok(())
            }
            "settings.json" => {
                b = self.settings_json.clone().into_bytes();
                Ok(())
            }
            "bodies.csv" => export::write_bodies_csv(r, &mut b),
            "skeleton.json" => {
                b = export::skeleton_json(r).into_bytes();
                Ok(())
            }
            // The trial's own C3D with the results as points.
            "results.c3d" => {
                b = export::write_results_c3d(r, &self.trial)
                    .map_err(|e| JsError::new(&format!("results.c3d: {e}")))?;
                Ok(())
            }
            other => return Err(JsError::new(&format!("no export file named {other}"))),
        };
        written.map_err(|e| JsError::new(&format!("{name}: {e}")))?;
        Ok(b)
    }
}

pub mod view;
