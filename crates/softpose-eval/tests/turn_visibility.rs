//! How much the camera's image tells a can's turn about its own axis
//! (`experiment::turn_visibility`): the default can on its lid right under the camera shows only
//! its bottom, whose print looks the same half a turn round, so the image cannot tell the truth
//! from its half turn; standing away from that point it shows a band of label at its rim, top up
//! its lid's tab, and lying its label: no turn looks the same.

mod common;

use common::Bin;
use nalgebra::{UnitQuaternion, Vector3};
use softpose_assets::default_can;
use softpose_core::{Pose, SceneConfig};
use softpose_eval::experiment::{TurnVisibility, turn_visibility};

#[test]
fn a_can_on_its_lid_under_the_camera_has_a_twin_half_a_turn_round() {
    let mut bin = Bin::new(SceneConfig::default());
    let z = bin.cfg.bin.floor_top + 0.5 * default_can::HEIGHT;
    let flip = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    let turn = |a: f64| UnitQuaternion::from_axis_angle(&Vector3::z_axis(), a);
    let mut visibility = |truth: &Pose| -> TurnVisibility {
        let observed = bin.hard.render(Some(truth)).unwrap();
        turn_visibility(&mut bin.hard, truth, &observed).unwrap()
    };
    let at = |x: f64, y: f64, q: UnitQuaternion<f64>| Pose::from_parts(Vector3::new(x, y, z), q);
    let under = at(0.002, -0.003, turn(0.7) * flip).unwrap();
    let v = visibility(&under);
    eprintln!("on its lid under the camera: {v:?}");
    assert_eq!(v.least, 0.0);
    assert!(
        v.twins
            .iter()
            .any(|a| (a - std::f64::consts::PI).abs() < 1e-9),
        "{v:?}"
    );
    // An answer half a turn off is the truth's twin; one a quarter turn off is nearer the twin.
    let half = at(0.002, -0.003, turn(0.7) * flip * turn(std::f64::consts::PI)).unwrap();
    let quarter = at(0.002, -0.003, turn(0.7) * flip * turn(1.6)).unwrap();
    assert!(v.rotation_error(&half, &under) < 1e-9);
    let from_twin = std::f64::consts::PI - 1.6;
    assert!((v.rotation_error(&quarter, &under) - from_twin).abs() < 1e-6);
    let shown = [
        at(0.04, -0.113, turn(0.7) * flip).unwrap(),
        at(0.002, -0.003, turn(0.7)).unwrap(),
        Pose::lying(0.0, 0.0, bin.cfg.resting_height(), 0.3).unwrap(),
    ];
    for truth in shown {
        let v = visibility(&truth);
        eprintln!("{truth:?}: {v:?}");
        assert!(v.twins.is_empty() && v.least > 1e-3, "{v:?}");
    }
}
