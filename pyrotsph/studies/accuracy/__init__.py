"""The accuracy-cost harness (issue 10): run time against error on a real impact,
``pyrotsph accuracy SCENE`` (docs/accuracy.md; the options: :mod:`.cli`).

The modules (every name is re-exported here): :mod:`.knobs` (the reference's numerics, the knobs
and presets varied, the observables' errors, the table's columns), :mod:`.planning` (the reference
and its variants as campaign cases: :func:`plan`), :mod:`.running` (the campaign machinery with a
runner that measures the CPU time and memory), :mod:`.reading` (observables, errors, convergence,
the table), :mod:`.figures` (the Pareto fronts, convergence.png) and :mod:`.cli`
(``pyrotsph accuracy``, also ``python -m pyrotsph.studies.accuracy``).
"""
from .knobs import COLUMNS, DEFAULT_KNOBS, ERRORS, FILENAME, KNOBS, PAIRS, PLOTTED, STRICT
from .planning import Plan, plan
from .running import measured_runner, run
from .reading import CONVERGENCE, convergence, errors, markdown, measure, observed_order, table, write_table
from .figures import pareto, write_figures
from .cli import load_base, main, parser

__all__ = ["COLUMNS", "DEFAULT_KNOBS", "ERRORS", "FILENAME", "KNOBS", "PAIRS", "PLOTTED", "STRICT",
           "Plan", "plan", "measured_runner", "run", "CONVERGENCE", "convergence", "errors", "markdown",
           "measure", "observed_order", "table", "write_table", "pareto", "write_figures",
           "load_base", "main", "parser"]
