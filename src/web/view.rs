//! The 3D view on the page's canvas: [`crate::render`] through wgpu, WebGPU where the
//! browser offers it and WebGL2 otherwise (chosen by `createView`, reported by `backend()`).
//! The page owns time and input; it hands this object the current frame's positions and the
//! camera gestures, and asks it to draw.

use crate::render::{pick, Camera, FrameData, Gpu, Instance, Options, Scene};
use glam::Vec3;
use wasm_bindgen::prelude::*;

/// The view of one canvas.
#[wasm_bindgen]
pub struct View {
    gpu: Gpu,
    surface: wgpu::Surface<'static>,
    config: wgpu::SurfaceConfiguration,
    camera: Camera,
    scene: Scene,
    backend: String,
    software: bool,
    options: Options,
    follow: bool,
    lost: std::sync::Arc<std::sync::atomic::AtomicBool>,
    parents: Vec<i32>,
    marker_bodies: Vec<i32>,
    bodies: Vec<[f32; 3]>,
    measured: Vec<[f32; 3]>,
    model: Vec<[f32; 3]>,
    errors: Vec<f32>,
    filled: Vec<u8>,
    plates: Vec<[f32; 3]>,
    forces: Vec<[f32; 3]>,
    selected: i32,
    hovered: i32,
    warm: bool,
}

fn err(what: &str, e: impl std::fmt::Display) -> JsError {
    JsError::new(&format!("{what}: {e}"))
}

/// Create the view on `canvas` (its current width × height in device pixels). Throws with
/// the reason when neither WebGPU nor WebGL2 can draw here.
#[wasm_bindgen(js_name = createView)]
pub async fn create_view(canvas: web_sys::HtmlCanvasElement) -> Result<View, JsError> {
    let (w, h) = (canvas.width().max(1), canvas.height().max(1));
    let instance = wgpu::util::new_instance_with_webgpu_detection(
        wgpu::InstanceDescriptor::new_without_display_handle(),
    )
    .await;
    let surface = instance
        .create_surface(wgpu::SurfaceTarget::Canvas(canvas))
        .map_err(|e| err("no WebGPU or WebGL2 surface on this canvas", e))?;
    let adapter = instance
        .request_adapter(&wgpu::RequestAdapterOptions {
            compatible_surface: Some(&surface),
            ..Default::default()
        })
        .await
        .map_err(|e| err("no graphics adapter (WebGPU or WebGL2)", e))?;
    let info = adapter.get_info();
    let backend = match info.backend {
        wgpu::Backend::BrowserWebGpu => "WebGPU".to_string(),
        wgpu::Backend::Gl => "WebGL2".to_string(),
        other => format!("{other:?}"),
    };
    // A CPU rasteriser (Chromium's SwiftShader, Mesa's llvmpipe): the browser may hide the
    // device type, so its name is looked at too.
    let software = info.device_type == wgpu::DeviceType::Cpu
        || [&info.name, &info.driver, &info.driver_info]
            .iter()
            .any(|s| {
                let s = s.to_lowercase();
                ["swiftshader", "llvmpipe", "lavapipe", "software"]
                    .iter()
                    .any(|k| s.contains(k))
            });
    let (device, queue) = adapter
        .request_device(&wgpu::DeviceDescriptor {
            label: Some("markerspace view"),
            required_limits: wgpu::Limits::downlevel_webgl2_defaults()
                .using_resolution(adapter.limits()),
            ..Default::default()
        })
        .await
        .map_err(|e| err("the graphics device could not start", e))?;
    let lost = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    {
        let lost = lost.clone();
        device.set_device_lost_callback(move |_, _| {
            lost.store(true, std::sync::atomic::Ordering::Relaxed)
        });
    }
    let config = surface
        .get_default_config(&adapter, w, h)
        .ok_or_else(|| JsError::new("the canvas cannot be drawn to by this adapter"))?;
    surface.configure(&device, &config);
    let samples = if adapter
        .get_texture_format_features(config.format)
        .flags
        .sample_count_supported(4)
    {
        4
    } else {
        1
    };
    let gpu = Gpu::new(device, queue, config.format, samples, w, h);
    Ok(View {
        gpu,
        surface,
        config,
        camera: Camera {
            aspect: w as f32 / h as f32,
            ..Camera::default()
        },
        scene: Scene::default(),
        backend,
        software,
        options: Options::default(),
        follow: false,
        lost,
        parents: Vec::new(),
        marker_bodies: Vec::new(),
        bodies: Vec::new(),
        measured: Vec::new(),
        model: Vec::new(),
        errors: Vec::new(),
        filled: Vec::new(),
        plates: Vec::new(),
        forces: Vec::new(),
        selected: -1,
        hovered: -1,
        warm: false,
    })
}

