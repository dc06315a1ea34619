"""The causal imitation pipeline: identify -> collect -> train -> evaluate -> report.

It composes the library's layers and owns no math of its own:

* :func:`collect_episodes` — whole episodes through a TorchRL collector;
* :class:`ExpertDataset` — episodes in a replay buffer, saved and verified on load;
* :data:`METHODS` — the imitators an experiment compares (each a view and a trainer);
* :func:`run_experiment` — the paper's protocol on one env, with held-out evaluation seeds;
* :func:`run_mnist_experiment` — the surrogate route where no π-backdoor set exists.
"""

from cil_torchrl.data import (  # re-exported: the data floor's, documented here too
    DatasetError,
    ExpertDataset,
    collect_episodes,
    episode_mask,
    episode_returns,
)
from cil_torchrl.pipeline.experiment import (
    EVAL_SEED_OFFSET,
    VIEW_KINDS,
    ExperimentConfig,
    build_views,
    identify_env,
    print_report,
    run_experiment,
    view_record,
)
from cil_torchrl.pipeline.methods import (
    METHODS,
    Method,
    TrainContext,
    TrainedPolicy,
    TrainSettings,
    get_method,
)
from cil_torchrl.transforms import (
    learner_steps,
)  # re-exported: the pipeline's way from episodes to fit data

__all__ = [
    "collect_episodes",
    "episode_mask",
    "episode_returns",
    "DatasetError",
    "ExpertDataset",
    "EVAL_SEED_OFFSET",
    "ExperimentConfig",
    "identify_env",
    "build_views",
    "view_record",
    "VIEW_KINDS",
    "print_report",
    "run_experiment",
    "METHODS",
    "Method",
    "TrainContext",
    "TrainSettings",
    "TrainedPolicy",
    "get_method",
    "learner_steps",
    "run_mnist_experiment",
]


def __getattr__(name: str):
    if name == "run_mnist_experiment":  # imports the MNIST env only when used
        from cil_torchrl.pipeline.mnist import run_mnist_experiment

        return run_mnist_experiment
    raise AttributeError(f"module 'cil_torchrl.pipeline' has no attribute {name!r}")
