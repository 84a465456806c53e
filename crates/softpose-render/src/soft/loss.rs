//! The pixel loss, the host's half of `shaders/soft_loss.wgsl`: the write-up's meanL1 on the
//! 0-255 scale over RGB is the sum over pixels of `scale * |c - o|_1`, `scale = 255 / (3 N)`.
//! The GPU pass, the forward-only loss and the f64 reference all take the scale from here.

/// The factor that turns a sum of per-channel absolute differences in [0, 1] over a
/// `width` x `height` image into meanL1 on the 0-255 scale.
pub fn scale(width: u32, height: u32) -> f64 {
    255.0 / (3.0 * width as f64 * height as f64)
}

/// One pixel's unscaled L1 over RGB: `c` rendered in [0, 1], `o` an 8-bit observed pixel.
pub fn pixel_l1(c: &[f32], o: &[u8]) -> f64 {
    (0..3)
        .map(|k| (c[k] as f64 - o[k] as f64 / 255.0).abs())
        .sum()
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_uniform_error_of_one_level_is_a_mean_l1_of_one() {
        let (w, h) = (7u32, 5u32);
        let sum: f64 = (0..w * h)
            .map(|_| super::pixel_l1(&[11.0 / 255.0; 3], &[10, 12, 10]))
            .sum();
        assert!((sum * super::scale(w, h) - 1.0).abs() < 1e-5);
    }
}
