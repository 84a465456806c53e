//! The polish stage's turn scan on a can standing on its lid (default asset, 12 cm from the
//! point under the camera): the image shows its heading only in the band of label at its rim.
//! Started a quarter turn off under a light the start search might pick for a grey bottom, the
//! scan finds the heading; the same scan without the light hypotheses does not. And the scan's
//! end check on an upright can the search put on its other end: it turns it over when the other
//! end scores better with the appearance it needs paid for.

mod common;

use common::Bin;
use nalgebra::{UnitQuaternion, Vector3};
use softpose_assets::default_can;
use softpose_core::{Pose, SceneConfig};
use softpose_eval::candidates::light_hypotheses;
use softpose_eval::refine::{Polished, Refit, polish, polish_config, scan_config};
use softpose_eval::{Coordinates, Likelihood, PoseTarget, RefineSettings};
use softpose_render::{Light, SoftRenderer};

impl Bin {
    /// The polish stage (72 turns, chains of 2 steps) from `answer` on the camera's image of
    /// `truth`, with the light hypotheses `lights`; the polish target lit by `lit` (ambient,
    /// directional, direction) when given, else by the config's light. With the light the
    /// target holds after the stage.
    fn polish(
        &mut self,
        truth: &Pose,
        answer: &Pose,
        lights: &[Light],
        lit: Option<(f64, f64, [f64; 3])>,
        seed: u64,
    ) -> (Polished, Light) {
        self.polish_steps(truth, answer, lights, lit, seed, 2)
    }

    /// [`Bin::polish`] with chains of `steps` steps.
    fn polish_steps(
        &mut self,
        truth: &Pose,
        answer: &Pose,
        lights: &[Light],
        lit: Option<(f64, f64, [f64; 3])>,
        seed: u64,
        steps: usize,
    ) -> (Polished, Light) {
        let observed = self.hard.render(Some(truth)).unwrap();
        let fine_cfg = polish_config(&self.cfg)
            .unwrap()
            .expect("a finer polish size");
        let (matched, _) =
            softpose_eval::appearance::match_background(&observed, &self.bg).unwrap();
        let mut fine =
            SoftRenderer::new(self.gpu.clone(), &fine_cfg, &self.mesh, &self.bg).unwrap();
        if let Some((ambient, directional, direction)) = lit {
            fine.set_lighting(ambient, directional, direction).unwrap();
        }
        fine.set_observation(&observed).unwrap();
        let mut scanner = SoftRenderer::new(
            self.gpu.clone(),
            &scan_config(&fine_cfg),
            &self.mesh,
            &self.bg,
        )
        .unwrap();
        let settings = RefineSettings {
            coordinates: Coordinates::Full,
            tau: 0.01,
            chains: 2,
            ..RefineSettings::default()
        };
        let mut target =
            PoseTarget::new(self.physics.clone(), fine, 0.01, Coordinates::Full, *answer).unwrap();
        let refit = Refit {
            observed: &matched,
            first: &observed,
            background: &self.bg,
            scanner: Some(&mut scanner),
            lights,
        };
        let out = polish(
            &mut target,
            answer,
            &[],
            &settings,
            steps,
            72,
            Some(refit),
            seed,
        )
        .unwrap();
        let Likelihood::Soft(soft) = target.likelihood_mut() else {
            unreachable!("a soft target")
        };
        (out, soft.model().light)
    }
}

