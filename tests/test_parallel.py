"""The chunk runner (mcsmatch.parallel) on a real dask LocalCluster: what a CLI user sees."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

pytest.importorskip("dask.distributed")

_RUN = textwrap.dedent("""
    import logging
    logging.basicConfig(level=logging.{level}, format="%(levelname)s %(name)s: %(message)s")
    from mcsmatch.parallel import Runner, _sum_chunk
    import distributed  # noqa: F401  (its import sets its loggers up)
    before = logging.getLogger("distributed").level
    with Runner(jobs=2) as runner:
        print(runner.map(_sum_chunk, [[1, 2], [3]], context=10))
    print(logging.getLogger("distributed").level == before)
""")


@pytest.mark.slow
def test_a_local_cluster_prints_nothing_unless_asked():
    """As the CLI configures logging (root at WARNING), a run on a LocalCluster writes nothing
    to stderr; dask's INFO chatter (forty lines per `loops --jobs 2` run) is kept for -v."""
    quiet = subprocess.run([sys.executable, "-c", _RUN.format(level="WARNING")],
                           capture_output=True, text=True, timeout=120)
    assert quiet.returncode == 0, quiet.stderr
    assert quiet.stdout.splitlines() == ["[13, 13]", "True"]  # dask's logger level restored
    assert quiet.stderr == ""
    chatty = subprocess.run([sys.executable, "-c", _RUN.format(level="INFO")],
                            capture_output=True, text=True, timeout=120)
    assert chatty.returncode == 0 and "INFO distributed.scheduler" in chatty.stderr
