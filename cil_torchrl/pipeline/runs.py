"""Run folders that are atomic, resumable and never overwritten silently.

A *run folder* is the ``--out`` of one experiment. Its life:

1. :meth:`RunFolder.open` claims the folder for a configuration (identified by
   :func:`config_hash`): an absent or empty folder is claimed, a folder already holding the same
   configuration is resumed (or found complete), a folder holding anything else is refused unless
   ``force=True``, which clears it first. Only a folder whose run marker is valid is ever
   cleared (:func:`check_run_marker`: a claim file :data:`CLAIM_FILENAME` of this library with
   its manifest of what the library wrote, and a ``results.json``, if any, that parses as this
   library's results of that same run), and only the top-level entries of the manifest are
   deleted: ``force`` never deletes a file or folder the library did not create. Inside the
   folders it creates (:data:`LIBRARY_FOLDERS`) it deletes only the files its :class:`Ledger`
   lists, the files the library wrote there, so a file of yours is safe anywhere in the folder.
   (A run claimed before the ledger existed has none; its library folders go whole.) A symlink
   anywhere inside the folder is refused (:func:`refuse_symlinks`): a run never writes through
   one.
2. The outputs are written into a staging folder inside it (:meth:`RunFolder.staging`) and
   :meth:`RunFolder.commit` renames them into place, ``results.json`` last: ``results.json`` is
   the marker of a complete run, so a run killed at any point leaves either no ``results.json``
   or a complete folder. Files get the ordinary ``0o666 & ~umask`` mode (``0644`` under the
   usual umask), like every other file the run writes.
3. While it runs, :meth:`RunFolder.dashboard` holds its dashboard (wandb, TensorBoard, CSV):
   anything but a clean finish closes the dashboard's run as failed (exit code ``130`` for an
   interrupt), so an unfinished run never looks complete; :meth:`RunFolder.publish` writes the
   plots, ``summary.md`` and the dashboard's evaluation scalars, then commits.
4. Work that outlives an interruption goes to a :class:`RunCache` (by default ``OUT/cache``):
   expert datasets and each training seed's results, keyed by the hash of exactly the settings
   that determine them, so a resumed run (or another cell of a sweep sharing the cache) skips
   what is already done.

Every write is *temporary file, then* :func:`os.replace` (or a folder rename), so concurrent
writers of one cache entry (two sweep cells) both end with one complete entry.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import pickle
import shutil
import tempfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import torch
from tensordict import TensorDictBase

from cil_torchrl._io import atomic_write_text, temporary_sibling
from cil_torchrl._signals import interrupts_kept
from cil_torchrl.data.dataset import ExpertDataset
from cil_torchrl.evaluation.logging import Dashboard
from cil_torchrl.evaluation.report import (
    RESULTS_FILENAME,
    load_results,
    to_jsonable,
    write_results,
    write_summary,
)

__all__ = [
    "CLAIM_FILENAME",
    "LIBRARY_FOLDERS",
    "LEDGER_FILENAME",
    "Ledger",
    "check_run_marker",
    "refuse_symlinks",
    "RunState",
    "RunConflictError",
    "RESULTS_VERSION",
    "config_hash",
    "field_defaults",
    "RunFolder",
    "RunCache",
]

#: the file that claims a folder for one configuration (written when a run starts)
CLAIM_FILENAME = ".cil-run.json"
_STAGING_PREFIX = ".staging-"
#: the folders a run creates inside its (then empty) ``--out``: listed in every new manifest
LIBRARY_FOLDERS = ("cache", "logs", "data", "policies")
#: the run folder's record of the files the library wrote inside :data:`LIBRARY_FOLDERS`
LEDGER_FILENAME = ".cil-written"
#: the claim file's key listing the top-level entries the library wrote (the manifest)
_MANIFEST_KEY = "written"
_HASH_CHARS = 16

#: the version of what a configuration's run computes and writes, part of every config hash:
#: bump it when a code change makes an unchanged configuration produce other numbers or another
#: results layout, so that no finished run of the old code is taken for one of the new code
RESULTS_VERSION = 1

RunState = Literal["new", "resume", "complete"]


class RunConflictError(ValueError):
    """The output folder holds something other than this configuration's run.

    Examples:
        >>> import tempfile, pathlib
        >>> folder = pathlib.Path(tempfile.mkdtemp())
        >>> _ = (folder / "notes.txt").write_text("mine")
        >>> try:
        ...     RunFolder(folder, {"lr": 0.001}).clear()
        ... except RunConflictError as err:
        ...     print("refused; notes kept:", (folder / "notes.txt").exists())
        refused; notes kept: True
    """


class Ledger:
    """The record of every file the library wrote inside a run folder's :data:`LIBRARY_FOLDERS`.

    One line per file, its path relative to the run folder as a JSON string, appended with a
    single ``O_APPEND`` write, so processes writing into one run never interleave a line. A
    file is recorded *after* it lands: a crash in between leaves a file of the library
    unrecorded, which ``force`` then keeps, and never records one of yours.

    Args:
        folder: the run folder (the ledger is its :data:`LEDGER_FILENAME`).

    Examples:
        >>> import tempfile, pathlib
        >>> out = pathlib.Path(tempfile.mkdtemp())
        >>> (out / "cache" / "seeds").mkdir(parents=True)
        >>> _ = (out / "cache" / "seeds" / "a.pt").write_bytes(b"x")
        >>> ledger = Ledger(out)
        >>> ledger.record(out / "cache")
        >>> sorted(ledger.files())
        ['cache/seeds/a.pt']
    """

    def __init__(self, folder: str | os.PathLike) -> None:
        self.folder = Path(folder)
        self.path = self.folder / LEDGER_FILENAME

    def start(self) -> None:
        """Creates the (empty) ledger: a run folder that has one lists every library file."""
        self.path.touch()

    def record(self, *paths: str | os.PathLike) -> None:
        """Records the files ``paths`` name: a file (or link) itself, a folder every file and
        link under it."""
        names = []
        for path in map(Path, paths):
            if path.is_dir() and not path.is_symlink():
                names += sorted(_files_under(path))
            elif path.exists() or path.is_symlink():
                names.append(path)
        if not names:
            return
        # led by a newline, so a line a crash cut short ends there and spoils no other
        text = "".join("\n" + json.dumps(n.relative_to(self.folder).as_posix()) for n in names)
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
        try:
            os.write(fd, text.encode())
        finally:
            os.close(fd)

    def files(self) -> set[str]:
        """The recorded paths (relative to the folder); a line that is no path is skipped."""
        if not self.path.is_file():
            return set()
        names = set()
        for line in self.path.read_text(encoding="utf-8", errors="replace").splitlines():
            try:
                name = json.loads(line)
            except json.JSONDecodeError:
                continue  # a line cut short by a crash
            if (
                isinstance(name, str)
                and ".." not in Path(name).parts
                and not Path(name).is_absolute()
            ):
                names.add(name)
        return names

    def remove(self, folder: str | os.PathLike, recorded: set[str] | None = None) -> None:
        """Deletes the recorded files under ``folder``, then each folder that held one and is
        left empty (``folder`` too); whatever else is in there stays. Without a ledger (a run
        claimed before it existed) nothing tells the run's files from yours: ``folder`` goes
        whole, as it always did.

        Args:
            folder: a folder inside the run folder.
            recorded: :meth:`files`, when the caller has read them already.
        """
        folder = Path(folder)
        if not self.path.is_file():  # a run claimed before the ledger existed: it goes whole
            shutil.rmtree(folder)
            return
        recorded = self.files() if recorded is None else recorded
        emptied = set()
        for path in sorted(_files_under(folder)):
            if path.relative_to(self.folder).as_posix() in recorded:
                path.unlink()
                emptied.update(p for p in path.parents if p.is_relative_to(folder))
        for path in sorted(emptied, key=lambda p: len(p.parts), reverse=True):
            with contextlib.suppress(OSError):  # not empty: it holds something of yours
                path.rmdir()

    @contextlib.contextmanager
    def new_files(self, folder: str | os.PathLike) -> Iterator[None]:
        """Records the files that appear under ``folder`` while the block runs (for writers
        the library does not control, such as a dashboard's), however the block ends."""
        folder = Path(folder)
        before = _files_under(folder)
        try:
            yield
        finally:
            self.record(*sorted(_files_under(folder) - before))


def _files_under(folder: Path) -> set[Path]:
    """Every file and link under ``folder`` (links not followed)."""
    if not folder.is_dir():
        return set()
    found = set()
    for root, dirs, files in os.walk(folder):
        found.update(Path(root) / n for n in files)
        found.update(Path(root) / n for n in dirs if (Path(root) / n).is_symlink())
    return found


def field_defaults(cls: type) -> dict[str, Any]:
    """The default of every field of the dataclass ``cls`` that has one (factories called).

    Examples:
        >>> import dataclasses
        >>> @dataclasses.dataclass
        ... class Settings:
        ...     lr: float = 1e-3
        ...     hidden: list = dataclasses.field(default_factory=lambda: [64])
        >>> field_defaults(Settings)
        {'lr': 0.001, 'hidden': [64]}
    """
    defaults = {}
    for field in dataclasses.fields(cls):
        if field.default is not dataclasses.MISSING:
            defaults[field.name] = field.default
        elif field.default_factory is not dataclasses.MISSING:
            defaults[field.name] = field.default_factory()
    return defaults


def config_hash(
    config: Mapping[str, Any],
    exclude: Sequence[str] = (),
    defaults: Mapping[str, Any] | None = None,
) -> str:
    """A short SHA-256 of the settings that make ``config``'s results, and the results version.

    What is hashed is the canonical JSON of :data:`RESULTS_VERSION` and of the settings of
    ``config`` that are neither in ``exclude`` nor equal to their value in ``defaults``. A
    setting at its default is thus absent from the hash: adding a new setting whose default
    keeps the old behaviour leaves every existing hash (and every finished run) valid, while a
    setting given another value changes it. Key order, tuples vs lists and sets are normalised
    (:func:`~cil_torchrl.evaluation.to_jsonable`), so equal settings always hash alike. A code
    change that alters what an unchanged configuration computes must bump
    :data:`RESULTS_VERSION`, which changes every hash.

    Examples:
        >>> a = config_hash({"lr": 0.001, "seeds": (0, 1)})
        >>> a == config_hash({"seeds": [0, 1], "lr": 1e-3})
        True
        >>> config_hash({"lr": 0.001, "out": "a"}, exclude=["out"]) == config_hash({"lr": 0.001})
        True
        >>> defaults = {"lr": 0.001, "new_setting": 3}
        >>> config_hash({"lr": 0.001}, defaults=defaults) == config_hash({}, defaults=defaults)
        True
        >>> config_hash({"lr": 0.001, "new_setting": 3}, defaults=defaults) == config_hash(
        ...     {"lr": 0.001}, defaults=defaults
        ... )
        True
        >>> len(config_hash({}))
        16
    """
    settings = to_jsonable(dict(config), "config")
    base = {} if defaults is None else to_jsonable(dict(defaults), "defaults")
    kept = {
        key: value
        for key, value in settings.items()
        if key not in set(exclude) and not (key in base and base[key] == value)
    }
    payload = {"results_version": RESULTS_VERSION, "settings": kept}
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:_HASH_CHARS]