#[test]
fn the_scan_finds_the_heading_of_a_can_on_its_lid_under_a_wrong_light() {
    let mut bin = Bin::full();
    let z = bin.cfg.bin.floor_top + 0.5 * default_can::HEIGHT;
    let flip = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    let standing = |a: f64| {
        Pose::from_parts(
            Vector3::new(0.04, -0.113, z),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), a) * flip,
        )
        .unwrap()
    };
    let truth = standing(1.1);
    let answer = standing(1.1 + std::f64::consts::FRAC_PI_2);
    let lights = light_hypotheses(&bin.cfg);
    // Lit from the side, half ambient: a grey disc fits it with a tinted appearance.
    let (ambient, directional, direction) = (0.5, 0.5, [-0.64, 0.0, 0.77]);
    let side = Light {
        ambient,
        directional,
        direction,
    };
    let mut run = |lights: &[Light]| {
        let (out, light) = bin.polish(
            &truth,
            &answer,
            lights,
            Some((ambient, directional, direction)),
            5,
        );
        let err = out.refined.answer.rotation().angle_to(&truth.rotation());
        (
            err,
            out.turn_margin.unwrap(),
            out.scan_renders - out.silhouette_renders,
            light,
        )
    };
    let (err, margin, renders, light) = run(&lights);
    let (err_one, margin_one, renders_one, _) = run(&[]);
    eprintln!(
        "with the light hypotheses: {err:.3} rad off, margin {margin:.4}, {renders} renders; \
         without: {err_one:.3} rad, margin {margin_one:.4}, {renders_one} renders"
    );
    assert!(err < 0.2, "{err} rad");
    assert!(
        err_one > 0.5,
        "{err_one} rad: the light no longer matters here"
    );
    // The scan ranked the lights and scanned again.
    assert!(renders > renders_one + 144, "{renders} {renders_one}");
    // The image's own light (the config's, the first hypothesis) explains it with a plainer
    // appearance than the side light: the chains take it.
    assert!(light.same_as(&lights[0]), "{light:?}");
    assert!(!light.same_as(&side));
}

/// Seed 19 scene 38: a can on its lid 14 cm from the point under the camera, lit from the side
/// opposite the scene's light by the start search's choice. Under that light the scan puts a
/// quarter turn ahead, and the right turn is not among its best four, where the lights are
/// ranked again; ranked at turns all round the chosen one too (its margin is under
/// `refine::WIDE_LIGHT_MARGIN`), the scene's light finds the heading.
#[test]
fn a_scan_that_cannot_tell_the_turn_ranks_the_lights_all_round() {
    use softpose_eval::refine::WIDE_LIGHT_STEP;
    let mut bin = Bin::full();
    let truth = bin.physics.generate(19, 38).unwrap().settled.pose;
    assert!(
        truth.axis().z < -0.999,
        "seed 19 scene 38 no longer stands on its lid"
    );
    let quarter = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 1.55);
    let answer = Pose::from_parts(truth.translation(), quarter * truth.rotation()).unwrap();
    let lights = light_hypotheses(&bin.cfg);
    let (out, _) = bin.polish(
        &truth,
        &answer,
        &lights,
        Some((0.5, 0.5, [-0.321, 0.557, 0.766])),
        7,
    );
    let err = out.refined.answer.rotation().angle_to(&truth.rotation());
    eprintln!(
        "{err:.3} rad off, margin {:?}, {} renders",
        out.turn_margin, out.scan_renders
    );
    assert!(err < 0.2, "{err} rad");
    // The lights were ranked at the wide turns (144 / WIDE_LIGHT_STEP of them, the best four
    // among them or besides), not at four alone; the first stage's light there is the scan's.
    let wide = 144 / WIDE_LIGHT_STEP * (lights.len() - 1);
    assert!(
        out.scan_renders - out.silhouette_renders >= 144 + wide,
        "{} renders: the lights were not ranked all round ({wide})",
        out.scan_renders
    );
}

/// A workbench of full-orientation scenes of the default can with the shipped networks.
fn full_bench() -> softpose_eval::Workbench {
    let mut cfg = SceneConfig::default();
    cfg.spawn.orientation = softpose_core::config::SpawnOrientation::Full;
    let ck = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../assets/posenet/posenet.json");
    let estimator = softpose_net::PoseEstimator::load(&ck).unwrap();
    let gpu = std::sync::Arc::new(softpose_render::Gpu::new().expect("a wgpu adapter"));
    softpose_eval::Workbench::new(&cfg, &default_can::mesh(), gpu, estimator).unwrap()
}

