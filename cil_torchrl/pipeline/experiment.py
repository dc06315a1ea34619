"""One experiment, end to end: identify -> collect -> train -> evaluate -> report.

The paper's protocol (its §3 and §5; see References) with its evaluation flaws fixed:

1. **identify** the π-backdoor sets of the env's causal diagram (sequential criterion for
   multi-step envs, single-step criterion otherwise);
2. **collect** expert episodes with a TorchRL collector (observational data, seed ``s``);
3. **train** every method on the same expert buffer, each in its own view of the data
   (:class:`~cil_torchrl.transforms.AdjustmentSetTransform`, :func:`build_views`): the
   causal view gets minimal valid π-backdoor sets, verified against the env's diagram (an
   invalid view is refused unless explicitly allowed, and then labelled "not a π-backdoor
   imitator"); the naive view gets every observed node over the same history length;
4. **evaluate** by interventional rollouts (the imitator acts) on **held-out** env seeds
   (``EVAL_SEED_OFFSET + s``, never used for training data, nor for the on-policy methods'
   own interaction, which uses ``INTERACTION_SEED_OFFSET + s``), next to the expert on the same
   seeds; confusion matrices of imitator vs expert actions on held-out expert trajectories;
   action variation across ``W = 0 / 1``;
5. **report**: ``results.json`` (returns with 95 % intervals over training seeds), plots,
   ``summary.md`` and a dashboard (wandb offline by default), with the env's bias certificate
   (:func:`~cil_torchrl.evaluation.certify`: oracle imitators and the first-order gap, no
   training) next to the trained imitators.

The output folder is a :class:`~cil_torchrl.pipeline.runs.RunFolder`: outputs are renamed into
place with ``results.json`` last (the marker of a complete run, holding the config hash); the
same configuration into a complete folder is a no-op, another one is refused unless
``force=True``; expert data and each finished training seed are cached
(:class:`~cil_torchrl.pipeline.runs.RunCache`), so an interrupted run resumes where it stopped.

References:
    * the paper, "Gymnasium for Causal Imitation Learning" (see :mod:`cil_torchrl`).
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import time
from collections.abc import Callable, Mapping, Sequence
from functools import partial
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import set_recurrent_mode
from tqdm.auto import tqdm

import cil_torchrl.envs as envs
from cil_torchrl.evaluation import (
    NOT_PI_BACKDOOR,
    PI_BACKDOOR,
    Dashboard,
    Identification,
    MethodResult,
    Results,
    action_histogram,
    action_variation,
    aggregate_returns,
    binned_histogram,
    build_results,
    certify,
    confusion_matrix,
    continuous_action_variation,
    format_table,
    l1_distance,
    labelled,
    load_results,
    paired_gap,
    plot_action_variation,
    plot_causal_diagram,
    plot_confusion_matrices,
    plot_histograms,
    plot_learning_curves,
    plot_returns,
    total_variation,
)
from cil_torchrl.identify import find_pi_backdoor, find_sequential_pi_backdoor
from cil_torchrl.pipeline.collect import collect_episodes, collect_expert_data, episode_returns
from cil_torchrl.pipeline.dataset import ExpertDataset
from cil_torchrl.pipeline.methods import TrainContext, TrainSettings, get_method
from cil_torchrl.pipeline.runs import (
    RunCache,
    RunFolder,
    config_hash,
    field_defaults,
    temporary_sibling,
)
from cil_torchrl.pipeline.validate import check_settings
from cil_torchrl.policies import DISTRIBUTIONS, IMITATORS, sequence_env_transforms
from cil_torchrl.policies.bc import action_head
from cil_torchrl.transforms import (
    VIEW_KEYS,
    AdjustmentSetTransform,
    StepSlotTransform,
    learner_episodes,
    learner_steps,
)

__all__ = [
    "ExperimentConfig",
    "run_experiment",
    "identify_env",
    "build_views",
    "view_record",
    "print_report",
    "EVAL_SEED_OFFSET",
    "INTERACTION_SEED_OFFSET",
    "VIEW_KINDS",
    "UNHASHED_SETTINGS",
    "run_folder",
    "CERTIFICATE_SEED_OFFSET",
    "DEFAULT_SEEDS",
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
#: bins of the continuous-action histogram (racetrack steering in [-1, 1])
_CONTINUOUS_BINS = 20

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
        distribution: the BC methods' action distribution (``None``: categorical for discrete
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
        certificate: also compute the env's bias certificate (envs with the certificate hooks).
        workers: processes collecting the seeds' expert data side by side
            (:func:`~cil_torchrl.pipeline.collect.collect_expert_data`; worth it for the slow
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
    certificate: bool = True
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
                name
                for name in self.methods
                if self.distribution not in get_method(name).distributions
            ]
            if others:
                raise ValueError(
                    f"distribution={self.distribution!r} applies to the BC methods only, not to "
                    f"{others}"
                )
        cls = getattr(envs, envs.ENVIRONMENTS[self.env]) if self.env in envs.ENVIRONMENTS else None
        if cls is not None:
            self.preset = cls.check_preset(
                cls.experiment_preset if self.preset is None else self.preset
            )
        check_settings(self, cls)  # lr, widths, repeats, budgets, and a memory floor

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


def identify_env(env) -> Any:
    """The π-backdoor result for ``env``'s diagram (single-step or sequential criterion)."""
    diagram = env.causal_diagram()
    actions = env.action_nodes()
    if env.is_single_step:
        return find_pi_backdoor(diagram, actions[0], env.outcome_node())
    return find_sequential_pi_backdoor(diagram, actions, env.outcome_node())


