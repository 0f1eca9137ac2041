//! Drawing a [`Scene`] with wgpu: the pipelines, per-viewport GPU buffers, and the multisampled
//! targets. Translucent bodies are drawn back to front, each with a depth pre-pass, so a ghost
//! blends over what is behind it once, not once per overlapping capsule.

use bytemuck::{Pod, Zeroable};
use glam::Vec3;

use crate::camera::OrbitCamera;
use crate::scene::{rgba, Capsule, Scene, Stroke};

/// Samples per pixel of figures and the window (anti-aliased edges).
pub const MSAA: u32 = 4;
/// Depth buffer format.
pub const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

/// Look of the background and floor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Look {
    /// Background colour at the top (sRGB).
    pub bg_top: [u8; 3],
    /// Background colour at the bottom (sRGB).
    pub bg_bottom: [u8; 3],
    /// Floor colour (sRGB).
    pub floor: [u8; 3],
    /// Grid line colour (sRGB).
    pub grid: [u8; 3],
    /// Grid spacing in metres.
    pub grid_spacing: f32,
    /// Darkness of contact shadows, 0..1.
    pub shadow: f32,
}

impl Default for Look {
    fn default() -> Self {
        Self {
            bg_top: [252, 252, 253],
            bg_bottom: [226, 230, 236],
            floor: [244, 244, 242],
            grid: [203, 206, 212],
            grid_spacing: 1.0,
            shadow: 0.5,
        }
    }
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct Globals {
    view_proj: [[f32; 4]; 4],
    eye: [f32; 4],
    light: [f32; 4],
    viewport: [f32; 4],
    ground: [f32; 4],
    params: [f32; 4],
    bg_top: [f32; 4],
    bg_bottom: [f32; 4],
    ground_color: [f32; 4],
    grid_color: [f32; 4],
    shadow_rect: [f32; 4],
}

/// Side of the floor-space shadow mask in texels.
const SHADOW_MASK_SIZE: u32 = 512;
/// The shadow mask's format (one channel, blendable with `max`).
const SHADOW_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R8Unorm;

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct MeshVertex {
    // Unit direction in the capsule frame (y along the axis) and which end (0 = a, 1 = b).
    local: [f32; 4],
}

/// A unit capsule: two hemispheres joined by a cylinder band, `segments` around and `rings`
/// per hemisphere. Triangles wind counter-clockwise seen from outside.
fn capsule_mesh(segments: u32, rings: u32) -> (Vec<MeshVertex>, Vec<u16>) {
    let mut verts = Vec::new();
    let mut lat = Vec::new();
    for k in 0..=rings {
        lat.push((k as f32 / rings as f32 * std::f32::consts::FRAC_PI_2, 1.0));
    }
    for k in 0..=rings {
        lat.push((
            std::f32::consts::FRAC_PI_2 * (1.0 + k as f32 / rings as f32),
            0.0,
        ));
    }
    for &(phi, end) in &lat {
        for i in 0..segments {
            let th = i as f32 / segments as f32 * std::f32::consts::TAU;
            verts.push(MeshVertex {
                local: [phi.sin() * th.cos(), phi.cos(), phi.sin() * th.sin(), end],
            });
        }
    }
    let mut idx = Vec::new();
    for k in 0..(lat.len() as u32 - 1) {
        for i in 0..segments {
            let i1 = (i + 1) % segments;
            let v = |kk: u32, ii: u32| (kk * segments + ii) as u16;
            idx.extend_from_slice(&[v(k, i), v(k, i1), v(k + 1, i)]);
            idx.extend_from_slice(&[v(k, i1), v(k + 1, i1), v(k + 1, i)]);
        }
    }
    (verts, idx)
}

/// Above this many capsules (about 45 bodies) the coarse mesh is used: a software rasteriser
/// spends most of a crowded onion-skin figure on vertices, and small overlapping ghosts do not
/// show the facets.
const COARSE_ABOVE: u32 = 1200;

/// A capsule mesh on the GPU.
struct Mesh {
    vertices: wgpu::Buffer,
    indices: wgpu::Buffer,
    count: u32,
}

impl Mesh {
    fn new(device: &wgpu::Device, segments: u32, rings: u32) -> Self {
        use wgpu::util::DeviceExt;
        let (verts, idx) = capsule_mesh(segments, rings);
        Self {
            vertices: device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("capsule mesh"),
                contents: bytemuck::cast_slice(&verts),
                usage: wgpu::BufferUsages::VERTEX,
            }),
            indices: device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("capsule indices"),
                contents: bytemuck::cast_slice(&idx),
                usage: wgpu::BufferUsages::INDEX,
            }),
            count: idx.len() as u32,
        }
    }
}

