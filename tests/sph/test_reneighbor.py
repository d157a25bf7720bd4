"""fix rotsph/integrate's neighbour-list trigger (reneighbor.h): with `reneighbor relative` (the
default) the list is rebuilt when the particles' displacements *relative to their neighbours*
(per pair of neighbouring cells) plus h growth could let a pair into the kernel support unseen;
`reneighbor absolute` rebuilds on the largest displacement, as LAMMPS does. The lists differ
only in when they are built, never in the pairs they hold within reach, so both triggers must
give the same state; the relative one must build less often when parts of the flow move as a
whole. (Power of the comparison: with a trigger that never fires, the collision below ends
with positions off by 0.56 of their scale and densities by 5 %.)"""
import os

import numpy as np
import pytest

import pyrotsph
from conftest import REPO, mpirun
from pyrotsph.engine.sph_setup import gather, setup_sph
from pyrotsph.particles import Particles, cubic_lattice, write_data

HERE = os.path.join(REPO, "tests", "scripts")
KEYS = ("x", "v", "radius", "d_rho", "d_e", "d2_S")


def blocks(speed, gap=3.0):
    """A 6 m basalt cube at rest and a 6 x 4 x 4 m block flying at it along -x at speed [m/s]
    (dx = 1 m, h = 1.3 m), gap [m] apart."""
    a = cubic_lattice([0, 0, 0], [6.0] * 3, 1.0)
    b = cubic_lattice([6.0 + gap, 1.0, 0.5], [12.0 + gap, 5.0, 4.5], 1.0)
    v = np.zeros((len(a) + len(b), 3))
    v[len(a):, 0] = -speed
    return Particles(x=np.vstack([a, b]), m=2700.0, h=1.3, rho=2700.0, v=v)


def run(p, mode, steps, omega=0.0):
    lmp = pyrotsph.new_lammps()
    setup_sph(lmp, p, [-30] * 3, [40] * 3, integrate={"reneighbor": mode})
    lmp.command(f"run {steps}")
    out = {k: gather(lmp, k) for k in KEYS}
    out["forced"], out["spared"] = lmp.extract_fix("integrate", 0, 1, 4), lmp.extract_fix("integrate", 0, 1, 9)
    out["hcap"] = lmp.extract_fix("integrate", 0, 1, 10)  # the run's h cap [m]
    lmp.close()
    return out


def assert_same_state(a, b, rtol):
    """Every array equal to rtol of its scale; e's scale is the specific energy budget,
    e + v^2/2 (a body in free flight heats by round-off only)."""
    err = {}
    for k in KEYS:
        scale = np.abs(a[k]).max()
        if k == "d_e":
            scale += 0.5 * float(np.max(np.sum(a["v"] ** 2, axis=1)))
        err[k] = float(np.abs(a[k] - b[k]).max() / scale)
    print("relative differences:", {k: f"{v:.1e}" for k, v in err.items()})
    assert all(v <= rtol for v in err.values()), err


def test_a_body_in_flight_rebuilds_nothing():
    """One block at 2 km/s, spinning at 2 rad/s: every particle moves the skin's length within a
    few steps, but relative to each other by little; the absolute trigger rebuilds ~every 2nd step,
    the relative one never; the same state to the round-off of another summation order,
    amplified by the flight speed against the spin's velocity differences (measured: 4.0e-10 of
    S's scale, the largest)."""
    x = cubic_lattice([0, 0, 0], [6.0] * 3, 1.0)
    x -= x.mean(axis=0)
    v = np.cross([0.0, 0.0, 2.0], x) + [2000.0, 0.0, 0.0]
    p = Particles(x=x, m=2700.0, h=1.3, rho=2700.0, v=v)
    a, r = run(p, "absolute", 100), run(p, "relative", 100)
    print(f"\nforced rebuilds: absolute {a['forced']:g}, relative {r['forced']:g} (spared {r['spared']:g})")
    assert a["forced"] >= 30 and r["forced"] == 0 and r["spared"] >= 90
    assert_same_state(a, r, 1e-9)
    # the cap the run's set-up gave: the pair style's default hgrow 2 x the largest h then (1.3 m)
    assert a["hcap"] == r["hcap"] == 2.0 * 1.3


