"""The README's library example runs and its claims hold."""

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_python_examples_run():
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert blocks, "the README should hold a library example"
    for code in blocks:
        exec(compile(code, "README.md", "exec"), {})


def test_readme_names_the_two_commands():
    text = README.read_text()
    assert "make demo" in text and "make test" in text


def _benchmarks_section() -> str:
    text = README.read_text()
    start = text.index("## Benchmarks")
    return text[start:text.index("\n## ", start + 1)]


def test_readme_tells_the_two_benches_apart():
    """Issue 12.18: ``make bench`` and ``mcsmatch bench`` are both described, side by side."""
    section = _benchmarks_section()
    table = [line for line in section.splitlines() if line.startswith("|")]
    assert "`make bench`" in table[0] and "`mcsmatch bench`" in table[0]
    rows = {line.split("|")[1].strip(): line.split("|")[2:4] for line in table[2:]}
    assert {"asks", "is", "reports"} <= set(rows)
    # every benchmark file named for `make bench` exists, and `make bench` runs that folder
    files = re.findall(r"`(?:benchmarks/)?(bench_\w+\.py)`", rows["is"][0])
    assert files
    for name in files:
        assert (README.parent / "benchmarks" / name).is_file(), name
    makefile = (README.parent / "Makefile").read_text()
    bench_recipe = makefile[makefile.index("\nbench:"):].split("\n\n")[0]
    assert "pytest benchmarks" in bench_recipe


def test_make_bench_collects_every_benchmark_file():
    """``make bench``'s pytest line finds the benchmarks: pytest collects only ``test_*.py``
    from a folder, so a recipe naming the folder alone ran nothing and exited 5."""
    import glob
    import os
    import shlex
    import subprocess
    import sys

    root = README.parent
    makefile = (root / "Makefile").read_text()
    line = makefile[makefile.index("\nbench:") + 1:].split("\n")[1].strip()
    args = shlex.split(line.replace("$(BIN)/python", sys.executable))
    args = [a for arg in args for a in (sorted(glob.glob(arg, root_dir=root)) or [arg])]
    # not as an xdist worker (make test runs the suite on every core): pytest-benchmark would
    # take this run for one and refuse --benchmark-only
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST_XDIST")}
    out = subprocess.run([*args, "--collect-only", "-q"], cwd=root, capture_output=True,
                         text=True, timeout=300, env=env)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    collected = {line.split("::")[0] for line in out.stdout.splitlines() if "::" in line}
    files = {f"benchmarks/{p.name}" for p in (root / "benchmarks").glob("bench_*.py")}
    assert collected == files


def test_readme_mcsmatch_bench_options_and_outputs_are_real(tmp_path, capsys):
    """What the README says ``mcsmatch bench`` takes and writes is what it takes and writes."""
    from mcsmatch.cli import build_parser, main

    row = {line.split("|")[1].strip(): line.split("|")[3]
           for line in _benchmarks_section().splitlines() if line.startswith("|")}
    sub = build_parser()._subparsers._group_actions[0].choices["bench"]
    known = {opt for action in sub._actions for opt in action.option_strings}
    options = set(re.findall(r"(--[a-z][a-z-]*)", row["options"]))
    assert options and options <= known, options - known
    documented = set(re.findall(r"`(bench\.\w+)`", row["reports"]))
    assert main(["bench", "--features", "6", "--outliers", "0", "--repeats", "1",
                 "--matcher", "triad", "--out", str(tmp_path)]) == 0
    assert "| triad | 6 |" in capsys.readouterr().out
    assert documented == {p.name for p in tmp_path.iterdir()}
