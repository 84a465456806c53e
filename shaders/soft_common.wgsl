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
    // Vertices and triangles of all objects together.
    vertices: u32,
    triangles: u32,
    // Scenes in the batch, and objects (poses) per scene.
    poses: u32,
    objects: u32,
    pool_capacity: u32,
    // The first object's texture size (texels), read from here when it is the only object.
    texture_width: u32,
    texture_height: u32,
    // 1: triangles facing away from the camera are skipped (their box is empty).
    cull_back_faces: u32,
    // The first object's mip levels in the texture buffer (1 without view mips).
    texture_levels: u32,
    // 1: each pixel samples its triangle's on-screen mip level (SoftModel::view_mips).
    view_mips: u32,
}

// One object's pose in one scene of the batch (scene b's object o is record b * objects + o).
struct PoseRec {
    world_from_object: mat4x4<f32>,
    // The pose's light: unit world direction towards it; the shade is
    // ambient + directional * max(n.l, 0).
    light_dir: vec3<f32>,
    ambient: f32,
    directional: f32,
    // The background's normalised depth relative to the scene's reference depth, the centre of
    // its first object: the passes work in depths relative to it, and the host takes the
    // differences in f64. Read from the scene's first record only.
    background_depth: f32,
    // This object centre's normalised depth relative to the reference (0 for the first).
    depth_offset: f32,
}

// Per pose and vertex, besides its value (u, v, zn relative to the reference depth, shade): what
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
