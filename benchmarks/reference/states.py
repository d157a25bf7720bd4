"""SPH states of either code as one dict, and the hand-off observables compared phase by phase
(docs/reference.md). Pure functions on numpy arrays, SI units; no LAMMPS, no OpenSPH.

A state: ``x`` (N,3) [m], ``v`` (N,3) [m/s], ``m`` [kg], ``rho`` [kg/m^3], ``u`` specific internal
energy [J/kg], ``damage`` D in [0,1], ``body`` 0 = target, 1 = impactor, ``time`` [s] (of the SPH
run; both codes start the impactor a few smoothing lengths from contact).

    st = load_state("runs/reference/.../fragmentation.h5")       # pyrotsph, last snapshot
    st = load_state("runs/reference/.../sph_handoff.csv")        # OpenSPH (tools/opensph)
    st = load_state("shared/reference/opensph_default10k_still_sph10s.npz")
    row = handoff_observables(st, target_radius=5e3, impact_speed=5e3)
"""
from __future__ import annotations

import os

import numpy as np

G = 6.674e-11  # [m^3 kg^-1 s^-2], the value both codes use
#: speeds relative to the centre of mass in units of v_esc at which the mass above is reported
SPEED_LEVELS = (0.5, 1.0, 2.0, 5.0)
#: the grid of the cumulative curve M(> s) / M [units of v_esc]
CURVE_Q = np.geomspace(0.05, 1000.0, 121)


def _read_csv(path):
    with open(path) as f:
        names = [c.strip() for c in f.readline().strip().split(",")]
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {n: data[:, i] for i, n in enumerate(names)}


def load_state(path, index: int = -1) -> dict:
    """An SPH state from pyrotsph's fragmentation.h5 (snapshot ``index``), OpenSPH's
    sph_handoff.csv or an npz with the keys of shared/reference (x, v, m, rho, u, damage, flag)."""
    path = os.fspath(path)
    if path.endswith(".h5"):
        import h5py

        with h5py.File(path, "r") as f:
            names = sorted(f["snapshots"])
            g = f["snapshots"][names[index]]
            d = {k: g[k][()] for k in g}
            t = float(g.attrs["time"])
            if "escaped" in f and "id" in f["escaped"]:
                # particles removed far away (beyond 6 R) before this snapshot, at their state
                # when removed: OpenSPH keeps every particle, so they count here too
                e = {k: f["escaped"][k][()] for k in f["escaped"]}
                gone = ~np.isin(e["id"], d["id"])
                for k in d:
                    if k in e:
                        d[k] = np.concatenate([d[k], e[k][gone]])
        return dict(x=d["x"], v=d["v"], m=d["mass"], rho=d["rho"], u=d["e"], damage=d["D"],
                    body=(d["type"] == 2).astype(int), time=t)
    if path.endswith(".csv"):
        c = _read_csv(path)
        return dict(x=np.c_[c["x"], c["y"], c["z"]], v=np.c_[c["vx"], c["vy"], c["vz"]], m=c["m"],
                    rho=c["rho"], u=c["u"], damage=c["damage"], body=c["flag"].astype(int),
                    time=float("nan"))
    d = np.load(path)
    return dict(x=d["x"], v=d["v"], m=d["m"], rho=d["rho"], u=d["u"], damage=d["damage"],
                body=d["flag"].astype(int), time=float(d["time"]) if "time" in d else float("nan"))


def escape_speed(total_mass: float, radius: float) -> float:
    """v_esc = sqrt(2 G M / R) [m/s] of the whole system at the target's radius."""
    return float(np.sqrt(2.0 * G * total_mass / radius))


def relative_speeds(st: dict) -> np.ndarray:
    """|v - v_cm| [m/s] of every particle."""
    m = st["m"]
    vcm = (m[:, None] * st["v"]).sum(0) / m.sum()
    return np.linalg.norm(st["v"] - vcm, axis=1)


def cumulative_speed(st: dict, v_esc: float, q=CURVE_Q) -> np.ndarray:
    """M(|v - v_cm| > q v_esc) / M for each q."""
    s = relative_speeds(st) / v_esc
    order = np.argsort(s)
    cm = np.cumsum(st["m"][order][::-1])[::-1] / st["m"].sum()  # mass at or above each sorted speed
    idx = np.searchsorted(s[order], q, side="right")
    return np.where(idx < len(s), cm[np.minimum(idx, len(s) - 1)], 0.0)


