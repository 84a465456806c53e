//! A plain CPU implementation of the soft model in f64: one pixel at a time, every triangle,
//! no binning. Slow and clear, for tests. Derivatives come from forward-mode dual numbers, a
//! method independent of the GPU's hand-written reverse pass; a scene of several objects takes
//! one forward pass per object, whose pose carries the tangents while the others' are constant.

use nalgebra::Vector3;
use softpose_core::{Pose, RgbaImage};

use super::dual::{Dual, Real};
use super::model::{SoftModel, WEIGHT_CUTOFF, view_level};
use super::{LossGrad, SceneLossGrad, SoftImage};

struct Vert<R> {
    u: R,
    v: R,
    zn: R,
    shade: R,
    valid: bool,
    /// Camera-frame position (values only): for back-face culling.
    cam: [f64; 3],
}

type V3<R> = [R; 3];

fn cross<R: Real>(a: V3<R>, b: V3<R>) -> V3<R> {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// Projects every object's mesh at its pose, object `moving` perturbed by theta = (dt, omega):
/// world position t + dt + exp(omega) R p. Derivatives at theta = 0 are exact with
/// exp(omega) ~ I + [omega]x.
fn vertices<R: Real>(m: &SoftModel, poses: &[Pose], theta: [R; 6], moving: usize) -> Vec<Vert<R>> {
    assert_eq!(
        poses.len(),
        m.objects.len(),
        "the reference needs one pose per object of the model"
    );
    let zero = [R::cst(0.0); 6];
    m.objects
        .iter()
        .zip(poses)
        .enumerate()
        .flat_map(|(o, (obj, pose))| {
            let th = if o == moving { theta } else { zero };
            object_vertices(m, obj.vertices.clone(), pose, th)
        })
        .collect()
}

fn object_vertices<R: Real>(
    m: &SoftModel,
    range: std::ops::Range<usize>,
    pose: &Pose,
    theta: [R; 6],
) -> Vec<Vert<R>> {
    let rc = m.camera_rotation();
    let tc = m.camera.camera_from_world().translation.vector;
    let k = &m.camera.intrinsics;
    let rot = pose.rotation().to_rotation_matrix();
    let t = pose.translation();
    let omega = [theta[3], theta[4], theta[5]];
    let c = |x: f64| R::cst(x);
    let l = m.light.direction.map(c);
    m.positions[range.clone()]
        .iter()
        .zip(&m.normals[range])
        .map(|(p, n)| {
            let q = rot * Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            let q = [c(q.x), c(q.y), c(q.z)];
            let wq = cross(omega, q);
            let pw: V3<R> = std::array::from_fn(|i| c(t[i]) + theta[i] + q[i] + wq[i]);
            let pc: V3<R> = std::array::from_fn(|i| {
                c(rc[(i, 0)]) * pw[0] + c(rc[(i, 1)]) * pw[1] + c(rc[(i, 2)]) * pw[2] + c(tc[i])
            });
            let nw = rot * Vector3::new(n[0] as f64, n[1] as f64, n[2] as f64);
            let nw = [c(nw.x), c(nw.y), c(nw.z)];
            let wn = cross(omega, nw);
            let nw: V3<R> = std::array::from_fn(|i| nw[i] + wn[i]);
            let ndotl = nw[0] * l[0] + nw[1] * l[1] + nw[2] * l[2];
            let lit = if ndotl.val() > 0.0 { ndotl } else { c(0.0) };
            Vert {
                u: c(k.fx) * pc[0] / pc[2] + c(k.cx),
                v: c(k.fy) * pc[1] / pc[2] + c(k.cy),
                zn: (c(m.far) - pc[2]) / c(m.far - m.near),
                shade: c(m.light.ambient) + c(m.light.directional) * lit,
                valid: pc[2].val() > m.near,
                cam: pc.map(|v| v.val()),
            }
        })
        .collect()
}

/// Edges shorter than this (squared pixels) are points, and triangles thinner than this (their
/// smallest altitude, pixels) have no inside: their barycentrics are too ill-conditioned for
/// f32 (a lying can's end caps are such slivers). A pixel inside so thin a triangle is within
/// half that altitude of an edge, so coverage changes by under 1e-6 when the rule applies. The
/// GPU follows the same rules.
pub const MIN_EDGE2: f64 = 1e-8;
/// The smallest altitude (pixels) of a triangle that has an inside; see [`MIN_EDGE2`].
pub const MIN_ALTITUDE: f64 = 1e-3;

struct Geom<R> {
    inside: bool,
    d2: R,
    w: [R; 3],
}

/// Distance from pixel centre (px, py) to a screen triangle and the barycentric weights of the
/// triangle point used for its attributes (the pixel itself inside, the nearest boundary point
/// outside).
fn geometry<R: Real>(px: f64, py: f64, a: [(R, R); 3]) -> Geom<R> {
    let c = |x: f64| R::cst(x);
    let (p0, p1) = (c(px), c(py));
    let mut best = (f64::INFINITY, c(0.0), 0usize, c(0.0));
    for k in 0..3 {
        let (ax, ay) = a[k];
        let (bx, by) = a[(k + 1) % 3];
        let (ex, ey) = (bx - ax, by - ay);
        let len2 = ex * ex + ey * ey;
        // A point-like edge: its nearest point is its start.
        let t = if len2.val() > MIN_EDGE2 {
            ((p0 - ax) * ex + (p1 - ay) * ey) / len2
        } else {
            c(0.0)
        };
        let t = if t.val() < 0.0 {
            c(0.0)
        } else if t.val() > 1.0 {
            c(1.0)
        } else {
            t
        };
        let (qx, qy) = (ax + t * ex, ay + t * ey);
        let d2 = (p0 - qx).sqr() + (p1 - qy).sqr();
        if d2.val() < best.0 {
            best = (d2.val(), d2, k, t);
        }
    }
    let cr = |x0: R, y0: R, x1: R, y1: R| x0 * y1 - y0 * x1;
    let rel: [(R, R); 3] = std::array::from_fn(|k| (a[k].0 - p0, a[k].1 - p1));
    let area2 = cr(
        a[1].0 - a[0].0,
        a[1].1 - a[0].1,
        a[2].0 - a[0].0,
        a[2].1 - a[0].1,
    );
    let n: [R; 3] = std::array::from_fn(|k| {
        let (x, y) = (rel[(k + 1) % 3], rel[(k + 2) % 3]);
        cr(x.0, x.1, y.0, y.1)
    });
    let s = area2.val();
    let longest = (0..3)
        .map(|k| {
            (a[(k + 1) % 3].0.val() - a[k].0.val()).hypot(a[(k + 1) % 3].1.val() - a[k].1.val())
        })
        .fold(0.0, f64::max);
    let inside = s.abs() > MIN_ALTITUDE * longest && n.iter().all(|nk| nk.val() * s >= 0.0);
    let (_, d2, k, t) = best;
    let w = if inside {
        n.map(|nk| nk / area2)
    } else {
        let mut w = [c(0.0); 3];
        w[k] = c(1.0) - t;
        w[(k + 1) % 3] = t;
        w
    };
    Geom { inside, d2, w }
}

/// Bilinear, clamp-to-edge, texel centres at (i + 0.5) / width.
fn bilinear<R: Real>(tex: &RgbaImage, u: R, v: R) -> V3<R> {
    let (w, h) = (tex.width as i64, tex.height as i64);
    let x = u * R::cst(w as f64) - R::cst(0.5);
    let y = v * R::cst(h as f64) - R::cst(0.5);
    let (x0, y0) = (x.val().floor(), y.val().floor());
    let (fx, fy) = (x - R::cst(x0), y - R::cst(y0));
    let texel = |i: f64, j: f64| {
        let px = tex.pixel(
            (i as i64).clamp(0, w - 1) as u32,
            (j as i64).clamp(0, h - 1) as u32,
        );
        [0, 1, 2].map(|c| R::cst(px[c] as f64 / 255.0))
    };
    let (t00, t10, t01, t11) = (
        texel(x0, y0),
        texel(x0 + 1.0, y0),
        texel(x0, y0 + 1.0),
        texel(x0 + 1.0, y0 + 1.0),
    );
    let one = R::cst(1.0);
    std::array::from_fn(|c| {
        (one - fx) * (one - fy) * t00[c]
            + fx * (one - fy) * t10[c]
            + (one - fx) * fy * t01[c]
            + fx * fy * t11[c]
    })
}

/// Object `o`'s texture at `uv`: bilinear at its one level, or with `view_mips` blended
/// between the two levels about the level of the triangle of screen vertices `screen` and
/// texture coordinates `uvs` (see [`view_level`]; held fixed: its derivative is not taken).
fn sample<R: Real>(
    m: &SoftModel,
    o: usize,
    screen: [[f64; 2]; 3],
    uvs: [[f32; 2]; 3],
    uv: [R; 2],
) -> V3<R> {
    let obj = &m.objects[o];
    if !m.view_mips || obj.coarser.is_empty() {
        return bilinear(&obj.texture, uv[0], uv[1]);
    }
    let levels = 1 + obj.coarser.len();
    let size = [obj.texture.width as f64, obj.texture.height as f64];
    let lam = view_level(screen, uvs.map(|q| q.map(f64::from)), size, levels as u32);
    let l0 = lam.floor() as usize;
    let f = lam - l0 as f64;
    let level = |k: usize| match k.min(levels - 1) {
        0 => &obj.texture,
        k => &obj.coarser[k - 1],
    };
    let (a, b) = (
        bilinear(level(l0), uv[0], uv[1]),
        bilinear(level(l0 + 1), uv[0], uv[1]),
    );
    std::array::from_fn(|c| a[c] * R::cst(1.0 - f) + b[c] * R::cst(f))
}

/// Colour (rgb in [0, 1]) and silhouette A of pixel (i, j).
/// A back face (wound clockwise on screen) is culled when the cosine between its normal and the
/// line of sight to it exceeds this: it clearly faces away (`shaders/soft_triangles.wgsl` uses
/// the same rule); those seen nearly edge-on make the silhouette's rim and stay.
pub const CULL_COS: f64 = 0.2;

/// Whether the triangle of vertices `vs` is a back face [`CULL_COS`] culls.
fn culled<R: Real>(vs: [&Vert<R>; 3]) -> bool {
    let (us, ws) = (vs.map(|v| v.u.val()), vs.map(|v| v.v.val()));
    let area2 = (us[1] - us[0]) * (ws[2] - ws[0]) - (ws[1] - ws[0]) * (us[2] - us[0]);
    if area2 <= 0.0 {
        return false;
    }
    let p = vs.map(|v| Vector3::from(v.cam));
    let n = (p[1] - p[0]).cross(&(p[2] - p[0]));
    let mid = p[0] + p[1] + p[2];
    n.dot(&mid).abs() > CULL_COS * n.norm() * mid.norm()
}

fn pixel<R: Real>(m: &SoftModel, verts: &[Vert<R>], i: u32, j: u32) -> (V3<R>, R) {
    let c = |x: f64| R::cst(x);
    let (px, py) = (i as f64 + 0.5, j as f64 + 0.5);
    let bgp = m.background.pixel(i, j);
    let bg = [0, 1, 2].map(|k| bgp[k] as f64 / 255.0);
    let mut log_p = c(0.0);
    let mut mx = m.background_depth;
    let mut cands = vec![];
    let cut = m.cutoff_d2.sqrt();
    let triangles = m
        .objects
        .iter()
        .enumerate()
        .flat_map(|(o, obj)| obj.triangles.clone().map(move |ti| (o, ti)));
    for (o, ti) in triangles {
        let t = m.triangles[ti];
        let vs = t.map(|k| &verts[k as usize]);
        if vs.iter().any(|v| !v.valid) {
            continue;
        }
        // Farther than the cut-off from the triangle's box: the test below would skip it too.
        let us = vs.map(|v| v.u.val());
        let ws = vs.map(|v| v.v.val());
        if m.cull_back_faces && culled(vs) {
            continue;
        }
        if px < us.iter().fold(f64::INFINITY, |a, &b| a.min(b)) - cut
            || px > us.iter().fold(f64::NEG_INFINITY, |a, &b| a.max(b)) + cut
            || py < ws.iter().fold(f64::INFINITY, |a, &b| a.min(b)) - cut
            || py > ws.iter().fold(f64::NEG_INFINITY, |a, &b| a.max(b)) + cut
        {
            continue;
        }
        let g = geometry(px, py, vs.map(|v| (v.u, v.v)));
        if !g.inside && g.d2.val() > m.cutoff_d2 {
            continue;
        }
        let x = if g.inside {
            g.d2 / c(m.sigma)
        } else {
            -g.d2 / c(m.sigma)
        };
        log_p = log_p - x.softplus();
        let log_d = -(-x).softplus();
        let z = g.w[0] * vs[0].zn + g.w[1] * vs[1].zn + g.w[2] * vs[2].zn;
        let l = z + c(m.gamma * m.coverage_exponent) * log_d;
        mx = mx.max(l.val());
        cands.push((o, ti, g, l));
    }
    let floor = m.gamma * WEIGHT_CUTOFF.ln();
    let (mut se, mut sc) = (c(0.0), [c(0.0); 3]);
    for (o, ti, g, l) in &cands {
        if l.val() - mx < floor {
            continue;
        }
        let t = m.triangles[*ti];
        let vs = t.map(|k| &verts[k as usize]);
        let e = ((*l - c(mx)) / c(m.gamma)).exp();
        let uv: [R; 2] = std::array::from_fn(|a| {
            let mut s = c(0.0);
            for k in 0..3 {
                s = s + g.w[k] * c(m.uvs[t[k] as usize][a] as f64);
            }
            s
        });
        let shade = g.w[0] * vs[0].shade + g.w[1] * vs[1].shade + g.w[2] * vs[2].shade;
        let screen = vs.map(|v| [v.u.val(), v.v.val()]);
        let tex = sample(m, *o, screen, t.map(|k| m.uvs[k as usize]), uv);
        se = se + e;
        for k in 0..3 {
            sc[k] = sc[k] + e * (tex[k] * shade).min1();
        }
    }
    let eb = c(((m.background_depth - mx) / m.gamma).exp());
    let alpha = c(1.0) - log_p.exp();
    let colour = std::array::from_fn(|k| {
        let f = (sc[k] + eb * c(bg[k])) / (se + eb);
        alpha * f + (c(1.0) - alpha) * c(bg[k])
    });
    (colour, alpha)
}

/// The soft image (RGB colour, alpha = silhouette) at `pose` (a one-object model).
pub fn render(m: &SoftModel, pose: &Pose) -> SoftImage {
    render_scene(m, std::slice::from_ref(pose))
}

/// The soft image of a scene, one pose per object of the model.
pub fn render_scene(m: &SoftModel, poses: &[Pose]) -> SoftImage {
    let verts = vertices::<f64>(m, poses, [0.0; 6], 0);
    let mut data = Vec::with_capacity((m.width * m.height * 4) as usize);
    for j in 0..m.height {
        for i in 0..m.width {
            let (col, a) = pixel(m, &verts, i, j);
            data.extend([col[0] as f32, col[1] as f32, col[2] as f32, a as f32]);
        }
    }
    SoftImage {
        width: m.width,
        height: m.height,
        data,
    }
}

fn loss_generic<R: Real>(
    m: &SoftModel,
    poses: &[Pose],
    observed: &RgbaImage,
    theta: [R; 6],
    moving: usize,
) -> R {
    let verts = vertices(m, poses, theta, moving);
    let mut sum = R::cst(0.0);
    for j in 0..m.height {
        for i in 0..m.width {
            let (col, _) = pixel(m, &verts, i, j);
            let o = observed.pixel(i, j);
            for k in 0..3 {
                sum = sum + (col[k] - R::cst(o[k] as f64 / 255.0)).abs();
            }
        }
    }
    sum * R::cst(super::loss::scale(m.width, m.height))
}

/// meanL1 (0-255 scale) against `observed` (at the soft size), in f64 (a one-object model).
pub fn loss(m: &SoftModel, pose: &Pose, observed: &RgbaImage) -> f64 {
    loss_scene(m, std::slice::from_ref(pose), observed)
}

/// meanL1 of a scene (one pose per object) against `observed`, in f64.
pub fn loss_scene(m: &SoftModel, poses: &[Pose], observed: &RgbaImage) -> f64 {
    loss_generic::<f64>(m, poses, observed, [0.0; 6], 0)
}

/// meanL1 and its gradient with respect to (dt, omega), by dual numbers (a one-object model).
pub fn loss_grad(m: &SoftModel, pose: &Pose, observed: &RgbaImage) -> LossGrad {
    loss_grad_scene(m, std::slice::from_ref(pose), observed).object(0)
}

/// meanL1 of a scene and its gradient by each object's (dt, omega): one dual-number pass per
/// object.
pub fn loss_grad_scene(m: &SoftModel, poses: &[Pose], observed: &RgbaImage) -> SceneLossGrad {
    let theta: [Dual; 6] = std::array::from_fn(|i| Dual::var(0.0, i));
    let mut loss = 0.0;
    let grads = (0..m.objects.len())
        .map(|o| {
            let l = loss_generic(m, poses, observed, theta, o);
            loss = l.v;
            l.d
        })
        .collect();
    SceneLossGrad { loss, grads }
}

/// Each pixel's share of meanL1 and of its gradient, row-major: a gradient map (a one-object
/// model).
pub fn pixel_loss_grads(m: &SoftModel, pose: &Pose, observed: &RgbaImage) -> Vec<LossGrad> {
    pixel_loss_grads_scene(m, std::slice::from_ref(pose), observed, 0)
}

/// Each pixel's share of a scene's meanL1 and of its gradient by object `object`'s theta.
pub fn pixel_loss_grads_scene(
    m: &SoftModel,
    poses: &[Pose],
    observed: &RgbaImage,
    object: usize,
) -> Vec<LossGrad> {
    let theta: [Dual; 6] = std::array::from_fn(|i| Dual::var(0.0, i));
    let verts = vertices(m, poses, theta, object);
    let scale = super::loss::scale(m.width, m.height);
    let mut out = Vec::with_capacity((m.width * m.height) as usize);
    for j in 0..m.height {
        for i in 0..m.width {
            let (col, _) = pixel(m, &verts, i, j);
            let o = observed.pixel(i, j);
            let mut s = Dual::cst(0.0);
            for k in 0..3 {
                s = s + (col[k] - Dual::cst(o[k] as f64 / 255.0)).abs();
            }
            out.push(LossGrad {
                loss: s.v * scale,
                grad: s.d.map(|d| d * scale),
            });
        }
    }
    out
}