def test_a_collision_gives_the_same_state_with_fewer_builds():
    """The fast block hits the cube at 300 m/s: shocks, shear and rebound. Measured: 26 rebuilds
    (absolute) against 12 (relative) in 300 steps, with the same final state to the bit."""
    a, r = run(blocks(300.0), "absolute", 300), run(blocks(300.0), "relative", 300)
    print(f"\nforced rebuilds: absolute {a['forced']:g}, relative {r['forced']:g} (spared {r['spared']:g})")
    # it did collide: stresses of 1.4 GPa, 1.3 % compression (measured)
    assert np.abs(a["d2_S"]).max() > 1e8 and a["d_rho"].max() > 2720.0
    assert r["forced"] < a["forced"] and r["spared"] > 0
    assert_same_state(a, r, 1e-12)


@pytest.mark.mpi
def test_relative_trigger_on_two_and_four_ranks(tmp_path):
    """The collision across the cut between 2 ranks (the ghosts' displacements come from their
    owners): relative and absolute agree on 2 ranks as on 1, and 2 ranks agree with 1 to the
    round-off of a different summation order (as tests/sph/test_mpi.py).

    Then 4 ranks, a 2 x 2 grid: there a later swap passes on ghosts of an earlier one (the
    corners), which must carry the record their owner sent, as integrator state is not carried
    to ghosts. Measured before that (their displacement read from the ghost slots): 26 rebuilds
    and 0 spared, against 12 and 166 on 1 and 2 ranks; after, 12 and 166 on 4 ranks too. 4 ranks
    on fewer cores: a state check of 300 small steps (1.2 s), never timed."""
    data = tmp_path / "blocks.data"
    write_data(data, blocks(300.0), [-30] * 3, [40] * 3)
    script = os.path.join(HERE, "reneighbor_ranks.py")
    res = {}
    for np_, modes in ((1, ("relative", "absolute")), (2, ("relative", "absolute")), (4, ("relative",))):
        for mode in modes:
            out = tmp_path / f"{mode}{np_}.npz"
            mpirun(script, data, out, 300, mode, np_=np_)
            res[mode, np_] = dict(np.load(out))
    print({k: (float(v["forced"]), float(v["spared"])) for k, v in res.items()})
    for np_ in (1, 2):
        assert res["relative", np_]["forced"] < res["absolute", np_]["forced"]
        assert_same_state(res["absolute", np_], res["relative", np_], 1e-12)
    assert_same_state(res["relative", 1], res["relative", 2], 1e-6)
    r1, r4 = res["relative", 1], res["relative", 4]
    assert r4["forced"] == r1["forced"] and r4["spared"] == r1["spared"]
    assert_same_state(r1, r4, 1e-6)


@pytest.mark.mpi
def test_two_bodies_on_two_ranks_meet(tmp_path):
    """Two blocks, each on its own rank and farther apart than the ghost cutoff, fly at each other,
    each as a whole: neither rank sees the other block's atoms, so no cell bound sees their
    relative motion. The fix must rebuild before they can meet (the ghost-cutoff bound,
    cutghost - 2 max h), or they pass through each other unseen. Measured: 31 rebuilds against
    132 (absolute), the same state; without that bound, no rebuild in 250 steps and positions off
    by 2.1 of their scale."""
    a = cubic_lattice([-10.0, 0.0, 0.0], [-4.0, 4.0, 4.0], 1.0)
    b = cubic_lattice([14.0, 0.0, 0.0], [20.0, 4.0, 4.0], 1.0)
    v = np.zeros((len(a) + len(b), 3))
    v[len(a):, 0] = -1500.0
    data = tmp_path / "apart.data"
    # a box long in x, so that the 2 ranks split it at x = 5 m: one block on each
    write_data(data, Particles(x=np.vstack([a, b]), m=2700.0, h=1.3, rho=2700.0, v=v), [-30, -10, -10], [40, 14, 14])
    script = os.path.join(HERE, "reneighbor_ranks.py")
    res = {}
    for mode in ("relative", "absolute"):
        out = tmp_path / f"{mode}.npz"
        mpirun(script, data, out, 250, mode, np_=2)
        res[mode] = dict(np.load(out))
    print({k: (float(v["forced"]), float(v["spared"])) for k, v in res.items()})
    assert res["absolute"]["d_rho"].max() > 2720.0    # they collided
    assert res["relative"]["forced"] < res["absolute"]["forced"]
    assert_same_state(res["absolute"], res["relative"], 1e-12)
