//! Samplers against each other at equal budgets: the same scenes and starts, every run cut at the
//! same render budget (a gradient evaluation counted at its measured cost in forward renders) or
//! wall time, and the best-so-far error traced over the budget.

use std::path::Path;

use serde::Serialize;
use softpose_core::Pose;
use softpose_core::metrics::PoseErrors;
use softpose_sampler::diagnostics::bulk_ess;

use crate::plot::{Band, Panel, save_panels};
use crate::refine::{RefineSettings, Refined, SamplerKind};
use crate::target::Coordinates;
use crate::workbench::{InitMode, Trial, Workbench};
use crate::{Error, Result, stats};

/// Yaw error (rad) and position error (m) a run must get under to count as converged.
pub const YAW_TOLERANCE: f64 = 0.1;
/// Position error (m) a run must get under, with [`YAW_TOLERANCE`], to count as converged: 3 mm.
pub const POSITION_TOLERANCE: f64 = 0.003;
/// Rotation error (rad) under which a run has found the right mode (the can's end and turn):
/// the "within 0.5 rad" of the full-orientation tables.
pub const MODE_TOLERANCE: f64 = 0.5;

/// A sampler as a comparison runs it: a kernel alone, or mixed with the data-driven proposals
/// (`mala+data`; see `softpose_sampler::DataDriven`) at the settings' `proposals` probability.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Variant {
    /// The local kernel.
    pub sampler: SamplerKind,
    /// Whether the data-driven proposals are mixed in.
    pub data_driven: bool,
}

impl Variant {
    /// "mala", or "mala+data" with the data-driven proposals.
    pub fn name(&self) -> String {
        let base = self.sampler.name();
        if self.data_driven {
            format!("{base}+data")
        } else {
            base.to_string()
        }
    }

    /// A list like "mh,mala,hmc", "all" or "mala,mala+data".
    pub fn parse_list(s: &str) -> Result<Vec<Variant>> {
        if s.trim() == "all" {
            return Ok(SamplerKind::ALL
                .iter()
                .map(|&sampler| Variant {
                    sampler,
                    data_driven: false,
                })
                .collect());
        }
        s.split(',')
            .map(|item| {
                let item = item.trim();
                let (name, data_driven) = match item.strip_suffix("+data") {
                    Some(n) => (n, true),
                    None => (item, false),
                };
                Ok(Variant {
                    sampler: SamplerKind::parse(name).map_err(|e| {
                        Error::Usage(format!("{e} (add +data for the data-driven proposals)"))
                    })?,
                    data_driven,
                })
            })
            .collect()
    }
}

impl Serialize for Variant {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.serialize_str(&self.name())
    }
}
const CHAIN_SALT: u64 = 0x434f_4d50_4152_4500;

/// Where every run of a comparison is cut, checked after each iteration (so a run may end up to one
/// iteration past it).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Budget {
    /// Forward-render equivalents.
    Renders(f64),
    /// Wall time of the run (s), all chains together.
    Seconds(f64),
}

impl Budget {
    /// "500" (renders) or "20s" (seconds).
    pub fn parse(s: &str) -> Result<Budget> {
        let s = s.trim();
        let (num, secs) = match s.strip_suffix('s') {
            Some(n) => (n, true),
            None => (s, false),
        };
        match num.parse::<f64>() {
            Ok(v) if v.is_finite() && v > 0.0 => Ok(if secs {
                Budget::Seconds(v)
            } else {
                Budget::Renders(v)
            }),
            _ => Err(Error::Settings(format!(
                "a budget must be a positive number of renders (500) or seconds (20s), got {s:?}"
            ))),
        }
    }
}

