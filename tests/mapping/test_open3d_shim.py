"""The Open3D shim must import on a machine without a system libusb (as CI's fresh machine)."""

import subprocess
import sys
import textwrap


def _run(code: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=120
    )


def test_shim_imports_open3d_in_a_fresh_process():
    proc = _run(
        """
        import sys
        assert "open3d" not in sys.modules
        from mapping._open3d import o3d, preload_libusb
        import numpy as np
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.zeros((4, 3))))
        print(len(pc.points), preload_libusb())
        """
    )
    assert proc.returncode == 0, proc.stderr
    n, how = proc.stdout.split(maxsplit=1)
    assert n == "4" and how.strip()


def test_shim_uses_the_bundled_libusb_when_the_system_has_none():
    # Hide any system libusb from ctypes' lookup: the shim must fall back to the copy from
    # the libusb-package wheel, and Open3D must still import.
    proc = _run(
        """
        import ctypes.util, os
        real = ctypes.util.find_library
        ctypes.util.find_library = lambda name: None if "usb" in name else real(name)
        from mapping._open3d import o3d, preload_libusb
        path = preload_libusb()
        assert path != "system" and os.path.exists(path), path
        assert "libusb_package" in path
        print(o3d.__version__)
        """
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip()


def test_every_package_imports():
    proc = _run("import locmap, rssi, slam, mapping, traversability, mapping._open3d")
    assert proc.returncode == 0, proc.stderr
