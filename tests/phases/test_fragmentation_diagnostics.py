"""The fragmentation phase's diagnostics are the right numbers, and particles beyond 6 R are
recorded and removed with their mass.

A small impact (test_phases.small_scene, stabilisation off) with one extra particle thrown out at
25 km/s from 2.9 R: it crosses 6 R from the target's centre of mass at t ~ 0.65 s, before the end
at 1 s (rows every 0.1 s at most: at 5.8 R it stays, at 6.3 R it is removed). Every diagnostics row is checked against the state it was written from:

* potential_energy = an independent direct sum over that state (the cubic-spline gravity kernel
  of test_gravity, h_ij = (h_i + h_j)/2), to the tree's accuracy (theta 0.7), and = compute
  rotsph/gravpe of the gravity fix, exactly;
* natoms + removed = initial; escaped_mass = the removed particle's mass (exactly);
* angular momentum: live particles (the diagnostics) + the removed one at its removal = initial,
  within 2 % of the angular momentum of the bodies (measured 0.8 % after 1 s: the stress forces
  of solid SPH are not central; with strength off 1e-5); without the removed particle's share
  the budget is off by 217 %.
* The potential energy of the row written right after a removal was that of the last gravity
  evaluation, with the removed particle (2.1e-4 off here, the tree's error is 3e-5). The row
  now has the fix's energy less the removed particles' shares (budgets.removal_potential,
  SPHRun.remove_far); it used to evaluate the forces again in a set-up of their own. Measured:
  every row within 5.3e-5 of the direct sum (4.0e-5 with that set-up), under the bound of 1e-4.
"""
import numpy as np
import pytest

import pyrotsph.phases.fragment as fragment
from pyrotsph.engine.sph_output import read_diagnostics, read_snapshot
from pyrotsph.particles import Particles
from pyrotsph.engine.sph_run import SPHRun
from test_gravity import spline_phi
from test_phases import small_scene

G = 6.674e-11
R = 5000.0
V_EJ = np.array([24e3, 7e3, 0.0])  # |v| = 25 km/s, with a tangential part (it carries L away)


def direct_pe(x, m, h):
    d = x[:, None, :] - x[None, :, :]
    r = np.sqrt(np.einsum("ijk,ijk->ij", d, d))
    phi = spline_phi(r, 0.5 * (h[:, None] + h[None, :]))
    np.fill_diagonal(phi, 0.0)
    return 0.5 * G * float(np.sum(m[:, None] * m[None, :] * phi))


