"""Guard rails of the command line (issue 27): bad input, tampering and interrupts give a clear
error or the right behaviour, before any output folder is claimed and without losing data."""

from __future__ import annotations

import json

import pytest

from cil_torchrl.cli import main


def exit_code(argv: list[str]) -> int:
    """``main(argv)``'s status, argparse's own exit (a usage error) included."""
    try:
        return main(argv)
    except SystemExit as stop:
        return int(stop.code)


#: the probe's tiny run
TINY = [
    "--horizon",
    "3",
    "--episodes",
    "8",
    "--eval-episodes",
    "4",
    "--epochs",
    "1",
    "--seeds",
    "1",
    "--num-envs",
    "4",
    "--logger",
    "none",
    "--no-progress",
]


def test_force_keeps_the_users_files_in_a_folder_with_a_foreign_results_json(tmp_path, capsys):
    out = tmp_path / "f"
    (out / "sub").mkdir(parents=True)
    (out / "notes.txt").write_text("mine")
    (out / "sub" / "thesis.tex").write_text("d")
    (out / "results.json").write_text('{"accuracy":0.9}')
    for force in ([], ["--force"]):
        argv = ["experiment", "highway", *TINY, "--out", str(out), *force]
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert "holds no verifiable cil-torchrl run" in err and "pass --force" not in err
    assert (out / "notes.txt").read_text() == "mine"
    assert (out / "sub" / "thesis.tex").read_text() == "d"
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt", "results.json", "sub"]


def test_force_deletes_the_runs_files_and_keeps_yours_inside_its_folders(tmp_path, capsys):
    """``--force`` deletes what the old run wrote, down to the file: a file of yours put into
    its cache, logs, data or policies folders stays, and so do the folders that hold one."""
    out = tmp_path / "run"
    base = ["experiment", "highway", *TINY[: TINY.index("--logger")], "--no-progress"]
    first = [*base, "--save-data", "--save-policies", "--logger", "csv", "--out", str(out)]
    assert main(first) == 0
    ours = {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()}
    assert {"cache", "logs", "data", "policies"} <= {name.split("/")[0] for name in ours}
    mine = ["cache/notes.md", "logs/my-plot.py", "data/seed0/README", "policies/seed0/best.pt"]
    for name in mine:
        (out / name).write_text("mine")
    second = [*base, "--lr", "0.002", "--logger", "none", "--out", str(out)]
    assert main(second) == 2  # other settings: refused, nothing touched
    assert "--force" in capsys.readouterr().err
    assert main([*second, "--force"]) == 0
    for name in mine:
        assert (out / name).read_text() == "mine", name
    left = {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()}
    # the new run writes no logs, data or policies, and its seed result under another key
    old = {n for n in ours if n.startswith(("logs/", "data/", "policies/", "cache/seeds/"))}
    assert old and not old & left
    assert {n for n in left if n.startswith(("logs/", "data/", "policies/"))} == set(mine[1:])


CERTIFY = ["certify", "highway", "--horizon", "2", "--episodes", "4", "--eval-episodes", "4"]


def test_certify_never_overwrites_a_certificate_silently(tmp_path, capsys):
    argv = [*CERTIFY, "--num-envs", "4", "--no-progress", "--out", str(tmp_path)]
    assert main(argv) == 0
    target = tmp_path / "certificate.json"
    first = target.read_text()
    capsys.readouterr()
    assert main(argv) == 2
    assert "already holds a certificate" in capsys.readouterr().err
    assert target.read_text() == first
    assert main([*argv, "--force"]) == 0 and json.loads(target.read_text())["env"] == "highway"
    target.write_text("my notes")  # not a certificate: even --force keeps it
    assert main([*argv, "--force"]) == 2
    assert "not a certificate cil-torchrl wrote" in capsys.readouterr().err
    assert target.read_text() == "my notes"


