"""`warpmill report` (warpmill.report): on a tiny sweep it writes every figure, report.md with
the figures, Table 3 and the impact-energy ratio, and results.csv; a sweep that lacks grid
points gets notes (missing / skipped) instead of a crash; the study grid; the angle helpers."""

from __future__ import annotations

import csv
import os

import numpy as np
import pytest

from warpmill.cli import main
from warpmill.report import FIGURES, make_report, study_scenes
from warpmill.report.data import chord_angles, plot_angle
from warpmill.report import figures as F
from warpmill.report.figures import image_stats
from warpmill.scene import default_scene
from warpmill.sweep import expand_grid, run_sweep

TINY = ["time.revolutions=1.5", "time.settle=0.05", "time.steady_start_rev=0.5", "media.count=20",
        "time.steps_per_contact=10", "time.sample_interval=0.01", "time.frame_interval=0.02", "run.events=true"]

FIG_NAMES = [FIGURES["fig2"].format(lifter="45"), FIGURES["fig2"].format(lifter="75"), FIGURES["table2"],
             FIGURES["fig3"], FIGURES["fig6"], FIGURES["fig7"], FIGURES["fig7_dissipated"], FIGURES["dims"]]


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory):
    """2d: 70/75 % x 45/75° lifters x 20/30 mm (30 mm, 75 % with two seeds); slab and 3d at 70/75 %
    for 45°/30 mm. 20 balls, 1.5 revolutions: about 20 s on 2 cores."""
    out = tmp_path_factory.mktemp("sweep")
    base = default_scene().with_overrides(TINY)
    scenes = expand_grid(base, {"mill.speed_percent_critical": [70, 75], "liner.profile": ["45", "75"],
                                "media.diameter": [0.02, 0.03]})
    scenes += expand_grid(base.with_overrides(["media.diameter=0.03", "mill.speed_percent_critical=75"]),
                          {"liner.profile": ["45", "75"]}, seeds=2)
    scenes += expand_grid(base.with_overrides(["media.diameter=0.03"]),
                          {"mill.speed_percent_critical": [70, 75], "domain.dimension": ["slab", "3d"]})
    res = run_sweep(scenes, out, workers=2, progress=False)
    assert res.failed == 0 and len(res) == 14
    return out


def checked_saves(monkeypatch, problems):
    """Make every figure the report saves record its text problems (``F.text_problems``) in ``problems``."""
    def check(fig, path):
        problems[os.fspath(path)] = F.text_problems(fig)

    monkeypatch.setattr(F, "SAVED_HOOKS", [check])


@pytest.fixture(scope="module")
def report(sweep_dir, tmp_path_factory):
    """``warpmill report`` of the test sweep: (folder, stdout, {figure path: text problems})."""
    import contextlib
    import io

    out, problems, stdout = tmp_path_factory.mktemp("report"), {}, io.StringIO()
    with pytest.MonkeyPatch.context() as mp, contextlib.redirect_stdout(stdout):
        checked_saves(mp, problems)
        assert main(["report", str(sweep_dir), "-o", str(out)]) == 0
    return out, stdout.getvalue(), problems