@pytest.fixture(scope="module")
def impact(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("frag_diag")
    # snapshots every 0.1 s: a diagnostics row (and a removal check) at least every 0.1 s
    scene = small_scene(tmp, stabilization={"enabled": False}, output={"dump": False, "snapshots": 10})
    mp = pytest.MonkeyPatch()
    orig_imp = fragment.impactor_particles

    def with_ejecta(sc, target):
        imp = orig_imp(sc, target)
        m_ej = 1e-3 * float(target.m.sum())
        ej = Particles(x=[[2.9 * R, 0.0, 0.0]], m=m_ej, h=float(imp.h.mean()), rho=2700.0, v=[V_EJ], type=2)
        return Particles.concat([imp, ej])

    rows = []  # (the diagnostics row, the state it was computed from, compute rotsph/gravpe less removals)
    orig_diag = SPHRun.diagnostics

    with_compute = []  # the LAMMPS instances given the compute (a phase continues in a new one per chunk)

    def recording(self, st, wall):
        if not any(lmp is self.lmp for lmp in with_compute):
            self.lmp.command("compute test_gpe all rotsph/gravpe gravity")
            with_compute.append(self.lmp)
        row = orig_diag(self, st, wall)
        rows.append((row, {k: np.copy(st[k]) for k in ("id", "x", "v", "mass", "h")},
                     float(self.lmp.extract_compute("test_gpe", 0, 0)) - self._pe_removed))
        return row

    mp.setattr(fragment, "impactor_particles", with_ejecta)
    mp.setattr(SPHRun, "diagnostics", recording)
    try:
        res = fragment.run_fragmentation(scene, progress=False, resume=False)
    finally:
        mp.undo()
    return scene, res, rows


def test_far_particle_is_recorded_and_removed_with_its_mass(impact):
    scene, res, rows = impact
    s0 = read_snapshot(res.results_file, 0)
    n0 = len(s0["id"])
    ej_id = int(s0["id"].max())  # the last particle of the concatenation
    m_ej = float(s0["mass"][s0["id"] == ej_id][0])
    esc = {k: np.concatenate([e[k] for e in res.escaped]) for k in res.escaped[0]}
    assert esc["id"].tolist() == [ej_id]
    assert esc["mass"][0] == m_ej
    # recorded at the end of the first chunk that found it beyond 6 R from the target's centre of
    # mass (the rows before: inside), removed from that row on
    def dist(st, x):
        tgt = st["id"] < ej_id  # (the impactor is one particle here: the target's centre of mass)
        com = (st["mass"][tgt, None] * st["x"][tgt]).sum(0) / st["mass"][tgt].sum()
        return np.linalg.norm(x - com)

    times = np.array([row["time"] for row, _, _ in rows])
    k = int(np.searchsorted(times, esc["time"][0]))
    assert times[k] == esc["time"][0] and 0 < k
    assert all(ej_id in st["id"] and dist(st, st["x"][st["id"] == ej_id][0]) < 6 * R for _, st, _ in rows[:k])
    assert all(ej_id not in st["id"] for _, st, _ in rows[k:])
    assert dist(rows[k][1], esc["x"][0]) > 6 * R
    # the rows bracket 6 R closely (so 5.5 R or 6.5 R would have failed this test)
    assert dist(rows[k - 1][1], rows[k - 1][1]["x"][rows[k - 1][1]["id"] == ej_id][0]) > 5.5 * R
    assert dist(rows[k][1], esc["x"][0]) < 6.5 * R
    assert ej_id not in res.final_state["id"] and len(res.final_state["id"]) == n0 - 1
    # and in the results file
    import h5py

    with h5py.File(res.results_file, "r") as f:
        assert f["escaped/id"][()].tolist() == [ej_id] and f["escaped/mass"][0] == m_ej
    d5 = read_diagnostics(res.results_file)
    t_rem = esc["time"][0]
    removed = np.where(d5["time"] >= t_rem, 1, 0)
    np.testing.assert_array_equal(d5["natoms"] + removed, n0)
    np.testing.assert_array_equal(d5["escaped_mass"], removed * m_ej)
    # no h reached the neighbour reach's cap (hgrow x the largest h at each chunk's start)
    np.testing.assert_array_equal(d5["h_clamped"], 0)


def test_potential_energy_is_that_of_the_state(impact):
    scene, res, rows = impact
    errs = []
    for row, st, gpe in rows:
        # compute rotsph/gravpe reports the fix's energy; the row has it less the removed shares
        assert row["potential_energy"] == gpe
        ref = direct_pe(st["x"], st["mass"], st["h"])
        errs.append(row["potential_energy"] / ref - 1)
    errs = np.array(errs)
    print(f"{len(rows)} rows: PE / direct sum - 1 in [{errs.min():.2e}, {errs.max():.2e}]")
    assert np.all(np.abs(errs) < 1e-4)


def test_angular_momentum_budget_with_the_removed_particle(impact):
    scene, res, rows = impact
    L0 = rows[0][0]["angular_momentum"]
    esc = {k: np.concatenate([e[k] for e in res.escaped]) for k in res.escaped[0]}
    L_esc = (esc["mass"][:, None] * np.cross(esc["x"], esc["v"])).sum(0)
    d5 = read_diagnostics(res.results_file)
    np.testing.assert_allclose(d5["angular_momentum"][0], L0, rtol=1e-14)
    L_end = d5["angular_momentum"][-1]
    # the scale: the angular momentum of the target's spin and of the impact about the origin
    st = rows[0][1]
    body = st["id"] < st["id"].max()
    scale = np.linalg.norm((st["mass"][body, None] * np.cross(st["x"][body], st["v"][body])).sum(0))
    err = np.linalg.norm(L_end + L_esc - L0) / scale
    err_without = np.linalg.norm(L_end - L0) / scale
    print(f"|L_end + L_escaped - L0| / |L_body| = {err:.2e}; without the escaped one {err_without:.2e}")
    assert err < 2e-2
    assert err_without > 50 * err
