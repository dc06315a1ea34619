"""Why racetrack's trained imitators reach about half the oracle gap: where each policy's
steering leaves the sober rule, by weather and lamp, and what each reward term costs it.

On the confounded preset a lapse (``P(D_t = 1) = 0.5``, every step afresh) adds ``N(0, 0.3²)``
to the sober steering ``sober(C_t, H_t)``; the amber lamp ``W_t`` is lit on a lapse and in every
foggy step; fog adds a slide penalty ``10 a²``. The causal oracle lapses at ``P(D) = 0.5``
everywhere, the naive one at ``P(D | W)``: ``0`` under a dark lamp, ``0.5 / 0.6 ≈ 0.83`` under a
lit one — so in fog, where the lamp is always lit and a lapse costs most, it lapses more. The
trained imitators fit those conditionals with a mixture head; this script measures how well.

For each training seed of a ``run_racetrack.py --save-policies`` folder:

* it replays the run's evaluation of the saved causal and naive imitators (the seed's evaluation
  envs, the same torch seed; each replay must earn the recorded return, or the script stops) and
  rolls out the expert and the certificate's two oracle imitators on the same envs;
* per policy and cell of the steps it visits (weather ``U`` × lamp ``W``): the share of steps,
  the lapse rate ``P(|a − sober| > ε)``, the mean square deviation ``E[(a − sober)²]`` and
  ``E[a²]`` (what the slide penalty charges);
* each policy's return split into the reward's terms (centring, steering, heading, slide), per
  weather (the terms add up to the return), and the causal − naive gap so split, of the oracles
  and of the trained imitators;
* on the expert's own held-out states (the same states for both imitators): each trained
  policy's lapse rate and mean square deviation from ``--samples`` draws of its action
  distribution per state, next to the oracle's exact value, ``P(D = 1 | cell)`` times the
  expert's own lapses' rate and mean square deviation.

Writes ``results.json`` and ``run.json`` under ``--out``.

Usage::

    python experiments/run_racetrack.py --settings confounded --episodes 150 --workers 2 \\
        --distribution mixture --no-certificate --save-policies --out outputs/rt
    python experiments/diagnostics/diag_racetrack_lapse.py outputs/rt/confounded \\
        --out outputs/rt/lapse
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # experiments/: _study

from _study import OUTPUTS, setup, timed, write_json, write_run_record

#: ``|a − sober| > EPSILON`` counts as a lapse (a lapse's N(0, 0.3²) exceeds it 87 % of the time)
EPSILON = 0.05
#: the policies compared: the expert, the certificate's oracles and the trained imitators (each
#: in its own view)
POLICIES = ("expert", "oracle_causal", "oracle_naive", "causal", "naive")
CELLS = {"clear_dark": (0, 0), "clear_lit": (0, 1), "fog_dark": (1, 0), "fog_lit": (1, 1)}
TERMS = ("centring", "steering", "heading", "slide")


def _setup_run(run: Path):
    """The run's config, results, env factory and the two learners' views."""
    from cil_torchrl.envs import RacetrackEnv
    from cil_torchrl.evaluation import load_results
    from cil_torchrl.pipeline import ExperimentConfig
    from cil_torchrl.pipeline.experiment import build_views, identify_env

    results = load_results(run / "results.json")
    config = ExperimentConfig(**results["config"])
    if config.env != "racetrack" or config.imitator != "mlp":
        raise SystemExit(f"{run}: not a racetrack run with MLP imitators")
    kwargs = config.env_arguments()

    def make_env(seed: int) -> RacetrackEnv:
        return RacetrackEnv(batch_size=[config.num_envs], seed=seed, **kwargs)

    env = make_env(0)
    views = build_views(env, identify_env(env), view=config.view, window=config.window)
    env.close()
    return config, results, make_env, views


def _sober(c, h):
    """The sober rule's steering at centring ``c`` and heading ``h``."""
    import torch

    from cil_torchrl.envs.racetrack import expert_steering

    zeros = torch.zeros_like(c)
    return expert_steering(c, h, zeros, zeros)


def _steps(episodes) -> dict:
    """The real steps of ``episodes``, flat: ``C``, ``H``, ``U``, ``W``, ``D``, action, reward,
    and the action's deviation from the sober rule."""
    from cil_torchrl.transforms import VIEW_KEYS

    mask = episodes.get(VIEW_KEYS.episode_mask)
    get = {
        "C": ("observed", "C"),
        "H": ("observed", "H"),
        "U": ("latent", "U"),
        "W": ("observed", "W"),
        "D": ("latent", "D"),
        "action": "action",
        "reward": ("next", "reward"),
    }
    steps = {k: episodes.get(key)[mask].reshape(-1).double() for k, key in get.items()}
    steps["deviation"] = steps["action"] - _sober(steps["C"], steps["H"])
    return steps


def _cells(steps: dict) -> dict:
    """``{cell: mask}`` of the (weather, lamp) cells that hold steps."""
    masks = {name: (steps["U"] == u) & (steps["W"] == w) for name, (u, w) in CELLS.items()}
    return {name: inside for name, inside in masks.items() if bool(inside.any())}


