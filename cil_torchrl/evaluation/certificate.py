"""The bias certificate: what confounding costs a naive imitator, before any training.

With infinite data and a perfect fit, the causal imitator acts with ``P(x | Z)`` and earns the
expert's return (the π-backdoor theorem); the naive one acts with ``P(x | Z, W)``. For an expert
whose action is a deterministic rule of its observed inputs and one hidden cue ``H`` (the brake
light), both are the expert's rule applied to a cue resampled from ``P(H | Z_t)`` (causal) or
``P(H | Z_t, W_t)`` (naive). Inside the env the latents are known, so this module

* estimates the cue's conditionals by counting in an expert collection, in the cells the env
  declares (:meth:`~cil_torchrl.envs.ConfoundedEnv.cue_cells`);
* rolls out the two **oracle imitators** (:class:`OracleImitator`) on held-out seeds: the
  asymptotic causal − naive gap, with no learning error (paired per episode: both run on the
  same env seeds);
* computes the **first-order** gap from a second, independent expert collection with latents:
  the importance-weighted average of ``(π_c(x) - π_n(x)) / P(x | Z, W, U)`` times the
  return-to-go over the expert's steps, with ``π_c(x) = Σ P(h | Z)`` and ``π_n(x) = Σ P(h | Z, W)``
  over the cues ``h`` under which the expert takes ``x`` (:func:`first_order_gap`) — the covariance
  of the naive imitator's W-driven shift in action with the confounder's effect on the return
  (the first-order decomposition
  ``Δ = Σ P(z, w, u) Σ_x [P(x | z, w) − P(x | z)] E[Y | x, z, u]`` of ``docs/environments.md``), to
  first order (it ignores how the shift moves later states; the oracle rollouts do not).

Every gap is causal − naive, the sign convention of the experiment's ``gap``. At
``confounding_strength = 0`` W carries no information about the confounder and both gaps are
zero in expectation.

References:
    * J. Zhang, D. Kumor and E. Bareinboim. "Causal Imitation Learning with Unobserved Confounders".
      Advances in Neural Information Processing Systems 33 (NeurIPS), 2020.
    * D. Kumor, J. Zhang and E. Bareinboim. "Sequential Causal Imitation Learning with Unobserved
      Confounders". Advances in Neural Information Processing Systems 34 (NeurIPS), 2021.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Any, TypedDict

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from cil_torchrl.data.collect import collect_episodes, episode_returns
from cil_torchrl.envs.common import CUE_VIEWS, ConfoundedEnv
from cil_torchrl.evaluation.metrics import mean_ci95
from cil_torchrl.transforms import VIEW_KEYS

__all__ = [
    "Certificate",
    "CueTables",
    "collect_cue_data",
    "Estimate",
    "OracleImitator",
    "certify",
    "estimate_cue_tables",
    "first_order_gap",
]

#: where the recording expert writes the cue and its cells in collected TensorDicts
_CELL_KEY = "cue_cell"
_CUE_KEY = "cue_value"
_ACTIONS_KEY = "cue_actions"


class Estimate(TypedDict):
    """A mean with its 95 % Student-t interval (over episodes).

    Examples:
        >>> Estimate(mean=0.2, ci95=[0.1, 0.3])
        {'mean': 0.2, 'ci95': [0.1, 0.3]}
    """

    mean: float
    ci95: list[float]


def _estimate(values: torch.Tensor) -> Estimate:
    stats = mean_ci95(values)
    return Estimate(mean=stats["mean"], ci95=list(stats["ci95"]))


@dataclasses.dataclass(frozen=True)
class CueTables:
    """``P(cue | cell)`` per view (``[n_cells, n_cue]`` each) and the cue's marginal.

    A cell outside a table (never seen in the expert collection) falls back to the marginal.

    Examples:
        >>> import torch
        >>> t = estimate_cue_tables(
        ...     torch.tensor([0, 1, 1, 1]), {"causal": torch.tensor([0, 0, 1, 1])}, 2
        ... )
        >>> t.probabilities("causal", torch.tensor([0, 1, 2])).tolist()  # cell 2: the marginal
        [[0.5, 0.5], [0.0, 1.0], [0.25, 0.75]]
    """

    tables: Mapping[str, torch.Tensor]
    marginal: torch.Tensor

    @classmethod
    def from_episodes(
        cls, episodes: TensorDictBase, n_cue: int, *, prior: float = 0.0
    ) -> CueTables:
        """The tables counted over the real steps of a :func:`collect_cue_data` collection
        (``prior`` as in :func:`estimate_cue_tables`)."""
        mask = episodes.get(VIEW_KEYS.episode_mask)
        cells = {v: episodes.get((_CELL_KEY, v))[mask] for v in CUE_VIEWS}
        return estimate_cue_tables(episodes.get(_CUE_KEY)[mask], cells, n_cue, prior=prior)

    def probabilities(self, view: str, cells: torch.Tensor) -> torch.Tensor:
        """``[*cells.shape, n_cue]``: ``P(cue | cell)`` of ``view`` for every cell."""
        table = self.tables[view]
        inside = cells < table.shape[0]
        probs = table[cells.clamp(max=table.shape[0] - 1)]
        return torch.where(inside.unsqueeze(-1), probs, self.marginal.expand_as(probs))


def _require_cue(env: ConfoundedEnv) -> None:
    if env.cue is None:
        raise NotImplementedError(
            f"{type(env).__name__} declares no cue; it has no certificate hooks"
        )


def collect_cue_data(
    env: ConfoundedEnv, episodes: int, *, progress: bool | str = False
) -> TensorDictBase:
    """``episodes`` expert episodes of ``env`` that also record, at every step, the hidden cue,
    its cells per view and the expert's action under each cue value (the certificate's data;
    :meth:`CueTables.from_episodes` counts them).

    Raises:
        NotImplementedError: ``env`` declares no cue (it has no certificate hooks).

    Examples:
        >>> from cil_torchrl.envs import HighwayEnv
        >>> env = HighwayEnv(horizon=3, batch_size=[8], backend="torch", preset="confounded")
        >>> data = collect_cue_data(env, 8)
        >>> CueTables.from_episodes(data, env.variable(env.cue).n).marginal.shape
        torch.Size([2])
    """
    _require_cue(env)
    return collect_episodes(env, _RecordingExpert(env), episodes, progress=progress)


def estimate_cue_tables(
    cue: torch.Tensor, cells: Mapping[str, torch.Tensor], n_cue: int, *, prior: float = 0.0
) -> CueTables:
    """Cell frequencies of the cue: ``P(cue = h | cell)`` for every view of ``cells``.

    Args:
        cue: int64 cue values of the expert's steps (any shape, flattened).
        cells: view name -> int64 cells of the same steps.
        n_cue: the cue's number of values.
        prior: pseudo-count spread over the cue values as the cue's marginal, added to every
            cell: ``(count + prior * marginal) / (total + prior)``. With ``prior > 0`` no cue value
            of positive marginal gets probability 0 in a cell, which keeps importance weights
            finite when the tables come from another collection than the steps they weigh; the
            bias it adds shrinks as ``prior / total``. ``0`` gives the raw frequencies.

    Examples:
        >>> t = estimate_cue_tables(
        ...     torch.tensor([0, 1, 1, 1]), {"causal": torch.tensor([0, 0, 1, 1])}, 2
        ... )
        >>> t.tables["causal"].tolist(), t.marginal.tolist()
        ([[0.5, 0.5], [0.0, 1.0]], [0.25, 0.75])
    """
    cue = cue.reshape(-1).long()
    if cue.numel() == 0:
        raise ValueError("estimate_cue_tables needs at least one expert step")
    marginal = torch.bincount(cue, minlength=n_cue).double() / cue.numel()
    tables = {}
    for view, cell in cells.items():
        cell = cell.reshape(-1).long()
        if cell.shape != cue.shape or (cell < 0).any():
            raise ValueError(
                f"cells[{view!r}] must be non-negative and match the cue's {cue.numel()} steps"
            )
        counts = (
            torch.bincount(cell * n_cue + cue, minlength=(int(cell.max()) + 1) * n_cue)
            .double()
            .reshape(-1, n_cue)
        )
        totals = counts.sum(-1, keepdim=True)
        smoothed = (counts + prior * marginal) / (totals + prior).clamp(min=1e-300)
        tables[view] = torch.where(totals > 0, smoothed, marginal)
    return CueTables(tables, marginal)


class OracleImitator(TensorDictModuleBase):
    """A perfectly fitted imitator: the expert's rule with the cue resampled from its view.

    Args:
        env: the (unwrapped) env it acts in; its certificate hooks are read at every step.
        view: ``"causal"`` (cue from ``P(H | Z_t)``), ``"naive"`` (``P(H | Z_t, W_t)``) or
            ``"expert"`` (the true cue: reproduces the expert exactly).
        tables: the estimated conditionals (not needed for ``"expert"``).
        seed: seed of the imitator's own random stream (the env's stays untouched).

    Examples:
        >>> from cil_torchrl.envs import HighwayEnv
        >>> env = HighwayEnv(
        ...     horizon=4, batch_size=[3], backend="torch", seed=0, preset="confounded"
        ... )
        >>> td = env.rollout(4, OracleImitator(env, "expert"), break_when_any_done=False)
        >>> bool((td["action"] == td["expert_action"]).all())
        True
    """

    in_keys: list = []
    out_keys = ["action"]

    def __init__(
        self, env: ConfoundedEnv, view: str, tables: CueTables | None = None, *, seed: int = 0
    ) -> None:
        super().__init__()
        _require_cue(env)
        if view not in ("causal", "naive", "expert"):
            raise ValueError(
                f"unknown oracle view {view!r}; choose one of ['causal', 'naive', 'expert']"
            )
        if view != "expert" and tables is None:
            raise ValueError(f"the {view} oracle needs the estimated cue tables")
        self.view, self.tables, self.cue = view, tables, env.cue
        self.cue_cells, self.actions_given_cue = env.cue_cells, env.expert_action_given_cue
        self.generator = torch.Generator(device=env.device)
        self.generator.manual_seed(int(seed))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        actions = self.actions_given_cue(tensordict)  # [*batch, n_cue, *action_shape]
        if self.view == "expert":
            cue = tensordict.get(("latent", self.cue)).long()
        else:
            probs = self.tables.probabilities(self.view, self.cue_cells(tensordict)[self.view])
            flat = probs.reshape(-1, probs.shape[-1]).to(torch.float32)
            cue = torch.multinomial(flat, 1, generator=self.generator).reshape(probs.shape[:-1])
        index = cue.reshape(*cue.shape, 1, *([1] * (actions.dim() - cue.dim() - 1)))
        index = index.expand(*cue.shape, 1, *actions.shape[cue.dim() + 1 :]).to(actions.device)
        tensordict.set("action", actions.gather(cue.dim(), index).squeeze(cue.dim()))
        return tensordict


class _RecordingExpert(TensorDictModuleBase):
    """The expert, also writing the cue and its cells into each step (for the counts)."""

    in_keys = ["expert_action"]
    out_keys = ["action", _CUE_KEY, _ACTIONS_KEY, *((_CELL_KEY, v) for v in CUE_VIEWS)]

    def __init__(self, env: ConfoundedEnv) -> None:
        super().__init__()
        self.cue, self.cue_cells, self.actions_given_cue = (
            env.cue,
            env.cue_cells,
            env.expert_action_given_cue,
        )

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        for view, cells in self.cue_cells(tensordict).items():
            tensordict.set((_CELL_KEY, view), cells)
        tensordict.set(_ACTIONS_KEY, self.actions_given_cue(tensordict))
        tensordict.set(_CUE_KEY, tensordict.get(("latent", self.cue)).long())
        tensordict.set("action", tensordict.get("expert_action").clone())
        return tensordict


@dataclasses.dataclass(frozen=True)
class Certificate:
    """The bias certificate of one env setting (every gap is causal − naive).

    Attributes:
        first_order: the first-order (importance-weighted) gap per episode.
        oracle_causal: return of the oracle causal imitator.
        oracle_naive: return of the oracle naive imitator.
        oracle_gap: paired per-episode difference of the two oracles' returns.
        expert: the expert's return on the same held-out seeds.
        cue: the hidden cue's name.
        episodes: expert episodes of each collection (tables, first-order estimate).
        eval_episodes: episodes of each oracle rollout.

    Examples:
        :func:`certify` computes one; it serialises with :meth:`to_dict`:

        >>> e = Estimate(mean=1.0, ci95=[0.0, 2.0])
        >>> cert = Certificate(e, e, e, e, e, cue="I", episodes=64, eval_episodes=64)
        >>> cert.to_dict()["cue"], cert.to_dict()["oracle_gap"]
        ('I', {'mean': 1.0, 'ci95': [0.0, 2.0]})
    """

    first_order: Estimate
    oracle_causal: Estimate
    oracle_naive: Estimate
    oracle_gap: Estimate
    expert: Estimate
    cue: str
    episodes: int
    eval_episodes: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: ``{first_order, oracle_causal, oracle_naive, oracle_gap, expert, ...}``."""
        return dataclasses.asdict(self)


