"""The feature layout of an adjustment-set view: which slots a learner reads, and how.

A *slot* is one observed SCM node position in the learner's input vector: ``(variable, time)``
in exact mode (every observed node that appears in some adjustment set), or ``(variable, lag)``
in fixed-window mode (the value ``lag`` steps before the current decision). Each slot holds
the node's encoding (one-hot for discrete variables, scaled to ``[-1, 1]`` by the variable's
bounds for continuous ones, image variables flattened). Slots are grouped by variable (in the
order of ``variables``), then sorted by time or lag, so the layout is fixed, deterministic and
independent of set iteration order.

The one table kept is the boolean membership ``member[t, slot]`` (slot in Z_t), of the size of
the adjustment sets themselves; nothing per-step or per-history is precomputed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Binary, Composite, Unbounded

from cil_torchrl.transforms.keys import VIEW_KEYS, ViewKeys
from cil_torchrl.variables import Variable

__all__ = [
    "diagram_fingerprint",
    "check_view_container",
    "episode_length",
    "set_view_specs",
    "NodeIndex",
    "Slot",
    "Block",
    "SlotLayout",
    "encode",
    "resolve_nodes",
    "normalise_z_sets",
]

#: node -> (variable name, time step), the lookup a diagram provides
NodeIndex = Mapping[str, tuple[str, int]]


def diagram_fingerprint(diagram: Any) -> str:
    """A short SHA-256 of a causal diagram's structure: nodes, edges, latents, times, variables.

    Two diagrams have one fingerprint exactly when they are equal (up to the order edges were
    given in); a view records the fingerprint of the diagram it was verified on, and refuses an
    env whose diagram has another (:func:`check_view_container`).

    Examples:
        >>> from cil_torchrl.identify import CausalDiagram
        >>> a = CausalDiagram([("Z", "X"), ("X", "Y")])
        >>> b = CausalDiagram([("X", "Y"), ("Z", "X")], order=["Z", "X", "Y"])
        >>> diagram_fingerprint(a) == diagram_fingerprint(b), len(diagram_fingerprint(a))
        (True, 16)
        >>> diagram_fingerprint(a) == diagram_fingerprint(CausalDiagram([("Z", "X"), ("Z", "Y")]))
        False
    """
    data = diagram.to_dict()
    for key in ("directed", "bidirected"):
        data[key] = sorted(sorted(e) if key == "bidirected" else list(e) for e in data[key])
    data["latent"] = sorted(data["latent"])
    text = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _env_of(container: Any) -> Any:
    """The innermost env under a transform's container (``TransformedEnv`` / ``Compose``)."""
    for _ in range(64):  # containers nest a few levels; stay bounded all the same
        base = getattr(container, "base_env", None)
        if base is not None:
            container = base
        elif container is None or hasattr(container, "causal_diagram"):
            return container
        else:
            container = getattr(container, "container", None)
    return None


def check_view_container(layout: SlotLayout, container: Any) -> None:
    """Raises unless the env a view is attached to has the diagram (and horizon) it was built on.

    Args:
        layout: the view's layout (its :attr:`SlotLayout.fingerprint` and horizon).
        container: what the view is attached to (``Transform.set_container``'s argument).

    Raises:
        ValueError: the env runs another horizon, or its causal diagram has another
            fingerprint (another brake light, another env class, ...): the view's π-backdoor
            verdict does not hold there.
    """
    env = _env_of(container)
    if env is None or layout.fingerprint is None:
        return
    horizon = getattr(env, "horizon", None)
    if horizon is not None and horizon != layout.horizon:
        raise ValueError(
            f"this view was built for horizon {layout.horizon}, but the env runs {horizon} steps "
            "per episode; build the view from this env (AdjustmentSetTransform.from_env(env, ...))"
        )
    try:
        fingerprint = diagram_fingerprint(env.causal_diagram())
    except (TypeError, ValueError, AttributeError, NotImplementedError):
        return  # an env that cannot state its diagram: the spec checks still apply
    if fingerprint != layout.fingerprint:
        raise ValueError(
            f"this view was built for another causal diagram (fingerprint {layout.fingerprint}) "
            f"than {type(env).__name__}'s here ({fingerprint}, e.g. another env, brake light or "
            "preset): its π-backdoor verdict does not hold on this env; build the view from this "
            "env (AdjustmentSetTransform.from_env(env, ...))"
        )


