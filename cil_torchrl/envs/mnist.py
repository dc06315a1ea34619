"""The MNIST digits environment: single-step imitation with a front-door surrogate.

The experiment of Zhang, Kumor & Bareinboim (2020), Fig. 1 of the CausalGym paper, with the
constants of CausalGym's ``MNISTSCM``. The SCM, in the order its mechanisms run:

============  ===========================================================  ==========
node          mechanism                                                     seen by
============  ===========================================================  ==========
``U``         ``U ~ Bern(u_prob = 0.9)``                                    latent
``X``         expert: ``X = U`` with probability ``expert_accuracy = 0.9``  observed
``D``         digit: ``D = X`` with probability ``digit_accuracy = 0.9``    latent
``W``         an MNIST image of digit ``D``, uniform among those images     observed
``S``         ``S = U xor label(W)``, flipped w.p. ``surrogate_noise=0.1``  observed
``Y``         reward ``Y = 1 - S``                                          latent
============  ===========================================================  ==========

``U`` and the expert's action are drawn at reset; ``D``, ``W``, ``S`` and ``Y`` depend on the
action actually taken, so they are drawn in the step (an imitator's action changes them exactly
as the expert's would). The imitator sees nothing before acting (``Pa(Π) = ∅``): at step 0 the
post-action nodes ``D``, ``W``, ``S`` hold zeros (not yet realised) and only ``"next"`` carries
their values.

Causal diagram. ``S`` reads the digit shown in ``W`` (each MNIST image has exactly one label,
so ``label(W) = D``); the diagram is therefore ``U -> X``, ``U -> S``, ``X -> D -> W -> S -> Y``
with ``U`` and ``D`` explicit latent nodes (and ``Y`` the latent outcome). Its latent projection
is the paper's ``X -> W -> S -> Y``, ``X <-> S``: no π-backdoor set exists (``X <-> S -> Y`` is
open and the imitator observes nothing before ``X``), ``{S}`` is an imitation surrogate and
``P(s | do(x))`` is identified by the front-door formula through ``W``.

Exact values under the defaults (``confounding_strength = 1``): ``P(X=1) = 0.82``,
``P(S=1) = 0.244``, ``E[Y] = 0.756``, ``E[Y | do(X=1)] = 0.756``, ``E[Y | do(X=0)] = 0.244``;
behavioural cloning of the marginal ``P(X=1) = 0.82`` reaches ``E[Y] = 0.664``.

References:
    * J. Zhang, D. Kumor and E. Bareinboim. "Causal Imitation Learning with Unobserved Confounders".
      Advances in Neural Information Processing Systems 33 (NeurIPS), 2020.
    * the paper, "Gymnasium for Causal Imitation Learning" (see :mod:`cil_torchrl`).
"""

from __future__ import annotations

import functools
import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from cil_torchrl.envs.common import ConfoundedEnv, Variable, binary
from cil_torchrl.envs.mnist_data import MNIST_SPLITS, load_mnist, mnist_files

if TYPE_CHECKING:  # envs import identify lazily, when a diagram is asked for
    from cil_torchrl.identify import CausalDiagram

__all__ = ["MNISTDigitsEnv"]

#: environment variable naming the default MNIST folder
MNIST_ROOT_ENV = "CIL_MNIST_ROOT"


