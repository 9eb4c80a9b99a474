"""Rendered frames through a radially distorting lens (`lens.k1` of the synthetic config, issue #14).

The pinhole renderer draws a larger canvas that holds every ray the lens shows; the frame is a remap
of it (`mimicam.datasets.lens`), and the frame's ground truth (keypoints, in-frame flags, box) is
moved through the same lens so GT perception matches the pixels. gt.npz `K` stays the pinhole K;
`lens_k1` says how its pixels are distorted.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from mimicam.datasets.lens import distort_image, distort_pixels, map_boxes, pinhole_canvas
from mimicam.datasets.synthetic.render import NEAR, FrameGT, SubjectLook, render_frame
from mimicam.datasets.synthetic.world import World


def render_frame_lens(world: World, body: np.ndarray, K: np.ndarray, R_c2w: np.ndarray, t_c2w: np.ndarray,
                      look: SubjectLook | list[SubjectLook] | None, size: tuple[int, int],
                      k1: float = 0.0) -> tuple[np.ndarray, FrameGT]:
    """`render.render_frame` (same arguments) seen through the lens k1 (k1 = 0: render_frame itself)."""
    if k1 == 0:
        return render_frame(world, body, K, R_c2w, t_c2w, look, size)
    Kc, size_c, off = pinhole_canvas(K, size, k1)
    canvas, g = render_frame(world, body, Kc, R_c2w, t_c2w, look, size_c)
    img = distort_image(canvas, K, size, k1)
    W, H = size
    uv, ok = distort_pixels(g.keypoints2d - off, K, k1)
    in_frame = (g.depth > NEAR) & ok & (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)
    box = map_boxes(g.bbox_xywh - (off[0], off[1], 0, 0) if g.silhouette_pixels else np.zeros(4),
                    lambda p: distort_pixels(p, K, k1)[0], size)
    return img, replace(g, keypoints2d=uv, in_frame=in_frame, visible=g.visible & in_frame, bbox_xywh=box)
