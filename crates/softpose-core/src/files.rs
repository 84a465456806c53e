//! Reading the files a user names: only regular files (a named pipe would block forever,
//! `/dev/zero` never ends), and only up to a size limit per kind of file.

use std::io::Read as _;
use std::path::Path;

use crate::{Error, Result};

/// Most bytes of a scene configuration or camera file.
pub const MAX_TEXT_BYTES: u64 = 16 << 20;
/// Most bytes of an image file.
pub const MAX_IMAGE_BYTES: u64 = 512 << 20;

fn refuse(path: &Path, msg: String) -> Error {
    Error::Unreadable(format!("cannot read {}: {msg}", path.display()))
}

/// The bytes of the regular file `path`, at most `max` of them.
pub fn read_capped(path: &Path, max: u64) -> Result<Vec<u8>> {
    let meta = std::fs::metadata(path).map_err(|source| Error::Read {
        path: path.to_owned(),
        source,
    })?;
    if !meta.is_file() {
        return Err(refuse(
            path,
            "not a regular file (a folder, pipe or device); give the path of a file".into(),
        ));
    }
    if meta.len() > max {
        return Err(refuse(
            path,
            format!(
                "{} bytes, more than the {max} this file may have",
                meta.len()
            ),
        ));
    }
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    std::fs::File::open(path)
        .and_then(|f| f.take(max + 1).read_to_end(&mut bytes))
        .map_err(|source| Error::Read {
            path: path.to_owned(),
            source,
        })?;
    if bytes.len() as u64 > max {
        return Err(refuse(path, format!("grew past {max} bytes while read")));
    }
    Ok(bytes)
}

/// [`read_capped`] as UTF-8 text, at most [`MAX_TEXT_BYTES`].
pub fn read_text(path: &Path) -> Result<String> {
    String::from_utf8(read_capped(path, MAX_TEXT_BYTES)?)
        .map_err(|_| refuse(path, "not UTF-8 text".into()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn devices_folders_and_oversized_files_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("a.toml");
        std::fs::write(&f, "x = 1").unwrap();
        assert_eq!(read_text(&f).unwrap(), "x = 1");
        assert!(
            read_capped(&f, 2)
                .unwrap_err()
                .to_string()
                .contains("more than")
        );
        let e = read_text(dir.path()).unwrap_err().to_string();
        assert!(e.contains("not a regular file"), "{e}");
        if Path::new("/dev/zero").exists() {
            let e = read_text(Path::new("/dev/zero")).unwrap_err().to_string();
            assert!(e.contains("not a regular file"), "{e}");
        }
        assert!(read_text(&dir.path().join("missing")).is_err());
    }
}
