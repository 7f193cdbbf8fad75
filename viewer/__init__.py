"""Viewers of warpmill (issue 4): a live browser viewer and headless video, on one frame stream.

* ``frames``: the stream. ``Frame`` (one picture: balls, liner at its angle, time, revolutions,
  % critical, powers, overlays), ``MillInfo`` (the static mill), ``LiveSource`` (a Simulation
  stepped in a thread, its controls) and ``FileSource`` (a run file);
* ``playback``: ``Player``, a run file played back in wall time (a stream like LiveSource);
* ``overlay``: toe, shoulder and repose chord of a window of frames (``warpmill.analysis.load``);
* ``style``: colours shared by every backend;
* ``backend``: the backend interface, ``Viewer`` (stream -> backend at a steady rate), ``Controls``
  (the user's actions) and ``readouts`` (the texts every backend shows);
* ``live``: the viser backend (viser is imported there only); ``null``: the backend of the tests;
* ``render``: ``Renderer`` (numpy/PIL pictures of frames) and ``VideoWriter`` (MP4 through
  imageio-ffmpeg, GIF, PNG); ``commands``: the ``warpmill view`` and ``warpmill render`` commands.
"""