@dataclasses.dataclass(frozen=True)
class Slot:
    """One slot: ``variable`` at absolute ``time`` (exact mode) or ``lag`` steps back (window).

    Examples:
        >>> from cil_torchrl.envs import Variable
        >>> variables = (
        ...     Variable("Z", "discrete", observed=True, n=2),
        ...     Variable("X", "discrete", observed=True, n=2),
        ... )
        >>> index = {"Z0": ("Z", 0), "Z1": ("Z", 1), "X0": ("X", 0), "X1": ("X", 1)}
        >>> z_sets = {"X0": {"Z0"}, "X1": {"Z1", "X0"}}
        >>> SlotLayout(z_sets, index, variables, horizon=2).slots[:2]  # exact: absolute times
        (Slot(variable='Z', position=0), Slot(variable='Z', position=1))
        >>> SlotLayout(z_sets, index, variables, horizon=2, window=2).slots  # window: lags
        (Slot(variable='Z', position=0), Slot(variable='X', position=1))
    """

    variable: str
    position: int


@dataclasses.dataclass(frozen=True)
class Block:
    """The slots of one variable, contiguous in the feature vector.

    Attributes:
        variable: the variable.
        key: where the variable's current value lives in a step's TensorDict.
        positions: ``[n]`` long, the slots' times (exact) or lags (window), sorted.
        width: features per slot.
        offset: first feature of the block.
        first_slot: index of the block's first slot among all slots.
    """

    variable: Variable
    key: NestedKey
    positions: torch.Tensor
    width: int
    offset: int
    first_slot: int

    @property
    def size(self) -> int:
        """Number of features of the block."""
        return self.positions.numel() * self.width


def _width(var: Variable) -> int:
    numel = 1
    for d in var.shape:
        numel *= d
    return numel * (var.n if var.kind == "discrete" else 1)


def episode_length(tensordict: TensorDictBase, horizon: int, hint: str = "") -> int:
    """``T`` of episodes ``[..., T]`` (time the last batch dim), refused beyond ``horizon``.

    Raises:
        ValueError: an unbatched TensorDict, or more steps than ``horizon`` (the message ends
            with ``hint``).
    """
    if tensordict.batch_dims < 1:
        raise ValueError(
            "forward expects episodes with time as the last batch dim, got an unbatched TensorDict"
        )
    T = tensordict.batch_size[-1]
    if horizon < T:
        raise ValueError(
            f"episodes of {T} steps exceed the horizon {horizon}; time must be the last batch "
            f"dim{hint}"
        )
    return T


def set_view_specs(observation_spec: Composite, keys: ViewKeys, size: int) -> None:
    """Declares a view's outputs in ``observation_spec``: the float features and their bool mask,
    ``size`` wide."""
    shape = (*observation_spec.shape, size)
    device = observation_spec.device
    observation_spec[keys.observation] = Unbounded(shape=shape, dtype=torch.float32, device=device)
    observation_spec[keys.mask] = Binary(n=size, shape=shape, dtype=torch.bool, device=device)


def encode(var: Variable, value: torch.Tensor, batch_ndim: int) -> torch.Tensor:
    """Encodes values of ``var`` shaped ``[*batch, *var.shape]`` as float ``[*batch, width]``.

    Discrete values become one-hot vectors (they must be integers in ``0..n-1``); continuous
    values are scaled to ``[-1, 1]`` by ``(low, high)`` when both bounds are known and passed
    through otherwise (they must not be NaN). Multi-dimensional values are flattened.

    Raises:
        ValueError: wrong shape, dtype, out-of-range category or NaN.
    """
    expected = tuple(var.shape)
    if tuple(value.shape[batch_ndim:]) != expected:
        raise ValueError(
            f"variable {var.name!r}: expected event shape {expected}, got a tensor of shape "
            f"{tuple(value.shape)} with {batch_ndim} batch dims"
        )
    batch = value.shape[:batch_ndim]
    if var.kind == "discrete":
        if value.is_floating_point() or value.dtype == torch.bool:
            raise ValueError(
                f"discrete variable {var.name!r} must hold integers, got {value.dtype}"
            )
        bad = (value < 0) | (value >= var.n)
        if bad.any():
            raise ValueError(
                f"discrete variable {var.name!r} must lie in 0..{var.n - 1}, got "
                f"{value[bad].unique().tolist()}"
            )
        onehot = torch.nn.functional.one_hot(value.long(), var.n).to(torch.float32)
        return onehot.reshape(*batch, -1)
    value = value.to(torch.float32)
    if torch.isnan(value).any():
        raise ValueError(f"continuous variable {var.name!r} contains NaN")
    if var.low is not None and var.high is not None:
        value = 2.0 * (value - var.low) / (var.high - var.low) - 1.0
    return value.reshape(*batch, -1)


