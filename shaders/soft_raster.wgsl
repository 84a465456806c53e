// Soft renderer, pass 4 of 4: one workgroup per pose and tile, one invocation per pixel.
// `render` writes the soft image; `loss_grad` writes each tile's share of meanL1 and of its
// gradient. The gradient is a local reverse step per pixel (adjoints of the pixel's colour back
// to the triangles' screen-space vertices, then by the chain rule through each vertex's camera
// position to theta),
// reduced over the workgroup in a fixed order; the host adds the tiles up. No float atomics.

@group(0) @binding(1) var<storage, read> tris: array<vec4<u32>>;
// Only the background depth is read here.
@group(0) @binding(2) var<storage, read> poses: array<PoseRec>;
@group(0) @binding(3) var<storage, read> uvs: array<vec2<f32>>;
@group(0) @binding(4) var<storage, read> recs: array<VertexRec>;
@group(0) @binding(5) var<storage, read> vals: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read> boxes: array<vec4<f32>>;
@group(0) @binding(7) var<storage, read> ranges: array<vec2<u32>>;
@group(0) @binding(8) var<storage, read> pool: array<u32>;
// RGBA8 packed, little-endian (r in the low byte).
@group(0) @binding(9) var<storage, read> texture: array<u32>;
@group(0) @binding(10) var<storage, read> background: array<u32>;
@group(0) @binding(11) var<storage, read> observed: array<u32>;
@group(0) @binding(12) var<storage, read_write> image: array<vec4<f32>>;
// Per scene, tile and object: (loss, dL/d dt), (dL/d omega, 0), in camera axes (the host turns
// them); the loss is in the first object's slot only.
@group(0) @binding(13) var<storage, read_write> partials: array<vec4<f32>>;

// Where one object's texture lies in `texture`: its first level, then (with view mips) each
// coarser one, half the last one's size.
struct ObjectRec {
    texture_offset: u32,
    texture_width: u32,
    texture_height: u32,
    texture_levels: u32,
}
@group(0) @binding(14) var<storage, read> objects: array<ObjectRec>;

// The most objects per scene: the gradient pass keeps one accumulator per object (the host's
// `soft::gpu::MAX_OBJECTS` must agree; a test checks).
const MAX_OBJECTS: u32 = 8u;
// Where object `o`'s texture lies: the first object's from the uniforms (a storage read per
// lookup measured slower on lavapipe), the others' from `objects`.
fn object_texture(o: u32) -> ObjectRec {
    if (o == 0u) {
        return ObjectRec(0u, params.texture_width, params.texture_height, params.texture_levels);
    }
    return objects[o];
}

// Edges shorter than this (px^2) are points; triangles thinner than this (smallest altitude,
// px) have no inside, their barycentrics being too ill-conditioned for f32. The CPU reference
// uses the same rules.
const MIN_EDGE2: f32 = 1e-8;
const MIN_ALTITUDE: f32 = 1e-3;

fn cross2(a: vec2<f32>, b: vec2<f32>) -> f32 {
    return a.x * b.y - a.y * b.x;
}

// ln(1 + e^x), stable.
fn softplus(x: f32) -> f32 {
    return max(x, 0.0) + log(1.0 + exp(-abs(x)));
}

fn sigmoid(x: f32) -> f32 {
    let e = exp(-abs(x));
    return select(e / (1.0 + e), 1.0 / (1.0 + e), x >= 0.0);
}

struct Geom {
    inside: bool,
    d2: f32,
    // Barycentric weights of the attribute point.
    w: vec3<f32>,
    // Nearest edge: one-hot selectors of its start and end vertex (k and k + 1), its start
    // point and direction, its parameter, and whether that was clamped. (Selectors rather than
    // an index: per-pixel indexing of a private array measured slower on lavapipe.)
    sa: vec3<f32>,
    sb: vec3<f32>,
    a: vec2<f32>,
    e: vec2<f32>,
    t: f32,
    clamped: bool,
    area2: f32,
}

