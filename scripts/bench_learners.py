"""The native ConComm update against the identical update in PyTorch, in one run.

Runs ``concomm bench-update`` (Rust: one update of all four networks with
batch 256 and seq_len 1, acting for 12 vehicles, and the whole training
loop's env-steps per second), then times the same update written in
PyTorch (same shapes: FC 64, ReLU, GRUCell 64, output layer; the critic's
TD update with target networks, both actors through the critic with the
receiver's share of its own message, the variation network and Adam) with
``torch.set_num_threads(1)`` and with the default thread count, and prints
the ratios.

Usage: python scripts/bench_learners.py [--iters 200] [--concomm target/release/concomm]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import time

import torch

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
        h = self.gru(torch.relu(self.fc(x)), h)
        y = self.head(h)
        return (torch.sigmoid(y) if self.sigmoid else y), y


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
    g = torch.Generator().manual_seed(0)
    o, o2 = torch.rand(B, D, generator=g), torch.rand(B, D, generator=g)
    a, mg, mg2, mi_ = (
        torch.rand(B, 2, generator=g),
        torch.rand(B, K, generator=g),
        torch.rand(B, K, generator=g),
        torch.rand(B, K, generator=g),
    )
    r, w = torch.rand(B, 1, generator=g), torch.full((B, 1), 1.0 / N)
    hs = [torch.rand(B, H, generator=g) for _ in range(5)]
    var_q, var_p, mean_p = torch.ones(K), torch.ones(K), torch.full((K,), 0.5)

    def update():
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

    return update


def time_torch(threads: int | None, iters: int) -> float:
    default = torch.get_num_threads()
    torch.set_num_threads(threads or default)
    update = make_update()
    for _ in range(20):
        update()
    start = time.perf_counter()
    for _ in range(iters):
        update()
    ms = (time.perf_counter() - start) / iters * 1e3
    torch.set_num_threads(default)
    return ms


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--iters", type=int, default=200)
    p.add_argument("--concomm", default="target/release/concomm")
    a = p.parse_args()
    rust = json.loads(
        subprocess.run(
            [a.concomm, "bench-update", "--iters", str(a.iters)], check=True, capture_output=True, text=True
        ).stdout
    )
    default_threads = torch.get_num_threads()
    t1 = time_torch(1, a.iters)
    td = time_torch(None, a.iters)
    best = min(t1, td)
    print(f"ConComm update, batch {B}, seq_len 1 (torch {torch.__version__}, default threads {default_threads})")
    print(f"{'implementation':<32} {'ms / update':>12} {'x Rust':>8}")
    print(f"{'Rust (learners, 1 thread)':<32} {rust['update_ms']:>12.3f} {1.0:>8.2f}")
    print(f"{'PyTorch, 1 thread':<32} {t1:>12.3f} {t1 / rust['update_ms']:>8.2f}")
    print(f"{f'PyTorch, {default_threads} threads':<32} {td:>12.3f} {td / rust['update_ms']:>8.2f}")
    print(f"\nRust is {best / rust['update_ms']:.2f}x the PyTorch update at its best thread setting")
    print(f"Rust acting, 12 vehicles (both actors + aggregation): {rust['act_us']:.1f} us")
    print(f"Rust whole training loop on paper: {rust['loop_env_steps_per_s']:.0f} env-steps/s")


if __name__ == "__main__":
    main()
