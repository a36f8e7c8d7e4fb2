//! The 3D view: camera, picking and projection on the CPU, and the renderer drawn off-screen
//! natively with wgpu (Vulkan; on CI Mesa's lavapipe, installed by `scripts/setup.sh`), read
//! back and checked: the skeleton and both marker colours where they must be. Without any
//! adapter the GPU test says so and the browser test (`tests/e2e/view.test.mjs`) still runs.
#![cfg(not(target_arch = "wasm32"))]

use glam::Vec3;
use markerspace::dynamics::{self, Data};
use markerspace::model::default::{generic, Subject, Variant};
use markerspace::model::Model;
use markerspace::render::{pick, Camera, FrameData, Gpu, Options, Scene};

struct Pose {
    bodies: Vec<[f32; 3]>,
    parents: Vec<i32>,
    marker_bodies: Vec<i32>,
    measured: Vec<[f32; 3]>,
    model: Vec<[f32; 3]>,
    errors: Vec<f32>,
}

/// The default model standing at the origin, measured markers 5 mm beside the model's.
fn pose() -> Pose {
    let m = Model::build(&generic(Variant::Default, &Subject::default())).unwrap();
    let mut d = Data::new(&m);
    d.qpos.copy_from_slice(&m.neutral_qpos());
    // Stand up: the model's Y (superior) along the lab's Z.
    let h = std::f64::consts::FRAC_PI_4;
    d.qpos[3..7].copy_from_slice(&[h.cos(), h.sin(), 0.0, 0.0]);
    d.qpos[2] = 0.95;
    dynamics::kinematics(&m, &mut d);
    let f = |v: &nalgebra::Vector3<f64>| [v.x as f32, v.y as f32, v.z as f32];
    let model: Vec<[f32; 3]> = d.marker_pos.iter().map(f).collect();
    Pose {
        bodies: d.xpos.iter().map(f).collect(),
        parents: m
            .body_parent
            .iter()
            .map(|p| p.map_or(-1, |x| x as i32))
            .collect(),
        marker_bodies: m.marker_body.iter().map(|&b| b as i32).collect(),
        measured: model.iter().map(|p| [p[0] + 0.005, p[1], p[2]]).collect(),
        errors: vec![5.0; model.len()],
        model,
    }
}

fn frame(p: &Pose) -> FrameData<'_> {
    FrameData {
        bodies: &p.bodies,
        parents: &p.parents,
        marker_bodies: &p.marker_bodies,
        measured: &p.measured,
        model: &p.model,
        errors_mm: &p.errors,
        filled: &[],
        selected: -1,
        hovered: -1,
        plates: &[],
        forces: &[],
    }
}

fn fitted(p: &Pose, aspect: f32) -> Camera {
    let mut c = Camera {
        aspect,
        ..Camera::default()
    };
    c.fit(p.model.iter().map(|x| Vec3::from(*x)));
    c
}

#[test]
fn fit_shows_every_marker_and_picking_finds_the_one_under_the_pointer() {
    let p = pose();
    for preset in ["front", "side", "top"] {
        let mut c = fitted(&p, 1.6);
        c.preset(preset);
        for (k, x) in p.model.iter().enumerate() {
            let (sx, sy) = c.project(Vec3::from(*x)).expect("in front of the camera");
            assert!(
                sx.abs() < 1.0 && sy.abs() < 1.0,
                "{preset}: marker {k} at ({sx}, {sy})"
            );
        }
    }
    let c = fitted(&p, 1.6);
    let lasi = 0; // the first model marker
    let (sx, sy) = c.project(Vec3::from(p.model[lasi])).unwrap();
    let hit = pick(&c, sx, sy, &frame(&p));
    assert!(hit >= 0, "a click on a marker picks one");
    let hx = Vec3::from(p.model[hit as usize]);
    assert!(
        (hx - Vec3::from(p.model[lasi])).length() < 0.05,
        "picked marker {hit} is far from the one clicked"
    );
    assert_eq!(
        pick(&c, 0.99, 0.99, &frame(&p)),
        -1,
        "a click on empty space picks none"
    );
}

