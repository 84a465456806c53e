//! Every WGSL pipeline validates with naga (no GPU needed), and every file in `shaders/` is used.

use std::collections::BTreeSet;
use std::path::PathBuf;

use softpose_render::shaders::ALL;

fn shader_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shaders")
}

#[test]
fn every_pipeline_validates_with_naga() {
    for (name, _, src) in ALL {
        let module = naga::front::wgsl::parse_str(src)
            .unwrap_or_else(|e| panic!("{}", e.emit_to_string_with_path(src, name)));
        naga::valid::Validator::new(
            naga::valid::ValidationFlags::all(),
            naga::valid::Capabilities::empty(),
        )
        .validate(&module)
        .unwrap_or_else(|e| panic!("{}", e.emit_to_string_with_path(src, name)));
    }
}

#[test]
fn every_shader_file_is_embedded_and_current() {
    let mut on_disk = BTreeSet::new();
    for entry in std::fs::read_dir(shader_dir()).unwrap() {
        let name = entry.unwrap().file_name().into_string().unwrap();
        if name.ends_with(".wgsl") {
            on_disk.insert(name);
        }
    }
    let used: BTreeSet<String> = ALL
        .iter()
        .flat_map(|(_, files, _)| files.iter().map(|f| f.to_string()))
        .collect();
    assert_eq!(
        on_disk, used,
        "every file in shaders/ belongs to a pipeline"
    );
    for (name, files, src) in ALL {
        let joined: String = files
            .iter()
            .map(|f| std::fs::read_to_string(shader_dir().join(f)).unwrap())
            .collect();
        assert_eq!(&joined, src, "{name} is stale: rebuild");
    }
}
