"""The learners' views of an env: identification, the causal and the naive view, their record.

:func:`build_views` turns an env's π-backdoor identification
(:meth:`~cil_torchrl.envs.common.ConfoundedEnv.identify`) into the two learners' views of the
data, the causal one verified against the env's diagram; :func:`view_record` and
:func:`identification_record` are what ``results.json`` says about them.
"""

from __future__ import annotations

from typing import Any

from cil_torchrl.evaluation import NOT_PI_BACKDOOR, PI_BACKDOOR, Identification
from cil_torchrl.pipeline.config import VIEW_KINDS
from cil_torchrl.transforms import AdjustmentSetTransform

__all__ = ["identify_env", "identification_record", "build_views", "view_record"]


def identify_env(env) -> Any:
    """``env.identify()``: :meth:`~cil_torchrl.envs.common.ConfoundedEnv.identify` (kept for
    the pipeline's documented name)."""
    return env.identify()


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
        >>> views = build_views(env, env.identify())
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