/// Settings of a sampler comparison.
#[derive(Clone, Debug, Serialize)]
pub struct CompareConfig {
    /// Samplers compared, each on every trial; the first is the reference of [`time_to_reference`].
    /// Only the `+data` ones use `refine.proposals`.
    pub samplers: Vec<Variant>,
    /// Trials: trial i is scene i of `seed`, with the same start for every sampler.
    pub trials: usize,
    /// Budget of every run.
    pub budget: Budget,
    /// Seeds the scenes, the starts and the chains.
    pub seed: u64,
    /// Where the chains start.
    pub init: InitMode,
    /// Which scenes are trials (see [`crate::experiment::scene_indices`]).
    pub rest: crate::experiment::RestFilter,
    /// How every run refines; its `sampler` is replaced by each of `samplers` in turn and its
    /// `steps` is the hard cap on iterations per run (the budget usually ends a run first).
    #[serde(flatten)]
    pub refine: RefineSettings,
}

/// Measured cost of the likelihood at batch 1.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct CostModel {
    /// Seconds per forward (meanL1-only) evaluation: the median of 15, at the first scene's truth.
    pub forward_seconds: f64,
    /// Seconds per evaluation with the pose gradient, measured the same way.
    pub gradient_seconds: f64,
    /// A gradient evaluation counts as this many forward renders.
    pub gradient_cost: f64,
}

/// One row of traces.csv.
#[derive(Clone, Debug, Serialize)]
pub struct TraceRow {
    /// The run's sampler.
    pub sampler: Variant,
    /// Trial index (scene `trial` of the seed).
    pub trial: usize,
    /// Iterations done, warm-up included (0: the start, before any).
    pub step: usize,
    /// Budget spent so far in forward-render equivalents (see [`CostModel::gradient_cost`]).
    pub renders: f64,
    /// Wall time so far (s).
    pub seconds: f64,
    /// Soft meanL1 (0-255) of the best state so far.
    pub best_l1: f64,
    /// Position error (m) of the best state's settled pose.
    pub position_error: f64,
    /// Yaw error (rad, [0, pi]) of the best state's settled pose.
    pub yaw_error: f64,
    /// Geodesic rotation error (rad, [0, pi]) of the best state's settled pose.
    pub rotation_error: f64,
}

/// One run (one sampler on one trial): its errors, what it spent and when it converged.
#[derive(Clone, Debug, Serialize)]
pub struct RunSummary {
    /// The run's sampler.
    pub sampler: Variant,
    /// Trial index, from 0.
    pub trial: usize,
    /// The trial's scene index in the seed (the trial index unless a rest filter is set).
    pub scene: usize,
    /// Errors of the start against the truth.
    pub start: PoseErrors,
    /// Errors of the best state at the end of the run.
    pub last: PoseErrors,
    /// Forward-render equivalents the run spent.
    pub renders: f64,
    /// Wall time of the run (s).
    pub seconds: f64,
    /// Render equivalents spent when the best state first met [`YAW_TOLERANCE`] and
    /// [`POSITION_TOLERANCE`]; `None` if it never did.
    pub converged_renders: Option<f64>,
    /// Wall time (s) when the best state first met the tolerances; `None` if it never did.
    pub converged_seconds: Option<f64>,
    /// Render equivalents spent when the best state's rotation error first fell under
    /// [`MODE_TOLERANCE`] (0 when the start was already there); `None` if it never did.
    pub mode_renders: Option<f64>,
    /// Wall time (s) of the same moment.
    pub mode_seconds: Option<f64>,
    /// Acceptance rate of the draws after warm-up, mean over chains.
    pub acceptance: f64,
    /// Bulk ESS of the [`yaw_coordinate`], summed over chains, per second of the run (NaN when a
    /// chain has fewer than 8 draws).
    pub ess_per_second: f64,
}

/// What [`run`] returns.
pub struct CompareResult {
    /// The measured cost of the likelihood.
    pub cost: CostModel,
    /// Every run's trace rows, in run order.
    pub rows: Vec<TraceRow>,
    /// Every run's summary, trial by trial, samplers in `samplers` order.
    pub runs: Vec<RunSummary>,
}

