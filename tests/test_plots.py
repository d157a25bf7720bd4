"""The plots a scientist looks at first (issue 24, item 12), written by a run: the SFD with the
resolution limit and the fit, the ejecta's cumulative mass against v / v_esc at the hand-off,
the impact over time (damage and speed slices of 4 snapshots), the N-body phase over time
(M_LR, the bound mass and the number of bodies, which the run records) and, in granular mode,
the largest remnant's shape. Each exists and is not blank; the numbers behind them are checked."""
import json

import h5py
import matplotlib.image as mpimg
import numpy as np
import pytest

from pyrotsph.cli import main
from pyrotsph.family import plots
from pyrotsph.phases.end_state import load as load_state
from tiny import tiny_scene


def not_blank(path, min_colours=8):
    """The image's pixels: several colours, and much more than a frame and a title."""
    img = mpimg.imread(str(path))[..., :3]
    colours = np.unique((img.reshape(-1, 3) * 255).astype(np.uint8), axis=0)
    ink = np.mean(np.any(img < 0.95, axis=-1))  # fraction of pixels that are not white
    assert len(colours) >= min_colours and ink > 0.03, (path, len(colours), ink)
    return img


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("plots")
    assert main(["run", str(tiny_scene(d, snapshots=4, reaccumulation="end_time = 3600.0")), "--no-progress"]) == 0
    return d / "out"


def test_a_run_writes_every_plot_and_none_is_blank(run):
    assert plots.PLOTS == ("sfd.png", "damage.png", "energy.png", "ejecta_speed.png", "impact.png", "nbody.png")
    for name in plots.PLOTS:
        not_blank(run / name)
    assert not (run / "remnant_shape.png").exists()  # hard spheres: no aggregate to draw
    w, h = mpimg.imread(str(run / "impact.png")).shape[1::-1]
    assert w > 1.5 * h  # 4 snapshots side by side, two rows (damage, speed)


def test_the_numbers_behind_the_plots(run):
    u, m, v_esc = plots.handoff_speeds(run / "fragmentation.h5")
    with h5py.File(run / "fragmentation.h5", "r") as f:
        last = f["snapshots"][sorted(f["snapshots"])[-1]]
        assert last.attrs["time"] == pytest.approx(0.6) and len(u) == len(last["mass"]) + (
            len(f["escaped/mass"]) if "escaped" in f else 0)
        M = float(last["mass"][()].sum())
    assert v_esc == pytest.approx(np.sqrt(2 * 6.674e-11 * M / 5e3), rel=1e-12)
    assert m.sum() == pytest.approx(M, rel=1e-12) and np.all(u >= 0)
    # the N-body phase's history records the bound mass: between M_LR and the mass left
    st = load_state(run / "reaccumulated.h5")
    h = st.history
    assert len(h["t"]) >= 2 and {"largest_mass", "bound_mass", "n"} <= set(h)
    assert np.all(h["bound_mass"] >= h["largest_mass"] * (1 - 1e-12))
    assert np.all(h["bound_mass"] <= st.mass_initial * (1 + 1e-12))
    assert h["n"][-1] == len(st.spheres)
    s = json.loads((run / "summary.json").read_text())
    assert h["largest_mass"][-1] == pytest.approx(s["largest"]["mass"], rel=1e-9) or s["largest"]["mass"] >= h["largest_mass"][-1]


def test_the_sfd_plot_shows_the_fit_and_the_limit(tmp_path):
    """A family with a power-law tail above the limit: the plot carries the fit's line (blue)
    and the limit's (red); without a fit neither."""
    from pyrotsph import family

    rng = np.random.default_rng(3)
    d = 1e3 * (1 - rng.random(300)) ** (-1 / 2.5)  # N(>D) ~ D^-2.5 above 1 km
    d = np.concatenate([[3e4], d])
    m = 2700 * np.pi / 6 * d**3
    x = np.arange(len(d))[:, None] * np.array([[1e6, 0, 0]])
    f = family.fragments(m, x, np.zeros_like(x), radius=d / 2)
    fit = family.sfd_fit(f, 400.0)
    assert fit.defined and fit.slope == pytest.approx(-2.5, abs=0.4)
    plots.write_sfd_plot(tmp_path / "with.png", f, fit)
    plots.write_sfd_plot(tmp_path / "without.png", f, None)
    a, b = not_blank(tmp_path / "with.png"), not_blank(tmp_path / "without.png", min_colours=2)

    def share(img, rgb):  # pixels within 0.1 of a matplotlib colour
        return np.mean(np.all(np.abs(img - np.array(rgb)) < 0.1, axis=-1))

    blue, red = (0.12, 0.47, 0.71), (0.84, 0.15, 0.16)
    assert share(a, blue) > 1e-3 and share(a, red) > 3e-4  # the fit line; the dashed limit
    assert share(b, blue) < 1e-4 and share(b, red) < 1e-4


def test_granular_mode_draws_the_largest_remnants_shape(tmp_path):
    """The largest aggregate of a granular run (pyrotsph.experiment._plot_inputs) drawn in its
    principal planes: a rod of 12 touching spheres along x is long in the first panel."""
    from types import SimpleNamespace

    from pyrotsph import experiment
    from pyrotsph.family.aggregates import aggregates
    from pyrotsph.phases.handoff import Spheres

    n = 12
    x = np.c_[np.arange(n) * 200.0, np.zeros(n), np.zeros(n)]
    x = np.r_[x, [[1e6, 0, 0]]]
    r = np.full(n + 1, 100.0)
    m = 2700 * 4 / 3 * np.pi * r**3
    agg, frags = aggregates(m, x, np.zeros_like(x), r, np.zeros_like(x))
    sp = Spheres(x=x, v=np.zeros_like(x), m=m, r=r, omega=np.zeros_like(x))
    st = SimpleNamespace(spheres=sp, escaped=[], history={}, target_particles=1000)
    scene = SimpleNamespace(target=SimpleNamespace(diameter=10e3, particles=1000))
    kw = experiment._plot_inputs(scene, st, frags, agg)
    xs, rs = kw["members"]
    assert len(xs) == n and np.all(rs == 100.0)
    plots.write_shape_plot(tmp_path / "remnant_shape.png", xs, rs)
    not_blank(tmp_path / "remnant_shape.png", min_colours=3)
