"""Headless rendering (viewer/render.py) and the file frame stream (viewer/frames.py): the video
decodes with the right frame count, size and rate, and its frames show the balls and lifters
where the run file says they are."""

import math
import os

import imageio_ffmpeg
import numpy as np
import pytest
from PIL import Image

from warpmill.analysis.load import dynamic_angle_of_repose, shoulder_toe
from warpmill.io import read_run
from warpmill.scene import default_scene
from warpmill.viewer import style
from warpmill.viewer.frames import FileSource, MillInfo
from warpmill.viewer.render import Renderer, frame_indices, render_run

def decode(path):
    gen = imageio_ffmpeg.read_frames(str(path))
    meta = next(gen)
    w, h = meta["size"]
    return meta, [np.frombuffer(b, np.uint8).reshape(h, w, 3) for b in gen]


def near(a, b, tol):
    return np.abs(np.asarray(a, int) - np.asarray(b, int)).max(axis=-1) <= tol


def test_file_source_frames_are_the_run_frames(short_run_file):
    src = FileSource(short_run_file)
    raw = read_run(short_run_file)
    assert src.n_frames == len(raw["frames"]["time"]) > 20
    f = src.frame(src.n_frames - 1)
    np.testing.assert_allclose(f.positions, raw["frames"]["positions"][-1])
    np.testing.assert_allclose(f.speeds, np.linalg.norm(raw["frames"]["velocities"][-1], axis=1), rtol=1e-5)
    ang = float(raw["frames"]["liner_angle"][-1, 0])
    assert f.liner_angle == pytest.approx(ang)
    c, s = math.cos(ang), math.sin(ang)
    p0 = src.info.polygons[0]
    np.testing.assert_allclose(f.liner_polygons[0], p0 @ np.array([[c, -s], [s, c]]).T, atol=1e-12)
    assert f.revolutions > 0.3 and f.percent_critical == pytest.approx(75.0)
    assert all(math.isfinite(f.powers[r]) and f.powers[r] > 0 for r in ("torque", "balance", "dissipation"))


def test_overlay_is_the_analysis_of_its_window(short_run_file):
    src = FileSource(short_run_file)
    i = src.n_frames - 1
    ov = src.overlay(i)
    idx = ov.frames
    assert idx is not None and len(idx) >= 5 and idx[-1] <= i
    raw = read_run(short_run_file)
    x, v, t = raw["frames"]["positions"][idx], raw["frames"]["velocities"][idx], raw["frames"]["time"][idx]
    info = src.info
    st = shoulder_toe(x, v, info.radii, info.mill_radius, info.inner_radius, src.omega_abs, info.direction,
                      time=t, gravity=info.gravity)
    assert ov.toe_deg == pytest.approx(st["toe_deg"]) and ov.shoulder_deg == pytest.approx(st["shoulder_deg"])
    rep = dynamic_angle_of_repose(x, info.radii, info.mill_radius, st["toe_deg"], st["shoulder_deg"], info.direction)
    assert ov.repose_deg == pytest.approx(rep["chord_deg"])
    assert 90 < ov.toe_deg < 270 and (ov.shoulder_deg < 120 or ov.shoulder_deg > 330)  # charge on the rising side


def overlay_footprint(frame, renderer, grow=3):
    """Pixels the toe / shoulder / repose overlay draws over (where the picture differs from the
    same frame drawn without overlays), grown by ``grow`` pixels for the video's colour blur."""
    plain = Renderer(renderer.info, renderer.layout.width, renderer.layout.height, colouring=renderer.colouring, pdp=renderer.pdp,
                     overlays=False).render(frame)
    m = np.any(renderer.render(frame) != plain, axis=-1)
    out = m.copy()
    for dy in range(-grow, grow + 1):
        for dx in range(-grow, grow + 1):
            out |= np.roll(np.roll(m, dy, 0), dx, 1)
    return out