#[test]
fn orbit_pan_zoom_move_the_camera_as_asked() {
    let mut c = Camera::default();
    let d0 = c.distance;
    c.zoom(0.5);
    assert!((c.distance - d0 * 0.5).abs() < 1e-5);
    c.zoom(f32::NAN);
    assert!(
        (c.distance - d0 * 0.5).abs() < 1e-5,
        "a NaN zoom is ignored"
    );
    let t0 = c.target;
    c.pan(0.1, 0.0);
    assert!((c.target - t0).length() > 0.01);
    let e0 = c.eye();
    c.orbit(0.1, 0.0);
    assert!((c.eye() - e0).length() > 0.01);
    assert!(
        ((c.eye() - c.target).length() - c.distance).abs() < 1e-4,
        "orbit keeps the distance"
    );
    c.orbit(0.0, 10.0);
    assert!(c.pitch <= 1.5, "no flipping over the pole");
}

/// A ground reaction is drawn as an arrow from its centre of pressure along the force, 1 m
/// per kN, with the plates' outlines; one under 20 N, one with no centre of pressure, or
/// with the option off, is not.
#[test]
fn ground_reactions_are_drawn_as_arrows_from_the_centre_of_pressure() {
    let p = pose();
    let plate = [
        [0.0, 0.0, 0.0],
        [0.5, 0.0, 0.0],
        [0.5, 0.6, 0.0],
        [0.0, 0.6, 0.0],
    ];
    let forces = [
        [0.2, 0.3, 0.0],
        [-50.0, 10.0, 700.0],
        [0.2, 0.3, 0.0],
        [0.0, 0.0, 15.0],
        [f32::NAN, 0.0, 0.0],
        [0.0, 0.0, 500.0],
    ];
    let build = |options: Options| {
        let mut f = frame(&p);
        f.plates = &plate;
        f.forces = &forces;
        let mut scene = Scene::default();
        scene.build(&f, &options, &Camera::default());
        scene
    };
    let plain = {
        let mut scene = Scene::default();
        scene.build(&frame(&p), &Options::default(), &Camera::default());
        scene
    };
    let on = build(Options::default());
    assert_eq!(on.cylinders.len(), plain.cylinders.len() + 1, "one arrow");
    assert_eq!(
        on.lines.len(),
        plain.lines.len() + 8,
        "the plate's four edges"
    );
    let arrow = on.cylinders.last().unwrap();
    let base = Vec3::from_slice(&arrow.model[3][..3]);
    let along = Vec3::from_slice(&arrow.model[2][..3]);
    assert!((base - Vec3::new(0.2, 0.3, 0.0)).length() < 1e-6, "{base}");
    let want = Vec3::new(-50.0, 10.0, 700.0) * 1e-3;
    assert!((along - want).length() < 1e-5, "{along} against {want}");
    let off = build(Options {
        forces: false,
        ..Options::default()
    });
    assert_eq!(off.cylinders.len(), plain.cylinders.len());
    assert_eq!(off.lines.len(), plain.lines.len());
}

