#!/usr/bin/env bash
# Regenerates every run behind docs/results.md (and the two it lists as not
# done: ConComm on Vienna at 100k, MADDPG at one update per env step): 3 seeds of each variant,
# two runs at a time (one per core), each run's log beside its folder.
# Finished runs (summary.json present) are skipped, so an interrupted sweep
# resumes where it stopped. Then:
#   python3 scripts/summarize_runs.py RUNS          # the tables
#   .venv/bin/python scripts/plot_runs.py RUNS ...  # the pictures
#
#   scripts/results_runs.sh [RUNS [PATTERN]]
# RUNS defaults to runs/results (all of it: about 14 hours on 2 cores, 0.6 GB of disk per native run);
# PATTERN, an extended regex, keeps only the runs whose folder matches it,
# e.g. scripts/results_runs.sh runs/results 'rb400k|vienna/' .
set -euo pipefail
cd "$(dirname "$0")/.."
runs="${1:-runs/results}"
pattern="${2:-.}"
cargo build --release -q --bin concomm
bin="$PWD/target/release/concomm"
py="${CONCOMM_VENV:-.venv}/bin/python"
v0="--set world.action_mapping=\"polar\" --set world.station_offset_cells=0 --set world.patch_values=\"intensity\""
jobs=$(mktemp)
# Rows measured before replay_capacity's default became 400,000 keep the
# 100,000 they were run with, unless they set the capacity themselves. A new
# row that should run at the defaults must say --set replay_capacity=400000
# (the dead-zone and seq_len 4 rows did not, and ran at 100,000).
native() { # variant algo steps extra-args (SEEDS="3 4 5" native ... for other seeds)
  local extra="$4"
  [[ "$extra" == *replay_capacity* ]] || extra="$extra --set replay_capacity=100000"
  for s in ${SEEDS:-0 1 2}; do
    printf '%s\t%s\n' "$runs/$1/$2/$s" \
      "$bin train --algo $2 --seed $s --steps $3 --out $runs/$1/$2/$s --quiet --overwrite --set threads=1 $extra" >>"$jobs"
  done
}
native v0 concomm 30000 "$v0"
native v0 ddpg 30000 "$v0"
for algo in concomm concomm-nomi ddpg; do native v1 "$algo" 30000 ""; done
native v1-vienna concomm 30000 "--map vienna"
native v1-minus-share concomm 30000 "--set world.patch_values=\"intensity\""
native v1-minus-cartesian concomm 30000 "--set world.action_mapping=\"polar\""
native v1-minus-station concomm 30000 "--set world.station_offset_cells=0"
native v1-twin concomm 30000 "--set twin_critics=true"
native v1-twin ddpg 30000 "--set twin_critics=true"
native v1-explore02 concomm 30000 "--set exploration_std=0.2"
native v1-explore02 ddpg 30000 "--set exploration_std=0.2"
native v1-range8 concomm 30000 "--set world.comm.receivers=\"range\" --set world.comm.range=8"
native v1-n3 concomm 30000 "--set n_step=3"
native v1-n5 concomm 30000 "--set n_step=5"
for algo in ddpg concomm-nomi; do native v1-vienna "$algo" 30000 "--map vienna"; done
for algo in concomm concomm-nomi ddpg; do
  native v1-rb400k "$algo" 30000 "--set replay_capacity=400000"
  native v1-vienna-rb400k "$algo" 30000 "--map vienna --set replay_capacity=400000"
done
native v1-rho01 concomm 30000 "--set rho=0.1 --set replay_capacity=400000"
native v1-vienna-rho01 concomm 30000 "--map vienna --set rho=0.1 --set replay_capacity=400000"
native v1-h128 concomm 30000 "--set hidden=128"
native v1-vienna-h128 concomm 30000 "--map vienna --set hidden=128"
native v1-pf4 concomm 30000 "--set world.position_features=4"
native v1-vienna-pf4 concomm 30000 "--map vienna --set world.position_features=4"
native v1-id concomm 30000 "--set world.agent_id=true"
native v1-alr3e4 concomm 30000 "--set actor_lr=3e-4 --set replay_capacity=400000"
native v1-vienna-alr3e4 concomm 30000 "--map vienna --set actor_lr=3e-4 --set replay_capacity=400000"
native v1-alr1e4 concomm 30000 "--set actor_lr=1e-4 --set replay_capacity=400000"
native v1-vienna-alr1e4 concomm 30000 "--map vienna --set actor_lr=1e-4 --set replay_capacity=400000"
for algo in concomm-nomi ddpg; do
  native v1-alr3e4 "$algo" 30000 "--set actor_lr=3e-4 --set replay_capacity=400000"
  native v1-vienna-alr3e4 "$algo" 30000 "--map vienna --set actor_lr=3e-4 --set replay_capacity=400000"
