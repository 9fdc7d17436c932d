"""A privileged reference fleet: how much reward the world holds for a fleet
that knows the event map.

    python scripts/map_oracle.py [--map procedural|vienna] [--reach 5]

`scripts/reproduce` runs it as the reference fleet `oracle` of experiments 1
and 9 (`evaluate`), so the report has the ceiling beside every learner.

Unlike the greedy heuristic (env-core/src/policy.rs), which sees only what
a vehicle observes, this fleet reads the map's mean event levels
(``event_levels()``) before the episode. It picks one parking spot per
vehicle, greedily: the spot within ``--reach`` cells of a station whose
sensing disk holds the most mean intensity not already covered by an
earlier pick. Each vehicle drives to its spot, stands still there (the
cheapest way to keep sensing: idle use only), and drives to the nearest
station to charge when its battery would not last the trip plus a margin.

It is not a learner and not a fair competitor: it is an estimate of what a
policy that had learned the map could reach, which says how far the
learners and the greedy heuristic are from the task's ceiling. Scored with
the execution-phase protocol of every other fleet (mobile_sensing.evaluation).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

import mobile_sensing as ms
from mobile_sensing.evaluation import EVAL_SEEDS, EVAL_STEPS, execution_stats

REPO = Path(__file__).resolve().parent.parent


def parking_spots(mean_level: np.ndarray, stations: np.ndarray, n: int, reach: float, radius: float) -> np.ndarray:
    """``n`` spots (x, y) within ``reach`` of a station, picked one at a time
    for the most mean intensity not yet covered."""
    h, w = mean_level.shape
    yy, xx = np.mgrid[0:h, 0:w]
    near = np.min(np.hypot(xx[..., None] - stations[:, 0], yy[..., None] - stations[:, 1]), axis=-1) <= reach
    candidates = np.argwhere(near)  # (y, x)
    free = np.ones((h, w), bool)
    spots = []
    for _ in range(n):
        best, best_value, best_disk = None, -1.0, None
        for y, x in candidates:
            disk = (xx - x) ** 2 + (yy - y) ** 2 <= radius * radius
            value = float((mean_level * disk * free).sum())
            if value > best_value:
                best, best_value, best_disk = (x, y), value, disk
        spots.append(best)
        free &= ~best_disk
    return np.array(spots, float)


def oracle_policy(config: dict, spots: np.ndarray):
    """The policy of the module docstring, for ``execution_phase``."""
    w, h = config["width"], config["height"]
    capacity = config["battery_capacity"]
    scale = config["station_offset_cells"]
    cost_per_cell = config["battery_per_speed"] + config["battery_idle"] / config["max_speed"]
    margin = 4.0 * config["battery_idle"]
    charge_r = config["charge_radius"]

    def toward(vec: np.ndarray) -> np.ndarray:
        length = float(np.hypot(*vec))
        if length < 1e-6:
            return np.zeros(2, np.float32)
        # Cartesian actions: the direction, scaled so that speed = min(length, S_max).
        return (vec / length * min(length / config["max_speed"], 1.0)).astype(np.float32)

    def policy(obs: np.ndarray, charging):
        m, n, _ = obs.shape
        if charging is None:
            charging = np.zeros((m, n), bool)
        actions = np.zeros((m, n, 2), np.float32)
        for world in range(m):
            pos = (obs[world, :, 0:2] + 1.0) / 2.0 * np.array([w - 1, h - 1])
            for v in range(n):
                battery = obs[world, v, 5] * capacity
                to_station = np.clip(obs[world, v, 6:8], -1.0, 1.0) * scale
                dist = float(np.hypot(*to_station))
                at_station = dist <= charge_r - 0.05
                if charging[world, v] and at_station and battery >= capacity - 1.0:
                    charging[world, v] = False
                if not charging[world, v] and not at_station and battery < dist * cost_per_cell + margin:
                    charging[world, v] = True
                if charging[world, v]:
                    actions[world, v] = 0.0 if at_station else toward(to_station)
                else:
                    actions[world, v] = toward(spots[v] - pos[v])
        return actions, charging

    return policy


def evaluate(env, reach: float = 5.0, eval_seeds: tuple[int, ...] = EVAL_SEEDS, eval_steps: int = EVAL_STEPS) -> dict:
    """The oracle on ``env``'s world through the execution phase: every
    statistic of ``execution_stats`` (depletions included). Raises
    ValueError on a world whose actions or observation it cannot read."""
    config = env.config
    if config["action_mapping"] != "cartesian" or config["station_offset_cells"] <= 0:
        raise ValueError(
            "the oracle reads cartesian actions and a station offset in cells; got "
            f"action_mapping = {config['action_mapping']!r}, station_offset_cells = {config['station_offset_cells']}"
        )
    if config.get("random_stations", 0) or not config["stations"]:
        raise ValueError(
            "the oracle parks near stations it knows before the episode; this world draws "
            f"{config.get('random_stations', 0)} stations at random per episode (the `scale` scenario)"
        )
    mean_level = np.asarray(env.event_levels(), float).mean(axis=0) + config["noise_scale"] / 2.0
    spots = parking_spots(
        mean_level, np.asarray(config["stations"], float), config["num_vehicles"], reach, config["sensing_radius"]
    )
    return execution_stats(oracle_policy(config, spots), config, eval_seeds=eval_seeds, eval_steps=eval_steps)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--map", choices=("procedural", "vienna"), default="procedural")
    ap.add_argument("--reach", type=float, default=5.0, help="parking spots lie within this many cells of a station")
    ap.add_argument("--data-dir", type=Path, default=REPO.parent / "shared" / "data")
    args = ap.parse_args(argv)
    kw = {}
    if args.map == "vienna":
        path = args.data_dir / "vienna_street_edges.csv"
        if not path.exists():
            print(f"error: {path} not found (give --data-dir)", file=sys.stderr)
            return 2
        kw["map"] = {"source": "street_graph", "path": str(path)}
    try:
        result = evaluate(ms.parallel_env(**kw), args.reach)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    keys = ("avg_reward", "sensing", "penalty", "coverage", "stations_used", "charging_share", "mean_speed")
    print(json.dumps({"map": args.map, "reach": args.reach, **{k: round(result[k], 3) for k in keys}}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
