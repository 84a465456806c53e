//! The camera: a raster pipeline (depth test, mip-mapped texture sampling, ambient + one
//! directional light) drawing the bin and, optionally, the object (or several objects, each with
//! its own mesh), into an RGBA8 image; and, with the same depth test, which object each pixel
//! shows, for their masks and visibility.

use std::sync::Arc;

use bytemuck::{Pod, Zeroable};
use nalgebra::{Matrix4, Vector3};
use softpose_assets::{Mesh, bin_mesh};
use softpose_core::config::SceneConfig;
use softpose_core::{Camera, Error, Pose, Result, RgbaImage};
use wgpu::util::DeviceExt;

use crate::gpu::Gpu;
use crate::layout::shader_struct;
use crate::shaders;

const COLOR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct Vertex {
    position: [f32; 3],
    normal: [f32; 3],
    uv: [f32; 2],
}

shader_struct! {
    /// `Draw` of `shaders/raster.wgsl`.
    struct DrawUniform as "Draw" {
        clip_from_object: [[f32; 4]; 4],
        world_from_object: [[f32; 4]; 4],
        light_dir: [f32; 4],
        light: [f32; 4],
        base_color: [f32; 4],
    }
}

struct GpuMesh {
    vertices: wgpu::Buffer,
    indices: wgpu::Buffer,
    index_count: u32,
    uniform: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
    base_color: [f32; 4],
}

struct Targets {
    width: u32,
    height: u32,
    color: wgpu::Texture,
    depth: wgpu::TextureView,
    readback: wgpu::Buffer,
    padded_row: u32,
}

/// Renders the scene of a [`SceneConfig`] as its camera sees it.
pub struct HardRenderer {
    gpu: Arc<Gpu>,
    pipeline: wgpu::RenderPipeline,
    bin: GpuMesh,
    objects: Vec<GpuMesh>,
    camera: Camera,
    near: f64,
    far: f64,
    light_dir: [f32; 4],
    light: [f32; 4],
    background: wgpu::Color,
    targets: Targets,
}

/// The raster pipeline of `shaders/raster.wgsl` and the layout of its bind group (the `Draw`
/// uniform, the albedo texture and its sampler).
fn raster_pipeline(gpu: &Gpu) -> Result<(wgpu::BindGroupLayout, wgpu::RenderPipeline)> {
    let device = &gpu.device;
    let module = gpu.shader("raster.wgsl", shaders::RASTER)?;
    let bgl = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("raster"),
        entries: &[
            wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            },
            wgpu::BindGroupLayoutEntry {
                binding: 1,
                visibility: wgpu::ShaderStages::FRAGMENT,
                ty: wgpu::BindingType::Texture {
                    sample_type: wgpu::TextureSampleType::Float { filterable: true },
                    view_dimension: wgpu::TextureViewDimension::D2,
                    multisampled: false,
                },
                count: None,
            },
            wgpu::BindGroupLayoutEntry {
                binding: 2,
                visibility: wgpu::ShaderStages::FRAGMENT,
                ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering),
                count: None,
            },
        ],
    });
    let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some("raster"),
        bind_group_layouts: &[Some(&bgl)],
        immediate_size: 0,
    });
    let attributes = wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Float32x2];
    let pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some("raster"),
        layout: Some(&layout),
        vertex: wgpu::VertexState {
            module: &module,
            entry_point: Some("vs_main"),
            compilation_options: Default::default(),
            buffers: &[Some(wgpu::VertexBufferLayout {
                array_stride: std::mem::size_of::<Vertex>() as u64,
                step_mode: wgpu::VertexStepMode::Vertex,
                attributes: &attributes,
            })],
        },
        primitive: wgpu::PrimitiveState {
            topology: wgpu::PrimitiveTopology::TriangleList,
            cull_mode: None,
            ..Default::default()
        },
        depth_stencil: Some(wgpu::DepthStencilState {
            format: DEPTH_FORMAT,
            depth_write_enabled: Some(true),
            depth_compare: Some(wgpu::CompareFunction::Less),
            stencil: Default::default(),
            bias: Default::default(),
        }),
        multisample: Default::default(),
        fragment: Some(wgpu::FragmentState {
            module: &module,
            entry_point: Some("fs_main"),
            compilation_options: Default::default(),
            targets: &[Some(wgpu::ColorTargetState {
                format: COLOR_FORMAT,
                blend: None,
                write_mask: wgpu::ColorWrites::ALL,
            })],
        }),
        multiview_mask: None,
        cache: None,
    });
    Ok((bgl, pipeline))
}

impl HardRenderer {
    /// Checks `scene` and `object` and uploads the bin (built from `scene.bin`) and the object;
    /// the camera and lights come from `scene`.
    pub fn new(gpu: Arc<Gpu>, scene: &SceneConfig, object: &Mesh) -> Result<Self> {
        Self::with_objects(gpu, scene, std::slice::from_ref(object))
    }