const CAPSULE_ATTRS: [wgpu::VertexAttribute; 5] = wgpu::vertex_attr_array![
    1 => Float32x3, 2 => Float32, 3 => Float32x3, 4 => Float32, 5 => Float32x4
];
const STROKE_ATTRS: [wgpu::VertexAttribute; 3] = wgpu::vertex_attr_array![
    1 => Float32x4, 2 => Float32x4, 3 => Float32x4
];
const MESH_ATTRS: [wgpu::VertexAttribute; 1] = wgpu::vertex_attr_array![0 => Float32x4];

fn capsule_layout() -> wgpu::VertexBufferLayout<'static> {
    wgpu::VertexBufferLayout {
        array_stride: std::mem::size_of::<Capsule>() as u64,
        step_mode: wgpu::VertexStepMode::Instance,
        attributes: &CAPSULE_ATTRS,
    }
}

/// The pipelines and shared meshes; one per device and target format.
pub struct Renderer {
    format: wgpu::TextureFormat,
    samples: u32,
    // Globals only (the shadow-mask pass); globals + mask + sampler (the scene).
    shadow_layout: wgpu::BindGroupLayout,
    layout: wgpu::BindGroupLayout,
    sampler: wgpu::Sampler,
    // Capsule meshes: fine, and coarse for crowded scenes (see `COARSE_ABOVE`).
    meshes: [Mesh; 2],
    background: wgpu::RenderPipeline,
    ground: wgpu::RenderPipeline,
    shadow: wgpu::RenderPipeline,
    stroke: wgpu::RenderPipeline,
    opaque: wgpu::RenderPipeline,
    ghost_depth: wgpu::RenderPipeline,
    ghost_color: wgpu::RenderPipeline,
}

struct PipeSpec<'a> {
    label: &'a str,
    vs: &'a str,
    fs: &'a str,
    buffers: &'a [Option<wgpu::VertexBufferLayout<'a>>],
    blend: Option<wgpu::BlendState>,
    write_mask: wgpu::ColorWrites,
    depth_write: bool,
    depth_compare: wgpu::CompareFunction,
    cull: Option<wgpu::Face>,
}

