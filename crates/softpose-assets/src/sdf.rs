//! SDFormat models as Drake ships its YCB objects (`drake_models/ycb/*.sdf`): one link with a
//! mass, a visual mesh placed by a pose, and collision shapes (boxes, cylinders, spheres) placed
//! by poses. Only what physics and rendering need is read; everything else is ignored.
//!
//! Poses are SDFormat's `x y z roll pitch yaw` (metres, radians), the rotation
//! `Rz(yaw) Ry(pitch) Rx(roll)`, relative to the link frame.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use softpose_core::{Error, Result};

pub use softpose_core::shape::Shape;

/// One collision element: a shape at a pose in the link frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Collision {
    /// The element's `name` attribute.
    pub name: String,
    /// Link-from-shape pose.
    pub pose: Isometry3<f64>,
    /// Its geometry.
    pub shape: Shape,
}

/// The visual mesh of a link.
#[derive(Clone, Debug, PartialEq)]
pub struct Visual {
    /// The mesh's `uri` as written (`package://drake_models/ycb/meshes/...`).
    pub uri: String,
    /// Link-from-mesh pose.
    pub pose: Isometry3<f64>,
}

/// What softpose reads of a one-link SDFormat model.
#[derive(Clone, Debug, PartialEq)]
pub struct SdfModel {
    /// The model's `name` attribute.
    pub name: String,
    /// The link's mass (kg).
    pub mass: f64,
    /// The link's first visual mesh, if any.
    pub visual: Option<Visual>,
    /// Every collision element, in file order.
    pub collisions: Vec<Collision>,
}

fn err(path: &str, msg: String) -> Error {
    Error::Unreadable(format!("SDF {path}: {msg}"))
}

/// Parses `x y z roll pitch yaw`.
fn parse_pose(text: &str, path: &str) -> Result<Isometry3<f64>> {
    let v: std::result::Result<Vec<f64>, _> = text.split_whitespace().map(str::parse).collect();
    match v {
        Ok(v) if v.len() == 6 && v.iter().all(|x| x.is_finite()) => Ok(Isometry3::from_parts(
            Translation3::new(v[0], v[1], v[2]),
            UnitQuaternion::from_euler_angles(v[3], v[4], v[5]),
        )),
        _ => Err(err(
            path,
            format!("pose {text:?} is not six numbers x y z roll pitch yaw"),
        )),
    }
}

fn child<'a, 'i>(node: roxmltree::Node<'a, 'i>, name: &str) -> Option<roxmltree::Node<'a, 'i>> {
    node.children().find(|n| n.has_tag_name(name))
}

fn number(node: roxmltree::Node, name: &str, path: &str) -> Result<f64> {
    let text = child(node, name).and_then(|n| n.text()).ok_or_else(|| {
        err(
            path,
            format!("<{}> has no <{name}>", node.tag_name().name()),
        )
    })?;
    text.trim()
        .parse::<f64>()
        .ok()
        .filter(|v| v.is_finite() && *v > 0.0)
        .ok_or_else(|| err(path, format!("<{name}> {text:?} is not a positive number")))
}

fn pose_of(node: roxmltree::Node, path: &str) -> Result<Isometry3<f64>> {
    match child(node, "pose").and_then(|n| n.text()) {
        Some(t) => parse_pose(t, path),
        None => Ok(Isometry3::identity()),
    }
}

fn shape_of(geometry: roxmltree::Node, path: &str) -> Result<Option<Shape>> {
    if let Some(b) = child(geometry, "box") {
        let text = child(b, "size").and_then(|n| n.text()).unwrap_or("");
        let v: Vec<f64> = text
            .split_whitespace()
            .filter_map(|t| t.parse().ok())
            .collect();
        if v.len() != 3 || v.iter().any(|x| !(x.is_finite() && *x > 0.0)) {
            return Err(err(
                path,
                format!("box size {text:?} is not three positive numbers"),
            ));
        }
        return Ok(Some(Shape::Box([v[0], v[1], v[2]])));
    }
    if let Some(c) = child(geometry, "cylinder") {
        return Ok(Some(Shape::Cylinder {
            radius: number(c, "radius", path)?,
            length: number(c, "length", path)?,
        }));
    }
    if let Some(s) = child(geometry, "sphere") {
        return Ok(Some(Shape::Sphere(number(s, "radius", path)?)));
    }
    // Meshes, planes and the rest: not a shape softpose simulates.
    Ok(None)
}

