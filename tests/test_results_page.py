"""docs/results.md cites only files that exist: every results file parses, every image is a PNG."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PAGE = REPO / "docs" / "results.md"
_LINK = re.compile(r"(!?)\[[^\]]*\]\(([^)\s]+)\)")
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _local_links() -> list[tuple[bool, Path]]:
    """``(is_image, resolved path)`` of every relative link of the page (no URLs, no anchors)."""
    links = []
    for bang, target in _LINK.findall(PAGE.read_text()):
        if re.match(r"^[a-z]+://", target) or target.startswith("#"):
            continue
        links.append((bang == "!", (PAGE.parent / target.split("#", 1)[0]).resolve()))
    return links


def test_page_exists_and_cites_results_and_images():
    links = _local_links()
    assert any(is_image for is_image, _ in links), "docs/results.md shows no plot"
    assert any(path.suffix == ".json" for _, path in links), "docs/results.md cites no results file"


def _params() -> list:
    if not PAGE.exists():
        return []
    return [
        pytest.param(
            is_image, path, id=str(path.relative_to(REPO)) if REPO in path.parents else str(path)
        )
        for is_image, path in _local_links()
    ]


@pytest.mark.parametrize("is_image,path", _params())
def test_cited_file_exists_and_parses(is_image: bool, path: Path):
    assert path.is_file(), f"docs/results.md links {path}, which does not exist"
    assert REPO in path.parents, f"{path} lies outside the repository"
    if is_image:
        assert path.suffix == ".png", f"image {path} is not a PNG"
    if path.suffix == ".png":
        assert path.read_bytes()[:8] == _PNG_MAGIC, f"{path} is not a PNG file"
    if path.suffix == ".json":
        data = json.loads(path.read_text())
        assert isinstance(data, dict) and data, f"{path} holds no results"


def test_every_cited_run_record_names_its_command():
    records = [path for _, path in _local_links() if path.name == "run.json"]
    assert records, "docs/results.md cites no run.json (command + wall time of an experiment)"
    for path in records:
        record = json.loads(path.read_text())
        # recorded where the scripts lived then (benchmarks/) or live now (experiments/)
        assert record["command"].startswith(("python benchmarks/run_", "python experiments/run_"))
        # "custom": a scale whose sizes were overridden on the command line (recorded in settings)
        assert record["scale"] in ("default", "full", "custom"), path
        assert record["scale"] != "custom" or record["settings"], path
        assert record["wall_time_s"] > 0, path
