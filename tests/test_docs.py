"""The Sphinx documentation builds without warnings, offline, with a page per method."""

import inspect
import re
import subprocess
import sys
from html import unescape
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def html(tmp_path_factory):
    pytest.importorskip("sphinx")
    pytest.importorskip("numpydoc")
    out = tmp_path_factory.mktemp("docs")
    result = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html", "-d",
         str(out / "doctrees"), str(ROOT / "docs"), str(out / "html")],
        capture_output=True, text=True, cwd=ROOT,
    )
    assert result.returncode == 0, result.stderr + result.stdout
    return out / "html"


def test_docs_build_without_warnings(html):
    assert (html / "index.html").is_file()
    assert (html / "own_data.html").is_file()


def _text(path):
    return unescape(re.sub(r"<[^>]+>", "", path.read_text(encoding="utf-8")))


def _public_methods(cls):
    return sorted(name for name, member in inspect.getmembers(cls)
                  if not name.startswith("_") and callable(member)
                  and not inspect.isclass(member))


@pytest.mark.parametrize("name", ["StableLPVRegressor", "SEDSRegressor", "HMMLPVSequencer"])
def test_every_public_method_has_its_own_page(html, name):
    import lpv_estimators

    cls = getattr(lpv_estimators, name)
    methods = _public_methods(cls)
    expected = {"fit", "predict", "predict_proba", "score", "simulate", "max_stable_step",
                "from_policy", "set_fit_request", "set_score_request", "get_params"}
    assert expected <= set(methods)
    class_page = (html / "generated" / f"lpv_estimators.{name}.html").read_text()
    for method in methods:
        page = html / "generated" / f"lpv_estimators.{name}.{method}.html"
        assert page.is_file(), f"no page for {name}.{method}"
        assert f'href="lpv_estimators.{name}.{method}.html#' in class_page, method
        text = _text(page)
        # the signature with every parameter, e.g. simulate(x0, *, dt=None, n_steps=None, ...)
        for param in inspect.signature(getattr(cls, method)).parameters:
            if param not in ("self", "kwargs", "args"):
                assert param in text, f"{name}.{method}: parameter {param} not shown"


def test_simulate_pages_document_their_arguments_and_outputs(html):
    generated = html / "generated"
    lpv = _text(generated / "lpv_estimators.StableLPVRegressor.simulate.html")
    for word in ("dt", "n_steps", "method", "rk4", "(n_starts, n_steps + 1, n_state_)"):
        assert word in lpv, word
    hmm = _text(generated / "lpv_estimators.HMMLPVSequencer.simulate.html")
    for word in ("perturbation", "min_rate", "switch_tol", "trajectory", "subtasks",
                 "corrected", "Returns"):
        assert word in hmm, word
    fit = _text(generated / "lpv_estimators.StableLPVRegressor.fit.html")
    assert "sequence_ids" in fit and "Parameters" in fit


def test_pages_need_no_network(html):
    """Scripts and style sheets are local; the math is rendered by the bundled MathJax."""
    external = re.compile(r"<(?:script|link)[^>]+(?:src|href)=\"(?:https?:)?//", re.I)
    for page in html.rglob("*.html"):
        assert not external.search(page.read_text(encoding="utf-8")), page.name
    guide = (html / "user_guide.html").read_text(encoding="utf-8")
    assert 'src="_static/mathjax/tex-chtml.js' in guide
    assert (html / "_static" / "mathjax" / "tex-chtml.js").stat().st_size > 500_000
    fonts = html / "_static" / "mathjax" / "output" / "chtml" / "fonts" / "woff-v2"
    assert len(list(fonts.glob("*.woff"))) >= 20
    assert (html / "_static" / "lpv.css").is_file()


def _literal_block(page, first_line):
    """The literal block of ``docs/<page>`` that starts at ``first_line``, dedented."""
    text = (ROOT / "docs" / page).read_text(encoding="utf-8")
    lines = []
    for line in text[text.index(first_line):].splitlines():
        if line and not line.startswith("    "):
            break
        lines.append(line[4:])
    return "\n".join(lines)