def identification_record(env, result) -> Identification:
    """The ``results.json`` identification entry of the π-backdoor route for ``env``."""
    return {
        "route": "pi-backdoor",
        "criterion": "π-backdoor" if env.is_single_step else "sequential π-backdoor",
        "imitable": bool(result.imitable),
        "reason": result.reason,
    }


def build_views(
    env,
    result,
    *,
    view: str = "minimal",
    window: int | None = None,
    allow_invalid: bool = False,
    sequence: bool = False,
) -> dict[str, AdjustmentSetTransform]:
    """The causal and the naive learner's views of ``env``, the causal one verified.

    * causal: ``view="minimal"`` reduces the identified sets to minimal valid ones
      (:func:`~cil_torchrl.identify.shrink_z_sets`) laid out over the shortest window that holds
      them (``window=None``; nothing is dropped); ``"identified"`` keeps the result's own sets
      (full history when ``window=None``). An int ``window`` keeps only the last ``k`` steps.
      ``sequence=True`` (for sequence imitators, which read each step's own slots) lays the
      same sets out at absolute times instead of by lag (exact layout, no window).
      The sets the learner receives are checked with Def. 2.3 and refused when invalid unless
      ``allow_invalid`` (:meth:`AdjustmentSetTransform.from_env`).
    * naive: every observed node before each action over the *same history length* as the
      causal view: the causal covariates plus everything the causal learner is denied (``W``
      and any other observed node), so the comparison isolates the confounded inputs.

    Raises:
        ValueError: an unknown ``view``, or an invalid causal view without ``allow_invalid``.

    Examples:
        >>> from cil_torchrl.envs import HighwayEnv
        >>> env = HighwayEnv(horizon=4, backend="torch", seed=0, brake_light="exogenous")
        >>> views = build_views(env, identify_env(env))
        >>> views["causal"].window, views["naive"].window, views["causal"].is_pi_backdoor
        (2, 2, True)
        >>> sorted(views["naive"].received_z_sets["X3"] - views["causal"].received_z_sets["X3"])
        ['A2', 'B2', 'D2', 'W2', 'W3']
    """
    if view not in VIEW_KINDS:
        raise ValueError(f"view must be one of {VIEW_KINDS}, got {view!r}")
    minimal = view == "minimal"
    if sequence and window is not None:
        raise ValueError("a sequence imitator remembers the history itself; it takes no window")
    fit = window is None and minimal and not sequence
    causal = AdjustmentSetTransform.from_env(
        env, result, "fit" if fit else window, minimal=minimal, allow_invalid=allow_invalid
    )
    return {"causal": causal, "naive": AdjustmentSetTransform.naive(env, like=causal)}


