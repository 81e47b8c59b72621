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
