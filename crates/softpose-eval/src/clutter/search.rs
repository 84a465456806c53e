//! Starts for a scene of several objects from the image alone (`--init auto` with `--objects`).
//!
//! Each object kind's rest states come from physics: the object dropped alone from many
//! orientations, the distinct ways it came to rest kept. Then the objects are placed one at a
//! time, largest first, each against the objects already placed:
//!
//! 1. **Silhouettes**: every rest state at every yaw (`yaws`), centred on the pixels that differ
//!    from the empty bin, on the floor or on top of an object already placed there, drawn by a
//!    CPU rasteriser at the coarse size with the placed objects' depths, and scored by the
//!    foreground it covers that nothing placed explains, less the background it covers.
//! 2. **Soft renders**: the best distinct silhouettes rendered with colour by the coarse soft
//!    renderer beside the placed objects (the unplaced ones parked out of view).
//! 3. **Physics**: the best few settled together with the placed objects and scored at full size;
//!    the best settled scene places the object.
//!
//! A second pass places each object again with all the others in place (an object placed first
//! on the floor finds the one it lies on), under the light that scores the first pass's scene
//! best. Each object's best settled candidates of the last pass are kept for the chains'
//! re-seeding proposals.

use std::f64::consts::TAU;
use std::time::Instant;

use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use rand::Rng as _;
use softpose_core::{Camera, Error, Pose, Result, RgbaImage, rng};
use softpose_physics::Body;
use softpose_physics::bodies::PILE_SETTLE_SECONDS;
use softpose_render::soft::parked;
use softpose_render::{Light, SoftRenderer};

use super::ClutterBench;
use crate::candidates::light_hypotheses;
use crate::start::SILHOUETTE_THRESHOLD;

const REST_SALT: u64 = 0x5245_5354_5354_0000;

/// How the scene search runs; every knob with its default.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SceneSearchSettings {
    /// Yaws per rest state (default 12, 30 degrees apart).
    pub yaws: usize,
    /// Tilts (rad) of each rest state towards four headings, for objects lying on or against
    /// others (default 0.35 and 0.7; the untilted state is always tried).
    pub tilts: Vec<f64>,
    /// Drops per object kind that find its rest states (default 24: the six faces down, then
    /// seeded random orientations).
    pub rest_drops: usize,
    /// Rest states kept per kind, the most frequent first (default 8).
    pub max_rest_states: usize,
    /// Two rest states are one when their up directions in the object frame are closer (rad;
    /// default 0.25).
    pub rest_distinct_rad: f64,
    /// Silhouette centres tried per object: the foreground pixels at the stride that keeps them
    /// under this count (default 160).
    pub positions: usize,
    /// Best distinct silhouettes, each polished by hill-climbing (`polish_rounds` rounds of
    /// halving steps from 8 mm and 0.2 rad) and rendered by the coarse soft renderer (default
    /// 48).
    pub silhouettes: usize,
    /// See `silhouettes` (default 3).
    pub polish_rounds: usize,
    /// Best coarse renders settled and scored at full size (default 6).
    pub settled: usize,
    /// Placement passes (default 2).
    pub passes: usize,
    /// Soft size divided by this for the first two stages (default 2).
    pub coarse: u32,
    /// Triangles per object at the coarse size (default 300).
    pub coarse_triangles: usize,
    /// A pixel is foreground when a channel differs from the empty bin by more (0-255; default
    /// the single-can silhouette's).
    pub threshold: u8,
    /// Each object's best settled candidates kept for the re-seeding proposals (default 6).
    pub keep: usize,
    /// Choose the light among [`light_hypotheses`] after the first pass (default true).
    pub fit_light: bool,
    /// Weight of a misfit pixel's gain (one whose colour error reaches the cap): 1 counts it as
    /// a fitting one, lower weights make covering another object's pixels in the wrong colours
    /// pay less than matching the object's own (see `pixel_gain`; default 0.25).
    pub misfit_weight: f32,
}

impl Default for SceneSearchSettings {
    fn default() -> Self {
        SceneSearchSettings {
            yaws: 12,
            tilts: vec![0.35, 0.7],
            rest_drops: 24,
            max_rest_states: 8,
            rest_distinct_rad: 0.25,
            positions: 160,
            silhouettes: 48,
            polish_rounds: 3,
            settled: 6,
            passes: 2,
            coarse: 2,
            coarse_triangles: 300,
            threshold: SILHOUETTE_THRESHOLD,
            keep: 6,
            fit_light: true,
            misfit_weight: 0.25,
        }
    }
}

/// One way an object kind comes to rest on the floor.
#[derive(Clone, Debug, serde::Serialize)]
pub struct RestState {
    /// The settled rotation (any yaw).
    pub rotation: UnitQuaternion<f64>,
    /// Height of its centre above the floor's top (m).
    pub height: f64,
    /// Drops that ended in it.
    pub drops: usize,
}

/// What the scene search found.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SceneSearch {
    /// Every object's start: the last pass's settled scene.
    pub starts: Vec<Pose>,
    /// Per object, its best settled candidates of the last pass, best first (the start first).
    pub candidates: Vec<Vec<Pose>>,
    /// meanL1 of the soft render at the starts.
    pub loss: f64,
    /// The light the chains keep.
    pub light: Light,
    /// Silhouettes drawn.
    pub silhouettes: usize,
    /// Soft renders (coarse and full).
    pub renders: usize,
    /// Settles.
    pub settles: usize,
    /// Wall time (s).
    pub seconds: f64,
}

/// A hard render on the CPU at the coarse size: per pixel the nearest surface's depth along the
/// optical axis (infinite where nothing is drawn) and its colour (0-255), the soft renderer's
/// shading (texture times ambient plus directional light) without its blur.
struct Canvas {
    w: usize,
    h: usize,
    z: Vec<f32>,
    rgb: Vec<[f32; 3]>,
    /// Which object is in front (for the placed scene).
    id: Vec<Option<usize>>,
}

impl Canvas {
    fn empty(w: u32, h: u32) -> Canvas {
        let n = (w * h) as usize;
        Canvas {
            w: w as usize,
            h: h as usize,
            z: vec![f32::INFINITY; n],
            rgb: vec![[0.0; 3]; n],
            id: vec![None; n],
        }
    }