    /// Like [`HardRenderer::new`] for a scene of several objects, `objects[i]` the mesh of object
    /// `i` (the same mesh twice for two of a kind).
    pub fn with_objects(gpu: Arc<Gpu>, scene: &SceneConfig, objects: &[Mesh]) -> Result<Self> {
        scene.validate()?;
        if objects.is_empty() {
            return Err(Error::Usage(
                "a renderer needs at least one object mesh".into(),
            ));
        }
        for object in objects {
            object
                .validate()
                .map_err(|msg| Error::InvalidMesh(format!("mesh {:?}: {msg}", object.name)))?;
        }
        let (bgl, pipeline) = raster_pipeline(&gpu)?;
        let device = &gpu.device;
        let sampler = device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("albedo"),
            address_mode_u: wgpu::AddressMode::ClampToEdge,
            address_mode_v: wgpu::AddressMode::ClampToEdge,
            mag_filter: wgpu::FilterMode::Linear,
            min_filter: wgpu::FilterMode::Linear,
            mipmap_filter: wgpu::MipmapFilterMode::Linear,
            ..Default::default()
        });
        let upload = |mesh: &Mesh| upload_mesh(&gpu, &bgl, &sampler, mesh);
        let bin = upload(&bin_mesh(&scene.bin))?;
        let objects = objects.iter().map(upload).collect::<Result<Vec<_>>>()?;
        let camera = scene.camera()?;
        let l = &scene.lights;
        let d = Vector3::from(l.direction)
            .try_normalize(1e-12)
            .ok_or_else(|| Error::Config("lights.direction must be non-zero".into()))?;
        let bg = l.background;
        let targets = Targets::new(&gpu, camera.intrinsics.width, camera.intrinsics.height);
        Ok(HardRenderer {
            pipeline,
            bin,
            objects,
            camera,
            near: scene.camera.near,
            far: scene.camera.far,
            light_dir: [d.x as f32, d.y as f32, d.z as f32, 0.0],
            light: [l.ambient as f32, l.directional as f32, 0.0, 0.0],
            background: wgpu::Color {
                r: bg[0],
                g: bg[1],
                b: bg[2],
                a: 1.0,
            },
            targets,
            gpu,
        })
    }

    /// The camera it renders with.
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// The scene with the object at `pose`, or the empty bin for `None`.
    pub fn render(&mut self, pose: Option<&Pose>) -> Result<RgbaImage> {
        let draws: Vec<(usize, Pose)> = pose.map(|p| (0, *p)).into_iter().collect();
        self.draw(&draws, false)
    }

    /// Objects in the scene (the meshes it was made with).
    pub fn object_count(&self) -> usize {
        self.objects.len()
    }

    /// The scene with object `i` at `poses[i]`, every object given a pose.
    pub fn render_objects(&mut self, poses: &[Pose]) -> Result<RgbaImage> {
        let draws = self.every_object(poses)?;
        self.draw(&draws, false)
    }

    /// Which object each pixel shows, row-major: `i + 1` for object `i` at `poses[i]`, 0 for the
    /// bin and the background (the same depth test as [`HardRenderer::render_objects`]).
    pub fn object_ids(&mut self, poses: &[Pose]) -> Result<Vec<u8>> {
        let draws = self.every_object(poses)?;
        Ok(self
            .draw(&draws, true)?
            .data
            .chunks_exact(4)
            .map(|p| p[0])
            .collect())
    }

    /// Where object `object` at `pose` would show were it alone, with no bin either (BOP's
    /// full mask), row-major.
    pub fn alone_mask(&mut self, object: usize, pose: &Pose) -> Result<Vec<bool>> {
        if object >= self.objects.len() {
            return Err(Error::Usage(format!(
                "object {object} of a scene of {}",
                self.objects.len()
            )));
        }
        let id = (object + 1) as u8;
        let img = self.draw_meshes(&[(object, *pose)], true, false)?;
        Ok(img.data.chunks_exact(4).map(|p| p[0] == id).collect())
    }

    /// Per object, its pixels in view and its pixels were it alone (no other object, no bin):
    /// the visible fraction is their ratio (BOP's `visib_fract`; 0 of 0 for an object out of
    /// view).
    pub fn visibility(&mut self, poses: &[Pose]) -> Result<Vec<(usize, usize)>> {
        let all = self.object_ids(poses)?;
        (0..poses.len())
            .map(|i| {
                let id = (i + 1) as u8;
                let total = self
                    .alone_mask(i, &poses[i])?
                    .iter()
                    .filter(|&&m| m)
                    .count();
                let seen = all.iter().filter(|&&v| v == id).count();
                Ok((seen, total))
            })
            .collect()
    }

    fn every_object(&self, poses: &[Pose]) -> Result<Vec<(usize, Pose)>> {
        if poses.len() != self.objects.len() {
            return Err(Error::Usage(format!(
                "{} poses for a scene of {} objects: give one pose per object",
                poses.len(),
                self.objects.len()
            )));
        }
        Ok(poses.iter().copied().enumerate().collect())
    }

    fn draw(&mut self, draws: &[(usize, Pose)], ids: bool) -> Result<RgbaImage> {
        self.draw_meshes(draws, ids, true)
    }

    /// Draws the bin (with `bin`) and each (object, pose) of `draws`; with `ids` every mesh is
    /// drawn flat in the colour (object + 1, 0, 0) and the bin black.
    fn draw_meshes(&mut self, draws: &[(usize, Pose)], ids: bool, bin: bool) -> Result<RgbaImage> {
        for (_, p) in draws {
            p.check_finite()?;
        }
        if draws.len() > 254 {
            return Err(Error::Usage(format!(
                "{} objects: at most 254 in one scene",
                draws.len()
            )));
        }
        let (w, h) = (self.camera.intrinsics.width, self.camera.intrinsics.height);
        if (self.targets.width, self.targets.height) != (w, h) {
            self.targets = Targets::new(&self.gpu, w, h);
        }
        let clip_from_world = self.camera.clip_from_world(self.near, self.far);
        let flat = if ids { 1.0 } else { 0.0 };
        let write = |m: &GpuMesh, world_from_object: Matrix4<f64>, id: usize| {
            let u = DrawUniform {
                clip_from_object: to_cols(&(clip_from_world * world_from_object)),
                world_from_object: to_cols(&world_from_object),
                light_dir: self.light_dir,
                light: [self.light[0], self.light[1], flat, 0.0],
                base_color: if ids {
                    [id as f32 / 255.0, 0.0, 0.0, 1.0]
                } else {
                    m.base_color
                },
            };
            self.gpu
                .queue
                .write_buffer(&m.uniform, 0, bytemuck::bytes_of(&u));
        };
        write(&self.bin, Matrix4::identity(), 0);
        for (i, p) in draws {
            write(&self.objects[*i], p.0.to_homogeneous(), i + 1);
        }
        let background = if ids {
            wgpu::Color::BLACK
        } else {
            self.background
        };
        let t = &self.targets;
        let color_view = t.color.create_view(&Default::default());
        let mut enc = self.gpu.device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("camera"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: &color_view,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(background),
                        store: wgpu::StoreOp::Store,
                    },
                })],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &t.depth,
                    depth_ops: Some(wgpu::Operations {
                        load: wgpu::LoadOp::Clear(1.0),
                        store: wgpu::StoreOp::Discard,
                    }),
                    stencil_ops: None,
                }),
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            pass.set_pipeline(&self.pipeline);
            let meshes = std::iter::once(&self.bin)
                .filter(|_| bin)
                .chain(draws.iter().map(|(i, _)| &self.objects[*i]));
            for m in meshes {
                pass.set_bind_group(0, &m.bind_group, &[]);
                pass.set_vertex_buffer(0, m.vertices.slice(..));
                pass.set_index_buffer(m.indices.slice(..), wgpu::IndexFormat::Uint32);
                pass.draw_indexed(0..m.index_count, 0, 0..1);
            }
        }
        enc.copy_texture_to_buffer(
            wgpu::TexelCopyTextureInfo {
                texture: &t.color,
                mip_level: 0,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            wgpu::TexelCopyBufferInfo {
                buffer: &t.readback,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(t.padded_row),
                    rows_per_image: Some(h),
                },
            },
            wgpu::Extent3d {
                width: w,
                height: h,
                depth_or_array_layers: 1,
            },
        );
        self.gpu.queue.submit([enc.finish()]);
        let data = read_buffers(&self.gpu, &[(&t.readback, t.readback.size())])?.remove(0);
        let mut out = Vec::with_capacity((w * h * 4) as usize);
        for row in data.chunks_exact(t.padded_row as usize) {
            out.extend_from_slice(&row[..(w * 4) as usize]);
        }
        RgbaImage::new(w, h, out)
    }
}

