"""The learner's view of a confounded env: the observed history masked to an adjustment set.

For the decision ``X_t`` a π-backdoor criterion names a set ``Z_t`` of observed nodes before
``X_t``; an imitator that fits ``P(x_t | z_t)`` and samples from it reproduces the expert's
outcome distribution. :class:`AdjustmentSetTransform` turns an episode's observed nodes into
that input: a fixed-size float vector ``"observation"`` holding exactly the nodes of ``Z_t``
(zeros elsewhere) and a boolean ``"observation_mask"`` marking them, so one network can tell
"absent" from "zero". Latent nodes are never read; optionally they are also removed from the
TensorDict (``exclude_latent=True``).

The same transform works online (inside a :class:`~torchrl.envs.TransformedEnv`, with a
per-env history buffer of the slot values only) and offline (``forward`` on whole episodes
``[..., T]``, e.g. as a replay-buffer sample transform, so one expert buffer serves every
learner). Both compute the per-step vector on demand; nothing quadratic in the horizon is
stored beyond the membership table ``[T + 1, slots]``, which is the size of the sets.

References:
    * D. Kumor, J. Zhang and E. Bareinboim. "Sequential Causal Imitation Learning with Unobserved
      Confounders". Advances in Neural Information Processing Systems 34 (NeurIPS), 2021.
    * J. Zhang, D. Kumor and E. Bareinboim. "Causal Imitation Learning with Unobserved Confounders".
      Advances in Neural Information Processing Systems 33 (NeurIPS), 2020.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Composite
from torchrl.envs.transforms import Transform
from torchrl.envs.transforms.utils import _get_reset

from cil_torchrl.transforms._layout import (
    Slot,
    SlotLayout,
    check_view_container,
    diagram_fingerprint,
    encode,
    episode_length,
    normalise_z_sets,
    resolve_nodes,
    set_view_specs,
)
from cil_torchrl.transforms.keys import VIEW_KEYS, ViewKeys
from cil_torchrl.variables import Variable

__all__ = ["AdjustmentSetTransform", "learner_steps", "history_length", "diagram_fingerprint"]


class AdjustmentSetTransform(Transform):
    """Masks a learner's input to the adjustment set ``Z_t`` of the action at ``step_count``.

    Slots, encoding and the mask follow ``docs/architecture.md``: in exact mode a slot is an
    observed node ``(variable, time)`` appearing in some ``Z`` set; in window mode
    (``window=k``) a slot is ``(variable, lag)`` with ``lag < k``, and nodes of ``Z_t`` older
    than ``k`` steps are dropped (an approximation of the exact criterion; see
    :attr:`dropped`). Discrete nodes are one-hot encoded, continuous ones scaled to ``[-1, 1]``
    by the variable's bounds (unbounded ones pass unchanged), images flattened. The node
    ``V{s}`` is read from ``("observed", "V")`` of step ``s`` (the action ``X{s}`` from
    ``"action"`` of step ``s``).

    Args:
        z_sets: action node -> its conditioning set (e.g. ``ImitationResult.z_sets``; an
            ``ImitationResult`` itself is accepted). Actions without an entry get the empty set.
        diagram_or_node_index: the env's causal diagram (``variable_of`` / ``time_of``), or a
            mapping ``node -> (variable, time)``.
        variables: the env's per-step variables, the action variable included.
        horizon: decisions per episode.
        window: ``None`` for the exact history, or the window length ``k >= 1``.
        out_key: where the observation vector goes.
        mask_key: where the mask goes.
        exclude_latent: also drop the ``("latent", ...)`` sub-tree from outputs and specs.

    Raises:
        ValueError: latent or unknown nodes in a ``Z`` set, a node not before its action,
            action nodes outside the horizon, bad horizon or window.

    Examples:
        >>> import torch
        >>> from cil_torchrl.variables import Variable
        >>> from tensordict import TensorDict
        >>> variables = (
        ...     Variable("Z", "discrete", observed=True, n=2),
        ...     Variable("X", "discrete", observed=True, n=2),
        ... )
        >>> index = {"Z0": ("Z", 0), "Z1": ("Z", 1), "X0": ("X", 0), "X1": ("X", 1)}
        >>> t = AdjustmentSetTransform(
        ...     {"X0": {"Z0"}, "X1": {"Z1", "X0"}}, index, variables, horizon=2
        ... )
        >>> t.slots
        (Slot(variable='Z', position=0), Slot(variable='Z', position=1), Slot(variable='X',
        position=0))
        >>> episode = TensorDict(
        ...     {("observed", "Z"): torch.tensor([[1, 0]]), "action": torch.tensor([[1, 1]])},
        ...     batch_size=[1, 2],
        ... )
        >>> out = t(episode)
        >>> out["observation"]
        tensor([[[0., 1., 0., 0., 0., 0.],
                 [0., 0., 1., 0., 0., 1.]]])
        >>> out["observation_mask"].int()
        tensor([[[1, 1, 0, 0, 0, 0],
                 [0, 0, 1, 1, 1, 1]]], dtype=torch.int32)
    """

    def __init__(
        self,
        z_sets: Any,
        diagram_or_node_index: Any,
        variables: Sequence[Variable],
        horizon: int,
        window: int | None = None,
        out_key: NestedKey = VIEW_KEYS.observation,
        mask_key: NestedKey = VIEW_KEYS.mask,
        *,
        exclude_latent: bool = False,
    ) -> None:
        layout = SlotLayout(z_sets, diagram_or_node_index, variables, horizon, window)
        #: the keys this view writes (and every method built on it reads)
        self.keys = ViewKeys(observation=out_key, mask=mask_key)
        observed_keys = [b.key for b in layout.blocks if b.key != self.keys.action]
        super().__init__(in_keys=[*observed_keys, self.keys.step], out_keys=[out_key, mask_key])
        self.layout = layout
        self.exclude_latent = exclude_latent
        self.register_buffer("_member", layout.member, persistent=False)
        self.register_buffer("_feature_slot", layout.feature_slot, persistent=False)
        for i, block in enumerate(layout.blocks):
            self.register_buffer(f"_positions{i}", block.positions, persistent=False)
        #: the Def. 2.3 verdict on :attr:`received_z_sets` (an ``identify.SetCheck``), set by
        #: :meth:`from_env`; ``None`` for views built otherwise (e.g. the naive one)
        self.validity = None
        # per block: [B, rows, width] slot values of the running episodes (TransformedEnv only)
        self._history: list[torch.Tensor] | None = None
        self._n_envs = 0

    def set_container(self, container) -> None:
        """Attaches the view, refusing an env whose causal diagram is not the one it was built
        on (:func:`~cil_torchrl.transforms._layout.check_view_container`)."""
        check_view_container(self.layout, container)
        super().set_container(container)

    @property
    def fingerprint(self) -> str | None:
        """:func:`diagram_fingerprint` of the diagram the view was built on (``None``: a bare
        node index)."""
        return self.layout.fingerprint

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_env(
        cls,
        env,
        z_sets: Any,
        window: int | str | None = None,
        *,
        minimal: bool = False,
        allow_invalid: bool = False,
        **kwargs,
    ) -> AdjustmentSetTransform:
        """The causal learner's view of ``env`` (a ``ConfoundedEnv``, possibly transformed).

        The sets the learner actually receives (``z_sets``, reduced if ``minimal``, minus what a
        window drops) are verified against the env's own diagram with
        :func:`~cil_torchrl.identify.check_z_sets` (the sequential π-backdoor, Kumor et al. 2021,
        Def. 2.3; for
        a single-step env the π-backdoor criterion); the verdict is :attr:`validity`.

        Args:
            env: the confounded env.
            z_sets: action node -> its conditioning set, or an ``ImitationResult``.
            window: ``None`` (exact history, slots at absolute times), an int ``k`` (the last
                ``k`` steps, slots by lag; older conditioning nodes are dropped), or ``"fit"``:
                the shortest window holding every set, so nothing is dropped (exact, laid out by
                lag: the compact layout of short minimal sets).
            minimal: first reduce the sets to minimal valid ones
                (:func:`~cil_torchrl.identify.shrink_z_sets`: dropping any covariate breaks
                validity); the sets must be valid.
            allow_invalid: build the view even when the received sets are not a valid
                π-backdoor (the learner is then *not a π-backdoor imitator*, see
                :attr:`is_pi_backdoor`); otherwise such a view is refused.
            **kwargs: ``out_key``, ``mask_key``, ``exclude_latent``.

        Raises:
            ValueError: the received sets are not valid (naming the first failing action and an
                open back-door path) and ``allow_invalid`` is False; ``minimal`` with invalid
                sets; malformed sets; a non-imitable ``ImitationResult``, ``z_sets`` naming no
                action or a view without features (the message names the open path and the
                alternatives).

        Examples:
            >>> from cil_torchrl.envs import HighwayEnv
            >>> from cil_torchrl.identify import find_sequential_pi_backdoor
            >>> env = HighwayEnv(horizon=3, backend="torch", seed=0, brake_light="exogenous")
            >>> result = find_sequential_pi_backdoor(
            ...     env.causal_diagram(), env.action_nodes(), env.outcome_node()
            ... )
            >>> view = AdjustmentSetTransform.from_env(env, result, "fit", minimal=True)
            >>> view.window, sorted(view.received_z_sets["X2"]), view.is_pi_backdoor
            (2, ['A2', 'B2', 'D2', 'L1', 'L2', 'X1'], True)
            >>> AdjustmentSetTransform.from_env(env, result, 1, minimal=True)
            Traceback (most recent call last):
            ...
            ValueError: the view is not a valid π-backdoor set: X1: ...
        """
        from cil_torchrl.identify import check_z_sets, shrink_z_sets  # noqa: PLC0415

        if getattr(z_sets, "imitable", True) is False:
            raise ValueError(
                _empty_view_error(env, "the identification result is not imitable", z_sets.reason)
            )
        diagram = env.causal_diagram()
        actions, outcome = env.action_nodes(), env.outcome_node()
        source = z_sets
        z_sets = normalise_z_sets(z_sets)
        unknown = sorted(set(z_sets) - set(actions))
        if unknown:
            raise ValueError(
                f"z_sets names {unknown}, which are not action nodes of the env {actions}"
            )
        if not any(z_sets.values()):  # e.g. the empty z_sets of a non-imitable result
            what = (
                "z_sets names no action node" if not z_sets else "every conditioning set is empty"
            )
            error = _empty_view_error(env, f"{what}, so the view would have no features")
            if error is not None:
                raise ValueError(error)
        z_sets = {a: z_sets.get(a, frozenset()) for a in actions}
        if minimal:
            raw = getattr(
                source, "z_sets", None
            )  # a result's PrefixZSets shrink without materialising
            full = raw if raw is not None and set(raw) == set(actions) else z_sets
            z_sets = shrink_z_sets(diagram, actions, outcome, full)
        if window == "fit":
            window = history_length(diagram, z_sets)
        elif isinstance(window, str):
            raise ValueError(f"window must be None, an int >= 1 or 'fit', got {window!r}")
        variables = (*env.variables, env.action)
        view = cls(z_sets, diagram, variables, env.horizon, window, **kwargs)
        view.validity = check_z_sets(diagram, actions, outcome, view.received_z_sets)
        if not view.validity.valid and not allow_invalid:
            raise ValueError(
                f"the view is not a valid π-backdoor set: {view.validity.reason}. A learner on "
                "it is not a π-backdoor imitator; pass allow_invalid=True (command line: "
                "--allow-invalid-view) to train on it anyway, labelled as such"
            )
        return view

    @classmethod
    def naive(
        cls, env, window: int | None = None, *, like: AdjustmentSetTransform | None = None, **kwargs
    ) -> AdjustmentSetTransform:
        """The naive learner's transform: ``Z_t`` = every observed node before ``X_t``.

        That is every observed variable of steps ``<= t`` and every past action (the "all
        observed" baseline of the paper). In a single-step env the observed nodes are those
        that are not descendants of the action.

        The *fair* naive view of a causal view ``like`` uses the same history length
        (``window = like.window``), so it sees the causal learner's covariates plus every
        observed node the causal one is denied (``W`` and the rest) over the same steps: the
        comparison then isolates the confounded inputs, not a longer or shorter memory.

        Raises:
            ValueError: both ``window`` and ``like`` given.

        Examples:
            >>> from cil_torchrl.envs import HighwayEnv
            >>> env = HighwayEnv(horizon=3, backend="torch", seed=0)
            >>> t = AdjustmentSetTransform.naive(env)
            >>> t.horizon
            3
        """
        if like is not None:
            if window is not None:
                raise ValueError(
                    "give either window or like (the causal view whose history length to use), "
                    "not both"
                )
            window = like.window
        diagram = env.causal_diagram()
        variables = (*env.variables, env.action)
        index, latent, descendants = resolve_nodes(diagram, variables)
        observed = {v.name for v in variables if v.observed or v.name == env.action.name}
        z_sets = {}
        for action in env.action_nodes():
            t = index[action][1]
            after = set(descendants(action))
            z_sets[action] = {
                node
                for node, (var, s) in index.items()
                if var in observed
                and node not in latent
                and node not in after
                and (s < t or (s == t and var != env.action.name))
            }
        view = cls(z_sets, diagram, variables, env.horizon, window, **kwargs)
        if like is not None:
            missing = {
                a: z - view.received_z_sets.get(a, frozenset())
                for a, z in like.received_z_sets.items()
            }
            missing = {a: z for a, z in missing.items() if z}
            if (
                missing
            ):  # cannot happen for a causal view of the same env (its sets are observed and before)
                raise ValueError(
                    f"the naive view would miss covariates of the causal one: {missing}"
                )
        return view

    # ------------------------------------------------------------------ introspection
    @property
    def horizon(self) -> int:
        """Decisions per episode."""
        return self.layout.horizon

    @property
    def window(self) -> int | None:
        """Window length (``None``: exact history)."""
        return self.layout.window

    @property
    def observation_size(self) -> int:
        """``F``, the number of features of ``"observation"``."""
        return self.layout.size

    @property
    def slots(self) -> tuple[Slot, ...]:
        """The slots in feature order: ``(variable, time)`` exact, ``(variable, lag)`` window."""
        return self.layout.slots

    @property
    def z_sets(self) -> dict[str, frozenset[str]]:
        """The validated conditioning sets, action node -> nodes."""
        return dict(self.layout.z_sets)

    @property
    def received_z_sets(self) -> dict[str, frozenset[str]]:
        """Action node -> the nodes the learner actually receives (:attr:`z_sets` minus
        :attr:`dropped`)."""
        dropped = self.layout.dropped
        return {a: z - dropped.get(a, frozenset()) for a, z in self.layout.z_sets.items()}

    @property
    def is_pi_backdoor(self) -> bool | None:
        """Whether the received sets are a valid π-backdoor (``None``: not verified, i.e. not
        built by :meth:`from_env`)."""
        return None if self.validity is None else self.validity.valid

    @property
    def dropped(self) -> dict[str, frozenset[str]]:
        """Window mode: action node -> conditioning nodes older than the window (not seen)."""
        return dict(self.layout.dropped)

    def feature_mask(self, step: torch.Tensor) -> torch.Tensor:
        """``[*step.shape, F]`` bool: the features of ``Z_t`` for the actions at ``step``.

        Steps at or after the horizon (no decision left) get an all-False mask.
        """
        step = step.clamp(0, self.horizon)
        return self._member[step][..., self._feature_slot]

    # ------------------------------------------------------------------ offline
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Per-step observations ``[..., T, F]`` of whole episodes ``[..., T]``.

        Time is the last batch dim and starts at step 0 (``T <= horizon``); padded steps are
        allowed (their entries are never read for the real steps before them).
        """
        T = episode_length(tensordict, self.horizon, " (unsqueeze(-1) single-step data)")
        if self.keys.step in tensordict and (tensordict.get(self.keys.step)[..., 0, :] != 0).any():
            raise ValueError(
                "episodes must start at step 0 (step_count of the first step is not 0)"
            )
        steps = torch.arange(T, device=self._member.device)
        nd = tensordict.batch_dims
        parts = []
        for i, block in enumerate(self.layout.blocks):
            values = encode(block.variable, tensordict.get(block.key), nd)  # [..., T, w]
            positions = getattr(self, f"_positions{i}")
            if self.window is None:  # the slot's absolute time, the same for every step
                gathered = values[..., positions.clamp(max=T - 1), :]
                gathered = gathered.unsqueeze(-3).expand(
                    *values.shape[:-2], T, *gathered.shape[-2:]
                )
            else:  # the value `lag` steps back
                gathered = values[..., (steps[:, None] - positions[None, :]).clamp(min=0), :]
            parts.append(gathered.flatten(-2))
        mask = self.feature_mask(steps).expand(*tensordict.batch_size, self.observation_size)
        observation = _masked_cat(parts, mask)
        return self._write(tensordict, observation, mask)

    # ------------------------------------------------------------------ online
    def _rows_of(self, i: int) -> int:
        """History rows of block ``i``: one per slot (exact) or a ring of max-lag + 1 steps."""
        positions = getattr(self, f"_positions{i}")
        return positions.numel() if self.window is None else int(positions[-1]) + 1

    def _rows(self, i: int, time: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """History rows holding block ``i``'s node at ``time`` ([B] long), and which exist."""
        positions = getattr(self, f"_positions{i}")
        if self.window is not None:  # ring buffer indexed by time modulo its length
            return time % self._rows_of(i), torch.ones_like(time, dtype=torch.bool)
        row = torch.searchsorted(positions, time).clamp(max=positions.numel() - 1)
        return row, positions[row] == time

    def _record(self, i: int, value: torch.Tensor, time: torch.Tensor, which: torch.Tensor) -> None:
        """Stores the encoded ``value`` [B, w] of block ``i`` at ``time`` for envs ``which``."""
        row, exists = self._rows(i, time)
        envs = (which & exists).nonzero().squeeze(-1)
        self._history[i][envs, row[envs]] = value[envs]

    def _observe(self, step: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``([B, F] observation, [B, F] mask)`` of the running episodes at ``step`` [B]."""
        parts = []
        for i, history in enumerate(self._history):
            if self.window is None:
                parts.append(history.flatten(-2))
                continue
            positions = getattr(self, f"_positions{i}")
            rows = (step[:, None] - positions[None, :]) % history.shape[1]
            parts.append(
                history[torch.arange(step.numel(), device=step.device)[:, None], rows].flatten(-2)
            )
        mask = self.feature_mask(step)
        return _masked_cat(parts, mask), mask

    def _record_observed(self, tensordict: TensorDictBase, which: torch.Tensor) -> torch.Tensor:
        step = tensordict.get(self.keys.step).reshape(-1)
        for i, block in enumerate(self.layout.blocks):
            if block.key != self.keys.action:
                value = encode(
                    block.variable, tensordict.get(block.key).reshape(-1, *block.variable.shape), 1
                )
                self._record(i, value, step, which)
        return step

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        batch = tensordict_reset.batch_size
        n_envs = batch.numel()
        reset = _get_reset("_reset", tensordict).reshape(-1).expand(n_envs)
        if self._history is None or self._n_envs != n_envs:
            device = tensordict_reset.device or self._member.device
            self._history = [
                torch.zeros(n_envs, self._rows_of(i), b.width, device=device)
                for i, b in enumerate(self.layout.blocks)
            ]
            self._n_envs = n_envs
        for history in self._history:
            history[reset] = 0.0
        step = self._record_observed(tensordict_reset, reset)
        observation, mask = self._observe(step)
        return self._write(
            tensordict_reset, observation.reshape(*batch, -1), mask.reshape(*batch, -1)
        )

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        if self._history is None:
            raise RuntimeError("AdjustmentSetTransform: the env must be reset before it is stepped")
        batch = next_tensordict.batch_size
        step = next_tensordict.get(self.keys.step).reshape(-1)
        if (step > self.horizon).any():
            raise ValueError(
                f"this view was built for horizon {self.horizon}, but the env reached step "
                f"{int(step.max())}; build the view from this env "
                "(AdjustmentSetTransform.from_env(env, ...))"
            )
        every = torch.ones_like(step, dtype=torch.bool)
        for i, block in enumerate(self.layout.blocks):
            if block.key == self.keys.action:
                action = tensordict.get(self.keys.action).reshape(-1, *block.variable.shape)
                self._record(i, encode(block.variable, action, 1), step - 1, every)
        self._record_observed(next_tensordict, every)
        observation, mask = self._observe(step)
        return self._write(
            next_tensordict, observation.reshape(*batch, -1), mask.reshape(*batch, -1)
        )

    # ------------------------------------------------------------------ outputs and specs
    def _write(
        self, tensordict: TensorDictBase, observation: torch.Tensor, mask: torch.Tensor
    ) -> TensorDictBase:
        tensordict.set(self.keys.observation, observation)
        tensordict.set(self.keys.mask, mask)
        if self.exclude_latent:
            tensordict = tensordict.exclude("latent")
        return tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        if self.keys.step in observation_spec.keys(
            True
        ):  # the env's horizon is the bound of its step counter
            high = getattr(getattr(observation_spec[self.keys.step], "space", None), "high", None)
            if high is not None and high.numel() and int(high.max()) != self.horizon:
                raise ValueError(
                    f"this view was built for horizon {self.horizon}, but the env runs "
                    f"{int(high.max())} steps per episode; build the view from this env "
                    "(AdjustmentSetTransform.from_env(env, ...))"
                )
        set_view_specs(observation_spec, self.keys, self.observation_size)
        if self.exclude_latent and "latent" in observation_spec.keys(True):
            del observation_spec["latent"]
        return observation_spec


def _empty_view_error(env, what: str, reason: str | None = None) -> str | None:
    """Why empty conditioning sets are wrong for ``env`` (the open path, the alternatives).

    ``reason`` is a non-imitable result's; without it the env's diagram is identified here, and
    ``None`` is returned when its own π-backdoor sets are all empty too (an empty view is valid).
    """
    if reason is None:
        actions = env.action_nodes()
        result = env.identify()
        if result.imitable:
            if not any(result.z_sets.get(a) for a in actions):
                return None
            return (
                f"{what}, but the env is π-backdoor imitable with non-empty sets: pass "
                "ImitationResult.z_sets"
            )
        reason = result.reason
    options = []
    if getattr(env, "brake_light", None) == "physical":
        options.append(
            f'{type(getattr(env, "base_env", env)).__name__}(brake_light="exogenous") '
            "(the paper's SCM, where the π-backdoor sets exist)"
        )
    options.append(
        "the surrogate route (cil_torchrl.identify.find_imitation_surrogate; see the MNIST "
        "experiment)"
    )
    from cil_torchrl.envs import ENVIRONMENTS  # noqa: PLC0415 (the names, for the hint)
    from cil_torchrl.identify import not_imitable_hint  # noqa: PLC0415

    kind = type(getattr(env, "base_env", env)).__name__
    name = next((n for n, cls in ENVIRONMENTS.items() if cls == kind), "ENV")
    return (
        f"{what}. Identification says: {reason}. No π-backdoor imitator exists for this diagram; "
        f"instead use {' or '.join(options)}; {not_imitable_hint(name)}"
    )


def _masked_cat(parts: list[torch.Tensor], mask: torch.Tensor) -> torch.Tensor:
    """Concatenates the blocks' features and zeroes those outside the mask."""
    if not parts:
        return torch.zeros(mask.shape, dtype=torch.float32, device=mask.device)
    return torch.cat(parts, -1) * mask


def history_length(diagram, z_sets: Any) -> int:
    """The shortest window holding every set: ``max_t (t - earliest time in Z_t) + 1`` (at least 1).

    A view with this window drops nothing, so it is exact; it lays the sets out by lag.

    Examples:
        >>> from cil_torchrl.identify import StepTemplate, unroll
        >>> g = unroll(
        ...     StepTemplate(["S", "X"], [("S", "X", 0), ("X", "S", 1)], outcome_parents=["X"]), 3
        ... )
        >>> history_length(g, {"X0": {"S0"}, "X1": {"S1", "X0"}, "X2": {"S2", "S0"}})
        3
    """
    longest = 1
    for action, nodes in normalise_z_sets(z_sets).items():
        t = diagram.time_of(action) or 0
        times = [diagram.time_of(n) or 0 for n in nodes]
        if times:
            longest = max(longest, t - min(times) + 1)
    return longest


def learner_steps(
    view: AdjustmentSetTransform, episodes: TensorDictBase, *, chunk: int = 256
) -> TensorDictBase:
    """The real steps ``[N]`` of episodes ``[E, T]`` in a learner's view.

    Returns ``"observation"``, ``"observation_mask"``, ``"step_count"`` and ``"action"`` of every
    step marked by ``("collector", "mask")`` (as
    :func:`~cil_torchrl.data.collect_episodes` returns them) — the data imitators fit
    on. Episodes are transformed ``chunk`` at a time, so per-step views (``F`` features each) are
    never materialised for more than ``chunk`` padded episodes at once.

    Raises:
        ValueError: the episodes carry no ``("collector", "mask")``.
    """
    keys = view.keys
    keys.check_episodes(episodes)
    parts = []
    for start in range(0, episodes.batch_size[0], chunk):
        block = episodes[start : start + chunk]
        block = view(
            block.select(*view.in_keys, keys.action, keys.episode_mask, strict=False).clone()
        )
        parts.append(block[block.get(keys.episode_mask)].select(*keys.step_keys))
    return torch.cat(parts, 0)