    /// The empty bin: `background`'s colours, nothing drawn.
    fn of_background(background: &RgbaImage) -> Canvas {
        let mut c = Canvas::empty(background.width, background.height);
        for (i, px) in background.data.chunks_exact(4).enumerate() {
            c.rgb[i] = [px[0] as f32, px[1] as f32, px[2] as f32];
        }
        c
    }

    fn clear_box(&mut self, [x0, y0, x1, y1]: [usize; 4]) {
        for y in y0..=y1 {
            self.z[y * self.w + x0..=y * self.w + x1].fill(f32::INFINITY);
        }
    }

    /// Draws object `obj` (index `id`) at `pose` seen by `camera` under `light` (pixel centres
    /// inside a triangle take its interpolated depth, colour and shade; the nearest is kept);
    /// returns the bounding box of the pixels touched.
    fn draw(
        &mut self,
        obj: &Textured,
        id: usize,
        pose: &Pose,
        camera: &Camera,
        light: &Light,
    ) -> Option<[usize; 4]> {
        let cam: Isometry3<f64> = camera.camera_from_world() * pose.0;
        let k = &camera.intrinsics;
        let l = Vector3::from(light.direction).normalize();
        let pts: Vec<Option<[f64; 4]>> = obj
            .positions
            .iter()
            .zip(&obj.normals)
            .map(|(p, n)| {
                let c = cam * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
                let nw = pose.rotation() * Vector3::new(n[0] as f64, n[1] as f64, n[2] as f64);
                let shade = light.ambient + light.directional * nw.dot(&l).max(0.0);
                (c.z > 1e-6).then(|| [k.fx * c.x / c.z + k.cx, k.fy * c.y / c.z + k.cy, c.z, shade])
            })
            .collect();
        let (tw, th) = (obj.texture.width as f64, obj.texture.height as f64);
        let mut bbox: Option<[usize; 4]> = None;
        for t in &obj.triangles {
            let (Some(a), Some(b), Some(c)) =
                (pts[t[0] as usize], pts[t[1] as usize], pts[t[2] as usize])
            else {
                continue;
            };
            let area = (b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1]);
            if area.abs() < 1e-12 {
                continue;
            }
            let x0 = (a[0].min(b[0]).min(c[0]) - 0.5).ceil().max(0.0) as usize;
            let y0 = (a[1].min(b[1]).min(c[1]) - 0.5).ceil().max(0.0) as usize;
            let x1 = ((a[0].max(b[0]).max(c[0]) - 0.5).floor()).min(self.w as f64 - 1.0);
            let y1 = ((a[1].max(b[1]).max(c[1]) - 0.5).floor()).min(self.h as f64 - 1.0);
            if x1 < 0.0 || y1 < 0.0 {
                continue;
            }
            let (x1, y1) = (x1 as usize, y1 as usize);
            let uv = t.map(|i| obj.uvs[i as usize]);
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
                    let w0 = ((b[0] - px) * (c[1] - py) - (c[0] - px) * (b[1] - py)) / area;
                    let w1 = ((c[0] - px) * (a[1] - py) - (a[0] - px) * (c[1] - py)) / area;
                    let w2 = 1.0 - w0 - w1;
                    if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                        continue;
                    }
                    let z = (w0 * a[2] + w1 * b[2] + w2 * c[2]) as f32;
                    let i = y * self.w + x;
                    if z >= self.z[i] {
                        continue;
                    }
                    let u = w0 * uv[0][0] as f64 + w1 * uv[1][0] as f64 + w2 * uv[2][0] as f64;
                    let v = w0 * uv[0][1] as f64 + w1 * uv[1][1] as f64 + w2 * uv[2][1] as f64;
                    let tx = ((u * tw) as i64).clamp(0, tw as i64 - 1) as u32;
                    let ty = ((v * th) as i64).clamp(0, th as i64 - 1) as u32;
                    let texel = obj.texture.pixel(tx, ty);
                    let shade = (w0 * a[3] + w1 * b[3] + w2 * c[3]) as f32;
                    self.z[i] = z;
                    self.id[i] = Some(id);
                    self.rgb[i] = std::array::from_fn(|ch| {
                        (texel[ch] as f32 * obj.base_color[ch] * shade).min(255.0)
                    });
                    bbox = Some(match bbox {
                        None => [x, y, x, y],
                        Some([a0, b0, a1, b1]) => [a0.min(x), b0.min(y), a1.max(x), b1.max(y)],
                    });
                }
            }
        }
        bbox
    }
}

fn l1(a: &[f32; 3], b: &[f32; 3]) -> f32 {
    (a[0] - b[0]).abs() + (a[1] - b[1]).abs() + (a[2] - b[2]).abs()
}

/// A pixel's colour error counts up to this (0-255 summed over the channels) in a candidate's
/// [`gain`]: a candidate a pixel or two off its object still covers foreground, where its
/// label's colours miss; without the cap such near misses scored below candidates elsewhere.
const MAX_PENALTY: f32 = 60.0;

/// One pixel's part of a [`gain`]: the error `before` (the scene without the candidate) less the
/// candidate's colour error `wrong`, capped at [`MAX_PENALTY`]; a positive gain of a pixel at the
/// cap is weighted by `misfit` (a losing one counts fully).
fn pixel_gain(before: f32, wrong: f32, misfit: f32) -> f32 {
    if wrong < MAX_PENALTY {
        return before - wrong;
    }
    let g = before - MAX_PENALTY;
    if g > 0.0 { misfit * g } else { g }
}

/// How much drawing `obj` at `pose` in front of `scene` lowers the CPU render's L1 against
/// `observed` (summed over pixels and channels), each pixel's new error capped at
/// [`MAX_PENALTY`]; `None` when it covers no pixel. `scratch` is an empty canvas of the same
/// size, left empty.
#[allow(clippy::too_many_arguments)]
fn gain(
    scene: &Canvas,
    scratch: &mut Canvas,
    obj: &Textured,
    o: usize,
    pose: &Pose,
    cam: &Camera,
    light: &Light,
    observed: &[[f32; 3]],
    misfit: f32,
) -> Option<f64> {
    let [x0, y0, x1, y1] = scratch.draw(obj, o, pose, cam, light)?;
    let mut score = 0.0;
    for y in y0..=y1 {
        for x in x0..=x1 {
            let q = y * scratch.w + x;
            let z = scratch.z[q];
            if !z.is_finite() || z > scene.z[q] {
                continue;
            }
            let wrong = l1(&scratch.rgb[q], &observed[q]);
            score += pixel_gain(l1(&scene.rgb[q], &observed[q]), wrong, misfit) as f64;
        }
    }
    scratch.clear_box([x0, y0, x1, y1]);
    Some(score)
}

