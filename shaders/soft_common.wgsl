// Shared by the soft renderer's pipelines (prepended to each of their files).
// Units: pixels for screen positions (pixel (i, j) has its centre at (i + 0.5, j + 0.5)),
// normalised depth zn = (far - z) / (far - near) for the softmax.

struct Params {
    // Rows of the camera-from-world rotation; w holds the translation's component.
    cam_r0: vec4<f32>,
    cam_r1: vec4<f32>,
    cam_r2: vec4<f32>,
    // fx, fy, cx, cy (pixels).
    intr: vec4<f32>,
    // Unit world direction towards the light.
    light_dir: vec4<f32>,
    // near, far, gamma, background depth (absolute; the passes use it relative to each pose).
    depth: vec4<f32>,
    // sigma (px^2), cut-off distance^2 (px^2), cut-off distance (px), weight floor (gamma ln cutoff).
    soft: vec4<f32>,
    // ambient, directional, loss scale 255 / (3 N), gamma * coverage exponent.
    light: vec4<f32>,
    // width, height, tiles_x, tiles_y.
    size: vec4<u32>,
    // vertices, triangles, poses, pool capacity.
    counts: vec4<u32>,
    // texture width, height.
    tex: vec4<u32>,
}

// Per pose and vertex, besides its value (u, v, zn - zn of the object's centre, shade): what
// the chain rule from screen space to theta = (dt, omega) needs, in camera axes. q = the vertex's
// offset from the object's origin, iz = 1 / camera depth, m = d shade / d omega, z = camera
// depth (a vertex with z <= near invalidates its triangles).
struct VertexRec {
    q_iz: vec4<f32>,
    m_z: vec4<f32>,
}

// Screen tiles are TILE x TILE pixels, one workgroup each in the raster pass (the host's
// `soft::gpu::TILE` must agree; a test checks).
const TILE: u32 = 8u;
const TILE_PIXELS: u32 = TILE * TILE;

@group(0) @binding(0) var<uniform> params: Params;
