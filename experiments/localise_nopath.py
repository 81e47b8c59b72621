"""How strict the scan alone must be when a query has no path (issue 11, a log without odometry).

Reads the per-query records of ``mcsmatch localise LOG --history 0 --out DIR`` runs (the scan
alone, every query) and applies stricter acceptance rules to them afterwards: an accepted answer
stays accepted when its map fit reaches ``F``, its fit beats the best rival pose's (more than
1 m / 0.2 rad away) by ``M``, its sensor-model score reaches ``S`` and it verifies ``N``
features (the recorded ``fit``, ``rival_fit``, ``score``, ``n_matched``; a stricter threshold
only removes answers, so this is what the localiser gives with that rule). Prints, for each
false-rate limit, the rule with the highest summed success over the logs given whose false rate
stays within the limit on every one of them, and then that rule on the ``--check`` logs (held
out: run once). The default of :attr:`mcsmatch.localisation.LocaliseParams.nopath_min_fit` came
from this search on Intel, ACES and CSAIL.

    mcsmatch localise ../shared/datasets/carmen/LOG-corrected.log.gz --history 0 --json \
        --out DIR/LOG
    python experiments/localise_nopath.py DIR/{intel,aces,csail}/localise.json \\
        --check DIR/orebro/localise.json
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path

import numpy as np


def apply_rule(recs: list[dict], F: float, M: float, S: float, N: int
               ) -> tuple[float, float, int]:
    """Success (correct / queries), false rate (wrong / localised) and localised answers."""
    acc = ok = 0
    for r in recs:
        if not r["accepted"]:
            continue
        rival = r["rival_fit"] if r["rival_fit"] is not None else 0.0
        score = r["score"] if r["score"] is not None else -np.inf
        # every recorded answer passed the scan-alone rules (fit 0.7, margin 0.03, score 0,
        # 3 features or one oriented correspondence): a rule only adds stricter thresholds
        if (r["fit"] >= F and r["fit"] - rival >= M and score >= S
                and (N <= 3 or r["n_matched"] >= N)):
            acc += 1
            ok += bool(r["correct"])
    return ok / max(len(recs), 1), (acc - ok) / max(acc, 1), acc


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("records", nargs="+", help="localise.json of --history 0 runs")
    ap.add_argument("--check", nargs="*", default=[],
                    help="held-out logs' localise.json, checked with the chosen rule (default: "
                    "none)")
    ap.add_argument("--matcher", default="single",
                    help="whose records: single, mcs or triad (default single)")
    ap.add_argument("--limits", nargs="*", type=float, default=[0.01, 0.02, 0.05],
                    help="false-rate limits to search rules at (default 0.01 0.02 0.05)")
    a = ap.parse_args(argv)

    def load(path: str) -> tuple[str, list[dict]]:
        out = json.loads(Path(path).read_text())
        return out["results"][0]["log"] or path, out["records"][a.matcher]

    logs = [load(p) for p in a.records]
    checks = [load(p) for p in a.check]
    grid = itertools.product(np.round(np.arange(0.70, 0.97, 0.02), 2),
                             np.round(np.arange(0.03, 0.50, 0.02), 2),
                             (0.0, 0.25, 0.5, 0.75, 1.0), (3, 4, 5, 6, 8, 10, 12, 15, 20))
    rows = [(rule, [apply_rule(recs, *rule) for _, recs in logs]) for rule in grid]
    fmt = "{}: {:.1%} correct, {:.1%} false ({} localised)"
    base = (0.7, 0.03, 0.0, 3)  # the scan-alone defaults (min_fit, ambiguity_margin, ...)
    print("scan-alone rules", base, "; ".join(
        fmt.format(n, *apply_rule(r, *base)) for n, r in logs + checks))
    for lim in a.limits:
        # the most successful; of equals, the least strict (the nearest the defaults)
        ok = [((sum(o[0] for o in out), *(-x for x in rule)), rule) for rule, out in rows
              if max(o[1] for o in out) <= lim]
        if not ok:
            print(f"false <= {lim:.0%} on every log: no rule of the grid")
            continue
        rule = max(ok)[1]
        print(f"false <= {lim:.0%} on every log: fit >= {rule[0]}, margin >= {rule[1]}, score "
              f">= {rule[2]}, n >= {rule[3]}: " + "; ".join(
                  fmt.format(n, *apply_rule(r, *rule)) for n, r in logs)
              + ("  | held out: " + "; ".join(fmt.format(n, *apply_rule(r, *rule))
                                              for n, r in checks) if checks else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
