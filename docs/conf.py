"""Sphinx configuration.

Build with warnings as errors::

    python -m sphinx -W -b html docs docs/_build

The pages need no network: MathJax (3.2.2, Apache-2.0) is bundled in
``_static/mathjax`` (only the TeX-to-HTML component and its fonts).
"""

import re

project = "lpv-estimators"
author = "lpv-estimators developers"
extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "numpydoc",
]
templates_path = ["_templates"]
exclude_patterns = ["_build"]

# API pages: one generated page per class (its docstring and a table of its
# methods) and one per public method (docs/_templates/autosummary/class.rst).
autosummary_generate = True
numpydoc_show_class_members = False
numpydoc_show_inherited_class_members = False
numpydoc_class_members_toctree = False

# The methods tables show each docstring's first sentence; "(eq. 6)" does not end it.
import sphinx.ext.autosummary as _autosummary  # noqa: E402

if isinstance(getattr(_autosummary, "WELL_KNOWN_ABBREVIATIONS", None), tuple):
    _autosummary.WELL_KNOWN_ABBREVIATIONS += ("eq.", "eqs.")

# Math rendered by the bundled MathJax, offline.
mathjax_path = "mathjax/tex-chtml.js"

html_theme = "alabaster"
html_show_copyright = False  # no copyright holder to name: the footer showed an empty "©."
html_static_path = ["_static"]
html_css_files = ["lpv.css"]
# page_width is only alabaster's narrow-screen breakpoint here: _static/lpv.css
# sizes the page to the window (up to 1400 px), so that at 1280 px the text
# column is about 1000 px wide.
html_theme_options = {"page_width": "1100px", "sidebar_width": "210px"}


# A fitted attribute's name written bare in a docstring, e.g. "ndarray of
# shape (n_samples, n_state_)", is text: in reStructuredText a word ending in
# "_" is a reference to a link target, an error under -W. Escape the trailing
# underscore outside literals, roles and code.
_LITERAL = re.compile(r"(``.*?``|:[\w:.-]+:`[^`]*`|`[^`]*`_{0,2})")
_BARE_UNDERSCORE = re.compile(r"(?<![\w\\])([A-Za-z]\w*)_(?=[\s,.;:)\]]|$)")


def _escape_line(line):
    parts = _LITERAL.split(line)
    for k in range(0, len(parts), 2):  # even parts are outside literals
        parts[k] = _BARE_UNDERSCORE.sub(r"\1\\_", parts[k])
    return "".join(parts)


def _escape_trailing_underscores(app, what, name, obj, options, lines):
    literal_indent = None
    for i, line in enumerate(lines):
        stripped = line.lstrip()
        indent = len(line) - len(stripped)
        if literal_indent is not None:
            if stripped and indent <= literal_indent:
                literal_indent = None
            else:
                continue
        if not stripped or stripped.startswith((">>>", "...", "..")):
            if stripped.startswith(".. code") or stripped.startswith(".. math"):
                literal_indent = indent
            continue
        lines[i] = _escape_line(line)
        if stripped.endswith("::"):
            literal_indent = indent


def _link_figures_to_full_size(app, doctree):
    """Make every image a link to its full-size file.

    The figures are multi-panel plots scaled down to the text column; their
    labels are only comfortable to read at full size. Sphinx links an image to
    its file when the image has a width (``html_scaled_image_link``), so give
    every image without a size the width the stylesheet gives it anyway.
    """
    from docutils import nodes

    for node in doctree.findall(nodes.image):
        if not any(key in node for key in ("width", "height", "scale")):
            node["width"] = "100%"


def setup(app):
    app.connect("doctree-read", _link_figures_to_full_size)
    # after numpydoc (priority 500), on the reStructuredText it produced
    app.connect("autodoc-process-docstring", _escape_trailing_underscores, priority=600)
