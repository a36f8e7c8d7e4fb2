//! The 3D view, on wgpu: the scaled skeleton (a capsule per segment between joint centres,
//! a sphere per joint), measured and model markers as instanced spheres in two colours (the
//! model's optionally coloured by error against 10/20/40 mm), error lines between each pair, a
//! ground grid with the lab axes, hemisphere + key lighting, MSAA where the target allows.
//! WGSL in `shaders/scene.wgsl`.
//!
//! The scene is built on the CPU into preallocated instance and line arrays (`Scene`), which
//! [`Gpu::draw`] uploads into GPU buffers created once: nothing on the GPU is allocated per
//! frame. Camera, picking and projection are plain math here, so they are testable without a
//! GPU; `web` binds all of it to the page's canvas (WebGPU, else WebGL2), and
//! `tests/render.rs` draws it off-screen natively.

use glam::{Mat4, Quat, Vec3, Vec4};

/// Instances drawn at most per frame (spheres and cylinders together).
pub const MAX_INSTANCES: usize = 2048;
/// Line vertices drawn at most per frame (grid, axes, error lines).
pub const MAX_LINE_VERTICES: usize = 8192;
/// Drawn marker radius (m).
pub const MARKER_DRAW_RADIUS: f32 = 0.011;
/// Radius within which a click selects a marker (m).
pub const MARKER_PICK_RADIUS: f32 = 0.03;

/// One mesh instance: a column-major model matrix and a linear-light colour.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct Instance {
    /// Model matrix (columns).
    pub model: [[f32; 4]; 4],
    /// Colour (linear RGB, alpha).
    pub colour: [f32; 4],
}

/// One line vertex.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct LineVertex {
    /// Position (world, m).
    pub position: [f32; 3],
    /// Colour (linear RGB, alpha).
    pub colour: [f32; 4],
}

/// What one frame shows. Marker arrays are per tracked marker; NaN coordinates are skipped.
#[derive(Debug, Clone, Copy)]
pub struct FrameData<'a> {
    /// Body origins (joint centres), world (m).
    pub bodies: &'a [[f32; 3]],
    /// Parent body per body (−1 for the root).
    pub parents: &'a [i32],
    /// Body each tracked marker sits on.
    pub marker_bodies: &'a [i32],
    /// Measured markers (m).
    pub measured: &'a [[f32; 3]],
    /// Model markers (m).
    pub model: &'a [[f32; 3]],
    /// Errors (mm; NaN where not measured).
    pub errors_mm: &'a [f32],
    /// Per tracked marker, non-zero where this frame's "measured" sample is the
    /// conditioning's fill (drawn paler); may be empty.
    pub filled: &'a [u8],
    /// Selected marker (−1: none), and the one under the pointer.
    pub selected: i32,
    /// See `selected`.
    pub hovered: i32,
    /// Force platforms: four surface corners each (m), in order round the outline; may be
    /// empty.
    pub plates: &'a [[f32; 3]],
    /// Ground reactions: pairs of (centre of pressure (m), force (N)); a pair whose centre
    /// is not finite or whose force is under [`MIN_FORCE_N`] is not drawn. May be empty.
    pub forces: &'a [[f32; 3]],
}

/// Ground reactions drawn: at least this force (N).
pub const MIN_FORCE_N: f32 = 20.0;
/// Ground reactions drawn: metres of arrow per newton (1 m per kN: a body weight of 700 N
/// is 0.7 m).
pub const FORCE_SCALE_M_PER_N: f32 = 1e-3;

/// Drawing options.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Options {
    /// Lines between each measured and model marker.
    pub error_lines: bool,
    /// Model markers coloured by error class instead of one colour.
    pub colour_by_error: bool,
    /// Ground reaction arrows (and the plates' outlines).
    pub forces: bool,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            error_lines: true,
            colour_by_error: true,
            forces: true,
        }
    }
}

/// sRGB (0–1) → linear light.
pub fn linear(c: [f32; 3]) -> [f32; 4] {
    let f = |x: f32| {
        if x <= 0.04045 {
            x / 12.92
        } else {
            ((x + 0.055) / 1.055).powf(2.4)
        }
    };
    [f(c[0]), f(c[1]), f(c[2]), 1.0]
}