/// An object's coarse textured mesh for the CPU renders.
struct Textured {
    positions: Vec<[f32; 3]>,
    normals: Vec<[f32; 3]>,
    uvs: Vec<[f32; 2]>,
    triangles: Vec<[u32; 3]>,
    texture: RgbaImage,
    base_color: [f32; 4],
}

impl Textured {
    fn of(mesh: softpose_assets::Mesh) -> Textured {
        Textured {
            positions: mesh.positions,
            normals: mesh.normals,
            uvs: mesh.uvs,
            triangles: mesh.triangles,
            texture: mesh.texture,
            base_color: mesh.base_color,
        }
    }
}

/// The rest states of `body` on the floor of `physics`' bin (see the module docs), the most
/// frequent first. An error when no drop came to rest in the bin.
pub fn rest_states(
    physics: &softpose_physics::Physics,
    body: &Body,
    s: &SceneSearchSettings,
) -> Result<Vec<RestState>> {
    let cfg = physics.config();
    let z0 = cfg.bin.floor_top + body.bounding_radius() + 0.01;
    let mut r = rng::seeded(REST_SALT, 0);
    let faces = [
        UnitQuaternion::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -std::f64::consts::FRAC_PI_2),
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_2),
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -std::f64::consts::FRAC_PI_2),
    ];
    let mut found: Vec<(RestState, Vector3<f64>)> = vec![];
    for d in 0..s.rest_drops {
        let rot = if d < faces.len() {
            // Slightly off each face so that a box on its edge does not balance there.
            faces[d]
                * UnitQuaternion::from_euler_angles(
                    r.random_range(-0.05..0.05),
                    r.random_range(-0.05..0.05),
                    0.0,
                )
        } else {
            // Shoemake's uniform rotation.
            let (u1, u2, u3): (f64, f64, f64) =
                (r.random(), r.random::<f64>() * TAU, r.random::<f64>() * TAU);
            let q = nalgebra::Quaternion::new(
                u1.sqrt() * u3.cos(),
                (1.0 - u1).sqrt() * u2.sin(),
                (1.0 - u1).sqrt() * u2.cos(),
                u1.sqrt() * u3.sin(),
            );
            UnitQuaternion::from_quaternion(q)
        };
        let start = Pose::from_parts(Vector3::new(0.0, 0.0, z0), rot)?;
        let Ok(settled) =
            physics.settle_together_for(std::slice::from_ref(body), &[start], PILE_SETTLE_SECONDS)
        else {
            continue;
        };
        let pose = settled[0].pose;
        let up = pose.rotation().inverse() * Vector3::z();
        if let Some((state, _)) = found
            .iter_mut()
            .find(|(_, u)| u.angle(&up) < s.rest_distinct_rad)
        {
            state.drops += 1;
            continue;
        }
        found.push((
            RestState {
                rotation: pose.rotation(),
                height: pose.translation().z - cfg.bin.floor_top,
                drops: 1,
            },
            up,
        ));
    }
    if found.is_empty() {
        return Err(Error::Config(
            "no drop of the object came to rest in the bin: check its collision shapes".into(),
        ));
    }
    found.sort_by_key(|f| std::cmp::Reverse(f.0.drops));
    Ok(found
        .into_iter()
        .take(s.max_rest_states)
        .map(|(r, _)| r)
        .collect())
}

/// A candidate of one object during a pass.
#[derive(Clone)]
struct Scored {
    pose: Pose,
    score: f64,
}

fn distinct_from(kept: &[Scored], pose: &Pose, metres: f64, rad: f64) -> bool {
    kept.iter().all(|k| {
        (k.pose.translation() - pose.translation()).norm() > metres
            || k.pose.rotation().angle_to(&pose.rotation()) > rad
    })
}

/// What the first stage needs: the objects' coarse textured meshes, the camera at the coarse
/// size, the observation's colours and foreground, the rest states.
struct CpuScene {
    geometry: Vec<Textured>,
    camera: Camera,
    background: RgbaImage,
    observed: Vec<[f32; 3]>,
    foreground: Vec<bool>,
    stride: usize,
    rests: Vec<Vec<RestState>>,
    radii: Vec<f64>,
    bin: softpose_core::config::BinConfig,
    misfit: f32,
}

impl CpuScene {
    fn new(
        bench: &ClutterBench,
        coarse: &SoftRenderer,
        observed: &RgbaImage,
        foreground: Vec<bool>,
        s: &SceneSearchSettings,
    ) -> Result<CpuScene> {
        let m = coarse.model();
        let geometry = (0..m.object_count())
            .map(|o| Textured::of(m.object_mesh(o)))
            .collect();
        let count = foreground.iter().filter(|&&f| f).count();
        Ok(CpuScene {
            geometry,
            camera: m.camera,
            background: m.background.clone(),
            observed: observed
                .data
                .chunks_exact(4)
                .map(|p| [p[0] as f32, p[1] as f32, p[2] as f32])
                .collect(),
            foreground,
            stride: ((count as f64 / s.positions.max(1) as f64).sqrt().ceil() as usize).max(1),
            rests: bench
                .rests
                .clone()
                .ok_or_else(|| Error::Usage("rest states are computed first".into()))?,
            radii: bench.bodies.iter().map(|b| b.bounding_radius()).collect(),
            bin: bench.cfg.bin.clone(),
            misfit: s.misfit_weight,
        })
    }

