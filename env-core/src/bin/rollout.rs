//! `rollout`: builds a world, rolls out the random and the greedy reference
//! policies, prints a summary and writes it to a results folder.
//!
//! Rows stream to `steps.csv` as they come (memory stays flat for any
//! `--steps`); the file appears only when the rollout finishes.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use env_core::policy::{greedy_actions, random_actions};
use env_core::{ConfigLayers, World};

/// Roll out the random and the greedy reference policies in the
/// mobile-sensing world and write what they reach.
///
/// Writes DIR/config.toml (the resolved config), DIR/map.json (the event
/// map), DIR/steps.csv (one row per policy and step) and DIR/summary.json.
/// The config is built as everywhere in the project (`ConfigLayers`): the
/// scenario, then `--config`, then each `--set`, validated once after the
/// last.
#[derive(clap::Parser)]
#[command(name = "rollout", version)]
struct Args {
    /// World config (TOML or JSON); it may name its own `scenario`.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Base scenario before --config and --set: paper or scale (default: the
    /// config file's, else paper; naming another than the file's is an error).
    #[arg(long, value_name = "NAME")]
    scenario: Option<String>,
    /// Steps per policy.
    #[arg(long, value_name = "N", default_value_t = 1000, value_parser = positive_steps)]
    steps: u32,
    /// Reset seed.
    #[arg(long, value_name = "S", default_value_t = 0)]
    seed: u64,
    /// Results folder.
    #[arg(long, value_name = "DIR", default_value = "results/rollout")]
    out: PathBuf,
    /// Replace the results already in --out.
    #[arg(long)]
    overwrite: bool,
    /// Override one config field, e.g. --set comm.dropout=0.1 (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE", value_parser = key_value)]
    sets: Vec<(String, String)>,
}

fn positive_steps(v: &str) -> Result<u32, String> {
    v.parse()
        .ok()
        .filter(|&s| s > 0)
        .ok_or_else(|| format!("expected a positive integer, got `{v}`"))
}

fn key_value(v: &str) -> Result<(String, String), String> {
    let (k, x) = v
        .split_once('=')
        .ok_or_else(|| format!("expected key=value, got `{v}`"))?;
    Ok((k.trim().to_string(), x.trim().to_string()))
}

#[derive(Default)]
struct Totals {
    sensing: f64,
    penalty: f64,
    coverage: f64,
}

