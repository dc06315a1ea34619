"""Independent test oracles: exact enumeration over binary SCMs, networkx checkers, brute force.

Nothing here uses the package's own separation code: graphs go through networkx
(``is_d_separator`` on the latent-root DAG, pi-backdoor.md §1.1) and distributions are
enumerated exactly with numpy.
"""

from __future__ import annotations

import itertools
import random
from collections.abc import Mapping, Sequence

import networkx as nx
import numpy as np

from cil_torchrl.identify import CausalDiagram


# ---------------------------------------------------------------------------- random diagrams
def random_diagram(
    rng: random.Random,
    *,
    n_observed=(3, 6),
    n_latent=(0, 2),
    p_edge=(0.25, 0.55),
    p_bi=(0.15, 0.45),
    n_actions=(1, 3),
    max_bidirected: int = 4,
) -> tuple[CausalDiagram, list[str], str]:
    """A random ADMG with explicit latents; returns ``(diagram, actions, outcome)``.

    Names are letters in a shuffled order (so the order is never alphabetical); the outcome is
    the last node, latent, named ``"Y"`` (no time digits). At most ``max_bidirected`` bidirected
    edges, so a :class:`BinaryScm` has at most ``n + 1 + max_bidirected`` binary variables.
    """
    k_obs = rng.randint(*n_observed)
    k_lat = rng.randint(*n_latent)
    n = k_obs + k_lat
    letters = list("ABCDEFGHJKLMNPQRSTUVW")
    rng.shuffle(letters)
    names = letters[:n] + ["Y"]
    pe, pb = rng.uniform(*p_edge), rng.uniform(*p_bi)
    directed = [
        (names[i], names[j]) for i in range(n + 1) for j in range(i + 1, n + 1) if rng.random() < pe
    ]
    pool = names[:n]
    latent = set(rng.sample(pool, k_lat)) | {"Y"}
    observed = [v for v in pool if v not in latent]
    actions = rng.sample(observed, min(len(observed), rng.randint(*n_actions)))
    bidirected = [(a, b) for a, b in itertools.combinations(names, 2) if rng.random() < pb]
    rng.shuffle(bidirected)
    bidirected = bidirected[:max_bidirected]  # keeps exact enumeration (2^(nodes + roots)) small
    # make sure every action reaches Y often enough to be interesting
    for a in actions:
        if rng.random() < 0.7 and (a, "Y") not in directed:
            directed.append((a, "Y"))
    g = CausalDiagram(directed, bidirected=bidirected, latent=sorted(latent), order=names)
    return g, sorted(actions, key=g.index), "Y"


# ---------------------------------------------------------------------------- networkx views
def latent_root_dag(g: CausalDiagram, *, cut_in=(), cut_out=(), extra=()) -> nx.DiGraph:
    """The diagram as a networkx DAG with one root per bidirected edge, built from public data.

    ``cut_in`` nodes lose every incoming edge (bidirected included), ``cut_out`` nodes their
    outgoing directed edges; ``extra`` adds directed edges.
    """
    d = nx.DiGraph()
    d.add_nodes_from(g.nodes)
    d.add_edges_from((a, b) for a, b in g.directed if b not in cut_in and a not in cut_out)
    for k, (a, b) in enumerate(g.bidirected):
        u = ("U", k)
        for w in (a, b):
            if w not in cut_in:
                d.add_edge(u, w)
    d.add_edges_from((a, b) for a, b in extra if a not in cut_out)
    return d


def nx_sequential_holds(
    g: CausalDiagram, actions: Sequence[str], outcome, z_sets: Mapping[str, set]
) -> dict[str, bool]:
    """K21 Def. 2.3 by the book, per action: one networkx graph copy and one d-separation test each.

    Action ``X_i`` holds iff its set is admissible (observed, before ``X_i``) and, in ``G'_i``,
    ``X_i`` is not an ancestor of the outcome or ``Z_i`` separates them with ``X_i``'s out-edges
    cut.
    """
    ys = {outcome} if isinstance(outcome, str) else set(outcome)
    actions = sorted(actions, key=g.index)
    out = {}
    for i, x in enumerate(actions):
        z = set(z_sets[x])
        if any(g.index(v) >= g.index(x) or v in g.latent for v in z):
            out[x] = False
            continue
        later = actions[i + 1 :]
        extra = [(v, a) for a in later for v in z_sets[a]]
        gi = latent_root_dag(g, cut_in=later, extra=extra)
        if not any(nx.has_path(gi, x, y) for y in ys):
            out[x] = True
            continue
        gi_cut = latent_root_dag(g, cut_in=later, cut_out=[x], extra=extra)
        out[x] = nx.is_d_separator(gi_cut, {x}, ys, z)
    return out


def nx_check_sequential(
    g: CausalDiagram, actions: Sequence[str], outcome, z_sets: Mapping[str, set]
) -> bool:
    """K21 Def. 2.3 by the book: every action of :func:`nx_sequential_holds` holds."""
    return all(nx_sequential_holds(g, actions, outcome, z_sets).values())


