//! The off-screen wgpu renderer: device, pipelines, unit meshes and reusable targets.

use std::sync::{Arc, Mutex};

use wgpu::util::DeviceExt;

use crate::cloud_shadow::{self, CloudShadow};
use crate::error::{INSTALL_HINT, RenderError};
use crate::image::Image;
use crate::instances::{self, Instances};
use crate::legend;
use crate::mesh::{self, Mesh};
use crate::pipelines::Pipelines;
use crate::scene::{Camera, CameraPreset, Frame};
use glam::{Mat4, Vec3, Vec4};

pub(crate) const COLOR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8UnormSrgb;
pub(crate) const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;
/// Largest side accepted, whatever the adapter allows: bigger frames are never useful here and
/// would make one request hold the renderer for seconds.
const MAX_SIDE: u32 = 8192;
/// Sizes whose targets are kept; a session rarely uses more than one or two.
const CACHED_SIZES: usize = 4;
/// Bytes in the globals uniform: view_proj (64) + five vec4 (80).
const GLOBALS_BYTES: u64 = std::mem::size_of::<Globals>() as u64;

/// The backends [`Renderer::new`] looks at, in order of preference for the same kind of adapter.
///
/// A hardware GPU wins over a CPU rasteriser whatever its backend, and among GPUs Vulkan wins. For
/// CPU rasterisers the order flips: Mesa's llvmpipe through OpenGL ES drew
/// the benchmark frame ~7% faster than lavapipe through Vulkan on the 2-core machine (9.5 against
/// 10.2 ms median at 960x540 with 8,000 points) and needs only the EGL packages that such machines
/// already have; lavapipe is the fallback.
pub const BACKEND_PREFERENCE: [wgpu::Backends; 2] = [wgpu::Backends::VULKAN, wgpu::Backends::GL];

/// All adapters of `backends`, from a fresh instance without validation or debug layers (unless
/// asked for through WGPU_VALIDATION/WGPU_DEBUG: they cost more than the frame itself on a software
/// rasteriser).
fn enumerate(backends: wgpu::Backends) -> Vec<wgpu::Adapter> {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
    desc.backends = backends;
    desc.flags = wgpu::InstanceFlags::empty().with_env();
    let instance = wgpu::Instance::new(desc);
    pollster::block_on(instance.enumerate_adapters(backends))
}

/// Whether this machine shows a GPU device node (DRM render node, NVIDIA, WSL). Elsewhere than
/// Linux, assume it may.
fn gpu_device_present() -> bool {
    if !cfg!(target_os = "linux") {
        return true;
    }
    let render_node = std::fs::read_dir("/dev/dri")
        .map(|d| d.flatten().any(|e| e.file_name().to_string_lossy().starts_with("renderD")))
        .unwrap_or(false);
    render_node || std::path::Path::new("/dev/nvidia0").exists() || std::path::Path::new("/dev/dxg").exists()
}

/// Lower is better: GPUs before CPU rasterisers; Vulkan first on GPUs, GL first on CPUs.
fn adapter_rank(device_type: wgpu::DeviceType, backend: wgpu::Backend) -> (u8, u8) {
    let kind = match device_type {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Cpu => 3,
        wgpu::DeviceType::Other => 4,
    };
    let cpu = device_type == wgpu::DeviceType::Cpu;
    let backend = match (backend, cpu) {
        (wgpu::Backend::Vulkan, false) | (wgpu::Backend::Gl, true) => 0,
        _ => 1,
    };
    (kind, backend)
}

/// How edges are smoothed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Antialiasing {
    /// 4x MSAA on a hardware GPU. On a CPU rasteriser, where 4x MSAA more than doubles the frame
    /// time, FXAA on every frame: under a fifth more than an unsmoothed frame, point clouds included
    /// (BENCHMARKS.md, "Smooth edges on a CPU").
    #[default]
    Auto,
    /// 4x MSAA wherever the adapter supports it (FXAA where it does not).
    Msaa4,
    /// One sample per pixel, then FXAA on the read-back frame ([`crate::fxaa`]): for a CPU
    /// rasteriser with cores to spare.
    Fxaa,
    /// One sample per pixel and nothing after: jagged edges.
    Off,
}

/// MSAA's cost on llvmpipe/lavapipe: 4x samples take the benchmark frame from ~12 to ~29 ms, over
/// the 15 ms budget, so `Auto` leaves it off on CPU adapters.
const AUTO_MSAA_ON_CPU: bool = false;

