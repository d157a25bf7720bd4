"""Scene -> LAMMPS commands, in one place. Every value passes through the checked formatters of
:mod:`pyrotsph.engine.lmp` (numbers from floats, words from identifiers, paths from a safe alphabet),
so nothing unchecked reaches LAMMPS (which has a ``shell`` command).

Atom types: 1 = target, 2 = impactor. Groups: ``target``, ``impactor``.
"""
from __future__ import annotations

from .lmp import integer, num, path_arg, word
from ..particles import FLAWS_FIX, FLAWS_SECTION, STATE_FIX, STATE_SECTION
from ..scene import MATERIAL_KEYS, Scene


# spatial decomposition by atom counts (a cheap start-of-run balance: each chunk is a new run)
BALANCE = "balance 1.02 shift xyz 20 1.01"
# pair_style rotsph/solid list: "own", the pair style's own pair list (pair_list.h: LAMMPS keeps
# none, and the neighbour settings need no size collections); "lammps", LAMMPS's size list with
# `neighbor multi` collections (the same pairs in another order: kept to compare against)
PAIR_LIST = "own"
# pair_style rotsph/solid hgrow: its neighbour list serves h up to HGROW * max(h at run start)
# (hcap); the ghost cutoff is 2 hcap + skin. fix rotsph/integrate hstop: a run ends after the
# step at which the largest h passed HSTOP hcap, and the next one sets up anew (SPHRun.advance),
# so h never meets the cap and the ghosts reach little beyond the pairs
HGROW = 1.15
HSTOP = 0.95


def _preamble(boundary: str, impact: bool, flaws: bool) -> list[str]:
    """Units, atom style and the SPH state arrays (and restored flaws'), before any atom."""
    if not (isinstance(boundary, str) and len(boundary.split()) == 3
            and all(b in ("p", "f", "m", "s") for b in boundary.split())):
        raise ValueError(f"boundary: expected three of p, f, s, m, got {boundary!r}")
    return (["units si", "atom_style sphere", "atom_modify map array" + (" sort 0 0.0" if impact else ""),
             "newton off", f"boundary {boundary}", "comm_modify vel yes", STATE_FIX]
            + ([FLAWS_FIX] if flaws else []))


def setup(datafile: str, skin: float, flaws: bool = False, boundary: str = "m m m",
          impact: bool = True, h_collections: list[float] | None = None) -> list[str]:
    """Box, atom style and the particles (with their SPH state, and restored flaws) from a data file.

    boundary: three of p, f, m (checked). impact: the target/impactor groups, and no spatial
    sorting (far ejecta would make too many sort bins). h_collections: upper bounds of 2h [m]
    (:func:`size_collections`) for ``neighbor multi``; None: one bin grid for all (``bin``)."""
    read = f"read_data {path_arg(datafile, 'datafile')} fix ROTSPH_STATE NULL {STATE_SECTION}"
    if flaws:
        read += f" fix ROTSPH_FLAWS NULL {FLAWS_SECTION}"
    pre = _preamble(boundary, impact, flaws) + [read]
    return pre + (after_atoms(skin, h_collections) if impact else neighbors(skin, h_collections))


def empty_box(lo, hi, ntypes: int = 2, flaws: bool = False) -> list[str]:
    """An impact phase's box [m] (boundaries m m m) and atom style, as :func:`setup` makes them,
    but empty: SPHRun creates the atoms through the library (no data file between chunks)."""
    bounds = " ".join(f"{num(a, 'box')} {num(b, 'box')}" for a, b in zip(lo, hi))
    return (_preamble("m m m", True, flaws)
            + [f"region rotsph_box block {bounds}", f"create_box {integer(ntypes, 'ntypes')} rotsph_box"])


def after_atoms(skin: float, h_collections: list[float] | None = None) -> list[str]:
    """After the atoms of an impact phase: the target/impactor groups and the neighbour settings."""
    return ["group target type 1", "group impactor type 2"] + neighbors(skin, h_collections)


