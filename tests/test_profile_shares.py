"""benchmarks/profile_shares.py: the summary docs/results.md quotes, from py-spy's raw stacks."""

from __future__ import annotations

import pytest

from tests.conftest import load_script

profile_shares = load_script("benchmarks/profile_shares.py")

STACKS = [
    "<module> (/x/bin/cil-torchrl:8);collect_episodes (/r/cil_torchrl/data/collect.py:40);"
    "_tick (/r/cil_torchrl/envs/backends/torch_traffic.py:700) 6",
    "<module> (/x/bin/cil-torchrl:8);certify (/r/cil_torchrl/evaluation/certificate.py:420);"
    "collect_episodes (/r/cil_torchrl/data/collect.py:40);"
    "collisions (/r/cil_torchrl/envs/backends/_torch_road.py:300) 2",
    "<module> (/x/bin/cil-torchrl:8);fit_bc (/r/cil_torchrl/policies/fit.py:90);"
    "step (/v/site-packages/torch/optim/adam.py:200) 1",
    " 1",  # py-spy's idle sample: no Python frame
]


def test_parts_are_inclusive_and_self_time_goes_to_the_leaf():
    s = profile_shares.shares(STACKS)
    assert s.total == 10
    assert s.parts["rollouts (collect_episodes)"] == 8
    assert s.parts["certificate (certify)"] == 2
    assert s.parts["torch simulator (envs/backends/)"] == 8
    assert s.parts["optimiser (torch/optim/)"] == 1
    assert s.files["cil_torchrl/envs/backends/torch_traffic.py"] == 6
    assert s.files["torch/optim/adam.py"] == 1  # the machine's prefix is cut
    assert s.packages == {"cil_torchrl": 8, "torch": 1, "?": 1}
    assert s.functions["(no Python frame) (?)"] == 1
    lines = s.lines(top=2)
    assert lines[0] == "samples: 10" and " 80.0 %  rollouts (collect_episodes)" in lines


def test_bad_lines_and_empty_profiles_are_refused():
    with pytest.raises(ValueError, match="line 2 is not 'stack count'"):
        profile_shares.shares([STACKS[0], "main (a.py:1) lots"])
    with pytest.raises(ValueError, match="no samples"):
        profile_shares.shares(["", "  "])


def test_the_command_line_refuses_a_missing_file(tmp_path, capsys):
    with pytest.raises(SystemExit):
        profile_shares.main([str(tmp_path / "absent.txt")])
    assert "no such file" in capsys.readouterr().err
    stacks = tmp_path / "stacks.txt"
    stacks.write_text("\n".join(STACKS) + "\n")
    profile_shares.main([str(stacks), "--top", "3"])
    assert "60.0 %  cil_torchrl/envs/backends/torch_traffic.py" in capsys.readouterr().out


def test_its_examples_run():
    import doctest

    assert doctest.testmod(profile_shares).failed == 0
