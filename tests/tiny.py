"""The tiny scene of the command-line and output tests: a 60-particle 10 km target hit by a 2 km
impactor, 0.6 s of SPH and (unless changed) 600 s of N-body, a run of a few seconds on one core.
One template for test_cli, test_examples, test_outputs, test_preflight and test_commands."""
import os

TEMPLATE = """
name = "{name}"
[material]
{material}
[target]
diameter = {diameter}
particles = {particles}
{spin}
[impactor]
diameter = {impactor}
speed = {speed}
gap = 0.3
[stabilization]
time = 2.0
cache_dir = "{cache}"
[numerics]
end_time = {end_time}
[reaccumulation]
{reaccumulation}
[output]
dir = "{out}"
snapshots = {snapshots}
dump = {dump}
"""
DEFAULTS = dict(name="tiny", material="", diameter=10e3, particles=60, spin="period_h = 3.0", impactor=2000.0,
                speed=3000.0, end_time=0.6, reaccumulation="end_time = 600.0", snapshots=1, dump="false")


def tiny_text(tmp_path, **kw) -> str:
    """The tiny scene's TOML with the fields ``kw`` changed (keys of DEFAULTS; ``out`` and
    ``cache`` default to tmp_path/out and tmp_path/cache)."""
    kw = {**DEFAULTS, "cache": os.path.join(tmp_path, "cache"), "out": os.path.join(tmp_path, "out"), **kw}
    return TEMPLATE.format(**kw)


def tiny_scene(tmp_path, filename="scene.toml", **kw):
    """tiny_text written to tmp_path/filename; returns the path."""
    path = tmp_path / filename
    path.write_text(tiny_text(tmp_path, **kw))
    return path