fn geometry(p: vec2<f32>, v: array<vec2<f32>, 3>) -> Geom {
    var g: Geom;
    g.d2 = 3.0e38;
    var longest2 = 0.0;
    for (var k = 0u; k < 3u; k++) {
        let a = v[k];
        let e = v[(k + 1u) % 3u] - a;
        let len2 = dot(e, e);
        longest2 = max(longest2, len2);
        // A point-like edge: its nearest point is its start (and t does not move).
        let point = len2 <= MIN_EDGE2;
        let traw = select(dot(p - a, e) / len2, 0.0, point);
        let t = clamp(traw, 0.0, 1.0);
        let r = p - (a + t * e);
        let d2 = dot(r, r);
        if (d2 < g.d2) {
            g.d2 = d2;
            g.sa = vec3<f32>(vec3<u32>(k) == vec3<u32>(0u, 1u, 2u));
            g.sb = vec3<f32>(vec3<u32>((k + 1u) % 3u) == vec3<u32>(0u, 1u, 2u));
            g.a = a;
            g.e = e;
            g.t = t;
            g.clamped = point || traw < 0.0 || traw > 1.0;
        }
    }
    let r0 = v[0] - p;
    let r1 = v[1] - p;
    let r2 = v[2] - p;
    g.area2 = cross2(v[1] - v[0], v[2] - v[0]);
    let n = vec3<f32>(cross2(r1, r2), cross2(r2, r0), cross2(r0, r1));
    g.inside = abs(g.area2) > MIN_ALTITUDE * sqrt(longest2) && all(n * g.area2 >= vec3<f32>(0.0));
    if (g.inside) {
        g.w = n / g.area2;
    } else {
        g.w = (1.0 - g.t) * g.sa + g.t * g.sb;
    }
    return g;
}

fn texel(obj: ObjectRec, x: i32, y: i32) -> vec3<f32> {
    let w = i32(obj.texture_width);
    let h = i32(obj.texture_height);
    let i = clamp(y, 0, h - 1) * w + clamp(x, 0, w - 1);
    return unpack4x8unorm(texture[obj.texture_offset + u32(i)]).rgb;
}

struct Sample {
    c: vec3<f32>,
    du: vec3<f32>,
    dv: vec3<f32>,
}

// Bilinear, clamp-to-edge, texel centres at (i + 0.5) / width; with its uv derivatives.
fn sample_texture(obj: ObjectRec, uv: vec2<f32>) -> Sample {
    let size = vec2<f32>(f32(obj.texture_width), f32(obj.texture_height));
    let xy = uv * size - vec2<f32>(0.5);
    let f0 = floor(xy);
    let f = xy - f0;
    let i = vec2<i32>(f0);
    let t00 = texel(obj, i.x, i.y);
    let t10 = texel(obj, i.x + 1, i.y);
    let t01 = texel(obj, i.x, i.y + 1);
    let t11 = texel(obj, i.x + 1, i.y + 1);
    var s: Sample;
    s.c = mix(mix(t00, t10, f.x), mix(t01, t11, f.x), f.y);
    s.du = size.x * ((t10 - t00) * (1.0 - f.y) + (t11 - t01) * f.y);
    s.dv = size.y * ((t01 - t00) * (1.0 - f.x) + (t11 - t10) * f.x);
    return s;
}

// Twice the screen area (px^2) at or below which a triangle takes the coarsest level (the host's
// `VIEW_MIN_AREA2`).
const VIEW_MIN_AREA2: f32 = 1e-6;

// The mip level (fractional, from the object's first) a GPU samples the triangle of screen
// vertices `v` and texture coordinates `uv` at: log2 of the longer of its texel steps per pixel
// along x and y (the host's `view_level`).
fn view_level(obj: ObjectRec, v: array<vec2<f32>, 3>, uv: array<vec2<f32>, 3>) -> f32 {
    let top = f32(obj.texture_levels - 1u);
    let size = vec2<f32>(f32(obj.texture_width), f32(obj.texture_height));
    let e1 = v[1] - v[0];
    let e2 = v[2] - v[0];
    let t1 = (uv[1] - uv[0]) * size;
    let t2 = (uv[2] - uv[0]) * size;
    let det = cross2(e1, e2);
    if (abs(det) <= VIEW_MIN_AREA2) {
        return top;
    }
    let dx = (e2.y * t1 - e1.y * t2) / det;
    let dy = (e1.x * t2 - e2.x * t1) / det;
    return min(log2(max(max(length(dx), length(dy)), 1.0)), top);
}

