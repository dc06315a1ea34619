"""Why single-step highway's first-order estimate is not 0 at ``s = 0``: a positivity violation.

In the confounded preset ``W = L ∧ V``: a lit warning means the tail light is on, so in the naive
and behaviour cells with ``W = 1`` the expert never takes the light-off action, while the causal
oracle takes it with probability ``P(L = 0 | Z)``. The importance-weighted first-order estimator
(:func:`cil_torchrl.evaluation.first_order_gap`) weighs each step by ``(π_c(x) - π_n(x)) /
P(x | Z, W, U)`` and so has no sample for that action in those cells: it drops the term
``(π_c(off) - π_n(off)) · (Q(off) - b)`` whatever the data size (not an ``O(1/√n)`` effect, and
not the ``prior = 1`` smoothing: raw and in-sample tables give the same value).

For each strength and several independent pairs of expert collections this script reports the
estimator as the certificate computes it (``prior = 1``), with raw tables (``prior = 0``), and
with the dropped term added back, ``Q(off)`` estimated by the mean reward of the light-off action
in the step's ``(Z bin, U)`` cell from the same collection (valid because ``Y`` does not depend
on ``L`` or ``W`` given the action, ``Z`` and ``U``). Writes
``experiments/results/single_step/first_order_support/results.json`` (and ``run.json``).

Usage::

    python experiments/diagnostics/diag_first_order_support.py  # s = 0, 0.5, 1; 4 pairs of 4096
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # experiments/: _study

from _study import OUTPUTS, setup, timed, write_json, write_run_record


def _collect(seed: int, strength: float, episodes: int):
    from cil_torchrl.envs import SingleStepHighwayEnv
    from cil_torchrl.evaluation import collect_cue_data

    env = SingleStepHighwayEnv(
        batch_size=[1024],
        backend="torch",
        seed=seed,
        preset="confounded",
        confounding_strength=strength,
    )
    try:
        return collect_cue_data(env, episodes, progress=True)
    finally:
        env.close()


def diagnose(strength: float, episodes: int, pair: int) -> dict[str, float]:
    """The three estimates of one pair of collections (seeds ``2 pair``, ``2 pair + 1``)."""
    import torch

    from cil_torchrl.evaluation import CueTables, first_order_gap
    from cil_torchrl.evaluation.certificate import _ACTIONS_KEY, _CELL_KEY

    fit, ev = _collect(2 * pair, strength, episodes), _collect(2 * pair + 1, strength, episodes)
    smoothed = CueTables.from_episodes(fit, 2, prior=1.0)
    raw = CueTables.from_episodes(fit, 2)
    certificate = first_order_gap(ev, smoothed)
    # one decision per episode: index step 0
    actions = ev.get(_ACTIONS_KEY)[:, 0]  # [E, 2]: the action with the light off / on
    taken = ev.get("action")[:, 0].reshape(-1)
    reward = ev.get(("next", "reward"))[:, 0, 0].double()
    fog = ev.get(("latent", "U"))[:, 0].reshape(-1).long()
    warning = ev.get(("observed", "W"))[:, 0].reshape(-1).long()
    causal_cell = ev.get((_CELL_KEY, "causal"))[:, 0].reshape(-1)
    p_causal = smoothed.probabilities("causal", causal_cell)
    p_naive = smoothed.probabilities("naive", ev.get((_CELL_KEY, "naive"))[:, 0].reshape(-1))
    # Q(light-off action | Z bin, U): mean reward of the steps that took it
    key = causal_cell * 2 + fog
    took_off = taken == actions[:, 0]
    size = int(key.max()) + 1
    total = torch.zeros(size, dtype=torch.double).index_add_(0, key[took_off], reward[took_off])
    count = torch.zeros(size, dtype=torch.double).index_add_(
        0, key[took_off], torch.ones_like(reward[took_off])
    )
    baseline = reward.mean()
    q_off = torch.where(count > 0, total / count.clamp(min=1), baseline)[key]
    unsupported = (warning == 1) & (actions[:, 0] != actions[:, 1])
    dropped = torch.where(
        unsupported, (p_causal[:, 0] - p_naive[:, 0]) * (q_off - baseline), torch.zeros_like(reward)
    )
    se = float(certificate.std() / certificate.numel() ** 0.5)
    return {
        "strength": strength,
        "pair": pair,
        "first_order_certificate": float(certificate.mean()),
        "first_order_se": se,
        "first_order_raw_tables": float(first_order_gap(ev, raw).mean()),
        "unsupported_share_of_steps": float(unsupported.double().mean()),
        "dropped_term": float(dropped.mean()),
        "first_order_corrected": float(certificate.mean() + dropped.mean()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--strengths", type=float, nargs="+", default=[0.0, 0.5, 1.0])
    parser.add_argument("--episodes", type=int, default=4096)
    parser.add_argument("--pairs", type=int, default=4)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    setup(args.threads)
    rows, seconds = timed(
        lambda: [
            diagnose(s, args.episodes, pair) for s in args.strengths for pair in range(args.pairs)
        ]
    )
    for row in rows:
        print(
            f"s={row['strength']:.2f} pair {row['pair']}: certificate "
            f"{row['first_order_certificate']:+.4f} (se {row['first_order_se']:.4f}), raw tables "
            f"{row['first_order_raw_tables']:+.4f}, dropped {row['dropped_term']:+.4f}, "
            f"corrected {row['first_order_corrected']:+.4f}"
        )
    out = OUTPUTS / "single_step" / "first_order_support"
    write_json(out / "results.json", {"episodes": args.episodes, "rows": rows})
    write_run_record(out, "default", seconds, vars(args) | {"preset": "confounded"})
    print(f"wall time {seconds:.0f} s")


if __name__ == "__main__":
    main()
