//! The object's appearance as a nuisance: another camera, exposure or light makes the can look
//! brighter, darker or tinted against softpose's render of it. Per colour channel, the
//! observed object is modelled as `gain * rendered + offset` (0-1 scale), fitted once per
//! image by matching quantiles (10 %, 50 %, 90 %) of the object's pixels in the render at a
//! pose and in the observation, over the pixels both call object. Quantiles, not a pixel-wise
//! regression: a start a few millimetres off misaligns the label, and a regression of
//! misaligned pixels shrinks the gain towards zero (measured: gains of 0.25-0.5 on foreign
//! images whose true contrast was near 1); the colour distribution barely moves.
//!
//! The fit is applied to the observation, not to the renderer: the object's pixels (weighted
//! by how far they differ from the background) are mapped back through the inverse,
//! `(observed - offset) / gain`, and the background's pixels are left as they are. The chains
//! then sample the fixed target `-meanL1(render(settle(u)), corrected) / tau`: the appearance
//! is an empirical-Bayes plug-in, fitted before the chains start and held fixed while they
//! run, so MALA and HMC stay exact for that target.

use serde::Serialize;
use softpose_core::RgbaImage;
use softpose_render::SoftImage;

use crate::{Error, Result};

/// Observed object colour = gain * rendered + offset, per RGB channel, on the 0-1 scale.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Appearance {
    /// Per-channel factor (RGB).
    pub gain: [f64; 3],
    /// Per-channel offset (RGB, 0-1 scale).
    pub offset: [f64; 3],
    /// Pixels the fit used.
    pub pixels: usize,
}

impl Appearance {
    /// No change (gain 1, offset 0).
    pub const IDENTITY: Appearance = Appearance {
        gain: [1.0; 3],
        offset: [0.0; 3],
        pixels: 0,
    };

    /// How far this is from no change: the mean over channels of `|ln gain| + |offset|`. In the
    /// polish scans of seeds 13, 15 and 16's upright cans and seed 16's leaning ones, the best
    /// turn on the answer's end refitted at 0.01-0.52 (most under 0.3) and the other end's at
    /// 0.04-1.72; making one end look like the other takes gains of 0.3-0.7 with offsets of
    /// 0.1-0.2, or a fit at its bounds. Under Drake's warm point light, which no light
    /// hypothesis matches, both ends of an upright can refit at 0.55-0.66.
    pub fn change(&self) -> f64 {
        (0..3)
            .map(|k| self.gain[k].max(1e-9).ln().abs() + self.offset[k].abs())
            .sum::<f64>()
            / 3.0
    }

    /// Whether a gain or an offset ran to its bound ([`GAIN_RANGE`], [`OFFSET_RANGE`]): the fit
    /// wanted more than a camera or a light does, so it explains nothing.
    pub fn at_bound(&self) -> bool {
        let at = |v: f64, r: [f64; 2]| (v - r[0]).abs() < 1e-9 || (v - r[1]).abs() < 1e-9;
        self.gain.iter().any(|&g| at(g, GAIN_RANGE))
            || self.offset.iter().any(|&o| at(o, OFFSET_RANGE))
    }
}

/// Fitting bounds: beyond these the "object" is not the can softpose renders.
pub const GAIN_RANGE: [f64; 2] = [0.25, 4.0];
/// See [`GAIN_RANGE`].
pub const OFFSET_RANGE: [f64; 2] = [-0.5, 0.5];
/// A render pixel counts as object when its silhouette is at least this.
const OBJECT_ALPHA: f32 = 0.95;
/// An observed pixel is object when a channel differs from the background by more than
/// `MASK_LOW` (0-255), fully so from `MASK_HIGH`.
const MASK_LOW: f64 = 8.0;
const MASK_HIGH: f64 = 24.0;
/// Fewer usable pixels than this leaves the appearance as it is.
const MIN_PIXELS: usize = 30;

/// How much an observed pixel is object, from its largest channel difference to the background.
fn object_weight(o: &[u8], b: &[u8]) -> f64 {
    let d = (0..3)
        .map(|k| (o[k] as f64 - b[k] as f64).abs())
        .fold(0.0, f64::max);
    ((d - MASK_LOW) / (MASK_HIGH - MASK_LOW)).clamp(0.0, 1.0)
}

