//! Checkpoints: `checkpoint.safetensors` (weights, optimiser state, MI
//! moments, hidden states, RNG state, step, format version and the config in
//! the metadata) and `replay-STEP.safetensors` (the replay buffer at that
//! step), both in the safetensors format and written atomically (temp file,
//! fsync, rename).
//!
//! The pair is one unit: the replay is written first under a step-stamped
//! name, then the checkpoint, which names its replay file, is renamed into
//! place; that rename is the commit. Older replays are deleted only after it.
//! A kill or a full disk at any point leaves the last complete checkpoint and
//! the replay it names, so `--resume` always works. Both files carry the
//! run's id and a CRC-32 of their tensor data; loading checks the checksum,
//! every size, that weights are finite and that the replay belongs to the
//! checkpoint's run, and names what is wrong.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use ndarray::Array2;
use safetensors::Dtype;

use env_core::rng::SplitMix64;
use env_core::world::WorldSnapshot;
use env_core::{EventMap, World};

use crate::acting::ActingState;
use crate::agent::Agent;
use crate::config::TrainConfig;
use crate::error::{LearnError, Result};
use crate::failpoint::failpoint;
use crate::lagrangian::Multiplier;
use crate::metrics::MetricsRow;
use crate::mi::MiEstimator;
use crate::networks::{Networks, Optimizers};
use crate::replay::{Dims, Replay};
use crate::safetensors_file::ck;
pub use crate::safetensors_file::{write_safetensors, Data, SafeTensors};
use crate::state::{DeployedSnapshot, Recent, TrainState};

/// Version of the checkpoint layout; bump when it changes. Version 2 added
/// the step-stamped replay file, run ids and data checksums; version 3
/// stores the replay's episode counters as U64 (F64 before).
pub const FORMAT_VERSION: u32 = 3;
/// The oldest format this build still reads (and resumes).
pub const OLDEST_READABLE_VERSION: u32 = 2;
/// Prefix of the deployed snapshot's tensors (`deploy = "last-within-aim"`),
/// beside the last networks' own.
const DEPLOYED: &str = "deployed";
/// File name of the checkpoint inside a run folder.
pub const CHECKPOINT_FILE: &str = "checkpoint.safetensors";

/// File name of the replay buffer saved at `step` (the checkpoint of that
/// step names it in its `replay_file` metadata).
pub fn replay_file(step: u64) -> String {
    format!("replay-{step}.safetensors")
}

/// Whether `name` is a replay file of a run folder (this layout's or
/// version 1's `replay.safetensors`).
pub fn is_replay_file(name: &str) -> bool {
    // Only replay-STEP (digits): a user's replay-notes.safetensors is not
    // ours to remove (regression: remove_stale_files deleted it).
    name == "replay.safetensors"
        || name
            .strip_prefix("replay-")
            .and_then(|n| n.strip_suffix(".safetensors"))
            .is_some_and(|step| !step.is_empty() && step.bytes().all(|b| b.is_ascii_digit()))
}

fn f32_tensor<'a>(name: impl Into<String>, data: &'a [f32]) -> (String, Vec<usize>, Data<'a>) {
    (name.into(), vec![data.len()], Data::F32(data))
}

