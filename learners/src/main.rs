//! `concomm`: train and evaluate the native learners on the mobile-sensing world.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand};

use learners::checkpoint;
use learners::eval::{EvalResult, EvalSetup, MessageMode, ReferenceFleet};
use learners::train::Trainer;
use learners::{Algo, LearnError, TrainConfig};

/// Train ConComm, ConComm (no MI) or DDPG on the mobile-sensing world, and
/// evaluate saved policies. Every run folder holds config.toml (the full
/// resolved config), metrics.csv (one row per evaluation; schema in
/// docs/metrics.md), checkpoint.safetensors + replay-STEP.safetensors (resume
/// exactly with --resume), summary.json, learning_curve.png, visits.png and
/// TensorBoard event files (`tensorboard --logdir results/` to watch runs).
#[derive(Parser)]
#[command(name = "concomm", version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Train a learner (or continue one with --resume).
    Train(TrainArgs),
    /// Run the execution phase of a saved policy: no exploration, fixed seeds.
    Eval(EvalArgs),
    /// Run a reference fleet (greedy or random, no learning) through the
    /// execution-phase protocol of a config: the numbers a learner must beat.
    Reference(ReferenceArgs),
    /// List every config key with its default value.
    Keys,
    /// Time one training update and one acting step (JSON on stdout).
    BenchUpdate(BenchArgs),
}

/// Where a run's config comes from: defaults, then the scenario, then a
/// file, then the map and `--set` flags (shared by `train` and `reference`).
#[derive(clap::Args)]
struct ConfigArgs {
    /// TOML config file (training fields, and the world under `[world]`).
    #[arg(long)]
    config: Option<PathBuf>,
    /// World scenario: paper (12 vehicles, 40 x 40) or scale (128, 80 x 80).
    #[arg(long)]
    scenario: Option<String>,
    /// Event map: `procedural` (embedded default), `vienna` (the real street
    /// graph in ../shared/data or $CONCOMM_DATA_DIR), a street-graph .csv or
    /// a saved map .json.
    #[arg(long)]
    map: Option<String>,
    /// Override one config key, e.g. --set rho=0.25 --set world.comm.dropout=0.1.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
}

impl ConfigArgs {
    fn given(&self) -> bool {
        self.config.is_some()
            || self.scenario.is_some()
            || self.map.is_some()
            || !self.sets.is_empty()
    }
}

/// The learners as the command line names them (the library's [`Algo`]
/// stays free of CLI types).
#[derive(Clone, Copy, clap::ValueEnum)]
enum AlgoArg {
    /// Learned messages plus the mutual-information reward (rho > 0)
    Concomm,
    /// ConComm with rho = 0: messages, no MI reward
    ConcommNomi,
    /// Independent DDPG: no messages
    Ddpg,
}

impl From<AlgoArg> for Algo {
    fn from(a: AlgoArg) -> Self {
        match a {
            AlgoArg::Concomm => Algo::Concomm,
            AlgoArg::ConcommNomi => Algo::ConcommNomi,
            AlgoArg::Ddpg => Algo::Ddpg,
        }
    }
}

