//! Writing files so that a crash or a full disk never leaves a half-written
//! one: every run-folder file (maps, metrics, checkpoints, pictures) goes
//! through [`write_atomically`].

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::error::{EnvError, Result};

/// The temporary file [`write_atomically`] writes before renaming it onto
/// `path`: a hidden name in the same folder (a rename is atomic only within
/// one file system), so a leftover from a crash is easy to recognise.
pub fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp"))
}

/// Writes `bytes` to `path` atomically: a temporary file in the same folder,
/// fsync, rename onto `path`, fsync of the folder. Readers see the old file
/// or the new one, never a mix; on any error the temporary file is removed
/// and `path` is untouched.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    if path.is_dir() {
        return Err(EnvError::Io {
            action: "cannot write a file over the folder",
            path: path.to_path_buf(),
            source: std::io::Error::other("it is a folder"),
        });
    }
    let tmp = temp_path(path);
    let written = write_and_rename(&tmp, path, bytes);
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp); // best effort: the error that matters is `written`'s
    }
    written
}

fn write_and_rename(tmp: &Path, path: &Path, bytes: &[u8]) -> Result<()> {
    let io = |action: &'static str, p: &Path| {
        let p = p.to_path_buf();
        move |source| EnvError::Io {
            action,
            path: p,
            source,
        }
    };
    let mut f = std::fs::File::create(tmp).map_err(io("could not create", tmp))?;
    f.write_all(bytes).map_err(io("could not write", tmp))?;
    f.sync_all().map_err(io("could not sync", tmp))?;
    drop(f);
    std::fs::rename(tmp, path).map_err(io("could not rename temp file onto", path))?;
    // The rename itself is durable only once the folder's entry is on disk.
    let folder = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    if let Ok(dir) = std::fs::File::open(folder) {
        let _ = dir.sync_all(); // some file systems refuse fsync on folders; the data is already synced
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("files-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn writes_then_replaces_a_file_and_leaves_no_temp_file() {
        let dir = scratch("replace");
        let path = dir.join("a.csv");
        write_atomically(&path, b"one").unwrap();
        write_atomically(&path, b"two").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"two");
        let names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("a.csv")]);
    }

    /// Regression: `eval --heatmap DIR` on an existing folder left `DIR..tmp`
    /// one level up.
    #[test]
    fn a_folder_as_target_is_refused_without_a_stray_temp_file() {
        let dir = scratch("folder");
        let target = dir.join("heat");
        std::fs::create_dir(&target).unwrap();
        let err = write_atomically(&target, b"x").unwrap_err().to_string();
        assert!(err.contains("cannot write a file over the folder"), "{err}");
        let names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("heat")]);
    }

    #[test]
    fn a_failed_write_removes_its_temp_file() {
        let dir = scratch("fail");
        // The rename fails: the target's folder does not exist, nor does the temp file's.
        let err = write_atomically(&dir.join("missing").join("a.csv"), b"x");
        assert!(err.is_err());
        assert!(!temp_path(&dir.join("missing").join("a.csv")).exists());
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0);
    }
}
