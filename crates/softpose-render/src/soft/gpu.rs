//! The soft renderer on the GPU: four compute passes per batch of poses (vertices, triangle
//! boxes, tile binning, per-pixel raster) in one submission, one read-back per batch.

use std::sync::Arc;

use softpose_assets::Mesh;
use softpose_core::config::SceneConfig;
use softpose_core::{Error, Pose, Result, RgbaImage};
use wgpu::util::DeviceExt;

use super::model::{Light, SoftModel, WEIGHT_CUTOFF};
use super::{LossGrad, SceneLossGrad, SoftImage, loss};
use crate::gpu::Gpu;
use crate::hard::read_buffers;
use crate::layout::{Module, Pass, shader_struct};
use crate::shaders;

/// Screen tile size in pixels; `shaders/soft_common.wgsl` declares the same (a test checks).
pub const TILE: u32 = 8;
/// Largest batch of scenes per submission.
pub const MAX_BATCH: usize = 64;
/// The most objects a scene may hold; `shaders/soft_raster.wgsl` declares the same (a test
/// checks).
pub const MAX_OBJECTS: usize = 8;

shader_struct! {
    /// `Params` of `shaders/soft_common.wgsl`: the camera, lights and model constants.
    pub(crate) struct Params as "Params" {
        camera_row0: [f32; 4],
        camera_row1: [f32; 4],
        camera_row2: [f32; 4],
        focal: [f32; 2],
        principal: [f32; 2],
        near: f32,
        far: f32,
        gamma: f32,
        sigma: f32,
        cutoff_d2: f32,
        cutoff_d: f32,
        weight_floor: f32,
        coverage_gamma: f32,
        loss_scale: f32,
        width: u32,
        height: u32,
        tiles_x: u32,
        tiles_y: u32,
        vertices: u32,
        triangles: u32,
        poses: u32,
        objects: u32,
        pool_capacity: u32,
        texture_width: u32,
        texture_height: u32,
        cull_back_faces: u32,
        texture_levels: u32,
        view_mips: u32,
        _pad: u32,
    }
}

shader_struct! {
    /// One object's pose in one scene of the batch (`PoseRec`).
    pub(crate) struct PoseRec as "PoseRec" {
        /// Column-major, as WGSL's `mat4x4` reads it.
        world_from_object: [[f32; 4]; 4],
        /// Unit world direction towards the pose's light.
        light_dir: [f32; 3],
        ambient: f32,
        directional: f32,
        background_depth: f32,
        depth_offset: f32,
        _pad: f32,
    }
}

shader_struct! {
    /// Per pose and vertex, written by the vertex pass (`VertexRec`).
    pub(crate) struct VertexRec as "VertexRec" {
        q_iz: [f32; 4],
        m_z: [f32; 4],
    }
}

shader_struct! {
    /// One vertex of the object's mesh (`MeshVertex` of `shaders/soft_vertices.wgsl`).
    pub(crate) struct MeshVertex as "MeshVertex" {
        position: [f32; 3],
        object: u32,
        normal: [f32; 4],
    }
}

shader_struct! {
    /// Where one object's texture lies in the texture buffer (`ObjectRec` of
    /// `shaders/soft_raster.wgsl`).
    pub(crate) struct ObjectRec as "ObjectRec" {
        texture_offset: u32,
        texture_width: u32,
        texture_height: u32,
        texture_levels: u32,
    }
}

const VERTICES: Module = Module {
    file: "soft_vertices.wgsl",
    source: shaders::SOFT_VERTICES,
    bindings: &["params", "poses", "mesh", "recs", "vals"],
};
const TRIANGLES: Module = Module {
    file: "soft_triangles.wgsl",
    source: shaders::SOFT_TRIANGLES,
    bindings: &["params", "tris", "recs", "vals", "boxes", "bounds"],
};
const BINS: Module = Module {
    file: "soft_bins.wgsl",
    source: shaders::SOFT_BINS,
    bindings: &["params", "boxes", "bounds", "ranges", "pool", "head"],
};
const RASTER: Module = Module {
    file: "soft_raster.wgsl",
    source: shaders::SOFT_RASTER,
    bindings: &[
        "params",
        "tris",
        "poses",
        "uvs",
        "recs",
        "vals",
        "boxes",
        "ranges",
        "pool",
        "texture",
        "background",
        "observed",
        "image",
        "partials",
        "objects",
    ],
};
/// The raster pass's buffers, but for `recs`, `observed` and `partials`, which only the
/// gradient uses.
const RENDER_USES: &[&str] = &[
    "params",
    "tris",
    "poses",
    "uvs",
    "vals",
    "boxes",
    "ranges",
    "pool",
    "texture",
    "background",
    "image",
    "objects",
];
const LOSS_USES: &[&str] = &[
    "params",
    "tris",
    "poses",
    "uvs",
    "recs",
    "vals",
    "boxes",
    "ranges",
    "pool",
    "texture",
    "background",
    "observed",
    "partials",
    "objects",
];