def _returns_to_go(episodes: TensorDictBase, mask: torch.Tensor) -> torch.Tensor:
    """``[E, T]`` return-to-go minus its mean at each step (a baseline: the weights have mean 0
    given the step's cells, so subtracting it removes variance, not signal)."""
    reward = episodes.get(("next", "reward"))[..., 0].double() * mask
    to_go = reward.flip(-1).cumsum(-1).flip(-1)
    baseline = to_go.sum(0) / mask.sum(0).clamp(min=1)
    return (to_go - baseline) * mask


def first_order_gap(episodes: TensorDictBase, tables: CueTables) -> torch.Tensor:
    """``[E]`` per-episode first-order gap (causal − naive) of recorded expert episodes.

    Each step weighs its centred return-to-go by ``(π_c(x) - π_n(x)) / P(x | Z, W, U)``, where
    ``x`` is the expert's action and ``π_v(x)`` sums ``P_v(h)`` over the cue values ``h`` under
    which the expert would have taken ``x`` (so a step whose action the cue does not change
    weighs exactly 0, as its true contribution is).

    The estimate is unbiased only where the behaviour cell gives every action the causal or naive
    oracle can take a positive probability. Where ``W`` pins the cue down (single-step highway's
    ``W = L ∧ V``: a lit warning means the tail light is on), the expert never takes the
    light-off action in a ``W = 1`` cell and the term ``(π_c - π_n)(off) · (Q(off) - b)`` is
    dropped, whatever the data size and the smoothing prior
    (``experiments/diagnostics/diag_first_order_support.py``); the oracle gap has no such
    restriction.
    """
    mask = episodes.get(VIEW_KEYS.episode_mask)
    actions = episodes.get(_ACTIONS_KEY)  # [E, T, n_cue, *action_shape]
    cue = episodes.get(_CUE_KEY)
    taken = actions.gather(
        2,
        cue.reshape(*cue.shape, 1, *([1] * (actions.dim() - 3))).expand(
            *cue.shape, 1, *actions.shape[3:]
        ),
    )
    same = (
        (actions == taken).reshape(*actions.shape[:3], -1).all(-1)
    )  # [E, T, n_cue]: cues giving the taken action
    prob = {
        v: (tables.probabilities(v, episodes.get((_CELL_KEY, v))) * same).sum(-1) for v in CUE_VIEWS
    }
    weight = (prob["causal"] - prob["naive"]) / prob["behaviour"].clamp(min=1e-12)
    return (weight * _returns_to_go(episodes, mask)).sum(-1)


