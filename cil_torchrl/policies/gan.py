"""A conditional GAN imitator for single-step ``P(X | Z)`` with a discrete action.

The generator maps ``(z, noise)`` to action logits; a hard sample of
``Categorical(logits = G(z, noise))`` with fresh noise is the imitator's action, so the fitted
conditional is ``P(x | z) = E_noise[softmax(G(z, noise))[x]]`` (:func:`gan_action_probs`). The
discriminator scores ``(z, action vector)``. Training (:class:`ConditionalGANLoss`) feeds it
one-hot expert actions and Gumbel-softmax generator samples; by default the samples are
straight-through *hard* one-hots, so the discriminator cannot tell fake from real by their
softness (a weakness of the reference, which fed it soft vectors). Defaults follow the
reference: hidden width 32, 3 noise dimensions, Adam(1e-4, betas=(0.5, 0.999)), 60 epochs.

For a discrete action the same conditional can be fitted directly by cross-entropy
(:func:`~cil_torchrl.policies.make_bc_actor`); the GAN exists to reproduce the paper's
single-step experiments and for comparison.

References:
    * M. Mirza and S. Osindero. "Conditional Generative Adversarial Nets". arXiv:1411.1784, 2014.
    * E. Jang, S. Gu and B. Poole. "Categorical Reparameterization with Gumbel-Softmax".
      International Conference on Learning Representations (ICLR), 2017.
    * the paper, "Gymnasium for Causal Imitation Learning" (see :mod:`cil_torchrl`).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import InteractionType, TensorDictModule, set_interaction_type
from tensordict.nn.probabilistic import interaction_type
from tensordict.utils import NestedKey
from torch import nn
from torchrl.modules import MLP, ProbabilisticActor

from cil_torchrl.policies.networks import check_sizes, masked_input
from cil_torchrl.transforms import VIEW_KEYS, ViewKeys
from cil_torchrl.variables import Variable

__all__ = [
    "ConditionalGenerator",
    "GANDiscriminator",
    "make_gan_actor",
    "make_gan_discriminator",
    "gan_action_probs",
]

#: what the GAN's networks read (single step: no step counter)

_DETERMINISTIC = (
    InteractionType.DETERMINISTIC,
    InteractionType.MODE,
    InteractionType.MEAN,
    InteractionType.MEDIAN,
)


def _check_discrete(action: Variable) -> None:
    if not isinstance(action, Variable) or action.kind != "discrete" or action.shape != ():
        raise ValueError(
            f"the conditional GAN needs a scalar discrete action Variable, got {action!r}"
        )


class ConditionalGenerator(nn.Module):
    """``(observation [..., F], mask [..., F]) -> logits [..., n]`` with internal Gaussian noise.

    The noise is redrawn on every call; under a deterministic interaction type (or with
    ``deterministic=True`` and no context) it is zero, so the mode is ``argmax G(z, 0)``.

    Args:
        observation_size: ``F``.
        n_actions: number of action categories.
        hidden: width of the two hidden layers.
        noise_dim: dimension of the noise input.
        deterministic: use zero noise when no interaction type is set.

    Examples:
        >>> import torch
        >>> g = ConditionalGenerator(4, 3)
        >>> g(torch.zeros(2, 4), torch.ones(2, 4, dtype=torch.bool)).shape
        torch.Size([2, 3])
    """

    def __init__(
        self,
        observation_size: int,
        n_actions: int,
        *,
        hidden: int = 32,
        noise_dim: int = 3,
        deterministic: bool = False,
    ) -> None:
        super().__init__()
        if isinstance(noise_dim, bool) or not isinstance(noise_dim, int) or noise_dim < 1:
            raise ValueError(f"noise_dim must be an integer >= 1, got {noise_dim!r}")
        self.observation_size, self.noise_dim, self.deterministic = (
            observation_size,
            noise_dim,
            deterministic,
        )
        in_features = (2 * observation_size if observation_size else 1) + noise_dim
        self.net = MLP(
            in_features=in_features,
            out_features=n_actions,
            num_cells=[hidden, hidden],
            activation_class=nn.ReLU,
        )

    def forward(self, observation: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        check_sizes(observation, mask, self.observation_size)
        x = masked_input(observation, mask)
        mode = interaction_type()
        zero = mode in _DETERMINISTIC if mode is not None else self.deterministic
        shape = (*x.shape[:-1], self.noise_dim)
        noise = x.new_zeros(shape) if zero else torch.randn(shape, dtype=x.dtype, device=x.device)
        return self.net(torch.cat([x, noise], -1))


class GANDiscriminator(nn.Module):
    """``(observation, mask, action vector [..., n]) -> logit [..., 1]`` (real vs generated).

    Examples:
        >>> import torch
        >>> d = GANDiscriminator(4, 3)
        >>> d(torch.zeros(2, 4), torch.ones(2, 4, dtype=torch.bool), torch.eye(3)[:2]).shape
        torch.Size([2, 1])
    """

    def __init__(self, observation_size: int, n_actions: int, *, hidden: int = 32) -> None:
        super().__init__()
        self.observation_size, self.n_actions = observation_size, n_actions
        in_features = (2 * observation_size if observation_size else 1) + n_actions
        self.net = MLP(
            in_features=in_features,
            out_features=1,
            num_cells=[hidden, hidden],
            activation_class=nn.LeakyReLU,
            activation_kwargs={"negative_slope": 0.2},
        )

    def forward(
        self, observation: torch.Tensor, mask: torch.Tensor, action_value: torch.Tensor
    ) -> torch.Tensor:
        check_sizes(observation, mask, self.observation_size)
        if action_value.shape != (*observation.shape[:-1], self.n_actions):
            raise ValueError(
                f"action vector must have shape [..., {self.n_actions}], got "
                f"{tuple(action_value.shape)}"
            )
        return self.net(
            torch.cat([masked_input(observation, mask), action_value.to(observation.dtype)], -1)
        )


def make_gan_actor(
    observation_size: int,
    action: Variable,
    *,
    hidden: int = 32,
    noise_dim: int = 3,
    deterministic: bool = False,
    keys: ViewKeys = VIEW_KEYS,
) -> ProbabilisticActor:
    """The GAN imitator: a ``ProbabilisticActor`` sampling ``Categorical(G(z, noise))``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from cil_torchrl.variables import Variable
        >>> actor = make_gan_actor(4, Variable("X", "discrete", observed=True, n=3))
        >>> td = TensorDict(
        ...     {
        ...         "observation": torch.zeros(5, 4),
        ...         "observation_mask": torch.ones(5, 4, dtype=torch.bool),
        ...     },
        ...     [5],
        ... )
        >>> actor(td)["action"].shape
        torch.Size([5])
    """
    _check_discrete(action)
    generator = ConditionalGenerator(
        observation_size, action.n, hidden=hidden, noise_dim=noise_dim, deterministic=deterministic
    )
    return ProbabilisticActor(
        TensorDictModule(generator, in_keys=[keys.observation, keys.mask], out_keys=["logits"]),
        in_keys=["logits"],
        out_keys=[keys.action],
        spec=action.spec(torch.Size([])),
        distribution_class=torch.distributions.Categorical,
        default_interaction_type=InteractionType.DETERMINISTIC
        if deterministic
        else InteractionType.RANDOM,
    )


def make_gan_discriminator(
    observation_size: int,
    action: Variable,
    *,
    hidden: int = 32,
    keys: ViewKeys = VIEW_KEYS,
    action_value_key: NestedKey = "action_value",
    out_key: NestedKey = "d_logits",
) -> TensorDictModule:
    """The discriminator as a ``TensorDictModule`` reading ``(*in_keys, action_value_key)``.

    Examples:
        >>> from cil_torchrl.variables import Variable
        >>> make_gan_discriminator(4, Variable("X", "discrete", observed=True, n=3)).out_keys
        ['d_logits']
    """
    _check_discrete(action)
    return TensorDictModule(
        GANDiscriminator(observation_size, action.n, hidden=hidden),
        in_keys=[keys.observation, keys.mask, action_value_key],
        out_keys=[out_key],
    )


@torch.no_grad()
def gan_action_probs(
    actor: ProbabilisticActor, tensordict: TensorDictBase, samples: int = 64
) -> torch.Tensor:
    """Monte-Carlo estimate ``[..., n]`` of the GAN's conditional ``E_noise[softmax(G(z, noise))]``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from cil_torchrl.variables import Variable
        >>> actor = make_gan_actor(4, Variable("X", "discrete", observed=True, n=3))
        >>> view = TensorDict(observation=torch.zeros(4), observation_mask=torch.ones(4).bool())
        >>> probs = gan_action_probs(actor, view)  # one view (no batch): P(x | view), [3]
        >>> probs.shape, bool(torch.isclose(probs.sum(), torch.tensor(1.0)))
        (torch.Size([3]), True)
    """
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise ValueError(f"samples must be an integer >= 1, got {samples!r}")
    repeated = tensordict.select(*actor.in_keys).expand(samples, *tensordict.batch_size)
    with set_interaction_type(InteractionType.RANDOM):
        probs = actor.get_dist(repeated).probs
    return probs.mean(0)
