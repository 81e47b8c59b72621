"""The build and set-up: what ``make`` runs, the package metadata, the install layout.

Issues 8.7 (``make test`` runs ruff), 12.16 (a set-up that says what it does, an SPDX licence) and
12.19 (a script beside a clone named ``mcsmatch`` imports the package, not the folder).
"""

import importlib.metadata
import os
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

needs_make = pytest.mark.skipif(shutil.which("make") is None, reason="make is not installed")


def _make_dry_run(tmp_path: Path, *targets: str) -> list[str]:
    """The commands ``make`` would run for ``targets`` in a fresh environment (nothing runs)."""
    venv = tmp_path / "venv"
    out = subprocess.run(["make", "-n", "-C", str(ROOT), f"VENV={venv}", *targets],
                         capture_output=True, text=True, check=True, timeout=60)
    return [line.strip() for line in out.stdout.splitlines() if line.strip()]


@needs_make
def test_make_test_runs_ruff_before_the_suite(tmp_path):
    """Issue 8.7: a lint error fails ``make test`` (CI), not only ``make lint``."""
    lines = _make_dry_run(tmp_path, "test")
    ruff = [i for i, line in enumerate(lines) if re.search(r"ruff check\b", line)]
    suite = [i for i, line in enumerate(lines) if "-m pytest" in line]
    assert ruff and suite and ruff[0] < suite[0]
    for folder in ("mcsmatch", "tests", "experiments", "benchmarks"):
        assert folder in lines[ruff[0]].split()


@needs_make
def test_the_silent_install_is_announced(tmp_path):
    """Issue 12.16: each quiet pip step is preceded by a line saying what it does."""
    lines = _make_dry_run(tmp_path, "demo")
    pip_steps = [i for i, line in enumerate(lines)
                 if "-m pip install" in line and not line.startswith("||")]  # not the fallback
    assert len(pip_steps) == 2  # pip itself, then mcsmatch with its dev extras
    for i in pip_steps:
        said = []  # the echo lines right before this step
        while i > 0 and lines[i - 1].startswith("echo"):
            i -= 1
            said.append(lines[i])
        assert re.search(r"install|upgrad", " ".join(said)), said
    assert any(line.startswith("echo") and "ready" in line for line in lines[pip_steps[-1]:])


def test_project_license_is_an_spdx_string():
    """Issue 12.16: the table form (``{text = ...}``) is deprecated by setuptools (PEP 639)."""
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())
    license_ = meta["project"]["license"]
    assert isinstance(license_, str) and re.fullmatch(r"[A-Za-z0-9.\-+]+", license_)
    # the string form needs setuptools 77, and an older build backend would reject it
    requires = meta["build-system"]["requires"]
    setuptools = [r for r in requires if r.replace(" ", "").startswith("setuptools")]
    assert setuptools, requires
    version = re.search(r">=\s*([0-9]+)", setuptools[0])
    assert version and int(version.group(1)) >= 77


def test_every_dev_tool_make_calls_is_a_declared_dependency():
    """A fresh machine gets ruff, pytest and sphinx from the dev extras alone."""
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())
    dev = {re.split(r"[<>=\[ ]", r, maxsplit=1)[0].lower()
           for r in meta["project"]["optional-dependencies"]["dev"]}
    makefile = (ROOT / "Makefile").read_text()
    for tool, package in (("ruff", "ruff"), ("pytest", "pytest"), ("sphinx", "sphinx"),
                          ("benchmark", "pytest-benchmark")):
        assert tool in makefile and package in dev, (tool, package)
    assert "numpydoc" in dev  # docs/conf.py's extension


def test_a_script_beside_a_clone_named_mcsmatch_imports_the_package(tmp_path):
    """Issue 12.19: run from the folder that holds a clone called ``mcsmatch``.

    Python puts the script's folder first on ``sys.path``, where the clone folder (no
    ``__init__.py``) is a namespace package. setuptools' default editable install resolves the
    real package only after that (a finder at the end of ``sys.meta_path``), so ``import
    mcsmatch`` got the empty folder: "module 'mcsmatch' has no attribute 'match'". The Makefile
    installs in ``editable_mode=compat`` (a ``.pth`` path entry), where a regular package anywhere
    on the path wins over a namespace folder. This checks the environment the suite runs in, as
    ``make`` built it; it needs mcsmatch installed (not only on ``PYTHONPATH``).
    """
    try:
        importlib.metadata.distribution("mcsmatch")
    except importlib.metadata.PackageNotFoundError:
        pytest.skip("mcsmatch is not installed in this interpreter (PYTHONPATH only)")
    (tmp_path / "mcsmatch").symlink_to(ROOT, target_is_directory=True)  # "the clone"
    script = tmp_path / "use_it.py"
    script.write_text("import mcsmatch\nprint(mcsmatch.__file__)\nprint(mcsmatch.match.__name__)\n")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    out = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True,
                         text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    first = out.stdout.splitlines()[0]
    assert first != "None" and Path(first).name == "__init__.py"
    assert Path(first).parent.name == "mcsmatch" and Path(first).parent.parent != tmp_path