// Level `k` of an object's texture (as a one-level record).
fn texture_level(obj: ObjectRec, k: u32) -> ObjectRec {
    var out = ObjectRec(obj.texture_offset, obj.texture_width, obj.texture_height, 1u);
    for (var j = 0u; j < k; j++) {
        out.texture_offset += out.texture_width * out.texture_height;
        out.texture_width = max(out.texture_width / 2u, 1u);
        out.texture_height = max(out.texture_height / 2u, 1u);
    }
    return out;
}

// The object's texture at `uv`: bilinear at its first level, or with view mips blended between
// the two levels about the triangle's on-screen level (held fixed in the derivatives).
fn sample_object(obj: ObjectRec, v: array<vec2<f32>, 3>, uvs: array<vec2<f32>, 3>, uv: vec2<f32>) -> Sample {
    if (params.view_mips == 0u || obj.texture_levels <= 1u) {
        return sample_texture(obj, uv);
    }
    let lam = view_level(obj, v, uvs);
    let l0 = floor(lam);
    let f = lam - l0;
    let a = sample_texture(texture_level(obj, u32(l0)), uv);
    let b = sample_texture(texture_level(obj, min(u32(l0) + 1u, obj.texture_levels - 1u)), uv);
    var s: Sample;
    s.c = mix(a.c, b.c, f);
    s.du = mix(a.du, b.du, f);
    s.dv = mix(a.dv, b.dv, f);
    return s;
}

// One pixel-triangle pair as the passes see it.
struct Pair {
    ok: bool,
    g: Geom,
    x: f32,
    l: f32,
    zn: vec3<f32>,
    shade: vec3<f32>,
    // The triangle's vertex indices and its object (w), and its screen positions.
    t: vec4<u32>,
    v: array<vec2<f32>, 3>,
}

fn pair(b: u32, ti: u32, p: vec2<f32>) -> Pair {
    var out: Pair;
    out.ok = false;
    let bb = boxes[b * params.triangles + ti];
    if (p.x < bb.x || p.x > bb.z || p.y < bb.y || p.y > bb.w) {
        return out;
    }
    let t = tris[ti];
    out.t = t;
    let base = b * params.vertices;
    let a0 = vals[base + t.x];
    let a1 = vals[base + t.y];
    let a2 = vals[base + t.z];
    out.v = array<vec2<f32>, 3>(a0.xy, a1.xy, a2.xy);
    out.g = geometry(p, out.v);
    if (!out.g.inside && out.g.d2 > params.cutoff_d2) {
        return out;
    }
    out.ok = true;
    out.x = select(-out.g.d2, out.g.d2, out.g.inside) / params.sigma;
    out.zn = vec3<f32>(a0.z, a1.z, a2.z);
    out.shade = vec3<f32>(a0.w, a1.w, a2.w);
    // l = z + gamma k ln D: the log softmax weight, times gamma.
    out.l = dot(out.g.w, out.zn) - params.coverage_gamma * softplus(-out.x);
    return out;
}

struct Colour {
    c: vec3<f32>,
    t: Sample,
    s: f32,
    uv: array<vec2<f32>, 3>,
}

fn colour(q: Pair) -> Colour {
    let t = q.t;
    var out: Colour;
    out.uv = array<vec2<f32>, 3>(uvs[t.x], uvs[t.y], uvs[t.z]);
    let uv = q.g.w.x * out.uv[0] + q.g.w.y * out.uv[1] + q.g.w.z * out.uv[2];
    out.t = sample_object(object_texture(t.w), q.v, out.uv, uv);
    out.s = dot(q.g.w, q.shade);
    out.c = min(out.t.c * out.s, vec3<f32>(1.0));
    return out;
}

// The forward quantities of one pixel.
struct Fwd {
    m: f32,
    log_p: f32,
    se: f32,
    sc: vec3<f32>,
    eb: f32,
    f: vec3<f32>,
    a: f32,
    c: vec3<f32>,
    bg: vec3<f32>,
}

