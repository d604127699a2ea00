"""Carrier trajectories for the stub world: the single source is ``mocap.scene.trajectory``.

The trajectory math lives in ``mocap/`` because the flight app (``aaal carrier`` flies the
real carrier with it) and the stub world both need it, and ``mocap`` is the one package both
may import. This module keeps the stub's historical import path.
"""

from mocap.scene.trajectory import Carrier, CarrierConfig, CarrierKind, CarrierSample

__all__ = ["Carrier", "CarrierConfig", "CarrierKind", "CarrierSample"]
