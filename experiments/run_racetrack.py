"""Paper §5.2, Fig. 11: expert vs causal vs naive behavioural cloning on racetrack (continuous
steering).

Two presets, each with π-backdoor views that ``check_sequential_pi_backdoor`` accepts (the script
verifies the sets each learner actually receives and records the verdict in ``views.json``):

* ``confounded`` — per-step lapses of a tired driver, an assist lamp lit on a lapse or in fog, a
  slide penalty in fog (``docs/environments.md``); the current step ``{C_t, H_t}`` is a valid
  (and the minimal) set, so both learners see one step: causal ``{C_t, H_t}``, naive
  ``{C_t, H_t, W_t}``;
* ``paper`` — the reference's drunk driver; the only valid sets are the whole ``C``, ``H`` and
  past-action histories, so both learners see the exact full history (naive: plus every ``W``),
  through a GRU sequence imitator.

The racetrack results before the presets used the current step in the paper's SCM, which is not
a valid set: those "causal" imitators were not π-backdoor imitators.

Usage::

    python experiments/run_racetrack.py                       # both presets, default scale
    python experiments/run_racetrack.py --settings confounded # one preset
    python experiments/run_racetrack.py --settings paper --episodes 20
    python experiments/run_racetrack.py --settings confounded --episodes 150 --distribution mixture
    python experiments/run_racetrack.py --settings confounded --seeds 5 6 7 8 9  # to pool
    python experiments/run_racetrack.py --settings confounded --save-policies # for the diagnostic
    python experiments/run_racetrack.py --settings confounded --strength 0    # the s = 0 control
"""

from __future__ import annotations

from _study import (
    headline,
    make_parser,
    prune_outputs,
    run_fresh,
    setup,
    write_json,
    write_run_record,
)

SCALES = {
    "default": {
        "horizon": 200,
        "episodes": 30,
        "eval_episodes": 30,
        "seeds": (0, 1, 2, 3, 4),
        "epochs": 200,
        "num_envs": 30,
    },
    "full": {
        "horizon": 200,
        "episodes": 500,
        "eval_episodes": 500,
        "seeds": (0, 1, 2, 3, 4),
        "epochs": 200,
        "num_envs": 100,
    },
}

#: setting name -> (env constructor arguments, history window of both views (None: the exact
#: history), BC network): the full histories of the paper preset go to a GRU, which reads each step
#: once (an MLP over 600 masked history slots did not learn from these few episodes)
SETTINGS = {
    "confounded": ({"preset": "confounded"}, 1, "mlp"),
    "paper": ({"preset": "paper"}, None, "gru"),
}


def view_validity(
    env_kwargs: dict, window: int | None, horizon: int, strength: float = 1.0
) -> dict:
    """Whether the sets each learner receives (the identified sets, cut to ``window``) are valid
    (in the diagram at confounding strength ``strength``)."""
    from cil_torchrl.envs import RacetrackEnv
    from cil_torchrl.identify import check_sequential_pi_backdoor
    from cil_torchrl.pipeline.experiment import identify_env
    from cil_torchrl.transforms import AdjustmentSetTransform

    env = RacetrackEnv(horizon=horizon, seed=0, confounding_strength=strength, **env_kwargs)
    result = identify_env(env)
    views = {
        "causal": AdjustmentSetTransform.from_env(env, result.z_sets, window=window),
        "naive": AdjustmentSetTransform.naive(env, window=window),
    }
    diagram, actions, outcome = env.causal_diagram(), env.action_nodes(), env.outcome_node()
    out = {}
    for name, view in views.items():
        received = {a: z - view.dropped.get(a, frozenset()) for a, z in view.z_sets.items()}
        out[name] = {
            "valid": check_sequential_pi_backdoor(diagram, actions, outcome, received),
            "window": window,
            "set_size_last_action": len(received[actions[-1]]),
            "last_action_set": sorted(received[actions[-1]]),
        }
    env.close()
    return out