/// The colours, sRGB: measured markers blue, model markers orange; error classes (model
/// markers when coloured by error) green / yellow / orange / red, as in the marker table.
pub mod colours {
    /// Measured markers.
    pub const MEASURED: [f32; 3] = [0.16, 0.45, 0.95];
    /// A filled sample where a measured marker would be (paler: not a measurement).
    pub const FILLED: [f32; 3] = [0.62, 0.74, 0.95];
    /// Model markers (one colour).
    pub const MODEL: [f32; 3] = [1.0, 0.55, 0.1];
    /// Error classes: < 10, < 20, < 40, ≥ 40 mm.
    pub const ERROR: [[f32; 3]; 4] = [
        [0.18, 0.7, 0.3],
        [0.95, 0.8, 0.15],
        [0.98, 0.5, 0.1],
        [0.85, 0.12, 0.15],
    ];
    /// Selected marker.
    pub const SELECTED: [f32; 3] = [1.0, 0.95, 0.2];
    /// Bones and joints.
    pub const BONE: [f32; 3] = [0.86, 0.84, 0.8];
    /// Joints.
    pub const JOINT: [f32; 3] = [0.55, 0.58, 0.64];
    /// Background.
    pub const BACKGROUND: [f32; 3] = [0.93, 0.94, 0.96];
    /// Background in the page's dark theme.
    pub const BACKGROUND_DARK: [f32; 3] = [0.1, 0.11, 0.125];
    /// Ground reaction arrows.
    pub const FORCE: [f32; 3] = [0.62, 0.2, 0.78];
    /// Force platforms' outlines.
    pub const PLATE: [f32; 3] = [0.42, 0.48, 0.6];
}

/// Error class of an error in mm (0: < 10, 1: < 20, 2: < 40, 3: worse).
pub fn error_class(mm: f32) -> usize {
    if mm < 10.0 {
        0
    } else if mm < 20.0 {
        1
    } else if mm < 40.0 {
        2
    } else {
        3
    }
}

/// An orbit camera about `target`, with the lab's up axis up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// Point looked at (m).
    pub target: Vec3,
    /// Distance from the target (m).
    pub distance: f32,
    /// Heading about the up axis (rad).
    pub yaw: f32,
    /// Elevation above the horizontal plane (rad).
    pub pitch: f32,
    /// The lab's up axis (unit).
    pub up: Vec3,
    /// Vertical field of view (rad).
    pub fov_y: f32,
    /// Width / height.
    pub aspect: f32,
}

impl Default for Camera {
    fn default() -> Self {
        Camera {
            target: Vec3::new(0.0, 0.0, 1.0),
            distance: 4.0,
            yaw: 0.6,
            pitch: 0.25,
            up: Vec3::Z,
            fov_y: 40f32.to_radians(),
            aspect: 1.5,
        }
    }
}

impl Camera {
    /// Two horizontal unit vectors completing the up axis (a right-handed frame a, b, up).
    fn horizontal(&self) -> (Vec3, Vec3) {
        let up = self.up.normalize_or(Vec3::Z);
        let seed = if up.x.abs() < 0.9 { Vec3::X } else { Vec3::Y };
        let a = (seed - up * seed.dot(up)).normalize();
        (a, up.cross(a))
    }

    /// The eye position.
    pub fn eye(&self) -> Vec3 {
        let (a, b) = self.horizontal();
        let up = self.up.normalize_or(Vec3::Z);
        let dir =
            (a * self.yaw.cos() + b * self.yaw.sin()) * self.pitch.cos() + up * self.pitch.sin();
        self.target + dir * self.distance
    }

    /// Projection × view (wgpu clip space, depth 0–1).
    pub fn view_proj(&self) -> Mat4 {
        let view = glam::camera::rh::view::look_at_mat4(
            self.eye(),
            self.target,
            self.up.normalize_or(Vec3::Z),
        );
        let near = (self.distance * 0.01).max(0.01);
        let proj = glam::camera::rh::proj::directx::perspective(
            self.fov_y,
            self.aspect.max(0.1),
            near,
            self.distance * 20.0 + 10.0,
        );
        proj * view
    }

    /// Orbit by a drag of (dx, dy) in fractions of the view's height.
    pub fn orbit(&mut self, dx: f32, dy: f32) {
        self.yaw -= dx * std::f32::consts::PI;
        self.pitch = (self.pitch + dy * std::f32::consts::PI).clamp(-1.5, 1.5);
    }

    /// Pan by (dx, dy) in fractions of the view's height.
    pub fn pan(&mut self, dx: f32, dy: f32) {
        let eye = self.eye();
        let fwd = (self.target - eye).normalize_or(Vec3::X);
        let right = fwd.cross(self.up).normalize_or(Vec3::Y);
        let up = right.cross(fwd);
        let scale = 2.0 * self.distance * (self.fov_y / 2.0).tan();
        self.target += (-right * dx + up * dy) * scale;
    }

