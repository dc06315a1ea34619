"""Safe runs: atomic outputs, refusal and --force, resume from cached seeds, interrupts."""

from __future__ import annotations

import json
import os
import stat

import pytest
import torch
from tensordict import TensorDict

from cil_torchrl.cli import main
from cil_torchrl.pipeline import ExperimentConfig, run_experiment
from cil_torchrl.pipeline import experiment as experiment_module
from cil_torchrl.pipeline import runs as runs_module
from cil_torchrl.pipeline.runs import (
    CLAIM_FILENAME,
    LEDGER_FILENAME,
    Ledger,
    RunCache,
    RunConflictError,
    RunFolder,
    config_hash,
)
from tests._toy_env import ColliderToyEnv
from tests.evaluation.test_logging import _read_wandb_records

RESULTS = {
    "env": "toy",
    "horizon": 1,
    "episodes": 1,
    "seeds": [0],
    "z_sets": {},
    **{m: {"mean_return": 1.0, "ci95": [None, None]} for m in ("expert", "causal", "naive")},
}


def _config(out, **overrides) -> ExperimentConfig:
    settings = {
        "env": "toy-collider",
        "horizon": 3,
        "episodes": 32,
        "eval_episodes": 32,
        "seeds": (0, 1),
        "num_envs": 32,
        "epochs": 3,
        "logger": "none",
        "out": out,
        "progress": False,
        **overrides,
    }
    return ExperimentConfig(**settings)


def _make_env(seed):
    return ColliderToyEnv(horizon=3, batch_size=[32], seed=seed)


@pytest.fixture
def seed_calls(monkeypatch):
    """The training seeds actually computed (not read from the cache), in order."""
    calls = []
    real = experiment_module.run_seed

    def counting(config, seed, *args):
        calls.append(seed)
        return real(config, seed, *args)

    monkeypatch.setattr(experiment_module, "run_seed", counting)
    return calls


# ---------------------------------------------------------------------------- the run folder
def test_config_hash_ignores_order_and_excluded_keys():
    assert config_hash({"a": 1, "b": [1, 2]}) == config_hash({"b": (1, 2), "a": 1})
    assert config_hash({"a": 1}) != config_hash({"a": 2})
    assert config_hash({"a": 1, "out": "x"}, exclude=["out"]) == config_hash(
        {"a": 1, "out": "y"}, exclude=["out"]
    )


def test_hash_leaves_out_settings_at_their_default():
    defaults = {"lr": 1e-3, "epochs": 10}
    assert config_hash({"lr": 1e-3, "epochs": 10}, defaults=defaults) == config_hash(
        {}, defaults=defaults
    )
    assert config_hash({"epochs": 11}, defaults=defaults) != config_hash({}, defaults=defaults)


def test_hash_changes_with_the_results_version(monkeypatch):
    before = config_hash({"lr": 1e-3})
    monkeypatch.setattr(runs_module, "RESULTS_VERSION", runs_module.RESULTS_VERSION + 1)
    assert config_hash({"lr": 1e-3}) != before


def test_a_new_setting_with_a_default_keeps_finished_runs_valid(tmp_path, seed_calls):
    """A code update that adds a config field (default: the old behaviour) keeps the hashes of
    every finished run, so the run is still complete; giving the new field a value changes it."""
    import dataclasses

    first = run_experiment(_config(tmp_path / "run"), make_env=_make_env)
    Extended = dataclasses.make_dataclass(
        "Extended", [("new_knob", int, dataclasses.field(default=3))], bases=(ExperimentConfig,)
    )
    settings = dataclasses.asdict(_config(tmp_path / "run"))
    same = Extended(**settings)
    assert experiment_module.run_folder(same).hash == first["config_hash"]
    assert experiment_module.run_folder(same).state() == "complete"
    assert (
        experiment_module.run_folder(Extended(**settings, new_knob=3)).hash == first["config_hash"]
    )
    changed = experiment_module.run_folder(Extended(**settings, new_knob=4))
    assert changed.hash != first["config_hash"] and changed.state() is None
    # any value that differs from the default changes the hash; the default's own value does not
    assert (
        experiment_module.run_folder(_config(tmp_path / "run", epochs=4)).hash
        != first["config_hash"]
    )
    explicit = _config(tmp_path / "run", lr=ExperimentConfig.lr, patience=ExperimentConfig.patience)
    assert experiment_module.run_folder(explicit).hash == first["config_hash"]
    again = run_experiment(same, make_env=_make_env)
    assert seed_calls == [0, 1] and again["config_hash"] == first["config_hash"]


