// The 3D view: instanced lit meshes (unit sphere and unit cylinder, placed by a per-instance
// matrix) and coloured lines (grid, lab axes, marker error lines).

struct Globals {
    view_proj: mat4x4<f32>,
    eye: vec4<f32>,
    // xyz: direction towards the key light (world); w unused.
    light: vec4<f32>,
    // xyz: the lab's up axis; w: 1 when the target stores linear colour and needs gamma here.
    up_gamma: vec4<f32>,
};

@group(0) @binding(0) var<uniform> g: Globals;

struct MeshIn {
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) m0: vec4<f32>,
    @location(3) m1: vec4<f32>,
    @location(4) m2: vec4<f32>,
    @location(5) m3: vec4<f32>,
    @location(6) colour: vec4<f32>,
};

struct MeshOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) normal: vec3<f32>,
    @location(1) world: vec3<f32>,
    @location(2) colour: vec4<f32>,
};

@vertex
fn vs_mesh(v: MeshIn) -> MeshOut {
    let m = mat4x4<f32>(v.m0, v.m1, v.m2, v.m3);
    let world = m * vec4<f32>(v.position, 1.0);
    var out: MeshOut;
    out.clip = g.view_proj * world;
    out.world = world.xyz;
    out.normal = normalize((m * vec4<f32>(v.normal, 0.0)).xyz);
    out.colour = v.colour;
    return out;
}

fn encode(c: vec3<f32>) -> vec3<f32> {
    // Lighting is computed in linear light; a non-sRGB target gets the sRGB curve here.
    if (g.up_gamma.w > 0.5) {
        return pow(c, vec3<f32>(1.0 / 2.2));
    }
    return c;
}

@fragment
fn fs_mesh(v: MeshOut) -> @location(0) vec4<f32> {
    let n = normalize(v.normal);
    let l = normalize(g.light.xyz);
    let up = normalize(g.up_gamma.xyz);
    // Soft lighting: a hemisphere ambient (sky above, ground below), a key light, a rim.
    let hemi = mix(0.28, 0.55, 0.5 + 0.5 * dot(n, up));
    let key = 0.6 * max(dot(n, l), 0.0);
    let view = normalize(g.eye.xyz - v.world);
    let rim = 0.15 * pow(1.0 - max(dot(n, view), 0.0), 3.0);
    let base = v.colour.rgb;
    let lit = base * (hemi + key) + vec3<f32>(rim);
    return vec4<f32>(encode(lit), v.colour.a);
}

struct LineIn {
    @location(0) position: vec3<f32>,
    @location(1) colour: vec4<f32>,
};

struct LineOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) colour: vec4<f32>,
};

@vertex
fn vs_line(v: LineIn) -> LineOut {
    var out: LineOut;
    out.clip = g.view_proj * vec4<f32>(v.position, 1.0);
    out.colour = v.colour;
    return out;
}

@fragment
fn fs_line(v: LineOut) -> @location(0) vec4<f32> {
    return vec4<f32>(encode(v.colour.rgb), v.colour.a);
}
