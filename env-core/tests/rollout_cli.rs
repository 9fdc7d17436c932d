//! The `rollout` binary: refuses what it cannot do well, streams its rows,
//! never overwrites results unasked.

use std::process::Command;

fn rollout(args: &[&str]) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_rollout"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn scratch(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("rollout-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// Regression: `--steps 0` was accepted (while -1 was refused).
#[test]
fn zero_steps_are_refused() {
    let out = scratch("zero");
    let (code, err) = rollout(&["--steps", "0", "--out", out.to_str().unwrap()]);
    assert_ne!(code, 0);
    assert!(
        err.contains("'--steps <N>': expected a positive integer, got `0`"),
        "{err}"
    );
    assert!(!out.exists(), "no results folder for a refused run");
}

/// Regression: a second rollout silently replaced the first one's results.
#[test]
fn existing_results_are_kept_unless_overwrite() {
    let out = scratch("again");
    let o = out.to_str().unwrap();
    assert_eq!(rollout(&["--steps", "20", "--out", o]).0, 0);
    let rows = std::fs::read_to_string(out.join("steps.csv")).unwrap();
    assert_eq!(
        rows.lines().count(),
        1 + 2 * 20,
        "a header, then 20 rows per policy"
    );
    let (code, err) = rollout(&["--steps", "30", "--out", o]);
    assert_ne!(code, 0);
    assert!(
        err.contains("already holds rollout results") && err.contains("--overwrite"),
        "{err}"
    );
    assert_eq!(
        std::fs::read_to_string(out.join("steps.csv")).unwrap(),
        rows
    );
    assert_eq!(rollout(&["--steps", "30", "--out", o, "--overwrite"]).0, 0);
    let rows = std::fs::read_to_string(out.join("steps.csv")).unwrap();
    assert_eq!(rows.lines().count(), 1 + 2 * 30);
    let stray: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".tmp"))
        .collect();
    assert!(stray.is_empty(), "{stray:?}");
}

/// Regression: each `--set` was validated alone, so the README's order
/// (`map.source` before `map.path`) stopped with "the StreetGraph map source
/// needs a file path"; the reverse order worked.
#[test]
fn overrides_are_validated_once_after_the_last() {
    let csv = std::env::var("CONCOMM_DATA_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|_| {
            std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data")
        })
        .join("vienna_street_edges.csv");
    let out = scratch("order");
    let path = format!("map.path={}", csv.display());
    let (code, err) = rollout(&[
        "--steps",
        "5",
        "--out",
        out.to_str().unwrap(),
        "--set",
        "map.source=street_graph",
        "--set",
        &path,
    ]);
    assert_eq!(code, 0, "{err}");
    // A range error still names its field, whatever its position.
    let (code, err) = rollout(&[
        "--steps",
        "5",
        "--out",
        out.to_str().unwrap(),
        "--overwrite",
        "--set",
        "comm.dropout=2",
        "--set",
        "num_vehicles=3",
    ]);
    assert_ne!(code, 0);
    assert!(err.contains("comm.dropout"), "{err}");
}
