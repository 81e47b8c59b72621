"""Issue 12.22: the HTML API reference builds from the docstrings, with warnings as errors.

The same build as ``make docs`` (``docs/conf.py``, ``docs/index.rst``, the autosummary template),
run on copies of those sources so the checkout stays clean and concurrent runs do not collide.
About 20 s: it imports and renders every module of the package.
"""

import os
import pkgutil
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import mcsmatch

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"

pytest.importorskip("sphinx", reason="the dev extras install sphinx")
pytest.importorskip("numpydoc", reason="the dev extras install numpydoc")


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    src = tmp_path_factory.mktemp("docs_src")
    for name in ("conf.py", "index.rst"):
        shutil.copy(DOCS / name, src / name)
    shutil.copytree(DOCS / "_templates", src / "_templates")
    out = src / "_build" / "html"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}
    proc = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b",
                           "html", str(src), str(out)], capture_output=True, text=True, env=env,
                          timeout=300)
    assert proc.returncode == 0, f"sphinx-build failed:\n{proc.stderr[-4000:]}"
    assert proc.stderr.strip() == "", proc.stderr[-4000:]  # -W: no warning at all
    return out


def _public_modules() -> list[str]:
    names = ["mcsmatch"]
    for info in pkgutil.walk_packages(mcsmatch.__path__, "mcsmatch."):
        if not any(part.startswith("_") for part in info.name.split(".")):
            names.append(info.name)
    return names


@pytest.mark.slow
def test_every_public_module_has_a_page(built):
    pages = {p.stem for p in (built / "api").glob("*.html")}
    missing = sorted(set(_public_modules()) - pages)
    assert not missing, f"modules without an API page: {missing}"


@pytest.mark.slow
def test_numpydoc_sections_are_rendered(built):
    """A known function's page shows its signature and its numpydoc sections, not raw text."""
    page = (built / "api" / "mcsmatch.pose.html").read_text()
    assert 'id="mcsmatch.pose.fit_pose"' in page  # the function itself, documented in full
    assert "Parameters" in page and "Returns" in page and "correspondences" in page
    assert "<dl class=\"field-list" in page  # numpydoc turned the sections into field lists
    assert "----------" not in page  # no section underline left as text
    index = (built / "index.html").read_text()
    assert "api/mcsmatch.html" in index


def test_the_package_reaches_its_stages_as_the_readme_says():
    """``mcsmatch.io.open_scans(...)`` as README spells it works after a bare ``import
    mcsmatch``; the entry points are attributes, and ``dir()`` offers no stray imports."""
    import subprocess
    import sys

    code = ("import mcsmatch\n"
            "run = mcsmatch.io.open_scans('sim:1', max_scans=2)\n"
            "f = mcsmatch.extract_features(mcsmatch.open_scans('sim', max_scans=1).scans[0])\n"
            "names = ['open_scans', 'simulate_run', 'Recogniser', 'TopologicalMap', 'find_loops',"
            " 'GlobalMap', 'Localiser', 'detect_objects', 'score_alignment', 'evaluate_run']\n"
            "assert all(callable(getattr(mcsmatch, n)) for n in names)\n"
            "assert set(names) <= set(mcsmatch.__all__) and 'io' in dir(mcsmatch)\n"
            "assert not {'logging', 'annotations'} & set(dir(mcsmatch))\n"
            "print(len(run.scans), f.n_points > 0)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["2", "True"]
