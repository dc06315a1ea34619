"""The MNIST digits experiment: imitation through a surrogate when no π-backdoor set exists.

The imitator sees nothing before acting (``Pa(Π) = ∅``) and ``X <-> S`` is confounded, so no
π-backdoor set exists (Zhang et al. 2020; ``docs/pi-backdoor.md`` §6.3). The data-dependent route:

1. :func:`~cil_torchrl.identify.find_imitation_surrogate` finds the i-surrogate ``{S}`` and
   identifies ``P(s | do(x))`` by the front-door formula through the image ``W``;
2. a digit classifier on ``W`` (logistic regression on MNIST 0/1 images) stands in for the
   mediator's content, and the formula is evaluated on the empirical ``P(x, ŵ, s)`` of the
   expert's data;
3. the imitating policy solves ``Σ_x π(x) P(s | do(x)) = P(s)`` (a linear feasibility problem
   in ``π``; least squares on the simplex, exact when feasible);
4. naive BC copies the expert's marginal ``P(X)``.

Both are evaluated by interventional rollouts and against the exact values implied by the SCM.

References:
    * J. Zhang, D. Kumor and E. Bareinboim. "Causal Imitation Learning with Unobserved Confounders".
      Advances in Neural Information Processing Systems 33 (NeurIPS), 2020.
    * J. Pearl. "Causal Diagrams for Empirical Research". Biometrika 82(4), 1995.
    * the paper, "Gymnasium for Causal Imitation Learning" (see :mod:`cil_torchrl`).
"""

from __future__ import annotations

import inspect
import time
from collections.abc import Callable, Mapping, Sequence
from functools import cache, partial
from pathlib import Path
from typing import Any

import numpy as np
import torch
from scipy import optimize
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from cil_torchrl.envs import MNISTDigitsEnv
from cil_torchrl.envs.mnist_data import load_mnist, mnist_digest
from cil_torchrl.evaluation import Results, build_results, l1_distance, load_results
from cil_torchrl.evaluation.aggregate import aggregate_methods
from cil_torchrl.evaluation.figures import mnist_figures
from cil_torchrl.identify import FrontDoorFormula, find_imitation_surrogate
from cil_torchrl.pipeline.config import EVAL_SEED_OFFSET
from cil_torchrl.pipeline.experiment import cached_seed_results
from cil_torchrl.pipeline.runs import RunCache, RunFolder, config_hash

__all__ = [
    "ConstantPolicy",
    "fit_digit_classifier",
    "solve_surrogate_policy",
    "exact_mnist_values",
    "mnist_run_folder",
    "run_mnist_experiment",
]


class ConstantPolicy(TensorDictModuleBase):
    """An input-free stochastic policy ``π(x)``: samples ``"action"`` from fixed probabilities.

    Args:
        probs: ``π(x)`` for each action value.
        seed: seed of the policy's own sampling stream.

    Examples:
        >>> from tensordict import TensorDict
        >>> policy = ConstantPolicy([0.0, 1.0], seed=0)
        >>> policy(TensorDict({}, batch_size=[3]))["action"]
        tensor([1, 1, 1])
    """

    in_keys: list = []
    out_keys = ["action"]

    def __init__(self, probs: Sequence[float], seed: int = 0) -> None:
        super().__init__()
        probs = torch.as_tensor(probs, dtype=torch.float64)
        if probs.dim() != 1 or (probs < 0).any() or abs(float(probs.sum()) - 1.0) > 1e-6:
            raise ValueError(f"probs must be a probability vector, got {probs.tolist()}")
        self.probs = probs
        self.generator = torch.Generator().manual_seed(seed)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        n = tensordict.batch_size.numel()
        action = torch.multinomial(
            self.probs.expand(max(n, 1), -1), 1, replacement=True, generator=self.generator
        )
        tensordict.set(
            "action", action.reshape(tensordict.batch_size).to(tensordict.device or "cpu")
        )
        return tensordict