    /// The placed objects other than `o`, drawn on the empty bin, and each one's top (m).
    fn others(&self, o: usize, placed: &[Option<Pose>], light: &Light) -> (Canvas, Vec<f64>) {
        let mut scene = Canvas::of_background(&self.background);
        let mut tops = vec![0.0; placed.len()];
        for (j, p) in placed.iter().enumerate() {
            let Some(p) = p.filter(|_| j != o) else {
                continue;
            };
            scene.draw(&self.geometry[j], j, &p, &self.camera, light);
            tops[j] = self.geometry[j]
                .positions
                .iter()
                .map(|v| (p.0 * Point3::new(v[0] as f64, v[1] as f64, v[2] as f64)).z)
                .fold(f64::NEG_INFINITY, f64::max);
        }
        (scene, tops)
    }

    /// Object `o`'s orientations: every rest state at every yaw, each also tilted by `s.tilts`
    /// towards four headings.
    fn orientations(&self, o: usize, s: &SceneSearchSettings) -> Vec<(f64, UnitQuaternion<f64>)> {
        let mut tilts = vec![UnitQuaternion::identity()];
        for &t in &s.tilts {
            for k in 0..4 {
                let h = TAU * k as f64 / 4.0;
                let axis = nalgebra::Unit::new_normalize(Vector3::new(h.cos(), h.sin(), 0.0));
                tilts.push(UnitQuaternion::from_axis_angle(&axis, t));
            }
        }
        let mut out = vec![];
        for rest in &self.rests[o] {
            for yi in 0..s.yaws {
                let yaw = UnitQuaternion::from_axis_angle(
                    &Vector3::z_axis(),
                    TAU * yi as f64 / s.yaws as f64,
                );
                for t in &tilts {
                    out.push((rest.height, t * yaw * rest.rotation));
                }
            }
        }
        out
    }

    /// Where sprites are drawn: a 3 x 3 grid over the floor.
    fn references(&self) -> Vec<(f64, f64)> {
        let (hx, hy) = (0.6 * self.bin.inner_half_x, 0.6 * self.bin.inner_half_y);
        let mut r = vec![];
        for i in -1..=1 {
            for j in -1..=1 {
                r.push((i as f64 * hx, j as f64 * hy));
            }
        }
        r
    }

    /// Object `o`'s sprites: per orientation (see [`CpuScene::orientations`]), its CPU render at
    /// each reference point at its resting height.
    fn sprites(&self, o: usize, light: &Light, s: &SceneSearchSettings) -> Result<SpriteSet> {
        let mut canvas = Canvas::empty(self.camera.intrinsics.width, self.camera.intrinsics.height);
        let refs = self.references();
        self.orientations(o, s)
            .into_iter()
            .map(|(height, rot)| {
                let sprites = refs
                    .iter()
                    .map(|&(x, y)| {
                        let c = Vector3::new(x, y, self.bin.floor_top + height);
                        let pose = Pose::from_parts(c, rot)?;
                        Ok(Sprite::draw(
                            &mut canvas,
                            &self.geometry[o],
                            o,
                            &pose,
                            &self.camera,
                            light,
                        ))
                    })
                    .collect::<Result<Vec<_>>>()?;
                Ok((height, rot, sprites))
            })
            .collect()
    }

    /// Object `o`'s candidates: every orientation centred on the foreground's pixels at the
    /// stride, on the floor or on the placed object seen there, each scored by its [`gain`] in
    /// front of the other placed objects (drawn from the sprite of the nearest reference point,
    /// shifted and scaled).
    fn candidates(
        &self,
        o: usize,
        placed: &[Option<Pose>],
        light: &Light,
        sprites: &SpriteSet,
    ) -> Result<Vec<Scored>> {
        let (scene, tops) = self.others(o, placed, light);
        let b = &self.bin;
        let w = scene.w;
        let reach = self.radii[o].min(0.5 * b.inner_half_x);
        let refs = self.references();
        let cam_from_world = self.camera.camera_from_world();
        let mut out: Vec<Scored> = vec![];
        for (i, _) in self.foreground.iter().enumerate().filter(|(_, f)| **f) {
            let (x, y) = (i % w, i / w);
            if x % self.stride != 0 || y % self.stride != 0 {
                continue;
            }
            let (u, v) = (x as f64 + 0.5, y as f64 + 0.5);
            for (height, rot, sp) in sprites {
                let mut heights = vec![b.floor_top + height];
                if let Some(j) = scene.id[i] {
                    heights.push(tops[j] + height);
                }
                for z in heights {
                    let Some(c) = self.camera.ray_at_height(u, v, z) else {
                        continue;
                    };
                    if c.x.abs() > b.inner_half_x - 0.5 * reach
                        || c.y.abs() > b.inner_half_y - 0.5 * reach
                    {
                        continue;
                    }
                    // The nearest reference point the camera sees the object at.
                    let Some(r) = (0..refs.len()).filter(|&k| sp[k].w > 0).min_by(|&a, &bb| {
                        let d = |k: usize| (refs[k].0 - c.x).powi(2) + (refs[k].1 - c.y).powi(2);
                        d(a).total_cmp(&d(bb))
                    }) else {
                        continue;
                    };
                    let depth = (cam_from_world * c).z;
                    let Some(score) = sp[r].gain(&scene, u, v, depth, &self.observed, self.misfit)
                    else {
                        continue;
                    };
                    out.push(Scored {
                        pose: Pose::from_parts(c.coords, *rot)?,
                        score,
                    });
                }
            }
        }
        Ok(out)
    }
}