    /// Zoom: distance × `factor` (bounded).
    pub fn zoom(&mut self, factor: f32) {
        if factor.is_finite() && factor > 0.0 {
            self.distance = (self.distance * factor).clamp(0.2, 100.0);
        }
    }

    /// `front`, `side` or `top` (front looks along the lab's first horizontal axis).
    pub fn preset(&mut self, name: &str) {
        match name {
            "front" => {
                self.yaw = 0.0;
                self.pitch = 0.08;
            }
            "side" => {
                self.yaw = std::f32::consts::FRAC_PI_2;
                self.pitch = 0.08;
            }
            "top" => {
                self.yaw = 0.0;
                self.pitch = 1.5;
            }
            _ => {}
        }
    }

    /// Keep `p` (the pelvis) in the middle of the view across the floor: the target moves
    /// with it along the ground and keeps its height, so that the view does not bob with
    /// each step. A point that is not finite leaves the target where it is.
    pub fn follow(&mut self, p: Vec3) {
        if !p.is_finite() {
            return;
        }
        let up = self.up.normalize_or(Vec3::Z);
        self.target = p - up * p.dot(up) + up * self.target.dot(up);
    }

    /// Look at the points' bounding box from a distance that shows all of it.
    pub fn fit(&mut self, points: impl Iterator<Item = Vec3>) {
        let (mut lo, mut hi) = (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN));
        let mut any = false;
        for p in points.filter(|p| p.is_finite()) {
            lo = lo.min(p);
            hi = hi.max(p);
            any = true;
        }
        if !any {
            return;
        }
        self.target = (lo + hi) * 0.5;
        let radius = ((hi - lo).length() * 0.5).max(0.3);
        // The narrower of the vertical and horizontal half-angles, with a margin for the
        // toolbar over the view.
        let half_v = self.fov_y / 2.0;
        let half_h = (half_v.tan() * self.aspect.max(0.1)).atan();
        self.distance = (radius / half_v.min(half_h).sin() * 1.3).clamp(0.5, 100.0);
    }

    /// World point → normalised device coordinates (x, y in −1..1, y up), if in front.
    pub fn project(&self, p: Vec3) -> Option<(f32, f32)> {
        let c = self.view_proj() * Vec4::new(p.x, p.y, p.z, 1.0);
        (c.w > 1e-6).then(|| (c.x / c.w, c.y / c.w))
    }

    /// The ray through normalised device coordinates (x, y): (origin, unit direction).
    pub fn ray(&self, x: f32, y: f32) -> (Vec3, Vec3) {
        let inv = self.view_proj().inverse();
        let near = inv.project_point3(Vec3::new(x, y, 0.0));
        let far = inv.project_point3(Vec3::new(x, y, 1.0));
        (near, (far - near).normalize_or(Vec3::X))
    }
}

/// The tracked marker whose measured or model sphere the ray through (x, y) (normalised
/// device coordinates) meets first, or −1.
pub fn pick(camera: &Camera, x: f32, y: f32, frame: &FrameData<'_>) -> i32 {
    let (o, d) = camera.ray(x, y);
    let mut best = (f32::MAX, -1);
    for (k, p) in frame.measured.iter().zip(frame.model).enumerate() {
        for c in [p.0, p.1] {
            let c = Vec3::from(*c);
            if !c.is_finite() {
                continue;
            }
            let t = (c - o).dot(d);
            if t <= 0.0 {
                continue;
            }
            let miss = (o + d * t - c).length();
            if miss < MARKER_PICK_RADIUS && t < best.0 {
                best = (t, k as i32);
            }
        }
    }
    best.1
}

/// The CPU side of a frame: instances (spheres first, then cylinders) and lines, in vectors
/// reserved once.
#[derive(Debug, Clone)]
pub struct Scene {
    /// Sphere instances.
    pub spheres: Vec<Instance>,
    /// Cylinder instances (unit cylinder along +Z from 0 to 1).
    pub cylinders: Vec<Instance>,
    /// Line-list vertices.
    pub lines: Vec<LineVertex>,
}

impl Default for Scene {
    fn default() -> Self {
        Scene {
            spheres: Vec::with_capacity(MAX_INSTANCES),
            cylinders: Vec::with_capacity(MAX_INSTANCES),
            lines: Vec::with_capacity(MAX_LINE_VERTICES),
        }
    }
}