def check_picture(img, frame, renderer, colouring="speed"):
    """The centre pixels of the balls the overlay does not cover show their colours, and the
    lifters' centroids show the liner; returns the shares of each that do and the share of the
    balls left uncovered by the overlay."""
    cols = style.ball_colours(frame, colouring)
    px = np.floor(renderer.to_px(frame.positions[:, :2])).astype(int)
    inside = (px[:, 0] >= 0) & (px[:, 0] < img.shape[1]) & (px[:, 1] >= 0) & (px[:, 1] < img.shape[0])
    assert inside.all()
    cover = overlay_footprint(frame, renderer)
    free = ~cover[px[:, 1], px[:, 0]]
    got = img[px[:, 1], px[:, 0]]
    balls_ok = near(got[free], cols[free], 60).mean()
    lifters = np.array([p.mean(axis=0) for p in frame.liner_polygons])
    q = np.floor(renderer.to_px(lifters)).astype(int)
    q = q[~cover[q[:, 1], q[:, 0]]]
    lifters_ok = near(img[q[:, 1], q[:, 0]], style.LINER, 30).mean()
    return balls_ok, lifters_ok, free.mean()


def test_rendered_frame_shows_balls_and_lifters(short_run_file):
    src = FileSource(short_run_file, pdp=True)
    f = src.frame(src.n_frames - 1)
    r = Renderer(src.info, 640, 360, pdp=True)
    img = r.render(f)
    assert img.shape == (360, 640, 3) and img.dtype == np.uint8
    balls_ok, lifters_ok, free = check_picture(img, f, r)
    assert balls_ok == 1.0 and lifters_ok >= 0.8 and free >= 0.5, (balls_ok, lifters_ok, free)
    # away from every ball, the inside of the mill is the background colour
    far = np.array([0.0, 0.0])
    while np.min(np.linalg.norm(f.positions[:, :2] - far, axis=1)) < 2 * f.radii.max():
        far += [0.0, 0.02]
    p = np.floor(r.to_px(far + [0.01, 0])).astype(int)
    assert near(img[p[1], p[0]], style.INTERIOR, 12)