/// Following the pelvis moves the view along the floor and keeps its height; the grid is
/// laid around the view's target on the lab's 0.5 m lines, so a subject who walks 10 m
/// still walks on it.
#[test]
fn following_keeps_the_height_and_the_grid_goes_where_the_view_is() {
    let mut c = Camera::default();
    let h0 = c.target.z;
    c.follow(Vec3::new(7.3, -2.1, 0.93));
    assert_eq!(c.target, Vec3::new(7.3, -2.1, h0));
    c.follow(Vec3::new(f32::NAN, 0.0, 0.0));
    assert_eq!(
        c.target,
        Vec3::new(7.3, -2.1, h0),
        "a NaN pelvis is ignored"
    );
    // Y up (a lab whose vertical is its second axis): the height is y.
    let mut y_up = Camera {
        up: Vec3::Y,
        target: Vec3::new(0.0, 1.0, 0.0),
        ..Camera::default()
    };
    y_up.follow(Vec3::new(3.0, 0.9, -4.0));
    assert_eq!(y_up.target, Vec3::new(3.0, 1.0, -4.0));

    let extent = |lines: &[markerspace::render::LineVertex], axis: usize| {
        let grey = lines
            .iter()
            .filter(|v| v.colour[0] > 0.5 && v.colour[1] > 0.5);
        grey.fold((f32::MAX, f32::MIN), |(lo, hi), v| {
            (lo.min(v.position[axis]), hi.max(v.position[axis]))
        })
    };
    let mut lines = Vec::new();
    markerspace::render::grid_lines(Vec3::Z, Vec3::new(7.3, -2.1, 1.0), 4.0, &mut lines);
    let (x, y) = (extent(&lines, 0), extent(&lines, 1));
    // Around (7.5, −2.0), the nearest lattice point, 6 m either way for a camera 4 m off.
    assert_eq!(x, (1.5, 13.5));
    assert_eq!(y, (-8.0, 4.0));
    let grey: Vec<_> = lines
        .iter()
        .filter(|v| v.colour[0] > 0.5 && v.colour[1] > 0.5)
        .collect();
    assert!(grey.iter().all(|v| v.position[2] == 0.0), "on the floor");
    assert!(
        grey.iter()
            .all(|v| v.position.iter().all(|x| (x / 0.5).fract() == 0.0)),
        "on the 0.5 m lines"
    );
    // A camera far back sees a wider grid, bounded; a hostile target does not break it.
    lines.clear();
    markerspace::render::grid_lines(Vec3::Z, Vec3::ZERO, 1e6, &mut lines);
    assert_eq!(extent(&lines, 0), (-20.0, 20.0));
    lines.clear();
    markerspace::render::grid_lines(Vec3::Z, Vec3::splat(f32::NAN), f32::NAN, &mut lines);
    assert_eq!(extent(&lines, 0), (-3.0, 3.0));
}

