"""One SPH phase in a LAMMPS instance (:class:`SPHRun`), and what every SPH phase shares: the
MPI communicator, the log, the progress bar and the per-atom state that snapshots and
checkpoints keep. Runs SPMD under MPI: every rank executes the same code, rank 0 writes.
"""
from __future__ import annotations

import os

import numpy as np

from .. import budgets
from . import commands
from ..frames import to_inertial
from .lmp import create_atoms, integer, num, path_arg
from ..particles import Particles, write_data
from ..scene import Scene
from .sph_setup import gather, gather_many

#: per-atom quantities kept in snapshots/checkpoints: (name in the state dict, LAMMPS name)
STATE_ARRAYS = (("id", "id"), ("type", "type"), ("x", "x"), ("v", "v"), ("mass", "rmass"),
                ("h", "radius"), ("rho", "d_rho"), ("e", "d_e"), ("S", "d2_S"), ("D", "d_D"),
                ("p", "d_p"))
#: the Weibull flaws' per-atom arrays (fix rotsph/flaws), in checkpoints with the state
FLAW_ARRAYS = ("nflaws", "eps_min", "eps_max", "h_flaw")
CHUNK_STEPS = 50  # each `run` chunk re-does the force set-up: keep chunks long
#: a run sets up again when the largest h has passed SETUP_AT of the cap its last set-up gave
#: (fix rotsph/integrate's vector element 11: hgrow x the largest h then; the integrator holds h
#: at it, the neighbour and ghost reach are set for it). The integrator ends a run at the step
#: where that happens (hstop), and :meth:`SPHRun.advance` goes on after a set-up
SETUP_AT = commands.HSTOP
#: the gravity fix's per-atom cache of the field it holds (fix rotsph/gravity with `reuse`)
GRAVITY_CACHE = "d2_rotsph_gacc_gravity"
#: the neighbour skin over the largest h: 0.2 took 5.8-6.2 s against 0.3's 6.2-7.0 s for the 10k
#: default impact's SPH phase on 2 ranks (0.1: 6.6-6.7 s; 0.8 was 7 % slower than 0.3), and
#: 29.9-32.2 s against 31.0-38.8 s at 50k (docs/performance.md)
SKIN = 0.2


def _comm():
    from mpi4py import MPI

    return MPI.COMM_WORLD


def _log(msg):
    if _comm().rank == 0:
        print(f"[pyrotsph] {msg}", flush=True)


def physics_summary(scene: Scene, phase: str) -> str:
    """What runs in this phase, and what does not (printed to the log)."""
    n = scene.numerics
    on = lambda b: "on" if b else "off"
    frac = n.fracture and n.strength and phase == "fragmentation"
    return (f"{phase}: strength {on(n.strength)}, fracture {on(frac)}, gravity {on(n.gravity)}"
            f"{' (theta %g, order %d)' % (n.theta, n.gravity_order) if n.gravity else ''}, "
            f"correction tensor {on(n.correction)}, AV {on(n.av_alpha or n.av_beta)}, "
            f"Balsara {on(n.balsara)}, artificial stress {on(n.astress > 0)}, "
            f"frame {scene.target.frame}, stabilisation damping {on(phase == 'stabilization')}")