/// A can upright on one end that the start search puts on the other, under a light that suits
/// that end (seed 16 scene 34). The polish scan's refit of the answer's end runs to its bounds,
/// so its scores rest on the first stage's appearance, fitted at that end; the other end refits
/// within bounds and scores better. The scan turns the can over (`refine::APPEARANCE_PRICE`;
/// without the priced comparison it stays 3.14 rad off). Seed 15 scene 60, whose wrong end needs
/// gains of 1.3, no longer tests this: the first stage finds its end since the silhouette's mask
/// is closed.
#[test]
fn the_scan_turns_a_can_over_onto_the_end_that_needs_less_appearance() {
    use softpose_eval::{InitMode, SamplerKind};
    let mut bench = full_bench();
    let settings = RefineSettings {
        sampler: SamplerKind::Mala,
        coordinates: Coordinates::Auto,
        tau: 0.03,
        jump: 0.0,
        proposals: 0.0,
        chains: 2,
        ..RefineSettings::default()
    };
    {
        let (seed, scene) = (16, 34);
        let trial = bench.trial(seed, scene, InitMode::Scored, 2).unwrap();
        let r = bench
            .refine(
                &trial.chain_observation,
                &trial.starts,
                &trial.modes,
                &settings,
                seed,
                &mut |_| false,
            )
            .unwrap();
        // The case: the first stage's answer stands on the other end.
        let truth = trial.truth;
        assert!(
            r.answer.axis().dot(&truth.axis()) < -0.99,
            "seed {seed} scene {scene}: the first stage found the right end, so the scene no \
             longer tests the end check"
        );
        let polished = bench
            .polish(
                &trial.chain_observation,
                &r.answer,
                &trial.starts[..1],
                &settings.for_start(&trial.starts[0]),
                30,
                72,
                Some(&trial.observed),
                seed + 1,
            )
            .unwrap()
            .expect("a polish size");
        let err = polished
            .refined
            .answer
            .rotation()
            .angle_to(&truth.rotation());
        eprintln!(
            "seed {seed} scene {scene}: first stage {:.3} rad off, polished {err:.3} rad, margin \
             {:?}",
            r.answer.rotation().angle_to(&truth.rotation()),
            polished.turn_margin
        );
        assert!(err < 0.2, "seed {seed} scene {scene}: {err} rad");
    }
}

/// The polish scan ranks the lights again at its size even when its turn is clear: the first
/// stage chose its light at a coarser size (Drake's blurred overhead/009 ended 0.93 rad off
/// under that light with a margin of 0.027, and 0.13 rad off under the light ranked again).
/// A lying can at its true pose, its label in view: the margin is clear, and the scan still
/// renders its four best turns under every light hypothesis.
#[test]
fn the_scan_ranks_the_lights_again_where_it_tells_the_turn() {
    let mut bin = Bin::new(SceneConfig::default());
    let lying = Pose::lying_rolled(
        0.03,
        -0.05,
        bin.cfg.bin.floor_top + default_can::RADIUS,
        0.6,
        0.9,
    )
    .unwrap();
    let truth = bin.physics.settle(&lying).unwrap().pose;
    let lights = light_hypotheses(&bin.cfg);
    let (out, _) = bin.polish(&truth, &truth, &lights, None, 3);
    let margin = out.turn_margin.unwrap();
    let err = out.refined.answer.rotation().angle_to(&truth.rotation());
    eprintln!(
        "margin {margin:.4}, {} renders, {err:.3} rad",
        out.scan_renders
    );
    // Clear: above twice the margin at which `refine` warns.
    assert!(
        margin > 2.0 * softpose_eval::refine::CLEAR_TURN_MARGIN,
        "{margin}"
    );
    // The lights are ranked at the four best turns, the first stage's (the config's, the first
    // hypothesis) from the scan's own renders; the turn is clear and the image's light is the
    // first stage's, so nothing is scanned again. The silhouette fit from the truth renders
    // some poses and adds no place to the scan.
    let ranked = softpose_eval::refine::LIGHT_TURNS * (lights.len() - 1);
    assert!(out.silhouette_renders >= 1, "no silhouette fit ran");
    assert_eq!(
        out.scan_renders - out.silhouette_renders,
        144 + ranked,
        "the lights were not ranked again, or the first stage's light was rendered twice"
    );
    assert_eq!(out.passes, 1);
    assert!(err < 0.1, "{err} rad");
}

