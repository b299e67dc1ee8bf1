"""How much of its convex hull a fragment fills, per shape family: the lower end of the
interval of a volume carved from views all around a turning fragment.

Silhouettes from every direction carve a body down to no less than the body itself and no
more than its convex hull; a turn about one axis shows fewer directions, so the carved volume
``V_c`` lies between the body's ``V`` and its convex hull's ``V_h``. Its interval is then
``[f V_c − band, V_c + band]`` with ``f`` the smallest, over the families, of each family's
5th percentile of ``V / V_h``: in the family that fills its convex hull least, a body that
fills it less than that is rarer than 1 in 20 (a pooled quantile would be set by the
convex families, which fill it exactly). Measured on the generator's seven families (100
shapes each, volumes log-uniform 100–20 000 mm³, seeds 40000 + 1000·k, not used elsewhere),
and checked by leaving each family out in turn: the figure of the other six, and the share
of the held-out family's fills it covers.

Run: ``.venv/bin/python -m benchmarks.calibrate_carved_fill [--per-family 100]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from fragtrack.synth.shapes import SHAPE_KINDS, random_shape


def fills(kind: str, count: int, seed: int) -> np.ndarray:
    """``V / V_convex_hull`` of ``count`` shapes of a family."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        mesh = random_shape(rng, (100.0, 20_000.0), kind=kind).mesh
        out.append(float(mesh.volume / mesh.convex_hull.volume))
    return np.array(out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--per-family", type=int, default=100)
    parser.add_argument("--quantile", type=float, default=0.05)
    args = parser.parse_args(argv)
    started, load = time.perf_counter(), os.getloadavg()[0]
    table = {
        kind: fills(kind, args.per_family, 40_000 + 1000 * k) for k, kind in enumerate(SHAPE_KINDS)
    }
    print("family        median   5 %      min     held out: f05 of the others, coverage")
    for kind, values in table.items():
        low = min(float(np.quantile(v, args.quantile)) for k, v in table.items() if k != kind)
        print(
            f"{kind:12s} {np.median(values):.4f}  {np.quantile(values, 0.05):.4f}  "
            f"{values.min():.4f}   {low:.4f}, {np.mean(values >= low):.2f}"
        )
    pooled = np.concatenate(list(table.values()))
    figure = min(float(np.quantile(v, args.quantile)) for v in table.values())
    print(
        f"all families: {len(pooled)} shapes; the figure {figure:.4f} covers "
        f"{np.mean(pooled >= figure):.3f} of them (pooled {100 * args.quantile:g} % quantile "
        f"{np.quantile(pooled, args.quantile):.4f})"
    )
    print(f"{platform.node()} load before {load:.2f}; {time.perf_counter() - started:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