def size_collections(h, hgrow: float = HGROW, ratio: float = 1.5, most: int = 6) -> list[float]:
    """Upper bounds of 2h [m] for LAMMPS's ``neighbor multi`` size collections.

    With one bin grid, every particle searches the reach of the largest h in the run (2 hgrow
    max h + skin: 2,455 m late in the default impact, where 99 % of the particles need 890 m),
    21x the volume it needs. Collections bin each h class on a grid of its own. The first bound
    takes in 99 % of the particles with 10 % room to grow; the next ones grow by `ratio`; the
    last is 2 hcap (the integrator caps h at hcap = hgrow max h), so every particle has one."""
    import numpy as np

    h = np.asarray(h, dtype=float)
    top = 2.0 * hgrow * float(h.max()) * (1.0 + 1e-9)
    bounds = [2.0 * 1.1 * float(np.quantile(h, 0.99))]
    while bounds[-1] * ratio < top and len(bounds) < most - 1:
        bounds.append(bounds[-1] * ratio)
    return [b for b in bounds if b < top] + [top]


def neighbors(skin: float, h_collections: list[float] | None = None) -> list[str]:
    """The SPH neighbour settings: rebuilt whenever needed (LAMMPS's check; with fix
    rotsph/integrate, :data:`REBUILD_BY_INTEGRATOR` hands the decision to the fix); ``multi``
    size collections when bounds are given."""
    if not h_collections:
        return [f"neighbor {num(skin, 'skin')} bin", "neigh_modify every 1 delay 0 check yes"]
    return [f"neighbor {num(skin, 'skin')} multi", "neigh_modify every 1 delay 0 check yes",
            collections(h_collections)]


#: after fix rotsph/integrate: the fix decides every rebuild (displacement relative to the
#: neighbours and h growth, reneighbor.h); LAMMPS's own check, on absolute displacement, would
#: rebuild every particle's list whenever one fast ejectum crosses half the skin
REBUILD_BY_INTEGRATOR = "neigh_modify every 1000000000 delay 0 check no"


def collections(h_collections: list[float]) -> str:
    """``neigh_modify collection/interval``: the bounds of 2h [m] of :func:`size_collections`."""
    bounds = " ".join(num(b, "h collection") for b in h_collections)
    return f"neigh_modify collection/interval {integer(len(h_collections), 'collections')} {bounds}"


def material(scene: Scene) -> str:
    m = scene.material
    words = [word(m.preset, "material.preset")]
    for k, v in sorted(m.overrides.items()):
        if k not in MATERIAL_KEYS:  # validated already; belt and braces
            raise ValueError(f"material.{k}: unknown material constant")
        words += [word(k, "material key"), num(v, f"material.{k}")]
    return "pair_coeff * * " + " ".join(words)


def pair_style(scene: Scene, *, fracture: bool) -> str:
    n = scene.numerics
    w = ["pair_style rotsph/solid"]
    if n.av_alpha == 0 and n.av_beta == 0:
        w.append("av off")
    else:
        w += ["av", num(n.av_alpha, "numerics.av_alpha"), num(n.av_beta, "numerics.av_beta")]
    w += ["balsara", "yes" if n.balsara else "no"]
    w += ["astress", num(n.astress, "numerics.astress"), "4"] if n.astress > 0 else ["astress off"]
    w += ["correction", "yes" if n.correction else "no", "strength", "yes" if n.strength else "no"]
    w += ["hgrow", num(HGROW, "hgrow"), "list", word(PAIR_LIST, "pair list")]
    w += ["fracture", "yes" if (fracture and n.fracture) else "no"]
    w += ["energy", word(n.energy, "numerics.energy")]
    w += ["shear_pairs", word(n.shear_pairs, "numerics.shear_pairs"), "damage_h", word(n.damage_h, "numerics.damage_h"),
          "correction_fallback", word(n.correction_fallback, "numerics.correction_fallback"),
          "evolve_h", "yes" if n.evolve_h else "no", "hooke_rotation", "yes" if n.hooke_rotation else "no"]
    return " ".join(w)


def integrate(scene: Scene, *, target_only_group: bool) -> str:
    n = scene.numerics
    w = ["fix integrate all rotsph/integrate", "scheme", word(n.scheme, "numerics.scheme"),
         "courant", num(n.courant, "numerics.courant"), "cd", num(n.cd, "numerics.cd"),
         "scale rho", num(n.scale_rho, "numerics.scale_rho"), "scale e", num(n.scale_e, "numerics.scale_e"),
         "scale S", num(n.scale_S, "numerics.scale_S"), "scale D", num(n.scale_D, "numerics.scale_D")]
    if target_only_group and n.cd_target_only:
        w += ["cd_group", "target"]
    if n.cd_stress != "full":
        w += ["cd_stress", word(n.cd_stress, "numerics.cd_stress")]
    if n.courant_divergence > 0:
        w += ["divergence", num(n.courant_divergence, "numerics.courant_divergence")]
    w += ["accel", num(n.accel, "numerics.accel")] if n.accel > 0 else ["accel", "off"]
    w += ["hstop", num(HSTOP, "hstop")]
    return " ".join(w)


