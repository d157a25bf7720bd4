"""The resolved impactor (the method's ImpactorIc): max(n_density, n_min = 100) particles on its
own lattice with its own h = 1.3 (V/N)^(1/3), the sphere's mass and momentum, placed so that the
first target-impactor pair within h_i + h_j comes exactly at scene.contact_time()."""
import math
import os

import numpy as np
import pytest

from pyrotsph import physics
from pyrotsph.phases.fragment import first_contact_time, impactor_count, impactor_particles
from pyrotsph.particles import Particles
from pyrotsph.scene import load_scene, scene_from_dict
from pyrotsph.engine.sph_run import SPHRun
from pyrotsph.phases.stabilize import target_particles
from conftest import REPO

HERE = os.path.join(REPO, "tests", "scripts")  # the helper scripts run under mpirun


def test_default_scene_impactor_is_resolved():
    """20k target particles, Q/Q*_D = 0.3 (570 m): before, one particle 3.7x heavier than a
    target particle; now >= 100 particles with their own h, the sphere's mass and m v."""
    sc = load_scene(os.path.join(REPO, "inputs", "default.toml"))
    tgt = target_particles(sc)
    p = impactor_particles(sc, tgt)
    rho0 = sc.material.rho0
    d = sc.impactor.resolved_diameter(sc.target, rho0)
    m_sphere = physics.sphere_mass(d, rho0)
    n = len(p)
    print(f"\nimpactor: {n} particles (n_density {round(math.pi / 6 * d**3 / (tgt.h.mean() / 1.3)**3)}), "
          f"h = {p.h[0]:.4g} m vs target h = {tgt.h.mean():.4g} m, d = {d:.4g} m")
    assert n >= 100 and n >= impactor_count(sc, tgt)
    assert np.all(p.type == 2)
    assert abs(p.m.sum() / m_sphere - 1.0) < 1e-12
    v = np.array([-sc.impactor.speed, 0.0, 0.0])
    np.testing.assert_allclose((p.m[:, None] * p.v).sum(0), m_sphere * v, rtol=1e-12, atol=1e-12 * m_sphere * 5e3)
    # its own h = 1.3 (V_imp / N_imp)^(1/3), equal masses
    np.testing.assert_allclose(p.h, 1.3 * (math.pi / 6 * d**3 / n) ** (1 / 3), rtol=1e-12)
    assert p.h.max() < 0.5 * tgt.h.min()
    # every particle inside its sphere around one centre; nothing touches at t = 0 and the first
    # pair within h_i + h_j comes at contact_time()
    span = np.linalg.norm(p.x[:, None] - p.x[None], axis=2).max()
    assert span <= d * (1 + 1e-12)
    t_c = first_contact_time(tgt, p)
    assert t_c > 0
    assert t_c == pytest.approx(sc.contact_time(), rel=1e-9)


def test_min_particles_one_gives_the_legacy_single_particle():
    sc = scene_from_dict({"target": {"particles": 3000}, "impactor": {"min_particles": 1},
                          "stabilization": {"enabled": False}})
    tgt = target_particles(sc)
    p = impactor_particles(sc, tgt)
    assert len(p) == 1 and p.h[0] == pytest.approx(tgt.h.mean())


def test_first_contact_at_the_predicted_time(tmp_path):
    """SPH run of a 300-particle target and a 100-particle impactor (h 8x smaller): the
    impactor's velocities stay exactly -v (nothing interacts: Tillotson p(rho0, 0) = 0, gravity
    off) until the first step at which a pair is within h_i + h_j, which comes at contact_time()
    within one step (the neighbour reach serves the symmetrised h of the mixed pairs)."""
    sc = scene_from_dict({"target": {"diameter": 10e3, "particles": 300, "period_h": 3.0},
                          "impactor": {"diameter": 570.0, "speed": 5000.0, "angle_deg": 45.0, "gap": 0.3},
                          "stabilization": {"enabled": False},
                          "numerics": {"end_time": 1.0, "gravity": False},
                          "output": {"dir": str(tmp_path), "dump": False}})
    tgt = target_particles(sc)
    imp = impactor_particles(sc, tgt)
    assert len(imp) >= 100
    t_pred = sc.contact_time()
    run = SPHRun(sc, Particles.concat([tgt, imp]), phase="fragmentation", workdir=str(tmp_path),
                 box_half=3 * 5e3)
    run.advance(0)
    v0 = run.state()["v"][run.state()["type"] == 2].copy()
    t_geo = t_force = None
    t_prev = 0.0
    for _ in range(200):
        run.advance(1)
        st = run.state()
        t = run.time
        it, ii = st["type"] == 1, st["type"] == 2
        dx = st["x"][ii][:, None] - st["x"][it][None]
        gap = np.linalg.norm(dx, axis=2) - (st["h"][ii][:, None] + st["h"][it][None])
        if t_geo is None and gap.min() < 0:
            t_geo, dt_geo = t, t - t_prev
        if t_force is None and np.abs(st["v"][ii] - v0).max() > 0:
            t_force, dt_force = t, t - t_prev
        if t_geo is not None and t_force is not None:
            break
        t_prev = t
    run.close()
    print(f"\npredicted contact {t_pred:.5g} s; first pair within h_i + h_j at step ending {t_geo:.5g} s "
          f"(dt {dt_geo:.3g} s); first force on the impactor at step ending {t_force:.5g} s")
    assert t_geo is not None and t_force is not None
    assert abs(t_geo - t_pred) <= dt_geo
    # the force needs a pair within the support at the start of the step's force evaluation
    assert t_pred <= t_force <= t_pred + 2 * dt_force
