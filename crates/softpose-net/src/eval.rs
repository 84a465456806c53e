//! Running a network over images and scoring it against labels.

use burn::module::Module;
use burn::tensor::{Device, Tensor};
use nalgebra::Vector3;
pub use softpose_core::metrics::PoseErrors;
use softpose_core::{Pose, RgbaImage};

use crate::checkpoint::CheckpointMeta;
use crate::data::input_tensor;
use crate::input::InputSpec;
use crate::loss::{LossWeights, orientation_loss_of, pose_loss_per_sample};
use crate::model::{PoseNet, TURN_BINS, turn_bin, turn_bin_centre};
use crate::{Error, Result};

/// Images per forward pass when predicting many.
pub const PREDICT_BATCH: usize = 50;

/// What the orientation heads say about one image.
#[derive(Clone, Debug, PartialEq)]
pub struct OrientationPrediction {
    /// The can's axis (local +z) in the world frame, unit length.
    pub axis: [f32; 3],
    /// Probability of each turn bin (see [`crate::model::turn_bin_centre`]); they sum to 1.
    pub turn_probabilities: [f32; TURN_BINS],
}

impl OrientationPrediction {
    /// The most probable bin.
    pub fn best_bin(&self) -> usize {
        // The first of equal maxima, as the top-3 ranking's stable sort orders them.
        (0..TURN_BINS).fold(0, |best, b| {
            if self.turn_probabilities[b] > self.turn_probabilities[best] {
                b
            } else {
                best
            }
        })
    }

    /// The turn (radians): the circular mean of the best bin and its two neighbours, weighted
    /// by their probabilities, so it falls between bin centres.
    pub fn turn(&self) -> f64 {
        let k = self.best_bin();
        let (mut c, mut s) = (0.0, 0.0);
        for j in [TURN_BINS - 1, 0, 1] {
            let b = (k + j) % TURN_BINS;
            let w = self.turn_probabilities[b] as f64;
            c += w * turn_bin_centre(b).cos();
            s += w * turn_bin_centre(b).sin();
        }
        s.atan2(c)
    }

    /// The pose at `translation` with this axis and `turn`.
    pub fn pose_at(&self, translation: Vector3<f64>, turn: f64) -> Result<Pose> {
        let a = Vector3::new(
            self.axis[0] as f64,
            self.axis[1] as f64,
            self.axis[2] as f64,
        );
        Ok(Pose::from_axis_turn(translation, &a, turn)?)
    }
}

/// What the network says about one image: the position and quaternion heads' row
/// (`[x, y, z, qw, qx, qy, qz]`, quaternion as output) and, when it has them, the orientation
/// heads'.
#[derive(Clone, Debug, PartialEq)]
pub struct Prediction {
    /// Position (metres) and unit quaternion.
    pub row: [f32; 7],
    /// The axis and turn bins, for networks with orientation heads.
    pub orientation: Option<OrientationPrediction>,
}

impl Prediction {
    /// The pose of the position and quaternion heads (see [`row_to_pose`]).
    pub fn pose(&self) -> Result<Pose> {
        row_to_pose(&self.row)
    }

    /// [`Prediction::orientation_pose`] when the network has orientation heads, else
    /// [`Prediction::pose`]: its best guess at the whole pose.
    pub fn best_pose(&self) -> Result<Pose> {
        self.orientation_pose().unwrap_or_else(|| self.pose())
    }

    /// The pose of the position head with the orientation heads' axis and best turn, when the
    /// network has them.
    pub fn orientation_pose(&self) -> Option<Result<Pose>> {
        let o = self.orientation.as_ref()?;
        let t = Vector3::new(self.row[0] as f64, self.row[1] as f64, self.row[2] as f64);
        Some(o.pose_at(t, o.turn()))
    }
}

/// A `[B, K]` tensor as B rows.
pub(crate) fn to_rows<const K: usize>(t: Tensor<2>) -> Vec<[f32; K]> {
    let v = t.into_data().try_to_vec::<f32>().expect("f32 output");
    v.chunks(K).map(|c| std::array::from_fn(|i| c[i])).collect()
}

/// A batch's unit axes and turn-bin probabilities.
type AxesAndBins = (Vec<[f32; 3]>, Vec<[f32; TURN_BINS]>);

