//! Placing the YCB 005 tomato soup can's glTF mesh (Drake's `drake_models/ycb`) in softpose's
//! object frame (axis +z, centred). Nothing depends on the YCB files; this only knows their frames.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use std::f64::consts::FRAC_PI_2;

/// Object-from-glTF transform of `005_tomato_soup_can_textured.gltf`, composed of:
/// glTF is y-up and Drake turns it z-up with Rx(pi/2); the SDF's visual pose
/// (xyz -0.0018 0.051 -0.084, rpy 1.57 0.13 0) puts that mesh in the can's link frame, whose
/// cylinder axis is +y; Rx(pi/2) turns the link's +y onto our +z.
pub fn object_from_gltf() -> Isometry3<f64> {
    let drake_from_gltf = Isometry3::rotation(Vector3::x() * FRAC_PI_2);
    let link_from_visual = Isometry3::from_parts(
        Translation3::new(-0.0018, 0.051, -0.084),
        UnitQuaternion::from_euler_angles(1.57, 0.13, 0.0),
    );
    let object_from_link = Isometry3::rotation(Vector3::x() * FRAC_PI_2);
    object_from_link * link_from_visual * drake_from_gltf
}
