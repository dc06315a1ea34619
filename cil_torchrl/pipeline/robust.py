"""``robust-bc``: the robust imitator of :mod:`cil_torchrl.bounds` as a registered method.

It trains from the same expert episodes as every other method, on the learner's discrete state
(the current step's observed nodes, read from the naive view), and records its certificate in
the method's budget entry of ``results.json`` (``budget[i]["certificate"]``).
"""

from __future__ import annotations

from cil_torchrl.bounds import StateSpace, TabularPolicy, fit_robust
from cil_torchrl.pipeline.methods import TrainContext, TrainedPolicy, TrainSettings

__all__ = ["train_robust"]


def train_robust(context: TrainContext, steps, settings: TrainSettings, seed) -> TrainedPolicy:
    """Fit the robust imitator on ``context.episodes`` (``steps`` and ``seed`` are not needed:
    the fit is a deterministic dynamic program).

    Raises:
        ValueError: without the raw episodes or a known reward range in ``context``.
    """
    if context.episodes is None or context.reward_range is None:
        raise ValueError(
            "robust-bc needs the expert's raw episodes and the env's step-reward range "
            "(TrainContext.episodes / reward_range); this env has "
            + ("no known reward range" if context.reward_range is None else "no episodes")
        )
    layout = context.view.layout
    space = StateSpace.from_variables([v for v in layout.variables if v.name != layout.action_name])
    episodes = space.episodes(context.episodes)
    robust = fit_robust(
        episodes,
        space.n_states,
        context.action.n,
        context.reward_range,
        settings.robust_gamma,
    )
    policy = TabularPolicy(robust.policy, space, context.view)
    budget = {
        "states": space.n_states,
        "states_seen": int((robust.model.counts.sum(1) > 0).sum()),
        "certificate": robust.certificate.to_dict(),
    }
    return TrainedPolicy(policy, {}, budget)
