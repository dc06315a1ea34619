"""The conditional GAN imitator: losses, fitting to a known P(x | z), deterministic mode."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from cil_torchrl.envs import Variable
from cil_torchrl.policies import (
    ConditionalGANLoss,
    fit_gan,
    gan_action_probs,
    make_gan_actor,
    make_gan_discriminator,
)
from tests.policies._data import frequencies, queries, steps

X3 = Variable("X", "discrete", observed=True, n=3)
TABLE = torch.tensor([[0.7, 0.2, 0.1], [0.1, 0.6, 0.3]])


def fit(seed: int = 0, n: int = 2000, **kwargs):
    torch.manual_seed(seed)
    actor, discriminator = make_gan_actor(2, X3), make_gan_discriminator(2, X3)
    result = fit_gan(actor, discriminator, steps(n, TABLE), progress=False, **kwargs)
    return actor, result


def error(actor) -> float:
    """Largest error of the GAN's implied conditional against TABLE."""
    return float((gan_action_probs(actor, queries(2), samples=4000)[0] - TABLE).abs().max())


def assert_matches(actor, tol: float) -> None:
    assert error(actor) < tol
    torch.manual_seed(1)
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        actions = actor(queries(2, reps=4000))["action"]
    torch.testing.assert_close(frequencies(actions, 3), TABLE, atol=tol, rtol=0)


@pytest.fixture(scope="module")
def short_fit():
    """A short fit (15 epochs, Adam 1e-3, batch 128; about 3 s): GANs are noisy, so tolerances are
    wide."""
    torch.manual_seed(0)
    untrained = error(make_gan_actor(2, X3))
    return untrained, fit(epochs=15, lr=1e-3, batch_size=128)


class TestLoss:
    def test_each_loss_reaches_only_its_network(self):
        actor, discriminator = make_gan_actor(2, X3), make_gan_discriminator(2, X3)
        loss = ConditionalGANLoss(actor, discriminator)
        data = steps(64, TABLE)
        for name, trained, frozen in (
            ("loss_generator", actor, discriminator),
            ("loss_discriminator", discriminator, actor),
        ):
            for p in (*actor.parameters(), *discriminator.parameters()):
                p.grad = None
            out = loss(data)
            assert (
                set(out.keys()) == {"loss_generator", "loss_discriminator"}
                and out[name].shape == ()
            )
            out[name].backward()
            assert all(
                p.grad is not None and p.grad.abs().sum() > 0 for p in trained.parameters()
            ), name
            assert all(p.grad is None or not p.grad.any() for p in frozen.parameters()), name

    @pytest.mark.parametrize("straight_through", [True, False])
    def test_reduction_none_and_soft_samples(self, straight_through):
        loss = ConditionalGANLoss(
            make_gan_actor(2, X3),
            make_gan_discriminator(2, X3),
            straight_through=straight_through,
            reduction="none",
        )
        out = loss(steps(16, TABLE))
        assert out["loss_generator"].shape == (16,) and out["loss_discriminator"].shape == (16,)
        assert (out["loss_discriminator"] > 0).all()


class TestFit:
    def test_a_short_fit_learns_the_conditional(self, short_fit):
        untrained, (actor, result) = short_fit
        assert result.history["val"][result.best_epoch] < result.history["val"][0]
        assert set(result.history) == {"train", "val", "loss_generator", "loss_discriminator"}
        assert untrained > 0.35
        assert_matches(actor, 0.2)

    @pytest.mark.slow
    def test_reference_defaults_fit_a_simple_conditional(self):
        actor, result = fit(
            n=4000
        )  # hidden 32, 60 epochs, Adam(1e-4, (0.5, 0.999)), batch 64; ~30 s
        assert result.epochs == 60
        assert_matches(actor, 0.1)

    def test_seeded_fits_are_reproducible(self):
        (a1, r1), (a2, r2), (_, r3) = (
            fit(epochs=2, seed=0),
            fit(epochs=2, seed=0),
            fit(epochs=2, seed=0, val_fraction=0.2),
        )
        assert r1.history == r2.history and r1.history != r3.history
        assert all(torch.equal(p, q) for p, q in zip(a1.parameters(), a2.parameters(), strict=True))

    def test_deterministic_mode_uses_zero_noise(self, short_fit):
        _, (actor, _) = short_fit
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            first = actor(queries(2, reps=100))
        modes = first["logits"][0].argmax(-1)
        assert (first["action"] == modes).all() and (first["logits"] == first["logits"][0]).all()
        assert torch.equal(modes, TABLE.argmax(-1))
        deterministic = make_gan_actor(2, X3, deterministic=True)
        deterministic.load_state_dict(actor.state_dict())
        with torch.no_grad():
            assert (deterministic(queries(2, reps=100))["action"] == modes).all()


class TestBadInput:
    def test_continuous_actions_are_refused(self):
        steer = Variable("A", "continuous", observed=True, low=-1.0, high=1.0)
        with pytest.raises(ValueError, match="scalar discrete action"):
            make_gan_actor(2, steer)
        with pytest.raises(ValueError, match="scalar discrete action"):
            make_gan_discriminator(2, steer)

    def test_bad_loss_arguments_and_data(self):
        actor, discriminator = make_gan_actor(2, X3), make_gan_discriminator(2, X3)
        with pytest.raises(ValueError, match="tau"):
            ConditionalGANLoss(actor, discriminator, tau=0.0)
        loss = ConditionalGANLoss(actor, discriminator)
        with pytest.raises(ValueError, match="lie in 0..2"):
            loss(steps(8, TABLE).set("action", torch.full((8,), 3)))
        with pytest.raises(ValueError, match="integer expert actions"):
            loss(steps(8, TABLE).set("action", torch.zeros(8)))
        with pytest.raises(ValueError, match="samples"):
            gan_action_probs(actor, queries(2), samples=0)
        with pytest.raises(ValueError, match="noise_dim"):
            make_gan_actor(2, X3, noise_dim=0)