impl CpuScene {
    /// `c` moved by hill-climbing its [`gain`] (exact CPU renders, no sprites): steps in x, y
    /// and z, in yaw, and in tilt about the world's x and y axes, halved each round.
    #[allow(clippy::too_many_arguments)]
    fn polish(
        &self,
        o: usize,
        c: &Scored,
        scene: &Canvas,
        scratch: &mut Canvas,
        light: &Light,
        rounds: usize,
    ) -> Result<Scored> {
        let mut best = c.clone();
        if let Some(g) = gain(
            scene,
            scratch,
            &self.geometry[o],
            o,
            &best.pose,
            &self.camera,
            light,
            &self.observed,
            self.misfit,
        ) {
            best.score = g;
        }
        let (mut dm, mut dr) = (0.008, 0.2);
        for _ in 0..rounds {
            loop {
                let t = best.pose.translation();
                let q = best.pose.rotation();
                let mut moves: Vec<Pose> = vec![];
                for d in [Vector3::x(), Vector3::y(), Vector3::z()] {
                    for sign in [dm, -dm] {
                        moves.push(Pose::from_parts(t + d * sign, q)?);
                    }
                }
                for axis in [Vector3::z_axis(), Vector3::x_axis(), Vector3::y_axis()] {
                    for a in [dr, -dr] {
                        moves.push(Pose::from_parts(
                            t,
                            UnitQuaternion::from_axis_angle(&axis, a) * q,
                        )?);
                    }
                }
                let mut improved = false;
                for m in moves {
                    let Some(g) = gain(
                        scene,
                        scratch,
                        &self.geometry[o],
                        o,
                        &m,
                        &self.camera,
                        light,
                        &self.observed,
                        self.misfit,
                    ) else {
                        continue;
                    };
                    if g > best.score {
                        best = Scored { pose: m, score: g };
                        improved = true;
                    }
                }
                if !improved {
                    break;
                }
            }
            dm *= 0.5;
            dr *= 0.5;
        }
        Ok(best)
    }
}

/// An object's CPU render at a reference pose, cut to its bounding box: drawn elsewhere by
/// shifting it to another centre and scaling it by the ratio of depths (the silhouette's shape
/// changes little across the overhead camera's view).
struct Sprite {
    /// The patch's top-left pixel's offset from the projected centre (pixels).
    x0: f64,
    y0: f64,
    w: usize,
    h: usize,
    /// Depth relative to the centre's (m; infinite where the object is not drawn).
    dz: Vec<f32>,
    rgb: Vec<[f32; 3]>,
    /// The centre's depth (m).
    depth: f64,
}

impl Sprite {
    fn draw(
        canvas: &mut Canvas,
        obj: &Textured,
        o: usize,
        pose: &Pose,
        cam: &Camera,
        light: &Light,
    ) -> Sprite {
        let centre = cam.project(&Point3::from(pose.translation()));
        let Some((cu, cv, depth)) = centre else {
            return Sprite {
                x0: 0.0,
                y0: 0.0,
                w: 0,
                h: 0,
                dz: vec![],
                rgb: vec![],
                depth: 1.0,
            };
        };
        let Some([x0, y0, x1, y1]) = canvas.draw(obj, o, pose, cam, light) else {
            return Sprite {
                x0: 0.0,
                y0: 0.0,
                w: 0,
                h: 0,
                dz: vec![],
                rgb: vec![],
                depth,
            };
        };
        let (w, h) = (x1 - x0 + 1, y1 - y0 + 1);
        let mut dz = Vec::with_capacity(w * h);
        let mut rgb = Vec::with_capacity(w * h);
        for y in y0..=y1 {
            for x in x0..=x1 {
                let q = y * canvas.w + x;
                dz.push(canvas.z[q] - depth as f32);
                rgb.push(canvas.rgb[q]);
            }
        }
        canvas.clear_box([x0, y0, x1, y1]);
        Sprite {
            x0: x0 as f64 - cu,
            y0: y0 as f64 - cv,
            w,
            h,
            dz,
            rgb,
            depth,
        }
    }

    /// [`gain`] of this sprite centred at pixel (u, v) at `depth`.
    fn gain(
        &self,
        scene: &Canvas,
        u: f64,
        v: f64,
        depth: f64,
        observed: &[[f32; 3]],
        misfit: f32,
    ) -> Option<f64> {
        if self.w == 0 {
            return None;
        }
        let scale = self.depth / depth;
        let tx0 = (u + scale * self.x0).floor().max(0.0) as usize;
        let ty0 = (v + scale * self.y0).floor().max(0.0) as usize;
        let tx1 = ((u + scale * (self.x0 + self.w as f64)).ceil() as usize).min(scene.w);
        let ty1 = ((v + scale * (self.y0 + self.h as f64)).ceil() as usize).min(scene.h);
        let mut score = 0.0;
        let mut any = false;
        for y in ty0..ty1 {
            let sy = ((y as f64 + 0.5 - v) / scale - self.y0).floor();
            if sy < 0.0 || sy >= self.h as f64 {
                continue;
            }
            for x in tx0..tx1 {
                let sx = ((x as f64 + 0.5 - u) / scale - self.x0).floor();
                if sx < 0.0 || sx >= self.w as f64 {
                    continue;
                }
                let k = sy as usize * self.w + sx as usize;
                let dz = self.dz[k];
                if !dz.is_finite() {
                    continue;
                }
                // Drawn in the image, hidden or not: a candidate entirely behind placed objects
                // scores 0 (an object may be hidden), not "nothing".
                any = true;
                let q = y * scene.w + x;
                if depth as f32 + dz > scene.z[q] {
                    continue;
                }
                let wrong = l1(&self.rgb[k], &observed[q]);
                score += pixel_gain(l1(&scene.rgb[q], &observed[q]), wrong, misfit) as f64;
            }
        }
        any.then_some(score)
    }
}

/// Object `o`'s sprites (drawn once per light), its candidates beside the placed objects,
/// best first, and the best `s.silhouettes` distinct ones; and how many were scored.
fn stage_one(
    cpu: &CpuScene,
    o: usize,
    placed: &[Option<Pose>],
    light: &Light,
    sprites: &mut [Option<(Light, SpriteSet)>],
    s: &SceneSearchSettings,
) -> Result<(Vec<Scored>, usize)> {
    if sprites[o].as_ref().is_none_or(|(l, _)| !l.same_as(light)) {
        sprites[o] = Some((*light, cpu.sprites(o, light, s)?));
    }
    let own = &sprites[o].as_ref().expect("just drawn").1;
    let mut sil = cpu.candidates(o, placed, light, own)?;
    let n = sil.len();
    sil.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut best: Vec<Scored> = vec![];
    for c in sil {
        if best.len() >= s.silhouettes {
            break;
        }
        if distinct_from(&best, &c.pose, 0.008, 0.3) {
            best.push(c);
        }
    }
    Ok((best, n))
}

/// Per orientation: the resting height, the rotation and its sprite at each reference point.
type SpriteSet = Vec<(f64, UnitQuaternion<f64>, Vec<Sprite>)>;