done
native v1-alr3e4-clr3e4 concomm 30000 "--set actor_lr=3e-4 --set comm_lr=3e-4 --set replay_capacity=400000"
native v1-vienna-alr3e4-clr3e4 concomm 30000 "--map vienna --set actor_lr=3e-4 --set comm_lr=3e-4 --set replay_capacity=400000"
native v1-decay concomm 30000 "--set exploration_final_std=0.02 --set exploration_decay_steps=29000 --set replay_capacity=400000"
native v1-vienna-decay concomm 30000 "--map vienna --set exploration_final_std=0.02 --set exploration_decay_steps=29000 --set replay_capacity=400000"
native v1-alr3e4-tau005 concomm 30000 "--set actor_lr=3e-4 --set tau=0.005 --set replay_capacity=400000"
native v1-vienna-alr3e4-tau005 concomm 30000 "--map vienna --set actor_lr=3e-4 --set tau=0.005 --set replay_capacity=400000"
native v1-dz025 concomm 30000 "--set world.action_deadzone=0.25"
native v1-vienna-dz025 concomm 30000 "--map vienna --set world.action_deadzone=0.25"
# A slower critic as well (the common 3e-4 for both, as in TD3), against
# the late drift of longer runs.
native v1-alr3e4-crit3e4 concomm 30000 "--set actor_lr=3e-4 --set critic_lr=3e-4 --set replay_capacity=400000"
native v1-vienna-alr3e4-crit3e4 concomm 30000 "--map vienna --set actor_lr=3e-4 --set critic_lr=3e-4 --set replay_capacity=400000"
# Two updates per environment step (the update-to-data ratio).
native v1-utd2 concomm 30000 "--set updates_per_step=2 --set replay_capacity=400000"
native v1-vienna-utd2 concomm 30000 "--map vienna --set updates_per_step=2 --set replay_capacity=400000"
# A shorter horizon (gamma 0.97, about 33 steps instead of 100): the value of
# parking is its immediate reward stream.
for algo in concomm concomm-nomi ddpg; do
  native v1-gamma097 "$algo" 30000 "--set gamma=0.97 --set replay_capacity=400000"
  native v1-vienna-gamma097 "$algo" 30000 "--map vienna --set gamma=0.97 --set replay_capacity=400000"
done
for algo in concomm concomm-nomi ddpg; do
  native v1-gamma095 "$algo" 30000 "--set gamma=0.95 --set replay_capacity=400000"
  native v1-vienna-gamma095 "$algo" 30000 "--map vienna --set gamma=0.95 --set replay_capacity=400000"
done
for algo in concomm concomm-nomi ddpg; do
  native v1-gamma090 "$algo" 30000 "--set gamma=0.9 --set replay_capacity=400000"
  native v1-vienna-gamma090 "$algo" 30000 "--map vienna --set gamma=0.9 --set replay_capacity=400000"
done
# Messages trained by what they do for their receivers, not the sender
# alone (message_gradient; at the default gamma 0.9).
for algo in concomm concomm-nomi; do
  native v1-msgrad "$algo" 30000 "--set message_gradient=\"receivers\" --set replay_capacity=400000"
  native v1-vienna-msgrad "$algo" 30000 "--map vienna --set message_gradient=\"receivers\" --set replay_capacity=400000"