// One pass over the tile's triangles (the "online softmax"): the sums are kept relative to the
// largest log-weight m so far and rescaled when it grows. A pair is blended if it clears the
// weight floor against the running m, so pairs that a later, larger m pushes below the floor
// stay in: each weighs under WEIGHT_CUTOFF (1e-7) of the largest, about f32's resolution, and
// the gradient pass applies the floor against the final m exactly as the model states.
fn forward(b: u32, p: vec2<f32>, range: vec2<u32>, pix: u32) -> Fwd {
    var r: Fwd;
    let bg_depth = poses[b * params.objects].background_depth;
    let gamma = params.gamma;
    r.m = bg_depth;
    r.log_p = 0.0;
    r.se = 0.0;
    r.sc = vec3<f32>(0.0);
    for (var k = 0u; k < range.y; k++) {
        let q = pair(b, pool[range.x + k], p);
        if (q.ok) {
            r.log_p -= softplus(q.x);
            if (q.l - r.m >= params.weight_floor) {
                let m = max(r.m, q.l);
                let rescale = exp((r.m - m) / gamma);
                let e = exp((q.l - m) / gamma);
                r.se = r.se * rescale + e;
                r.sc = r.sc * rescale + e * colour(q).c;
                r.m = m;
            }
        }
    }
    r.bg = unpack4x8unorm(background[pix]).rgb;
    r.eb = exp((bg_depth - r.m) / gamma);
    r.f = (r.sc + r.eb * r.bg) / (r.se + r.eb);
    r.a = 1.0 - exp(r.log_p);
    r.c = r.a * r.f + (1.0 - r.a) * r.bg;
    return r;
}

struct PixelRef {
    inside: bool,
    b: u32,
    pix: u32,
    p: vec2<f32>,
    range: vec2<u32>,
}

fn locate(wg: vec3<u32>, lid: vec3<u32>) -> PixelRef {
    var r: PixelRef;
    let tiles_x = params.tiles_x;
    let tile = wg.x;
    r.b = wg.y;
    let i = (tile % tiles_x) * TILE + lid.x;
    let j = (tile / tiles_x) * TILE + lid.y;
    r.inside = i < params.width && j < params.height;
    r.pix = j * params.width + i;
    r.p = vec2<f32>(f32(i), f32(j)) + vec2<f32>(0.5);
    r.range = ranges[r.b * tiles_x * params.tiles_y + tile];
    return r;
}

@compute @workgroup_size(TILE, TILE)
fn render(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let px = locate(wg, lid);
    if (!px.inside) {
        return;
    }
    let r = forward(px.b, px.p, px.range, px.pix);
    image[px.b * params.width * params.height + px.pix] = vec4<f32>(r.c, r.a);
}

var<workgroup> red: array<vec4<f32>, 2u * TILE_PIXELS>;
// Row sums of `red` (kept apart: a row's sum must not overwrite a value another row still reads).
var<workgroup> rows: array<vec4<f32>, 2u * TILE>;

// What every pair of a pixel needs from its forward pass and its loss.
struct PixelGrad {
    loss: f32,
    r: Fwd,
    a_bar: f32,
    f_bar: vec3<f32>,
    z: f32,
    pp: f32,
}

fn pixel_grad(px: PixelRef) -> PixelGrad {
    var pg: PixelGrad;
    pg.r = forward(px.b, px.p, px.range, px.pix);
    let pl = pixel_loss(pg.r.c, unpack4x8unorm(observed[px.pix]).rgb);
    pg.loss = pl.value;
    pg.a_bar = dot(pl.grad, pg.r.f - pg.r.bg);
    pg.f_bar = pg.r.a * pl.grad;
    pg.z = pg.r.se + pg.r.eb;
    pg.pp = exp(pg.r.log_p);
    return pg;
}

// One pair's share of d loss / d theta of its object: (dt, omega), camera axes.
struct PairGrad {
    g0: vec3<f32>,
    g1: vec3<f32>,
}

