"""Issue 12 item 5: sequential highway at H = 100, a sequence imitator on the exact full history
next to an MLP on the minimal valid sets.

Per training seed, on the same expert episodes (the paper's SCM, exogenous brake light, torch
backend):

- **GRU, exact full history**: the π-backdoor sets ``find_sequential_pi_backdoor`` returns
  (``Z_t = {D, L, A, B}_{0..t} ∪ {X}_{0..t-1}``), read step by step by
  :class:`~cil_torchrl.transforms.StepSlotTransform` into a GRU imitator
  (:func:`~cil_torchrl.policies.make_sequence_actor`,
  :func:`~cil_torchrl.policies.fit_sequence_bc`);
- **MLP, minimal sets**: the same sets reduced by ``shrink_z_sets`` (``{D_t, L_t, A_t, B_t,
  L_{t-1}, X_{t-1}}``, verified by ``check_sequential_pi_backdoor``) for the MLP imitator, as
  an :class:`~cil_torchrl.transforms.AdjustmentSetTransform` with a 2-step window — which drops
  no node of these sets (checked), so it is the exact minimal view in 34 features instead of
  the ~1,700 slots of an exact-mode layout.

Both are evaluated by interventional rollouts on held-out env seeds (``EVAL_SEED_OFFSET +
seed``) next to the expert on the same seeds; intervals are 95 % Student-t over training seeds,
the gap is paired per seed. ``results.json`` is rewritten after every seed (``n_seeds`` says
how many are in), so an interrupted run still reports the seeds it finished.

Usage::

    python experiments/run_highway_sequence.py # default scale (200 / 50 episodes x 5 seeds) python
    experiments/run_highway_sequence.py --scale full # the paper's 1000 / 1000 episodes python
    experiments/run_highway_sequence.py --episodes 300 --eval-episodes 200 --seeds 5 # an explicit
    scale
"""

from __future__ import annotations

import time

from _study import make_parser, setup, write_json, write_run_record

SCALES = {
    "default": {"episodes": 200, "eval_episodes": 50, "seeds": 5, "epochs": 20, "num_envs": 200},
    "full": {"episodes": 1000, "eval_episodes": 1000, "seeds": 5, "epochs": 100, "num_envs": 500},
}
HORIZON = 100


def run_seed(seed: int, settings: dict, views: dict, progress: bool) -> dict:
    """Expert data, both imitators fitted and evaluated on held-out seeds; per-seed returns."""
    import torch
    from torchrl.envs import Compose, TransformedEnv

    from cil_torchrl.envs import HighwayEnv
    from cil_torchrl.pipeline import collect_episodes, episode_returns
    from cil_torchrl.pipeline.experiment import EVAL_SEED_OFFSET
    from cil_torchrl.policies import (
        fit_bc,
        fit_sequence_bc,
        make_bc_actor,
        make_sequence_actor,
        sequence_env_transforms,
    )
    from cil_torchrl.transforms import learner_episodes, learner_steps

    def make_env(env_seed: int, n: int | None = None):
        n = n or min(settings["num_envs"], settings["eval_episodes"])
        return HighwayEnv(
            horizon=HORIZON, batch_size=[n], seed=env_seed, backend="torch", brake_light="exogenous"
        )

    env = make_env(seed, min(settings["num_envs"], settings["episodes"]))
    action = env.action
    expert_data = collect_episodes(
        env, env.expert_policy(), settings["episodes"], progress=progress
    )
    eval_seed = EVAL_SEED_OFFSET + seed
    env = make_env(eval_seed)
    out = {
        "expert": episode_returns(
            collect_episodes(env, env.expert_policy(), settings["eval_episodes"], progress=progress)
        )
        .mean()
        .item()
    }
    fits = {}
    for name, view in views.items():
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            if name == "gru":
                actor = make_sequence_actor(
                    view.observation_size,
                    action,
                    HORIZON,
                    cell="gru",
                    recurrent_size=64,
                    hidden=(64,),
                )
                fit = fit_sequence_bc(
                    actor,
                    learner_episodes(view, expert_data),
                    epochs=settings["epochs"],
                    batch_size=16,
                    seed=seed,
                    progress=progress,
                )
                eval_env = TransformedEnv(
                    make_env(eval_seed), Compose(view.clone(), sequence_env_transforms(actor))
                )
            else:
                actor = make_bc_actor(view.observation_size, action, HORIZON, hidden=(128, 128))
                fit = fit_bc(
                    actor,
                    learner_steps(view, expert_data),
                    epochs=settings["epochs"],
                    batch_size=256,
                    seed=seed,
                    progress=progress,
                )
                eval_env = TransformedEnv(make_env(eval_seed), view.clone())
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(eval_seed)
            rollouts = collect_episodes(
                eval_env, actor, settings["eval_episodes"], progress=progress
            )
        out[name] = episode_returns(rollouts).mean().item()
        fits[name] = {
            "epochs": fit.epochs,
            "best_epoch": fit.best_epoch,
            "best_val_nll": fit.best_val,
        }
    out["fits"] = fits
    return out


