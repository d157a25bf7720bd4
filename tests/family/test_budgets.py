"""Conservation budgets (pyrotsph.budgets): what leaves the live set is counted, so live +
removed closes; a small impact with a resolved impactor keeps total energy, momentum and
angular momentum, and the same run without the removed particles does not."""
import numpy as np
import pytest

from pyrotsph import budgets, physics
from pyrotsph.phases.fragment import impactor_particles
from pyrotsph.phases.handoff import handoff
from pyrotsph.particles import Particles
from pyrotsph.scene import scene_from_dict
from pyrotsph.engine.sph_run import SPHRun
from pyrotsph.phases.stabilize import target_particles

G = physics.G


def _direct_pe(x, m):
    d = np.linalg.norm(x[:, None] - x[None], axis=2)
    iu = np.triu_indices(len(m), 1)
    return -G * float(np.sum(m[iu[0]] * m[iu[1]] / d[iu]))


def _cloud(n=300, seed=5):
    rng = np.random.default_rng(seed)
    x = rng.normal(0, 1e3, (n, 3))
    v = rng.normal(0, 50.0, (n, 3))
    m = rng.uniform(1e9, 3e9, n)
    e = rng.uniform(0, 1e5, n)
    return x, v, m, e


def test_removal_potential_two_bodies():
    pe = budgets.removal_potential([[3e3, 4e3, 0]], [2e9], [[0, 0, 0]], [5e12])
    assert pe[0] == pytest.approx(-G * 2e9 * 5e12 / 5e3, rel=1e-14)


def test_live_plus_removed_is_the_whole():
    """Splitting a cloud into live and removed changes none of E (kinetic + internal +
    Newtonian potential), P, L: budgets.totals of the two parts equals the whole to 1e-12."""
    x, v, m, e = _cloud()
    gone = np.linalg.norm(x, axis=1) > 1.3e3
    assert 20 < gone.sum() < 200
    live = {"kinetic_energy": budgets.kinetic_energy(m[~gone], v[~gone]),
            "internal_energy": float(np.sum(m[~gone] * e[~gone])),
            "potential_energy": _direct_pe(x[~gone], m[~gone]),
            "momentum": budgets.momentum(m[~gone], v[~gone]),
            "angular_momentum": budgets.angular_momentum(m[~gone], x[~gone], v[~gone])}
    rec = {"mass": m[gone], "x": x[gone], "v": v[gone], "e": e[gone],
           "pe": budgets.removal_potential(x[gone], m[gone], x[~gone], m[~gone])}
    tot = budgets.totals(live, budgets.removed_totals([rec]))
    E = budgets.kinetic_energy(m, v) + float(np.sum(m * e)) + _direct_pe(x, m)
    assert tot["total_energy"] == pytest.approx(E, rel=1e-12)
    np.testing.assert_allclose(tot["total_momentum"], budgets.momentum(m, v), rtol=1e-12, atol=1e-9 * np.abs(m * 50).sum())
    np.testing.assert_allclose(tot["total_angular_momentum"], budgets.angular_momentum(m, x, v), rtol=1e-12,
                               atol=1e-12 * np.abs(m * 5e4).sum())
    # without the removed potential energy the budget is off by what the pairs held
    no_pe = budgets.totals(live, budgets.removed_totals([{k: rec[k] for k in ("mass", "x", "v", "e")}]))
    assert abs(no_pe["total_energy"] - E) > 1e-3 * abs(_direct_pe(x, m))


def test_handoff_budget_drops_internal_energy_only():
    x, v, m, e = _cloud(seed=9)
    sph = {"x": x, "v": v, "m": m, "rho": np.full(len(m), 2700.0), "e": e}
    ho = handoff(sph, sublimation_energy=9e4)  # some vapour removed
    assert ho.removed.count > 0
    b = budgets.handoff_budget(sph, ho)
    assert b["internal_energy_dropped"] == pytest.approx(float(np.sum(m * e)), rel=1e-14)
    assert b["kinetic_energy_after"] == pytest.approx(b["kinetic_energy_before"], rel=1e-13)
    assert b["momentum_rel_error"] < 1e-14 and b["angular_momentum_rel_error"] < 1e-14
    assert abs(b["mass_budget_error"]) < 1e-14