impl SdfModel {
    /// Parses SDFormat text; `path` only names it in errors.
    pub fn parse(text: &str, path: &str) -> Result<SdfModel> {
        let doc =
            roxmltree::Document::parse(text).map_err(|e| err(path, format!("not XML: {e}")))?;
        let model = doc
            .descendants()
            .find(|n| n.has_tag_name("model"))
            .ok_or_else(|| err(path, "has no <model>".into()))?;
        let links: Vec<_> = model
            .children()
            .filter(|n| n.has_tag_name("link"))
            .collect();
        let link = match links.as_slice() {
            [one] => *one,
            [] => return Err(err(path, "its model has no <link>".into())),
            _ => {
                return Err(err(
                    path,
                    format!(
                        "its model has {} links; softpose reads one-link models",
                        links.len()
                    ),
                ));
            }
        };
        let mass = child(link, "inertial")
            .ok_or_else(|| err(path, "its link has no <inertial> (the mass)".into()))
            .and_then(|i| number(i, "mass", path))?;
        let visual = match link.children().find(|n| n.has_tag_name("visual")) {
            Some(v) => {
                let uri = child(v, "geometry")
                    .and_then(|g| child(g, "mesh"))
                    .and_then(|m| child(m, "uri"))
                    .and_then(|u| u.text());
                match uri {
                    Some(u) => Some(Visual {
                        uri: u.trim().to_string(),
                        pose: pose_of(v, path)?,
                    }),
                    None => None,
                }
            }
            None => None,
        };
        let mut collisions = vec![];
        for c in link.children().filter(|n| n.has_tag_name("collision")) {
            let Some(geometry) = child(c, "geometry") else {
                continue;
            };
            if let Some(shape) = shape_of(geometry, path)? {
                collisions.push(Collision {
                    name: c.attribute("name").unwrap_or("").to_string(),
                    pose: pose_of(c, path)?,
                    shape,
                });
            }
        }
        Ok(SdfModel {
            name: model.attribute("name").unwrap_or("").to_string(),
            mass,
            visual,
            collisions,
        })
    }

