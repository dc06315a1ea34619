"""Expert datasets as Minari datasets, and back, for offline-RL users.

A Minari dataset written by :func:`to_minari` holds, per episode of ``T`` steps:

==============================  ============================================================
Minari field                    content
==============================  ============================================================
``observations["observed"]``    the observed SCM nodes, ``T + 1`` entries (the last one after
                                the last action), a ``Dict`` of ``Discrete`` / ``Box`` spaces;
                                in a view's export only the nodes that view reads (a causal
                                export holds no ``W``: nothing the causal learner is denied)
``observations["view"]``        optional: a learner view's features (``[observation, mask]``
                                as :class:`~cil_torchrl.interop.gym.ConfoundedGymEnv` returns
                                them, compact by default); after the episode's last decision
                                it is all-absent at the horizon, the view of that step after a
                                crash
``actions``                     the actions taken (the expert's, in expert data)
``rewards``                     the per-step (latent) reward
``terminations``                a crash; ``truncations``: the horizon
``infos["latent"]``             the latent nodes (confounders, privileged cues): never in the
                                observations, so an offline-RL learner sees none of them;
                                left out with ``latent=False``
``infos["expert_action"]``      the expert's decision at each of the ``T + 1`` states
``infos["step_count"]``         the step of each state
==============================  ============================================================

Datasets hold numbers only. :func:`from_minari` reads them back through ``minari.load_dataset``
(HDF5 arrays and a JSON metadata file: nothing is unpickled), refuses any non-numeric leaf, and
rebuilds the padded ``[E, T]`` TorchRL episodes of an
:class:`~cil_torchrl.pipeline.ExpertDataset` — bit-exact on every node, action and reward.
TorchRL's ``MinariExperienceReplay(dataset_id, batch_size, load_from_local_minari=True)`` reads
the same files into its layout (``observation`` / ``info`` sub-TensorDicts, ``("next", ...)`` for
the step after) — but torchrl 0.14.1 hands back a contentless memory map (every value 0, for any
Minari dataset; ``docs/interop.md`` §3), so read the values with :func:`from_minari`.

Dataset ids are checked before anything is collected or written (:func:`check_dataset_id`): a
Minari id ``(namespace/)name-vN``, which cannot name a folder outside ``MINARI_DATASETS_PATH``.

Minari's HDF5 storage needs ``h5py`` (``pip install "minari[hdf5]"``). No gymnasium ``env_spec``
is stored (Minari would warn about it otherwise): the ExpertDataset's metadata travels instead
(``cil-torchrl collect`` records the env and its settings there), and
``gymnasium.make("cil_torchrl/<Name>-v0", **settings)`` rebuilds the env.
"""

from __future__ import annotations

import json
import os
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from gymnasium import spaces
from tensordict import TensorDict, TensorDictBase

from cil_torchrl.data.dataset import DatasetError, ExpertDataset
from cil_torchrl.transforms import VIEW_KEYS

if TYPE_CHECKING:
    from cil_torchrl.envs import ConfoundedEnv
    from cil_torchrl.transforms import AdjustmentSetTransform

__all__ = ["METADATA_KEY", "check_dataset_id", "datasets_root", "from_minari", "to_minari"]

TRAJ_KEY = ("collector", "traj_ids")

#: key of the Minari metadata entry holding the ExpertDataset's metadata and node layout (JSON)
METADATA_KEY = "cil_torchrl"
_FORMAT = "cil_torchrl.minari/1"
_INFO_FIELDS = frozenset({"latent", "expert_action", "step_count"})


def _import_minari():
    try:
        import minari
    except ImportError as err:  # pragma: no cover - the extra is part of the test install
        raise ImportError(
            'Minari export needs the minari extra: pip install "cil-torchrl[minari]"'
        ) from err
    return minari