/// Evaluations as forward-render equivalents. An evaluation the target served from its cache (a
/// proposal equal to a point already scored, rare) still counts: the budget is in evaluations.
fn render_equivalents(density: usize, grad: usize, cost: &CostModel) -> f64 {
    (density.saturating_sub(grad)) as f64 + cost.gradient_cost * grad as f64
}

/// Measures the gradient's cost on the first scene, then runs every sampler on every trial, each
/// run cut at the budget; `on_run` sees each summary as it is made.
pub fn run(
    cfg: &CompareConfig,
    bench: &mut Workbench,
    mut on_run: impl FnMut(&RunSummary),
) -> Result<CompareResult> {
    if cfg.trials == 0 || cfg.samplers.is_empty() {
        return Err(Error::Settings(
            "compare needs at least one trial and one sampler".into(),
        ));
    }
    let data_driven = cfg.samplers.iter().any(|v| v.data_driven);
    if data_driven && cfg.refine.proposals <= 0.0 {
        return Err(Error::Settings(
            "a +data sampler needs the data-driven proposals' probability: give --proposals P \
             above 0 (e.g. 0.2)"
                .into(),
        ));
    }
    if !data_driven && cfg.refine.proposals > 0.0 {
        return Err(Error::Settings(
            "--proposals applies to the samplers written NAME+data: list them, e.g. --samplers \
             mala,mala+data, to compare with and without"
                .into(),
        ));
    }
    let scenes = crate::experiment::scene_indices(cfg.seed, cfg.trials, cfg.rest, &bench.physics)?;
    // Cost of a gradient, measured on the first scene.
    let (scene, observed) = bench.scene(cfg.seed, scenes[0] as u64)?;
    let (fwd, grad) = bench.measure_costs(&observed, &scene.settled.pose, 15)?;
    let cost = CostModel {
        forward_seconds: fwd,
        gradient_seconds: grad,
        gradient_cost: grad / fwd,
    };
    let mut rows = Vec::new();
    let mut runs = Vec::new();
    for (trial, &scene_index) in scenes.iter().enumerate() {
        let Trial {
            truth,
            start,
            starts,
            modes,
            chain_observation,
            ..
        } = bench.trial(cfg.seed, scene_index, cfg.init, cfg.refine.chains)?;
        for &variant in &cfg.samplers {
            let settings = RefineSettings {
                sampler: variant.sampler,
                proposals: if variant.data_driven {
                    cfg.refine.proposals
                } else {
                    0.0
                },
                ..cfg.refine.clone()
            };
            let budget = cfg.budget;
            let mut stop = |chains: &[softpose_sampler::Chain]| {
                let (mut de, mut ge, mut secs) = (0, 0, 0.0f64);
                for c in chains {
                    if let Some(last) = c.draws.last().or(c.warmup.last()) {
                        de += last.density_evals;
                        ge += last.grad_evals;
                        secs = secs.max(last.seconds);
                    }
                }
                match budget {
                    Budget::Renders(b) => render_equivalents(de, ge, &cost) >= b,
                    Budget::Seconds(b) => secs >= b,
                }
            };
            let r = bench.refine(
                &chain_observation,
                &starts,
                &modes,
                &settings,
                cfg.seed ^ CHAIN_SALT ^ scene_index as u64,
                &mut stop,
            )?;
            let mut run = summarise(
                variant,
                trial,
                (&start, &truth),
                &r,
                &cost,
                r.coordinates,
                &mut rows,
            );
            run.scene = scene_index;
            on_run(&run);
            runs.push(run);
        }
    }
    Ok(CompareResult { cost, rows, runs })
}