    /// Reads and parses an `.sdf` file.
    pub fn load(path: &Path) -> Result<SdfModel> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| err(&path.display().to_string(), format!("cannot read: {e}")))?;
        Self::parse(&text, &path.display().to_string())
    }

    /// The visual mesh's file for a model read from `sdf_path`: a `package://NAME/a/b/c.gltf`
    /// uri is looked up as `a/b/c.gltf` from the SDF's folder upwards (the package root is the
    /// folder holding `a/`), a relative uri beside the SDF.
    pub fn mesh_path(&self, sdf_path: &Path) -> Option<PathBuf> {
        let uri = &self.visual.as_ref()?.uri;
        let dir = sdf_path.parent().unwrap_or(Path::new("."));
        let Some(rest) = uri.strip_prefix("package://") else {
            return Some(dir.join(uri.strip_prefix("file://").unwrap_or(uri)));
        };
        let (_, inside) = rest.split_once('/')?;
        dir.ancestors().map(|d| d.join(inside)).find(|p| p.exists())
    }

    /// The collision shapes that matter for contact: Drake's YCB models add spheres of 1e-7 m
    /// at the box corners for its own contact model; shapes under 1 mm are left out.
    pub fn contact_shapes(&self) -> impl Iterator<Item = &Collision> {
        self.collisions.iter().filter(|c| c.shape.at_least(1e-3))
    }

    /// [`SdfModel::contact_shapes`] placed in an object frame: `object_from_link` puts the link
    /// frame there.
    pub fn shapes_in(&self, object_from_link: &Isometry3<f64>) -> Vec<(Isometry3<f64>, Shape)> {
        self.contact_shapes()
            .map(|c| (object_from_link * c.pose, c.shape))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BOX: &str = r#"<?xml version="1.0"?>
<sdf version="1.7">
  <model name="crate">
    <link name="base">
      <inertial><mass>0.4</mass></inertial>
      <visual name="v">
        <pose>0.01 0 0 1.5707963267948966 0 0</pose>
        <geometry><mesh><uri>package://things/meshes/crate.gltf</uri></mesh></geometry>
      </visual>
      <collision name="box"><geometry><box><size>0.1 0.2 0.05</size></box></geometry></collision>
      <collision name="tip">
        <pose>0 0 0.1 0 0 0</pose>
        <geometry><cylinder><radius>0.02</radius><length>0.04</length></cylinder></geometry>
      </collision>
      <collision name="corner">
        <pose>0.05 0.1 0.025 0 0 0</pose>
        <geometry><sphere><radius>1e-7</radius></sphere></geometry>
      </collision>
    </link>
  </model>
</sdf>"#;

    #[test]
    fn reads_mass_visual_and_collision_shapes() {
        let m = SdfModel::parse(BOX, "crate.sdf").unwrap();
        assert_eq!(m.name, "crate");
        assert_eq!(m.mass, 0.4);
        let v = m.visual.as_ref().unwrap();
        assert_eq!(v.uri, "package://things/meshes/crate.gltf");
        // roll pi/2 about x: the mesh's +y is the link's +z.
        let y = v.pose.rotation * nalgebra::Vector3::y();
        assert!((y - nalgebra::Vector3::z()).norm() < 1e-12, "{y}");
        assert_eq!(v.pose.translation.vector.x, 0.01);
        assert_eq!(m.collisions.len(), 3);
        assert_eq!(m.collisions[0].shape, Shape::Box([0.1, 0.2, 0.05]));
        assert_eq!(
            m.collisions[1].shape,
            Shape::Cylinder {
                radius: 0.02,
                length: 0.04
            }
        );
        assert_eq!(m.collisions[1].pose.translation.vector.z, 0.1);
        let contact: Vec<&str> = m.contact_shapes().map(|c| c.name.as_str()).collect();
        assert_eq!(contact, ["box", "tip"]);
    }

    #[test]
    fn pose_angles_compose_as_sdformat_says() {
        // Rz(yaw) Ry(pitch) Rx(roll): roll first, about the fixed x axis.
        let p = parse_pose("0 0 0 0.3 -0.2 1.1", "t").unwrap();
        let want = UnitQuaternion::from_axis_angle(&nalgebra::Vector3::z_axis(), 1.1)
            * UnitQuaternion::from_axis_angle(&nalgebra::Vector3::y_axis(), -0.2)
            * UnitQuaternion::from_axis_angle(&nalgebra::Vector3::x_axis(), 0.3);
        assert!(p.rotation.angle_to(&want) < 1e-12);
    }

    #[test]
    fn bad_files_say_what_is_wrong() {
        let cases = [
            ("<sdf", "not XML"),
            ("<sdf/>", "no <model>"),
            ("<sdf><model name='m'/></sdf>", "no <link>"),
            (
                "<sdf><model><link name='a'/><link name='b'/></model></sdf>",
                "2 links",
            ),
            ("<sdf><model><link/></model></sdf>", "no <inertial>"),
            (
                "<sdf><model><link><inertial><mass>-1</mass></inertial></link></model></sdf>",
                "positive number",
            ),
            (
                &BOX.replace("0.1 0.2 0.05", "0.1 0.2"),
                "three positive numbers",
            ),
            (
                &BOX.replace("0.01 0 0 1.5707963267948966 0 0", "1 2 3"),
                "six numbers",
            ),
        ];
        for (text, want) in cases {
            let e = SdfModel::parse(text, "bad.sdf").unwrap_err().to_string();
            assert!(e.contains(want) && e.contains("bad.sdf"), "{e}");
        }
    }

    #[test]
    fn package_uris_resolve_from_the_sdf_folder_upwards() {
        let dir = tempfile::tempdir().unwrap();
        let models = dir.path().join("things");
        std::fs::create_dir_all(models.join("meshes")).unwrap();
        std::fs::write(models.join("meshes/crate.gltf"), "{}").unwrap();
        let sdf = models.join("crate.sdf");
        std::fs::write(&sdf, BOX).unwrap();
        let m = SdfModel::load(&sdf).unwrap();
        assert_eq!(m.mesh_path(&sdf).unwrap(), models.join("meshes/crate.gltf"));
    }

    /// The shared YCB models, when present (the project does not depend on them).
    #[test]
    fn drake_s_ycb_models_parse() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/ycb/ycb");
        if !dir.exists() {
            assert!(
                std::env::var_os("SOFTPOSE_REQUIRE_YCB").is_none(),
                "SOFTPOSE_REQUIRE_YCB is set but {} is missing",
                dir.display()
            );
            return;
        }
        for (name, mass) in [
            ("003_cracker_box", 0.411),
            ("004_sugar_box", 0.514),
            ("005_tomato_soup_can", 0.349),
            ("006_mustard_bottle", 0.603),
            ("009_gelatin_box", 0.097),
            ("010_potted_meat_can", 0.37),
        ] {
            let path = dir.join(format!("{name}.sdf"));
            let m = SdfModel::load(&path).unwrap();
            assert_eq!(m.name, name);
            assert!((m.mass - mass).abs() < 1e-9, "{name}: {}", m.mass);
            assert!(m.contact_shapes().count() >= 1, "{name}");
            assert!(m.mesh_path(&path).unwrap().exists(), "{name}");
        }
    }
}
