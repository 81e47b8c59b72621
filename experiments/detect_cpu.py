"""CPU of the per-scan object detection, for paired before/after runs (issue 11 item 5).

Seeds 0 and 9 of the simulated corridor with objects, every 35th scan (21 scans each): the
process CPU time of ``detect_objects`` per scan (simulation excluded). Run it on two trees
alternately (old, new, old, new) under the same load and compare the ratio:

    PYTHONPATH=OLD python experiments/detect_cpu.py old
    PYTHONPATH=NEW python experiments/detect_cpu.py new
"""

from __future__ import annotations

import math
import sys
import time


def main(argv=None) -> int:
    from mcsmatch.detection import detect_objects
    from mcsmatch.objects import default_database
    from mcsmatch.simulator import object_world, simulate_run

    label = (argv if argv is not None else sys.argv[1:]) or ["run"]
    db = default_database()
    out = []
    for seed in (0, 9):
        world = object_world(seed=seed)
        scans = simulate_run(seed=seed, world=world).scans[::35]
        t = time.process_time()
        for s in scans:
            detect_objects(s, db, min_score=-math.inf, explain=[])
        out.append((time.process_time() - t) / len(scans))
    print(label[0], " ".join(f"{x:.3f}" for x in out), f"mean {sum(out) / len(out):.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
