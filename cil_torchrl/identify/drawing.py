"""Matplotlib drawing of a :class:`CausalDiagram` (matplotlib is imported only when drawing)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from cil_torchrl.identify.diagram import CausalDiagram

__all__ = ["draw_diagram", "default_layout"]


def default_layout(diagram: CausalDiagram) -> dict[str, tuple[float, float]]:
    """Node positions: x = time step (or topological depth), y = variable row (or rank in the
    layer)."""
    pos: dict[str, tuple[float, float]] = {}
    if diagram.time is not None:
        rows: dict[str, int] = {}
        for n in diagram.order:
            rows.setdefault(diagram.variable_of(n), len(rows))
        for n in diagram.order:
            pos[n] = (float(diagram.time[n]), -float(rows[diagram.variable_of(n)]))
        return pos
    depth: dict[str, int] = {}
    layer_fill: dict[int, int] = {}
    for n in diagram.order:
        d = max((depth[p] + 1 for p in diagram.parents(n)), default=0)
        depth[n] = d
        pos[n] = (float(d), -float(layer_fill.get(d, 0)))
        layer_fill[d] = layer_fill.get(d, 0) + 1
    return pos


def draw_diagram(
    diagram: CausalDiagram,
    ax: Axes | None = None,
    *,
    pos: Mapping[str, tuple[float, float]] | None = None,
) -> Axes:
    """Draws ``diagram``: solid arrows, dashed curved ``<->`` for bidirected edges, shaded latents.

    Args:
        ax: axes to draw on (default: a new figure's).
        pos: node -> (x, y); default :func:`default_layout`.

    Examples:
        >>> import matplotlib
        >>> matplotlib.use("Agg")
        >>> from cil_torchrl.identify import CausalDiagram
        >>> ax = draw_diagram(CausalDiagram([("X", "Y")], bidirected=[("X", "Y")], latent=["Y"]))
        >>> len(ax.patches)
        4
    """
    import matplotlib.pyplot as plt  # noqa: PLC0415
    from matplotlib.patches import Circle, FancyArrowPatch  # noqa: PLC0415

    if ax is None:
        _, ax = plt.subplots(figsize=(max(4.0, 1.2 * len(diagram)), 3.5))
    layout = dict(default_layout(diagram) if pos is None else pos)
    missing = [n for n in diagram.order if n not in layout]
    if missing:
        raise ValueError(f"pos is missing node(s) {missing}")
    radius = 0.22
    for n in diagram.order:
        latent = n in diagram.latent
        ax.add_patch(
            Circle(
                layout[n],
                radius,
                facecolor="0.82" if latent else "white",
                edgecolor="black",
                linestyle="--" if latent else "-",
                zorder=2,
            )
        )
        ax.text(*layout[n], n, ha="center", va="center", fontsize=9, zorder=3)
    edge_styles: list[tuple[tuple[tuple[str, str], ...], dict[str, Any]]] = [
        (diagram.directed, {"arrowstyle": "-|>", "mutation_scale": 12, "color": "black"}),
        (
            diagram.bidirected,
            {
                "arrowstyle": "<|-|>",
                "mutation_scale": 10,
                "connectionstyle": "arc3,rad=0.35",
                "linestyle": "--",
                "color": "tab:red",
            },
        ),
    ]
    for edges, style in edge_styles:
        for a, b in edges:
            ax.add_patch(
                FancyArrowPatch(layout[a], layout[b], shrinkA=11, shrinkB=11, zorder=1, **style)
            )
    xs = [p[0] for p in layout.values()]
    ys = [p[1] for p in layout.values()]
    ax.set_xlim(min(xs) - 0.6, max(xs) + 0.6)
    ax.set_ylim(min(ys) - 0.8, max(ys) + 0.8)
    ax.set_aspect("equal")
    ax.axis("off")
    return ax