/// Seed 20 scene 89: a can on its bottom, lid up, 13 cm from the point under the camera. The
/// polish starts where session 22's polish scan put it: at the start search's place, 1.1 mm
/// off, at a wrong turn, lit by the start search from the side opposite the scene's light.
/// Scanned there, the turn is unclear (margin under `refine::WIDE_LIGHT_MARGIN`); the chains
/// carry the can more than `refine::SCAN_AGAIN_MOVE`, and the stage scanned again at their
/// answer finds the truth's turn (1.72 rad off without the second pass).
#[test]
fn an_unclear_scan_runs_again_where_the_chains_moved_the_can() {
    let mut bin = Bin::full();
    let truth = bin.physics.generate(20, 89).unwrap().settled.pose;
    assert!(
        truth.axis().z > 0.999,
        "seed 20 scene 89 no longer stands on its bottom"
    );
    // The first stage's answer in `experiment --seed 20 --rest upright` (session 22's binary).
    let wrong =
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(0.7934, 0.0, 0.0, -0.6088));
    let place = Vector3::new(-0.12489, -0.012584, truth.translation().z);
    let answer = Pose::from_parts(place, wrong).unwrap();
    assert!(answer.rotation().angle_to(&truth.rotation()) > 1.5);
    let lights = light_hypotheses(&bin.cfg);
    let lit = Some((0.5, 0.5, [-0.321, 0.557, 0.766]));
    let (out, _) = bin.polish_steps(&truth, &answer, &lights, lit, 7, 15);
    let err = out.refined.answer.rotation().angle_to(&truth.rotation());
    let pos = (out.refined.answer.translation() - truth.translation()).norm();
    eprintln!(
        "{err:.3} rad, {:.2} mm off, margin {:?}, {} renders",
        pos * 1e3,
        out.turn_margin,
        out.scan_renders
    );
    assert!(err < 0.2, "{err} rad");
    assert_eq!(out.passes, 2, "the stage did not run again");
    assert!(
        out.scan_renders - out.silhouette_renders >= 2 * 144,
        "{} renders",
        out.scan_renders
    );
}

/// Seed 27 scene 37, `experiment --poses full --coordinates auto --sampler mala --polish 30
/// --seed 27 --scenes 37`: a can upright on its bottom that the first stage leaves a quarter
/// turn off, at a place fitted to that turn 1.1 mm from the truth's. The polish scan chooses the
/// truth's turn; at the first stage's place the chains' model scores it worse than the answer's
/// turn, and its chain did not walk the millimetre in 30 steps (1.48 rad off). With its place
/// searched for its turn first (`refine::PLACE_STEPS`) it wins.
#[test]
fn a_scanned_turn_apart_from_the_answer_starts_at_a_place_fitted_to_it() {
    use softpose_eval::experiment::{self, ExperimentConfig};
    use softpose_eval::{InitMode, SamplerKind};
    let mut bench = full_bench();
    let exp = ExperimentConfig {
        trials: 1,
        scenes: vec![37],
        samplers: vec![SamplerKind::Mala],
        seed: 27,
        init: InitMode::Scored,
        refine: RefineSettings {
            sampler: SamplerKind::Mala,
            coordinates: Coordinates::Auto,
            tau: 0.03,
            jump: 0.0,
            proposals: 0.0,
            chains: 2,
            steps: 100,
            warmup: 20,
            leapfrog: 4,
        },
        polish: 30,
        ..ExperimentConfig::default()
    };
    let r = &experiment::run(&exp, &mut bench, |_, _| {}).unwrap()[0];
    assert_eq!(r.trial, 37);
    let first = r.unpolished_errors.as_ref().unwrap().rotation;
    let e = &r.refined_errors;
    eprintln!(
        "first stage {first:.3} rad off; polished {:.3} rad, {:.2} mm",
        e.rotation,
        e.position * 1e3
    );
    assert!(
        first > 1.0,
        "{first} rad: the first stage found the turn, so the scene no longer tests the place search"
    );
    assert!(e.rotation < 0.1, "{} rad", e.rotation);
    assert!(e.position < 0.5e-3, "{} m", e.position);
}