impl Targets {
    fn new(gpu: &Gpu, width: u32, height: u32) -> Targets {
        let size = wgpu::Extent3d {
            width,
            height,
            depth_or_array_layers: 1,
        };
        let tex = |format, usage| {
            gpu.device.create_texture(&wgpu::TextureDescriptor {
                label: None,
                size,
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
        };
        let color = tex(
            COLOR_FORMAT,
            wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
        );
        let depth = tex(DEPTH_FORMAT, wgpu::TextureUsages::RENDER_ATTACHMENT)
            .create_view(&Default::default());
        let padded_row = (width * 4).div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT)
            * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
        let readback = gpu.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: (padded_row * height) as u64,
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        Targets {
            width,
            height,
            color,
            depth,
            readback,
            padded_row,
        }
    }
}

/// Maps the first `len` bytes of each buffer, waits for the GPU once, copies them out and unmaps.
pub(crate) fn read_buffers(gpu: &Gpu, buffers: &[(&wgpu::Buffer, u64)]) -> Result<Vec<Vec<u8>>> {
    let receivers: Vec<_> = buffers
        .iter()
        .map(|(buf, len)| {
            let (tx, rx) = std::sync::mpsc::channel();
            buf.slice(..*len).map_async(wgpu::MapMode::Read, move |r| {
                let _ = tx.send(r);
            });
            rx
        })
        .collect();
    gpu.wait()?;
    let mut out = Vec::with_capacity(buffers.len());
    for ((buf, len), rx) in buffers.iter().zip(receivers) {
        rx.recv()
            .map_err(|_| Error::Gpu("the buffer map callback never ran".into()))?
            .map_err(|e| Error::Gpu(format!("mapping a readback buffer failed: {e}")))?;
        let data = buf
            .slice(..*len)
            .get_mapped_range()
            .map_err(|e| Error::Gpu(format!("reading a mapped buffer failed: {e}")))?
            .to_vec();
        buf.unmap();
        out.push(data);
    }
    Ok(out)
}

fn to_cols(m: &Matrix4<f64>) -> [[f32; 4]; 4] {
    let mut c = [[0.0f32; 4]; 4];
    for (j, col) in c.iter_mut().enumerate() {
        for (i, v) in col.iter_mut().enumerate() {
            *v = m[(i, j)] as f32;
        }
    }
    c
}

fn upload_mesh(
    gpu: &Gpu,
    bgl: &wgpu::BindGroupLayout,
    sampler: &wgpu::Sampler,
    mesh: &Mesh,
) -> Result<GpuMesh> {
    let device = &gpu.device;
    let max = device.limits().max_texture_dimension_2d;
    if mesh.texture.width > max || mesh.texture.height > max {
        return Err(Error::Gpu(format!(
            "texture of {:?} is {}x{}, above this adapter's limit of {max}; downscale it",
            mesh.name, mesh.texture.width, mesh.texture.height
        )));
    }
    let vertices: Vec<Vertex> = (0..mesh.positions.len())
        .map(|i| Vertex {
            position: mesh.positions[i],
            normal: mesh.normals[i],
            uv: mesh.uvs[i],
        })
        .collect();
    let vbuf = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("vertices"),
        contents: bytemuck::cast_slice(&vertices),
        usage: wgpu::BufferUsages::VERTEX,
    });
    let ibuf = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("indices"),
        contents: bytemuck::cast_slice(&mesh.triangles),
        usage: wgpu::BufferUsages::INDEX,
    });
    let uniform = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("draw"),
        size: std::mem::size_of::<DrawUniform>() as u64,
        usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let levels = crate::texture::mip_chain(&mesh.texture);
    let texture = device.create_texture(&wgpu::TextureDescriptor {
        label: Some("albedo"),
        size: wgpu::Extent3d {
            width: mesh.texture.width,
            height: mesh.texture.height,
            depth_or_array_layers: 1,
        },
        mip_level_count: levels.len() as u32,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: wgpu::TextureFormat::Rgba8Unorm,
        usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
        view_formats: &[],
    });
    for (level, img) in levels.iter().enumerate() {
        gpu.queue.write_texture(
            wgpu::TexelCopyTextureInfo {
                texture: &texture,
                mip_level: level as u32,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            &img.data,
            wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(img.width * 4),
                rows_per_image: Some(img.height),
            },
            wgpu::Extent3d {
                width: img.width,
                height: img.height,
                depth_or_array_layers: 1,
            },
        );
    }
    let view = texture.create_view(&Default::default());
    let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("raster"),
        layout: bgl,
        entries: &[
            wgpu::BindGroupEntry {
                binding: 0,
                resource: uniform.as_entire_binding(),
            },
            wgpu::BindGroupEntry {
                binding: 1,
                resource: wgpu::BindingResource::TextureView(&view),
            },
            wgpu::BindGroupEntry {
                binding: 2,
                resource: wgpu::BindingResource::Sampler(sampler),
            },
        ],
    });
    Ok(GpuMesh {
        vertices: vbuf,
        indices: ibuf,
        index_count: 3 * mesh.triangles.len() as u32,
        uniform,
        bind_group,
        base_color: mesh.base_color,
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_draw_uniform_matches_the_wgsl() {
        crate::layout::check::same_struct::<super::DrawUniform>("raster", crate::shaders::RASTER);
    }
}