fn sphere(c: Vec3, r: f32, colour: [f32; 4]) -> Instance {
    Instance {
        model: Mat4::from_scale_rotation_translation(Vec3::splat(r), Quat::IDENTITY, c)
            .to_cols_array_2d(),
        colour,
    }
}

fn cylinder(a: Vec3, b: Vec3, r: f32, colour: [f32; 4]) -> Option<Instance> {
    let d = b - a;
    let len = d.length();
    if !(len > 1e-4 && len.is_finite()) {
        return None;
    }
    let rot = Quat::from_rotation_arc(Vec3::Z, d / len);
    Some(Instance {
        model: Mat4::from_scale_rotation_translation(Vec3::new(r, r, len), rot, a)
            .to_cols_array_2d(),
        colour,
    })
}

impl Scene {
    /// Rebuild for `frame` (the vectors keep their capacity; nothing is allocated once they
    /// have grown to the scene's size).
    pub fn build(&mut self, frame: &FrameData<'_>, options: &Options, camera: &Camera) {
        let up = camera.up;
        self.spheres.clear();
        self.cylinders.clear();
        self.lines.clear();
        let bone = linear(colours::BONE);
        let joint = linear(colours::JOINT);
        let nb = frame.bodies.len().min(frame.parents.len());
        // Segments between joint centres; leaves (no child) reach to their markers' centre.
        for b in 0..nb {
            let p = Vec3::from(frame.bodies[b]);
            if !p.is_finite() {
                continue;
            }
            self.spheres.push(sphere(p, 0.024, joint));
            let parent = frame.parents[b];
            if parent >= 0 && (parent as usize) < nb {
                let q = Vec3::from(frame.bodies[parent as usize]);
                let len = (p - q).length();
                if let Some(c) = cylinder(q, p, (0.11 * len).clamp(0.012, 0.045), bone) {
                    self.cylinders.push(c);
                }
            }
            let has_child = frame.parents[..nb].contains(&(b as i32));
            if !has_child {
                let (mut sum, mut n) = (Vec3::ZERO, 0);
                for (k, &mb) in frame.marker_bodies.iter().enumerate() {
                    if mb == b as i32 {
                        if let Some(m) = frame.model.get(k).map(|m| Vec3::from(*m)) {
                            if m.is_finite() {
                                sum += m;
                                n += 1;
                            }
                        }
                    }
                }
                if n > 0 {
                    let end = sum / n as f32;
                    let len = (end - p).length();
                    if len > 0.03 {
                        if let Some(c) = cylinder(p, end, (0.25 * len).clamp(0.012, 0.05), bone) {
                            self.cylinders.push(c);
                        }
                    }
                }
            }
        }
        // Markers.
        let measured = linear(colours::MEASURED);
        let filled = linear(colours::FILLED);
        let model_one = linear(colours::MODEL);
        let selected = linear(colours::SELECTED);
        let line = [0.25, 0.25, 0.3, 1.0];
        for (k, (m, x)) in frame.measured.iter().zip(frame.model).enumerate() {
            let (m, x) = (Vec3::from(*m), Vec3::from(*x));
            let e = frame.errors_mm.get(k).copied().unwrap_or(f32::NAN);
            let is_sel = k as i32 == frame.selected;
            let grow = if is_sel || k as i32 == frame.hovered {
                1.7
            } else {
                1.0
            };
            if m.is_finite() {
                let fill = frame.filled.get(k).is_some_and(|&f| f != 0);
                let (c, r) = match (is_sel, fill) {
                    (true, _) => (selected, 1.0),
                    (false, true) => (filled, 0.8),
                    (false, false) => (measured, 1.0),
                };
                self.spheres
                    .push(sphere(m, MARKER_DRAW_RADIUS * r * grow, c));
            }
            if x.is_finite() {
                let c = if is_sel {
                    selected
                } else if options.colour_by_error && e.is_finite() {
                    linear(colours::ERROR[error_class(e)])
                } else {
                    model_one
                };
                self.spheres
                    .push(sphere(x, MARKER_DRAW_RADIUS * 0.85 * grow, c));
            }
            if options.error_lines
                && m.is_finite()
                && x.is_finite()
                && self.lines.len() + 2 <= MAX_LINE_VERTICES
            {
                self.lines.push(LineVertex {
                    position: m.into(),
                    colour: line,
                });
                self.lines.push(LineVertex {
                    position: x.into(),
                    colour: line,
                });
            }
        }
        if options.forces {
            self.ground_reactions(frame, up);
        }
        self.spheres.truncate(MAX_INSTANCES);
        self.cylinders.truncate(MAX_INSTANCES);
        grid_lines(up, camera.target, camera.distance, &mut self.lines);
    }
}

