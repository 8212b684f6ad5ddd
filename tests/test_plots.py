"""Pictures (acrobat.plots): each writes a real PNG/GIF of the expected size, and what they draw is right.

References: the paper's diver example (III-B: case B, t2 = 0.5939 s, x(t2) = (-2.9694, -4.7124),
T = 1.1878 s, printed to 4 decimals); switching line I recomputed here from (2), (12), (23) by
quadrature, independently of controller.canonical; drawn link lengths 2 L and 2 l (plant.geometry).
"""
from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest
from PIL import Image
from scipy.integrate import quad

from acrobat import plots
from controller import DIVER, ParameterError, solve

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
ROOT = Path(__file__).resolve().parents[1]
PAPER_DIGITS = 5e-5  # the paper prints 4 decimals


@pytest.fixture(scope="module")
def diver():
    """The paper's example: q0 = (0, pi/2) -> q_r = (0, 7 pi/2), P0 = 170, u_max = 5."""
    return solve(DIVER, 170.0, 5.0, (0.0, math.pi / 2), (0.0, 3.5 * math.pi))


@pytest.fixture(scope="module")
def singular():
    """A case-A start beyond the basic region (rides the singular line psi = pi, Fig. 4)."""
    return solve(DIVER, 170.0, 5.0, (2.0, 0.0), (0.0, 4.0 * math.pi))


@pytest.fixture(scope="module")
def diver_series(diver):
    return plots.series_from_solution(diver, DIVER, v0=(1.5, 1.8), n=400)


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE, f"{path} is not a PNG"
    rows, cols = mpimg.imread(path).shape[:2]
    return cols, rows


