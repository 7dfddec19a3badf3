//! The 3D view on wgpu: one lit, depth-tested triangle pipeline drawn from
//! an egui paint callback into egui's own render pass (which carries the
//! depth buffer that [`crate::DEPTH_FORMAT`] names).

use std::sync::Arc;

use eframe::egui_wgpu::{self, wgpu};
use glam::{Mat4, Vec3};

use crate::geometry::{MeshData, Vertex};

const SHADER: &str = r#"
struct Globals {
    view_proj: mat4x4<f32>,
    eye: vec4<f32>,
    light_dir: vec4<f32>,
};
@group(0) @binding(0) var<uniform> g: Globals;

struct VsIn {
    @location(0) pos: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) color: vec4<f32>,
};
struct VsOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) world: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) color: vec4<f32>,
};

@vertex
fn vs_main(v: VsIn) -> VsOut {
    var o: VsOut;
    o.clip = g.view_proj * vec4<f32>(v.pos, 1.0);
    o.world = v.pos;
    o.normal = v.normal;
    o.color = v.color;
    return o;
}

@fragment
fn fs_main(i: VsOut) -> @location(0) vec4<f32> {
    var n = normalize(i.normal);
    let to_eye = normalize(g.eye.xyz - i.world);
    // Two-sided lighting: the inside of a cut surface is lit too.
    if (dot(n, to_eye) < 0.0) { n = -n; }
    let l = normalize(g.light_dir.xyz);
    let diffuse = max(dot(n, l), 0.0);
    let h = normalize(l + to_eye);
    // (n.h)^40 by squaring: a software rasteriser's pow is an exp2/log2
    // pair per fragment.
    let s2 = max(dot(n, h), 0.0) * max(dot(n, h), 0.0);
    let s8 = (s2 * s2) * (s2 * s2);
    let s32 = (s8 * s8) * (s8 * s8);
    let specular = s32 * s8 * 0.3;
    let fill = max(dot(n, normalize(vec3<f32>(-l.x, -l.y, 0.5))), 0.0) * 0.15;
    let rgb = i.color.rgb * (0.22 + 0.7 * diffuse + fill) + vec3<f32>(specular);
    return vec4<f32>(rgb, i.color.a);
}
"#;

#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Globals {
    view_proj: [[f32; 4]; 4],
    eye: [f32; 4],
    light_dir: [f32; 4],
}

/// GPU objects of the 3D view, kept in egui-wgpu's callback resources.
pub struct SceneRenderer {
    pipeline: wgpu::RenderPipeline,
    globals: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
    vertices: wgpu::Buffer,
    indices: wgpu::Buffer,
    vertex_capacity: u64,
    index_capacity: u64,
    index_count: u32,
}

