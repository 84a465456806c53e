//! Mesh loading: the default can written as OBJ+MTL+PNG and read back, the YCB glTF, and the
//! errors for missing or broken files.

use std::path::{Path, PathBuf};

use softpose_assets::{Mesh, default_can};

fn write_default_can(dir: &Path) -> PathBuf {
    std::fs::write(dir.join(default_can::OBJ_NAME), default_can::obj_text()).unwrap();
    std::fs::write(dir.join(default_can::MTL_NAME), default_can::mtl_text()).unwrap();
    std::fs::write(dir.join(default_can::PNG_NAME), default_can::texture_png()).unwrap();
    dir.join(default_can::OBJ_NAME)
}

fn ycb_gltf() -> Option<PathBuf> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/ycb/ycb/meshes/005_tomato_soup_can_textured.gltf");
    if p.exists() {
        Some(p)
    } else {
        assert!(
            std::env::var_os("SOFTPOSE_REQUIRE_YCB").is_none(),
            "SOFTPOSE_REQUIRE_YCB is set (as CI sets it) but the YCB mesh in ../shared is missing"
        );
        eprintln!(
            "skipping: YCB mesh not found at {} (../shared/ycb is optional)",
            p.display()
        );
        None
    }
}

#[test]
fn obj_file_loads_like_the_embedded_can() {
    let dir = tempfile::tempdir().unwrap();
    let m = Mesh::load(&write_default_can(dir.path())).unwrap();
    let e = default_can::mesh();
    assert_eq!(m.positions, e.positions);
    assert_eq!(m.triangles, e.triangles);
    assert_eq!(m.texture, e.texture);
}

#[test]
fn ycb_gltf_loads_with_its_png_texture() {
    let Some(p) = ycb_gltf() else { return };
    let m = Mesh::load(&p).unwrap();
    assert_eq!(
        m.triangles.len(),
        16_384,
        "the YCB can has 16,384 triangles"
    );
    assert_eq!((m.texture.width, m.texture.height), (4096, 4096));
    let (lo, hi) = m.bounds();
    let ext: Vec<f32> = (0..3).map(|k| hi[k] - lo[k]).collect();
    // About 0.068 m across and 0.10 m long, the can's length along mesh +y.
    assert!((ext[1] - 0.1019).abs() < 0.003, "extent {ext:?}");
    assert!((ext[0] - 0.068).abs() < 0.003, "extent {ext:?}");
}

#[test]
fn malformed_and_incomplete_meshes_give_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let obj = write_default_can(d);

    let bad = d.join("garbage.obj");
    std::fs::write(&bad, "v 1 2\nf 1 2 9\n").unwrap();
    let e = Mesh::load(&bad).unwrap_err().to_string();
    assert!(e.contains("garbage.obj"), "{e}");

    std::fs::remove_file(d.join(default_can::PNG_NAME)).unwrap();
    let e = Mesh::load(&obj).unwrap_err().to_string();
    assert!(e.contains("texture") && e.contains("soup_can.png"), "{e}");

    let no_uv = d.join("no_uv.obj");
    std::fs::write(
        &no_uv,
        "mtllib soup_can.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl label\nf 1 2 3\n",
    )
    .unwrap();
    let e = Mesh::load(&no_uv).unwrap_err().to_string();
    assert!(e.contains("texture coordinates"), "{e}");

    let gl = d.join("broken.gltf");
    std::fs::write(&gl, "{ not json").unwrap();
    let e = Mesh::load(&gl).unwrap_err().to_string();
    assert!(e.contains("broken.gltf") && e.contains("glTF"), "{e}");

    let e = Mesh::load(&d.join("can.stl")).unwrap_err().to_string();
    assert!(e.contains("glTF") && e.contains("OBJ"), "{e}");
    let e = Mesh::load(&d.join("absent.obj")).unwrap_err().to_string();
    assert!(e.contains("absent.obj"), "{e}");
}
