//! The embedded default object: a soup-can look-alike of the YCB 005 can's size, made by this
//! program (`cargo run -p softpose-assets --bin make-default-can` rewrites `assets/soup_can/`).
//!
//! Its label is red over the upper part and cream over the lower part, with a gold medallion and
//! a dark title block at different azimuths, so neither a half turn about the axis nor an
//! end-to-end flip maps the can's look onto itself: yaw is identifiable over the full circle.

use std::f64::consts::TAU;
use std::io::Cursor;

use softpose_core::RgbaImage;

use crate::mesh::Mesh;

/// Radius and height of the YCB 005 tomato soup can, in metres.
pub const RADIUS: f64 = 0.0339;
/// Height of the can along its axis (object +z), in metres; the mesh is centred on the origin.
pub const HEIGHT: f64 = 0.1013;
const SEGMENTS: usize = 48;
const TEX_W: u32 = 512;
const TEX_H: u32 = 256;
/// The side label occupies texture rows v in [0, LABEL_V]; the caps sit below it.
const LABEL_V: f64 = 0.75;

/// File name of the default can's OBJ mesh in `assets/soup_can/`.
pub const OBJ_NAME: &str = "soup_can.obj";
/// File name of its material library (which names the texture).
pub const MTL_NAME: &str = "soup_can.mtl";
/// File name of its label and cap texture.
pub const PNG_NAME: &str = "soup_can.png";

static EMBEDDED_OBJ: &str = include_str!("../../../assets/soup_can/soup_can.obj");
static EMBEDDED_MTL: &str = include_str!("../../../assets/soup_can/soup_can.mtl");
static EMBEDDED_PNG: &[u8] = include_bytes!("../../../assets/soup_can/soup_can.png");

/// The embedded default can (no files needed at run time).
pub fn mesh() -> Mesh {
    let mut reader = Cursor::new(EMBEDDED_OBJ.as_bytes());
    let mesh = crate::obj_load::from_reader(
        &mut reader,
        |_| tobj::load_mtl_buf(&mut Cursor::new(EMBEDDED_MTL.as_bytes())),
        |_| RgbaImage::decode(EMBEDDED_PNG),
    )
    .expect("the embedded default can is valid (checked by tests)");
    Mesh {
        name: "softpose default soup can".into(),
        ..mesh
    }
}

/// UV centre and radius of the two cap discs (top = +z end, bottom = -z end).
fn cap_uv(top: bool) -> ([f64; 2], f64) {
    let r = 0.5 * (1.0 - LABEL_V) * TEX_H as f64 / TEX_W as f64; // square in pixels
    let cv = 0.5 * (1.0 + LABEL_V);
    ([if top { r } else { 3.0 * r }, cv], r * 0.95)
}

/// The OBJ text of the default can.
pub fn obj_text() -> String {
    let (r, h2) = (RADIUS, 0.5 * HEIGHT);
    let mut v = String::new();
    let mut vt = String::new();
    let mut vn = String::new();
    let mut f = String::new();
    let mut n_vertices = 0usize;
    let mut vertex = |p: [f64; 3],
                      uv: [f64; 2],
                      nrm: [f64; 3],
                      v: &mut String,
                      vt: &mut String,
                      vn: &mut String| {
        v.push_str(&format!("v {:.6} {:.6} {:.6}\n", p[0], p[1], p[2]));
        vt.push_str(&format!("vt {:.6} {:.6}\n", uv[0], 1.0 - uv[1]));
        vn.push_str(&format!("vn {:.6} {:.6} {:.6}\n", nrm[0], nrm[1], nrm[2]));
        n_vertices += 1;
        n_vertices
    };
    // Side: a column of two vertices per segment boundary, the seam duplicated for UVs.
    let mut side = vec![];
    for i in 0..=SEGMENTS {
        let t = TAU * i as f64 / SEGMENTS as f64;
        let (c, s) = (t.cos(), t.sin());
        let u = i as f64 / SEGMENTS as f64;
        let top = vertex(
            [r * c, r * s, h2],
            [u, 0.0],
            [c, s, 0.0],
            &mut v,
            &mut vt,
            &mut vn,
        );
        let bot = vertex(
            [r * c, r * s, -h2],
            [u, LABEL_V],
            [c, s, 0.0],
            &mut v,
            &mut vt,
            &mut vn,
        );
        side.push((top, bot));
    }
    for i in 0..SEGMENTS {
        let (t0, b0) = side[i];
        let (t1, b1) = side[i + 1];
        f.push_str(&format!("f {t0}/{t0}/{t0} {b0}/{b0}/{b0} {b1}/{b1}/{b1}\n"));
        f.push_str(&format!("f {t0}/{t0}/{t0} {b1}/{b1}/{b1} {t1}/{t1}/{t1}\n"));
    }
    for top in [true, false] {
        let (z, nz) = if top { (h2, 1.0) } else { (-h2, -1.0) };
        let (cuv, ruv) = cap_uv(top);
        let centre = vertex([0.0, 0.0, z], cuv, [0.0, 0.0, nz], &mut v, &mut vt, &mut vn);
        let ring: Vec<usize> = (0..SEGMENTS)
            .map(|i| {
                let t = TAU * i as f64 / SEGMENTS as f64;
                let (c, s) = (t.cos(), t.sin());
                let uv = [
                    cuv[0] + ruv * c,
                    cuv[1] - ruv * s * TEX_W as f64 / TEX_H as f64,
                ];
                vertex(
                    [r * c, r * s, z],
                    uv,
                    [0.0, 0.0, nz],
                    &mut v,
                    &mut vt,
                    &mut vn,
                )
            })
            .collect();
        for i in 0..SEGMENTS {
            let (a, b) = (ring[i], ring[(i + 1) % SEGMENTS]);
            let (a, b) = if top { (a, b) } else { (b, a) };
            f.push_str(&format!(
                "f {centre}/{centre}/{centre} {a}/{a}/{a} {b}/{b}/{b}\n"
            ));
        }
    }
    format!(
        "# softpose default soup can: radius {RADIUS} m, height {HEIGHT} m, axis +z, centred.\n\
         # Generated by `cargo run -p softpose-assets --bin make-default-can`.\n\
         mtllib {MTL_NAME}\no soup_can\n{v}{vt}{vn}usemtl label\ns 1\n{f}"
    )
}

