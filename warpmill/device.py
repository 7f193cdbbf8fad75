"""Warp start-up, quiet: the one place warpmill initialises Warp.

On a machine without an NVIDIA driver, Warp's native library prints "Warp CUDA warning:
Could not find or load the NVIDIA CUDA driver. GPU execution will not be available." on
file descriptor 2 when it initialises (``wp.init()``; no ``wp.config`` setting turns it off),
and its Python side prints a greeting unless ``wp.config.log_level`` is raised.  For a CPU
run that line is noise.  ``init_warp()`` initialises Warp with fd 2 redirected, drops that
line and passes any other native output on; ``require_device(name)`` says it once, clearly,
when the user asked for a CUDA device that is not there.

    >>> from warpmill.device import init_warp, require_device
    >>> wp = init_warp()                 # silent on a CPU-only machine
    >>> require_device("cpu")
    'cpu'
"""

from __future__ import annotations

import os
import sys
import tempfile

DRIVER_WARNING = "Could not find or load the NVIDIA CUDA driver"
"""The part of Warp's native start-up message that says the CUDA driver is missing."""

_state = {"driver_missing": False, "native_text": ""}


class DeviceError(RuntimeError):
    """The device a scene or the user asked for is not on this machine."""


def _quiet_config(wp) -> None:
    """No greeting or module-load lines on stdout (``quiet`` is ignored by newer Warp)."""
    if hasattr(wp, "LOG_WARNING") and hasattr(wp.config, "log_level"):
        wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)
    wp.config.quiet = True
    # warpmill never differentiates through a step: building no adjoint code halves the
    # compile time of a kernel variant (3d reference with events: 13.1 -> 5.9 s, 2 cores)
    wp.config.enable_backward = False


def _initialised(wp) -> bool:
    ctx = getattr(getattr(wp, "_src", None), "context", None)
    return getattr(ctx, "runtime", None) is not None


def init_warp():
    """Initialise Warp once, without its CUDA-driver warning; return the ``warp`` module.

    Safe to call many times (later calls only re-apply the quiet settings).  Native output of
    the start-up other than the driver warning is written to stderr as it came.
    """
    import warp as wp

    _quiet_config(wp)
    if _initialised(wp):
        return wp
    text = _run_with_fd2_captured(wp.init)
    lines = text.splitlines(keepends=True)
    _state["driver_missing"] = any(DRIVER_WARNING in ln for ln in lines)
    _state["native_text"] = text
    rest = "".join(ln for ln in lines if DRIVER_WARNING not in ln)
    if rest:
        sys.stderr.write(rest)
        sys.stderr.flush()
    return wp


def _run_with_fd2_captured(fn) -> str:
    """Call fn() with file descriptor 2 (where native code writes) sent to a temporary file;
    return what was written there.  Without a usable fd 2 (embedded interpreters) just call fn."""
    try:
        saved = os.dup(2)
    except OSError:
        fn()
        return ""
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        try:
            sys.stderr.flush()
        except (AttributeError, ValueError):
            pass
        os.dup2(tmp.fileno(), 2)
        try:
            fn()
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        tmp.seek(0)
        return tmp.read().decode("utf-8", "replace")


def cuda_missing_reason() -> str:
    """Why there is no CUDA device here, in words (after ``init_warp()``)."""
    if _state["driver_missing"]:
        return "the NVIDIA CUDA driver (libcuda) could not be found or loaded, so GPU execution is not available"
    return "Warp found no CUDA device"


def require_device(name: str, what: str = "run.device") -> str:
    """Check that the Warp device ``name`` ("cpu", "cuda", "cuda:N") is here; return its name.

    Raises ``DeviceError`` with one clear line (``what`` names the setting) when it is not,
    e.g. ``--device cuda`` on a machine without an NVIDIA driver.
    """
    wp = init_warp()
    names = [str(d) for d in wp.get_devices()]
    if name == "cuda":
        ok = any(n.startswith("cuda") for n in names)
    else:
        ok = name in names
    if ok:
        return name
    if str(name).startswith("cuda"):
        cuda = [n for n in names if n.startswith("cuda")]
        if cuda:
            raise DeviceError(f"{what} = {name!r}: no such CUDA device here (available: {', '.join(names)})")
        raise DeviceError(f"{what} = {name!r}: no CUDA device on this machine: {cuda_missing_reason()}; "
                          "use --device cpu")
    raise DeviceError(f"{what} = {name!r}: no such device here (available: {', '.join(names)}); use --device cpu")
