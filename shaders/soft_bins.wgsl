// Soft renderer, pass 3 of 4: per pose and screen tile, the list of triangles whose grown box
// overlaps the tile, in triangle order (so every pixel sums in the same order on every run).
// Lists are carved out of one pool by an atomic counter; a full pool sets the overflow flag and
// the host retries with a larger one.

@group(0) @binding(1) var<storage, read> boxes: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> bounds: array<i32>;
// Per pose and tile: (offset into the pool, count).
@group(0) @binding(3) var<storage, read_write> ranges: array<vec2<u32>>;
@group(0) @binding(4) var<storage, read_write> pool: array<u32>;
// [0]: pool entries requested, [1]: overflow flag.
@group(0) @binding(5) var<storage, read_write> head: array<atomic<u32>>;

fn overlaps(bb: vec4<f32>, lo: vec2<f32>, hi: vec2<f32>) -> bool {
    return bb.x <= hi.x && bb.z >= lo.x && bb.y <= hi.y && bb.w >= lo.y;
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let tile = gid.x;
    let b = gid.y;
    let tiles_x = params.tiles_x;
    let ntiles = tiles_x * params.tiles_y;
    if (tile >= ntiles) {
        return;
    }
    let out = b * ntiles + tile;
    let tx = tile % tiles_x;
    let ty = tile / tiles_x;
    if (i32(tx) < bounds[b * 4u] || i32(tx) > bounds[b * 4u + 2u]
        || i32(ty) < bounds[b * 4u + 1u] || i32(ty) > bounds[b * 4u + 3u]) {
        ranges[out] = vec2<u32>(0u, 0u);
        return;
    }
    // Centres of the tile's first and last pixels.
    let lo = vec2<f32>(f32(tx * TILE), f32(ty * TILE)) + vec2<f32>(0.5);
    let last = vec2<u32>(min(tx * TILE + TILE - 1u, params.width - 1u), min(ty * TILE + TILE - 1u, params.height - 1u));
    let hi = vec2<f32>(last) + vec2<f32>(0.5);
    let nt = params.triangles;
    var count = 0u;
    for (var ti = 0u; ti < nt; ti++) {
        if (overlaps(boxes[b * nt + ti], lo, hi)) {
            count++;
        }
    }
    let offset = atomicAdd(&head[0], count);
    if (offset + count > params.pool_capacity) {
        atomicMax(&head[1], 1u);
        ranges[out] = vec2<u32>(0u, 0u);
        return;
    }
    var k = offset;
    for (var ti = 0u; ti < nt; ti++) {
        if (overlaps(boxes[b * nt + ti], lo, hi)) {
            pool[k] = ti;
            k++;
        }
    }
    ranges[out] = vec2<u32>(offset, count);
}
