"""Finding rig backends by name.

A backend is a callable registered in the ``scanner.rigs`` entry-point group of
any installed distribution (this one registers ``sim``), taking keyword
options and returning a :class:`drivers.rig.Rig`. Code above this layer opens
rigs by name, so it never imports a backend package directly.
"""

from __future__ import annotations

from importlib.metadata import entry_points

from drivers.errors import DeviceError
from drivers.rig import Rig

GROUP = "scanner.rigs"


def available_backends() -> list[str]:
    return sorted(ep.name for ep in entry_points(group=GROUP))


def open_rig(backend: str, **options) -> Rig:
    """Create the rig of backend ``backend`` with ``options`` (devices not yet opened)."""
    eps = {ep.name: ep for ep in entry_points(group=GROUP)}
    if backend not in eps:
        known = ", ".join(sorted(eps)) or "none (is the package installed with 'pip install .'?)"
        raise DeviceError(f"unknown rig backend {backend!r}; installed backends: {known}")
    return eps[backend].load()(**options)
