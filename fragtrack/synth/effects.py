"""What happens between the scene and the file: dust, exposure, sensor noise, quantization."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter

from fragtrack.errors import InputError

BIT_DEPTHS = (8, 12, 16)


@dataclass(frozen=True, eq=False)
class DustCloud:
    """Translucent dust drifting across one camera's view (in front of the fragments).

    A smooth random density field larger than the image is shifted by ``drift_px_per_frame``
    each frame and cross-faded with a second field, so that the cloud drifts and evolves;
    its opacity is ``max_opacity · clip((density − threshold) / (1 − threshold), 0, 1)``.

    Attributes
    ----------
    fields : (2, H + 2M, W + 2M) ndarray of float32
        Two density fields in 0–1, with margin ``M`` for the drift.
    drift_px_per_frame : (2,) ndarray
        Drift (du, dv) in pixels per frame.
    margin_px : int
    period_frames : float
        Frames of one cross-fade cycle between the two fields.
    tint : float
        Radiance of the dust (bright grey: lit dust scatters light).
    max_opacity, threshold : float
    """

    fields: np.ndarray
    drift_px_per_frame: np.ndarray
    margin_px: int
    period_frames: float
    tint: float
    max_opacity: float = 0.55
    threshold: float = 0.45

    def opacity(self, frame: int, height: int, width: int) -> np.ndarray:
        """(H, W) opacity of the dust in frame ``frame``."""
        margin = self.margin_px
        shift = self.drift_px_per_frame * frame
        du = int(np.clip(np.round(margin - shift[0]), 0, 2 * margin))
        dv = int(np.clip(np.round(margin - shift[1]), 0, 2 * margin))
        weight = 0.5 + 0.5 * np.cos(2.0 * np.pi * frame / self.period_frames)
        density = (
            weight * self.fields[0, dv : dv + height, du : du + width]
            + (1.0 - weight) * (self.fields[1, dv : dv + height, du : du + width])
        )
        alpha = (density - self.threshold) / (1.0 - self.threshold)
        return (self.max_opacity * np.clip(alpha, 0.0, 1.0)).astype(np.float32)

    def apply(self, radiance: np.ndarray, frame: int) -> np.ndarray:
        """``radiance`` seen through the dust in frame ``frame``."""
        alpha = self.opacity(frame, *radiance.shape)
        return (radiance * (1.0 - alpha) + self.tint * alpha).astype(np.float32)


def make_dust(
    rng: np.random.Generator, height: int, width: int, frames: int, *, tint: float
) -> DustCloud:
    """Draw a dust cloud for a view of ``height × width`` over ``frames`` frames.

    The cloud's blobs are ~1/8 of the image across; it drifts by up to a quarter of the image
    over the recording.
    """
    if height < 1 or width < 1 or frames < 1:
        raise InputError(
            f"is {height}×{width}, {frames} frames", field="size", expected="positive sizes"
        )
    scale = max(height, width)
    drift = rng.uniform(-0.25, 0.25, size=2) * scale / max(frames, 1)
    margin = int(np.ceil(np.abs(drift).max() * frames)) + 1
    sigma = scale / 16.0
    fields = []
    for _ in range(2):
        noise = gaussian_filter(
            rng.standard_normal((height + 2 * margin, width + 2 * margin)).astype(np.float32),
            sigma=sigma,
            mode="wrap",
        )
        noise = (noise - noise.mean()) / max(float(noise.std()), 1e-12)
        fields.append(np.clip(0.5 + 0.25 * noise, 0.0, 1.0))
    return DustCloud(
        fields=np.stack(fields).astype(np.float32),
        drift_px_per_frame=drift,
        margin_px=margin,
        period_frames=float(max(frames, 2)) * rng.uniform(0.8, 1.6),
        tint=float(tint),
    )


def expose(
    radiance: np.ndarray,
    *,
    gain: float,
    bit_depth: int,
    noise_sigma: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """Sensor: scale radiance to full-scale fractions, add noise, quantize.

    Parameters
    ----------
    radiance : (H, W) ndarray
        Scene radiance.
    gain : float
        Full-scale fraction per unit radiance.
    bit_depth : {8, 12, 16}
        Output depth; 8 bit gives uint8 0–255, 12 bit uint16 0–4095, 16 bit uint16 0–65535.
    noise_sigma : float
        Standard deviation of the additive Gaussian read noise, as a fraction of full scale,
        plus shot noise of the same size at full scale (σ² = σ₀²(1 + signal)).
    rng : numpy.random.Generator

    Returns
    -------
    (H, W) ndarray of uint8 or uint16
    """
    if bit_depth not in BIT_DEPTHS:
        raise InputError(f"is {bit_depth}", field="bit_depth", expected=str(list(BIT_DEPTHS)))
    if noise_sigma < 0:
        raise InputError(f"is {noise_sigma}", field="noise_sigma", expected="≥ 0")
    signal = np.clip(radiance * np.float32(gain), 0.0, 1.0)
    if noise_sigma > 0:
        noise = rng.standard_normal(signal.shape, dtype=np.float32)
        signal = signal + np.float32(noise_sigma) * np.sqrt(1.0 + signal) * noise
    full = float(2**bit_depth - 1)
    counts = np.clip(np.rint(signal * np.float32(full)), 0.0, full)
    return counts.astype(np.uint8 if bit_depth == 8 else np.uint16)
