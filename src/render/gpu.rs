//! The GPU half of the view: pipelines, meshes and buffers created once, then [`Gpu::draw`]
//! per frame (uploads into the existing buffers; the MSAA and depth targets are recreated
//! only on resize).

use super::{linear, Camera, Instance, LineVertex, Scene, MAX_INSTANCES, MAX_LINE_VERTICES};
use glam::Vec3;
use wgpu::util::DeviceExt;

#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Globals {
    view_proj: [[f32; 4]; 4],
    eye: [f32; 4],
    light: [f32; 4],
    up_gamma: [f32; 4],
}

#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct MeshVertex {
    position: [f32; 3],
    normal: [f32; 3],
}

struct Mesh {
    vertices: wgpu::Buffer,
    indices: wgpu::Buffer,
    count: u32,
}

/// Pipelines, meshes and buffers for one colour format and sample count.
pub struct Gpu {
    /// The device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    format: wgpu::TextureFormat,
    samples: u32,
    mesh_pipeline: wgpu::RenderPipeline,
    line_pipeline: wgpu::RenderPipeline,
    globals: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
    sphere: Mesh,
    cylinder: Mesh,
    instances: wgpu::Buffer,
    lines: wgpu::Buffer,
    msaa: Option<wgpu::TextureView>,
    depth: wgpu::TextureView,
    size: (u32, u32),
    /// The clear colour (sRGB, 0–1): [`super::colours::BACKGROUND`], or the page's dark
    /// theme's.
    pub background: [f32; 3],
}

const DEPTH: wgpu::TextureFormat = wgpu::TextureFormat::Depth24Plus;

fn sphere_mesh() -> (Vec<MeshVertex>, Vec<u16>) {
    let (lat, lon) = (10u16, 16u16);
    let mut v = Vec::new();
    for i in 0..=lat {
        let th = std::f32::consts::PI * i as f32 / lat as f32;
        for j in 0..=lon {
            let ph = 2.0 * std::f32::consts::PI * j as f32 / lon as f32;
            let p = [th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos()];
            v.push(MeshVertex {
                position: p,
                normal: p,
            });
        }
    }
    let mut idx = Vec::new();
    for i in 0..lat {
        for j in 0..lon {
            let a = i * (lon + 1) + j;
            let b = a + lon + 1;
            idx.extend_from_slice(&[a, b, a + 1, a + 1, b, b + 1]);
        }
    }
    (v, idx)
}

fn cylinder_mesh() -> (Vec<MeshVertex>, Vec<u16>) {
    let seg = 16u16;
    let mut v = Vec::new();
    for j in 0..=seg {
        let ph = 2.0 * std::f32::consts::PI * j as f32 / seg as f32;
        let (c, s) = (ph.cos(), ph.sin());
        v.push(MeshVertex {
            position: [c, s, 0.0],
            normal: [c, s, 0.0],
        });
        v.push(MeshVertex {
            position: [c, s, 1.0],
            normal: [c, s, 0.0],
        });
    }
    let mut idx = Vec::new();
    for j in 0..seg {
        let a = 2 * j;
        idx.extend_from_slice(&[a, a + 2, a + 1, a + 1, a + 2, a + 3]);
    }
    (v, idx)
}

