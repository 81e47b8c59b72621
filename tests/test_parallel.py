"""Parallel runs as a CLI user meets them: the dask runner and the CLI's process pool."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time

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


_INTERRUPTED = textwrap.dedent("""
    import os, signal, threading, time
    from mcsmatch.cli._common import executor_for
    t0 = time.monotonic()
    try:
        with executor_for(2) as pool:
            futures = [pool.submit(time.sleep, 3) for _ in range(20)]  # 30 s of work
            threading.Timer(1.0, os.kill, (os.getpid(), signal.SIGINT)).start()
            [f.result() for f in futures]
    except KeyboardInterrupt:
        print("interrupted", sum(f.cancelled() for f in futures), round(time.monotonic() - t0))
""")


def test_ctrl_c_ends_a_process_pool_run_at_once():
    """The CLI's pool (``--jobs N``): Ctrl-C cancels the tasks not started and ends the
    workers, quietly; a plain pool waited for all 20 (30 s here, 158 s of an Intel evaluate)."""
    t0 = time.monotonic()
    out = subprocess.run([sys.executable, "-c", _INTERRUPTED], capture_output=True, text=True,
                         timeout=120)
    wall = time.monotonic() - t0
    assert out.returncode == 0, out.stderr
    word, cancelled, _ = out.stdout.split()
    assert word == "interrupted" and int(cancelled) >= 14  # at most 2 x 3 started
    assert wall < 20 and "Traceback" not in out.stderr, (wall, out.stderr)
