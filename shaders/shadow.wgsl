// Soft blob shadows on the ground plane (z = ground_z), one oriented rounded rectangle per shape
// or point, projected straight down. Darker and sharper when the caster is close to the table, so
// height above the table can be read from the picture.
//
// The blend multiplies what is already drawn by (1 - darkness). Shapes rarely overlap in shadow;
// the point cloud's shadow is one texture (cloud_shadow.wgsl) whose overlaps the CPU resolved.

struct Globals {
    view_proj: mat4x4<f32>,
    eye: vec4<f32>,
    light_dir: vec4<f32>,  // w = ground_z
    cam_right: vec4<f32>,
    cam_up: vec4<f32>,
};

@group(0) @binding(0) var<uniform> g: Globals;

struct VertexIn {
    @builtin(vertex_index) index: u32,
    @location(0) center_axis: vec4<f32>,  // xy centre, zw unit long axis (xy)
    @location(1) extent: vec4<f32>,       // x half length, y half width, z corner radius, w blur
    @location(2) strength: vec4<f32>,     // x darkness 0..1
};

struct VertexOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) local: vec2<f32>,
    @location(1) @interpolate(flat) extent: vec4<f32>,
    @location(2) @interpolate(flat) strength: f32,
};

@vertex
fn vs_main(v: VertexIn) -> VertexOut {
    var corners = array<vec2<f32>, 6>(
        vec2<f32>(-1.0, -1.0), vec2<f32>(1.0, -1.0), vec2<f32>(1.0, 1.0),
        vec2<f32>(-1.0, -1.0), vec2<f32>(1.0, 1.0), vec2<f32>(-1.0, 1.0),
    );
    let s = corners[v.index];
    let e = v.extent;
    let local = s * (e.xy + vec2<f32>(e.w));
    let u = v.center_axis.zw;
    let w = vec2<f32>(-u.y, u.x);
    let xy = v.center_axis.xy + u * local.x + w * local.y;
    // A few millimetres above the table top so the depth test keeps the shadow on it.
    let world = vec3<f32>(xy, g.light_dir.w + 0.002);
    var out: VertexOut;
    out.clip = g.view_proj * vec4<f32>(world, 1.0);
    out.local = local;
    out.extent = e;
    out.strength = v.strength.x;
    return out;
}

@fragment
fn fs_main(in: VertexOut) -> @location(0) vec4<f32> {
    let e = in.extent;
    let q = abs(in.local) - (e.xy - vec2<f32>(e.z));
    let d = length(max(q, vec2<f32>(0.0))) + min(max(q.x, q.y), 0.0) - e.z;
    let a = in.strength * (1.0 - smoothstep(-e.w, e.w, d));
    return vec4<f32>(0.0, 0.0, 0.0, a);
}
