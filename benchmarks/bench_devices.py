"""Throughput of the live-capture path (PROTOCOLS.md §1.9: 500 kbit/s carries 75 scans/s at 1 degree
and 37.5 at 0.5 degree).

Claims measured here (figures go to ``benchmark.extra_info``):

* decoding: CRC check + framing + value decoding of full 361-point SICK B0 telegrams, per
  telegram, fed in 64-byte reads (a USB packet), must exceed 1000 telegrams/s;
* keeping up: one second of a saturated 500 kbit/s LMS stream (50 000 bytes) must be framed and
  decoded in well under a second (``realtime_factor`` = stream seconds per CPU second);
* end to end: reader against the emulator over a pseudo-terminal at 500 kbit/s, scans/s
  delivered versus the mirror limit, for 1 and 0.5 degree;
* SCIP: decoding full 682-step MD replies (URG-04LX, 10 scans/s);
* live recognition (issue 12 item 20): ``capture`` at 500 kbit/s, 0.5 degree, with and without
  the live recogniser of ``capture --map`` (30-place simulated map, MCS, N = 7, no gate, in a
  child process) in the same run: the log rate must stay within 20 % of the rate without
  recognition; the recogniser's own rate and its skipped scans are recorded.

Run: ``.venv/bin/pytest benchmarks/bench_devices.py --benchmark-enable --benchmark-only``.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from mcsmatch.devices import PtyServer, SickLMS2xx, SickLMSEmulator, capture, sick
from mcsmatch.devices import hokuyo as scip


def _telegram(n: int, seed: int = 0) -> bytes:
    rng = np.random.default_rng(seed)
    ranges = rng.uniform(0.5, 30.0, n)
    return sick.build_telegram(sick.encode_measurement(ranges), reply=True)


def _stream(n_values: int, seconds: float, baud: int = 500000) -> bytes:
    """``seconds`` of a saturated line at ``baud``: back-to-back B0 telegrams of distinct scans."""
    frames = []
    total = 0
    k = 0
    while total < seconds * baud / 10:
        f = _telegram(n_values, seed=k)
        frames.append(f)
        total += len(f)
        k += 1
    return b"".join(frames)


def _decode_all(data: bytes, chunk: int = 64) -> int:
    framer = sick.TelegramFramer()
    n = 0
    for i in range(0, len(data), chunk):
        for t in framer.feed(data[i : i + chunk]):
            if isinstance(t, sick.Telegram) and t.command == 0xB0:
                sick.decode_measurement(t)
                n += 1
    return n


def test_crc_361_point_telegram(benchmark):
    frame = _telegram(361)
    benchmark(sick.crc16, frame[:-2])
    if not benchmark.disabled:  # a smoke run (`--benchmark-disable`) has no timings
        benchmark.extra_info["crc_per_s"] = 1.0 / benchmark.stats.stats.mean


def test_decode_361_point_telegrams(benchmark):
    data = _stream(361, 1.0)
    n = data.count(b"\x02\x80\xd6\x02")
    got = benchmark(_decode_all, data)
    assert got == n
    if not benchmark.disabled:
        per_s = n / benchmark.stats.stats.mean
        benchmark.extra_info.update(telegrams=n, telegrams_per_s=round(per_s, 1))


@pytest.mark.parametrize(("n_values", "mirror_hz"), [(181, 75.0), (361, 37.5)])
def test_keep_up_with_500k_stream(benchmark, n_values, mirror_hz):
    seconds = 1.0
    data = _stream(n_values, seconds)
    got = benchmark(_decode_all, data)
    if benchmark.disabled:
        return
    factor = seconds / benchmark.stats.stats.mean
    benchmark.extra_info.update(
        telegrams_in_one_line_second=got,
        line_rate_hz=round(sick.line_rate_hz(n_values, 500000), 1),
        mirror_hz=mirror_hz,
        realtime_factor=round(factor, 1),
        decode_capacity_hz=round(got / benchmark.stats.stats.mean, 1),
    )


@pytest.mark.parametrize(("variant", "mirror_hz"), [((180, 1.0), 75.0), ((180, 0.5), 37.5)])
def test_end_to_end_pty_500k(benchmark, variant, mirror_hz):
    emu = SickLMSEmulator(seed=0)
    with PtyServer(emu) as srv, SickLMS2xx(srv.url, timeout=3.0) as lms:
        lms.connect(baudrate=500000)
        lms.set_variant(*variant)
        lms.start_continuous()
        lms.read_scan()

        def run() -> float:
            t0 = time.monotonic()
            n = 0
            while time.monotonic() - t0 < 2.0:
                lms.read_scan()
                n += 1
            return n / (time.monotonic() - t0)

        rate = benchmark.pedantic(run, rounds=1, iterations=1)
        lms.stop_continuous()
    benchmark.extra_info.update(scans_per_s=round(rate, 1), mirror_hz=mirror_hz,
                                bad_frames=lms.stats.bad_frames)


def test_decode_scip_full_md_reply(benchmark):
    req = scip.parse_scan_request(b"MD0044072501000")
    values = np.random.default_rng(0).integers(20, 5600, req.n_values)
    data = (req.line(0) + b"\n" + scip.encode_line(b"99")
            + scip.encode_line(scip.encode_value(1234, 4))
            + scip.split_data(scip.encode_values(values, 3)) + b"\n")

    def decode() -> int:
        parser = scip.ReplyParser()
        (r,) = parser.feed(data)
        return int(scip.decode_scan_reply(r).values.size)

    assert benchmark(decode) == 682
    if not benchmark.disabled:
        benchmark.extra_info["replies_per_s"] = round(1.0 / benchmark.stats.stats.mean, 1)


def test_live_capture_with_a_recogniser_keeps_logging(benchmark, tmp_path):
    from mcsmatch.cli.devices import live_recogniser
    from mcsmatch.devices import ProcessWorker
    from mcsmatch.recognition import TopologicalMap, choose_places_evenly
    from mcsmatch.simulator import simulate_run

    run = simulate_run(seed=0)
    tmap = TopologicalMap.from_run(run.scans, choose_places_evenly(run.scans, 30),
                                   pose_source="true_pose")
    tmap.save(tmp_path / "map.json.gz")
    recognised = []

    seconds = 5.0
    with PtyServer(SickLMSEmulator(seed=0)) as srv, ProcessWorker(
            live_recogniser, str(tmp_path / "map.json.gz"), "mcs", 7, "none") as child:
        child(run.scans[0])  # started and warm

        def worker(scan) -> None:
            recognised.extend(child(scan))

        plain = capture(srv.url, "sick", tmp_path / "plain.log", baudrate=500000,
                        seconds=seconds)
        live = benchmark.pedantic(
            lambda: capture(srv.url, "sick", tmp_path / "live.log", baudrate=500000,
                            seconds=seconds, worker=worker), rounds=1, iterations=1)
    assert live.worker_done + live.worker_skipped == live.scans
    assert live.scans_per_second >= 0.8 * plain.scans_per_second
    benchmark.extra_info.update(
        places=len(tmap), log_scans_per_s_without=round(plain.scans_per_second, 1),
        log_scans_per_s_with=round(live.scans_per_second, 1),
        recognised_scans_per_s=round(live.worker_per_second, 1),
        skipped=live.worker_skipped, scans=live.scans, mirror_hz=37.5,
        recognitions=len(recognised))
