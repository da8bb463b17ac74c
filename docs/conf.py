"""Sphinx configuration: build with ``sphinx-build -W -b html docs docs/_build``."""

project = "lpv-estimators"
author = "lpv-estimators developers"
extensions = ["sphinx.ext.autodoc", "sphinx.ext.autosummary", "numpydoc"]
autosummary_generate = True
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
exclude_patterns = ["_build"]
html_theme = "alabaster"
numpydoc_show_inherited_class_members = False