/// The network's predictions for images already at input size.
pub fn predict(
    model: &PoseNet,
    meta_input: &InputSpec,
    position: (&[f32; 3], &[f32; 3]),
    images: &[&RgbaImage],
    device: &Device,
) -> Vec<Prediction> {
    let model = model.valid();
    let device = device.clone().inner();
    let model = model.to_device(&device);
    let mut out = Vec::with_capacity(images.len());
    for chunk in images.chunks(PREDICT_BATCH) {
        let o = model.forward(
            input_tensor(meta_input, chunk, &device),
            position.0,
            position.1,
        );
        let p: Vec<[f32; 3]> = to_rows(o.position);
        let q: Vec<[f32; 4]> = to_rows(o.quaternion);
        let orientation: Option<AxesAndBins> = o.orientation.map(|h| {
            (
                to_rows(h.axis),
                to_rows(burn::tensor::activation::softmax(h.turn_logits, 1)),
            )
        });
        for i in 0..chunk.len() {
            out.push(Prediction {
                row: [
                    p[i][0], p[i][1], p[i][2], q[i][0], q[i][1], q[i][2], q[i][3],
                ],
                orientation: orientation.as_ref().map(|(a, t)| OrientationPrediction {
                    axis: a[i],
                    turn_probabilities: t[i],
                }),
            });
        }
    }
    out
}

/// A network output row as a pose (quaternion renormalised in f64, w >= 0).
pub fn row_to_pose(row: &[f32; 7]) -> Result<Pose> {
    let v: Vec<f64> = row.iter().map(|&x| x as f64).collect();
    let n = (v[3] * v[3] + v[4] * v[4] + v[5] * v[5] + v[6] * v[6]).sqrt();
    if !(n.is_finite() && n > 1e-6) || v.iter().any(|x| !x.is_finite()) {
        return Err(Error::Input(format!(
            "the network produced a non-finite pose {row:?}; the checkpoint may be damaged"
        )));
    }
    let mut q = [v[3] / n, v[4] / n, v[5] / n, v[6] / n];
    if q[0] < 0.0 {
        q = q.map(|x| -x);
    }
    Ok(Pose::from_vec7(&[
        v[0], v[1], v[2], q[0], q[1], q[2], q[3],
    ])?)
}

/// Means over a labelled set.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct EvalSummary {
    /// Images scored.
    pub count: usize,
    /// Mean per-image loss: (2) at the given alpha, plus the orientation heads' terms when the
    /// network has them.
    pub loss: f64,
    /// Mean pose errors of the position and quaternion heads against the labels (metres,
    /// radians).
    pub mean: PoseErrors,
    /// How the orientation heads did, for networks with them.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub orientation: Option<OrientationSummary>,
}

/// The orientation heads against the labels.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct OrientationSummary {
    /// Mean geodesic rotation error (rad) of the axis with the best turn
    /// ([`Prediction::orientation_pose`]).
    pub rotation: f64,
    /// Mean angle between predicted and true axes (rad).
    pub axis: f64,
    /// Mean angle between the predicted and true axes as lines, ends ignored (rad, [0, pi/2]).
    pub axis_line: f64,
    /// Share of images whose axis is within 0.5 rad of the truth's.
    pub axis_within_0_5: f64,
    /// Mean turn error (rad, [0, pi]) over the images whose axis is within 0.5 rad.
    pub turn: f64,
    /// Share of those whose true turn bin is among the three most probable.
    pub turn_top3: f64,
    /// Mean negative log-probability of the true turn bin (uniform bins: ln 24 = 3.18).
    pub turn_nll: f64,
    /// Expected calibration error of the best bin's probability (10 equal-width confidence
    /// bins): how far its probability is from how often it is the true bin.
    pub turn_calibration_error: f64,
}

