"""An env used by two threads at once says so in the project's words.

Regression: two Python threads stepping one env got PyO3's bare
``RuntimeError: Already borrowed``."""

from __future__ import annotations

import threading

import numpy as np
import pytest

import mobile_sensing as ms
from mobile_sensing._threads import SHARED_BETWEEN_THREADS, OneThreadAtATime


class _Collides:
    def step(self):
        raise RuntimeError("Already borrowed")

    def other(self):
        raise RuntimeError("something else")


def test_a_borrow_collision_names_the_fix():
    guarded = OneThreadAtATime(_Collides())
    with pytest.raises(RuntimeError, match="an env is not shared between threads: make one parallel_env"):
        guarded.step()
    with pytest.raises(RuntimeError, match="something else"):
        guarded.other()


def test_two_threads_on_one_vector_env_get_the_clear_error_or_none():
    env = ms.VectorEnv(64, "scale")
    env.reset(seed=0)
    actions = np.zeros((64, env.num_vehicles, 2), np.float32)
    errors: list[str] = []

    def work():
        try:
            for _ in range(200):
                env.step(actions)
        except RuntimeError as e:
            errors.append(str(e))

    threads = [threading.Thread(target=work) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    # Whether the threads collide depends on the scheduler; when they do, the words are ours.
    assert all(e == SHARED_BETWEEN_THREADS for e in errors), errors