def gravity(scene: Scene, *, soften: str = "sph", held: dict | None = None) -> list[str]:
    """held: {"time" [s], "count", "energy" [J]} of the field that the per-atom cache holds when a
    run continues in a new instance (its first set-up then evaluates only when the field is due)."""
    n = scene.numerics
    if not n.gravity:
        return []
    w = ["fix gravity all rotsph/gravity", "theta", num(n.theta, "numerics.theta"),
         "order", integer(n.gravity_order, "numerics.gravity_order"), "soften", word(soften, "soften")]
    if n.gravity_reuse > 0:
        w += ["reuse", num(n.gravity_reuse, "numerics.gravity_reuse")]
        if held is not None:
            w += ["held", num(held["time"], "held time"), integer(held["count"], "held count"),
                  num(held["energy"], "held energy")]
    return [" ".join(w)]


def gravity_keep(scene: Scene) -> list[str]:
    """Before a set-up of an instance that has run and whose atoms nothing changed but its own
    steps and deletions: its held field stays (re-evaluated if due or if atoms were deleted)."""
    n = scene.numerics
    return ["fix_modify gravity keep"] if n.gravity and n.gravity_reuse > 0 else []


def frame(scene: Scene) -> list[str]:
    if scene.target.frame != "corotating":
        return []
    wx, wy, wz = scene.omega
    return [f"fix frame all rotsph/frame omega {num(wx)} {num(wy)} {num(wz)} origin 0 0 0"]


def stabilize(scene: Scene, start: float = 0.0) -> list[str]:
    """start [s]: the time the stabilisation began (a resumed phase keeps the damping schedule)."""
    s = scene.stabilization
    wx, wy, wz = (0.0, 0.0, 0.0) if scene.target.frame == "corotating" else scene.omega
    return [f"fix stabilize target rotsph/stabilize omega {num(wx)} {num(wy)} {num(wz)} "
            f"delta {num(s.delta, 'stabilization.delta')} time {num(s.time, 'stabilization.time')} "
            f"start {num(start, 'start')}"]


def flaws(scene: Scene) -> list[str]:
    """Weibull flaws, one brittle body per group (target, impactor)."""
    if not (scene.numerics.fracture and scene.numerics.strength):
        return []
    seed = scene.numerics.seed
    out = [f"fix flaws_target target rotsph/flaws seed {integer(seed, 'numerics.seed')}"]
    if scene.impactor is not None:
        out.append(f"fix flaws_impactor impactor rotsph/flaws seed {integer(seed + 1, 'numerics.seed')}")
    return out


def thermo() -> list[str]:
    return ["thermo_style custom step time dt atoms", "thermo_modify norm no lost ignore", "thermo 1000000"]


# ---------------------------------------------------------------------------------------------
# granular reaccumulation (pyrotsph.phases.granular): soft-sphere contacts of LAMMPS's GRANULAR package
def granular_setup(datafile: str) -> list[str]:
    """Spheres from a write_nbody_data file, shrink-wrapped box; pair granular needs the ghost
    velocities (comm_modify vel yes). newton on: with newton off a contact across two ranks is
    computed on both with two contact histories, and 2 ranks drifted from 1 rank by 4e-3 in
    velocity within half a free-fall time of a 120-sphere collapse (newton on: 4e-12)."""
    return (["units si", "atom_style sphere", "atom_modify map array sort 0 0.0", "boundary s s s",
             "newton on", "comm_modify vel yes", f"read_data {path_arg(datafile, 'datafile')}", "group gr_live union all", "fix GR_FLAG all property/atom i_nb_escape", "neigh_modify every 1 delay 0 check yes"])