fn triples(src: &[f32], out: &mut Vec<[f32; 3]>) {
    out.clear();
    out.extend(src.chunks_exact(3).map(|c| [c[0], c[1], c[2]]));
}

#[wasm_bindgen]
impl View {
    /// `WebGPU` or `WebGL2`.
    pub fn backend(&self) -> String {
        self.backend.clone()
    }

    /// Whether the adapter is a CPU rasteriser (each frame then costs a CPU core's time).
    pub fn software(&self) -> bool {
        self.software
    }

    /// Samples per pixel (4 with MSAA).
    pub fn samples(&self) -> u32 {
        self.gpu.samples()
    }

    /// Whether the graphics device was lost (the page then creates a new view).
    pub fn lost(&self) -> bool {
        self.lost.load(std::sync::atomic::Ordering::Relaxed)
    }

    /// The skeleton: parent per body (−1 for the root) and the body of each tracked marker.
    #[wasm_bindgen(js_name = setSkeleton)]
    pub fn set_skeleton(&mut self, parents: Vec<i32>, marker_bodies: Vec<i32>) {
        self.parents = parents;
        self.marker_bodies = marker_bodies;
    }

    /// The page's theme: dark draws on a dark background.
    #[wasm_bindgen(js_name = setDark)]
    pub fn set_dark(&mut self, dark: bool) {
        self.gpu.background = if dark {
            crate::render::colours::BACKGROUND_DARK
        } else {
            crate::render::colours::BACKGROUND
        };
    }

    /// The lab's up axis.
    #[wasm_bindgen(js_name = setUp)]
    pub fn set_up(&mut self, x: f32, y: f32, z: f32) {
        let up = Vec3::new(x, y, z);
        if up.is_finite() && up.length() > 0.1 {
            self.camera.up = up.normalize();
        }
    }

    /// One frame: body origins (bodies × 3), measured and model markers (markers × 3, m),
    /// errors (mm) and which measured samples are fills (markers; empty: none). Copied into
    /// arrays kept between frames.
    #[wasm_bindgen(js_name = setFrame)]
    pub fn set_frame(
        &mut self,
        bodies: &[f32],
        measured: &[f32],
        model: &[f32],
        errors: &[f32],
        filled: &[u8],
    ) {
        triples(bodies, &mut self.bodies);
        triples(measured, &mut self.measured);
        triples(model, &mut self.model);
        self.errors.clear();
        self.errors.extend_from_slice(errors);
        self.filled.clear();
        self.filled.extend_from_slice(filled);
        if self.follow {
            if let Some(p) = self.bodies.first().map(|p| Vec3::from(*p)) {
                self.camera.follow(p);
            }
        }
    }

    /// The force platforms' outlines: four surface corners each (plates × 4 × 3, m).
    #[wasm_bindgen(js_name = setPlates)]
    pub fn set_plates(&mut self, corners: &[f32]) {
        triples(corners, &mut self.plates);
    }

    /// This frame's ground reactions: per foot the force (N) then its centre of pressure
    /// (m) (feet × 6; NaN or under 20 N: not drawn). Empty: none.
    #[wasm_bindgen(js_name = setForces)]
    pub fn set_forces(&mut self, grf: &[f32]) {
        self.forces.clear();
        for c in grf.chunks_exact(6) {
            self.forces.push([c[3], c[4], c[5]]);
            self.forces.push([c[0], c[1], c[2]]);
        }
    }

    /// Selected and hovered markers (−1: none).
    #[wasm_bindgen(js_name = setSelection)]
    pub fn set_selection(&mut self, selected: i32, hovered: i32) {
        self.selected = selected;
        self.hovered = hovered;
    }

    /// Drawing options.
    #[wasm_bindgen(js_name = setOptions)]
    pub fn set_options(
        &mut self,
        error_lines: bool,
        colour_by_error: bool,
        follow_pelvis: bool,
        forces: bool,
    ) {
        self.options = Options {
            error_lines,
            colour_by_error,
            forces,
        };
        self.follow = follow_pelvis;
    }

