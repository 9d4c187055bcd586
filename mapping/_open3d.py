"""Import shim for Open3D: every module of locmap that needs Open3D imports it from here.

Open3D's Linux wheel links against ``libusb-1.0.so.0`` (for RealSense support) and fails to
import on machines without the system library. The PyPI package ``libusb-package`` ships a
copy; loading it first with ``RTLD_GLOBAL`` lets the dynamic linker resolve Open3D's
dependency from it, so no system package is needed.

Usage::

    from mapping._open3d import o3d
"""

from __future__ import annotations

import ctypes
import ctypes.util

from locmap.errors import NotAvailableError

__all__ = ["o3d", "preload_libusb"]

_preloaded: str | None = None


def preload_libusb() -> str | None:
    """Load a libusb-1.0 into the process's global symbol namespace, once.

    Returns
    -------
    str or None
        ``"system"`` when the system has its own libusb, the path of the bundled copy
        that was loaded, or None when neither exists (Open3D's import then fails).
    """
    global _preloaded
    if _preloaded is not None:
        return _preloaded
    if ctypes.util.find_library("usb-1.0"):
        _preloaded = "system"
        return _preloaded
    try:
        import libusb_package
    except ImportError:
        return None
    path = libusb_package.get_library_path()
    if path is None:
        return None
    ctypes.CDLL(str(path), mode=ctypes.RTLD_GLOBAL)
    _preloaded = str(path)
    return _preloaded


preload_libusb()

try:
    import open3d as o3d
except ImportError as exc:  # pragma: no cover - depends on the machine
    raise NotAvailableError(
        f"open3d could not be imported ({exc}); install the project with `make test` "
        "or `pip install -e .` so that open3d and libusb-package are present"
    ) from exc
