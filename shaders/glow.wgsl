// Stove heat: an additive, warm, camera-facing glow. Depth tested (not written) so the arm in
// front of a hot stove still hides it.

struct Globals {
    view_proj: mat4x4<f32>,
    eye: vec4<f32>,
    light_dir: vec4<f32>,
    cam_right: vec4<f32>,
    cam_up: vec4<f32>,
};

@group(0) @binding(0) var<uniform> g: Globals;

struct VertexIn {
    @builtin(vertex_index) index: u32,
    @location(0) center: vec4<f32>,   // xyz centre, w radius
    @location(1) intensity: vec4<f32>, // x intensity 0..1
};

struct VertexOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) uv: vec2<f32>,
    @location(1) @interpolate(flat) intensity: f32,
};

@vertex
fn vs_main(v: VertexIn) -> VertexOut {
    var corners = array<vec2<f32>, 6>(
        vec2<f32>(-1.0, -1.0), vec2<f32>(1.0, -1.0), vec2<f32>(1.0, 1.0),
        vec2<f32>(-1.0, -1.0), vec2<f32>(1.0, 1.0), vec2<f32>(-1.0, 1.0),
    );
    let uv = corners[v.index];
    let r = v.center.w;
    // Pulled towards the camera by the radius, so the glow is not cut by the surface it sits on.
    let to_eye = normalize(g.eye.xyz - v.center.xyz);
    let world = v.center.xyz + to_eye * r + (g.cam_right.xyz * uv.x + g.cam_up.xyz * uv.y) * r;
    var out: VertexOut;
    out.clip = g.view_proj * vec4<f32>(world, 1.0);
    out.uv = uv;
    out.intensity = v.intensity.x;
    return out;
}

@fragment
fn fs_main(in: VertexOut) -> @location(0) vec4<f32> {
    let r2 = dot(in.uv, in.uv);
    let falloff = exp(-3.5 * r2) * (1.0 - smoothstep(0.7, 1.0, sqrt(r2)));
    let a = clamp(in.intensity, 0.0, 1.0) * falloff;
    return vec4<f32>(vec3<f32>(1.0, 0.38, 0.08) * a, 0.0);
}