def main() -> None:
    parser = make_parser(__doc__.splitlines()[0], "racetrack")
    parser.add_argument(
        "--settings", default=",".join(SETTINGS), help=f"comma list of {', '.join(SETTINGS)}"
    )
    parser.add_argument(
        "--episodes",
        type=int,
        default=None,
        help="expert and evaluation episodes per seed (default: the scale's)",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=1,
        help="processes collecting the expert data side by side (same data for any number)",
    )
    parser.add_argument(
        "--distribution",
        choices=("normal", "mixture"),
        default="normal",
        help="the BC actors' steering distribution: a Gaussian, or a mixture of Gaussians that "
        "can represent the lapse's spike-and-slab P(x | C, H)",
    )
    parser.add_argument(
        "--seeds",
        type=int,
        nargs="+",
        default=None,
        help="training seeds (default: the scale's 0-4); a seed's data, imitators and evaluation "
        "depend on that seed only, so runs over disjoint seeds can be pooled "
        "(experiments/diagnostics/pool_seeds.py)",
    )
    parser.add_argument(
        "--strength",
        type=float,
        default=1.0,
        help="confounding strength s in [0, 1] (default 1; s = 0 is the control: the lamp then "
        "carries nothing about the lapse or the fog)",
    )
    parser.add_argument(
        "--patience",
        type=int,
        default=None,
        help="epochs without a better held-out loss before BC stops (default: ExperimentConfig's, "
        "10; 200 = never within the 200 epochs)",
    )
    parser.add_argument(
        "--save-policies",
        action="store_true",
        help="keep the trained policies in OUT/SETTING/policies (git ignores them), for "
        "experiments/diagnostics/diag_racetrack_lapse.py",
    )
    parser.add_argument(
        "--no-certificate",
        action="store_true",
        help="skip the bias certificate (it does not depend on the imitators)",
    )
    args = parser.parse_args()
    names = [s for s in args.settings.split(",") if s]
    unknown = sorted(set(names) - set(SETTINGS))
    if unknown:
        parser.error(f"unknown settings {unknown}; choose from {list(SETTINGS)}")
    setup(args.threads)
    from cil_torchrl.pipeline import ExperimentConfig

    scale = dict(SCALES[args.scale])
    if args.episodes is not None:
        if args.episodes < 1:
            parser.error(f"--episodes must be >= 1, got {args.episodes}")
        scale.update(episodes=args.episodes, eval_episodes=args.episodes, num_envs=args.episodes)
    if args.seeds is not None:
        if len(set(args.seeds)) != len(args.seeds) or min(args.seeds) < 0:
            parser.error(f"--seeds must be distinct non-negative integers, got {args.seeds}")
        scale.update(seeds=tuple(args.seeds))
    if not 0.0 <= args.strength <= 1.0:
        parser.error(f"--strength must lie in [0, 1], got {args.strength}")
    if args.patience is not None and args.patience < 1:
        parser.error(f"--patience must be >= 1, got {args.patience}")
    scale.update(patience=ExperimentConfig.patience if args.patience is None else args.patience)
    total = 0.0
    for name in names:
        env_kwargs, window, imitator = SETTINGS[name]
        out = args.out / name
        validity = view_validity(env_kwargs, window, scale["horizon"], args.strength)
        if not validity["causal"]["valid"]:
            raise SystemExit(
                f"{name}: the causal view is not a valid π-backdoor set; refusing to run"
            )
        config = ExperimentConfig(
            env="racetrack",
            horizon=scale["horizon"],
            episodes=scale["episodes"],
            eval_episodes=scale["eval_episodes"],
            seeds=scale["seeds"],
            epochs=scale["epochs"],
            patience=scale["patience"],
            strength=args.strength,
            num_envs=scale["num_envs"],
            window=window,
            imitator=imitator,
            distribution=args.distribution,
            certificate=not args.no_certificate,
            save_policies=args.save_policies,
            env_kwargs=env_kwargs,
            logger="none",
            out=out,
            workers=args.workers,
            progress=args.progress,
        )
        results, seconds = run_fresh(config)
        prune_outputs(out, keep=("policies",))
        write_json(out / "views.json", validity)
        summary = headline(results)
        write_run_record(
            out,
            args.scale,
            seconds,
            {
                **scale,
                "env_kwargs": env_kwargs,
                "window": window,
                "imitator": imitator,
                "distribution": args.distribution,
                "strength": args.strength,
                "certificate": not args.no_certificate,
            },
            {"headline": summary, "views": validity},
        )
        total += seconds
        for key, stats in summary.items():
            if "mean" in stats:  # the certificate is a dict of estimates, printed below
                print(f"{name:10s} {key:7s} {stats['mean']:8.2f}  95% CI {stats['ci95']}")
        for key, stats in summary.get("certificate", {}).items():
            print(f"{name:10s} certificate {key:13s} {stats['mean']:8.2f}  95% CI {stats['ci95']}")
        print(
            f"{name}: views valid { ({k: v['valid'] for k, v in validity.items()}) }, "
            f"{seconds:.0f} s"
        )
    print(f"wall time {total:.0f} s")


if __name__ == "__main__":
    main()
