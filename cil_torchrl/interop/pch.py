"""CausalGym's Pearl-causal-hierarchy interface (``see`` / ``do`` / ``ctf_do``) on the TorchRL envs.

CausalGym wraps each SCM in a ``PCH`` whose three calls are the rungs of the causal hierarchy:

* ``see()`` — observation: the expert (behaviour policy) acts on its privileged state, and the
  call reports what it did as ``info["natural_action"]``;
* ``do(policy)`` — intervention: ``policy`` acts on the learner's observation alone
  (``info["action"]``);
* ``ctf_do(policy)`` — CausalGym's counterfactual rung: ``policy`` sees the learner's observation
  *and* the expert's natural action of the same step, drawn under the same exogenous variables
  (latents of the step shared); both ``info["natural_action"]`` and ``info["action"]`` are set.

:class:`PCH` keeps CausalGym's names, the five-tuple it returns
``(obs, reward, terminated, truncated, info)`` with ``reward`` ``None`` unless
``show_reward=True``, and its learning-regime permissions (``PermissionError`` for a call the
regime does not allow). Every mechanism is the TorchRL env's: the expert's decision is the env's
``"expert_action"`` (computed inside the SCM from the step's latents before anyone acts), and
stepping is :class:`~cil_torchrl.interop.gym.ConfoundedGymEnv`'s. Unlike CausalGym, ``info`` never
carries the latents, and ``ctf_do`` works for every env.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from cil_torchrl.interop.gym import ConfoundedGymEnv

__all__ = ["LEARNING_REGIMES", "PCH"]

#: CausalGym's ``LearningRegime`` values
LEARNING_REGIMES = ("see", "do", "see_do", "ctf_do", "cool")

#: call -> the regimes that allow it (CausalGym's ``_permission_check``)
_ALLOWED = {
    "see": frozenset({"see", "cool", "ctf_do", "see_do"}),
    "do": frozenset({"do", "cool", "ctf_do", "see_do"}),
    "ctf_do": frozenset({"ctf_do"}),
}

Step = tuple[Any, Any, bool, bool, dict]


class PCH:
    """The ``see`` / ``do`` / ``ctf_do`` interface of one confounded env in one learner view.

    Args:
        env: an env name (``cil_torchrl.envs.ENVIRONMENTS``), an unbatched
            :class:`~cil_torchrl.envs.ConfoundedEnv`, or a
            :class:`~cil_torchrl.interop.gym.ConfoundedGymEnv`.
        view: the learner view ``do`` and ``ctf_do`` policies receive (``"causal"``,
            ``"naive"``, ``"expert"``); ignored when ``env`` is already a gymnasium view.
        learning_regime: CausalGym's ``Task(learning_regime)``: which calls are allowed
            (default ``"ctf_do"``, CausalGym's default ``Task()``, allows all three).
        **kwargs: further :class:`~cil_torchrl.interop.gym.ConfoundedGymEnv` arguments (env
            constructor arguments such as ``horizon``, ``backend``; ``render_mode``).

    Raises:
        ValueError: an unknown learning regime (and whatever the gymnasium view refuses).

    Examples:
        >>> pch = PCH("highway", view="causal", horizon=3, backend="torch", brake_light="exogenous")
        >>> obs, info = pch.reset(seed=0)
        >>> obs, reward, terminated, truncated, info = pch.see()
        >>> reward is None, sorted(info)
        (True, ['natural_action'])
        >>> obs, reward, terminated, truncated, info = pch.do(lambda obs: 1, show_reward=True)
        >>> info, type(reward)
        ({'action': 1}, <class 'float'>)
        >>> obs, reward, terminated, truncated, info = pch.ctf_do(lambda obs, natural: natural)
        >>> bool(info["action"] == info["natural_action"]), truncated
        (True, True)
    """

    def __init__(
        self, env: Any, view: Any = "causal", *, learning_regime: str = "ctf_do", **kwargs: Any
    ) -> None:
        if learning_regime not in LEARNING_REGIMES:
            raise ValueError(
                f"learning_regime must be one of {LEARNING_REGIMES}, got {learning_regime!r}"
            )
        self.learning_regime = learning_regime
        self.env = (
            env if isinstance(env, ConfoundedGymEnv) else ConfoundedGymEnv(env, view, **kwargs)
        )

    # ------------------------------------------------------------------ CausalGym's attributes
    @property
    def action_space(self):
        """The gymnasium action space."""
        return self.env.action_space

    @property
    def observation_space(self):
        """The gymnasium space of the learner view (what ``do`` policies receive)."""
        return self.env.observation_space

    @property
    def get_graph(self):
        """The env's causal diagram (a property, as in CausalGym)."""
        return self.env.base_env.causal_diagram()

    def reset(
        self, seed: int | None = None, options: Mapping[str, Any] | None = None
    ) -> tuple[Any, dict]:
        """Starts an episode; returns ``(obs, info)`` in the learner view."""
        return self.env.reset(seed=seed, options=options)

    def render(self):
        """The current frame (``render_mode="rgb_array"``), or ``None``."""
        return self.env.render()

    def close(self) -> None:
        """Closes the env."""
        self.env.close()

    # ------------------------------------------------------------------ the three rungs
    def see(
        self, behavioral_policy: Callable[[dict], Any] | None = None, show_reward: bool = False
    ) -> Step:
        """The expert acts (observational data); ``info["natural_action"]`` is what it did.

        Args:
            behavioral_policy: replaces the expert; it receives the step in the ``"expert"``
                view (latents included), as CausalGym's receives the privileged arguments.
            show_reward: return the step's reward instead of ``None``.
        """
        self._permission_check("see")
        if behavioral_policy is None:
            action = self.env.expert_action()
        else:
            action = behavioral_policy(self.env.expert_observation())
        return self._step(action, show_reward, {"natural_action": action})

    def do(self, do_policy: Callable[[Any], Any], show_reward: bool = False) -> Step:
        """``do(X = do_policy(obs))``: the policy acts on the learner view alone.

        Args:
            do_policy: maps the current learner observation to an action.
            show_reward: return the step's reward instead of ``None``.
        """
        self._permission_check("do")
        action = do_policy(self.env.observation())
        return self._step(action, show_reward, {"action": action})

    def ctf_do(self, ctf_policy: Callable[[Any, Any], Any], show_reward: bool = False) -> Step:
        """The policy acts on the learner view and the expert's natural action of this step.

        The natural action is the expert's decision under this step's exogenous draws (its
        "intuition"); the policy's action is then applied to the same state.

        Args:
            ctf_policy: maps ``(obs, natural_action)`` to an action.
            show_reward: return the step's reward instead of ``None``.
        """
        self._permission_check("ctf_do")
        natural = self.env.expert_action()
        action = ctf_policy(self.env.observation(), natural)
        return self._step(action, show_reward, {"natural_action": natural, "action": action})

    # ------------------------------------------------------------------ internals
    def _permission_check(self, call: str) -> None:
        if self.learning_regime not in _ALLOWED[call]:
            allowed = sorted(_ALLOWED[call])
            raise PermissionError(
                f"{call}() is not allowed in the {self.learning_regime!r} learning regime "
                f"(allowed in {allowed})"
            )

    def _step(self, action: Any, show_reward: bool, extra: dict) -> Step:
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, (reward if show_reward else None), terminated, truncated, {**info, **extra}
