//! Textured triangle meshes: loading (glTF, OBJ/MTL with a PNG texture), the embedded default can,
//! and the procedural bin.

pub mod bin_mesh;
pub mod default_can;
mod gltf_load;
mod mesh;
mod obj_load;
pub mod ycb;

pub use bin_mesh::bin_mesh;
pub use mesh::Mesh;
