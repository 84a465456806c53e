//! The soft model's static inputs, prepared once on the CPU and shared by the GPU renderer and
//! the CPU reference, so both evaluate exactly the same function.

use std::ops::Range;

use nalgebra::{Matrix3, Vector3};
use softpose_assets::Mesh;
use softpose_core::config::SceneConfig;
use softpose_core::{Camera, Error, Result, RgbaImage};

use crate::texture::mip_chain;

/// Triangles whose softmax weight is below this fraction of the largest at a pixel are skipped
/// in the colour blend (they still count in the silhouette).
pub const WEIGHT_CUTOFF: f64 = 1e-7;

/// A light of the soft renderer: the shade is `ambient + directional * max(n . direction, 0)`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Light {
    /// Share of the albedo lit whatever the normal.
    pub ambient: f64,
    /// Weight of the directional term.
    pub directional: f64,
    /// World direction towards the light (unit once [`Light::checked`]).
    pub direction: [f64; 3],
}

impl Light {
    /// The light with a unit direction, or an error naming what is wrong: a zero or non-finite
    /// direction, a negative or non-finite intensity.
    pub fn checked(self) -> Result<Light> {
        let l = Vector3::from(self.direction)
            .try_normalize(1e-12)
            .filter(|v| v.iter().all(|c| c.is_finite()))
            .ok_or_else(|| {
                Error::Config(format!(
                    "light direction {:?} must be non-zero",
                    self.direction
                ))
            })?;
        let (a, d) = (self.ambient, self.directional);
        if !(a.is_finite() && d.is_finite() && a >= 0.0 && d >= 0.0) {
            return Err(Error::Config(format!(
                "ambient {a} and directional {d} must be numbers >= 0"
            )));
        }
        Ok(Light {
            direction: [l.x, l.y, l.z],
            ..self
        })
    }

    /// Whether `other` lights a scene as this one does: the same intensities and direction up
    /// to rounding (1e-9), the directions compared as unit vectors. A renderer keeps its
    /// light's direction normalised ([`Light::checked`]), so `==` against the hypothesis it was
    /// set from can fail.
    pub fn same_as(&self, other: &Light) -> bool {
        let unit = |l: &Light| Vector3::from(l.direction).try_normalize(1e-12);
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9;
        close(self.ambient, other.ambient)
            && close(self.directional, other.directional)
            && match (unit(self), unit(other)) {
                (Some(a), Some(b)) => (a - b).norm() <= 1e-9,
                _ => self.direction == other.direction,
            }
    }
}

/// One object of a [`SoftModel`]: where its vertices and triangles lie in the model's arrays, and
/// its texture.
#[derive(Clone, Debug)]
pub struct SoftObject {
    /// The mesh's name.
    pub name: String,
    /// Its vertices in [`SoftModel::positions`] (and `normals`, `uvs`).
    pub vertices: Range<usize>,
    /// Its triangles in [`SoftModel::triangles`].
    pub triangles: Range<usize>,
    /// The texture sampled bilinearly, base colour multiplied in: at the finest mip level any
    /// triangle needs, each triangle's texels filtered to its own level (`soft.texture_level`
    /// unset), or one level throughout.
    pub texture: RgbaImage,
    /// Which mip level's size `texture` has (0 = full size).
    pub texture_level: u32,
    /// With `soft.view_mips`, the mip levels after `texture`'s, each half the last one's size,
    /// base colour multiplied in; empty otherwise.
    pub coarser: Vec<RgbaImage>,
    /// Triangles of the mesh given (before any simplification; see `SoftConfig::max_triangles`).
    pub source_triangles: usize,
    /// The clustering cell (metres) that simplified the mesh; 0 when it was used as given.
    pub lod_cell: f32,
}

