"""Where in the episode the naive imitator loses: the oracle gap per step, by decade of ``t``.

On sequential highway's confounded preset the naive imitator's whole loss comes from one
mechanism: in fog the warning light is off whatever the brake light, so on a free road it plays
FASTER (−20 in fog) where the expert slows. So the gap per step should follow the share of steps
where the expert's free-road rule applies (its FASTER rate, away from the fog detector) — and
that share falls as the ego closes up on traffic. This script measures it: the certificate's two
oracle imitators (tables from one expert collection, rollouts on held-out seeds, paired) and the
expert, with each block of ``t`` reporting the causal − naive reward per step (mean and 95 %
interval over episodes; a crashed episode earns nothing after its end, so the blocks add up to
the return), each policy's reward per step, FASTER rate and share of episodes still running, and
the shares of tailgating (``D``) and fog (``U``) among the expert's live steps. Writes
``outputs/experiments/highway_full_confounded/horizon_gap/results.json`` (and ``run.json``;
``--out`` elsewhere), with the episode totals.

Usage::

    python experiments/diagnostics/diag_horizon_gap.py  # H = 100, 512 episodes, 10 blocks
    python experiments/diagnostics/diag_horizon_gap.py --horizon 20 --blocks 4
    python experiments/diagnostics/diag_horizon_gap.py --w-probs 0 1 0 0 --out outputs/ceiling
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # experiments/: _study

from _study import OUTPUTS, setup, timed, write_json, write_run_record

FASTER = 3  # META_ACTION index of FASTER


def _oracle_episodes(horizon: int, episodes: int, num_envs: int, w_probs=None) -> dict:
    """The expert's and both oracles' episodes, the certificate's seeds and tables (``w_probs``:
    the warning's table, default the preset's)."""
    from cil_torchrl.envs import HighwayEnv
    from cil_torchrl.evaluation import CueTables, OracleImitator, collect_cue_data
    from cil_torchrl.pipeline.collect import collect_episodes

    def make_env(seed: int) -> HighwayEnv:
        return HighwayEnv(
            horizon=horizon,
            batch_size=[num_envs],
            backend="torch",
            seed=seed,
            preset="confounded",
            w_probs=w_probs,
        )

    env = make_env(0)
    tables = CueTables.from_episodes(collect_cue_data(env, episodes), env.variable(env.cue).n)
    env.close()
    out = {}
    for view in ("expert", "causal", "naive"):
        env = make_env(1_000_003)
        policy = (
            env.expert_policy()
            if view == "expert"
            else OracleImitator(env, view, tables, seed=1_000_003)
        )
        out[view] = collect_episodes(env, policy, episodes, progress=False)
        env.close()
    return out


def _rate(event, alive) -> float:
    """The share of the live steps on which ``event`` holds."""
    event = event.reshape(alive.shape)
    return float((event & alive).sum() / alive.sum().clamp(min=1))


def diagnose(
    horizon: int, episodes: int, num_envs: int, blocks: int, w_probs=None
) -> tuple[list[dict], dict]:
    """One row per block of ``horizon / blocks`` consecutive steps, and the episode totals."""
    from cil_torchrl.evaluation.metrics import mean_ci95
    from cil_torchrl.transforms import VIEW_KEYS

    data = _oracle_episodes(horizon, episodes, num_envs, w_probs)
    alive = {v: td.get(VIEW_KEYS.episode_mask) for v, td in data.items()}
    # padded steps after an episode's end (a crash) earn nothing: the blocks sum to the return
    reward = {v: td.get(("next", "reward"))[..., 0].double() * alive[v] for v, td in data.items()}
    width = max(horizon // blocks, 1)
    rows = []
    for start in range(0, horizon, width):
        steps = slice(start, min(start + width, horizon))
        length = steps.stop - start
        gap = mean_ci95((reward["causal"] - reward["naive"])[:, steps].sum(1) / length)
        row = {
            "t": [start, steps.stop - 1],
            "gap_per_step": {"mean": gap["mean"], "ci95": gap["ci95"]},
        }
        for view, td in data.items():
            live = alive[view][:, steps]
            row[view] = {
                "reward_per_step": float(reward[view][:, steps].sum(1).mean() / length),
                "faster_rate": _rate(td.get("action")[:, steps] == FASTER, live),
                "alive_share": float(live.double().mean()),
            }
        expert, live = data["expert"], alive["expert"][:, steps]
        row["tailgating_share"] = _rate(expert.get(("observed", "D"))[:, steps] == 1, live)
        row["fog_share"] = _rate(expert.get(("latent", "U"))[:, steps] == 1, live)
        rows.append(row)
    returns = {v: r.sum(1) for v, r in reward.items()}
    total = {v: mean_ci95(r) for v, r in returns.items()}
    total["gap"] = mean_ci95(returns["causal"] - returns["naive"])
    total["naive_share_of_expert"] = total["naive"]["mean"] / total["expert"]["mean"]
    return rows, total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--horizon", type=int, default=100)
    parser.add_argument("--episodes", type=int, default=512)
    parser.add_argument("--num-envs", type=int, default=256)
    parser.add_argument("--blocks", type=int, default=10)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument(
        "--w-probs",
        type=float,
        nargs=4,
        default=None,
        help="the warning's P(W=1) for (I,U) = 11, 10, 01, 00 (default: the preset's)",
    )
    parser.add_argument(
        "--out", type=Path, default=OUTPUTS / "highway_full_confounded" / "horizon_gap"
    )
    args = parser.parse_args()
    setup(args.threads)
    (rows, total), seconds = timed(
        lambda: diagnose(args.horizon, args.episodes, args.num_envs, args.blocks, args.w_probs)
    )
    for row in rows:
        gap = row["gap_per_step"]
        print(
            f"t {row['t'][0]:3d}-{row['t'][1]:3d}: gap/step {gap['mean']:+.2f} "
            f"[{gap['ci95'][0]:+.2f}, {gap['ci95'][1]:+.2f}]  expert FASTER "
            f"{row['expert']['faster_rate']:.2f}  tailgating {row['tailgating_share']:.2f}  "
            f"fog {row['fog_share']:.2f}  running (expert / causal / naive) "
            + " / ".join(f"{row[v]['alive_share']:.2f}" for v in ("expert", "causal", "naive"))
        )
    gap = total["gap"]
    print(
        "return: "
        + ", ".join(f"{v} {total[v]['mean']:.1f}" for v in ("expert", "causal", "naive"))
        + f"; gap {gap['mean']:+.1f} [{gap['ci95'][0]:+.1f}, {gap['ci95'][1]:+.1f}]; naive "
        f"{100 * total['naive_share_of_expert']:.1f} % of the expert"
    )
    settings = {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()}
    write_json(args.out / "results.json", {"settings": settings, "rows": rows, "total": total})
    write_run_record(args.out, "default", seconds, settings | {"preset": "confounded"})
    print(f"wall time {seconds:.0f} s")


if __name__ == "__main__":
    main()
