"""The family read off the end state: pure functions on numpy arrays (SI units), no LAMMPS.
:mod:`.analysis` (fragments, SFD, largest remnant, spin change, ejected mass, angle averages),
:mod:`.aggregates` (bodies as aggregates of touching spheres) and :mod:`.plots` (the run's PNGs).
"""