/// One run's trace rows (appended to `rows`) and summary: errors of the best state so far
/// against the truth, when it first met the tolerances, yaw ESS per second.
fn summarise(
    sampler: Variant,
    trial: usize,
    start_truth: (&Pose, &Pose),
    r: &Refined,
    cost: &CostModel,
    coordinates: Coordinates,
    rows: &mut Vec<TraceRow>,
) -> RunSummary {
    let (start, truth) = start_truth;
    let start_err = PoseErrors::between(start, truth);
    rows.push(TraceRow {
        sampler,
        trial,
        step: 0,
        renders: 0.0,
        seconds: 0.0,
        best_l1: r.start_mean_l1,
        position_error: start_err.position,
        yaw_error: start_err.yaw,
        rotation_error: start_err.rotation,
    });
    let (mut conv_r, mut conv_s) = (None, None);
    let (mut mode_r, mut mode_s) = if start_err.rotation < MODE_TOLERANCE {
        (Some(0.0), Some(0.0))
    } else {
        (None, None)
    };
    let mut last = start_err;
    for t in &r.trace {
        let e = PoseErrors::between(&t.best, truth);
        let renders = render_equivalents(t.density_evals, t.grad_evals, cost);
        if conv_r.is_none() && e.yaw < YAW_TOLERANCE && e.position < POSITION_TOLERANCE {
            conv_r = Some(renders);
            conv_s = Some(t.seconds);
        }
        if mode_r.is_none() && e.rotation < MODE_TOLERANCE {
            mode_r = Some(renders);
            mode_s = Some(t.seconds);
        }
        rows.push(TraceRow {
            sampler,
            trial,
            step: t.iteration,
            renders,
            seconds: t.seconds,
            best_l1: t.best_mean_l1,
            position_error: e.position,
            yaw_error: e.yaw,
            rotation_error: e.rotation,
        });
        last = e;
    }
    // ESS of yaw per chain, summed: the chains start in different basins on purpose, so
    // a pooled (R-hat style) estimate would measure that instead of mixing.
    let yaw_index = yaw_coordinate(coordinates);
    let ess: f64 = r
        .chains
        .iter()
        .map(|c| {
            let yaw: Vec<f64> = c.draws.iter().map(|d| d.x[yaw_index]).collect();
            if yaw.len() >= 8 {
                bulk_ess(&[yaw])
            } else {
                f64::NAN
            }
        })
        .sum();
    let acceptance = stats::mean(
        &r.chains
            .iter()
            .map(|c| c.acceptance_rate())
            .collect::<Vec<_>>(),
    );
    let end = r.trace.last();
    RunSummary {
        sampler,
        trial,
        scene: trial,
        start: start_err,
        last,
        renders: end.map_or(0.0, |t| {
            render_equivalents(t.density_evals, t.grad_evals, cost)
        }),
        seconds: r.seconds,
        converged_renders: conv_r,
        converged_seconds: conv_s,
        mode_renders: mode_r,
        mode_seconds: mode_s,
        acceptance,
        ess_per_second: ess / r.seconds.max(1e-9),
    }
}

/// Writes `rows` to `path` as traces.csv: a header, then one line per row.
pub fn write_csv(path: &Path, rows: &[TraceRow]) -> Result<()> {
    let mut s = String::from(
        "sampler,trial,step,renders,seconds,best_l1,position_error,yaw_error,rotation_error\n",
    );
    for r in rows {
        s += &format!(
            "{},{},{},{:.3},{:.4},{:.6},{:.6},{:.6},{:.6}\n",
            r.sampler.name(),
            r.trial,
            r.step,
            r.renders,
            r.seconds,
            r.best_l1,
            r.position_error,
            r.yaw_error,
            r.rotation_error
        );
    }
    std::fs::write(path, s)
        .map_err(|e| Error::Plot(format!("cannot write {}: {e}", path.display())))
}

/// The coordinate that turns the can about the vertical: yaw in lying and planar coordinates
/// (index 2), the rotation tangent's world-z component in full ones (index 5; coordinate 2 is
/// z there).
pub fn yaw_coordinate(c: Coordinates) -> usize {
    match c {
        Coordinates::Full | Coordinates::Auto => 5,
        Coordinates::Lying | Coordinates::Planar => 2,
    }
}

