use std::path::Path;

use nalgebra::{Matrix3, Matrix4, Point3, Vector3};
use softpose_core::{Result, RgbaImage};

use crate::mesh::{Mesh, mesh_err};

/// Loads every triangle primitive of the default scene (node transforms applied) and the base
/// colour texture of the first textured material. Images are decoded by us rather than by
/// `gltf::import`, which fails on files that also list KTX2 variants (as the YCB can does).
pub(crate) fn load(path: &Path) -> Result<Mesh> {
    let err = |m: String| mesh_err(path, &m);
    let gltf = gltf::Gltf::open(path).map_err(|e| err(format!("not a valid glTF file ({e})")))?;
    let dir = path.parent().unwrap_or(Path::new("."));
    let buffers = gltf::import_buffers(&gltf.document, Some(dir), gltf.blob.clone())
        .map_err(|e| err(format!("its buffers could not be read ({e})")))?;
    let mut m = Mesh::empty(
        path.file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("mesh")
            .to_owned(),
    );
    let mut texture = None;
    let scene = gltf
        .document
        .default_scene()
        .or_else(|| gltf.document.scenes().next())
        .ok_or_else(|| err("the glTF file has no scene".into()))?;
    let mut stack: Vec<(gltf::Node, Matrix4<f32>)> =
        scene.nodes().map(|n| (n, Matrix4::identity())).collect();
    while let Some((node, parent)) = stack.pop() {
        let world = parent * Matrix4::from(node.transform().matrix());
        for child in node.children() {
            stack.push((child, world));
        }
        let Some(mesh) = node.mesh() else { continue };
        let normal_m: Matrix3<f32> = world
            .fixed_view::<3, 3>(0, 0)
            .try_inverse()
            .map(|i| i.transpose())
            .unwrap_or_else(Matrix3::identity);
        for prim in mesh.primitives() {
            if prim.mode() != gltf::mesh::Mode::Triangles {
                continue;
            }
            let reader = prim.reader(|b| buffers.get(b.index()).map(|d| &d.0[..]));
            let positions: Vec<[f32; 3]> = reader
                .read_positions()
                .ok_or_else(|| err("a primitive has no POSITION attribute".into()))?
                .collect();
            let n = positions.len();
            let uvs: Vec<[f32; 2]> = match reader.read_tex_coords(0) {
                Some(t) => t.into_f32().collect(),
                None => {
                    return Err(err(
                        "the mesh has no texture coordinates (TEXCOORD_0); export it with UVs"
                            .into(),
                    ));
                }
            };
            let indices: Vec<u32> = match reader.read_indices() {
                Some(i) => i.into_u32().collect(),
                None => (0..n as u32).collect(),
            };
            let local_tris: Vec<[u32; 3]> = indices
                .chunks_exact(3)
                .map(|t| [t[0], t[1], t[2]])
                .collect();
            let normals: Vec<[f32; 3]> = match reader.read_normals() {
                Some(nr) => nr.collect(),
                None => Mesh::computed_normals(&positions, &local_tris),
            };
            let base = m.positions.len() as u32;
            m.positions.extend(positions.iter().map(|p| {
                let q = world.transform_point(&Point3::from(*p));
                [q.x, q.y, q.z]
            }));
            m.normals.extend(normals.iter().map(|v| {
                let q = (normal_m * Vector3::from(*v))
                    .try_normalize(1e-20)
                    .unwrap_or(Vector3::z());
                [q.x, q.y, q.z]
            }));
            m.uvs.extend(uvs);
            m.triangles.extend(
                local_tris
                    .iter()
                    .map(|t| [base + t[0], base + t[1], base + t[2]]),
            );
            if texture.is_none() {
                let pbr = prim.material().pbr_metallic_roughness();
                if let Some(info) = pbr.base_color_texture() {
                    m.base_color = pbr.base_color_factor();
                    texture = Some(info.texture().source());
                }
            }
        }
    }
    let image = texture.ok_or_else(|| {
        err("no material has a base colour texture; a PNG texture is required".into())
    })?;
    let bytes: Vec<u8> = match image.source() {
        gltf::image::Source::Uri { uri, .. } => {
            if uri.starts_with("data:") {
                return Err(err("embedded data-URI textures are not supported; save the texture as a PNG file beside the glTF".into()));
            }
            let p = dir.join(uri.replace("%20", " "));
            std::fs::read(&p).map_err(|e| err(format!("missing texture {}: {e}", p.display())))?
        }
        gltf::image::Source::View { view, .. } => {
            let data = &buffers[view.buffer().index()].0;
            data[view.offset()..view.offset() + view.length()].to_vec()
        }
    };
    m.texture = RgbaImage::decode(&bytes).map_err(|e| err(format!("texture: {e}")))?;
    Ok(m)
}
