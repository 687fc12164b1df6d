"""Sphinx configuration of granlab's documentation (Markdown pages read by MyST).

Build: ``python -m sphinx -W -b html docs docs/_build`` (warnings are errors; the test
suite builds it too, ``tests/test_docs.py``).  Two pages are generated at build time by
``_ext/generated.py`` so they cannot drift from the code: the scene reference (from the
plugin registry) and the API reference (from the docstrings).
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent / "_ext"))

project = "granlab"
author = "the granlab developers"
extensions = ["myst_parser", "generated"]
source_suffix = {".md": "markdown"}
exclude_patterns = ["_build", "_generated/.gitignore"]
myst_enable_extensions = ["dollarmath", "colon_fence"]
myst_heading_anchors = 3
html_theme = "alabaster"
html_static_path = []
