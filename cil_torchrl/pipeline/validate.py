"""Checks of an experiment's settings that run before anything is collected or claimed.

:class:`~cil_torchrl.pipeline.ExperimentConfig` calls :func:`check_settings` on creation, so a
bad value is refused before ``--out`` is claimed and the corrected command is not refused as
"another configuration": a learning rate that is not a finite positive number, a hidden width
or baseline budget below 1, repeated methods, and sizes whose memory no machine of this one's
size holds (:func:`memory_lower_bound`, compared with :func:`physical_memory`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from typing import Any

__all__ = [
    "MAX_SEEDS",
    "check_settings",
    "memory_lower_bound",
    "physical_memory",
    "format_bytes",
]

#: the most training seeds one experiment takes (each one trains every method)
MAX_SEEDS = 10_000
#: bytes per stored value of an episode (int64 / float64 at most)
_VALUE_BYTES = 8
#: bytes per node of a causal diagram held in Python (the node, its edges and indexes)
_NODE_BYTES = 200
#: bytes per network parameter while training with Adam (value, gradient, two moments; float32)
_PARAMETER_BYTES = 16


def format_bytes(n: float) -> str:
    """``n`` bytes in the largest unit that keeps it >= 1 (decimal units).

    Examples:
        >>> format_bytes(512), format_bytes(3.2e9), format_bytes(4e21)
        ('512 B', '3.2 GB', '4e+06 PB')
    """
    for unit, size in (("PB", 1e15), ("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n:.0f} B"


def physical_memory() -> int | None:
    """This machine's physical memory in bytes (``None`` where the OS does not say)."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (AttributeError, OSError, ValueError):
        return None


def _values_per_step(variables: Sequence[Any]) -> int:
    """Stored values of one step: every variable's elements, plus action, reward and flags."""
    return sum(max(1, math.prod(v.shape)) for v in variables) + 4


def memory_lower_bound(
    variables: Sequence[Any],
    horizon: int,
    episodes: int,
    eval_episodes: int,
    num_envs: int,
    hidden: Sequence[int],
) -> dict[str, float]:
    """Bytes an experiment needs at the least, by what needs them.

    Each term is a floor, not an estimate of the peak: the expert episodes (training and
    evaluation) as stored, the batched envs' rollout buffer, the unrolled causal diagram, and
    the imitator's hidden layers under Adam (the input layer counted at one step's width).

    Examples:
        >>> from cil_torchrl.envs import HighwayEnv
        >>> need = memory_lower_bound(HighwayEnv.variables, 20, 200, 200, 64, (128, 128))
        >>> sorted(need), format_bytes(sum(need.values()))
        (['diagram', 'episodes', 'network', 'rollout buffer'], '1.37 MB')
    """
    per_step = _values_per_step(variables)
    widths = [per_step, *hidden]
    pairs = zip(widths[:-1], widths[1:], strict=True)
    return {
        "episodes": float(episodes + eval_episodes) * horizon * per_step * _VALUE_BYTES,
        "rollout buffer": float(num_envs) * horizon * per_step * _VALUE_BYTES,
        "diagram": float(horizon) * (len(variables) + 1) * _NODE_BYTES,
        "network": float(sum(a * b for a, b in pairs)) * _PARAMETER_BYTES,
    }


def _check_memory(config: Any, variables: Sequence[Any], horizon: int) -> None:
    available = physical_memory()
    if available is None:
        return
    need = memory_lower_bound(
        variables,
        horizon,
        config.episodes,
        config.eval_episodes,
        config.num_envs,
        tuple(config.hidden),
    )
    total = sum(need.values())
    if total > available:
        worst = max(need, key=need.get)
        raise ValueError(
            f"this experiment needs at least {format_bytes(total)} of memory ({worst}: "
            f"{format_bytes(need[worst])}; horizon {horizon}, {config.episodes} + "
            f"{config.eval_episodes} episodes, {config.num_envs} envs, hidden "
            f"{list(config.hidden)}), more than this machine's {format_bytes(available)}; "
            "choose smaller sizes"
        )


def _positive_int(name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")


def check_settings(config: Any, env_cls: type | None = None) -> None:
    """Refuses settings of an ``ExperimentConfig`` that would fail late or mean nonsense.

    Args:
        config: the configuration (its ``lr``, ``hidden``, ``methods``, ``seeds``,
            ``baseline_options``, ``horizon``, ``window`` and sizes are read).
        env_cls: the registered env class, for the memory floor (its per-step ``variables``
            and default ``horizon``); ``None`` skips that check.

    Raises:
        ValueError: naming the setting and the value.

    Examples:
        >>> from types import SimpleNamespace
        >>> config = SimpleNamespace(
        ...     lr=float("inf"),
        ...     hidden=(128,),
        ...     methods=("causal-bc", "naive-bc"),
        ...     seeds=(0,),
        ...     baseline_options={},
        ...     horizon=None,
        ...     window=None,
        ... )
        >>> check_settings(config)
        Traceback (most recent call last):
        ...
        ValueError: lr must be a finite number > 0, got inf
    """
    lr = config.lr
    if isinstance(lr, bool) or not isinstance(lr, (int, float)) or not math.isfinite(lr) or lr <= 0:
        raise ValueError(f"lr must be a finite number > 0, got {lr!r}")
    hidden = list(config.hidden)
    if not hidden:
        raise ValueError("hidden must name at least one width, e.g. 128,128")
    for width in hidden:
        _positive_int("every hidden width", width)
    repeated = sorted({m for m in config.methods if list(config.methods).count(m) > 1})
    if repeated:
        raise ValueError(f"methods repeat {repeated}: name each method once")
    if len(config.seeds) > MAX_SEEDS:
        raise ValueError(f"at most {MAX_SEEDS:,} training seeds, got {len(config.seeds):,}")
    options = config.baseline_options
    if not isinstance(options, Mapping):
        raise ValueError(f"baseline_options must be a mapping, got {options!r}")
    if "frames" in options:
        _positive_int("baseline_options['frames'] (--frames)", options["frames"])
    for name in ("horizon", "window", "dagger_refit_epochs"):  # optional ones
        value = getattr(config, name)
        if value is not None:
            _positive_int(name, value)
    if env_cls is not None and hasattr(env_cls, "variables"):
        horizon = config.horizon
        if horizon is None:
            horizon = _default_horizon(env_cls)
        _check_memory(config, env_cls.variables, horizon)


def _default_horizon(env_cls: type) -> int:
    """The ``horizon`` default of ``env_cls``'s constructor (1 when it has none)."""
    import inspect

    parameter = inspect.signature(env_cls.__init__).parameters.get("horizon")
    default = getattr(parameter, "default", None)
    return default if isinstance(default, int) and not isinstance(default, bool) else 1