# ---------------------------------------------------------------------------------------------
class SPHRun:
    """One SPH phase in a LAMMPS instance (target type 1, impactor type 2)."""

    def __init__(self, scene: Scene, p: Particles, *, phase: str, workdir: str, box_half: float,
                 time: float = 0.0, step: int = 0, restore: dict | None = None, skin: float | None = None,
                 log_append: bool = False, gravity_held: dict | None = None):
        """box_half [m]: the box is at least [-box_half, box_half]^3 and always holds every
        particle (with a margin), so a run restarted from any saved state has all its atoms.
        The phase's first instance (not log_append) also writes p as <phase>.data.
        time [s], step: where a resumed run continues (the diagnostics' series goes on).
        restore: {LAMMPS per-atom name: values in p's order} set after the atoms are created
        (state that Particles does not carry, e.g. d_D13 of a checkpoint). skin [m]: the neighbour skin
        (default SKIN x max h; a continued run keeps the phase's). log_append: continue the LAMMPS
        log of the phase rather than start it anew. gravity_held: the held gravity field's time,
        atom count and energy (:meth:`gravity_held`) when restore gives its per-atom cache."""
        from .lmp import new_lammps

        self.scene, self.phase = scene, phase
        self.comm = _comm()
        os.makedirs(workdir, exist_ok=True) if self.comm.rank == 0 else None
        self.comm.Barrier()
        self.workdir = workdir
        self.datafile = os.path.join(workdir, f"{phase}.data")
        self.logfile = os.path.join(workdir, f"{phase}.log")
        box = _box(p, box_half)
        if self.comm.rank == 0 and not log_append:  # the state the phase starts from (docs/output.md)
            write_data(self.datafile, p, *box, ntypes=2)
        fresh_log = self.comm.rank == 0 and not log_append
        self.lmp = _Checked(new_lammps(log=self.logfile if fresh_log else None), self.logfile)
        if log_append:
            self.lmp.command(f"log {path_arg(self.logfile, 'log')} append")
        fracture = phase == "fragmentation"
        restored = p.flaws is not None
        self.skin = SKIN * float(np.max(p.h)) if skin is None else float(skin)
        # LAMMPS's own size list needs its size collections; the pair style's list none
        self._collections = commands.size_collections(p.h) if commands.PAIR_LIST == "lammps" else None
        # the atoms through the library, not a data file: every value exact and no text to write
        # and parse after each chunk (on any number of ranks each keeps the atoms of its
        # sub-domain in the given order, as read_data does)
        for c in commands.empty_box(*box, ntypes=2, flaws=restored):
            self.lmp.command(c)
        self._create_atoms(p)
        cmds = commands.after_atoms(self.skin, self._collections)
        cmds += [commands.pair_style(scene, fracture=fracture), commands.material(scene)]
        cmds += commands.gravity(scene, held=gravity_held) + commands.frame(scene)
        if phase == "stabilization":
            cmds += commands.stabilize(scene)
        elif fracture and not restored:
            cmds += commands.flaws(scene)
        cmds += [commands.integrate(scene, target_only_group=fracture), commands.REBUILD_BY_INTEGRATOR,
                 "timestep 1e-6"]
        cmds += commands.thermo()
        if time != 0.0 or step != 0:
            cmds.append(f"reset_timestep {integer(step, 'step')} time {num(time, 'time')}")
        if self.comm.size > 1:
            # equal atom counts per rank: a box that grows with the ejecta would otherwise leave
            # the target on one rank (late in the default impact, 17,419 atoms against 2,684)
            cmds.append(commands.BALANCE)
        for c in cmds:
            self.lmp.command(c)
        self._set_atoms(p, restore or {})  # arrays the pair style and fixes create (d_D13)
        self.need_setup = True
        self._ran = False  # whether this instance has run (its gravity fix then holds a field)
        self._pe_removed = 0.0  # [J] of the particles removed since the gravity fix's last set-up
        self.escaped: list[dict] = []
        self._e0, self._warned = None, False  # first total energy of this run; warned once

    def _create_atoms(self, p: Particles):
        """The particles as atoms (every rank passes all; each keeps those in its sub-domain),
        with h, mass, the SPH state and restored flaws set exactly."""
        n = len(p)
        ids = np.asarray(p.ids if p.ids is not None else np.arange(1, n + 1), dtype=np.int64)
        made = create_atoms(self.lmp._lmp, ids, p.type, p.x, p.v)
        if int(made) != n or int(self.lmp.get_natoms()) != n:  # made: the count over all ranks
            raise LammpsRunError(f"ERROR: create_atoms made {self.lmp.get_natoms()} of {n} atoms "
                                 f"(a particle outside the box?) (log: {self.logfile})")
        values = {"radius": p.h, "rmass": p.m, "d_rho": p.rho, "d_e": p.e, "d2_S": p.S, "d_D": p.D}
        if p.flaws is not None:
            values.update({"i_nflaws": p.flaws["nflaws"], "d_eps_min": p.flaws["eps_min"],
                           "d_eps_max": p.flaws["eps_max"], "d_h_flaw": p.flaws["h_flaw"]})
        self._set_atoms(p, values)

    def _set_atoms(self, p: Particles, values: dict):
        """Per-atom arrays {LAMMPS name: values in p's order} onto this rank's atoms (by ID)."""
        if not values:
            return
        n = len(p)
        ids = np.asarray(p.ids if p.ids is not None else np.arange(1, n + 1), dtype=np.int64)
        nlocal = self.lmp.extract_global("nlocal")
        if nlocal == 0:  # a rank without atoms
            return
        here = np.asarray(self.lmp.numpy.extract_atom("id")[:nlocal], dtype=np.int64)
        order = np.argsort(ids)
        mine = order[np.searchsorted(ids[order], here)]
        for name, v in values.items():
            arr = self.lmp.numpy.extract_atom(name)
            if arr is None:
                raise KeyError(f"no per-atom quantity {name!r} to restore")
            arr[:nlocal] = np.broadcast_to(np.asarray(v), (n,) + arr.shape[1:])[mine]

    @property
    def time(self) -> float:
        return float(self.lmp.get_thermo("time"))

    @property
    def step(self) -> int:
        return int(self.lmp.get_thermo("step"))

    def advance(self, steps=CHUNK_STEPS, until=None):
        """Run up to `steps` steps, ending exactly at time `until` [s] if it comes first."""
        if until is not None:
            self.lmp.command(f"fix_modify integrate tstop {num(until, 'until')}")
        start = self.step
        while True:
            self._run(steps - (self.step - start))
            # the integrator ended the run early where h passed SETUP_AT of the cap (hstop): the
            # rest after a set-up, so the chunks and the restart points stay where they were
            if self.step - start >= steps or not self.fix_vector("integrate", 11):
                break
            if until is not None and until - self.time <= 1e-12 * max(abs(until), float(self.lmp.get_thermo("dt"))):
                break  # (at until: as fix rotsph/integrate's tstop decides)

    def _run(self, steps: int):
        # (the fix's flag too: the step's last half-kick may have taken h back below SETUP_AT)
        if not self.need_setup and (self.fix_vector("integrate", 11)
                                    or self.max_h() > SETUP_AT * self.fix_vector("integrate", 10)):
            self.need_setup = True  # (decided from the state: a resumed run decides the same)
        if self.need_setup and self._collections is not None:
            # each set-up sets hcap anew from the current max h: the collections must reach it
            bounds = commands.size_collections(gather(self.lmp, "radius"))
            if bounds != self._collections:
                self._collections = bounds
                self.lmp.command(commands.collections(bounds))
        # a set-up (forces, neighbour lists, gravity, first time step, hcap) at an instance's
        # first run, after atoms were deleted, or when h nears the cap (SETUP_AT): the phases
        # continue from their saved state at restart points in a new instance
        # (checkpoint.continue_from), so a run resumed there sums its neighbours in the same
        # order as an uninterrupted run, on any number of ranks (bit-identical resumes). A
        # second set-up of the same state would only repeat the first (at 10k, 55 ms: five
        # steps' worth)
        if self.need_setup and self._ran:
            # atoms were deleted (the held field is then evaluated anew) or h neared the cap
            for c in commands.gravity_keep(self.scene):
                self.lmp.command(c)
        self.lmp.command(f"run {integer(steps)} pre {'yes' if self.need_setup else 'no'} post no")
        if self.need_setup:
            self._pe_removed = 0.0  # the set-up evaluated the gravity of the particles left
        self.need_setup = False
        self._ran = True

    def max_h(self) -> float:
        """The largest h [m] of all atoms."""
        from mpi4py import MPI

        n = self.lmp.extract_global("nlocal")
        local = float(np.max(self.lmp.numpy.extract_atom("radius")[:n])) if n else 0.0
        return float(self.comm.allreduce(local, op=MPI.MAX))

    def state(self, inertial=True, root: int | None = None) -> dict | None:
        """The state of all atoms (STATE_ARRAYS, ordered by ID) on every rank, or with `root` on
        that rank only (None elsewhere). The flaws, which the phase does not change, are not in
        it (:meth:`restart_arrays` has them): at 100k they would add 2.8 MB per rank to every
        chunk's end."""
        names = dict(STATE_ARRAYS)
        rotating = inertial and self.scene.target.frame == "corotating"
        t = self.time if rotating else None
        got = gather_many(self.lmp, list(names.values()), root=root)
        if got is None:
            return None
        out = {k: got[n] for k, n in names.items()}
        if rotating:
            out["x"], out["v"] = to_inertial(out["x"], out["v"], self.scene.omega, t)
        return out

    def restart_arrays(self, root: int | None = None) -> dict | None:
        """What a continued run needs besides the state: the flaws, D^(1/3) (exact damage; D =
        D13^3 is not invertible) and the gravity fix's per-atom cache (the field it holds), where
        they exist. With `root`, on that rank only (None elsewhere)."""
        names = {}
        if self.lmp.numpy.extract_atom("i_nflaws") is not None:
            names.update({k: ("i_" if k == "nflaws" else "d_") + k for k in FLAW_ARRAYS})
        if self.lmp.numpy.extract_atom("d_D13") is not None:
            names["D13"] = "d_D13"
        if self.gravity_held() is not None:
            names["gacc"] = GRAVITY_CACHE
        got = gather_many(self.lmp, list(names.values()), root=root) if names else {}
        if got is None or (root is not None and self.comm.rank != root):
            return None
        return {k: got[n] for k, n in names.items()}

    def gravity_held(self) -> dict | None:
        """The held gravity field's evaluation time [s], group atom count and potential energy
        [J] (None without a held field)."""
        n = self.scene.numerics
        if not (n.gravity and n.gravity_reuse > 0) or self.lmp.numpy.extract_atom(GRAVITY_CACHE) is None:
            return None
        count = self.fix_vector("gravity", 8)
        if count < 0:
            return None
        return {"time": self.fix_vector("gravity", 7), "count": int(count), "energy": self.fix_scalar("gravity")}

    def fix_scalar(self, fix_id: str) -> float:
        return float(self.lmp.extract_fix(fix_id, 0, 0))

    def fix_vector(self, fix_id: str, i: int) -> float:
        return float(self.lmp.extract_fix(fix_id, 0, 1, i))

    def diagnostics(self, st: dict | None, wall: float) -> dict | None:
        """One diagnostics row (docs/output.md): the live particles' totals, what the particles
        removed far away carried at removal, and live + removed (budgets.totals). Warns once in
        the log when the total energy has moved by more than budgets.WARN_THRESHOLD of its first
        value in this run. None where st is None (a rank without the state: :meth:`state`'s
        root). Every rank calls it: the h clamps' count (fix rotsph/integrate's vector element
        6) is a sum over the ranks."""
        t, step, dt = self.time, self.step, float(self.lmp.get_thermo("dt"))
        clamped = self.fix_vector("integrate", 5)
        if st is None:
            return None
        m, v, x = st["mass"], st["v"], st["x"]
        # the fix's energy is that of its last evaluation: less what particles removed since took
        pe = self.fix_scalar("gravity") - self._pe_removed if self.scene.numerics.gravity else 0.0
        D = st["D"]
        row = {"time": t, "step": step, "dt": dt,
               "kinetic_energy": budgets.kinetic_energy(m, v),
               "internal_energy": float(np.sum(m * st["e"])), "potential_energy": pe,
               "momentum": budgets.momentum(m, v), "angular_momentum": budgets.angular_momentum(m, x, v),
               "damaged_mass": float(np.sum(m * D)), "fully_damaged_mass": float(np.sum(m[D >= 0.999])),
               "escaped_mass": float(sum(e["mass"].sum() for e in self.escaped)),
               "natoms": len(m), "wall_time": wall,
               # h values the integrator held at the neighbour reach's cap (h_cap = hgrow max h
               # at the chunk's start) since this LAMMPS instance began: 0 unless h outgrew it
               "h_clamped": clamped}
        row.update(budgets.totals(row, budgets.removed_totals(self.escaped)))
        row["momentum_scale"] = float(np.sum(m * np.linalg.norm(v, axis=1))) + sum(
            float(np.sum(e["mass"] * np.linalg.norm(e["v"], axis=1))) for e in self.escaped)
        row["angular_momentum_scale"] = float(np.sum(m * np.linalg.norm(np.cross(x, v), axis=1))) + sum(
            float(np.sum(e["mass"] * np.linalg.norm(np.cross(e["x"], e["v"]), axis=1))) for e in self.escaped)
        if self._e0 is None:
            self._e0 = row["total_energy"]
        rel = (row["total_energy"] - self._e0) / abs(self._e0) if self._e0 else 0.0
        if abs(rel) > budgets.WARN_THRESHOLD and not self._warned:
            self._warned = True
            _log(f"WARNING: {self.phase}: total energy (live + removed) {rel:+.1%} from its first value "
                 f"at t = {row['time']:.3g} s (threshold {budgets.WARN_THRESHOLD:.0%}); "
                 f"numerics.energy = {self.scene.numerics.energy!r}")
        return row

    def remove_far(self, st: dict | None, radius: float, root: int | None = None) -> int:
        """Record and delete particles farther than radius [m] from the target's centre of mass
        (they are ballistic ejecta; keeping them would blow up the neighbour bins). The record
        keeps their state and, as ``pe`` [J], the potential energy that leaves the live total
        with them (budgets.removal_potential, a direct sum): the diagnostics' live potential
        energy is the gravity fix's last one less theirs until the next set-up evaluates the
        field of the particles left (the phases continue in a new instance after every chunk).
        They are also taken out of st, in place and one array at a time: st is then the state a
        new gather would give (delete_atoms changes nothing else), without two at once. With
        `root`, st is on that rank only (None elsewhere, :meth:`state`): it decides, records and
        takes them out of st, and every rank deletes the atoms of the IDs it sends. Returns how
        many were removed (on every rank)."""
        ids, t = None, self.time
        if st is not None:
            ids = self._take_far(st, radius, t)
        if root is not None:
            ids = self.comm.bcast(ids, root=root)
        if ids is None or len(ids) == 0:
            return 0
        # group by an ID list in chunks (commands stay short), then delete between runs
        for k in range(0, len(ids), 200):
            self.lmp.command("group far id " + " ".join(integer(i) for i in ids[k:k + 200]))
        self.lmp.command("delete_atoms group far compress no")
        self.lmp.command("group far delete")
        self.need_setup = True  # forces and lists of the particles left
        return len(ids)

    def _take_far(self, st: dict, radius: float, t: float) -> np.ndarray:
        """remove_far's record of the particles beyond radius [m] at time t [s], taken out of st;
        their IDs."""
        tgt = st["type"] == 1
        m = st["mass"]
        com = (m[tgt, None] * st["x"][tgt]).sum(0) / m[tgt].sum()
        far = np.linalg.norm(st["x"] - com, axis=1) > radius
        if not far.any():
            return st["id"][:0]
        rec = {k: st[k][far] for k in st}
        rec["time"] = np.full(int(far.sum()), t)
        rec["pe"] = (budgets.removal_potential(st["x"][far], m[far], st["x"][~far], m[~far], soft=st["h"][far])
                     if self.scene.numerics.gravity else np.zeros(int(far.sum())))
        self.escaped.append(rec)
        self._pe_removed += float(rec["pe"].sum())
        for k in st:
            st[k] = st[k][~far]
        return rec["id"]

    def close(self):
        self.lmp.close()


