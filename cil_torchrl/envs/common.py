"""The base class of every confounded SCM environment.

A :class:`ConfoundedEnv` is a batched :class:`torchrl.envs.EnvBase` whose TensorDicts carry the
nodes of a structural causal model (SCM) at the current step:

=============================  ===========================================================
key                            meaning
=============================  ===========================================================
``("observed", name)``         SCM nodes the imitator may see at this step
``("latent", name)``           nodes hidden from the imitator (confounders, privileged cues)
``"expert_action"``            what the expert (behaviour policy) does now
``"action"``                   the action actually taken (expert or imitator)
``"reward"``                   the latent reward of the step (for evaluation only)
``"done"``, ``"terminated"``,  TorchRL's standard done keys
``"truncated"``
``"step_count"``               number of steps taken in the episode
=============================  ===========================================================

Subclasses declare their per-step variables (:class:`Variable`) and implement the SCM's
mechanisms in :meth:`ConfoundedEnv._scm_reset` and :meth:`ConfoundedEnv._scm_step`, each
returning the new node values; the base class builds the specs, validates actions, counts
steps, truncates at the horizon, and owns the random stream (one :class:`torch.Generator`
per env, so seeding is exact and rendering can never consume it).

**Presets.** :attr:`ConfoundedEnv.presets` maps a preset name to constructor arguments;
``preset="paper"`` is the reference parameterisation, and an env may add a regime where the
naive imitator's use of the confounded signal costs return (``"confounded"`` for the highway
envs, the default of ``cil-torchrl experiment``: :attr:`ConfoundedEnv.experiment_preset`).
Arguments given explicitly override the preset's (:meth:`ConfoundedEnv.preset_arguments`).

**Certificate hooks** (:mod:`cil_torchrl.evaluation.certificate`). An env whose expert acts by a
deterministic rule of its observed inputs and one hidden discrete *cue* ``H`` (the brake light)
names the cue in :attr:`ConfoundedEnv.cue` and implements two methods that read its *current*
step (the TensorDict it last returned, plus any history it keeps internally):

* :meth:`ConfoundedEnv.cue_cells` — integer cells of the causal view (``Z_t``), the naive view
  (``Z_t, W_t``) and the behaviour (``Z_t, W_t, U_t``): the certificate estimates
  ``P(H | cell)`` by counting in an expert collection, so a cell must be (or coarsen with a
  documented approximation) the information each policy conditions the cue on;
* :meth:`ConfoundedEnv.expert_action_given_cue` — the expert's action at this step for every
  value of the cue (``[*batch, n_cue, *action_shape]``).

From these the oracle (perfectly fitted) imitators resample the cue from ``P(H | Z_t)`` or
``P(H | Z_t, W_t)`` and apply the expert's rule, and the first-order bias is the importance-weighted
average ``(P(h | Z, W) - P(h | Z)) / P(h | Z, W, U) * return-to-go`` over expert steps. The
defaults raise :class:`NotImplementedError`.
"""

from __future__ import annotations

import abc
import operator
from collections.abc import Mapping, Sequence
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, ClassVar

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from cil_torchrl.variables import Variable

if TYPE_CHECKING:  # identify never imports torch, envs may import identify
    from cil_torchrl.identify import CausalDiagram, ImitationResult

__all__ = ["Variable", "ConfoundedEnv", "CUE_VIEWS", "check_device", "check_batch_size"]

#: the cells :meth:`ConfoundedEnv.cue_cells` returns: causal ``Z_t``, naive ``(Z_t, W_t)``,
#: behaviour ``(Z_t, W_t, U_t)`` (what the expert's cue is drawn given)
CUE_VIEWS = ("causal", "naive", "behaviour")


def check_device(device: torch.device | str | None) -> torch.device | None:
    """``device`` as a ``torch.device``, refusing an accelerator this machine does not have.

    Raises:
        ValueError: ``"cuda"`` (or ``"cuda:k"``) without CUDA, a CUDA index past the devices
            present, or ``"mps"`` without MPS; torch's own error would be a bare AssertionError.

    Examples:
        >>> check_device("cpu")
        device(type='cpu')
    """
    if device is None:
        return None
    device = torch.device(device)
    if device.type == "cuda":
        if not torch.cuda.is_available():
            built = torch.version.cuda
            why = (
                f"torch {torch.__version__} is built with CUDA {built}, but no CUDA device is "
                "usable"
                if built
                else (f"torch {torch.__version__} is built without CUDA")
            )
            raise ValueError(
                f"device={str(device)!r} requested, but CUDA is not available here ({why}); use "
                "device='cpu'"
            )
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise ValueError(
                f"device={str(device)!r}: this machine has {torch.cuda.device_count()} CUDA "
                "device(s)"
            )
    elif device.type == "mps" and not torch.backends.mps.is_available():
        raise ValueError(
            f"device={str(device)!r} requested, but MPS is not available here; use device='cpu'"
        )
    return device


