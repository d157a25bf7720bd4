"""The Python examples of README.md and of the package face's docstrings run as written (issue 24,
item 9) on a tiny scene: "inputs/default.toml" and "out/default" are replaced by a 60-particle
scene and its output folder, nothing else. pyrotsph.load(outdir) gives the run's files as one
object, and `from pyrotsph import load_scene, run_experiment` works without import cycles."""
import json
import os
import re
import subprocess
import sys

import h5py
import numpy as np
import pytest

from conftest import REPO
from tiny import tiny_scene


#: the modules whose docstring examples are complete programs (the package face); the phases'
#: sketches start from an earlier phase's state (sph_state, ...) and are not run here
DOCSTRING_MODULES = ["pyrotsph/__init__.py", "pyrotsph/experiment.py", "pyrotsph/outputs.py",
                     "pyrotsph/scene.py", "pyrotsph/preflight.py", "pyrotsph/phases/__init__.py"]


def readme_blocks():
    text = open(os.path.join(REPO, "README.md")).read()
    return re.findall(r"```python\n(.*?)```", text, re.S)


def docstring_blocks(rel):
    """The indented code paragraphs of a module's docstring that start with an import of pyrotsph."""
    import ast

    doc = ast.get_docstring(ast.parse(open(os.path.join(REPO, rel)).read()), clean=False) or ""
    blocks, cur = [], []
    for line in doc.splitlines() + [""]:
        if line.startswith("    ") and (cur or line.strip().startswith(("from pyrotsph", "import pyrotsph"))):
            cur.append(line[4:])
        elif cur:
            blocks.append("\n".join(cur) + "\n")
            cur = []
    return blocks


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    d = tmp_path_factory.mktemp("examples")
    scene = tiny_scene(d, "tiny.toml", snapshots=2, out=d / "out_default")
    return {"inputs/default.toml": str(scene), "out/default": str(d / "out_default")}


def run(code, tiny):
    for a, b in tiny.items():
        code = code.replace(f'"{a}"', repr(b))
    ns = {}
    exec(compile(code, "<example>", "exec"), ns)
    return ns


def test_the_readme_example(tiny, capsys):
    (block,) = readme_blocks()
    ns = run(block, tiny)
    out = tiny["out/default"]
    s = json.load(open(os.path.join(out, "summary.json")))
    summary, r = ns["summary"], ns["r"]
    # the summary as returned is summary.json, with its keys as attributes
    assert json.loads(json.dumps(summary)) == s
    assert summary.largest.mass_fraction == s["largest"]["mass_fraction"] == r.summary.largest.mass_fraction
    assert f"{summary.largest.mass_fraction} {summary.sfd.slope}" in capsys.readouterr().out
    # the Results object: each part is the file's content
    assert r.scene.key() == s["scene_key"] and r.scene.output.dir == out
    with h5py.File(os.path.join(out, "family.h5"), "r") as f:
        np.testing.assert_array_equal(r.family.diameter, f["fragments/diameter"][()])
        np.testing.assert_array_equal(r.sfd.count, f["sfd/count"][()])
    assert len(r.family) == s["n_fragments"] and r.family.mass[0] == s["largest"]["mass"]
    assert r.sfd_fit.d_min == s["sfd"]["fit"]["d_min"] and r.sfd_fit.n_sizes == s["sfd"]["fit"]["n_sizes"]
    with h5py.File(os.path.join(out, "fragmentation.h5"), "r") as f:
        names = sorted(f["snapshots"])
        assert len(r.snapshots) == len(names) == 3
        np.testing.assert_array_equal(r.snapshots[-1]["D"], f["snapshots"][names[-1]]["D"][()])
        np.testing.assert_array_equal(r.diagnostics["total_energy"], f["diagnostics/total_energy"][()])
    assert r.snapshots.times[-1] == pytest.approx(0.6, rel=1e-12) and r.snapshots[-1]["time"] == r.snapshots.times[-1]
    h = r.nbody_history
    assert h["t"][-1] == pytest.approx(s["reaccumulation"]["t_end"], rel=1e-12)
    assert h["n"][-1] == len(r.end_state.spheres.m)
    assert r.end_state.spheres.m.sum() + r.end_state.escaped.m.sum() == pytest.approx(r.family.mass.sum(), rel=1e-12)
    assert r.missing == [] and r.stationary is None
    with pytest.raises(IndexError):
        r.snapshots[3]


def test_the_docstring_examples(tiny):
    ran = 0
    for rel in DOCSTRING_MODULES:
        blocks = docstring_blocks(rel)
        assert blocks, rel
        for b in blocks:
            run(b, tiny)
            ran += 1
    assert ran >= len(DOCSTRING_MODULES)


def test_load_of_a_folder_without_results(tmp_path):
    import pyrotsph

    with pytest.raises(FileNotFoundError, match="no results of a pyrotsph run here"):
        pyrotsph.load(tmp_path)


def test_the_package_face_is_lazy_and_has_no_cycles():
    code = ("import sys, pyrotsph; assert 'pyrotsph.experiment' not in sys.modules, 'eager'; "
            "from pyrotsph import load_scene, run_experiment, load, Results, analyse, Scene; "
            "import pyrotsph.experiment as e, pyrotsph.outputs as o, pyrotsph.scene as s; "
            "assert run_experiment is e.run_experiment and load is o.load and load_scene is s.load_scene; "
            "print('ok')")
    env = dict(os.environ, PYTHONPATH=REPO)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr
    r = subprocess.run([sys.executable, "-c", "import pyrotsph; pyrotsph.nothing"], capture_output=True,
                       text=True, env=env, timeout=120)
    assert r.returncode == 1 and "has no attribute 'nothing'" in r.stderr
