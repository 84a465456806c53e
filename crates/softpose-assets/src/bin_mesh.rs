//! The bin as a textured mesh for the raster camera: floor top, inner wall faces and wall tops.

use softpose_core::RgbaImage;
use softpose_core::config::BinConfig;

use crate::mesh::Mesh;

/// A 2x1 texture holds the floor (left texel) and wall (right texel) colours; vertices sample
/// texel centres so filtering returns the exact colours.
pub fn bin_mesh(bin: &BinConfig) -> Mesh {
    let to_u8 = |c: [f64; 3]| {
        let m = c.map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8);
        [m[0], m[1], m[2], 255]
    };
    let mut data = to_u8(bin.floor_color).to_vec();
    data.extend(to_u8(bin.wall_color));
    let texture = RgbaImage::new(2, 1, data).expect("2x1 RGBA");
    let mut m = Mesh {
        texture,
        ..Mesh::empty("bin")
    };
    let (hx, hy) = (bin.inner_half_x as f32, bin.inner_half_y as f32);
    let (z0, z1) = (
        bin.floor_top as f32,
        (bin.floor_top + bin.wall_height) as f32,
    );
    let t = bin.wall_thickness as f32;
    let floor_uv = [0.25, 0.5];
    let wall_uv = [0.75, 0.5];
    let mut quad = |corners: [[f32; 3]; 4], normal: [f32; 3], uv: [f32; 2]| {
        let base = m.positions.len() as u32;
        for c in corners {
            m.positions.push(c);
            m.normals.push(normal);
            m.uvs.push(uv);
        }
        m.triangles.push([base, base + 1, base + 2]);
        m.triangles.push([base, base + 2, base + 3]);
    };
    quad(
        [[-hx, -hy, z0], [hx, -hy, z0], [hx, hy, z0], [-hx, hy, z0]],
        [0.0, 0.0, 1.0],
        floor_uv,
    );
    // Inner faces, normals pointing into the bin.
    quad(
        [[hx, -hy, z0], [hx, -hy, z1], [hx, hy, z1], [hx, hy, z0]],
        [-1.0, 0.0, 0.0],
        wall_uv,
    );
    quad(
        [[-hx, hy, z0], [-hx, hy, z1], [-hx, -hy, z1], [-hx, -hy, z0]],
        [1.0, 0.0, 0.0],
        wall_uv,
    );
    quad(
        [[-hx, hy, z0], [hx, hy, z0], [hx, hy, z1], [-hx, hy, z1]],
        [0.0, -1.0, 0.0],
        wall_uv,
    );
    quad(
        [[hx, -hy, z0], [-hx, -hy, z0], [-hx, -hy, z1], [hx, -hy, z1]],
        [0.0, 1.0, 0.0],
        wall_uv,
    );
    // Wall tops (rims).
    let (ox, oy) = (hx + t, hy + t);
    quad(
        [[hx, -oy, z1], [ox, -oy, z1], [ox, oy, z1], [hx, oy, z1]],
        [0.0, 0.0, 1.0],
        wall_uv,
    );
    quad(
        [[-ox, -oy, z1], [-hx, -oy, z1], [-hx, oy, z1], [-ox, oy, z1]],
        [0.0, 0.0, 1.0],
        wall_uv,
    );
    quad(
        [[-hx, hy, z1], [hx, hy, z1], [hx, oy, z1], [-hx, oy, z1]],
        [0.0, 0.0, 1.0],
        wall_uv,
    );
    quad(
        [[-hx, -oy, z1], [hx, -oy, z1], [hx, -hy, z1], [-hx, -hy, z1]],
        [0.0, 0.0, 1.0],
        wall_uv,
    );
    m
}
