"""One summary for a run: :class:`FamilySummary` and :func:`summarize`."""
from __future__ import annotations

import dataclasses
import math

from ._util import _Z, _jsonable
from .ejecta import EjectedMass, ejected_mass
from .fragments import _check_fragments
from .remnant import BoundMass, LargestRemnant, MomentumTransfer, SpinChange, _momentum_transfer, \
    bound_mass, largest_remnant, spin_change
from .sfd import SFD, SFDFit, sfd, sfd_fit


@dataclasses.dataclass
class FamilySummary:
    """Summary of one run: the parts are the result classes above (None when not computed).

    ``n_fragments``; ``total_mass`` [kg] (M_tot used for the mass fraction); ``largest``
    :class:`LargestRemnant`; ``ejected`` :class:`EjectedMass` (the paper's M_ej); ``bound``
    :class:`BoundMass` (its per-fragment flags are not written by to_dict); ``spin_change``
    :class:`SpinChange`; ``momentum_transfer`` :class:`MomentumTransfer`; ``sfd`` :class:`SFD`;
    ``sfd_fit`` :class:`SFDFit` (written as ``sfd.fit``, its slope also as ``sfd.slope``);
    ``undefined`` maps the dotted key of every value that is undefined for this run (null in
    to_dict) to the reason.
    """

    n_fragments: int
    total_mass: float
    largest: LargestRemnant
    ejected: EjectedMass
    bound: BoundMass
    spin_change: SpinChange | None
    momentum_transfer: MomentumTransfer | None
    sfd: SFD | None
    sfd_fit: SFDFit | None = None
    undefined: dict = dataclasses.field(default_factory=dict)

    @property
    def sfd_slope(self) -> float:
        """The SFD's slope (NaN when undefined or not computed)."""
        return self.sfd_fit.slope if self.sfd_fit is not None else math.nan

    def to_dict(self):
        d = {"n_fragments": int(self.n_fragments), "total_mass": _jsonable(self.total_mass),
             "units": {"n_fragments": "1", "total_mass": "kg"}}
        for name in ("largest", "ejected", "bound", "spin_change", "momentum_transfer", "sfd"):
            part = getattr(self, name)
            d[name] = None if part is None else part.to_dict()
        if d["bound"] is not None:
            d["bound"].pop("bound", None)
            d["bound"]["units"].pop("bound", None)
        if d["sfd"] is not None:
            d["sfd"]["slope"] = _jsonable(self.sfd_slope)
            d["sfd"]["units"]["slope"] = "1"
            d["sfd"]["fit"] = None if self.sfd_fit is None else self.sfd_fit.to_dict()
        d["undefined"] = dict(self.undefined)
        return d


def summarize(frags, *, total_mass=None, target_omega=None, l_target=None, l_impactor=None,
              axis=_Z, iterate=True, with_sfd=True, particle_diameter=None):
    """All the per-run numbers of a family in one :class:`FamilySummary`.

    ``total_mass`` [kg] for the largest remnant's mass fraction (default: sum of fragments);
    ``target_omega`` [rad/s] initial spin of the target (gives ``spin_change``); ``l_target`` and
    ``l_impactor`` [kg m^2/s] (both needed for ``momentum_transfer``); ``axis`` the target's spin
    axis; ``iterate`` for :func:`bound_mass`; ``with_sfd`` include the SFD and its slope;
    ``particle_diameter`` [m] the target's particle size d_p, where the slope's fit range starts
    (:func:`sfd_fit`; without it the slope is undefined).

    A quantity that is undefined for the run (gamma when L_imp = 0, the period of a body that
    does not rotate, the SFD slope of too few fragments, a part whose inputs are not given) is
    NaN/None and its reason is in ``undefined``; it never raises for that.
    """
    frags = _check_fragments(frags)
    if (l_target is None) != (l_impactor is None):
        raise ValueError("l_impactor: give both l_target and l_impactor, or neither")
    undefined = {}
    lr = largest_remnant(frags, total_mass)
    no_spin = "the largest remnant does not rotate (infinite period)"
    if not lr.omega > 0:
        undefined["largest.period"] = no_spin
    sc = None
    if target_omega is None:
        undefined["spin_change"] = "no initial spin of the target given"
    else:
        sc = spin_change(lr, target_omega, axis)
        if sc.omega_initial == 0:
            undefined["spin_change.period_initial"] = "the target does not spin (infinite period)"
        if not lr.omega > 0:
            undefined["spin_change.period_final"] = no_spin
    mt = None
    if l_impactor is None:
        undefined["momentum_transfer"] = "no impactor: no angular momentum to transfer"
    else:
        mt = _momentum_transfer(lr, l_target, l_impactor, axis)
        if mt.l_impactor == 0:
            undefined["momentum_transfer.gamma"] = ("L_imp = 0 (head-on impact): gamma = (L_lr - L_pb) / L_imp "
                                                    "is undefined; delta_l is the transferred angular momentum")
    fit = None
    if with_sfd and particle_diameter is None:
        undefined["sfd.slope"] = undefined["sfd.fit"] = (
            "no target particle size given: the fit range of the slope starts at a multiple of it "
            "(summarize(..., particle_diameter=d_p))")
    elif with_sfd:
        fit = sfd_fit(frags, particle_diameter)
        if not fit.defined:
            undefined["sfd.slope"] = fit.reason
    return FamilySummary(n_fragments=len(frags), total_mass=lr.total_mass, largest=lr,
                         ejected=ejected_mass(frags, lr.total_mass),
                         bound=bound_mass(frags, iterate=iterate), spin_change=sc, momentum_transfer=mt,
                         sfd=sfd(frags) if with_sfd else None, sfd_fit=fit, undefined=undefined)
