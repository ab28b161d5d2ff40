// Lit, instanced low-poly primitives (unit spheres, unit capped cylinder, unit cube).
//
// Each instance carries a rotation R (three columns), a per-axis scale s and a translation, so
// world = R * (s * p) + t. Normals use R * (n / s): the inverse transpose of R * diag(s), which keeps
// boxes and stretched cylinders lit correctly without a matrix inverse in the shader.

struct Globals {
    view_proj: mat4x4<f32>,
    eye: vec4<f32>,        // xyz camera position, w point radius
    light_dir: vec4<f32>,  // xyz unit vector towards the light, w ground_z
    cam_right: vec4<f32>,  // xyz camera right (world)
    cam_up: vec4<f32>,     // xyz camera up (world)
    cloud: vec4<f32>,      // point-cloud shadow grid bounds, see cloud_shadow.wgsl
};

@group(0) @binding(0) var<uniform> g: Globals;

struct VertexIn {
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) r0: vec4<f32>,   // R column 0, w = scale x
    @location(3) r1: vec4<f32>,   // R column 1, w = scale y
    @location(4) r2: vec4<f32>,   // R column 2, w = scale z
    @location(5) t: vec4<f32>,    // translation
    @location(6) color: vec4<f32>,
};

struct VertexOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) color: vec3<f32>,
};

// Lit per vertex: on a CPU rasteriser the fragment shader runs for every covered pixel (the table
// alone is a third of the frame) while vertices are few, so moving the lighting here roughly halves
// the cost of the solid shapes. The meshes are fine enough that Gouraud shading reads as smooth.
@vertex
fn vs_main(v: VertexIn) -> VertexOut {
    let p = v.position;
    let n0 = v.normal;
    let world = v.r0.xyz * (p.x * v.r0.w) + v.r1.xyz * (p.y * v.r1.w) + v.r2.xyz * (p.z * v.r2.w) + v.t.xyz;
    let n = normalize(v.r0.xyz * (n0.x / v.r0.w) + v.r1.xyz * (n0.y / v.r1.w) + v.r2.xyz * (n0.z / v.r2.w));
    let l = g.light_dir.xyz;
    let diffuse = max(dot(n, l), 0.0);
    // Hemisphere ambient: faces turned to the sky read lighter than those turned to the table,
    // so shape stays legible on the side away from the light.
    let ambient = mix(0.22, 0.42, n.z * 0.5 + 0.5);
    let view = normalize(g.eye.xyz - world);
    let h = normalize(l + view);
    let spec = pow(max(dot(n, h), 0.0), 24.0) * 0.10;
    var out: VertexOut;
    out.clip = g.view_proj * vec4<f32>(world, 1.0);
    out.color = v.color.rgb * (ambient + 0.70 * diffuse) + vec3<f32>(spec);
    return out;
}

@fragment
fn fs_main(in: VertexOut) -> @location(0) vec4<f32> {
    return vec4<f32>(in.color, 1.0);
}