def test_report_writes_every_figure_and_the_report(report):
    out, stdout, _ = report
    assert "report.md" in stdout
    text = (out / "report.md").read_text()
    for name in FIG_NAMES:
        p = out / name
        assert p.is_file(), name
        size, colours = image_stats(p)
        assert size > 10_000 and colours > 50, (name, size, colours)
        assert f"]({name})" in text, name
    assert "**Skipped:**" not in text
    # Table 3: the header, a row per size and lifter, values where the sweep has runs
    assert "## Table 3" in text and "| balls | lifters | 65 % critical | 70 % critical | 75 % critical |" in text
    row = next(line for line in text.splitlines() if line.startswith("| 30 mm | 45° |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[2] == "—" and any(ch.isdigit() for ch in cells[3]) and "±" in cells[4]
    assert "| 15 mm | 90° | — | — | — |" in text
    # the impact ratio beside (20/30)^3, and notes on the study grid points the sweep lacks
    assert "Ratio of the highest impact energies of 20 and 30 mm balls" in text and "(20/30)³ = 0.296" in text
    assert "> **Missing:**" in text and "90° lifters" in text
    assert "## Machine and wall time" in text and "turning cw" in text
    # results.csv: one row per grid point; the seeds give the error bar where there are two
    rows = list(csv.DictReader(open(out / "results.csv")))
    assert len(rows) == 12
    two = next(r for r in rows if (r["dimension"], r["lifter"], r["ball_mm"], r["percent_critical"])
               == ("2d", "45", "30", "75"))
    assert two["n_seeds"] == "2" and two["error_from"] == "seeds" and float(two["power_torque_W_stderr"]) > 0
    for r in rows:
        # the torque-arm estimate omega M g r_c sin(alpha) is the balance route written with the charge's shape
        assert float(r["torque_arm_W"]) == pytest.approx(float(r["power_balance_W"]), rel=1e-4)
        assert float(r["power_torque_W"]) > 0
        if r["dimension"] == "2d":
            assert 150 < float(r["toe_deg"]) < 300 and -60 < float(r["shoulder_deg"]) < 120


def subset(sweep_dir, folder, keep):
    """A sweep folder with the index rows of ``sweep_dir`` that ``keep(row)`` accepts (runs linked)."""
    folder.mkdir()
    os.symlink(os.path.join(sweep_dir, "runs"), folder / "runs")
    with open(os.path.join(sweep_dir, "index.csv"), newline="") as f:
        reader = csv.DictReader(f)
        rows = [r for r in reader if keep(r)]
        cols = reader.fieldnames
    with open(folder / "index.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        w.writerows(rows)
    return folder


def test_both_spectra_are_drawn_and_named(report):
    """Figure 7 comes twice: (a) impact energy at first touch, (b) the dissipated energy the study speaks of;
    the captions and the method say which is which."""
    out, _, _ = report
    assert (out / FIGURES["fig7"]).is_file() and (out / FIGURES["fig7_dissipated"]).is_file()
    text = (out / "report.md").read_text()
    fig7 = text.split("## Figure 7")[1].split("\n## ")[0]
    a, b = fig7.split(f"]({FIGURES['fig7_dissipated']})")[0], fig7.split(f"]({FIGURES['fig7_dissipated']})")[1]
    assert "**Impact energy spectra**" in a and "½ m* v_n² at first touch" in a
    assert "**Dissipated energy spectra**" in b and "the spectra the study speaks of" in b and "dissipated" in b
    assert "**dissipated energy** spectrum" in text.split("## Method")[1]


def test_every_figure_reads_at_a_glance(report, sweep_dir, tmp_path, monkeypatch):
    """Every text of every figure (titles, labels, tick labels, legends, notes) lies inside the canvas and
    overlaps no other text: the report of the test sweep, of its 30 mm runs alone (one panel: Figures 3 and 6
    were too narrow for their titles) and Figures 3 and 6 with one to four panels."""
    problems = dict(report[2])
    checked_saves(monkeypatch, problems)
    one = subset(sweep_dir, tmp_path / "one", lambda r: float(r["media.diameter"]) == 0.03)
    make_report(one, tmp_path / "one_report")
    title = ("bulk toe and shoulder — 2d mill D = 0.40 m, L = 0.4 m, 12 lifters, J = 30 %, steel 7800 kg/m³, "
             "turning cw")
    speeds = [30, 40, 50, 60, 70, 80, 90, 100]
    for n in range(1, 5):
        curves = {lf: (speeds, [200 + i for i in range(8)], [3] * 8, [60 - 10 * i for i in range(8)], [2] * 8)
                  for lf in ("45", "75", "90")}
        F.fig_toe_shoulder(tmp_path / f"fig6_{n}.png", [(s, curves) for s in (10, 15, 20, 30)[:n]], title,
                           "Angles about the mill axis. " * 4, "cw")
        power = {lf: (speeds, [50 + 10 * i for i in range(8)], [2] * 8) for lf in ("45", "75", "90")}
        F.fig_power_vs_speed(tmp_path / f"fig3_{n}.png", [(s, power) for s in (10, 15, 20, 30)[:n]],
                             title.replace("bulk toe and shoulder", "power draw (torque route)"), "Power. " * 30,
                             "power draw (W, mill length L = 0.4 m)")
    drawn = {os.path.basename(p) for p in problems}
    assert set(FIGURES.values()) - {FIGURES["fig2"]} <= drawn and FIGURES["fig2"].format(lifter="45") in drawn
    bad = {k: v for k, v in problems.items() if v}
    assert not bad, "\n".join(f"{k}: {p}" for k, v in bad.items() for p in v)


def test_text_problems_finds_a_title_off_the_canvas_and_overlaps():
    from matplotlib.figure import Figure

    fig = Figure(figsize=(3, 2), dpi=100)
    ax = fig.subplots()
    fig.suptitle("a title far too long for a figure three inches wide, running off both sides")
    ax.text(0.5, 0.5, "one", transform=ax.transAxes)
    ax.text(0.5, 0.5, "two", transform=ax.transAxes)
    probs = F.text_problems(fig)
    assert any("runs off the canvas" in p and "a title far too long" in p for p in probs), probs
    assert any("'one' overlaps 'two'" in p for p in probs), probs
    fig = Figure(figsize=(3, 2), dpi=100, layout="constrained")
    fig.subplots().set_title("short")
    assert F.text_problems(fig) == []


def test_missing_lifter_and_sizes_give_notes_not_a_crash(sweep_dir, tmp_path):
    """A sweep with only 45° lifters and 30 mm balls: Table 2 is drawn with empty panels and a
    note on the missing lifters; Figure 7 (needs 20 and 30 mm) is skipped with a note."""
    part = tmp_path / "part"
    part.mkdir()
    os.symlink(os.path.join(sweep_dir, "runs"), part / "runs")
    with open(os.path.join(sweep_dir, "index.csv"), newline="") as f:
        reader = csv.DictReader(f)
        keep = [r for r in reader if r["liner.profile"] == "45" and float(r["media.diameter"]) == 0.03]
        cols = reader.fieldnames
    with open(part / "index.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        w.writerows(keep)
    res = make_report(part, tmp_path / "out")
    text = open(res["report"]).read()
    assert set(res["figures"]) == {"fig2_45", "table2", "fig3", "fig6", "dims"}
    assert not (tmp_path / "out" / FIGURES["fig7"]).exists()
    assert "> **Skipped:** needs 2d runs with collision events" in text and "20 and 30 mm" in text
    t2 = text.split("## Table 2")[1].split("## ")[0]
    assert "**Missing:**" in t2 and "75° lifters at 75 %" in t2 and "90° lifters at 75 %" in t2
    assert "no 2d runs with 30 mm balls and 75° lifters, 90° lifters" in text
    assert any("Figure 7" in s for s in res["skipped"])


def test_report_user_errors(tmp_path, capsys):
    assert main(["report", str(tmp_path), "-o", str(tmp_path / "r")]) == 2
    assert "no index.csv" in capsys.readouterr().err
    assert main(["report", "--quick", str(tmp_path)]) == 2
    assert "only with --run-study" in capsys.readouterr().err
    assert main(["report"]) == 2
    assert not (tmp_path / "r").exists()


def test_study_grid():
    full = study_scenes()
    assert len(full) == 12 * 3 * 4 + 2 * 12
    two = [s for s in full if s.domain.dimension == "2d"]
    # events where Figure 7 draws spectra (20 and 30 mm, 2d), nowhere else
    assert {s.media.diameter for s in two if s.run.events} == {0.02, 0.03}
    assert all(s.run.events == (s.media.diameter in (0.02, 0.03)) for s in two)
    assert not any(s.run.events for s in full if s not in two)
    speeds = {round(s.percent_critical(), 6) for s in two}
    assert {65.0, 70.0, 75.0} <= speeds and min(speeds) == 10 and max(speeds) == 100
    assert {s.liner.profile for s in two} == {"45", "75", "90"}
    assert {s.media.diameter for s in two} == {0.01, 0.015, 0.02, 0.03}
    assert {(s.liner.profile, s.media.diameter) for s in full if s.domain.dimension != "2d"} == {("45", 0.03)}
    quick = study_scenes(quick=True)
    assert len(quick) == 5 * 3 * 2 + 2 * 3
    assert all(s.time.revolutions == 2 for s in quick)


def test_angle_helpers():
    # a shoulder just past 12 o'clock stays next to the others; the toe stays in [0, 360)
    assert plot_angle(355.0, "cw", "shoulder") == pytest.approx(-5.0)
    assert plot_angle(50.0, "cw", "shoulder") == pytest.approx(50.0)
    assert plot_angle(220.0, "cw", "toe") == pytest.approx(220.0)
    assert plot_angle(5.0, "ccw", "shoulder") == pytest.approx(365.0)  # mirror image of -5 in a cw mill
    # chord: toe 225, shoulder 60 -> 37.5 (docs/analysis_load.md); the same across 12 o'clock
    assert chord_angles([225.0], [60.0], "cw")[0] == pytest.approx(37.5)
    assert chord_angles([240.0], [359.0], "cw")[0] == pytest.approx(180 - (240 - 1) / 2)
    assert chord_angles([135.0], [300.0], "ccw")[0] == pytest.approx(37.5)
    assert np.isnan(chord_angles([np.nan], [60.0], "cw")[0])
