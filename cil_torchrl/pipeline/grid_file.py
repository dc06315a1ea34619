"""Sweep grid files read safely and checked into typed values, with errors that name the key.

A grid file is user input that becomes many experiments, so it is read with care:

* YAML through PyYAML's ``SafeLoader`` (no tag runs code: ``!!python/...`` is refused), its
  composed node graph measured before anything is built: a document whose aliases expand to
  more than :data:`MAX_NODES` nodes (an "alias bomb", a few hundred bytes that expand to
  billions) or that refers to itself is refused in time linear in the file;
* TOML through :mod:`tomllib`; a file over :data:`MAX_BYTES` is refused unread;
* every value is checked against its declared type (:func:`check_option` for
  :class:`~cil_torchrl.pipeline.ExperimentConfig` fields, :func:`check_axis` for the axes), so a
  wrong shape is a :class:`ValueError` naming the key, never a ``TypeError`` or ``unhashable``
  from deep inside.

References:
    * PyYAML documentation, "Loading YAML" (``safe_load``), https://pyyaml.org/wiki/PyYAMLDocumentation
    * "Billion laughs attack", the entity-expansion attack this refuses, as applied to YAML
      aliases.
"""

from __future__ import annotations

import math
import os
import types
import typing
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

__all__ = ["MAX_BYTES", "MAX_NODES", "load_grid_file", "check_axis", "check_option"]

#: the largest grid file read (a grid is a few lines)
MAX_BYTES = 1 << 20
#: the most YAML nodes a grid file may expand to, aliases counted at every use
MAX_NODES = 100_000

#: each axis: the scalar kinds its values take (``None``: the env's default)
_AXIS_KINDS: dict[str, tuple[type, ...]] = {
    "envs": (str,),
    "presets": (str, type(None)),
    "strengths": (int, float),
    "fogs": (str, type(None)),
    "horizons": (int, type(None)),
}


def _yaml_size(root: Any) -> int:
    """How many nodes the YAML graph ``root`` expands to, aliases counted at each use.

    Shared nodes are measured once (memoised by identity), so this is linear in the file; a
    node that contains itself, or a total over :data:`MAX_NODES`, raises.
    """
    import yaml

    sizes: dict[int, int] = {}
    active: set[int] = set()

    def size(node: Any) -> int:
        key = id(node)
        if key in sizes:
            return sizes[key]
        if key in active:
            raise ValueError("it refers to itself through an alias")
        active.add(key)
        total = 1
        if isinstance(node, yaml.SequenceNode):
            total += sum(size(child) for child in node.value)
        elif isinstance(node, yaml.MappingNode):
            total += sum(size(k) + size(v) for k, v in node.value)
        active.discard(key)
        if total > MAX_NODES:
            raise ValueError(
                f"its aliases expand to more than {MAX_NODES:,} values (an alias bomb?)"
            )
        sizes[key] = total
        return total

    return size(root)


def _load_yaml(text: str, where: str) -> Any:
    import yaml

    loader = yaml.SafeLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _yaml_size(node)
        return loader.construct_document(node)
    except yaml.MarkedYAMLError as err:
        mark = err.problem_mark or err.context_mark
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = err.problem or err.context or "malformed"
        raise ValueError(f"{where} is not a valid grid file{at}: {problem}") from None
    except yaml.YAMLError as err:
        raise ValueError(f"{where} is not a valid grid file: {err}") from None
    except (ValueError, RecursionError) as err:
        reason = str(err) if isinstance(err, ValueError) else "it nests too deeply"
        raise ValueError(f"{where} is refused: {reason}") from None
    finally:
        loader.dispose()


def load_grid_file(path: str | os.PathLike) -> dict[str, Any]:
    """The mapping a YAML (``.yaml`` / ``.yml``) or TOML (``.toml``) grid file holds.

    Raises:
        ValueError: an unknown suffix, a file over :data:`MAX_BYTES`, a syntax error (with its
            line and column), a tag that is not plain data, an alias bomb or self-reference,
            or a document that is not a mapping with string keys.

    Examples:
        >>> import tempfile, pathlib
        >>> path = pathlib.Path(tempfile.mkdtemp()) / "grid.yaml"
        >>> _ = path.write_text("envs: [highway]\\nseeds: [0, 1]\\n")
        >>> load_grid_file(path)
        {'envs': ['highway'], 'seeds': [0, 1]}
        >>> _ = path.write_text("a: &a [x, x]\\nb: &b [*a, *a]\\nc: [*b, *b]\\n")
        >>> load_grid_file(path)["c"]  # small aliases are fine
        [[['x', 'x'], ['x', 'x']], [['x', 'x'], ['x', 'x']]]
        >>> _ = path.write_text("envs: !!python/object/apply:os.system [echo hi]\\n")
        >>> load_grid_file(path)
        Traceback (most recent call last):
        ...
        ValueError: ... at line 1, column 7: could not determine a constructor for the tag ...
    """
    path = Path(path)
    if path.suffix not in (".yaml", ".yml", ".toml"):
        raise ValueError(f"a sweep file is .yaml, .yml or .toml, got {path.name}")
    size = path.stat().st_size
    if size > MAX_BYTES:
        raise ValueError(f"{path} is {size:,} bytes; a grid file is at most {MAX_BYTES:,}")
    text = path.read_text(encoding="utf-8")
    if path.suffix == ".toml":
        import tomllib

        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as err:
            raise ValueError(f"{path} is not a valid grid file: {err}") from None
    else:
        data = _load_yaml(text, str(path))
    if not isinstance(data, Mapping):
        raise ValueError(
            f"{path} must hold a mapping of axes and options, got {type(data).__name__}"
        )
    bad = [key for key in data if not isinstance(key, str)]
    if bad:
        raise ValueError(f"{path}: keys must be names, got {bad!r}")
    return dict(data)