/// How [`Renderer::with_options`] builds a renderer.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RendererOptions {
    /// Backends to try; None tries [`BACKEND_PREFERENCE`] in order.
    pub backends: Option<wgpu::Backends>,
    /// Edge smoothing. `Auto`: 4x MSAA on GPUs, FXAA on CPU rasterisers where MSAA costs too much.
    pub antialiasing: Antialiasing,
}

impl RendererOptions {
    /// Options from the environment: `WGPU_BACKEND` (e.g. `vulkan`, `gl`) picks the backends,
    /// `ATTUNE_RENDER_AA` = `msaa`, `fxaa` or `off` picks the edge smoothing
    /// (`ATTUNE_RENDER_MSAA` = `4` or `1`, the older switch, still means MSAA or none). Unset
    /// means the defaults.
    pub fn from_env() -> RendererOptions {
        let aa = std::env::var("ATTUNE_RENDER_AA");
        let msaa = std::env::var("ATTUNE_RENDER_MSAA");
        let antialiasing = match (aa.as_deref(), msaa.as_deref()) {
            (Ok("msaa"), _) | (Err(_), Ok("4")) => Antialiasing::Msaa4,
            (Ok("fxaa"), _) => Antialiasing::Fxaa,
            (Ok("off"), _) | (Err(_), Ok("1") | Ok("0")) => Antialiasing::Off,
            _ => Antialiasing::Auto,
        };
        RendererOptions { backends: wgpu::Backends::from_env(), antialiasing }
    }
}

struct GpuMesh {
    vertices: wgpu::Buffer,
    indices: wgpu::Buffer,
    index_count: u32,
}

/// A vertex/instance buffer that grows (to the next power of two) and is then reused.
struct GrowBuffer {
    buffer: Option<wgpu::Buffer>,
    label: &'static str,
}

impl GrowBuffer {
    fn new(label: &'static str) -> Self {
        GrowBuffer { buffer: None, label }
    }
    fn upload(&mut self, device: &wgpu::Device, queue: &wgpu::Queue, bytes: &[u8]) {
        if bytes.is_empty() {
            return;
        }
        let need = bytes.len() as u64;
        if self.buffer.as_ref().is_none_or(|b| b.size() < need) {
            self.buffer = Some(device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(self.label),
                size: need.next_power_of_two().max(4096),
                usage: wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }));
        }
        queue.write_buffer(self.buffer.as_ref().expect("just created"), 0, bytes);
    }
    fn slice(&self, bytes: usize) -> wgpu::BufferSlice<'_> {
        self.buffer.as_ref().expect("uploaded before drawing").slice(..bytes as u64)
    }
}

/// Render targets and the readback buffer for one image size.
struct Targets {
    width: u32,
    height: u32,
    msaa: Option<wgpu::TextureView>,
    depth: wgpu::TextureView,
    resolve: wgpu::Texture,
    resolve_view: wgpu::TextureView,
    readback: wgpu::Buffer,
    padded_row: u32,
}

/// Everything one render writes: held under the mutex for the whole render.
struct Scratch {
    globals: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
    meshes: GrowBuffer,
    points: GrowBuffer,
    shadows: GrowBuffer,
    glows: GrowBuffer,
    cloud_texture: wgpu::Texture,
    cloud_bind_group: wgpu::BindGroup,
    /// Most recently used last.
    targets: Vec<Targets>,
}

/// One frame's CPU-side data, ready to upload.
struct Prepared {
    globals: Globals,
    instances: Instances,
    cloud: Option<CloudShadow>,
    background: [f32; 3],
}

/// The off-screen renderer. Build one per process with [`Renderer::new`] and share it (it is
/// `Send + Sync`) across sessions: adapter, device, pipelines and meshes are made once, and the
/// targets of each image size are reused, so a frame costs only its drawing and readback.
/// Renders are serialised on an internal lock (a software rasteriser already uses every core).
pub struct Renderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    info: wgpu::AdapterInfo,
    sample_count: u32,
    /// Whether read-back frames get FXAA.
    fxaa: bool,
    max_side: u32,
    pipelines: Pipelines,
    /// Sphere, small sphere, cylinder, small cylinder, cube: the order of [`Instances::counts`].
    unit_meshes: [GpuMesh; 5],
    scratch: Mutex<Scratch>,
    device_error: Arc<Mutex<Option<String>>>,
}

impl std::fmt::Debug for Renderer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Renderer")
            .field("adapter", &self.adapter_info())
            .field("samples", &self.sample_count)
            .field("fxaa", &self.fxaa)
            .finish()
    }
}

fn backend_name(b: wgpu::Backend) -> &'static str {
    match b {
        wgpu::Backend::Vulkan => "Vulkan",
        wgpu::Backend::Gl => "OpenGL ES",
        wgpu::Backend::Metal => "Metal",
        wgpu::Backend::Dx12 => "DirectX 12",
        wgpu::Backend::BrowserWebGpu => "WebGPU",
        wgpu::Backend::Noop => "no-op",
    }
}

