//! The samplers on rendered scenes (default asset): started 5 mm and 0.5 rad off the truth,
//! each sampler's best state is closer in yaw than its start on at least 8 of 10 scenes.
//! Chains are short (20 warm-up + 30 steps) and tau = 0.1: at tau = 1 and the 160x120 soft
//! image the likelihood is too flat for 50 steps to concentrate (measured: MALA 7/10, MH 6/10).

mod common;

use common::Bin;
use softpose_core::pose::angle_distance;
use softpose_core::{SceneConfig, rng};
use softpose_eval::{Coordinates, PoseTarget};
use softpose_render::SoftRenderer;
use softpose_sampler::{Hmc, Kernel, Mala, Mh, run, run_chains};

#[test]
fn samplers_improve_yaw_from_a_nearby_start() {
    // Planar chains sample the write-up's fixed-roll scenes.
    let mut cfg = SceneConfig::default();
    cfg.spawn.roll = softpose_core::config::SpawnRoll::Fixed;
    let Bin {
        gpu,
        cfg,
        physics,
        mesh,
        mut hard,
        bg,
    } = Bin::new(cfg);
    let scenes = 10;
    for name in ["mh", "mala", "hmc"] {
        let (mut better, mut start_err, mut end_err, mut renders) = (0, 0.0, 0.0, 0);
        for i in 0..scenes {
            let scene = physics.generate(77, i).unwrap();
            let truth = scene.settled.pose;
            let observed = hard.render(Some(&truth)).unwrap();
            let mut soft = SoftRenderer::new(gpu.clone(), &cfg, &mesh, &bg).unwrap();
            soft.set_observation(&observed).unwrap();
            let mut target =
                PoseTarget::new(physics.clone(), soft, 0.1, Coordinates::Planar, truth).unwrap();
            let t = truth.translation();
            let sign = if i % 2 == 0 { 1.0 } else { -1.0 };
            let u0 = vec![
                t.x + 0.005 * sign,
                t.y - 0.003 * sign,
                truth.yaw() + 0.5 * sign,
            ];
            let mut k: Box<dyn Kernel> = match name {
                "mh" => Box::new(Mh::write_up()),
                "mala" => Box::new(Mala::new(vec![0.003, 0.003, 0.1], 0.5)),
                _ => Box::new(Hmc::new(vec![0.003, 0.003, 0.1], 0.3, 4)),
            };
            let mut r = rng::seeded(5, i);
            let chain = run(k.as_mut(), &mut target, u0.clone(), 20, 30, &mut r).unwrap();
            let best = chain.best().unwrap();
            let start = angle_distance(u0[2], truth.yaw());
            let end = angle_distance(target.settled(&best.x).unwrap().yaw(), truth.yaw());
            start_err += start;
            end_err += end;
            renders += target.stats.renders;
            if end < start {
                better += 1;
            }
        }
        eprintln!(
            "{name}: yaw closer on {better}/{scenes} scenes; mean yaw error {:.3} -> {:.3} rad; {} renders per chain",
            start_err / scenes as f64,
            end_err / scenes as f64,
            renders / scenes as usize
        );
        assert!(better >= 8, "{name}: only {better} of {scenes}");
    }
}

#[test]
fn batched_chains_equal_chains_run_alone_and_share_renders() {
    // Planar chains sample the write-up's fixed-roll scenes.
    let mut cfg = SceneConfig::default();
    cfg.spawn.roll = softpose_core::config::SpawnRoll::Fixed;
    let Bin {
        gpu,
        cfg,
        physics,
        mesh,
        mut hard,
        bg,
    } = Bin::new(cfg);
    let truth = physics.generate(3, 0).unwrap().settled.pose;
    let observed = hard.render(Some(&truth)).unwrap();
    let target = |_: ()| {
        let mut soft = SoftRenderer::new(gpu.clone(), &cfg, &mesh, &bg).unwrap();
        soft.set_observation(&observed).unwrap();
        PoseTarget::new(physics.clone(), soft, 0.1, Coordinates::Planar, truth).unwrap()
    };
    let t = truth.translation();
    let starts: Vec<Vec<f64>> = (0..3)
        .map(|c| vec![t.x + 0.002 * c as f64, t.y, truth.yaw() + 0.3])
        .collect();
    let make = || Hmc::new(vec![0.003, 0.003, 0.1], 0.3, 3);
    let mut alone = vec![];
    let mut alone_target = target(());
    for c in 0..3 {
        let mut k = make();
        let mut r = rng::seeded(8, c);
        alone.push(
            run(
                &mut k,
                &mut alone_target,
                starts[c as usize].clone(),
                2,
                3,
                &mut r,
            )
            .unwrap(),
        );
    }
    let mut ks = [make(), make(), make()];
    let mut refs: Vec<&mut dyn Kernel> = ks.iter_mut().map(|k| k as &mut dyn Kernel).collect();
    let mut rngs: Vec<_> = (0..3).map(|c| rng::seeded(8, c)).collect();
    let mut together_target = target(());
    let together = run_chains(&mut refs, &mut together_target, &starts, 2, 3, &mut rngs).unwrap();
    for c in 0..3 {
        let a: Vec<_> = alone[c]
            .draws
            .iter()
            .map(|r| (r.x.clone(), r.log_p))
            .collect();
        let b: Vec<_> = together[c]
            .draws
            .iter()
            .map(|r| (r.x.clone(), r.log_p))
            .collect();
        assert_eq!(a, b, "chain {c}");
    }
    assert_eq!(
        alone_target.stats.renders, together_target.stats.renders,
        "same work, fewer calls"
    );
}

