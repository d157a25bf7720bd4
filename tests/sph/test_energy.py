"""Validation: the compatibly-differenced energy scheme (pair_style rotsph/solid energy compatible,
fix rotsph/integrate scheme leapfrog) conserves the total energy sum m (e + v^2/2) of an isolated
system to round-off (Owen 2014): each pair's work in a kick is handed to the pair's internal
energies. The standard scheme (de/dt = -p div v / rho with the corrected div v, plus AV heating)
does not: its drift is printed beside it and must be larger.

Set-up: a periodic box of ideal gas (gamma 1.4, rho 1, p 1, c = 1.18) on a jittered cubic
lattice (10^3 particles) with a long-wavelength velocity field of Mach ~0.5: a compressive mode
that steepens into shocks plus a solenoidal one; 300 adaptive steps, about 8 sound crossings of
the box. The artificial viscosity (defaults alpha 1.5, beta 3) turns most of the kinetic energy
into heat within the run, so the energy exchange that the schemes must account for is large.
The same for an elastic solid (`linear` material with a shear modulus), where the pair forces
carry the deviatoric stress and e also stores the strain energy.
"""
import numpy as np
import pytest

import pyrotsph
from pyrotsph.particles import Particles, cubic_lattice
from pyrotsph.engine.sph_setup import gather, setup_sph

NSIDE, DX, NSTEPS = 10, 0.1, 300
GAS = ("idealgas", {"gamma": 1.4})
SOLID = ("linear", {"rho0": 1.0, "c0": 1.2, "shear": 0.5})


def _particles():
    rng = np.random.default_rng(20240611)
    L = NSIDE * DX
    x = cubic_lattice([0, 0, 0], [L] * 3, DX) + rng.uniform(-0.1, 0.1, (NSIDE**3, 3)) * DX
    k = 2.0 * np.pi / L
    v = np.zeros_like(x)
    v[:, 0] = 0.6 * np.sin(k * x[:, 0]) + 0.3 * np.sin(k * x[:, 1])
    v[:, 1] = 0.3 * np.sin(k * x[:, 2])
    v[:, 2] = 0.3 * np.sin(k * x[:, 0])
    return Particles(x=x % L, m=DX**3, h=1.3 * DX, rho=1.0, e=2.5, v=v), L


def _run(energy, material, scheme="leapfrog"):
    p, L = _particles()
    lmp = pyrotsph.new_lammps()
    setup_sph(lmp, p, [0, 0, 0], [L] * 3, periodic=(True, True, True),
              pair={"strength": material is SOLID, "energy": energy, "hgrow": 1.5},
              materials={1: material}, integrate={"scheme": scheme},
              skin=0.5 * p.h.max())
    m = p.m

    def total():
        v = gather(lmp, "v")
        return np.sum(m * gather(lmp, "d_e")) + 0.5 * np.sum(m[:, None] * v * v)

    lmp.command("run 0")
    e0 = total()
    ek0 = 0.5 * np.sum(m[:, None] * gather(lmp, "v") ** 2)
    worst = 0.0
    for _ in range(NSTEPS // 50):
        lmp.command("run 50 pre no post no")
        worst = max(worst, abs(total() / e0 - 1.0))
    ek = 0.5 * np.sum(m[:, None] * gather(lmp, "v") ** 2)
    steps = lmp.extract_global("ntimestep")
    lmp.close()
    return worst, ek / ek0, steps


@pytest.fixture(scope="module", params=["gas", "solid"])
def drifts(request):
    mat = GAS if request.param == "gas" else SOLID
    return request.param, {"compatible": _run("compatible", mat), "standard": _run("standard", mat)}


def test_compatible_energy_conserved(drifts):
    what, d = drifts
    worst, ek_ratio, steps = d["compatible"]
    print(f"\n{what}: max relative energy drift over {steps} steps: compatible {worst:.2e}, "
          f"standard {d['standard'][0]:.2e}; kinetic energy left {ek_ratio:.3f} of the initial")
    assert steps >= 200
    # not a trivial run: most of the kinetic energy went into internal energy
    assert ek_ratio < 0.5
    assert worst < 1e-10


def test_standard_energy_drifts_more(drifts):
    what, d = drifts
    assert d["standard"][0] > 10 * max(d["compatible"][0], 1e-16)
