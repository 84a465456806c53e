//! The objects a cluttered bin can hold, by name: softpose's embedded default can, and the YCB
//! objects of Drake's manipulation-station clutter scenes read from a `drake_models` folder (its
//! `ycb/*.sdf`: collision shapes, mass and the glTF mesh). Nothing here needs the YCB files
//! unless a YCB object is asked for.

use std::path::Path;

use nalgebra::{Isometry3, Vector3};
use softpose_core::shape::Shape;
use softpose_core::{Error, Result};

use crate::sdf::SdfModel;
use crate::{Mesh, default_can};

/// Names, SDF files and BOP YCB-Video object ids of the YCB objects softpose knows.
pub const YCB_OBJECTS: [(&str, &str, u32); 6] = [
    ("cracker_box", "003_cracker_box", 2),
    ("sugar_box", "004_sugar_box", 3),
    ("soup_can", "005_tomato_soup_can", 4),
    ("mustard_bottle", "006_mustard_bottle", 5),
    ("gelatin_box", "009_gelatin_box", 8),
    ("potted_meat_can", "010_potted_meat_can", 9),
];

/// BOP object id of softpose's embedded default can (as in single-object datasets).
pub const DEFAULT_CAN_OBJ_ID: u32 = 1;

/// An object kind ready for physics and rendering, in its object frame: the can's axis along
/// local +z (the soup can and the default can), a YCB box's link frame otherwise.
#[derive(Clone, Debug)]
pub struct ObjectKind {
    /// Its name (`can`, `soup_can`, `cracker_box`, ...).
    pub name: String,
    /// Its BOP object id.
    pub obj_id: u32,
    /// The textured mesh in the object frame.
    pub mesh: Mesh,
    /// Object-from-shape poses and collision shapes.
    pub shapes: Vec<(Isometry3<f64>, Shape)>,
    /// Mass (kg).
    pub mass: f64,
}

/// glTF is y-up; Drake (and softpose) are z-up.
fn drake_from_gltf() -> Isometry3<f64> {
    Isometry3::rotation(Vector3::x() * std::f64::consts::FRAC_PI_2)
}

impl ObjectKind {
    /// The embedded default can: the scene configuration's cylinder (`radius`, `height`, `mass`).
    pub fn default_can(radius: f64, height: f64, mass: f64) -> ObjectKind {
        ObjectKind {
            name: "can".into(),
            obj_id: DEFAULT_CAN_OBJ_ID,
            mesh: default_can::mesh(),
            shapes: vec![(
                Isometry3::identity(),
                Shape::Cylinder {
                    radius,
                    length: height,
                },
            )],
            mass,
        }
    }

    /// The YCB object `name` (see [`YCB_OBJECTS`]) from `ycb_root`, the folder holding
    /// `ycb/NAME.sdf` and `ycb/meshes/` (Drake's `drake_models` layout, as `../shared/ycb`).
    pub fn ycb(name: &str, ycb_root: &Path) -> Result<ObjectKind> {
        let Some(&(_, file, obj_id)) = YCB_OBJECTS.iter().find(|(n, _, _)| *n == name) else {
            return Err(Error::Usage(format!(
                "unknown object {name:?}: use can (the embedded default) or one of {}",
                YCB_OBJECTS.map(|o| o.0).join(", ")
            )));
        };
        let sdf_path = ycb_root.join("ycb").join(format!("{file}.sdf"));
        let model = SdfModel::load(&sdf_path)?;
        let visual = model.visual.as_ref().ok_or_else(|| {
            Error::Unreadable(format!("SDF {}: no visual mesh", sdf_path.display()))
        })?;
        let mesh_path = model.mesh_path(&sdf_path).ok_or_else(|| {
            Error::Unreadable(format!(
                "SDF {}: its mesh {} is not under {}",
                sdf_path.display(),
                visual.uri,
                ycb_root.display()
            ))
        })?;
        // The soup can's link has its axis along +y; softpose's can frame has it along +z.
        let object_from_link = if name == "soup_can" {
            Isometry3::rotation(Vector3::x() * std::f64::consts::FRAC_PI_2)
        } else {
            Isometry3::identity()
        };
        let mesh = Mesh::load(&mesh_path)?
            .transformed(&(object_from_link * visual.pose * drake_from_gltf()));
        let shapes = model.shapes_in(&object_from_link);
        if shapes.is_empty() {
            return Err(Error::Unreadable(format!(
                "SDF {}: no collision box, cylinder or sphere of 1 mm or more",
                sdf_path.display()
            )));
        }
        Ok(ObjectKind {
            name: name.into(),
            obj_id,
            mesh,
            shapes,
            mass: model.mass,
        })
    }

    /// Radius (m) of a sphere about the object frame's origin that holds every collision shape.
    pub fn bounding_radius(&self) -> f64 {
        self.shapes
            .iter()
            .map(|(p, s)| p.translation.vector.norm() + s.bounding_radius())
            .fold(0.0, f64::max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_names_list_the_known_ones() {
        let e = ObjectKind::ycb("teapot", Path::new("/nowhere"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("teapot") && e.contains("cracker_box") && e.contains("can"),
            "{e}"
        );
        let e = ObjectKind::ycb("sugar_box", Path::new("/nowhere"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("004_sugar_box.sdf"), "{e}");
    }

    #[test]
    fn the_default_can_is_the_config_cylinder() {
        let k = ObjectKind::default_can(0.033, 0.1, 0.35);
        assert_eq!(k.obj_id, DEFAULT_CAN_OBJ_ID);
        assert!((k.bounding_radius() - 0.033f64.hypot(0.05)).abs() < 1e-12);
    }

    /// The shared YCB objects, when present: each mesh sits inside its collision shapes' reach,
    /// centred on the object frame (the SDF's visual pose places it).
    #[test]
    fn ycb_objects_load_with_their_meshes_around_their_shapes() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/ycb");
        if !root.exists() {
            assert!(std::env::var_os("SOFTPOSE_REQUIRE_YCB").is_none());
            return;
        }
        for (name, _, id) in YCB_OBJECTS {
            let k = ObjectKind::ycb(name, &root).unwrap();
            assert_eq!(k.obj_id, id);
            let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
            for p in &k.mesh.positions {
                for a in 0..3 {
                    lo[a] = lo[a].min(p[a] as f64);
                    hi[a] = hi[a].max(p[a] as f64);
                }
            }
            let r = k.bounding_radius();
            for a in 0..3 {
                let centre = 0.5 * (lo[a] + hi[a]);
                assert!(
                    centre.abs() < 0.25 * r,
                    "{name}: mesh centre {centre} on axis {a}"
                );
                assert!(
                    hi[a] - lo[a] < 2.2 * r,
                    "{name}: mesh wider than its shapes"
                );
            }
            if name == "soup_can" {
                // Its axis is local +z: the mesh is longest along z.
                assert!(hi[2] - lo[2] > hi[0] - lo[0], "{lo:?} {hi:?}");
            }
        }
    }
}