def test_mp4_frame_count_size_rate_and_content(short_run_file, tmp_path):
    src = FileSource(short_run_file)
    out = tmp_path / "run.mp4"
    res = render_run(src, str(out), width=640, height=360, fps=25)
    n = len(frame_indices(src.times, 25))
    assert res["frames"] == n and n >= 15
    meta, frames = decode(out)
    assert meta["size"] == (640, 360) and meta["fps"] == pytest.approx(25.0) and meta["codec"] == "h264"
    assert len(frames) == n
    r = Renderer(src.info, 640, 360)
    for k in (0, n // 2, n - 1):
        img = frames[k]
        assert img.std() > 20  # not blank
        f = src.frame(int(res["indices"][k]))
        balls_ok, lifters_ok, free = check_picture(img, f, r)
        assert balls_ok == 1.0 and lifters_ok >= 0.8 and free >= 0.5, (k, balls_ok, lifters_ok, free)
        # and the decoded picture is the rendered one, up to compression
        assert np.abs(img.astype(int) - r.render(f).astype(int)).mean() < 4.0


def test_gif_and_png_frames(short_run_file, tmp_path):
    src = FileSource(short_run_file)
    res = render_run(src, str(tmp_path / "clip.gif"), width=160, height=120, fps=10, end=0.5)
    n = len(frame_indices(src.times, 10, end=0.5))
    assert res["frames"] == n
    with Image.open(tmp_path / "clip.gif") as im:
        assert im.n_frames == n and im.size == (160, 120)
    render_run(src, str(tmp_path / "png") + os.sep, width=160, height=120, fps=10, end=0.3)
    files = sorted(os.listdir(tmp_path / "png"))
    assert files[0] == "frame_00000.png" and len(files) == len(frame_indices(src.times, 10, end=0.3))


def test_frame_indices_pick_the_frame_at_or_before_each_video_time():
    t = np.arange(0, 1.0001, 0.02)
    np.testing.assert_array_equal(frame_indices(t, 50), np.arange(len(t)))
    np.testing.assert_array_equal(frame_indices(t, 25), np.arange(0, len(t), 2))
    np.testing.assert_array_equal(frame_indices(t, 50, speed=0.5)[:4], [0, 0, 1, 1])
    with pytest.raises(ValueError):
        frame_indices(t, 25, start=2.0)


def synthetic_run(dim, sizes=(0.03,), n=300, seed=1):
    """A run dict with random balls in the lower half of the mill (no physics), for drawing."""
    sets = [f'domain.dimension="{dim}"', "liner.profile=90"]
    if len(sizes) > 1:
        sets.append(f"media.sizes={[[d, 1.0 / len(sizes)] for d in sizes]}")
    scene = default_scene().with_overrides(sets)
    rng = np.random.default_rng(seed)
    thick = MillInfo.from_scene(scene, np.full(1, 0.01)).thickness
    rho, phi = 0.17 * np.sqrt(rng.uniform(0, 1, n)), rng.uniform(math.pi, 2 * math.pi, n)
    x = np.stack([rho * np.cos(phi), rho * np.sin(phi), rng.uniform(0, thick, n)], 1)[None].repeat(3, 0)
    v = rng.normal(0, 0.5, (3, n, 3))
    radii = 0.5 * rng.choice(np.asarray(sizes), n)
    return {"scene_toml": scene.to_toml(), "attrs": {"n_worlds": 1}, "model": {"radii": radii},
            "frames": {"time": np.array([1.0, 1.02, 1.04]), "liner_angle": np.array([[0.0], [-0.1], [-0.2]]),
                       "positions": x, "velocities": v}, "series": {}}


@pytest.mark.parametrize("dim", ["slab", "3d"])
def test_slab_and_3d_render_along_the_axis(dim):
    src = FileSource(synthetic_run(dim, sizes=(0.02, 0.03)))
    assert src.info.dimension == dim and len(src.info.sizes) == 2
    f = src.frame(2)
    r = Renderer(src.info, 480, 270, colouring="size")
    img = r.render(f)
    # the nearest ball (largest z) is drawn last: its centre shows its own colour, darkened least
    top = int(np.argmax(f.positions[:, 2]))
    p = np.floor(r.to_px(f.positions[top, :2])).astype(int)
    assert near(img[p[1], p[0]], style.size_colours(src.info.size_index[[top]])[0], 70)
    # balls cover the lower half of the mill, the upper half shows the inside of the mill
    lower = img[r.to_px([0, -0.1])[1].astype(int), int(r.layout.cx) - 20: int(r.layout.cx) + 20]
    assert not near(lower, style.INTERIOR, 10).all()
    q = np.floor(r.to_px([0.0, 0.1])).astype(int)
    assert near(img[q[1], q[0]], style.INTERIOR, 12)


def test_3d_perspective_view():
    src = FileSource(synthetic_run("3d"))
    f = src.frame(2)
    r = Renderer(src.info, 480, 270, view="perspective")
    img = r.render(f)
    near_ball = int(np.argmax(f.positions[:, 2]))  # nearest the camera: drawn last, at its projection
    p = np.floor(r.project(f.positions[near_ball])).astype(int)
    assert near(img[p[1], p[0]], style.ball_colours(f)[near_ball], 70)
    far_ball = int(np.argmin(f.positions[:, 2]))
    assert r.depth_scale(f.positions[near_ball, 2]) > r.depth_scale(f.positions[far_ball, 2])  # farther: smaller
    # the back end wall shows through the top of the mill; the front ring of the shell stays at its place
    q = np.floor(r.project([0.0, 0.1, 0.0])).astype(int)
    assert near(img[q[1], q[0]], style.INTERIOR, 12)
    q = np.floor(r.to_px([0.0, -(src.info.mill_radius + 0.5 * r.wall)])).astype(int)
    assert near(img[q[1], q[0]], style.SHELL, 12)
    with pytest.raises(ValueError):
        Renderer(src.info, view="oblique")


def test_render_cli(run_cli, short_run_file, tmp_path):
    out = tmp_path / "cli.mp4"
    opts = ["-o", out, "--size", "320x240", "--end", "0.3", "--no-progress"]
    p = run_cli("render", short_run_file, *opts)
    assert p.returncode == 0, p.stderr
    meta, frames = decode(out)
    n = len(frame_indices(FileSource(short_run_file).times, 50, end=0.3))
    assert meta["size"] == (320, 240) and len(frames) == n
    p = run_cli("render", short_run_file, *opts)  # exists, no --overwrite
    assert p.returncode == 2 and "exists" in p.stderr
    p = run_cli("render", tmp_path / "missing.h5", *opts, "--overwrite")
    assert p.returncode == 2 and "not found" in p.stderr