impl Renderer {
    /// Builds the pipelines for colour targets of `format` with `samples` per pixel (1 or 4).
    #[must_use]
    pub fn new(device: &wgpu::Device, format: wgpu::TextureFormat, samples: u32) -> Self {
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("ikmo scene"),
            source: wgpu::ShaderSource::Wgsl(include_str!("shader.wgsl").into()),
        });
        let globals_entry = wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        };
        let shadow_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("globals"),
            entries: &[globals_entry],
        });
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("globals + shadow mask"),
            entries: &[
                globals_entry,
                wgpu::BindGroupLayoutEntry {
                    binding: 1,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Texture {
                        sample_type: wgpu::TextureSampleType::Float { filterable: true },
                        view_dimension: wgpu::TextureViewDimension::D2,
                        multisampled: false,
                    },
                    count: None,
                },
                wgpu::BindGroupLayoutEntry {
                    binding: 2,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering),
                    count: None,
                },
            ],
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("scene"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let shadow_pipeline_layout =
            device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some("shadow mask"),
                bind_group_layouts: &[Some(&shadow_layout)],
                immediate_size: 0,
            });
        let sampler = device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("shadow mask"),
            mag_filter: wgpu::FilterMode::Linear,
            min_filter: wgpu::FilterMode::Linear,
            ..Default::default()
        });
        let max_blend = wgpu::BlendComponent {
            src_factor: wgpu::BlendFactor::One,
            dst_factor: wgpu::BlendFactor::One,
            operation: wgpu::BlendOperation::Max,
        };
        let shadow = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("shadow mask"),
            layout: Some(&shadow_pipeline_layout),
            vertex: wgpu::VertexState {
                module: &module,
                entry_point: Some("vs_shadow"),
                compilation_options: wgpu::PipelineCompilationOptions::default(),
                buffers: &[Some(capsule_layout())],
            },
            primitive: wgpu::PrimitiveState::default(),
            depth_stencil: None,
            multisample: wgpu::MultisampleState::default(),
            fragment: Some(wgpu::FragmentState {
                module: &module,
                entry_point: Some("fs_shadow"),
                compilation_options: wgpu::PipelineCompilationOptions::default(),
                targets: &[Some(wgpu::ColorTargetState {
                    format: SHADOW_FORMAT,
                    blend: Some(wgpu::BlendState {
                        color: max_blend,
                        alpha: max_blend,
                    }),
                    write_mask: wgpu::ColorWrites::ALL,
                })],
            }),
            multiview_mask: None,
            cache: None,
        });
        let meshes = [Mesh::new(device, 16, 6), Mesh::new(device, 10, 3)];

        let make = |s: PipeSpec<'_>| {
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(s.label),
                layout: Some(&pipeline_layout),
                vertex: wgpu::VertexState {
                    module: &module,
                    entry_point: Some(s.vs),
                    compilation_options: wgpu::PipelineCompilationOptions::default(),
                    buffers: s.buffers,
                },
                primitive: wgpu::PrimitiveState {
                    topology: wgpu::PrimitiveTopology::TriangleList,
                    cull_mode: s.cull,
                    ..Default::default()
                },
                depth_stencil: Some(wgpu::DepthStencilState {
                    format: DEPTH_FORMAT,
                    depth_write_enabled: Some(s.depth_write),
                    depth_compare: Some(s.depth_compare),
                    stencil: wgpu::StencilState::default(),
                    bias: wgpu::DepthBiasState::default(),
                }),
                multisample: wgpu::MultisampleState {
                    count: samples,
                    mask: !0,
                    alpha_to_coverage_enabled: false,
                },
                fragment: Some(wgpu::FragmentState {
                    module: &module,
                    entry_point: Some(s.fs),
                    compilation_options: wgpu::PipelineCompilationOptions::default(),
                    targets: &[Some(wgpu::ColorTargetState {
                        format,
                        blend: s.blend,
                        write_mask: s.write_mask,
                    })],
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        let mesh_layout = wgpu::VertexBufferLayout {
            array_stride: std::mem::size_of::<MeshVertex>() as u64,
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &MESH_ATTRS,
        };
        let stroke_layout = wgpu::VertexBufferLayout {
            array_stride: std::mem::size_of::<Stroke>() as u64,
            step_mode: wgpu::VertexStepMode::Instance,
            attributes: &STROKE_ATTRS,
        };
        let body_buffers = [Some(mesh_layout.clone()), Some(capsule_layout())];
        let all = wgpu::ColorWrites::ALL;
        let less = wgpu::CompareFunction::Less;
        let back = Some(wgpu::Face::Back);
        Self {
            format,
            samples,
            background: make(PipeSpec {
                label: "background",
                vs: "vs_background",
                fs: "fs_background",
                buffers: &[],
                blend: None,
                write_mask: all,
                depth_write: false,
                // Only where nothing nearer was drawn (it sits on the far plane, the depth clear value).
                depth_compare: wgpu::CompareFunction::LessEqual,
                cull: None,
            }),
            ground: make(PipeSpec {
                label: "ground",
                vs: "vs_ground",
                fs: "fs_ground",
                buffers: &[],
                blend: None,
                write_mask: all,
                depth_write: true,
                depth_compare: less,
                cull: None,
            }),
            shadow,
            stroke: make(PipeSpec {
                label: "stroke",
                vs: "vs_stroke",
                fs: "fs_stroke",
                buffers: &[Some(stroke_layout)],
                blend: Some(wgpu::BlendState::ALPHA_BLENDING),
                write_mask: all,
                depth_write: false,
                depth_compare: wgpu::CompareFunction::LessEqual,
                cull: None,
            }),
            opaque: make(PipeSpec {
                label: "bodies",
                vs: "vs_capsule",
                fs: "fs_capsule",
                buffers: &body_buffers,
                blend: None,
                write_mask: all,
                depth_write: true,
                depth_compare: less,
                cull: back,
            }),
            ghost_depth: make(PipeSpec {
                label: "ghost depth",
                vs: "vs_capsule",
                fs: "fs_capsule",
                buffers: &body_buffers,
                blend: None,
                write_mask: wgpu::ColorWrites::empty(),
                depth_write: true,
                depth_compare: less,
                cull: back,
            }),
            ghost_color: make(PipeSpec {
                label: "ghost colour",
                vs: "vs_capsule",
                fs: "fs_capsule",
                buffers: &body_buffers,
                blend: Some(wgpu::BlendState::ALPHA_BLENDING),
                write_mask: all,
                depth_write: false,
                depth_compare: wgpu::CompareFunction::Equal,
                cull: back,
            }),
            shadow_layout,
            layout,
            sampler,
            meshes,
        }
    }

    /// Samples per pixel the pipelines draw with.
    #[must_use]
    pub fn samples(&self) -> u32 {
        self.samples
    }

    /// The colour format the pipelines draw into.
    #[must_use]
    pub fn format(&self) -> wgpu::TextureFormat {
        self.format
    }

    /// GPU buffers for one viewport.
    #[must_use]
    pub fn view(&self, device: &wgpu::Device) -> ViewGpu {
        let globals = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("globals"),
            size: std::mem::size_of::<Globals>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mask = device
            .create_texture(&wgpu::TextureDescriptor {
                label: Some("shadow mask"),
                size: wgpu::Extent3d {
                    width: SHADOW_MASK_SIZE,
                    height: SHADOW_MASK_SIZE,
                    depth_or_array_layers: 1,
                },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format: SHADOW_FORMAT,
                usage: wgpu::TextureUsages::RENDER_ATTACHMENT
                    | wgpu::TextureUsages::TEXTURE_BINDING,
                view_formats: &[],
            })
            .create_view(&wgpu::TextureViewDescriptor::default());
        let shadow_bind = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("globals"),
            layout: &self.shadow_layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: globals.as_entire_binding(),
            }],
        });
        let bind = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("globals + shadow mask"),
            layout: &self.layout,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: globals.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: wgpu::BindingResource::TextureView(&mask),
                },
                wgpu::BindGroupEntry {
                    binding: 2,
                    resource: wgpu::BindingResource::Sampler(&self.sampler),
                },
            ],
        });
        ViewGpu {
            globals,
            bind,
            shadow_bind,
            mask,
            capsules: None,
            strokes: None,
            n_opaque: 0,
            n_capsules: 0,
            n_strokes: 0,
            ghost_order: Vec::new(),
            rect: [0.0; 4],
            shadows: false,
        }
    }

    /// Uploads `scene` seen by `camera` into `view`, to be drawn in `rect` (x, y, w, h pixels).
    /// `light_azimuth` fixes the key light (so orbiting does not move the shadows).
    #[allow(clippy::too_many_arguments)]
    pub fn prepare(
        &self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        view: &mut ViewGpu,
        scene: &Scene,
        camera: &OrbitCamera,
        light_azimuth: f32,
        look: &Look,
        rect: [f32; 4],
    ) {
        let aspect = rect[2] / rect[3].max(1.0);
        let light_cam = OrbitCamera {
            azimuth: light_azimuth,
            ..*camera
        };
        let (r, _, f) = light_cam.basis();
        let fh = Vec3::new(f.x, 0.0, f.z).normalize_or(Vec3::Z);
        // From above and the camera's left: shadows fall to the right and a little back.
        let light = (Vec3::Y * 1.0 - fh * 0.35 - r * 0.6).normalize();
        let srgb = if self.format.is_srgb() { 0.0 } else { 1.0 };
        let casts = scene
            .opaque
            .iter()
            .chain(&scene.ghost_capsules)
            .any(|c| c.shadow > 0.0);
        view.shadows = casts;
        let g = Globals {
            view_proj: camera.view_proj(aspect).to_cols_array_2d(),
            eye: camera.eye().extend(1.0).to_array(),
            light: light.extend(0.0).to_array(),
            viewport: rect,
            ground: [
                scene.ground.centre.x,
                scene.ground.y,
                scene.ground.centre.y,
                scene.ground.radius,
            ],
            params: [
                srgb,
                look.grid_spacing,
                if casts { look.shadow } else { 0.0 },
                0.0,
            ],
            bg_top: rgba(look.bg_top, 1.0),
            bg_bottom: rgba(look.bg_bottom, 1.0),
            ground_color: rgba(look.floor, 1.0),
            grid_color: rgba(look.grid, 1.0),
            shadow_rect: shadow_rect(scene),
        };
        queue.write_buffer(&view.globals, 0, bytemuck::bytes_of(&g));

        let mut capsules = Vec::with_capacity(scene.opaque.len() + scene.ghost_capsules.len());
        capsules.extend_from_slice(&scene.opaque);
        capsules.extend_from_slice(&scene.ghost_capsules);
        upload(device, queue, &mut view.capsules, &capsules, "capsules");
        upload(device, queue, &mut view.strokes, &scene.strokes, "strokes");
        view.n_opaque = scene.opaque.len() as u32;
        view.n_capsules = capsules.len() as u32;
        view.n_strokes = scene.strokes.len() as u32;
        let eye = camera.eye();
        let mut order: Vec<(f32, std::ops::Range<u32>)> = scene
            .ghosts
            .iter()
            .map(|gh| {
                (
                    gh.centre.distance_squared(eye),
                    gh.range.start + view.n_opaque..gh.range.end + view.n_opaque,
                )
            })
            .collect();
        order.sort_by(|a, b| b.0.total_cmp(&a.0));
        view.ghost_order = order.into_iter().map(|(_, r)| r).collect();
        view.rect = rect;
    }

    /// Draws the shadow masks of prepared viewports; encode before the scene pass.
    pub fn encode_shadows(&self, encoder: &mut wgpu::CommandEncoder, views: &[ViewGpu]) {
        for view in views.iter().filter(|v| v.shadows) {
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("shadow mask"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: &view.mask,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT),
                        store: wgpu::StoreOp::Store,
                    },
                })],
                depth_stencil_attachment: None,
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            if let (Some(caps), true) = (&view.capsules, view.n_capsules > 0) {
                pass.set_pipeline(&self.shadow);
                pass.set_bind_group(0, &view.shadow_bind, &[]);
                pass.set_vertex_buffer(0, caps.slice(..));
                pass.draw(0..6, 0..view.n_capsules);
            }
        }
    }

    /// Draws a prepared viewport into `pass` (after [`Renderer::encode_shadows`]).
    pub fn draw(&self, pass: &mut wgpu::RenderPass<'_>, view: &ViewGpu) {
        let [x, y, w, h] = view.rect;
        pass.set_viewport(x, y, w, h, 0.0, 1.0);
        pass.set_scissor_rect(x as u32, y as u32, w as u32, h as u32);
        pass.set_bind_group(0, &view.bind, &[]);
        let bodies = view.capsules.as_ref().filter(|_| view.n_capsules > 0);
        let mesh = &self.meshes[usize::from(view.n_capsules > COARSE_ABOVE)];
        if let Some(caps) = bodies {
            pass.set_vertex_buffer(0, mesh.vertices.slice(..));
            pass.set_vertex_buffer(1, caps.slice(..));
            pass.set_index_buffer(mesh.indices.slice(..), wgpu::IndexFormat::Uint16);
        }
        // Solid bodies first: the floor and the sky are then shaded only where they show
        // (the software rasteriser spends most of a frame on those two).
        if let (Some(_), true) = (bodies, view.n_opaque > 0) {
            pass.set_pipeline(&self.opaque);
            pass.draw_indexed(0..mesh.count, 0, 0..view.n_opaque);
        }
        pass.set_pipeline(&self.ground);
        pass.draw(0..6, 0..1);
        pass.set_pipeline(&self.background);
        pass.draw(0..3, 0..1);
        if let (Some(strokes), true) = (&view.strokes, view.n_strokes > 0) {
            pass.set_pipeline(&self.stroke);
            pass.set_vertex_buffer(0, strokes.slice(..));
            pass.draw(0..6, 0..view.n_strokes);
        }
        if let Some(caps) = bodies {
            pass.set_vertex_buffer(0, mesh.vertices.slice(..));
            pass.set_vertex_buffer(1, caps.slice(..));
            for range in &view.ghost_order {
                pass.set_pipeline(&self.ghost_depth);
                pass.draw_indexed(0..mesh.count, 0, range.clone());
                pass.set_pipeline(&self.ghost_color);
                pass.draw_indexed(0..mesh.count, 0, range.clone());
            }
        }
    }
}