def view_record(view: AdjustmentSetTransform, result, kind: str, diagram) -> dict[str, Any]:
    """The ``results.json`` entries of a causal view: what the learner receives, and its verdict.

    ``z_sets`` (the received sets), ``identified_z_sets`` (the identification result's own) and
    ``view``: kind, window, ``valid``, the learner's label, the first failure with its open path,
    and per action the set size and whether its Def. 2.3 condition holds.
    """
    check = view.validity
    received = view.received_z_sets
    return {
        "z_sets": {a: sorted(z, key=diagram.index) for a, z in received.items()},
        "identified_z_sets": {
            a: sorted(result.z_sets.get(a, ()), key=diagram.index) for a in received
        },
        "view": {
            "kind": kind,
            "window": view.window,
            "valid": check.valid,
            "label": PI_BACKDOOR if check.valid else NOT_PI_BACKDOOR,
            "first_failure": check.first_failure,
            "reason": check.reason,
            "actions": {a: {"size": len(z), "valid": check.holds[a]} for a, z in received.items()},
        },
    }


def _split_variable(env) -> str | None:
    """The binary observed variable whose influence Fig. 10 measures (``W``), if any."""
    for var in env.variables:
        if var.name == "W" and var.observed and var.kind == "discrete" and var.n == 2:
            return "W"
    return None


def _action_pairs(policy, data: TensorDictBase) -> torch.Tensor:
    """``[2, N]``: the expert's and the policy's deterministic actions on held-out expert data.

    ``data`` is flat steps (an MLP view) or whole episodes with their mask (a step view, run
    in recurrent mode).
    """
    with (
        torch.no_grad(),
        set_exploration_type(ExplorationType.DETERMINISTIC),
        set_recurrent_mode(True),
    ):
        actions = policy(data.exclude("action").clone()).get("action")
    expert = data.get("action")
    if VIEW_KEYS.episode_mask in data.keys(True):
        mask = data.get(VIEW_KEYS.episode_mask)
        expert, actions = expert[mask], actions[mask]
    return torch.stack([expert, actions])


@dataclasses.dataclass
class _SeedRun:
    """Everything one training seed produces, for aggregation across seeds (and the cache)."""

    returns: dict[str, torch.Tensor] = dataclasses.field(default_factory=dict)
    actions: dict[str, tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]] = dataclasses.field(
        default_factory=dict
    )
    confusion: dict[str, torch.Tensor] = dataclasses.field(default_factory=dict)
    history: dict[str, dict[str, list[float]]] = dataclasses.field(default_factory=dict)
    budget: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)


def _rollout_record(episodes: TensorDictBase, split: str | None):
    mask = episodes.get(VIEW_KEYS.episode_mask)
    w = episodes.get(("observed", split)) if split is not None else None
    return episode_returns(episodes), (episodes.get("action"), mask, w)


def _expert_key(config: ExperimentConfig, env_seed: int, n: int) -> str:
    return _settings_hash(config, _NOT_EXPERT_DATA, episodes=n, env_seed=env_seed)


def _expert_episodes(
    config: ExperimentConfig,
    make_env: Callable[..., Any],
    env_seed: int,
    n: int,
    cache: RunCache,
    label: str,
) -> TensorDictBase:
    """``n`` expert episodes on ``env_seed``, from the cache when this data was collected before."""

    def collect() -> TensorDictBase:
        env = make_env(env_seed)
        try:
            return collect_episodes(env, env.expert_policy(), n, progress=config.progress and label)
        finally:
            env.close()

    metadata = {"env": config.env, "env_seed": env_seed}
    return cache.expert_data(_expert_key(config, env_seed, n), collect, metadata)