impl Scene {
    /// The force platforms' outlines (just above the floor, over the grid) and each ground
    /// reaction as an arrow from its centre of pressure along the force,
    /// [`FORCE_SCALE_M_PER_N`] long, with its head a sphere.
    fn ground_reactions(&mut self, frame: &FrameData<'_>, up: Vec3) {
        let lift = up.normalize_or(Vec3::Z) * 0.003;
        let plate = linear(colours::PLATE);
        for c in frame.plates.chunks_exact(4) {
            let c: Vec<Vec3> = c.iter().map(|p| Vec3::from(*p) + lift).collect();
            if !c.iter().all(|p| p.is_finite()) {
                continue;
            }
            for i in 0..4 {
                if self.lines.len() + 2 > MAX_LINE_VERTICES {
                    break;
                }
                for p in [c[i], c[(i + 1) % 4]] {
                    self.lines.push(LineVertex {
                        position: p.into(),
                        colour: plate,
                    });
                }
            }
        }
        let colour = linear(colours::FORCE);
        for pair in frame.forces.chunks_exact(2) {
            let (p, f) = (Vec3::from(pair[0]), Vec3::from(pair[1]));
            if !(p.is_finite() && f.is_finite()) || f.length() < MIN_FORCE_N {
                continue;
            }
            let tip = p + f * FORCE_SCALE_M_PER_N;
            if let Some(c) = cylinder(p, tip, 0.012, colour) {
                self.cylinders.push(c);
                self.spheres.push(sphere(tip, 0.022, colour));
                self.spheres.push(sphere(p, 0.012, colour));
            }
        }
    }
}

/// The ground grid: lines every 0.5 m on the plane normal to `up` through the origin, over a
/// square around the point under `centre` (the camera's target), snapped to the lines so that
/// the grid stands still while the view follows a subject across the lab: at least 6 m a
/// side, wider as the camera draws back (`distance`, m), up to 40 m. Then the lab axes at the
/// origin (X red, Y green, Z blue, 0.5 m).
pub fn grid_lines(up: Vec3, centre: Vec3, distance: f32, out: &mut Vec<LineVertex>) {
    const STEP: f32 = 0.5;
    let up = up.normalize_or(Vec3::Z);
    let seed = if up.x.abs() < 0.9 { Vec3::X } else { Vec3::Y };
    let a = (seed - up * seed.dot(up)).normalize();
    let b = up.cross(a);
    let c = [0.62, 0.64, 0.68, 1.0];
    let snap = |v: f32| {
        if v.is_finite() {
            (v.clamp(-1e4, 1e4) / STEP).round() * STEP
        } else {
            0.0
        }
    };
    let (ca, cb) = (snap(centre.dot(a)), snap(centre.dot(b)));
    let lines = if distance.is_finite() {
        (distance * 1.5 / STEP).ceil().clamp(6.0, 40.0) as i32
    } else {
        6
    };
    let half = lines as f32 * STEP;
    let mut i = -lines;
    while i <= lines && out.len() + 4 <= MAX_LINE_VERTICES {
        let s = i as f32 * STEP;
        for (p, q) in [
            (
                a * (ca + s) + b * (cb - half),
                a * (ca + s) + b * (cb + half),
            ),
            (
                b * (cb + s) + a * (ca - half),
                b * (cb + s) + a * (ca + half),
            ),
        ] {
            out.push(LineVertex {
                position: p.into(),
                colour: c,
            });
            out.push(LineVertex {
                position: q.into(),
                colour: c,
            });
        }
        i += 1;
    }
    let lift = up * 0.002;
    for (axis, colour) in [
        (Vec3::X, [0.9, 0.1, 0.1, 1.0]),
        (Vec3::Y, [0.1, 0.7, 0.1, 1.0]),
        (Vec3::Z, [0.1, 0.2, 0.95, 1.0]),
    ] {
        if out.len() + 2 <= MAX_LINE_VERTICES {
            out.push(LineVertex {
                position: lift.into(),
                colour,
            });
            out.push(LineVertex {
                position: (lift + axis * 0.5).into(),
                colour,
            });
        }
    }
}

mod gpu;
pub use gpu::Gpu;
