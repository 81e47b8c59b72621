"""``mcsmatch localise`` with any :class:`~mcsmatch.localisation.LocaliseParams` overridden.

How the speed and acceptance defaults of the localiser with a path were compared (issue 11):
the same evaluation as ``mcsmatch localise LOG --map-every K --matcher M --json``
(:func:`mcsmatch.localisation.evaluate_localisation`), one summary line of JSON per log, with
the parameters given as ``name=value`` (numbers).

    python experiments/localise_params.py LOG [LOG ...] --set path_readings=1000 path_refined=6
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def main(argv=None) -> int:
    from mcsmatch.cli.localise import experiment_parser, load_scans
    from mcsmatch.localisation import LocaliseParams, evaluate_localisation

    ap = experiment_parser(__doc__.splitlines()[0])
    ap.add_argument("--matcher", default="single", help="single, mcs or triad (default single)")
    ap.add_argument("--set", nargs="*", default=[], metavar="NAME=VALUE",
                    help="LocaliseParams fields to change (default: none, the defaults)")
    ap.add_argument("--out", default=None,
                    help="write each log's records here (default: not written)")
    a = ap.parse_args(argv)
    kw = {}
    for item in a.set:
        name, _, value = item.partition("=")
        kw[name] = int(value) if value.lstrip("-").isdigit() else float(value)
    params = LocaliseParams(**kw)
    for log in a.logs:
        out = evaluate_localisation(load_scans(log), every=a.map_every,
                                    matchers=a.matcher.split(","), params=params,
                                    log=Path(log).name)
        if a.out:
            folder = Path(a.out)
            folder.mkdir(parents=True, exist_ok=True)
            (folder / f"{Path(log).name.split('.')[0]}.json").write_text(json.dumps(out))
        for s in out["results"]:
            print(json.dumps({**s, "set": kw}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
