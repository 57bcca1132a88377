"""Sphinx configuration of the dob-env manual (``make docs``: warnings are errors)."""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

project = "dob-env"
author = "dob-env contributors"
copyright = "dob-env contributors, MIT license"
release = version = "0.1.0"

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "numpydoc",
]
exclude_patterns = ["_build"]
html_theme = "furo"
html_title = "dob-env"
html_static_path: list[str] = []

# The API reference: one page per module (docs/api/generated/, written at build time).
autosummary_generate = True
autosummary_imported_members = False
# Each object on the page of the module that defines it: the packages' and modules'
# __all__ re-export names (dob_env's lazy PEP 562 names among them), which would document
# the same object twice.
autosummary_ignore_module_all = True
autodoc_default_options = {
    "members": True,
    "show-inheritance": True,
    "ignore-module-all": True,
}
autodoc_member_order = "bysource"
autodoc_typehints = "none"  # numpydoc's "Parameters" carry the types
# Members are documented by autodoc; numpydoc's own member tables would list them twice.
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
# numpydoc's validation (missing sections and the like) is off; the layout it parses is
# still checked, a malformed section being a warning, hence an error under -W.
numpydoc_validation_checks: set[str] = set()
