"""The clock the matchers' time limits are read on (``mcsmatch._deadline``): wall or CPU.

A batch run (``evaluate``, ``loops``, ``localise``...) must give the same answers on a busy
machine as on a quiet one. On the wall clock a loaded machine cuts matches short (measured at
stop 22: 13 of 150 CSAIL revisit pairs cut, and their results changed, beside four busy
processes); on the CPU clock a thread that waits for a core does not spend its limit. The
tests pretend the machine is very slow by making the wall clock run fast, so they do not depend
on the real load.
"""

from __future__ import annotations

import threading
import time
from functools import partial

import numpy as np
import pytest

import mcsmatch
from mcsmatch import _deadline
from mcsmatch._deadline import clock_name, deadline_clock, expired, now
from mcsmatch.matching.mcs import MCSMatcher
from mcsmatch.matching.triad import TriadMatcher
from mcsmatch.synthetic import random_scene


def test_waiting_does_not_spend_a_cpu_limit_but_work_does():
    with deadline_clock("cpu"):
        deadline = now() + 0.05
        time.sleep(0.2)                     # 0.2 s of wall, no CPU
        assert not expired(deadline)
        give_up = time.perf_counter() + 20.0
        while not expired(deadline):        # 0.05 s of work
            assert time.perf_counter() < give_up, "the CPU deadline never passed"
    deadline = now() + 0.05                 # the wall clock again, outside the block
    time.sleep(0.1)
    assert expired(deadline)


def test_the_clock_is_the_calling_threads_own():
    seen = []
    with deadline_clock("cpu"):
        worker = threading.Thread(target=lambda: seen.append(clock_name()))
        worker.start()
        worker.join()
        assert clock_name() == "cpu"
    assert seen == ["wall"] and clock_name() == "wall"
    assert mcsmatch.deadline_clock is deadline_clock


def test_an_unknown_clock_is_refused():
    with pytest.raises(ValueError, match="deadline clock must be one of"):
        with deadline_clock("gpu"):
            pass
    with pytest.raises(ValueError, match="deadline clock must be one of"):
        _deadline.set_deadline_clock("monotonic")
    assert clock_name() == "wall"


@pytest.fixture
def racing_wall_clock(monkeypatch):
    """The wall clock runs 1,000 times fast: a 1 s limit is 1 ms of real time, as on a
    machine far too loaded for the matchers' planned rates."""
    real = time.perf_counter
    monkeypatch.setitem(_deadline.CLOCKS, "wall", lambda: 1000.0 * real())


def _answer(r):
    T = None if r.T_ref_query is None else (r.T_ref_query.x, r.T_ref_query.y, r.T_ref_query.theta)
    return r.accepted, r.n_matched, T, r.correspondences.tolist()


# the MCS matcher with the pure-Python clique search: the compiled kernel reads its own clock
# (the real one, which this test cannot make race)
@pytest.mark.parametrize("matcher", [TriadMatcher, partial(MCSMatcher, solver="bitset")],
                         ids=["triad", "mcs-bitset"])
def test_on_the_cpu_clock_a_slow_machine_gets_the_unlimited_answer(matcher, racing_wall_clock):
    s = random_scene(40, outlier_ratio=0.5, sigma=0.03, rng=7)
    unlimited = matcher(time_limit=None).match(s.ref, s.query)
    assert unlimited.accepted and "timed_out" not in unlimited.info and unlimited.optimal
    limited = matcher(time_limit=1.0)
    limited.warm_up()
    on_wall = limited.match(s.ref, s.query)
    # the racing wall clock cuts the match (the property the CPU clock must remove): a clique
    # search cut short is not optimal, a triad step cut short says so in ``timed_out``
    assert on_wall.optimal is False
    with deadline_clock("cpu"):
        on_cpu = limited.match(s.ref, s.query)
    assert "timed_out" not in on_cpu.info and on_cpu.optimal
    assert _answer(on_cpu) == _answer(unlimited)
    d = np.hypot(on_cpu.T_ref_query.x - s.T_ref_query.x, on_cpu.T_ref_query.y - s.T_ref_query.y)
    assert d < 0.2


def test_the_batch_commands_run_on_the_cpu_clock_and_capture_on_the_wall(monkeypatch):
    from mcsmatch.cli import WALL_CLOCK_COMMANDS, main
    from mcsmatch.cli import devices as devices_cli
    from mcsmatch.cli import match as match_cli

    seen = {}
    def recorder(command):
        def run(args):
            seen[command] = clock_name()
            return 0
        return run

    monkeypatch.setattr(match_cli, "run", recorder("match"))
    monkeypatch.setattr(devices_cli, "run_capture", recorder("capture"))
    assert main(["match", "sim", "0", "1"]) == 0
    assert main(["capture", "--port", "/dev/null", "--protocol", "hokuyo",
                 "--out", "/tmp/mcsmatch-never-written.log"]) == 0
    assert seen == {"match": "cpu", "capture": "wall"}
    assert WALL_CLOCK_COMMANDS == {"capture"}
    assert clock_name() == "wall"


def _clock_of_worker(_: object) -> str:
    return clock_name()


def test_worker_processes_read_the_callers_clock():
    from mcsmatch.cli._common import executor_for

    with deadline_clock("cpu"), executor_for(2) as pool:
        assert list(pool.map(_clock_of_worker, range(4))) == ["cpu"] * 4
    with executor_for(2) as pool:
        assert list(pool.map(_clock_of_worker, range(2))) == ["wall"] * 2


def _clock_of_chunk(context: object, chunk: object) -> str:
    return clock_name()


@pytest.mark.slow
def test_dask_workers_read_the_callers_clock():
    pytest.importorskip("dask.distributed")
    from mcsmatch.parallel import Runner

    with deadline_clock("cpu"), Runner(jobs=2) as runner:
        assert runner.map(_clock_of_chunk, [[0], [1], [2]]) == ["cpu"] * 3
        with deadline_clock("wall"):
            assert runner.map(_clock_of_chunk, [[0]]) == ["wall"]
    with Runner(jobs=1) as runner, deadline_clock("cpu"):
        assert runner.map(_clock_of_chunk, [[0]]) == ["cpu"]


def test_a_kernel_built_from_an_older_source_is_recognised():
    import re
    from pathlib import Path

    from mcsmatch.clique import native

    # no kernel (-1), one built before the version constant (0), this source's (2)
    assert [native.reads_cpu_clock(v) for v in (-1, 0, 2)] == [False, False, True]
    # the Python side and the C source agree on the version (bump both together)
    source = (Path(native.__file__).with_name("_kernel.c")).read_text()
    assert int(re.search(r"#define MCS_KERNEL_VERSION (\d+)", source).group(1)) == \
        native.KERNEL_VERSION
    if native.available():   # the kernel built from this checkout's _kernel.c
        assert native.BUILT_KERNEL_VERSION == native.KERNEL_VERSION
        assert native.reads_cpu_clock(native.BUILT_KERNEL_VERSION)
