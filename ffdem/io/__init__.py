"""Output: VTU files and PVD time series for ParaView (docs/output.md)."""

from .vtu import contacts_path, points_path, write_vtu

__all__ = ["contacts_path", "points_path", "write_vtu"]
