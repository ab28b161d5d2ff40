// The shadow of a whole point cloud: one ground quad sampling a darkness grid that the CPU
// splatted and blurred (see server/render/src/cloud_shadow.rs); blended like shadow.wgsl.

struct Globals {
    view_proj: mat4x4<f32>,
    eye: vec4<f32>,
    light_dir: vec4<f32>,  // w = ground_z
    cam_right: vec4<f32>,
    cam_up: vec4<f32>,
    cloud: vec4<f32>,      // xy min corner, zw max corner of the grid (world metres)
};

@group(0) @binding(0) var<uniform> g: Globals;
@group(1) @binding(0) var darkness: texture_2d<f32>;
@group(1) @binding(1) var smooth_sampler: sampler;

struct VertexOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) uv: vec2<f32>,
};

@vertex
fn vs_main(@builtin(vertex_index) index: u32) -> VertexOut {
    var corners = array<vec2<f32>, 6>(
        vec2<f32>(0.0, 0.0), vec2<f32>(1.0, 0.0), vec2<f32>(1.0, 1.0),
        vec2<f32>(0.0, 0.0), vec2<f32>(1.0, 1.0), vec2<f32>(0.0, 1.0),
    );
    let uv = corners[index];
    let xy = mix(g.cloud.xy, g.cloud.zw, uv);
    var out: VertexOut;
    out.clip = g.view_proj * vec4<f32>(xy, g.light_dir.w + 0.002, 1.0);
    out.uv = uv;
    return out;
}

@fragment
fn fs_main(in: VertexOut) -> @location(0) vec4<f32> {
    let a = textureSampleLevel(darkness, smooth_sampler, in.uv, 0.0).r;
    return vec4<f32>(0.0, 0.0, 0.0, a);
}
