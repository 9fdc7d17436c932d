"""A pure-NumPy reference of the world's step, written from the paper's
equations (section 3 and 4.1) and the documented choices, not from the Rust
code. Tests check the Rust world against it; ``scripts/bench_env.py`` times
it as the NumPy peer.

All arithmetic that decides a comparison (distances, batteries) is done in
float32 like the world, so that boundary cases agree exactly.
"""

from __future__ import annotations

import numpy as np

F = np.float32


class ReferenceWorld:
    """Vectorised NumPy model of one world with a given map.

    ``levels``: ``[24, H, W]`` event levels; ``stations``: ``[S, 2]``;
    ``config``: the resolved config dict (``env.config``).
    """

    def __init__(self, config: dict, levels: np.ndarray, stations: np.ndarray) -> None:
        self.c = config
        self.levels = np.asarray(levels)
        self.stations = np.asarray(stations, F)
        self.h, self.w = self.levels.shape[1:]
        self.radius = F(config["sensing_radius"])
        r = int(np.ceil(config["sensing_radius"]))
        self.r = r
        dj, di = np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1), indexing="ij")
        self.offsets = np.stack([di.ravel(), dj.ravel()], axis=1)  # [P, 2] as (di, dj), row-major dy then dx

    # --- eq. and section 3: actions, movement, battery -----------------------
    def unit_to_physical(self, u: np.ndarray) -> np.ndarray:
        u = np.clip(np.asarray(u, F), -1, 1)
        s_max = F(self.c["max_speed"])
        if self.c.get("action_mapping", "cartesian") == "polar":
            share = (u[..., 0] + F(1)) * F(0.5)
            angle = (u[..., 1] + F(1)) * F(np.pi)
        else:  # a velocity, capped at max_speed
            share = np.minimum(np.sqrt(u[..., 0] * u[..., 0] + u[..., 1] * u[..., 1]), F(1))
            angle = np.mod(np.arctan2(u[..., 0], u[..., 1]), F(2 * np.pi)).astype(F)
        zone = F(self.c.get("action_deadzone", 0.0))
        if zone > 0:  # the bottom `zone` of the speed range stands still
            share = np.maximum((share - zone) / (F(1) - zone), F(0))
        return np.stack([share * s_max, angle], axis=-1)

    def move(self, pos: np.ndarray, physical: np.ndarray, alive: np.ndarray) -> np.ndarray:
        v = np.clip(physical[:, 0], 0, self.c["max_speed"]).astype(np.float64)
        phi = np.mod(physical[:, 1].astype(np.float64), 2 * np.pi)
        new = pos.astype(np.float64) + np.stack([v * np.sin(phi), v * np.cos(phi)], axis=1)
        new[:, 0] = np.clip(new[:, 0], 0, self.w - 1)
        new[:, 1] = np.clip(new[:, 1], 0, self.h - 1)
        return np.where(alive[:, None], new, pos)

    def battery(self, battery: np.ndarray, physical: np.ndarray, new_pos: np.ndarray, alive: np.ndarray):
        """(new battery, penalty, new alive) from Delta = beta v + Delta_0 and b_0 at stations."""
        c = self.c
        v = np.clip(physical[:, 0], 0, c["max_speed"]).astype(F)
        b = battery.astype(F) - (F(c["battery_per_speed"]) * v + F(c["battery_idle"]))
        d = self.stations[None, :, :] - new_pos.astype(F)[:, None, :]
        near = ((d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]) <= F(c["charge_radius"]) ** 2).any(axis=1)
        b = np.where(near, np.minimum(b + F(c["charge_amount"]), F(c["battery_capacity"])), b)
        b = np.where(alive, b, battery)
        depleted = alive & (b < 0)
        penalty = np.where(depleted, F(c["depletion_penalty"]), F(0))
        b = np.maximum(b, F(0))  # the battery stays in [0, b_max]
        new_alive = alive & ~depleted if c["depletion"] == "hard" else alive.copy()
        return b, penalty, new_alive

    # --- eq. 3, 6, 7: coverage and rewards ---------------------------------
    def coverage(self, pos: np.ndarray, alive: np.ndarray):
        """Flat point index per (vehicle, patch cell), and the in-disk mask."""
        pos = pos.astype(F)
        centre = np.floor(pos + F(0.5)).astype(np.int64)
        ij = centre[:, None, :] + self.offsets[None, :, :]  # [N, P, 2]
        d = ij.astype(F) - pos[:, None, :]
        inside = (ij[..., 0] >= 0) & (ij[..., 0] < self.w) & (ij[..., 1] >= 0) & (ij[..., 1] < self.h)
        mask = inside & ((d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]) <= self.radius * self.radius)
        mask &= alive[:, None]
        flat = np.where(mask, ij[..., 1] * self.w + ij[..., 0], 0)
        return flat, mask

    def rewards(self, pos: np.ndarray, alive: np.ndarray, tau: np.ndarray, penalty: np.ndarray):
        """(r_i, team sensing reward r, covered count): eq. 7 minus penalty (eq. 8), and eq. 6."""
        flat, mask = self.coverage(pos, alive)
        count = np.bincount(flat[mask], minlength=self.w * self.h)
        t = tau.reshape(-1).astype(np.float64)
        share = np.where(mask, t[flat] / np.maximum(count[flat], 1), 0.0).sum(axis=1)
        covered = count > 0
        return share - penalty, float(t[covered].sum()), int(covered.sum())

    def observe(self, pos, battery, alive, physical_last, tau, hour=0, seen_before=None, trail=None):
        """Observations [N, 8 + P + 4 K (+ N) (+ 2) (+ 1) (+ G^2) (+ 2 R)] in the documented layout.
        ``seen_before``: the fleet's seen map before this step (``[G, G]``, zeros after a reset);
        ``trail``: where each vehicle was 1 .. R steps ago (``[N, R, 2]``, newest first, from
        :meth:`shift_trail`)."""
        c = self.c
        n = pos.shape[0]
        w1, h1 = F(self.w - 1), F(self.h - 1)
        p = self.offsets.shape[0]
        freqs = int(c.get("position_features", 0))
        ids = n if c.get("agent_id", False) else 0
        clock = 2 if c.get("hour_features", False) else 0
        slack = 1 if c.get("battery_slack", False) else 0
        g = int(c.get("seen_map", 0))
        r = int(c.get("recent_path", 0))
        obs = np.zeros((n, 8 + p + 4 * freqs + ids + clock + slack + g * g + 2 * r), F)
        obs[:, 0] = F(2) * pos[:, 0] / w1 - F(1)
        obs[:, 1] = F(2) * pos[:, 1] / h1 - F(1)
        obs[:, 2] = physical_last[:, 0] / F(c["max_speed"])
        obs[:, 3] = np.sin(physical_last[:, 1])
        obs[:, 4] = np.cos(physical_last[:, 1])
        obs[:, 5] = np.clip(battery / F(c["battery_capacity"]), -1, 1)
        d = self.stations[None, :, :] - pos.astype(F)[:, None, :]
        k = np.argmin((d**2).sum(axis=2), axis=1)
        cells = F(c.get("station_offset_cells", 8.0))
        sx, sy = (cells, cells) if cells > 0 else (w1, h1)
        obs[:, 6] = np.clip(d[np.arange(n), k, 0] / sx, -1, 1)
        obs[:, 7] = np.clip(d[np.arange(n), k, 1] / sy, -1, 1)
        dist = np.sqrt((d[np.arange(n), k] ** 2).sum(axis=1)).astype(F)
        flat, mask = self.coverage(pos, alive)
        scale = F(1) / (F(4) + F(c["noise_scale"]))
        patch = np.where(mask, tau.reshape(-1)[flat] * scale, 0)
        if c.get("patch_values", "share") == "share":
            # Each vehicle's share of an event covered by k vehicles (eq. 7's terms).
            count = np.bincount(flat[mask], minlength=self.w * self.h)
            patch = np.where(mask, patch / np.maximum(count[flat], 1), 0)
        obs[:, 8 : 8 + p] = patch
        for k in range(freqs):
            # sin/cos of 2^k pi times the observed position, in float32 like the world.
            w = F(np.pi) * F(2**k)
            for axis in range(2):
                obs[:, 8 + p + 4 * k + 2 * axis] = np.sin(w * obs[:, axis])
                obs[:, 8 + p + 4 * k + 2 * axis + 1] = np.cos(w * obs[:, axis])
        if ids:
            obs[:, 8 + p + 4 * freqs : 8 + p + 4 * freqs + ids] = np.eye(n, dtype=F)
        at = 8 + p + 4 * freqs + ids
        if clock:
            angle = F(2 * np.pi) * F(hour) / F(24)
            obs[:, at : at + 2] = [np.sin(angle), np.cos(angle)]
        if slack:
            obs[:, at + clock] = np.clip((battery - self.reserve(dist)) / F(c["battery_capacity"]), -1, 1)
        if g:
            before = np.zeros((g, g)) if seen_before is None else seen_before
            obs[:, at + clock + slack : at + clock + slack + g * g] = self.seen_map(
                flat, mask, tau * scale, before
            ).ravel()
        if r:
            # Step k back lies at most k max_speed away: (p(t-k) - p(t)) / (k S_max), in float32.
            reach = np.arange(1, r + 1, dtype=F)[None, :, None] * F(c["max_speed"])
            offsets = np.clip((trail.astype(F) - pos.astype(F)[:, None, :]) / reach, -1, 1)
            obs[:, at + clock + slack + g * g :] = offsets.reshape(n, 2 * r)
        return obs

    @staticmethod
    def shift_trail(trail_before, pos_before):
        """Where each vehicle was 1 .. R steps ago after a step from ``pos_before``: that position
        first, then all but the oldest of ``trail_before`` (``[N, R, 2]``)."""
        if trail_before.shape[1] == 0:
            return trail_before
        return np.concatenate([pos_before[:, None, :], trail_before[:, :-1]], axis=1)

    def seen_map(self, flat, mask, scaled_tau, before) -> np.ndarray:
        """The fleet's seen map after sensing (``flat``, ``mask`` from :meth:`coverage`): each
        G x G cell that the fleet covers holds the mean ``scaled_tau`` (``tau / (4 +
        noise_scale)``) of its distinct covered points, the others keep ``before``."""
        g = int(self.c["seen_map"])
        covered = np.bincount(flat[mask], minlength=self.w * self.h) > 0
        j, i = np.divmod(np.arange(self.w * self.h), self.w)
        cell = (j * g // self.h) * g + i * g // self.w
        t = scaled_tau.reshape(-1).astype(np.float64)
        total = np.bincount(cell[covered], weights=t[covered], minlength=g * g)
        count = np.bincount(cell[covered], minlength=g * g)
        out = np.asarray(before, np.float64).reshape(-1).copy()
        out[count > 0] = total[count > 0] / count[count > 0]
        return out.reshape(g, g)

    def reserve(self, dist: np.ndarray) -> np.ndarray:
        """The battery shield's reserve at `dist` from the nearest station, in float32 like the world."""
        c = self.c
        to_disc = dist + F(1e-3) - F(c["charge_radius"])
        full = F(c["battery_per_speed"]) * F(c["max_speed"]) + F(c["battery_idle"])
        m = np.ceil(to_disc / F(c["max_speed"]))
        need = np.maximum((m - F(1)) * full, m * full - F(c["charge_amount"]))
        return np.where(to_disc <= 0, F(0), need).astype(F)

    # --- messages ------------------------------------------------------------
    def aggregate(self, pos: np.ndarray, alive: np.ndarray, messages: np.ndarray) -> np.ndarray:
        """Mean of the messages each vehicle hears (itself always; others if running and in range)."""
        n = pos.shape[0]
        hears = np.repeat(alive[None, :], n, axis=0)
        if self.c["comm"]["receivers"] == "range":
            d = pos.astype(F)[None, :, :] - pos.astype(F)[:, None, :]
            hears &= (d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]) <= F(self.c["comm"]["range"]) ** 2
        np.fill_diagonal(hears, True)
        return (hears.astype(np.float64) @ messages.astype(np.float64)) / hears.sum(axis=1, keepdims=True)

    # --- a whole step with its own noise (for benchmarks) ------------------
    def reset(self, seed: int, num_vehicles: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.t = 0
        self.hour0 = int(self.rng.integers(24))
        self.pos = self.rng.uniform(0, [self.w - 1, self.h - 1], size=(num_vehicles, 2)).astype(F)
        self.bat = np.full(num_vehicles, F(self.c["battery_capacity"]))
        self.alive = np.ones(num_vehicles, bool)
        self.last = np.zeros((num_vehicles, 2), F)

    def step(self, unit_actions: np.ndarray):
        """One step from unit-box actions: returns (obs, rewards)."""
        phys = self.unit_to_physical(unit_actions)
        new_pos = self.move(self.pos, phys, self.alive).astype(F)
        self.bat, penalty, self.alive = self.battery(self.bat, phys, new_pos, self.alive)
        self.pos, self.last, self.t = new_pos, phys, self.t + 1
        hour = (self.hour0 + self.t // self.c["steps_per_hour"]) % 24
        tau = self.levels[hour].astype(F) + F(self.c["noise_scale"]) * self.rng.random((self.h, self.w), F)
        rewards, _, _ = self.rewards(self.pos, self.alive, tau, penalty)
        return self.observe(self.pos, self.bat, self.alive, self.last, tau, hour), rewards
