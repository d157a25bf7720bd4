"""fix rotsph/gravity's energy output as the dynamics see it (test_gravity checks its value for
given configurations):

* it is the potential of the forces: a free cloud integrated with velocity Verlet conserves
  KE + E_grav, with an error that falls as dt^2 (a wrong energy would leave an O(1) drift);
* `fix_modify energy yes` puts it into thermo `pe`; compute rotsph/gravpe reports it, also when
  read before any run after its definition (it used to crash);
* with `every N` it is the energy of the last evaluation.
"""
import numpy as np
import pytest

import pyrotsph
from test_gravity import write_atoms

G = 6.674e-11


def cloud(tmp_path, n=40, seed=2):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1000.0, 1000.0, (n, 3))
    m = rng.uniform(1e11, 3e11, n)
    h = rng.uniform(80.0, 200.0, n)  # overlapping kernels: the softened part is exercised
    return write_atoms(str(tmp_path / "cloud.data"), x, m, h, box=(-3000.0, 3000.0))


def lammps_on(data, fixargs):
    lmp = pyrotsph.new_lammps()
    for c in ["units si", "atom_style sphere", "atom_modify map array", "boundary m m m",
              f"read_data {data}", f"fix grav all rotsph/gravity {fixargs}", "fix_modify grav energy yes",
              "fix nve all nve", "thermo_style custom step ke pe f_grav", "thermo_modify norm no"]:
        lmp.command(c)
    return lmp


def energy_error(data, fixargs, dt, t_end):
    lmp = lammps_on(data, fixargs)
    lmp.command(f"timestep {dt!r}")
    lmp.command("run 0")
    e0 = lmp.get_thermo("ke") + lmp.get_thermo("pe")
    pe0 = lmp.get_thermo("pe")
    assert pe0 == lmp.extract_fix("grav", 0, 0) and pe0 < 0
    worst = 0.0
    nsteps = int(round(t_end / dt))
    for _ in range(10):
        lmp.command(f"run {nsteps // 10} pre no post no")
        worst = max(worst, abs(lmp.get_thermo("ke") + lmp.get_thermo("pe") - e0))
    ke = lmp.get_thermo("ke")
    lmp.close()
    return worst / abs(pe0), ke / abs(pe0)


@pytest.mark.parametrize("fixargs", ["method direct", "theta 0.5 order 3"])
def test_energy_is_the_potential_of_the_forces(tmp_path, fixargs):
    data = cloud(tmp_path)
    # free-fall time sqrt(R^3 / (G M)) ~ 1.4e3 s: integrate 600 s
    e1, ke = energy_error(data, fixargs, 4.0, 600.0)
    e2, _ = energy_error(data, fixargs, 2.0, 600.0)
    print(f"{fixargs}: max |dE| / |E_grav| {e1:.2e} (dt 4 s), {e2:.2e} (dt 2 s), ratio {e1 / e2:.2f}; KE / |E_grav| {ke:.2f}")
    assert ke > 0.05  # it really fell: a wrong energy would be off by a good part of KE
    if fixargs == "method direct":
        assert e1 / e2 == pytest.approx(4.0, rel=0.15)  # Verlet: dt^2, so E_grav is the forces' potential
        assert e2 < 1e-6
    else:
        assert e2 < 1e-5  # the tree's force is not exactly the gradient of its energy: a floor


def test_compute_gravpe_before_a_run_and_every_n(tmp_path):
    data = cloud(tmp_path, n=20)
    lmp = lammps_on(data, "method direct every 5")
    lmp.command("timestep 5.0")
    lmp.command("run 0")
    lmp.command("compute gpe all rotsph/gravpe grav")
    # read right after its definition, before the next run set it up
    assert lmp.extract_compute("gpe", 0, 0) == lmp.extract_fix("grav", 0, 0)
    pes = []
    for _ in range(10):
        lmp.command("run 1 pre no post no")
        pes.append(lmp.extract_fix("grav", 0, 0))
        assert lmp.extract_compute("gpe", 0, 0) == pes[-1] == lmp.get_thermo("pe")
    lmp.close()
    # evaluations at steps 5 and 10 only (and the set-up): the energy changes there and nowhere else
    changed = [k + 1 for k in range(1, 10) if pes[k] != pes[k - 1]]
    assert changed == [5, 10], changed
