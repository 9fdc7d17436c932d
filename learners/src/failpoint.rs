//! Fault injection for the crash tests, and only for them: a checkpoint
//! save calls [`failpoint`] at each point where a kill or a full disk could
//! strike (learners/src/checkpoint.rs), and the tests
//! (learners/tests/crash_safety.rs, tests/test_tensorboard.py) set
//! `CONCOMM_FAILPOINT` to make one of them happen. Unset, as in normal use,
//! every call returns `Ok` after one environment lookup per save.

use std::path::PathBuf;

use crate::error::{LearnError, Result};

/// Fault injection for the crash tests (learners/tests/crash_safety.rs):
/// `CONCOMM_FAILPOINT=NAME@STEP` makes the checkpoint save of step STEP abort
/// the process at point NAME (`before_replay`, `after_replay`,
/// `checkpoint_temp_written`, `after_checkpoint`), or fail as a full disk
/// would (`enospc_replay`, `enospc_checkpoint`). Never set in normal use.
pub(crate) fn failpoint(name: &str, step: u64) -> Result<()> {
    let Ok(spec) = std::env::var("CONCOMM_FAILPOINT") else {
        return Ok(());
    };
    if spec != format!("{name}@{step}") {
        return Ok(());
    }
    if name.starts_with("enospc") {
        return Err(LearnError::Io {
            action: "could not write (simulated full disk)",
            path: PathBuf::from(name),
            source: std::io::Error::other("no space left on device (ENOSPC)"),
        });
    }
    eprintln!("CONCOMM_FAILPOINT {spec}: aborting");
    std::process::abort();
}
