"""Leaderboard rows, scores and rendering, on results of known numbers."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cil_torchrl.benchmark import get_task
from cil_torchrl.benchmark.leaderboard import (
    _current_rows,
    build_leaderboard,
    build_row,
    normalised_scores,
    render_compact,
    render_markdown,
    validate_leaderboard,
)
from cil_torchrl.benchmark.registry import SUPERSEDED


def _method(per_seed, method, view):
    mean = sum(per_seed) / len(per_seed)
    return {
        "mean_return": mean,
        "ci95": [mean - 1, mean + 1],
        "n_seeds": len(per_seed),
        "per_seed": per_seed,
        "method": method,
        "view": view,
    }


def _results(task, causal, naive, oracle=(5.0, [1.0, 9.0])):
    gaps = [c - n for c, n in zip(causal, naive, strict=True)]
    mean = sum(gaps) / len(gaps)
    return {
        "seeds": list(task.seeds),
        "expert": {"mean_return": 100.0, "ci95": [99, 101], "per_seed": [100.0] * 5},
        "causal": _method(causal, "causal-bc", "causal"),
        "naive": _method(naive, "naive-bc", "naive"),
        "random": _method([0.0, 0.0, 0.0, 0.0, 0.0], "random", "naive"),
        "gap": {"mean": mean, "ci95": [mean - 2, mean + 2], "n": 5, "per_seed": gaps},
        "certificate": {"oracle_gap": {"mean": oracle[0], "ci95": oracle[1]}},
    }


def test_the_score_is_zero_for_random_and_100_for_the_expert():
    assert normalised_scores([0.0, 10.0, 5.0], random=0.0, expert=10.0) == [0.0, 100.0, 50.0]
    with pytest.raises(ValueError, match="does not beat the random policy"):
        normalised_scores([1.0], random=2.0, expert=2.0)


def test_a_row_scores_each_seed_against_the_tasks_expert_and_random_returns():
    task = get_task("highway/confounded-h20-v1")
    row = build_row(task, _results(task, [90.0, 92, 94, 96, 98], [80.0, 80, 80, 80, 80]))
    scores = {m["method"]: m["score"]["mean"] for m in row["methods"]}
    assert scores == {"causal-bc": pytest.approx(94.0), "naive-bc": pytest.approx(80.0)}
    assert row["winner"] == "causal-bc" and row["spec_hash"] == task.spec_hash()
    assert row["runner_up"] == "naive-bc" and row["lead"]["mean"] == pytest.approx(14.0)
    assert row["gap"]["mean"] == pytest.approx(14.0) and row["seeds"] == 5
    assert row["check"] == "sign agrees with the oracle gap"
    assert row["random"]["mean"] == 0.0


def test_best_is_named_only_when_its_lead_is_significant():
    from cil_torchrl.benchmark.leaderboard import best_method

    task = get_task("highway/confounded-h20-v1")
    clear = build_row(task, _results(task, [90.0, 92, 94, 96, 98], [80.0, 81, 79, 80, 80]))
    assert best_method(clear) == "causal-bc"
    noisy = build_row(task, _results(task, [90.0, 70, 94, 66, 98], [80.0, 81, 79, 80, 80]))
    assert noisy["winner"] == "naive-bc" or noisy["lead"]["ci95"][0] <= 0
    assert best_method(noisy).startswith("tie: ")


def test_checks_are_reported_as_measured():
    task = get_task("highway/confounded-h20-v1")
    disagrees = build_row(task, _results(task, [80.0] * 5, [90.0] * 5))
    assert disagrees["check"] == "SIGN DISAGREES with the oracle gap"
    control = get_task("highway/confounded-h20-s0-v1")
    flat = build_row(control, _results(control, [80.0] * 5, [80.0] * 5))
    assert flat["check"] == "control: gap contains 0"
    biased = build_row(control, _results(control, [90.0] * 5, [80.0] * 5))
    assert biased["check"] == "control: GAP EXCLUDES 0"


def test_rendering_is_a_function_of_the_json_and_the_compact_table_skips_controls():
    task, control = get_task("highway/confounded-h20-v1"), get_task("highway/confounded-h20-s0-v1")
    board = build_leaderboard(
        [
            build_row(task, _results(task, [90.0, 92, 94, 96, 98], [80.0] * 5)),
            build_row(control, _results(control, [80.0] * 5, [80.0] * 5)),
        ]
    )
    assert render_markdown(board) == render_markdown(validate_leaderboard(dict(board)))
    compact = render_compact(board)
    assert compact.count("\n") == 3 and "`highway/confounded-h20-v1` | 94.0 | 80.0 |" in compact
    full = render_markdown(board)
    assert "`highway/confounded-h20-s0-v1`" in full and "--tasks TASK_ID" in full


def test_a_superseded_task_is_marked_and_leaves_the_compact_table_to_its_successor():
    old = get_task("lunar-lander-continuous/confounded-h300-v1")
    new = get_task(SUPERSEDED[old.id])
    old_row = build_row(old, _results(old, [60.0] * 5, [80.0] * 5))
    assert old_row["check"].endswith("; superseded by " + new.id)
    alone = render_compact(build_leaderboard([old_row]))
    assert f"`{old.id}`" in alone  # no successor on the board: the old row stays
    new_row = build_row(new, _results(new, [90.0, 92, 94, 96, 98], [80.0] * 5))
    assert "superseded" not in new_row["check"]
    board = build_leaderboard([old_row, new_row])
    assert f"`{old.id}`" not in render_compact(board) and f"`{new.id}`" in render_compact(board)
    assert f"`{old.id}`" in render_markdown(board)  # the full table keeps every row
    assert _current_rows(board) == [new_row]  # what the figure draws, like the README's table


def test_a_malformed_board_or_a_repeated_task_is_refused():
    with pytest.raises(ValueError, match=r"leaderboard\[.rows.\]\[0\] is missing .spec_hash."):
        validate_leaderboard({"version": 1, "rows": [{"task": 3}]})
    task = get_task("highway/confounded-h20-v1")
    row = build_row(task, _results(task, [90.0] * 5, [80.0] * 5))
    with pytest.raises(ValueError, match="appears twice"):
        build_leaderboard([row, row])


def test_results_of_other_seeds_are_refused():
    task = get_task("highway/confounded-h20-v1")
    results = {**_results(task, [90.0] * 5, [80.0] * 5), "seeds": [5, 6, 7, 8, 9]}
    with pytest.raises(ValueError, match="ran seeds"):
        build_row(task, results)


def test_no_score_where_the_expert_does_not_beat_random():
    task = get_task("highway/confounded-h20-v1")
    results = _results(task, [90.0] * 5, [80.0] * 5)
    results["random"] = _method([120.0] * 5, "random", "naive")
    row = build_row(task, results)
    assert all(m["score"] is None for m in row["methods"])
    assert row["check"].endswith("the expert does not beat random: no score")


#: the clone's root, which holds README.md and leaderboard/
ROOT = Path(__file__).resolve().parents[2]


def _committed_board():
    return validate_leaderboard(json.loads((ROOT / "leaderboard" / "leaderboard.json").read_text()))


def test_the_readme_table_is_the_committed_leaderboard():
    """README.md's table is what `cil-torchrl benchmark report` renders from leaderboard/."""
    from cil_torchrl.benchmark.leaderboard import readme_block

    board = _committed_board()
    assert readme_block((ROOT / "README.md").read_text()) == render_compact(board)
    assert (ROOT / "leaderboard" / "leaderboard.md").read_text().startswith(render_markdown(board))
    for row in board["rows"]:  # every row is a frozen task of the registry, at its spec
        assert get_task(row["task"]).spec_hash() == row["spec_hash"]
        assert row["seeds"] >= 5