def granular_restart(restart: str) -> list[str]:
    """What :func:`granular_setup` sets, from a LAMMPS restart file of a granular run (atoms,
    groups, box, newton and the contact histories of pair granular; the escape flag's fix is
    defined again with its ID to take its values back)."""
    return ["atom_modify map array sort 0 0.0", f"read_restart {path_arg(restart, 'restart')}", "comm_modify vel yes",
            "fix GR_FLAG all property/atom i_nb_escape", "neigh_modify every 1 delay 0 check yes"]


def granular_pair(*, youngs_modulus: float, poisson_ratio: float, restitution: float, friction: float,
                  rolling_stiffness: float, rolling_friction: float, twisting: bool, cohesion: float = 0.0,
                  viscoelastic: float | None = None) -> list[str]:
    """pair_style granular: Hertz with material constants (E [Pa], nu), damping from the normal
    restitution coefficient, Mindlin tangential spring (stiffness from E, nu; damping ratio 1) with
    Coulomb friction mu_s, rolling spring-dashpot-slider (k_roll [N/m], no damping, mu_roll),
    optional twisting marshall. No limit_damping: with it the damping's pull at the end of a
    contact is cut and e = 0.5 rebounds with 0.55; without, Hertz + coeff_restitution gives the set e.

    cohesion > 0 (surface energy gamma [J/m^2]): the JKR normal model (pull-off force 3 pi gamma
    R_eff) with ``damping viscoelastic`` (LAMMPS refuses coeff_restitution and tsuji with
    cohesive models): F_damp = -viscoelastic m_eff a v_n, the coefficient [1/(m s)] from
    :func:`pyrotsph.phases.granular.viscoelastic_coefficient`."""
    if cohesion > 0:
        if viscoelastic is None:
            raise ValueError("granular.viscoelastic: the damping coefficient is needed with cohesion")
        w = ["pair_coeff * * jkr", num(youngs_modulus, "granular.youngs_modulus"), num(viscoelastic, "granular.viscoelastic"),
             num(poisson_ratio, "granular.poisson_ratio"), num(cohesion, "granular.cohesion"), "damping viscoelastic"]
    else:
        w = ["pair_coeff * * hertz/material", num(youngs_modulus, "granular.youngs_modulus"),
             num(restitution, "granular.restitution"), num(poisson_ratio, "granular.poisson_ratio"),
             "damping coeff_restitution"]
    w += ["tangential mindlin NULL 1.0", num(friction, "granular.friction")]
    if rolling_friction > 0:
        w += ["rolling sds", num(rolling_stiffness, "granular.rolling_stiffness"), "0.0",
              num(rolling_friction, "granular.rolling_friction")]
    if twisting:
        w += ["twisting marshall"]
    return ["pair_style granular", " ".join(w)]


def granular_merge(*, G: float, f_v: float, f_w: float, overlap: str) -> list[str]:
    """Merging in granular mode: fix rotsph/merge with ``bounce no`` (colliding pairs that fail the
    escape-speed (f_v) and spin (f_w) tests at the start of their contact are left to pair granular,
    no hard-sphere bounce) and ``search swept`` (its memory of contacts is the same on every rank);
    absorbed spheres go to group gr_dead, which the neighbour lists exclude (the fix rebuilds them
    after a merger), so no contact force acts on them before they are deleted between runs."""
    return [f"fix gr_merge gr_live rotsph/merge G {num(G, 'G')} fv {num(f_v, 'merge.f_v')} "
            f"fw {num(f_w, 'merge.f_w')} overlap {word(overlap, 'merge.overlap')} bounce no search swept dead gr_dead",
            "neigh_modify exclude group gr_dead all"]


def granular_dynamics(*, G: float, gravity: str | None, theta: float = 0.5, order: int = 2,
                      reuse: float = 0.0) -> list[str]:
    """fix nve/sphere on the live spheres and fix rotsph/gravity with homogeneous-sphere softening
    (gravity "tree", "direct" or None; reuse [s]: the field held between evaluations, 0 = every
    step); the gravity energy is the fix's scalar (of its last evaluation)."""
    out = ["fix gr_int gr_live nve/sphere"]
    if gravity is not None:
        kw = "method direct" if gravity == "direct" else f"theta {num(theta, 'theta')} order {integer(order, 'order')}"
        if reuse > 0:  # held, and extrapolated linearly in time (a held field spins a turning body up)
            kw += f" reuse {num(reuse, 'reaccumulation.granular.gravity_reuse')} extrapolate yes"
        out.append(f"fix gr_grav gr_live rotsph/gravity soften sphere G {num(G, 'G')} {kw}")
    return out


