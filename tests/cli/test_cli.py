"""The ``cil-torchrl`` command line: help, listing, experiments, bad input."""

from __future__ import annotations

import json

import pytest

from cil_torchrl.cli import build_parser, main


def test_help_lists_every_subcommand(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--help"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    for command in ("identify", "envs", "experiment", "bench"):
        assert command in out


def test_experiment_help_shows_examples(capsys):
    with pytest.raises(SystemExit):
        main(["experiment", "--help"])
    out = capsys.readouterr().out
    assert "--brake-light" in out and "examples:" in out and "wandb sync" in out


def test_envs_lists_observed_and_latent_variables(capsys):
    assert main(["envs", "--json"]) == 0
    rows = {row["name"]: row for row in json.loads(capsys.readouterr().out)}
    assert set(rows) == {
        "mnist",
        "single-step-highway",
        "highway",
        "highway-mdp",
        "racetrack",
        "lunar-lander",
        "lunar-lander-continuous",
        "copycat",
        "merge",
        "roundabout",
    }
    assert rows["merge"]["latent"] == ["R", "U", "Y"] and "W" in rows["roundabout"]["observed"]
    assert (
        rows["lunar-lander"]["observed"] == ["O", "W", "X"] and "K" in rows["copycat"]["observed"]
    )
    assert "W" in rows["highway"]["observed"] and "I" in rows["highway"]["latent"]
    assert rows["racetrack"]["action"]["kind"] == "continuous"
    assert "D" in rows["racetrack"]["latent"] and "U" in rows["mnist"]["latent"]


def test_experiment_highway_end_to_end(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(
        [
            "experiment",
            "highway",
            "--horizon",
            "3",
            "--episodes",
            "16",
            "--eval-episodes",
            "16",
            "--seeds",
            "2",
            "--num-envs",
            "16",
            "--epochs",
            "2",
            "--logger",
            "csv",
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    assert code == 0
    printed = capsys.readouterr().out
    assert "causal" in printed and "naive" in printed and "results.json" in printed
    results = json.loads((out / "results.json").read_text())
    assert results["env"] == "highway" and results["horizon"] == 3 and results["seeds"] == [0, 1]
    # the causal sets never contain the warning light W; the naive view is every observed node
    assert not any(node.startswith("W") for z in results["z_sets"].values() for node in z)
    # the default preset is the biting one, with its exogenous brake light; no env argument forced
    assert results["preset"] == results["config"]["preset"] == "confounded"
    assert results["config"]["env_kwargs"] == {}
    assert set(results["certificate"]) >= {
        "first_order",
        "oracle_causal",
        "oracle_naive",
        "oracle_gap",
    }
    summary = (out / "summary.md").read_text()
    assert "preset: confounded" in summary and "Bias certificate" in summary
    assert (out / "returns.png").exists()


def test_experiment_paper_preset_round_trips(tmp_path):
    out = tmp_path / "paper"
    code = main(
        [
            "experiment",
            "highway",
            "--preset",
            "paper",
            "--brake-light",
            "exogenous",
            "--horizon",
            "2",
            "--episodes",
            "8",
            "--eval-episodes",
            "8",
            "--seeds",
            "1",
            "--num-envs",
            "8",
            "--epochs",
            "1",
            "--logger",
            "none",
            "--out",
            str(out),
            "--no-progress",
            "--no-certificate",
        ]
    )
    assert code == 0
    results = json.loads((out / "results.json").read_text())
    assert (
        results["preset"] == results["config"]["preset"] == "paper" and "certificate" not in results
    )
    assert results["config"]["env_kwargs"] == {"brake_light": "exogenous"}


@pytest.mark.parametrize(
    "argv, message",
    [
        (
            ["experiment", "highway", "--preset", "sunny", "--no-progress"],
            "unknown preset 'sunny' for HighwayEnv; choose one of ['paper', 'confounded']",
        ),
        (["certify", "highway", "--preset", "sunny"], "choose one of ['paper', 'confounded']"),
        (
            ["certify", "highway", "--strength", "1.5", "--horizon", "2"],
            "confounding_strength must lie in [0, 1], got 1.5",
        ),
        (
            ["experiment", "racetrack", "--brake-light", "physical", "--no-progress"],
            "--brake-light applies to highway",
        ),
    ],
)
def test_bad_presets_and_strengths_are_clear_errors(argv, message, tmp_path, capsys):
    assert main([*argv, *(["--out", str(tmp_path)] if argv[0] == "experiment" else [])]) == 2
    assert message in capsys.readouterr().err


def test_envs_lists_presets(capsys):
    assert main(["envs"]) == 0
    assert "presets:  paper, confounded (experiment default)" in capsys.readouterr().out
    assert main(["envs", "--json"]) == 0
    rows = {row["name"]: row for row in json.loads(capsys.readouterr().out)}
    assert rows["highway"]["presets"]["confounded"]["brake_response"] == "always"
    assert rows["highway"]["experiment_preset"] == "confounded" and rows["highway"]["cue"] == "I"
    assert all(row["experiment_preset"] in row["presets"] for row in rows.values())
    paper_envs = {
        "mnist",
        "single-step-highway",
        "highway",
        "highway-mdp",
        "racetrack",
    }  # the new envs have no paper
    assert all("paper" in rows[name]["presets"] for name in paper_envs)
    assert (
        set(rows["lunar-lander"]["presets"]) == {"confounded", "gymnasium"}
        and rows["lunar-lander"]["cue"] == "R"
    )


def test_certify_writes_the_certificate(tmp_path, capsys):
    code = main(
        [
            "certify",
            "highway",
            "--horizon",
            "3",
            "--episodes",
            "16",
            "--eval-episodes",
            "16",
            "--num-envs",
            "16",
            "--no-progress",
            "--out",
            str(tmp_path),
        ]
    )
    assert code == 0
    assert "oracle_gap" in capsys.readouterr().out
    record = json.loads((tmp_path / "certificate.json").read_text())
    assert record["preset"] == "confounded" and record["env_arguments"]["preset"] == "confounded"
    for key in ("first_order", "oracle_causal", "oracle_naive", "oracle_gap"):
        lo, hi = record["certificate"][key]["ci95"]
        assert lo <= record["certificate"][key]["mean"] <= hi


def test_experiment_mnist_needs_data(monkeypatch, capsys):
    monkeypatch.delenv("CIL_MNIST_ROOT", raising=False)
    assert main(["experiment", "mnist", "--no-progress"]) == 2
    assert "--mnist-root" in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv, message",
    [
        (["experiment", "highway", "--seeds", "x"], "--seeds"),
        (["experiment", "highway", "--hidden", "a,b"], "comma-separated"),
        (["experiment", "nowhere"], "invalid choice"),
    ],
)
def test_bad_arguments_are_rejected(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err


def test_bad_values_exit_with_status_2(tmp_path, capsys):
    code = main(
        ["experiment", "highway", "--episodes", "0", "--out", str(tmp_path), "--no-progress"]
    )
    assert code == 2
    assert "episodes must be an integer >= 1" in capsys.readouterr().err


def test_bench_lists_scripts(capsys, monkeypatch):
    from tests.conftest import REPO_ROOT

    monkeypatch.chdir(REPO_ROOT)
    assert main(["bench", "list"]) == 0
    listing = capsys.readouterr().out
    assert "bench_envs.py" in listing and "run_highway.py" in listing  # both rooms
    assert main(["bench", "no-such-benchmark"]) == 2


def test_bench_outside_a_checkout(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["bench", "list"]) == 2
    assert "source checkout" in capsys.readouterr().err


def test_parser_builds_without_side_effects():
    parser = build_parser()
    args = parser.parse_args(["experiment", "racetrack", "--seeds", "4,7", "--hidden", "32,32"])
    assert args.seeds == (4, 7) and args.hidden == (32, 32)


def test_imitator_option_shares_the_config_defaults(capsys):
    from cil_torchrl.pipeline import ExperimentConfig

    parser = build_parser()
    args = parser.parse_args(["experiment", "highway"])
    assert (args.imitator, args.sequence_batch_size) == (
        ExperimentConfig.imitator,
        ExperimentConfig.sequence_batch_size,
    )
    args = parser.parse_args(
        ["experiment", "highway", "--imitator", "lstm", "--sequence-batch-size", "8"]
    )
    assert (args.imitator, args.sequence_batch_size) == ("lstm", 8)
    with pytest.raises(SystemExit):
        parser.parse_args(["experiment", "highway", "--imitator", "cnn"])
    assert "invalid choice" in capsys.readouterr().err


def test_version(capsys):
    from cil_torchrl import __version__

    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0
    assert capsys.readouterr().out.strip() == f"cil-torchrl {__version__}"


@pytest.mark.parametrize("where", ["file", "under-file"])
def test_out_pointing_at_a_file_is_a_clear_error(tmp_path, capsys, where):
    target = tmp_path / "results.txt"
    target.write_text("not a folder")
    out = target if where == "file" else target / "run"
    code = main(
        [
            "experiment",
            "highway",
            "--horizon",
            "3",
            "--out",
            str(out),
            "--logger",
            "none",
            "--no-progress",
        ]
    )
    assert code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and f"--out {out}" in err and "is a file, not a folder" in err
    assert target.read_text() == "not a folder"


@pytest.mark.parametrize(
    "argv",
    [
        ["experiment", "highway", "--horizon", "3", "--strength", "2"],  # rejected by the env
        ["experiment", "highway", "--horizon", "3", "--brake-light", "physical"],  # not imitable
        ["experiment", "highway", "--episodes", "0"],  # rejected by the config
    ],
)
def test_invalid_arguments_leave_no_out_folder(tmp_path, capsys, argv):
    out = tmp_path / "run"
    assert main([*argv, "--out", str(out), "--logger", "none", "--no-progress"]) == 2
    assert "error:" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize(
    "text, message",
    [
        ("0", "a single number is a count of seeds"),
        ("-2", "a single number is a count of seeds"),
        ("-1,3", "seeds must be non-negative"),
        (",", "at least one seed"),
    ],
)
def test_seeds_messages_say_what_is_wrong(text, message, capsys):
    with pytest.raises(SystemExit):
        main(["experiment", "highway", f"--seeds={text}"])
    err = capsys.readouterr().err
    assert message in err and "non-negative seed, got '0'" not in err


def test_seed_zero_alone_and_counts_parse():
    parser = build_parser()
    assert parser.parse_args(["experiment", "highway", "--seeds", "0,"]).seeds == (0,)
    assert parser.parse_args(["experiment", "highway", "--seeds", "2"]).seeds == (0, 1)


def test_python_dash_m_runs_the_cli():
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, "-m", "cil_torchrl.cli", "--version"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0 and done.stdout.startswith("cil-torchrl ")


def test_workers_option_reaches_the_config(tmp_path, capsys):
    args = build_parser().parse_args(["experiment", "highway", "--workers", "3"])
    assert args.workers == 3
    assert build_parser().parse_args(["experiment", "highway"]).workers == 1
    code = main(["experiment", "highway", "--workers", "0", "--out", str(tmp_path / "x")])
    assert code == 2
    assert "workers must be an integer >= 1" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_patience_and_save_policies_reach_the_config(tmp_path, capsys):
    from cil_torchrl.cli.experiment import cell_settings
    from cil_torchrl.pipeline import ExperimentConfig

    parser = build_parser()
    args = parser.parse_args(["experiment", "racetrack"])
    assert (args.patience, args.save_policies) == (ExperimentConfig.patience, False)
    args = parser.parse_args(["experiment", "racetrack", "--patience", "200", "--save-policies"])
    settings = cell_settings(args)
    assert (settings["patience"], settings["save_policies"]) == (200, True)
    code = main(["experiment", "racetrack", "--patience", "0", "--out", str(tmp_path / "x")])
    assert code == 2
    assert "patience must be an integer >= 1" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
