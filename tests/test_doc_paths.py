"""The README and docs/ name no absolute path of a development machine: a reader has none of them
(outputs are relative to the working folder, design notes live in the repository or are named,
not linked)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PAGES = sorted([REPO / "README.md", *(REPO / "docs").rglob("*.md")])

#: an absolute path into a machine's own folders (POSIX home / work / scratch roots, a Windows
#: drive), not part of a URL or a longer word
MACHINE_PATH = re.compile(
    r"(?<![\w.:/~-])(?:/(?:work|home|Users|tmp|mnt|root|scratch|srv|data|opt)/[\w.-]+"
    r"|[A-Za-z]:\\[\w.-]+)"
)


def test_the_pattern_finds_machine_paths_and_only_them():
    found = MACHINE_PATH.findall(
        "out /work/runs/a, /home/me/x, C:\\Users\\me; not https://a.org/work/x, ~/work/x, "
        "runs/work/x, outputs/tmp/y or $MINARI_DATASETS_PATH/x"
    )
    assert found == ["/work/runs", "/home/me", "C:\\Users"]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(REPO)))
def test_no_machine_path(page: Path):
    hits = [
        f"{page.relative_to(REPO)}:{n}: {match.group(0)}"
        for n, line in enumerate(page.read_text().splitlines(), 1)
        for match in MACHINE_PATH.finditer(line)
    ]
    assert not hits, "absolute machine paths:\n" + "\n".join(hits)
