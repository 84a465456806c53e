//! Whether an answer shows the object at all. Samplers always return a pose; an image with no
//! can in it (an all-black frame, the empty bin, a camera that misses the bin, a mesh placed far
//! away) still has a best state. The answer counts as found when, over the pixels its render
//! covers (the footprint),
//! - the observation differs from the empty scene far more than it does elsewhere (`contrast`,
//!   the mean difference inside over the mean outside: sensor noise and exposure changes are
//!   everywhere, an object only where it is), and
//! - the answer explains that difference better than the empty scene does (`explained = 1 -
//!   L(answer) / L(empty)`, both mean absolute differences over the footprint).
//!
//! Measured on the foreign set (tests/data/foreign): contrast 12-174 and explained 0.18-0.71 for
//! the 31 answers given; the empty bin and an all-black frame give a contrast near 1.

use softpose_core::RgbaImage;

use crate::{Error, Result};

/// Default share of the empty scene's difference over the footprint the answer must explain.
pub const DEFAULT_MIN_EXPLAINED: f64 = 0.1;
/// Default least ratio of the observation's difference from the empty scene inside the
/// footprint to the one outside it.
pub const DEFAULT_MIN_CONTRAST: f64 = 3.0;
/// Fewer footprint pixels than this: the object is not in view.
pub const MIN_FOOTPRINT: usize = 20;

/// The verdict on one answer.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Detection {
    /// Pixels the answer's render covers.
    pub footprint: usize,
    /// Mean absolute difference (0-255) over the footprint: the answer's render against the
    /// observation, and the empty scene against it.
    pub answer_l1: f64,
    /// The empty scene against the observation over the footprint (0-255).
    pub empty_l1: f64,
    /// The empty scene against the observation outside the footprint.
    pub outside_l1: f64,
    /// `empty_l1 / outside_l1`.
    pub contrast: f64,
    /// `1 - answer / empty` (negative infinity when the footprint is too small or the empty
    /// scene already matches it exactly).
    pub explained: f64,
    /// The least `explained` this verdict asked for (the `min_explained` given to
    /// [`Detection::new`]).
    pub min_explained: f64,
    /// Whether the answer counts as found: `explained` at least `min_explained` and `contrast` at
    /// least [`DEFAULT_MIN_CONTRAST`].
    pub found: bool,
}

impl Detection {
    /// `render`, `footprint` (one flag per pixel), `background` and `observed` at one size.
    pub fn new(
        render: &RgbaImage,
        footprint: &[bool],
        background: &RgbaImage,
        observed: &RgbaImage,
        min_explained: f64,
    ) -> Result<Detection> {
        let n = (render.width * render.height) as usize;
        for (what, img) in [("background", background), ("observation", observed)] {
            if (img.width, img.height) != (render.width, render.height) {
                return Err(Error::SizeMismatch(format!(
                    "detection: the {what} is {}x{}, the render {}x{}",
                    img.width, img.height, render.width, render.height
                )));
            }
        }
        if footprint.len() != n {
            return Err(Error::Usage(format!(
                "detection: {} footprint flags for {n} pixels",
                footprint.len()
            )));
        }
        let (mut pixels, mut ans, mut emp, mut out) = (0usize, 0u64, 0u64, 0u64);
        for i in 0..n {
            for k in 0..3 {
                let o = observed.data[4 * i + k];
                let e = background.data[4 * i + k].abs_diff(o) as u64;
                if footprint[i] {
                    ans += render.data[4 * i + k].abs_diff(o) as u64;
                    emp += e;
                } else {
                    out += e;
                }
            }
            pixels += footprint[i] as usize;
        }
        let per = |s: u64, px: usize| s as f64 / (3 * px.max(1)) as f64;
        let (answer_l1, empty_l1) = (per(ans, pixels), per(emp, pixels));
        let outside_l1 = per(out, n - pixels);
        // Half a grey level: an exact match outside does not make any difference "contrast".
        let contrast = empty_l1 / outside_l1.max(0.5);
        let explained = if pixels >= MIN_FOOTPRINT && empty_l1 > 0.0 {
            1.0 - answer_l1 / empty_l1
        } else {
            f64::NEG_INFINITY
        };
        Ok(Detection {
            footprint: pixels,
            answer_l1,
            empty_l1,
            outside_l1,
            contrast,
            explained,
            min_explained,
            found: explained >= min_explained && contrast >= DEFAULT_MIN_CONTRAST,
        })
    }