def test_phase_errors_of_a_known_history():
    t = np.linspace(0, 1, 5)
    E = np.array([10.0, 11.0, 9.5, 10.2, 10.1])
    P = np.zeros((5, 3))
    P[3, 0] = 2.0
    d = {"time": t, "total_energy": E, "total_momentum": P, "total_angular_momentum": np.zeros((5, 3)),
         "momentum_scale": np.full(5, 100.0), "angular_momentum_scale": np.full(5, 1.0),
         "kinetic_energy": E, "internal_energy": 0 * E, "potential_energy": 0 * E,
         "momentum": P, "angular_momentum": P}
    e = budgets.phase_errors(d)
    assert e["energy"]["max_rel_error"] == pytest.approx(0.1) and e["energy"]["at_time"] == 0.25
    assert e["energy"]["end_rel_error"] == pytest.approx(0.01)
    assert e["momentum"]["max_rel_error"] == pytest.approx(0.02) and e["momentum"]["at_time"] == 0.75
    s = budgets.summary(d, threshold=0.05)
    assert len(s["warnings"]) == 1 and "energy" in s["warnings"][0]


# --------------------------------------------------------------------------------------------
# a small impact: 1500 target particles, 100-particle impactor (Q/Q*_D = 0.3 at 5 km/s, 45 deg),
# particles removed beyond 1.2 R after 0.3 s (instead of 6 R, so that ejecta leave within 0.7 s)
E_BOUND = 1e-6  # total energy (live + removed), every row, compatible scheme, gravity on
CONS_BOUND = 1e-6  # momentum and angular momentum, of sum m|v| and sum m|x x v|


def _impact(tmp, strength):
    # hcp (the lattice of before): on it ejecta leave 1.2 R by 0.7 s in several rows; the budget is
    # what is tested, not the lattice
    sc = scene_from_dict({"name": "budget", "target": {"diameter": 10e3, "particles": 1500, "period_h": 3.0,
                                                       "lattice": "hcp"},
                          "impactor": {"q_ratio": 0.3, "speed": 5000.0, "angle_deg": 45.0, "gap": 0.5},
                          "stabilization": {"enabled": False},
                          "numerics": {"end_time": 0.7, "energy": "compatible", "scheme": "leapfrog",
                                       "strength": strength, "fracture": strength, "theta": 0.5},
                          "output": {"dir": str(tmp), "dump": False}})
    R = 5e3
    tgt = target_particles(sc)
    imp = impactor_particles(sc, tgt)
    run = SPHRun(sc, Particles.concat([tgt, imp]), phase="fragmentation", workdir=str(tmp), box_half=3 * R)
    run.advance(0)
    rows = [run.diagnostics(run.state(), 0.0)]
    T = sc.numerics.end_time
    while run.time < T * (1 - 1e-12):
        run.advance(10, until=T)
        st = run.state()
        # after the impact (contact at 0.09 s; the impactor starts near 1.2 R): ejecta only
        if run.time > 0.3 and run.remove_far(st, 1.2 * R):
            st = run.state()
        rows.append(run.diagnostics(st, 0.0))
    run.close()
    return {k: np.array([r[k] for r in rows]) for k in rows[0]}


@pytest.fixture(scope="module", params=["solid", "hydro"])
def impact(request, tmp_path_factory):
    return request.param, _impact(tmp_path_factory.mktemp(request.param), request.param == "solid")


def test_small_impact_budgets_close(impact):
    what, d = impact
    E = d["total_energy"]
    live = d["kinetic_energy"] + d["internal_energy"] + d["potential_energy"]
    err = np.abs(E / E[0] - 1)
    err_live = np.abs(live / live[0] - 1)
    gone = d["escaped_mass"] > 0
    dP = np.linalg.norm(d["total_momentum"] - d["total_momentum"][0], axis=1) / d["momentum_scale"][0]
    dL = np.linalg.norm(d["total_angular_momentum"] - d["total_angular_momentum"][0], axis=1) / d["angular_momentum_scale"][0]
    print(f"\n{what}: {len(E)} rows, removed {d['escaped_mass'][-1]:.3g} kg in {int(gone.sum())} rows "
          f"(carrying {(d['removed_kinetic_energy'][-1] + d['removed_internal_energy'][-1]) / E[0]:.3g} of E0, "
          f"potential {d['removed_potential_energy'][-1]:.3g} J); max |E/E0 - 1| = {err.max():.2e} with removed, "
          f"{err_live.max():.2e} live only; max dP = {dP.max():.2e}, dL = {dL.max():.2e}")
    assert gone.sum() >= 3  # ejecta left, and several rows came after
    assert err.max() < E_BOUND
    # negative control: without the removed particles the same check fails once ejecta leave
    assert err_live[gone].max() > 10 * E_BOUND
    assert err_live[~gone].max() < E_BOUND
    assert dP.max() < CONS_BOUND
    if what == "hydro":  # central pair forces: L is conserved
        assert dL.max() < CONS_BOUND
    else:  # the stress divergence of anisotropic stress is not central where M != I (surfaces)
        assert dL.max() < 2e-2