impl Renderer {
    /// Finds an adapter (no window or surface needed) and builds the renderer, with the options of
    /// [`RendererOptions::from_env`].
    ///
    /// Picks the best adapter of [`BACKEND_PREFERENCE`]'s backends (or those named by
    /// `WGPU_BACKEND`).
    /// Returns [`RenderError::NoAdapter`] with the Debian packages to install when none is found, so
    /// the server can keep running without renders and say why.
    pub fn new() -> Result<Renderer, RenderError> {
        Renderer::with_options(RendererOptions::from_env())
    }

    /// Like [`Renderer::new`] but only on `backends`: to force one backend, for benchmarks
    /// comparing them, and for tests of the no-adapter path (ask for a backend that is absent).
    pub fn with_backends(backends: wgpu::Backends) -> Result<Renderer, RenderError> {
        Renderer::with_options(RendererOptions { backends: Some(backends), ..RendererOptions::default() })
    }

    /// Builds a renderer with explicit options: every adapter of the allowed backends is
    /// considered and the best by [`BACKEND_PREFERENCE`]'s rule is used; if it fails to give a
    /// device, the next one is tried.
    pub fn with_options(options: RendererOptions) -> Result<Renderer, RenderError> {
        let backends = options.backends.unwrap_or(BACKEND_PREFERENCE[0] | BACKEND_PREFERENCE[1]);
        let vulkan = backends & wgpu::Backends::VULKAN;
        let mut adapters = Vec::new();
        // Vulkan first only where a GPU could answer: on a CPU-only machine creating a Vulkan
        // instance just finds lavapipe, costs start-up time and makes Mesa print a (harmless)
        // XDG_RUNTIME_DIR complaint, and llvmpipe through GL is preferred there anyway.
        let probe_vulkan_first = !vulkan.is_empty() && gpu_device_present();
        if probe_vulkan_first {
            adapters.extend(enumerate(vulkan));
        }
        let others = backends - wgpu::Backends::VULKAN;
        if !others.is_empty() {
            adapters.extend(enumerate(others));
        }
        let mut last = RenderError::NoAdapter { hint: INSTALL_HINT.into() };
        let mut try_all = |mut adapters: Vec<wgpu::Adapter>| {
            adapters.sort_by_key(|a| {
                let info = a.get_info();
                adapter_rank(info.device_type, info.backend)
            });
            for adapter in adapters {
                match Renderer::from_adapter(adapter, options.antialiasing) {
                    Ok(r) => return Some(r),
                    Err(e) => last = e,
                }
            }
            None
        };
        if let Some(r) = try_all(adapters) {
            return Ok(r);
        }
        // Nothing else worked: lavapipe is the last resort.
        if !vulkan.is_empty()
            && !probe_vulkan_first
            && let Some(r) = try_all(enumerate(vulkan))
        {
            return Ok(r);
        }
        Err(last)
    }