def check_batch_size(batch_size: Any) -> torch.Size:
    """``batch_size`` as a ``torch.Size`` of an env: ``()`` or ``(N,)`` with an integer ``N >= 1``.

    Raises:
        ValueError: anything else (a bare number, a negative or fractional size, two dims).

    Examples:
        >>> check_batch_size([4]), check_batch_size(())
        (torch.Size([4]), torch.Size([]))
        >>> check_batch_size(-1)
        Traceback (most recent call last):
        ...
        ValueError: batch_size must be () or (N,) with an integer N >= 1 ... got -1
    """
    try:
        if isinstance(batch_size, (str, bytes)) or any(isinstance(n, bool) for n in batch_size):
            raise TypeError
        sizes = tuple(operator.index(n) for n in batch_size)  # ints, numpy ints, 0-d tensors
    except TypeError:
        sizes = None
    if sizes is None or len(sizes) > 1 or not all(n >= 1 for n in sizes):
        raise ValueError(
            "batch_size must be () or (N,) with an integer N >= 1 (a list or tuple, e.g. [4]), "
            f"got {batch_size!r}"
        )
    return torch.Size(sizes)


def binary(name: str, *, observed: bool, description: str) -> Variable:
    """A two-valued discrete :class:`Variable` (a light, a flag, a coin), the commonest node.

    Examples:
        >>> binary("W", observed=True, description="warning light").n
        2
    """
    return Variable(name, "discrete", observed=observed, n=2, description=description)


