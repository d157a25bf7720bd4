"""The pair style's own pair list (lammps_plugin/src/sph/pair_list.h) against LAMMPS's size list
(`pair_style rotsph/solid list lammps`): both hold every pair with r < h_i + h_j + skin, so a run
gives the same state to the round-off of another summation order, on 1 and on 2 ranks.

The cloud is built to reach every path of the list: h spread over a factor 6 (1 % of the
particles above the 99th percentile take the large-h stencil, some of them with h near the
largest), a dense core and a sparse halo (empty cells), random velocities and densities (so
every pair term acts), and on 2 ranks pairs with ghosts, whose ghost-ghost pairs must be left
out. Power of the comparison (measured): within these 20 steps the speeds change by up to 1.7
m/s (of 19 m/s) and the stresses reach 2.6 MPa, through sums over ~30 neighbours, so one pair
left out moves some speed by ~1e-3 of the scale: 10^8 times the bound. The measured differences
are 1e-16-1e-15 (summation order)."""
import numpy as np
import pytest

from conftest import REPO, mpirun
from pyrotsph.particles import Particles, write_data

import os

HERE = os.path.join(REPO, "tests", "scripts")
KEYS = ("x", "v", "radius", "d_rho", "d_e", "d2_S")


def cloud(n=1500, seed=7):
    rng = np.random.default_rng(seed)
    core = rng.uniform(-6.0, 6.0, (n, 3))
    halo = rng.normal(0.0, 12.0, (n // 10, 3))
    x = np.vstack([core, halo])
    m = len(x)
    h = np.exp(rng.uniform(np.log(0.5), np.log(3.0), m))
    big = rng.choice(m, m // 50, replace=False)
    h[big] = rng.uniform(2.5, 3.0, len(big))
    v = rng.normal(0.0, 5.0, (m, 3))
    rho = 2700.0 * (1.0 + 0.01 * rng.standard_normal(m))
    return Particles(x=x, m=2700.0 * 0.9, h=h, rho=rho, v=v)


def run(tmp_path, np_, mode, steps=20, far=False, half=60.0, tag=""):
    """The cloud (and, far=True, two particles 1e6 m away) in a box of +-half [m]."""
    name = f"cloud{'_far' if far else ''}_{half:g}"
    data = tmp_path / f"{name}.data"
    if not data.exists():
        p = cloud()
        if far:
            p = Particles.concat([p, Particles(x=np.array([[9.0e5, -3.0e5, 7.0e5], [-8.0e5, 6.0e5, -9.0e5]]),
                                               m=2700.0 * 0.9, h=np.array([1.0, 2.0]), rho=2700.0)])
        write_data(str(data), p, [-half] * 3, [half] * 3, ntypes=1)
    out = tmp_path / f"{mode}_{np_}_{name}{tag}.npz"
    mpirun(os.path.join(HERE, "pair_list_run.py"), data, out, steps, mode, np_=np_)
    return dict(np.load(out))


def rel(a, b):
    return {k: float(np.abs(a[k] - b[k]).max() / np.abs(a[k]).max()) for k in KEYS}


@pytest.mark.mpi
def test_own_list_gives_lammps_lists_state_on_one_and_two_ranks(tmp_path):
    own1, lam1 = run(tmp_path, 1, "own"), run(tmp_path, 1, "lammps")
    own2, lam2 = run(tmp_path, 2, "own"), run(tmp_path, 2, "lammps")
    for name, (a, b) in {"1 rank": (own1, lam1), "2 ranks": (own2, lam2), "own, 1 vs 2 ranks": (own1, own2)}.items():
        err = rel(a, b)
        print(name, {k: f"{v:.1e}" for k, v in err.items()})
        assert max(err.values()) < 1e-11, (name, err)
    # it did something: the pair forces changed the speeds, the velocity gradient built stresses
    assert np.abs(own1["v"] - cloud().v).max() > 1.0 and np.abs(own1["d2_S"]).max() > 1e6


@pytest.mark.mpi
def test_far_particles_neither_blow_up_the_grid_nor_change_the_pairs(tmp_path):
    """Two particles 1e6 m from a cloud of 25 m spread the list's grid over 1.8e6 m. The cells
    stay as small, and a row is found by bisection once a dense row table would hold more than
    4 rows per atom: here it would need ~1e11 rows (the allocation fails), and on the default
    10k state with two such particles it held 1.1e7 and made a build 4x slower (19 against 5 ms
    in the development harness). The cloud evolves as without them, on 1 and 2 ranks (measured:
    round-off, 1e-16-2e-15)."""
    for np_ in (1, 2):
        a = run(tmp_path, np_, "own", half=1e6)
        b = run(tmp_path, np_, "own", far=True, half=1e6)
        n = len(a["x"])
        err = rel(a, {k: v[:n] for k, v in b.items()})
        print(np_, {k: f"{v:.1e}" for k, v in err.items()})
        assert max(err.values()) < 1e-11, (np_, err)
        # alone, the far ones keep their speed (no pair force reaches them)
        assert np.array_equal(b["v"][n:], np.zeros((2, 3)))


@pytest.mark.mpi
def test_the_vector_candidate_test_gives_the_scalar_ones_state_bit_for_bit(tmp_path, monkeypatch):
    """The list's candidate test runs 8 candidates at a time where the CPU has AVX-512
    (pair_list.cpp, scan8) and one at a time elsewhere (PYROTSPH_NO_AVX512=1 forces that). Both
    keep the same pairs in the same order, so the state is the same to the bit, on 1 and 2 ranks.
    (Where the CPU has no AVX-512, both runs take the scalar path.)"""
    for np_ in (1, 2):
        vec = run(tmp_path, np_, "own")
        monkeypatch.setenv("PYROTSPH_NO_AVX512", "1")
        scalar = run(tmp_path, np_, "own", tag="_scalar")
        monkeypatch.delenv("PYROTSPH_NO_AVX512")
        for k in KEYS:
            assert np.array_equal(vec[k], scalar[k]), (np_, k)
