"""The frame stream and the viewers: the live source and the playback on the null backend, then the
viser viewer in real headless Chromium (Debian's chromium, driven by Playwright; .ci/run installs
it): the page connects, the canvas shows balls and lifters, the speed slider moves the server's
mill speed, the toe/shoulder readouts are the analysis of the same frames, several tabs, playback,
and Ctrl-C stopping `warpmill view`. Every wait polls with a deadline."""

import math
import os
import re
import shutil
import signal
import subprocess
import time
import urllib.request

import numpy as np
import pytest

from warpmill.analysis.load import shoulder_toe
from warpmill.scene import default_scene
from warpmill.viewer import style
from warpmill.viewer.backend import Controls, Viewer, readouts
from warpmill.viewer.frames import FileSource, LiveSource
from warpmill.viewer.playback import Player
from warpmill.viewer.null import NullBackend, null_viewer

SCENE = ["time.settle=0.1"]
CHROMIUM = shutil.which("chromium")


def poll(pred, timeout=30.0, step=0.05, what="condition"):
    end = time.monotonic() + timeout
    while True:
        v = pred()
        if v:
            return v
        if time.monotonic() > end:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(step)


# ---------------------------------------------------------------------------- null backend
@pytest.fixture
def live():
    src = LiveSource(default_scene().with_overrides(SCENE), overlay_interval=0.25)
    v = null_viewer(src).start()
    yield src, v
    v.stop()


def test_live_stream_settles_turns_and_streams_at_a_steady_rate(live):
    src, v = live
    nb: NullBackend = v.backend
    f = nb.wait_for(lambda f: f.revolutions > 0.05, timeout=60)
    assert f.info.dimension == "2d" and len(f.positions) == len(f.radii) == len(f.speeds)
    assert len(f.liner_polygons) == 12 and math.isfinite(f.steps_per_second) and f.real_time_factor > 0
    n0, t0 = nb.n_shown, time.monotonic()
    time.sleep(1.0)
    rate = (nb.n_shown - n0) / (time.monotonic() - t0)
    assert 10 < rate <= 35, rate  # ~30 frames per second, not one per step
    f = nb.wait_for(lambda f: all(math.isfinite(f.powers[r]) for r in f.powers) and math.isfinite(f.overlay.toe_deg),
                    timeout=60)
    assert all(p > 0 for p in f.powers.values())
    texts = readouts(f)
    assert texts["toe"].endswith("°") and texts["power, torque route"].endswith(" W")


def test_live_overlay_is_the_analysis_of_its_window(live):
    src, v = live
    f = v.backend.wait_for(lambda f: f.overlay.window is not None and math.isfinite(f.overlay.toe_deg), timeout=60)
    t, x, vel, w = f.overlay.window
    assert len(t) >= 3 and t[-1] <= f.time + 1e-9
    info = f.info
    st = shoulder_toe(x, vel, info.radii, info.mill_radius, info.inner_radius, w, info.direction, time=t,
                      gravity=info.gravity)
    assert f.overlay.toe_deg == pytest.approx(st["toe_deg"]) and f.overlay.shoulder_deg == pytest.approx(
        st["shoulder_deg"], nan_ok=True)


def test_live_controls_speed_pause_reset_restart(live):
    src, v = live
    c: Controls = v.controls
    nb = v.backend
    nb.wait_for(lambda f: f.revolutions > 0, timeout=60)
    c.set_speed(90)
    poll(lambda: src.percent_critical == 90 and np.isclose(src.sim.omega_np[0], src.info.omega(90)), what="speed")
    assert nb.wait_for(lambda f: f.percent_critical == 90).percent_critical == 90
    assert c.toggle_pause() is True
    f = nb.wait_for(lambda f: f.paused)
    time.sleep(0.3)
    assert nb.last.time == f.time and readouts(nb.last)["state"] == "paused"
    c.resume()
    nb.wait_for(lambda g: g.time > f.time + 0.01)
    c.set_liner("75")
    g = nb.wait_for(lambda g: g.info.scene.liner.profile == "75", timeout=60)
    assert g.time < f.time and g.percent_critical == 90  # a new run, at the speed set
    c.set_ball_size(20)
    g = nb.wait_for(lambda g: np.allclose(g.radii, 0.01), timeout=60)
    assert g.info.scene.liner.profile == "75" and len(g.radii) > 44
    t_before = nb.wait_for(lambda g: g.time > 0.05).time
    c.reset()
    nb.wait_for(lambda g: g.time < t_before and np.allclose(g.radii, 0.01), timeout=60)
    with pytest.raises(ValueError):
        c.set_liner("60")