def _prefetch_expert_data(
    config: ExperimentConfig, make_env: Callable[..., Any], cache: RunCache
) -> None:
    """Collects, by ``config.workers`` processes, the expert data of every training seed still to
    run (its training and evaluation collections) into the cache, where :func:`_run_seed` finds
    it: the same episodes as collecting them one seed at a time."""
    jobs = [
        (env_seed, n)
        for seed in config.seeds
        if not cache.has_seed_result(_settings_hash(config, _NOT_PER_SEED, seed=seed))
        for env_seed, n in (
            (seed, config.episodes),
            (EVAL_SEED_OFFSET + seed, config.eval_episodes),
        )
        if not cache.has_expert_data(_expert_key(config, env_seed, n))
    ]
    label = config.progress and f"expert data ({config.workers} workers)"
    data = collect_expert_data(make_env, jobs, workers=config.workers, progress=label)
    for (env_seed, n), episodes in zip(jobs, data, strict=True):
        metadata = {"env": config.env, "env_seed": env_seed}
        cache.expert_data(_expert_key(config, env_seed, n), lambda e=episodes: e, metadata)


def _save_dataset(dataset: ExpertDataset, path: Path) -> None:
    """``--save-data``: the dataset folder, renamed into place whole (kept when already there)."""
    if path.is_dir():
        return  # written by an earlier, interrupted attempt at this same configuration
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_sibling(path)
    dataset.save(tmp)
    tmp.rename(path)


def _save_policy(policy: torch.nn.Module, path: Path) -> None:
    """``--save-policies``: one trained policy, written whole and renamed into place."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_sibling(path)
    torch.save(policy, tmp)
    tmp.rename(path)


def _run_seed(
    config: ExperimentConfig, seed: int, make_env: Callable[..., Any], views, cache: RunCache, env
) -> _SeedRun:
    """One training seed, start to finish (``env``: any instance of the env, for its sizes)."""
    run = _SeedRun()
    progress = config.progress
    split = _split_variable(env)
    episodes = _expert_episodes(
        config, make_env, seed, config.episodes, cache, f"seed {seed}: expert data"
    )
    dataset = ExpertDataset(episodes, {"env": config.env, "seed": seed, "horizon": env.horizon})
    if config.save_data:
        _save_dataset(dataset, Path(config.out) / "data" / f"seed{seed}")
    eval_seed = EVAL_SEED_OFFSET + seed
    expert_eval = _expert_episodes(
        config, make_env, eval_seed, config.eval_episodes, cache, f"seed {seed}: expert eval"
    )
    run.returns["expert"], run.actions["expert"] = _rollout_record(expert_eval, split)
    settings = config.train_settings()
    used = {get_method(name).view for name in config.methods}
    # each view of the expert data (for fitting) and of the held-out expert episodes (for the
    # confusion matrices) is computed once, however many methods share it
    prepare = learner_episodes if config.imitator != "mlp" else learner_steps
    train_steps = {v: prepare(views[v], dataset.episodes) for v in used}
    eval_steps = {v: prepare(views[v], expert_eval) for v in used}
    for name in config.methods:
        method = get_method(name)
        view = views[method.view]
        steps = train_steps[method.view]

        def make_view_env(env_seed: int, view=view):
            return TransformedEnv(make_env(env_seed), view.clone())

        with torch.random.fork_rng(devices=[]):  # network initialisation draws from torch's RNG
            torch.manual_seed(seed)
            context = TrainContext(
                view,
                env.action,
                env.horizon,
                partial(make_view_env, INTERACTION_SEED_OFFSET + seed),
            )
            trained = method.train(context, steps, settings, seed)
        run.history[name], run.budget[name] = trained.history, trained.budget
        if config.save_policies:
            _save_policy(
                trained.policy, Path(config.out) / "policies" / f"seed{seed}" / f"{name}.pt"
            )
        eval_env = make_view_env(eval_seed)
        if config.imitator != "mlp":  # episode starts and the recurrent state, carried step to step
            eval_env.append_transform(sequence_env_transforms(trained.policy))
        with torch.random.fork_rng(devices=[]):  # the imitator samples its actions from torch's RNG
            torch.manual_seed(eval_seed)
            rollouts = collect_episodes(
                eval_env,
                trained.policy,
                config.eval_episodes,
                progress=progress and f"seed {seed}: {name} eval",
            )
        eval_env.close()
        run.returns[name], run.actions[name] = _rollout_record(rollouts, split)
        run.confusion[name] = _action_pairs(trained.policy, eval_steps[method.view])
    return run


def _log_history(dash: Dashboard, seed: int, run: _SeedRun) -> None:
    """Each method's training curves of one seed, as dashboard scalars per epoch."""
    for name, history in run.history.items():
        for epoch in range(len(next(iter(history.values()), []))):
            dash.log_scalars(
                {f"seed{seed}/{name}/{k}": v[epoch] for k, v in history.items()}, step=epoch
            )


