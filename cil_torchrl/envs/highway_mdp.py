"""MDP highway (paper §4.2.3, Fig. 5): the sequential highway with a reward node per step.

The mechanisms are exactly those of :class:`~cil_torchrl.envs.highway.HighwayEnv` (the
reference's copy kept two bugs of the sequential env, fixed here). Only the causal diagram
differs: every step ``t`` has its own reward node ``Y_t`` with parents ``X_t, D_t, A_t, B_t,
S_t`` and the fog ``U_t`` (``r_t`` reads the ego's speed after the action, which the physical
state ``S_t`` and ``X_t`` determine), and the imitation outcome is the return node
``Y{T} = Σ_t Y_t`` whose parents are the per-step reward nodes.

References:
    * the paper, "Gymnasium for Causal Imitation Learning" (see :mod:`cil_torchrl`).
    * E. Leurent. "An Environment for Autonomous Driving Decision-Making". GitHub repository
      eleurent/highway-env, 2018.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from cil_torchrl.envs.highway import HighwayEnv

if TYPE_CHECKING:
    from cil_torchrl.identify import CausalDiagram

__all__ = ["HighwayMDPEnv"]


class HighwayMDPEnv(HighwayEnv):
    """The sequential highway with per-step reward nodes (paper Fig. 5).

    Takes the same arguments as :class:`~cil_torchrl.envs.highway.HighwayEnv`.

    Examples:
        >>> env = HighwayMDPEnv(horizon=2, backend="torch", seed=0)
        >>> g = env.causal_diagram()
        >>> sorted(n for n in g.nodes if n.startswith("Y"))
        ['Y0', 'Y1', 'Y2']
        >>> env.outcome_node()
        'Y2'
    """

    _outcome_mode = "per_step"

    def causal_diagram(self, horizon: int | None = None) -> CausalDiagram:
        """Fig. 5: the unrolled per-step reward nodes ``Y0 .. Y{T-1}`` plus the return node
        ``Y{T}`` (their sum, the imitation outcome)."""
        from cil_torchrl.identify import CausalDiagram, unroll

        horizon = self._check_horizon(horizon)
        g = unroll(self.step_template(), horizon)
        ret = self.outcome_node(horizon)
        rewards = [f"{self.outcome}{t}" for t in range(horizon)]
        return CausalDiagram(
            [*g.directed, *((y, ret) for y in rewards)],
            bidirected=g.bidirected,
            latent=[*g.latent, ret],
            time={**g.time, ret: horizon},
            order=[*g.order, ret],
            variables={**g.variables, ret: self.outcome},
        )