    fn from_adapter(adapter: wgpu::Adapter, aa: Antialiasing) -> Result<Renderer, RenderError> {
        let info = adapter.get_info();
        let limits = wgpu::Limits::downlevel_webgl2_defaults().using_resolution(adapter.limits());
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("attune-render"),
            required_features: wgpu::Features::empty(),
            required_limits: limits.clone(),
            memory_hints: wgpu::MemoryHints::MemoryUsage,
            ..Default::default()
        }))
        .map_err(|e| RenderError::Device(e.to_string()))?;
        // Validation errors would otherwise panic inside wgpu; record them and fail the render.
        let device_error = Arc::new(Mutex::new(None));
        let sink = device_error.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            if let Ok(mut slot) = sink.lock() {
                slot.get_or_insert_with(|| e.to_string());
            }
        }));
        let sample_count = sample_count(&adapter, &info, aa);
        // FXAA wherever MSAA is not on, unless edges were asked to stay as drawn.
        let fxaa = sample_count == 1 && aa != Antialiasing::Off;
        let (globals_layout, cloud_layout) = bind_group_layouts(&device);
        let pipelines = Pipelines::new(&device, &globals_layout, &cloud_layout, sample_count);
        let unit_meshes =
            [mesh::sphere(20, 12), mesh::sphere(12, 8), mesh::cylinder(20), mesh::cylinder(12), mesh::cube()]
                .map(|m| upload_mesh(&device, &m));
        let scratch = Scratch::new(&device, &globals_layout, &cloud_layout);
        let r = Renderer {
            device,
            queue,
            info,
            sample_count,
            fxaa,
            max_side: limits.max_texture_dimension_2d.min(MAX_SIDE),
            pipelines,
            unit_meshes,
            scratch: Mutex::new(scratch),
            device_error,
        };
        r.take_device_error()?;
        // One tiny frame through every pipeline: a software rasteriser compiles shaders on first
        // use (~30 ms), which would otherwise land on the first participant's first frame.
        r.render(&warm_up_frame(), &CameraPreset::Front.camera(), 16, 16)?;
        Ok(r)
    }

    /// The adapter in words, e.g. "llvmpipe (LLVM 15.0.6, 256 bits) via Vulkan": for start-up logs
    /// and benchmark reports.
    pub fn adapter_info(&self) -> String {
        format!("{} via {}", self.info.name, backend_name(self.info.backend))
    }

    /// The backend in use.
    pub fn backend(&self) -> wgpu::Backend {
        self.info.backend
    }

    /// Whether the adapter is a CPU rasteriser (llvmpipe, lavapipe), whose frame time grows with
    /// the pixel count several times faster than a GPU's: the server sizes live frames by it.
    pub fn is_software(&self) -> bool {
        self.info.device_type == wgpu::DeviceType::Cpu
    }

    /// The largest image side this renderer draws (the adapter's texture limit, at most 8192).
    pub fn max_side(&self) -> u32 {
        self.max_side
    }

    /// Samples per pixel of the colour target: 4 (MSAA) where the adapter allows it, else 1.
    pub fn sample_count(&self) -> u32 {
        self.sample_count
    }

    /// How this renderer smooths edges, as [`Antialiasing::Auto`] resolved on its adapter:
    /// [`Antialiasing::Msaa4`], [`Antialiasing::Fxaa`] or [`Antialiasing::Off`].
    pub fn antialiasing(&self) -> Antialiasing {
        match (self.sample_count, self.fxaa) {
            (4, _) => Antialiasing::Msaa4,
            (_, true) => Antialiasing::Fxaa,
            _ => Antialiasing::Off,
        }
    }

    fn take_device_error(&self) -> Result<(), RenderError> {
        match self.device_error.lock().ok().and_then(|mut e| e.take()) {
            Some(e) => Err(RenderError::Device(e)),
            None => Ok(()),
        }
    }

    /// Draws `frame` from `camera` into a `width` x `height` sRGB RGBA image.
    ///
    /// The camera is used as given; pass [`Camera::clamped`] for cameras that come from a client.
    /// Errors on a size outside 1..=max, a point cloud whose values and positions differ in
    /// length, or a device failure.
    pub fn render(&self, frame: &Frame, camera: &Camera, width: u32, height: u32) -> Result<Image, RenderError> {
        if width == 0 || height == 0 || width > self.max_side || height > self.max_side {
            return Err(RenderError::InvalidSize { width, height, max: self.max_side });
        }
        if let Some(p) = frame.points.as_ref().filter(|p| p.positions.len() != p.values.len()) {
            return Err(RenderError::InvalidFrame(format!(
                "point cloud has {} positions but {} values",
                p.positions.len(),
                p.values.len()
            )));
        }
        // CPU preparation happens before taking the lock, so concurrent sessions overlap it.
        let cloud = frame.points.as_ref().and_then(|p| cloud_shadow::build(p, frame.ground_z));
        let prepared = Prepared {
            globals: globals(frame, camera, width, height, cloud.as_ref()),
            instances: instances::build(frame),
            cloud,
            background: frame.background,
        };
        let mut image = {
            let mut scratch = self.scratch.lock().map_err(|_| RenderError::Device("renderer lock poisoned".into()))?;
            self.draw(&mut scratch, &prepared, width, height, self.fxaa)?
        };
        if let Some(l) = &frame.legend {
            legend::draw(&mut image, l);
        }
        Ok(image)
    }

    fn draw(&self, s: &mut Scratch, p: &Prepared, width: u32, height: u32, smooth: bool) -> Result<Image, RenderError> {
        let mesh_bytes = s.upload(&self.device, &self.queue, p);
        s.use_targets(&self.device, width, height, self.sample_count);
        let t = s.targets.last().expect("use_targets leaves the size's targets last");
        let mut encoder = self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("frame") });
        self.encode_scene(&mut encoder, s, t, p, mesh_bytes);
        encoder.copy_texture_to_buffer(
            wgpu::TexelCopyTextureInfo {
                texture: &t.resolve,
                mip_level: 0,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            wgpu::TexelCopyBufferInfo {
                buffer: &t.readback,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(t.padded_row),
                    rows_per_image: Some(height),
                },
            },
            wgpu::Extent3d { width, height, depth_or_array_layers: 1 },
        );
        self.queue.submit([encoder.finish()]);
        let rgba = self.read_back(t, smooth)?;
        self.take_device_error()?;
        Ok(Image { width, height, rgba })
    }

    /// The scene's one render pass: opaque things first, then what is blended over them.
    fn encode_scene(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        s: &Scratch,
        t: &Targets,
        p: &Prepared,
        mesh_bytes: usize,
    ) {
        let (inst, bg) = (&p.instances, p.background);
        let (view, resolve) = match &t.msaa {
            Some(m) => (m, Some(&t.resolve_view)),
            None => (&t.resolve_view, None),
        };
        let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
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
                    store: if resolve.is_some() { wgpu::StoreOp::Discard } else { wgpu::StoreOp::Store },
                },
            })],
            depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                view: &t.depth,
                depth_ops: Some(wgpu::Operations { load: wgpu::LoadOp::Clear(1.0), store: wgpu::StoreOp::Discard }),
                stencil_ops: None,
            }),
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        pass.set_bind_group(0, &s.bind_group, &[]);

        // Opaque primitives, one instanced draw per unit mesh.
        let counts = inst.counts();
        if counts.iter().any(|&c| c > 0) {
            pass.set_pipeline(&self.pipelines.mesh);
            pass.set_vertex_buffer(1, s.meshes.slice(mesh_bytes));
            let mut first = 0;
            for (m, &n) in self.unit_meshes.iter().zip(&counts) {
                if n > 0 {
                    pass.set_vertex_buffer(0, m.vertices.slice(..));
                    pass.set_index_buffer(m.indices.slice(..), wgpu::IndexFormat::Uint16);
                    pass.draw_indexed(0..m.index_count, 0, first..first + n);
                }
                first += n;
            }
        }
        let np = inst.point_count();
        if np > 0 {
            pass.set_pipeline(&self.pipelines.points);
            pass.set_vertex_buffer(0, s.points.slice(std::mem::size_of_val(inst.points.as_slice())));
            pass.draw(0..3 * np, 0..1);
        }
        // Shadows go after the casters so the depth test hides them under solid things.
        let ns = inst.shadows.len() as u32;
        if ns > 0 {
            pass.set_pipeline(&self.pipelines.shadow);
            pass.set_vertex_buffer(0, s.shadows.slice(std::mem::size_of_val(inst.shadows.as_slice())));
            pass.draw(0..6, 0..ns);
        }
        if p.cloud.is_some() {
            pass.set_pipeline(&self.pipelines.cloud_shadow);
            pass.set_bind_group(1, &s.cloud_bind_group, &[]);
            pass.draw(0..6, 0..1);
        }
        let ng = inst.glows.len() as u32;
        if ng > 0 {
            pass.set_pipeline(&self.pipelines.glow);
            pass.set_vertex_buffer(0, s.glows.slice(std::mem::size_of_val(inst.glows.as_slice())));
            pass.draw(0..6, 0..ng);
        }
    }

    /// Waits for the frame and copies it out of the readback buffer as tight RGBA rows,
    /// smoothing it with FXAA on the way when `smooth`.
    fn read_back(&self, t: &Targets, smooth: bool) -> Result<Vec<u8>, RenderError> {
        let (width, height) = (t.width, t.height);
        let slice = t.readback.slice(..);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.device.poll(wgpu::PollType::wait_indefinitely()).map_err(|e| RenderError::Readback(e.to_string()))?;
        rx.recv()
            .map_err(|_| RenderError::Readback("map callback dropped".into()))?
            .map_err(|e| RenderError::Readback(e.to_string()))?;
        let row = (width * 4) as usize;
        let mut rgba = Vec::with_capacity(row * height as usize);
        {
            let data = slice.get_mapped_range().map_err(|e| RenderError::Readback(e.to_string()))?;
            let source = crate::fxaa::Pixels::new(&data, width as usize, height as usize, t.padded_row as usize);
            if let Some(source) = source.filter(|_| smooth) {
                // FXAA reads the mapped rows where they are and writes every pixel once.
                rgba.resize(row * height as usize, 0);
                crate::fxaa::smooth_into(source, &mut rgba);
            } else if t.padded_row as usize == row {
                rgba.extend_from_slice(&data[..row * height as usize]);
            } else {
                for y in 0..height as usize {
                    let start = y * t.padded_row as usize;
                    rgba.extend_from_slice(&data[start..start + row]);
                }
            }
        }
        t.readback.unmap();
        Ok(rgba)
    }
}