class LammpsRunError(RuntimeError):
    """LAMMPS stopped a run with an error; the message names the log file of the phase."""


class _Checked:
    """A LAMMPS instance whose failing commands raise :class:`LammpsRunError` (message + log)."""

    def __init__(self, lmp, logfile):
        self._lmp, self._logfile = lmp, logfile

    def command(self, cmd):
        try:
            self._lmp.command(cmd)
        except UnicodeDecodeError as e:  # LAMMPS echoed bytes of a binary/corrupt file
            raise LammpsRunError(f"ERROR: {cmd.split()[0]} failed with a message that is not text "
                                 f"(a corrupt input file?): {cmd[:200]} (log: {self._logfile})") from e
        except Exception as e:  # the lammps module raises plain Exception
            msg = " ".join(str(e).split("\n")[0].split())
            raise LammpsRunError(f"{msg} (log: {self._logfile})") from e

    def __getattr__(self, name):
        return getattr(self._lmp, name)


def _box(p: Particles, half: float):
    """Box corners [m]: [-half, half]^3, widened where particles come within 2 h of its faces
    (to their extent plus 10 % and 2 h), so that far ejecta of a saved state are inside."""
    x = np.asarray(p.x, float)
    pad = 2.0 * float(np.max(p.h))
    lo, hi = x.min(0) - pad, x.max(0) + pad
    wide = 0.1 * (hi - lo)
    lo = np.where(lo < -half, lo - wide, -half)
    hi = np.where(hi > half, hi + wide, half)
    return [float(a) for a in lo], [float(b) for b in hi]


def _progress(total, desc, enabled):
    class _Null:
        def update(self, *a): pass
        def set_postfix(self, **k): pass
        def close(self): pass

    if not enabled or _comm().rank != 0:
        return _Null()
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit="s(sim)", bar_format="{l_bar}{bar}| {n:.3g}/{total:.3g} s "
                "[{elapsed}<{remaining}{postfix}]")


def _from_state(st: dict, keep_ids=False) -> Particles:
    flaws = {k: st[k] for k in FLAW_ARRAYS} if "nflaws" in st else None
    return Particles(x=st["x"], m=st["mass"], h=st["h"], rho=st["rho"], v=st["v"], e=st["e"],
                     S=st["S"], D=st["D"], type=st["type"], ids=st["id"] if keep_ids else None,
                     flaws=flaws if keep_ids else None)