/// The MTL text of the default can: one white material, `label`, textured with [`PNG_NAME`].
pub fn mtl_text() -> String {
    format!(
        "# softpose default soup can\nnewmtl label\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\nmap_Kd {PNG_NAME}\n"
    )
}

/// The label and cap texture.
pub fn texture() -> RgbaImage {
    let red = [186u8, 28, 30];
    let cream = [236u8, 228, 212];
    let gold = [214u8, 168, 56];
    let ink = [40u8, 30, 34];
    let rim = [170u8, 170, 175];
    let lid_top = [200u8, 200, 205];
    let lid_bottom = [120u8, 122, 128];
    let mut img = RgbaImage::filled(TEX_W, TEX_H, [0, 0, 0, 255]);
    for y in 0..TEX_H {
        for x in 0..TEX_W {
            let u = (x as f64 + 0.5) / TEX_W as f64;
            let v = (y as f64 + 0.5) / TEX_H as f64;
            let c = if v < LABEL_V {
                let t = v / LABEL_V; // 0 at the top end, 1 at the bottom end
                // Medallion on the seam between red and cream, at azimuth 0.25 turn.
                let dx = (u - 0.25) * TAU * RADIUS;
                let dy = (t - 0.52) * HEIGHT;
                if !(0.05..=0.95).contains(&t) {
                    rim
                } else if dx.hypot(dy) < 0.011 {
                    gold
                } else if (0.55..0.85).contains(&u)
                    && (0.16..0.36).contains(&t)
                    && ((u * 60.0) as u32 % 3 != 2)
                {
                    ink
                } else if t < 0.5 {
                    red
                } else if (0.5..0.53).contains(&t) {
                    cream
                } else if (0.80..0.86).contains(&t) && u > 0.4 {
                    red
                } else {
                    cream
                }
            } else {
                let mut out = [0u8, 0, 0];
                for top in [true, false] {
                    let (cuv, r) = cap_uv(top);
                    let du = (u - cuv[0]) / r;
                    let dv = (v - cuv[1]) / r * TEX_H as f64 / TEX_W as f64;
                    let d = du.hypot(dv);
                    if d < 1.05 {
                        let base = if top { lid_top } else { lid_bottom };
                        let ring = (0.72..0.80).contains(&d) || d > 0.93;
                        // A notch on the top lid marks its orientation too.
                        let notch = top && du > 0.2 && du < 0.5 && dv.abs() < 0.08;
                        out = if ring || notch {
                            base.map(|c| c - 40)
                        } else {
                            base
                        };
                    }
                }
                out
            };
            let i = 4 * (y * TEX_W + x) as usize;
            img.data[i..i + 3].copy_from_slice(&c);
        }
    }
    img
}

/// PNG bytes of [`texture`].
pub fn texture_png() -> Vec<u8> {
    let img = texture();
    let mut out = Vec::new();
    image::RgbaImage::from_raw(img.width, img.height, img.data)
        .expect("buffer matches size")
        .write_to(&mut Cursor::new(&mut out), image::ImageFormat::Png)
        .expect("PNG encoding into memory");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn committed_asset_matches_its_generator() {
        assert_eq!(EMBEDDED_OBJ, obj_text(), "rerun make-default-can");
        assert_eq!(EMBEDDED_MTL, mtl_text(), "rerun make-default-can");
        assert_eq!(RgbaImage::decode(EMBEDDED_PNG).unwrap(), texture());
    }

    #[test]
    fn embedded_can_has_the_ycb_size() {
        let m = mesh();
        m.validate().unwrap();
        let (lo, hi) = m.bounds();
        assert!(((hi[2] - lo[2]) as f64 - HEIGHT).abs() < 1e-5);
        assert!(((hi[0] - lo[0]) as f64 - 2.0 * RADIUS).abs() < 1e-5);
        assert_eq!(m.triangles.len(), 4 * SEGMENTS);
        let total = EMBEDDED_OBJ.len() + EMBEDDED_MTL.len() + EMBEDDED_PNG.len();
        assert!(total < 1_000_000, "default asset is {total} bytes");
    }

    #[test]
    fn label_is_not_symmetric_under_half_turn_or_flip() {
        let t = texture();
        let label_rows = (LABEL_V * TEX_H as f64) as u32;
        let (mut half_turn, mut flip) = (0u64, 0u64);
        for y in 0..label_rows {
            for x in 0..TEX_W {
                let a = t.pixel(x, y);
                let b = t.pixel((x + TEX_W / 2) % TEX_W, y);
                let c = t.pixel(x, label_rows - 1 - y);
                half_turn += (0..3).map(|k| a[k].abs_diff(b[k]) as u64).sum::<u64>();
                flip += (0..3).map(|k| a[k].abs_diff(c[k]) as u64).sum::<u64>();
            }
        }
        let n = (label_rows * TEX_W * 3) as f64;
        assert!(
            half_turn as f64 / n > 5.0,
            "half-turn difference {}",
            half_turn as f64 / n
        );
        assert!(
            flip as f64 / n > 20.0,
            "flip difference {}",
            flip as f64 / n
        );
    }
}