def test_folder_states_refusal_and_force(tmp_path):
    out = tmp_path / "run"
    run = RunFolder(out, {"lr": 1})
    assert run.state() == "new" and run.open() == "new"
    assert RunFolder(out, {"lr": 1}).open() == "resume"  # claimed, not finished
    with run.staging() as stage:
        (stage / "causal_diagram.png").write_bytes(b"png")
        run.commit(stage, RESULTS)
    assert json.loads((out / "results.json").read_text())["config_hash"] == run.hash
    assert not [p for p in out.iterdir() if p.name.startswith(".staging")]
    assert RunFolder(out, {"lr": 1}).open() == "complete"
    other = RunFolder(out, {"lr": 2})
    with pytest.raises(RunConflictError, match=f"config hash {run.hash}.*--force"):
        other.open()
    assert (out / "results.json").exists()  # refused: nothing touched
    assert other.open(force=True) == "new"
    # the stale plot is gone; the new claim starts its ledger
    assert sorted(p.name for p in out.iterdir()) == [CLAIM_FILENAME, LEDGER_FILENAME]
    assert json.loads((out / CLAIM_FILENAME).read_text())["config_hash"] == other.hash


def test_force_never_clears_a_folder_no_run_wrote(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    for force in (False, True):
        with pytest.raises(RunConflictError, match="holds no verifiable cil-torchrl run"):
            RunFolder(tmp_path, {"lr": 1}).open(force=force)
    assert (tmp_path / "notes.txt").read_text() == "mine"


@pytest.mark.parametrize(
    "marker",
    [b"", b"not json", b'{"accuracy": 0.9}', json.dumps(RESULTS).encode()],
    ids=["empty", "not-json", "foreign-json", "results-without-claim"],
)
def test_force_refuses_a_folder_whose_run_marker_is_not_valid(tmp_path, marker):
    # the probe of issue 27: a results.json the library did not write is no run marker
    (tmp_path / "sub").mkdir()
    (tmp_path / "notes.txt").write_text("mine")
    (tmp_path / "sub" / "thesis.tex").write_text("d")
    (tmp_path / "results.json").write_bytes(marker)
    for force in (False, True):
        with pytest.raises(RunConflictError, match="no verifiable cil-torchrl run") as err:
            RunFolder(tmp_path, {"lr": 1}).open(force=force)
        assert "pass --force" not in str(err.value)  # the refusal does not point at the flag
    assert (tmp_path / "notes.txt").read_text() == "mine"
    assert (tmp_path / "sub" / "thesis.tex").read_text() == "d"
    assert (tmp_path / "results.json").read_bytes() == marker


def test_force_refuses_a_claim_without_a_manifest(tmp_path):
    run = RunFolder(tmp_path, {"lr": 1})
    claim = {"config_hash": run.hash, "config": {"lr": 1}}  # an older library's claim
    (tmp_path / CLAIM_FILENAME).write_text(json.dumps(claim))
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(RunConflictError, match="lists no files the run wrote"):
        RunFolder(tmp_path, {"lr": 2}).open(force=True)
    assert (tmp_path / "notes.txt").read_text() == "mine"


def test_force_deletes_only_what_the_run_wrote(tmp_path):
    out = tmp_path / "run"
    run = RunFolder(out, {"lr": 1})
    run.open()
    cache = RunCache(out / "cache", run.ledger)
    cache.seed_result("abc", lambda: {"x": torch.ones(2)})
    with run.staging() as stage:
        (stage / "returns.png").write_bytes(b"png")
        (stage / "plots").mkdir()
        (stage / "plots" / "gap.png").write_bytes(b"png")
        run.commit(stage, RESULTS)
    (out / "notes.txt").write_text("mine")  # the user's, added after the run
    (out / "sub").mkdir()
    (out / "sub" / "thesis.tex").write_text("d")
    # ... and inside the library's own folders, beside and among its files
    (out / "cache" / "seeds" / "my-notes.md").write_text("mine too")
    (out / "plots" / "my-figure.pdf").write_bytes(b"pdf")
    (out / "logs").mkdir()
    (out / "logs" / "empty-of-mine").mkdir()
    claim = json.loads((out / CLAIM_FILENAME).read_text())
    assert claim["written"] == sorted(
        [CLAIM_FILENAME, LEDGER_FILENAME, "cache", "data", "logs", "plots", "policies"]
        + ["results.json", "returns.png"]
    )
    assert run.ledger.files() == {"cache/seeds/abc.pt", "plots/gap.png"}
    other = RunFolder(out, {"lr": 2})
    with pytest.raises(RunConflictError, match=r"--force to delete what that run wrote \(.*cache"):
        other.open()
    assert other.open(force=True) == "new"
    left = sorted(p.relative_to(out).as_posix() for p in out.rglob("*"))
    assert left == [
        CLAIM_FILENAME,
        LEDGER_FILENAME,
        "cache",
        "cache/seeds",
        "cache/seeds/my-notes.md",
        "logs",
        "logs/empty-of-mine",
        "notes.txt",
        "plots",
        "plots/my-figure.pdf",
        "sub",
        "sub/thesis.tex",
    ]
    assert other.ledger.files() == set()  # the new run's ledger starts empty


def test_a_run_claimed_before_the_ledger_keeps_the_old_rule(tmp_path):
    """A claim without a ledger (an older cil-torchrl) cannot tell its files inside its folders
    from yours: those folders go whole, as they always did; your top-level files stay."""
    out = tmp_path / "run"
    run = RunFolder(out, {"lr": 1})
    run.open()
    (out / LEDGER_FILENAME).unlink()
    (out / "cache").mkdir()
    (out / "cache" / "entry.pt").write_bytes(b"x")
    (out / "notes.txt").write_text("mine")
    assert RunFolder(out, {"lr": 2}).open(force=True) == "new"
    assert sorted(p.name for p in out.iterdir()) == [CLAIM_FILENAME, LEDGER_FILENAME, "notes.txt"]


def test_the_ledger_records_after_the_write_and_skips_a_torn_line(tmp_path):
    ledger = Ledger(tmp_path)
    ledger.record(tmp_path / "absent.pt")  # nothing there: nothing recorded
    assert not ledger.path.exists()
    (tmp_path / "a.pt").write_bytes(b"x")
    ledger.record(tmp_path / "a.pt")
    with ledger.path.open("a") as handle:
        # lines as record() writes them (each led by a newline), then one a crash cut short
        handle.write('\n"../outside.txt"\n"/etc/passwd"\n"cut sh')  # never paths to delete
    assert ledger.files() == {"a.pt"}
    with ledger.new_files(tmp_path / "logs"):
        (tmp_path / "logs" / "run").mkdir(parents=True)
        (tmp_path / "logs" / "run" / "events").write_bytes(b"e")
    assert ledger.files() == {"a.pt", "logs/run/events"}


def test_force_refuses_results_of_another_claim(tmp_path):
    run = RunFolder(tmp_path, {"lr": 1})
    run.open()
    with run.staging() as stage:
        run.commit(stage, RESULTS)
    results = json.loads((tmp_path / "results.json").read_text())
    (tmp_path / "results.json").write_text(json.dumps({**results, "config_hash": "0" * 16}))
    with pytest.raises(RunConflictError, match="config hash '0000000000000000'"):
        RunFolder(tmp_path, {"lr": 2}).open(force=True)
    assert (tmp_path / "results.json").exists()


@pytest.mark.parametrize("inside", ["cache", "logs", "sub/deeper"])
def test_a_symlink_inside_the_run_folder_is_refused(tmp_path, inside):
    out, elsewhere = tmp_path / "run", tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "precious.txt").write_text("keep")
    run = RunFolder(out, {"lr": 1})
    run.open()
    link = out / inside
    link.parent.mkdir(parents=True, exist_ok=True)
    os.symlink(elsewhere, link)
    for force in (False, True):
        with pytest.raises(RunConflictError, match=f"symbolic link, {inside} ->"):
            RunFolder(out, {"lr": 1}).open(force=force)
        with pytest.raises(RunConflictError, match="symbolic link"):
            RunFolder(out, {"lr": 2}).open(force=force)
    assert link.is_symlink() and (elsewhere / "precious.txt").read_text() == "keep"


