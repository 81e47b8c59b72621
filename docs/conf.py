"""Sphinx configuration of the mcsmatch API reference (``make docs``; checked by tests/test_docs.py).

The reference is generated from the docstrings alone: ``index.rst`` asks autosummary for the
``mcsmatch`` package recursively, so a new module appears without touching the docs, and the
template ``_templates/autosummary/module.rst`` puts each module's classes and functions, in full,
on the module's page. numpydoc renders the Parameters/Returns/Raises sections. Build with
warnings as errors (``-W``): a malformed docstring fails ``make test``.
"""

project = "mcsmatch"
author = "the mcsmatch authors"
copyright = "the mcsmatch authors, BSD-3-Clause"

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "numpydoc",
]
templates_path = ["_templates"]
exclude_patterns = ["_build", "**.ipynb_checkpoints"]
root_doc = "index"

autosummary_generate = True
autosummary_imported_members = False  # each object once, on the page of the module defining it
autodoc_default_options = {"member-order": "bysource"}
# the numpydoc sections carry the types, with shapes and units (the numpy/scipy convention);
# annotations in signatures would spell ArrayLike out as a ten-member union
autodoc_typehints = "none"
numpydoc_show_class_members = False  # the template lists members once (autodoc :members:)
numpydoc_class_members_toctree = False

html_theme = "alabaster"
html_title = "mcsmatch API reference"
html_theme_options = {"description": "Distinctive place recognition in 2D laser scans"}