/// Saves a run's state into `dir` (checkpoint and replay), atomically.
pub fn save(t: &TrainState, dir: &Path, wall_time: f64) -> Result<()> {
    let mut tensors = Vec::new();
    push_networks(&mut tensors, "", &t.agent.nets);
    let mut meta = BTreeMap::new();
    if let Some(d) = &t.deployed {
        push_networks(&mut tensors, DEPLOYED, &d.nets);
        meta.insert("deployed_step".into(), d.step.to_string());
    }
    for (prefix, adam) in t.agent.opt.named() {
        for k in 0..adam.m.len() {
            tensors.push(f32_tensor(format!("adam.{prefix}.m.{k}"), &adam.m[k]));
            tensors.push(f32_tensor(format!("adam.{prefix}.v.{k}"), &adam.v[k]));
        }
        meta.insert(format!("adam.{prefix}.step"), adam.step.to_string());
    }
    if let Some(mi) = &t.agent.mi {
        tensors.push((
            "mi.var_q".into(),
            vec![mi.var_q.len()],
            Data::F64(&mi.var_q),
        ));
        tensors.push((
            "mi.mean_p".into(),
            vec![mi.mean_p.len()],
            Data::F64(&mi.mean_p),
        ));
        tensors.push((
            "mi.var_p".into(),
            vec![mi.var_p.len()],
            Data::F64(&mi.var_p),
        ));
        meta.insert("mi.started".into(), mi.started.to_string());
    }
    let names = ["comm", "actor", "critic"];
    let acting = &t.acting;
    for (k, h) in acting.hidden.iter().enumerate() {
        tensors.push(f32_tensor(
            format!("state.hidden.{}", names[k]),
            h.as_slice().unwrap_or(&[]),
        ));
    }
    tensors.push(f32_tensor(
        "state.comm_hidden_in",
        acting.comm_hidden_in.as_slice().unwrap_or(&[]),
    ));
    tensors.push(f32_tensor("state.messages", &acting.messages));
    tensors.push(f32_tensor("state.received", &acting.received));
    tensors.push(f32_tensor("state.self_weight", &acting.self_weight));
    let senders: Vec<f32> = acting.sampled_sender.iter().map(|&j| j as f32).collect();
    tensors.push(f32_tensor("state.sampled_sender", &senders));
    tensors.push(f32_tensor(
        "state.sampled_direction",
        &acting.sampled_direction,
    ));
    meta.insert("format_version".into(), FORMAT_VERSION.to_string());
    meta.insert("algo".into(), t.cfg.algo.name().into());
    meta.insert("config".into(), t.cfg.to_toml_string());
    meta.insert("step".into(), t.step.to_string());
    meta.insert("episode".into(), t.episode.to_string());
    meta.insert("updates".into(), t.agent.updates.to_string());
    meta.insert("rng_state".into(), t.rng.state().to_string());
    meta.insert("wall_time_s".into(), wall_time.to_string());
    meta.insert("world".into(), json(&t.world.snapshot()));
    meta.insert("recent".into(), json(&t.recent));
    meta.insert("rows".into(), json(&t.rows));
    if let Some(m) = &t.multiplier {
        meta.insert("lagrangian".into(), json(m));
    }
    let replay_name = replay_file(t.step);
    meta.insert("replay_file".into(), replay_name.clone());
    meta.insert("run_id".into(), t.run_id.clone());
    let config_crc = config_crc32(&t.cfg);
    meta.insert("config_crc32".into(), config_crc.clone());
    meta.insert("map_crc32".into(), map_crc32(&t.map));
    std::fs::create_dir_all(dir).map_err(|source| LearnError::Io {
        action: "could not create run folder",
        path: dir.to_path_buf(),
        source,
    })?;
    // Replay first, under its own name: the checkpoint in place still names
    // the previous replay, which stays until the new checkpoint lands.
    failpoint("before_replay", t.step)?;
    failpoint("enospc_replay", t.step)?;
    save_replay(
        &t.replay,
        &dir.join(&replay_name),
        t.step,
        &t.run_id,
        &config_crc,
    )?;
    failpoint("after_replay", t.step)?;
    failpoint("enospc_checkpoint", t.step)?;
    if std::env::var("CONCOMM_FAILPOINT").as_deref()
        == Ok(&format!("checkpoint_temp_written@{}", t.step))
    {
        // A kill after the temp file is written, before its rename.
        write_safetensors(
            &env_core::files::temp_path(&dir.join(CHECKPOINT_FILE)),
            &tensors,
            &meta,
        )?;
        failpoint("checkpoint_temp_written", t.step)?;
    }
    write_safetensors(&dir.join(CHECKPOINT_FILE), &tensors, &meta)?;
    failpoint("after_checkpoint", t.step)?;
    remove_stale_files(dir, &replay_name)
}

/// Removes what a crash or an older save left in a run folder: replays that
/// the checkpoint does not name, and temporary files of the checkpoint
/// files. Called after every save and before a resumed run continues.
pub fn remove_stale_files(dir: &Path, current_replay: &str) -> Result<()> {
    remove_where(dir, |name| {
        let temp_of_ours = name.starts_with('.')
            && name.ends_with(".safetensors.tmp")
            && (name.starts_with(".replay") || name.starts_with(".checkpoint"));
        (is_replay_file(name) && name != current_replay) || temp_of_ours
    })
}

/// Removes the files of `dir` whose names `remove` picks.
pub(crate) fn remove_where(dir: &Path, remove: impl Fn(&str) -> bool) -> Result<()> {
    let entries = std::fs::read_dir(dir).map_err(|source| LearnError::Io {
        action: "could not list run folder",
        path: dir.to_path_buf(),
        source,
    })?;
    for entry in entries.flatten() {
        if remove(&entry.file_name().to_string_lossy()) {
            std::fs::remove_file(entry.path()).map_err(|source| LearnError::Io {
                action: "could not remove stale file",
                path: entry.path(),
                source,
            })?;
        }
    }
    Ok(())
}

