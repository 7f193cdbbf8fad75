"""Viewer backends and the loop that feeds them: one interface for the browser viewer (viser,
``viewer/live.py``) and the null backend of the tests (``viewer/null.py``).

A stream (``frames.LiveSource`` or ``frames.Player``) makes frames; ``Viewer`` takes its latest
frame at a steady rate and hands it to a backend's ``show``. What the user can do (speed, lifter
profile, ball size, pause, reset, colouring, timeline) goes through ``Controls``, whichever
backend's widgets call it, and what is shown as text comes from ``readouts``.
"""

from __future__ import annotations

import math
import threading
import time

from warpmill.scene import PROFILES

from .frames import ROUTES, Frame
from .style import COLOURINGS

LINER_CHOICES = (*PROFILES, "plain")
"""Liner choices of the viewer: the named lifter profiles of the study, or a plain shell."""
BALL_SIZES_MM = (10, 15, 20, 30)
"""Ball diameters of the study [mm]."""


def _f(x, spec, unit=""):
    return (format(x, spec) + unit) if x is not None and math.isfinite(x) else "n/a"


def readouts(frame: Frame) -> dict:
    """Label -> text of every readout of a frame (the same in every backend)."""
    ov = frame.overlay
    rpm = frame.percent_critical / 100.0 * frame.info.critical_rpm
    out = {
        "simulated time": _f(frame.time, ".3f", " s"),
        "revolutions": _f(frame.revolutions, ".2f"),
        "mill speed": f"{frame.percent_critical:.1f} % critical ({rpm:.1f} rpm)",
        "steps per second": _f(frame.steps_per_second, ",.0f"),
        "real-time factor": _f(frame.real_time_factor, ".3f"),
    }
    for r in ROUTES:
        out[f"power, {r} route"] = _f(frame.powers.get(r), ".1f", " W")
    out["toe"] = _f(ov.toe_deg, ".1f", "°")
    out["shoulder"] = _f(ov.shoulder_deg, ".1f", "°")
    out["repose (chord)"] = _f(ov.repose_deg, ".1f", "°")
    if frame.n_frames is not None:
        out["frame"] = f"{frame.index + 1} / {frame.n_frames}"
    if frame.paused:
        out["state"] = "paused"
    return out


class Controls:
    """The user's actions on a stream (a LiveSource or a Player)."""

    def __init__(self, stream):
        self.stream = stream
        self.colouring = "speed"
        self.live = getattr(stream, "kind", "") == "live"

    # live simulation
    def set_speed(self, percent: float):
        self.stream.set_percent_critical(float(percent))

    def set_liner(self, choice: str):
        """A named lifter profile ("45", "75", "90") or "plain"; restarts the run."""
        if choice == "plain":
            self.stream.restart(["liner.kind=plain"])
        elif choice in PROFILES:
            self.stream.restart(["liner.kind=lifters", f"liner.profile={choice}"])
        else:
            raise ValueError(f"liner {choice!r}: one of {', '.join(LINER_CHOICES)}")

    def set_ball_size(self, mm: float):
        """Mono-size balls of ``mm`` millimetres; restarts the run."""
        self.stream.restart(["media.sizes=none", f"media.diameter={float(mm) / 1000.0!r}"])

    def reset(self):
        if self.live:
            self.stream.reset()
        else:
            self.stream.seek(0)

    # both
    def pause(self):
        self.stream.pause()

    def resume(self):
        self.stream.resume()

    def toggle_pause(self) -> bool:
        """Pause or resume; returns True when now paused."""
        paused = not self.stream.paused
        (self.pause if paused else self.resume)()
        return paused

    def set_colouring(self, colouring: str):
        if colouring not in COLOURINGS:
            raise ValueError(f"colouring {colouring!r}: one of {', '.join(COLOURINGS)}")
        self.colouring = colouring

    # playback
    def seek(self, index: int):
        self.stream.seek(int(index))

    def set_playback_speed(self, speed: float):
        self.stream.speed = float(speed)
        self.stream.seek(self.stream.index())


class Backend:
    """A viewer backend. ``open`` gets the stream and its Controls, ``show`` each new frame (from
    the Viewer's thread), ``close`` ends it."""

    def open(self, stream, controls: Controls) -> None:
        self.stream, self.controls = stream, controls

    def show(self, frame: Frame) -> None:
        raise NotImplementedError

    def close(self) -> None:
        pass


class Viewer:
    """Feeds the latest frame of ``stream`` to ``backend`` at ``rate`` frames per second, in a
    thread; ``start`` also starts the stream, ``stop`` stops both."""

    def __init__(self, stream, backend: Backend, rate: float = 30.0):
        self.stream, self.backend, self.rate = stream, backend, float(rate)
        self.controls = Controls(stream)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.shown = 0
        self.error: BaseException | None = None

    def start(self) -> "Viewer":
        self.backend.open(self.stream, self.controls)
        self.stream.start()
        self._thread = threading.Thread(target=self._loop, name="warpmill-viewer", daemon=True)
        self._thread.start()
        return self

    def _loop(self):
        last = None
        period = 1.0 / self.rate
        t_next = time.perf_counter()
        try:
            while not self._stop.is_set():
                f = self.stream.latest()
                if f is not None and f is not last:
                    self.backend.show(f)
                    self.shown += 1
                    last = f
                t_next = max(t_next + period, time.perf_counter())
                self._stop.wait(max(0.0, t_next - time.perf_counter()))
        except BaseException as e:  # reported by wait()
            self.error = e
            raise

    def wait(self, timeout: float | None = None) -> None:
        """Block until stopped, the stream failed, or ``timeout`` [s] passed (Ctrl-C interrupts)."""
        end = None if timeout is None else time.monotonic() + timeout
        while not self._stop.is_set() and self.error is None and getattr(self.stream, "error", None) is None:
            if end is not None and time.monotonic() >= end:
                return
            time.sleep(0.2)

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(10.0)
            self._thread = None
        try:
            self.stream.stop()
        finally:
            self.backend.close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()