impl ClutterBench {
    /// Every object's rest states (computed on first use).
    pub fn rest_states(&mut self, s: &SceneSearchSettings) -> Result<&[Vec<RestState>]> {
        if self.rests.is_none() {
            let rests = self
                .bodies
                .iter()
                .map(|b| rest_states(&self.physics, b, s))
                .collect::<Result<Vec<_>>>()?;
            self.rests = Some(rests);
        }
        Ok(self.rests.as_deref().expect("just computed"))
    }

    fn coarse_renderer(&mut self, s: &SceneSearchSettings) -> Result<SoftRenderer> {
        if let Some(c) = self.coarse.take() {
            return Ok(c);
        }
        let soft = self
            .soft
            .as_ref()
            .expect("the soft renderer is back after each refinement");
        let m = soft.model();
        let f = s.coarse.max(1);
        if !m.width.is_multiple_of(f) || !m.height.is_multiple_of(f) {
            return Err(Error::Config(format!(
                "the scene search's coarse factor {f} does not divide the soft size {}x{}",
                m.width, m.height
            )));
        }
        soft.resized(m.width / f, m.height / f, s.coarse_triangles)
    }

    /// Starts for every object of `observed` (the camera's image), found without a given start;
    /// see the module docs. Errors: an image that does not differ from the empty bin.
    pub fn search(&mut self, observed: &RgbaImage, s: &SceneSearchSettings) -> Result<SceneSearch> {
        let t0 = Instant::now();
        if s.yaws == 0 || s.silhouettes == 0 || s.settled == 0 || s.passes == 0 {
            return Err(Error::Config(
                "the scene search needs at least one yaw, silhouette, settled candidate and pass"
                    .into(),
            ));
        }
        self.rest_states(s)?;
        let mut coarse = self.coarse_renderer(s)?;
        let mut soft = self
            .soft
            .take()
            .expect("the soft renderer is back after each refinement");
        let out = self.search_with(observed, s, &mut coarse, &mut soft, t0);
        self.coarse = Some(coarse);
        self.soft = Some(soft);
        out
    }

    fn search_with(
        &mut self,
        observed: &RgbaImage,
        s: &SceneSearchSettings,
        coarse: &mut SoftRenderer,
        soft: &mut SoftRenderer,
        t0: Instant,
    ) -> Result<SceneSearch> {
        let config_light = light_hypotheses(&self.cfg)[0];
        for r in [&mut *coarse, &mut *soft] {
            r.set_lighting(
                config_light.ambient,
                config_light.directional,
                config_light.direction,
            )?;
            r.set_observation(observed)?;
        }
        let cam = coarse.model().camera;
        let (w, h) = (coarse.model().width, coarse.model().height);
        let obs = coarse.model().fit_observation(observed)?;
        let fg = obs.diff_mask(&coarse.model().background, s.threshold)?;
        let fg_count = fg.iter().filter(|&&f| f).count();
        if fg_count == 0 {
            return Err(Error::InvalidPose(format!(
                "the image does not differ from the empty bin anywhere (threshold {} of 255): \
                 no object to place; check the image, camera and --background",
                s.threshold
            )));
        }
        let k = self.kinds.len();
        let cpu = CpuScene::new(self, coarse, &obs, fg, s)?;
        let park = parked(&cam);

        let mut placed: Vec<Option<Pose>> = vec![None; k];
        let mut candidates: Vec<Vec<Pose>> = vec![vec![]; k];
        let (mut n_sil, mut n_render, mut n_settle) = (0usize, 0usize, 0usize);
        let mut light = config_light;
        let mut sprites: Vec<Option<(Light, SpriteSet)>> = (0..k).map(|_| None).collect();
        // The order pass 0 placed the objects in; later passes keep it.
        let mut sequence: Vec<usize> = vec![];
        for pass in 0..s.passes {
            if pass == 1 && s.fit_light {
                light = self.choose_light(soft, &placed, &park, &mut n_render)?;
                coarse.set_lighting(light.ambient, light.directional, light.direction)?;
            }
            let mut todo: Vec<usize> = if pass == 0 {
                (0..k).collect()
            } else {
                sequence.clone()
            };
            while !todo.is_empty() {
                // 1. CPU renders. Pass 0 places next the object whose best candidate explains
                // the most: a small object's best place is often a larger one's (the soup can
                // on the gelatin box), which that object then lacks.
                let mut chosen: Option<(usize, Vec<Scored>)> = None;
                let best_of = |c: &[Scored]| c.first().map_or(f64::NEG_INFINITY, |b| b.score);
                for &o in if pass == 0 { &todo[..] } else { &todo[..1] } {
                    let (sil, n) = stage_one(&cpu, o, &placed, &light, &mut sprites, s)?;
                    n_sil += n;
                    if chosen
                        .as_ref()
                        .is_none_or(|(_, c)| best_of(&sil) > best_of(c))
                    {
                        chosen = Some((o, sil));
                    }
                }
                let Some((o, mut best_sil)) = chosen else {
                    break;
                };
                todo.retain(|&j| j != o);
                if pass == 0 {
                    sequence.push(o);
                }
                {
                    let (scene, _) = cpu.others(o, &placed, &light);
                    let mut scratch = Canvas::empty(w, h);
                    let mut polished = best_sil
                        .iter()
                        .map(|c| cpu.polish(o, c, &scene, &mut scratch, &light, s.polish_rounds))
                        .collect::<Result<Vec<_>>>()?;
                    polished.sort_by(|a, b| b.score.total_cmp(&a.score));
                    best_sil.clear();
                    for c in polished {
                        if distinct_from(&best_sil, &c.pose, 0.008, 0.3) {
                            best_sil.push(c);
                        }
                    }
                }
                if best_sil.is_empty() {
                    return Err(Error::InvalidPose(format!(
                        "no place in the bin for object {o} ({}) fits the image's foreground",
                        self.kinds[o].name
                    )));
                }
                // 2. Coarse soft renders beside the placed objects.
                let scene_with = |p: &Pose| -> Vec<Pose> {
                    (0..k)
                        .map(|j| {
                            if j == o {
                                *p
                            } else {
                                placed[j].unwrap_or(park)
                            }
                        })
                        .collect()
                };
                let scenes: Vec<Vec<Pose>> = best_sil.iter().map(|c| scene_with(&c.pose)).collect();
                let losses = coarse.loss_scenes(&scenes)?;
                n_render += scenes.len();
                let mut ranked: Vec<(f64, Pose)> = losses
                    .into_iter()
                    .zip(best_sil.iter().map(|c| c.pose))
                    .collect();
                ranked.sort_by(|a, b| a.0.total_cmp(&b.0));
                // 3. Dropped onto the placed objects (held still), scored at full size.
                let subset: Vec<usize> =
                    (0..k).filter(|&j| j == o || placed[j].is_some()).collect();
                let bodies: Vec<Body> = subset.iter().map(|&j| self.bodies[j].clone()).collect();
                let fixed: Vec<bool> = subset.iter().map(|&j| j != o).collect();
                let mut settled_scenes: Vec<Vec<Pose>> = vec![];
                for (_, p) in ranked.iter().take(s.settled) {
                    let starts: Vec<Pose> = subset
                        .iter()
                        .map(|&j| {
                            if j == o {
                                *p
                            } else {
                                placed[j].unwrap_or(park)
                            }
                        })
                        .collect();
                    n_settle += 1;
                    let Ok(settled) =
                        self.physics
                            .settle_on(&bodies, &starts, &fixed, self.cfg.physics.duration)
                    else {
                        continue;
                    };
                    let mut scene: Vec<Pose> = (0..k).map(|j| placed[j].unwrap_or(park)).collect();
                    let own = subset
                        .iter()
                        .position(|&j| j == o)
                        .expect("o is in the subset");
                    scene[o] = settled[own].pose;
                    settled_scenes.push(scene);
                }
                // And the best unsettled: physics drops an object onto the floor when what it
                // rests on is not placed yet (the chains settle every object together).
                for (_, p) in ranked.iter().take(s.settled) {
                    let mut scene: Vec<Pose> = (0..k).map(|j| placed[j].unwrap_or(park)).collect();
                    scene[o] = *p;
                    settled_scenes.push(scene);
                }
                // A later pass keeps the object where it is unless a candidate scores better.
                if let Some(current) = placed[o] {
                    let mut scene: Vec<Pose> = (0..k).map(|j| placed[j].unwrap_or(park)).collect();
                    scene[o] = current;
                    settled_scenes.push(scene);
                }
                let losses = soft.loss_scenes(&settled_scenes)?;
                n_render += settled_scenes.len();
                let mut full: Vec<(f64, Vec<Pose>)> =
                    losses.into_iter().zip(settled_scenes).collect();
                full.sort_by(|a, b| a.0.total_cmp(&b.0));
                let best = full[0].1.clone();
                placed[o] = Some(best[o]);
                let mut kept: Vec<Scored> = vec![];
                for (l, sc) in &full {
                    if kept.len() < s.keep.max(1) && distinct_from(&kept, &sc[o], 0.004, 0.1) {
                        kept.push(Scored {
                            pose: sc[o],
                            score: -l,
                        });
                    }
                }
                candidates[o] = kept.into_iter().map(|c| c.pose).collect();
            }
        }
        let starts: Vec<Pose> = placed
            .into_iter()
            .map(|p| p.expect("every object placed"))
            .collect();
        let loss = soft.loss_scenes(&[starts.as_slice()])?[0];
        n_render += 1;
        Ok(SceneSearch {
            starts,
            candidates,
            loss,
            light,
            silhouettes: n_sil,
            renders: n_render,
            settles: n_settle,
            seconds: t0.elapsed().as_secs_f64(),
        })
    }