# --- the N-body (reaccumulation) phase: pyrotsph.phases.nbody.run_reaccumulation --------------------
def nbody_setup(datafile: str, *, tiled: bool) -> list[str]:
    """Spheres (atom_style sphere) from a data file, shrink-wrapped box, the live group and the
    per-atom escape flag. tiled: comm_style tiled (for the rcb balance on 2+ ranks)."""
    return (["units si", "atom_style sphere", "atom_modify map array sort 0 0.0", "boundary s s s", "newton off"]
            + (["comm_style tiled"] if tiled else [])
            + [f"read_data {path_arg(datafile, 'datafile')}", "group nb_live union all",
               "fix NB_FLAG all property/atom i_nb_escape", "variable nb_esc atom i_nb_escape>0"])


def nbody_physics(*, G: float, gravity, theta: float, order: int, merge: dict, search: str,
                  growth: float, absorbed: float = 0.0) -> list[str]:
    """Integrator, gravity (tree/direct/None), fix rotsph/merge and, for the list search, the
    pair style that sizes the neighbour reach. merge: f_v, f_w, normal, tangential, overlap, cascade.
    absorbed: the absorbed-mass counter's start value [kg] (a resumed run)."""
    out = []
    if search == "list":
        out += [f"pair_style rotsph/spheres growth {num(growth, 'growth')}", "pair_coeff * *"]
    out += ["neigh_modify every 1 delay 0 check yes", "fix nb_int nb_live nve/sphere"]
    if gravity is not None:
        gkw = "method direct" if gravity == "direct" else f"theta {num(theta, 'theta')} order {integer(order, 'order')}"
        out.append(f"fix nb_grav nb_live rotsph/gravity soften sphere G {num(G, 'G')} {gkw}")
    mk = [f"G {num(G, 'G')}", f"fv {num(merge.get('f_v', 1.0), 'merge.f_v')}",
          f"fw {num(merge.get('f_w', 1.0), 'merge.f_w')}", f"normal {num(merge.get('normal', 0.5), 'merge.normal')}",
          f"tangential {num(merge.get('tangential', 1.0), 'merge.tangential')}",
          f"overlap {word(merge.get('overlap', 'pass'), 'merge.overlap')}", f"search {word(search, 'search')}",
          "dead nb_dead"] + ([f"absorbed {num(absorbed, 'absorbed')}"] if absorbed else []) \
        + ([f"cascade {integer(merge['cascade'], 'merge.cascade')}"] if "cascade" in merge else [])
    out += [f"fix nb_merge nb_live rotsph/merge {' '.join(mk)}",
            "thermo_style custom step atoms f_nb_merge[1] f_nb_merge[2] f_nb_merge[8]", "thermo 0"]
    return out


def nbody_neighbors(skin: float, *, nsq: bool, binsize: float | None = None, one: int = 2000) -> list[str]:
    """Neighbour settings of one chunk (list search: the reach; swept search: ghosts only)."""
    out = [f"neighbor {num(skin, 'skin')} {'nsq' if nsq else 'bin'}"]
    if binsize is not None and not nsq:
        out.append(f"neigh_modify binsize {num(binsize, 'binsize')}")
    out.append(f"neigh_modify one {integer(one, 'one')} page {integer(max(100000, 10 * one), 'page')}")
    return out


def nbody_chunk(dt: float, steps: int, *, balance: bool) -> list[str]:
    """One chunk of the N-body phase: time step, optional rcb balance, the run."""
    return ([f"timestep {num(dt, 'dt')}"] + (["balance 1.0 rcb"] if balance else [])
            + [f"run {integer(steps, 'steps')}"])


def nbody_delete(group: str) -> list[str]:
    return [f"delete_atoms group {word(group, 'group')} compress no"]


def nbody_flagged() -> tuple[list[str], list[str]]:
    """Commands around the deletion of flagged (escaping) spheres: before, after."""
    return (["group nb_gone variable nb_esc"], ["delete_atoms group nb_gone compress no", "group nb_gone delete"])


def reset_step(step: int) -> str:
    return f"reset_timestep {integer(step, 'step')}"