def fit_digit_classifier(
    root: str | Path, split: str = "t10k", *, epochs: int = 30, seed: int = 0
) -> torch.nn.Module:
    """Logistic regression on MNIST images of 0 and 1 (the mediator's content ``D`` from ``W``).

    Returns a module mapping images ``[..., 1, 28, 28]`` in ``[0, 1]`` to ``P(D=1)``.
    """
    images, labels = load_mnist(root, split)
    keep = labels <= 1
    x = images[keep].reshape(-1, 784).float() / 255.0
    y = labels[keep].float()
    gen = torch.Generator().manual_seed(seed)
    model = torch.nn.Linear(784, 1)
    with torch.no_grad():
        model.weight.normal_(0, 0.01, generator=gen)
        model.bias.zero_()
    opt = torch.optim.LBFGS(model.parameters(), lr=0.5, max_iter=epochs)

    def closure():
        opt.zero_grad()
        loss = (
            torch.nn.functional.binary_cross_entropy_with_logits(model(x)[:, 0], y)
            + 1e-4 * model.weight.square().sum()
        )
        loss.backward()
        return loss

    opt.step(closure)
    return torch.nn.Sequential(torch.nn.Flatten(-3), model, torch.nn.Sigmoid())


def solve_surrogate_policy(p_s_do_x: torch.Tensor, p_s: torch.Tensor) -> tuple[torch.Tensor, float]:
    """``π`` on the simplex minimising ``‖Σ_x π(x) P(s | do(x)) − P(s)‖²``.

    Two actions: the closed form on the segment (the projection of the unconstrained optimum
    onto ``[0, 1]``, exact). More: :func:`scipy.optimize.minimize` (SLSQP) under
    ``π >= 0, Σ π = 1``, a convex quadratic programme.

    Args:
        p_s_do_x: ``[n_x, n_s]`` with rows ``P(s | do(x))``.
        p_s: ``[n_s]`` the expert's ``P(s)``.

    Returns:
        ``(π, residual)``: the policy and the L1 norm of the remaining mismatch (0 when the
        linear system has a solution on the simplex).

    Examples:
        >>> do = torch.tensor([[0.8, 0.2], [0.3, 0.7], [0.5, 0.5]], dtype=torch.float64)
        >>> pi, residual = solve_surrogate_policy(do, torch.tensor([0.55, 0.45]))
        >>> round(float(pi.sum()), 6), residual < 1e-6
        (1.0, True)
        >>> pi, residual = solve_surrogate_policy(do[:2], torch.tensor([0.9, 0.1]))  # infeasible
        >>> pi.tolist(), round(residual, 6)
        ([1.0, 0.0], 0.2)
    """
    a = p_s_do_x.double().T  # [n_s, n_x]
    b = p_s.double()
    n = a.shape[1]
    if n == 2:  # closed form on the segment
        d = a[:, 1] - a[:, 0]
        q = float(((b - a[:, 0]) @ d) / (d @ d)) if float(d @ d) > 0 else 0.5
        pi = torch.tensor([1 - min(max(q, 0.0), 1.0), min(max(q, 0.0), 1.0)], dtype=torch.float64)
    else:
        pi = torch.from_numpy(_simplex_least_squares(a.numpy(), b.numpy()))
    return pi, float((a @ pi - b).abs().sum())


