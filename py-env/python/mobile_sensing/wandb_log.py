"""Weights & Biases for the Python trainers, without making wandb a
dependency: ``--wandb PROJECT`` on the baselines' and the integrations'
commands logs every metrics row there as it is written, under the same tags
as the run folder's TensorBoard files (``eval/avg_reward``, ...). wandb is
imported only when asked for; without it the command stops with one clear
error line. The native ``concomm train`` writes TensorBoard files only.
"""

from __future__ import annotations

from typing import Any

from . import _core


def start(project: str, *, name: str, config: dict[str, Any]) -> Any:
    """A wandb run in ``project`` (``wandb.init``), or a ``ValueError`` that
    says how to get wandb when it is not installed."""
    try:
        import wandb
    except ImportError:
        raise ValueError(
            "--wandb needs the wandb package (pip install wandb, then wandb login, or WANDB_MODE=offline); "
            "it is not a dependency of this project"
        ) from None
    return wandb.init(project=project, name=name, config=config)


def log_row(run: Any, row: dict[str, Any]) -> None:
    """One metrics row at its env step, each column under its TensorBoard tag."""
    run.log({_core.metric_tag(k): float(v) for k, v in row.items() if k != "step"}, step=int(row["step"]))