/// The floor area the shadow mask covers: everything drawn, plus a margin for soft edges.
fn shadow_rect(scene: &Scene) -> [f32; 4] {
    let (mut lo, mut hi) = (
        glam::Vec2::splat(f32::INFINITY),
        glam::Vec2::splat(f32::NEG_INFINITY),
    );
    for p in &scene.extent {
        lo = lo.min(glam::Vec2::new(p.x, p.z));
        hi = hi.max(glam::Vec2::new(p.x, p.z));
    }
    if !lo.x.is_finite() {
        return [-1.0, -1.0, 2.0, 2.0];
    }
    let margin = 1.0;
    let size = (hi - lo + glam::Vec2::splat(2.0 * margin)).max(glam::Vec2::splat(0.5));
    [lo.x - margin, lo.y - margin, size.x, size.y]
}

fn upload<T: Pod>(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    slot: &mut Option<wgpu::Buffer>,
    data: &[T],
    label: &str,
) {
    let bytes: &[u8] = bytemuck::cast_slice(data);
    let need = (bytes.len() as u64).max(256);
    if slot.as_ref().is_none_or(|b| b.size() < need) {
        *slot = Some(device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: need.next_power_of_two(),
            usage: wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        }));
    }
    if let Some(b) = slot {
        if !bytes.is_empty() {
            queue.write_buffer(b, 0, bytes);
        }
    }
}