/// Everything the soft renderer needs besides the poses.
#[derive(Clone, Debug)]
pub struct SoftModel {
    /// Soft image width in pixels (`soft.width` unless resized).
    pub width: u32,
    /// Soft image height in pixels (`soft.height` unless resized).
    pub height: u32,
    /// The observing camera at the soft image size.
    pub camera: Camera,
    /// The camera's near plane (metres): vertices nearer are invalid; normalised depth is 1 there.
    pub near: f64,
    /// The camera's far plane (metres), normalised depth 0: zn = (far - z) / (far - near).
    pub far: f64,
    /// Squared pixels.
    pub sigma: f64,
    /// Depth-softmax temperature (`soft.gamma`, default 1e-4).
    pub gamma: f64,
    /// Exponent k in the colour blend's weights D^k exp(z / gamma) (`soft.coverage_exponent`,
    /// default 30).
    pub coverage_exponent: f64,
    /// Normalised depth of the background term in the softmax (`soft.background_depth`, default
    /// 1e-3).
    pub background_depth: f64,
    /// Squared cut-off distance (pixels^2): beyond it an outside pixel ignores a triangle.
    pub cutoff_d2: f64,
    /// The light renders use unless given one per pose (its direction unit).
    pub light: Light,
    /// Each pixel samples its triangle's view-dependent mip level (see `SoftConfig::view_mips`)
    /// from [`SoftObject::texture`] and [`SoftObject::coarser`].
    pub view_mips: bool,
    /// Skip triangles that clearly face away from the camera (default false; those seen nearly
    /// edge-on, which make the silhouette's rim, stay). For a closed mesh the front faces hide
    /// them, so the image barely changes while each pose blends fewer triangles. For
    /// scoring many candidates, not for the chains' target (which keeps every triangle).
    pub cull_back_faces: bool,
    /// Object-frame vertices of every object, one object after another (see [`SoftModel::objects`]).
    pub positions: Vec<[f32; 3]>,
    /// Unit vertex normals (object frame).
    pub normals: Vec<[f32; 3]>,
    /// Vertex texture coordinates, (0, 0) at the texture's top-left.
    pub uvs: Vec<[f32; 2]>,
    /// Vertex indices (into `positions`) per triangle, after any simplification; each object's
    /// triangles are contiguous and in object order.
    pub triangles: Vec<[u32; 3]>,
    /// The objects of the scene, in the order a scene's poses are given: one for a single-object
    /// model.
    pub objects: Vec<SoftObject>,
    /// The empty scene at the soft size.
    pub background: RgbaImage,
}

impl SoftModel {
    /// `background` is the empty bin seen by the camera, at the camera's size or the soft size.
    pub fn new(scene: &SceneConfig, mesh: &Mesh, background: &RgbaImage) -> Result<SoftModel> {
        Self::with_objects(scene, std::slice::from_ref(mesh), background)
    }