fn pair_grad(px: PixelRef, pg: PixelGrad, q: Pair) -> PairGrad {
    var out: PairGrad;
    out.g0 = vec3<f32>(0.0);
    out.g1 = vec3<f32>(0.0);
    let gamma = params.gamma;
    let base = px.b * params.vertices;
    let inv_range = 1.0 / (params.far - params.near);
    let d = sigmoid(q.x);
    // From the silhouette A = 1 - exp(sum -softplus(x)): dA/dx = P D.
    var x_bar = pg.a_bar * pg.pp * d;
    let blended = q.l - pg.r.m >= params.weight_floor;
    // Deep inside the silhouette P underflows to 0: a pair outside the blend then
    // contributes exactly nothing, so skip its adjoint (most pairs of a dense mesh).
    if (!blended && x_bar == 0.0) {
        return out;
    }
    var w_bar = vec3<f32>(0.0);
    var zn_bar = vec3<f32>(0.0);
    var s_bar = vec3<f32>(0.0);
    if (blended) {
        let e = exp((q.l - pg.r.m) / gamma);
        let col = colour(q);
        let e_bar = dot(pg.f_bar, col.c - pg.r.f) / pg.z;
        let c_bar = pg.f_bar * (e / pg.z);
        let l_bar = e_bar * e / gamma;
        // l = z + gamma k ln sigmoid(x): dl/dz = 1, dl/dx = gamma k (1 - D).
        x_bar += params.coverage_gamma * l_bar * (1.0 - d);
        let unclamped = col.t.c * col.s < vec3<f32>(1.0);
        let t_bar = select(vec3<f32>(0.0), c_bar * col.s, unclamped);
        let sh_bar = dot(select(vec3<f32>(0.0), c_bar, unclamped), col.t.c);
        let uv_bar = vec2<f32>(dot(t_bar, col.t.du), dot(t_bar, col.t.dv));
        // Only differences of the weights' adjoints matter (the weights sum to 1), so take
        // them relative to vertex 0 from attribute differences: better conditioned in f32.
        let duv1 = col.uv[1] - col.uv[0];
        let duv2 = col.uv[2] - col.uv[0];
        let dzn = q.zn - vec3<f32>(q.zn.x);
        let dsh = q.shade - vec3<f32>(q.shade.x);
        w_bar = l_bar * dzn + sh_bar * dsh + vec3<f32>(0.0, dot(uv_bar, duv1), dot(uv_bar, duv2));
        zn_bar = l_bar * q.g.w;
        s_bar = sh_bar * q.g.w;
    }
    let d2_bar = select(-x_bar, x_bar, q.g.inside) / params.sigma;
    // Adjoints of the three screen-space vertices.
    let idx = array<u32, 3>(q.t.x, q.t.y, q.t.z);
    let v = q.v;
    // Adjoints of the nearest edge's start and end points, then of the three vertices.
    let edge = q.g.e;
    let pa = px.p - q.g.a;
    let rr = pa - q.g.t * edge;
    var ea = d2_bar * (-2.0 * (1.0 - q.g.t)) * rr;
    var eb = d2_bar * (-2.0 * q.g.t) * rr;
    if (!q.g.inside && !q.g.clamped) {
        let t_bar = dot(w_bar, q.g.sb - q.g.sa);
        let m2 = max(dot(edge, edge), 1e-20);
        ea += t_bar * (-(edge + pa) + 2.0 * q.g.t * edge) / m2;
        eb += t_bar * (pa - 2.0 * q.g.t * edge) / m2;
    }
    let sa = q.g.sa;
    let sb = q.g.sb;
    var vb = array<vec2<f32>, 3>(sa.x * ea + sb.x * eb, sa.y * ea + sb.y * eb, sa.z * ea + sb.z * eb);
    if (q.g.inside) {
        let n_bar = (w_bar - vec3<f32>(dot(w_bar, q.g.w))) / q.g.area2;
        let r0 = v[0] - px.p;
        let r1 = v[1] - px.p;
        let r2 = v[2] - px.p;
        vb[1] += n_bar.x * vec2<f32>(r2.y, -r2.x);
        vb[2] += n_bar.x * vec2<f32>(-r1.y, r1.x);
        vb[2] += n_bar.y * vec2<f32>(r0.y, -r0.x);
        vb[0] += n_bar.y * vec2<f32>(-r2.y, r2.x);
        vb[0] += n_bar.z * vec2<f32>(r1.y, -r1.x);
        vb[1] += n_bar.z * vec2<f32>(-r0.y, r0.x);
    }
    // Screen (u, v) = f (x, y) / z + c and zn = (far - z) / (far - near) of the camera
    // position; the camera position moves by dt and by omega x q.
    for (var c = 0u; c < 3u; c++) {
        let rec = recs[base + idx[c]];
        let iz = rec.q_iz.w;
        let ub = vb[c];
        let uv = v[c] - params.principal;
        let g = vec3<f32>(
            params.focal.x * iz * ub.x,
            params.focal.y * iz * ub.y,
            -iz * dot(ub, uv) - zn_bar[c] * inv_range,
        );
        out.g0 += g;
        out.g1 += cross(rec.q_iz.xyz, g) + s_bar[c] * rec.m_z.xyz;
    }
    return out;
}

