//! The five render pipelines: unit meshes, point sprites, contact shadows, the point cloud's
//! shadow and the glow of highlighted objects. Each is described by a [`Spec`], the few things
//! that differ between them; what they share (entry points, targets, multisampling) is written
//! once in [`Pipelines::new`].

use crate::instances::{GlowInstance, MeshInstance, PointVertex, ShadowInstance};
use crate::renderer::{COLOR_FORMAT, DEPTH_FORMAT};

pub(crate) struct Pipelines {
    pub(crate) mesh: wgpu::RenderPipeline,
    pub(crate) points: wgpu::RenderPipeline,
    pub(crate) shadow: wgpu::RenderPipeline,
    pub(crate) glow: wgpu::RenderPipeline,
    pub(crate) cloud_shadow: wgpu::RenderPipeline,
}

/// A unit mesh's vertex: position and normal.
const MESH_VERTEX: [wgpu::VertexAttribute; 2] = wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3];
/// A mesh instance: three basis columns, the translation and the colour.
const MESH_INSTANCE: [wgpu::VertexAttribute; 5] =
    wgpu::vertex_attr_array![2 => Float32x4, 3 => Float32x4, 4 => Float32x4, 5 => Float32x4, 6 => Float32x4];
/// A point: position and its colour, as 16-bit unorm.
const POINT_VERTEX: [wgpu::VertexAttribute; 2] = wgpu::vertex_attr_array![0 => Float32x3, 1 => Unorm16x4];
const SHADOW_INSTANCE: [wgpu::VertexAttribute; 3] =
    wgpu::vertex_attr_array![0 => Float32x4, 1 => Float32x4, 2 => Float32x4];
const GLOW_INSTANCE: [wgpu::VertexAttribute; 2] = wgpu::vertex_attr_array![0 => Float32x4, 1 => Float32x4];

/// Shadows darken what is drawn: colour *= 1 - darkness; alpha untouched.
const DARKEN: wgpu::BlendState = wgpu::BlendState {
    color: wgpu::BlendComponent {
        src_factor: wgpu::BlendFactor::Zero,
        dst_factor: wgpu::BlendFactor::OneMinusSrcAlpha,
        operation: wgpu::BlendOperation::Add,
    },
    alpha: wgpu::BlendComponent {
        src_factor: wgpu::BlendFactor::Zero,
        dst_factor: wgpu::BlendFactor::One,
        operation: wgpu::BlendOperation::Add,
    },
};

/// Glows add light.
const ADDITIVE: wgpu::BlendState = wgpu::BlendState {
    color: wgpu::BlendComponent {
        src_factor: wgpu::BlendFactor::One,
        dst_factor: wgpu::BlendFactor::One,
        operation: wgpu::BlendOperation::Add,
    },
    alpha: wgpu::BlendComponent::REPLACE,
};

/// What sets one pipeline apart.
struct Spec<'a> {
    label: &'static str,
    layout: &'a wgpu::PipelineLayout,
    shader: &'static str,
    buffers: &'a [Option<wgpu::VertexBufferLayout<'a>>],
    cull: Option<wgpu::Face>,
    /// Opaque things write depth and test `Less`; overlays (shadows, glows) only test
    /// `LessEqual`, so that solid things in front hide them.
    opaque: bool,
    /// `None`: replace the colour.
    blend: Option<wgpu::BlendState>,
}

fn instance(stride: usize, attributes: &[wgpu::VertexAttribute]) -> wgpu::VertexBufferLayout<'_> {
    wgpu::VertexBufferLayout { array_stride: stride as u64, step_mode: wgpu::VertexStepMode::Instance, attributes }
}