# ---------------------------------------------------------------------------- node lookup
def resolve_nodes(
    diagram_or_node_index: Any, variables: Sequence[Variable]
) -> tuple[dict[str, tuple[str, int]], frozenset[str], Callable[[str], Iterable[str]] | None]:
    """The node lookup of a causal diagram or of a plain ``node -> (variable, time)`` mapping.

    A diagram (anything with ``variable_of`` / ``time_of``, such as
    :class:`cil_torchrl.identify.CausalDiagram`) contributes every node whose variable is one
    of ``variables``; single-step diagrams (time ``None``) put every node at time 0, and a node
    without a per-step variable is its own variable. It also contributes its latent nodes and a
    descendant lookup, so a conditioning node downstream of its action is rejected even within
    one step.

    Returns:
        ``(index, latent_nodes, descendants)``; ``descendants`` is ``None`` for a mapping.
    """
    names = {v.name for v in variables}
    if isinstance(diagram_or_node_index, Mapping):
        index: dict[str, tuple[str, int]] = {}
        for node, entry in diagram_or_node_index.items():
            if not (isinstance(entry, tuple) and len(entry) == 2 and isinstance(entry[1], int)):
                raise ValueError(
                    f"node index entry for {node!r} must be (variable, time), got {entry!r}"
                )
            index[str(node)] = (str(entry[0]), int(entry[1]))
        return index, frozenset(), None
    diagram = diagram_or_node_index
    if not (hasattr(diagram, "variable_of") and hasattr(diagram, "time_of")):
        raise ValueError(
            "expected a causal diagram (with variable_of / time_of) or a mapping node -> "
            f"(variable, time), got {type(diagram).__name__}"
        )
    index = {}
    nodes = diagram.nodes() if callable(diagram.nodes) else diagram.nodes
    for node in nodes:
        var = diagram.variable_of(node)
        var = node if var is None else var
        if var not in names:
            continue
        time = diagram.time_of(node)
        index[node] = (var, 0 if time is None else int(time))
    latent = frozenset(getattr(diagram, "latent", ()))
    return index, latent, diagram.descendants


def normalise_z_sets(z_sets: Any) -> dict[str, frozenset[str]]:
    """``z_sets`` as ``{action node: frozenset(nodes)}``; accepts an ``ImitationResult``.

    Raises:
        ValueError: a non-imitable result, or values that are not collections of node names.
    """
    if hasattr(z_sets, "z_sets") and hasattr(z_sets, "imitable"):
        if not z_sets.imitable:
            raise ValueError(
                f"the identification result is not imitable: {getattr(z_sets, 'reason', '')}"
            )
        z_sets = z_sets.z_sets
    if not isinstance(z_sets, Mapping):
        raise ValueError(
            f"z_sets must map action nodes to sets of nodes, got {type(z_sets).__name__}"
        )
    out = {}
    for action, nodes in z_sets.items():
        if isinstance(nodes, str) or not isinstance(nodes, Iterable):
            raise ValueError(
                f"Z set of {action!r} must be a collection of node names, got {nodes!r}"
            )
        out[str(action)] = frozenset(str(n) for n in nodes)
    return out