def test_the_sequence_snippet_states_todays_numbers():
    """The numbers in the comments of the first snippet of ``sequences.rst`` are a run's."""
    import numpy as np

    code = _literal_block("sequences.rst", "    import numpy as np\n    from lpv_estimators import")
    namespace = {}
    exec(code, namespace)
    seq, model, labels = namespace["seq"], namespace["model"], namespace["labels"]
    n_demos, n_samples = re.search(r"# (\d+) demonstrations, (\d+) samples", code).groups()
    assert (len(np.unique(seq.sequence_ids)), len(seq.data)) == (int(n_demos), int(n_samples))
    accuracy = re.search(r"# ([0-9.]+) in this example", code).group(1)
    assert f"{(labels == seq.subtasks).mean():.3f}" == accuracy
    errors = re.search(r"# ([0-9.]+), ([0-9.]+) and ([0-9.]+) mm", code).groups()
    distances = np.linalg.norm(model.attractors_ - seq.attractors, axis=1)
    assert [f"{d:.2g}" for d in distances] == [f"{float(e):.2g}" for e in errors]


def _sci(x):
    """``1e-09`` -> ``1e-9``, ``1e+12`` -> ``1e12``: how the pages write a tolerance."""
    return f"{x:.0e}".replace("e-0", "e-").replace("e+", "e")


def test_the_export_page_states_the_readers_limits_and_tolerances():
    """The limits table and the tolerances of docs/export.rst are the reader's constants."""
    from lpv_estimators import export, policy
    from lpv_estimators.policy import json_values, schema, schema_blocks

    text = (ROOT / "docs" / "export.rst").read_text(encoding="utf-8")
    for name in ("MAX_STATE", "MAX_ALPHA", "MAX_FEATURES", "MAX_COMPONENTS", "MAX_SUBTASKS",
                 "MAX_NUMBERS", "MAX_WARP_STEPS"):
        row = re.search(rf"^``{name}``\s+([0-9,]+)\s", text, flags=re.M)
        assert row, f"{name} is not in the limits table"
        assert int(row.group(1).replace(",", "")) == getattr(policy, name), name
    assert re.search(r"^``max_bytes``\s+64 MiB\s", text, flags=re.M)
    assert export.MAX_BYTES == 64 * 2**20
    for phrase in (f"summing to 1 to ``{_sci(json_values._SUM_TOL)}``",
                   f"symmetric (to ``{_sci(json_values._SYM_TOL)}`` relative)",
                   f"condition number above ``{_sci(schema_blocks._MAX_CONDITION)}``",
                   f"(eq. 21, to ``{_sci(schema.EQ_TOL)}`` relative)",
                   f"(more than ``{_sci(schema.ROUNDING)}`` of the largest eigenvalue"):
        assert phrase in " ".join(text.split()), phrase
    assert f"``schema_version`` {schema.SCHEMA_VERSION}" in text or \
        f"version {schema.SCHEMA_VERSION}" in text


def test_architecture_names_the_home_of_every_equation():
    """docs/architecture.rst: every dotted name it gives as an equation's home exists (a
    rename that forgets the page fails here)."""
    from .test_docstrings import _resolves

    text = (ROOT / "docs" / "architecture.rst").read_text()
    names = set(re.findall(r"``(lpv_estimators(?:\.\w+)+)``", text))
    assert len(names) > 30
    missing = [name for name in sorted(names) if not _resolves(name)]
    assert not missing, f"architecture.rst names what does not exist: {missing}"
    # the fast variants it names are attributes of their reference's module
    from lpv_estimators.policy import mixture
    for variant in ("velocity_one", "prepared_velocity", "velocity_and_log_density"):
        assert f"``{variant}``" in text and hasattr(mixture, variant)