#[derive(clap::Args)]
struct TrainArgs {
    /// Learner to train.
    #[arg(long, value_enum)]
    algo: Option<AlgoArg>,
    #[command(flatten)]
    source: ConfigArgs,
    /// Environment steps to train for (default 30000: the main job, configs/directional.toml
    /// with the update on both cores, takes about a minute and a half on two cores).
    #[arg(long)]
    steps: Option<u64>,
    /// Seed of everything random in the run.
    #[arg(long)]
    seed: Option<u64>,
    /// Run folder (default results/concomm; not with --resume, which writes
    /// into the folder it continues).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Continue the run in this folder exactly where it stopped (--steps may raise its length).
    #[arg(long, value_name = "DIR")]
    resume: Option<PathBuf>,
    /// Replace a finished or stopped run already in --out.
    #[arg(long)]
    overwrite: bool,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

#[derive(clap::Args)]
struct EvalArgs {
    /// A checkpoint.safetensors written by `concomm train`. Its deployed
    /// policy plays: the last networks, or under `deploy =
    /// "last-within-aim"` those of the last evaluation that met the aim.
    #[arg(long)]
    checkpoint: PathBuf,
    /// Play the networks as training left them, not the deployed snapshot
    /// (the same networks unless the run trained with `deploy =
    /// "last-within-aim"`).
    #[arg(long)]
    last_networks: bool,
    /// Evaluation episodes (the run's eval seeds first, then further fixed seeds).
    #[arg(long, default_value_t = 3)]
    episodes: usize,
    /// Steps per episode (default: the run's eval_steps).
    #[arg(long)]
    steps: Option<u32>,
    /// Write the vehicle visit counts per grid point as CSV (rows north to south).
    #[arg(long)]
    heatmap: Option<PathBuf>,
    /// Write the first episode (the run's first eval seed, normal messages)
    /// as an animated GIF: event intensity, stations, sensing circles,
    /// vehicles coloured by battery, the step and hour; one frame per step
    /// of --steps, 10 a second. With --gif alone no evaluation is printed.
    #[arg(long)]
    gif: Option<PathBuf>,
    /// What the moving actors receive as m_g: `normal`, `zero` (channel
    /// cut) or `shuffle` (the aggregate of a step T/2 away in a normal run
    /// of the same episode). Several, comma-separated, compares them.
    #[arg(long, default_value = "normal", value_delimiter = ',')]
    messages: Vec<String>,
    /// Evaluate with this battery penalty c instead of the run's own (the
    /// paper's Fig. 9 trains with c in {0, 20, 40, 80} and evaluates every
    /// policy with c = 40). Only the reward changes, not what vehicles see.
    #[arg(long)]
    penalty: Option<f32>,
    /// Evaluate behind the battery shield (`reserve`: a move after which a
    /// vehicle could not reach a station in time becomes the move to its
    /// nearest station) or without it (`none`), instead of the run's own
    /// `world.shield`. Only the executed moves change, not what vehicles see.
    #[arg(long)]
    shield: Option<String>,
    /// Print one JSON object per message mode on stdout instead of text.
    #[arg(long)]
    json: bool,
    /// Linear probes of what the messages carry: ridge regressions from the
    /// observation, the message sent and the aggregate received to the
    /// vehicle's position, battery, local and map-wide event level and the
    /// hour, fitted on the first half of the --episodes and scored (R²) on
    /// the rest. Give --episodes 10 or more.
    #[arg(long)]
    probe: bool,
}

#[derive(clap::Args)]
struct ReferenceArgs {
    /// Reference fleet: `greedy` (recharge when needed, else climb to the
    /// brightest observed cell) or `random` moves.
    #[arg(long, default_value = "greedy")]
    fleet: String,
    /// The world and eval fields of a config, as for `train`.
    #[command(flatten)]
    source: ConfigArgs,
    /// Print one JSON object on stdout instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
struct BenchArgs {
    /// Learner.
    #[arg(long, value_enum, default_value = "concomm")]
    algo: AlgoArg,
    /// Timed updates, in 5 rounds, each followed by the one-thread sgemm
    /// reference (the update's share of sgemm is the median of the rounds').
    #[arg(long, default_value_t = 200)]
    iters: usize,
    /// Parts of the minibatch in an update (the config's `update_shards`).
    #[arg(long, default_value_t = 1)]
    update_shards: usize,
    /// Threads for the parts and the evaluations (the config's `threads`).
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Vector extension for the networks' loops and products: the widest
    /// the CPU has, or a narrower one to measure what a machine without
    /// AVX-512 gets (results are the same on every path).
    #[arg(long, value_enum, default_value = "best")]
    vector_path: VectorPathArg,
}

/// `--vector-path`.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum VectorPathArg {
    /// The widest the CPU has.
    Best,
    /// AVX-512 (F, BW, DQ, VL).
    Avx512,
    /// AVX2 with FMA.
    Avx2,
    /// The build's baseline (SSE2), with ndarray's matrixmultiply products.
    Baseline,
}

/// `--map` as world-layer flags (`map.source` and `map.path`; the names
/// are env-core's, `env_core::config::named_map`).
fn map_flags(map: &str) -> Result<Vec<(String, serde_json::Value)>, LearnError> {
    let (source, path) =
        env_core::config::named_map(map, &env_core::config::data_dir()).map_err(|_| {
            LearnError::Usage(format!(
                "--map `{map}`: expected procedural, vienna, a street-graph .csv or a map .json"
            ))
        })?;
    Ok(vec![
        ("map.source".to_string(), source.name().into()),
        ("map.path".to_string(), path.into()),
    ])
}

/// The run's config, built as every front end builds one
/// (`env_core::ConfigLayers`): defaults, then `--scenario`, then the file,
/// then the flags (`--map`, `--algo`, `--steps`, `--seed`), then `--set`,
/// validated once after the last. The file holds the training keys at its
/// top level and the world under `[world]`.
fn build_config(
    a: &ConfigArgs,
    algo: Option<Algo>,
    steps: Option<u64>,
    seed: Option<u64>,
) -> Result<TrainConfig, LearnError> {
    let mut file_text = None;
    let mut file = match &a.config {
        Some(p) => {
            let limit = env_core::files::CONFIG_FILE_LIMIT;
            let text =
                env_core::files::read_text_limited(p, limit).map_err(|source| LearnError::Io {
                    action: "could not read config",
                    path: p.clone(),
                    source,
                })?;
            let value = env_core::config::toml_to_value(&text)?;
            file_text = Some((p.clone(), text));
            value
        }
        None => serde_json::json!({}),
    };
    // A world key at a training file's top level is the likeliest slip
    // (a world config's layout): say where it belongs.
    if let (Some((path, _)), Some(o)) = (&file_text, file.as_object()) {
        let world_keys = env_core::WorldConfig::keys();
        if let Some((k, v)) = o.iter().find(|(k, _)| {
            *k == "scenario"
                || env_core::WorldConfig::is_key(k)
                || world_keys.iter().any(|w| w.starts_with(&format!("{k}.")))
        }) {
            let place = if v.is_object() {
                format!("as the table [world.{k}]")
            } else {
                format!("as `{k} = ...` after a [world] line")
            };
            return Err(LearnError::Usage(format!(
                "{}: `{k}` is a world key; a concomm config holds it under [world], {place} \
                 (the README's Configuration has every spelling)",
                path.display()
            )));
        }
    }
    // A value of the wrong type is named with its key and where the file
    // has it (serde's own message names neither).
    if let Some((path, text)) = &file_text {
        if let Some(key) = TrainConfig::first_bad_value(&file) {
            let leaf = key.rsplit('.').next().unwrap_or(&key);
            let line = text
                .lines()
                .position(|l| {
                    l.trim_start()
                        .strip_prefix(leaf)
                        .is_some_and(|rest| rest.trim_start().starts_with('='))
                })
                .map_or(String::new(), |i| format!(":{}", i + 1));
            if let Err(err) = TrainConfig::from_value(file.clone()) {
                return Err(LearnError::Usage(format!(
                    "{}{line}: `{key}`: {}",
                    path.display(),
                    err.to_string()
                        .trim_start_matches("could not parse config: ")
                )));
            }
        }
    }
    let world_file = file.as_object_mut().and_then(|o| o.remove("world"));
    let mut world_sets = Vec::new();
    let mut train_sets = Vec::new();
    for kv in &a.sets {
        let (k, v) = kv
            .split_once('=')
            .map(|(k, v)| (k.trim(), v.trim()))
            .ok_or_else(|| LearnError::Usage(format!("--set `{kv}`: expected KEY=VALUE")))?;
        match k.strip_prefix("world.") {
            Some(world_key)
                if !env_core::WorldConfig::is_key(world_key) && TrainConfig::is_key(world_key) =>
            {
                return Err(LearnError::Usage(format!(
                    "--set `{kv}`: `{world_key}` is a training key, written without `world.`; did you mean --set {world_key}={v}?"
                )))
            }
            Some(world_key) if !env_core::WorldConfig::is_key(world_key) => {
                // Named as typed, with its prefix (the world's own error
                // would suggest a spelling --set refuses).
                let keys: Vec<String> = env_core::WorldConfig::keys()
                    .iter()
                    .map(|w| format!("world.{w}"))
                    .collect();
                return Err(LearnError::Usage(format!(
                    "--set `{kv}`: unknown config key `{k}`{} (`concomm keys` lists every key)",
                    env_core::config::did_you_mean(k, &keys)
                )));
            }
            Some(world_key) => world_sets.push((world_key.to_string(), v.to_string())),
            None => train_sets.push((k, v)),
        }
    }
    let world = env_core::ConfigLayers {
        scenario: a.scenario.clone(),
        file: world_file,
        flags: match &a.map {
            Some(m) => map_flags(m)?,
            None => Vec::new(),
        },
        sets: world_sets,
    }
    .resolve()?;
    let mut cfg = TrainConfig::from_value(file)?;
    cfg.world = world.into_inner();
    if let Some(algo) = algo {
        cfg.algo = algo;
    }
    if let Some(s) = steps {
        cfg.set("total_steps", &s.to_string())?;
    }
    if let Some(s) = seed {
        cfg.seed = s;
    }
    // Validated once, after every override (regression: each --set was
    // validated alone, so map.source before map.path failed).
    cfg.set_all(&train_sets)?;
    Ok(cfg)
}

/// Regression: a checkpoint of another run (another algorithm, seed or map)
/// dropped into a run folder was resumed, and `config.toml` silently
/// rewritten to the other run's config.
fn check_folder_config(dir: &Path, ckpt: &TrainConfig) -> Result<(), LearnError> {
    let path = dir.join("config.toml");
    let Ok(text) = env_core::files::read_text_limited(&path, env_core::files::CONFIG_FILE_LIMIT)
    else {
        return Ok(()); // no config.toml yet (a kill before it was written): the checkpoint's is used
    };
    let folder = TrainConfig::from_toml_str(&text).map_err(|e| {
        LearnError::Config(format!("{}: not a valid run config: {e}", path.display()))
    })?;
    let same = TrainConfig {
        total_steps: ckpt.total_steps, // --steps may lengthen a run
        ..folder.clone()
    };
    if &same != ckpt {
        return Err(LearnError::Usage(format!(
            "{} (algo {}, seed {}) does not match the checkpoint beside it (algo {}, seed {}): the folder mixes two runs; resume from the run's own folder",
            path.display(),
            folder.algo.name(),
            folder.seed,
            ckpt.algo.name(),
            ckpt.seed
        )));
    }
    Ok(())
}

fn train(a: TrainArgs) -> Result<(), LearnError> {
    // Held until training ends: one writer per run folder.
    let (mut trainer, out, _lock) = match &a.resume {
        Some(dir) => {
            if a.algo.is_some() || a.source.given() || a.seed.is_some() {
                return Err(LearnError::Usage(
                    "--resume continues a run with its own config; only --steps and --quiet may be given with it".into(),
                ));
            }
            if let Some(out) = &a.out {
                // Regression: --out was silently ignored and the run continued in DIR.
                return Err(LearnError::Usage(format!(
                    "--resume {} continues in that folder; --out {} cannot be given with it (copy the folder first to continue elsewhere)",
                    dir.display(),
                    out.display()
                )));
            }
            // Locked before anything is read (a folder that does not exist
            // is left to resume's own error, not created).
            let lock = if dir.is_dir() {
                Some(learners::lock::lock_run_folder(dir)?)
            } else {
                None
            };
            let mut t = Trainer::resume(dir)?;
            check_folder_config(dir, &t.state.cfg)?;
            learners::run_folder::mark(dir)?; // a run made before the marker existed
            checkpoint::remove_stale_files(dir, &checkpoint::replay_file(t.state.step))?;
            if let Some(s) = a.steps {
                if s < t.state.step {
                    return Err(LearnError::Usage(format!(
                        "--steps {s} is below the {} steps already trained",
                        t.state.step
                    )));
                }
                // Through the config's own check: a value past its bound was
                // written into checkpoints that could not be read back.
                t.state.cfg.set("total_steps", &s.to_string())?;
            }
            eprintln!(
                "resuming {} at step {} of {}",
                dir.display(),
                t.state.step,
                t.state.cfg.total_steps
            );
            (t, dir.clone(), lock)
        }
        None => {
            let cfg = build_config(&a.source, a.algo.map(Algo::from), a.steps, a.seed)?;
            let out = a
                .out
                .clone()
                .unwrap_or_else(|| PathBuf::from("results/concomm"));
            // The trainer first: a config that cannot run leaves no folder
            // behind, and an old run is not removed for it.
            let trainer = Trainer::new(cfg)?;
            learners::run_folder::check_new_run_folder(&out)?;
            // Locked before the folder is looked at or cleared (regression:
            // two runs started into one --out both exited 0 and one was lost).
            let lock = learners::lock::lock_run_folder(&out)?;
            // Checked again under the lock (a file may have come meanwhile),
            // and marked before anything is removed for --overwrite.
            learners::run_folder::check_new_run_folder(&out)?;
            learners::run_folder::mark(&out)?;
            if out.join(checkpoint::CHECKPOINT_FILE).exists() {
                if !a.overwrite {
                    return Err(LearnError::Usage(format!(
                        "{} already holds a run; continue it with --resume {}, replace it with --overwrite, or choose another --out",
                        out.display(),
                        out.display()
                    )));
                }
                learners::run_folder::clear_for_overwrite(&out)?;
            }
            std::fs::create_dir_all(&out).map_err(|source| LearnError::Io {
                action: "could not create",
                path: out.clone(),
                source,
            })?;
            (trainer, out, Some(lock))
        }
    };
    env_core::files::write_atomically(
        &out.join("config.toml"),
        trainer.state.cfg.to_toml_string().as_bytes(),
    )?;
    eprintln!(
        "training {} (seed {}) for {} steps on {} ({} vehicles); results in {}",
        trainer.state.cfg.algo.name(),
        trainer.state.cfg.seed,
        trainer.state.cfg.total_steps,
        trainer.state.map.provenance,
        trainer.state.cfg.world.num_vehicles,
        out.display()
    );
    trainer.run(Some(&out), !a.quiet)?;
    let (summary, eval) = trainer.summary()?;
    let text = serde_json::to_string_pretty(&summary).unwrap_or_default();
    env_core::files::write_atomically(&out.join("summary.json"), text.as_bytes())?;
    let title = format!(
        "{}, training seed {}, after {} env steps: the final execution phase",
        trainer.state.cfg.algo.name(),
        trainer.state.cfg.seed,
        trainer.state.step
    );
    env_core::files::write_atomically(
        &out.join("visits.png"),
        &learners::plot::visit_map_png(&eval.visits, &trainer.state.map, &title)?,
    )?;
    print_summary(&summary);
    println!(
        "  pictures: {} and {}",
        out.join("learning_curve.png").display(),
        out.join("visits.png").display()
    );
    Ok(())
}

fn print_summary(s: &serde_json::Value) {
    let f = |k: &str| s[k].as_f64().unwrap_or(f64::NAN);
    println!(
        "\n{} after {} steps, execution phase on {} fixed seeds (per vehicle and step):",
        s["algo"].as_str().unwrap_or("?"),
        s["steps"],
        s["eval_seeds"].as_array().map(|a| a.len()).unwrap_or(0)
    );
    println!(
        "  sensing {:.3}   penalty {:.3}   average reward {:.3}   coverage {:.1}%",
        f("sensing_per_vehicle_step"),
        f("penalty_per_vehicle_step"),
        f("avg_reward_per_vehicle_step"),
        100.0 * f("coverage")
    );
    if let Some(step) = s["deployed_step"].as_u64() {
        // Under deploy = "last-within-aim" these are not the last networks'.
        println!(
            "  the deployed policy: the networks of step {step} (deploy = \"last-within-aim\")"
        );
    }
    println!("  (our world and maps: not the paper's numbers)");
}

/// Refuses an output `path` that is one of the run's own files beside
/// `checkpoint` (regression: `--heatmap` given the checkpoint's own path
/// wrote CSV over it).
fn refuse_run_file(path: &Path, checkpoint: &Path) -> Result<(), LearnError> {
    let folder = |p: &Path| {
        let parent = p.parent().filter(|d| !d.as_os_str().is_empty());
        std::fs::canonicalize(parent.unwrap_or(Path::new("."))).ok()
    };
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned());
    let ours = |n: &str| {
        checkpoint.file_name().is_some_and(|c| c == n) || learners::run_folder::is_run_file(n)
    };
    match (name, folder(path), folder(checkpoint)) {
        (Some(n), Some(a), Some(b)) if a == b && ours(&n) => Err(LearnError::Usage(format!(
            "{}: that is one of the run's own files; write the output elsewhere (e.g. visits.csv outside the run folder, or another name)",
            path.display()
        ))),
        _ => Ok(()),
    }
}