def test_playback_follows_wall_time_and_seeks(short_run_file):
    src = FileSource(short_run_file)
    pl = Player(src, speed=1.0, loop=False)
    v = Viewer(pl, NullBackend()).start()
    try:
        f = v.backend.wait_for(lambda f: f.index >= 10, timeout=10)
        assert f.n_frames == src.n_frames and readouts(f)["frame"].startswith(f"{f.index + 1} /")
        v.controls.pause()
        i = pl.index()
        time.sleep(0.3)
        assert pl.index() == i
        v.controls.seek(3)
        assert v.backend.wait_for(lambda f: f.index == 3).time == pytest.approx(src.times[3])
        v.controls.resume()
        v.backend.wait_for(lambda f: f.index == src.n_frames - 1, timeout=20)  # plays to the end, stays there
    finally:
        v.stop()


def test_paused_timeline_shows_the_frame_the_player_stopped_on(short_run_file):
    """The timeline follows playback at the readout rate only; where playback stops (the Pause
    button, the last frame without a loop) it must show the player's frame, or the page shows a
    stale frame (and a seek to it would not move)."""
    from warpmill.viewer.live import ViserViewer

    pl = Player(FileSource(short_run_file), loop=False)
    v = ViserViewer(pl, host="127.0.0.1", port=0).start()
    try:
        be = v.backend
        be.readout_rate = 1e-6  # the timeline no longer follows playback: it stays at frame 0
        poll(lambda: pl.index() >= 3, timeout=20, what="playback")
        be._toggle()  # what the page's Pause button calls
        assert pl.paused and pl.index() >= 3
        assert be.gui["frame"].value == pl.index()
        be._toggle()  # plays on to the end, where playback without a loop stops: the timeline is there too
        last = pl.source.n_frames - 1
        poll(lambda: be.gui["frame"].value == last, timeout=30, what="the timeline at the last frame")
        assert pl.index() == last
    finally:
        v.stop()


# ---------------------------------------------------------------------------- browser
needs_browser = pytest.mark.skipif(CHROMIUM is None, reason="needs Debian's chromium (.ci/run installs it)")


@pytest.fixture(scope="module")
def browser():
    sync_api = pytest.importorskip("playwright.sync_api")
    if CHROMIUM is None:
        pytest.skip("needs Debian's chromium (.ci/run installs it)")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM,
                              args=["--no-sandbox", "--enable-unsafe-swiftshader", "--use-angle=swiftshader"])
        yield b
        b.close()


@pytest.fixture(scope="module")
def served():
    from warpmill.viewer.live import ViserViewer

    src = LiveSource(default_scene().with_overrides(SCENE), overlay_interval=0.25)
    v = ViserViewer(src, host="127.0.0.1", port=0).start()
    assert v.url.startswith("http://127.0.0.1:") and not v.url.endswith(":0/")
    yield src, v
    v.stop()


def readout(page, label):
    return page.locator(f"xpath=//label[text()='{label}']/ancestor::div[contains(@class,'mantine-Flex-root')][1]"
                        "//input").input_value()


def number(text):
    m = re.search(r"-?\d+(?:\.\d+)?", text.replace(",", ""))
    return float(m.group()) if m else math.nan


def open_page(browser, url):
    # a small canvas: software WebGL on two busy cores draws it several times faster
    page = browser.new_page(viewport={"width": 800, "height": 560})
    page.goto(url)
    poll(lambda: number(readout(page, "simulated time")) > 0, timeout=60, what="the page's first readouts")
    return page


def canvas_free(page, xy):
    """Which pixels of the canvas no GUI covers: left of the control panel, outside notifications
    (software WebGL shows one)."""
    panel_x = page.get_by_text("colour by", exact=True).bounding_box()["x"] - 20
    ok = xy[:, 0] < panel_x
    notes = page.locator(".mantine-Notification-root")
    for k in range(notes.count()):
        b = notes.nth(k).bounding_box()
        if b:
            inside = ((xy[:, 0] > b["x"] - 4) & (xy[:, 0] < b["x"] + b["width"] + 4) & (xy[:, 1] > b["y"] - 4)
                      & (xy[:, 1] < b["y"] + b["height"] + 4))
            ok &= ~inside
    return ok