def _deviation_stats(deviation) -> dict:
    """The lapse rate ``P(|dev| > ε)`` and the mean square deviation of ``deviation``."""
    return {
        "lapse_rate": float((deviation.abs() > EPSILON).double().mean()),
        "mean_square_deviation": float(deviation.square().mean()),
    }


def _cell_stats(steps: dict) -> dict:
    """Share, lapse rate, mean square deviation and ``E[a²]`` per (weather, lamp) cell."""
    cells = _cells(steps)
    out = {name: {"share": 0.0} for name in CELLS if name not in cells}
    for name, inside in cells.items():
        out[name] = {
            "share": int(inside.sum()) / inside.numel(),
            **_deviation_stats(steps["deviation"][inside]),
            "mean_square_action": float(steps["action"][inside].square().mean()),
        }
    return {name: out[name] for name in CELLS}


def _terms(steps: dict, weights, episodes: int) -> dict:
    """The return per episode split into the reward's terms, per weather (they add up)."""
    import torch

    from cil_torchrl.envs.racetrack import reward_terms

    fog = steps["U"].long()
    parts = reward_terms(weights, fog, steps["C"], steps["H"], steps["action"])
    if not torch.allclose(sum(parts.values()), steps["reward"], atol=1e-4):
        raise SystemExit("the reward's terms do not add up to the env's reward")
    out = {
        weather: {k: float(v[fog == u].sum() / episodes) for k, v in parts.items()}
        for weather, u in (("clear", 0), ("fog", 1))
    }
    out["return"] = float(steps["reward"].sum() / episodes)
    return out


def _distribution_stats(policy, view, expert_episodes, expert_steps, samples: int, seed: int):
    """Lapse rate and mean square deviation of ``policy``'s action distribution at the expert's
    own states, per cell, from ``samples`` draws per state (clipped to the steering bounds)."""
    import torch

    from cil_torchrl.pipeline import learner_steps

    data = learner_steps(view, expert_episodes)
    with torch.no_grad(), torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        dist = policy.get_dist(data.exclude("action").clone())
        draws = dist.sample((samples,)).reshape(samples, -1).double().clamp(-1.0, 1.0)
    deviation = draws - _sober(expert_steps["C"], expert_steps["H"])
    return {
        name: _deviation_stats(deviation[:, inside])
        for name, inside in _cells(expert_steps).items()
    }


def diagnose(run: Path, samples: int) -> dict:
    """Per seed and pooled over seeds: the cell statistics, the reward terms, the fits."""
    import torch
    from torchrl.envs import TransformedEnv

    from cil_torchrl.evaluation import CueTables, OracleImitator, collect_cue_data
    from cil_torchrl.pipeline import collect_episodes, episode_returns
    from cil_torchrl.pipeline.experiment import CERTIFICATE_SEED_OFFSET, EVAL_SEED_OFFSET

    config, results, make_env, views = _setup_run(run)
    per_seed = {}
    for i, seed in enumerate(config.seeds):
        eval_seed = EVAL_SEED_OFFSET + seed
        env = make_env(CERTIFICATE_SEED_OFFSET + seed)
        tables = CueTables.from_episodes(
            collect_cue_data(env, config.episodes), env.variable(env.cue).n
        )
        weights = torch.tensor(
            [env.reward_weights["clear"], env.reward_weights["fog"]], dtype=torch.float64
        )
        env.close()
        trained = {
            view: torch.load(run / "policies" / f"seed{seed}" / f"{view}-bc.pt", weights_only=False)
            for view in ("causal", "naive")
        }
        steps = {}
        for name in POLICIES:
            env = make_env(eval_seed)
            if name in trained:
                policy, env = trained[name], TransformedEnv(env, views[name].clone())
            elif name == "expert":
                policy = env.expert_policy()
            else:
                policy = OracleImitator(env, name.removeprefix("oracle_"), tables, seed=eval_seed)
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(eval_seed)
                episodes = collect_episodes(env, policy, config.eval_episodes, progress=False)
            env.close()
            if name in trained:
                replayed = float(episode_returns(episodes).mean())
                recorded = results[name]["per_seed"][i]
                if abs(replayed - recorded) > 1e-4 * max(1.0, abs(recorded)):
                    raise SystemExit(
                        f"seed {seed}: the saved {name} policy earns {replayed:.4f}, the run "
                        f"recorded {recorded:.4f}; these are not the run's policies"
                    )
            elif name == "expert":
                expert_episodes = episodes
            steps[name] = _steps(episodes)
        expert = steps["expert"]
        per_seed[seed] = {
            "cells": {name: _cell_stats(s) for name, s in steps.items()},
            "terms": {name: _terms(s, weights, config.eval_episodes) for name, s in steps.items()},
            "fit_at_expert_states": {
                view: _distribution_stats(
                    policy, views[view], expert_episodes, expert, samples, eval_seed
                )
                for view, policy in trained.items()
            },
            "expert_lapse": _deviation_stats(expert["deviation"][expert["D"] == 1]),
            "oracle_p_lapse": {
                view: {
                    name: float(tables.probabilities(view, torch.tensor([w]))[0, 1])
                    for name, (_, w) in CELLS.items()
                }
                for view in ("causal", "naive")
            },
        }
    return {"run": str(run), "epsilon": EPSILON, "samples": samples, "per_seed": per_seed}