/// The most episodes one `concomm eval` runs (each is a full episode of
/// the world; the paper's figures use 3).
const MAX_EVAL_EPISODES: usize = 10_000;
/// The most steps per episode of `concomm eval --steps` (the paper's
/// heat map uses 1,000; the message log grows with the steps).
const MAX_EVAL_STEPS: u32 = 100_000;

fn eval(a: EvalArgs) -> Result<(), LearnError> {
    if a.episodes == 0 {
        return Err(LearnError::Usage("--episodes must be at least 1".into()));
    }
    if a.steps == Some(0) {
        return Err(LearnError::Usage("--steps must be at least 1".into()));
    }
    // Bounded before any work or allocation (regression: --episodes
    // 18446744073709551615 panicked on capacity overflow, and --steps 1e8
    // aborted allocating the message log).
    if a.episodes > MAX_EVAL_EPISODES {
        return Err(LearnError::Usage(format!(
            "--episodes: expected 1 to {MAX_EVAL_EPISODES}, got {}",
            a.episodes
        )));
    }
    if let Some(steps) = a.steps.filter(|&s| s > MAX_EVAL_STEPS) {
        return Err(LearnError::Usage(format!(
            "--steps: expected 1 to {MAX_EVAL_STEPS} steps per episode, got {steps}"
        )));
    }
    let modes = a
        .messages
        .iter()
        .map(|m| MessageMode::parse(m.trim()))
        .collect::<Result<Vec<_>, _>>()?;
    if let Some(path) = &a.gif {
        refuse_run_file(path, &a.checkpoint)?;
    }
    if let Some(path) = &a.heatmap {
        refuse_run_file(path, &a.checkpoint)?;
        refuse_run_file(&path.with_extension("png"), &a.checkpoint)?;
    }
    let (mut cfg, nets, st) = if a.last_networks {
        checkpoint::load_networks(&a.checkpoint)?
    } else {
        checkpoint::load_deployed_networks(&a.checkpoint)?
    };
    let map = checkpoint::checked_map(&cfg, &st)?;
    if let Some(c) = a.penalty {
        if !c.is_finite() || c < 0.0 {
            return Err(LearnError::Usage(format!(
                "--penalty: expected a finite battery penalty >= 0, got {c}"
            )));
        }
        cfg.set("world.depletion_penalty", &c.to_string())?;
    }
    if let Some(shield) = &a.shield {
        cfg.set("world.shield", &format!("\"{shield}\""))?;
    }
    let mut setup = EvalSetup::from_config(&cfg, map)?;
    setup.seeds = (0..a.episodes)
        .map(|i| cfg.eval_seeds.get(i).copied().unwrap_or(10_000 + i as u64))
        .collect();
    setup.steps = a.steps.unwrap_or(cfg.eval_steps);
    if a.probe {
        let data = learners::probe::collect(&nets, &setup)?;
        let report = learners::probe::probe(&data, setup.seeds.len() / 2)?;
        if a.json {
            println!("{}", learners::probe::report_json(&report));
        } else {
            println!("{}", learners::probe::report_text(&report));
        }
        return Ok(());
    }
    if let Some(path) = &a.gif {
        let frames = learners::animate::episode_gif(&nets, &setup, setup.seeds[0], path)?;
        eprintln!(
            "  {frames} frames of episode seed {} written to {}",
            setup.seeds[0],
            path.display()
        );
        if a.heatmap.is_none() && a.messages == ["normal"] && !a.json {
            return Ok(()); // only the animation was asked for
        }
    }
    let pool = Trainer::pool_for(cfg.threads)?;
    let mut first = None;
    for mode in modes {
        setup.messages = mode;
        let r = learners::eval::evaluate(&nets, &setup, &pool)?;
        if a.json {
            println!("{}", eval_json(cfg.algo.name(), mode.name(), &setup, &r));
        } else {
            println!(
                "{} policy, {} episodes x {} steps, no exploration, messages {} (per vehicle and step):",
                cfg.algo.name(),
                setup.seeds.len(),
                setup.steps,
                mode.name()
            );
            print_eval(&r);
        }
        first.get_or_insert(r);
    }
    if let (Some(path), Some(r)) = (a.heatmap, first) {
        write_heatmap(&path, &r.visits, cfg.world.width, cfg.world.height)?;
        let png = path.with_extension("png");
        let title = format!(
            "{} policy, {} episodes of {} steps, seeds {:?}",
            cfg.algo.name(),
            setup.seeds.len(),
            setup.steps,
            setup.seeds
        );
        env_core::files::write_atomically(
            &png,
            &learners::plot::visit_map_png(&r.visits, &setup.map, &title)?,
        )?;
        if !a.json {
            println!(
                "  visit counts written to {} (picture: {})",
                path.display(),
                png.display()
            );
        }
    }
    Ok(())
}

