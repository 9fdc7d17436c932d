//! What makes a folder a run folder, so that `concomm train` writes and
//! deletes only files it made.
//!
//! A run folder holds the files in [`RUN_FILES`], the step-stamped replay
//! files, the lock file and a marker file, [`MARKER_FILE`], written when the
//! run starts. `train --out DIR` starts a run only in a folder that is new,
//! empty or already a run (the marker, or a checkpoint of a run made before
//! the marker existed); a folder holding anything else is the user's and is
//! refused, with or without `--overwrite`, naming what it holds.

use std::path::Path;

use crate::checkpoint::{is_replay_file, CHECKPOINT_FILE};
use crate::error::{LearnError, Result};
use crate::lock::LOCK_FILE;

/// The marker a run leaves in its folder (a one-line text file).
pub const MARKER_FILE: &str = ".concomm-run";

/// The files a run writes besides its replays, lock and marker.
pub const RUN_FILES: [&str; 6] = [
    CHECKPOINT_FILE,
    "config.toml",
    "metrics.csv",
    "summary.json",
    "learning_curve.png",
    "visits.png",
];

/// Whether `name` is a file a run writes (or the temporary file of one).
pub fn is_run_file(name: &str) -> bool {
    let name = match name.strip_prefix('.').and_then(|n| n.strip_suffix(".tmp")) {
        Some(target) => target, // a write_atomically temp file of a run file
        None => name,
    };
    RUN_FILES.contains(&name)
        || is_replay_file(name)
        || name == LOCK_FILE
        || name == MARKER_FILE
        || is_event_file(name)
}

/// Whether `name` is one of a run's TensorBoard event files.
pub fn is_event_file(name: &str) -> bool {
    name.starts_with(env_core::tensorboard::FILE_PREFIX) && name.ends_with(".concomm")
}

/// Whether `dir` is a run folder: it has the marker, or (runs made before
/// the marker) a checkpoint.
pub fn is_run_folder(dir: &Path) -> bool {
    dir.join(MARKER_FILE).is_file() || dir.join(CHECKPOINT_FILE).is_file()
}

/// Refuses `dir` as the folder of a new run when it exists, is not a run
/// folder and holds anything (the user's own files would be overwritten or
/// deleted).
pub fn check_new_run_folder(dir: &Path) -> Result<()> {
    if dir.exists() && !dir.is_dir() {
        return Err(LearnError::Usage(format!(
            "--out {}: it is a file; expected a folder (new, empty, or one that holds a run)",
            dir.display()
        )));
    }
    if !dir.is_dir() || is_run_folder(dir) {
        return Ok(());
    }
    let entries = std::fs::read_dir(dir).map_err(|source| LearnError::Io {
        action: "could not list",
        path: dir.to_path_buf(),
        source,
    })?;
    let mut held: Vec<String> = entries
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n != LOCK_FILE) // a run refused or killed before its first file
        .collect();
    if held.is_empty() {
        return Ok(());
    }
    held.sort();
    let shown: Vec<&str> = held.iter().take(5).map(String::as_str).collect();
    let more = if held.len() > 5 {
        format!(" and {} more", held.len() - 5)
    } else {
        String::new()
    };
    Err(LearnError::Usage(format!(
        "--out {} holds files that are not a concomm run ({}{more}); a run writes only into a new or empty folder or one that holds a run, so choose another --out",
        dir.display(),
        shown.join(", ")
    )))
}

/// Removes what `train --overwrite` replaces of the run in `dir`: the
/// checkpoint first (a folder without it is never resumed), then
/// metrics.csv, summary.json, every replay, the checkpoint files' temporary
/// files and the TensorBoard event files. config.toml and the pictures are
/// rewritten by the new run.
pub fn clear_for_overwrite(dir: &Path) -> Result<()> {
    let checkpoint = dir.join(CHECKPOINT_FILE);
    if checkpoint.exists() {
        std::fs::remove_file(&checkpoint).map_err(|source| LearnError::Io {
            action: "could not remove",
            path: checkpoint,
            source,
        })?;
    }
    crate::checkpoint::remove_stale_files(dir, "")?;
    crate::checkpoint::remove_where(dir, |name| {
        ["metrics.csv", "summary.json"].contains(&name) || is_event_file(name)
    })
}

/// Writes the marker into `dir` (once the run owns it).
pub fn mark(dir: &Path) -> Result<()> {
    let path = dir.join(MARKER_FILE);
    if path.is_file() {
        return Ok(());
    }
    env_core::files::write_atomically(
        &path,
        b"a concomm run folder: train writes and removes only its own files here\n",
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("run-folder-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    #[test]
    fn new_empty_and_run_folders_are_accepted() {
        let dir = scratch("ok");
        check_new_run_folder(&dir).unwrap(); // does not exist
        std::fs::create_dir_all(&dir).unwrap();
        check_new_run_folder(&dir).unwrap(); // empty
        std::fs::write(dir.join(LOCK_FILE), "1").unwrap();
        check_new_run_folder(&dir).unwrap(); // only a lock left by a refused run
        std::fs::write(dir.join("notes.txt"), "mine").unwrap();
        assert!(check_new_run_folder(&dir).is_err());
        mark(&dir).unwrap();
        check_new_run_folder(&dir).unwrap(); // a run's folder
    }

    /// Regression: `train --out DIR` on the user's folder holding
    /// config.toml, metrics.csv and replay-notes.safetensors overwrote two
    /// and deleted the third.
    #[test]
    fn a_folder_of_the_users_own_files_is_refused_naming_them() {
        let dir = scratch("users");
        std::fs::create_dir_all(&dir).unwrap();
        for f in ["config.toml", "metrics.csv", "replay-notes.safetensors"] {
            std::fs::write(dir.join(f), "mine").unwrap();
        }
        let err = check_new_run_folder(&dir).unwrap_err().to_string();
        assert!(
            err.contains("not a concomm run") && err.contains("replay-notes.safetensors"),
            "{err}"
        );
        let file = dir.join("config.toml");
        let err = check_new_run_folder(&file).unwrap_err().to_string();
        assert!(err.contains("it is a file"), "{err}");
    }

    #[test]
    fn run_files_and_their_temp_files_are_recognised() {
        for n in [
            "checkpoint.safetensors",
            ".metrics.csv.tmp",
            "replay-300.safetensors",
            ".lock",
        ] {
            assert!(is_run_file(n), "{n}");
        }
        for n in ["notes.txt", "replay-notes.safetensors", ".notes.tmp"] {
            assert!(!is_run_file(n), "{n}");
        }
    }
}
