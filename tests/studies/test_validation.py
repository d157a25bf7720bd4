"""The ordering of the largest remnant against Q/Q*_D that must hold at any resolution (issue 16;
the full matrix is benchmarks/validation_qstar.py, docs/validation.md): a still D = 10 km basalt
target of 2000 particles hit head-on at 5 km/s by impactors sized for Q/Q*_D = 0.3, 1 and 10
(Benz & Asphaug 1999), the scene's defaults otherwise (resolved impactor of 100 particles, shear
within intact bodies, the method's overlap rule with f_v = 4), shortened where the ordering does
not depend on it: no stabilisation (the 10 km target's self-gravity stress, ~1e5 Pa, is far below
its strength), hand-off at 6 s (the shock has crossed the target twice), 1 day of N-body.

M_LR/M_tot falls strictly with Q/Q*_D, and at 10 Q*_D it is below one half (Q*_D is defined by
M_LR = M_tot / 2; the universal law of Leinhardt & Stewart 2012 gives 0.03 there). The ordering
alone survives an impactor 5 times too slow (the heavy slow impactor still disrupts the target
at Q/Q*_D = 10 x 0.04: disruption scales nearly with momentum), so M_LR/M_tot at Q = Q*_D(BA99)
is also held between the universal law's values at Q/Q*_D = 0.3 and 1.5 (0.85 and 0.25): the
measured Q*_D is within 0.67-3.3 times BA99's (it is 1.1 times at 2000 particles and the full
phases, docs/validation.md).

The lattice (fcc, the default): M_LR/M_tot at Q = Q*_D in this scene was 0.242, 0.332 and 0.348 at
1000, 2000 and 5000 particles on fcc, against 0.616, 0.472 and 0.368 on hcp (measured 2026-12-24):
at 1000 fcc falls just outside the bound, at 2000 both are inside and fcc is within 5 % of its
5000 value. Hence 2000 particles."""
from pyrotsph.experiment import run_experiment
from pyrotsph.scene import scene_from_dict

Q_RATIOS = (0.3, 1.0, 10.0)


def lr_fraction(tmp_path, q):
    scene = scene_from_dict({
        "name": f"qstar_{q:g}",
        "target": {"diameter": 10e3, "particles": 2000, "period_h": 0.0},
        "impactor": {"q_ratio": q, "speed": 5000.0, "angle_deg": 0.0},
        "stabilization": {"enabled": False},
        "numerics": {"end_time": 6.0},
        "reaccumulation": {"end_time": 86400.0},
        "output": {"dir": str(tmp_path / f"q{q:g}"), "snapshots": 1, "dump": False}})
    s = run_experiment(scene, progress=False, resume=False)
    return s["largest"]["mass_fraction"]


def test_largest_remnant_falls_with_q_over_qstar(tmp_path):
    m = [lr_fraction(tmp_path, q) for q in Q_RATIOS]
    for (qa, ma), (qb, mb) in zip(zip(Q_RATIOS, m), zip(Q_RATIOS[1:], m[1:])):
        assert mb < ma, f"M_LR/M_tot does not fall from Q/Q*_D = {qa:g} ({ma:.3f}) to {qb:g} ({mb:.3f})"
    assert m[-1] < 0.5, f"M_LR/M_tot = {m[-1]:.3f} at Q/Q*_D = 10: the target was not disrupted"
    assert 0.25 < m[1] < 0.85, (f"M_LR/M_tot = {m[1]:.3f} at Q = Q*_D (BA99): the measured Q*_D is not within "
                                f"0.67-3.3 x BA99's")
    assert m[0] > 0.5, f"M_LR/M_tot = {m[0]:.3f} at Q/Q*_D = 0.3: a sub-catastrophic impact disrupted the target"
