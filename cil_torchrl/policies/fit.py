"""Fitting imitators on expert data: validation split, shuffled minibatches, early stopping.

:func:`fit_bc` and :func:`fit_gan` take a TensorDict of expert steps ``[N]`` (observation, mask,
step count, action — e.g. an :class:`~cil_torchrl.transforms.AdjustmentSetTransform`'s output
flattened to the real steps); :func:`fit_sequence_bc` takes whole episodes ``[E, T]`` in a
step view (:func:`~cil_torchrl.transforms.learner_episodes`) and splits and batches them by
episode. All hold out ``val_fraction`` of the data, iterate over shuffled minibatches by plain
tensor indexing (no ``DataLoader``), keep the parameters of the best validation epoch, and are
deterministic given ``seed`` (the global RNG is forked, never mutated).
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Callable, Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.modules import ProbabilisticActor, set_recurrent_mode
from tqdm.auto import tqdm

from cil_torchrl.policies.gan import gan_action_probs
from cil_torchrl.policies.losses import BehaviourCloningLoss, ConditionalGANLoss
from cil_torchrl.policies.sequence import memory_keys
from cil_torchrl.transforms import VIEW_KEYS, ViewKeys

__all__ = ["FitResult", "fit_bc", "fit_gan", "fit_sequence_bc"]


@dataclasses.dataclass
class FitResult:
    """What a fit did.

    Attributes:
        history: per-epoch metrics: ``"train"`` and ``"val"`` losses (for the GAN: the negative
            log-likelihood of its implied conditional), plus ``"loss_generator"`` /
            ``"loss_discriminator"`` for the GAN.
        best_epoch: the epoch whose parameters were kept (0-based).

    Examples:
        >>> result = FitResult({"train": [0.9, 0.5, 0.6], "val": [1.0, 0.7, 0.8]}, best_epoch=1)
        >>> result.epochs, result.best_val
        (3, 0.7)
    """

    history: dict[str, list[float]]
    best_epoch: int

    @property
    def epochs(self) -> int:
        """Number of epochs run."""
        return len(self.history["train"])

    @property
    def best_val(self) -> float:
        """Validation loss of the kept parameters."""
        return self.history["val"][self.best_epoch]


def _positive_int(name: str, value, allow_none: bool = False) -> None:
    if allow_none and value is None:
        return
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")


def _prepare(
    data: TensorDictBase,
    keys: Sequence[NestedKey],
    val_fraction: float,
    generator: torch.Generator,
    *,
    episodes: bool = False,
):
    """Validated ``(train, val)`` splits of the flat steps (or whole episodes) holding ``keys``."""
    unit = "episodes" if episodes else "steps"
    if not isinstance(data, TensorDictBase):
        raise ValueError(f"data must be a TensorDict of expert {unit}, got {type(data).__name__}")
    missing = [k for k in keys if k not in data.keys(True)]
    if missing:
        raise ValueError(f"data lacks the keys {missing} (needs {list(keys)})")
    if not 0.0 <= val_fraction < 1.0:
        raise ValueError(f"val_fraction must lie in [0, 1), got {val_fraction!r}")
    if episodes and data.batch_dims != 2:
        raise ValueError(
            f"expected expert episodes [E, T], got batch size {tuple(data.batch_size)}"
        )
    data = data.select(*keys) if episodes else data.select(*keys).reshape(-1)
    n = data.batch_size[0]
    n_val = math.ceil(n * val_fraction) if val_fraction > 0 else 0
    if n - n_val < 1:
        raise ValueError(
            f"{n} expert {unit} are too few for a validation fraction of {val_fraction}"
        )
    order = torch.randperm(n, generator=generator)
    return data[order[n_val:]].contiguous(), data[order[:n_val]].contiguous() if n_val else None


_Step = Callable[[TensorDictBase], dict[str, torch.Tensor]]
_Evaluate = Callable[[TensorDictBase], float]


def _check_schedule(epochs: int, batch_size: int, patience: int | None) -> None:
    _positive_int("epochs", epochs)
    _positive_int("batch_size", batch_size)
    _positive_int("patience", patience, allow_none=True)


def _fit(
    modules: nn.Module,
    data: TensorDictBase,
    keys: Sequence[NestedKey],
    build: Callable[[], tuple[_Step, _Evaluate]],
    *,
    seed: int,
    val_fraction: float,
    episodes: bool = False,
    **schedule,
) -> FitResult:
    """Splits ``data`` and runs :func:`_train` with the ``(step, evaluate)`` pair ``build`` makes
    (its optimisers), all under a forked global RNG seeded with ``seed``.

    ``schedule`` holds :func:`_train`'s ``epochs``, ``batch_size``, ``patience``, ``desc`` and
    ``progress``.
    """
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        generator = torch.Generator().manual_seed(seed)
        train, val = _prepare(data, keys, val_fraction, generator, episodes=episodes)
        step, evaluate = build()
        return _train(modules, step, evaluate, train, val, generator=generator, **schedule)


def _adam_on(
    loss_of: Callable[[TensorDictBase], torch.Tensor], parameters, lr: float
) -> tuple[_Step, _Evaluate]:
    """One Adam optimiser minimising ``loss_of`` (reported as ``"train"``), which also scores a
    split.

    Adam keeps torch's default implementation (the for-loop one on the CPU; CUDA picks
    ``foreach`` itself): ``benchmarks/bench_fit.py`` found ``foreach=True`` bit-identical but
    not reliably faster on the CPU, and ``fused=True`` 2.4x faster per optimiser step but not
    bit-identical (1e-7 after two epochs), for ~10 % of an epoch's time.
    """
    optimiser = torch.optim.Adam(parameters, lr=lr)

    def step(batch: TensorDictBase) -> dict[str, torch.Tensor]:
        loss = loss_of(batch)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        return {"train": loss.detach()}

    def evaluate(split: TensorDictBase) -> float:
        return float(loss_of(split))

    return step, evaluate


def _train(
    modules: nn.Module,
    step: _Step,
    evaluate: _Evaluate,
    train: TensorDictBase,
    val: TensorDictBase | None,
    *,
    epochs: int,
    batch_size: int,
    patience: int | None,
    generator: torch.Generator,
    desc: str,
    progress: bool,
) -> FitResult:
    """The shared epoch loop: ``step`` updates on a minibatch and returns its metrics.

    ``evaluate`` scores a split (lower is better); the best validation epoch's state of
    ``modules`` is restored at the end.
    """
    history: dict[str, list[float]] = {"train": [], "val": []}
    best, best_epoch, best_state, stale = math.inf, 0, copy.deepcopy(modules.state_dict()), 0
    n = train.batch_size[0]
    bar = tqdm(range(epochs), desc=desc, unit="epoch", disable=not progress, leave=False)
    for epoch in bar:
        sums: dict[str, float] = {}
        for idx in torch.randperm(n, generator=generator).split(batch_size):
            for key, value in step(train[idx]).items():
                sums[key] = sums.get(key, 0.0) + float(value) * idx.numel()
        for key, value in sums.items():
            history.setdefault(key, []).append(value / n)
        with torch.no_grad():
            if "train" not in sums:  # the steps report other metrics: score the train split
                history["train"].append(evaluate(train))
            history["val"].append(evaluate(val) if val is not None else history["train"][-1])
        bar.set_postfix(train=f"{history['train'][-1]:.4f}", val=f"{history['val'][-1]:.4f}")
        if history["val"][-1] < best - 1e-6:
            best, best_epoch, best_state, stale = (
                history["val"][-1],
                epoch,
                copy.deepcopy(modules.state_dict()),
                0,
            )
        else:
            stale += 1
            if patience is not None and stale >= patience:
                break
    bar.close()
    modules.load_state_dict(best_state)
    return FitResult(history, best_epoch)


def fit_bc(
    actor: ProbabilisticActor,
    data: TensorDictBase,
    *,
    epochs: int = 100,
    batch_size: int = 256,
    lr: float = 1e-3,
    val_fraction: float = 0.1,
    patience: int | None = 10,
    seed: int = 0,
    progress: bool = True,
    loss_function: str = "nll",
    keys: ViewKeys = VIEW_KEYS,
) -> FitResult:
    """Fits a BC actor by minimising :class:`BehaviourCloningLoss` with Adam.

    Args:
        actor: e.g. from :func:`~cil_torchrl.policies.make_bc_actor`; trained in place (the
            best validation epoch's parameters are loaded at the end).
        data: expert steps ``[N]`` (or any batch shape, flattened) with the actor's inputs and
            the expert action.
        epochs: maximum number of epochs.
        batch_size: minibatch size.
        lr: Adam learning rate.
        val_fraction: share of steps held out for early stopping (0: select on train loss).
        patience: epochs without validation improvement before stopping (``None``: never).
        seed: seeds the split, the shuffling and any sampling.
        progress: show a tqdm bar.
        loss_function: ``"nll"`` or ``"mse"`` (see :class:`BehaviourCloningLoss`).
        keys: the view's keys (``transform.keys``); the expert action is ``keys.action``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from cil_torchrl.variables import Variable
        >>> from cil_torchrl.policies import make_bc_actor
        >>> x = torch.randint(0, 2, (200,))
        >>> data = TensorDict(
        ...     {
        ...         "observation": torch.nn.functional.one_hot(x, 2).float(),
        ...         "observation_mask": torch.ones(200, 2, dtype=torch.bool),
        ...         "step_count": torch.zeros(200, 1, dtype=torch.int64),
        ...         "action": x,
        ...     },
        ...     [200],
        ... )
        >>> actor = make_bc_actor(
        ...     2, Variable("X", "discrete", observed=True, n=2), horizon=1, hidden=(16,)
        ... )
        >>> result = fit_bc(actor, data, epochs=30, batch_size=32, lr=1e-2, progress=False)
        >>> result.best_val < 0.1
        True
    """
    _check_schedule(epochs, batch_size, patience)
    loss_module = BehaviourCloningLoss(actor, loss_function=loss_function)
    loss_module.set_keys(action=keys.action)
    return _fit(
        actor,
        data,
        loss_module.in_keys,
        lambda: _adam_on(lambda b: loss_module(b)["loss_bc"], loss_module.parameters(), lr),
        seed=seed,
        val_fraction=val_fraction,
        epochs=epochs,
        batch_size=batch_size,
        patience=patience,
        desc="fit_bc",
        progress=progress,
    )


def fit_sequence_bc(
    actor: ProbabilisticActor,
    episodes: TensorDictBase,
    *,
    epochs: int = 100,
    batch_size: int = 16,
    lr: float = 1e-3,
    val_fraction: float = 0.1,
    patience: int | None = 10,
    seed: int = 0,
    progress: bool = True,
    keys: ViewKeys = VIEW_KEYS,
) -> FitResult:
    """Fits a sequence BC actor on whole episodes, in recurrent mode, by masked NLL with Adam.

    Minibatches are whole episodes ``[batch_size, T]``; the recurrent modules run over the time
    dim (restarting at ``keys.is_init``) and the loss is :class:`BehaviourCloningLoss`'s
    per-step NLL averaged over the steps marked by ``keys.episode_mask`` (padding after an episode's
    end never counts). Per-epoch ``"train"`` is the mean of the minibatch losses weighted by
    their number of episodes; ``"val"`` is the exact step-average on the held-out episodes.

    Args:
        actor: e.g. from :func:`~cil_torchrl.policies.make_sequence_actor`; trained in place.
        episodes: ``[E, T]`` in a step view (:func:`~cil_torchrl.transforms.learner_episodes`):
            the actor's inputs, ``keys.is_init``, the expert action and ``keys.episode_mask``.
        epochs, lr, val_fraction, patience, seed, progress, keys: as in :func:`fit_bc`
            (the validation split holds out whole episodes).
        batch_size: episodes per minibatch.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from cil_torchrl.variables import Variable
        >>> from cil_torchrl.policies import make_sequence_actor
        >>> z = torch.randint(0, 2, (64, 5))
        >>> episodes = TensorDict(
        ...     {
        ...         "observation": torch.nn.functional.one_hot(z, 2).float(),
        ...         "observation_mask": torch.ones(64, 5, 2, dtype=torch.bool),
        ...         "step_count": torch.arange(5).expand(64, 5).unsqueeze(-1),
        ...         "is_init": (torch.arange(5) == 0).expand(64, 5).unsqueeze(-1),
        ...         "action": z,
        ...         ("collector", "mask"): torch.ones(64, 5, dtype=torch.bool),
        ...     },
        ...     [64, 5],
        ... )
        >>> actor = make_sequence_actor(
        ...     2, Variable("X", "discrete", observed=True, n=2), horizon=5, recurrent_size=16
        ... )
        >>> result = fit_sequence_bc(
        ...     actor, episodes, epochs=40, batch_size=8, lr=1e-2, progress=False
        ... )
        >>> result.best_val < 0.1
        True
    """
    _check_schedule(epochs, batch_size, patience)
    loss_module = BehaviourCloningLoss(actor, reduction="none")
    loss_module.set_keys(action=keys.action)
    # recurrent states (contexts) start empty at each episode start: never read from the data
    states = memory_keys(actor)
    needed = sorted({*loss_module.in_keys, keys.is_init, keys.episode_mask} - states, key=str)

    def masked_loss(batch: TensorDictBase) -> torch.Tensor:
        with set_recurrent_mode(True):
            loss = loss_module(batch)["loss_bc"]
        mask = batch.get(keys.episode_mask).to(loss.dtype)
        return (loss * mask).sum() / mask.sum().clamp_min(1.0)

    return _fit(
        actor,
        episodes,
        needed,
        lambda: _adam_on(masked_loss, loss_module.parameters(), lr),
        seed=seed,
        val_fraction=val_fraction,
        episodes=True,
        epochs=epochs,
        batch_size=batch_size,
        patience=patience,
        desc="fit_sequence_bc",
        progress=progress,
    )


def fit_gan(
    actor: ProbabilisticActor,
    discriminator: nn.Module,
    data: TensorDictBase,
    *,
    epochs: int = 60,
    batch_size: int = 64,
    lr: float = 1e-4,
    betas: tuple[float, float] = (0.5, 0.999),
    val_fraction: float = 0.1,
    patience: int | None = None,
    seed: int = 0,
    progress: bool = True,
    tau: float = 1.0,
    straight_through: bool = True,
    val_samples: int = 32,
    keys: ViewKeys = VIEW_KEYS,
) -> FitResult:
    """Fits a conditional GAN (simultaneous Adam updates of generator and discriminator).

    Model selection uses the negative log-likelihood of the generator's implied conditional
    (:func:`~cil_torchrl.policies.gan_action_probs` with ``val_samples`` noise draws): GAN
    losses say little about fit quality. Defaults follow the reference (60 epochs,
    ``Adam(1e-4, betas=(0.5, 0.999))``) and never stop early (``patience=None``).

    Args:
        actor: the GAN imitator (:func:`~cil_torchrl.policies.make_gan_actor`), trained in place.
        discriminator: its discriminator (:func:`~cil_torchrl.policies.make_gan_discriminator`).
        data: expert steps with the actor's inputs and the expert action.
        epochs, batch_size, lr, betas, val_fraction, patience, seed, progress: as in :func:`fit_bc`.
        tau, straight_through: see :class:`ConditionalGANLoss`.
        val_samples: noise draws per step for the implied conditional.
        keys: the view's keys (``transform.keys``); the expert action is ``keys.action``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from cil_torchrl.variables import Variable
        >>> from cil_torchrl.policies import make_gan_discriminator, make_gan_actor
        >>> x_var = Variable("X", "discrete", observed=True, n=2)
        >>> x = torch.randint(0, 2, (100,))
        >>> data = TensorDict(
        ...     {
        ...         "observation": torch.nn.functional.one_hot(x, 2).float(),
        ...         "observation_mask": torch.ones(100, 2, dtype=torch.bool),
        ...         "action": x,
        ...     },
        ...     [100],
        ... )
        >>> result = fit_gan(
        ...     make_gan_actor(2, x_var),
        ...     make_gan_discriminator(2, x_var),
        ...     data,
        ...     epochs=2,
        ...     progress=False,
        ... )
        >>> sorted(result.history)
        ['loss_discriminator', 'loss_generator', 'train', 'val']
    """
    _check_schedule(epochs, batch_size, patience)
    _positive_int("val_samples", val_samples)
    loss_module = ConditionalGANLoss(
        actor, discriminator, tau=tau, straight_through=straight_through
    )
    loss_module.set_keys(action=keys.action)

    def build() -> tuple[_Step, _Evaluate]:
        opt_g = torch.optim.Adam(
            loss_module.generator_actor_params.values(True, True), lr=lr, betas=betas
        )
        opt_d = torch.optim.Adam(
            loss_module.discriminator_network_params.values(True, True), lr=lr, betas=betas
        )

        def step(batch: TensorDictBase) -> dict[str, torch.Tensor]:
            losses = loss_module(batch)
            opt_g.zero_grad()
            opt_d.zero_grad()
            (losses["loss_generator"] + losses["loss_discriminator"]).backward()
            opt_g.step()
            opt_d.step()
            return {k: v.detach() for k, v in losses.items()}

        def evaluate(split: TensorDictBase) -> float:
            probs = gan_action_probs(actor, split, samples=val_samples)
            picked = probs.gather(-1, split.get(keys.action).long().unsqueeze(-1)).squeeze(-1)
            return float(-picked.clamp_min(1e-8).log().mean())

        return step, evaluate

    return _fit(
        nn.ModuleList([actor, discriminator]),
        data,
        loss_module.in_keys,
        build,
        seed=seed,
        val_fraction=val_fraction,
        epochs=epochs,
        batch_size=batch_size,
        patience=patience,
        desc="fit_gan",
        progress=progress,
    )
