// Shared by the soft renderer's pipelines (prepended to each of their files).
// Units: pixels for screen positions (pixel (i, j) has its centre at (i + 0.5, j + 0.5)),
// normalised depth zn = (far - z) / (far - near) for the softmax.
// Every struct here has a Rust twin of the same member names (soft/gpu.rs); a test checks them.

struct Params {
    // Rows of the camera-from-world rotation; w holds the translation's component.
    camera_row0: vec4<f32>,
    camera_row1: vec4<f32>,
    camera_row2: vec4<f32>,
    // fx, fy and cx, cy (pixels).
    focal: vec2<f32>,
    principal: vec2<f32>,
    near: f32,
    far: f32,
    // The depth softmax's temperature.
    gamma: f32,
    // The silhouette's sharpness (px^2) and the cut-off distance beyond which a triangle is
    // ignored (px^2 and px).
    sigma: f32,
    cutoff_d2: f32,
    cutoff_d: f32,
    // gamma ln WEIGHT_CUTOFF: pairs whose log weight lies further below the largest are not blended.
    weight_floor: f32,
    // gamma * the coverage exponent.
    coverage_gamma: f32,
    // The pixel loss's scale (see soft_loss.wgsl).
    loss_scale: f32,
    width: u32,
    height: u32,
    tiles_x: u32,
    tiles_y: u32,
    vertices: u32,
    triangles: u32,
    poses: u32,
    pool_capacity: u32,
    texture_width: u32,
    texture_height: u32,
    // 1: triangles facing away from the camera are skipped (their box is empty).
    cull_back_faces: u32,
}

// One pose of the batch.
struct PoseRec {
    world_from_object: mat4x4<f32>,
    // The pose's light: unit world direction towards it; the shade is
    // ambient + directional * max(n.l, 0).
    light_dir: vec3<f32>,
    ambient: f32,
    directional: f32,
    // The background's normalised depth relative to the object's centre (the passes work in
    // depths relative to it; the host takes the difference in f64).
    background_depth: f32,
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
