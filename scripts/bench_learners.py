"""The native ConComm learner against the same learner in PyTorch, in one run.

Runs ``concomm bench-update`` (Rust: one update of all four networks with
batch 256 and seq_len 1, acting for 12 vehicles, the whole training loop's
env-steps per second, the update's matrix-product FLOPs counted from the
shapes, and the one-thread sgemm rate of the same kernel), then times in
PyTorch, with ``torch.set_num_threads(1)`` and with the default thread
count:

- the same update (same shapes: FC 64, ReLU, GRUCell 64, output layer; the
  critic's TD update with target networks, both actors through the critic
  with the receiver's share of its own message, the variation network and
  Adam);
- the same training loop on ``paper``: both actors and the critic's memory
  for 12 vehicles, one step of the Rust world through ``VectorEnv(1)``, a
  replay of per-vehicle transitions, a uniform batch of 256 and one update
  per env step;

and prints the ratios, each against PyTorch at its best thread setting.

The Rust numbers are medians of ``--rounds`` runs, alternating one thread
(``update_shards = 1``) with the minibatch in two parts on two threads
(``update_shards = 2, threads = 2``).

Usage: python scripts/bench_learners.py [--iters 200] [--loop-steps 300] [--rounds 3] [--concomm target/release/concomm]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import time

import numpy as np
import torch
from reproduce import machine  # the CPU and its widest vector extension

B, D, K, H, N = 256, 33, 6, 64, 12


class Recurrent(torch.nn.Module):
    def __init__(self, i: int, o: int, sigmoid: bool) -> None:
        super().__init__()
        self.fc, self.gru, self.head, self.sigmoid = (
            torch.nn.Linear(i, H),
            torch.nn.GRUCell(H, H),
            torch.nn.Linear(H, o),
            sigmoid,
        )

    def forward(self, x, h):
        out, y, _ = self.step(x, h)
        return out, y

    def step(self, x, h):
        """Output, pre-activation and the new hidden state."""
        h = self.gru(torch.relu(self.fc(x)), h)
        y = self.head(h)
        return (torch.sigmoid(y) if self.sigmoid else y), y, h


def make_update():
    comm, actor, critic = Recurrent(D, K, True), Recurrent(D + K, 2, True), Recurrent(D + 2 + K, 1, False)
    actor_t, critic_t = Recurrent(D + K, 2, True), Recurrent(D + 2 + K, 1, False)
    actor_t.load_state_dict(actor.state_dict())
    critic_t.load_state_dict(critic.state_dict())
    var = torch.nn.Sequential(
        torch.nn.Linear(D + 2, H), torch.nn.ReLU(), torch.nn.Linear(H, H), torch.nn.ReLU(),
        torch.nn.Linear(H, H), torch.nn.ReLU(), torch.nn.Linear(H, K),
    )  # fmt: skip
    opts = [
        torch.optim.Adam(m.parameters(), lr=lr) for m, lr in ((comm, 1e-4), (actor, 1e-4), (critic, 1e-3), (var, 1e-3))
    ]
    var_q, var_p, mean_p = torch.ones(K), torch.ones(K), torch.full((K,), 0.5)
    w = torch.full((B, 1), 1.0 / N)

    def update(batch: dict) -> None:
        o, o2, a, mg, mg2, mi_, r = (batch[k] for k in ("o", "o2", "a", "mg", "mg2", "m", "r"))
        hs = batch["h"]
        # variation network and the Gaussian MI reward
        pred = var(torch.cat([o, a], 1))
        e = (mg - pred).detach()
        mi = ((mg - mean_p) ** 2 / (2 * var_p) - e**2 / (2 * var_q) + 0.5 * torch.log(var_p / var_q)).sum(
            1, keepdim=True
        )
        loss_q = ((pred - mg) ** 2).mean()
        opts[3].zero_grad()
        loss_q.backward()
        torch.nn.utils.clip_grad_norm_(var.parameters(), 10.0)
        opts[3].step()
        r_hat = 0.5 * r + 0.5 * mi
        # critic (eq. 11)
        with torch.no_grad():
            a2, _ = actor_t(torch.cat([o2, mg2], 1), hs[3])
            q2, _ = critic_t(torch.cat([o2, a2, mg2], 1), hs[4])
            y = 0.1 * r_hat + 0.99 * q2
        q, _ = critic(torch.cat([o, a, mg], 1), hs[2])
        loss_c = ((q - y) ** 2).mean()
        opts[2].zero_grad()
        loss_c.backward()
        torch.nn.utils.clip_grad_norm_(critic.parameters(), 10.0)
        opts[2].step()
        # actors (eqs. 9, 10)
        m_new, m_logits = comm(o, hs[0])
        mg_new = mg + w * (m_new - mi_)
        a_new, a_logits = actor(torch.cat([o, mg_new], 1), hs[1])
        q_pi, _ = critic(torch.cat([o, a_new, mg_new], 1), hs[2])
        loss_a = -q_pi.mean() + 1e-3 * (a_logits**2).mean() + 1e-3 * (m_logits**2).mean()
        opts[0].zero_grad()
        opts[1].zero_grad()
        loss_a.backward()
        torch.nn.utils.clip_grad_norm_(actor.parameters(), 10.0)
        torch.nn.utils.clip_grad_norm_(comm.parameters(), 10.0)
        opts[0].step()
        opts[1].step()
        with torch.no_grad():
            for t_net, net in ((actor_t, actor), (critic_t, critic)):
                for pt, p in zip(t_net.parameters(), net.parameters(), strict=True):
                    pt.mul_(0.99).add_(0.01 * p)

    nets = {"comm": comm, "actor": actor, "critic": critic}
    return update, nets


def random_batch() -> dict:
    g = torch.Generator().manual_seed(0)
    batch = {k: torch.rand(B, width, generator=g) for k, width in (("o", D), ("o2", D), ("a", 2), ("r", 1))}
    batch.update({k: torch.rand(B, K, generator=g) for k in ("mg", "mg2", "m")})
    batch["h"] = [torch.rand(B, H, generator=g) for _ in range(5)]
    return batch


def with_threads(threads: int | None, fn):
    default = torch.get_num_threads()
    torch.set_num_threads(threads or default)
    try:
        return fn()
    finally:
        torch.set_num_threads(default)


def time_update(iters: int) -> float:
    """Milliseconds per update on a fixed batch."""
    update, _ = make_update()
    batch = random_batch()
    for _ in range(20):
        update(batch)
    start = time.perf_counter()
    for _ in range(iters):
        update(batch)
    return (time.perf_counter() - start) / iters * 1e3


class Replay:
    """Per-vehicle transitions in preallocated arrays, as the native replay
    keeps them: observation, action, received message, own message,
    reward, next observation and message, and the five hidden states."""

    def __init__(self, capacity: int) -> None:
        widths = {"o": D, "o2": D, "a": 2, "mg": K, "mg2": K, "m": K, "r": 1}
        self.cols = {k: np.zeros((capacity, w), np.float32) for k, w in widths.items()}
        self.hidden = np.zeros((5, capacity, H), np.float32)
        self.capacity, self.size, self.next = capacity, 0, 0
        self.rng = np.random.default_rng(0)

    def push(self, rows: dict, hidden: list) -> None:
        n = len(rows["r"])
        idx = (self.next + np.arange(n)) % self.capacity
        for k, v in rows.items():
            self.cols[k][idx] = v
        for j, h in enumerate(hidden):
            self.hidden[j, idx] = h
        self.next = (self.next + n) % self.capacity
        self.size = min(self.size + n, self.capacity)

    def sample(self) -> dict:
        idx = self.rng.integers(0, self.size, B)
        batch = {k: torch.from_numpy(v[idx]) for k, v in self.cols.items()}
        batch["h"] = [torch.from_numpy(self.hidden[j, idx]) for j in range(5)]
        return batch


def loop_rate(steps: int) -> float:
    """Env-steps per second of the whole training loop on ``paper``."""
    import mobile_sensing as ms

    env = ms.VectorEnv(1, "paper")
    n = env.num_vehicles
    update, nets = make_update()
    replay = Replay(100_000)
    obs = torch.from_numpy(env.reset(seed=0)[0])
    h = [torch.zeros(n, H) for _ in range(3)]  # comm, actor, critic memories
    mg = torch.zeros(n, K)
    noise = torch.Generator().manual_seed(1)

    def step() -> None:
        nonlocal obs, mg
        with torch.no_grad():
            h_in = [x.clone() for x in h]
            m, _, h[0] = nets["comm"].step(obs, h[0])
            mg_now = m.mean(0, keepdim=True).expand(n, K)
            a, _, h[1] = nets["actor"].step(torch.cat([obs, mg_now], 1), h[1])
            a = (a + 0.1 * torch.randn(n, 2, generator=noise)).clamp(0, 1)
            _, _, h[2] = nets["critic"].step(torch.cat([obs, a, mg_now], 1), h[2])
        next_obs, rewards, *_ = env.step((2 * a - 1).numpy()[None].astype(np.float32))
        next_t = torch.from_numpy(next_obs[0])
        rows = {"o": obs, "o2": next_t, "a": a, "mg": mg_now, "mg2": mg_now, "m": m, "r": rewards[0][:, None]}
        replay.push({k: np.asarray(v) for k, v in rows.items()}, [h_in[0], h_in[1], h_in[2], h[1], h[2]])
        obs, mg = next_t, mg_now
        update(replay.sample())

    for _ in range(30):  # fills the replay past one batch
        step()
    start = time.perf_counter()
    for _ in range(steps):
        step()
    return steps / (time.perf_counter() - start)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--iters", type=int, default=200, help="timed updates")
    p.add_argument("--loop-steps", type=int, default=300, help="timed env steps of the training loop")
    p.add_argument("--concomm", default="target/release/concomm")
    p.add_argument("--rounds", type=int, default=3, help="interleaved runs of each Rust setting (the median is shown)")
    a = p.parse_args()

    def bench_update(shards: int) -> dict:
        cmd = [a.concomm, "bench-update", "--iters", str(a.iters)]
        cmd += ["--update-shards", str(shards), "--threads", str(shards)]
        return json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)

    # One thread, then the minibatch in two parts on two threads, alternately.
    runs = {1: [], 2: []}
    for _ in range(a.rounds):
        for shards in runs:
            runs[shards].append(bench_update(shards))

    def median(shards: int, key: str) -> float:
        return float(np.median([r[key] for r in runs[shards]]))

    rust = {key: median(1, key) for key in runs[1][0] if isinstance(runs[1][0][key], float)}
    rust2 = {key: median(2, key) for key in ("update_ms", "loop_env_steps_per_s")}
    default_threads = torch.get_num_threads()
    t1, td = with_threads(1, lambda: time_update(a.iters)), with_threads(None, lambda: time_update(a.iters))
    l1 = with_threads(1, lambda: loop_rate(a.loop_steps))
    ld = with_threads(None, lambda: loop_rate(a.loop_steps))
    best, best_loop = min(t1, td), max(l1, ld)
    cpu = machine()
    print(f"ConComm, batch {B}, seq_len 1 (torch {torch.__version__}, default threads {default_threads})")
    print(
        f"CPU: {cpu['cpu']}, {cpu['cores']} logical cores, widest vector extension {cpu['simd']}; "
        f"the Rust networks ran on their {runs[1][0]['vector_path']} path"
    )
    print(f"\n{'update':<34} {'ms / update':>12} {'x Rust':>8}")
    print(f"{'Rust (learners, 1 thread)':<34} {rust['update_ms']:>12.3f} {1.0:>8.2f}")
    print(
        f"{'Rust, 2 parts on 2 threads':<34} {rust2['update_ms']:>12.3f} {rust2['update_ms'] / rust['update_ms']:>8.2f}"
    )
    print(f"{'PyTorch, 1 thread':<34} {t1:>12.3f} {t1 / rust['update_ms']:>8.2f}")
    print(f"{f'PyTorch, {default_threads} threads':<34} {td:>12.3f} {td / rust['update_ms']:>8.2f}")
    print(f"\n{'training loop on paper':<34} {'env-steps/s':>12} {'Rust x':>8}")
    rust_loop = rust["loop_env_steps_per_s"]
    print(f"{'Rust (concomm train, 1 thread)':<34} {rust_loop:>12.1f} {1.0:>8.2f}")
    rust_loop2 = rust2["loop_env_steps_per_s"]
    print(f"{'Rust, update_shards 2, 2 threads':<34} {rust_loop2:>12.1f} {rust_loop / rust_loop2:>8.2f}")
    print(f"{'PyTorch, 1 thread':<34} {l1:>12.1f} {rust_loop / l1:>8.2f}")
    print(f"{f'PyTorch, {default_threads} threads':<34} {ld:>12.1f} {rust_loop / ld:>8.2f}")
    print(f"\nRust update: {best / rust['update_ms']:.2f}x the PyTorch update at its best thread setting")
    print(f"Rust loop: {rust_loop / best_loop:.2f}x the PyTorch loop at its best thread setting")
    print(
        f"Rust, update_shards 2 on 2 threads: update {rust['update_ms'] / rust2['update_ms']:.2f}x, "
        f"loop {rust_loop2 / rust_loop:.2f}x the one-thread Rust; loop {rust_loop2 / best_loop:.2f}x PyTorch's best"
    )
    rate, peak = rust["update_gflop_per_s"], rust["sgemm_1024_gflop_per_s"]
    shares = [r["update_share_of_sgemm"] for r in runs[1]]
    print(
        f"Rust update: {rust['update_mflop']:.1f} MFLOP of matrix products (from the shapes) at {rate:.1f} GFLOP/s; "
        f"one-thread sgemm on 1024^3 {peak:.1f} GFLOP/s "
        f"({rust['sgemm_256x64x192_gflop_per_s']:.1f} GFLOP/s on the update's 256 x 64 x 192)"
    )
    print(
        f"Rust update's share of one-thread sgemm, interleaved in each run: {100 * rust['update_share_of_sgemm']:.0f}% "
        f"(median; runs: {', '.join(f'{100 * x:.0f}%' for x in shares)})"
    )
    print(f"Rust acting, 12 vehicles (both actors + aggregation): {rust['act_us']:.1f} us")


if __name__ == "__main__":
    main()