/// The replay file a checkpoint names; only a bare file name is accepted,
/// so a crafted checkpoint cannot point outside its run folder.
pub fn replay_name(st: &SafeTensors) -> Result<String> {
    let name = st.meta("replay_file")?;
    if !is_replay_file(name) || name.contains(['/', '\\']) {
        return Err(ck(
            &st.path,
            format!("metadata `replay_file` = `{name}`; expected a file name like replay-STEP.safetensors"),
        ));
    }
    Ok(name.to_string())
}

fn json<T: serde::Serialize>(v: &T) -> String {
    serde_json::to_string(v).unwrap_or_default()
}

/// The `recent` metadata as it may be stored: by field name (what this build
/// writes), or as earlier builds of the same format version wrote it, the
/// six sums and the two counters by position, so that their checkpoints
/// still resume.
#[derive(serde::Deserialize)]
#[serde(untagged)]
enum RecentFile {
    Named(Recent),
    Positional([f64; 6], [u64; 2]),
}

impl From<RecentFile> for Recent {
    fn from(r: RecentFile) -> Self {
        match r {
            RecentFile::Named(recent) => recent,
            RecentFile::Positional(
                [reward, critic_loss, actor_loss, variation_loss, cross_entropy, mutual_information],
                [steps, updates],
            ) => Recent {
                reward,
                steps,
                critic_loss,
                actor_loss,
                variation_loss,
                cross_entropy,
                mutual_information,
                updates,
                cost: 0.0,
            },
        }
    }
}

/// Config fields added after checkpoint format 2, with their defaults (as
/// TOML lines). At its default such a field is left out of the checksum, so
/// a checkpoint written before the field existed still resumes.
const FIELDS_ADDED_SINCE_V2: [&str; 29] = [
    "n_step = 1",
    "position_features = 0",
    "agent_id = false",
    "exploration_final_std = 0.0",
    "exploration_decay_steps = 0",
    "action_deadzone = 0.0",
    "preact_margin = 0.0",
    "updates_per_step = 1",
    "message_gradient = \"own\"",
    "aggregation = \"mean\"",
    "update_shards = 1",
    "hour_features = false",
    "shield = \"none\"",
    "attention_dim = 2",
    "lagrangian = false",
    "cost_limit = 0.001",
    "cost_aim = 1.0",
    "multiplier_lr = 0.05",
    "multiplier_init = 0.0",
    "multiplier_signal = \"training\"",
    "multiplier_log_lr = 0.05",
    "constraint_seeds = [2000, 2001, 2002]",
    "multiplier_window = 1",
    "deploy = \"last\"",
    "battery_slack = false",
    "policy_delay = 1",
    "target_noise = 0.0",
    "seen_map = 0",
    "recent_path = 0",
];

/// CRC-32 of a config's TOML text (all but `total_steps`, which `--resume
/// --steps` may raise, and the added fields at their defaults): stored in
/// both files of a checkpoint pair.
fn config_crc32(cfg: &TrainConfig) -> String {
    let same_length = TrainConfig {
        total_steps: 0,
        ..cfg.clone()
    };
    let text: String = same_length
        .to_toml_string()
        .split_inclusive('\n')
        .filter(|line| !FIELDS_ADDED_SINCE_V2.contains(&line.trim_end()))
        .collect();
    format!("{:08x}", crc32fast::hash(text.as_bytes()))
}

/// Writes the filled slots only: the ring fills slots 0, 1, ... and wraps
/// only when full, so they are always the first `len` (a 400,000-slot
/// buffer is mostly empty at the early checkpoints).
fn save_replay(r: &Replay, path: &Path, step: u64, run_id: &str, config_crc: &str) -> Result<()> {
    write_replay(r, r.len, path, step, run_id, config_crc)
}

/// Writes the first `slots` slots of the replay (`r.len` in files of this
/// build, `r.slots` in earlier ones).
fn write_replay(
    r: &Replay,
    slots: usize,
    path: &Path,
    step: u64,
    run_id: &str,
    config_crc: &str,
) -> Result<()> {
    fn first(values: &[f32], all: usize, slots: usize) -> &[f32] {
        &values[..values.len() / all * slots]
    }
    let field = |name: String, values| f32_tensor(name, first(values, r.slots, slots));
    let mut tensors: Vec<_> = r
        .columns()
        .into_iter()
        .map(|(name, values)| field(name.into(), values))
        .collect();
    if !r.costs.is_empty() {
        tensors.push(field("costs".into(), &r.costs));
    }
    tensors.push((
        "episode".into(),
        vec![slots],
        Data::U64(&r.episode[..slots]),
    ));
    let mut meta = BTreeMap::new();
    meta.insert("format_version".into(), FORMAT_VERSION.to_string());
    meta.insert("head".into(), r.head.to_string());
    meta.insert("len".into(), r.len.to_string());
    meta.insert("step".into(), step.to_string());
    meta.insert("run_id".into(), run_id.to_string());
    meta.insert("config_crc32".into(), config_crc.to_string());
    write_safetensors(path, &tensors, &meta)
}