impl Scratch {
    fn new(
        device: &wgpu::Device,
        globals_layout: &wgpu::BindGroupLayout,
        cloud_layout: &wgpu::BindGroupLayout,
    ) -> Scratch {
        let side = cloud_shadow::SIDE as u32;
        let cloud_texture = device.create_texture(&wgpu::TextureDescriptor {
            label: Some("cloud shadow"),
            size: wgpu::Extent3d { width: side, height: side, depth_or_array_layers: 1 },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: wgpu::TextureFormat::R8Unorm,
            usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
            view_formats: &[],
        });
        let sampler = device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("cloud shadow"),
            mag_filter: wgpu::FilterMode::Linear,
            min_filter: wgpu::FilterMode::Linear,
            ..Default::default()
        });
        let cloud_bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("cloud shadow"),
            layout: cloud_layout,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: wgpu::BindingResource::TextureView(&cloud_texture.create_view(&Default::default())),
                },
                wgpu::BindGroupEntry { binding: 1, resource: wgpu::BindingResource::Sampler(&sampler) },
            ],
        });
        let globals = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("globals"),
            size: GLOBALS_BYTES,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("globals"),
            layout: globals_layout,
            entries: &[wgpu::BindGroupEntry { binding: 0, resource: globals.as_entire_binding() }],
        });
        Scratch {
            globals,
            bind_group,
            meshes: GrowBuffer::new("mesh instances"),
            points: GrowBuffer::new("point instances"),
            shadows: GrowBuffer::new("shadow instances"),
            glows: GrowBuffer::new("glow instances"),
            cloud_texture,
            cloud_bind_group,
            targets: Vec::new(),
        }
    }

    /// Writes a frame's globals, instances and cloud shadow to the GPU; the bytes of mesh
    /// instances written, which the mesh draw reads.
    fn upload(&mut self, device: &wgpu::Device, queue: &wgpu::Queue, p: &Prepared) -> usize {
        let inst = &p.instances;
        let meshes = inst.meshes();
        queue.write_buffer(&self.globals, 0, bytemuck::bytes_of(&p.globals));
        self.meshes.upload(device, queue, bytemuck::cast_slice(&meshes));
        self.points.upload(device, queue, bytemuck::cast_slice(&inst.points));
        self.shadows.upload(device, queue, bytemuck::cast_slice(&inst.shadows));
        self.glows.upload(device, queue, bytemuck::cast_slice(&inst.glows));
        if let Some(c) = &p.cloud {
            let side = cloud_shadow::SIDE as u32;
            queue.write_texture(
                wgpu::TexelCopyTextureInfo {
                    texture: &self.cloud_texture,
                    mip_level: 0,
                    origin: wgpu::Origin3d::ZERO,
                    aspect: wgpu::TextureAspect::All,
                },
                &c.texels,
                wgpu::TexelCopyBufferLayout { offset: 0, bytes_per_row: Some(side), rows_per_image: Some(side) },
                wgpu::Extent3d { width: side, height: side, depth_or_array_layers: 1 },
            );
        }
        std::mem::size_of_val(meshes.as_slice())
    }

    /// Puts the targets of `width` x `height` last in `targets`, made if none are kept (the
    /// least recently used size gives way).
    fn use_targets(&mut self, device: &wgpu::Device, width: u32, height: u32, samples: u32) {
        match self.targets.iter().position(|t| t.width == width && t.height == height) {
            Some(i) => {
                let t = self.targets.remove(i);
                self.targets.push(t);
            }
            None => {
                if self.targets.len() >= CACHED_SIZES {
                    self.targets.remove(0);
                }
                self.targets.push(create_targets(device, width, height, samples));
            }
        }
    }
}