@functools.lru_cache(maxsize=4)
def _digit_images(root: str, split: str) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The images of 0s and 1s of a split: ``uint8 (M, 1, 28, 28)``, their labels ``(M,)`` and a
    ``(2, max_count)`` index table (row ``d`` lists the images of digit ``d``, padded with -1)."""
    images, labels = load_mnist(root, split)
    keep = labels <= 1
    images, labels = images[keep].unsqueeze(1).contiguous(), labels[keep]
    by_digit = [torch.nonzero(labels == d).squeeze(1) for d in (0, 1)]
    if any(rows.numel() == 0 for rows in by_digit):
        raise ValueError(f"MNIST {split} split under {root} holds no images of digit 0 or 1")
    table = torch.full((2, max(r.numel() for r in by_digit)), -1, dtype=torch.int64)
    for d, rows in enumerate(by_digit):
        table[d, : rows.numel()] = rows
    return images, labels, table


class MNISTDigitsEnv(ConfoundedEnv):
    """Single-step MNIST digits SCM (horizon 1, discrete action ``X`` in ``{0, 1}``).

    Args:
        root: folder with the MNIST IDX files (``t10k-images-idx3-ubyte.gz`` ...); defaults to
            the ``CIL_MNIST_ROOT`` environment variable.
        batch_size: ``()`` or ``(N,)`` independent environments.
        seed: seed of the SCM stream (``None``: drawn from torch's global RNG).
        split: ``"t10k"`` (default, shipped with the repository), ``"train"`` (the reference
            samples training images), or ``"auto"`` (``train`` when its files exist, else ``t10k``).
        confounding_strength: in ``[0, 1]``. The expert's rule becomes
            ``P(X=1 | U=u) = s * p_u + (1 - s) * p``, where ``p_u`` is the fully confounded rule
            and ``p = P(X=1)`` its marginal, so ``P(X=1)`` stays ``0.82`` while the ``U``–``X``
            dependence fades: ``s = 0`` makes ``X`` independent of ``U`` (no confounding bias;
            the diagram keeps ``U -> X`` as a structural, then inactive, edge).
        preset: ``"paper"``, the reference parameterisation (its only preset so far).
        u_prob: ``P(U=1)``.
        expert_accuracy: ``P(X=U)`` under ``confounding_strength=1``.
        digit_accuracy: ``P(D=X)``.
        surrogate_noise: probability that ``S`` flips ``U xor D``.
        device: where tensors live.

    Examples:
        >>> import os
        >>> from cil_torchrl.envs import MNISTDigitsEnv
        >>> env = MNISTDigitsEnv(
        ...     os.environ.get("CIL_MNIST_ROOT", "tests/data/mnist"), batch_size=(4,), seed=0
        ... )
        >>> td = env.rollout(1, env.expert_policy())
        >>> td["next", "observed", "W"].shape
        torch.Size([4, 1, 1, 28, 28])
        >>> bool((td["next", "reward"] == 1 - td["next", "observed", "S"].unsqueeze(-1)).all())
        True
    """

    variables = (
        binary("U", observed=False, description="confounder of X and S"),
        binary("D", observed=False, description="digit shown in W (X -> D -> W)"),
        Variable(
            "W",
            "continuous",
            observed=True,
            shape=(1, 28, 28),
            low=0.0,
            high=1.0,
            description="MNIST image of digit D",
        ),
        binary("S", observed=True, description="surrogate of the reward, Y = 1 - S"),
    )
    action = binary("X", observed=True, description="the expert's label")

    def __init__(
        self,
        root: str | os.PathLike | None = None,
        *,
        batch_size: tuple[int, ...] | torch.Size = (),
        seed: int | None = None,
        split: str = "t10k",
        confounding_strength: float = 1.0,
        preset: str = "paper",
        u_prob: float = 0.9,
        expert_accuracy: float = 0.9,
        digit_accuracy: float = 0.9,
        surrogate_noise: float = 0.1,
        device: torch.device | str | None = "cpu",
    ) -> None:
        for name, value in (
            ("u_prob", u_prob),
            ("expert_accuracy", expert_accuracy),
            ("digit_accuracy", digit_accuracy),
            ("surrogate_noise", surrogate_noise),
        ):
            if not 0.0 <= float(value) <= 1.0:  # also rejects NaN
                raise ValueError(f"{name} must be a probability in [0, 1], got {value!r}")
        self.root, self.split = self._resolve_data(root, split)
        self.u_prob = float(u_prob)
        self.expert_accuracy = float(expert_accuracy)
        self.digit_accuracy = float(digit_accuracy)
        self.surrogate_noise = float(surrogate_noise)
        self._init_env(1, batch_size, seed, device, confounding_strength, preset)
        images, labels, table = _digit_images(str(self.root), self.split)
        self._images = images.to(self.device)
        self._labels = labels.to(self.device)
        self._by_digit = table.to(self.device)
        self._counts = (table >= 0).sum(1).to(self.device)
        zeros = torch.zeros(self.batch_size, dtype=torch.int64, device=self.device)
        self._state = {name: zeros.clone() for name in ("U", "X", "D", "S", "image")}
        self._state["image"] -= 1  # -1: no image drawn yet (before the action)

    # ------------------------------------------------------------------ set-up
    @staticmethod
    def _resolve_data(root: str | os.PathLike | None, split: str) -> tuple[Path, str]:
        if root is None:
            root = os.environ.get(MNIST_ROOT_ENV)
            if root is None:
                raise FileNotFoundError(
                    "MNISTDigitsEnv needs the MNIST IDX files: pass root=<folder> or set "
                    f"${MNIST_ROOT_ENV}"
                )
        root = Path(root).expanduser()
        if split == "auto":
            try:
                mnist_files(root, "train")
                split = "train"
            except FileNotFoundError:
                split = "t10k"
        elif split not in MNIST_SPLITS:
            raise ValueError(f"unknown MNIST split {split!r}; choose 'train', 't10k' or 'auto'")
        return root.resolve(), split

    @property
    def is_single_step(self) -> bool:
        return True

    def expert_probabilities(self) -> tuple[float, float]:
        """``(P(X=1 | U=0), P(X=1 | U=1))`` of the expert under the current confounding strength."""
        p0, p1 = 1.0 - self.expert_accuracy, self.expert_accuracy
        marginal = self.u_prob * p1 + (1.0 - self.u_prob) * p0
        s = self.confounding_strength
        return s * p0 + (1 - s) * marginal, s * p1 + (1 - s) * marginal

    # ------------------------------------------------------------------ diagram
    def causal_diagram(self, horizon: int | None = None) -> CausalDiagram:
        """``U -> X``, ``U -> S``, ``X -> D -> W -> S -> Y``; ``U``, ``D``, ``Y`` latent.

        Its latent projection is ``X -> W -> S -> Y``, ``X <-> S`` (paper Fig. 1).
        """
        if horizon not in (None, 1):
            raise ValueError(
                f"MNISTDigitsEnv is single-step: horizon must be None or 1, got {horizon!r}"
            )
        from cil_torchrl.identify import CausalDiagram

        return CausalDiagram(
            directed=[("U", "X"), ("U", "S"), ("X", "D"), ("D", "W"), ("W", "S"), ("S", "Y")],
            latent=["U", "D", "Y"],
        )

    # ------------------------------------------------------------------ SCM
    def _bernoulli(self, p: torch.Tensor | float) -> torch.Tensor:
        u = torch.rand(self.batch_size, generator=self.generator, device=self.device)
        return u < p

    def _values(self) -> dict[str, torch.Tensor]:
        image = self._state["image"]
        drawn = image >= 0
        w = self._images[image.clamp_min(0)].to(torch.float32).div_(255.0)
        w = w * drawn.reshape(*self.batch_size, 1, 1, 1)
        return {
            "U": self._state["U"].clone(),
            "D": self._state["D"].clone(),
            "W": w,
            "S": self._state["S"].clone(),
            "expert_action": self._state["X"].clone(),
        }

    def _scm_reset(self, mask: torch.Tensor) -> dict[str, torch.Tensor]:
        p0, p1 = self.expert_probabilities()
        u = self._bernoulli(self.u_prob).long()
        x = self._bernoulli(torch.where(u.bool(), p1, p0)).long()
        st = self._state
        st["U"] = torch.where(mask, u, st["U"])
        st["X"] = torch.where(mask, x, st["X"])
        st["D"] = torch.where(mask, 0, st["D"])
        st["image"] = torch.where(mask, -1, st["image"])
        st["S"] = torch.where(mask, 0, st["S"])
        return self._values()

    def _scm_step(
        self, action: torch.Tensor
    ) -> tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor]:
        st = self._state
        d = torch.where(self._bernoulli(self.digit_accuracy), action, 1 - action)
        k = (
            torch.rand(self.batch_size, generator=self.generator, device=self.device)
            * self._counts[d]
        ).long()
        image = self._by_digit[d, torch.minimum(k, self._counts[d] - 1)]
        shown = self._labels[image]  # S reads the digit shown in W (equal to D by construction)
        s = (st["U"] ^ shown) ^ self._bernoulli(self.surrogate_noise).long()
        st["D"], st["image"], st["S"] = d, image, s
        reward = (1 - s).to(torch.float32)
        terminated = torch.ones(self.batch_size, dtype=torch.bool, device=self.device)
        return self._values(), reward, terminated

    # ------------------------------------------------------------------ rendering
    def render(self, scale: int = 4, max_tiles: int = 16) -> np.ndarray:
        """The current image(s) ``W`` as an ``rgb_array`` (``uint8``, ``(H, W, 3)``).

        The first ``max_tiles`` environments of a batch are tiled in one row. A bar under each
        image shows the action ``X`` (left half) and the surrogate ``S`` (right half), white
        for 1 and black for 0; a tile is grey before the action. Reads the env state only, so
        the SCM stream is untouched.
        """
        for name, value in (("scale", scale), ("max_tiles", max_tiles)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        image = self._state["image"].reshape(-1)[:max_tiles].cpu()
        x = self._state["X"].reshape(-1)[:max_tiles].cpu()
        s = self._state["S"].reshape(-1)[:max_tiles].cpu()
        tiles = []
        for i in range(image.numel()):
            tile = torch.full((28 + 6, 28), 0.5)
            if image[i] >= 0:
                tile[:28] = self._images[image[i], 0].cpu().float() / 255.0
                tile[29:, :14] = float(x[i])
                tile[29:, 14:] = float(s[i])
            tiles.append(torch.nn.functional.pad(tile, (1, 1, 1, 1), value=0.25))
        frame = torch.cat(tiles, dim=1).repeat_interleave(scale, 0).repeat_interleave(scale, 1)
        return (frame.unsqueeze(-1).expand(-1, -1, 3) * 255).round().to(torch.uint8).numpy()
