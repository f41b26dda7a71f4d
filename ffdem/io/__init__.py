"""Output: VTU files and PVD time series for ParaView (docs/output.md)."""

from .bolts import bolts_path
from .pvd import write_pvd
from .pvtu import write_pvtu
from .steps import StepRecorder
from .vtu import contacts_path, points_path, write_vtu

__all__ = [
    "StepRecorder",
    "bolts_path",
    "contacts_path",
    "points_path",
    "write_pvd",
    "write_pvtu",
    "write_vtu",
]
