//! The `concomm` binary end to end with tiny budgets.

mod common;

use std::process::Command;

fn concomm(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_concomm"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

const TINY: [&str; 10] = [
    "--set",
    "warmup_steps=20",
    "--set",
    "batch_size=16",
    "--set",
    "eval_every=30",
    "--set",
    "replay_capacity=2000",
    "--set",
    "eval_steps=50",
];

/// Trains 60 steps of the tiny settings into `run` (with `extra` flags) and
/// returns its checkpoint's path.
fn train_tiny_run(run: &std::path::Path, extra: &[&str]) -> std::path::PathBuf {
    let mut args = vec![
        "train",
        "--steps",
        "60",
        "--out",
        run.to_str().unwrap(),
        "--quiet",
    ];
    args.extend(TINY);
    args.extend(extra);
    let (code, _, stderr) = concomm(&args);
    assert_eq!(code, 0, "{stderr}");
    run.join("checkpoint.safetensors")
}

#[test]
fn train_eval_and_resume_write_the_promised_files() {
    let dir = common::temp_dir("cli");
    let run = dir.join("run");
    let run_s = run.to_str().unwrap();
    let mut args = vec![
        "train", "--algo", "concomm", "--steps", "60", "--seed", "3", "--out", run_s, "--quiet",
    ];
    args.extend(TINY);
    let (code, stdout, stderr) = concomm(&args);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("execution phase"), "{stdout}");
    // The training seed and the map's own seed are told apart.
    assert!(
        stderr.contains("training concomm (seed 3) for 60 steps on procedural city (map seed 0,"),
        "{stderr}"
    );
    for f in [
        "config.toml",
        "metrics.csv",
        "checkpoint.safetensors",
        "replay-60.safetensors",
        "summary.json",
    ] {
        assert!(run.join(f).exists(), "{f} missing");
    }
    let metrics = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    assert_eq!(
        metrics.lines().count(),
        3,
        "header + rows at 30 and 60:\n{metrics}"
    );
    assert!(metrics.starts_with("step,wall_time_s,sensing,penalty,avg_reward"));
    let config = std::fs::read_to_string(run.join("config.toml")).unwrap();
    assert!(
        config.contains("batch_size = 16") && config.contains("[world]"),
        "{config}"
    );

    let heat = dir.join("heat.csv");
    let (code, stdout, stderr) = concomm(&[
        "eval",
        "--checkpoint",
        run.join("checkpoint.safetensors").to_str().unwrap(),
        "--episodes",
        "2",
        "--heatmap",
        heat.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("average reward"), "{stdout}");
    let grid = std::fs::read_to_string(&heat).unwrap();
    assert_eq!(grid.lines().count(), 40);
    let visits: u64 = grid
        .split([',', '\n'])
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<u64>().unwrap())
        .sum();
    assert_eq!(
        visits,
        2 * 50 * 12,
        "every vehicle-step of 2 episodes x eval_steps 50 is counted once"
    );

    // Every message mode in one call, as JSON lines; the diagnostics come along.
    let ckpt = run.join("checkpoint.safetensors");
    let eval_with = |extra: &[&str]| {
        let mut args = vec!["eval", "--checkpoint", ckpt.to_str().unwrap()];
        args.extend_from_slice(extra);
        concomm(&args)
    };
    let (code, stdout, stderr) = eval_with(&["--messages", "normal,zero,shuffle", "--json"]);
    assert_eq!(code, 0, "{stderr}");
    let modes: Vec<serde_json::Value> = stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(modes.len(), 3, "{stdout}");
    for (m, want) in modes.iter().zip(["normal", "zero", "shuffle"]) {
        assert_eq!(m["messages"], want);
        assert!(m["diagnostics"]["stations_used"].is_u64(), "{m}");
    }
    // Regression: --steps 0 printed NaN metrics and exited 0.
    let (code, _, stderr) = eval_with(&["--steps", "0"]);
    assert_eq!(code, 2);
    assert!(stderr.contains("--steps must be at least 1"), "{stderr}");
    // Regression: --heatmap over the checkpoint itself wrote CSV over it.
    let before = std::fs::read(&ckpt).unwrap();
    for target in [
        ckpt.clone(),
        run.join("metrics.csv"),
        run.join("visits.csv"),
    ] {
        let (code, _, stderr) = eval_with(&["--heatmap", target.to_str().unwrap()]);
        assert_eq!(code, 2, "{stderr}");
        assert!(stderr.contains("one of the run's own files"), "{stderr}");
    }
    assert_eq!(std::fs::read(&ckpt).unwrap(), before);

    // Regression: huge counts panicked or aborted; now a clear error before any work.
    let (code, _, stderr) = eval_with(&["--episodes", "18446744073709551615"]);
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr.contains("--episodes: expected 1 to 10000"),
        "{stderr}"
    );
    let (code, _, stderr) = eval_with(&["--steps", "100000000"]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("--steps: expected 1 to 100000"), "{stderr}");
    let (code, _, stderr) = eval_with(&["--messages", "loud"]);
    assert_eq!(code, 2);
    assert!(stderr.contains("normal, zero or shuffle"), "{stderr}");

    // --probe: one JSON object of held-out R² per feature set and target; the
    // observation holds the position and the battery exactly.
    let (code, stdout, stderr) = eval_with(&["--probe", "--json", "--episodes", "4"]);
    assert_eq!(code, 0, "{stderr}");
    let probe: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(probe["train_samples"], 2 * 50 * 12);
    assert_eq!(probe["test_samples"], 2 * 50 * 12);
    for target in ["x", "y", "battery"] {
        let r2 = probe["probe_r2"]["observation"][target].as_f64().unwrap();
        assert!(r2 > 0.99, "{target}: {r2}");
    }
    assert!(probe["probe_r2"]["received"]["global_level"].is_number());
    let (code, _, stderr) = eval_with(&["--probe", "--episodes", "1"]);
    assert_eq!(code, 2);
    assert!(stderr.contains("at least 2 episodes"), "{stderr}");

    // --penalty re-prices the same moves: sensing stays, the penalty scales with c.
    let at = |c: &str| -> serde_json::Value {
        let (code, stdout, stderr) = eval_with(&["--json", "--penalty", c]);
        assert_eq!(code, 0, "{stderr}");
        serde_json::from_str(stdout.trim()).unwrap()
    };
    let (free, c40, c80) = (at("0"), at("40"), at("80"));
    assert_eq!(free["penalty_per_vehicle_step"], 0.0);
    assert_eq!(
        free["sensing_per_vehicle_step"],
        c80["sensing_per_vehicle_step"]
    );
    let p40 = c40["penalty_per_vehicle_step"].as_f64().unwrap();
    let p80 = c80["penalty_per_vehicle_step"].as_f64().unwrap();
    assert!(p40 > 0.0, "an untrained fleet runs flat: {c40}");
    assert!((p80 - 2.0 * p40).abs() < 1e-6 * p80, "{p40} {p80}");
    for bad in ["-1", "NaN", "inf"] {
        let (code, _, stderr) = eval_with(&[&format!("--penalty={bad}")]);
        assert_eq!(code, 2, "{bad}");
        assert!(stderr.contains("--penalty: expected a finite"), "{stderr}");
    }

    // Regression: --out beside --resume was silently ignored.
    let other = dir.join("other");
    let (code, _, stderr) =
        concomm(&["train", "--resume", run_s, "--out", other.to_str().unwrap()]);
    assert_eq!(code, 2);
    assert!(stderr.contains("cannot be given with it"), "{stderr}");
    assert!(!other.exists());

    // Regression: --resume --steps past the config's bound was taken, and
    // every checkpoint written after it could not be read back.
    let (code, _, stderr) = concomm(&[
        "train",
        "--resume",
        run_s,
        "--steps",
        "1099511627777",
        "--quiet",
    ]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("total_steps"), "{stderr}");

    let (code, _, stderr) = concomm(&["train", "--resume", run_s, "--steps", "90", "--quiet"]);
    assert_eq!(code, 0, "{stderr}");
    assert!(
        stderr.contains("resuming") && stderr.contains("at step 60"),
        "{stderr}"
    );
    let metrics = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    assert_eq!(metrics.lines().count(), 4, "{metrics}");

    // Training again into the same folder is refused, not overwritten.
    let (code, _, stderr) = concomm(&["train", "--steps", "10", "--out", run_s]);
    assert_eq!(code, 2);
    assert!(
        stderr.contains("already holds a run") && stderr.contains("--overwrite"),
        "{stderr}"
    );
    let mut again = vec![
        "train",
        "--steps",
        "30",
        "--out",
        run_s,
        "--overwrite",
        "--quiet",
    ];
    again.extend(TINY);
    let (code, _, stderr) = concomm(&again);
    assert_eq!(code, 0, "{stderr}");
    let metrics = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    assert_eq!(
        metrics.lines().count(),
        2,
        "a fresh run of 30 steps:\n{metrics}"
    );
}

