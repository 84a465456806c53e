// Soft renderer, pass 2 of 4: each triangle's screen box, grown by the cut-off distance, and the
// range of screen tiles the whole object can touch (integer atomics: order-independent).

@group(0) @binding(1) var<storage, read> tris: array<vec4<u32>>;
@group(0) @binding(2) var<storage, read> recs: array<VertexRec>;
@group(0) @binding(3) var<storage, read> vals: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> boxes: array<vec4<f32>>;
// Per pose: min tile x, min tile y, max tile x, max tile y.
@group(0) @binding(5) var<storage, read_write> bounds: array<atomic<i32>>;

// A back face is culled when the cosine between its normal and the line of sight exceeds this.
const CULL_COS: f32 = 0.2;

// The camera-frame point seen at screen position `s` (pixels) and depth `z`.
fn camera_point(s: vec2<f32>, z: f32) -> vec3<f32> {
    return vec3<f32>((s - params.principal) * z / params.focal, z);
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let ti = gid.x;
    let b = gid.y;
    let nt = params.triangles;
    if (ti >= nt) {
        return;
    }
    let nv = params.vertices;
    let t = tris[ti];
    let i = b * nv + vec3<u32>(t.x, t.y, t.z);
    let near = params.near;
    // An empty box (min > max) for triangles that cannot be drawn.
    var bb = vec4<f32>(1e30, 1e30, -1e30, -1e30);
    if (recs[i.x].m_z.w > near && recs[i.y].m_z.w > near && recs[i.z].m_z.w > near) {
        let cut = params.cutoff_d;
        let s0 = vals[i.x].xy;
        let s1 = vals[i.y].xy;
        let s2 = vals[i.z].xy;
        // Twice the signed screen area: negative for a triangle wound counter-clockwise as the
        // camera sees it (y points down), the mesh's front faces. Only back faces that clearly
        // face away are culled: those seen nearly edge-on make the silhouette's rim.
        let e1 = s1 - s0;
        let e2 = s2 - s0;
        let area2 = e1.x * e2.y - e1.y * e2.x;
        var culled = false;
        if (params.cull_back_faces != 0u && area2 > 0.0) {
            let c0 = camera_point(s0, recs[i.x].m_z.w);
            let c1 = camera_point(s1, recs[i.y].m_z.w);
            let c2 = camera_point(s2, recs[i.z].m_z.w);
            let n = cross(c1 - c0, c2 - c0);
            let mid = c0 + c1 + c2;
            culled = abs(dot(n, mid)) > CULL_COS * length(n) * length(mid);
        }
        let lo = min(min(s0, s1), s2) - vec2<f32>(cut);
        let hi = max(max(s0, s1), s2) + vec2<f32>(cut);
        // Pixels whose centres fall in the box.
        let wh = vec2<f32>(f32(params.width), f32(params.height));
        let p0 = max(ceil(lo - vec2<f32>(0.5)), vec2<f32>(0.0));
        let p1 = min(floor(hi - vec2<f32>(0.5)), wh - vec2<f32>(1.0));
        if (all(p0 <= p1) && !culled) {
            bb = vec4<f32>(lo, hi);
            let t0 = vec2<i32>(p0) / i32(TILE);
            let t1 = vec2<i32>(p1) / i32(TILE);
            atomicMin(&bounds[b * 4u + 0u], t0.x);
            atomicMin(&bounds[b * 4u + 1u], t0.y);
            atomicMax(&bounds[b * 4u + 2u], t1.x);
            atomicMax(&bounds[b * 4u + 3u], t1.y);
        }
    }
    boxes[b * nt + ti] = bb;
}