/// 4x MSAA where the adapter supports it and it is wanted: asked for, or left to attune on a
/// GPU (on a CPU rasteriser it costs more than FXAA gives back, unless [`AUTO_MSAA_ON_CPU`]).
fn sample_count(adapter: &wgpu::Adapter, info: &wgpu::AdapterInfo, aa: Antialiasing) -> u32 {
    let features = |f| adapter.get_texture_format_features(f).flags;
    let msaa_ok = features(COLOR_FORMAT).sample_count_supported(4) && features(DEPTH_FORMAT).sample_count_supported(4);
    let want = match aa {
        Antialiasing::Msaa4 => true,
        Antialiasing::Off | Antialiasing::Fxaa => false,
        Antialiasing::Auto => info.device_type != wgpu::DeviceType::Cpu || AUTO_MSAA_ON_CPU,
    };
    if want && msaa_ok { 4 } else { 1 }
}

/// The globals uniform (group 0) and the cloud shadow's texture and sampler (group 1).
fn bind_group_layouts(device: &wgpu::Device) -> (wgpu::BindGroupLayout, wgpu::BindGroupLayout) {
    let globals = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("globals"),
        entries: &[wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: false,
                min_binding_size: wgpu::BufferSize::new(GLOBALS_BYTES),
            },
            count: None,
        }],
    });
    let cloud = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("cloud shadow"),
        entries: &[
            wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::FRAGMENT,
                ty: wgpu::BindingType::Texture {
                    sample_type: wgpu::TextureSampleType::Float { filterable: true },
                    view_dimension: wgpu::TextureViewDimension::D2,
                    multisampled: false,
                },
                count: None,
            },
            wgpu::BindGroupLayoutEntry {
                binding: 1,
                visibility: wgpu::ShaderStages::FRAGMENT,
                ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering),
                count: None,
            },
        ],
    });
    (globals, cloud)
}