def check_axis(name: str, values: Any) -> tuple[Any, ...]:
    """The axis ``name``'s values as a tuple of distinct scalars (one value: a one-value axis).

    Raises:
        ValueError: an empty axis, a value of the wrong kind (a list, a mapping, ...), or a
            repeated value.

    Examples:
        >>> check_axis("strengths", [0, 0.5]), check_axis("envs", "highway")
        ((0, 0.5), ('highway',))
        >>> check_axis("strengths", [[1]])
        Traceback (most recent call last):
        ...
        ValueError: the sweep axis 'strengths' takes numbers, got [1] (a list)
    """
    kinds = _AXIS_KINDS[name]
    values = tuple(values) if isinstance(values, (list, tuple)) else (values,)
    if not values:
        raise ValueError(f"the sweep axis {name!r} is empty")
    for value in values:
        wrong = isinstance(value, bool) or not isinstance(value, kinds)
        if not wrong and isinstance(value, float) and not math.isfinite(value):
            wrong = True
        if wrong:
            raise ValueError(
                f"the sweep axis {name!r} takes {_describe(kinds)}, got {value!r} "
                f"(a {_kind_name(value)})"
            )
    if len(set(values)) != len(values):
        raise ValueError(f"the sweep axis {name!r} repeats a value: {list(values)}")
    return values


def _kind_name(value: Any) -> str:
    return {list: "list", tuple: "list", dict: "mapping", str: "string"}.get(
        type(value), type(value).__name__
    )


def _describe(kinds: Sequence[type]) -> str:
    names = {str: "names", int: "integers", float: "numbers", bool: "true/false", type(None): ""}
    if set(kinds) >= {int, float}:
        kinds = [k for k in kinds if k is not int]
    words = [names[k] for k in kinds if names.get(k)]
    return " or ".join(words) + (" (or null)" if type(None) in kinds else "")


def _matches(value: Any, hint: Any) -> bool:
    """Whether the plain data ``value`` (YAML / TOML) fits the annotation ``hint``."""
    origin = typing.get_origin(hint)
    if hint is Any:
        return True
    if origin in (typing.Union, types.UnionType):
        return any(_matches(value, arm) for arm in typing.get_args(hint))
    if hint is type(None):
        return value is None
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is float:
        return (
            isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
        )
    if hint in (str, Path):
        return isinstance(value, str)
    if origin in (Sequence, list, tuple):
        (item,) = typing.get_args(hint) or (Any,)
        return isinstance(value, (list, tuple)) and all(_matches(v, item) for v in value)
    if origin in (Mapping, dict):
        return isinstance(value, Mapping) and all(isinstance(k, str) for k in value)
    return isinstance(hint, type) and isinstance(value, hint)


def check_option(cls: type, name: str, value: Any) -> Any:
    """The grid option ``name`` checked against the type of the dataclass ``cls``'s field.

    ``seeds`` may be a count, as on the command line (``seeds: 3`` is seeds 0, 1, 2).

    Raises:
        ValueError: the value does not have the field's type.

    Examples:
        >>> from cil_torchrl.pipeline import ExperimentConfig
        >>> check_option(ExperimentConfig, "seeds", 2), check_option(ExperimentConfig, "lr", 0.01)
        ((0, 1), 0.01)
        >>> check_option(ExperimentConfig, "episodes", "100")
        Traceback (most recent call last):
        ...
        ValueError: the sweep option 'episodes' takes int, got '100' (a string)
    """
    hint = typing.get_type_hints(cls)[name]
    if name == "seeds" and isinstance(value, int) and not isinstance(value, bool):
        if value < 1:
            raise ValueError(f"the sweep option 'seeds' as a count must be >= 1, got {value}")
        value = tuple(range(value))
    if not _matches(value, hint):
        shown = str(hint).replace("collections.abc.", "").replace("typing.", "")
        shown = shown.replace("<class '", "").replace("'>", "")
        raise ValueError(
            f"the sweep option {name!r} takes {shown}, got {value!r} (a {_kind_name(value)})"
        )
    return value
