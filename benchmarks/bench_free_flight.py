"""The free-flight fit on simulated tracks whose truth is known: launch velocity error and
the coverage of its 2σ, against a plain whole-track fit that ignores the wobble.

Each track: 250–500 frames at 12,500 fps, a launch speed of 0.5–5 m/s in a random
direction, gravity, a centre that wobbles at a spin rate of 100–600 rad/s (and its
harmonic) with an amplitude of 0–0.5 mm, 0.02 mm of noise (``tests/tracking/test_free_flight.py``
draws them the same way).

Run: ``.venv/bin/python -m benchmarks.bench_free_flight [--tracks 100] [--seed 11]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.stats import chi2

from fragtrack.tracking.free_flight import fit_free_flight

FPS = 12_500.0
GRAVITY = np.array([0.0, 9810.0, 0.0])


def simulated_track(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Times, measured centres and the true launch velocity of one track."""
    frames = int(rng.integers(250, 500))
    spin, wobble_mm = rng.uniform(100.0, 600.0), rng.uniform(0.0, 0.5)
    t = np.arange(frames) / FPS
    v0 = rng.normal(size=3)
    v0 *= rng.uniform(500.0, 5000.0) / np.linalg.norm(v0)
    phase = rng.uniform(0.0, 2.0 * np.pi)
    first, second = rng.normal(size=(2, 3)) * wobble_mm / np.sqrt(3.0)
    wobble = np.outer(np.cos(spin * t + phase), first) + np.outer(
        np.sin(2.0 * spin * t + 2.0 * phase), 0.5 * second
    )
    centre = np.array([5.0, -3.0, 300.0]) + np.outer(t, v0) + 0.5 * np.outer(t**2, GRAVITY)
    return t, centre + wobble + rng.normal(scale=0.02, size=centre.shape), v0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tracks", type=int, default=100)
    parser.add_argument("--seed", type=int, default=11)
    args = parser.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    errors, plain, inside, seconds, ellipsoid = [], [], [], [], []
    for _ in range(args.tracks):
        t, centres, v0 = simulated_track(rng)
        start = time.perf_counter()
        fit = fit_free_flight(t, centres, GRAVITY, fps=FPS)
        seconds.append(time.perf_counter() - start)
        errors.append(np.linalg.norm(fit.velocity_mm_s - v0) / np.linalg.norm(v0))
        inside.append(np.abs(fit.velocity_mm_s - v0) <= 2.0 * fit.velocity_sigma_mm_s)
        offset = fit.velocity_mm_s - v0
        velocity_covariance = fit.covariance[3:, 3:]
        ellipsoid.append(float(offset @ np.linalg.solve(velocity_covariance, offset)))
        design = np.column_stack([np.ones_like(t), t])
        coefficients, *_ = np.linalg.lstsq(
            design, centres - 0.5 * np.outer(t**2, GRAVITY), rcond=None
        )
        plain.append(np.linalg.norm(coefficients[1] - v0) / np.linalg.norm(v0))
    errors, plain = 100.0 * np.array(errors), 100.0 * np.array(plain)
    print(f"{args.tracks} tracks (seed {args.seed})")
    print(
        f"launch velocity vector error: median {np.median(errors):.4f} %, 90th percentile "
        f"{np.percentile(errors, 90):.3f} %; plain whole-track fit {np.median(plain):.3f} % "
        f"/ {np.percentile(plain, 90):.3f} %"
    )
    inside = np.array(inside)
    # the 3-D region a Gaussian falls in as often as one component falls within ±2σ (95.45 %)
    bound = chi2.ppf(0.9545, df=3)
    print(
        f"components within 2σ: {np.mean(inside):.3f} (Gaussian 0.954); fragments with all "
        f"three within 2σ: {np.mean(inside.all(axis=1)):.3f} (Gaussian 0.870); true velocity "
        f"inside the 95.45 % ellipsoid: {np.mean(np.array(ellipsoid) <= bound):.3f}; "
        f"fit {np.mean(seconds) * 1000:.0f} ms"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
