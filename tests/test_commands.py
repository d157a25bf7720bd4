"""Every command README.md and docs/scene.md show runs as written on the tiny scene (issue 24,
item 11): `SCENE`, `SCENE.toml` and inputs/default.toml become the tiny scene, `OUTDIR` and
out/default its output folder, an `a|b|c` choice each of a, b and c; the campaign and accuracy
studies (many runs each) are checked to parse their arguments here and run in
tests/studies. The scripts docs/accuracy.md and docs/validation.md call exist."""
import json
import os
import re

import pytest

from conftest import REPO
from pyrotsph.cli import main
from tiny import tiny_scene

DOCS = ("README.md", os.path.join("docs", "scene.md"))
STUDIES = ("campaign", "accuracy")


def shown_commands():
    out = []
    for rel in DOCS:
        text = open(os.path.join(REPO, rel)).read().replace("\n", " ")
        for m in re.finditer(r"`(?:[\w./]*mpirun -np \d+ )?pyrotsph ((?:[a-z|]+)(?: [^`]*)?)`", text):
            words = m.group(1).split()
            if len(words) < 2:  # a name in prose ("what `pyrotsph run` does"), not a command
                continue
            for sub in words[0].split("|"):
                out.append((rel, [sub] + words[1:]))
    return out


def test_the_docs_show_the_commands():
    subs = {c[1][0] for c in shown_commands()}
    assert subs >= {"check", "stabilize", "fragment", "run", "analyse", "campaign", "accuracy"}, subs


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    d = tmp_path_factory.mktemp("commands")
    return tiny_scene(d, "tiny.toml"), d / "out"


def test_each_shown_command_runs_on_the_tiny_scene(tiny, capsys):
    scene, out = tiny
    repl = {"SCENE": str(scene), "SCENE.toml": str(scene), "inputs/default.toml": str(scene), "OUTDIR": str(out),
            "out/default": str(out)}
    order = {"check": 0, "stabilize": 1, "fragment": 2, "run": 3, "analyse": 4}
    cmds = sorted({tuple(repl.get(w, w) for w in c) for _, c in shown_commands() if c[0] in order},
                  key=lambda c: (order[c[0]], c))
    assert [c[0] for c in cmds] == ["check", "stabilize", "fragment", "run", "analyse"]
    for c in cmds:
        argv = [a for a in c if not a.startswith("[")] + (["--no-progress"] if c[0] != "check" else [])
        if c[0] == "check":
            argv = [a for a in argv if a != "--no-progress"]
        assert main(argv) == 0, argv
        if c[0] == "run":
            s = json.loads((out / "summary.json").read_text())
            assert s["schema"] == 2 and s["n_fragments"] >= 1 and 0 < s["largest"]["mass_fraction"] <= 1
            first = s["largest"]["mass_fraction"]
        if c[0] == "analyse":
            assert json.loads((out / "summary.json").read_text())["largest"]["mass_fraction"] == first
    capsys.readouterr()


@pytest.mark.parametrize("study", STUDIES)
def test_the_studies_commands_parse(study, capsys):
    with pytest.raises(SystemExit) as e:
        main([study, "--help"])
    assert e.value.code == 0 and study in capsys.readouterr().out


def test_the_scripts_the_docs_call_exist():
    for rel in ("accuracy.md", "validation.md", "reference.md", "campaigns.md", "stability.md"):
        text = open(os.path.join(REPO, "docs", rel)).read()
        for path in set(re.findall(r"\b((?:benchmarks|tests|inputs)/[\w./-]+\.(?:py|sh|toml))\b", text)):
            assert os.path.exists(os.path.join(REPO, path)), f"docs/{rel} calls {path}, not in the repository"


def test_output_md_lists_every_file_a_run_writes(tiny):
    _, out = tiny
    table = open(os.path.join(REPO, "docs", "output.md")).read().split("`fragmentation.h5`:")[0]
    named = set(re.findall(r"`([\w./*-]+)`", table))
    for name in os.listdir(out):
        shown = name in named or (name + "/") in named or (os.path.isdir(out / name) and f"{name}/" in table)
        assert shown, f"docs/output.md does not list {name}"
