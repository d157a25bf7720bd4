"""Studies built on whole runs: :mod:`.campaign` (matrices of runs, SLURM arrays, the paper's
figures via :mod:`.campaign.plots`) and :mod:`.accuracy` (the accuracy/cost harness and presets).
They sit above :mod:`pyrotsph.experiment`.
"""