def _mean_over_seeds(per_seed: dict, path: tuple) -> float | None:
    values = []
    for seed_out in per_seed.values():
        node = seed_out
        for key in path:
            node = node.get(key) if isinstance(node, dict) else None
            if node is None:
                break
        if isinstance(node, float):
            values.append(node)
    return sum(values) / len(values) if values else None


def summarise(result: dict) -> dict:
    """Seed means of every statistic the report prints."""
    per_seed = result["per_seed"]
    out = {"cells": {}, "terms": {}, "fit_at_expert_states": {}}
    for name in POLICIES:
        out["cells"][name] = {
            cell: {
                k: _mean_over_seeds(per_seed, ("cells", name, cell, k))
                for k in ("share", "lapse_rate", "mean_square_deviation", "mean_square_action")
            }
            for cell in CELLS
        }
        out["terms"][name] = {
            weather: {t: _mean_over_seeds(per_seed, ("terms", name, weather, t)) for t in TERMS}
            for weather in ("clear", "fog")
        }
        out["terms"][name]["return"] = _mean_over_seeds(per_seed, ("terms", name, "return"))
    for name in ("causal", "naive"):
        out["fit_at_expert_states"][name] = {
            cell: {
                k: _mean_over_seeds(per_seed, ("fit_at_expert_states", name, cell, k))
                for k in ("lapse_rate", "mean_square_deviation")
            }
            for cell in CELLS
        }
    terms = out["terms"]
    out["gap_by_term"] = {  # causal − naive, seed means: the oracles' gap and the trained one
        pair: {
            **{
                weather: {t: terms[causal][weather][t] - terms[naive][weather][t] for t in TERMS}
                for weather in ("clear", "fog")
            },
            "return": terms[causal]["return"] - terms[naive]["return"],
        }
        for pair, (causal, naive) in {
            "oracle": ("oracle_causal", "oracle_naive"),
            "trained": ("causal", "naive"),
        }.items()
    }
    lapse = {
        k: _mean_over_seeds(per_seed, ("expert_lapse", k))
        for k in ("lapse_rate", "mean_square_deviation")
    }
    out["oracle_at_expert_states"] = {
        view: {
            cell: {
                k: _mean_over_seeds(per_seed, ("oracle_p_lapse", view, cell)) * lapse[k]
                for k in lapse
            }
            for cell in ("clear_dark", "clear_lit", "fog_lit")
        }
        for view in ("causal", "naive")
    }
    return out


def _print(summary: dict) -> None:
    print("lapse rate / mean square deviation at the expert's states (seed means)")
    for view in ("causal", "naive"):
        for cell in ("clear_dark", "clear_lit", "fog_lit"):
            fit = summary["fit_at_expert_states"][view][cell]
            oracle = summary["oracle_at_expert_states"][view][cell]
            print(
                f"  {view:6s} {cell:10s} trained {fit['lapse_rate']:.3f} / "
                f"{fit['mean_square_deviation']:.4f}   oracle {oracle['lapse_rate']:.3f} / "
                f"{oracle['mean_square_deviation']:.4f}"
            )
    print("return per episode by reward term (seed means)")
    for name in POLICIES:
        terms = summary["terms"][name]
        parts = "  ".join(
            f"{weather} " + " ".join(f"{t[:4]} {terms[weather][t]:+7.2f}" for t in TERMS)
            for weather in ("clear", "fog")
        )
        print(f"  {name:13s} return {terms['return']:7.2f}  {parts}")
    print("causal − naive by reward term (seed means)")
    for pair, gap in summary["gap_by_term"].items():
        parts = "  ".join(
            f"{weather} " + " ".join(f"{t[:4]} {gap[weather][t]:+6.2f}" for t in TERMS)
            for weather in ("clear", "fog")
        )
        print(f"  {pair:8s} gap {gap['return']:+6.2f}  {parts}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="a run_racetrack.py --save-policies setting folder")
    parser.add_argument("--samples", type=int, default=64, help="action draws per expert state")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", type=Path, default=OUTPUTS / "racetrack" / "lapse_diagnostic")
    args = parser.parse_args()
    if args.samples < 1:
        parser.error(f"--samples must be >= 1, got {args.samples}")
    if not (args.run / "policies").is_dir():
        parser.error(f"{args.run} holds no policies/ (run run_racetrack.py --save-policies)")
    setup(args.threads)
    result, seconds = timed(lambda: diagnose(args.run, args.samples))
    summary = summarise(result)
    _print(summary)
    settings = {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()}
    write_json(args.out / "results.json", {"settings": settings, "summary": summary, **result})
    write_run_record(args.out, "default", seconds, settings)
    print(f"wall time {seconds:.0f} s")


if __name__ == "__main__":
    main()