def check_dataset_id(dataset_id: Any) -> str:
    """``dataset_id`` if it is a Minari id ``(namespace/)name-vN`` naming a folder inside
    ``MINARI_DATASETS_PATH``; a ``ValueError`` saying what is wrong otherwise.

    Minari's own parser (``parse_dataset_id``) runs only after a dataset's folder is created;
    this check runs first, so a bad id creates and collects nothing.

    Examples:
        >>> check_dataset_id("cil_torchrl/highway-expert-v0")
        'cil_torchrl/highway-expert-v0'
        >>> check_dataset_id("../../x-v0")
        Traceback (most recent call last):
        ...
        ValueError: Minari dataset id '../../x-v0' is not of the form (namespace/)name-vN \
(letters, digits, '_' and '-'; no '.', no leading '/')
    """
    _import_minari()
    from minari.dataset.minari_dataset import parse_dataset_id

    form = "(namespace/)name-vN (letters, digits, '_' and '-'; no '.', no leading '/')"
    if not isinstance(dataset_id, str):
        raise ValueError(f"a Minari dataset id is a string {form}, got {dataset_id!r}")
    try:
        namespace, _, _ = parse_dataset_id(dataset_id)  # TypeError: no version
    except (ValueError, TypeError):
        raise ValueError(f"Minari dataset id {dataset_id!r} is not of the form {form}") from None
    if namespace is not None and "" in namespace.split("/"):
        raise ValueError(f"Minari dataset id {dataset_id!r} is not of the form {form}")
    root = datasets_root()
    if not (root / dataset_id).resolve().is_relative_to(root):  # pragma: no cover - the form
        raise ValueError(f"Minari dataset id {dataset_id!r} leaves {root}")
    return dataset_id


def datasets_root() -> Path:
    """Minari's datasets folder (``MINARI_DATASETS_PATH``, else ``~/.minari/datasets``), found
    without creating it (Minari's own ``get_dataset_path`` creates it)."""
    default = Path("~", ".minari", "datasets").expanduser()
    return Path(os.environ.get("MINARI_DATASETS_PATH", default)).resolve()


# ---------------------------------------------------------------------------- spaces
def _leaf_space(value: torch.Tensor, batch_dims: int) -> spaces.Space:
    """A ``Box`` of the dtype and event shape of ``value`` (``[*batch, *event]``)."""
    shape = tuple(value.shape[batch_dims:])
    if value.is_floating_point():
        return spaces.Box(-np.inf, np.inf, shape=shape, dtype=np.float32)
    return spaces.Box(np.iinfo(np.int64).min, np.iinfo(np.int64).max, shape=shape, dtype=np.int64)


# ---------------------------------------------------------------------------- export
def _view_of_states(
    view: AdjustmentSetTransform, episodes: TensorDictBase, lengths: torch.Tensor
) -> torch.Tensor:
    """``[E, T + 1, 2F]`` view features of every state, the one after the last action included.

    The state after the last action takes no decision at the horizon (all-absent features, as
    the live env returns them there); after a crash it is the view of that step.
    """
    from cil_torchrl.interop.gym import view_features

    E, T = episodes.batch_size
    rows = torch.arange(E)
    steps = episodes.select(*view.in_keys, "action", strict=False)
    last = episodes.get("next")[rows, lengths - 1].select(*view.in_keys, strict=False)
    last.set(
        "action", torch.zeros_like(steps.get("action")[:, 0])
    )  # X of the last state: never read
    extended = torch.cat([steps, steps[:, -1:].clone()], 1)
    extended[rows, lengths] = last
    width = min(T + 1, view.horizon)
    features = torch.zeros(E, T + 1, 2 * view.observation_size)
    features[:, :width] = view_features(view, view(extended[:, :width].clone()))
    return features


def _env_spaces(
    env: ConfoundedEnv | None, episodes: TensorDictBase, keys: list[str]
) -> tuple[spaces.Dict, spaces.Space]:
    """The spaces of the observed nodes ``keys`` and of the action: exact from ``env``, else
    unbounded boxes."""
    from cil_torchrl.interop.gym import variable_space

    observed = episodes.get("observed")
    if env is None:
        nodes = {k: _leaf_space(observed.get(k), 2) for k in keys}
        return spaces.Dict(nodes), _leaf_space(episodes.get("action"), 2)
    return spaces.Dict({k: variable_space(env.variable(k)) for k in keys}), variable_space(
        env.action
    )


