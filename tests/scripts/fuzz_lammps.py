"""Fuzz worker: python fuzz_lammps.py < cases.json; prints one JSON line per case.

Input: {"base": [commands...], "cases": [[command, ...], ...]}. One LAMMPS instance with the
plugin runs the base set-up (a 200-particle basalt sphere, or N-body spheres), then for each
case its commands followed by `run 0` (accepted arguments must also survive the set-up), in a
`clear`-ed and re-set-up instance whenever a case changed the system. Output per case:
{"i": index, "ok": true} or {"i": index, "error": "<LAMMPS message>"}. A segfault or a hang
shows as a missing line (the driver bisects).
"""
import json
import os
import sys

import pyrotsph
from pyrotsph.particles import sphere, write_data

job = json.load(sys.stdin)
tmp = job["tmp"]
os.makedirs(tmp, exist_ok=True)
p = sphere(100.0, 200, 2700.0)
p.type[::7] = 2
write_data(os.path.join(tmp, "fuzz.data"), p, [-300] * 3, [300] * 3, ntypes=2)
from pyrotsph.engine.sph_run import _Checked  # noqa: E402  (LAMMPS errors as SPHRun reports them)

lmp = _Checked(pyrotsph.new_lammps(), "fuzz.log")


def setup():
    lmp.command("clear")
    for c in job["base"]:
        lmp.command(c.replace("{tmp}", tmp))


setup()
for i, case in enumerate(job["cases"]):
    try:
        for c in case:
            lmp.command(c)
        lmp.command("run 0 post no")
        out = {"i": i, "ok": True}
    except Exception as e:
        out = {"i": i, "error": " ".join(str(e).split("\n")[0].split())}
    print(json.dumps(out), flush=True)
    setup()  # a fresh system for the next case
lmp.close()
