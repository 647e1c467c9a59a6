"""The eVTOL labels drawn on a read-back frame (OpenCV): index, rate bar, serving station; and the colours of the
eVTOLs' trails and labels and of the stations (docs/videos.md)."""

from __future__ import annotations

import numpy as np

__all__ = ["STATION_COLOURS", "TRAIL_COLOURS", "draw_labels", "stations_line"]

STATION_COLOURS = np.array([[1.0, 1.0, 1.0], [1.0, 0.85, 0.1], [0.2, 1.0, 1.0], [1.0, 0.3, 1.0], [0.5, 1.0, 0.3]],
                           dtype=np.float32)
"""The colour of station k's serving lines and labels (k modulo 5)."""

TRAIL_COLOURS = np.array(
    [[0.95, 0.35, 0.10], [0.10, 0.55, 0.95], [0.20, 0.80, 0.30], [0.85, 0.20, 0.75], [0.95, 0.80, 0.10],
     [0.10, 0.85, 0.85], [0.60, 0.40, 0.20], [0.50, 0.50, 0.95], [0.95, 0.55, 0.55], [0.40, 0.70, 0.10]],
    dtype=np.float32,
)


def draw_labels(image: np.ndarray, pixels: np.ndarray, visible: np.ndarray, rates: np.ndarray | None = None,
                scale: float | None = None, width: int | None = None, serving: np.ndarray | None = None) -> None:
    """Draws, in place on the RGB image, each visible eVTOL's index beside its pixel (left of `width`) and, with
    rates, a bar of length rate / scale (scale: the largest rate when None) with the rate in bit/s/Hz; with
    `serving` (M,), "S<k>" for its serving station k in the station's colour."""
    import cv2

    h, w = image.shape[0], image.shape[1] if width is None else width
    full = float(scale) if scale else float(np.max(rates)) if rates is not None and len(rates) else 1.0
    for i, ((u, v), seen) in enumerate(zip(pixels, visible, strict=True)):
        if not seen or not (0 <= u < w and 0 <= v < h):
            continue
        colour = tuple(int(255 * c) for c in TRAIL_COLOURS[i % len(TRAIL_COLOURS)])
        x, y = int(u) + 6, int(v) - 6
        cv2.putText(image, str(i), (x, y), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(image, str(i), (x, y), cv2.FONT_HERSHEY_SIMPLEX, 0.45, colour, 1, cv2.LINE_AA)
        if serving is not None:
            k = int(serving[i])
            tint = tuple(int(255 * c) for c in STATION_COLOURS[k % len(STATION_COLOURS)])
            cv2.putText(image, f"S{k}", (x + 14, y), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 3, cv2.LINE_AA)
            cv2.putText(image, f"S{k}", (x + 14, y), cv2.FONT_HERSHEY_SIMPLEX, 0.4, tint, 1, cv2.LINE_AA)
        if rates is None:
            continue
        frac = min(max(float(rates[i]) / full, 0.0), 1.0) if full > 0 else 0.0
        cv2.rectangle(image, (x, y + 4), (x + 30, y + 9), (0, 0, 0), -1)
        cv2.rectangle(image, (x, y + 4), (x + int(round(30 * frac)), y + 9), colour, -1)
        cv2.putText(image, f"{float(rates[i]):.2f}", (x + 33, y + 10), cv2.FONT_HERSHEY_SIMPLEX, 0.3,
                    (255, 255, 255), 1, cv2.LINE_AA)


def stations_line(serving: np.ndarray) -> str:
    """The overlay's "stations" value: how many eVTOLs each serving station serves, e.g. "S0: 2  S1: 4"."""
    counts = np.bincount(np.asarray(serving, dtype=int))
    return "  ".join(f"S{k}: {c}" for k, c in enumerate(counts) if c)
