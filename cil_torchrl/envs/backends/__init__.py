"""Traffic simulators behind the highway environments (see :mod:`.base`)."""

from cil_torchrl.envs.backends.base import (
    META_ACTIONS,
    TRAFFIC_STATE_KEYS,
    TrafficBackend,
    TrafficConfig,
)

__all__ = [
    "BACKEND_NAMES",
    "META_ACTIONS",
    "TRAFFIC_STATE_KEYS",
    "TrafficBackend",
    "TrafficConfig",
    "make_backend",
]

#: the traffic simulators :func:`make_backend` builds
BACKEND_NAMES = ("torch", "highway-env")


def make_backend(name: str, batch_size: int, config: TrafficConfig, device="cpu") -> TrafficBackend:
    """Builds a traffic backend by name: ``"highway-env"`` or ``"torch"``."""
    if name == "highway-env":
        from cil_torchrl.envs.backends.highway_env import HighwayEnvBackend

        return HighwayEnvBackend(batch_size, config, device)
    if name == "torch":
        from cil_torchrl.envs.backends.torch_traffic import TorchTrafficBackend

        return TorchTrafficBackend(batch_size, config, device)
    raise ValueError(f"unknown backend {name!r}; choose one of {list(BACKEND_NAMES)}")