/// One pipeline as `spec` says, drawing into `samples`-sample targets.
fn pipeline(device: &wgpu::Device, spec: Spec, samples: u32) -> wgpu::RenderPipeline {
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(spec.label),
        source: wgpu::ShaderSource::Wgsl(spec.shader.into()),
    });
    let (write, compare) = match spec.opaque {
        true => (true, wgpu::CompareFunction::Less),
        false => (false, wgpu::CompareFunction::LessEqual),
    };
    // Overlays leave alpha alone.
    let write_mask = if spec.blend.is_some() { wgpu::ColorWrites::COLOR } else { wgpu::ColorWrites::ALL };
    device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some(spec.label),
        layout: Some(spec.layout),
        vertex: wgpu::VertexState {
            module: &module,
            entry_point: Some("vs_main"),
            compilation_options: Default::default(),
            buffers: spec.buffers,
        },
        primitive: wgpu::PrimitiveState { cull_mode: spec.cull, ..Default::default() },
        depth_stencil: Some(wgpu::DepthStencilState {
            format: DEPTH_FORMAT,
            depth_write_enabled: Some(write),
            depth_compare: Some(compare),
            stencil: Default::default(),
            bias: Default::default(),
        }),
        multisample: wgpu::MultisampleState { count: samples, mask: !0, alpha_to_coverage_enabled: false },
        fragment: Some(wgpu::FragmentState {
            module: &module,
            entry_point: Some("fs_main"),
            compilation_options: Default::default(),
            targets: &[Some(wgpu::ColorTargetState { format: COLOR_FORMAT, blend: spec.blend, write_mask })],
        }),
        multiview_mask: None,
        cache: None,
    })
}

impl Pipelines {
    pub(crate) fn new(
        device: &wgpu::Device,
        globals: &wgpu::BindGroupLayout,
        cloud: &wgpu::BindGroupLayout,
        samples: u32,
    ) -> Pipelines {
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("globals"),
            bind_group_layouts: &[Some(globals)],
            immediate_size: 0,
        });
        let cloud_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("globals + cloud shadow"),
            bind_group_layouts: &[Some(globals), Some(cloud)],
            immediate_size: 0,
        });
        let build = |spec: Spec| pipeline(device, spec, samples);
        let mesh_vertex = wgpu::VertexBufferLayout {
            array_stride: 24,
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &MESH_VERTEX,
        };
        let point_vertex = wgpu::VertexBufferLayout {
            array_stride: std::mem::size_of::<PointVertex>() as u64,
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &POINT_VERTEX,
        };
        Pipelines {
            mesh: build(Spec {
                label: "mesh",
                layout: &layout,
                shader: include_str!("../../../shaders/mesh.wgsl"),
                buffers: &[Some(mesh_vertex), Some(instance(std::mem::size_of::<MeshInstance>(), &MESH_INSTANCE))],
                cull: Some(wgpu::Face::Back),
                opaque: true,
                blend: None,
            }),
            points: build(Spec {
                label: "points",
                layout: &layout,
                shader: include_str!("../../../shaders/points.wgsl"),
                buffers: &[Some(point_vertex)],
                cull: None,
                opaque: true,
                blend: None,
            }),
            shadow: build(Spec {
                label: "shadow",
                layout: &layout,
                shader: include_str!("../../../shaders/shadow.wgsl"),
                buffers: &[Some(instance(std::mem::size_of::<ShadowInstance>(), &SHADOW_INSTANCE))],
                cull: None,
                opaque: false,
                blend: Some(DARKEN),
            }),
            cloud_shadow: build(Spec {
                label: "cloud shadow",
                layout: &cloud_layout,
                shader: include_str!("../../../shaders/cloud_shadow.wgsl"),
                buffers: &[],
                cull: None,
                opaque: false,
                blend: Some(DARKEN),
            }),
            glow: build(Spec {
                label: "glow",
                layout: &layout,
                shader: include_str!("../../../shaders/glow.wgsl"),
                buffers: &[Some(instance(std::mem::size_of::<GlowInstance>(), &GLOW_INSTANCE))],
                cull: None,
                opaque: false,
                blend: Some(ADDITIVE),
            }),
        }
    }
}
