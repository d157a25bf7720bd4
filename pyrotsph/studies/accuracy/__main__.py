"""``python -m pyrotsph.studies.accuracy``: the same as ``pyrotsph accuracy``."""
import sys

from .cli import main

sys.exit(main())