/// Scores orientation predictions against the truth.
pub fn orientation_summary(
    predictions: &[Prediction],
    truth: &[Pose],
) -> Option<OrientationSummary> {
    let mut s = OrientationSummary::default();
    let (mut n, mut near) = (0usize, 0usize);
    let mut reliability = [(0usize, 0f64, 0usize); 10];
    for (p, t) in predictions.iter().zip(truth) {
        let o = p.orientation.as_ref()?;
        n += 1;
        if let Some(Ok(pose)) = p.orientation_pose() {
            s.rotation += pose.rotation().angle_to(&t.rotation());
        }
        let a = Vector3::new(o.axis[0] as f64, o.axis[1] as f64, o.axis[2] as f64);
        let axis_err = a.angle(&t.axis());
        s.axis += axis_err;
        s.axis_line += axis_err.min(std::f64::consts::PI - axis_err);
        let true_bin = turn_bin(t.axis_turn());
        s.turn_nll -= (o.turn_probabilities[true_bin] as f64).max(1e-12).ln();
        let best = o.best_bin();
        let conf = o.turn_probabilities[best] as f64;
        let r = &mut reliability[((conf * 10.0) as usize).min(9)];
        r.0 += 1;
        r.1 += conf;
        r.2 += (best == true_bin) as usize;
        if axis_err < 0.5 {
            near += 1;
            // The true turn in the predicted axis's chart (the two axes may lie either side of
            // the charts' seam).
            let align = nalgebra::UnitQuaternion::rotation_between(&t.axis(), &a)
                .unwrap_or_else(nalgebra::UnitQuaternion::identity);
            let aligned = Pose(nalgebra::Isometry3::from_parts(
                nalgebra::Translation3::identity(),
                align * t.rotation(),
            ));
            s.turn += softpose_core::pose::angle_distance(o.turn(), aligned.axis_turn());
            let mut order: Vec<usize> = (0..TURN_BINS).collect();
            order.sort_by(|&x, &y| o.turn_probabilities[y].total_cmp(&o.turn_probabilities[x]));
            s.turn_top3 += order[..3].contains(&true_bin) as usize as f64;
        }
    }
    if n == 0 {
        return None;
    }
    let nf = n as f64;
    s.turn_calibration_error = reliability
        .iter()
        .filter(|r| r.0 > 0)
        .map(|r| (r.1 / r.0 as f64 - r.2 as f64 / r.0 as f64).abs() * r.0 as f64 / nf)
        .sum();
    s.rotation /= nf;
    s.axis /= nf;
    s.axis_line /= nf;
    s.turn_nll /= nf;
    s.axis_within_0_5 = near as f64 / nf;
    let m = near.max(1) as f64;
    s.turn /= m;
    s.turn_top3 /= m;
    Some(s)
}

/// Scores `model` on images at input size with their true poses; `weights` are the loss's.
pub fn evaluate(
    model: &PoseNet,
    meta: &CheckpointMeta,
    images: &[&RgbaImage],
    truth: &[Pose],
    weights: &LossWeights,
    device: &Device,
) -> Result<EvalSummary> {
    let predictions = predict(
        model,
        &meta.input,
        (&meta.position_mean, &meta.position_std),
        images,
        device,
    );
    let alpha = weights.alpha;
    let rows: Vec<[f32; 7]> = predictions.iter().map(|p| p.row).collect();
    let mut loss = 0.0;
    let plain = device.clone().inner();
    for (chunk_rows, chunk_truth) in rows.chunks(PREDICT_BATCH).zip(truth.chunks(PREDICT_BATCH)) {
        let (p, q) = crate::data::label_tensors(chunk_truth, &plain);
        let (pp, pq): (Vec<f32>, Vec<f32>) = (
            chunk_rows.iter().flat_map(|r| r[..3].to_vec()).collect(),
            chunk_rows.iter().flat_map(|r| r[3..].to_vec()).collect(),
        );
        let n = chunk_rows.len();
        let out = crate::model::PoseOutput {
            position: burn::tensor::Tensor::from_data(
                burn::tensor::TensorData::new(pp, [n, 3]),
                &plain,
            ),
            quaternion: burn::tensor::Tensor::from_data(
                burn::tensor::TensorData::new(pq, [n, 4]),
                &plain,
            ),
            orientation: None,
        };
        loss += pose_loss_per_sample(&out, p, q, alpha)
            .sum()
            .into_scalar::<f32>() as f64;
    }
    let errors = rows
        .iter()
        .zip(truth)
        .map(|(row, t)| Ok(PoseErrors::between(&row_to_pose(row)?, t)))
        .collect::<Result<Vec<_>>>()?;
    for (p, t) in predictions.iter().zip(truth) {
        if let Some(o) = &p.orientation {
            loss += orientation_loss_of(o, t, weights.beta, weights.gamma);
        }
    }
    let n = rows.len().max(1) as f64;
    Ok(EvalSummary {
        count: rows.len(),
        loss: loss / n,
        mean: PoseErrors::mean(&errors),
        orientation: orientation_summary(&predictions, truth),
    })
}