def _histogram(action_var, actions: torch.Tensor, mask: torch.Tensor) -> list[float]:
    """Action frequencies: per category (discrete) or on equal bins over the bounds (continuous)."""
    if action_var.kind == "discrete":
        return action_histogram(actions, action_var.n, mask=mask)
    scalar = actions.reshape(mask.shape[0], -1)[:, 0]
    return binned_histogram(scalar, _CONTINUOUS_BINS, (action_var.low, action_var.high), mask=mask)[
        "probs"
    ]


def _result_keys(methods: Sequence[str]) -> dict[str, str]:
    """Method name -> its key in the results: the first causal and the first naive method are
    ``"causal"`` and ``"naive"`` (the comparison the report leads with), others keep their name."""
    keys = {"expert": "expert"}
    for name in methods:
        view = get_method(name).view
        keys[name] = view if view not in keys.values() else name
    return keys


def _aggregate(
    config: ExperimentConfig,
    env,
    runs: list[_SeedRun],
    identification: Identification,
    record: Mapping[str, Any],
    elapsed: float,
    certificate: Mapping[str, Any] | None = None,
) -> Results:
    action_var = env.action
    keys = _result_keys(config.methods)
    pooled = {}
    for name in keys:
        actions = torch.cat(
            [r.actions[name][0].reshape(-1, *r.actions[name][0].shape[2:]) for r in runs]
        )
        mask = torch.cat([r.actions[name][1].reshape(-1) for r in runs])
        pooled[name] = (actions, mask, [r.actions[name][2] for r in runs])
    expert_hist = _histogram(action_var, pooled["expert"][0], pooled["expert"][1])
    methods: dict[str, MethodResult] = {}
    for name, key in keys.items():
        stats = aggregate_returns(
            [r.returns[name] for r in runs], over="episodes" if name == "expert" else "seeds"
        )
        hist = _histogram(action_var, pooled[name][0], pooled[name][1])
        stats["action_histogram"] = hist
        if name != "expert":
            if get_method(name).view == "causal":
                stats["label"] = record["view"]["label"]
            stats.update(
                method=name,
                view=get_method(name).view,
                l1=l1_distance(expert_hist, hist),
                tv=total_variation(expert_hist, hist),
                budget=[r.budget[name] for r in runs],
            )
            if action_var.kind == "discrete":
                pairs = torch.cat([r.confusion[name] for r in runs], 1)
                stats["confusion"] = confusion_matrix(pairs[0], pairs[1], action_var.n)
        if pooled[name][2][0] is not None:
            w = torch.cat([x.reshape(-1) for x in pooled[name][2]])
            actions, mask = pooled[name][0], pooled[name][1]
            if action_var.kind == "discrete":
                stats["w_variation"] = action_variation(actions, w, action_var.n, mask=mask)
            else:
                stats["w_variation"] = continuous_action_variation(
                    actions.reshape(w.shape[0], -1)[:, 0], w, mask=mask
                )
        methods[key] = stats
    per_seed = {
        view: torch.stack([r.returns[name].mean() for r in runs])
        for name, view in keys.items()
        if view in ("causal", "naive")
    }
    return build_results(
        env=config.env,
        horizon=env.horizon,
        episodes=config.episodes,
        eval_episodes=config.eval_episodes,
        seeds=config.seeds,
        eval_seeds=[EVAL_SEED_OFFSET + s for s in config.seeds],
        strength=config.strength,
        preset=config.preset,
        identification=identification,
        view=record,
        certificate=certificate,
        config=config.to_dict(),
        wall_time_s=elapsed,
        methods=methods,
        gap=paired_gap(per_seed["causal"], per_seed["naive"]),
    )


