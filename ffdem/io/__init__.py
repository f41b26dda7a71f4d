"""Output: VTU files for ParaView."""

from .vtu import contacts_path, write_vtu

__all__ = ["contacts_path", "write_vtu"]