/// Markdown summary, one row per sampler.
pub fn table(cfg: &CompareConfig, runs: &[RunSummary]) -> String {
    let mut t = String::from(
        "| sampler | runs | median final yaw error (rad) | median final position error (m) | converged | median renders to converge | median seconds to converge | acceptance | median ESS/s (yaw; wz in full coordinates) |\n\
         |---|---|---|---|---|---|---|---|---|\n",
    );
    for &s in &cfg.samplers {
        let mine: Vec<&RunSummary> = runs.iter().filter(|r| r.sampler == s).collect();
        let col = |f: &dyn Fn(&RunSummary) -> f64| mine.iter().map(|r| f(r)).collect::<Vec<f64>>();
        let conv_r: Vec<f64> = mine.iter().filter_map(|r| r.converged_renders).collect();
        let conv_s: Vec<f64> = mine.iter().filter_map(|r| r.converged_seconds).collect();
        let fmt = fmt_num;
        t += &format!(
            "| {} | {} | {} | {} | {}/{} | {} | {} | {} | {} |\n",
            s.name(),
            mine.len(),
            fmt(stats::median(&col(&|r| r.last.yaw)), 3),
            fmt(stats::median(&col(&|r| r.last.position)), 4),
            conv_r.len(),
            mine.len(),
            fmt(stats::median(&conv_r), 0),
            fmt(stats::median(&conv_s), 2),
            fmt(stats::mean(&col(&|r| r.acceptance)), 2),
            fmt(
                stats::median(
                    &col(&|r| r.ess_per_second)
                        .into_iter()
                        .filter(|v| v.is_finite())
                        .collect::<Vec<_>>()
                ),
                2
            ),
        );
    }
    t
}

/// Best-so-far value of each run at `grid` points of `x` (a step function; the start before the
/// first step), then quartiles across runs.
fn bands(
    cfg: &CompareConfig,
    rows: &[TraceRow],
    x: fn(&TraceRow) -> f64,
    y: fn(&TraceRow) -> f64,
    x_max: f64,
) -> Vec<Band> {
    const POINTS: usize = 60;
    cfg.samplers
        .iter()
        .map(|&s| {
            let mut per_run: Vec<Vec<&TraceRow>> = vec![];
            for trial in 0..cfg.trials {
                let v: Vec<&TraceRow> = rows
                    .iter()
                    .filter(|r| r.sampler == s && r.trial == trial)
                    .collect();
                if !v.is_empty() {
                    per_run.push(v);
                }
            }
            let points = (0..=POINTS)
                .map(|i| {
                    let g = x_max * i as f64 / POINTS as f64;
                    let vals: Vec<f64> = per_run
                        .iter()
                        .map(|run| {
                            y(run
                                .iter()
                                .rev()
                                .find(|r| x(r) <= g)
                                .copied()
                                .unwrap_or(run[0]))
                        })
                        .collect();
                    (
                        g,
                        stats::quantile(&vals, 0.25),
                        stats::median(&vals),
                        stats::quantile(&vals, 0.75),
                    )
                })
                .collect();
            Band {
                name: s.name().to_uppercase(),
                points,
            }
        })
        .collect()
}

