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
    """Every array equal to rtol of its scale (zero where its scale is zero); e's scale is the specific energy budget,
    e + v^2/2 (a body in free flight heats by round-off only)."""
    err = {}
    for k in KEYS:
        scale = np.abs(a[k]).max()
        if k == "d_e":
            scale += 0.5 * float(np.max(np.sum(a["v"] ** 2, axis=1)))
        # (an array that is zero in both, as S without stress, must stay zero)
        err[k] = float(np.abs(a[k] - b[k]).max() / max(scale, np.finfo(float).tiny))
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
    on fewer cores: a state check of 300 small steps (1.2 s), never timed. On 4 ranks with the
    phases' ghost cutoff (hgrow 1.15: the global bound fails after 0.29 m of flight, so the
    per-rank ghost test decides) the same 12 and 166, the same state to 1e-14."""
    data = tmp_path / "blocks.data"
    write_data(data, blocks(300.0), [-30] * 3, [40] * 3)
    script = os.path.join(HERE, "reneighbor_ranks.py")
    res = {}
    for np_, modes in ((1, ("relative", "absolute")), (2, ("relative", "absolute")), (4, ("relative",))):
        for mode in modes:
            out = tmp_path / f"{mode}{np_}.npz"
            mpirun(script, data, out, 300, mode, np_=np_)
            res[mode, np_] = dict(np.load(out))
    # and the phases' ghost cutoff (hgrow 1.15) on 4 ranks, where the per-rank ghost test decides
    # across the grid's corners too (reneighbor.h's ghosts_cover)
    mpirun(script, data, tmp_path / "tight4.npz", 300, "relative", 1.15, np_=4)
    res["tight", 4] = dict(np.load(tmp_path / "tight4.npz"))
    print({k: (float(v["forced"]), float(v["spared"])) for k, v in res.items()})
    for np_ in (1, 2):
        assert res["relative", np_]["forced"] < res["absolute", np_]["forced"]
        assert_same_state(res["absolute", np_], res["relative", np_], 1e-12)
    assert_same_state(res["relative", 1], res["relative", 2], 1e-6)
    r1, r4 = res["relative", 1], res["relative", 4]
    assert r4["forced"] == r1["forced"] and r4["spared"] == r1["spared"]
    assert_same_state(r1, r4, 1e-6)
    assert res["tight", 4]["forced"] == r1["forced"] and res["tight", 4]["spared"] == r1["spared"]
    assert_same_state(r1, res["tight", 4], 1e-6)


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
    for hgrow in (2.0, 1.15):    # (the pair style's default, the phases' ghost cutoff)
        for mode in ("relative", "absolute"):
            out = tmp_path / f"{mode}{hgrow}.npz"
            mpirun(script, data, out, 250, mode, hgrow, np_=2)
            res[mode, hgrow] = dict(np.load(out))
    print({k: (float(v["forced"]), float(v["spared"])) for k, v in res.items()})
    for hgrow in (2.0, 1.15):
        assert res["absolute", hgrow]["d_rho"].max() > 2720.0    # they collided
        assert res["relative", hgrow]["forced"] < res["absolute", hgrow]["forced"]
        assert_same_state(res["absolute", hgrow], res["relative", hgrow], 1e-12)


@pytest.mark.mpi
def test_fast_motion_far_from_the_cut_rebuilds_nothing_on_two_ranks(tmp_path):
    """A cube at rest across the cut between 2 ranks, and a block far from it on one side flying
    at 300 m/s along the cut (y), with the ghost cutoff of the phases' hgrow (1.15: 2 hcap + skin
    is 0.65 m beyond the pairs' reach 2 max h). The flight is coherent (the cell bound spares it)
    and crosses no boundary between the ranks, so the ghost test (reneighbor.h's ghosts_cover)
    must not rebuild: the 2-rank run rebuilds exactly as often as the 1-rank run, and gives the
    absolute trigger's state. Measured: 0 forced rebuilds and 297 spared in 300 steps on 1 and 2
    ranks (absolute: 75); with the global bound that preceded it (2 max |d| <= 0.9 (cutghost - 2
    max h)), 30 forced on 2 ranks, one each time the block had flown 0.29 m."""
    cube = cubic_lattice([2.0, 0.0, 0.0], [8.0, 6.0, 6.0], 1.0)
    fast = cubic_lattice([20.0, 0.0, 0.0], [24.0, 4.0, 4.0], 1.0)
    v = np.zeros((len(cube) + len(fast), 3))
    v[len(cube):, 1] = 300.0
    data = tmp_path / "far.data"
    write_data(data, Particles(x=np.vstack([cube, fast]), m=2700.0, h=1.3, rho=2700.0, v=v), [-30] * 3, [40] * 3)
    script = os.path.join(HERE, "reneighbor_ranks.py")
    res = {}
    for np_, mode in ((1, "relative"), (2, "relative"), (2, "absolute")):
        out = tmp_path / f"{mode}{np_}.npz"
        mpirun(script, data, out, 300, mode, 1.15, np_=np_)
        res[mode, np_] = dict(np.load(out))
    print({k: (float(v["forced"]), float(v["spared"]), int(v["nghost"])) for k, v in res.items()})
    r1, r2, a2 = res["relative", 1], res["relative", 2], res["absolute", 2]
    assert r2["nghost"] > 0 and r1["nghost"] == 0    # the cube's atoms near the cut are ghosts
    assert r2["forced"] == r1["forced"] and r2["spared"] == r1["spared"] > 250
    assert a2["forced"] >= 50
    assert_same_state(a2, r2, 1e-12)


def expanding(alpha):
    """A 6 m cube of cold ideal gas (no pressure: free flight) whose velocity is alpha (x - c)
    [1/s]: div v = 3 alpha, so every h grows as exp(alpha t) (dh/dt = h div v / 3)."""
    x = cubic_lattice([0, 0, 0], [6.0] * 3, 1.0)
    x -= x.mean(axis=0)
    return Particles(x=x, m=2700.0, h=1.3, rho=2700.0, v=alpha * x)


def run_expanding(hstop, steps=400, again=0):
    lmp = pyrotsph.new_lammps()
    # cd 0.03: the density's value-to-derivative step lets h grow by alpha dt = cd / 3 = 1 % per step
    setup_sph(lmp, expanding(50.0), [-40] * 3, [40] * 3, pair={"strength": False, "hgrow": 1.1, "evolve_h": "yes"},
              materials={1: ("basalt", {"eos": "idealgas"})}, integrate={"hstop": hstop, "cd": 0.03})
    vec = lambda i: lmp.extract_fix("integrate", 0, 1, i)
    lmp.command(f"run {steps}")
    out = {"step": lmp.extract_global("ntimestep"), "hmax": float(gather(lmp, "radius").max()),
           "hcap": vec(10), "stopped": vec(11), "clamped": vec(5)}
    if again:
        lmp.command(f"run {again} pre yes")
        out.update(step2=lmp.extract_global("ntimestep"), hcap2=vec(10), stopped2=vec(11))
    lmp.close()
    return out


def test_a_run_ends_where_h_nears_its_cap():
    """fix rotsph/integrate hstop F ends the run after the step at which the largest h passed F
    hcap (hcap = hgrow x the largest h at the set-up), so that the caller sets up a new reach
    before h meets the cap; without it, h is held at the cap (a clamp, counted). An expanding
    cloud, h growing by about 1 % per step, hgrow 1.1, hstop 0.95: the run stops once h has grown
    by 4.5 %, with no clamp; the next set-up gives a cap of 1.1 x the largest h then and clears the
    flag. Measured: stopped after 5 of 400 steps (h at 0.957 of the cap); without hstop, 400
    steps and 16,848 clamps."""
    h0 = 1.3
    r = run_expanding(0.95, again=400)
    print(r)
    assert r["hcap"] == pytest.approx(1.1 * h0) and r["stopped"] == 1.0 and r["clamped"] == 0
    assert 0.95 * r["hcap"] < r["hmax"] < 0.96 * r["hcap"]    # (one step's growth past the trigger)
    assert 3 <= r["step"] < 400
    # the next run set up anew: the cap from the largest h then, and stopped again as h grew on
    assert r["hcap2"] == pytest.approx(1.1 * r["hmax"]) and r["stopped2"] == 1.0
    assert r["step"] + 3 <= r["step2"] < r["step"] + 400
    off = run_expanding(0.0)
    print(off)
    assert off["step"] == 400 and off["stopped"] == 0.0 and off["clamped"] > 0