    /// A model of several objects, rendered together: a scene's poses are given in the order of
    /// `meshes` (the same mesh may appear more than once). Each mesh is simplified to
    /// `soft.max_triangles` on its own and keeps its own texture.
    pub fn with_objects(
        scene: &SceneConfig,
        meshes: &[Mesh],
        background: &RgbaImage,
    ) -> Result<SoftModel> {
        scene.validate()?;
        if meshes.is_empty() {
            return Err(Error::Usage("a soft model needs at least one mesh".into()));
        }
        let s = &scene.soft;
        let camera = scene.camera()?.resized(s.width, s.height);
        let background = fit_to(background, s.width, s.height, "background image")?;
        let light = Light {
            ambient: scene.lights.ambient,
            directional: scene.lights.directional,
            direction: scene.lights.direction,
        }
        .checked()?;
        let mut model = SoftModel {
            width: s.width,
            height: s.height,
            camera,
            near: scene.camera.near,
            far: scene.camera.far,
            sigma: s.sigma,
            gamma: s.gamma,
            coverage_exponent: s.coverage_exponent,
            background_depth: s.background_depth,
            cutoff_d2: s.cutoff_distance().powi(2),
            light,
            cull_back_faces: false,
            view_mips: s.view_mips,
            positions: vec![],
            normals: vec![],
            uvs: vec![],
            triangles: vec![],
            objects: vec![],
            background,
        };
        for mesh in meshes {
            mesh.validate()
                .map_err(|msg| Error::InvalidMesh(format!("mesh {:?}: {msg}", mesh.name)))?;
            let source_triangles = mesh.triangles.len();
            let (lod, lod_cell) = match s.max_triangles {
                0 => (mesh.clone(), 0.0),
                max => softpose_assets::simplify::simplify_to(mesh, max),
            };
            let levels = mip_chain(&lod.texture);
            let per_triangle = || triangle_levels(scene, &model.camera, &lod, levels.len());
            let (texture, texture_level, coarser) = match s.texture_level {
                Some(l) => {
                    let l = l.min(levels.len() as u32 - 1);
                    (levels[l as usize].clone(), l, vec![])
                }
                // One level finer than any triangle needs seen at the floor's distance, for
                // faces nearer the camera or seen square on.
                None if s.view_mips => {
                    let finest = per_triangle().into_iter().flatten().min().unwrap_or(0);
                    let l = finest.saturating_sub(1) as usize;
                    (levels[l].clone(), l as u32, levels[l + 1..].to_vec())
                }
                None => {
                    let per_triangle = per_triangle();
                    let (t, l) = if s.per_triangle_mips {
                        filtered_texture(&levels, &lod, &per_triangle)
                    } else {
                        let l = median_level(&lod, &per_triangle);
                        (levels[l as usize].clone(), l)
                    };
                    (t, l, vec![])
                }
            };
            let tint = |mut t: RgbaImage| {
                if lod.base_color != [1.0; 4] {
                    for px in t.data.chunks_exact_mut(4) {
                        for c in 0..4 {
                            px[c] =
                                (px[c] as f32 * lod.base_color[c]).round().clamp(0.0, 255.0) as u8;
                        }
                    }
                }
                t
            };
            let texture = tint(texture);
            let coarser = coarser.into_iter().map(tint).collect();
            model.push(
                &lod,
                texture,
                texture_level,
                coarser,
                source_triangles,
                lod_cell,
            );
        }
        Ok(model)
    }

    /// Appends one object's (already simplified) mesh.
    fn push(
        &mut self,
        mesh: &Mesh,
        texture: RgbaImage,
        texture_level: u32,
        coarser: Vec<RgbaImage>,
        source_triangles: usize,
        lod_cell: f32,
    ) {
        let first = self.positions.len();
        let first_triangle = self.triangles.len();
        self.positions.extend(&mesh.positions);
        self.normals.extend(mesh.normals.iter().map(|n| {
            let v = Vector3::from(*n)
                .try_normalize(1e-12)
                .unwrap_or(Vector3::z());
            [v.x, v.y, v.z]
        }));
        self.uvs.extend(&mesh.uvs);
        self.triangles
            .extend(mesh.triangles.iter().map(|t| t.map(|i| i + first as u32)));
        self.objects.push(SoftObject {
            name: mesh.name.clone(),
            vertices: first..self.positions.len(),
            triangles: first_triangle..self.triangles.len(),
            texture,
            texture_level,
            coarser,
            source_triangles,
            lod_cell,
        });
    }

    /// How many objects a scene of this model has (one pose each).
    pub fn object_count(&self) -> usize {
        self.objects.len()
    }

    /// Object `o`'s mesh as this model holds it (simplified, object frame, its texture level).
    pub fn object_mesh(&self, o: usize) -> Mesh {
        Mesh {
            texture: self.objects[o].texture.clone(),
            ..self.object_geometry(o)
        }
    }

    /// Object `o`'s geometry with a 1x1 white texture (no copy of its texture).
    fn object_geometry(&self, o: usize) -> Mesh {
        let obj = &self.objects[o];
        let first = obj.vertices.start as u32;
        Mesh {
            name: obj.name.clone(),
            positions: self.positions[obj.vertices.clone()].to_vec(),
            normals: self.normals[obj.vertices.clone()].to_vec(),
            uvs: self.uvs[obj.vertices.clone()].to_vec(),
            triangles: self.triangles[obj.triangles.clone()]
                .iter()
                .map(|t| t.map(|i| i - first))
                .collect(),
            texture: RgbaImage::filled(1, 1, [255; 4]),
            base_color: [1.0; 4],
        }
    }