#[test]
fn the_renderer_draws_the_skeleton_and_both_marker_colours_off_screen() {
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle());
    let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
        power_preference: wgpu::PowerPreference::LowPower,
        force_fallback_adapter: false,
        compatible_surface: None,
        ..Default::default()
    }));
    let Ok(adapter) = adapter else {
        eprintln!("no wgpu adapter on this machine (is mesa-vulkan-drivers installed?): the off-screen render test did not run");
        return;
    };
    eprintln!("render test on {:?}", adapter.get_info());
    let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
        label: Some("render test"),
        required_limits:
            wgpu::Limits::downlevel_webgl2_defaults().using_resolution(adapter.limits()),
        ..Default::default()
    }))
    .expect("device");
    let (w, h) = (320u32, 240u32);
    let format = wgpu::TextureFormat::Rgba8UnormSrgb;
    let samples = if adapter
        .get_texture_format_features(format)
        .flags
        .sample_count_supported(4)
    {
        4
    } else {
        1
    };
    let gpu = Gpu::new(device, queue, format, samples, w, h);
    let target = gpu.device.create_texture(&wgpu::TextureDescriptor {
        label: Some("target"),
        size: wgpu::Extent3d {
            width: w,
            height: h,
            depth_or_array_layers: 1,
        },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format,
        usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
        view_formats: &[],
    });
    let p = pose();
    let mut camera = fitted(&p, w as f32 / h as f32);
    camera.preset("front");
    let mut scene = Scene::default();
    scene.build(&frame(&p), &Options::default(), &camera);
    gpu.draw(&target.create_view(&Default::default()), &camera, &scene);
    let read = gpu.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("read back"),
        size: (w * h * 4) as u64,
        usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
        mapped_at_creation: false,
    });
    let mut enc = gpu.device.create_command_encoder(&Default::default());
    enc.copy_texture_to_buffer(
        target.as_image_copy(),
        wgpu::TexelCopyBufferInfo {
            buffer: &read,
            layout: wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(w * 4),
                rows_per_image: Some(h),
            },
        },
        wgpu::Extent3d {
            width: w,
            height: h,
            depth_or_array_layers: 1,
        },
    );
    gpu.queue.submit([enc.finish()]);
    read.slice(..)
        .map_async(wgpu::MapMode::Read, |r| r.expect("map"));
    gpu.device
        .poll(wgpu::PollType::wait_indefinitely())
        .expect("poll");
    let px = read.slice(..).get_mapped_range().expect("mapped").to_vec();
    let at = |x: u32, y: u32| {
        let i = ((y * w + x) * 4) as usize;
        [px[i] as i32, px[i + 1] as i32, px[i + 2] as i32]
    };
    let bg = at(2, 2);
    let (mut drawn, mut blue, mut green, mut centre) = (0, 0, 0, 0);
    for y in 0..h {
        for x in 0..w {
            let c = at(x, y);
            let diff = (c[0] - bg[0]).abs() + (c[1] - bg[1]).abs() + (c[2] - bg[2]).abs();
            if diff > 40 {
                drawn += 1;
                if (x as i32 - w as i32 / 2).abs() < 40 && (y as i32 - h as i32 / 2).abs() < 60 {
                    centre += 1;
                }
            }
            if c[2] > c[0] + 60 && c[2] > c[1] + 30 {
                blue += 1;
            }
            if c[1] > c[0] + 30 && c[1] > c[2] + 30 {
                green += 1;
            }
        }
    }
    let _ = std::fs::create_dir_all("target/e2e");
    write_ppm("target/e2e/render-native.ppm", w, h, &px);
    eprintln!("{samples}× MSAA; drawn {drawn} px, centre {centre}, measured-blue {blue}, model-green {green}; image: target/e2e/render-native.ppm");
    assert!(
        drawn > (w * h / 50) as usize,
        "only {drawn} pixels differ from the background"
    );
    assert!(
        centre > 400,
        "the skeleton is not in the middle of the view ({centre} px)"
    );
    assert!(blue > 20, "measured markers (blue) not found ({blue} px)");
    assert!(
        green > 20,
        "model markers (green: error < 10 mm) not found ({green} px)"
    );
}

fn write_ppm(path: &str, w: u32, h: u32, rgba: &[u8]) {
    let mut out = format!("P6\n{w} {h}\n255\n").into_bytes();
    for c in rgba.chunks_exact(4) {
        out.extend_from_slice(&c[..3]);
    }
    let _ = std::fs::write(path, out);
}

/// A marker whose "measured" sample is the conditioning's fill is drawn paler and smaller
/// than a measured one, the others as before.
#[test]
fn a_filled_sample_is_drawn_paler_than_a_measured_one() {
    let p = pose();
    let n = p.measured.len();
    let mut filled = vec![0u8; n];
    filled[0] = 1;
    let colour_radius = |flags: &[u8]| {
        let mut f = frame(&p);
        f.filled = flags;
        let mut scene = Scene::default();
        scene.build(&f, &Options::default(), &Camera::default());
        // The measured marker's sphere sits at its position.
        let at = Vec3::from(p.measured[0]);
        let s = scene
            .spheres
            .iter()
            .find(|s| (Vec3::from_slice(&s.model[3][..3]) - at).length() < 1e-6)
            .expect("the measured marker's sphere");
        (s.colour, s.model[0][0])
    };
    let (measured, r0) = colour_radius(&[]);
    let (fill, r1) = colour_radius(&filled);
    assert_eq!(
        measured,
        markerspace::render::linear(markerspace::render::colours::MEASURED)
    );
    assert_eq!(
        fill,
        markerspace::render::linear(markerspace::render::colours::FILLED)
    );
    assert!(r1 < r0, "{r1} vs {r0}");
}