def admissible(g: CausalDiagram, action: str, outcome=()) -> list[str]:
    """Observed nodes revealed before ``action`` (the policy inputs), in order."""
    out = {outcome} if isinstance(outcome, str) else set(outcome)
    return [v for v in g.order[: g.index(action)] if v not in g.latent and v not in out]


def subsets(items: Sequence[str]):
    return (set(c) for k in range(len(items) + 1) for c in itertools.combinations(items, k))


def all_sequential_solutions(
    g: CausalDiagram, actions: Sequence[str], outcome
) -> list[dict[str, set]]:
    """Every combination of admissible sets that satisfies Def. 2.3 (networkx checker)."""
    actions = sorted(actions, key=g.index)
    spaces = [list(subsets(admissible(g, a, outcome))) for a in actions]
    return [
        dict(zip(actions, combo, strict=True))
        for combo in itertools.product(*spaces)
        if nx_check_sequential(g, actions, outcome, dict(zip(actions, combo, strict=True)))
    ]


def n_combinations(g: CausalDiagram, actions: Sequence[str], outcome) -> int:
    return int(np.prod([2 ** len(admissible(g, a, outcome)) for a in actions]))


# ---------------------------------------------------------------------------- exact oracle
class BinaryScm:
    """A random binary SCM compatible with ``g``: every node, explicit latent and bidirected root
    gets a random conditional table; the joint is enumerated exactly over all assignments.
    """

    def __init__(self, g: CausalDiagram, rng: np.random.Generator, *, low: float = 0.05) -> None:
        self.g = g
        self.vars = list(g.nodes) + [("U", k) for k in range(len(g.bidirected))]
        col = {v: i for i, v in enumerate(self.vars)}
        parents: dict[object, list[int]] = {v: [] for v in self.vars}
        for a, b in g.directed:
            parents[b].append(col[a])
        for k, (a, b) in enumerate(g.bidirected):
            parents[a].append(col[("U", k)])
            parents[b].append(col[("U", k)])
        self.col = col
        self.parents = {v: sorted(ps) for v, ps in parents.items()}
        self.tables = {
            v: rng.uniform(low, 1 - low, size=2 ** len(self.parents[v])) for v in self.vars
        }
        n = len(self.vars)
        if n > 16:
            raise ValueError(f"{n} binary variables are too many to enumerate exactly")
        self.assign = (np.arange(2**n)[:, None] >> np.arange(n)[None, :]) & 1

    def _key(self, cols: Sequence[int]) -> np.ndarray:
        key = np.zeros(len(self.assign), dtype=np.int64)
        for k, c in enumerate(cols):
            key |= self.assign[:, c].astype(np.int64) << k
        return key

    def joint(
        self,
        policies: Mapping[str, np.ndarray] | None = None,
        inputs: Mapping[str, Sequence[str]] | None = None,
    ) -> np.ndarray:
        """Probability of every assignment; ``policies[x][key(z)] = π(x=1 | z)`` replaces ``x``'s
        mechanism."""
        prob = np.ones(len(self.assign))
        for v in self.vars:
            c = self.col[v]
            if policies is not None and v in policies:
                p1 = policies[v][self._key([self.col[u] for u in inputs[v]])]
            else:
                p1 = self.tables[v][self._key(self.parents[v])]
            prob *= np.where(self.assign[:, c] == 1, p1, 1 - p1)
        return prob

    def marginal(self, prob: np.ndarray, nodes: Sequence[str]) -> np.ndarray:
        cols = [self.col[v] for v in nodes]
        return np.bincount(self._key(cols), weights=prob, minlength=2 ** len(cols))

    def imitation_gap(self, z_sets: Mapping[str, Sequence[str]], outcome) -> float:
        """``max_y |P_imitator(y) - P_expert(y)|`` with ``π_i(x_i | z_i) = P_expert(x_i | z_i)``."""
        ys = [outcome] if isinstance(outcome, str) else list(outcome)
        expert = self.joint()
        policies, inputs = {}, {}
        for x, z in z_sets.items():
            z = sorted(z, key=self.g.index)
            key = self._key([self.col[v] for v in z])
            both = np.bincount(
                key, weights=expert * self.assign[:, self.col[x]], minlength=2 ** len(z)
            )
            alone = np.bincount(key, weights=expert, minlength=2 ** len(z))
            policies[x] = both / alone
            inputs[x] = z
        imitator = self.joint(policies, inputs)
        return float(np.max(np.abs(self.marginal(imitator, ys) - self.marginal(expert, ys))))


def max_gap(g: CausalDiagram, z_sets, outcome, seeds: Sequence[int]) -> float:
    return max(BinaryScm(g, np.random.default_rng(s)).imitation_gap(z_sets, outcome) for s in seeds)
