"""The family read off the end state: pure functions on numpy arrays (SI units: m, kg, s, rad/s,
kg m^2/s), no LAMMPS. The usual path::

    from pyrotsph import family
    frags = family.fragments(m, x, v, radius=r, omega=w)      # N-body spheres: one fragment each
    frags = family.fragments(m, x, v, density=rho, linking_length=l)   # SPH output: FoF bodies
    lr = family.largest_remnant(frags, total_mass=M_target + m_imp)
    summary = family.summarize(frags, total_mass=..., target_omega=..., l_target=..., l_impactor=...,
                               particle_diameter=family.particle_diameter(D_target, N_target))
    json.dump(summary.to_dict(), f)

Modules (everything below is re-exported here):
:mod:`.fragments` (:class:`Fragments`, :func:`fragments`, :func:`friends_of_friends`),
:mod:`.sfd` (the size-frequency distribution and its one slope fit, :func:`sfd_fit`), :mod:`.remnant` (largest remnant,
bound mass, spin change, angular-momentum transfer), :mod:`.ejecta` (ejected mass, mu_ej,
averages over impact angles), :mod:`.summary` (:func:`summarize`: all of it for one run); not
re-exported: :mod:`.aggregates` (bodies as aggregates of touching spheres) and :mod:`.plots`
(the run's PNGs). ``pyrotsph.family.analysis``, the single module of before, is an alias of
this package (with a DeprecationWarning).

Scalars along the spin axis follow the impact geometry of :mod:`pyrotsph.physics`: the target
spins about +z, so a spin, an angular momentum or a spin change is the component along
``axis = (0, 0, 1)``, positive in the sense of the target's initial spin (prograde).
Every result class has ``to_dict()`` returning JSON-able values (lists, floats, ints, None for
an infinite period) plus a ``"units"`` entry; docs/analysis.md lists the keys.
"""
from ._util import _jsonable
from .fragments import Fragments, fragments, friends_of_friends
from .sfd import RESOLUTION_MULTIPLE, SFD, SFDFit, particle_diameter, sfd, sfd_fit, sfd_slope
from .remnant import (BoundMass, LargestRemnant, MomentumTransfer, SpinChange, bound_mass, largest_remnant,
                      momentum_transfer, spin_change, transfer_efficiency)
from .ejecta import EjectedMass, angle_average, angle_weights, ejected_mass, ejected_mass_ratio
from .summary import FamilySummary, summarize

__all__ = ["Fragments", "fragments", "friends_of_friends", "SFD", "sfd", "SFDFit", "sfd_fit", "sfd_slope",
           "particle_diameter", "RESOLUTION_MULTIPLE",
           "LargestRemnant", "largest_remnant", "BoundMass", "bound_mass", "SpinChange", "spin_change",
           "transfer_efficiency", "MomentumTransfer", "momentum_transfer",
           "EjectedMass", "ejected_mass", "ejected_mass_ratio", "angle_weights", "angle_average",
           "FamilySummary", "summarize"]