def refuse_symlinks(path: str | os.PathLike, what: str = "--out") -> None:
    """Raises when a symbolic link inside the folder ``path`` leads out of it.

    A run writes into, resumes from and clears its folder: through such a link it would write
    into (or, with ``force``, unlink) something outside it. Links that stay inside the folder
    (wandb's own ``logs/wandb/latest-run``) are harmless, and the inside of any ``logs/wandb``
    is wandb's to lay out (it links its core log to the user's cache); ``path`` itself may be a
    link.

    Raises:
        RunConflictError: naming the first such link.

    Examples:
        >>> import os, tempfile, pathlib
        >>> folder = pathlib.Path(tempfile.mkdtemp())
        >>> os.symlink(tempfile.gettempdir(), folder / "cache")
        >>> refuse_symlinks(folder)
        Traceback (most recent call last):
        ...
        cil_torchrl.pipeline.runs.RunConflictError: --out ... holds a symbolic link, cache ...
    """
    root = Path(path)
    if not root.is_dir():
        return
    real = root.resolve()
    for parent, folders, files in os.walk(root):
        if Path(parent).name == "logs" and "wandb" in folders:  # checked, not walked
            folders.remove("wandb")
            files = [*files, "wandb"]
        for name in sorted([*folders, *files]):
            entry = Path(parent) / name
            if entry.is_symlink() and not entry.resolve().is_relative_to(real):
                raise RunConflictError(
                    f"{what} {root} holds a symbolic link, {entry.relative_to(root)} -> "
                    f"{os.readlink(entry)}, that leads out of it; a run never writes through "
                    f"such links: replace it with a real folder or choose another {what}"
                )