/// The four passes of a render and of a loss-and-gradient evaluation, in dispatch order;
/// the last pass is `RENDER`, `LOSS_GRAD` (one object) or `LOSS_GRAD_OBJECTS`.
const PASSES: [Pass; 6] = [
    Pass {
        module: &VERTICES,
        entry: "main",
        uses: VERTICES.bindings,
    },
    Pass {
        module: &TRIANGLES,
        entry: "main",
        uses: TRIANGLES.bindings,
    },
    Pass {
        module: &BINS,
        entry: "main",
        uses: BINS.bindings,
    },
    Pass {
        module: &RASTER,
        entry: "render",
        uses: RENDER_USES,
    },
    Pass {
        module: &RASTER,
        entry: "loss_grad",
        uses: LOSS_USES,
    },
    Pass {
        module: &RASTER,
        entry: "loss_grad_objects",
        uses: LOSS_USES,
    },
];
const RENDER: usize = 3;
const LOSS_GRAD: usize = 4;
const LOSS_GRAD_OBJECTS: usize = 5;

/// Every buffer that grows with the batch size and the binning pool.
struct ScratchBuffers {
    poses: wgpu::Buffer,
    recs: wgpu::Buffer,
    vals: wgpu::Buffer,
    boxes: wgpu::Buffer,
    bounds: wgpu::Buffer,
    ranges: wgpu::Buffer,
    pool: wgpu::Buffer,
    head: wgpu::Buffer,
    image: wgpu::Buffer,
    partials: wgpu::Buffer,
    read_image: wgpu::Buffer,
    read_partials: wgpu::Buffer,
    read_head: wgpu::Buffer,
}

/// The buffers the host writes or reads per batch, and the bind groups over all of them.
struct Scratch {
    batch: usize,
    pool: u64,
    poses: wgpu::Buffer,
    bounds: wgpu::Buffer,
    head: wgpu::Buffer,
    image: wgpu::Buffer,
    partials: wgpu::Buffer,
    read_image: wgpu::Buffer,
    read_partials: wgpu::Buffer,
    read_head: wgpu::Buffer,
    groups: [wgpu::BindGroup; 6],
}

/// The soft renderer on the GPU for one [`SoftModel`]: soft images of a batch of poses, or their
/// meanL1 against an observation with or without its pose gradient (up to 64 scenes per
/// submission). A model of several objects renders scenes, one pose per object, all objects of
/// all scenes in one submission, occlusion resolved by the same depth softmax.
pub struct SoftRenderer {
    gpu: Arc<Gpu>,
    model: SoftModel,
    pipelines: [wgpu::ComputePipeline; 6],
    params: wgpu::Buffer,
    mesh: wgpu::Buffer,
    tris: wgpu::Buffer,
    uvs: wgpu::Buffer,
    texture: wgpu::Buffer,
    objects: wgpu::Buffer,
    background: wgpu::Buffer,
    observed: wgpu::Buffer,
    has_observation: bool,
    /// The observation at the soft size, for the forward-only loss.
    observed_image: Option<RgbaImage>,
    tiles: (u32, u32),
    scratch: Option<Scratch>,
}

fn packed(img: &RgbaImage) -> Vec<u32> {
    img.data
        .chunks_exact(4)
        .map(|p| u32::from_le_bytes([p[0], p[1], p[2], p[3]]))
        .collect()
}

impl SoftRenderer {
    /// `background`: the empty bin seen by the camera (camera or soft size).
    pub fn new(
        gpu: Arc<Gpu>,
        scene: &SceneConfig,
        mesh: &Mesh,
        background: &RgbaImage,
    ) -> Result<Self> {
        let model = SoftModel::new(scene, mesh, background)?;
        Self::from_model(gpu, model)
    }