// Sums one object's per-pixel values over the tile and writes them as the tile's share. Called
// by every invocation (it holds barriers). The next call's writes to `red` come after this
// one's row sums (the second barrier), and its row sums after the tile sum has read `rows` (its
// first barrier).
fn reduce(wg: vec3<u32>, li: u32, o: u32, v0: vec4<f32>, v1: vec4<f32>) {
    red[li] = v0;
    red[li + TILE_PIXELS] = v1;
    // Two levels (rows, then the tile): each barrier costs a context switch per SIMD group on
    // CPU drivers, so fewer is faster than a tree.
    workgroupBarrier();
    if (li < TILE) {
        var s0 = vec4<f32>(0.0);
        var s1 = vec4<f32>(0.0);
        for (var k = 0u; k < TILE; k++) {
            s0 += red[li * TILE + k];
            s1 += red[li * TILE + k + TILE_PIXELS];
        }
        rows[li] = s0;
        rows[li + TILE] = s1;
    }
    workgroupBarrier();
    if (li == 0u) {
        var s0 = vec4<f32>(0.0);
        var s1 = vec4<f32>(0.0);
        for (var k = 0u; k < TILE; k++) {
            s0 += rows[k];
            s1 += rows[k + TILE];
        }
        let out = ((wg.y * params.tiles_x * params.tiles_y + wg.x) * params.objects + o) * 2u;
        partials[out] = s0;
        partials[out + 1u] = s1;
    }
}

// The loss and gradient of a one-object model.
@compute @workgroup_size(TILE, TILE)
fn loss_grad(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let px = locate(wg, lid);
    var loss = 0.0;
    var g0 = vec3<f32>(0.0);
    var g1 = vec3<f32>(0.0);
    if (px.inside) {
        let pg = pixel_grad(px);
        loss = pg.loss;
        for (var k = 0u; k < px.range.y; k++) {
            let q = pair(px.b, pool[px.range.x + k], px.p);
            if (q.ok) {
                let d = pair_grad(px, pg, q);
                g0 += d.g0;
                g1 += d.g1;
            }
        }
    }
    reduce(wg, li, 0u, vec4<f32>(loss, g0), vec4<f32>(g1, 0.0));
}

// The loss and the gradient by every object's pose, for a model of several objects.
@compute @workgroup_size(TILE, TILE)
fn loss_grad_objects(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let px = locate(wg, lid);
    var loss = 0.0;
    // The current object's sums; pairs come in triangle order, so object by object, and each
    // object's sums move to `acc` when the next one starts.
    var g0 = vec3<f32>(0.0);
    var g1 = vec3<f32>(0.0);
    var cur = 0u;
    var acc: array<vec4<f32>, 2u * MAX_OBJECTS>;
    if (px.inside) {
        let pg = pixel_grad(px);
        loss = pg.loss;
        for (var k = 0u; k < px.range.y; k++) {
            let q = pair(px.b, pool[px.range.x + k], px.p);
            if (!q.ok) {
                continue;
            }
            if (q.t.w != cur) {
                acc[2u * cur] += vec4<f32>(g0, 0.0);
                acc[2u * cur + 1u] += vec4<f32>(g1, 0.0);
                g0 = vec3<f32>(0.0);
                g1 = vec3<f32>(0.0);
                cur = q.t.w;
            }
            let d = pair_grad(px, pg, q);
            g0 += d.g0;
            g1 += d.g1;
        }
    }
    acc[2u * cur] += vec4<f32>(g0, 0.0);
    acc[2u * cur + 1u] += vec4<f32>(g1, 0.0);
    for (var o = 0u; o < params.objects; o++) {
        reduce(wg, li, o, vec4<f32>(select(0.0, loss, o == 0u), acc[2u * o].xyz), acc[2u * o + 1u]);
    }
}