def project(points, cam_z, fov_deg, width, height, x0=0.0, y0=0.0):
    """Pixel coordinates of world points for the viewer's camera at (0, 0, cam_z) looking along -z
    (three.js perspective: vertical field of view, y up), on a canvas of width x height pixels whose
    top-left corner is at (x0, y0) on the page."""
    p = np.asarray(points, float)
    depth = cam_z - p[:, 2]
    f = 1.0 / math.tan(math.radians(fov_deg) / 2)
    ndc = np.stack([p[:, 0] * f / (depth * width / height), p[:, 1] * f / depth], 1)
    return np.stack([x0 + (ndc[:, 0] + 1) / 2 * width, y0 + (1 - ndc[:, 1]) / 2 * height], 1)


def canvas_box(page):
    """The 3D canvas on the page (the largest canvas: the power plot in the panel is one too)."""
    boxes = [page.locator("canvas").nth(k).bounding_box() for k in range(page.locator("canvas").count())]
    return max((b for b in boxes if b), key=lambda b: b["width"] * b["height"])


def page_camera(v, page):
    """The camera of the page's client once the server has framed it for the page's canvas:
    (position, fov [deg], canvas box)."""
    def framed():
        box = canvas_box(page)  # the canvas of the page's current size (the docked panel beside it)
        if abs(box["height"] - page.viewport_size["height"]) > 2:
            return None
        client = max(v.server.get_clients().values(), key=lambda c: c.client_id)  # the newest page
        cam = client.camera
        if cam.update_timestamp == 0.0 or abs(cam.aspect - box["width"] / box["height"]) > 0.01:
            return None
        want = v.backend.camera_for(cam.aspect, cam.fov)[0]
        return (cam, box) if np.allclose(cam.position, want, atol=1e-4) else None

    cam, box = poll(framed, timeout=30, what="the page's camera framed for its canvas")
    return np.asarray(cam.position, float), math.degrees(cam.fov), box


@pytest.fixture(scope="module")
def page(browser, served):
    page = open_page(browser, served[1].url)
    yield page
    page.close()


@needs_browser
def test_page_shows_balls_and_lifters(page, served, tmp_path):
    from PIL import Image

    src, v = served
    try:
        poll(lambda: number(readout(page, "revolutions")) > 0.05, timeout=60, what="the mill turning")
        page.get_by_role("button", name="Pause").click()
        poll(lambda: src.paused and readout(page, "state") == "paused", what="pause from the page")
        f = src.latest()
        time.sleep(2.0)  # the (software-rendered) canvas catches up with the last frame
        shot = tmp_path / "viewer.png"
        page.screenshot(path=str(shot))
        if os.environ.get("WARPMILL_SHOTS"):  # keep the picture to look at
            shutil.copy(shot, os.path.join(os.environ["WARPMILL_SHOTS"], "viewer.png"))
        img = np.asarray(Image.open(shot).convert("RGB")).astype(int)
        pos, fov, box = page_camera(v, page)
        view = (pos[2], fov, box["width"], box["height"], box["x"], box["y"])
        xy = project(f.positions, *view)
        free = canvas_free(page, xy)
        assert free.sum() >= 10
        px = np.floor(xy[free]).astype(int)
        got = img[px[:, 1], px[:, 0]]
        want = style.ball_colours(f)[free].astype(int)
        hit = (np.abs(got - want).max(axis=1) <= 70).mean()
        assert hit >= 0.8, hit
        z_front = 0.5 * f.info.thickness  # the lifters' front caps face the camera
        lifters = np.array([np.append(p.mean(axis=0), z_front) for p in f.liner_polygons])
        q = np.floor(project(lifters, *view)).astype(int)
        q = q[canvas_free(page, q)]
        assert len(q) >= 3
        grey = img[q[:, 1], q[:, 0]]
        spread = grey.max(axis=1) - grey.min(axis=1)
        assert ((grey.mean(axis=1) > 70) & (spread < 40)).mean() >= 0.8, grey  # lit grey lifters
    finally:
        page.get_by_role("button", name="Resume").click()
        poll(lambda: not src.paused, what="resume from the page")