impl Gpu {
    /// Build for `format` with `samples` (1 or 4), at `width` × `height`.
    pub fn new(
        device: wgpu::Device,
        queue: wgpu::Queue,
        format: wgpu::TextureFormat,
        samples: u32,
        width: u32,
        height: u32,
    ) -> Gpu {
        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("scene.wgsl"),
            source: wgpu::ShaderSource::Wgsl(include_str!("../../shaders/scene.wgsl").into()),
        });
        let globals = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("globals"),
            size: std::mem::size_of::<Globals>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("globals"),
            entries: &[wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::VERTEX | wgpu::ShaderStages::FRAGMENT,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            }],
        });
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("globals"),
            layout: &layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: globals.as_entire_binding(),
            }],
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("scene"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let mesh_buffers = [
            Some(wgpu::VertexBufferLayout {
                array_stride: std::mem::size_of::<MeshVertex>() as u64,
                step_mode: wgpu::VertexStepMode::Vertex,
                attributes: &wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3],
            }),
            Some(wgpu::VertexBufferLayout {
                array_stride: std::mem::size_of::<Instance>() as u64,
                step_mode: wgpu::VertexStepMode::Instance,
                attributes: &wgpu::vertex_attr_array![2 => Float32x4, 3 => Float32x4, 4 => Float32x4, 5 => Float32x4, 6 => Float32x4],
            }),
        ];
        let line_buffers = [Some(wgpu::VertexBufferLayout {
            array_stride: std::mem::size_of::<LineVertex>() as u64,
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x4],
        })];
        let depth_state = Some(wgpu::DepthStencilState {
            format: DEPTH,
            depth_write_enabled: Some(true),
            depth_compare: Some(wgpu::CompareFunction::Less),
            stencil: wgpu::StencilState::default(),
            bias: wgpu::DepthBiasState::default(),
        });
        let multisample = wgpu::MultisampleState {
            count: samples,
            mask: !0,
            alpha_to_coverage_enabled: false,
        };
        let targets = [Some(wgpu::ColorTargetState {
            format,
            blend: Some(wgpu::BlendState::ALPHA_BLENDING),
            write_mask: wgpu::ColorWrites::ALL,
        })];
        let pipeline = |label: &str,
                        vs: &str,
                        fs: &str,
                        buffers: &[Option<wgpu::VertexBufferLayout<'_>>],
                        topology: wgpu::PrimitiveTopology,
                        cull: Option<wgpu::Face>| {
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(label),
                layout: Some(&pipeline_layout),
                vertex: wgpu::VertexState {
                    module: &shader,
                    entry_point: Some(vs),
                    compilation_options: Default::default(),
                    buffers,
                },
                primitive: wgpu::PrimitiveState {
                    topology,
                    cull_mode: cull,
                    ..Default::default()
                },
                depth_stencil: depth_state.clone(),
                multisample,
                fragment: Some(wgpu::FragmentState {
                    module: &shader,
                    entry_point: Some(fs),
                    compilation_options: Default::default(),
                    targets: &targets,
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        let mesh_pipeline = pipeline(
            "meshes",
            "vs_mesh",
            "fs_mesh",
            &mesh_buffers,
            wgpu::PrimitiveTopology::TriangleList,
            None,
        );
        let line_pipeline = pipeline(
            "lines",
            "vs_line",
            "fs_line",
            &line_buffers,
            wgpu::PrimitiveTopology::LineList,
            None,
        );
        let mesh = |label: &str, (v, i): (Vec<MeshVertex>, Vec<u16>)| Mesh {
            vertices: device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents: bytemuck::cast_slice(&v),
                usage: wgpu::BufferUsages::VERTEX,
            }),
            indices: device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents: bytemuck::cast_slice(&i),
                usage: wgpu::BufferUsages::INDEX,
            }),
            count: i.len() as u32,
        };
        let sphere = mesh("sphere", sphere_mesh());
        let cylinder = mesh("cylinder", cylinder_mesh());
        let instances = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("instances"),
            size: (2 * MAX_INSTANCES * std::mem::size_of::<Instance>()) as u64,
            usage: wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let lines = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("lines"),
            size: (MAX_LINE_VERTICES * std::mem::size_of::<LineVertex>()) as u64,
            usage: wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let (msaa, depth) = targets_for(&device, format, samples, width, height);
        Gpu {
            device,
            queue,
            format,
            samples,
            mesh_pipeline,
            line_pipeline,
            globals,
            bind_group,
            sphere,
            cylinder,
            instances,
            lines,
            msaa,
            depth,
            size: (width.max(1), height.max(1)),
            background: super::colours::BACKGROUND,
        }
    }

    /// The colour format drawn to.
    pub fn format(&self) -> wgpu::TextureFormat {
        self.format
    }

    /// Samples per pixel (MSAA).
    pub fn samples(&self) -> u32 {
        self.samples
    }

    /// Recreate the size-dependent targets.
    pub fn resize(&mut self, width: u32, height: u32) {
        let (w, h) = (width.max(1), height.max(1));
        if (w, h) != self.size {
            let (msaa, depth) = targets_for(&self.device, self.format, self.samples, w, h);
            self.msaa = msaa;
            self.depth = depth;
            self.size = (w, h);
        }
    }

    /// Draw `scene` seen by `camera` into `target` (a view of a texture of this format and
    /// the current size).
    pub fn draw(&self, target: &wgpu::TextureView, camera: &Camera, scene: &Scene) {
        let srgb = self.format.is_srgb();
        let eye = camera.eye();
        let light = (camera.up * 1.5 + (eye - camera.target).normalize_or(Vec3::X)).normalize();
        let g = Globals {
            view_proj: camera.view_proj().to_cols_array_2d(),
            eye: [eye.x, eye.y, eye.z, 1.0],
            light: [light.x, light.y, light.z, 0.0],
            up_gamma: [
                camera.up.x,
                camera.up.y,
                camera.up.z,
                if srgb { 0.0 } else { 1.0 },
            ],
        };
        self.queue
            .write_buffer(&self.globals, 0, bytemuck::bytes_of(&g));
        let ns = scene.spheres.len().min(MAX_INSTANCES);
        let nc = scene.cylinders.len().min(MAX_INSTANCES);
        let isz = std::mem::size_of::<Instance>() as u64;
        if ns > 0 {
            self.queue.write_buffer(
                &self.instances,
                0,
                bytemuck::cast_slice(&scene.spheres[..ns]),
            );
        }
        if nc > 0 {
            self.queue.write_buffer(
                &self.instances,
                MAX_INSTANCES as u64 * isz,
                bytemuck::cast_slice(&scene.cylinders[..nc]),
            );
        }
        let nl = scene.lines.len().min(MAX_LINE_VERTICES);
        if nl > 0 {
            self.queue
                .write_buffer(&self.lines, 0, bytemuck::cast_slice(&scene.lines[..nl]));
        }
        let bg = self.background;
        let bg = if srgb {
            linear(bg)
        } else {
            [bg[0], bg[1], bg[2], 1.0]
        };
        let mut enc = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("frame"),
            });
        {
            let (view, resolve) = match &self.msaa {
                Some(m) => (m, Some(target)),
                None => (target, None),
            };
            let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("scene"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view,
                    depth_slice: None,
                    resolve_target: resolve,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(wgpu::Color {
                            r: bg[0] as f64,
                            g: bg[1] as f64,
                            b: bg[2] as f64,
                            a: 1.0,
                        }),
                        store: wgpu::StoreOp::Store,
                    },
                })],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &self.depth,
                    depth_ops: Some(wgpu::Operations {
                        load: wgpu::LoadOp::Clear(1.0),
                        store: wgpu::StoreOp::Discard,
                    }),
                    stencil_ops: None,
                }),
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            pass.set_bind_group(0, &self.bind_group, &[]);
            pass.set_pipeline(&self.line_pipeline);
            if nl > 0 {
                pass.set_vertex_buffer(0, self.lines.slice(..));
                pass.draw(0..nl as u32, 0..1);
            }
            pass.set_pipeline(&self.mesh_pipeline);
            for (mesh, n, offset) in [
                (&self.sphere, ns, 0u64),
                (&self.cylinder, nc, MAX_INSTANCES as u64 * isz),
            ] {
                if n == 0 {
                    continue;
                }
                pass.set_vertex_buffer(0, mesh.vertices.slice(..));
                pass.set_vertex_buffer(1, self.instances.slice(offset..));
                pass.set_index_buffer(mesh.indices.slice(..), wgpu::IndexFormat::Uint16);
                pass.draw_indexed(0..mesh.count, 0, 0..n as u32);
            }
        }
        self.queue.submit([enc.finish()]);
    }
}

fn targets_for(
    device: &wgpu::Device,
    format: wgpu::TextureFormat,
    samples: u32,
    width: u32,
    height: u32,
) -> (Option<wgpu::TextureView>, wgpu::TextureView) {
    let size = wgpu::Extent3d {
        width: width.max(1),
        height: height.max(1),
        depth_or_array_layers: 1,
    };
    let tex = |label: &str, format: wgpu::TextureFormat| {
        device
            .create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size,
                mip_level_count: 1,
                sample_count: samples,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage: wgpu::TextureUsages::RENDER_ATTACHMENT,
                view_formats: &[],
            })
            .create_view(&wgpu::TextureViewDescriptor::default())
    };
    let msaa = (samples > 1).then(|| tex("msaa", format));
    (msaa, tex("depth", DEPTH))
}