def to_minari(
    dataset: ExpertDataset,
    dataset_id: str,
    *,
    env: ConfoundedEnv | None = None,
    view: str | AdjustmentSetTransform | None = None,
    window: int | str | None = "fit",
    latent: bool = True,
    author: str | None = None,
    author_email: str | None = None,
    code_permalink: str | None = None,
    description: str | None = None,
    algorithm_name: str = "cil_torchrl expert (see)",
):
    """Writes ``dataset`` as the Minari dataset ``dataset_id`` under ``MINARI_DATASETS_PATH``.

    Args:
        dataset: the expert episodes (:class:`~cil_torchrl.pipeline.ExpertDataset`).
        dataset_id: Minari id, ``"namespace/name-v0"`` style (must not exist yet).
        env: the env the data comes from, for exact spaces (``Discrete(n)``, bounded ``Box``);
            without it the spaces are unbounded boxes of the stored dtypes.
        view: export one learner view: its features as ``observations["view"]`` and, as
            ``observations["observed"]``, only the observed nodes it reads (a causal export
            holds nothing its learner is denied, ``W`` included); an
            :class:`~cil_torchrl.transforms.AdjustmentSetTransform`, or ``"causal"`` /
            ``"naive"`` built from ``env`` (:func:`~cil_torchrl.interop.gym.make_view`).
        window: the ``window`` of a view built from its name (default ``"fit"``: compact).
        latent: store the latent nodes as ``infos["latent"]`` (default: for analysis, e.g. the
            bias certificate; never among the observations). ``False`` leaves them out, so the
            dataset holds only the observed nodes (the view's, with ``view``) and the expert's
            decisions.
        author, author_email, code_permalink: Minari's provenance fields.
        description: Minari's description (default: the dataset's metadata as JSON).
        algorithm_name: Minari's algorithm field.

    Returns:
        The ``minari.MinariDataset``.

    Raises:
        ValueError: a malformed ``dataset_id`` (:func:`check_dataset_id`), a view name
            without ``env``, or a view shorter than the episodes.

    Examples:
        >>> import os, tempfile
        >>> os.environ["MINARI_DATASETS_PATH"] = tempfile.mkdtemp()
        >>> from cil_torchrl.envs import HighwayEnv
        >>> from cil_torchrl.pipeline import ExpertDataset, collect_episodes
        >>> env = HighwayEnv(
        ...     horizon=3, batch_size=[4], backend="torch", seed=0, preset="confounded"
        ... )
        >>> data = ExpertDataset(collect_episodes(env, env.expert_policy(), 4, progress=False))
        >>> m = to_minari(data, "cil_torchrl/highway-expert-v0", env=env, view="naive")
        >>> (
        ...     m.total_episodes,
        ...     m.observation_space["observed"]["L"],
        ...     m.observation_space["view"].shape,
        ... )
        (4, Discrete(4), (58,))
        >>> episode = next(m.iterate_episodes())
        >>> episode.observations["observed"]["L"].shape, sorted(episode.infos["latent"])
        ((4,), ['I', 'U', 'brake', 'lane', 'speed'])
        >>> causal = to_minari(data, "cil_torchrl/highway-causal-v0", env=env, view="causal")
        >>> sorted(causal.observation_space["observed"])  # no W
        ['A', 'B', 'D', 'L']
    """
    minari = _import_minari()
    from minari.data_collector import EpisodeBuffer

    check_dataset_id(dataset_id)
    episodes = dataset.episodes
    lengths = episodes.get(VIEW_KEYS.episode_mask).sum(-1)
    E = episodes.batch_size[0]
    if isinstance(view, str):
        if env is None:
            raise ValueError(f"view={view!r} needs the env it is built from (env=...)")
        from cil_torchrl.interop.gym import make_view

        view = make_view(env, view, window=window)
    if view is not None and view.horizon < int(lengths.max()):
        raise ValueError(
            f"the view's horizon {view.horizon} is shorter than the episodes "
            f"({int(lengths.max())} steps)"
        )
    features = None if view is None else _view_of_states(view, episodes, lengths)
    rows = torch.arange(E)
    nxt = episodes.get("next")

    def states(
        key,
    ) -> torch.Tensor:  # [E, T + 1, ...]: each step's state, then the one after the last
        root, after = episodes.get(key), nxt.get(key)[rows, lengths - 1]
        out = torch.cat([root, root[:, -1:].clone()], 1)
        out[rows, lengths] = after
        return out

    kept = sorted(episodes.get("observed").keys())  # a TensorDict iterates its batch: keys()
    if view is not None:  # only the nodes the view reads
        read = {slot.variable for slot in view.slots}
        kept = [k for k in kept if k in read]
    observed = {k: states(("observed", k)) for k in kept}
    stored_latent = bool(latent)
    latents = (
        {k: states(("latent", k)) for k in episodes.get("latent").keys()}  # noqa: SIM118
        if stored_latent
        else {}
    )
    expert_action, step_count = states("expert_action"), states("step_count")[..., 0]
    buffers = []
    for e in range(E):
        n = int(lengths[e])
        obs: dict[str, Any] = {"observed": {k: v[e, : n + 1].numpy() for k, v in observed.items()}}
        if features is not None:
            obs["view"] = features[e, : n + 1].numpy()
        buffers.append(
            EpisodeBuffer(
                id=e,
                observations=obs,
                actions=episodes.get("action")[e, :n].numpy(),
                rewards=nxt.get("reward")[e, :n, 0].numpy(),
                terminations=nxt.get("terminated")[e, :n, 0].numpy(),
                truncations=nxt.get("truncated")[e, :n, 0].numpy(),
                infos={
                    **(
                        {"latent": {k: v[e, : n + 1].numpy() for k, v in latents.items()}}
                        if stored_latent
                        else {}
                    ),
                    "expert_action": expert_action[e, : n + 1].numpy(),
                    "step_count": step_count[e, : n + 1].numpy(),
                },
            )
        )
    node_space, action_space = _env_spaces(env, episodes, kept)
    observation_space = {"observed": node_space}
    if view is not None:
        from cil_torchrl.interop.gym import view_space

        observation_space["view"] = view_space(view)
    layout = {
        "format": _FORMAT,
        "metadata": dataset.metadata,
        "observed": sorted(observed),
        "latent": sorted(latents),
        "view": view is not None,
        "view_window": None if view is None else view.window,
        "latent_stored": stored_latent,
    }
    with (
        warnings.catch_warnings()
    ):  # no gymnasium spec is stored on purpose: see the module docstring
        warnings.filterwarnings(
            "ignore", message=r"(`eval_env` is set to None|env_spec is None)", category=UserWarning
        )
        out = minari.create_dataset_from_buffers(
            dataset_id,
            buffers,
            observation_space=spaces.Dict(observation_space),
            action_space=action_space,
            algorithm_name=algorithm_name,
            author=author,
            author_email=author_email,
            code_permalink=code_permalink,
            description=description
            or f"cil_torchrl expert episodes: {json.dumps(dataset.metadata)}",
            data_format="hdf5",
            jpeg_encoding=False,
        )
    out.storage.update_metadata({METADATA_KEY: json.dumps(layout)})
    return out