impl SceneRenderer {
    /// Builds the pipeline for egui's target `format`, with its depth
    /// format and `msaa_samples`.
    pub fn new(device: &wgpu::Device, format: wgpu::TextureFormat, msaa_samples: u32) -> Self {
        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("hapticell scene shader"),
            source: wgpu::ShaderSource::Wgsl(SHADER.into()),
        });
        let bgl = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("hapticell globals layout"),
            entries: &[wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            }],
        });
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("hapticell scene layout"),
            bind_group_layouts: &[Some(&bgl)],
            immediate_size: 0,
        });
        let pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("hapticell scene pipeline"),
            layout: Some(&layout),
            vertex: wgpu::VertexState {
                module: &shader,
                entry_point: Some("vs_main"),
                compilation_options: Default::default(),
                buffers: &[Some(wgpu::VertexBufferLayout {
                    array_stride: std::mem::size_of::<Vertex>() as u64,
                    step_mode: wgpu::VertexStepMode::Vertex,
                    attributes: &wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Float32x4],
                })],
            },
            fragment: Some(wgpu::FragmentState {
                module: &shader,
                entry_point: Some("fs_main"),
                compilation_options: Default::default(),
                targets: &[Some(wgpu::ColorTargetState {
                    format,
                    blend: Some(wgpu::BlendState::REPLACE),
                    write_mask: wgpu::ColorWrites::ALL,
                })],
            }),
            primitive: wgpu::PrimitiveState {
                topology: wgpu::PrimitiveTopology::TriangleList,
                cull_mode: None,
                ..Default::default()
            },
            depth_stencil: Some(wgpu::DepthStencilState {
                format: crate::DEPTH_FORMAT,
                depth_write_enabled: Some(true),
                depth_compare: Some(wgpu::CompareFunction::Less),
                stencil: Default::default(),
                bias: Default::default(),
            }),
            multisample: wgpu::MultisampleState {
                count: msaa_samples.max(1),
                ..Default::default()
            },
            multiview_mask: None,
            cache: None,
        });
        let globals = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("hapticell globals"),
            size: std::mem::size_of::<Globals>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("hapticell globals"),
            layout: &bgl,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: globals.as_entire_binding(),
            }],
        });
        let (vertex_capacity, index_capacity) = (1 << 16, 1 << 16);
        Self {
            vertices: Self::buffer(device, vertex_capacity, wgpu::BufferUsages::VERTEX),
            indices: Self::buffer(device, index_capacity, wgpu::BufferUsages::INDEX),
            pipeline,
            globals,
            bind_group,
            vertex_capacity,
            index_capacity,
            index_count: 0,
        }
    }

    fn buffer(device: &wgpu::Device, size: u64, usage: wgpu::BufferUsages) -> wgpu::Buffer {
        device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("hapticell scene geometry"),
            size,
            usage: usage | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        })
    }

    fn upload(&mut self, device: &wgpu::Device, queue: &wgpu::Queue, frame: &SceneFrame) {
        let g = Globals {
            view_proj: frame.view_proj.to_cols_array_2d(),
            eye: frame.eye.extend(1.0).into(),
            light_dir: frame.light_dir.extend(0.0).into(),
        };
        queue.write_buffer(&self.globals, 0, bytemuck::bytes_of(&g));
        let vbytes: &[u8] = bytemuck::cast_slice(&frame.mesh.vertices);
        let ibytes: &[u8] = bytemuck::cast_slice(&frame.mesh.indices);
        if vbytes.len() as u64 > self.vertex_capacity {
            self.vertex_capacity = (vbytes.len() as u64).next_power_of_two();
            self.vertices = Self::buffer(device, self.vertex_capacity, wgpu::BufferUsages::VERTEX);
        }
        if ibytes.len() as u64 > self.index_capacity {
            self.index_capacity = (ibytes.len() as u64).next_power_of_two();
            self.indices = Self::buffer(device, self.index_capacity, wgpu::BufferUsages::INDEX);
        }
        if !vbytes.is_empty() && !ibytes.is_empty() {
            queue.write_buffer(&self.vertices, 0, vbytes);
            queue.write_buffer(&self.indices, 0, ibytes);
        }
        self.index_count = frame.mesh.indices.len() as u32;
    }
}

/// What one frame of the 3D view draws.
pub struct SceneFrame {
    /// World to clip.
    pub view_proj: Mat4,
    /// Eye position (m).
    pub eye: Vec3,
    /// Direction towards the light (world).
    pub light_dir: Vec3,
    /// Every triangle of the frame.
    pub mesh: Arc<MeshData>,
}

/// The paint callback that hands a [`SceneFrame`] to the GPU.
pub struct SceneCallback(pub SceneFrame);

impl egui_wgpu::CallbackTrait for SceneCallback {
    fn prepare(
        &self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        _screen: &egui_wgpu::ScreenDescriptor,
        _encoder: &mut wgpu::CommandEncoder,
        resources: &mut egui_wgpu::CallbackResources,
    ) -> Vec<wgpu::CommandBuffer> {
        if let Some(r) = resources.get_mut::<SceneRenderer>() {
            r.upload(device, queue, &self.0);
        }
        Vec::new()
    }

    fn paint(
        &self,
        _info: eframe::egui::PaintCallbackInfo,
        pass: &mut wgpu::RenderPass<'static>,
        resources: &egui_wgpu::CallbackResources,
    ) {
        let Some(r) = resources.get::<SceneRenderer>() else {
            return;
        };
        if r.index_count == 0 {
            return;
        }
        pass.set_pipeline(&r.pipeline);
        pass.set_bind_group(0, &r.bind_group, &[]);
        pass.set_vertex_buffer(0, r.vertices.slice(..));
        pass.set_index_buffer(r.indices.slice(..), wgpu::IndexFormat::Uint32);
        pass.draw_indexed(0..r.index_count, 0, 0..1);
    }
}
