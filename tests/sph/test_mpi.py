"""1 rank vs 2 ranks: the same particle state after a fixed number of steps, from one data file."""
import os

import numpy as np
import pytest

from conftest import REPO, mpirun
from pyrotsph.particles import sphere, write_data

HERE = os.path.join(REPO, "tests", "scripts")  # the helper scripts run under mpirun


@pytest.mark.mpi
def test_one_vs_two_ranks_same_state(tmp_path):
    # A rotating basalt sphere hit by a small fast clump: compression, shear and tension, so every
    # term (Tillotson, Hooke, von Mises, AV + Balsara, artificial stress, correction tensor) acts.
    tgt = sphere(400.0, 1500, 2700.0)
    imp = sphere(80.0, 30, 2700.0, center=(480.0, 150.0, 0.0))
    omega = 2e-3
    tgt.v[:, 0], tgt.v[:, 1] = -omega * tgt.x[:, 1], omega * tgt.x[:, 0]
    imp.v[:, 0] = -300.0
    imp.type[:] = 1
    from pyrotsph.particles import Particles

    p = Particles.concat([tgt, imp])
    data = tmp_path / "scene.data"
    write_data(data, p, [-1500] * 3, [1500] * 3)
    script = os.path.join(HERE, "mpi_sph_run.py")
    mpirun(script, data, tmp_path / "np1.npz", 40, np_=1)
    mpirun(script, data, tmp_path / "np2.npz", 40, np_=2)
    a, b = np.load(tmp_path / "np1.npz"), np.load(tmp_path / "np2.npz")
    assert a["time"] == b["time"] or abs(a["time"] - b["time"]) < 1e-12 * a["time"]
    # the run must have done something: the impact compressed and stressed the target
    assert np.abs(a["d2_S"]).max() > 1e6
    assert a["d_rho"].max() > 2701.0
    for k in ("x", "v", "radius", "d_rho", "d_e", "d2_S"):
        scale = np.abs(a[k]).max()
        err = np.abs(a[k] - b[k]).max() / scale
        # summation order differs between decompositions: agreement to round-off, amplified
        # over 40 steps of a strongly nonlinear problem
        print(f"{k}: {err:.3g}")
        assert err < 1e-9, f"{k}: max relative difference {err:.3g} between 1 and 2 ranks"


@pytest.mark.mpi
def test_gather_many_orders_by_id_on_every_rank_with_an_empty_rank(tmp_path):
    """gather_many (one Allgatherv per array) gives every rank every atom's values in ID order,
    also when a rank holds no atom."""
    script = os.path.join(HERE, "gather_ranks.py")
    mpirun(script, tmp_path / "g", np_=2)
    parts = [np.load(tmp_path / f"g_{r}.npz") for r in (0, 1)]
    assert sorted(int(p["nlocal"]) for p in parts) == [0, 257]  # one rank empty
    d = parts[0]
    order = np.argsort(d["ids"])
    for p in parts:
        assert np.array_equal(p["id"], np.arange(1, 258))
        assert np.array_equal(p["x"], d["x_in"][order]) and np.array_equal(p["one"], p["x"])
        assert np.array_equal(p["type"], d["types_in"][order])
        assert np.array_equal(p["d2S"], np.arange(1, 258)[:, None] * np.arange(1, 7.0))
