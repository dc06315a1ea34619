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

import time
from collections.abc import Callable, Mapping, Sequence
from functools import partial
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

import cil_torchrl.envs as envs
from cil_torchrl.evaluation import Dashboard, build_results, certify, format_table, load_results
from cil_torchrl.evaluation.aggregate import (
    SeedRun,
    action_statistics,
    aggregate_methods,
    result_keys,
)
from cil_torchrl.evaluation.figures import experiment_figures
from cil_torchrl.pipeline.config import (  # re-exported: their documented home
    CERTIFICATE_SEED_OFFSET,
    DEFAULT_SEEDS,
    EVAL_SEED_OFFSET,
    INTERACTION_SEED_OFFSET,
    UNHASHED_SETTINGS,
    VIEW_KINDS,
    ExperimentConfig,
    run_folder,
    seed_key,
)
from cil_torchrl.pipeline.methods import get_method
from cil_torchrl.pipeline.runs import RunCache
from cil_torchrl.pipeline.seed_run import prefetch_expert_data, run_seed
from cil_torchrl.pipeline.views import (  # re-exported: their documented home
    build_views,
    identification_record,
    identify_env,
    view_record,
)
from cil_torchrl.policies.bc import action_head
from cil_torchrl.transforms import StepSlotTransform

__all__ = [
    "ExperimentConfig",
    "run_experiment",
    "cached_seed_results",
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


def _log_history(dash: Dashboard, seed: int, run: SeedRun) -> None:
    """Each method's training curves of one seed, as dashboard scalars per epoch."""
    for name, history in run.history.items():
        for epoch in range(len(next(iter(history.values()), []))):
            dash.log_scalars(
                {f"seed{seed}/{name}/{k}": v[epoch] for k, v in history.items()}, step=epoch
            )


def cached_seed_results(
    cache: RunCache,
    seeds: Sequence[int],
    key: Callable[[int], str],
    compute: Callable[[int], Mapping[str, Any]],
    *,
    progress: bool = True,
) -> list[dict[str, Any]]:
    """Each training seed's results, in seed order: ``compute(seed)``, or its cached value.

    The seed loop every experiment runs (the π-backdoor and the MNIST one): a seed whose
    ``key(seed)`` is in ``cache`` is read back instead of recomputed, so an interrupted run
    resumes where it stopped.
    """
    return [
        cache.seed_result(key(seed), partial(compute, seed))
        for seed in tqdm(seeds, desc="training seeds", disable=not progress)
    ]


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
    result = probe.identify()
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
    cache = RunCache(out / "cache", folder.ledger) if cache_dir is None else RunCache(cache_dir)
    name = (
        f"{config.env}-{config.preset}-s{config.strength:g}"
        if config.preset
        else f"{config.env}-s{config.strength:g}"
    )
    with folder.dashboard(config.logger, name, group) as dash:
        if config.workers > 1:
            prefetch_expert_data(config, make_env, cache)
        runs = [
            SeedRun(**cached)
            for cached in cached_seed_results(
                cache,
                config.seeds,
                partial(seed_key, config),
                lambda seed: run_seed(config, seed, make_env, views, cache, probe).to_cache(),
                progress=config.progress,
            )
        ]
        for seed, run in zip(config.seeds, runs, strict=True):
            _log_history(dash, seed, run)
        certificate = None
        if config.certificate and probe.cue is not None:
            seed = config.seeds[0]
            certificate = certify(
                make_env,
                episodes=config.episodes,
                eval_episodes=config.eval_episodes,
                data_seed=CERTIFICATE_SEED_OFFSET + seed,
                eval_seed=EVAL_SEED_OFFSET + seed,
                # the seed's own expert evaluation is the certificate's expert rollout
                expert_returns=runs[0].returns["expert"],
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
        method_views = {name: get_method(name).view for name in config.methods}
        keys = result_keys(method_views)
        methods, gap = aggregate_methods(
            {key: [r.returns[name] for r in runs] for name, key in keys.items()},
            action_statistics(runs, keys, method_views, probe.action, record["view"]["label"]),
        )
        results = build_results(
            env=config.env,
            horizon=probe.horizon,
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
            gap=gap,
        )
        results["config_hash"] = folder.hash
        folder.publish(  # results.json last: the run is complete
            dash,
            results,
            lambda stage: experiment_figures(stage, probe, results, runs, diagram, keys),
        )
    return results


def print_report(results: Mapping[str, Any], out: str | Path) -> None:
    """Prints the comparison table and where the outputs are."""
    print(format_table(results))
    print(f"\nresults: {Path(out) / 'results.json'}\nsummary: {Path(out) / 'summary.md'}")
