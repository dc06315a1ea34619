"""mkdocs hook: the repository files a guide links to, outside ``docs/``, join the site.

The guides are written to be read in the repository, where ``[run.json](../experiments/...)`` and
``![](../experiments/.../returns.png)`` work. The site is built from ``docs/`` alone, so those links
would be broken there (and fail ``mkdocs build --strict``). This hook copies each such target into
the site under ``_repo/<its path in the repository>`` and points the link at the copy; a linked
Markdown file (a run's ``summary.md``) would become a page of its own with links of its own, so
it is named by its path in the repository instead. Only files that exist and lie inside the
repository are handled; any other link is left as it is, so ``--strict`` still reports it.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

from mkdocs.structure.files import File

#: a markdown link or image whose target leaves the page's folder by ``../``
_LINK = re.compile(
    r"(?P<bang>!?)\[(?P<text>(?:[^\[\]\n]|\[[^\]\n]*\])*)\]\((?P<target>\.\./[^)\s#]+)(?P<anchor>#[^)\s]*)?\)"
)
_PREFIX = "_repo"


def _outside_target(page_dir: Path, target: str, docs_dir: Path, root: Path) -> Path | None:
    """The repository file ``target`` names, if it exists outside ``docs_dir``, else ``None``."""
    path = (page_dir / target).resolve()
    if path.is_relative_to(docs_dir) or not path.is_relative_to(root) or not path.is_file():
        return None
    return path


def _copied(path: Path) -> bool:
    """Whether a linked repository file joins the site (Markdown is named, not copied)."""
    return path.suffix != ".md"


def _dirs(config) -> tuple[Path, Path]:  # noqa: ANN001 (mkdocs' config object)
    docs_dir = Path(config["docs_dir"]).resolve()
    return docs_dir, docs_dir.parent


def on_files(files, config):  # noqa: ANN001, ANN201 (mkdocs' hook API)
    docs_dir, root = _dirs(config)
    wanted: set[Path] = set()
    for page in docs_dir.rglob("*.md"):
        for match in _LINK.finditer(page.read_text(encoding="utf-8")):
            target = _outside_target(page.parent, match["target"], docs_dir, root)
            if target is not None and _copied(target):
                wanted.add(target)
    for target in sorted(wanted):
        uri = f"{_PREFIX}/{target.relative_to(root).as_posix()}"
        files.append(File.generated(config, uri, abs_src_path=str(target)))
    return files


def on_page_markdown(markdown: str, page, config, files) -> str:  # noqa: ANN001 (mkdocs' hook API)
    docs_dir, root = _dirs(config)
    page_dir = (docs_dir / page.file.src_uri).parent

    def replace(match: re.Match[str]) -> str:
        target = _outside_target(page_dir, match["target"], docs_dir, root)
        if target is None:
            return match[0]
        if not _copied(target):
            return f"{match['text']} (`{target.relative_to(root).as_posix()}` in the repository)"
        copy = docs_dir / _PREFIX / target.relative_to(root)
        link = Path(os.path.relpath(copy, page_dir)).as_posix()
        return f"{match['bang']}[{match['text']}]({link}{match['anchor'] or ''})"

    return _LINK.sub(replace, markdown)