    /// Orbit by a drag of (dx, dy) in fractions of the canvas height.
    pub fn orbit(&mut self, dx: f32, dy: f32) {
        self.camera.orbit(dx, dy);
    }

    /// Pan by (dx, dy) in fractions of the canvas height.
    pub fn pan(&mut self, dx: f32, dy: f32) {
        self.camera.pan(dx, dy);
    }

    /// Zoom: distance × factor.
    pub fn zoom(&mut self, factor: f32) {
        self.camera.zoom(factor);
    }

    /// `front`, `side` or `top`.
    pub fn preset(&mut self, name: &str) {
        self.camera.preset(name);
    }

    /// Frame the current markers.
    pub fn fit(&mut self) {
        let pts = self
            .model
            .iter()
            .chain(&self.measured)
            .map(|p| Vec3::from(*p));
        self.camera.fit(pts);
    }

    /// The canvas was resized to `width` × `height` device pixels.
    pub fn resize(&mut self, width: u32, height: u32) {
        let (w, h) = (width.clamp(1, 8192), height.clamp(1, 8192));
        self.config.width = w;
        self.config.height = h;
        self.surface.configure(&self.gpu.device, &self.config);
        self.gpu.resize(w, h);
        self.camera.aspect = w as f32 / h as f32;
    }

    /// Draw the current frame. Returns false when there was nothing to draw to this time (the
    /// surface was outdated or lost: it is reconfigured for the next call).
    pub fn render(&mut self) -> bool {
        let frame = FrameData {
            bodies: &self.bodies,
            parents: &self.parents,
            marker_bodies: &self.marker_bodies,
            measured: &self.measured,
            model: &self.model,
            errors_mm: &self.errors,
            filled: &self.filled,
            selected: self.selected,
            hovered: self.hovered,
            plates: &self.plates,
            forces: &self.forces,
        };
        self.scene.build(&frame, &self.options, &self.camera);
        // The first draw also draws one mesh instance scaled to nothing (no pixel shows):
        // drivers, and CPU rasterisers above all, compile a pipeline's shaders when it first
        // draws, which with SwiftShader blocks the page for ~100 ms. Without it, that pause
        // would come at a run's first frames, while the plots are being made.
        if !self.warm {
            self.warm = true;
            if self.scene.spheres.is_empty() {
                self.scene.spheres.push(Instance {
                    model: [[0.0; 4]; 4],
                    colour: [0.0; 4],
                });
            }
        }
        let texture = match self.surface.get_current_texture() {
            wgpu::CurrentSurfaceTexture::Success(t)
            | wgpu::CurrentSurfaceTexture::Suboptimal(t) => t,
            _ => {
                self.surface.configure(&self.gpu.device, &self.config);
                return false;
            }
        };
        let view = texture
            .texture
            .create_view(&wgpu::TextureViewDescriptor::default());
        self.gpu.draw(&view, &self.camera, &self.scene);
        self.gpu.queue.present(texture);
        true
    }

    /// The tracked marker under canvas pixel (x, y), or −1.
    pub fn pick(&self, x: f32, y: f32) -> i32 {
        let (w, h) = (self.config.width as f32, self.config.height as f32);
        let frame = FrameData {
            bodies: &self.bodies,
            parents: &self.parents,
            marker_bodies: &self.marker_bodies,
            measured: &self.measured,
            model: &self.model,
            errors_mm: &self.errors,
            filled: &self.filled,
            selected: -1,
            hovered: -1,
            plates: &[],
            forces: &[],
        };
        pick(&self.camera, 2.0 * x / w - 1.0, 1.0 - 2.0 * y / h, &frame)
    }

    /// Canvas pixel position of tracked marker `k` (its model position; measured if none),
    /// or an empty array when it is not in view.
    #[wasm_bindgen(js_name = markerOnScreen)]
    pub fn marker_on_screen(&self, k: usize) -> Vec<f32> {
        let p = self
            .model
            .get(k)
            .filter(|p| Vec3::from(**p).is_finite())
            .or_else(|| self.measured.get(k));
        let Some(p) = p else { return Vec::new() };
        let (w, h) = (self.config.width as f32, self.config.height as f32);
        match self.camera.project(Vec3::from(*p)) {
            Some((x, y)) if x.abs() <= 1.0 && y.abs() <= 1.0 => {
                vec![(x + 1.0) * 0.5 * w, (1.0 - y) * 0.5 * h]
            }
            _ => Vec::new(),
        }
    }
}
