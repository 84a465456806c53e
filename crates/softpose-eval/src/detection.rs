//! Whether an answer shows the object at all. Samplers always return a pose; an image with no
//! can in it (an all-black frame, the empty bin, a camera that misses the bin, a mesh placed far
//! away) still has a best state. The answer counts as found when its render explains a share of
//! the observation's difference from the empty scene: `explained = 1 - L(answer) / L(empty)`,
//! both meanL1 against the same observation at the same size.

/// Default share of the empty scene's meanL1 that the answer must explain.
pub const DEFAULT_MIN_EXPLAINED: f64 = 0.2;

/// The verdict on one answer.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Detection {
    /// meanL1 of the answer's render against the observation.
    pub answer_mean_l1: f64,
    /// meanL1 of the empty scene against the same observation.
    pub empty_mean_l1: f64,
    /// `1 - answer / empty` (negative infinity when the empty scene already matches exactly).
    pub explained: f64,
    pub min_explained: f64,
    pub found: bool,
}

impl Detection {
    pub fn new(answer_mean_l1: f64, empty_mean_l1: f64, min_explained: f64) -> Detection {
        let explained = if empty_mean_l1 > 0.0 && answer_mean_l1.is_finite() {
            1.0 - answer_mean_l1 / empty_mean_l1
        } else {
            f64::NEG_INFINITY
        };
        Detection {
            answer_mean_l1,
            empty_mean_l1,
            explained,
            min_explained,
            found: explained >= min_explained,
        }
    }

    /// Why the answer does not count, in words (for an error message).
    pub fn reason(&self) -> String {
        format!(
            "the best pose explains {} of the image's difference from the empty scene (meanL1 \
             {:.3} at the answer, {:.3} for the empty scene), under the {:.0} % an object in view \
             explains",
            if self.explained.is_finite() {
                format!("{:.0} %", 100.0 * self.explained.max(-9.99))
            } else {
                "none".into()
            },
            self.answer_mean_l1,
            self.empty_mean_l1,
            100.0 * self.min_explained
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn found_only_when_the_answer_explains_enough() {
        let d = Detection::new(0.9, 2.0, 0.2);
        assert!(d.found && (d.explained - 0.55).abs() < 1e-12);
        // An answer worse than the empty scene, one barely better, and an empty scene that
        // already matches the image (a camera that sees no object).
        assert!(!Detection::new(2.1, 2.0, 0.2).found);
        assert!(!Detection::new(1.7, 2.0, 0.2).found);
        let none = Detection::new(0.3, 0.0, 0.2);
        assert!(!none.found && none.explained == f64::NEG_INFINITY);
        assert!(none.reason().contains("none"));
        assert!(!Detection::new(f64::NAN, 2.0, 0.2).found);
    }
}