def test_frame_camera_fits_the_ring_to_the_smaller_side():
    from warpmill.viewer.live import FRAME_MARGIN, frame_camera

    r, fov = 0.21, math.radians(75)
    for w, h in ((1076, 900), (476, 560), (1596, 1080), (300, 900)):
        pos, look = frame_camera(r, 0.015, 0.0, w / h, fov)
        assert pos[:2] == (0.0, 0.0) and look == (0.0, 0.0, 0.0)
        xy = project([[r, 0, 0.015], [-r, 0, 0.015], [0, r, 0.015], [0, -r, 0.015]], pos[2], 75, w, h)
        width, height = np.ptp(xy[:, 0]), np.ptp(xy[:, 1])
        assert width == pytest.approx(height) and width == pytest.approx(min(w, h) / FRAME_MARGIN, rel=1e-6)


@needs_browser
def test_the_whole_mill_shows_beside_the_panel(browser, served, tmp_path):
    """At common window sizes (one page, resized: the camera is framed again) the shell, a ring at the
    front face seen along the axis, lies wholly on the canvas, left of the control panel, and fills most
    of the canvas's height: sampled round the projected ring the screenshot is the lit shell, just
    outside it the dark background."""
    from PIL import Image

    src, v = served
    src.pause()  # a still charge: the two cores go to the software-rendered canvas
    page = browser.new_page(viewport={"width": 1400, "height": 900})
    try:
        page.goto(v.url)
        poll(lambda: readout(page, "simulated time") != "", timeout=60, what="the page's first readouts")
        for width, height in ((1400, 900), (1280, 720), (1920, 1080)):
            page.set_viewport_size({"width": width, "height": height})
            pos, fov, box = page_camera(v, page)
            time.sleep(1.5)  # the canvas draws the framed view
            shot = tmp_path / f"viewer_{width}x{height}.png"
            page.screenshot(path=str(shot))
            if os.environ.get("WARPMILL_SHOTS"):
                shutil.copy(shot, os.path.join(os.environ["WARPMILL_SHOTS"], shot.name))
            img = np.asarray(Image.open(shot).convert("RGB")).astype(int)
            info = src.info
            wall = 0.05 * info.mill_radius
            a = np.linspace(0, 2 * math.pi, 720, endpoint=False)
            view = (pos[2], fov, box["width"], box["height"], box["x"], box["y"])

            def ring(r):
                return project(np.column_stack([r * np.cos(a), r * np.sin(a), np.full(len(a), 0.5 * info.thickness)]),
                               *view)

            outer = ring(info.outer_radius + wall)
            panel_x = page.get_by_text("colour by", exact=True).bounding_box()["x"] - 20
            size = f"{width}x{height}"
            assert outer[:, 0].min() >= box["x"] + 2, size
            assert outer[:, 0].max() <= min(panel_x, box["x"] + box["width"]) - 2, size  # left of the panel
            assert outer[:, 1].min() >= box["y"] + 2 and outer[:, 1].max() <= box["y"] + box["height"] - 2, size
            assert np.ptp(outer[:, 1]) >= 0.75 * min(box["height"], box["width"]), size  # framed, not lost
            on = np.floor(ring(info.mill_radius + 0.6 * wall)).astype(int)  # the front face of the shell ring
            off = np.floor(ring(info.outer_radius + 1.8 * wall)).astype(int)  # the background just outside
            free = canvas_free(page, on) & canvas_free(page, off)
            assert free.mean() > 0.6, size
            shell, back = img[on[free, 1], on[free, 0]], img[off[free, 1], off[free, 0]]
            assert ((shell.max(axis=1) > 40) & (np.ptp(shell, axis=1) < 40)).mean() >= 0.95, size  # lit grey
            assert (back.max(axis=1) < 35).mean() >= 0.95, size
    finally:
        page.close()
        src.resume()


@needs_browser
def test_speed_slider_moves_the_server_speed(page, served):
    src, v = served
    try:
        start = src.percent_critical
        thumb = page.get_by_role("slider").first
        thumb.focus()
        for _ in range(5):
            thumb.press("ArrowRight")
        poll(lambda: src.percent_critical == start + 5, what="the server's speed to follow the slider")
        poll(lambda: np.isclose(src.sim.omega_np[0], src.info.omega(start + 5)), what="the mill's omega")
        poll(lambda: readout(page, "mill speed").startswith(f"{start + 5:.1f} %"), what="the speed readout")
    finally:
        v.controls.set_speed(75)


