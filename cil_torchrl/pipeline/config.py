"""An experiment's settings and its cache-key policy.

:class:`ExperimentConfig` holds every setting of :func:`~cil_torchrl.pipeline.run_experiment`
(and of the ``cil-torchrl experiment`` options, derived from its fields), checked on creation.
The policy of what a setting changes lives here too: the run's config hash
(:func:`run_folder`, every setting but :data:`UNHASHED_SETTINGS`), one training seed's cache key
(:func:`seed_key`) and the expert data's (:func:`expert_key`). The env seeds of each collection
are fixed offsets of the training seed (:data:`EVAL_SEED_OFFSET`, ...), disjoint by design.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import cil_torchrl.envs as envs
from cil_torchrl.bounds import check_gamma
from cil_torchrl.pipeline.methods import TrainSettings, check_baseline_options, get_method
from cil_torchrl.pipeline.runs import RunFolder, config_hash, field_defaults
from cil_torchrl.pipeline.validate import check_settings
from cil_torchrl.policies import DISTRIBUTIONS, IMITATORS

__all__ = [
    "ExperimentConfig",
    "EVAL_SEED_OFFSET",
    "INTERACTION_SEED_OFFSET",
    "CERTIFICATE_SEED_OFFSET",
    "DEFAULT_SEEDS",
    "VIEW_KINDS",
    "UNHASHED_SETTINGS",
    "CONFOUNDER_MODE_ALIASES",
    "run_folder",
    "seed_key",
    "expert_key",
]

#: evaluation env seeds are ``EVAL_SEED_OFFSET + training seed``: disjoint from training data.
EVAL_SEED_OFFSET = 1_000_003
#: on-policy methods (GAIL, PPO) interact with envs seeded ``INTERACTION_SEED_OFFSET + seed``,
#: disjoint from both the expert data and the evaluation seeds.
INTERACTION_SEED_OFFSET = 2_000_003
#: the certificate's two expert collections use env seeds ``CERTIFICATE_SEED_OFFSET + seed`` and
#: ``... + 1`` (first training seed); its oracle rollouts run on that seed's evaluation envs.
CERTIFICATE_SEED_OFFSET = 3_000_003
#: training seeds of an experiment unless told otherwise (every claim rests on >= 5)
DEFAULT_SEEDS = (0, 1, 2, 3, 4)

#: the causal learner's sets: minimal valid ones (default) or the identification result's own
VIEW_KINDS = ("minimal", "identified")

#: settings that change no output: left out of the run's config hash
UNHASHED_SETTINGS = ("out", "progress", "workers")
#: ... and those that change no training seed's numbers either (the per-seed cache key)
_NOT_PER_SEED = (*UNHASHED_SETTINGS, "logger", "save_data", "save_policies", "seeds")
#: ... nor the expert's episodes (the expert-data cache key; everything else counts, so a new
#: setting can only cause a cache miss, never a wrong hit)
_NOT_EXPERT_DATA = (
    *_NOT_PER_SEED,
    "methods",
    "eval_episodes",
    "epochs",
    "batch_size",
    "lr",
    "hidden",
    "shared",
    "patience",
    "window",
    "baseline_options",
    "dagger_refit_epochs",
    "imitator",
    "distribution",
)


@dataclasses.dataclass
class ExperimentConfig:
    """Settings of :func:`run_experiment` (the ``cil-torchrl experiment`` options).

    Attributes:
        env: environment name (``cil_torchrl.envs.ENVIRONMENTS``).
        horizon: decisions per episode (``None``: the env's default).
        episodes: expert episodes per training seed.
        eval_episodes: evaluation episodes per method and training seed.
        seeds: training seeds (CIs are over these; default: 5).
        strength: ``confounding_strength`` of the env.
        preset: the env's preset (``None``: its ``experiment_preset``, ``"confounded"`` for the
            highway envs, where naive imitation provably costs return); resolved on creation.
        backend: traffic backend of the highway envs (``"torch"`` or ``"highway-env"``).
        methods: method names (``None``: causal-bc and naive-bc; the GANs for single-step highway).
        num_envs: environments stepped side by side when collecting and evaluating.
        epochs, batch_size, lr, hidden, shared, patience: BC training settings.
        imitator: the BC methods' network (``cil_torchrl.policies.IMITATORS``): ``"mlp"`` over
            the whole ``Z_t`` at each step, or a sequence imitator (``"gru"``, ``"lstm"``,
            ``"transformer"``) reading each step's own slots once
            (:class:`~cil_torchrl.transforms.StepSlotTransform`), for exact histories that grow
            with the horizon; its recurrent width (the transformer's ``d_model``) is
            ``hidden[0]``, its head's ``hidden[1:]``.
        sequence_batch_size: episodes per minibatch of a sequence imitator.
        distribution: the action distribution of the BC methods and of DAgger, which fits BC's
            actor (the GAIL family and PPO keep their own; ``None``: categorical for discrete
            actions, Gaussian for continuous ones; ``"normal"``, ``"tanh_normal"`` or
            ``"mixture"`` for continuous ones, see :func:`~cil_torchrl.policies.make_bc_actor`):
            ``"mixture"`` can represent a multimodal ``P(x | Z)``, as the causal imitator's is
            when the expert reacts to a hidden cue with distinct actions. Checked against the
            env's action before any data is collected.
        view: the causal learner's sets: ``"minimal"`` (the identified sets reduced to minimal
            valid ones, the default) or ``"identified"`` (the identification result's own sets).
        window: ``None``: exact, i.e. the shortest window holding every set for ``"minimal"``
            (nothing dropped) and the full history for ``"identified"``; an int ``k``: only the
            last ``k`` steps of each set (refused unless still valid, see ``allow_invalid_view``).
            The naive learner always gets the same history length (:func:`build_views`).
        allow_invalid_view: train the causal learner even on sets that are not a valid
            π-backdoor; every output then labels it "not a π-backdoor imitator".
        logger: ``"wandb"`` (offline), ``"csv"``, ``"tensorboard"`` or ``"none"``.
        out: output folder.
        save_data: also save each seed's expert dataset under ``out/data`` (when the seed
            trains, as for ``save_policies``).
        save_policies: also save each seed's trained policies, whole modules, as
            ``out/policies/seed{seed}/{method}.pt`` (``torch.load(path, weights_only=False)``;
            written when the seed trains, so a seed found in a shared ``cache_dir`` saves none).
        env_kwargs: extra env constructor arguments (e.g. ``{"fog": "markov"}``).
        baseline_options: budget options of the TorchRL baselines (``{"frames": 20000}``; see
            :class:`~cil_torchrl.baselines.GAILConfig`, :class:`~cil_torchrl.baselines.PPOConfig`).
        dagger_refit_epochs: the epochs of DAgger's refits between its first fit and its last,
            each warm-started (``None``, the default: ``epochs``, as every other fit; see
            :class:`~cil_torchrl.baselines.DAggerConfig`).
        certificate: also compute the env's bias certificate (envs with the certificate hooks).
        robust_gamma: the sensitivity Γ ≥ 1 that ``robust-bc`` guards against (``None``, the
            default, is Γ = ∞: no assumption beyond bounded rewards, the natural bounds; ``1``:
            the naive plug-in). ``inf`` is stored as ``None``, so the setting survives JSON
            (which has no infinity) and hashes alike. Its certificate in ``results.json``
            records it.
        workers: processes collecting the seeds' expert data side by side
            (:func:`~cil_torchrl.data.collect_expert_data`; worth it for the slow
            highway-env backend). The episodes, and so every result, are the same for any
            number of workers, so it is not part of the config hash.
        progress: progress bars.

    Examples:
        >>> config = ExperimentConfig(env="racetrack", seeds=(0, 1))
        >>> config.preset, config.methods, config.seeds
        ('confounded', ('causal-bc', 'naive-bc'), (0, 1))
    """

    env: str = "highway"
    horizon: int | None = None
    episodes: int = 200
    eval_episodes: int = 200
    seeds: Sequence[int] = DEFAULT_SEEDS
    strength: float = 1.0
    preset: str | None = None
    backend: str = "torch"
    methods: Sequence[str] | None = None
    num_envs: int = 64
    epochs: int = TrainSettings.epochs
    batch_size: int = TrainSettings.batch_size
    lr: float = TrainSettings.lr
    hidden: Sequence[int] = TrainSettings.hidden
    shared: bool = TrainSettings.shared
    patience: int = TrainSettings.patience
    imitator: str = TrainSettings.imitator
    sequence_batch_size: int = TrainSettings.sequence_batch_size
    distribution: str | None = TrainSettings.distribution
    view: str = "minimal"
    window: int | None = None
    allow_invalid_view: bool = False
    logger: str = "wandb"
    out: str | Path = "outputs/experiment"
    save_data: bool = False
    save_policies: bool = False
    env_kwargs: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    baseline_options: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    dagger_refit_epochs: int | None = TrainSettings.dagger_refit_epochs
    certificate: bool = True
    robust_gamma: float | None = None
    workers: int = 1
    progress: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.env, str) or not self.env:
            raise ValueError(f"env must be a non-empty name, got {self.env!r}")
        for name in (
            "episodes",
            "eval_episodes",
            "num_envs",
            "epochs",
            "batch_size",
            "patience",
            "sequence_batch_size",
            "workers",
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        seeds = list(self.seeds)
        if (
            not seeds
            or len(set(seeds)) != len(seeds)
            or not all(isinstance(s, int) and s >= 0 for s in seeds)
        ):
            raise ValueError(f"seeds must be distinct non-negative integers, got {self.seeds!r}")
        self.seeds = tuple(seeds)
        if self.methods is None:
            self.methods = (
                ("causal-gan", "naive-gan")
                if self.env == "single-step-highway"
                else ("causal-bc", "naive-bc")
            )
        self.methods = tuple(self.methods)
        if self.robust_gamma is not None:
            gamma = check_gamma(self.robust_gamma)
            self.robust_gamma = None if math.isinf(gamma) else gamma
        if self.robust_gamma is not None and "robust-bc" not in self.methods:
            raise ValueError(
                f"robust_gamma={self.robust_gamma:g} applies to robust-bc only, which is not "
                f"among the methods {list(self.methods)}"
            )
        for name in self.methods:
            get_method(name)
        views = {get_method(name).view for name in self.methods}
        if views != {"causal", "naive"}:
            raise ValueError(
                "methods must include at least one causal and one naive method, got "
                f"{list(self.methods)}"
            )
        if self.view not in VIEW_KINDS:
            raise ValueError(f"view must be one of {VIEW_KINDS}, got {self.view!r}")
        if self.env == "mnist":
            raise ValueError(
                "the MNIST experiment has no π-backdoor set; run it with run_mnist_experiment"
            )
        if self.imitator not in IMITATORS:
            raise ValueError(
                f"unknown imitator {self.imitator!r}; choose one of {', '.join(IMITATORS)}"
            )
        if self.imitator != "mlp":
            if self.window is not None:
                raise ValueError(
                    f"the {self.imitator} imitator remembers the history itself; it takes no window"
                )
            others = [
                name for name in self.methods if self.imitator not in get_method(name).imitators
            ]
            if others:
                raise ValueError(
                    f"imitator={self.imitator!r} applies to the BC methods only, not to {others}"
                )
        if self.distribution is not None:
            if self.distribution not in DISTRIBUTIONS:
                raise ValueError(
                    f"unknown distribution {self.distribution!r}; choose one of "
                    f"{', '.join(DISTRIBUTIONS)}"
                )
            others = [
                method.name
                for method in map(get_method, self.methods)
                if not method.own_actor and self.distribution not in method.distributions
            ]
            if others:
                raise ValueError(
                    f"distribution={self.distribution!r} applies to the methods that fit BC's "
                    f"actor only (the GAIL family and PPO keep their own), not to {others}"
                )
        cls = getattr(envs, envs.ENVIRONMENTS[self.env]) if self.env in envs.ENVIRONMENTS else None
        if cls is not None:
            self.preset = cls.check_preset(
                cls.experiment_preset if self.preset is None else self.preset
            )
        check_settings(self, cls)  # lr, widths, repeats, budgets, and a memory floor
        check_baseline_options(self.methods, self.train_settings())

    def env_arguments(self) -> dict[str, Any]:
        """Constructor arguments of the registered env (those its class accepts)."""
        if self.env not in envs.ENVIRONMENTS:
            raise ValueError(
                f"unknown environment {self.env!r}; choose one of {', '.join(envs.ENVIRONMENTS)}"
            )
        cls = getattr(envs, envs.ENVIRONMENTS[self.env])
        accepted = inspect.signature(cls.__init__).parameters
        kwargs: dict[str, Any] = {
            "confounding_strength": self.strength,
            "preset": self.preset,
            **self.env_kwargs,
        }
        if self.horizon is not None:
            kwargs["horizon"] = self.horizon
        if "backend" in accepted:
            kwargs.setdefault("backend", self.backend)
        if "fog" in kwargs and "fog" not in accepted:  # the confounder's mode under its own name
            alias = next((name for name in CONFOUNDER_MODE_ALIASES if name in accepted), None)
            if alias is not None:
                kwargs[alias] = kwargs.pop("fog")
        unknown = sorted(set(kwargs) - set(accepted))
        if unknown:
            raise ValueError(f"{cls.__name__} does not take {unknown}")
        return kwargs

    def train_settings(self) -> TrainSettings:
        """The trainers' settings of this configuration."""
        return TrainSettings(
            epochs=self.epochs,
            batch_size=self.batch_size,
            lr=self.lr,
            hidden=tuple(self.hidden),
            shared=self.shared,
            patience=self.patience,
            imitator=self.imitator,
            distribution=self.distribution,
            sequence_batch_size=self.sequence_batch_size,
            baseline=dict(self.baseline_options),
            dagger_refit_epochs=self.dagger_refit_epochs,
            robust_gamma=math.inf if self.robust_gamma is None else self.robust_gamma,
            progress=self.progress,
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready settings."""
        out = dataclasses.asdict(self)
        out["out"] = str(self.out)
        return json.loads(json.dumps(out, default=list))


def _settings_hash(config: ExperimentConfig, exclude: Sequence[str], **extra: Any) -> str:
    """:func:`~cil_torchrl.pipeline.runs.config_hash` of ``config`` (and ``extra``) without
    ``exclude``, settings at their :class:`ExperimentConfig` default left out."""
    return config_hash({**config.to_dict(), **extra}, exclude, field_defaults(type(config)))


def seed_key(config: ExperimentConfig, seed: int) -> str:
    """The cache key of training seed ``seed``'s numbers: every setting but those that change
    none of them (the output folder, the logger, the other seeds, ...).

    Examples:
        >>> a = ExperimentConfig(env="highway", seeds=(0, 1), logger="none")
        >>> seed_key(a, 0) == seed_key(ExperimentConfig(env="highway", seeds=(0, 7)), 0)
        True
        >>> seed_key(a, 0) == seed_key(ExperimentConfig(env="highway", epochs=3), 0)
        False
    """
    return _settings_hash(config, _NOT_PER_SEED, seed=seed)


def expert_key(config: ExperimentConfig, env_seed: int, episodes: int) -> str:
    """The cache key of ``episodes`` expert episodes on ``env_seed``: every setting but those
    that cannot change the expert's data (training and evaluation settings), so a new setting
    can only cause a cache miss, never a wrong hit.

    Examples:
        >>> a = ExperimentConfig(env="highway", epochs=3)
        >>> expert_key(a, 0, 10) == expert_key(ExperimentConfig(env="highway"), 0, 10)
        True
        >>> expert_key(a, 0, 10) == expert_key(a, 1, 10)
        False
    """
    return _settings_hash(config, _NOT_EXPERT_DATA, episodes=episodes, env_seed=env_seed)


#: what ``fog`` (the ``--fog`` option) is called by the envs whose confounder is not fog: the
#: landers' gust, the merge / roundabout weather
CONFOUNDER_MODE_ALIASES = ("gust", "weather")


def run_folder(config: ExperimentConfig) -> RunFolder:
    """The :class:`~cil_torchrl.pipeline.runs.RunFolder` of ``config.out`` for this configuration.

    Its hash covers the settings that differ from :class:`ExperimentConfig`'s defaults (and
    :data:`~cil_torchrl.pipeline.runs.RESULTS_VERSION`): a new setting with a default keeps
    every finished run valid.
    """
    defaults = field_defaults(type(config))
    return RunFolder(config.out, config.to_dict(), exclude=UNHASHED_SETTINGS, defaults=defaults)