/// The lying target's roll coordinate turns the can about its own axis, and its gradient is
/// the renderer's omega along the settled axis: it matches a central difference of the soft
/// loss over the settled pose rolled both ways.
#[test]
fn lying_roll_gradient_matches_a_central_difference() {
    let Bin {
        gpu,
        cfg,
        physics,
        mesh,
        mut hard,
        bg,
    } = Bin::new(SceneConfig::default());
    let mut checked = 0;
    for i in 0..4 {
        let truth = physics.generate(21, i).unwrap().settled.pose;
        let observed = hard.render(Some(&truth)).unwrap();
        let mut soft = SoftRenderer::new(gpu.clone(), &cfg, &mesh, &bg).unwrap();
        soft.set_observation(&observed).unwrap();
        let mut probe = SoftRenderer::new(gpu.clone(), &cfg, &mesh, &bg).unwrap();
        probe.set_observation(&observed).unwrap();
        let tau = 0.1;
        let mut target =
            PoseTarget::new(physics.clone(), soft, tau, Coordinates::Lying, truth).unwrap();
        let mut u = target.coordinates(&truth);
        assert_eq!(u.len(), 4);
        assert!(angle_distance(u[3], truth.roll()) < 1e-12);
        u[3] += 0.35;
        let (_, g) = softpose_sampler::Density::log_density_and_grad(&mut target, &u);
        let settled = target.settled(&u).unwrap();
        let h = 0.01;
        let rolled = |d: f64| {
            let mut p = settled;
            p.0.rotation =
                nalgebra::UnitQuaternion::from_scaled_axis(settled.axis() * d) * p.0.rotation;
            p
        };
        let l = probe.loss(&[rolled(h), rolled(-h)]).unwrap();
        let fd = -(l[0] - l[1]) / (2.0 * h) / tau;
        eprintln!(
            "scene {i}: roll gradient {:.3}, central difference {fd:.3}",
            g[3]
        );
        if fd.abs() > 0.5 {
            checked += 1;
            assert!(
                (g[3] - fd).abs() < 0.2 * fd.abs() + 0.5,
                "scene {i}: {} vs {fd}",
                g[3]
            );
        }
    }
    assert!(
        checked >= 2,
        "the roll barely changed the loss on most scenes"
    );
}

/// Started at the can's other end (the half-turn twin), small local MALA steps do not reach the
/// truth's end in 40 steps; mixed
/// with data-driven proposals around two modes (the twin and the truth moved 3 mm) the same
/// chain reaches the truth's end, at equal renders (a proposal costs one evaluation, as a MALA
/// step does). `refine` with `proposals` above 0 runs that kernel.
#[test]
fn data_driven_proposals_move_chains_to_the_better_mode() {
    use softpose_eval::refine::{RefineSettings, SamplerKind, proposal_mixture, refine};
    use softpose_sampler::DataDriven;
    let Bin {
        gpu,
        cfg,
        physics,
        mesh,
        mut hard,
        bg,
    } = Bin::new(SceneConfig::default());
    let truth = physics.generate(11, 0).unwrap().settled.pose;
    let observed = hard.render(Some(&truth)).unwrap();
    let t = truth.translation();
    let lying = |dx: f64, yaw: f64, roll: f64| {
        softpose_core::Pose::lying_rolled(t.x + dx, t.y, t.z, yaw, roll).unwrap()
    };
    let twin = lying(0.0, truth.yaw() + std::f64::consts::PI, -truth.roll());
    let near = lying(0.003, truth.yaw(), truth.roll());
    let target = || {
        let mut soft = SoftRenderer::new(gpu.clone(), &cfg, &mesh, &bg).unwrap();
        soft.set_observation(&observed).unwrap();
        PoseTarget::new(physics.clone(), soft, 0.03, Coordinates::Lying, twin).unwrap()
    };
    // +1: the truth's end; -1: the other.
    let end = |p: &softpose_core::Pose| p.axis().dot(&truth.axis());
    let modes = [twin, near].map(|pose| softpose_eval::candidates::Mode { pose, weight: 1.0 });
    let mut with_end = vec![];
    for proposals in [0.0, 0.3] {
        let mut tg = target();
        let q = proposal_mixture(&tg, &modes).unwrap().unwrap();
        let local = Box::new(Mala::new(vec![0.003, 0.003, 0.1, 0.1], 0.3));
        let mut k = DataDriven::new(local, q, proposals);
        let mut r = rng::seeded(4, 0);
        let u0 = tg.coordinates(&twin);
        let chain = run(&mut k, &mut tg, u0, 0, 40, &mut r).unwrap();
        let best = tg.settled(&chain.best().unwrap().x).unwrap();
        eprintln!(
            "proposals {proposals}: the best state's end {:.3}",
            end(&best)
        );
        with_end.push(end(&best));
    }
    assert!(with_end[0] < 0.5, "without proposals: {}", with_end[0]);
    assert!(with_end[1] > 0.95, "with proposals: {}", with_end[1]);
    let s = RefineSettings {
        sampler: SamplerKind::Mala,
        warmup: 10,
        steps: 40,
        proposals: 0.3,
        ..RefineSettings::default()
    };
    let r = refine(&mut target(), &[twin, twin], &modes, &s, 4, &mut |_| false).unwrap();
    assert_eq!(r.chains[0].kernel, "mala+data");
    assert!(end(&r.answer) > 0.95);
    assert!(r.answer.rotation().angle_to(&truth.rotation()) < 0.5);
}
