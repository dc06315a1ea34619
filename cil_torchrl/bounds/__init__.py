"""Bounds on what imitation can reach when no π-backdoor set exists (``docs/bounds.md``).

Pure computation on tabular estimates of the expert's data in the learner's discrete state:

* :func:`fit_tabular` — the plug-in tables ``P(x | s)``, ``P(s' | s, x)``, ``E[r | s, x]``;
* :func:`trajectory_bounds` — natural bounds valid for any SCM (no Markov assumption);
* :func:`dp_bounds` — the Γ-sensitivity bounds by the worst-case dynamic program (Γ = 1 the
  plug-in, Γ = ∞ the natural box);
* :func:`trajectory_confidence` / :func:`bootstrap_dp_bounds` — the bounds widened by their
  finite-sample error;
* :func:`robust_policy`, :func:`fit_robust` and :func:`certify` — the robust imitator and its
  certificate;
* :class:`TabularSCM` — small SCMs with known latent tables, the brute-force ground truth;
* :class:`StateSpace` / :class:`TabularPolicy` — the state of an env and a policy acting on it.
"""

from cil_torchrl.bounds.certificate import RobustCertificate, certify
from cil_torchrl.bounds.confidence import (
    bootstrap_dp_bounds,
    check_confidence,
    trajectory_confidence,
)
from cil_torchrl.bounds.dp import (
    ValueBounds,
    agreement,
    check_gamma,
    check_reward_range,
    dp_bounds,
    robust_policy,
)
from cil_torchrl.bounds.rewards import HIGHWAY_REWARD_RANGE, known_reward_range
from cil_torchrl.bounds.robust import RobustImitator, fit_robust
from cil_torchrl.bounds.scm import TabularSCM, true_gamma
from cil_torchrl.bounds.tabular import Episodes, TabularModel, fit_tabular, state_index
from cil_torchrl.bounds.trajectory import agreement_weights, trajectory_bounds, trajectory_terms
from cil_torchrl.bounds.view import StateSpace, TabularPolicy

__all__ = [
    "Episodes",
    "TabularModel",
    "fit_tabular",
    "state_index",
    "ValueBounds",
    "agreement",
    "check_gamma",
    "check_reward_range",
    "dp_bounds",
    "robust_policy",
    "agreement_weights",
    "trajectory_bounds",
    "trajectory_terms",
    "check_confidence",
    "trajectory_confidence",
    "bootstrap_dp_bounds",
    "RobustImitator",
    "fit_robust",
    "RobustCertificate",
    "certify",
    "HIGHWAY_REWARD_RANGE",
    "known_reward_range",
    "TabularSCM",
    "true_gamma",
    "StateSpace",
    "TabularPolicy",
]