@needs_browser
def test_toe_shoulder_readouts_are_the_analysis_of_the_same_frames(page, served):
    src, v = served
    try:
        poll(lambda: math.isfinite(number(readout(page, "toe"))) and math.isfinite(number(readout(page, "shoulder"))),
             timeout=60, what="toe and shoulder readouts")
        v.controls.pause()
        poll(lambda: readout(page, "state") == "paused", what="paused")
        time.sleep(0.6)  # the overlay thread recomputes the frozen window at least once
        ov = src.latest().overlay
        t, x, vel, w = ov.window
        info = src.info
        st = shoulder_toe(x, vel, info.radii, info.mill_radius, info.inner_radius, w, info.direction, time=t,
                          gravity=info.gravity)
        poll(lambda: abs(number(readout(page, "toe")) - st["toe_deg"]) <= 0.051, what=f"toe {st['toe_deg']:.2f}")
        assert abs(number(readout(page, "shoulder")) - st["shoulder_deg"]) <= 0.051
        assert 90 < st["toe_deg"] < 270
    finally:
        v.controls.resume()


@needs_browser
def test_several_tabs_and_a_closing_tab(browser, page, served):
    src, v = served
    other = open_page(browser, v.url)  # a second tab beside the module's page
    poll(lambda: len(v.server.get_clients()) >= 2, what="two clients")
    t0 = number(readout(page, "simulated time"))
    poll(lambda: number(readout(other, "simulated time")) > t0, what="the second tab following the run")
    other.close()
    poll(lambda: len(v.server.get_clients()) == 1, what="the closed tab's client to go")
    t1 = src.latest().time
    poll(lambda: number(readout(page, "simulated time")) > t1 + 0.05, what="the run going on after a tab closed")
    assert src.error is None


@needs_browser
def test_playback_page_has_a_timeline(browser, short_run_file, served):
    from warpmill.viewer.live import ViserViewer

    served[0].pause()  # the live run of the other tests would share the two cores with this one
    pl = Player(FileSource(short_run_file), loop=True)
    v = ViserViewer(pl, port=0).start()

    def seek(page, thumb, key, want, timeout=10.0):
        """Move the timeline to its start (``key`` "Home") or end ("End") until the player is at
        frame ``want``: by the key on the focused thumb, and every other try by a click on that
        end of the slider's track (a press that lands while the page still takes the server's
        slider updates can be lost)."""
        end = time.monotonic() + timeout
        tries = 0
        while pl.index() != want:
            if time.monotonic() > end:
                return False
            if tries % 2 == 0:
                thumb.focus()
                page.keyboard.press(key)
            else:
                box = page.locator(".mantine-Slider-root").first.bounding_box()
                x = box["x"] + 1 if key == "Home" else box["x"] + box["width"] - 1
                page.mouse.click(x, box["y"] + 0.5 * box["height"])
            tries += 1
            time.sleep(0.5)
        return True

    try:
        # a fresh page up to three times: a key press can be lost while the page takes the server's
        # updates
        for attempt in range(3):
            page = open_page(browser, v.url)
            try:
                if not pl.paused:
                    page.get_by_role("button", name="Pause").click()
                    poll(lambda: pl.paused, what="pause")
                thumb = page.get_by_role("slider").first
                # from the first frame: paused on the last one, a seek to the end would not move
                if seek(page, thumb, "Home", 0) and seek(page, thumb, "End", pl.source.n_frames - 1):
                    poll(lambda: readout(page, "frame").startswith(f"{pl.source.n_frames} /"),
                         what="the frame readout")
                    break
            finally:
                page.close()
        else:
            raise AssertionError(f"the timeline did not seek to the start and the end on three page loads "
                                 f"(player at frame {pl.index()} of {pl.source.n_frames}, paused {pl.paused})")
    finally:
        v.stop()
        served[0].resume()


def test_view_command_serves_and_stops_on_ctrl_c(run_cli):
    p = run_cli.popen("view", "--port", "0", "--set", "time.settle=0.05", stderr=subprocess.PIPE,
                      stdout=subprocess.DEVNULL)
    try:
        url = None
        end = time.monotonic() + 90
        while url is None and time.monotonic() < end:
            line = p.stderr.readline()
            m = re.search(r"open (http://127\.0\.0\.1:\d+/)", line)
            url = m.group(1) if m else None
            if not line and p.poll() is not None:
                break
        assert url, "no URL printed"
        with urllib.request.urlopen(url, timeout=10) as r:
            assert r.status == 200 and b"<html" in r.read(2000).lower()
        p.send_signal(signal.SIGINT)
        assert p.wait(timeout=30) == 0
        with pytest.raises(OSError):
            urllib.request.urlopen(url, timeout=2)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