    /// What was not found: the object itself (nothing stands out from the empty scene where
    /// the answer looks), or a pose that explains an object that is there.
    pub fn headline(&self) -> &'static str {
        if self.footprint < MIN_FOOTPRINT || self.contrast < DEFAULT_MIN_CONTRAST {
            "no object found"
        } else {
            "no pose found that explains the object"
        }
    }

    /// Why the answer does not count, in words (for an error message).
    pub fn reason(&self) -> String {
        if self.footprint < MIN_FOOTPRINT {
            return format!(
                "the best pose shows the object on {} pixels: it is not in view",
                self.footprint
            );
        }
        if self.contrast < DEFAULT_MIN_CONTRAST {
            return format!(
                "where the best pose puts the object ({} pixels) the image differs from the \
                 empty scene by {:.1} on average, about as much as elsewhere ({:.1}): nothing \
                 stands out there",
                self.footprint, self.empty_l1, self.outside_l1
            );
        }
        format!(
            "over the {} pixels the best pose covers, it explains {} of the image's difference \
             from the empty scene (mean difference {:.1} at the answer, {:.1} for the empty \
             scene), under the {:.0} % an object in view explains; the chains probably ended in a \
             wrong mode (more chains, another start)",
            self.footprint,
            if self.explained.is_finite() {
                format!("{:.0} %", 100.0 * self.explained.max(-9.99))
            } else {
                "none".into()
            },
            self.answer_l1,
            self.empty_l1,
            100.0 * self.min_explained
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn img(w: u32, h: u32, f: impl Fn(u32, u32) -> u8) -> RgbaImage {
        let mut data = vec![];
        for y in 0..h {
            for x in 0..w {
                let v = f(x, y);
                data.extend([v, v, v, 255]);
            }
        }
        RgbaImage::new(w, h, data).unwrap()
    }

    #[test]
    fn found_only_when_the_answer_explains_its_footprint() {
        let (w, h) = (20, 10);
        let inside = |x: u32, y: u32| (5..15).contains(&x) && (2..8).contains(&y);
        let fp: Vec<bool> = (0..h)
            .flat_map(|y| (0..w).map(move |x| inside(x, y)))
            .collect();
        let bg = img(w, h, |_, _| 100);
        let render = img(w, h, |x, y| if inside(x, y) { 200 } else { 100 });
        // The object where the answer puts it (with noise elsewhere): found.
        let obs = img(w, h, |x, y| {
            if inside(x, y) {
                190
            } else {
                100 + (x % 3) as u8 * 9
            }
        });
        let d = Detection::new(&render, &fp, &bg, &obs, 0.3).unwrap();
        assert!(
            d.found && (d.explained - (1.0 - 10.0 / 90.0)).abs() < 1e-9,
            "{d:?}"
        );
        assert!(d.contrast > 10.0 && d.outside_l1 > 7.0, "{d:?}");
        // The same object, but the answer explains little of it.
        let poor = img(w, h, |x, y| if inside(x, y) { 120 } else { 100 });
        let d = Detection::new(&poor, &fp, &bg, &obs, 0.3).unwrap();
        assert!(!d.found && d.headline().contains("no pose found"), "{d:?}");
        // An exposure change over the whole image: large differences everywhere, no contrast.
        let bright = img(w, h, |_, _| 190);
        let d = Detection::new(&render, &fp, &bg, &bright, 0.3).unwrap();
        assert!(
            !d.found && d.contrast < 1.5 && d.reason().contains("stands out"),
            "{d:?}"
        );
        // The empty bin and a black frame: not found.
        let d = Detection::new(&render, &fp, &bg, &bg, 0.3).unwrap();
        assert!(!d.found && d.explained == f64::NEG_INFINITY);
        assert_eq!(d.headline(), "no object found");
        let black = img(w, h, |_, _| 0);
        let d = Detection::new(&render, &fp, &bg, &black, 0.3).unwrap();
        assert!(!d.found && d.contrast < 1.5, "{d:?}");
        // Nothing in view.
        let d = Detection::new(&bg, &vec![false; (w * h) as usize], &bg, &obs, 0.3).unwrap();
        assert!(!d.found && d.reason().contains("not in view"));
        assert!(Detection::new(&render, &fp[1..], &bg, &obs, 0.3).is_err());
    }
}
