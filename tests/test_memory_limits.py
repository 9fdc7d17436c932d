"""Settings too big for the machine raise a ValueError naming the setting
before anything is allocated. Regression: ``VectorEnv(65536, "scale")`` and a
2048 x 2048 world rendered at 64 px a cell aborted the interpreter
(``memory allocation of N bytes failed``)."""

from __future__ import annotations

import pytest

import mobile_sensing as ms


def test_too_many_worlds_are_refused_by_num_envs():
    # 65536 worlds of 1024 x 1024 points: terabytes, more than any machine has.
    with pytest.raises(ValueError, match=r"`num_envs`: needs .* GB for 65536 worlds of 12 vehicles"):
        ms.VectorEnv(65536, width=1024, height=1024)


def half_the_memory() -> int | None:
    """What env_core::memory allows one buffer here (None where unknown: 16 GB)."""
    try:
        with open("/proc/meminfo") as f:
            kib = next(int(line.split()[1]) for line in f if line.startswith("MemTotal:"))
        return kib * 1024 // 2
    except (OSError, StopIteration, ValueError):
        return None


def test_a_picture_too_big_for_memory_is_refused_by_render_cell_px():
    needed = (2048 * 64) ** 2 * 3  # 51.5 GB
    limit = half_the_memory() or 16 << 30
    if needed <= limit:
        pytest.skip(f"this machine may allocate {needed} bytes for one picture: nothing to refuse")
    env = ms.parallel_env(render_mode="rgb_array", render_cell_px=64, width=2048, height=2048)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"`render_cell_px`: needs 51.5 GB for a 131072 x 131072 picture"):
        env.render()