def _impact_direction(st: dict, v_esc: float) -> np.ndarray:
    """Unit vector from the target's centre to the crater: toward the hottest 1 % of the target's
    slow particles (|v - v_cm| < 10 v_esc: the heated crater floor, not the ejecta, which fly
    downrange; the same rule for both codes)."""
    tgt = (st["body"] == 0) & (relative_speeds(st) < 10.0 * v_esc)
    x, u, m = st["x"][tgt], st["u"][tgt], st["m"][tgt]
    c = (m[:, None] * x).sum(0) / m.sum()
    hot = u >= np.quantile(u, 0.99)
    d = (m[hot, None] * (x[hot] - c)).sum(0)
    return d / np.linalg.norm(d)


def crater_profile(st: dict, target_radius: float, v_esc: float, bins_deg=np.arange(0.0, 65.0, 5.0)):
    """Surface radius of the target's slow material (|v - v_cm| < 10 v_esc) against the angle
    from the impact direction, in units of the target radius: the crater's shape. Returns
    (bin centres [deg], radius / R per bin, depth / R = far-side surface radius - the deepest
    bin's, the direction)."""
    n = _impact_direction(st, v_esc)
    tgt = st["body"] == 0
    slow = tgt & (relative_speeds(st) < 10.0 * v_esc)
    x, m = st["x"][tgt], st["m"][tgt]
    c = (m[:, None] * x).sum(0) / m.sum()
    d = st["x"][slow] - c
    r = np.linalg.norm(d, axis=1)
    ang = np.degrees(np.arccos(np.clip(d @ n / r, -1, 1)))
    prof = []
    for lo, hi in zip(bins_deg[:-1], bins_deg[1:]):
        sel = (ang >= lo) & (ang < hi)
        prof.append(float(np.quantile(r[sel], 0.95) / target_radius) if sel.sum() >= 3 else float("nan"))
    ref_sel = (ang > 90.0)
    ref = float(np.quantile(r[ref_sel], 0.95) / target_radius) if ref_sel.sum() >= 3 else float("nan")
    centres = 0.5 * (bins_deg[:-1] + bins_deg[1:])
    return centres, np.array(prof), ref - float(np.nanmin(prof)), n


def handoff_observables(st: dict, *, target_radius: float, impact_speed: float) -> dict:
    """The compared numbers of one SPH state (docs/reference.md): the mass above 0.5, 1, 2 and 5
    v_esc relative to the centre of mass, the median relative speed, the kinetic energy relative
    to the centre of mass over the impact energy (impactor mass x impact speed^2 / 2, in the
    target's rest frame), damage and specific-energy distributions, the crater depth."""
    m = st["m"]
    M = float(m.sum())
    v_esc = escape_speed(M, target_radius)
    s = relative_speeds(st)
    ke = 0.5 * float((m * s**2).sum())
    m_imp = float(m[st["body"] == 1].sum())
    e_imp = 0.5 * m_imp * impact_speed**2
    D = st["damage"]
    _, prof, depth, _ = crater_profile(st, target_radius, v_esc)
    out = dict(time=st.get("time", float("nan")), particles=int(len(m)), mass=M, v_esc=v_esc,
               median_speed=float(np.median(s)), median_speed_vesc=float(np.median(s) / v_esc),
               ke_rel_cm=ke, impact_energy=e_imp, ke_fraction=ke / e_imp if e_imp > 0 else float("nan"),
               damaged_fraction=float(m[D >= 0.999].sum() / M), mean_damage=float((m * D).sum() / M),
               u_quantiles=[float(q) for q in np.quantile(st["u"], [0.5, 0.9, 0.99])],
               internal_energy=float((m * st["u"]).sum()),
               crater_depth_R=depth, crater_profile_R=[float(p) for p in prof])
    for k in SPEED_LEVELS:
        out[f"mass_above_{k:g}vesc"] = float(m[s > k * v_esc].sum() / M)
    # where the fast mass sits: the radial part of its velocity and its distance from the centre
    vcm = (m[:, None] * st["v"]).sum(0) / M
    xcm = (m[:, None] * st["x"]).sum(0) / M
    dx = st["x"] - xcm
    r = np.linalg.norm(dx, axis=1)
    vr = ((st["v"] - vcm) * dx).sum(1) / np.maximum(r, 1e-30)
    out["expanding_fraction"] = float(m[vr > 0].sum() / M)  # mass moving away from the centre
    inner = r < 0.4 * target_radius
    out["median_speed_inner_vesc"] = float(np.median(s[inner]) / v_esc) if inner.any() else float("nan")
    return out


