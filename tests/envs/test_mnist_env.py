"""MNISTDigitsEnv: the SCM's exact frequencies, the step-0 / "next" layout, seeding, specs."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs, step_mdp

from cil_torchrl.envs import MNISTDigitsEnv, make_env
from cil_torchrl.envs.mnist_data import load_mnist

N = 20_000


def tol(p: float, n: int = N) -> float:
    """Five binomial standard errors."""
    return 5 * (p * (1 - p) / n) ** 0.5


def exact(env: MNISTDigitsEnv, policy=None) -> dict[str, float]:
    """Enumerates the SCM: P(X=1), P(S=1), E[Y] under the expert or a fixed P(X=1) policy."""
    p_x_given_u = env.expert_probabilities()
    px = ps = 0.0
    for u, x, d, s in itertools.product((0, 1), repeat=4):
        pu = env.u_prob if u else 1 - env.u_prob
        p1 = p_x_given_u[u] if policy is None else policy
        pxu = p1 if x else 1 - p1
        pd = env.digit_accuracy if d == x else 1 - env.digit_accuracy
        ps_ = env.surrogate_noise if s == (u ^ d) ^ 1 else 1 - env.surrogate_noise
        p = pu * pxu * pd * ps_
        px += p * x
        ps += p * s
    return {"X": px, "S": ps, "Y": 1 - ps}


@pytest.fixture(scope="module")
def big_env(mnist_root):
    return MNISTDigitsEnv(mnist_root, batch_size=(N,), seed=0)


@pytest.fixture(scope="module")
def expert_rollout(big_env):
    return big_env.rollout(1, big_env.expert_policy())


def test_exact_values_of_the_reference(big_env):
    values = exact(big_env)
    assert values["X"] == pytest.approx(0.82)
    assert values["S"] == pytest.approx(61 / 250)
    assert values["Y"] == pytest.approx(0.756)
    assert exact(big_env, policy=1.0)["Y"] == pytest.approx(0.756)
    assert exact(big_env, policy=0.0)["Y"] == pytest.approx(0.244)
    assert exact(big_env, policy=0.82)["Y"] == pytest.approx(1 - 2101 / 6250)


def test_expert_frequencies(expert_rollout):
    td = expert_rollout[:, 0]
    x = td["action"].float()
    s = td["next", "observed", "S"].float()
    y = td["next", "reward"].squeeze(-1)
    u = td["latent", "U"].float()
    d = td["next", "latent", "D"]
    assert abs(u.mean() - 0.9) < tol(0.9)
    assert abs(x.mean() - 0.82) < tol(0.82)
    assert abs(s.mean() - 0.244) < tol(0.244)
    assert abs(y.mean() - 0.756) < tol(0.756)
    assert torch.equal(y, 1 - s)
    assert abs((x[u == 1]).mean() - 0.9) < tol(0.9, int((u == 1).sum()))
    assert abs((x[u == 0]).mean() - 0.1) < tol(0.1, int((u == 0).sum()))
    assert abs((d == td["action"]).float().mean() - 0.9) < tol(0.9)
    # P(S=1 | U, D) = 0.1, 0.9, 0.9, 0.1 for (U, D) = 00, 01, 10, 11
    for (uu, dd), p in zip(itertools.product((0, 1), repeat=2), (0.1, 0.9, 0.9, 0.1), strict=True):
        sel = (u == uu) & (d == dd)
        assert abs(s[sel].mean() - p) < tol(p, int(sel.sum())), (uu, dd)
    # observational E[Y | X]: 0.812 and 0.5 (reference §2.1)
    assert abs(y[x == 1].mean() - 0.812) < tol(0.812, int((x == 1).sum()))
    assert abs(y[x == 0].mean() - 0.5) < tol(0.5, int((x == 0).sum()))


@pytest.mark.parametrize(("action", "expected"), [(1, 0.756), (0, 0.244)])
def test_interventional_values(big_env, action, expected):
    td = big_env.reset()
    td["action"] = torch.full((N,), action)
    y = big_env.step(td)["next", "reward"]
    assert abs(y.mean() - expected) < tol(expected)


def test_images_match_the_digit(mnist_root, expert_rollout):
    images, labels = load_mnist(mnist_root, "t10k")
    label_of = {img.numpy().tobytes(): int(lab) for img, lab in zip(images, labels, strict=True)}
    nxt = expert_rollout[:2000, 0]["next"]
    w = nxt["observed", "W"].mul(255).round().to(torch.uint8).reshape(-1, 28, 28)
    shown = [label_of[img.numpy().tobytes()] for img in w]  # KeyError: not an MNIST image
    assert shown == nxt["latent", "D"].tolist()
    assert nxt["observed", "W"].shape == (2000, 1, 28, 28)
    assert nxt["observed", "W"].dtype == torch.float32


def test_images_are_drawn_uniformly(expert_rollout):
    w = expert_rollout[:, 0]["next", "observed", "W"].reshape(N, -1)
    d = expert_rollout[:, 0]["next", "latent", "D"]
    for digit, pool_size in ((0, 980), (1, 1135)):
        draws = w[d == digit]
        distinct = torch.unique(draws, dim=0).shape[0]
        expected = pool_size * (
            1 - np.exp(-draws.shape[0] / pool_size)
        )  # coverage of uniform draws
        assert abs(distinct - expected) < 0.03 * pool_size, (digit, distinct, expected)


def test_step_zero_sees_nothing_and_next_holds_the_outcome(mnist_root):
    env = MNISTDigitsEnv(mnist_root, batch_size=(8,), seed=3)
    td = env.reset()
    assert torch.equal(td["observed", "W"], torch.zeros(8, 1, 28, 28))
    assert torch.equal(td["observed", "S"], torch.zeros(8, dtype=torch.int64))
    assert torch.equal(td["latent", "D"], torch.zeros(8, dtype=torch.int64))
    assert torch.equal(td["step_count"], torch.zeros(8, 1, dtype=torch.int64))
    td = env.expert_policy()(td)
    nxt = env.step(td)["next"]
    assert bool((nxt["observed", "W"].flatten(1).amax(1) > 0.5).all())
    assert torch.equal(nxt["latent", "U"], td["latent", "U"])
    assert torch.equal(nxt["expert_action"], td["expert_action"])
    assert (
        bool(nxt["terminated"].all())
        and bool(nxt["done"].all())
        and not bool(nxt["truncated"].any())
    )
    assert torch.equal(nxt["step_count"], torch.ones(8, 1, dtype=torch.int64))
    assert env.observed_variables() == ("W", "S", "X")
    assert env.latent_variables() == ("U", "D", "Y")
    assert env.is_single_step and env.action_nodes() == ["X"] and env.outcome_node() == "Y"


def test_confounding_strength_zero_removes_u_x_dependence(mnist_root):
    env = MNISTDigitsEnv(mnist_root, batch_size=(N,), seed=1, confounding_strength=0.0)
    assert env.expert_probabilities() == pytest.approx((0.82, 0.82))
    td = env.rollout(1, env.expert_policy())[:, 0]
    x, u = td["action"].float(), td["latent", "U"].float()
    assert abs(x.mean() - 0.82) < tol(0.82)
    assert abs(x[u == 1].mean() - x[u == 0].mean()) < 3 * tol(0.82, int((u == 0).sum()))
    y = td["next", "reward"].mean()
    assert exact(env)["Y"] == pytest.approx(1 - 2101 / 6250)  # = the BC value: no confounding bias
    assert abs(y - exact(env)["Y"]) < tol(0.664)


def test_confounding_strength_is_linear(mnist_root):
    env = MNISTDigitsEnv(mnist_root, seed=0, confounding_strength=0.25)
    assert env.expert_probabilities() == pytest.approx(
        (0.25 * 0.1 + 0.75 * 0.82, 0.25 * 0.9 + 0.75 * 0.82)
    )
    assert exact(env)["X"] == pytest.approx(0.82)


@pytest.mark.parametrize("batch_size", [(), (4,)])
def test_check_env_specs(mnist_root, batch_size):
    check_env_specs(MNISTDigitsEnv(mnist_root, batch_size=batch_size, seed=0))


def test_seeding_is_exact(mnist_root):
    def run(seed):
        env = MNISTDigitsEnv(mnist_root, batch_size=(64,), seed=seed)
        return env.rollout(1, env.expert_policy())

    a, b, c = run(7), run(7), run(8)
    assert (a == b).all()
    assert not torch.equal(a["next", "observed", "W"], c["next", "observed", "W"])
    env = MNISTDigitsEnv(mnist_root, batch_size=(64,), seed=0)
    env.set_seed(7)
    assert (env.rollout(1, env.expert_policy()) == a).all()


def test_partial_reset_keeps_other_entries(mnist_root):
    env = MNISTDigitsEnv(mnist_root, batch_size=(6,), seed=0)
    td = env.reset()
    nxt = step_mdp(env.step(env.expert_policy()(td)))
    mask = torch.tensor([True, False, True, False, False, False])
    nxt["_reset"] = mask.unsqueeze(-1)
    again = env.reset(nxt.clone())
    for key in (("observed", "W"), ("observed", "S"), ("latent", "D")):
        assert torch.equal(again[key][~mask], nxt[key][~mask])
    assert torch.equal(again["observed", "W"][mask], torch.zeros(2, 1, 28, 28))
    assert torch.equal(again["step_count"].squeeze(-1), (~mask).long())
    frame = env.render(scale=1)  # the env's own state agrees: reset tiles are grey again
    assert (frame[1:29, 1:29] == 128).all() and not (frame[1:29, 31:59] == 128).all()


@pytest.mark.parametrize(
    ("action", "match"),
    [
        (torch.tensor([0.0, 1.0]), "integer tensor"),
        (torch.tensor([0, 2]), r"0\.\.1"),
        (torch.tensor([-1, 0]), r"0\.\.1"),
        (torch.tensor([[0], [1]]), "shape"),
    ],
)
def test_bad_actions(mnist_root, action, match):
    env = MNISTDigitsEnv(mnist_root, batch_size=(2,), seed=0)
    td = env.reset()
    td["action"] = action
    with pytest.raises(ValueError, match=match):
        env.step(td)


def test_bad_arguments(mnist_root, tmp_path, monkeypatch):
    with pytest.raises(FileNotFoundError, match="t10k-images-idx3-ubyte"):
        MNISTDigitsEnv(tmp_path)
    monkeypatch.delenv("CIL_MNIST_ROOT", raising=False)
    with pytest.raises(FileNotFoundError, match="CIL_MNIST_ROOT"):
        MNISTDigitsEnv()
    with pytest.raises(ValueError, match="unknown MNIST split"):
        MNISTDigitsEnv(mnist_root, split="test")
    with pytest.raises(ValueError, match="digit_accuracy must be a probability"):
        MNISTDigitsEnv(mnist_root, digit_accuracy=1.5)
    with pytest.raises(ValueError, match="u_prob must be a probability"):
        MNISTDigitsEnv(mnist_root, u_prob=float("nan"))
    with pytest.raises(ValueError, match="confounding_strength"):
        MNISTDigitsEnv(mnist_root, confounding_strength=2.0)
    with pytest.raises(ValueError, match="single-step"):
        MNISTDigitsEnv(mnist_root).causal_diagram(3)


def test_root_from_environment_and_auto_split(mnist_root, monkeypatch):
    monkeypatch.setenv("CIL_MNIST_ROOT", str(mnist_root))
    env = make_env("mnist", split="auto", seed=0)  # only t10k is shipped
    assert isinstance(env, MNISTDigitsEnv) and env.split == "t10k"


def test_render_reads_state_only(mnist_root):
    env = MNISTDigitsEnv(mnist_root, batch_size=(3,), seed=5)
    ref = MNISTDigitsEnv(mnist_root, batch_size=(3,), seed=5)
    td, td_ref = env.reset(), ref.reset()
    before = env.render(scale=2)
    assert before.shape == (2 * 36, 2 * 30 * 3, 3) and before.dtype == np.uint8
    assert set(np.unique(before)) <= {64, 128}  # grey tiles: nothing drawn yet
    out = env.step(env.expert_policy()(td))
    frame = env.render()
    assert frame.shape == (4 * 36, 4 * 90, 3)
    ref_out = ref.step(ref.expert_policy()(td_ref))
    assert (out == ref_out).all()
    tile = torch.from_numpy(frame[4:116, 4:116, 0]).float().div(255)
    w = out["next", "observed", "W"][0, 0]
    assert torch.allclose(tile[::4, ::4], w, atol=1 / 255)
    with pytest.raises(ValueError, match="scale"):
        env.render(scale=0)


def test_causal_diagram_identification(mnist_root):
    from cil_torchrl.identify import FrontDoorFormula, find_imitation_surrogate, find_pi_backdoor

    diagram = MNISTDigitsEnv(mnist_root, seed=0).causal_diagram()
    assert sorted(diagram.latent) == ["D", "U", "Y"] and sorted(diagram.observed) == ["S", "W", "X"]
    projected = diagram.latent_projection(keep=["X", "W", "S", "Y"])
    assert sorted(projected.directed) == [("S", "Y"), ("W", "S"), ("X", "W")]
    assert [tuple(sorted(e)) for e in projected.bidirected] == [("S", "X")]
    result = find_pi_backdoor(diagram, "X", "Y")
    assert not result.imitable and "X <- U -> S -> Y" in result.reason
    surrogate = find_imitation_surrogate(diagram, "X", "Y")
    assert surrogate.found and surrogate.surrogate == {"S"} and surrogate.inputs == frozenset()
    assert isinstance(surrogate.formula, FrontDoorFormula) and surrogate.formula.mediators == ("W",)


def test_front_door_on_expert_data_recovers_do_values(mnist_root, expert_rollout):
    """P(s | do(x)) = sum_w P(w | x) sum_x' P(s | w, x') P(x'), with w read off the image alone."""
    images, labels = load_mnist(mnist_root, "t10k")
    label_of = {img.numpy().tobytes(): int(lab) for img, lab in zip(images, labels, strict=True)}
    td = expert_rollout[:, 0]
    w_img = td["next", "observed", "W"].mul(255).round().to(torch.uint8).reshape(-1, 28, 28)
    w = torch.tensor([label_of[img.numpy().tobytes()] for img in w_img])
    x, s = td["action"], td["next", "observed", "S"].float()
    p_x = torch.stack([(x == v).float().mean() for v in (0, 1)])
    do = []
    for xv in (0, 1):
        total = 0.0
        for wv in (0, 1):
            p_w = ((w == wv) & (x == xv)).float().sum() / (x == xv).float().sum()
            inner = sum(s[(w == wv) & (x == xp)].mean() * p_x[xp] for xp in (0, 1))
            total += p_w * inner
        do.append(float(total))
    assert abs(do[0] - 189 / 250) < 0.03 and abs(do[1] - 61 / 250) < 0.03