def _plots(
    out: Path, env, results: Mapping[str, Any], runs: list[_SeedRun], diagram, methods
) -> dict[str, Path]:
    keys = _result_keys(methods)
    names = list(keys.values())
    imitators = names[1:]
    shown = {
        n: labelled(n, results[n]) for n in names
    }  # an invalid causal view is labelled in every plot
    plots = {
        "Expected return (95% CI over training seeds)": plot_returns(
            {shown[n]: results[n] for n in names}, out / "returns.png"
        )
    }
    action_names = getattr(env, "action_names", None)
    if env.action.kind == "discrete":
        plots["Confusion on held-out expert trajectories"] = plot_confusion_matrices(
            {shown[n]: results[n]["confusion"] for n in imitators},
            out / "confusion.png",
            action_names=action_names,
        )
        plots["Action histograms"] = plot_histograms(
            {shown[n]: results[n]["action_histogram"] for n in names},
            out / "actions.png",
            bin_labels=action_names,
            xlabel="action",
            title="Action distribution: expert vs imitators",
        )
    if "w_variation" in results["expert"] and env.action.kind == "discrete":
        plots["Action variation across W"] = plot_action_variation(
            {shown[n]: results[n]["w_variation"] for n in names},
            out / "w_variation.png",
            action_names=action_names,
        )
    curves = {
        shown[keys[n]]: {k: v for k, v in runs[0].history[n].items() if k in ("train", "val")}
        for n in methods
    }
    curves = {n: c for n, c in curves.items() if c}
    if curves:
        plots["Learning curves (first seed)"] = plot_learning_curves(
            curves, out / "learning_curves.png"
        )
    if env.horizon <= 6 or env.is_single_step:
        plots["Causal diagram"] = plot_causal_diagram(diagram, out / "causal_diagram.png")
    return plots


def _registered_env(cls: type, num_envs: int, env_kwargs: Mapping[str, Any], seed: int):
    """``cls(batch_size=[num_envs], seed=seed, **env_kwargs)``: the default ``make_env``, a
    partial of this function so that it pickles to the collection workers."""
    return cls(batch_size=[num_envs], seed=seed, **env_kwargs)


