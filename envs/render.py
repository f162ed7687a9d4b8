"""render(): the vehicles' true tracks, north up and east right, as an RGB image drawn with numpy alone."""

from __future__ import annotations

import numpy as np

SIZE_PX = 400
MARGIN_PX = 20
COLOURS = np.array([[31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189], [140, 86, 75],
                    [227, 119, 194], [127, 127, 127], [188, 189, 34], [23, 190, 207]], dtype=np.uint8)  # fmt: skip


def render_tracks(episode) -> np.ndarray:
    """An SIZE_PX square image (uint8 RGB) of every vehicle's track so far (envs.episode.Episode.tracks), one colour
    each, its latest position a square; the scale fits every track."""
    image = np.full((SIZE_PX, SIZE_PX, 3), 255, dtype=np.uint8)
    tracks = [np.asarray(t, dtype=float).reshape(-1, 2) for t in episode.tracks.values()]
    points = np.vstack([t for t in tracks if len(t)]) if any(len(t) for t in tracks) else np.zeros((1, 2))
    lo, hi = points.min(axis=0) - 1.0, points.max(axis=0) + 1.0
    scale = (SIZE_PX - 2 * MARGIN_PX) / max(float(np.max(hi - lo)), 1e-6)
    for k, t in enumerate(tracks):
        if not len(t):
            continue
        rows = (SIZE_PX - MARGIN_PX - (t[:, 0] - lo[0]) * scale).astype(int).clip(0, SIZE_PX - 1)
        cols = (MARGIN_PX + (t[:, 1] - lo[1]) * scale).astype(int).clip(0, SIZE_PX - 1)
        colour = COLOURS[k % len(COLOURS)]
        image[rows, cols] = colour
        r, c = rows[-1], cols[-1]
        image[max(r - 3, 0) : r + 4, max(c - 3, 0) : c + 4] = colour
    return image