    /// The same model seen at `width` x `height` (an integer divisor of the soft size) with at
    /// most `max_triangles` per object (each mesh clustered further when it has more): for
    /// scoring many candidates cheaply before the survivors are scored at full size. Sigma and
    /// the cut-off stay in pixels, so the coarse image is blurrier in world terms.
    pub fn resized(&self, width: u32, height: u32, max_triangles: usize) -> Result<SoftModel> {
        if width == 0 || height == 0 || max_triangles == 0 {
            return Err(Error::Config(format!(
                "a soft model cannot be {width}x{height} with {max_triangles} triangles"
            )));
        }
        let mut out = SoftModel {
            width,
            height,
            camera: self.camera.resized(width, height),
            background: fit_to(&self.background, width, height, "background image")?,
            positions: vec![],
            normals: vec![],
            uvs: vec![],
            triangles: vec![],
            objects: vec![],
            ..self.clone()
        };
        for (o, obj) in self.objects.iter().enumerate() {
            let mesh = self.object_geometry(o);
            let (lod, cell) = softpose_assets::simplify::simplify_to(&mesh, max_triangles);
            out.push(
                &lod,
                obj.texture.clone(),
                obj.texture_level,
                obj.coarser.clone(),
                obj.source_triangles,
                if cell > 0.0 { cell } else { obj.lod_cell },
            );
        }
        Ok(out)
    }

    /// An observation at the soft size (box-filtered down from the camera's size if needed).
    pub fn fit_observation(&self, observed: &RgbaImage) -> Result<RgbaImage> {
        fit_to(observed, self.width, self.height, "observed image")
    }

    /// The camera-from-world rotation: world vectors to camera axes.
    pub fn camera_rotation(&self) -> Matrix3<f64> {
        *self
            .camera
            .camera_from_world()
            .rotation
            .to_rotation_matrix()
            .matrix()
    }
}

fn fit_to(img: &RgbaImage, w: u32, h: u32, what: &str) -> Result<RgbaImage> {
    if img.width == w && img.height == h {
        return Ok(img.clone());
    }
    img.downsampled(w, h).map_err(|_| {
        Error::ImageBuffer(format!(
            "{what} is {}x{}; the soft renderer needs {w}x{h} or an integer multiple of it \
             (set soft.width and soft.height to match the camera)",
            img.width, img.height
        ))
    })
}

/// Per triangle, the mip level whose texel size best matches a soft pixel, seen at the camera's
/// distance to the floor, along the triangle's most compressed texture direction (`None` for a
/// triangle of no area in space or in the texture). The longer axis, as a GPU picks its level:
/// by area, a sliver of the texture atlas stretched across a wide face asks for texels far
/// finer than it can show, and its level sets the whole texture's size (see
/// [`filtered_texture`]).
fn triangle_levels(
    scene: &SceneConfig,
    camera: &Camera,
    mesh: &Mesh,
    levels: usize,
) -> Vec<Option<u32>> {
    let depth = (scene.camera.position[2] - scene.bin.floor_top)
        .abs()
        .max(1e-3);
    // On average a face is seen at half its area.
    let px_per_m = camera.intrinsics.fx / depth * 0.5f64.sqrt();
    let (tw, th) = (mesh.texture.width as f64, mesh.texture.height as f64);
    mesh.triangles
        .iter()
        .map(|t| {
            let p = t.map(|i| Vector3::from(mesh.positions[i as usize]).cast::<f64>());
            let uv = t.map(|i| mesh.uvs[i as usize]);
            let texels_per_m = longest_stretch(
                [p[1] - p[0], p[2] - p[0]],
                [0, 1].map(|k| {
                    [
                        (uv[k + 1][0] - uv[0][0]) as f64 * tw,
                        (uv[k + 1][1] - uv[0][1]) as f64 * th,
                    ]
                }),
            )?;
            let texels_per_px = texels_per_m / px_per_m;
            Some((texels_per_px.max(1.0).log2().floor() as u32).min(levels as u32 - 1))
        })
        .collect()
}

