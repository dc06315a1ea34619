"""Where a run's time goes: shares of a py-spy sampling profile, by the project's own parts.

Record a profile of any command in py-spy's collapsed-stack format, then summarise it::

    py-spy record --rate 40 --format raw -o stacks.txt -- cil-torchrl experiment highway ...
    python benchmarks/profile_shares.py stacks.txt [--top 20]

It prints the share of samples whose stack passes through each part (rollouts, the certificate,
the torch simulator, BC fitting, ...: inclusive, so the shares overlap), then the self time of
the top packages (``torch``, ``tensordict``, ``torchrl``, ...), files and functions. TensorDict's
and TorchRL's costs are read from the self times: their frames wrap most of a run's stacks.
docs/results.md, *The 60 s target, accounted*, quotes its output for the paper-scale highway seed.
"""

from __future__ import annotations

import argparse
import re
from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

__all__ = ["PARTS", "Shares", "main", "shares"]

#: part of a run -> a regular expression one of its stack frames matches
PARTS: Mapping[str, str] = {
    "rollouts (collect_episodes)": r"\bcollect_episodes\b",
    "certificate (certify)": r"\bcertify\b",
    "torch simulator (envs/backends/)": r"cil_torchrl/envs/backends/",
    "BC fitting (fit_bc)": r"\bfit_bc\b",
    "autograd backward": r"\b_engine_run_backward\b",
    "optimiser (torch/optim/)": r"torch/optim/",
    "identification (identify/)": r"cil_torchrl/identify/",
}

_FRAME = re.compile(r"^(?P<function>.*?) \((?P<file>.*?):\d+\)$")


@dataclass(frozen=True)
class Shares:
    """Sample counts of a profile: ``total``, and per part / file / function."""

    total: int
    parts: Counter
    packages: Counter
    files: Counter
    functions: Counter

    def lines(self, top: int) -> list[str]:
        """The summary as printed: percentages of ``total``, largest first."""

        def block(title: str, counts: Counter, n: int | None) -> list[str]:
            rows = [f"{100 * c / self.total:5.1f} %  {k}" for k, c in counts.most_common(n)]
            return [f"-- {title}", *rows]

        return [
            f"samples: {self.total}",
            *block("inclusive, by part (shares overlap)", self.parts, None),
            *block("self time, by package", self.packages, top),
            *block("self time, by file", self.files, top),
            *block("self time, by function", self.functions, top),
        ]


def _short(path: str) -> str:
    """A file path from its package on (``torch/...``, ``cil_torchrl/...``), not the machine's."""
    if "site-packages/" in path:
        return path.split("site-packages/", 1)[1]
    if "cil_torchrl/" in path:
        return "cil_torchrl/" + path.split("cil_torchrl/", 1)[1]
    return path


def shares(lines: Iterable[str], parts: Mapping[str, str] = PARTS) -> Shares:
    """Counts of py-spy collapsed stacks (``frame;frame;... count`` per line).

    Args:
        lines: the lines of ``py-spy record --format raw``.
        parts: part name -> a regular expression a frame of the part's stacks matches.

    Raises:
        ValueError: a non-empty line that is not ``stack count``, or a profile with no samples.

    Examples:
        >>> s = shares(
        ...     [
        ...         "main (run.py:1);fit_bc (cil_torchrl/policies/fit.py:9) 3",
        ...         "main (run.py:1);collect_episodes (cil_torchrl/data/c.py:4);"
        ...         "step (cil_torchrl/envs/backends/torch_traffic.py:7) 1",
        ...     ]
        ... )
        >>> s.total, s.parts["BC fitting (fit_bc)"], s.parts["torch simulator (envs/backends/)"]
        (4, 3, 1)
        >>> s.files.most_common(1)
        [('cil_torchrl/policies/fit.py', 3)]
    """
    patterns = {name: re.compile(p) for name, p in parts.items()}
    total, by_part, by_package, by_file, by_function = 0, Counter(), Counter(), Counter(), Counter()
    for number, line in enumerate(lines, 1):
        line = line.rstrip("\n")
        if not line.strip():
            continue
        stack, _, count = line.rpartition(" ")
        if not count.isdigit():
            raise ValueError(f"line {number} is not 'stack count': {line[:80]!r}")
        n = int(count)
        total += n
        for name, pattern in patterns.items():
            if pattern.search(stack):
                by_part[name] += n
        frame = stack.rsplit(";", 1)[-1] or "(no Python frame)"  # py-spy's idle samples
        leaf = _FRAME.match(frame)
        file = _short(leaf["file"]) if leaf else "?"
        by_file[file] += n
        by_package[file.split("/", 1)[0]] += n
        by_function[f"{leaf['function'] if leaf else frame} ({file})"] += n
    if total == 0:
        raise ValueError("the profile holds no samples")
    return Shares(total, by_part, by_package, by_file, by_function)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        epilog="record with: py-spy record --format raw -o STACKS -- COMMAND",
    )
    parser.add_argument("stacks", type=Path, help="py-spy's --format raw output")
    parser.add_argument("--top", type=int, default=20, help="files and functions listed")
    args = parser.parse_args(argv)
    if not args.stacks.is_file():
        parser.error(f"{args.stacks}: no such file")
    if args.top < 1:
        parser.error(f"--top must be >= 1, got {args.top}")
    try:
        result = shares(args.stacks.read_text().splitlines())
    except ValueError as error:
        parser.error(f"{args.stacks}: {error}")
    print("\n".join(result.lines(args.top)))


if __name__ == "__main__":
    main()
