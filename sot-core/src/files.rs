//! Reading the files a user names (scenes, link configs, robot models): only regular
//! files, and no more than a stated size. A FIFO would block the program on `open` until
//! something writes to it, and `/dev/zero` would be read until memory runs out; both are an
//! error naming the file instead.
//!
//! ```
//! let dir = std::env::temp_dir();
//! let e = sot_core::files::read(&dir, 1 << 20).unwrap_err();
//! assert!(e.contains("not a regular file"), "{e}");
//! ```

use std::io::Read as _;
use std::path::Path;

/// Limit for scene and configuration files (JSON): 16 MiB.
pub const CONFIG_MAX_BYTES: u64 = 16 << 20;
/// Limit for XML documents (robot models, behaviour trees; meshes are other files): 64 MiB.
pub const DOCUMENT_MAX_BYTES: u64 = 64 << 20;

/// The bytes of `path` if it is a regular file (a symlink to one is fine) of at most
/// `max_bytes`; otherwise a message saying why not (without the path: the caller's error
/// names it).
pub fn read(path: &Path, max_bytes: u64) -> Result<Vec<u8>, String> {
    // Checked before opening: opening a FIFO for reading waits for a writer.
    let meta = std::fs::metadata(path).map_err(|e| e.to_string())?;
    if !meta.is_file() {
        let kind = if meta.is_dir() {
            "a directory"
        } else {
            "a FIFO, a socket or a device"
        };
        return Err(format!("not a regular file ({kind})"));
    }
    if meta.len() > max_bytes {
        return Err(format!(
            "{} bytes, more than the {max_bytes} allowed",
            meta.len()
        ));
    }
    let f = std::fs::File::open(path).map_err(|e| e.to_string())?;
    let mut data = Vec::with_capacity(usize::try_from(meta.len()).unwrap_or(0));
    // The file may grow between the check and the read: never more than the limit.
    f.take(max_bytes + 1)
        .read_to_end(&mut data)
        .map_err(|e| e.to_string())?;
    if data.len() as u64 > max_bytes {
        return Err(format!("more than the {max_bytes} bytes allowed"));
    }
    Ok(data)
}

/// [`read`] as UTF-8 text.
pub fn read_text(path: &Path, max_bytes: u64) -> Result<String, String> {
    String::from_utf8(read(path, max_bytes)?)
        .map_err(|e| format!("not valid UTF-8 (byte {})", e.utf8_error().valid_up_to()))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn regular_files_are_read_and_others_are_refused() {
        let dir = std::env::temp_dir().join(format!("sot-core-files-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("scene.json");
        std::fs::write(&p, "{}").unwrap();
        assert_eq!(read_text(&p, 100).unwrap(), "{}");
        let e = read(&p, 1).unwrap_err();
        assert!(e.contains("more than the 1"), "{e}");
        assert!(read(&dir, 100).unwrap_err().contains("a directory"));
        // A device that never ends: refused without reading it.
        let e = read(Path::new("/dev/zero"), 100).unwrap_err();
        assert!(e.contains("not a regular file"), "{e}");
        #[cfg(unix)]
        {
            // A FIFO: refused without opening it (opening would wait for a writer).
            let fifo = dir.join("fifo");
            let ok = std::process::Command::new("mkfifo")
                .arg(&fifo)
                .status()
                .unwrap()
                .success();
            assert!(ok, "mkfifo");
            let e = read(&fifo, 100).unwrap_err();
            assert!(e.contains("a FIFO"), "{e}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