/// Fits the appearance from a soft render at a pose close to the truth. `background` and
/// `observed` are at the soft image's size (see `SoftModel::fit_observation`).
pub fn fit(render: &SoftImage, background: &RgbaImage, observed: &RgbaImage) -> Result<Appearance> {
    let n = (render.width * render.height) as usize;
    if background.data.len() != 4 * n || observed.data.len() != 4 * n {
        return Err(Error::SizeMismatch(format!(
            "appearance fit: render {}x{}, background {}x{} and observation {}x{} differ in size",
            render.width,
            render.height,
            background.width,
            background.height,
            observed.width,
            observed.height
        )));
    }
    let mut samples: Vec<([f64; 3], [f64; 3])> = vec![];
    for i in 0..n {
        let c = &render.data[4 * i..4 * i + 4];
        let (b, o) = (
            &background.data[4 * i..4 * i + 4],
            &observed.data[4 * i..4 * i + 4],
        );
        if c[3] < OBJECT_ALPHA || object_weight(o, b) < 1.0 {
            continue;
        }
        let a = c[3] as f64;
        let f = [0, 1, 2].map(|k| (c[k] as f64 - (1.0 - a) * b[k] as f64 / 255.0) / a);
        samples.push((f, [0, 1, 2].map(|k| o[k] as f64 / 255.0)));
    }
    if samples.len() < MIN_PIXELS {
        return Ok(Appearance::IDENTITY);
    }
    let mut gain = [1.0; 3];
    let mut offset = [0.0; 3];
    for k in 0..3 {
        let mut f: Vec<f64> = samples.iter().map(|(f, _)| f[k]).collect();
        let mut o: Vec<f64> = samples.iter().map(|(_, o)| o[k]).collect();
        let (f10, f50, f90) = quantiles(&mut f);
        let (o10, o50, o90) = quantiles(&mut o);
        let g = if f90 - f10 > 0.02 {
            (o90 - o10) / (f90 - f10)
        } else {
            // A flat-coloured object: no contrast to match; fit the offset only.
            1.0
        };
        gain[k] = g.clamp(GAIN_RANGE[0], GAIN_RANGE[1]);
        offset[k] = (o50 - gain[k] * f50).clamp(OFFSET_RANGE[0], OFFSET_RANGE[1]);
    }
    Ok(Appearance {
        gain,
        offset,
        pixels: samples.len(),
    })
}

/// The 10 %, 50 % and 90 % quantiles (nearest rank) of `v`, which it sorts.
fn quantiles(v: &mut [f64]) -> (f64, f64, f64) {
    v.sort_by(f64::total_cmp);
    let q = |p: f64| v[((p * (v.len() - 1) as f64).round() as usize).min(v.len() - 1)];
    (q(0.1), q(0.5), q(0.9))
}

