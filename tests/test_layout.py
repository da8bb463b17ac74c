"""The package's layers, read from the import statements of its source files.

``policy`` (numpy only: what a fitted model evaluates) is the ground floor;
``_core`` (QP solver, EM driver, units, input checks, estimator mixins) stands
on it; the models ``lpv``, ``seds`` and ``hmm`` (which reuses LPV-EM) on both;
``export`` reads and writes all of them. ``metrics`` and ``datasets`` stand
apart. An import from a lower floor to a higher one fails here.
"""

import ast
import pickle
import sys
from pathlib import Path

import numpy as np
import pytest

import lpv_estimators
from lpv_estimators import SEDSRegressor, StableLPVRegressor
from lpv_estimators._compat import RENAMED
from lpv_estimators.datasets import load_lasa

PACKAGE = Path(lpv_estimators.__file__).parent

#: what each part may import from the package (itself always)
MAY_IMPORT = {
    "policy": set(),
    "metrics": set(),
    "datasets": set(),
    "_core": {"policy"},
    "lpv": {"_core", "policy", "metrics"},
    "seds": {"_core", "policy"},
    "hmm": {"lpv", "_core", "policy"},
    "pose": {"lpv", "hmm", "_core", "policy"},
    "export": {"lpv", "hmm", "seds", "pose", "_core", "policy"},
    "plotting": {"policy"},
}
TOP_LEVEL = {"__init__", "_compat"}  # the public names and the old module paths


def _part(path):
    """The part (first path component under the package) a source file belongs to."""
    rel = path.relative_to(PACKAGE)
    return rel.parts[0] if len(rel.parts) > 1 else rel.stem


def _imports(path, source=None):
    """``(module, level)`` of every import in ``path`` (or ``source``), also inside functions."""
    tree = ast.parse(path.read_text() if source is None else source, filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, 0
        elif isinstance(node, ast.ImportFrom):
            if node.level and not node.module:  # from . import x: each name is a module
                for alias in node.names:  # (but __version__ is the package's metadata)
                    if not alias.name.startswith("__"):
                        yield alias.name, node.level
            else:
                yield node.module, node.level


def _package_part(path, module, level):
    """The part of the package an import names, or None for another distribution."""
    if level == 0:
        head, _, rest = module.partition(".")
        return rest.split(".")[0] if head == "lpv_estimators" and rest else \
            (None if head != "lpv_estimators" else "__init__")
    base = path.relative_to(PACKAGE).parent.parts[: len(path.relative_to(PACKAGE).parent.parts)
                                                   - (level - 1)]
    target = list(base) + (module.split(".") if module else [])
    return target[0] if target else "__init__"


SOURCES = sorted(p for p in PACKAGE.rglob("*.py"))


def test_every_source_file_has_a_part():
    parts = {_part(p) for p in SOURCES}
    assert parts <= set(MAY_IMPORT) | TOP_LEVEL, parts - set(MAY_IMPORT) - TOP_LEVEL


def _violations(path, source=None):
    """The imports of ``path`` that its part may not make."""
    part = _part(path)
    if part in TOP_LEVEL:
        return []
    allowed = MAY_IMPORT[part] | {part}
    return [f"{part} imports {target} ({module!r}, level {level})"
            for module, level in _imports(path, source)
            if (target := _package_part(path, module, level)) is not None
            and target not in allowed]


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_imports_point_down(path):
    assert _violations(path) == []


@pytest.mark.parametrize("path", sorted((PACKAGE / "policy").rglob("*.py")),
                         ids=lambda p: p.name)
def test_policy_imports_only_numpy_and_the_standard_library(path):
    copied_beside = {p.stem for p in path.parent.glob("*.py")}  # the stand-alone copy's
    for module, level in _imports(path):
        if level == 0:
            head = module.split(".")[0]
            assert head == "numpy" or head in sys.stdlib_module_names \
                or head in copied_beside, module


@pytest.mark.parametrize("line", [
    "from ..lpv.em import LPVParams",              # relative, up two floors
    "from lpv_estimators.hmm import estimator",    # absolute
    "def f():\n    from .. import export",         # inside a function
])
def test_an_upward_import_is_caught(line):
    """The check itself: ``_core`` importing a model or export is reported."""
    assert _violations(PACKAGE / "_core" / "units.py", line)
    assert _violations(PACKAGE / "_core" / "units.py", "from ..policy import fitted") == []


def test_old_module_paths_load_old_pickles():
    """A pickle that names the flat private modules of 0.2.0 (``lpv_estimators._lpv``,
    ``lpv_estimators._policy``, ...) still loads, and predicts the same."""
    lasa = load_lasa("Angle", subsample=20)
    models = [StableLPVRegressor(n_components=2, warp=2, max_iter=5, random_state=0),
              SEDSRegressor(n_components=2, max_iter=5, random_state=0)]
    for model in models:
        model.fit(lasa.data, lasa.target)
        text = pickle.dumps(model, protocol=0)        # module names as plain text lines
        for old, new in RENAMED.items():
            text = text.replace(f"lpv_estimators.{new}\n".encode(),
                                f"lpv_estimators.{old}\n".encode())
        assert b"lpv_estimators._lpv\n" in text or b"lpv_estimators._seds\n" in text
        assert b"lpv_estimators._policy" in text
        loaded = pickle.loads(text)
        np.testing.assert_array_equal(loaded.predict(lasa.data), model.predict(lasa.data))


def test_renamed_modules_point_at_the_code():
    import importlib

    for old, new in RENAMED.items():
        module = importlib.import_module(f"lpv_estimators.{old}")
        assert module is importlib.import_module(f"lpv_estimators.{new}")
        # the module keeps its own identity (a relative import in it would warn otherwise)
        assert module.__spec__.name == module.__name__ == f"lpv_estimators.{new}"