def test_results_file_has_the_ordinary_mode(tmp_path):
    old = os.umask(0o022)
    try:
        run = RunFolder(tmp_path / "run", {"lr": 1})
        run.open()
        with run.staging() as stage:
            (stage / "summary.md").write_text("# s")
            path = run.commit(stage, RESULTS)
    finally:
        os.umask(old)
    modes = {p.name: stat.S_IMODE(p.stat().st_mode) for p in path.parent.iterdir()}
    assert modes == {
        "results.json": 0o644,
        "summary.md": 0o644,
        CLAIM_FILENAME: 0o644,
        LEDGER_FILENAME: 0o644,
    }


def test_cache_entries_are_written_whole(tmp_path, monkeypatch):
    cache = RunCache(tmp_path)

    def failing_save(value, path):
        path.write_bytes(b"half")  # a write cut short ...
        raise KeyboardInterrupt

    monkeypatch.setattr(runs_module.torch, "save", failing_save)
    with pytest.raises(KeyboardInterrupt):
        cache.seed_result("k", lambda: {"x": 1})
    assert (
        list((tmp_path / "seeds").iterdir()) == []
    )  # ... leaves no entry, not even a temporary file


# ---------------------------------------------------------------------------- experiments
def test_same_config_again_is_a_noop(tmp_path, seed_calls):
    first = run_experiment(_config(tmp_path / "run"), make_env=_make_env)
    assert seed_calls == [0, 1]
    stamp = (tmp_path / "run" / "results.json").stat().st_mtime_ns
    again = run_experiment(_config(tmp_path / "run"), make_env=_make_env)
    assert seed_calls == [0, 1] and again == json.loads(json.dumps(first))
    assert (tmp_path / "run" / "results.json").stat().st_mtime_ns == stamp
    with pytest.raises(RunConflictError, match="another configuration"):
        run_experiment(_config(tmp_path / "run", epochs=4), make_env=_make_env)
    redone = run_experiment(_config(tmp_path / "run", epochs=4), make_env=_make_env, force=True)
    assert redone["config"]["epochs"] == 4 and redone["config_hash"] != first["config_hash"]