/// The silhouette places a can whatever its turn (`softpose_eval::silhouette`): its score does
/// not change when the can turns about its axis, and a leaning can (seed 29 scene 266, nearly
/// upright against a wall) started a quarter turn off and 4 mm towards the wall (settled 1.9 mm
/// from the truth) is fitted back to within 1 mm and 0.1 rad of its axis, with its turn kept.
#[test]
fn the_silhouette_places_a_leaning_can_whatever_its_turn() {
    use softpose_eval::silhouette;
    let mut bin = Bin::full();
    let truth = bin.physics.generate(29, 266).unwrap().settled.pose;
    assert_eq!(
        softpose_physics::scene::RestKind::of(&truth),
        softpose_physics::scene::RestKind::Leaning
    );
    let observed = bin.hard.render(Some(&truth)).unwrap();
    let (matched, _) = softpose_eval::appearance::match_background(&observed, &bin.bg).unwrap();
    let fine_cfg = polish_config(&bin.cfg)
        .unwrap()
        .expect("a finer polish size");
    let mut scanner =
        SoftRenderer::new(bin.gpu.clone(), &scan_config(&fine_cfg), &bin.mesh, &bin.bg).unwrap();
    let obs = scanner.model().fit_observation(&matched).unwrap();
    let mask = silhouette::mask(&obs, &scanner.model().background);
    let light = scanner.model().light;
    let own_turn = |p: &Pose, a: f64| {
        Pose::from_parts(
            p.translation(),
            p.rotation() * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), a),
        )
        .unwrap()
    };
    let moved = Pose::from_parts(
        truth.translation() + Vector3::new(0.004, 0.0, 0.0),
        truth.rotation(),
    )
    .unwrap();
    let l = silhouette::loss(
        &mut scanner,
        &[truth, own_turn(&truth, 1.0), own_turn(&truth, 2.5), moved],
        &mask,
        light,
    )
    .unwrap();
    eprintln!("losses {l:?}");
    for turned in &l[1..3] {
        assert!(
            (turned - l[0]).abs() < 0.1 * (l[3] - l[0]),
            "a turn about the axis changed the silhouette's score: {l:?}"
        );
    }
    let fine = SoftRenderer::new(bin.gpu.clone(), &fine_cfg, &bin.mesh, &bin.bg).unwrap();
    let start = own_turn(&moved, std::f64::consts::FRAC_PI_2);
    let mut target = PoseTarget::new(
        bin.physics.clone(),
        Likelihood::Soft(fine),
        0.01,
        Coordinates::Full,
        start,
    )
    .unwrap();
    let settled = bin.physics.settle(&start).unwrap().pose;
    let (fitted, renders) =
        silhouette::fit(&mut target, &mut scanner, &start, &mask, light).unwrap();
    assert!(renders > 1, "the fit rendered {renders} poses");
    let off = |p: &Pose| (p.translation() - truth.translation()).norm();
    eprintln!(
        "settled start {:.1} mm, fitted {:.1} mm, axis {:.3} rad, rotation {:.3}, {renders} renders",
        off(&settled) * 1e3,
        off(&fitted) * 1e3,
        fitted.axis().angle(&truth.axis()),
        fitted.rotation().angle_to(&truth.rotation())
    );
    assert!(
        off(&settled) > 1.5e-3,
        "the start should be off: {}",
        off(&settled)
    );
    assert!(
        off(&fitted) < 1.0e-3,
        "fitted {:.1} mm from the truth",
        off(&fitted) * 1e3
    );
    assert!(fitted.axis().angle(&truth.axis()) < 0.1);
    let turn_kept =
        (fitted.rotation().angle_to(&truth.rotation()) - std::f64::consts::FRAC_PI_2).abs();
    assert!(turn_kept < 0.15, "the turn changed by {turn_kept} rad");
}