    /// The light among [`light_hypotheses`] under which the placed scene scores best (left set
    /// on `soft`).
    fn choose_light(
        &self,
        soft: &mut SoftRenderer,
        placed: &[Option<Pose>],
        park: &Pose,
        renders: &mut usize,
    ) -> Result<Light> {
        let scene: Vec<Pose> = placed.iter().map(|p| p.unwrap_or(*park)).collect();
        let mut best: Option<(f64, Light)> = None;
        for l in light_hypotheses(&self.cfg) {
            soft.set_lighting(l.ambient, l.directional, l.direction)?;
            let loss = soft.loss_scenes(&[scene.as_slice()])?[0];
            *renders += 1;
            if best.is_none_or(|(b, _)| loss < b) {
                best = Some((loss, l));
            }
        }
        let (_, l) = best.expect("at least the configuration's light");
        soft.set_lighting(l.ambient, l.directional, l.direction)?;
        Ok(l)
    }
}

#[cfg(test)]
mod tests {
    use std::path::Path;
    use std::sync::{Arc, OnceLock};

    use softpose_assets::catalog::ObjectKind;
    use softpose_core::SceneConfig;
    use softpose_core::shape::Shape;
    use softpose_physics::Physics;
    use softpose_render::Gpu;

    use super::*;

    fn gpu() -> Arc<Gpu> {
        static GPU: OnceLock<Arc<Gpu>> = OnceLock::new();
        GPU.get_or_init(|| {
            Arc::new(Gpu::new().expect("a wgpu adapter (install mesa-vulkan-drivers)"))
        })
        .clone()
    }

    /// The five YCB objects of Drake's clutter scenes, or three default cans without
    /// `../shared/ycb` (an error when SOFTPOSE_REQUIRE_YCB is set).
    fn kinds(cfg: &SceneConfig) -> Vec<ObjectKind> {
        let ycb = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/ycb");
        if ycb.join("ycb").is_dir() {
            [
                "soup_can",
                "cracker_box",
                "sugar_box",
                "mustard_bottle",
                "gelatin_box",
            ]
            .iter()
            .map(|n| ObjectKind::ycb(n, &ycb).unwrap())
            .collect()
        } else {
            assert!(
                std::env::var_os("SOFTPOSE_REQUIRE_YCB").is_none(),
                "SOFTPOSE_REQUIRE_YCB is set but {} has no ycb/",
                ycb.display()
            );
            let o = &cfg.object;
            (0..3)
                .map(|_| ObjectKind::default_can(o.radius, o.height, o.mass))
                .collect()
        }
    }