/// A frame with one of everything the pipelines draw.
fn warm_up_frame() -> Frame {
    use crate::scene::{PointCloud, Shape};
    let identity = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    Frame {
        shapes: vec![
            Shape::Box {
                center: [0.0, 0.0, -0.05],
                half_extents: [0.5, 0.5, 0.05],
                rotation: identity,
                color: [0.5; 3],
            },
            Shape::Capsule { a: [0.0, 0.0, 0.1], b: [0.2, 0.0, 0.2], radius: 0.1, color: [0.5; 3] },
            Shape::Capsule { a: [0.0, 0.0, 0.1], b: [0.2, 0.0, 0.2], radius: 0.03, color: [0.5; 3] },
            Shape::Glow { center: [0.0; 3], radius: 0.1, intensity: 0.5 },
        ],
        points: Some(PointCloud { positions: vec![[0.0, 0.0, 0.2]], values: vec![0.5], radius: 0.02 }),
        legend: None,
        ground_z: 0.0,
        background: [0.5; 3],
    }
}

/// The globals uniform, as `shaders/` declare it.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub(crate) struct Globals {
    /// View-projection, column-major as WGSL's `mat4x4<f32>`.
    pub view_proj: [[f32; 4]; 4],
    /// Eye position and the point sprites' radius.
    pub eye_radius: [f32; 4],
    /// Direction to the light and the ground's height.
    pub light_ground: [f32; 4],
    /// The camera's right vector (world).
    pub right: [f32; 4],
    /// The camera's up vector (world).
    pub up: [f32; 4],
    /// The point cloud's shadow rectangle on the ground: min xy, max xy.
    pub cloud: [f32; 4],
}

/// The globals of a frame: view-projection, eye + point radius, light + ground height, camera
/// axes, the cloud shadow's extent.
fn globals(frame: &Frame, camera: &Camera, width: u32, height: u32, cloud: Option<&CloudShadow>) -> Globals {
    let eye = Vec3::from(camera.eye());
    let target = Vec3::from(camera.target);
    // A right-handed view, as glam's `look_at_rh` builds it, but with a fallback for each axis:
    // the top preset looks straight down, where "forward x up" has no direction.
    let forward = (target - eye).try_normalize().unwrap_or(Vec3::Y);
    let right = forward.cross(Vec3::Z).try_normalize().unwrap_or(Vec3::X);
    let up = right.cross(forward);
    let view = Mat4::from_cols(
        Vec4::new(right.x, up.x, -forward.x, 0.0),
        Vec4::new(right.y, up.y, -forward.y, 0.0),
        Vec4::new(right.z, up.z, -forward.z, 0.0),
        Vec4::new(-right.dot(eye), -up.dot(eye), forward.dot(eye), 1.0),
    );
    // Near/far from the camera distance: keeps depth precision where the scene is.
    let near = (camera.distance * 0.02).clamp(0.01, 0.2);
    let far = camera.distance * 4.0 + 10.0;
    let aspect = width as f32 / height as f32;
    // Right-handed, y up, WebGPU's 0..1 clip depth: DirectX's convention.
    let proj =
        glam::camera::rh::proj::directx::perspective(camera.vertical_fov(aspect).to_radians(), aspect, near, far);
    // Light from above, behind the viewer's left shoulder in the front view.
    let light = Vec3::new(-0.35, -0.5, 0.8).normalize();
    let radius = frame.points.as_ref().map_or(0.0, |p| p.radius.max(0.0));
    Globals {
        view_proj: (proj * view).to_cols_array_2d(),
        eye_radius: eye.extend(radius).to_array(),
        light_ground: light.extend(frame.ground_z).to_array(),
        right: right.extend(0.0).to_array(),
        up: up.extend(0.0).to_array(),
        cloud: cloud.map_or([0.0; 4], |c| [c.min[0], c.min[1], c.max[0], c.max[1]]),
    }
}