def slice_plot(ax, st: dict, v_esc: float, half_width: float, lim: float, title: str = ""):
    """The equatorial slice |z - z_cm| < half_width of a state, coloured by |v - v_cm| / v_esc
    (log scale, 0.1 to 100)."""
    import matplotlib.colors as mcolors

    m = st["m"]
    c = (m[:, None] * st["x"]).sum(0) / m.sum()
    d = st["x"] - c
    sel = np.abs(d[:, 2]) < half_width
    s = relative_speeds(st)[sel] / v_esc
    sc = ax.scatter(d[sel, 0] / 1e3, d[sel, 1] / 1e3, c=np.clip(s, 0.1, 100), s=4, cmap="viridis",
                    norm=mcolors.LogNorm(0.1, 100), linewidths=0)
    ax.set_xlim(-lim / 1e3, lim / 1e3)
    ax.set_ylim(-lim / 1e3, lim / 1e3)
    ax.set_aspect("equal")
    ax.set_xlabel("x [km]")
    ax.set_ylabel("y [km]")
    ax.set_title(title, fontsize=9)
    return sc


#: basalt (shared/REFERENCE.md section 1): the Tillotson constants of both codes
BASALT = dict(rho0=2700.0, A=2.67e10, B=2.67e10, a=0.5, b=1.5, alpha=5.0, beta=5.0, u0=4.87e8,
              u_iv=4.72e6, u_cv=1.82e7)


def tillotson_pressure(rho, u, mat=BASALT):
    """Tillotson pressure [Pa] (REFERENCE section 2: compressed, expanded and the interpolated
    partial-vaporisation branch), from density [kg/m^3] and specific energy [J/kg]; one formula
    for both codes' states (OpenSPH's hand-off files carry no pressure)."""
    rho = np.asarray(rho, float)
    u = np.asarray(u, float)
    eta = rho / mat["rho0"]
    mu = eta - 1.0
    w = u / (mat["u0"] * eta**2) + 1.0
    pc = (mat["a"] + mat["b"] / w) * rho * u + mat["A"] * mu + mat["B"] * mu**2
    x = 1.0 / eta - 1.0
    pe = mat["a"] * rho * u + (mat["b"] * rho * u / w + mat["A"] * mu * np.exp(-mat["beta"] * x)) * np.exp(-mat["alpha"] * x**2)
    f = np.clip((u - mat["u_iv"]) / (mat["u_cv"] - mat["u_iv"]), 0.0, 1.0)
    expanded = (rho < mat["rho0"]) & (u > mat["u_iv"])
    p = np.where(expanded, (1.0 - f) * pc + f * pe, pc)
    return np.where((rho < mat["rho0"]) & (u >= mat["u_cv"]), pe, p)


def target_profiles(st: dict, radius: float, omega=(0.0, 0.0, 0.0), bins: int = 8) -> dict:
    """The stabilised target (body 0) against radius: density / rho0, Tillotson pressure [Pa] and
    the rms velocity residual |v - omega x r| [m/s] per radial shell (equal widths to the
    radius), and its totals: the spin kept (L.z / I_zz) [rad/s], kinetic energy in the frame
    rotating with omega [J], internal energy [J], the damaged mass fraction."""
    tgt = st["body"] == 0
    m, x, v = st["m"][tgt], st["x"][tgt], st["v"][tgt]
    c = (m[:, None] * x).sum(0) / m.sum()
    vc = (m[:, None] * v).sum(0) / m.sum()
    d, u = x - c, v - vc
    r = np.linalg.norm(d, axis=1)
    w = np.asarray(omega, float)
    res = np.linalg.norm(u - np.cross(w, d), axis=1)
    p = tillotson_pressure(st["rho"][tgt], st["u"][tgt])
    edges = np.linspace(0.0, radius, bins + 1)
    out = dict(r_mid=[], rho_rel=[], pressure=[], v_residual=[])
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (r >= lo) & (r < hi)
        out["r_mid"].append(0.5 * (lo + hi) / radius)
        for key, val in (("rho_rel", st["rho"][tgt] / BASALT["rho0"]), ("pressure", p)):
            out[key].append(float(np.average(val[sel], weights=m[sel])) if sel.any() else float("nan"))
        out["v_residual"].append(float(np.sqrt(np.average(res[sel] ** 2, weights=m[sel]))) if sel.any() else float("nan"))
    Lz = float((m * (d[:, 0] * u[:, 1] - d[:, 1] * u[:, 0])).sum())
    Izz = float((m * (d[:, 0] ** 2 + d[:, 1] ** 2)).sum())
    out.update(spin=Lz / Izz, spin_target=float(w[2]), ke_residual=0.5 * float((m * res**2).sum()),
               internal_energy=float((m * st["u"][tgt]).sum()),
               damaged_fraction=float(m[st["damage"][tgt] >= 0.999].sum() / m.sum()))
    return out