/// Texels per metre along the most stretched direction of the affine map that takes a
/// triangle's edges `world` (m) to `texels` (its larger singular value); `None` when the
/// triangle has no area in space or in the texture.
fn longest_stretch(world: [Vector3<f64>; 2], texels: [[f64; 2]; 2]) -> Option<f64> {
    use nalgebra::Matrix2;
    let x = world[0].try_normalize(0.0)?;
    let y = world[0]
        .cross(&world[1])
        .cross(&world[0])
        .try_normalize(0.0)?;
    let local = Matrix2::new(
        world[0].dot(&x),
        world[1].dot(&x),
        world[0].dot(&y),
        world[1].dot(&y),
    );
    let tex = Matrix2::new(texels[0][0], texels[1][0], texels[0][1], texels[1][1]);
    if tex.determinant() == 0.0 {
        return None;
    }
    let stretch = (tex * local.try_inverse()?).singular_values().max();
    (stretch.is_finite() && stretch > 0.0).then_some(stretch)
}

/// The mip level, relative to the level of size `size` and in [0, `levels` - 1], that a GPU
/// samples a triangle at: log2 of the longer of the texel steps per pixel along x and along y of
/// the affine map from its screen vertices `screen` (pixels) to its `uv` times `size`; the
/// coarsest for a triangle of (nearly) no screen area, seen edge-on.
/// `shaders/soft_raster.wgsl` computes the same in f32.
pub fn view_level(screen: [[f64; 2]; 3], uv: [[f64; 2]; 3], size: [f64; 2], levels: u32) -> f64 {
    let top = levels.saturating_sub(1) as f64;
    let e = [1, 2].map(|k| [screen[k][0] - screen[0][0], screen[k][1] - screen[0][1]]);
    let t = [1, 2].map(|k| {
        [
            (uv[k][0] - uv[0][0]) * size[0],
            (uv[k][1] - uv[0][1]) * size[1],
        ]
    });
    let det = e[0][0] * e[1][1] - e[0][1] * e[1][0];
    if det.abs() <= VIEW_MIN_AREA2 {
        return top;
    }
    // Columns of T E^-1: texels per pixel along x and along y.
    let along = |a: f64, b: f64| {
        let d = [0, 1].map(|c| (a * t[0][c] + b * t[1][c]) / det);
        d[0].hypot(d[1])
    };
    let rho = along(e[1][1], -e[0][1]).max(along(-e[1][0], e[0][0]));
    if rho.is_nan() {
        return top;
    }
    rho.max(1.0).log2().min(top)
}

/// Twice the screen area (px^2) at or below which [`view_level`] takes the coarsest level.
pub const VIEW_MIN_AREA2: f64 = 1e-6;

/// The area-weighted median of `per_triangle` levels over `mesh`'s triangles (0 when none has a
/// level): the level that suits most of the surface.
fn median_level(mesh: &Mesh, per_triangle: &[Option<u32>]) -> u32 {
    let mut samples: Vec<(u32, f64)> = mesh
        .triangles
        .iter()
        .zip(per_triangle)
        .filter_map(|(t, l)| {
            let p = t.map(|i| Vector3::from(mesh.positions[i as usize]).cast::<f64>());
            l.map(|l| (l, 0.5 * (p[1] - p[0]).cross(&(p[2] - p[0])).norm()))
        })
        .collect();
    samples.sort_by_key(|s| s.0);
    let total: f64 = samples.iter().map(|s| s.1).sum();
    let mut acc = 0.0;
    samples
        .iter()
        .find(|s| {
            acc += s.1;
            acc >= 0.5 * total
        })
        .map_or(0, |s| s.0)
}

