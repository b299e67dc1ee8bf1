"""Gaps between fragments in the true instance masks of a synthetic archive's first experiment.

Prints, per camera and pair of fragments, the smallest distance (px) between pixel centres of
the two masks over all frames (a lower bound where the two boxes are > 40 px apart: the box
gap), and per fragment the frames in which it is visible, merged (touching another mask), cut
by the border, and whole and uncut in both views.

Usage: ``.venv/bin/python -m benchmarks.clean_gaps ARCHIVE``
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
from scipy import ndimage

_EXACT_WITHIN_PX = 40


def _pair_gap(mask: np.ndarray, a: int, b: int, boxes: dict[int, tuple[int, ...]]) -> float:
    (av0, av1, au0, au1), (bv0, bv1, bu0, bu1) = boxes[a], boxes[b]
    box_gap = max(bv0 - av1, av0 - bv1, bu0 - au1, au0 - bu1)
    if box_gap > _EXACT_WITHIN_PX:
        return float(box_gap)
    v0, v1 = max(min(av0, bv0) - 1, 0), max(av1, bv1) + 2
    u0, u1 = max(min(au0, bu0) - 1, 0), max(au1, bu1) + 2
    crop = mask[v0:v1, u0:u1]
    return float(ndimage.distance_transform_edt(crop != a)[crop == b].min())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("archive", type=Path)
    experiment = parser.parse_args().archive / "exp-000"
    truth = experiment / "ground_truth"
    projections = pd.read_parquet(truth / "projections.parquet")
    fragments = pd.read_parquet(truth / "fragments.parquet").set_index("fragment_id")
    cameras = sorted(path.name for path in (truth / "masks").iterdir())
    gaps: dict[tuple[str, int, int], float] = {}
    merged: dict[tuple[str, int], set[int]] = {}
    for camera in cameras:
        for path in sorted((truth / "masks" / camera).glob("*.png")):
            frame = int(path.stem)
            mask = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
            ids = [int(i) for i in np.unique(mask) if i]
            boxes = {}
            for fid in ids:
                vv, uu = np.nonzero(mask == fid)
                boxes[fid] = (vv.min(), vv.max(), uu.min(), uu.max())
            for i, a in enumerate(ids):
                for b in ids[i + 1 :]:
                    gap = _pair_gap(mask, a, b, boxes)
                    gaps[(camera, a, b)] = min(gaps.get((camera, a, b), np.inf), gap)
                    if gap < 1.5:  # neighbouring pixels: one blob
                        merged.setdefault((camera, a), set()).add(frame)
                        merged.setdefault((camera, b), set()).add(frame)
    for key, gap in sorted(gaps.items()):
        print(*key, f"{gap:.1f} px")
    print("smallest gap:", f"{min(gaps.values()):.1f} px" if gaps else "no two in one frame")
    rows = []
    for fid in sorted(fragments.index):
        row: dict[str, object] = {
            "fragment": fid,
            "d_mm": round(float(fragments.equivalent_diameter_mm[fid]), 1),
        }
        whole_both: set[int] | None = None
        for camera in cameras:
            mine = projections[(projections.fragment_id == fid) & (projections.camera_id == camera)]
            seen = mine[mine.area_px > 0]
            visible = set(seen.frame)
            cut = set(seen.frame[seen.truncated])
            occluded = set(seen.frame[seen.area_px < seen.full_area_px])
            touching = merged.get((camera, fid), set())
            whole = visible - cut - occluded - touching
            row[f"{camera} visible"] = len(visible)
            row[f"{camera} merged"] = len(touching)
            row[f"{camera} cut"] = len(cut)
            whole_both = whole if whole_both is None else whole_both & whole
        seen_any = projections[(projections.fragment_id == fid) & (projections.area_px > 0)]
        row["whole and uncut in both"] = f"{len(whole_both or ())} of {seen_any.frame.nunique()}"
        rows.append(row)
    print(pd.DataFrame(rows).to_string(index=False))


if __name__ == "__main__":
    main()