# ---------------------------------------------------------------------------- import
def _numeric(name: str, value: Any) -> torch.Tensor:
    """``value`` as a tensor, refusing anything but a numeric (or bool) numpy array."""
    if not isinstance(value, np.ndarray) or not (
        np.issubdtype(value.dtype, np.number) or value.dtype == np.bool_
    ):
        kind = getattr(value, "dtype", type(value).__name__)
        raise DatasetError(
            f"Minari field {name} is not a numeric array ({kind}); expert datasets hold numbers "
            "only"
        )
    return torch.from_numpy(np.ascontiguousarray(value))


def _nodes(name: str, group: Any, keys: list[str]) -> dict[str, torch.Tensor]:
    if not isinstance(group, Mapping) or sorted(group) != sorted(keys):
        found = sorted(group) if isinstance(group, Mapping) else type(group).__name__
        raise DatasetError(f"Minari field {name} must hold the nodes {sorted(keys)}, found {found}")
    return {k: _numeric(f"{name}[{k!r}]", group[k]) for k in keys}


def from_minari(dataset: Any, *, scratch_dir=None) -> ExpertDataset:
    """Reads a Minari dataset written by :func:`to_minari` back into an ExpertDataset.

    Args:
        dataset: a Minari dataset id (looked up under ``MINARI_DATASETS_PATH``) or a loaded
            ``minari.MinariDataset``.
        scratch_dir: passed on to :class:`~cil_torchrl.pipeline.ExpertDataset`.

    Returns:
        The padded ``[E, T]`` episodes in TorchRL's layout (root, ``"next"``,
        ``("collector", "mask")``, ``("collector", "traj_ids")`` = the episode's index, ``-1``
        on padding) with the original metadata. The optional ``"view"``
        features are not read back: every learner recomputes its view from the nodes (a view's
        export holds only that view's observed nodes, so only that view can be recomputed).

    Raises:
        DatasetError: not a cil_torchrl export, a missing or extra node, a non-numeric field,
            or fields of inconsistent lengths.
        ValueError: a malformed dataset id (:func:`check_dataset_id`), e.g. a path.
        TypeError: ``dataset`` is neither an id nor a ``minari.MinariDataset``.

    Examples:
        >>> import os, tempfile
        >>> os.environ["MINARI_DATASETS_PATH"] = tempfile.mkdtemp()
        >>> from cil_torchrl.envs import RacetrackEnv
        >>> from cil_torchrl.pipeline import ExpertDataset, collect_episodes
        >>> env = RacetrackEnv(horizon=3, batch_size=[2], seed=0)
        >>> data = ExpertDataset(
        ...     collect_episodes(env, env.expert_policy(), 2, progress=False), {"env": "racetrack"}
        ... )
        >>> _ = to_minari(data, "cil_torchrl/racetrack-expert-v0")
        >>> back = from_minari("cil_torchrl/racetrack-expert-v0")
        >>> back.metadata, bool((back.episodes["action"] == data.episodes["action"]).all())
        ({'env': 'racetrack'}, True)
    """
    minari = _import_minari()

    if isinstance(dataset, str):
        dataset = minari.load_dataset(check_dataset_id(dataset))
    elif not isinstance(dataset, minari.MinariDataset):
        raise TypeError(f"expected a Minari dataset or its id, got {type(dataset).__name__}")
    raw = dataset.storage.metadata.get(METADATA_KEY)
    try:
        layout = json.loads(raw) if isinstance(raw, str) else None
    except json.JSONDecodeError:
        layout = None
    if not isinstance(layout, dict) or layout.get("format") != _FORMAT:
        raise DatasetError(
            f"Minari dataset {dataset.spec.dataset_id} was not written by cil_torchrl's to_minari"
        )
    observed_keys, latent_keys = list(layout["observed"]), list(layout["latent"])
    info_fields = _INFO_FIELDS - {"latent"}
    episodes = []
    for episode in dataset.iterate_episodes():
        name = f"episode {episode.id}"
        obs, infos = episode.observations, episode.infos
        if not isinstance(obs, Mapping) or not isinstance(infos, Mapping):
            raise DatasetError(f"{name}: observations and infos must be dictionaries")
        expected = {"observed", "view"} if layout.get("view") else {"observed"}
        fields = _INFO_FIELDS if layout.get("latent_stored", True) else info_fields
        if set(obs) != expected or set(infos) != fields:
            raise DatasetError(
                f"{name}: expected observations {sorted(expected)} and infos "
                f"{sorted(fields)}, found {sorted(obs)} and {sorted(infos)}"
            )
        observed = _nodes(f"{name} observations['observed']", obs.get("observed"), observed_keys)
        latent = (
            _nodes(f"{name} infos['latent']", infos.get("latent"), latent_keys)
            if "latent" in fields
            else {}
        )
        expert_action = _numeric(f"{name} infos['expert_action']", infos.get("expert_action"))
        step_count = _numeric(f"{name} infos['step_count']", infos.get("step_count")).to(
            torch.int64
        )
        action = _numeric(f"{name} actions", episode.actions)
        n = action.shape[0]
        columns = {
            "reward": _numeric(f"{name} rewards", episode.rewards).to(torch.float32),
            "terminated": _numeric(f"{name} terminations", episode.terminations).to(torch.bool),
            "truncated": _numeric(f"{name} truncations", episode.truncations).to(torch.bool),
        }
        for key, value in [
            *observed.items(),
            *latent.items(),
            ("expert_action", expert_action),
            ("step_count", step_count),
        ]:
            if value.shape[0] != n + 1:
                raise DatasetError(
                    f"{name}: {key} has {value.shape[0]} states for {n} actions (expected {n + 1})"
                )
        for key, value in columns.items():
            if value.shape != (n,):
                raise DatasetError(f"{name}: {key} has shape {tuple(value.shape)}, expected ({n},)")

        states = TensorDict(
            {
                "observed": observed,
                "latent": latent,
                "expert_action": expert_action,
                "step_count": step_count[:, None],
            },
            batch_size=[n + 1],
        )
        false = torch.zeros(n, 1, dtype=torch.bool)
        done = (columns["terminated"] | columns["truncated"])[:, None]
        td = states[:n].update(
            {
                "action": action,
                "done": false,
                "terminated": false.clone(),
                "truncated": false.clone(),
                VIEW_KEYS.episode_mask: torch.ones(n, dtype=torch.bool),
                TRAJ_KEY: torch.full((n,), len(episodes), dtype=torch.int64),
            }
        )
        td.set(
            "next",
            states[1:].update(
                {
                    "reward": columns["reward"][:, None],
                    "done": done,
                    "terminated": columns["terminated"][:, None],
                    "truncated": columns["truncated"][:, None],
                }
            ),
        )
        episodes.append(td)
    if not episodes:
        raise DatasetError(f"Minari dataset {dataset.spec.dataset_id} holds no episodes")
    T = max(td.batch_size[0] for td in episodes)
    padded = torch.stack([_pad(td, T) for td in episodes], 0)
    return ExpertDataset(padded, layout.get("metadata") or {}, scratch_dir=scratch_dir)


def _pad(td: TensorDictBase, length: int) -> TensorDictBase:
    """``td`` ``[n]`` padded to ``[length]`` with zeros, mask False and trajectory id -1."""
    n = td.batch_size[0]
    if n == length:
        return td
    pad = torch.zeros_like(td[:1]).expand(length - n).clone()
    pad.set(TRAJ_KEY, torch.full((length - n,), -1, dtype=torch.int64))
    return torch.cat([td, pad], 0)