/// One texture at the finest of the triangles' `per_triangle` levels in which each triangle's
/// texels hold its own level, sampled bilinearly: sampling it bilinearly is then, inside each
/// triangle, sampling that triangle's level (up to the finer grid's rounding). Texels no
/// triangle covers take the level of a covered neighbour, so bilinear taps across a triangle's
/// edge see its level too. Returns the texture and its level.
fn filtered_texture(
    levels: &[RgbaImage],
    mesh: &Mesh,
    per_triangle: &[Option<u32>],
) -> (RgbaImage, u32) {
    let Some(finest) = per_triangle.iter().flatten().copied().min() else {
        return (levels[0].clone(), 0);
    };
    let base = &levels[finest as usize];
    let (w, h) = (base.width as usize, base.height as usize);
    if per_triangle.iter().flatten().all(|&l| l == finest) {
        return (base.clone(), finest);
    }
    // The coarsest level among the triangles covering each texel's centre.
    let mut level: Vec<Option<u32>> = vec![None; w * h];
    for (t, l) in mesh.triangles.iter().zip(per_triangle) {
        let Some(l) = *l else { continue };
        let uv = t.map(|i| {
            let [u, v] = mesh.uvs[i as usize];
            [u as f64 * w as f64, v as f64 * h as f64]
        });
        let area = (uv[1][0] - uv[0][0]) * (uv[2][1] - uv[0][1])
            - (uv[2][0] - uv[0][0]) * (uv[1][1] - uv[0][1]);
        if area == 0.0 {
            continue;
        }
        // Texel rows or columns [first, last) that the triangle's box along axis k spans.
        let span = |k: usize, n: usize| {
            let (a, b) = uv
                .iter()
                .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p[k]), b.max(p[k])));
            (a.floor().clamp(0.0, n as f64) as usize)..(b.ceil().clamp(0.0, n as f64) as usize)
        };
        for y in span(1, h) {
            for x in span(0, w) {
                let c = [x as f64 + 0.5, y as f64 + 0.5];
                let edge = |a: [f64; 2], b: [f64; 2]| {
                    ((b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1])) * area.signum()
                };
                let inside = edge(uv[0], uv[1]) >= 0.0
                    && edge(uv[1], uv[2]) >= 0.0
                    && edge(uv[2], uv[0]) >= 0.0;
                if inside {
                    let cell = &mut level[y * w + x];
                    *cell = Some(cell.map_or(l, |m| m.max(l)));
                }
            }
        }
    }
    let covered = level.clone();
    for y in 0..h {
        for x in 0..w {
            if covered[y * w + x].is_some() {
                continue;
            }
            // The coarsest level of the covered texels around it.
            let (x0, y0) = (x.saturating_sub(1), y.saturating_sub(1));
            let (x1, y1) = ((x + 2).min(w), (y + 2).min(h));
            level[y * w + x] = (y0..y1)
                .flat_map(|ny| (x0..x1).map(move |nx| ny * w + nx))
                .filter_map(|i| covered[i])
                .max();
        }
    }
    let mut out = base.clone();
    for y in 0..h {
        for x in 0..w {
            let Some(l) = level[y * w + x].filter(|&l| l > finest) else {
                continue;
            };
            let (u, v) = ((x as f64 + 0.5) / w as f64, (y as f64 + 0.5) / h as f64);
            let px = crate::texture::bilinear(&levels[l as usize], u, v);
            out.data[(y * w + x) * 4..(y * w + x) * 4 + 4].copy_from_slice(&px);
        }
    }
    (out, finest)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_light_is_the_same_as_its_normalised_self_and_no_other() {
        // The default config light, as given and as a renderer keeps it.
        let given = Light {
            ambient: 0.45,
            directional: 0.6,
            direction: [0.3, -0.4, 1.0],
        };
        let kept = given.checked().unwrap();
        assert_ne!(given, kept);
        assert!(given.same_as(&kept) && kept.same_as(&given));
        let tilted = Light {
            direction: [0.32, -0.4, 1.0],
            ..given
        };
        assert!(!tilted.same_as(&given));
        let dimmer = Light {
            ambient: 0.44,
            ..kept
        };
        assert!(!dimmer.same_as(&kept));
        let flat = Light {
            directional: 0.5,
            ..kept
        };
        assert!(!flat.same_as(&kept));
    }

    #[test]
    fn per_triangle_mips_give_the_lid_finer_texels_than_the_label() {
        let mesh = softpose_assets::default_can::mesh();
        let mut scene = SceneConfig::default();
        (scene.soft.width, scene.soft.height) = (320, 240);
        let bg = RgbaImage::filled(320, 240, [0, 0, 0, 255]);
        let uniform = SoftModel::new(&scene, &mesh, &bg).unwrap();
        scene.soft.per_triangle_mips = true;
        let per = SoftModel::new(&scene, &mesh, &bg).unwrap();
        let levels = mip_chain(&mesh.texture);
        let per_triangle = triangle_levels(&scene, &per.camera, &mesh, levels.len());
        let (u, p) = (&uniform.objects[0], &per.objects[0]);
        // One level for the whole mesh is the label's; the caps' triangles want a finer one.
        assert_eq!(u.texture.width, levels[u.texture_level as usize].width);
        assert_eq!(median_level(&mesh, &per_triangle), u.texture_level);
        assert!(per_triangle.contains(&Some(u.texture_level)));
        assert!(
            p.texture_level < u.texture_level,
            "{} {}",
            p.texture_level,
            u.texture_level
        );
        assert_eq!(p.texture.width, levels[p.texture_level as usize].width);
        // Inside each triangle the texels hold that triangle's own level.
        let (w, h) = (p.texture.width as f64, p.texture.height as f64);
        let mut checked = [0usize; 2];
        for (t, l) in mesh.triangles.iter().zip(&per_triangle) {
            let Some(l) = *l else { continue };
            let uv = t.map(|i| mesh.uvs[i as usize]);
            let c = [0, 1].map(|k| uv.iter().map(|q| q[k] as f64).sum::<f64>() / 3.0);
            let (x, y) = ((c[0] * w).floor(), (c[1] * h).floor());
            let centre = ((x + 0.5) / w, (y + 0.5) / h);
            // The centroid's texel lies inside the triangle for all but slivers.
            let inside = |q: (f64, f64)| {
                let e = |a: [f32; 2], b: [f32; 2]| {
                    (b[0] as f64 - a[0] as f64) * (q.1 - a[1] as f64)
                        - (q.0 - a[0] as f64) * (b[1] as f64 - a[1] as f64)
                };
                let s = [e(uv[0], uv[1]), e(uv[1], uv[2]), e(uv[2], uv[0])];
                s.iter().all(|v| *v > 0.0) || s.iter().all(|v| *v < 0.0)
            };
            if !inside(centre) {
                continue;
            }
            let want = crate::texture::bilinear(&levels[l as usize], centre.0, centre.1);
            let got = p.texture.pixel(x as u32, y as u32);
            assert_eq!(got, want, "triangle {t:?} at level {l}");
            checked[(l == p.texture_level) as usize] += 1;
        }
        assert!(checked[0] > 10 && checked[1] > 10, "{checked:?}");
    }

    #[test]
    fn a_sliver_of_the_atlas_takes_the_level_of_its_longer_axis() {
        // One face, 5 cm a side, mapped once evenly and once squashed 16 times along v: both
        // stretch u alike, so both take the same level; by area the sliver would ask for one
        // four times finer (two levels).
        let face = |uv: [[f32; 2]; 3]| Mesh {
            positions: vec![[0.0; 3], [0.05, 0.0, 0.0], [0.0, 0.05, 0.0]],
            normals: vec![[0.0, 0.0, 1.0]; 3],
            uvs: uv.to_vec(),
            triangles: vec![[0, 1, 2]],
            texture: RgbaImage::filled(1024, 1024, [128; 4]),
            ..Mesh::empty("face")
        };
        let even = face([[0.0, 0.0], [0.5, 0.0], [0.0, 0.5]]);
        let sliver = face([[0.0, 0.0], [0.5, 0.0], [0.0, 0.5 / 16.0]]);
        let scene = SceneConfig::default();
        let bg = RgbaImage::filled(scene.soft.width, scene.soft.height, [0, 0, 0, 255]);
        let camera = SoftModel::new(&scene, &even, &bg).unwrap().camera;
        let level = |m: &Mesh| triangle_levels(&scene, &camera, m, 11)[0].unwrap();
        assert!(level(&even) >= 2, "{}", level(&even));
        assert_eq!(level(&sliver), level(&even));
        // The stretch is the map's larger singular value, whatever the edges' order and frame.
        let world = [Vector3::new(0.0, 0.0, 0.1), Vector3::new(0.0, 0.1, 0.0)];
        let s = longest_stretch(world, [[0.0, 40.0], [10.0, 0.0]]).unwrap();
        assert!((s - 400.0).abs() < 1e-9, "{s}");
        assert_eq!(longest_stretch(world, [[0.0, 40.0], [0.0, 80.0]]), None);
    }
}