def certify(
    make_env: Callable[[int], ConfoundedEnv],
    *,
    episodes: int = 1000,
    eval_episodes: int = 1000,
    data_seed: int = 0,
    eval_seed: int = 1_000_003,
    expert_returns: torch.Tensor | None = None,
    progress: bool = False,
) -> Certificate:
    """The bias certificate of the env ``make_env`` builds (see the module docstring).

    Args:
        make_env: ``seed -> ConfoundedEnv`` with a batch ``[N]`` and the certificate hooks.
        episodes: expert episodes of each of the two collections (seeds ``data_seed`` for the
            conditionals, ``data_seed + 1`` for the first-order estimate).
        eval_episodes: episodes of each oracle rollout (and of the expert's, for reference),
            all on env seed ``eval_seed`` (held out from the data).
        data_seed: seed of the first expert collection.
        eval_seed: seed of the evaluation envs.
        expert_returns: the expert's ``eval_episodes`` returns on ``make_env(eval_seed)``,
            already rolled out by the caller, reused rather than repeated (an experiment's
            evaluation of its first seed is that very rollout: the same factory, env seed and
            episode count give the same episodes); ``None``: roll it out here.
        progress: progress bars.

    Returns:
        A :class:`Certificate`.

    Examples:
        >>> from cil_torchrl.envs import HighwayEnv
        >>> def make_env(seed):
        ...     return HighwayEnv(
        ...         horizon=5, batch_size=[32], backend="torch", seed=seed, preset="confounded"
        ...     )
        >>> cert = certify(make_env, episodes=64, eval_episodes=64)
        >>> sorted(cert.to_dict())[:4]
        ['cue', 'episodes', 'eval_episodes', 'expert']
    """

    def expert_data(seed: int) -> tuple[TensorDictBase, str, int]:
        env = make_env(seed)
        try:
            data = collect_cue_data(env, episodes, progress=progress and "certificate: expert data")
            return data, env.cue, env.variable(env.cue).n
        finally:
            env.close()

    fit, cue_name, n_cue = expert_data(data_seed)
    tables = CueTables.from_episodes(fit, n_cue)
    # the second collection's steps are weighed by the first's tables: one pseudo-observation per
    # cell keeps a cue value unseen in a cell of the first collection from dividing by zero
    smoothed = CueTables.from_episodes(fit, n_cue, prior=1.0)
    first_order = first_order_gap(expert_data(data_seed + 1)[0], smoothed)

    def rollout(view: str) -> torch.Tensor:
        env = make_env(eval_seed)
        try:
            policy = (
                env.expert_policy()
                if view == "expert"
                else OracleImitator(env, view, tables, seed=eval_seed)
            )
            return episode_returns(
                collect_episodes(
                    env, policy, eval_episodes, progress=progress and f"certificate: {view}"
                )
            )
        finally:
            env.close()

    returns = {view: rollout(view).double() for view in ("causal", "naive")}
    if expert_returns is None:
        returns["expert"] = rollout("expert").double()
    elif expert_returns.shape != (eval_episodes,):
        raise ValueError(
            f"expert_returns must hold the {eval_episodes} evaluation episodes' returns, got "
            f"shape {tuple(expert_returns.shape)}"
        )
    else:
        returns["expert"] = expert_returns.double()
    return Certificate(
        first_order=_estimate(first_order),
        oracle_causal=_estimate(returns["causal"]),
        oracle_naive=_estimate(returns["naive"]),
        oracle_gap=_estimate(returns["causal"] - returns["naive"]),
        expert=_estimate(returns["expert"]),
        cue=cue_name,
        episodes=episodes,
        eval_episodes=eval_episodes,
    )