/// Reads a replay file; `costs`: the run keeps each transition's cost (the
/// Lagrangian learner), which the file must then hold.
fn load_replay(
    path: &Path,
    capacity: usize,
    dims: Dims,
    costs: bool,
    step: u64,
    run_id: &str,
    config_crc: &str,
) -> Result<Replay> {
    let st = SafeTensors::read(path)?;
    check_version(&st)?;
    let replay_run = st.meta("run_id")?;
    if replay_run != run_id {
        return Err(ck(
            path,
            format!("replay belongs to run {replay_run}, the checkpoint beside it to run {run_id}: files of two runs are mixed"),
        ));
    }
    let replay_config = st.meta("config_crc32")?;
    if replay_config != config_crc {
        return Err(ck(
            path,
            format!("replay was written under config {replay_config}, the checkpoint beside it under config {config_crc}: files of two configs are mixed"),
        ));
    }
    let saved_step: u64 = st.meta_parse("step")?;
    if saved_step != step {
        return Err(ck(
            path,
            format!("replay is from step {saved_step} but the checkpoint from step {step}"),
        ));
    }
    let mut r = Replay::with_costs(capacity, dims, costs);
    r.head = st.meta_parse("head")?;
    r.len = st.meta_parse("len")?;
    if r.head >= r.slots || r.len > r.slots {
        return Err(ck(
            path,
            format!(
                "head {} / len {} do not fit {} slots",
                r.head, r.len, r.slots
            ),
        ));
    }
    // The filled slots, zeros after them; replays written before this
    // build hold every slot.
    let (slots, filled) = (r.slots, r.len);
    // How many values tensor `name` must hold if the field has `all`.
    let stored = |name: &str, all: usize| {
        if st.count(name) == Some(all) {
            all
        } else {
            all / slots * filled
        }
    };
    let read = |name: &str, all: usize| -> Result<Vec<f32>> {
        let mut values = st.f32s(name, stored(name, all))?;
        values.resize(all, 0.0);
        Ok(values)
    };
    // Older replays also hold hidden_out.COMM; it is never read.
    let n = r.dims.vehicles;
    for (name, column) in r.columns_mut() {
        if name == "sampled_sender" && st.count(name).is_none() {
            // Replays written before senders were sampled: each its own.
            for (i, j) in column.iter_mut().enumerate() {
                *j = (i % n) as f32;
            }
            continue;
        }
        if name == "sampled_direction" && st.count(name).is_none() {
            // ... and its own message has no direction.
            column.fill(0.0);
            continue;
        }
        *column = read(name, column.len())?;
    }
    check_senders(&st.path, "sampled_sender", &r.sampled_sender, n)?;
    if costs {
        let all = r.costs.len();
        r.costs = read("costs", all)?;
        if let Some(bad) = r.costs.iter().find(|&&c| c != 0.0 && c != 1.0) {
            return Err(ck(
                path,
                format!("tensor `costs`: expected 0 or 1 per transition, found {bad}"),
            ));
        }
    }
    let episodes = stored("episode", slots);
    r.episode = if st.dtype("episode") == Some(Dtype::F64) {
        // Format 2 stored the counters as F64 (exact below 2^53).
        let as_f64 = st.f64s("episode", episodes)?;
        as_f64.into_iter().map(|e| e as u64).collect()
    } else {
        st.u64s("episode", episodes)?
    };
    r.episode.resize(slots, 0);
    Ok(r)
}

/// Every sampled sender must be a vehicle index: a corrupted one would
/// index past the replay.
fn check_senders(path: &Path, name: &str, senders: &[f32], n: usize) -> Result<()> {
    match senders
        .iter()
        .position(|&j| !(j >= 0.0 && j < n as f32 && j.fract() == 0.0))
    {
        Some(i) => Err(ck(
            path,
            format!(
                "`{name}` value {i} is {}; expected a vehicle index 0..{n}",
                senders[i]
            ),
        )),
        None => Ok(()),
    }
}

fn check_version(st: &SafeTensors) -> Result<()> {
    let v: u32 = st.meta_parse("format_version")?;
    if !(OLDEST_READABLE_VERSION..=FORMAT_VERSION).contains(&v) {
        return Err(ck(
            &st.path,
            format!("written in checkpoint format version {v}; this build reads versions {OLDEST_READABLE_VERSION} to {FORMAT_VERSION} (use a matching concomm build)"),
        ));
    }
    // SafeTensors::read verified the checksum where there is one; this
    // version always writes one, so a file without it was tampered with.
    st.meta("data_crc32")?;
    Ok(())
}