fn run() -> Result<(), String> {
    let args = <Args as clap::Parser>::parse();
    let file = match &args.config {
        Some(path) => {
            let text = env_core::files::read_text_limited(path, env_core::files::CONFIG_FILE_LIMIT)
                .map_err(|e| format!("{}: {e}", path.display()))?;
            let v: serde_json::Value = if path.extension().is_some_and(|e| e == "json") {
                serde_json::from_str(&text).map_err(|e| e.to_string())?
            } else {
                toml::from_str(&text).map_err(|e| e.to_string())?
            };
            Some(v)
        }
        None => None,
    };
    // Validated once, after every override (regression: `--set
    // map.source=street_graph --set map.path=...` failed on the first).
    let cfg = ConfigLayers {
        scenario: args.scenario.clone(),
        file,
        flags: Vec::new(),
        sets: args.sets.clone(),
    }
    .resolve()
    .map_err(|e| e.to_string())?;
    if args.out.join("summary.json").exists() && !args.overwrite {
        return Err(format!(
            "{} already holds rollout results; replace them with --overwrite or choose another --out",
            args.out.display()
        ));
    }
    std::fs::create_dir_all(&args.out).map_err(|e| format!("{}: {e}", args.out.display()))?;
    let mut world = World::build(cfg.clone()).map_err(|e| e.to_string())?;
    env_core::files::write_atomically(
        &args.out.join("config.toml"),
        cfg.to_toml_string().as_bytes(),
    )
    .map_err(|e| e.to_string())?;
    world
        .map()
        .save(&args.out.join("map.json"))
        .map_err(|e| e.to_string())?;
    println!("map: {}", world.map().provenance);
    print_map(&world);

    let n = world.num_vehicles();
    let mut csv = env_core::files::AtomicFile::create(&args.out.join("steps.csv"))
        .map_err(|e| e.to_string())?;
    csv.write(b"policy,step,hour,team_sensing,penalty,avg_reward_per_vehicle,coverage\n")
        .map_err(|e| e.to_string())?;
    let mut summary = Vec::new();
    for policy in ["random", "greedy"] {
        world.reset(args.seed);
        let mut obs = vec![0.0; n * world.obs_dim()];
        let mut actions = vec![0.0; 2 * n];
        let mut rewards = vec![0.0; n];
        let mut totals = Totals::default();
        let started = Instant::now();
        for t in 0..args.steps {
            world.observe(&mut obs).map_err(|e| e.to_string())?;
            match policy {
                "random" => random_actions(&world, args.seed, &mut actions),
                _ => greedy_actions(&world, &obs, args.seed, &mut actions),
            }
            let info = world
                .step(&actions, &mut rewards)
                .map_err(|e| e.to_string())?;
            totals.sensing += info.team_sensing_reward as f64;
            totals.penalty += info.penalty_total as f64;
            totals.coverage += info.coverage_fraction as f64;
            let avg: f32 = rewards.iter().sum::<f32>() / n as f32;
            let row = format!(
                "{policy},{},{},{},{},{avg},{}\n",
                t + 1,
                info.hour,
                info.team_sensing_reward,
                info.penalty_total,
                info.coverage_fraction
            );
            csv.write(row.as_bytes()).map_err(|e| e.to_string())?;
            if info.truncated || info.terminated {
                world.reset(args.seed.wrapping_add(t as u64 + 1));
            }
        }
        let secs = started.elapsed().as_secs_f64();
        let per = (args.steps as f64 * n as f64).max(1.0);
        summary.push(serde_json::json!({
            "policy": policy,
            "steps": args.steps,
            "sensing_per_vehicle_step": totals.sensing / per,
            "penalty_per_vehicle_step": totals.penalty / per,
            "avg_reward_per_vehicle_step": (totals.sensing - totals.penalty) / per,
            "mean_coverage": totals.coverage / args.steps.max(1) as f64,
            "agent_steps_per_second": per / secs.max(1e-9),
        }));
    }
    csv.commit().map_err(|e| e.to_string())?;
    let text = serde_json::to_string_pretty(&serde_json::json!({
        "note": "reference policies on our world; these are not the paper's numbers",
        "seed": args.seed,
        "policies": summary,
    }))
    .map_err(|e| e.to_string())?;
    env_core::files::write_atomically(&args.out.join("summary.json"), text.as_bytes())
        .map_err(|e| e.to_string())?;

    println!(
        "\n{:<8} {:>10} {:>10} {:>12} {:>10}",
        "policy", "sensing", "penalty", "avg reward", "coverage"
    );
    for s in &summary {
        println!(
            "{:<8} {:>10.3} {:>10.3} {:>12.3} {:>9.1}%",
            s["policy"].as_str().unwrap_or(""),
            s["sensing_per_vehicle_step"].as_f64().unwrap_or(0.0),
            s["penalty_per_vehicle_step"].as_f64().unwrap_or(0.0),
            s["avg_reward_per_vehicle_step"].as_f64().unwrap_or(0.0),
            100.0 * s["mean_coverage"].as_f64().unwrap_or(0.0)
        );
    }
    println!(
        "(per vehicle and step; {} steps each; results in {})",
        args.steps,
        args.out.display()
    );
    std::io::stdout().flush().ok();
    Ok(())
}

/// Peak-hour levels as characters, north up.
fn print_map(world: &World) {
    let c = world.config();
    if c.width > 100 {
        return;
    }
    let peak = world
        .config()
        .map
        .hourly_profile
        .iter()
        .enumerate()
        .fold((0, f64::MIN), |a, (h, &p)| if p > a.1 { (h, p) } else { a })
        .0;
    let levels = world.map().hour_levels(peak);
    println!("event levels at the peak hour ({peak}:00), north up; S = station:");
    for j in (0..c.height).rev() {
        let row: String = (0..c.width)
            .map(|i| {
                let station = world
                    .map()
                    .stations
                    .iter()
                    .any(|s| s[0].round() as usize == i && s[1].round() as usize == j);
                if station {
                    'S'
                } else {
                    [' ', '.', ':', '+', '#'][levels[j * c.width + i] as usize]
                }
            })
            .collect();
        println!("  {row}");
    }
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}
