"""Import open3d with its system dependency satisfied.

open3d links against libusb-1.0; where the system library is absent, the copy that the PyPI
package ``libusb-package`` ships is loaded first. Use ``from questmaps.o3d import o3d``.
"""

from __future__ import annotations

import ctypes


def _load_open3d():
    try:
        import open3d
    except ImportError as exc:
        if "libusb" not in str(exc):
            raise
        import libusb_package

        ctypes.CDLL(str(libusb_package.get_library_path()), mode=ctypes.RTLD_GLOBAL)
        import open3d
    return open3d


o3d = _load_open3d()
