"""One env, one thread: the Rust worlds behind an env are borrowed mutably
for every call, so two threads calling one env at once collide. PyO3 then
raises ``RuntimeError: Already borrowed``; this says it in the project's
words, naming what to do instead."""

from __future__ import annotations

from typing import Any

SHARED_BETWEEN_THREADS = (
    "this environment was called from two threads at once; an env is not shared between threads: "
    "make one parallel_env() or VectorEnv per thread (or guard the env with a lock)"
)


class OneThreadAtATime:
    """Wraps the Rust batch; a borrow collision becomes a clear RuntimeError.
    Each method is wrapped once, on first use, so the hot path pays one
    attribute lookup and one ``try``."""

    def __init__(self, inner: Any) -> None:
        self._inner = inner

    def __getattr__(self, name: str) -> Any:
        attr = getattr(self._inner, name)
        if not callable(attr):
            return attr

        def call(*args: Any, **kwargs: Any) -> Any:
            try:
                return attr(*args, **kwargs)
            except RuntimeError as e:
                if "borrowed" in str(e).lower():
                    raise RuntimeError(SHARED_BETWEEN_THREADS) from None
                raise

        self.__dict__[name] = call  # found directly from now on
        return call