def test_the_committed_leaderboard_is_complete():
    """Every suite task has a row; every π-backdoor `core` task carries DAgger in both views, the
    GAIL family and PPO beside BC (MNIST's surrogate route is a count with nothing to roll in)."""
    from cil_torchrl.benchmark.registry import SUITES

    rows = {row["task"]: row for row in _committed_board()["rows"]}
    assert set(SUITES["all"]) <= set(rows)
    interactive = {"causal-dagger", "naive-dagger", "causal-gail", "gail", "ppo-reward"}
    for task_id in SUITES["core"]:
        if get_task(task_id).route == "pi-backdoor":
            methods = {method["method"] for method in rows[task_id]["methods"]}
            assert {"causal-bc", "naive-bc"} | interactive <= methods, task_id


def test_update_readme_rewrites_only_its_block_and_refuses_a_file_without_one(tmp_path):
    from cil_torchrl.benchmark.leaderboard import README_BEGIN, README_END, update_readme

    task = get_task("highway/confounded-h20-v1")
    board = build_leaderboard([build_row(task, _results(task, [90.0] * 5, [80.0] * 5))])
    readme = tmp_path / "README.md"
    readme.write_text(f"intro\n{README_BEGIN}\nold\n{README_END}\noutro\n")
    assert update_readme(readme, board) is True
    text = readme.read_text()
    assert text.startswith("intro\n") and text.endswith("outro\n") and "old" not in text
    assert update_readme(readme, board) is False
    plain = tmp_path / "plain.md"
    plain.write_text("mine")
    with pytest.raises(ValueError, match="no <!-- leaderboard:begin"):
        update_readme(plain, board)
    assert plain.read_text() == "mine"
