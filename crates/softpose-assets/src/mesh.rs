use std::path::Path;

use nalgebra::{Isometry3, Point3, Vector3};
use softpose_core::{Error, Result, RgbaImage};

/// An indexed triangle mesh in the object frame (metres), one texture, per-vertex normals and
/// texture coordinates. UV (0, 0) is the top-left of the texture image (glTF's convention).
#[derive(Clone, Debug)]
pub struct Mesh {
    /// A label for messages: the OBJ object's name or the glTF file's stem.
    pub name: String,
    /// Vertex positions (object frame, metres).
    pub positions: Vec<[f32; 3]>,
    /// Vertex normals, one per position (computed from the faces when the file has none).
    pub normals: Vec<[f32; 3]>,
    /// Texture coordinates, one per position; (0, 0) is the texture's top-left.
    pub uvs: Vec<[f32; 2]>,
    /// Three indices into `positions` per triangle.
    pub triangles: Vec<[u32; 3]>,
    /// The base colour texture that `uvs` sample (1x1 white until a loader sets one).
    pub texture: RgbaImage,
    /// Multiplies the texture (glTF baseColorFactor, OBJ Kd when a texture is given).
    pub base_color: [f32; 4],
}

impl Mesh {
    /// No geometry yet, a 1x1 white texture: what loaders fill in.
    pub fn empty(name: impl Into<String>) -> Mesh {
        Mesh {
            name: name.into(),
            positions: vec![],
            normals: vec![],
            uvs: vec![],
            triangles: vec![],
            texture: RgbaImage::filled(1, 1, [255; 4]),
            base_color: [1.0; 4],
        }
    }

    /// Loads a `.gltf`, `.glb` or `.obj` file (with its `.mtl` and texture).
    pub fn load(path: &Path) -> Result<Mesh> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(|e| e.to_ascii_lowercase());
        let mesh = match ext.as_deref() {
            Some("gltf") | Some("glb") => crate::gltf_load::load(path)?,
            Some("obj") => crate::obj_load::load(path)?,
            _ => {
                return Err(mesh_err(
                    path,
                    "unknown mesh format; use a glTF (.gltf, .glb) or OBJ (.obj + .mtl) file",
                ));
            }
        };
        mesh.validate().map_err(|msg| mesh_err(path, &msg))?;
        Ok(mesh)
    }

    /// Checks what the renderers rely on; the message says what is wrong.
    pub fn validate(&self) -> std::result::Result<(), String> {
        let n = self.positions.len();
        if n == 0 || self.triangles.is_empty() {
            return Err("the mesh has no triangles".into());
        }
        if self.normals.len() != n {
            return Err(format!("{} normals for {n} vertices", self.normals.len()));
        }
        if self.uvs.len() != n {
            return Err(format!(
                "the mesh has no texture coordinates ({} for {n} vertices); export it with UVs",
                self.uvs.len()
            ));
        }
        if let Some(t) = self
            .triangles
            .iter()
            .find(|t| t.iter().any(|&i| i as usize >= n))
        {
            return Err(format!("triangle {t:?} indexes past the {n} vertices"));
        }
        let all_finite = self
            .positions
            .iter()
            .chain(&self.normals)
            .flatten()
            .chain(self.uvs.iter().flatten())
            .all(|c| c.is_finite());
        if !all_finite {
            return Err("the mesh has NaN or infinite coordinates".into());
        }
        if self.texture.width == 0 || self.texture.height == 0 {
            return Err("the mesh's texture is empty".into());
        }
        // A mesh the renderers cannot agree on: every triangle of zero area (the soft renderer
        // still blurs such a sliver into view, the camera's rasteriser draws nothing), or all
        // vertices within a micrometre (a point).
        let area: f64 = self
            .triangles
            .iter()
            .map(|t| {
                let p = t.map(|i| {
                    let v = self.positions[i as usize];
                    nalgebra::Vector3::new(v[0] as f64, v[1] as f64, v[2] as f64)
                });
                0.5 * (p[1] - p[0]).cross(&(p[2] - p[0])).norm()
            })
            .sum();
        let (lo, hi) = self.bounds();
        let extent = (0..3).map(|k| hi[k] - lo[k]).fold(0.0f32, f32::max);
        if extent < 1e-6 || area < 1e-12 {
            return Err(format!(
                "the mesh is degenerate (extent {extent:.2e} m, surface {area:.2e} m^2): its \
                 triangles enclose no area; check the file's units and faces"
            ));
        }
        Ok(())
    }

    /// The mesh moved by `object_from_mesh` (positions and normals).
    pub fn transformed(mut self, object_from_mesh: &Isometry3<f64>) -> Mesh {
        for p in &mut self.positions {
            let q = object_from_mesh * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            *p = [q.x as f32, q.y as f32, q.z as f32];
        }
        for nrm in &mut self.normals {
            let m = object_from_mesh.rotation
                * Vector3::new(nrm[0] as f64, nrm[1] as f64, nrm[2] as f64);
            *nrm = [m.x as f32, m.y as f32, m.z as f32];
        }
        self
    }

    /// Up to `max` of the vertices (every k-th), in metres in the object frame: the model points
    /// of ADD and ADD-S.
    pub fn sample_points(&self, max: usize) -> Vec<nalgebra::Point3<f64>> {
        let every = self.positions.len().div_ceil(max.max(1)).max(1);
        self.positions
            .iter()
            .step_by(every)
            .map(|p| nalgebra::Point3::new(p[0] as f64, p[1] as f64, p[2] as f64))
            .collect()
    }

    /// Axis-aligned bounds in the object frame.
    pub fn bounds(&self) -> ([f32; 3], [f32; 3]) {
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for p in &self.positions {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        (lo, hi)
    }

    /// Area-weighted vertex normals, for files that carry none.
    pub(crate) fn computed_normals(
        positions: &[[f32; 3]],
        triangles: &[[u32; 3]],
    ) -> Vec<[f32; 3]> {
        let mut acc = vec![Vector3::<f32>::zeros(); positions.len()];
        for t in triangles {
            let [a, b, c] = t.map(|i| Vector3::from(positions[i as usize]));
            let n = (b - a).cross(&(c - a));
            for &i in t {
                acc[i as usize] += n;
            }
        }
        acc.into_iter()
            .map(|n| n.try_normalize(1e-20).unwrap_or(Vector3::z()).into())
            .collect()
    }
}

pub(crate) fn mesh_err(path: &Path, msg: &str) -> Error {
    Error::Mesh {
        path: path.to_owned(),
        msg: msg.to_owned(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with_positions(positions: Vec<[f32; 3]>) -> Mesh {
        let n = positions.len();
        Mesh {
            positions,
            normals: vec![[0.0, 0.0, 1.0]; n],
            uvs: vec![[0.0, 0.0]; n],
            triangles: vec![[0, 1, 2]],
            ..Mesh::empty("probe")
        }
    }

    #[test]
    fn degenerate_meshes_are_refused() {
        let ok = with_positions(vec![[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [0.0, 0.01, 0.0]]);
        assert!(ok.validate().is_ok());
        let sliver = with_positions(vec![[0.0, 0.0, 0.0], [0.01, 0.0, 0.0], [0.02, 0.0, 0.0]]);
        assert!(sliver.validate().unwrap_err().contains("degenerate"));
        let point = with_positions(vec![[0.1, 0.2, 0.3]; 3]);
        assert!(point.validate().unwrap_err().contains("degenerate"));
        assert!(crate::default_can::mesh().validate().is_ok());
    }
}