def test_kill_between_files_leaves_no_results_and_resume_skips_finished_seeds(
    tmp_path, monkeypatch, seed_calls
):
    out = tmp_path / "run"
    real_replace = os.replace
    moved = []

    def replace_then_die(src, dst):
        if str(dst).startswith(str(out)) and str(src).startswith(str(out / ".staging")):
            if moved:
                raise KeyboardInterrupt  # killed after the first output file was moved into place
            moved.append(dst)
        return real_replace(src, dst)

    monkeypatch.setattr(runs_module.os, "replace", replace_then_die)
    with pytest.raises(KeyboardInterrupt):
        run_experiment(_config(out), make_env=_make_env)
    monkeypatch.setattr(runs_module.os, "replace", real_replace)
    assert moved and not (out / "results.json").exists()
    assert seed_calls == [0, 1]
    resumed = run_experiment(_config(out), make_env=_make_env)
    assert seed_calls == [0, 1]  # both seeds came from the cache
    fresh = run_experiment(_config(tmp_path / "fresh"), make_env=_make_env)
    for key in ("expert", "causal", "naive", "gap"):
        assert resumed[key]["per_seed"] == fresh[key]["per_seed"]


def test_interrupted_seed_resumes_from_the_cached_ones(tmp_path, seed_calls):
    out = tmp_path / "run"
    eval_seed_1 = experiment_module.EVAL_SEED_OFFSET + 1

    def interrupted_env(seed):
        if seed == eval_seed_1:
            raise KeyboardInterrupt  # Ctrl-C while seed 1 evaluates
        return _make_env(seed)

    with pytest.raises(KeyboardInterrupt):
        run_experiment(_config(out), make_env=interrupted_env)
    assert seed_calls == [0, 1] and not (out / "results.json").exists()
    resumed = run_experiment(_config(out), make_env=_make_env)
    assert seed_calls == [0, 1, 1]  # seed 0 was not recomputed
    fresh = run_experiment(_config(tmp_path / "fresh"), make_env=_make_env)
    assert resumed["causal"]["per_seed"] == fresh["causal"]["per_seed"]
    assert resumed["gap"] == fresh["gap"]