done
# The same with local reception (neighbours within 8 cells), so that what a
# receiver hears is about its surroundings, not a fleet-wide mean.
range8="--set world.comm.receivers=\"range\" --set world.comm.range=8"
native v1-msgrad-range8 concomm 30000 "$range8 --set message_gradient=\"receivers\" --set replay_capacity=400000"
native v1-vienna-msgrad-range8 concomm 30000 "--map vienna $range8 --set message_gradient=\"receivers\" --set replay_capacity=400000"
native v1-range8-g090 concomm 30000 "$range8 --set replay_capacity=400000"
native v1-vienna-range8-g090 concomm 30000 "--map vienna $range8 --set replay_capacity=400000"
# The directional aggregation (m_g also weighted by the direction to each
# sender), with messages trained by their receivers, then by their senders.
directional="--set world.comm.aggregation=\"directional\""
native v1-dir-msgrad concomm 30000 "$directional --set message_gradient=\"receivers\" --set replay_capacity=400000"
native v1-vienna-dir-msgrad concomm 30000 "--map vienna $directional --set message_gradient=\"receivers\" --set replay_capacity=400000"
# The MI estimate grows with the length of m_g (about 16 nats with 3k
# values against 6 with k); without the MI reward:
native v1-dir-msgrad concomm-nomi 30000 "$directional --set message_gradient=\"receivers\" --set replay_capacity=400000"
native v1-vienna-dir-msgrad concomm-nomi 30000 "--map vienna $directional --set message_gradient=\"receivers\" --set replay_capacity=400000"
# ... or with the MI weight cut by the factor m_g grew by (0.5 / 3).
native v1-dir-msgrad-rho017 concomm 30000 "$directional --set message_gradient=\"receivers\" --set rho=0.1667 --set replay_capacity=400000"
native v1-vienna-dir-msgrad-rho017 concomm 30000 "--map vienna $directional --set message_gradient=\"receivers\" --set rho=0.1667 --set replay_capacity=400000"
# ... and that weight with the paper's own gradient: is the receivers' part needed?
native v1-dir-rho017 concomm 30000 "$directional --set rho=0.1667 --set replay_capacity=400000"
native v1-vienna-dir-rho017 concomm 30000 "--map vienna $directional --set rho=0.1667 --set replay_capacity=400000"
# ... and with the minibatch in two parts (update_shards = 2, the main job's
# setting since): the same gradients up to rounding, so the same results
# on the mean? (Results do not depend on threads, so one each here.)
native v1-dir-rho017-shards2 concomm 30000 "$directional --set rho=0.1667 --set update_shards=2 --set replay_capacity=400000"
native v1-vienna-dir-rho017-shards2 concomm 30000 "--map vienna $directional --set rho=0.1667 --set update_shards=2 --set replay_capacity=400000"
# Both settings on three more seeds: the first three runs in two parts all
# ended below their one-part twins.
SEEDS="3 4 5" native v1-dir-rho017 concomm 30000 "$directional --set rho=0.1667 --set replay_capacity=400000"
SEEDS="3 4 5" native v1-dir-rho017-shards2 concomm 30000 "$directional --set rho=0.1667 --set update_shards=2 --set replay_capacity=400000"
SEEDS="3 4 5" native v1-vienna-dir-rho017 concomm 30000 "--map vienna $directional --set rho=0.1667 --set replay_capacity=400000"
SEEDS="3 4 5" native v1-vienna-dir-rho017-shards2 concomm 30000 "--map vienna $directional --set rho=0.1667 --set update_shards=2 --set replay_capacity=400000"
# ... and their peers in the ordering on the same extra seeds: the no-MI
# counterpart and DDPG.
SEEDS="3 4 5" native v1-dir concomm-nomi 30000 "$directional --set replay_capacity=400000"
SEEDS="3 4 5" native v1-vienna-dir concomm-nomi 30000 "--map vienna $directional --set replay_capacity=400000"
SEEDS="3 4 5" native v1-gamma090 ddpg 30000 "--set gamma=0.9 --set replay_capacity=400000"
SEEDS="3 4 5" native v1-vienna-gamma090 ddpg 30000 "--map vienna --set gamma=0.9 --set replay_capacity=400000"
for algo in concomm concomm-nomi; do
  native v1-dir "$algo" 30000 "$directional --set replay_capacity=400000"
  native v1-vienna-dir "$algo" 30000 "--map vienna $directional --set replay_capacity=400000"
