"""p95 CPU per query with the piecewise fits now and as before stop 21, alternating (issue 11).

Localises every query of a log (``mcsmatch localise LOG --matcher single``, the default
parameters) ``--rounds`` times with each version of :meth:`Localiser.chain_means`, alternating
in one process, so that the two see the same load: now (poses composed as arrays, each path's
piece readings made once per query) and stop 20's (a :class:`Pose2D` per pose and piece,
``tests/test_localisation_speed.py``'s ``_chain_fits_ref``: the same numbers). Prints the
median and p95 CPU ms per query and the correct / localised counts of each run.

    python experiments/localise_chain_ab.py ../shared/datasets/carmen/csail-corrected.log.gz
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))


def main(argv=None) -> int:
    from test_localisation_speed import _chain_fits_ref

    from mcsmatch.cli.localise import load_scans
    from mcsmatch.localisation import GlobalMap, Localiser, evaluate_localisation

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", help="a CARMEN log with corrected poses (*-corrected.log.gz)")
    ap.add_argument("--rounds", type=int, default=2, help="runs of each version (default 2)")
    a = ap.parse_args(argv)
    scans = load_scans(a.log)
    gmap = GlobalMap.from_scans(scans, every=10)
    now = Localiser.chain_means

    def stop20(self, poses, path, **kw):
        return [f for f, _ in _chain_fits_ref(self, poses, path, **kw)]

    try:
        for k in range(a.rounds):
            for name, fn in (("now", now), ("stop20", stop20)):
                Localiser.chain_means = fn
                s = evaluate_localisation(scans, every=10, matchers=["single"], gmap=gmap,
                                          log=Path(a.log).name)["results"][0]
                print(f"round {k} {name:6s}: CPU ms median {s['median_cpu_ms']:.1f} p95 "
                      f"{s['p95_cpu_ms']:.1f}; {s['correct']} correct of {s['localised']} "
                      f"localised", flush=True)
    finally:
        Localiser.chain_means = now
    return 0


if __name__ == "__main__":
    sys.exit(main())