def _interrupt_inside_to_module() -> None:
    """Ctrl-C while parameters are swapped in, as in every TorchRL loss (tensordict then raises a
    RuntimeError in its place: tests/test_signals.py)."""
    module = torch.nn.Linear(2, 2)
    with TensorDict.from_module(module).to_module(module):
        raise KeyboardInterrupt


@pytest.mark.parametrize("inside_to_module", [False, True])
def test_interrupt_marks_the_wandb_run_failed(tmp_path, monkeypatch, inside_to_module):
    monkeypatch.delenv("WANDB_MODE", raising=False)
    out = tmp_path / "run"

    def interrupted_env(seed):
        if seed == experiment_module.EVAL_SEED_OFFSET:
            if inside_to_module:
                _interrupt_inside_to_module()
            raise KeyboardInterrupt
        return _make_env(seed)

    with pytest.raises(KeyboardInterrupt):
        run_experiment(_config(out, logger="wandb", seeds=(0,)), make_env=interrupted_env)
    assert not (out / "results.json").exists()
    (run_file,) = (out / "logs").rglob("*.wandb")
    exits = [
        r.exit.exit_code
        for r in _read_wandb_records(run_file)
        if r.WhichOneof("record_type") == "exit"
    ]
    assert exits == [130]


def test_finished_wandb_run_holds_the_evaluation_scalars(tmp_path, monkeypatch):
    monkeypatch.delenv("WANDB_MODE", raising=False)
    out = tmp_path / "run"
    results = run_experiment(
        _config(out, logger="wandb", seeds=(0, 1)), make_env=_make_env, group="sweep-x"
    )
    (run_file,) = (out / "logs").rglob("*.wandb")
    records = _read_wandb_records(run_file)
    summary = {}
    for record in records:
        if record.WhichOneof("record_type") == "summary":
            summary.update(
                {i.key: json.loads(i.value_json) for i in record.summary.update if i.key}
            )
    assert summary["causal/mean_return"] == pytest.approx(results["causal"]["mean_return"])
    assert summary["gap/mean"] == pytest.approx(results["gap"]["mean"])
    assert summary["gap/ci95_lo"] == pytest.approx(results["gap"]["ci95"][0])
    groups = {r.run.run_group for r in records if r.WhichOneof("record_type") == "run"}
    assert groups == {"sweep-x"}
    assert [r.exit.exit_code for r in records if r.WhichOneof("record_type") == "exit"] == [0]