class ConfoundedEnv(EnvBase):
    """Base class of the confounded SCM environments (batched, exactly seeded).

    Subclasses set the class attributes :attr:`variables` (per-step SCM variables other than
    the action) and :attr:`action` (the action variable, named ``"X"``), and implement
    :meth:`_scm_reset`, :meth:`_scm_step`, :meth:`causal_diagram`; they may add
    :attr:`presets` and the certificate hooks (:attr:`cue`, :meth:`cue_cells`,
    :meth:`expert_action_given_cue`), see the module docstring.

    Args:
        horizon: number of decisions per episode (``1`` for single-step envs).
        batch_size: ``()`` or ``(N,)`` independent environments.
        seed: seed of the env's random stream (``None``: drawn from torch's global RNG).
        device: where tensors live.
        confounding_strength: in ``[0, 1]``; 0 makes the observed signal ``W`` independent of
            the confounder (no confounding bias), 1 is the preset's full strength (each env
            documents how it maps the knob to its probabilities).
        preset: the name of the preset the subclass resolved its arguments from (a key of
            :attr:`presets`), recorded as :attr:`preset`.

    The SCM random stream is :attr:`generator`; subclasses must draw every SCM sample from it
    (``torch.rand(..., generator=self.generator)``) and nothing else may draw from it.

    Episodes are truncated at the horizon; stepping an env whose episode reached it, without
    resetting it, raises ``RuntimeError`` (``step_count`` would leave its spec ``[0, horizon]``).
    ``rollout``, ``step_and_maybe_reset`` and TorchRL collectors reset finished envs themselves.

    Raises:
        ValueError: a bad horizon, batch size or strength, or a device this machine lacks
            (see :func:`check_device`).

    Examples:
        A latent coin ``U`` that the expert copies and the reward pays for matching:

        >>> import torch
        >>> from cil_torchrl.identify import CausalDiagram
        >>> class Coin(ConfoundedEnv):
        ...     variables = (Variable("U", "discrete", observed=False, n=2),)
        ...     action = Variable("X", "discrete", observed=True, n=2)
        ...
        ...     def _scm_reset(self, mask):
        ...         self._u = (torch.rand(self.batch_size, generator=self.generator) < 0.5).long()
        ...         return {"U": self._u, "expert_action": self._u}
        ...
        ...     def _scm_step(self, action):
        ...         reward = (action == self._u).float()
        ...         done = torch.zeros(self.batch_size, dtype=torch.bool)
        ...         return self._scm_reset(None), reward, done
        ...
        ...     def causal_diagram(self, horizon=None):
        ...         edges = [("U0", "X0"), ("U0", "Y1"), ("X0", "Y1")]
        ...         return CausalDiagram(edges, latent=["U0", "Y1"])
        >>> env = Coin(horizon=1, batch_size=[4], seed=0)
        >>> td = env.rollout(1, env.expert_policy())
        >>> td["next", "reward"].sum().item(), td["latent", "U"].shape
        (4.0, torch.Size([4, 1]))
    """

    variables: tuple[Variable, ...] = ()
    action: Variable
    outcome: str = "Y"
    #: preset name -> constructor arguments; ``"paper"`` is the reference parameterisation
    presets: ClassVar[Mapping[str, Mapping[str, Any]]] = MappingProxyType(
        {"paper": MappingProxyType({})}
    )
    #: the preset ``cil-torchrl experiment`` and ``ExperimentConfig`` use unless told otherwise
    experiment_preset: ClassVar[str] = "paper"
    #: the hidden discrete cue the expert reads (a latent variable); ``None``: no certificate
    cue: ClassVar[str | None] = None

    def __init__(
        self,
        *,
        horizon: int = 1,
        batch_size: Sequence[int] | torch.Size = (),
        seed: int | None = None,
        device: torch.device | str | None = "cpu",
        confounding_strength: float = 1.0,
        preset: str = "paper",
    ) -> None:
        if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
            raise ValueError(f"horizon must be an integer >= 1, got {horizon!r}")
        self.check_preset(preset)
        try:
            strength = float(confounding_strength)
        except (TypeError, ValueError):
            raise ValueError(
                f"confounding_strength must be a number in [0, 1], got {confounding_strength!r}"
            ) from None
        if not 0.0 <= strength <= 1.0:  # also rejects NaN
            raise ValueError(
                f"confounding_strength must lie in [0, 1], got {confounding_strength!r}"
            )
        batch_size = check_batch_size(batch_size)
        super().__init__(device=check_device(device), batch_size=batch_size)
        self.horizon = horizon
        self.confounding_strength = strength
        self.preset = preset
        self.generator = torch.Generator(device=self.device)
        self._make_specs()
        self._action_shape = self.action_spec.shape  # the spec's lookup costs more than a check
        self._node_names = frozenset(v.name for v in self.variables)
        self._observed_names = tuple(v.name for v in self.variables if v.observed)
        self._latent_names = tuple(v.name for v in self.variables if not v.observed)
        self._step_count = torch.zeros((*self.batch_size, 1), dtype=torch.int64, device=self.device)
        # the largest step count (every env steps at once): most steps need no horizon check
        self._oldest = 0
        if seed is None:
            seed = int(torch.randint(0, 2**62, (), dtype=torch.int64).item())
        self.set_seed(seed)

    def _init_env(
        self,
        horizon: int,
        batch_size: Sequence[int] | torch.Size,
        seed: int | None,
        device: torch.device | str | None,
        confounding_strength: float,
        preset: str,
    ) -> int:
        """Run :class:`ConfoundedEnv`'s constructor for a subclass that has resolved its own
        arguments (the shared step of every env's ``__init__``).

        Returns:
            the flat number of environments ``max(N, 1)`` (``1`` for ``batch_size=()``): how
            many simulators a subclass builds.
        """
        ConfoundedEnv.__init__(
            self,
            horizon=horizon,
            batch_size=batch_size,
            seed=seed,
            device=device,
            confounding_strength=confounding_strength,
            preset=preset,
        )
        return max(self.batch_size.numel(), 1)

    # ------------------------------------------------------------------ presets
    @classmethod
    def check_preset(cls, preset: str) -> str:
        """``preset`` if it names one of :attr:`presets`; ValueError naming the choices
        otherwise."""
        if not isinstance(preset, str) or preset not in cls.presets:
            raise ValueError(
                f"unknown preset {preset!r} for {cls.__name__}; choose one of {list(cls.presets)}"
            )
        return preset

    @classmethod
    def preset_arguments(cls, preset: str, **given: Any) -> dict[str, Any]:
        """The constructor arguments of ``preset`` with every argument given as non-``None`` on top.

        Examples:
            >>> from cil_torchrl.envs import HighwayEnv
            >>> HighwayEnv.preset_arguments("paper", u_prob=0.5)["u_prob"]
            0.5
            >>> HighwayEnv.preset_arguments("paper")["u_prob"]
            0.2
            >>> HighwayEnv.preset_arguments("sunny")
            Traceback (most recent call last):
            ...
            ValueError: unknown preset 'sunny' for HighwayEnv; choose one of ['paper', 'confounded']
        """
        values = dict(cls.presets[cls.check_preset(preset)])
        values.update({name: value for name, value in given.items() if value is not None})
        return values

    # ------------------------------------------------------------------ certificate hooks
    def cue_cells(self, tensordict: TensorDictBase) -> dict[str, torch.Tensor]:
        """The cells of the current step for :data:`CUE_VIEWS` (certificate hook).

        Args:
            tensordict: the TensorDict the env returned for the current step (root level).

        Returns:
            ``{"causal": c, "naive": n, "behaviour": b}``, each an int64 tensor of shape
            ``batch_size`` with values ``>= 0``: ``P(cue | causal cell)`` stands for
            ``P(cue | Z_t)``, ``P(cue | naive cell)`` for ``P(cue | Z_t, W_t)`` and
            ``P(cue | behaviour cell)`` for ``P(cue | Z_t, W_t, U_t)``; the certificate estimates
            the three by counting in an expert collection.
        """
        raise NotImplementedError(
            f"{type(self).__name__} does not implement the certificate hooks (cue, cue_cells, "
            "expert_action_given_cue); see cil_torchrl.envs.common"
        )

    def expert_action_given_cue(self, tensordict: TensorDictBase) -> torch.Tensor:
        """The expert's action at the current step for every value of :attr:`cue` (certificate
        hook).

        Returns:
            ``[*batch_size, n_cue, *action_shape]``; entry ``[..., h, ...]`` is what the expert
            would do now if the cue were ``h`` (everything else as it is).
        """
        raise NotImplementedError(
            f"{type(self).__name__} does not implement the certificate hooks (cue, cue_cells, "
            "expert_action_given_cue); see cil_torchrl.envs.common"
        )

    # ------------------------------------------------------------------ metadata
    @classmethod
    def observed_variables(cls) -> tuple[str, ...]:
        """Names of the per-step variables the imitator may see (action included)."""
        return tuple(v.name for v in cls.variables if v.observed) + (cls.action.name,)

    @classmethod
    def latent_variables(cls) -> tuple[str, ...]:
        """Names of the per-step variables hidden from the imitator (reward included)."""
        return tuple(v.name for v in cls.variables if not v.observed) + (cls.outcome,)

    @classmethod
    def variable(cls, name: str) -> Variable:
        """The :class:`Variable` called ``name`` (the action included)."""
        for v in (*cls.variables, cls.action):
            if v.name == name:
                return v
        raise KeyError(
            f"{cls.__name__} has no variable {name!r}; it has "
            f"{[v.name for v in (*cls.variables, cls.action)]}"
        )

    @abc.abstractmethod
    def causal_diagram(self, horizon: int | None = None) -> CausalDiagram:
        """The causal diagram of the implemented mechanisms, outcome node included."""

    def action_nodes(self, horizon: int | None = None) -> list[str]:
        """Action nodes of the diagram in temporal order (``X0 .. X{T-1}``, or ``X``)."""
        horizon = self._check_horizon(horizon)
        if self.is_single_step:
            return [self.action.name]
        return [f"{self.action.name}{t}" for t in range(horizon)]

    def outcome_node(self, horizon: int | None = None) -> str:
        """The outcome node of the diagram (``Y{T}``, or ``Y``)."""
        horizon = self._check_horizon(horizon)
        return self.outcome if self.is_single_step else f"{self.outcome}{horizon}"

    @property
    def is_single_step(self) -> bool:
        """Whether the env makes one decision per episode (nodes carry no time suffix)."""
        return False

    def identify(self) -> ImitationResult:
        """The π-backdoor identification of this env's own diagram: the single-step criterion
        (:func:`~cil_torchrl.identify.find_pi_backdoor`) for a one-decision env, the sequential
        one (:func:`~cil_torchrl.identify.find_sequential_pi_backdoor`) otherwise.

        Examples:
            >>> from cil_torchrl.envs import HighwayEnv
            >>> env = HighwayEnv(horizon=2, backend="torch", brake_light="exogenous", seed=0)
            >>> result = env.identify()
            >>> result.imitable, sorted(result.z_sets["X0"])
            (True, ['A0', 'B0', 'D0', 'L0'])
        """
        from cil_torchrl.identify import find_pi_backdoor, find_sequential_pi_backdoor

        diagram, actions = self.causal_diagram(), self.action_nodes()
        if self.is_single_step:
            return find_pi_backdoor(diagram, actions[0], self.outcome_node())
        return find_sequential_pi_backdoor(diagram, actions, self.outcome_node())

    def _check_horizon(self, horizon: int | None) -> int:
        horizon = self.horizon if horizon is None else horizon
        if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
            raise ValueError(f"horizon must be an integer >= 1, got {horizon!r}")
        return horizon

    def expert_policy(self):
        """The expert as a TensorDictModule: copies ``"expert_action"`` into ``"action"``."""
        from cil_torchrl.envs.expert import ExpertPolicy

        return ExpertPolicy(self.action_spec)

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        bs, dev = self.batch_size, self.device
        observed = {v.name: v.spec(bs, dev) for v in self.variables if v.observed}
        latent = {v.name: v.spec(bs, dev) for v in self.variables if not v.observed}
        self.action_spec = self.action.spec(bs, dev)
        self.observation_spec = Composite(
            observed=Composite(observed, shape=bs, device=dev),
            latent=Composite(latent, shape=bs, device=dev),
            expert_action=self.action.spec(bs, dev),
            step_count=Bounded(0, self.horizon, shape=(*bs, 1), dtype=torch.int64, device=dev),
            shape=bs,
            device=dev,
        )
        self.reward_spec = Unbounded(shape=(*bs, 1), dtype=torch.float32, device=dev)
        self.done_spec = Composite(
            done=Categorical(2, shape=(*bs, 1), dtype=torch.bool, device=dev),
            terminated=Categorical(2, shape=(*bs, 1), dtype=torch.bool, device=dev),
            truncated=Categorical(2, shape=(*bs, 1), dtype=torch.bool, device=dev),
            shape=bs,
            device=dev,
        )

    # ------------------------------------------------------------------ SCM hooks
    @abc.abstractmethod
    def _scm_reset(self, mask: torch.Tensor) -> Mapping[str, torch.Tensor]:
        """Start new episodes where ``mask`` (shape ``batch_size``) is True.

        Returns the values of every variable (observed and latent) and ``"expert_action"``
        for the whole batch, shaped ``(*batch_size, *variable.shape)``; entries outside
        ``mask`` must be the unchanged current values.
        """

    @abc.abstractmethod
    def _scm_step(
        self, action: torch.Tensor
    ) -> tuple[Mapping[str, torch.Tensor], torch.Tensor, torch.Tensor]:
        """Apply ``action`` (validated) and return ``(values, reward, terminated)``.

        ``values`` as in :meth:`_scm_reset`, for the next step; ``reward`` shaped
        ``(*batch_size,)`` float; ``terminated`` shaped ``(*batch_size,)`` bool (a crash).
        """

    def _simulator_seeds(self, mask: torch.Tensor) -> torch.Tensor:
        """One seed in ``[0, 2**31 - 1)`` per entry of the flat ``mask``, for the simulators
        reset there, drawn from the SCM stream for every entry (reset or not) so the stream
        advances alike whatever the mask."""
        return torch.randint(0, 2**31 - 1, mask.shape, generator=self.generator, device=self.device)

    def _check_running(self, finished: torch.Tensor) -> None:
        """Refuse to step while a simulator's episode has ended (flat ``finished``) unreset.

        Raises:
            RuntimeError: naming the ended envs.
        """
        if finished.any():
            raise RuntimeError(
                f"{type(self).__name__}: envs {torch.nonzero(finished).reshape(-1).tolist()} "
                "ended; reset them (a '_reset' mask) before stepping again"
            )

    # ------------------------------------------------------------------ EnvBase
    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            seed = int(torch.randint(0, 2**62, (), dtype=torch.int64).item())
        self.generator.manual_seed(int(seed))

    def _pack(
        self, values: Mapping[str, torch.Tensor], flags: Mapping[str, torch.Tensor]
    ) -> TensorDict:
        """The TensorDict of a step: the SCM hook's ``values``, ``step_count`` and ``flags``
        (reward and done keys)."""
        missing = self._node_names - values.keys()
        if missing or "expert_action" not in values:
            raise RuntimeError(
                f"{type(self).__name__} SCM hook did not return "
                f"{sorted(missing) or ['expert_action']}"
            )
        groups = {
            group: {name: values[name] for name in names}
            for group, names in (("observed", self._observed_names), ("latent", self._latent_names))
            if names  # as with nested keys: no group without a value under it
        }
        bs, dims = self.batch_size, len(self.batch_size)
        if all(
            type(v) is torch.Tensor and v.device == self.device and v.shape[:dims] == bs
            for v in (*values.values(), *flags.values())
        ):
            # what TensorDict's validation would take unchanged: skip it (most of its cost)
            return TensorDict._new_unsafe(
                {
                    **groups,
                    "expert_action": values["expert_action"],
                    "step_count": self._step_count.clone(),
                    **flags,
                },
                batch_size=bs,
                device=self.device,
            )
        # anything else (another device, a wrong shape, not a tensor) is cast or refused there
        out = TensorDict(
            {
                **{(g, name): v for g, group in groups.items() for name, v in group.items()},
                "expert_action": values["expert_action"],
                "step_count": self._step_count.clone(),
            },
            batch_size=bs,
            device=self.device,
        )
        out.update(flags)
        return out

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None if tensordict is None else tensordict.get("_reset", None)
        if mask is None:
            mask = torch.ones(self.batch_size, dtype=torch.bool, device=self.device)
        else:
            mask = mask.reshape(self.batch_size)
        self._step_count[mask] = 0
        self._oldest = int(self._step_count.max()) if self._step_count.numel() else 0
        values = self._scm_reset(mask)
        false = torch.zeros((*self.batch_size, 1), dtype=torch.bool, device=self.device)
        return self._pack(
            values, {"done": false, "terminated": false.clone(), "truncated": false.clone()}
        )

    def _validate_action(self, action: torch.Tensor) -> torch.Tensor:
        expected = self._action_shape
        if action.shape != expected:
            raise ValueError(
                f"{type(self).__name__}: action must have shape {tuple(expected)}, got "
                f"{tuple(action.shape)}"
            )
        # one reduction (min and max) instead of elementwise masks, which only the error message
        # builds; aminmax refuses an empty tensor (a batch of no envs)
        if self.action.kind == "discrete":
            if action.is_floating_point() or action.dtype == torch.bool:
                raise ValueError(
                    f"{type(self).__name__}: a discrete action must be an integer tensor, got "
                    f"{action.dtype}"
                )
            if action.numel():
                least, most = action.aminmax()
                if least.item() < 0 or most.item() >= self.action.n:
                    bad = (action < 0) | (action >= self.action.n)
                    raise ValueError(
                        f"{type(self).__name__}: actions must lie in 0..{self.action.n - 1}, got "
                        f"{action[bad].tolist()}"
                    )
            return action.to(torch.int64)
        if not action.is_floating_point():
            raise ValueError(
                f"{type(self).__name__}: a continuous action must be a float tensor, got "
                f"{action.dtype}"
            )
        if action.numel():
            least, most = action.aminmax()  # NaN anywhere makes both NaN
            if least.isnan():
                raise ValueError(f"{type(self).__name__}: action contains NaN")
            low, high = self.action.low, self.action.high
            # compared as tensors: the bounds are cast to the action's dtype, as elementwise
            if low is not None and high is not None and (least < low or most > high):
                raise ValueError(
                    f"{type(self).__name__}: actions must lie in [{low}, {high}], got "
                    f"{action.flatten().tolist()[:8]}"
                )
        return action.to(torch.float32)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self._oldest >= self.horizon:
            over = self._step_count >= self.horizon
            envs = over.reshape(-1).nonzero().reshape(-1).tolist()
            raise RuntimeError(
                f"{type(self).__name__}: stepping past the horizon ({self.horizon} steps) "
                f"without a reset (envs {envs[:8]}{' ...' if len(envs) > 8 else ''} are "
                "truncated); reset them first — env.reset(), env.step_and_maybe_reset(td), "
                "env.rollout(...) or a TorchRL collector do it for you"
            )
        action = self._validate_action(tensordict.get("action"))
        values, reward, terminated = self._scm_step(action)
        self._step_count += 1
        self._oldest += 1
        terminated = terminated.reshape(*self.batch_size, 1).to(torch.bool)
        if self._oldest >= self.horizon:
            truncated = (self._step_count >= self.horizon) & ~terminated
        else:
            truncated = torch.zeros_like(terminated)
        return self._pack(
            values,
            {
                "reward": reward.reshape(*self.batch_size, 1).to(torch.float32),
                "terminated": terminated,
                "truncated": truncated,
                "done": terminated | truncated,
            },
        )
