// The pixel loss, apart from the rasteriser: the write-up's meanL1 is the sum over pixels of
// loss_scale * |c - o|_1 over RGB (loss_scale = 255 / (3 N), N pixels: soft::loss on the host).
// A likelihood that changes the per-pixel term changes this file and soft/loss.rs only.

struct PixelLoss {
    value: f32,
    // d value / d c.
    grad: vec3<f32>,
}

// c: the rendered colour, o: the observed one, both in [0, 1].
fn pixel_loss(c: vec3<f32>, o: vec3<f32>) -> PixelLoss {
    let diff = c - o;
    var out: PixelLoss;
    out.value = params.loss_scale * (abs(diff.x) + abs(diff.y) + abs(diff.z));
    out.grad = params.loss_scale * sign(diff);
    return out;
}