/// Regression: with --scenario, concomm kept only the file's [world.map]
/// and dropped its other world keys; the order is now the same as in every
/// front end: scenario, then file, then flags, then --set.
#[test]
fn eval_plays_the_deployed_snapshot_and_last_networks_the_last() {
    // With a 20-unit battery the tiny run's constraint costs are about 0.70,
    // 0.84 and 0.87 at steps 30, 60 and 90: at a limit of 0.8 only the
    // first evaluation meets it.
    let dir = common::temp_dir("cli-deploy");
    let run = dir.join("run");
    let mut args = vec!["train", "--steps", "90", "--out", run.to_str().unwrap()];
    args.extend(TINY);
    args.extend([
        "--set",
        "lagrangian=true",
        "--set",
        "multiplier_signal=\"execution\"",
        "--set",
        "multiplier_init=40",
        "--set",
        "cost_limit=0.8",
        "--set",
        "deploy=\"last-within-aim\"",
        "--set",
        "world.battery_capacity=20",
    ]);
    let (code, stdout, stderr) = concomm(&args);
    assert_eq!(code, 0, "{stderr}");
    assert!(
        stdout.contains("the deployed policy: the networks of step 30"),
        "{stdout}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["deployed_step"], 30);
    let ckpt = run.join("checkpoint.safetensors");
    let eval = |extra: &[&str]| -> serde_json::Value {
        let mut args = vec!["eval", "--checkpoint", ckpt.to_str().unwrap(), "--json"];
        args.extend_from_slice(extra);
        let (code, stdout, stderr) = concomm(&args);
        assert_eq!(code, 0, "{stderr}");
        serde_json::from_str(stdout.trim()).unwrap()
    };
    // The summary and `concomm eval` play the same policy on the same
    // episodes (the run's 3 eval seeds); --last-networks another.
    let (deployed, last) = (eval(&[]), eval(&["--last-networks"]));
    let reward = "avg_reward_per_vehicle_step";
    assert_eq!(deployed[reward], summary[reward]);
    assert_ne!(last[reward], deployed[reward]);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn scenario_then_file_then_set_in_one_order() {
    let dir = common::temp_dir("layers");
    let file = dir.join("run.toml");
    std::fs::write(&file, "hidden = 16\n[world]\nwidth = 50\nheight = 50\n").unwrap();
    let run = dir.join("run");
    let mut args = vec![
        "train",
        "--scenario",
        "scale",
        "--config",
        file.to_str().unwrap(),
        "--steps",
        "30",
        "--out",
        run.to_str().unwrap(),
        "--quiet",
        "--set",
        "world.height=60",
    ];
    args.extend(TINY);
    let (code, _, stderr) = concomm(&args);
    assert_eq!(code, 0, "{stderr}");
    let written = std::fs::read_to_string(run.join("config.toml")).unwrap();
    for line in [
        "hidden = 16",
        "width = 50",
        "height = 60",
        "num_vehicles = 128",
    ] {
        assert!(
            written.lines().any(|l| l == line),
            "no `{line}` in\n{written}"
        );
    }
    // A file naming one scenario and a flag naming another: neither wins.
    std::fs::write(&file, "[world]\nscenario = \"paper\"\n").unwrap();
    let (code, _, stderr) = concomm(&[
        "reference",
        "--scenario",
        "scale",
        "--config",
        file.to_str().unwrap(),
    ]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("give one of them"), "{stderr}");
}

/// The README's main job trains with this file: it must stay a valid config
/// that sets what it says it sets.
#[test]
fn the_main_jobs_config_file_trains_with_its_settings() {
    let dir = common::temp_dir("cli-main-config");
    let run = dir.join("run");
    let file = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/directional.toml");
    let mut args = vec![
        "train",
        "--config",
        file,
        "--steps",
        "60",
        "--out",
        run.to_str().unwrap(),
        "--quiet",
    ];
    args.extend(TINY);
    let (code, _, stderr) = concomm(&args);
    assert_eq!(code, 0, "{stderr}");
    let cfg = learners::TrainConfig::from_toml_str(
        &std::fs::read_to_string(run.join("config.toml")).unwrap(),
    )
    .unwrap();
    let paper = learners::TrainConfig::default();
    assert_eq!(cfg.algo, learners::Algo::Concomm);
    assert_eq!(
        cfg.world.comm.aggregation,
        env_core::Aggregation::Directional
    );
    assert!((cfg.rho - 0.1667).abs() < 1e-12, "{}", cfg.rho);
    assert_eq!(cfg.update_shards, 2);
    assert!(
        cfg.twin_critics,
        "the best settings train with clipped double Q"
    );
    // Everything else is the paper's (the library defaults).
    assert_eq!(cfg.message_gradient, paper.message_gradient);
    assert_eq!(cfg.gamma, paper.gamma);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn reference_fleets_run_the_execution_protocol() {
    let (code, stdout, stderr) = concomm(&[
        "reference",
        "--fleet",
        "greedy",
        "--set",
        "eval_steps=30",
        "--json",
    ]);
    assert_eq!(code, 0, "{stderr}");
    let greedy: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(greedy["algo"], "greedy");
    assert_eq!(greedy["steps"], 30);
    let (code, stdout, _) = concomm(&["reference", "--fleet", "random", "--set", "eval_steps=30"]);
    assert_eq!(code, 0);
    assert!(
        stdout.contains("random fleet") && stdout.contains("average reward"),
        "{stdout}"
    );
    let (code, _, stderr) = concomm(&["reference", "--fleet", "lazy"]);
    assert_eq!(code, 2);
    assert!(stderr.contains("expected greedy or random"), "{stderr}");
}

#[test]
fn bad_input_gives_a_clear_error_and_exit_code_2() {
    let dir = common::temp_dir("cli-bad");
    // Regression: a value of the wrong type in a file named neither its key
    // nor its line.
    let file = dir.join("bad.toml");
    std::fs::write(&file, "gamma = 0.9\n\n[world.comm]\nrange = \"far\"\n").unwrap();
    let (code, _, stderr) = concomm(&["train", "--config", file.to_str().unwrap()]);
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr
            .contains("bad.toml:4: `world.comm.range`: invalid type: string \"far\", expected f32"),
        "{stderr}"
    );
    std::fs::write(&file, "rho = \"high\"\n").unwrap();
    let (_, _, stderr) = concomm(&["train", "--config", file.to_str().unwrap()]);
    assert!(
        stderr.contains("bad.toml:1: `rho`: invalid type"),
        "{stderr}"
    );
    let out = dir.join("x");
    let out_s = out.to_str().unwrap();
    for (args, want) in [
        (
            vec!["train", "--set", "gama=0.9", "--out", out_s],
            "unknown config key `gama`",
        ),
        (
            vec!["train", "--set", "gamma=1.5", "--out", out_s],
            "invalid config field `gamma`",
        ),
        (
            vec!["train", "--set", "world.comm.dropout=2", "--out", out_s],
            "comm.dropout",
        ),
        (
            vec!["train", "--set", "gamma", "--out", out_s],
            "expected KEY=VALUE",
        ),
        (
            vec!["train", "--scenario", "huge", "--out", out_s],
            "unknown scenario `huge`",
        ),
        (
            vec![
                "train",
                "--map",
                "nowhere.csv",
                "--steps",
                "5",
                "--out",
                out_s,
            ],
            "could not read street graph",
        ),
        (
            vec!["train", "--config", "/no/such.toml", "--out", out_s],
            "could not read config",
        ),
        (
            vec!["train", "--resume", "/no/such/run"],
            "could not read checkpoint",
        ),
        (
            vec!["eval", "--checkpoint", "/no/such.safetensors"],
            "could not read checkpoint",
        ),
        // Regression: these words were wrong or missing (`invalid type: null`
        // without the field, `invalid type: string` for a big integer).
        (
            vec!["train", "--set", "rho=nan", "--out", out_s],
            "invalid config field `rho`: expected a finite number, got `nan`",
        ),
        (
            vec!["train", "--set", "world.comm.range=inf", "--out", out_s],
            "invalid config field `comm.range`: expected a finite number",
        ),
        (
            vec!["train", "--steps", "18446744073709551615", "--out", out_s],
            "invalid config field `total_steps`: `18446744073709551615` is out of range",
        ),
    ] {
        let (code, _, stderr) = concomm(&args);
        assert_eq!(code, 2, "{args:?}: {stderr}");
        assert!(stderr.contains(want), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
    let (code, _, stderr) = concomm(&["train", "--steps", "0"]);
    assert_ne!(code, 0);
    assert!(stderr.contains("total_steps"), "{stderr}");
    assert!(!out.exists(), "a refused run leaves no folder");

    let nan_file = dir.join("nan.toml");
    std::fs::write(&nan_file, "[world.comm]\nrange = nan\n").unwrap();
    let (code, _, stderr) = concomm(&[
        "train",
        "--config",
        nan_file.to_str().unwrap(),
        "--out",
        out_s,
    ]);
    assert_eq!(code, 2);
    assert!(
        stderr.contains("invalid config field `world.comm.range`: expected a finite number"),
        "{stderr}"
    );

    // Regression: replay_capacity = 100000000 aborted with `memory allocation
    // of N bytes failed`; it needs 164 GB, refused by name where that is more
    // than half the machine's memory.
    let (code, _, stderr) = concomm(&[
        "train",
        "--set",
        "replay_capacity=100000000",
        "--out",
        out_s,
    ]);
    if env_core::memory::allocation_limit() < 189_000_000_000 {
        assert_eq!(code, 2, "{stderr}");
        assert!(
            stderr.contains(
                "invalid config field `replay_capacity`: needs 164.9 GB for the replay buffer"
            ),
            "{stderr}"
        );
        assert!(!out.exists(), "a refused run leaves no folder");
    }
}

#[test]
fn help_explains_the_commands() {
    let (code, stdout, _) = concomm(&["--help"]);
    assert_eq!(code, 0);
    for word in ["train", "eval", "keys", "metrics.csv"] {
        assert!(
            stdout.contains(word),
            "{word} missing from --help:\n{stdout}"
        );
    }
    let (_, stdout, _) = concomm(&["train", "--help"]);
    assert!(
        stdout.contains("--resume") && stdout.contains("--map"),
        "{stdout}"
    );
    let (_, stdout, _) = concomm(&["keys"]);
    assert!(
        stdout.contains("rho = 0.5") && stdout.contains("world.comm.dropout = 0.0"),
        "{stdout}"
    );
}

/// Regression: two `concomm train` into one --out, started 0.2 s apart,
/// both exited 0 and one run was silently lost.
#[test]
fn a_second_writer_of_a_run_folder_is_refused_with_the_holders_pid() {
    let dir = common::temp_dir("lock");
    let run = dir.join("run");
    let run_s = run.to_str().unwrap();
    let mut args = vec!["train", "--steps", "1000000", "--out", run_s, "--quiet"];
    args.extend(TINY);
    let mut first = Command::new(env!("CARGO_BIN_EXE_concomm"))
        .args(&args)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let lock = run.join(learners::lock::LOCK_FILE);
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
    while std::fs::read_to_string(&lock).map_or(true, |s| s.trim().is_empty()) {
        assert!(
            std::time::Instant::now() < deadline,
            "the first run never took the lock"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let mut second = vec![
        "train",
        "--steps",
        "40",
        "--out",
        run_s,
        "--overwrite",
        "--quiet",
    ];
    second.extend(TINY);
    let (code, _, stderr) = concomm(&second);
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr.contains(&format!(
            "being written by another process (pid {})",
            first.id()
        )),
        "{stderr}"
    );
    let (code, _, stderr) = concomm(&["train", "--resume", run_s, "--quiet"]);
    assert_eq!(code, 2, "resume is a writer too: {stderr}");
    assert!(
        stderr.contains("being written by another process"),
        "{stderr}"
    );
    // Killed, the holder leaves no stale lock: the folder can be trained again.
    first.kill().unwrap();
    first.wait().unwrap();
    let (code, _, stderr) = concomm(&second);
    assert_eq!(code, 0, "{stderr}");
}

/// Regression: the checkpoint recorded the map's path, not its content, so an
/// edited map file (or the same relative path from another working folder)
/// silently continued or evaluated on another map.
#[test]
fn eval_and_resume_refuse_a_map_file_changed_since_training() {
    let dir = common::temp_dir("map-changed");
    let map = dir.join("city.json");
    let world = env_core::WorldConfig::paper();
    env_core::EventMap::build(&world)
        .unwrap()
        .save(&map)
        .unwrap();
    let run = dir.join("run");
    let (run_s, map_s) = (run.to_str().unwrap(), map.to_str().unwrap());
    let ckpt = train_tiny_run(&run, &["--map", map_s]);
    let eval = [
        "eval",
        "--checkpoint",
        ckpt.to_str().unwrap(),
        "--episodes",
        "1",
        "--steps",
        "5",
    ];
    let (code, _, stderr) = concomm(&eval);
    assert_eq!(code, 0, "the unchanged map evaluates: {stderr}");
    let mut other = world.clone();
    other.map.seed = 9; // another procedural city, the same size and stations
    env_core::EventMap::build(&other)
        .unwrap()
        .save(&map)
        .unwrap();
    for args in [
        eval.to_vec(),
        vec!["train", "--resume", run_s, "--steps", "90"],
    ] {
        let (code, _, stderr) = concomm(&args);
        assert_ne!(code, 0, "{args:?}");
        assert!(
            stderr.contains("is not the one this run trained on") && stderr.contains("city.json"),
            "{args:?}: {stderr}"
        );
    }
}

/// Regression: `train --out DIR` on a folder of the user's own files
/// overwrote config.toml and metrics.csv and deleted
/// replay-notes.safetensors; `--overwrite` does not make it a run.
#[test]
fn train_refuses_a_folder_of_the_users_own_files_and_touches_none() {
    let dir = common::temp_dir("users-folder");
    let own = dir.join("mine");
    std::fs::create_dir_all(&own).unwrap();
    let names = ["config.toml", "metrics.csv", "replay-notes.safetensors"];
    for n in names {
        std::fs::write(own.join(n), format!("my {n}")).unwrap();
    }
    for extra in [None, Some("--overwrite")] {
        let mut args = vec![
            "train",
            "--steps",
            "60",
            "--out",
            own.to_str().unwrap(),
            "--quiet",
        ];
        args.extend(TINY);
        args.extend(extra);
        let (code, _, stderr) = concomm(&args);
        assert_eq!(code, 2, "{stderr}");
        assert!(
            stderr.contains("not a concomm run") && stderr.contains("metrics.csv"),
            "{stderr}"
        );
        let mut held: Vec<String> = std::fs::read_dir(&own)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        held.sort();
        assert_eq!(held, names, "nothing added or removed");
        for n in names {
            assert_eq!(
                std::fs::read_to_string(own.join(n)).unwrap(),
                format!("my {n}")
            );
        }
    }
}

/// `concomm eval --gif`: one frame for the reset and one per step, each the
/// size of the world's picture plus the band, the first one the world's
/// own picture after the reset (up to the GIF's 256-colour palette).
#[test]
fn eval_gif_animates_the_first_episode_frame_by_frame() {
    let dir = common::temp_dir("gif");
    let run = dir.join("run");
    let ckpt = train_tiny_run(&run, &[]);
    let gif_path = dir.join("fleet.gif");
    let (code, stdout, stderr) = concomm(&[
        "eval",
        "--checkpoint",
        ckpt.to_str().unwrap(),
        "--steps",
        "12",
        "--gif",
        gif_path.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stderr}");
    assert!(
        stderr.contains("13 frames of episode seed 1000"),
        "{stderr}"
    );
    assert!(
        stdout.is_empty(),
        "--gif alone prints no evaluation: {stdout}"
    );

    let mut options = gif::DecodeOptions::new();
    options.set_color_output(gif::ColorOutput::RGBA);
    let mut decoder = options
        .read_info(std::fs::File::open(&gif_path).unwrap())
        .unwrap();
    let (cfg, _, _) = learners::checkpoint::load_networks(&ckpt).unwrap();
    let px = learners::animate::cell_px(cfg.world.width, cfg.world.height);
    let mut world = env_core::World::new(cfg.world.clone()).unwrap();
    world.reset(cfg.eval_seeds[0]);
    let (h, w, want) = learners::animate::frame(&world, px).unwrap();
    assert_eq!(
        (decoder.width() as usize, decoder.height() as usize),
        (w, h)
    );
    let mut frames = 0;
    while let Some(frame) = decoder.read_next_frame().unwrap() {
        if frames == 0 {
            let got: Vec<u8> = frame
                .buffer
                .chunks(4)
                .flat_map(|p| [p[0], p[1], p[2]])
                .collect();
            let diff = got
                .iter()
                .zip(&want)
                .map(|(&a, &b)| (a as f64 - b as f64).abs())
                .sum::<f64>()
                / want.len() as f64;
            assert!(
                diff < 6.0,
                "first frame differs from the world's picture by {diff} a channel"
            );
        }
        frames += 1;
    }
    assert_eq!(frames, 13);
    let (code, _, stderr) = concomm(&[
        "eval",
        "--checkpoint",
        ckpt.to_str().unwrap(),
        "--gif",
        ckpt.to_str().unwrap(),
    ]);
    assert_eq!(
        code, 2,
        "the checkpoint itself is no place for a GIF: {stderr}"
    );
}

#[test]
fn a_closed_stdout_ends_concomm_quietly_not_with_a_panic() {
    // Regression: `concomm keys | head -3` panicked ("failed printing to
    // stdout: Broken pipe") with exit code 101.
    use std::io::Read;
    use std::process::Stdio;
    let mut child = Command::new(env!("CARGO_BIN_EXE_concomm"))
        .arg("keys")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take()); // the reader goes away before concomm writes
    let status = child.wait().unwrap();
    let mut stderr = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut stderr)
        .unwrap();
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_ne!(status.code(), Some(101), "{stderr}");
}
