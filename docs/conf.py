"""Sphinx configuration of the HR01 guide (``make docs``: warnings are errors)."""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent / "_ext"))

project = "HR01 flight stack"
author = "the HR01 flight stack authors"
copyright = "2026, " + author

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",  # the numpy-style Attributes sections
    "sphinx.ext.mathjax",
    "sphinxarg.ext",
    "hr01_reference",
]

source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
root_doc = "index"
# the generated studies keep their data beside their pages; only the pages are the guide
exclude_patterns = ["_build", "**/*.json", "**/*.csv"]
autosummary_ignore_module_all = True

myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3
myst_dmath_double_inline = True

autosummary_generate = True
napoleon_google_docstring = False
napoleon_use_ivar = True  # dataclass fields are documented once, by autodoc
# a module's own members only: names it re-exports (``__all__``) are documented where they live
autodoc_default_options = {
    "members": True,
    "undoc-members": False,
    "show-inheritance": True,
    "ignore-module-all": True,
}
autodoc_typehints = "description"
autodoc_member_order = "bysource"

html_theme = "furo"
html_title = "HR01 flight stack"
html_static_path = ["_static"]
html_show_sourcelink = False
