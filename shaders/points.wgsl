// Point clouds: one camera-facing triangle per point (cheaper than a quad on a CPU rasteriser),
// cut to a disc and shaded as a sphere. Not instanced: each point's centre and colour are repeated
// for its three vertices, because llvmpipe pays a large fixed cost per instance.
//
// The light follows the camera so the centre of every sprite shows its colour exactly: the
// colour encodes a value that the participant reads against the legend, so it must not depend on
// where the point sits relative to a world light. The rim darkens to give the points volume.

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
    @location(0) center: vec3<f32>,  // the same for the point's three vertices
    @location(1) color: vec4<f32>,   // linear RGB, 16 bits a channel so dark values stay exact
};

struct VertexOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) uv: vec2<f32>,
    @location(1) color: vec3<f32>,
};

@vertex
fn vs_main(v: VertexIn) -> VertexOut {
    // An equilateral triangle whose incircle is the unit disc.
    var corners = array<vec2<f32>, 3>(
        vec2<f32>(0.0, 2.0),
        vec2<f32>(-1.7320508, -1.0),
        vec2<f32>(1.7320508, -1.0),
    );
    let uv = corners[v.index % 3u];
    let r = g.eye.w;
    let world = v.center + (g.cam_right.xyz * uv.x + g.cam_up.xyz * uv.y) * r;
    var out: VertexOut;
    out.clip = g.view_proj * vec4<f32>(world, 1.0);
    out.uv = uv;
    out.color = v.color.rgb;
    return out;
}

@fragment
fn fs_main(in: VertexOut) -> @location(0) vec4<f32> {
    let r2 = dot(in.uv, in.uv);
    if (r2 > 1.0) {
        discard;
    }
    let nz = sqrt(1.0 - r2);
    let shade = 0.45 + 0.55 * nz;
    return vec4<f32>(in.color * shade, 1.0);
}