/// convergence.png: median and interquartile range of yaw error and best meanL1 against
/// renders and against seconds.
pub fn plot(path: &Path, cfg: &CompareConfig, rows: &[TraceRow]) -> Result<()> {
    let max_r = rows.iter().map(|r| r.renders).fold(0.0, f64::max);
    let max_s = rows.iter().map(|r| r.seconds).fold(0.0, f64::max);
    type Field = fn(&TraceRow) -> f64;
    let (rx, sx): (Field, Field) = (|r| r.renders, |r| r.seconds);
    let (yaw, l1, rot): (Field, Field, Field) =
        (|r| r.yaw_error, |r| r.best_l1, |r| r.rotation_error);
    let panel = |title: &str, xl: &str, yl: &str, b| Panel {
        title: title.into(),
        x_label: xl.into(),
        y_label: yl.into(),
        bands: b,
    };
    let panels = [
        panel(
            "yaw error of the best state",
            "renders (gradient at its measured cost)",
            "yaw error (rad)",
            bands(cfg, rows, rx, yaw, max_r),
        ),
        panel(
            "yaw error of the best state",
            "seconds",
            "yaw error (rad)",
            bands(cfg, rows, sx, yaw, max_s),
        ),
        panel(
            "best meanL1",
            "renders (gradient at its measured cost)",
            "meanL1 (0-255)",
            bands(cfg, rows, rx, l1, max_r),
        ),
        panel(
            "best meanL1",
            "seconds",
            "meanL1 (0-255)",
            bands(cfg, rows, sx, l1, max_s),
        ),
        panel(
            "rotation error of the best state",
            "renders (gradient at its measured cost)",
            "rotation error (rad)",
            bands(cfg, rows, rx, rot, max_r),
        ),
        panel(
            "rotation error of the best state",
            "seconds",
            "rotation error (rad)",
            bands(cfg, rows, sx, rot, max_s),
        ),
    ];
    save_panels(path, &panels, 2, (560, 380))
}

/// Time and renders each sampler's runs take to reach the first sampler's median final yaw
/// error (the reference; "-" where fewer than half the runs ever reach it).
pub fn time_to_reference(cfg: &CompareConfig, rows: &[TraceRow], runs: &[RunSummary]) -> String {
    let Some(&reference) = cfg.samplers.first() else {
        return String::new();
    };
    let target = stats::median(
        &runs
            .iter()
            .filter(|r| r.sampler == reference)
            .map(|r| r.last.yaw)
            .collect::<Vec<_>>(),
    );
    let mut t = format!(
        "| sampler | runs reaching {} rad ({}'s median final yaw error) | median seconds to reach it | median renders to reach it |\n|---|---|---|---|\n",
        fmt_num(target, 3),
        reference.name()
    );
    for &s in &cfg.samplers {
        let (mut secs, mut rend, mut reached, mut total) = (vec![], vec![], 0, 0);
        for trial in 0..cfg.trials {
            let mine: Vec<&TraceRow> = rows
                .iter()
                .filter(|r| r.sampler == s && r.trial == trial)
                .collect();
            if mine.is_empty() {
                continue;
            }
            total += 1;
            match mine.iter().find(|r| r.yaw_error <= target) {
                Some(r) => {
                    reached += 1;
                    secs.push(r.seconds);
                    rend.push(r.renders);
                }
                None => {
                    secs.push(f64::INFINITY);
                    rend.push(f64::INFINITY);
                }
            }
        }
        t += &format!(
            "| {} | {reached}/{total} | {} | {} |\n",
            s.name(),
            fmt_num(stats::median(&secs), 2),
            fmt_num(stats::median(&rend), 0)
        );
    }
    t
}

/// How often and how fast each sampler's best state reaches the right mode (rotation error under
/// [`MODE_TOLERANCE`]): runs reaching it, and median renders and seconds to it over the trials
/// that every sampler reached and whose start was not there already (like with like).
pub fn time_to_mode(cfg: &CompareConfig, runs: &[RunSummary]) -> String {
    let shared: Vec<usize> = (0..cfg.trials)
        .filter(|&t| {
            let mine: Vec<&RunSummary> = runs.iter().filter(|r| r.trial == t).collect();
            !mine.is_empty()
                && mine
                    .iter()
                    .all(|r| r.mode_renders.is_some() && r.start.rotation >= MODE_TOLERANCE)
        })
        .collect();
    let mut t = format!(
        "| sampler | runs reaching the right mode (rotation < {MODE_TOLERANCE} rad) | of them, started outside it | median renders to it ({} trials every sampler reached from outside) | median seconds to it |\n|---|---|---|---|---|\n",
        shared.len()
    );
    for v in &cfg.samplers {
        let mine: Vec<&RunSummary> = runs.iter().filter(|r| r.sampler == *v).collect();
        let reached = mine.iter().filter(|r| r.mode_renders.is_some()).count();
        let from_outside = mine
            .iter()
            .filter(|r| r.mode_renders.is_some() && r.start.rotation >= MODE_TOLERANCE)
            .count();
        let outside = mine
            .iter()
            .filter(|r| r.start.rotation >= MODE_TOLERANCE)
            .count();
        let on_shared: Vec<&&RunSummary> =
            mine.iter().filter(|r| shared.contains(&r.trial)).collect();
        let rend: Vec<f64> = on_shared.iter().filter_map(|r| r.mode_renders).collect();
        let secs: Vec<f64> = on_shared.iter().filter_map(|r| r.mode_seconds).collect();
        t += &format!(
            "| {} | {reached}/{} | {from_outside}/{outside} | {} | {} |\n",
            v.name(),
            mine.len(),
            fmt_num(stats::median(&rend), 0),
            fmt_num(stats::median(&secs), 2)
        );
    }
    t
}

