"""Validation: the Balsara switch f = |div v| / (|div v| + |curl v| + 1e-4 c/h) (REFERENCE
section 4) suppresses the artificial viscosity in a pure shear flow.

A periodic box of ideal gas on a cubic lattice, jittered by 5 % of the spacing (on a perfect
lattice the SPH div v of this flow is exactly 0 and the switch would trivially give f = 0), with
the periodic shear v_x = U sin(2 pi y / L) (div v = 0, |curl v| = U k |cos k y|). The viscous acceleration is the
force with AV on minus the force with AV off after `run 0`; with `balsara yes` it must be more
than 100x smaller (in the sum of |a_visc| over all particles, and in the largest one).
"""
import numpy as np

import pyrotsph
from pyrotsph.particles import Particles, cubic_lattice
from pyrotsph.engine.sph_setup import gather, setup_sph

NX, NZ, DX = 24, 4, 0.05  # 24 x 24 x 4 lattice, L = 1.2
U = 0.2  # shear amplitude [m/s]; sound speed sqrt(1.4 * 0.4 * 2.5) = 1.18 m/s


def _force(pair):
    L = NX * DX
    x = cubic_lattice([0, 0, 0], [L, L, NZ * DX], DX)
    x = (x + np.random.default_rng(7).uniform(-0.05, 0.05, x.shape) * DX) % [L, L, NZ * DX]
    v = np.zeros_like(x)
    v[:, 0] = U * np.sin(2 * np.pi * x[:, 1] / L)
    p = Particles(x=x, m=DX**3, h=1.3 * DX, rho=1.0, e=2.5, v=v)
    lmp = pyrotsph.new_lammps()
    setup_sph(lmp, p, [0, 0, 0], [L, L, NZ * DX], periodic=(True, True, True),
              pair={"strength": False, **pair}, materials={1: ("idealgas", {"gamma": 1.4})})
    lmp.command("run 0")
    f, divv = gather(lmp, "f"), gather(lmp, "d_divv")
    lmp.close()
    return f / p.m[:, None], divv, x


def test_balsara_cuts_shear_viscosity():
    a_off, divv, x = _force({"av": "off"})
    a_on = _force({"av": (1.5, 3.0), "balsara": False})[0]
    a_bal = _force({"av": (1.5, 3.0), "balsara": True})[0]
    k = 2 * np.pi / (NX * DX)
    # the jitter gives a small numerical div v, far below the vorticity U k
    print(f"\nmax |div v| / (U k) = {np.abs(divv).max() / (U * k):.2e}")
    assert 0 < np.abs(divv).max() < 0.05 * U * k
    visc = np.linalg.norm(a_on - a_off, axis=1)
    visc_b = np.linalg.norm(a_bal - a_off, axis=1)
    ratio_sum = visc.sum() / visc_b.sum()
    ratio_max = visc.max() / visc_b.max()
    print(f"shear flow: viscous acceleration cut by {ratio_sum:.0f}x (sum of |a|), "
          f"{ratio_max:.0f}x (largest); AV-on max |a_visc| = {visc.max():.3e} m/s2")
    # the shear flow does excite the AV (approaching pairs across the shear)...
    assert visc.max() > 1e-3 * U**2 / DX
    # ...and the switch removes it
    assert ratio_sum > 100
    assert ratio_max > 100
