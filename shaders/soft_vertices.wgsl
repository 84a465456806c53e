// Soft renderer, pass 1 of 4: project every vertex of every pose; keep what the raster pass
// needs to take its screen position's, depth's and Lambert shade's derivatives by theta.

struct MeshVertex {
    position: vec3<f32>,
    // Which object of the scene the vertex belongs to.
    object: u32,
    normal: vec4<f32>,
}

@group(0) @binding(1) var<storage, read> poses: array<PoseRec>;
@group(0) @binding(2) var<storage, read> mesh: array<MeshVertex>;
@group(0) @binding(3) var<storage, read_write> recs: array<VertexRec>;
// The records' `val`s again, densely packed: the raster pass reads them for every pair.
@group(0) @binding(4) var<storage, read_write> vals: array<vec4<f32>>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let vi = gid.x;
    let b = gid.y;
    let nv = params.vertices;
    if (vi >= nv) {
        return;
    }
    let mv = mesh[vi];
    let pr = poses[b * params.objects + mv.object];
    let pose = pr.world_from_object;
    let rot = mat3x3<f32>(pose[0].xyz, pose[1].xyz, pose[2].xyz);
    let q = rot * mv.position;
    let pw = pose[3].xyz + q;
    let rc = transpose(mat3x3<f32>(params.camera_row0.xyz, params.camera_row1.xyz, params.camera_row2.xyz));
    let tc = vec3<f32>(params.camera_row0.w, params.camera_row1.w, params.camera_row2.w);
    let pc = rc * pw + tc;
    let near = params.near;
    let far = params.far;
    let fx = params.focal.x;
    let fy = params.focal.y;
    // Vertices behind the near plane invalidate their triangles (m_z.w <= near); keep the
    // arithmetic finite regardless.
    let z = max(pc.z, 1e-6);
    let iz = 1.0 / z;
    let nw = rot * mv.normal.xyz;
    let l = pr.light_dir;
    let ndl = dot(nw, l);
    let qc = rc * q;
    let val = vec4<f32>(
        fx * pc.x * iz + params.principal.x,
        fy * pc.y * iz + params.principal.y,
        // Depth relative to the scene's reference: the softmax needs differences of depths to
        // a small fraction of gamma, which absolute depths near 0.7 lose in f32. (The raster
        // pass differentiates the absolute depth; only differences enter the blend.)
        pr.depth_offset - qc.z / (far - near),
        pr.ambient + pr.directional * max(ndl, 0.0),
    );
    // d(n.l)/d omega = n x l where the light is on the face; in camera axes, like q.
    let dshade = select(0.0, pr.directional, ndl > 0.0) * (rc * cross(nw, l));
    recs[b * nv + vi] = VertexRec(vec4<f32>(qc, iz), vec4<f32>(dshade, pc.z));
    vals[b * nv + vi] = val;
}
