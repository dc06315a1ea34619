"""Guard rails of the command line (issue 27): bad input, tampering and interrupts give a clear
error or the right behaviour, before any output folder is claimed and without losing data."""

from __future__ import annotations

import json

import pytest

from cil_torchrl.cli import main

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
