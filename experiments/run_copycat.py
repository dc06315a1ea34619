"""Copycat highway: behavioural cloning with and without the ABS light ``K``.

The π-backdoor criterion admits ``K`` whenever the past actions are in the view (``K``'s only
parent is ``X_{t-1}``), so a perfectly fitted imitator is unharmed by it; this script measures
what finite data and a finite network do with it. Four views of the same expert data, each
trained with the project's BC on every seed:

* ``Z``: the π-backdoor sets (exact history: ``D, A, B`` and the past actions; no ``K``);
* ``Z+K``: the same plus the ABS light history (valid — the criterion admits it);
* ``now``: the current ``D, A, B`` only (a window that drops ``X_{t-1}``: not a valid set);
* ``now+K``: the current ``D, A, B, K`` (``K`` then stands in for the dropped ``X_{t-1}``).

Per view and seed: the return of interventional rollouts on held-out seeds, the lock-in rate
after the first SLOWER (a run of ``--run`` SLOWERs), and the agreement with the expert's action
on held-out expert episodes minus the agreement on the states the imitator visits itself (the
env publishes the expert's action everywhere). Gaps are paired over seeds with t-intervals.

    python experiments/run_copycat.py                   # 5 seeds, H = 40, 200 / 200 episodes
    python experiments/run_copycat.py --seeds 10 --episodes 400
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import torch
from _study import make_parser, setup
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type

from cil_torchrl.envs import CopycatHighwayEnv
from cil_torchrl.envs.copycat import agreement, lock_in_rate
from cil_torchrl.evaluation import mean_ci95, paired_gap
from cil_torchrl.pipeline import EVAL_SEED_OFFSET, identify_env
from cil_torchrl.pipeline.collect import collect_episodes, episode_returns
from cil_torchrl.pipeline.methods import TrainContext, TrainSettings, get_method
from cil_torchrl.transforms import VIEW_KEYS, AdjustmentSetTransform, learner_steps

VIEWS = ("Z", "Z+K", "now", "now+K")


def make_views(env) -> dict[str, AdjustmentSetTransform]:
    """The four views (see the module docstring)."""
    z = {a: frozenset(s) for a, s in identify_env(env).z_sets.items()}
    with_k = {a: s | {f"K{t}" for t in range(int(a[1:]) + 1)} for a, s in z.items()}
    diagram, variables = env.causal_diagram(), list(env.variables) + [env.action]
    return {
        "Z": AdjustmentSetTransform(z, diagram, variables, env.horizon),
        "Z+K": AdjustmentSetTransform(with_k, diagram, variables, env.horizon),
        "now": AdjustmentSetTransform(z, diagram, variables, env.horizon, window=1),
        "now+K": AdjustmentSetTransform(with_k, diagram, variables, env.horizon, window=1),
    }


def sampled_actions(policy, steps) -> torch.Tensor:
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        return policy(steps.exclude("action").clone()).get("action")


def run_seed(seed: int, args, settings) -> dict[str, dict[str, float]]:
    def make(env_seed: int):
        return CopycatHighwayEnv(horizon=args.horizon, batch_size=[args.num_envs], seed=env_seed)

    env = make(seed)
    views = make_views(env)
    data = collect_episodes(env, env.expert_policy(), args.episodes, progress=False)
    held_out = collect_episodes(
        make(EVAL_SEED_OFFSET + seed), env.expert_policy(), args.eval_episodes, progress=False
    )
    mask = held_out.get(VIEW_KEYS.episode_mask)
    out = {
        "expert": {
            "return": episode_returns(held_out).mean().item(),
            "lock_in": lock_in_rate(held_out.get("action"), mask, args.run)["rate"],
        }
    }
    for name, view in views.items():
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            context = TrainContext(view, env.action, args.horizon, lambda: None)
            trained = get_method("causal-bc").train(
                context, learner_steps(view, data), settings, seed
            )
        policy = trained.policy
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(EVAL_SEED_OFFSET + seed)
            steps = learner_steps(view, held_out)
            on_expert = agreement(
                sampled_actions(policy, steps),
                steps.get("action"),
                torch.ones_like(steps.get("action"), dtype=torch.bool),
            )
            rollouts = collect_episodes(
                TransformedEnv(make(EVAL_SEED_OFFSET + seed), view.clone()),
                policy,
                args.eval_episodes,
                progress=False,
            )
        m = rollouts.get(VIEW_KEYS.episode_mask)
        deployed = agreement(rollouts.get("action"), rollouts.get("expert_action"), m)
        out[name] = {
            "return": episode_returns(rollouts).mean().item(),
            "lock_in": lock_in_rate(rollouts.get("action"), m, args.run)["rate"],
            "agreement_expert_data": on_expert,
            "agreement_deployed": deployed,
            "agreement_drop": on_expert - deployed,
            "epochs": trained.budget["epochs"],
        }
    return out


def summarise(per_seed: list[dict]) -> dict:
    summary: dict = {}
    for name in ("expert", *VIEWS):
        summary[name] = {
            metric: mean_ci95(
                torch.tensor([s[name][metric] for s in per_seed], dtype=torch.float64)
            )
            for metric in per_seed[0][name]
            if metric != "epochs"
        }
    gaps = {}
    for a, b in (("Z", "Z+K"), ("now", "now+K"), ("Z", "now+K")):
        gaps[f"{a} - {b}"] = {
            metric: paired_gap(
                torch.tensor([s[a][metric] for s in per_seed]),
                torch.tensor([s[b][metric] for s in per_seed]),
            )
            for metric in ("return", "lock_in", "agreement_drop")
        }
    summary["gaps"] = gaps
    return summary


def main() -> None:
    parser = make_parser(__doc__.splitlines()[0], "copycat")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--horizon", type=int, default=40)
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--eval-episodes", type=int, default=200)
    parser.add_argument("--num-envs", type=int, default=100)
    parser.add_argument("--run", type=int, default=5, help="SLOWERs in a row counted as lock-in")
    args = parser.parse_args()
    setup(args.threads)
    settings = TrainSettings(progress=args.progress)
    start = time.perf_counter()
    per_seed = [run_seed(seed, args, settings) for seed in range(args.seeds)]
    result = {
        "args": {k: v for k, v in vars(args).items() if k != "out"} | {"out": str(args.out)},
        "per_seed": per_seed,
        "summary": summarise(per_seed),
        "wall_time_s": time.perf_counter() - start,
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(result, indent=2, default=float) + "\n")
    for name in ("expert", *VIEWS):
        row = result["summary"][name]
        print(
            name.ljust(7),
            "  ".join(
                f"{k} {v['mean']:.3f} [{v['ci95'][0]:.3f}, {v['ci95'][1]:.3f}]"
                for k, v in row.items()
            ),
        )
    for pair, metrics in result["summary"]["gaps"].items():
        print(
            pair.ljust(12),
            "  ".join(
                f"{k} {v['mean']:+.3f} [{v['ci95'][0]:+.3f}, {v['ci95'][1]:+.3f}]"
                for k, v in metrics.items()
            ),
        )
    print(f"results: {out / 'results.json'} ({result['wall_time_s']:.0f} s)")


if __name__ == "__main__":
    main()
