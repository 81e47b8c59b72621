"""``mcsmatch features LOG I``: extract and plot one scan's features."""

from __future__ import annotations

import argparse
import json

from ._common import add_source_arguments


def register(sub) -> None:
    p = sub.add_parser("features", help="extract (and plot) the features of one scan",
                       description="Extract point, edge and line features from scan I of LOG "
                       "(a CARMEN log or 'sim[:SEED]').")
    p.add_argument("log")
    add_source_arguments(p)
    p.add_argument("i", type=int, nargs="?", default=0, help="scan index (default 0)")
    p.add_argument("--plot", metavar="PNG", help="draw the scan and its features into this PNG")
    p.add_argument("--json", action="store_true", help="print the features as JSON")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from ..extraction import extract_features
    from ..features import PointKind
    from ._common import load_scans_from_args, pick

    scan = pick(load_scans_from_args(args), args.i, "scan")
    fs = extract_features(scan)
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from ..plotting import plot_features, plot_scan

        fig, ax = plt.subplots(figsize=(8, 7))
        plot_scan(ax, scan)
        plot_features(ax, fs, numbers=True)
        ax.set_title(f"{args.log} scan {args.i}: {fs}")
        ax.legend(loc="best", fontsize=8)
        fig.savefig(args.plot, dpi=120, bbox_inches="tight")
        plt.close(fig)
    if args.json:
        print(json.dumps({
            "log": args.log, "scan": args.i, "n_beams": scan.n_beams,
            "points": fs.points.tolist(),
            "kinds": [PointKind(k).name.lower() for k in fs.point_kinds],
            "lines": [{"rho": r, "alpha": a, "endpoints": e.tolist(), "residual": s}
                      for r, a, e, s in zip(fs.line_rho.tolist(), fs.line_alpha.tolist(),
                                            fs.line_endpoints, fs.line_residual.tolist())],
        }))
        return 0
    n_edges = int((fs.point_kinds == PointKind.EDGE).sum())
    print(f"scan {args.i} of {args.log}: {scan.n_beams} beams, {int(scan.valid_mask.sum())} valid")
    print(f"  {fs.n_points - n_edges} foreground points, {n_edges} foreground edges, "
          f"{fs.n_lines} lines")
    for k, (p, kind) in enumerate(zip(fs.points, fs.point_kinds)):
        print(f"  [{k:2d}] {PointKind(kind).name.lower():5s} x={p[0]:+7.3f} y={p[1]:+7.3f}")
    for k in range(fs.n_lines):
        print(f"  [{fs.n_points + k:2d}] line  rho={fs.line_rho[k]:6.3f} "
              f"alpha={fs.line_alpha[k]:+.4f} length={fs.line_lengths[k]:.2f} "
              f"rms={fs.line_residual[k]:.4f}")
    if args.plot:
        print(f"  plot written to {args.plot}")
    return 0