/// GPU state of one viewport.
pub struct ViewGpu {
    globals: wgpu::Buffer,
    bind: wgpu::BindGroup,
    shadow_bind: wgpu::BindGroup,
    mask: wgpu::TextureView,
    capsules: Option<wgpu::Buffer>,
    strokes: Option<wgpu::Buffer>,
    n_opaque: u32,
    n_capsules: u32,
    n_strokes: u32,
    ghost_order: Vec<std::ops::Range<u32>>,
    rect: [f32; 4],
    shadows: bool,
}

/// The depth buffer, and the multisampled colour buffer a frame is resolved from (none with one
/// sample: the frame is drawn straight into its target).
pub struct Targets {
    /// Size in pixels.
    pub size: (u32, u32),
    color: Option<wgpu::TextureView>,
    depth: wgpu::TextureView,
}

impl Targets {
    /// Targets of `size` for colour `format` with `samples` per pixel.
    #[must_use]
    pub fn new(
        device: &wgpu::Device,
        format: wgpu::TextureFormat,
        size: (u32, u32),
        samples: u32,
    ) -> Self {
        let make = |fmt, label| {
            device
                .create_texture(&wgpu::TextureDescriptor {
                    label: Some(label),
                    size: wgpu::Extent3d {
                        width: size.0.max(1),
                        height: size.1.max(1),
                        depth_or_array_layers: 1,
                    },
                    mip_level_count: 1,
                    sample_count: samples,
                    dimension: wgpu::TextureDimension::D2,
                    format: fmt,
                    usage: wgpu::TextureUsages::RENDER_ATTACHMENT,
                    view_formats: &[],
                })
                .create_view(&wgpu::TextureViewDescriptor::default())
        };
        Self {
            size,
            color: (samples > 1).then(|| make(format, "msaa colour")),
            depth: make(DEPTH_FORMAT, "depth"),
        }
    }