    /// A renderer of a prepared model (e.g. [`SoftModel::resized`]): compiles the pipelines and
    /// uploads the mesh, texture and background.
    pub fn from_model(gpu: Arc<Gpu>, model: SoftModel) -> Result<Self> {
        if model.objects.is_empty() || model.objects.len() > MAX_OBJECTS {
            return Err(Error::Usage(format!(
                "the soft renderer draws 1 to {MAX_OBJECTS} objects per scene, not {}",
                model.objects.len()
            )));
        }
        let device = &gpu.device;
        let pipeline = |name: &str, src: &str, entry: &str| -> Result<wgpu::ComputePipeline> {
            let module = gpu.shader(name, src)?;
            Ok(
                device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                    label: Some(name),
                    layout: None,
                    module: &module,
                    entry_point: Some(entry),
                    compilation_options: Default::default(),
                    cache: None,
                }),
            )
        };
        let pipelines = PASSES
            .each_ref()
            .map(|p| pipeline(p.module.file, p.module.source, p.entry));
        let [a, b, c, d, e, f] = pipelines;
        let pipelines = [a?, b?, c?, d?, e?, f?];
        let storage = |label: &str, contents: &[u8]| {
            device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents,
                usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
            })
        };
        let mut mesh_data = Vec::with_capacity(model.positions.len());
        let mut tri_data = Vec::with_capacity(model.triangles.len());
        let mut texels = vec![];
        let mut object_data = vec![];
        for (o, obj) in model.objects.iter().enumerate() {
            mesh_data.extend(obj.vertices.clone().map(|v| {
                let (p, n) = (model.positions[v], model.normals[v]);
                MeshVertex {
                    position: p,
                    object: o as u32,
                    normal: [n[0], n[1], n[2], 0.0],
                }
            }));
            tri_data.extend(
                model.triangles[obj.triangles.clone()]
                    .iter()
                    .map(|t| [t[0], t[1], t[2], o as u32]),
            );
            object_data.push(ObjectRec {
                texture_offset: texels.len() as u32,
                texture_width: obj.texture.width,
                texture_height: obj.texture.height,
                texture_levels: 1 + obj.coarser.len() as u32,
            });
            texels.extend(packed(&obj.texture));
            for level in &obj.coarser {
                texels.extend(packed(level));
            }
        }
        let tiles = (model.width.div_ceil(TILE), model.height.div_ceil(TILE));
        let blank = vec![0u32; (model.width * model.height) as usize];
        let r = SoftRenderer {
            params: device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("soft params"),
                size: std::mem::size_of::<Params>() as u64,
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }),
            mesh: storage("soft mesh", bytemuck::cast_slice(&mesh_data)),
            tris: storage("soft triangles", bytemuck::cast_slice(&tri_data)),
            uvs: storage("soft uvs", bytemuck::cast_slice(&model.uvs)),
            texture: storage("soft texture", bytemuck::cast_slice(&texels)),
            objects: storage("soft objects", bytemuck::cast_slice(&object_data)),
            background: storage(
                "soft background",
                bytemuck::cast_slice(&packed(&model.background)),
            ),
            observed: storage("soft observed", bytemuck::cast_slice(&blank)),
            has_observation: false,
            observed_image: None,
            tiles,
            scratch: None,
            pipelines,
            model,
            gpu,
        };
        r.write_params(1, 1);
        Ok(r)
    }

    /// The model it renders, with the current lighting.
    pub fn model(&self) -> &SoftModel {
        &self.model
    }

    /// A renderer of the same model and lights at `width` x `height` (an integer divisor of the
    /// soft size) with at most `max_triangles` (see [`SoftModel::resized`]), without an
    /// observation.
    pub fn resized(&self, width: u32, height: u32, max_triangles: usize) -> Result<SoftRenderer> {
        Self::from_model(
            self.gpu.clone(),
            self.model.resized(width, height, max_triangles)?,
        )
    }

    /// Lights later renders with `ambient + directional * max(n . l, 0)`, `l` the unit world
    /// direction towards the light (`direction` need not be unit length).
    pub fn set_lighting(
        &mut self,
        ambient: f64,
        directional: f64,
        direction: [f64; 3],
    ) -> Result<()> {
        self.model.light = Light {
            ambient,
            directional,
            direction,
        }
        .checked()?;
        Ok(())
    }

    /// Whether later renders skip back faces (see [`SoftModel::cull_back_faces`]).
    pub fn set_back_face_culling(&mut self, cull: bool) {
        self.model.cull_back_faces = cull;
    }

    /// Sets the observed image the loss compares against (camera or soft size).
    pub fn set_observation(&mut self, observed: &RgbaImage) -> Result<()> {
        let img = self.model.fit_observation(observed)?;
        self.gpu
            .queue
            .write_buffer(&self.observed, 0, bytemuck::cast_slice(&packed(&img)));
        self.has_observation = true;
        self.observed_image = Some(img);
        Ok(())
    }

    /// How many objects each scene holds (one pose each).
    pub fn object_count(&self) -> usize {
        self.model.objects.len()
    }

    /// An error unless the model holds one object: the pose-per-image calls.
    fn single(&self, call: &str) -> Result<()> {
        match self.object_count() {
            1 => Ok(()),
            k => Err(Error::Usage(format!(
                "{call} takes one pose per image, but this renderer draws {k} objects per \
                 scene: use {call}_scenes with {k} poses per scene"
            ))),
        }
    }

    /// The scenes' poses, one after another, after checking each scene has one per object.
    fn flatten<S: AsRef<[Pose]>>(&self, scenes: &[S]) -> Result<Vec<Pose>> {
        let k = self.object_count();
        let mut flat = Vec::with_capacity(scenes.len() * k);
        for (i, scene) in scenes.iter().enumerate() {
            let poses = scene.as_ref();
            if poses.len() != k {
                return Err(Error::Usage(format!(
                    "scene {i} has {} poses; this renderer draws {k} objects ({}), one pose each",
                    poses.len(),
                    self.object_names()
                )));
            }
            flat.extend_from_slice(poses);
        }
        Ok(flat)
    }

    fn object_names(&self) -> String {
        let names: Vec<&str> = self.model.objects.iter().map(|o| o.name.as_str()).collect();
        names.join(", ")
    }

    /// Soft images of a batch of poses, under the renderer's light (a one-object model).
    pub fn render(&mut self, poses: &[Pose]) -> Result<Vec<SoftImage>> {
        self.single("render")?;
        let lights = vec![self.model.light; poses.len()];
        self.render_checked(poses, &lights)
    }

    /// Soft images of a batch of scenes, each one pose per object in the model's object order,
    /// under the renderer's light.
    pub fn render_scenes<S: AsRef<[Pose]>>(&mut self, scenes: &[S]) -> Result<Vec<SoftImage>> {
        let flat = self.flatten(scenes)?;
        let lights = vec![self.model.light; scenes.len()];
        self.render_checked(&flat, &lights)
    }

    /// Soft images of a batch of poses, pose `i` under `lights[i]`: light hypotheses scored in
    /// one submission (on lavapipe 15 lights at one coarse pose took 51 ms as one batch and 98 ms
    /// as 15 submissions: `benches/starts.rs`). A one-object model.
    pub fn render_lit(&mut self, poses: &[Pose], lights: &[Light]) -> Result<Vec<SoftImage>> {
        self.single("render_lit")?;
        if lights.len() != poses.len() {
            return Err(Error::Usage(format!(
                "render_lit: {} poses but {} lights (one light per pose)",
                poses.len(),
                lights.len()
            )));
        }
        let lights: Vec<Light> = lights.iter().map(|l| l.checked()).collect::<Result<_>>()?;
        self.render_checked(poses, &lights)
    }

    /// Renders the scenes of `flat` (object_count poses each), scene `i` under `lights[i]`
    /// (already checked: unit directions).
    fn render_checked(&mut self, flat: &[Pose], lights: &[Light]) -> Result<Vec<SoftImage>> {
        let k = self.object_count();
        let mut out = Vec::with_capacity(lights.len());
        for (chunk, lit) in flat.chunks(MAX_BATCH * k).zip(lights.chunks(MAX_BATCH)) {
            let bytes = self.run(chunk, lit, false)?;
            let floats: &[f32] = bytemuck::cast_slice(&bytes);
            let n = (self.model.width * self.model.height * 4) as usize;
            out.extend(floats.chunks_exact(n).take(lit.len()).map(|d| SoftImage {
                width: self.model.width,
                height: self.model.height,
                data: d.to_vec(),
            }));
        }
        Ok(out)
    }

    fn observation(&self) -> Result<&RgbaImage> {
        self.observed_image
            .as_ref()
            .ok_or_else(|| Error::Usage("no observation set: call set_observation first".into()))
    }

    /// meanL1 against the observation without its gradient: the forward pass only, the loss
    /// summed on the host (what a sampler that needs no gradient pays). A one-object model.
    pub fn loss(&mut self, poses: &[Pose]) -> Result<Vec<f64>> {
        self.single("loss")?;
        self.observation()?;
        let images = self.render(poses)?;
        let obs = self.observation()?;
        Ok(images.iter().map(|img| img.mean_l1(obs)).collect())
    }

    /// [`SoftRenderer::loss`] of whole scenes (one pose per object).
    pub fn loss_scenes<S: AsRef<[Pose]>>(&mut self, scenes: &[S]) -> Result<Vec<f64>> {
        self.observation()?;
        let images = self.render_scenes(scenes)?;
        let obs = self.observation()?;
        Ok(images.iter().map(|img| img.mean_l1(obs)).collect())
    }

    /// meanL1 against the observation and its pose gradient, for a batch of poses (a one-object
    /// model).
    pub fn loss_grad(&mut self, poses: &[Pose]) -> Result<Vec<LossGrad>> {
        self.single("loss_grad")?;
        Ok(self
            .loss_grad_flat(poses)?
            .into_iter()
            .map(|g| g.object(0))
            .collect())
    }

    /// meanL1 against the observation and its gradient by every object's pose, for a batch of
    /// scenes (one pose per object), all in one submission per 64 scenes.
    pub fn loss_grad_scenes<S: AsRef<[Pose]>>(
        &mut self,
        scenes: &[S],
    ) -> Result<Vec<SceneLossGrad>> {
        let flat = self.flatten(scenes)?;
        self.loss_grad_flat(&flat)
    }

    fn loss_grad_flat(&mut self, flat: &[Pose]) -> Result<Vec<SceneLossGrad>> {
        if self.model.view_mips {
            return Err(Error::Usage(
                "a soft model with soft.view_mips has no pose gradient (its mip levels follow \
                 the pose): use it for renders and losses, and a model without it for gradients"
                    .into(),
            ));
        }
        if !self.has_observation {
            return Err(Error::Usage(
                "no observation set: call set_observation first".into(),
            ));
        }
        let k = self.object_count();
        let mut out = Vec::with_capacity(flat.len() / k);
        let ntiles = (self.tiles.0 * self.tiles.1) as usize;
        // The shader's sums are in camera axes; theta's are the world's.
        let world_from_camera = self.model.camera_rotation().transpose();
        for chunk in flat.chunks(MAX_BATCH * k) {
            let scenes = chunk.len() / k;
            let lights = vec![self.model.light; scenes];
            let bytes = self.run(chunk, &lights, true)?;
            let floats: &[f32] = bytemuck::cast_slice(&bytes);
            for b in 0..scenes {
                let mut loss = 0.0;
                let mut grads = Vec::with_capacity(k);
                for o in 0..k {
                    let mut acc = [0.0f64; 8];
                    for t in 0..ntiles {
                        let base = ((b * ntiles + t) * k + o) * 8;
                        for (a, v) in acc.iter_mut().zip(&floats[base..base + 8]) {
                            *a += *v as f64;
                        }
                    }
                    if o == 0 {
                        loss = acc[0];
                    }
                    let dt = world_from_camera * nalgebra::Vector3::new(acc[1], acc[2], acc[3]);
                    let dw = world_from_camera * nalgebra::Vector3::new(acc[4], acc[5], acc[6]);
                    grads.push([dt.x, dt.y, dt.z, dw.x, dw.y, dw.z]);
                }
                out.push(SceneLossGrad { loss, grads });
            }
        }
        Ok(out)
    }

    fn write_params(&self, batch: usize, pool: u64) {
        let m = &self.model;
        let rc = m.camera_rotation();
        let tc = m.camera.camera_from_world().translation.vector;
        let k = &m.camera.intrinsics;
        let row = |i: usize| {
            [
                rc[(i, 0)] as f32,
                rc[(i, 1)] as f32,
                rc[(i, 2)] as f32,
                tc[i] as f32,
            ]
        };
        let p = Params {
            camera_row0: row(0),
            camera_row1: row(1),
            camera_row2: row(2),
            focal: [k.fx as f32, k.fy as f32],
            principal: [k.cx as f32, k.cy as f32],
            near: m.near as f32,
            far: m.far as f32,
            gamma: m.gamma as f32,
            sigma: m.sigma as f32,
            cutoff_d2: m.cutoff_d2 as f32,
            cutoff_d: m.cutoff_d2.sqrt() as f32,
            weight_floor: (m.gamma * WEIGHT_CUTOFF.ln()) as f32,
            coverage_gamma: (m.gamma * m.coverage_exponent) as f32,
            loss_scale: loss::scale(m.width, m.height) as f32,
            width: m.width,
            height: m.height,
            tiles_x: self.tiles.0,
            tiles_y: self.tiles.1,
            vertices: m.positions.len() as u32,
            triangles: m.triangles.len() as u32,
            poses: batch as u32,
            objects: m.objects.len() as u32,
            pool_capacity: pool.min(u32::MAX as u64) as u32,
            texture_width: m.objects[0].texture.width,
            texture_height: m.objects[0].texture.height,
            cull_back_faces: m.cull_back_faces as u32,
            texture_levels: 1 + m.objects[0].coarser.len() as u32,
            view_mips: m.view_mips as u32,
            _pad: 0,
        };
        self.gpu
            .queue
            .write_buffer(&self.params, 0, bytemuck::bytes_of(&p));
    }

    /// Makes sure scratch buffers hold `batch` scenes and a pool of `pool` entries.
    fn ensure(&mut self, batch: usize, pool: u64) -> Result<()> {
        if let Some(s) = &self.scratch
            && s.batch >= batch
            && s.pool >= pool
        {
            return Ok(());
        }
        let (batch, pool) = match &self.scratch {
            Some(s) => (batch.max(s.batch), pool.max(s.pool)),
            None => (batch, pool),
        };
        let buffers = self.scratch_buffers(batch as u64, pool)?;
        let groups = PASSES.each_ref().map(|pass| self.bind(pass, &buffers));
        self.scratch = Some(Scratch {
            batch,
            pool,
            poses: buffers.poses,
            bounds: buffers.bounds,
            head: buffers.head,
            image: buffers.image,
            partials: buffers.partials,
            read_image: buffers.read_image,
            read_partials: buffers.read_partials,
            read_head: buffers.read_head,
            groups,
        });
        Ok(())
    }

    /// The buffers that grow with the batch (`b` scenes) and the binning pool.
    fn scratch_buffers(&self, b: u64, pool: u64) -> Result<ScratchBuffers> {
        let max_binding = self.gpu.device.limits().max_storage_buffer_binding_size;
        let m = &self.model;
        let (nv, nt) = (m.positions.len() as u64, m.triangles.len() as u64);
        let ntiles = (self.tiles.0 * self.tiles.1) as u64;
        let pixels = (m.width * m.height) as u64;
        let k = m.objects.len() as u64;
        let device = &self.gpu.device;
        let mut too_big = None;
        let mut buf = |label: &str, size: u64, usage: wgpu::BufferUsages| {
            if size > max_binding && usage.contains(wgpu::BufferUsages::STORAGE) {
                too_big = Some((label.to_owned(), size));
            }
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: size.clamp(16, max_binding.max(16)),
                usage,
                mapped_at_creation: false,
            })
        };
        let st = wgpu::BufferUsages::STORAGE
            | wgpu::BufferUsages::COPY_DST
            | wgpu::BufferUsages::COPY_SRC;
        let rd = wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST;
        let size = |n: u64, t: usize| n * t as u64;
        let out = ScratchBuffers {
            poses: buf("soft poses", size(b * k, size_of::<PoseRec>()), st),
            recs: buf(
                "soft vertex records",
                size(b * nv, size_of::<VertexRec>()),
                st,
            ),
            vals: buf("soft vertex values", b * nv * 16, st),
            boxes: buf("soft boxes", b * nt * 16, st),
            bounds: buf("soft bounds", b * 16, st),
            ranges: buf("soft ranges", b * ntiles * 8, st),
            pool: buf("soft pool", pool * 4, st),
            head: buf("soft head", 16, st),
            image: buf("soft image", b * pixels * 16, st),
            partials: buf("soft partials", b * ntiles * k * 32, st),
            read_image: buf("soft image readback", b * pixels * 16, rd),
            read_partials: buf("soft partials readback", b * ntiles * k * 32, rd),
            read_head: buf("soft head readback", 16, rd),
        };
        if let Some((label, size)) = too_big {
            return Err(Error::Gpu(format!(
                "{label} needs {size} bytes, above this adapter's storage-buffer limit of \
                 {max_binding}; use smaller batches or a smaller soft image"
            )));
        }
        Ok(out)
    }

    /// The buffer a shader calls `name`.
    fn buffer<'a>(&'a self, s: &'a ScratchBuffers, name: &str) -> &'a wgpu::Buffer {
        match name {
            "params" => &self.params,
            "mesh" => &self.mesh,
            "tris" => &self.tris,
            "uvs" => &self.uvs,
            "texture" => &self.texture,
            "objects" => &self.objects,
            "background" => &self.background,
            "observed" => &self.observed,
            "poses" => &s.poses,
            "recs" => &s.recs,
            "vals" => &s.vals,
            "boxes" => &s.boxes,
            "bounds" => &s.bounds,
            "ranges" => &s.ranges,
            "pool" => &s.pool,
            "head" => &s.head,
            "image" => &s.image,
            "partials" => &s.partials,
            other => unreachable!("no soft buffer is called {other}"),
        }
    }

    /// The bind group of `pass`: each buffer it uses at the binding its WGSL declares.
    fn bind(&self, pass: &Pass, s: &ScratchBuffers) -> wgpu::BindGroup {
        let index = PASSES
            .iter()
            .position(|p| std::ptr::eq(p, pass))
            .expect("one of PASSES");
        let entries: Vec<wgpu::BindGroupEntry> = pass
            .uses
            .iter()
            .map(|name| wgpu::BindGroupEntry {
                binding: pass.module.binding(name),
                resource: self.buffer(s, name).as_entire_binding(),
            })
            .collect();
        self.gpu
            .device
            .create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some(pass.entry),
                layout: &self.pipelines[index].get_bind_group_layout(0),
                entries: &entries,
            })
    }

    /// Runs one batch of scenes (`flat`: object_count poses each, scene `i` under `lights[i]`);
    /// returns the image or partials bytes. Retries with a larger binning pool if the first one
    /// overflowed.
    fn run(&mut self, flat: &[Pose], lights: &[Light], grad: bool) -> Result<Vec<u8>> {
        let md = &self.model;
        let k = md.objects.len();
        let cam = md.camera.camera_from_world();
        let zn = |p: &Pose| {
            (md.far - (cam * nalgebra::Point3::from(p.translation())).z) / (md.far - md.near)
        };
        let mut recs = Vec::with_capacity(flat.len());
        for (scene, l) in flat.chunks_exact(k).zip(lights) {
            // Depths relative to the first object's centre, the differences taken in f64.
            let reference = zn(&scene[0]);
            for p in scene {
                p.check_finite()?;
                let m = p.0.to_homogeneous();
                recs.push(PoseRec {
                    world_from_object: std::array::from_fn(|c| {
                        std::array::from_fn(|r| m[(r, c)] as f32)
                    }),
                    light_dir: l.direction.map(|c| c as f32),
                    ambient: l.ambient as f32,
                    directional: l.directional as f32,
                    background_depth: (md.background_depth - reference) as f32,
                    depth_offset: (zn(p) - reference) as f32,
                    _pad: 0.0,
                });
            }
        }
        let b = lights.len();
        let initial_pool = 1u64 << 20;
        let mut pool = self.scratch.as_ref().map_or(initial_pool, |s| s.pool);
        for _ in 0..8 {
            self.ensure(b, pool)?;
            let s = self.scratch.as_ref().expect("ensured");
            self.write_params(b, s.pool);
            let q = &self.gpu.queue;
            q.write_buffer(&s.poses, 0, bytemuck::cast_slice(&recs));
            let init: Vec<i32> = (0..b).flat_map(|_| [i32::MAX, i32::MAX, -1, -1]).collect();
            q.write_buffer(&s.bounds, 0, bytemuck::cast_slice(&init));
            q.write_buffer(&s.head, 0, bytemuck::cast_slice(&[0u32; 4]));
            let m = &self.model;
            let ntiles = self.tiles.0 * self.tiles.1;
            let dispatches = [
                (0, m.positions.len().div_ceil(64) as u32),
                (1, m.triangles.len().div_ceil(64) as u32),
                (2, ntiles.div_ceil(64)),
                (
                    match (grad, k) {
                        (false, _) => RENDER,
                        (true, 1) => LOSS_GRAD,
                        (true, _) => LOSS_GRAD_OBJECTS,
                    },
                    ntiles,
                ),
            ];
            let mut enc = self.gpu.device.create_command_encoder(&Default::default());
            {
                let mut pass = enc.begin_compute_pass(&Default::default());
                for (i, x) in dispatches {
                    pass.set_pipeline(&self.pipelines[i]);
                    pass.set_bind_group(0, &s.groups[i], &[]);
                    pass.dispatch_workgroups(x, b as u32, 1);
                }
            }
            let (src, dst, bytes) = if grad {
                (
                    &s.partials,
                    &s.read_partials,
                    b as u64 * ntiles as u64 * k as u64 * 32,
                )
            } else {
                (
                    &s.image,
                    &s.read_image,
                    b as u64 * (m.width * m.height) as u64 * 16,
                )
            };
            enc.copy_buffer_to_buffer(src, 0, dst, 0, bytes);
            enc.copy_buffer_to_buffer(&s.head, 0, &s.read_head, 0, 16);
            q.submit([enc.finish()]);
            let mut read = read_buffers(&self.gpu, &[(&s.read_head, 16), (dst, bytes)])?;
            let head: &[u32] = bytemuck::cast_slice(&read[0]);
            if head[1] == 0 {
                return Ok(read.remove(1));
            }
            pool = (head[0] as u64 + 1024).next_power_of_two().max(2 * s.pool);
        }
        Err(Error::Gpu(
            "the soft renderer's tile lists kept overflowing".into(),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::layout::check;

    #[test]
    fn host_structs_match_the_wgsl() {
        for (file, src) in [
            ("soft_vertices", shaders::SOFT_VERTICES),
            ("soft_triangles", shaders::SOFT_TRIANGLES),
            ("soft_bins", shaders::SOFT_BINS),
            ("soft_raster", shaders::SOFT_RASTER),
        ] {
            check::same_struct::<Params>(file, src);
        }
        check::same_struct::<PoseRec>("soft_raster", shaders::SOFT_RASTER);
        check::same_struct::<VertexRec>("soft_raster", shaders::SOFT_RASTER);
        check::same_struct::<MeshVertex>("soft_vertices", shaders::SOFT_VERTICES);
        check::same_struct::<ObjectRec>("soft_raster", shaders::SOFT_RASTER);
    }

    #[test]
    fn buffers_are_bound_by_their_wgsl_names() {
        check::same_bindings(&PASSES);
    }

    #[test]
    fn shared_constants_agree() {
        let src = shaders::SOFT_RASTER;
        assert_eq!(check::constant("soft_raster", src, "TILE"), TILE as f64);
        assert_eq!(
            check::constant("soft_raster", src, "MAX_OBJECTS"),
            MAX_OBJECTS as f64
        );
        assert_eq!(
            check::constant("soft_raster", src, "VIEW_MIN_AREA2") as f32,
            crate::soft::model::VIEW_MIN_AREA2 as f32
        );
        use crate::soft::reference::{CULL_COS, MIN_ALTITUDE, MIN_EDGE2};
        assert_eq!(
            check::constant("soft_triangles", shaders::SOFT_TRIANGLES, "CULL_COS") as f32,
            CULL_COS as f32
        );
        assert_eq!(
            check::constant("soft_raster", src, "MIN_EDGE2") as f32,
            MIN_EDGE2 as f32
        );
        assert_eq!(
            check::constant("soft_raster", src, "MIN_ALTITUDE") as f32,
            MIN_ALTITUDE as f32
        );
    }
}