/// Refuses NaN or infinite values, naming the tensor and the first bad index.
fn check_finite(path: &Path, name: &str, values: &[f32]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(ck(
            path,
            format!("tensor `{name}` holds a non-finite value ({}) at index {i}: the weights are broken; resume from an earlier run or retrain", values[i]),
        )),
    }
}

/// The config and networks of a checkpoint file (enough to evaluate).
pub fn load_networks(path: &Path) -> Result<(TrainConfig, Networks, SafeTensors)> {
    let st = SafeTensors::read(path)?;
    check_version(&st)?;
    let cfg = TrainConfig::from_toml_str(st.meta("config")?)
        .map_err(|e| ck(path, format!("stored config is invalid: {e}")))?;
    // Checked here, for eval as for resume (regression: an edited stored
    // config changed what `concomm eval` reported, without an error).
    if st.meta("config_crc32")? != config_crc32(&cfg) {
        return Err(ck(
            path,
            "its config does not match its config checksum: the metadata was edited or corrupted",
        ));
    }
    let obs = env_core::ObservationLayout::for_config(&cfg.world).obs_dim;
    let mut nets = Networks::new(
        obs,
        cfg.effective_message_dim(),
        cfg.effective_received_dim(),
        cfg.hidden,
        0,
    );
    if cfg.twin_critics {
        nets.add_twin_critic(0); // every weight is then read from the file
    }
    read_networks(&st, "", &mut nets)?;
    Ok((cfg, nets, st))
}

/// The file's name of tensor `name` of network `prefix` under `root` (empty:
/// the last networks; [`DEPLOYED`]: the deployed snapshot's).
fn network_tensor_name(root: &str, prefix: &str, name: &str) -> String {
    if root.is_empty() {
        format!("{prefix}.{name}")
    } else {
        format!("{root}.{prefix}.{name}")
    }
}

/// Adds every tensor of `nets` to `tensors`, each under `root`.
fn push_networks<'a>(
    tensors: &mut Vec<(String, Vec<usize>, Data<'a>)>,
    root: &str,
    nets: &'a Networks,
) {
    for (prefix, net) in nets.named() {
        for k in 0..net.tensor_count() {
            tensors.push(f32_tensor(
                network_tensor_name(root, prefix, net.tensor_name(k)),
                net.tensor(k),
            ));
        }
    }
}

/// Reads every tensor of `nets` from `st`, each under `root` (the names
/// [`push_networks`] wrote).
fn read_networks(st: &SafeTensors, root: &str, nets: &mut Networks) -> Result<()> {
    for (prefix, net) in nets.named_mut() {
        for k in 0..net.tensor_count() {
            let len = net.tensor(k).len();
            let name = network_tensor_name(root, prefix, net.tensor_name(k));
            let values = st.f32s(&name, len)?;
            check_finite(&st.path, &name, &values)?;
            net.tensor_mut(k).copy_from_slice(&values);
        }
    }
    Ok(())
}

/// The deployed snapshot a checkpoint carries (`deploy =
/// "last-within-aim"`, once an evaluation met the aim), shaped like `nets`.
fn read_deployed(st: &SafeTensors, nets: &Networks) -> Result<Option<DeployedSnapshot>> {
    if !st.metadata.contains_key("deployed_step") {
        return Ok(None);
    }
    let mut deployed = nets.clone();
    read_networks(st, DEPLOYED, &mut deployed)?;
    Ok(Some(DeployedSnapshot {
        step: st.meta_parse("deployed_step")?,
        nets: deployed,
    }))
}

/// The config and the networks a checkpoint deploys (its deployed snapshot
/// where it carries one, else its last networks): what `concomm eval`
/// plays.
pub fn load_deployed_networks(path: &Path) -> Result<(TrainConfig, Networks, SafeTensors)> {
    let (cfg, nets, st) = load_networks(path)?;
    let nets = match read_deployed(&st, &nets)? {
        Some(d) => d.nets,
        None => nets,
    };
    Ok((cfg, nets, st))
}

/// CRC-32 of what a map is to the world: its size, every level and every
/// station (not its provenance, which names the file's path).
pub fn map_crc32(map: &EventMap) -> String {
    let mut h = crc32fast::Hasher::new();
    h.update(&(map.width as u64).to_le_bytes());
    h.update(&(map.height as u64).to_le_bytes());
    h.update(&map.levels);
    for s in &map.stations {
        h.update(&s[0].to_le_bytes());
        h.update(&s[1].to_le_bytes());
    }
    format!("{:08x}", h.finalize())
}