/// y = g x + o minimising sum |y - g x - o| by iteratively reweighted least squares.
fn l1_line(pts: impl Iterator<Item = (f64, f64)> + Clone) -> (f64, f64) {
    let (mut g, mut o) = (1.0, 0.0);
    for _ in 0..12 {
        let (mut sw, mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for (x, y) in pts.clone() {
            // Residuals under 1/255 count as 1/255: a flat weight near the fit.
            let w = 1.0 / (y - g * x - o).abs().max(1.0 / 255.0);
            sw += w;
            sx += w * x;
            sy += w * y;
            sxx += w * x * x;
            sxy += w * x * y;
        }
        let det = sw * sxx - sx * sx;
        if det.abs() < 1e-12 * sw * sw {
            // All x alike (a flat-coloured object): a gain is not identifiable; fit the offset.
            return (1.0, (sy - sx) / sw);
        }
        g = (sw * sxy - sx * sy) / det;
        o = (sy - g * sx) / sw;
    }
    (g, o)
}

/// The exposure of the whole observation against the empty scene: per channel, observed ≈
/// gain * background + offset over every pixel (L1, so the object's few pixels do not pull it),
/// and the observation mapped back through it. A camera whose exposure or white balance moved
/// between the empty shot and this one then still matches its background.
pub fn match_background(
    observed: &RgbaImage,
    background: &RgbaImage,
) -> Result<(RgbaImage, Appearance)> {
    if observed.data.len() != background.data.len() {
        return Err(Error::SizeMismatch(format!(
            "the background is {}x{} but the observation {}x{}",
            background.width, background.height, observed.width, observed.height
        )));
    }
    let mut a = Appearance::IDENTITY;
    a.pixels = observed.data.len() / 4;
    for k in 0..3 {
        let pts = observed
            .data
            .chunks_exact(4)
            .zip(background.data.chunks_exact(4))
            .map(move |(o, b)| (b[k] as f64 / 255.0, o[k] as f64 / 255.0));
        let (g, o) = l1_line(pts);
        a.gain[k] = g.clamp(GAIN_RANGE[0], GAIN_RANGE[1]);
        a.offset[k] = o.clamp(OFFSET_RANGE[0], OFFSET_RANGE[1]);
    }
    let mut out = observed.clone();
    for p in out.data.chunks_exact_mut(4) {
        for k in 0..3 {
            let v = (p[k] as f64 / 255.0 - a.offset[k]) / a.gain[k];
            p[k] = (v.clamp(0.0, 1.0) * 255.0).round() as u8;
        }
    }
    Ok((out, a))
}

/// The observation with its object's pixels mapped back through the appearance (weighted by how
/// far each differs from `background`); background pixels are unchanged.
pub fn corrected(
    observed: &RgbaImage,
    background: &RgbaImage,
    a: &Appearance,
) -> Result<RgbaImage> {
    if observed.data.len() != background.data.len() {
        return Err(Error::SizeMismatch(format!(
            "appearance: observation {}x{} and background {}x{} differ in size",
            observed.width, observed.height, background.width, background.height
        )));
    }
    let mut out = observed.clone();
    for (p, b) in out
        .data
        .chunks_exact_mut(4)
        .zip(background.data.chunks_exact(4))
    {
        let w = object_weight(p, b);
        if w == 0.0 {
            continue;
        }
        for k in 0..3 {
            let o = p[k] as f64 / 255.0;
            let back = (o - a.offset[k]) / a.gain[k];
            let v = o + w * (back - o);
            p[k] = (v.clamp(0.0, 1.0) * 255.0).round() as u8;
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_change_of_an_appearance_grows_with_its_gains_and_offsets() {
        assert_eq!(Appearance::IDENTITY.change(), 0.0);
        let a = |gain: [f64; 3], offset: [f64; 3]| Appearance {
            gain,
            offset,
            pixels: 100,
        };
        // A gain and its inverse are as far from none; offsets add.
        let up = a([2.0; 3], [0.0; 3]).change();
        assert!((up - 2f64.ln()).abs() < 1e-12);
        assert!((a([0.5; 3], [0.0; 3]).change() - up).abs() < 1e-12);
        assert!((a([1.0; 3], [0.1, -0.1, 0.1]).change() - 0.1).abs() < 1e-12);
        // Seed 16's upright scans: the right end's refit in scene 34 changes less than another
        // scene's wrong end.
        let right = a([1.03, 1.17, 1.14], [-0.03, -0.13, -0.11]).change();
        let wrong = a([0.68, 0.55, 0.48], [0.0, 0.09, 0.15]).change();
        assert!(
            (right - 0.196).abs() < 1e-3 && (wrong - 0.653).abs() < 1e-3,
            "{right} {wrong}"
        );
    }

    #[test]
    fn a_fit_at_a_bound_is_told_apart() {
        assert!(!Appearance::IDENTITY.at_bound());
        let fit = Appearance {
            gain: [1.2, 0.9, 1.05],
            offset: [0.03, -0.1, 0.2],
            pixels: 500,
        };
        assert!(!fit.at_bound());
        // Seed 13 scene 20's refit: offsets at -0.5.
        let wild = Appearance {
            offset: [-0.5, 0.1, 0.0],
            ..fit
        };
        assert!(wild.at_bound());
        let dark = Appearance {
            gain: [1.0, GAIN_RANGE[0], 1.0],
            ..fit
        };
        assert!(dark.at_bound());
    }

    #[test]
    fn l1_line_recovers_a_line_through_outliers() {
        let mut pts: Vec<(f64, f64)> = (0..200)
            .map(|i| {
                let x = i as f64 / 200.0;
                (x, 0.7 * x + 0.05)
            })
            .collect();
        // A quarter of the points are wild (a misaligned label, a shadow).
        for i in (0..200).step_by(4) {
            pts[i].1 = 1.0 - pts[i].1;
        }
        let (g, o) = l1_line(pts.iter().copied());
        assert!((g - 0.7).abs() < 0.01 && (o - 0.05).abs() < 0.01, "{g} {o}");
    }

    /// A render, an observation made from it by a known gain and offset, and the fit.
    #[test]
    fn fit_finds_the_gain_and_the_correction_undoes_it() {
        let (w, h) = (40u32, 30u32);
        let bg = RgbaImage::filled(w, h, [40, 40, 40, 255]);
        let mut render = SoftImage {
            width: w,
            height: h,
            data: vec![0.0; (4 * w * h) as usize],
        };
        let mut obs = bg.clone();
        let (gain, offset) = ([0.6, 0.8, 1.3], [0.05, -0.02, 0.0]);
        for y in 0..h {
            for x in 0..w {
                let i = (y * w + x) as usize;
                let inside = (10..30).contains(&x) && (8..22).contains(&y);
                let f = [
                    0.3 + 0.02 * x as f32,
                    0.9 - 0.02 * y as f32,
                    0.2 + 0.01 * (x + y) as f32,
                ];
                let px = &mut render.data[4 * i..4 * i + 4];
                if inside {
                    px.copy_from_slice(&[f[0], f[1], f[2], 1.0]);
                    for k in 0..3 {
                        let v = gain[k] * f[k] as f64 + offset[k];
                        obs.data[4 * i + k] = (v * 255.0).round() as u8;
                    }
                } else {
                    px.copy_from_slice(&[40.0 / 255.0, 40.0 / 255.0, 40.0 / 255.0, 0.0]);
                }
            }
        }
        let a = fit(&render, &bg, &obs).unwrap();
        for k in 0..3 {
            assert!((a.gain[k] - gain[k]).abs() < 0.02, "{a:?}");
            assert!((a.offset[k] - offset[k]).abs() < 0.01, "{a:?}");
        }
        let c = corrected(&obs, &bg, &a).unwrap();
        let back = render.to_rgba8();
        let worst = c
            .data
            .iter()
            .zip(&back.data)
            .map(|(p, q)| (*p as i32 - *q as i32).abs())
            .max();
        assert!(worst.unwrap() <= 3, "worst {worst:?}");
        // Without object pixels the appearance stays the identity.
        let none = fit(&render, &bg, &bg).unwrap();
        assert_eq!(none, Appearance::IDENTITY);
        // Quantiles, not a pixel-wise fit: the observation shifted 2 pixels against the render
        // (a start a little off) still gives the gains.
        let mut shifted = bg.clone();
        for y in 0..h {
            for x in 2..w {
                let (i, j) = (4 * (y * w + x) as usize, 4 * (y * w + x - 2) as usize);
                shifted.data[i..i + 4].copy_from_slice(&obs.data[j..j + 4]);
            }
        }
        let a = fit(&render, &bg, &shifted).unwrap();
        for k in 0..3 {
            assert!((a.gain[k] - gain[k]).abs() < 0.1, "{a:?}");
        }
        // An exposure change of the whole image is undone against the background.
        let mut textured = bg.clone();
        for (i, p) in textured.data.chunks_exact_mut(4).enumerate() {
            p[0] = (30 + (i * 7) % 180) as u8;
            p[1] = (50 + (i * 13) % 150) as u8;
            p[2] = (20 + (i * 3) % 200) as u8;
        }
        let mut dark = textured.clone();
        for p in dark.data.chunks_exact_mut(4) {
            for k in 0..3 {
                p[k] = (p[k] as f64 * 0.8 + 6.0).round() as u8;
            }
        }
        let (back, e) = match_background(&dark, &textured).unwrap();
        assert!(
            (e.gain[0] - 0.8).abs() < 0.01 && (e.offset[0] - 6.0 / 255.0).abs() < 0.005,
            "{e:?}"
        );
        assert!(back.mean_l1(&textured).unwrap() < 0.6);
    }
}