fn fmt_num(v: f64, d: usize) -> String {
    if v.is_finite() {
        format!("{v:.d$}")
    } else {
        "-".into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(sampler: Variant, trial: usize, start_rot: f64, mode: Option<f64>) -> RunSummary {
        let e = |rotation: f64| PoseErrors {
            rotation,
            ..PoseErrors::default()
        };
        RunSummary {
            sampler,
            trial,
            scene: trial,
            start: e(start_rot),
            last: e(0.1),
            renders: 240.0,
            seconds: 1.0,
            converged_renders: None,
            converged_seconds: None,
            mode_renders: mode,
            mode_seconds: mode.map(|r| r / 100.0),
            acceptance: 0.5,
            ess_per_second: 1.0,
        }
    }

    /// Renders to the mode are compared only on trials both reached from outside it.
    #[test]
    fn time_to_mode_compares_like_with_like() {
        let (a, b) = (
            Variant::parse_list("mala").unwrap()[0],
            Variant::parse_list("mala+data").unwrap()[0],
        );
        let cfg = CompareConfig {
            samplers: vec![a, b],
            trials: 4,
            budget: Budget::Renders(240.0),
            seed: 0,
            init: InitMode::Scored,
            rest: crate::experiment::RestFilter::Any,
            refine: RefineSettings::default(),
        };
        let runs = vec![
            // Both reach it from outside: 40 and 20 renders.
            run(a, 0, 2.0, Some(40.0)),
            run(b, 0, 2.0, Some(20.0)),
            // Only the mixture reaches it: counted as reached, not in the median.
            run(a, 1, 2.0, None),
            run(b, 1, 2.0, Some(200.0)),
            // Both start inside it: reached at 0, not "from outside".
            run(a, 2, 0.1, Some(0.0)),
            run(b, 2, 0.1, Some(0.0)),
            // Both reach it from outside: 60 and 30.
            run(a, 3, 2.0, Some(60.0)),
            run(b, 3, 2.0, Some(30.0)),
        ];
        let t = time_to_mode(&cfg, &runs);
        assert!(
            t.contains("(2 trials every sampler reached from outside)"),
            "{t}"
        );
        assert!(t.contains("| mala | 3/4 | 2/3 | 50 | 0.50 |"), "{t}");
        assert!(t.contains("| mala+data | 4/4 | 3/3 | 25 | 0.25 |"), "{t}");
        assert_eq!(b.name(), "mala+data");
        assert!(Variant::parse_list("hmc+dat").is_err());
    }

    /// Full coordinates are (dx, dy, dz, wx, wy, wz): index 2 is height, not yaw.
    #[test]
    fn the_yaw_coordinate_is_not_z_in_full_coordinates() {
        assert_eq!(yaw_coordinate(Coordinates::Lying), 2);
        assert_eq!(yaw_coordinate(Coordinates::Planar), 2);
        assert_eq!(yaw_coordinate(Coordinates::Full), 5);
    }
}
