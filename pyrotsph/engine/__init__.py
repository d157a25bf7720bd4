"""The LAMMPS layer: a LAMMPS instance with the plugin (:mod:`.lmp`, :mod:`._mpi`, :mod:`._plugin`),
every LAMMPS command built from a scene (:mod:`.commands`), one SPH phase in LAMMPS
(:mod:`.sph_setup`, :mod:`.sph_run`), its results file (:mod:`.sph_output`) and checkpoints
(:mod:`.checkpoint`). Imports only from the base (scene, physics, particles, frames, budgets).
"""