@pytest.mark.parametrize("flag", ["--num-envs", "--episodes", "--eval-episodes"])
def test_certify_refuses_zero_sizes(flag, capsys):
    argv = [*CERTIFY, "--num-envs", "4", "--no-progress", flag, "0"]
    assert main(argv) == 2
    assert f"{flag} must be >= 1, got 0" in capsys.readouterr().err


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--lr", "inf"], "lr must be a finite number > 0, got inf"),
        (["--lr", "nan"], "lr must be a finite number > 0, got nan"),
        (["--lr", "-1"], "lr must be a finite number > 0, got -1.0"),
        (["--hidden", "0"], "every hidden width must be an integer >= 1, got 0"),
        (["--frames", "0"], "argument --frames: expected an integer >= 1, got '0'"),
        (["--frames", "-1"], "argument --frames: expected an integer >= 1, got '-1'"),
        (["--methods", ""], "--methods needs at least one method, got ''"),
        (["--methods", "causal-bc,causal-bc,naive-bc"], "methods repeat ['causal-bc']"),
        (["--num-envs", str(10**12)], "needs at least 336 TB of memory (rollout buffer"),
        (["--hidden", str(10**12)], "needs at least 224 TB of memory (network"),
        (["--seeds", str(10**12)], "at most 10,000 training seeds"),
        (["--horizon", str(10**12)], "PB of memory (diagram"),
    ],
)
def test_bad_experiment_options_are_refused_before_out_is_claimed(extra, message, tmp_path, capsys):
    out = tmp_path / "out"
    assert exit_code(["experiment", "highway", *TINY, *extra, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not out.exists()  # the corrected command is not refused as "another configuration"


def test_sigterm_unwinds_like_ctrl_c_and_the_run_resumes_identically(tmp_path, monkeypatch, capsys):
    import os
    import signal

    from cil_torchrl.pipeline import experiment as experiment_module

    before = signal.getsignal(signal.SIGTERM)
    argv = ["experiment", "highway", *TINY, "--no-certificate"]
    reference = tmp_path / "reference"
    assert main([*argv, "--out", str(reference)]) == 0
    real_plots = experiment_module.experiment_figures

    def killed_while_publishing(stage, *args):
        assert stage.name.startswith(".staging-")  # the staging folder exists now ...
        os.kill(os.getpid(), signal.SIGTERM)
        raise AssertionError("SIGTERM did not interrupt")

    monkeypatch.setattr(experiment_module, "experiment_figures", killed_while_publishing)
    out = tmp_path / "run"
    capsys.readouterr()
    assert main([*argv, "--out", str(out)]) == 143
    err = capsys.readouterr().err
    assert err.startswith("cil-torchrl experiment: terminated; no results.json was written")
    assert not [p.name for p in out.iterdir() if p.name.startswith(".staging-")]  # ... not now
    assert not (out / "results.json").exists()
    assert signal.getsignal(signal.SIGTERM) == before  # the handler was restored
    monkeypatch.setattr(experiment_module, "experiment_figures", real_plots)
    assert main([*argv, "--out", str(out)]) == 0  # resumes from the cached seed
    results, expected = (json.loads((p / "results.json").read_text()) for p in (out, reference))
    keys = ("expert", "causal", "naive", "gap", "z_sets")
    assert {k: results[k] for k in keys} == {k: expected[k] for k in keys}


# ---------------------------------------------------------------------------- identify
def _problem(tmp_path, name="p", **fields):
    document = {
        "name": name,
        "diagram": {"directed": [["Z", "X"], ["Z", "Y"], ["X", "Y"]]},
        "actions": ["X"],
        "outcome": "Y",
        **fields,
    }
    path = tmp_path / f"{name}.json"
    path.write_text(json.dumps(document))
    return path


@pytest.mark.parametrize(
    "text, message",
    [
        ("[" * 100_000 + "]" * 100_000, "malformed JSON: nested too deeply"),
        (None, "'actions' must be a list of node names, got 5"),
        ('{"diagram": {"directed": [["a", "b"]], "order": 5}}', "order must be a list"),
        ('{"name": 7, "diagram": {"directed": [["a", "b"]]}}', "'name' must be a string"),
    ],
)
def test_identify_malformed_input_is_a_usage_error_not_not_imitable(
    tmp_path, capsys, text, message
):
    path = _problem(tmp_path, actions=5) if text is None else tmp_path / "bad.json"
    if text is not None:
        path.write_text(text)
    assert main(["identify", "--graph", str(path)]) == 2  # 1 means "not imitable"
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_identify_escapes_control_characters_of_the_graph_name(tmp_path, capsys):
    path = _problem(tmp_path, name="evil\x1b[31mRED\x1b[0m\nforged: line")
    assert main(["identify", "--graph", str(path)]) == 0
    out = capsys.readouterr().out
    assert "\x1b" not in out and "evil\\x1b[31mRED\\x1b[0m\\nforged: line" in out
    assert "\nforged" not in out


def test_identify_summarises_sets_too_large_to_print(tmp_path, capsys, monkeypatch):
    from cil_torchrl.cli import identify as identify_cli
    from cil_torchrl.envs import HighwayEnv

    env = HighwayEnv(horizon=30, brake_light="exogenous")
    path = tmp_path / "long.json"
    path.write_text(
        json.dumps(
            {
                "diagram": env.causal_diagram().to_dict(),
                "actions": env.action_nodes(),
                "outcome": env.outcome_node(),
            }
        )
    )
    assert main(["identify", "--graph", str(path), "--json"]) == 0
    full = json.loads(capsys.readouterr().out)
    monkeypatch.setattr(identify_cli, "MAX_PRINTED_CHARS", 1_000)  # as if the horizon were huge
    assert main(["identify", "--graph", str(path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "the sets would print 0.0 MB" in lines[3]
    last = next(line for line in lines if line.startswith("  Z[X29]"))
    assert "more) ..." in last and f"({len(full['z_sets']['X29'])} nodes)" in last
    assert main(["identify", "--graph", str(path), "--json"]) == 0
    compact = json.loads(capsys.readouterr().out)
    assert compact["z_sets"] is None and compact["imitable"] is True
    base, cuts = compact["z_sets_prefix"]["base"], compact["z_sets_prefix"]["cuts"]
    assert {a: base[:cut] for a, cut in cuts.items()} == full["z_sets"]