/// The map of a checkpoint's config, built again and checked against the
/// map the run trained on (regression: the checkpoint recorded the map's
/// path only, so an edited map file, or the same relative path from another
/// working directory, silently continued or evaluated on another map).
/// Checkpoints written before the check existed carry no map checksum and
/// are taken as they are.
pub fn checked_map(cfg: &TrainConfig, st: &SafeTensors) -> Result<Arc<EventMap>> {
    let map = EventMap::build(&cfg.world)?;
    if let Some(want) = st.metadata.get("map_crc32") {
        let got = map_crc32(&map);
        if &got != want {
            let from = match cfg.world.map.source {
                env_core::MapSource::Procedural => "the procedural city".to_string(),
                _ => format!("`{}`", cfg.world.map.path),
            };
            return Err(ck(
                &st.path,
                format!(
                    "the map built from {from} (checksum {got}) is not the one this run trained on ({want}): the map file was edited, or its relative path points elsewhere from this working folder; restore the file or run from the folder the run was started in"
                ),
            ));
        }
    }
    Ok(Arc::new(map))
}

/// Restores a run's whole state from its folder, to continue exactly
/// (`Trainer::resume` wraps it).
pub fn load(dir: &Path) -> Result<TrainState> {
    let path = dir.join(CHECKPOINT_FILE);
    let (cfg, nets, st) = load_networks(&path)?;
    let n = cfg.world.num_vehicles;
    let h = cfg.hidden;
    let mut opt = Optimizers::new(&nets, &cfg);
    for (prefix, adam) in opt.named_mut() {
        for k in 0..adam.m.len() {
            let len = adam.m[k].len();
            for (name, slot) in [
                (format!("adam.{prefix}.m.{k}"), &mut adam.m[k]),
                (format!("adam.{prefix}.v.{k}"), &mut adam.v[k]),
            ] {
                *slot = st.f32s(&name, len)?;
                check_finite(&path, &name, slot)?;
            }
        }
        adam.step = st.meta_parse(&format!("adam.{prefix}.step"))?;
    }
    let (k, r) = (cfg.effective_message_dim(), cfg.effective_received_dim());
    let mi = if k > 0 {
        Some(MiEstimator {
            var_q: st.f64s("mi.var_q", r)?,
            mean_p: st.f64s("mi.mean_p", r)?,
            var_p: st.f64s("mi.var_p", r)?,
            started: st.meta_parse("mi.started")?,
        })
    } else {
        None
    };
    let updates: u64 = st.meta_parse("updates")?;
    let deployed = read_deployed(&st, &nets)?;
    let agent = Agent::from_parts(&cfg, nets, opt, mi, updates);
    let map = checked_map(&cfg, &st)?;
    let mut world = World::with_map(cfg.world.clone(), map.clone())?;
    let snap: WorldSnapshot = serde_json::from_str(st.meta("world")?)
        .map_err(|e| ck(&path, format!("world state: {e}")))?;
    world.restore(&snap)?;
    let arr = |name: &str| -> Result<Array2<f32>> {
        let v = st.f32s(name, n * h)?;
        Array2::from_shape_vec((n, h), v).map_err(|e| ck(&path, e.to_string()))
    };
    let mut acting = ActingState::new(&agent.nets, n);
    acting.hidden = [
        arr("state.hidden.comm")?,
        arr("state.hidden.actor")?,
        arr("state.hidden.critic")?,
    ];
    acting.comm_hidden_in = arr("state.comm_hidden_in")?;
    let step: u64 = st.meta_parse("step")?;
    let dims = Dims {
        vehicles: n,
        obs: world.obs_dim(),
        msg: k,
        received: cfg.effective_received_dim(),
        hidden: h,
    };
    let run_id = st.meta("run_id")?.to_string();
    let config_crc = config_crc32(&cfg); // checked by load_networks
    let replay = load_replay(
        &dir.join(replay_name(&st)?),
        cfg.replay_capacity,
        dims,
        cfg.lagrangian,
        step,
        &run_id,
        &config_crc,
    )?;
    let multiplier = if cfg.lagrangian {
        let m: Multiplier = serde_json::from_str(st.meta("lagrangian")?)
            .map_err(|e| ck(&path, format!("the Lagrangian multiplier: {e}")))?;
        if !(0.0..=crate::lagrangian::MAX_MULTIPLIER).contains(&m.value) {
            return Err(ck(
                &path,
                format!(
                    "the Lagrangian multiplier is {}; expected a number in [0, {}]",
                    m.value,
                    crate::lagrangian::MAX_MULTIPLIER
                ),
            ));
        }
        Some(m)
    } else {
        None
    };
    let recent: RecentFile = serde_json::from_str(st.meta("recent")?)
        .map_err(|e| ck(&path, format!("recent stats: {e}")))?;
    let rows: Vec<MetricsRow> = serde_json::from_str(st.meta("rows")?)
        .map_err(|e| ck(&path, format!("metrics rows: {e}")))?;
    acting.messages = st.f32s("state.messages", n * k)?;
    acting.received = st.f32s("state.received", n * r)?;
    acting.self_weight = st.f32s("state.self_weight", n)?;
    // Checkpoints written before senders were sampled: each its own.
    if st.count("state.sampled_sender").is_some() {
        let senders = st.f32s("state.sampled_sender", n)?;
        check_senders(&st.path, "state.sampled_sender", &senders, n)?;
        acting.sampled_sender = senders.into_iter().map(|j| j as u32).collect();
    }
    if st.count("state.sampled_direction").is_some() {
        acting.sampled_direction = st.f32s("state.sampled_direction", 2 * n)?;
        check_finite(&path, "state.sampled_direction", &acting.sampled_direction)?;
    }
    Ok(TrainState {
        cfg,
        world,
        map,
        agent,
        replay,
        rng: SplitMix64::from_state(st.meta_parse("rng_state")?),
        step,
        episode: st.meta_parse("episode")?,
        acting,
        recent: recent.into(),
        wall_time_before: st.meta_parse("wall_time_s")?,
        rows,
        run_id,
        multiplier,
        deployed,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A replay with its first `len` of 10 slots filled with distinct values.
    fn partly_filled_replay(len: usize) -> Replay {
        let dims = Dims {
            vehicles: 2,
            obs: 3,
            msg: 1,
            received: 1,
            hidden: 2,
        };
        let mut r = Replay::new(20, dims);
        let mut next = 0.0f32;
        let mut fill = |values: &mut Vec<f32>| {
            let n = values.len() / 10 * len;
            for v in &mut values[..n] {
                next += 1.0;
                *v = next;
            }
        };
        for (_, values) in r.columns_mut() {
            fill(values);
        }
        // Senders must be vehicle indices: each hears the other.
        for (i, j) in r.sampled_sender[..2 * len].iter_mut().enumerate() {
            *j = ((i + 1) % 2) as f32;
        }
        for (i, e) in r.episode[..len].iter_mut().enumerate() {
            *e = i as u64;
        }
        (r.len, r.head) = (len, len);
        r
    }

    #[test]
    fn a_replay_file_holds_the_filled_slots_and_files_with_every_slot_still_load() {
        let dir = std::env::temp_dir().join(format!("replay-slots-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let r = partly_filled_replay(3);
        assert_eq!(r.slots, 10);
        let dims = r.dims;
        let new = dir.join("new.safetensors");
        save_replay(&r, &new, 7, "run", "crc").unwrap();
        let st = SafeTensors::read(&new).unwrap();
        assert_eq!(st.count("obs"), Some(3 * 2 * 3));
        assert_eq!(st.count("episode"), Some(3));
        assert_eq!(
            load_replay(&new, 20, dims, false, 7, "run", "crc").unwrap(),
            r
        );
        // Earlier builds wrote all 10 slots, the unfilled ones as zeros.
        let old = dir.join("old.safetensors");
        write_replay(&r, r.slots, &old, 7, "run", "crc").unwrap();
        assert_eq!(
            SafeTensors::read(&old).unwrap().count("obs"),
            Some(10 * 2 * 3)
        );
        assert_eq!(
            load_replay(&old, 20, dims, false, 7, "run", "crc").unwrap(),
            r
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// Format 2 stored the episode counters as F64; format 3 as U64. A
    /// format-2 replay (which has no sampled senders either) still loads, to
    /// the same buffer with every receiver its own sender, of no direction.
    #[test]
    fn a_format_2_replay_with_f64_episodes_still_loads() {
        let dir = std::env::temp_dir().join(format!("replay-v2-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let r = partly_filled_replay(4);
        let dims = r.dims;
        let new = dir.join("v3.safetensors");
        save_replay(&r, &new, 7, "run", "crc").unwrap();
        let v3 = SafeTensors::read(&new).unwrap();
        assert_eq!(v3.dtype("episode"), Some(Dtype::U64));
        // The same replay as format 2 wrote it.
        let mut tensors: Vec<_> = r
            .columns()
            .into_iter()
            .filter(|(name, _)| !name.starts_with("sampled_"))
            .map(|(name, values)| f32_tensor(name, &values[..values.len() / r.slots * r.len]))
            .collect();
        let as_f64: Vec<f64> = r.episode[..r.len].iter().map(|&e| e as f64).collect();
        tensors.push(("episode".into(), vec![r.len], Data::F64(&as_f64)));
        let mut meta = v3.metadata.clone();
        meta.remove("data_crc32");
        meta.insert("format_version".into(), "2".into());
        let old = dir.join("v2.safetensors");
        write_safetensors(&old, &tensors, &meta).unwrap();
        assert_eq!(
            SafeTensors::read(&old).unwrap().dtype("episode"),
            Some(Dtype::F64)
        );
        let mut own = r.clone();
        for (i, j) in own.sampled_sender.iter_mut().enumerate() {
            *j = (i % 2) as f32;
        }
        own.sampled_direction.fill(0.0);
        assert_eq!(
            load_replay(&old, 20, dims, false, 7, "run", "crc").unwrap(),
            own
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// The crate's parser refuses what our header checks refused, with the
    /// file named: a header that overlaps its data, and offsets past the end.
    #[test]
    fn malformed_headers_are_refused_by_the_parser_with_the_path() {
        let dir = std::env::temp_dir().join(format!("st-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("x.safetensors");
        let header = br#"{"a":{"dtype":"F32","shape":[4],"data_offsets":[0,16]}}"#;
        let mut bytes = (header.len() as u64).to_le_bytes().to_vec();
        bytes.extend_from_slice(header);
        bytes.extend_from_slice(&[0u8; 8]); // half the data the header promises
        std::fs::write(&path, &bytes).unwrap();
        let err = SafeTensors::read(&path).err().unwrap().to_string();
        assert!(
            err.contains("x.safetensors") && err.contains("truncated or corrupted"),
            "{err}"
        );
        let shape = br#"{"a":{"dtype":"F32","shape":[3],"data_offsets":[0,16]}}"#;
        let mut bytes = (shape.len() as u64).to_le_bytes().to_vec();
        bytes.extend_from_slice(shape);
        bytes.extend_from_slice(&[0u8; 16]);
        std::fs::write(&path, &bytes).unwrap();
        let err = SafeTensors::read(&path).err().unwrap().to_string();
        assert!(err.contains("not a valid safetensors file"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn recent_stats_are_stored_by_name_and_read_in_either_layout() {
        let recent = Recent {
            reward: 1.5,
            steps: 7,
            critic_loss: 0.25,
            actor_loss: -2.0,
            variation_loss: 3.0,
            cross_entropy: 4.0,
            mutual_information: 0.125,
            updates: 5,
            cost: 0.0,
        };
        let written = json(&recent);
        assert!(written.contains("\"critic_loss\":0.25"), "{written}");
        let named: RecentFile = serde_json::from_str(&written).unwrap();
        assert_eq!(Recent::from(named), recent);
        let positional: RecentFile =
            serde_json::from_str("[[1.5,0.25,-2.0,3.0,4.0,0.125],[7,5]]").unwrap();
        assert_eq!(Recent::from(positional), recent);
        let before_cost = written.replace(",\"cost\":0.0", "");
        assert!(!before_cost.contains("cost"), "{before_cost}");
        let named: RecentFile = serde_json::from_str(&before_cost).unwrap();
        assert_eq!(
            Recent::from(named),
            recent,
            "a checkpoint from before the cost sum"
        );
    }

    /// Regression: adding `n_step` (and two world fields) changed every
    /// config's checksum, so checkpoints written before could not resume
    /// ("its config does not match its config checksum").
    #[test]
    fn fields_added_since_v2_at_their_defaults_keep_older_checksums() {
        let cfg = TrainConfig {
            total_steps: 0,
            ..TrainConfig::default()
        };
        let text = cfg.to_toml_string();
        for field in FIELDS_ADDED_SINCE_V2 {
            assert!(
                text.lines().any(|l| l == field),
                "`{field}` is not a line of the default config"
            );
        }
        let older: String = text
            .split_inclusive('\n')
            .filter(|l| !FIELDS_ADDED_SINCE_V2.contains(&l.trim_end()))
            .collect();
        let older_crc = format!("{:08x}", crc32fast::hash(older.as_bytes()));
        assert_eq!(config_crc32(&cfg), older_crc);
        let changed = TrainConfig {
            n_step: 3,
            ..cfg.clone()
        };
        assert_ne!(config_crc32(&changed), older_crc);
        // The checksum that checkpoints of the default config have stored
        // since format 2 (regression: `comm.attention_dim` joined the config
        // without joining the list above, and every existing checkpoint was
        // refused as "edited or corrupted"). A new config field must join
        // FIELDS_ADDED_SINCE_V2 at its default, or this value changes.
        assert_eq!(config_crc32(&cfg), "186a9ec5");
    }
}