fn print_eval(r: &EvalResult) {
    println!(
        "  sensing {:.3}   penalty {:.3}   average reward {:.3}   coverage {:.1}%",
        r.sensing,
        r.penalty,
        r.avg_reward,
        100.0 * r.coverage
    );
    println!(
        "  depletion events {:.0} per million vehicle-steps",
        r.depletions_per_million
    );
    println!("{}", learners::eval::diagnostics_text(r));
}

fn eval_json(algo: &str, messages: &str, setup: &EvalSetup, r: &EvalResult) -> serde_json::Value {
    serde_json::json!({
        "algo": algo,
        "messages": messages,
        "episodes": setup.seeds.len(),
        "steps": setup.steps,
        "sensing_per_vehicle_step": r.sensing,
        "penalty_per_vehicle_step": r.penalty,
        "depletions_per_million_vehicle_steps": r.depletions_per_million,
        "avg_reward_per_vehicle_step": r.avg_reward,
        "coverage": r.coverage,
        "diagnostics": learners::eval::diagnostics_json(r),
    })
}

fn reference(a: ReferenceArgs) -> Result<(), LearnError> {
    let fleet = match a.fleet.as_str() {
        "greedy" => ReferenceFleet::Greedy,
        "random" => ReferenceFleet::Random,
        other => {
            return Err(LearnError::Usage(format!(
                "--fleet `{other}`: expected greedy or random"
            )))
        }
    };
    let cfg = build_config(&a.source, None, None, None)?;
    let map = std::sync::Arc::new(env_core::EventMap::build(&cfg.world)?);
    let setup = EvalSetup::from_config(&cfg, map)?;
    let pool = Trainer::pool_for(cfg.threads)?;
    let r = learners::eval::evaluate_reference(fleet, &setup, &pool)?;
    if a.json {
        println!("{}", eval_json(&a.fleet, "none", &setup, &r));
    } else {
        println!(
            "{} fleet, {} episodes x {} steps (per vehicle and step):",
            a.fleet,
            setup.seeds.len(),
            setup.steps
        );
        print_eval(&r);
    }
    Ok(())
}

