"""A benchmark task: one frozen, versioned experiment protocol with an id.

A :class:`Task` fixes everything a leaderboard row depends on: the env, its preset, confounding
strength, env options (fog mode, brake light, backend) and horizon; the expert and evaluation
episodes and the training seeds (the evaluation seeds follow from them,
``seed + EVAL_SEED_OFFSET``); the causal learner's view (minimal valid sets, window); and one
fitting protocol (:class:`Protocol`). Its :meth:`~Task.spec_hash` is the SHA-256 of that
specification, written into every result it produces, so a row always says exactly which
protocol made it. Changing a spec means a new version (``-v2``); ``tests/benchmark`` holds the
frozen hashes and fails when a spec changes silently.

Ids read ``<env>/<setting>-v<version>``, e.g. ``highway/confounded-h20-v1`` and its control
``highway/confounded-h20-s0-v1`` (the same protocol at ``confounding_strength = 0``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import MappingProxyType
from typing import Any, Literal

from cil_torchrl.pipeline import EVAL_SEED_OFFSET, ExperimentConfig

__all__ = ["Protocol", "Task", "BC_METHODS", "TASK_ID"]

#: ``<env>/<setting>-v<version>``
TASK_ID = re.compile(r"^[a-z0-9-]+/[a-z0-9-]+-v[0-9]+$")
#: the methods every π-backdoor task trains unless told otherwise
BC_METHODS = ("causal-bc", "naive-bc", "random")
Route = Literal["pi-backdoor", "surrogate"]


@dataclasses.dataclass(frozen=True)
class Protocol:
    """How a task's imitators are fitted: the one protocol of that task.

    Attributes:
        epochs: the BC budget in epochs.
        patience: epochs without a held-out improvement before BC stops (``patience == epochs``:
            no early stop, the best held-out epoch is kept; racetrack's mixture head needs it).
        batch_size: BC steps per minibatch.
        lr: Adam's learning rate.
        hidden: the BC network's hidden widths.
        imitator: the BC network (``"mlp"`` or a sequence imitator).
        distribution: the BC action distribution (``None``: the action's default).
        baseline_frames: the TorchRL baselines' (GAIL family, PPO, DAgger) budget in env frames.
        dagger_refit_epochs: the epochs of DAgger's refits between its first fit and its last,
            each warm-started (``None``: ``epochs``). Added after the first tasks were frozen, so
            a spec leaves it out at ``None`` and their hashes stand.

    Examples:
        >>> Protocol(epochs=200, patience=200, distribution="mixture").patience
        200
    """

    epochs: int = 100
    patience: int = 10
    batch_size: int = 256
    lr: float = 1e-3
    hidden: tuple[int, ...] = (128, 128)
    imitator: str = "mlp"
    distribution: str | None = None
    baseline_frames: int = 20_000
    dagger_refit_epochs: int | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden", tuple(self.hidden))

    def spec(self) -> dict[str, Any]:
        """The protocol's part of a task spec: every field, less those added after the first
        freeze (:data:`_LATER_FIELDS`) while they hold their default."""
        fields = dataclasses.asdict(self)
        for name in _LATER_FIELDS:
            if fields[name] is None:
                del fields[name]
        return fields


#: :class:`Protocol` fields added after tasks were frozen: left out of a spec at ``None``
_LATER_FIELDS = ("dagger_refit_epochs",)


@dataclasses.dataclass(frozen=True)
class Task:
    """One frozen benchmark task (see the module docstring).

    Attributes:
        id: ``<env>/<setting>-v<version>``.
        env: the env's name (``cil_torchrl.envs.ENVIRONMENTS``).
        description: one line for ``cil-torchrl benchmark list`` (not part of the spec).
        strength: ``confounding_strength``.
        preset: the env's preset.
        horizon: decisions per episode.
        episodes: expert episodes per training seed.
        eval_episodes: evaluation episodes per method and seed.
        seeds: training seeds (at least five: every claim is over them).
        env_kwargs: further env arguments (``fog``, ``brake_light``, ...).
        backend: the highway envs' traffic backend (``None`` for the other envs).
        view: the causal learner's sets (``"minimal"`` valid sets, or ``"identified"``).
        window: the view's window (``None``: the shortest exact one).
        protocol: the fitting protocol.
        methods: the methods the task trains by default (``random`` is the normalising floor).
        num_envs: envs stepped side by side. Part of the spec: an env's SCM stream is shared by
            its batch, so another ``num_envs`` gives other (equally distributed) episodes.
        workers: processes collecting expert data (changes speed, never a result).
        route: ``"pi-backdoor"`` or ``"surrogate"`` (MNIST).
        control_of: the id of the ``s = 1`` task this one is the ``s = 0`` control of.

    Examples:
        >>> task = Task(
        ...     id="highway/confounded-h10-v1",
        ...     env="highway",
        ...     description="toy",
        ...     strength=1.0,
        ...     preset="confounded",
        ...     horizon=10,
        ...     episodes=64,
        ...     eval_episodes=64,
        ...     seeds=(0, 1, 2, 3, 4),
        ...     backend="torch",
        ... )
        >>> len(task.spec_hash()), task.eval_seeds[0]
        (64, 1000003)
        >>> task.config("out", methods=("causal-bc", "naive-bc")).methods
        ('causal-bc', 'naive-bc')
    """

    id: str
    env: str
    description: str
    strength: float
    preset: str | None
    horizon: int
    episodes: int
    eval_episodes: int
    seeds: tuple[int, ...]
    env_kwargs: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    backend: str | None = None
    view: str = "minimal"
    window: int | None = None
    protocol: Protocol = Protocol()
    methods: tuple[str, ...] = BC_METHODS
    num_envs: int = 256
    workers: int = 1
    route: Route = "pi-backdoor"
    control_of: str | None = None

    def __post_init__(self) -> None:
        if not TASK_ID.match(self.id):
            raise ValueError(f"task id {self.id!r} does not read <env>/<setting>-v<version>")
        if self.id.split("/")[0] != self.env:
            raise ValueError(f"task id {self.id!r} does not start with its env {self.env!r}")
        seeds = tuple(self.seeds)
        if len(seeds) < 5 or len(set(seeds)) != len(seeds):
            raise ValueError(f"a task needs at least five distinct training seeds, got {seeds}")
        object.__setattr__(self, "seeds", seeds)
        object.__setattr__(self, "methods", tuple(self.methods))
        object.__setattr__(self, "env_kwargs", MappingProxyType(dict(self.env_kwargs)))

    @property
    def eval_seeds(self) -> tuple[int, ...]:
        """The env seeds every method of the task is evaluated on, one per training seed."""
        return tuple(seed + EVAL_SEED_OFFSET for seed in self.seeds)

    @property
    def version(self) -> int:
        """The task's version, the number after ``-v``."""
        return int(self.id.rsplit("-v", 1)[1])

    def spec(self) -> dict[str, Any]:
        """Everything the task's results depend on, JSON-ready (its id and version included;
        not its description, nor ``workers``, which changes only speed)."""
        fields = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        for name in ("description", "workers"):
            fields.pop(name)
        fields["env_kwargs"] = dict(sorted(self.env_kwargs.items()))
        fields["protocol"] = self.protocol.spec()
        fields["eval_seeds"] = list(self.eval_seeds)
        return json.loads(json.dumps(fields, default=list))

    def spec_hash(self) -> str:
        """SHA-256 of :meth:`spec` (sorted keys, compact JSON)."""
        text = json.dumps(self.spec(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()

    def folder_name(self) -> str:
        """The task's folder under a benchmark run's ``tasks/`` (its id, ``/`` -> ``__``)."""
        return self.id.replace("/", "__")

    def config(
        self, out: str | Path, methods: Sequence[str] | None = None, *, progress: bool = False
    ) -> ExperimentConfig:
        """The :class:`~cil_torchrl.pipeline.ExperimentConfig` that runs this task into ``out``.

        Raises:
            ValueError: for the surrogate route (MNIST runs through
                :func:`~cil_torchrl.pipeline.run_mnist_experiment`).
        """
        if self.route != "pi-backdoor":
            raise ValueError(f"{self.id} runs the surrogate route, not an ExperimentConfig")
        p = self.protocol
        options: dict[str, Any] = {}
        if self.backend is not None:
            options["backend"] = self.backend
        return ExperimentConfig(
            env=self.env,
            horizon=self.horizon if self.horizon > 1 else None,  # one-decision envs take none
            episodes=self.episodes,
            eval_episodes=self.eval_episodes,
            seeds=self.seeds,
            strength=self.strength,
            preset=self.preset,
            methods=tuple(methods) if methods is not None else self.methods,
            num_envs=self.num_envs,
            epochs=p.epochs,
            batch_size=p.batch_size,
            lr=p.lr,
            hidden=p.hidden,
            patience=p.patience,
            imitator=p.imitator,
            distribution=p.distribution,
            view=self.view,
            window=self.window,
            logger="none",
            out=out,
            env_kwargs=dict(self.env_kwargs),
            baseline_options={"frames": p.baseline_frames},
            dagger_refit_epochs=p.dagger_refit_epochs,
            certificate=True,
            workers=self.workers,
            progress=progress,
            **options,
        )
