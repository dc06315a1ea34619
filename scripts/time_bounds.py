"""Time the bounds of highway at H = 100 from 1000 expert episodes (the issue's < 10 s target).

Collecting 1000 episodes of 100 steps takes minutes on a shared CPU, and the bounds' cost
depends only on the data's shape, so the script collects ``--collect`` episodes and resamples
them with replacement to ``--episodes`` (say so when quoting the number). It times exactly
what ``cil-torchrl bounds`` times per seed: the tables, the robust imitator and the trajectory
and Γ-grid DP bounds of naive BC, the robust imitator and the random policy.

    python scripts/time_bounds.py --collect 100 --episodes 1000 --horizon 100
"""

from __future__ import annotations

import argparse

import torch

from cil_torchrl.bounds import Episodes, StateSpace, known_reward_range
from cil_torchrl.envs import make_env
from cil_torchrl.pipeline import collect_episodes
from cil_torchrl.pipeline.bounds import BoundsConfig, bound_policies


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--collect", type=int, default=100)
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--horizon", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(2)
    config = BoundsConfig(env="highway", horizon=args.horizon, episodes=args.episodes)
    env = make_env(
        "highway",
        horizon=args.horizon,
        batch_size=[min(args.collect, 100)],
        seed=0,
        backend="torch",
        brake_light="physical",
    )
    space = StateSpace.from_env(env)
    rollouts = collect_episodes(env, env.expert_policy(), args.collect, progress=False)
    data = space.episodes(rollouts)
    pick = torch.randint(args.collect, (args.episodes,), generator=torch.Generator().manual_seed(0))
    data = Episodes(data.states[pick], data.actions[pick], data.rewards[pick], data.mask[pick])
    times = []
    for _ in range(args.repeats):
        *_, elapsed = bound_policies(
            data, space.n_states, env.action.n, known_reward_range(env), config
        )
        times.append(elapsed)
    print(
        f"{args.episodes} episodes (resampled from {args.collect}), H = {args.horizon}, "
        f"{len(config.gammas)} Γ values, 3 policies: " + ", ".join(f"{t:.2f} s" for t in times)
    )


if __name__ == "__main__":
    main()