fn write_heatmap(path: &Path, visits: &[u64], w: usize, h: usize) -> Result<(), LearnError> {
    let mut text = String::new();
    for j in (0..h).rev() {
        let row: Vec<String> = (0..w).map(|i| visits[j * w + i].to_string()).collect();
        text.push_str(&row.join(","));
        text.push('\n');
    }
    env_core::files::write_atomically(path, text.as_bytes())?;
    Ok(())
}

fn keys() {
    let cfg = TrainConfig::default();
    let v = cfg.to_value();
    if let Some(o) = v.as_object() {
        for (k, val) in o {
            if k != "world" {
                println!("{k} = {val}");
            }
        }
    }
    let w = cfg.world.to_value();
    for k in env_core::WorldConfig::keys() {
        let mut node = &w;
        for part in k.split('.') {
            node = &node[part];
        }
        println!("world.{k} = {node}");
    }
}

fn bench(a: BenchArgs) -> Result<(), LearnError> {
    use learners::nn::simd::{self, Path};
    let cfg = TrainConfig {
        algo: a.algo.into(),
        warmup_steps: 300,
        total_steps: 1_000_000,
        update_shards: a.update_shards,
        threads: a.threads,
        ..TrainConfig::default()
    };
    cfg.validate()?;
    let path = match a.vector_path {
        VectorPathArg::Best => Path::best(),
        VectorPathArg::Avx512 => Path::Avx512,
        VectorPathArg::Avx2 => Path::Avx2,
        VectorPathArg::Baseline => Path::Baseline,
    };
    if !path.available() {
        return Err(LearnError::Usage(format!(
            "--vector-path {}: this CPU lacks it (its widest is {})",
            path.name(),
            Path::best().name()
        )));
    }
    simd::force(Some(path));
    let mut t = Trainer::new(cfg)?;
    for _ in 0..300 {
        t.step_once()?;
    }
    let mut rng = env_core::rng::SplitMix64::new(1);
    let pool = Trainer::pool_for(a.threads)?;
    let flop = update_matmul_flop(&t.state.agent.nets, t.state.cfg.batch_size);
    // Updates and the one-thread sgemm reference alternate in rounds, and
    // the update's share of sgemm is taken per round: on a shared VM the
    // machine's speed drifts within a minute, and a ratio of two numbers
    // measured minutes apart would carry that drift.
    const ROUNDS: usize = 5;
    let per_round = a.iters.div_ceil(ROUNDS).max(1);
    let (mut update_total_s, mut shares, mut sgemm_rates) = (0.0, Vec::new(), Vec::new());
    for _ in 0..ROUNDS {
        let start = std::time::Instant::now();
        pool.install(|| -> Result<(), LearnError> {
            for _ in 0..per_round {
                t.state.agent.update(&t.state.replay, &mut rng)?;
            }
            Ok(())
        })?;
        let round_s = start.elapsed().as_secs_f64();
        update_total_s += round_s;
        let sgemm = sgemm_rate(1024, 1024, 1024, 2);
        shares.push(flop / (round_s / per_round as f64) / 1e9 / sgemm);
        sgemm_rates.push(sgemm);
    }
    let update_s = update_total_s / (ROUNDS * per_round) as f64;
    let n = t.state.world.num_vehicles();
    let obs = t.state.world.observations().to_vec();
    let mut acting = learners::acting::ActingState::new(&t.state.agent.nets, n);
    let mut unit = vec![0.0; 2 * n];
    let reps = 2000;
    let start = std::time::Instant::now();
    for _ in 0..reps {
        acting.listen(&t.state.agent.nets, &t.state.world)?;
        acting.act(&t.state.agent.nets, &obs, &mut unit, |_| {});
    }
    let act_s = start.elapsed().as_secs_f64() / reps as f64;
    let start = std::time::Instant::now();
    let loop_steps = 300;
    for _ in 0..loop_steps {
        t.step_once()?;
    }
    let loop_rate = loop_steps as f64 / start.elapsed().as_secs_f64();
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let sgemm_large = median(&mut sgemm_rates);
    let sgemm_update_shape = sgemm_rate(256, 64, 192, 2000);
    println!(
        "{}",
        serde_json::json!({
            "algo": Algo::from(a.algo).name(),
            "batch": t.state.cfg.batch_size,
            "update_shards": t.state.cfg.update_shards,
            "vector_path": simd::current().name(),
            "threads": t.state.cfg.threads,
            "update_ms": update_s * 1e3,
            "update_mflop": flop / 1e6,
            "update_gflop_per_s": flop / update_s / 1e9,
            "sgemm_1024_gflop_per_s": sgemm_large,
            "update_share_of_sgemm": median(&mut shares.clone()),
            "update_share_of_sgemm_rounds": shares,
            "sgemm_256x64x192_gflop_per_s": sgemm_update_shape,
            "act_us": act_s * 1e6,
            "loop_env_steps_per_s": loop_rate,
        })
    );
    Ok(())
}