def test_series_from_solution_samples_the_closed_form(diver, diver_series):
    s = diver_series
    assert set(plots.SERIES_KEYS) <= set(s)
    t = s["time"]
    assert t[0] == 0.0 and t[-1] == pytest.approx(diver.T, abs=1e-15)
    assert np.all(np.diff(t) > 0)
    assert len(t) == 400 + 1  # the n grid plus the switching instant t2
    assert np.any(t == diver.switch_times[0])
    # u is the bang-bang law of case B: -u_max, then +u_max from t2, 0 at arrival (control(T))
    i2 = int(np.flatnonzero(t == diver.switch_times[0])[0])
    assert np.all(s["u"][:i2] == -5.0) and np.all(s["u"][i2:-1] == 5.0) and s["u"][-1] == 0.0
    # the canonical state reaches the origin at T (Solution.canonical_state is exact)
    assert abs(s["x1"][-1]) < 1e-12 and abs(s["x2"][-1]) < 1e-12
    # drawn links are 2 L and 2 l long (plant.geometry), the joint is where (M r_b + m r_l)/(M+m) = r_cm
    body_len = np.hypot(s["body_end_x"] - s["joint_x"], s["body_end_y"] - s["joint_y"])
    leg_len = np.hypot(s["leg_end_x"] - s["joint_x"], s["leg_end_y"] - s["joint_y"])
    np.testing.assert_allclose(body_len, 2 * DIVER.L, rtol=1e-12)
    np.testing.assert_allclose(leg_len, 2 * DIVER.l, rtol=1e-12)
    # the CM flies the paper's parabola, V_X = 1.5, V_Y = 1.8 m/s, g = 9.81 m/s^2
    np.testing.assert_allclose(s["cm_x"], 1.5 * t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(s["cm_y"], 1.8 * t - 0.5 * 9.81 * t**2, rtol=0, atol=1e-12)


def test_time_responses_png(tmp_path, diver, diver_series):
    pic = plots.plot_time_responses(diver_series, diver, tmp_path / "fig6.png", dpi=100)
    assert pic.path.stat().st_size > 20_000
    assert _png_size(pic.path) == (pic.width, pic.height) == (700, 720)  # size (7.0, 7.2) in at 100 dpi
    # the reference curves drawn are the closed form: u steps -5 -> +5 at t2 = 0.5939 s (paper), 0 at T
    tu, u = pic.data["u"]
    assert tu[1] == pytest.approx(0.5939, abs=PAPER_DIGITS) and tu[2] == pytest.approx(1.1878, abs=PAPER_DIGITS)
    assert list(u[:3]) == [-5.0, 5.0, 0.0]
    tx, x1 = pic.data["x1"]
    assert np.min(x1) == pytest.approx(-2.9694, abs=PAPER_DIGITS)  # x1(t2), paper III-B
    assert tx[np.argmin(x1)] == pytest.approx(diver.switch_times[0], abs=1e-15)  # t2 is on the drawn grid
    t_theta, theta = pic.data["theta"]
    assert theta[-1] == pytest.approx(3.5 * math.pi, abs=1e-12)  # arrives at theta_r = 7 pi/2


def test_phase_plane_switching_line_is_minus_g_over_umax(tmp_path, diver, diver_series):
    pic = plots.plot_phase_plane(diver_series, diver, tmp_path / "fig3.png", grid=121, dpi=80)
    w, h = _png_size(pic.path)
    assert (w, h) == (pic.width, pic.height) and w > h > 400  # two panels side by side
    # line I is drawn as -g(x1)/u_max on [0, x1_max = pi]; g(x1) = int_0^x1 P0/(M1 + A1 cos y) dy (12), (23)
    # with M1, A1 of (2) computed here from the diver's parameters
    b = DIVER
    mu = b.m * b.M / (b.m + b.M)
    M1 = b.J_L + b.J_l + mu * (b.L**2 + b.l**2)
    A1 = 2.0 * mu * b.l * b.L
    x1, x2 = pic.data["line_I"]
    assert x1[0] == 0.0 and x1[-1] == pytest.approx(math.pi, abs=1e-15)
    picks = np.linspace(0, len(x1) - 1, 9).astype(int)
    for i in picks:
        g, _ = quad(lambda y: 170.0 / (M1 + A1 * math.cos(y)), 0.0, x1[i], epsabs=1e-13, epsrel=1e-13)
        assert x2[i] == pytest.approx(-g / 5.0, rel=1e-10, abs=1e-12)
    # line II is the mirror image, +g(x1)/u_max on [-pi, 0] (g is odd for psi_r = 0)
    y1, y2 = pic.data["line_II"]
    np.testing.assert_allclose(y1, -x1[::-1], atol=1e-15)
    np.testing.assert_allclose(y2, x2[::-1], rtol=1e-12, atol=1e-12)
    # the switch point drawn is the paper's x(t2) = (-2.9694, -4.7124) and it lies on line II
    sx, sy = pic.data["switch_points"]
    assert (sx[0], sy[0]) == (pytest.approx(-2.9694, abs=PAPER_DIGITS), pytest.approx(-4.7124, abs=PAPER_DIGITS))
    assert sy[0] == pytest.approx(np.interp(sx[0], y1, y2), abs=1e-4)


def test_phase_plane_basic_region_lies_between_its_edge_and_the_lines(tmp_path, singular):
    """solve_batch's basic region (shaded) against the analytic edge drawn bold (manifolds into the
    ends of lines I and II on the singular lines, Figs. 4-5)."""
    pic = plots.plot_phase_plane(None, singular, tmp_path / "fig4.png", t_map=False, grid=161, dpi=60)
    _png_size(pic.path)
    c = singular.canonical
    bx1, bx2 = pic.data["basic_region"]
    ex1, ex2 = pic.data["basic_edge"]
    assert len(bx1) > 1000
    below_lines = bx2 <= -np.abs(c.g(bx1)) / c.u_max + 1e-9
    above_edge = bx2 >= np.interp(bx1, ex1, ex2) - 1e-6  # interp of a convex edge on 400 points
    assert np.all(below_lines) and np.all(above_edge)
    # and the singular trajectory starts outside it, switching twice on x1 = pi (Theorem 1-2)
    assert singular.case == "A-singular"
    sx, _ = pic.data["switch_points"]
    np.testing.assert_allclose(sx, [math.pi, math.pi], atol=1e-15)


def test_animation_gif_has_the_requested_frames(tmp_path, diver, diver_series):
    pic = plots.animate_diver(diver_series, tmp_path / "fig7.gif", fps=10, frames=12, solution=diver, dpi=50)
    data = pic.path.read_bytes()
    assert data[:6] == b"GIF89a"
    with Image.open(pic.path) as im:
        assert im.n_frames == 12 == pic.frames
        assert im.size == (pic.width, pic.height)
        assert im.info["duration"] == pytest.approx(100, abs=10)  # 10 fps; GIF stores 1/100 s
        frames = []
        for k in (0, 11):
            im.seek(k)
            frames.append(np.asarray(im.convert("RGB"), dtype=int))
    assert np.abs(frames[0] - frames[1]).sum() > 0  # the diver moved


def test_strobe_png_marks_the_switch(tmp_path, diver, diver_series):
    pic = plots.strobe_diver(diver_series, tmp_path / "strobe.png", count=12, solution=diver, dpi=60)
    w, h = _png_size(pic.path)
    assert (w, h) == (pic.width, pic.height) and w > h
    times, numbers = pic.data["instants"]
    assert len(times) == 13  # 12 evenly spaced instants and the switching instant t2
    assert np.any(np.abs(times - diver.switch_times[0]) < 1e-12)
    assert times[0] == 0.0 and times[-1] == pytest.approx(diver.T, abs=1e-15)


def test_series_from_table_maps_prefixed_columns(diver_series):
    names = ["time", "plant.psi", "plant.theta", "controller.u", "plant.cm_x"]
    keys = ["time", "psi", "theta", "u", "cm_x"]
    table = np.zeros(5, dtype=[(n, float) for n in names])
    for n, k in zip(names, keys):
        table[n] = diver_series[k][:5]
    s = plots.series_from_table(table)
    assert set(s) == set(keys)
    np.testing.assert_array_equal(s["u"], diver_series["u"][:5])
    s2 = plots.series_from_table(table, columns={"theta": "plant.psi"})
    np.testing.assert_array_equal(s2["theta"], diver_series["psi"][:5])
    with pytest.raises(ParameterError, match=r"`columns\['psi'\]` = 'nope': no such column"):
        plots.series_from_table(table, columns={"psi": "nope"})


def test_missing_series_key_is_one_line_naming_it(tmp_path, diver, diver_series):
    partial = {k: v for k, v in diver_series.items() if k != "leg_end_y"}
    with pytest.raises(ParameterError, match="missing leg_end_y") as err:
        plots.strobe_diver(partial, tmp_path / "x.png")
    assert "\n" not in str(err.value)
    with pytest.raises(ParameterError, match="`frames` = 1"):
        plots.animate_diver(diver_series, tmp_path / "x.gif", frames=1)
    assert not (tmp_path / "x.png").exists() and not (tmp_path / "x.gif").exists()


def test_package_imports_without_matplotlib():
    """Plotting is imported inside the functions: `import acrobat.plots` must not load matplotlib."""
    code = "import sys, acrobat, acrobat.plots; sys.exit(1 if 'matplotlib' in sys.modules else 0)"
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr or "acrobat.plots imported matplotlib at module level"


def test_the_data_of_every_figure_is_computed_without_matplotlib():
    """Data apart from drawing: the series, Fig. 6's curves, Figs. 3-5's net and Fig. 7's postures
    come from numpy alone (matplotlib is not loaded), and the net's shape is the requested grid."""
    code = """
import math, sys
from controller import DIVER, solve
from acrobat import plots
sol = solve(DIVER, 170.0, 5.0, (0.0, math.pi / 2), (0.0, 3.5 * math.pi))
s = plots.series_from_solution(sol)
d6 = plots.time_responses_data(s, sol)
d3 = plots.phase_plane_data(s, sol, grid=31)
flight, idx = plots.animation_data(s, 10)
strobe = plots.strobe_data(s, 12, sol)
assert d3.net_x1.shape == (31, 31) and len(idx) == 10 and set(d6.reference) == {"x1", "x2", "psi", "theta", "u"}
assert len(strobe.chosen) == 13 and len(strobe.special) == 1  # 12 instants + the one switch (case B)
sys.exit(1 if 'matplotlib' in sys.modules else 0)
"""
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr or "computing a figure's data loaded matplotlib"


def test_the_picture_returns_the_data_it_was_drawn_from(tmp_path, diver, diver_series):
    """plot_phase_plane draws phase_plane_data: the curves it returns are those arrays, bit for bit."""
    d = plots.phase_plane_data(diver_series, diver, grid=41)
    pic = plots.plot_phase_plane(diver_series, diver, tmp_path / "p.png", grid=41, dpi=40, t_map=False)
    assert set(pic.data) == set(d.data)
    for name, (x, y) in d.data.items():
        assert np.array_equal(pic.data[name][0], x) and np.array_equal(pic.data[name][1], y), name
