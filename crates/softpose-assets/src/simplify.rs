//! Level of detail by vertex clustering (Rossignac and Borrel 1993): vertices that fall in the
//! same cubic cell merge into one, triangles whose corners share a cell vanish. Clusters are keyed
//! on position *and* texture coordinates, so texture seams stay seams; all vertices of a cell get
//! the same position (the cell's mean), so a seam never opens a crack.

use std::collections::HashMap;

use crate::Mesh;

/// UV cell used in the cluster key: vertices further apart than this in texture space stay apart.
const UV_CELL: f32 = 0.125;

/// The mesh with vertices clustered on a grid of `cell` (metres, mesh units).
pub fn cluster_vertices(mesh: &Mesh, cell: f32) -> Mesh {
    assert!(cell > 0.0 && cell.is_finite(), "cell must be positive");
    let pcell = |p: [f32; 3]| p.map(|x| (x / cell).floor() as i32);
    let uvcell = |t: [f32; 2]| t.map(|x| (x / UV_CELL).floor() as i32);

    // Position cells: the mean of every vertex in them.
    let mut cell_sum: HashMap<[i32; 3], ([f64; 3], f64)> = HashMap::new();
    for &p in &mesh.positions {
        let e = cell_sum.entry(pcell(p)).or_insert(([0.0; 3], 0.0));
        for k in 0..3 {
            e.0[k] += p[k] as f64;
        }
        e.1 += 1.0;
    }
    // Output vertices: one per (position cell, uv cell), in first-seen order (deterministic).
    let mut key_index: HashMap<([i32; 3], [i32; 2]), u32> = HashMap::new();
    let mut remap = Vec::with_capacity(mesh.positions.len());
    let mut sums: Vec<([f64; 3], [f64; 2], f64)> = Vec::new();
    let mut out_cell: Vec<[i32; 3]> = Vec::new();
    for (i, &p) in mesh.positions.iter().enumerate() {
        let key = (pcell(p), uvcell(mesh.uvs[i]));
        let idx = *key_index.entry(key).or_insert_with(|| {
            sums.push(([0.0; 3], [0.0; 2], 0.0));
            out_cell.push(key.0);
            (sums.len() - 1) as u32
        });
        let s = &mut sums[idx as usize];
        let n = mesh.normals[i];
        for k in 0..3 {
            s.0[k] += n[k] as f64;
        }
        for k in 0..2 {
            s.1[k] += mesh.uvs[i][k] as f64;
        }
        s.2 += 1.0;
        remap.push(idx);
    }
    let mut out = Mesh {
        name: format!("{} (clustered {:.1} mm)", mesh.name, cell * 1000.0),
        ..Mesh::empty("")
    };
    out.texture = mesh.texture.clone();
    out.base_color = mesh.base_color;
    for (i, (nsum, uvsum, count)) in sums.iter().enumerate() {
        let (psum, pcount) = cell_sum[&out_cell[i]];
        out.positions.push(psum.map(|x| (x / pcount) as f32));
        let len = (nsum[0] * nsum[0] + nsum[1] * nsum[1] + nsum[2] * nsum[2]).sqrt();
        out.normals.push(if len > 1e-12 {
            nsum.map(|x| (x / len) as f32)
        } else {
            [0.0, 0.0, 1.0]
        });
        out.uvs.push(uvsum.map(|x| (x / count) as f32));
    }
    let mut seen = std::collections::HashSet::new();
    for t in &mesh.triangles {
        let r = t.map(|v| remap[v as usize]);
        let c = r.map(|v| out_cell[v as usize]);
        if c[0] == c[1] || c[1] == c[2] || c[0] == c[2] {
            continue;
        }
        // One triangle per set of corners, whatever its winding.
        let mut key = r;
        key.sort_unstable();
        if seen.insert(key) {
            out.triangles.push(r);
        }
    }
    out
}

/// The mesh clustered with the smallest cell (growing by 12 % steps from 1/400 of the bounding
/// box diagonal) that leaves at most `max_triangles`; the mesh itself if it already has no more.
/// Returns the cell used (0 when unchanged).
pub fn simplify_to(mesh: &Mesh, max_triangles: usize) -> (Mesh, f32) {
    if mesh.triangles.len() <= max_triangles || mesh.positions.is_empty() {
        return (mesh.clone(), 0.0);
    }
    let (lo, hi) = mesh.bounds();
    let diag = ((hi[0] - lo[0]).powi(2) + (hi[1] - lo[1]).powi(2) + (hi[2] - lo[2]).powi(2)).sqrt();
    let mut cell = (diag / 400.0).max(f32::EPSILON);
    // Geometry only while searching: each clustering would otherwise copy the texture (the
    // YCB can's is 4096x4096, 64 MB; 30 copies took 2.7 s).
    let bare = Mesh {
        name: mesh.name.clone(),
        positions: mesh.positions.clone(),
        normals: mesh.normals.clone(),
        uvs: mesh.uvs.clone(),
        triangles: mesh.triangles.clone(),
        ..Mesh::empty("")
    };
    loop {
        let mut m = cluster_vertices(&bare, cell);
        if m.triangles.len() <= max_triangles || cell > diag {
            m.texture = mesh.texture.clone();
            m.base_color = mesh.base_color;
            return (m, cell);
        }
        cell *= 1.12;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clustering_keeps_a_coarse_mesh_and_shrinks_a_fine_one() {
        let can = crate::default_can::mesh();
        // Cells far below the edge length change nothing but the name.
        let same = cluster_vertices(&can, 1e-5);
        assert_eq!(same.triangles.len(), can.triangles.len());
        // A cell a third of the can's radius removes most triangles, keeps a closed-looking
        // shape within the cell of the original bounds.
        let coarse = cluster_vertices(&can, 0.012);
        assert!(
            coarse.triangles.len() < can.triangles.len() / 2,
            "{}",
            coarse.triangles.len()
        );
        assert!(coarse.validate().is_ok());
        let (lo0, hi0) = can.bounds();
        let (lo1, hi1) = coarse.bounds();
        for k in 0..3 {
            assert!((lo0[k] - lo1[k]).abs() < 0.012 && (hi0[k] - hi1[k]).abs() < 0.012);
        }
        let (limited, cell) = simplify_to(&can, 100);
        assert!(limited.triangles.len() <= 100 && cell > 0.0);
        let (unchanged, cell) = simplify_to(&can, 10_000);
        assert_eq!(
            (unchanged.triangles.len(), cell),
            (can.triangles.len(), 0.0)
        );
    }
}
