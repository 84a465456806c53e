use std::io::BufRead;
use std::path::{Path, PathBuf};

use softpose_core::{Result, RgbaImage};

use crate::mesh::{Mesh, mesh_err};

fn options() -> tobj::LoadOptions {
    tobj::LoadOptions {
        single_index: true,
        triangulate: true,
        ignore_points: true,
        ignore_lines: true,
    }
}

pub(crate) fn load(path: &Path) -> Result<Mesh> {
    let dir = path.parent().unwrap_or(Path::new(".")).to_owned();
    let file =
        std::fs::File::open(path).map_err(|e| mesh_err(path, &format!("cannot open: {e}")))?;
    let mut reader = std::io::BufReader::new(file);
    let texture_loader = |name: &str| -> std::result::Result<RgbaImage, String> {
        let p: PathBuf = dir.join(name);
        RgbaImage::load_png(&p).map_err(|e| e.to_string())
    };
    from_reader(
        &mut reader,
        |mtl| tobj::load_mtl(dir.join(mtl)),
        texture_loader,
    )
    .map_err(|msg| mesh_err(path, &msg))
}

/// Parses OBJ text; `mtl` resolves material libraries and `texture` loads the diffuse texture.
pub(crate) fn from_reader<B: BufRead>(
    reader: &mut B,
    mtl: impl Fn(&Path) -> tobj::MTLLoadResult,
    texture: impl Fn(&str) -> std::result::Result<RgbaImage, String>,
) -> std::result::Result<Mesh, String> {
    let (models, materials) = tobj::load_obj_buf(reader, &options(), mtl)
        .map_err(|e| format!("not a valid OBJ file ({e})"))?;
    let materials =
        materials.map_err(|e| format!("its material library could not be read ({e})"))?;
    if models.is_empty() {
        return Err("the OBJ file has no objects".into());
    }
    let mut m = Mesh::empty(models[0].name.clone());
    let mut material_id = None;
    let mut any_missing_normals = false;
    for model in &models {
        let mesh = &model.mesh;
        let base = m.positions.len() as u32;
        let n = mesh.positions.len() / 3;
        if mesh.texcoords.len() != 2 * n {
            return Err(format!(
                "object {:?} has no texture coordinates (vt lines); export it with UVs",
                model.name
            ));
        }
        m.positions
            .extend(mesh.positions.chunks_exact(3).map(|c| [c[0], c[1], c[2]]));
        // OBJ's v runs bottom-up; ours, like glTF's, top-down.
        m.uvs
            .extend(mesh.texcoords.chunks_exact(2).map(|c| [c[0], 1.0 - c[1]]));
        if mesh.normals.len() == 3 * n {
            m.normals
                .extend(mesh.normals.chunks_exact(3).map(|c| [c[0], c[1], c[2]]));
        } else {
            any_missing_normals = true;
        }
        m.triangles.extend(
            mesh.indices
                .chunks_exact(3)
                .map(|t| [base + t[0], base + t[1], base + t[2]]),
        );
        material_id = material_id.or(mesh.material_id);
    }
    if any_missing_normals {
        m.normals = Mesh::computed_normals(&m.positions, &m.triangles);
    }
    let material = material_id.and_then(|i| materials.get(i)).ok_or(
        "the OBJ file names no material (usemtl + mtllib); a textured material is required",
    )?;
    let tex = material.diffuse_texture.as_deref().ok_or_else(|| {
        format!(
            "material {:?} has no diffuse texture (map_Kd); a PNG texture is required",
            material.name
        )
    })?;
    m.texture = texture(tex).map_err(|e| format!("missing or unreadable texture {tex:?}: {e}"))?;
    Ok(m)
}