    /// Starts the scene pass into `target` (a single-sample view of the same size).
    pub fn begin<'e>(
        &self,
        encoder: &'e mut wgpu::CommandEncoder,
        target: &wgpu::TextureView,
    ) -> wgpu::RenderPass<'e> {
        let (view, resolve_target, store) = match &self.color {
            Some(msaa) => (msaa, Some(target), wgpu::StoreOp::Discard),
            None => (target, None, wgpu::StoreOp::Store),
        };
        encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("scene"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view,
                depth_slice: None,
                resolve_target,
                ops: wgpu::Operations {
                    // Shows only between side-by-side panels.
                    load: wgpu::LoadOp::Clear(wgpu::Color {
                        r: 0.55,
                        g: 0.57,
                        b: 0.6,
                        a: 1.0,
                    }),
                    store,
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
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn capsule_mesh_is_closed_and_faces_out() {
        let (v, idx) = capsule_mesh(16, 6);
        assert_eq!(v.len(), 16 * 14);
        assert_eq!(idx.len(), 13 * 16 * 6);
        // Place the capsule between (0,0,0) and (0,1,0), radius 0.5, and check each non-degenerate
        // triangle's winding against the outward direction.
        let pos = |m: &MeshVertex| {
            let l = m.local;
            Vec3::new(l[0], l[1], l[2]) * 0.5 + Vec3::Y * l[3]
        };
        let mut checked = 0;
        for t in idx.chunks(3) {
            let (a, b, c) = (
                pos(&v[t[0] as usize]),
                pos(&v[t[1] as usize]),
                pos(&v[t[2] as usize]),
            );
            let n = (b - a).cross(c - a);
            if n.length() < 1e-6 {
                continue;
            }
            let centre = (a + b + c) / 3.0;
            let axis_point = Vec3::new(0.0, centre.y.clamp(0.0, 1.0), 0.0);
            assert!(n.dot(centre - axis_point) > 0.0, "inward triangle {t:?}");
            checked += 1;
        }
        assert!(checked > 300);
    }
}
