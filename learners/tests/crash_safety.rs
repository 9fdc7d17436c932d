//! A run folder survives a kill or a full disk at any point of a checkpoint
//! write: `--resume` continues from the last complete checkpoint and ends
//! bit for bit where an uninterrupted run ends. Real `concomm` processes,
//! real files; the kill points come from `CONCOMM_FAILPOINT`
//! (learners/src/checkpoint.rs).
//!
//! Regression: `train` wrote `replay.safetensors`, then
//! `checkpoint.safetensors`; a kill between the two renames (or ENOSPC on
//! the second) left a replay from step 120 beside a checkpoint from step 60,
//! and `--resume` refused the folder for good.

mod common;

use std::path::Path;
use std::process::Command;

use learners::checkpoint;
use learners::{Algo, TrainConfig};

const STEPS: u64 = 180;

fn config_file(dir: &Path) -> std::path::PathBuf {
    let cfg = TrainConfig {
        warmup_steps: 50,
        batch_size: 16,
        eval_every: 30,
        eval_steps: 50,
        checkpoint_every: 60,
        replay_capacity: 2_000,
        threads: 1,
        ..common::tiny_config(dir, Algo::Concomm, STEPS)
    };
    let path = dir.join("config.toml");
    std::fs::write(&path, cfg.to_toml_string()).unwrap();
    path
}

fn concomm(args: &[&str], failpoint: Option<&str>) -> (Option<i32>, String) {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_concomm"));
    cmd.args(args).env_remove("CONCOMM_FAILPOINT");
    if let Some(f) = failpoint {
        cmd.env("CONCOMM_FAILPOINT", f);
    }
    let out = cmd.output().unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

fn train(config: &Path, run: &Path, failpoint: Option<&str>) -> (Option<i32>, String) {
    let args = [
        "train",
        "--config",
        config.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
        "--quiet",
    ];
    concomm(&args, failpoint)
}

/// metrics.csv without its wall-time column.
fn metrics(run: &Path) -> Vec<String> {
    std::fs::read_to_string(run.join("metrics.csv"))
        .unwrap()
        .lines()
        .map(|l| {
            let mut cols: Vec<&str> = l.split(',').collect();
            cols.remove(1);
            cols.join(",")
        })
        .collect()
}

/// The run folder's file names, sorted, without the TensorBoard event files
/// (named by time and pid, one per sitting: a killed run has one more).
fn files(run: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(run)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| !learners::run_folder::is_event_file(n))
        .collect();
    names.sort();
    names
}

#[test]
fn a_kill_or_full_disk_during_any_checkpoint_write_still_resumes_bit_for_bit() {
    let dir = common::temp_dir("crash");
    let config = config_file(&dir);
    let whole = dir.join("whole");
    let (code, err) = train(&config, &whole, None);
    assert_eq!(code, Some(0), "{err}");
    let want = checkpoint::load(&whole).unwrap();

    // (fail point at the save of step 120, the step the resume starts from)
    for (point, resumes_at) in [
        ("before_replay", 60),
        ("after_replay", 60),
        ("checkpoint_temp_written", 60),
        ("after_checkpoint", 120),
        ("enospc_replay", 60),
        ("enospc_checkpoint", 60),
    ] {
        let run = dir.join(point);
        let (code, err) = train(&config, &run, Some(&format!("{point}@120")));
        if point.starts_with("enospc") {
            assert_eq!(
                code,
                Some(2),
                "{point}: a full disk is an error, not a crash: {err}"
            );
            assert!(err.contains("simulated full disk"), "{point}: {err}");
        } else {
            assert_eq!(
                code, None,
                "{point}: the process was to die by a signal: {err}"
            );
        }
        let (code, err) = concomm(
            &[
                "train",
                "--resume",
                run.to_str().unwrap(),
                "--steps",
                &STEPS.to_string(),
                "--quiet",
            ],
            None,
        );
        assert_eq!(code, Some(0), "{point}: resume failed: {err}");
        assert!(
            err.contains(&format!("at step {resumes_at} of {STEPS}")),
            "{point}: {err}"
        );
        let got = checkpoint::load(&run).unwrap();
        assert_eq!(got.agent.nets, want.agent.nets, "{point}: weights differ");
        assert_eq!(got.agent.opt, want.agent.opt, "{point}: optimiser differs");
        assert_eq!(got.replay, want.replay, "{point}: replay differs");
        assert_eq!(got.rng.state(), want.rng.state(), "{point}: RNG differs");
        assert_eq!(metrics(&run), metrics(&whole), "{point}: metrics differ");
        // Nothing stale is left: one checkpoint, the replay it names, no temp files.
        assert_eq!(files(&run), files(&whole), "{point}");
        assert!(files(&run).contains(&checkpoint::replay_file(STEPS)));
    }
}

/// Regression: a checkpoint of another algorithm dropped into a run folder
/// (with its replay) was resumed, and config.toml rewritten to the other
/// algorithm.
#[test]
fn a_checkpoint_of_another_run_in_the_folder_is_refused() {
    let dir = common::temp_dir("foreign");
    let config = config_file(&dir);
    let (mine, theirs) = (dir.join("mine"), dir.join("theirs"));
    let short = dir.join("short.toml");
    std::fs::write(
        &short,
        std::fs::read_to_string(&config)
            .unwrap()
            .replace("total_steps = 180", "total_steps = 60"),
    )
    .unwrap();
    assert_eq!(train(&short, &mine, None).0, Some(0));
    let (code, err) = concomm(
        &[
            "train",
            "--config",
            short.to_str().unwrap(),
            "--algo",
            "ddpg",
            "--out",
            theirs.to_str().unwrap(),
            "--quiet",
        ],
        None,
    );
    assert_eq!(code, Some(0), "{err}");
    let replay = checkpoint::replay_file(60);
    for f in [checkpoint::CHECKPOINT_FILE, replay.as_str()] {
        std::fs::copy(theirs.join(f), mine.join(f)).unwrap();
    }
    let before = std::fs::read_to_string(mine.join("config.toml")).unwrap();
    let (code, err) = concomm(
        &[
            "train",
            "--resume",
            mine.to_str().unwrap(),
            "--steps",
            "90",
            "--quiet",
        ],
        None,
    );
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("algo concomm, seed 0")
            && err.contains("(algo ddpg, seed 0)")
            && err.contains("mixes two runs"),
        "{err}"
    );
    assert_eq!(
        std::fs::read_to_string(mine.join("config.toml")).unwrap(),
        before
    );
}

/// Regression: a flipped byte in tensor data was accepted by `eval` and
/// `--resume`.
#[test]
fn eval_and_resume_refuse_a_corrupted_checkpoint() {
    let dir = common::temp_dir("flipped");
    let config = config_file(&dir);
    let run = dir.join("run");
    assert_eq!(train(&config, &run, None).0, Some(0));
    let path = run.join(checkpoint::CHECKPOINT_FILE);
    let mut bytes = std::fs::read(&path).unwrap();
    let at = bytes.len() - 7;
    bytes[at] ^= 0x20;
    std::fs::write(&path, bytes).unwrap();
    let ckpt = path.to_str().unwrap();
    for args in [
        vec!["eval", "--checkpoint", ckpt],
        vec![
            "train",
            "--resume",
            run.to_str().unwrap(),
            "--steps",
            "240",
            "--quiet",
        ],
    ] {
        let (code, err) = concomm(&args, None);
        assert_eq!(code, Some(2), "{args:?}: {err}");
        assert!(
            err.contains("checksum") && err.contains("corrupted"),
            "{args:?}: {err}"
        );
    }
}
