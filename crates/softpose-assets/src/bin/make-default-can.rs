//! Writes the default can asset (OBJ, MTL, PNG) into `assets/soup_can/` or the folder given.
use std::path::PathBuf;

use softpose_assets::default_can;

fn main() {
    let dir = std::env::args()
        .nth(1)
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../assets/soup_can"));
    let write = |name: &str, bytes: &[u8]| {
        let p = dir.join(name);
        if let Err(e) = std::fs::write(&p, bytes) {
            eprintln!("error: cannot write {}: {e}", p.display());
            std::process::exit(1);
        }
        println!("wrote {} ({} bytes)", p.display(), bytes.len());
    };
    if let Err(e) = std::fs::create_dir_all(&dir) {
        eprintln!("error: cannot create {}: {e}", dir.display());
        std::process::exit(1);
    }
    write(default_can::OBJ_NAME, default_can::obj_text().as_bytes());
    write(default_can::MTL_NAME, default_can::mtl_text().as_bytes());
    write(default_can::PNG_NAME, &default_can::texture_png());
}