def _simplex_least_squares(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``argmin ‖a π − b‖²`` over the probability simplex, by SLSQP (convex: the optimum)."""
    n = a.shape[1]
    solution = optimize.minimize(
        lambda pi: float(np.sum((a @ pi - b) ** 2)),
        np.full(n, 1.0 / n),
        jac=lambda pi: 2.0 * a.T @ (a @ pi - b),
        method="SLSQP",
        bounds=[(0.0, 1.0)] * n,
        constraints=[
            {"type": "eq", "fun": lambda pi: np.sum(pi) - 1.0, "jac": lambda pi: np.ones(n)}
        ],
        options={"ftol": 1e-15, "maxiter": 1000},
    )
    pi = np.clip(solution.x, 0.0, None)  # SLSQP may leave -1e-17 on an active bound
    return pi / pi.sum()


def exact_mnist_values(env: MNISTDigitsEnv) -> dict[str, Any]:
    """The values the SCM implies: ``P(S=1 | do(x))``, ``P(S=1)``, the imitating policy, BC's."""
    pu, acc, noise = env.u_prob, env.digit_accuracy, env.surrogate_noise
    p0, p1 = env.expert_probabilities()

    def p_s1_do(x: int) -> float:
        total = 0.0
        for u, p_u in ((0, 1 - pu), (1, pu)):
            for d in (0, 1):
                p_d = acc if d == x else 1 - acc
                total += p_u * p_d * ((1 - noise) if (u ^ d) else noise)
        return total

    do = torch.tensor(
        [[1 - p_s1_do(0), p_s1_do(0)], [1 - p_s1_do(1), p_s1_do(1)]], dtype=torch.float64
    )
    # expert: P(S=1) = Σ_u P(u) Σ_x P(x|u) P(S=1 | u, do(x))
    p_s1 = 0.0
    for u, p_u in ((0, 1 - pu), (1, pu)):
        px1 = p1 if u else p0
        for x, p_x in ((0, 1 - px1), (1, px1)):
            for d in (0, 1):
                p_d = acc if d == x else 1 - acc
                p_s1 += p_u * p_x * p_d * ((1 - noise) if (u ^ d) else noise)
    p_s = torch.tensor([1 - p_s1, p_s1], dtype=torch.float64)
    pi, _ = solve_surrogate_policy(do, p_s)
    p_x1 = (1 - pu) * p0 + pu * p1
    bc_s1 = (1 - p_x1) * float(do[0, 1]) + p_x1 * float(do[1, 1])
    return {
        "p_s1_do_x": [float(do[0, 1]), float(do[1, 1])],
        "p_s1": p_s1,
        "expert_ey": 1 - p_s1,
        "imitating_pi_x1": float(pi[1]),
        "bc_pi_x1": p_x1,
        "bc_ey": 1 - bc_s1,
        "bc_l1_y": 2 * abs(bc_s1 - p_s1),
    }


#: arguments of :func:`run_mnist_experiment` that steer the run, not its settings (not stored)
_RUN_CONTROL = ("force", "cache_dir", "group")
#: settings of :func:`run_mnist_experiment` that change no output (stored, not hashed)
_UNHASHED = ("out", "progress")
#: ... nor one training seed's numbers (the per-seed cache key)
_NOT_PER_SEED = (*_UNHASHED, "logger", "seeds")


def mnist_run_folder(root: str | Path, **settings: Any) -> RunFolder:
    """The :class:`~cil_torchrl.pipeline.runs.RunFolder` of a :func:`run_mnist_experiment` call.

    Args:
        root: the MNIST folder. Its data are hashed, not its path
            (:func:`~cil_torchrl.envs.mnist_data.mnist_digest`): the same files in another
            folder are the same run, other files another.
        **settings: the other arguments of :func:`run_mnist_experiment` (its defaults apply;
            a setting at its default is left out of the hash, see
            :func:`~cil_torchrl.pipeline.runs.config_hash`).

    Examples:
        >>> import os, tempfile
        >>> data, out = os.environ.get("CIL_MNIST_ROOT", "tests/data/mnist"), tempfile.mkdtemp()
        >>> default = mnist_run_folder(data, out=out).hash
        >>> default == mnist_run_folder(data, out=out, seeds=[0, 1, 2, 3, 4]).hash
        True
        >>> default == mnist_run_folder(data, out=out, episodes=10).hash
        False
    """
    signature = inspect.signature(run_mnist_experiment)
    bound = signature.bind(root, **settings)
    bound.apply_defaults()
    config = {k: v for k, v in bound.arguments.items() if k not in _RUN_CONTROL}
    config.pop("root")
    config.update(env="mnist", data=mnist_digest(root, config["split"]), out=str(config["out"]))
    defaults = {
        name: p.default for name, p in signature.parameters.items() if p.default is not p.empty
    }
    return RunFolder(config["out"], config, exclude=_UNHASHED, defaults=defaults)


def run_mnist_experiment(
    root: str | Path,
    *,
    episodes: int = 5000,
    eval_episodes: int = 5000,
    seeds: Sequence[int] = (0, 1, 2, 3, 4),
    strength: float = 1.0,
    out: str | Path = "outputs/mnist",
    split: str = "t10k",
    logger: str = "none",
    progress: bool = True,
    force: bool = False,
    cache_dir: str | Path | None = None,
    group: str | None = None,
) -> dict[str, Any]:
    """Runs the surrogate route against naive BC on MNIST digits; writes ``out/results.json``.

    ``out`` is a :class:`~cil_torchrl.pipeline.runs.RunFolder`, exactly as in
    :func:`~cil_torchrl.pipeline.run_experiment`: outputs renamed into place with
    ``results.json`` last; the same settings into a complete folder are a no-op, other settings
    are refused unless ``force``; each finished training seed is cached, so an interrupted run
    resumes where it stopped; an interrupt marks the dashboard's run failed (exit code 130).

    Args:
        root: folder of the MNIST IDX files.
        episodes: expert episodes per training seed.
        eval_episodes: evaluation episodes per method and training seed.
        seeds: training seeds (intervals are over these).
        strength: ``confounding_strength`` of the env.
        out: output folder.
        split: the MNIST split the images come from.
        logger: ``"wandb"`` (offline), ``"csv"``, ``"tensorboard"`` or ``"none"``.
        progress: progress bars.
        force: clear ``out`` first when it holds a run of other settings.
        cache_dir: where per-seed results are cached (default ``out/cache``).
        group: the wandb group of the run (a sweep's id).

    Raises:
        RunConflictError: ``out`` holds another configuration's run (and not ``force``), or
            files no run wrote.

    Examples:
        >>> import os, tempfile
        >>> r = run_mnist_experiment(
        ...     os.environ.get("CIL_MNIST_ROOT", "tests/data/mnist"),
        ...     episodes=2000,
        ...     eval_episodes=2000,
        ...     seeds=(0,),
        ...     out=tempfile.mkdtemp(),
        ...     progress=False,
        ... )
        >>> r["causal"]["pi_x1"] > 0.95, round(r["exact"]["bc_l1_y"], 4)
        (True, 0.1843)
    """
    start = time.perf_counter()
    settings = {
        "episodes": episodes,
        "eval_episodes": eval_episodes,
        "seeds": seeds,
        "strength": strength,
        "out": out,
        "split": split,
        "logger": logger,
        "progress": progress,
    }
    folder = mnist_run_folder(root, **settings)
    if folder.state() == "complete":  # nothing to do
        return load_results(folder.results_path)
    probe = MNISTDigitsEnv(root, seed=0, split=split, confounding_strength=strength)
    diagram = probe.causal_diagram()
    surrogate = find_imitation_surrogate(diagram, "X", "Y")
    if not surrogate:
        raise ValueError(f"MNIST: no imitation surrogate: {surrogate.reason}")
    exact = exact_mnist_values(probe)
    folder.open(force)
    store = (
        RunCache(Path(out) / "cache", folder.ledger) if cache_dir is None else RunCache(cache_dir)
    )
    classifier = cache(partial(fit_digit_classifier, root, split))  # only if needed
    with folder.dashboard(logger, f"mnist-s{strength:g}", group) as dash:
        seed_runs = cached_seed_results(
            store,
            seeds,
            lambda seed: config_hash(
                {**folder.config, "seed": seed}, _NOT_PER_SEED, folder.defaults
            ),
            lambda seed: _run_seed(
                root, classifier, surrogate, seed, episodes, eval_episodes, split, strength
            ),
            progress=progress,
        )
        estimates = [run["estimate"] for run in seed_runs]
        runs = {name: [run[name] for run in seed_runs] for name in ("expert", "causal", "naive")}
        elapsed = time.perf_counter() - start
        results = _aggregate(settings, surrogate, exact, estimates, runs, elapsed)
        results["config_hash"] = folder.hash
        folder.publish(dash, results, partial(mnist_figures, results=results))
    return results


def _run_seed(
    root: str | Path,
    classifier: Callable[[], torch.nn.Module],
    surrogate,
    seed: int,
    episodes: int,
    eval_episodes: int,
    split: str,
    strength: float,
) -> dict[str, Any]:
    """One training seed: the surrogate estimate from expert data and each method's rewards."""
    env = MNISTDigitsEnv(
        root, batch_size=[episodes], seed=seed, split=split, confounding_strength=strength
    )
    data = env.rollout(1, env.expert_policy())
    x = data.get("action").reshape(-1)
    with torch.no_grad():
        w_hat = (
            (classifier()(data.get(("next", "observed", "W")).reshape(-1, 1, 28, 28)) > 0.5)
            .long()
            .reshape(-1)
        )
    s = data.get(("next", "observed", "S")).reshape(-1)
    joint: dict[tuple, float] = {}
    for key in zip(x.tolist(), w_hat.tolist(), s.tolist(), strict=True):
        joint[key] = joint.get(key, 0.0) + 1.0 / x.numel()
    p_do = surrogate.formula.evaluate(joint)
    p_s_do_x = torch.tensor(
        [[p_do[xv].get(sv, 0.0) for sv in (0, 1)] for xv in (0, 1)], dtype=torch.float64
    )
    p_s = torch.bincount(s, minlength=2).double() / s.numel()
    pi, residual = solve_surrogate_policy(p_s_do_x, p_s)
    pi_bc = torch.bincount(x, minlength=2).double() / x.numel()
    run: dict[str, Any] = {
        "estimate": {
            "seed": seed,
            "p_s1_do_x": p_s_do_x[:, 1].tolist(),
            "p_s1": float(p_s[1]),
            "pi_x1": float(pi[1]),
            "residual": residual,
            "bc_pi_x1": float(pi_bc[1]),
        }
    }
    eval_seed = EVAL_SEED_OFFSET + seed
    for name, policy in (
        ("expert", None),
        ("causal", ConstantPolicy(pi.tolist(), seed)),
        ("naive", ConstantPolicy(pi_bc.tolist(), seed)),
    ):
        env = MNISTDigitsEnv(
            root,
            batch_size=[eval_episodes],
            seed=eval_seed,
            split=split,
            confounding_strength=strength,
        )
        rollout = env.rollout(1, policy or env.expert_policy())
        run[name] = rollout.get(("next", "reward")).reshape(-1)
    return run


def _aggregate(
    settings: Mapping[str, Any],
    surrogate,
    exact: Mapping[str, Any],
    estimates: list[dict[str, Any]],
    runs: Mapping[str, list[torch.Tensor]],
    elapsed: float,
) -> Results:
    """The results through the experiments' one aggregation route
    (:func:`~cil_torchrl.evaluation.aggregate.aggregate_methods`), with the MNIST statistics: each
    method's ``P(Y)``, and each imitator's fitted ``π(X=1)`` and outcome distance to the expert
    (estimated and under the true SCM)."""
    seeds = list(settings["seeds"])
    expert_y = torch.cat(runs["expert"]).mean()
    extra: dict[str, dict[str, Any]] = {}
    for name in runs:
        p_y1 = torch.cat(runs[name]).mean()
        stats: dict[str, Any] = {"y_histogram": [1 - float(p_y1), float(p_y1)]}
        if name != "expert":
            stats["l1"] = l1_distance([1 - float(expert_y), float(expert_y)], stats["y_histogram"])
            key = "pi_x1" if name == "causal" else "bc_pi_x1"
            stats["pi_x1"] = sum(e[key] for e in estimates) / len(estimates)
            # the fitted policy's outcome distribution under the true SCM, against the expert's
            fitted = stats["pi_x1"]
            exact_s1 = (1 - fitted) * exact["p_s1_do_x"][0] + fitted * exact["p_s1_do_x"][1]
            stats["exact_l1_y"] = 2 * abs(exact_s1 - exact["p_s1"])
        extra[name] = stats
    methods, gap = aggregate_methods(runs, extra)
    formula = surrogate.formula
    return build_results(
        env="mnist",
        horizon=1,
        episodes=settings["episodes"],
        eval_episodes=settings["eval_episodes"],
        seeds=seeds,
        eval_seeds=[EVAL_SEED_OFFSET + s for s in seeds],
        strength=settings["strength"],
        identification={
            "route": "surrogate",
            "imitable": False,  # by the π-backdoor criterion: no adjustment set exists
            "surrogate": sorted(surrogate.surrogate),
            "formula": str(formula),
            "formula_kind": "front-door" if isinstance(formula, FrontDoorFormula) else "back-door",
            "reason": surrogate.reason,
        },
        methods=methods,
        gap=gap,
        wall_time_s=elapsed,
        extra={"exact": dict(exact), "estimates": estimates},
    )
