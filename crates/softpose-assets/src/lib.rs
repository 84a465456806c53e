//! Textured triangle meshes: loading (glTF, OBJ/MTL with a PNG texture), the embedded default can,
//! and the procedural bin.

pub mod bin_mesh;
pub mod catalog;
pub mod default_can;
mod gltf_load;
mod mesh;
mod obj_load;
pub mod sdf;
pub mod simplify;
pub mod ycb;

pub use bin_mesh::bin_mesh;
pub use mesh::Mesh;

/// The mesh a scene's object config names (placed by its `mesh_pose`), or the embedded default can.
pub fn object_mesh(object: &softpose_core::config::ObjectConfig) -> softpose_core::Result<Mesh> {
    let mesh = match &object.mesh {
        Some(path) => Mesh::load(path)?,
        None => default_can::mesh(),
    };
    Ok(match &object.mesh_pose {
        Some(p) => mesh.transformed(&p.0),
        None => mesh,
    })
}
