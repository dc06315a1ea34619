"""The robust imitator's certificate: is its worst case at least the expert's value?"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

__all__ = ["RobustCertificate", "certify"]

GUARANTEED, CANNOT_GUARANTEE = "guaranteed", "cannot guarantee"


@dataclasses.dataclass(frozen=True)
class RobustCertificate:
    """What the data guarantee of a policy against the expert.

    Attributes:
        gamma: the sensitivity Γ the worst case assumes (``inf``: natural bounds).
        worst_case: the policy's Γ-lower bound (assumptions R and M, ``docs/bounds.md`` §3-4).
        expert_value: the expert's mean return in the data (``V^E``).
        trajectory_lower: the assumption-free lower bound of §2 (``None`` if not computed).
        verdict: ``"guaranteed"`` (``worst_case >= expert_value``) or ``"cannot guarantee"``.

    Examples:
        >>> cert = certify(gamma=math.inf, worst_case=0.5, expert_value=1.0)
        >>> cert.verdict, cert.margin, cert.guaranteed
        ('cannot guarantee', -0.5, False)
        >>> print(cert.message())
        cannot guarantee: the worst case 0.5 is 0.5 below the expert's 1 (Γ = inf)
    """

    gamma: float
    worst_case: float
    expert_value: float
    trajectory_lower: float | None = None

    @property
    def margin(self) -> float:
        """``worst_case - expert_value``."""
        return self.worst_case - self.expert_value

    @property
    def guaranteed(self) -> bool:
        """Whether the worst case reaches the expert's value."""
        return self.margin >= 0.0

    @property
    def verdict(self) -> str:
        """``"guaranteed"`` or ``"cannot guarantee"``."""
        return GUARANTEED if self.guaranteed else CANNOT_GUARANTEE

    def message(self) -> str:
        """One line for summaries and logs."""
        g = "inf" if math.isinf(self.gamma) else f"{self.gamma:g}"
        if self.guaranteed:
            return (
                f"guaranteed: the worst case {self.worst_case:.4g} is at least the expert's "
                f"{self.expert_value:.4g} (Γ = {g})"
            )
        return (
            f"cannot guarantee: the worst case {self.worst_case:.4g} is {-self.margin:.4g} below "
            f"the expert's {self.expert_value:.4g} (Γ = {g})"
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (Γ = ∞ written as the string ``"inf"``)."""
        return {
            "gamma": "inf" if math.isinf(self.gamma) else self.gamma,
            "worst_case": self.worst_case,
            "expert_value": self.expert_value,
            "trajectory_lower": self.trajectory_lower,
            "margin": self.margin,
            "verdict": self.verdict,
            "message": self.message(),
        }


def certify(
    *,
    gamma: float,
    worst_case: float,
    expert_value: float,
    trajectory_lower: float | None = None,
) -> RobustCertificate:
    """The :class:`RobustCertificate` of a policy whose Γ-lower bound is ``worst_case``."""
    for name, v in (("worst_case", worst_case), ("expert_value", expert_value)):
        if not math.isfinite(v):
            raise ValueError(f"{name} must be finite, got {v!r}")
    return RobustCertificate(float(gamma), float(worst_case), float(expert_value), trajectory_lower)