# ---------------------------------------------------------------------------- layout
class SlotLayout:
    """Validated adjustment sets turned into slots, blocks and the membership table.

    Args:
        z_sets: action node -> its conditioning set (nodes of the diagram / node index).
        diagram_or_node_index: see :func:`resolve_nodes`.
        variables: the env's per-step variables, the action variable included.
        horizon: number of decisions per episode.
        window: ``None`` (exact history) or the window length ``k`` (slots ``(var, lag)``,
            ``lag < k``; older conditioning nodes are dropped, see :attr:`dropped`).

    Raises:
        ValueError: unknown nodes or variables, latent conditioning nodes, conditioning nodes
            not strictly before their action, action nodes outside ``0..horizon-1``, mixed
            action variables, bad horizon or window.
    """

    def __init__(
        self,
        z_sets: Any,
        diagram_or_node_index: Any,
        variables: Sequence[Variable],
        horizon: int,
        window: int | None = None,
    ) -> None:
        if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
            raise ValueError(f"horizon must be an integer >= 1, got {horizon!r}")
        if window is not None and (
            isinstance(window, bool) or not isinstance(window, int) or window < 1
        ):
            raise ValueError(f"window must be None or an integer >= 1, got {window!r}")
        variables = tuple(variables)
        if not variables or not all(isinstance(v, Variable) for v in variables):
            raise ValueError(
                "variables must be a non-empty sequence of Variable (the action included)"
            )
        by_name = {v.name: v for v in variables}
        if len(by_name) != len(variables):
            raise ValueError(f"duplicate variable names in {[v.name for v in variables]}")
        z_sets = normalise_z_sets(z_sets)
        if not z_sets:
            raise ValueError(
                "z_sets is empty: give the conditioning set of at least one action node"
            )
        index, latent, descendants = resolve_nodes(diagram_or_node_index, variables)
        self.horizon, self.window, self.variables = horizon, window, variables
        #: :func:`diagram_fingerprint` of the diagram the layout was built on (``None`` when it
        #: was built on a bare node index)
        self.fingerprint = (
            diagram_fingerprint(diagram_or_node_index)
            if hasattr(diagram_or_node_index, "to_dict")
            else None
        )

        def lookup(node: str, role: str) -> tuple[str, int]:
            if node not in index:
                raise ValueError(
                    f"unknown {role} {node!r}: it is not a node of any variable in "
                    f"{sorted(by_name)}"
                )
            return index[node]

        action_vars = {lookup(a, "action node")[0] for a in z_sets}
        if len(action_vars) != 1:
            raise ValueError(
                f"the action nodes {sorted(z_sets)} belong to several variables "
                f"{sorted(action_vars)}"
            )
        self.action_name = action_vars.pop()
        self.action_variable = by_name[self.action_name]

        per_time: dict[int, frozenset[tuple[str, int]]] = {}
        for action, nodes in sorted(z_sets.items()):
            _, t = index[action]
            if not 0 <= t < horizon:
                raise ValueError(f"action node {action!r} is at step {t}, outside 0..{horizon - 1}")
            if t in per_time:
                raise ValueError(f"two action nodes at step {t} in z_sets")
            below = frozenset(descendants(action)) if descendants is not None else frozenset()
            entries = set()
            for node in sorted(nodes):
                var = index[node][0] if node in index else None
                if node in latent or (
                    var not in (None, self.action_name) and not by_name[var].observed
                ):
                    raise ValueError(
                        f"Z set of {action!r} contains the latent node {node!r}; latents are "
                        "never observed"
                    )
                var, s = lookup(node, f"conditioning node (Z set of {action!r}):")
                if node in below or s > t or (var == self.action_name and s >= t):
                    raise ValueError(
                        f"Z set of {action!r} contains {node!r}, which is not before its action"
                    )
                entries.add((var, s))
            per_time[t] = frozenset(entries)
        self.z_sets = z_sets
        #: action node -> the conditioning nodes a window is too short to hold (window mode)
        self.dropped: dict[str, frozenset[str]] = {}
        if window is not None:
            inverse = {entry: node for node, entry in index.items()}
            for action in z_sets:
                t = index[action][1]
                old = frozenset(inverse[e] for e in per_time[t] if t - e[1] >= window)
                if old:
                    self.dropped[action] = old
            per_time = {
                t: frozenset((v, t - s) for v, s in zs if t - s < window)
                for t, zs in per_time.items()
            }

        used = sorted(
            set().union(*per_time.values()), key=lambda e: (list(by_name).index(e[0]), e[1])
        )
        self.slots: tuple[Slot, ...] = tuple(Slot(v, p) for v, p in used)
        slot_id = {(s.variable, s.position): i for i, s in enumerate(self.slots)}
        member = torch.zeros(horizon + 1, len(self.slots), dtype=torch.bool)
        for t, entries in per_time.items():
            member[t, [slot_id[e] for e in entries]] = True
        self.member = member

        blocks, offset, first = [], 0, 0
        for var in variables:
            positions = [s.position for s in self.slots if s.variable == var.name]
            if not positions:
                continue
            key = VIEW_KEYS.action if var.name == self.action_name else ("observed", var.name)
            block = Block(
                var, key, torch.tensor(positions, dtype=torch.int64), _width(var), offset, first
            )
            blocks.append(block)
            offset += block.size
            first += len(positions)
        self.blocks: tuple[Block, ...] = tuple(blocks)
        self.size = offset
        widths = torch.tensor(
            [b.width for b in blocks for _ in range(b.positions.numel())], dtype=torch.int64
        )
        #: ``[F]`` long: the slot of each feature
        self.feature_slot = torch.repeat_interleave(torch.arange(len(self.slots)), widths)