    #[test]
    fn a_misfit_pixel_gains_less_than_a_fitting_one_and_loses_in_full() {
        // Foreground of another object (error 150 against the empty bin), drawn in the wrong
        // colours (error 200) or nearly the right ones (error 20).
        let (misfit, fit) = (
            pixel_gain(150.0, 200.0, 0.25),
            pixel_gain(150.0, 20.0, 0.25),
        );
        assert_eq!(fit, 130.0);
        assert_eq!(misfit, 0.25 * (150.0 - MAX_PENALTY));
        // Weight 1 is the plain capped error.
        assert_eq!(pixel_gain(150.0, 200.0, 1.0), 150.0 - MAX_PENALTY);
        // Over the bin (error 10) a wrong colour costs its capped error, whatever the weight.
        assert_eq!(pixel_gain(10.0, 200.0, 0.25), 10.0 - MAX_PENALTY);
    }

    /// A box rests on each of its six faces, at half its extent along that face's normal.
    #[test]
    fn a_box_rests_on_its_six_faces() {
        let cfg = SceneConfig::default();
        let physics = Physics::new(&cfg).unwrap();
        let body = Body::new(
            vec![(Isometry3::identity(), Shape::Box([0.16, 0.08, 0.04]))],
            0.3,
            cfg.object.friction,
            cfg.object.restitution,
        )
        .unwrap();
        let states = rest_states(&physics, &body, &SceneSearchSettings::default()).unwrap();
        assert_eq!(states.len(), 6, "{states:?}");
        let mut heights: Vec<f64> = states.iter().map(|r| r.height).collect();
        heights.sort_by(f64::total_cmp);
        for (h, want) in heights.iter().zip([0.02, 0.02, 0.04, 0.04, 0.08, 0.08]) {
            assert!((h - want).abs() < 0.002, "{heights:?}");
        }
        assert_eq!(states.iter().map(|r| r.drops).sum::<usize>(), 24);
    }

    /// The CPU render of a pile is nearer the coarse soft render of it than the empty bin is
    /// (the soft render blurs the edges; the CPU one does not).
    #[test]
    fn the_cpu_render_matches_the_soft_render() {
        let cfg = SceneConfig::default();
        let mut bench = ClutterBench::new(&cfg, kinds(&cfg), gpu()).unwrap();
        let s = SceneSearchSettings::default();
        let scene = bench
            .physics
            .generate_together(&bench.bodies, 100, 0)
            .unwrap();
        let truth: Vec<Pose> = scene.settled.iter().map(|x| x.pose).collect();
        let mut coarse = bench.coarse_renderer(&s).unwrap();
        let soft = coarse.render_scenes(&[truth.as_slice()]).unwrap()[0].to_rgba8();
        let m = coarse.model();
        let mut canvas = Canvas::of_background(&m.background);
        let light = light_hypotheses(&cfg)[0];
        for (o, p) in truth.iter().enumerate() {
            canvas.draw(&Textured::of(m.object_mesh(o)), o, p, &m.camera, &light);
        }
        let cpu: Vec<u8> = canvas
            .rgb
            .iter()
            .flat_map(|c| [c[0] as u8, c[1] as u8, c[2] as u8, 255])
            .collect();
        let cpu = RgbaImage::new(m.width, m.height, cpu).unwrap();
        let l1 = cpu.mean_l1(&soft).unwrap();
        let empty = m.background.mean_l1(&soft).unwrap();
        eprintln!("meanL1 against the soft render: CPU render {l1:.2}, empty bin {empty:.2}");
        assert!(canvas.id.iter().filter(|i| i.is_some()).count() > 100);
        assert!(l1 < 0.6 * empty, "{l1} vs {empty}");
    }

    /// Objects parked out of view draw nothing: a scene of parked objects is the empty bin.
    #[test]
    fn parked_objects_are_not_drawn() {
        let cfg = SceneConfig::default();
        let mut bench = ClutterBench::new(&cfg, kinds(&cfg), gpu()).unwrap();
        let mut coarse = bench
            .coarse_renderer(&SceneSearchSettings::default())
            .unwrap();
        let park = parked(&coarse.model().camera);
        let k = coarse.object_count();
        let img = coarse.render_scenes(&[vec![park; k]]).unwrap()[0].to_rgba8();
        assert_eq!(img.mean_l1(&coarse.model().background).unwrap(), 0.0);
    }

    /// From the image alone the search places every object of a pile near its truth, with a
    /// meanL1 near the truth's; an empty bin is refused.
    #[test]
    fn the_search_places_every_object_of_a_pile() {
        let cfg = SceneConfig::default();
        let mut bench = ClutterBench::new(&cfg, kinds(&cfg), gpu()).unwrap();
        let s = SceneSearchSettings::default();
        let scene = bench
            .physics
            .generate_together(&bench.bodies, 100, 0)
            .unwrap();
        let truth: Vec<Pose> = scene.settled.iter().map(|x| x.pose).collect();
        let observed = bench.observe(&truth).unwrap();
        let found = bench.search(&observed, &s).unwrap();
        let soft = bench.soft.as_mut().unwrap();
        let at_truth = soft.loss_scenes(&[truth.as_slice()]).unwrap()[0];
        let errors: Vec<f64> = found
            .starts
            .iter()
            .zip(&truth)
            .map(|(a, t)| (a.translation() - t.translation()).norm())
            .collect();
        eprintln!(
            "search: {:.1?} mm, meanL1 {:.2} (truth {at_truth:.2}), {} silhouettes, {} renders, \
             {:.1} s",
            errors.iter().map(|e| 1000.0 * e).collect::<Vec<_>>(),
            found.loss,
            found.silhouettes,
            found.renders,
            found.seconds
        );
        // Found: within 2 cm (docs/RESULTS.md counts starts so).
        assert!(errors.iter().all(|e| *e < 0.02), "{errors:?}");
        assert!(found.loss < at_truth + 1.5, "{} vs {at_truth}", found.loss);
        for (o, c) in found.candidates.iter().enumerate() {
            assert!(
                !c.is_empty() && c.len() <= s.keep,
                "object {o}: {} candidates",
                c.len()
            );
        }
        let background = bench.hard.render(None).unwrap();
        let e = bench.search(&background, &s).unwrap_err().to_string();
        assert!(e.contains("does not differ from the empty bin"), "{e}");
    }
}