def _manifest_entry(name: Any) -> bool:
    """Whether ``name`` is a top-level entry name a manifest may list (no path, no parent)."""
    return isinstance(name, str) and name not in ("", ".", "..") and "/" not in name


def check_run_marker(path: str | os.PathLike) -> dict[str, Any]:
    """The claim of a folder a run of this library wrote, verified; raises otherwise.

    The marker is valid when the claim file :data:`CLAIM_FILENAME` is a JSON object with a
    ``config_hash`` (16 hex digits) and a manifest (``"written"``: the top-level entries the
    library wrote there), and ``results.json``, when present, is this library's results
    (:func:`~cil_torchrl.evaluation.load_results`) of that same ``config_hash``.

    Returns:
        The claim: ``config_hash``, ``config`` and ``written``.

    Raises:
        RunConflictError: the reason the folder is no verifiable run of this library.

    Examples:
        >>> import tempfile, pathlib
        >>> folder = pathlib.Path(tempfile.mkdtemp())
        >>> _ = (folder / "results.json").write_text('{"accuracy": 0.9}')
        >>> check_run_marker(folder)
        Traceback (most recent call last):
        ...
        cil_torchrl.pipeline.runs.RunConflictError: it has no claim file .cil-run.json ...
    """
    root = Path(path)
    claim_path = root / CLAIM_FILENAME
    if not claim_path.is_file() or claim_path.is_symlink():
        raise RunConflictError(f"it has no claim file {CLAIM_FILENAME} of a cil-torchrl run")
    try:
        claim = json.loads(claim_path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise RunConflictError(f"its {CLAIM_FILENAME} is not JSON: {err}") from None
    digest = claim.get("config_hash") if isinstance(claim, dict) else None
    if not (
        isinstance(digest, str)
        and len(digest) == _HASH_CHARS
        and all(c in "0123456789abcdef" for c in digest)
    ):
        raise RunConflictError(f"its {CLAIM_FILENAME} holds no config hash of a cil-torchrl run")
    written = claim.get(_MANIFEST_KEY)
    if not isinstance(written, list) or not all(_manifest_entry(n) for n in written):
        raise RunConflictError(
            f"its {CLAIM_FILENAME} lists no files the run wrote (an older cil-torchrl, or "
            "edited), so cil-torchrl cannot tell its files from yours"
        )
    results = root / RESULTS_FILENAME
    if results.exists():
        try:
            finished = load_results(results).get("config_hash")
        except (ValueError, OSError) as err:
            raise RunConflictError(
                f"its {RESULTS_FILENAME} is not a cil-torchrl run's: {err}"
            ) from None
        if finished != digest:
            raise RunConflictError(
                f"its {RESULTS_FILENAME} is of config hash {finished!r}, its claim of {digest!r}"
            )
    return claim


class RunFolder:
    """The ``--out`` folder of one run of one configuration.

    Args:
        path: the folder (created by :meth:`open` if absent).
        config: the run's JSON-able settings, stored in the claim file and hashed.
        exclude: keys of ``config`` that change no output (e.g. ``"out"``, ``"progress"``); they
            are stored but not hashed.
        defaults: the settings' defaults: a setting at its default is left out of the hash
            (:func:`config_hash`), so a new setting with a default keeps finished runs valid.

    Examples:
        >>> import tempfile, pathlib
        >>> out = pathlib.Path(tempfile.mkdtemp()) / "run"
        >>> run = RunFolder(out, {"lr": 0.001})
        >>> run.open()
        'new'
        >>> with run.staging() as stage:
        ...     _ = (stage / "summary.md").write_text("# done")
        ...     path = run.commit(
        ...         stage,
        ...         {
        ...             "env": "toy",
        ...             "horizon": 1,
        ...             "episodes": 1,
        ...             "seeds": [0],
        ...             "z_sets": {},
        ...             "expert": {"mean_return": 1.0, "ci95": [None, None]},
        ...             "causal": {"mean_return": 1.0, "ci95": [None, None]},
        ...             "naive": {"mean_return": 0.5, "ci95": [None, None]},
        ...         },
        ...     )
        >>> sorted(p.name for p in out.iterdir())
        ['.cil-run.json', '.cil-written', 'results.json', 'summary.md']
        >>> RunFolder(out, {"lr": 0.001}).open()
        'complete'
        >>> RunFolder(out, {"lr": 0.01}).open()
        Traceback (most recent call last):
        ...
        cil_torchrl.pipeline.runs.RunConflictError: ... --force to delete what that run wrote (...
    """

    def __init__(
        self,
        path: str | os.PathLike,
        config: Mapping[str, Any],
        exclude: Sequence[str] = (),
        defaults: Mapping[str, Any] | None = None,
    ) -> None:
        self.path = Path(path)
        self.config = to_jsonable(dict(config), "config")
        self.defaults = dict(defaults or {})
        self.hash = config_hash(self.config, exclude, self.defaults)

    @property
    def results_path(self) -> Path:
        """``OUT/results.json``, present only when the run is complete."""
        return self.path / RESULTS_FILENAME

    def _claimed_hash(self) -> str | None:
        """The hash the folder is claimed for (its claim file's), if any."""
        claim = self.path / CLAIM_FILENAME
        if claim.is_file():
            try:
                return json.loads(claim.read_text(encoding="utf-8")).get("config_hash")
            except (json.JSONDecodeError, UnicodeDecodeError, AttributeError):
                return None
        return None

    def is_run_folder(self) -> bool:
        """Whether a run of this library verifiably wrote this folder (:func:`check_run_marker`)."""
        try:
            check_run_marker(self.path)
        except RunConflictError:
            return False
        return True

    def state(self) -> RunState | None:
        """``"new"`` (absent or empty), ``"resume"`` (this config, unfinished), ``"complete"``
        (this config, finished) or ``None`` (anything else: another config, or not a run)."""
        if not self.path.exists() or (self.path.is_dir() and not any(self.path.iterdir())):
            return "new"
        if not self.path.is_dir() or self._claimed_hash() != self.hash:
            return None
        if self.results_path.is_file():
            try:
                if load_results(self.results_path).get("config_hash") == self.hash:
                    return "complete"
            except ValueError:
                pass  # a corrupt results.json is no marker: the run is redone
        return "resume"

    def open(self, force: bool = False) -> RunState:
        """Claims the folder for this configuration.

        Args:
            force: clear a run folder of another configuration (its manifest's entries only)
                and start over.

        Returns:
            ``"new"``, ``"resume"`` or ``"complete"`` (nothing to do).

        Raises:
            RunConflictError: the folder holds a symbolic link, another configuration's run
                (without ``force``), or anything that is no verifiable run of this library
                (always: ``force`` never deletes what the library did not create).
        """
        refuse_symlinks(self.path)
        state = self.state()
        if state is None:
            if not self.path.is_dir():
                raise RunConflictError(f"--out {self.path} exists and is not a folder")
            try:
                claim = check_run_marker(self.path)
            except RunConflictError as err:
                raise RunConflictError(
                    f"--out {self.path} is not empty and holds no verifiable cil-torchrl run "
                    f"({err}); choose a new or empty folder. Nothing was changed, and --force "
                    "would not change that: it clears only what a run of this library wrote"
                ) from None
            if not force:
                listed = ", ".join(sorted(claim[_MANIFEST_KEY]))
                raise RunConflictError(
                    f"--out {self.path} holds a run of another configuration (config hash "
                    f"{claim['config_hash']}, this one is {self.hash}); choose another --out, or "
                    f"pass --force to delete what that run wrote ({listed}) and start over "
                    "(inside its folders, only the files it wrote; nothing else is touched)"
                )
            self.clear()
            state = "new"
        if state != "complete":
            self.path.mkdir(parents=True, exist_ok=True)
            self._write_claim((*LIBRARY_FOLDERS, LEDGER_FILENAME) if state == "new" else ())
            if state == "new":
                self.ledger.start()
        return state

    @property
    def ledger(self) -> Ledger:
        """The record of the files the run writes inside its :data:`LIBRARY_FOLDERS`."""
        return Ledger(self.path)

    def _written(self) -> list[str]:
        """The manifest of the folder's current claim (empty when there is none)."""
        try:
            return list(check_run_marker(self.path)[_MANIFEST_KEY])
        except RunConflictError:
            return []

    def _write_claim(self, written: Sequence[str]) -> None:
        """(Re)writes the claim file, its manifest the old one's plus ``written``."""
        names = sorted({*self._written(), CLAIM_FILENAME, *written})
        claim = {"config_hash": self.hash, "config": self.config, _MANIFEST_KEY: names}
        atomic_write_text(self.path / CLAIM_FILENAME, json.dumps(claim, indent=2) + "\n")

    def clear(self) -> None:
        """Deletes what the folder's run wrote: the entries of its manifest, and nothing else.

        Top-level files and folders the library did not create (not in the manifest) are kept.
        Inside a folder it created (:data:`LIBRARY_FOLDERS`, or one a commit created) only the
        files of the :attr:`ledger` are deleted, then the folders they leave empty. (A run
        claimed before the ledger existed has none: its folders go whole.)

        Raises:
            RunConflictError: the folder's run marker is not valid (:func:`check_run_marker`),
                or it holds a symbolic link.
        """
        refuse_symlinks(self.path)
        try:
            written = check_run_marker(self.path)[_MANIFEST_KEY]
        except RunConflictError as err:
            raise RunConflictError(f"refusing to clear {self.path}: {err}") from None
        ledger = self.ledger
        recorded = ledger.files()
        # the completion marker goes first, so a clear cut short never leaves a stale "complete" run
        self.results_path.unlink(missing_ok=True)
        staged = [p.name for p in self.path.glob(f"{_STAGING_PREFIX}*") if p.is_dir()]
        last = (LEDGER_FILENAME, CLAIM_FILENAME)  # the records go after what they record
        for name in sorted({*written, *staged}, key=lambda n: last.index(n) if n in last else -1):
            entry = self.path / name
            if name in staged:  # a staging folder is the library's alone, made and named by it
                shutil.rmtree(entry)
            elif entry.is_dir() and not entry.is_symlink():
                ledger.remove(entry, recorded)
            elif entry.exists():
                entry.unlink()

    @contextlib.contextmanager
    def staging(self) -> Iterator[Path]:
        """A fresh staging folder inside the run folder, removed on exit (committed or not)."""
        stage = Path(tempfile.mkdtemp(dir=self.path, prefix=_STAGING_PREFIX))
        try:
            yield stage
        finally:
            shutil.rmtree(stage, ignore_errors=True)

    def commit(self, stage: Path, results: Mapping[str, Any]) -> Path:
        """Moves the staged files into place, then writes ``results.json`` (with the config hash).

        Returns:
            The path of ``results.json``.
        """
        files = sorted(p for p in stage.rglob("*") if p.is_file())
        # listed before they land, so a commit cut short leaves nothing unlisted
        self._write_claim([*{f.relative_to(stage).parts[0] for f in files}, RESULTS_FILENAME])
        for file in files:
            target = self.path / file.relative_to(stage)
            target.parent.mkdir(parents=True, exist_ok=True)
            os.replace(file, target)
            if len(file.relative_to(stage).parts) > 1:  # inside a folder: the ledger's to list
                self.ledger.record(target)
        # written last (and synced with the folder): the marker of a complete run
        return write_results(self.path, {**results, "config_hash": self.hash})

    @contextlib.contextmanager
    def dashboard(self, kind: str, name: str, group: str | None = None) -> Iterator[Dashboard]:
        """The run's dashboard under ``OUT/logs``, closed as failed unless the block finishes.

        Args:
            kind: the logger (``"wandb"``, ``"csv"``, ``"tensorboard"``, ``"none"``).
            name: the run's name on the dashboard.
            group: the wandb group (a sweep's id), so the dashboard shows the grid.

        The dashboard's config is this folder's config and hash. An interrupt
        (:class:`KeyboardInterrupt`) closes the run with exit code ``130``, any other error with
        ``1``; both propagate.
        """
        options = {"group": group} if group is not None and kind == "wandb" else {}
        config = {**self.config, "config_hash": self.hash}
        with self.ledger.new_files(self.path / "logs"):  # the dashboard's files: its own layout
            dash = Dashboard.create(kind, name, self.path / "logs", config=config, **options)
            exit_code = 1  # anything but a clean finish marks the dashboard's run failed
            try:
                with interrupts_kept():  # an interrupt inside a TorchRL loss stays one
                    yield dash
                exit_code = 0
            except KeyboardInterrupt:
                exit_code = 130
                raise
            finally:
                dash.finish(exit_code)

    def publish(
        self,
        dash: Dashboard,
        results: Mapping[str, Any],
        draw: Callable[[Path], Mapping[str, str | os.PathLike]],
    ) -> Path:
        """Writes the run's outputs and commits them (``results.json`` last).

        ``draw(stage)`` writes the plots into the staging folder and returns them (title ->
        path); ``summary.md`` shows them; the dashboard gets the evaluation results (as a table
        and as scalars) and every plot.

        Returns:
            The path of ``results.json``.
        """
        results = {**results, "config_hash": self.hash}
        with self.staging() as stage:
            plots = draw(stage)
            write_summary(stage, results, plots)
            dash.log_results(results)
            for path in plots.values():
                dash.log_image(Path(path).stem, path)
            return self.commit(stage, results)


def _load_cached(path: Path) -> dict[str, Any]:
    """A cached seed result, read with ``weights_only=True`` (no pickled object runs code).

    Raises:
        ValueError: naming the file, for anything this library does not write there (a
            pickled object, a truncated or foreign file). Torch's own advice to retry with
            ``weights_only=False`` is left out: that would run whatever the file holds.
    """
    try:
        value = torch.load(path, weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError, ValueError) as err:
        lines = [line.strip() for line in str(err).splitlines()]
        detail = next((line for line in lines if "WeightsUnpickler error:" in line), "")
        detail = detail.split("Please use")[0].replace("WeightsUnpickler error:", "").strip()
        detail = detail or next((line for line in lines if line), type(err).__name__)
        if "weights_only" in detail:
            detail = type(err).__name__
        raise ValueError(
            f"the cached seed result {path} is not one cil-torchrl wrote ({detail}); it was not "
            "loaded, and nothing in it ran. Remove that file to recompute the seed"
        ) from None
    if not isinstance(value, dict):
        raise ValueError(
            f"the cached seed result {path} holds a {type(value).__name__}, not a dict"
        )
    return value


class RunCache:
    """Expert datasets and per-seed results that survive an interrupted run.

    Entries are keyed by :func:`config_hash` of the settings that determine them; they are
    written atomically, so a half-written entry is never read.

    Args:
        root: the cache folder (created on first write).
        ledger: the run folder's :class:`Ledger`, when the cache is that run's ``cache/``: every
            entry written is recorded there.

    Examples:
        >>> import tempfile, torch
        >>> cache = RunCache(tempfile.mkdtemp())
        >>> calls = []
        >>> def compute():
        ...     calls.append(1)
        ...     return {"returns": torch.arange(3.0)}
        >>> first = cache.seed_result("abc", compute)
        >>> again = cache.seed_result("abc", compute)
        >>> len(calls), torch.equal(first["returns"], again["returns"])
        (1, True)
    """

    def __init__(self, root: str | os.PathLike, ledger: Ledger | None = None) -> None:
        self.root = Path(root)
        self.ledger = ledger

    def _record(self, path: Path) -> None:
        if self.ledger is not None:
            self.ledger.record(path)

    def _seed_path(self, key: str) -> Path:
        return self.root / "seeds" / f"{key}.pt"

    def _expert_path(self, key: str) -> Path:
        return self.root / "expert" / key

    def has_seed_result(self, key: str) -> bool:
        """Whether the per-seed result ``key`` is cached."""
        return self._seed_path(key).is_file()

    def has_expert_data(self, key: str) -> bool:
        """Whether the expert episodes ``key`` are cached."""
        return self._expert_path(key).is_dir()

    def seed_result(self, key: str, compute: Callable[[], Mapping[str, Any]]) -> dict[str, Any]:
        """The cached result ``key`` (tensors, lists, numbers, strings), else ``compute()``,
        stored."""
        path = self._seed_path(key)
        if path.is_file():
            return _load_cached(path)
        value = dict(compute())
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = temporary_sibling(path)
        try:
            torch.save(value, tmp)
            os.replace(tmp, path)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        self._record(path)
        return value

    def expert_data(
        self, key: str, collect: Callable[[], TensorDictBase], metadata: Mapping[str, Any]
    ) -> TensorDictBase:
        """The cached expert episodes ``key`` (verified on load), else ``collect()``, stored."""
        path = self._expert_path(key)
        if path.is_dir():
            return ExpertDataset.load(path).episodes
        episodes = collect()
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = temporary_sibling(path)
        tmp.mkdir()
        try:
            ExpertDataset(episodes, metadata).save(tmp)
            try:
                tmp.rename(path)
            except OSError:
                if not path.is_dir():  # another writer got there first otherwise: keep theirs
                    raise
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        self._record(path)  # recorded twice if two writers raced: one line more, same file
        return episodes
