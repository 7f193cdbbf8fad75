"""What the ``warpmill`` commands share (warpmill/cli.py, warpmill/cli_tools.py and
viewer/commands.py): the user-error type and its one-line report, the scene of a command
(a scene file or the reference mill, then ``--set`` and ``--device``), the device check and the
quiet Warp start-up.

A user error (bad option, scene field or file; an output that exists; no such device) is
reported as one line ``warpmill: error: ...`` on stderr with exit status 2 (``EXIT_USER_ERROR``).
"""

from __future__ import annotations

import json
import os
import sys

from .scene import Scene, SceneError, default_scene

EXIT_USER_ERROR = 2
"""Exit status of a user error."""


class UserError(Exception):
    """A mistake of the user's (not a bug): reported in one line, exit status 2."""


def print_error(message) -> int:
    """Report a user error: ``warpmill: error: message`` on stderr; return its exit status (2)."""
    print(f"warpmill: error: {message}", file=sys.stderr)
    return EXIT_USER_ERROR


def quiet_warp():
    """Initialise Warp without its greeting on stdout or its CUDA-driver warning on stderr
    (``warpmill.device.init_warp``); return the ``warp`` module."""
    from .device import init_warp

    return init_warp()


def refuse_directory(path, what: str = "a scene file") -> None:
    """UserError ``PATH: is a directory, not <what>`` when ``path`` names a folder."""
    if path and os.path.isdir(path):
        raise UserError(f"{path}: is a directory, not {what}")


def load_scene(path=None, sets=(), device=None, *, base: Scene | None = None) -> Scene:
    """The scene a command runs: the scene file ``path`` (when given; else ``base``, else the
    reference mill), with the ``--set`` settings ``sets`` ("section.key=value") and then
    ``--device`` (run.device) applied; validated.

    A folder for ``path`` is a UserError; a bad file or field raises SceneError naming it."""
    if path:
        refuse_directory(path)
        scene = Scene.from_toml(path)
    else:
        scene = base if base is not None else default_scene()
    if sets:
        scene = scene.with_overrides(sets)
    if device:
        scene = scene.with_overrides([f"run.device={json.dumps(device)}"])
    return scene.validate()


def check_device(scene: Scene) -> None:
    """UserError (one line) unless the scene's run.device is on this machine."""
    from .device import DeviceError, require_device

    try:
        require_device(scene.run.device)
    except DeviceError as e:
        raise UserError(str(e)) from None


__all__ = ["EXIT_USER_ERROR", "SceneError", "UserError", "check_device", "load_scene", "print_error", "quiet_warp",
           "refuse_directory"]


class ProgressBar:
    """A tqdm bar on stderr fed by ``progress(done, total)`` callbacks (the total may change
    as it goes): what ``run``, ``render`` and the API show on long work."""

    def __init__(self, desc: str, unit: str = "step", unit_scale: bool = True):
        from tqdm import tqdm

        tty = sys.stderr.isatty()
        self.bar = tqdm(total=1, unit=unit, unit_scale=unit_scale, desc=desc, file=sys.stderr,
                        dynamic_ncols=tty, mininterval=0.1 if tty else 5.0)

    def __call__(self, done, total):
        if self.bar.total != total:
            self.bar.total = total
            self.bar.refresh()
        self.bar.update(done - self.bar.n)

    def close(self):
        self.bar.close()
