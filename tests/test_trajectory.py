"""A whole run's trajectory opens in MDAnalysis (issue 24, item 7): trajectory.h5md (H5MD, written
with h5py; MDAnalysis is a test dependency only) holds every particle in every frame in id order,
the ones removed far away flagged and held at their removal state, positions and velocities
those of fragmentation.h5's snapshots (inertial, no box-corner shift), units stated, and a
radius that is the particle's radius, not h. The tiny scene's impactor at 60 km/s throws
particles beyond 6 target radii within 1.5 s, so removals happen."""
import h5py
import MDAnalysis as mda
import numpy as np
import pytest

from pyrotsph.cli import main
from pyrotsph.engine import trajectory
from tiny import tiny_scene


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("traj")
    path = tiny_scene(d, speed=60000.0, end_time=1.5, snapshots=3, reaccumulation="enabled = false")
    assert main(["run", str(path), "--no-progress"]) == 0
    return d / "out"


def test_the_trajectory_opens_in_mdanalysis_with_the_snapshots_positions(run):
    path = str(run / trajectory.FILENAME)
    with h5py.File(run / "fragmentation.h5", "r") as f:
        snaps = [{k: f["snapshots"][n][k][()] for k in ("id", "x", "v")} | {"time": f["snapshots"][n].attrs["time"]}
                 for n in sorted(f["snapshots"])]
        esc = {k: f["escaped"][k][()] for k in ("id", "x", "v")}
    ids = np.unique(np.concatenate([s["id"] for s in snaps] + [esc["id"]]))
    assert len(snaps) == 4 and len(esc["id"]) > 0  # removals happened in this run
    with h5py.File(path, "r") as t:
        assert np.array_equal(t["particles/all/id"][()], ids)
        removed = t["particles/all/removed/value"][()]
        radius, h = t["particles/all/radius/value"][()], t["particles/all/h/value"][()]
        mass, rho = t["particles/all/mass/value"][()], t["particles/all/density/value"][()]
        species = t["particles/all/species"][()]
        assert t["particles/all/velocity/value"].attrs["unit"] == "m s-1"
        assert t["particles/all/position/time"].attrs["unit"] == "s"
        assert t["particles/all/position/value"].attrs["unit_si"] == "m"
        assert t["particles/all/radius/value"].attrs["unit"] == "m"
    np.testing.assert_allclose(radius, (3 * mass / (4 * np.pi * rho)) ** (1 / 3), rtol=1e-12)
    assert np.all(radius < 0.8 * h)  # the radius of the particle's volume, not the smoothing length

    u = mda.Universe.empty(len(ids), trajectory=True)  # as docs/output.md says
    u.load_new(path, format="H5MD", convert_units=False)
    assert u.atoms.n_atoms == len(ids) and len(u.trajectory) == len(snaps)
    for ts, s in zip(u.trajectory, snaps):
        assert ts.time == pytest.approx(s["time"], abs=1e-12)
        k = np.searchsorted(ids, s["id"])
        scale = np.abs(s["x"]).max()
        np.testing.assert_allclose(ts.positions[k], s["x"], atol=1e-6 * scale)  # float32 in MDAnalysis
        np.testing.assert_allclose(ts.velocities[k], s["v"], atol=1e-6 * np.abs(s["v"]).max())
        gone = np.setdiff1d(ids, s["id"])
        assert np.array_equal(np.flatnonzero(removed[ts.frame]), np.searchsorted(ids, gone))
        if len(gone):  # held at the state of their removal
            e = [int(np.flatnonzero(esc["id"] == i)[0]) for i in gone]
            np.testing.assert_allclose(ts.positions[np.searchsorted(ids, gone)], esc["x"][e], atol=1e-6 * scale)
    assert removed[-1].sum() == len(esc["id"]) and removed[0].sum() == 0
    u.trajectory[0]  # no shift by a box corner: the target's centre starts at the origin
    tgt = species == 1
    assert 0 < tgt.sum() < len(ids) and np.linalg.norm(u.atoms.positions[tgt].mean(0)) < 0.1 * 5e3  # box corner: -15 km