done
# With position features, so that a message can say where its sender is.
native v1-msgrad-pf4 concomm 30000 "--set world.position_features=4 --set message_gradient=\"receivers\" --set replay_capacity=400000"
native v1-vienna-msgrad-pf4 concomm 30000 "--map vienna --set world.position_features=4 --set message_gradient=\"receivers\" --set replay_capacity=400000"
native v1-seq4 concomm 30000 "--set seq_len=4"
native v1-vienna-seq4 concomm 30000 "--map vienna --set seq_len=4"
native v1-seq4-alr3e4 concomm 30000 "--set seq_len=4 --set actor_lr=3e-4"
# Cut for time after the procedural seeds (one of them never learned to recharge):
# native v1-vienna-seq4-alr3e4 concomm 30000 "--map vienna --set seq_len=4 --set actor_lr=3e-4"
native v1-seq4-rb400k concomm 30000 "--set seq_len=4 --set replay_capacity=400000"
native v1-vienna-seq4-rb400k concomm 30000 "--map vienna --set seq_len=4 --set replay_capacity=400000"
native v1-seq4-margin2 concomm 30000 "--set seq_len=4 --set preact_penalty=1e-2 --set preact_margin=2 --set replay_capacity=400000"
native v1-seq4-pp1e2 concomm 30000 "--set seq_len=4 --set preact_penalty=1e-2 --set replay_capacity=400000"
# Cut for time after the procedural seeds (the stronger penalty made the fleet sluggish):
# native v1-vienna-seq4-pp1e2 concomm 30000 "--map vienna --set seq_len=4 --set preact_penalty=1e-2 --set replay_capacity=400000"
# Continues a finished run to more steps in a copy (exact resume), so the
# shorter run's folder stays as it is. The trainer defaults to the native
# one; the Python baselines pass theirs.
continued() { # variant from-variant algo steps [trainer]
  local trainer="${5:-$bin train}"
  for s in 0 1 2; do
    local from="$runs/$2/$3/$s" to="$runs/$1/$3/$s"
    printf '%s\t%s\n' "$to" \
      "rm -rf $to $to.tmp && mkdir -p $(dirname "$to") && cp -r $from $to.tmp && rm $to.tmp/summary.json && mv $to.tmp $to && $trainer --resume $to --steps $4 --quiet" >>"$jobs"
  done
}
continued v1-alr3e4-60k v1-alr3e4 concomm 60000
continued v1-vienna-alr3e4-60k v1-vienna-alr3e4 concomm 60000
native v1-100k concomm 100000 ""
# DDPG at MADDPG's 60,000-step budget (below), at the defaults of the day.
native v1-60k ddpg 60000 "--set gamma=0.9 --set replay_capacity=400000"
native v1-vienna-100k concomm 100000 "--map vienna"
baseline() { # variant algo steps extra-args
  for s in 0 1 2; do
    printf '%s\t%s\n' "$runs/$1/$2/$s" \
      "OMP_NUM_THREADS=1 $py -m concomm_baselines train --algo $2 --seed $s --steps $3 --out $runs/$1/$2/$s --quiet $4" >>"$jobs"
  done
}
# MADDPG's rows were measured with its buffer_size of the time, 100,000,
# and, until the own-input rows, with the critic of the time (no o_i, a_i).
old_buffer=$(mktemp) && printf 'buffer_size = 100000\ncritic_own_input = false\n' >"$old_buffer"
utd=$(mktemp) && printf 'buffer_size = 100000\ntrain_freq = 8\ncritic_own_input = false\n' >"$utd"
global_critic=$(mktemp) && echo "critic_own_input = false" >"$global_critic"
baseline v1-baselines maddpg 30000 "--config $old_buffer"
baseline v1-baselines-utd1 maddpg 30000 "--config $utd"
baseline v1-baselines-rb400k maddpg 30000 "--config $global_critic"
baseline v1-baselines mappo 100000 ""
# The native learners' discount since the "Discount" ablation.
g090=$(mktemp) && echo "gamma = 0.9" >"$g090"
baseline v1-baselines-gamma090 mappo 100000 "--config $g090"
g090_global=$(mktemp) && printf 'gamma = 0.9\ncritic_own_input = false\n' >"$g090_global"
baseline v1-baselines-gamma090 maddpg 30000 "--config $g090_global"
# MADDPG's critic with vehicle i's own observation and move up front (the
# default since), at 0.9, at its default one update per vector step and at
# the native learners' one per env step (train_freq 8 with 8 worlds).
baseline v1-baselines-gamma090-own maddpg 30000 "--config $g090"
g090_utd8=$(mktemp) && printf 'gamma = 0.9\ntrain_freq = 8\n' >"$g090_utd8"
baseline v1-baselines-gamma090-own-utd8 maddpg 30000 "--config $g090_utd8"
g099_utd8=$(mktemp) && printf 'gamma = 0.99\ntrain_freq = 8\n' >"$g099_utd8"
baseline v1-baselines-gamma099-own-utd8 maddpg 30000 "--config $g099_utd8"
# MADDPG's own-input row continued from 30,000 to 60,000 steps (exact
# resume from checkpoint.pt, replay included), in a copy.
continued v1-baselines-gamma090-own-utd8-60k v1-baselines-gamma090-own-utd8 maddpg 60000 \
  "OMP_NUM_THREADS=1 $py -m concomm_baselines train"
for s in 0 1 2; do
  printf '%s\t%s\n' "$runs/v1-sb3/ppo/$s" \
    "OMP_NUM_THREADS=1 $py -m mobile_sensing.integrations.sb3 --steps 100000 --seed $s --out $runs/v1-sb3/ppo/$s" >>"$jobs"
done
for s in 0 1 2; do
  printf '%s\t%s\n' "$runs/v1-torchrl/mappo/$s" \
    "OMP_NUM_THREADS=1 $py -m mobile_sensing.integrations.torchrl --steps 30000 --seed $s --out $runs/v1-torchrl/mappo/$s" >>"$jobs"
done
awk -F '\t' -v pattern="$pattern" '$1 ~ pattern' "$jobs" >"$jobs.kept"
mv "$jobs.kept" "$jobs"
echo "$(wc -l <"$jobs") runs into $runs (logs: RUN.log); finished ones are skipped"
# shellcheck disable=SC2016
xargs -r -P 2 -d '\n' -n 1 bash -c '
  out="${0%%	*}"; cmd="${0#*	}"
  [ -f "$out/summary.json" ] && exit 0
  mkdir -p "$(dirname "$out")"
  echo "start $out"; eval "$cmd" >"$out.log" 2>&1 && echo "done  $out" || echo "FAILED $out (see $out.log)"
' <"$jobs"