/// Floating-point operations (2 per multiply-add) of the matrix products
/// of one update with `seq_len = 1`, counted from the networks' shapes in
/// the order `Agent::update` runs them: the variation network forward and
/// backward; the target actor and target critic forward; the critic
/// forward and backward; the communication actor, the actor and the critic
/// forward again for the actors' gradient, the critic's input-only
/// backward, the actor's and the communication actor's backward. The
/// elementwise work (gates, activations, Adam) is left out: it is a few
/// percent. The twin critic, when on, adds its forward and backward.
fn update_matmul_flop(nets: &learners::networks::Networks, batch: usize) -> f64 {
    use learners::nn::{Mlp, RecurrentNet};
    let b = batch as f64;
    let forward = |n: &RecurrentNet<f32>| {
        let (i, h, o) = (
            n.fc.inputs() as f64,
            n.gru.hidden() as f64,
            n.head.outputs() as f64,
        );
        2.0 * b * (i * h + 6.0 * h * h + h * o)
    };
    // Weight gradients cost what the forward did; the input gradients run
    // back through the head and the GRU's input weights, and through the
    // first layer only when its input gradient is wanted.
    let backward = |n: &RecurrentNet<f32>, weights: bool, dx: bool| {
        let (i, h, o) = (
            n.fc.inputs() as f64,
            n.gru.hidden() as f64,
            n.head.outputs() as f64,
        );
        let w = if weights { forward(n) } else { 0.0 };
        w + 2.0 * b * (o * h + 3.0 * h * h) + if dx { 2.0 * b * h * i } else { 0.0 }
    };
    let mlp = |m: &Mlp<f32>| {
        let layer = |l: &learners::nn::Linear<f32>| 2.0 * b * (l.inputs() * l.outputs()) as f64;
        let fwd: f64 = m.layers.iter().map(layer).sum();
        let dx: f64 = m.layers.iter().skip(1).map(layer).sum();
        2.0 * fwd + dx
    };
    let mut total = forward(&nets.actor_target) + forward(&nets.critic_target);
    total += forward(&nets.critic) + backward(&nets.critic, true, false);
    total += forward(&nets.actor) + forward(&nets.critic) + backward(&nets.critic, false, true);
    if let Some(q) = &nets.variation {
        total += mlp(q);
    }
    if let Some(c) = &nets.comm {
        total += forward(c) + backward(c, true, false);
    }
    total += backward(&nets.actor, true, nets.comm.is_some());
    if let Some((c2, c2t)) = &nets.twin {
        total += forward(c2t) + forward(c2) + backward(c2, true, false);
    }
    total
}

