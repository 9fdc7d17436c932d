//! One writer per run folder: an exclusive advisory lock on `DIR/.lock`,
//! held while `concomm train` writes the folder, with the holder's pid in
//! the file so a second writer's error can name it.
//!
//! The lock is the operating system's (`flock` on Unix, `LockFileEx` on
//! Windows, through `std::fs::File::try_lock`): it is released when the
//! holder exits, however it exits, so a killed run never leaves a stale
//! lock behind. The file itself stays in the folder; it holds only a pid.

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use crate::error::{LearnError, Result};

/// Name of the lock file inside a run folder.
pub const LOCK_FILE: &str = ".lock";

/// Holds a run folder's lock until dropped.
#[derive(Debug)]
pub struct RunLock {
    _file: File,
    /// The folder it locks.
    pub dir: PathBuf,
}

/// Takes `dir`'s lock (creating the folder and its lock file if needed),
/// or says which process holds it.
pub fn lock_run_folder(dir: &Path) -> Result<RunLock> {
    let io = |action: &'static str, path: &Path| {
        let path = path.to_path_buf();
        move |source| LearnError::Io {
            action,
            path,
            source,
        }
    };
    std::fs::create_dir_all(dir).map_err(io("could not create", dir))?;
    let path = dir.join(LOCK_FILE);
    let mut file = OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&path)
        .map_err(io("could not open the lock file", &path))?;
    match file.try_lock() {
        Ok(()) => {
            file.set_len(0)
                .and_then(|()| file.seek(SeekFrom::Start(0)))
                .and_then(|_| write!(file, "{}", std::process::id()))
                .and_then(|()| file.flush())
                .map_err(io("could not write the lock file", &path))?;
            Ok(RunLock {
                _file: file,
                dir: dir.to_path_buf(),
            })
        }
        Err(TryLockError::WouldBlock) => {
            let mut holder = String::new();
            let _ = file.read_to_string(&mut holder);
            let holder = holder.trim();
            let who = if holder.is_empty() {
                "another process".to_string()
            } else {
                format!("another process (pid {holder})")
            };
            Err(LearnError::Usage(format!(
                "{} is being written by {who}: wait for that run to finish, or choose another --out",
                dir.display()
            )))
        }
        Err(TryLockError::Error(source)) => Err(LearnError::Io {
            action: "could not lock",
            path,
            source,
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_lock_on_the_same_folder_names_the_holder_and_a_dropped_one_frees_it() {
        let dir = std::env::temp_dir().join(format!("concomm-lock-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let first = lock_run_folder(&dir).unwrap();
        let err = lock_run_folder(&dir).unwrap_err().to_string();
        assert!(
            err.contains(&format!("pid {}", std::process::id())) && err.contains("being written"),
            "{err}"
        );
        drop(first);
        let again = lock_run_folder(&dir).unwrap();
        assert_eq!(again.dir, dir);
        drop(again);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