def summarise(runs: list[dict], full_sets, minimal, valid: bool, views) -> dict:
    """Per-seed returns aggregated over the seeds done: intervals, fractions of the expert, the
    gap."""
    from cil_torchrl.evaluation import aggregate_returns, paired_gap

    per_seed = {name: [r[name] for r in runs] for name in ("expert", "gru", "mlp")}
    keep = ("mean_return", "ci95", "per_seed")
    summary: dict = {"n_seeds": len(runs)}
    for name, values in per_seed.items():
        summary[name] = {
            k: v for k, v in aggregate_returns([[x] for x in values]).items() if k in keep
        }
    for name in ("gru", "mlp"):
        ratio = [r[name] / r["expert"] for r in runs]
        summary[name]["fraction_of_expert"] = {
            k: v for k, v in aggregate_returns([[x] for x in ratio]).items() if k in keep
        }
    summary["gap_gru_minus_mlp"] = (
        paired_gap(per_seed["gru"], per_seed["mlp"]) if len(runs) > 1 else None
    )
    summary["sets"] = {
        "full_history_size": {
            a: len(z) for a, z in sorted(full_sets.items(), key=lambda kv: int(kv[0][1:]))
        },
        "minimal": {
            a: sorted(z) for a, z in sorted(minimal.items(), key=lambda kv: int(kv[0][1:]))
        },
        "minimal_valid": valid,
        "gru_step_features": views["gru"].observation_size,
        "mlp_features": views["mlp"].observation_size,
    }
    summary["fits"] = [r["fits"] for r in runs]
    return summary


def main() -> None:
    parser = make_parser(__doc__.splitlines()[0], "highway_sequence")
    parser.add_argument(
        "--episodes", type=int, default=None, help="expert episodes per seed (overrides --scale)"
    )
    parser.add_argument(
        "--eval-episodes", type=int, default=None, help="evaluation episodes (overrides --scale)"
    )
    parser.add_argument(
        "--seeds", type=int, default=None, help="number of training seeds (overrides --scale)"
    )
    parser.add_argument("--epochs", type=int, default=None, help="max epochs (overrides --scale)")
    parser.add_argument(
        "--num-envs", type=int, default=None, help="envs stepped side by side (overrides --scale)"
    )
    args = parser.parse_args()
    setup(args.threads)
    from cil_torchrl.envs import HighwayEnv
    from cil_torchrl.identify import check_sequential_pi_backdoor, shrink_z_sets
    from cil_torchrl.pipeline.experiment import identify_env
    from cil_torchrl.transforms import AdjustmentSetTransform, StepSlotTransform

    settings = dict(SCALES[args.scale])
    overrides = ("episodes", "eval_episodes", "seeds", "epochs", "num_envs")
    for key in overrides:
        if getattr(args, key) is not None:
            settings[key] = getattr(args, key)
    scale = args.scale if all(getattr(args, k) is None for k in overrides) else "custom"

    probe = HighwayEnv(
        horizon=HORIZON, batch_size=[1], seed=0, backend="torch", brake_light="exogenous"
    )
    diagram, actions, outcome = probe.causal_diagram(), probe.action_nodes(), probe.outcome_node()
    full = identify_env(probe)
    minimal = shrink_z_sets(diagram, actions, outcome, full.z_sets)
    valid = bool(check_sequential_pi_backdoor(diagram, actions, outcome, minimal))
    if not valid:
        raise RuntimeError("the minimal sets fail the sequential π-backdoor check")
    views = {
        "gru": StepSlotTransform.from_view(AdjustmentSetTransform.from_env(probe, full.z_sets)),
        "mlp": AdjustmentSetTransform.from_env(probe, minimal, window=2),
    }
    if views["mlp"].dropped:
        raise RuntimeError(
            f"the 2-step window drops nodes of the minimal sets: {views['mlp'].dropped}"
        )
    runs = []
    start = time.perf_counter()
    for seed in range(settings["seeds"]):
        runs.append(run_seed(seed, settings, views, args.progress))
        print(
            f"seed {seed}: "
            + ", ".join(f"{k} {v:.1f}" for k, v in runs[-1].items() if k != "fits"),
            flush=True,
        )
        summary = summarise(runs, full.z_sets, minimal, valid, views)
        seconds = time.perf_counter() - start
        write_json(args.out / "results.json", summary)
        write_run_record(
            args.out,
            scale,
            seconds,
            settings,
            {
                "n_seeds_done": len(runs),
                "headline": {k: summary[k] for k in ("expert", "gru", "mlp")},
            },
        )
    for name in ("expert", "gru", "mlp"):
        print(f"{name:6s} {summary[name]['mean_return']:8.1f}  95% CI {summary[name]['ci95']}")
    for name in ("gru", "mlp"):
        print(
            f"{name} / expert {summary[name]['fraction_of_expert']['mean_return']:.3f} "
            f"95% CI {summary[name]['fraction_of_expert']['ci95']}"
        )
    if summary["gap_gru_minus_mlp"] is not None:
        gap = summary["gap_gru_minus_mlp"]
        print(f"gru - mlp {gap['mean']:.1f} 95% CI {gap['ci95']}")
    print(f"wall time {seconds:.0f} s")


if __name__ == "__main__":
    main()