# ---------------------------------------------------------------------------- command line
def test_cli_interrupt_is_one_line_and_exit_130(tmp_path, monkeypatch, capsys):
    def interrupted(config, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(experiment_module, "run_experiment", interrupted)
    monkeypatch.setattr("cil_torchrl.pipeline.run_experiment", interrupted)
    code = main(
        [
            "experiment",
            "highway",
            "--horizon",
            "2",
            "--logger",
            "none",
            "--out",
            str(tmp_path / "r"),
            "--no-progress",
        ]
    )
    err = capsys.readouterr().err
    assert code == 130
    assert err.count("\n") == 1 and "interrupted" in err and "resumes" in err


def test_cli_interrupt_inside_a_torchrl_loss_is_still_an_interrupt(tmp_path, monkeypatch, capsys):
    def interrupted(config, **kwargs):
        _interrupt_inside_to_module()

    monkeypatch.setattr(experiment_module, "run_experiment", interrupted)
    monkeypatch.setattr("cil_torchrl.pipeline.run_experiment", interrupted)
    argv = ["experiment", "highway", "--horizon", "2", "--logger", "none", "--no-progress"]
    code = main([*argv, "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert code == 130 and err.count("\n") == 1 and "interrupted" in err


def test_cli_rerun_says_nothing_to_do_and_refuses_other_settings(tmp_path, capsys):
    argv = [
        "experiment",
        "highway",
        "--horizon",
        "3",
        "--episodes",
        "8",
        "--eval-episodes",
        "8",
        "--seeds",
        "2",
        "--num-envs",
        "8",
        "--epochs",
        "1",
        "--logger",
        "none",
        "--out",
        str(tmp_path / "r"),
        "--no-progress",
    ]
    assert main(argv) == 0
    capsys.readouterr()
    assert main(argv) == 0
    assert "nothing to do" in capsys.readouterr().out
    assert main([*argv, "--epochs", "2"]) == 2
    assert "--force" in capsys.readouterr().err
    assert main([*argv, "--epochs", "2", "--force"]) == 0
    assert json.loads((tmp_path / "r" / "results.json").read_text())["config"]["epochs"] == 2


# ---------------------------------------------------------------------------- the MNIST route
MNIST_SMALL = {"episodes": 400, "eval_episodes": 400, "seeds": (0, 1), "progress": False}


@pytest.fixture
def mnist_seed_calls(monkeypatch):
    """The MNIST training seeds actually computed (not read from the cache), in order."""
    from cil_torchrl.pipeline import mnist as mnist_module

    calls = []
    real = mnist_module._run_seed

    def counting(root, classifier, surrogate, seed, *args):
        calls.append(seed)
        return real(root, classifier, surrogate, seed, *args)

    monkeypatch.setattr(mnist_module, "_run_seed", counting)
    return calls


def test_mnist_same_config_is_a_noop_other_refused_force_clears(
    tmp_path, mnist_root, mnist_seed_calls
):
    from cil_torchrl.pipeline.mnist import run_mnist_experiment

    out = tmp_path / "run"
    first = run_mnist_experiment(mnist_root, out=out, **MNIST_SMALL)
    assert mnist_seed_calls == [0, 1] and first["config_hash"]
    stamp = (out / "results.json").stat().st_mtime_ns
    again = run_mnist_experiment(mnist_root, out=out, **MNIST_SMALL)
    assert mnist_seed_calls == [0, 1] and again == json.loads(json.dumps(first))
    assert (out / "results.json").stat().st_mtime_ns == stamp
    with pytest.raises(RunConflictError, match="another configuration.*--force"):
        run_mnist_experiment(mnist_root, out=out, **{**MNIST_SMALL, "strength": 0.5})
    assert json.loads((out / "results.json").read_text())["config_hash"] == first["config_hash"]
    redone = run_mnist_experiment(
        mnist_root, out=out, **{**MNIST_SMALL, "strength": 0.5}, force=True
    )
    assert redone["confounding_strength"] == 0.5 and redone["config_hash"] != first["config_hash"]
    assert mnist_seed_calls == [0, 1, 0, 1]


def test_mnist_runs_are_keyed_by_the_data_not_its_folder(tmp_path, mnist_root, mnist_seed_calls):
    """The same IDX files in another folder are the same run (a no-op); other data are not."""
    import gzip
    import shutil

    from cil_torchrl.pipeline.mnist import run_mnist_experiment

    out = tmp_path / "run"
    first = run_mnist_experiment(mnist_root, out=out, **MNIST_SMALL)
    moved = shutil.copytree(mnist_root, tmp_path / "elsewhere")
    again = run_mnist_experiment(moved, out=out, **MNIST_SMALL)
    assert mnist_seed_calls == [0, 1] and again["config_hash"] == first["config_hash"]
    images = next(moved.glob("t10k-images*.gz"))
    pixels = bytearray(gzip.decompress(images.read_bytes()))
    pixels[-1] ^= 0xFF  # one pixel of the last image: other data
    images.write_bytes(gzip.compress(bytes(pixels)))
    with pytest.raises(RunConflictError, match="another configuration"):
        run_mnist_experiment(moved, out=out, **MNIST_SMALL)


def test_mnist_kill_between_files_leaves_no_results_and_resume_skips_seeds(
    tmp_path, mnist_root, monkeypatch, mnist_seed_calls
):
    from cil_torchrl.pipeline.mnist import run_mnist_experiment

    out = tmp_path / "run"
    real_replace = os.replace
    moved = []

    def replace_then_die(src, dst):
        if str(src).startswith(str(out / ".staging")):
            if moved:
                raise KeyboardInterrupt  # killed after the first plot was moved into place
            moved.append(dst)
        return real_replace(src, dst)

    monkeypatch.setattr(runs_module.os, "replace", replace_then_die)
    with pytest.raises(KeyboardInterrupt):
        run_mnist_experiment(mnist_root, out=out, **MNIST_SMALL)
    monkeypatch.setattr(runs_module.os, "replace", real_replace)
    assert moved and not (out / "results.json").exists()
    resumed = run_mnist_experiment(mnist_root, out=out, **MNIST_SMALL)
    assert mnist_seed_calls == [0, 1]  # both seeds came from the cache
    fresh = run_mnist_experiment(mnist_root, out=tmp_path / "fresh", **MNIST_SMALL)
    for key in ("expert", "causal", "naive", "gap"):
        assert resumed[key] == fresh[key]
    assert resumed["estimates"] == fresh["estimates"]


def test_mnist_interrupt_marks_the_wandb_run_failed(
    tmp_path, mnist_root, monkeypatch, mnist_seed_calls
):
    from cil_torchrl.pipeline import mnist as mnist_module

    monkeypatch.delenv("WANDB_MODE", raising=False)
    real_aggregate = mnist_module._aggregate

    def interrupted(*args):
        raise KeyboardInterrupt  # Ctrl-C after the seeds, before anything is written

    monkeypatch.setattr(mnist_module, "_aggregate", interrupted)
    out = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        mnist_module.run_mnist_experiment(mnist_root, out=out, logger="wandb", **MNIST_SMALL)
    assert not (out / "results.json").exists()
    (run_file,) = (out / "logs").rglob("*.wandb")
    records = _read_wandb_records(run_file)
    assert [r.exit.exit_code for r in records if r.WhichOneof("record_type") == "exit"] == [130]
    monkeypatch.setattr(mnist_module, "_aggregate", real_aggregate)
    results = mnist_module.run_mnist_experiment(mnist_root, out=out, logger="wandb", **MNIST_SMALL)
    assert mnist_seed_calls == [0, 1]  # resumed from the cached seeds
    finished = [p for p in (out / "logs").rglob("*.wandb") if p != run_file]
    summary = {}
    for record in _read_wandb_records(finished[0]):
        if record.WhichOneof("record_type") == "summary":
            summary.update(
                {i.key: json.loads(i.value_json) for i in record.summary.update if i.key}
            )
    assert summary["gap/mean"] == pytest.approx(results["gap"]["mean"])


def test_mnist_cli_rerun_says_nothing_to_do_and_refuses_other_settings(
    tmp_path, mnist_root, capsys
):
    argv = [
        "experiment",
        "mnist",
        "--mnist-root",
        str(mnist_root),
        "--episodes",
        "300",
        "--eval-episodes",
        "300",
        "--seeds",
        "2",
        "--logger",
        "none",
        "--out",
        str(tmp_path / "r"),
        "--no-progress",
    ]
    assert main(argv) == 0
    capsys.readouterr()
    assert main(argv) == 0
    assert "nothing to do" in capsys.readouterr().out
    assert main([*argv, "--strength", "0.5"]) == 2
    assert "--force" in capsys.readouterr().err
    assert main([*argv, "--strength", "0.5", "--force"]) == 0
    results = json.loads((tmp_path / "r" / "results.json").read_text())
    assert results["confounding_strength"] == 0.5


class _RunsCode:
    def __reduce__(self):
        return (print, ("this must never run",))


@pytest.mark.parametrize(
    "content, detail",
    [(None, "Unsupported global: GLOBAL print"), (b"garbage", "not one cil-torchrl wrote")],
    ids=["pickled-object", "garbage"],
)
def test_a_tampered_seed_cache_entry_is_a_clear_error_naming_the_file(
    tmp_path, capsys, content, detail
):
    cache = RunCache(tmp_path)
    path = tmp_path / "seeds" / "k.pt"
    path.parent.mkdir()
    if content is None:
        torch.save({"returns": _RunsCode()}, path)
    else:
        path.write_bytes(content)
    with pytest.raises(ValueError, match=f"cached seed result {path}") as err:
        cache.seed_result("k", lambda: {"x": 1})
    assert detail in str(err.value) and "weights_only" not in str(err.value)
    assert "this must never run" not in capsys.readouterr().out
    assert path.exists()  # reported, not silently replaced


def test_force_deletes_a_staging_folder_a_killed_commit_left(tmp_path):
    out = tmp_path / "run"
    run = RunFolder(out, {"lr": 1})
    run.open()
    stage = out / ".staging-killed"  # what staging() makes, left by a run killed mid-commit
    stage.mkdir()
    (stage / "summary.md").write_text("# half")
    assert RunFolder(out, {"lr": 2}).open(force=True) == "new"
    assert sorted(p.name for p in out.iterdir()) == [CLAIM_FILENAME, LEDGER_FILENAME]