def run_experiment(
    config: ExperimentConfig,
    make_env: Callable[[int], Any] | None = None,
    *,
    force: bool = False,
    cache_dir: str | Path | None = None,
    group: str | None = None,
) -> dict[str, Any]:
    """Runs the whole protocol for ``config``; writes the outputs under ``config.out``.

    A folder already holding this configuration's complete run is left as it is (its results
    are returned); an unfinished one is resumed, skipping the cached training seeds; a folder
    holding another configuration is refused unless ``force``. An interrupted run leaves no
    ``results.json`` and marks its wandb run failed (exit code 130).

    Args:
        config: the settings.
        make_env: ``seed -> ConfoundedEnv`` with ``batch_size=[config.num_envs]``, for an env
            outside the registry (default: ``config.env`` built with ``config.env_arguments()``).
            The caches assume it is a function of ``config`` (same config, same envs).
        force: clear ``config.out`` first when it holds a run of another configuration.
        cache_dir: where expert data and per-seed results are cached (default ``out/cache``; a
            sweep shares one between its cells).
        group: the wandb group of the run (a sweep's id), so the dashboard shows the grid.

    Returns:
        The results dictionary also written to ``out/results.json`` (with its ``config_hash``).

    Raises:
        RunConflictError: ``config.out`` holds another configuration's run (and not ``force``),
            or files no run wrote.

    Examples:
        >>> import tempfile
        >>> config = ExperimentConfig(
        ...     env="highway",
        ...     horizon=3,
        ...     episodes=16,
        ...     eval_episodes=16,
        ...     seeds=(0,),
        ...     num_envs=16,
        ...     epochs=2,
        ...     logger="none",
        ...     out=tempfile.mkdtemp(),
        ...     progress=False,
        ...     env_kwargs={"brake_light": "exogenous"},
        ... )
        >>> results = run_experiment(config)
        >>> results["z_sets"]["X2"], results["view"]["valid"], results["causal"]["label"]
        (['L1', 'X1', 'D2', 'L2', 'A2', 'B2'], True, 'π-backdoor imitator')
    """
    start = time.perf_counter()
    out = Path(config.out)
    folder = run_folder(config)
    if folder.state() == "complete":  # nothing to do
        return load_results(folder.results_path)
    if make_env is None:
        env_kwargs = config.env_arguments()
        cls = getattr(envs, envs.ENVIRONMENTS[config.env])
        make_env = partial(_registered_env, cls, config.num_envs, env_kwargs)

    probe = make_env(0)
    try:  # a distribution the action cannot take fails before any data is collected
        action_head(probe.action, config.distribution)
    except ValueError as error:
        probe.close()
        raise ValueError(
            f"distribution={config.distribution!r} does not fit {config.env}'s "
            f"{probe.action.kind} action {probe.action.name!r}: {error}"
        ) from error
    result = identify_env(probe)
    if not result.imitable:
        raise ValueError(
            f"{config.env} is not imitable by the π-backdoor criterion: {result.reason}"
        )
    views = build_views(
        probe,
        result,
        view=config.view,
        window=config.window,
        allow_invalid=config.allow_invalid_view,
        sequence=config.imitator != "mlp",
    )
    diagram = probe.causal_diagram()
    record = view_record(views["causal"], result, config.view, diagram)
    if config.imitator != "mlp":  # the same sets, each node read once at its own step
        views = {name: StepSlotTransform.from_view(view) for name, view in views.items()}
    probe.close()
    # the folder is claimed only once the settings have proved valid: a bad setting leaves no --out
    # behind
    folder.open(force)
    cache = RunCache(out / "cache" if cache_dir is None else cache_dir)
    name = (
        f"{config.env}-{config.preset}-s{config.strength:g}"
        if config.preset
        else f"{config.env}-s{config.strength:g}"
    )
    with folder.dashboard(config.logger, name, group) as dash:
        if config.workers > 1:
            _prefetch_expert_data(config, make_env, cache)
        runs = []
        for seed in tqdm(config.seeds, desc="training seeds", disable=not config.progress):
            key = _settings_hash(config, _NOT_PER_SEED, seed=seed)
            run = _SeedRun(
                **cache.seed_result(
                    key,
                    lambda seed=seed: vars(_run_seed(config, seed, make_env, views, cache, probe)),
                )
            )
            _log_history(dash, seed, run)
            runs.append(run)
        certificate = None
        if config.certificate and probe.cue is not None:
            seed = config.seeds[0]
            certificate = certify(
                make_env,
                episodes=config.episodes,
                eval_episodes=config.eval_episodes,
                data_seed=CERTIFICATE_SEED_OFFSET + seed,
                eval_seed=EVAL_SEED_OFFSET + seed,
                progress=config.progress,
            ).to_dict()
            dash.log_table(
                "certificate",
                [
                    {
                        "estimate": key,
                        "mean": v["mean"],
                        "ci95_lo": v["ci95"][0],
                        "ci95_hi": v["ci95"][1],
                    }
                    for key, v in certificate.items()
                    if isinstance(v, Mapping)
                ],
            )
        identification = identification_record(probe, result)
        elapsed = time.perf_counter() - start
        results = _aggregate(config, probe, runs, identification, record, elapsed, certificate)
        results["config_hash"] = folder.hash
        folder.publish(  # results.json last: the run is complete
            dash,
            results,
            lambda stage: _plots(stage, probe, results, runs, diagram, config.methods),
        )
    return results


def print_report(results: Mapping[str, Any], out: str | Path) -> None:
    """Prints the comparison table and where the outputs are."""
    print(format_table(results))
    print(f"\nresults: {Path(out) / 'results.json'}\nsummary: {Path(out) / 'summary.md'}")