fn upload_mesh(device: &wgpu::Device, m: &Mesh) -> GpuMesh {
    let vertices = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("unit mesh vertices"),
        contents: bytemuck::cast_slice(&m.vertex_floats()),
        usage: wgpu::BufferUsages::VERTEX,
    });
    // Index buffers are padded to 4 bytes as wgpu requires for copies.
    let mut idx = m.indices.clone();
    if idx.len() % 2 == 1 {
        idx.push(0);
    }
    let indices = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("unit mesh indices"),
        contents: bytemuck::cast_slice(&idx),
        usage: wgpu::BufferUsages::INDEX,
    });
    GpuMesh { vertices, indices, index_count: m.indices.len() as u32 }
}

fn create_targets(device: &wgpu::Device, width: u32, height: u32, samples: u32) -> Targets {
    let size = wgpu::Extent3d { width, height, depth_or_array_layers: 1 };
    let tex = |label, format, samples, usage| {
        device.create_texture(&wgpu::TextureDescriptor {
            label: Some(label),
            size,
            mip_level_count: 1,
            sample_count: samples,
            dimension: wgpu::TextureDimension::D2,
            format,
            usage,
            view_formats: &[],
        })
    };
    let msaa = (samples > 1).then(|| {
        tex("msaa colour", COLOR_FORMAT, samples, wgpu::TextureUsages::RENDER_ATTACHMENT)
            .create_view(&Default::default())
    });
    let depth =
        tex("depth", DEPTH_FORMAT, samples, wgpu::TextureUsages::RENDER_ATTACHMENT).create_view(&Default::default());
    let resolve =
        tex("colour", COLOR_FORMAT, 1, wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC);
    let resolve_view = resolve.create_view(&Default::default());
    let align = wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
    let padded_row = (width * 4).div_ceil(align) * align;
    let readback = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("readback"),
        size: padded_row as u64 * height as u64,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    Targets { width, height, msaa, depth, resolve, resolve_view, readback, padded_row }
}

#[cfg(test)]
mod tests {
    use super::*;
    use wgpu::{Backend, DeviceType};

    #[test]
    fn gpus_beat_cpus_vulkan_leads_on_gpus_and_gl_on_cpus() {
        let gpu_vk = adapter_rank(DeviceType::DiscreteGpu, Backend::Vulkan);
        let gpu_gl = adapter_rank(DeviceType::DiscreteGpu, Backend::Gl);
        let cpu_vk = adapter_rank(DeviceType::Cpu, Backend::Vulkan);
        let cpu_gl = adapter_rank(DeviceType::Cpu, Backend::Gl);
        assert!(gpu_vk < gpu_gl && gpu_gl < cpu_gl && cpu_gl < cpu_vk);
        assert!(adapter_rank(DeviceType::IntegratedGpu, Backend::Gl) < cpu_gl);
    }

    /// Where the globals' view-projection puts a world point, in normalised device coordinates.
    fn project(g: &Globals, p: Vec3) -> Vec3 {
        Mat4::from_cols_array_2d(&g.view_proj).project_point3(p)
    }

    #[test]
    fn the_target_projects_to_the_centre_up_is_up_and_depth_is_in_range() {
        let camera = Camera { target: [0.0; 3], yaw: 0.0, pitch: 30.0, distance: 2.0, fov_y: 45.0 };
        let g = globals(&Frame::default(), &camera, 1600, 900, None);
        let centre = project(&g, Vec3::ZERO);
        assert!(centre.x.abs() < 1e-5 && centre.y.abs() < 1e-5, "{centre}");
        assert!(centre.z > 0.0 && centre.z < 1.0, "WebGPU's 0..1 depth: {centre}");
        assert!(project(&g, Vec3::new(0.0, 0.0, 0.3)).y > 0.0, "+z in the world is up on the screen");
        assert!(project(&g, Vec3::new(0.3, 0.0, 0.0)).x > 0.0, "+x is right, looking from -y");
    }

    #[test]
    fn looking_straight_down_still_has_a_view() {
        let camera = Camera { target: [0.0; 3], yaw: 0.0, pitch: 90.0, distance: 2.0, fov_y: 45.0 };
        let g = globals(&Frame::default(), &camera, 800, 800, None);
        assert!(g.view_proj.iter().flatten().all(|x| x.is_finite()), "{:?}", g.view_proj);
        assert!(project(&g, Vec3::new(0.0, 0.0, 0.0)).x.abs() < 1e-5);
    }
}