/// One-thread sgemm rate (GFLOP/s) of ndarray's matrix product on
/// [m, k] x [k, n], the kernel every layer here runs on.
fn sgemm_rate(m: usize, k: usize, n: usize, reps: usize) -> f64 {
    let a =
        ndarray::Array2::<f32>::from_shape_fn((m, k), |(i, j)| ((i * 7 + j * 3) % 11) as f32 * 0.1);
    let bm =
        ndarray::Array2::<f32>::from_shape_fn((k, n), |(i, j)| ((i * 5 + j) % 13) as f32 * 0.1);
    let mut c = ndarray::Array2::<f32>::zeros((m, n));
    ndarray::linalg::general_mat_mul(1.0, &a, &bm, 0.0, &mut c);
    let start = std::time::Instant::now();
    for _ in 0..reps {
        ndarray::linalg::general_mat_mul(1.0, &a, &bm, 0.0, &mut c);
    }
    std::hint::black_box(&c);
    2.0 * (m * k * n * reps) as f64 / start.elapsed().as_secs_f64() / 1e9
}

/// Lets a closed stdout end the process as it ends other Unix tools (the
/// default SIGPIPE action), instead of Rust's ignored SIGPIPE turning it
/// into a panic in `println!` (regression: `concomm keys | head` panicked).
fn quiet_on_closed_pipe() {
    #[cfg(unix)]
    // SAFETY: restoring a signal's default action at the start of `main`,
    // before any thread exists, is what every C tool does implicitly.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

fn main() -> ExitCode {
    quiet_on_closed_pipe();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Train(a) => train(a),
        Command::Eval(a) => eval(a),
        Command::Reference(a) => reference(a),
        Command::Keys => {
            keys();
            Ok(())
        }
        Command::BenchUpdate(a) => bench(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}
