"""``python -m ptzlab bench render``: batched raycast renders at 64x64 against a per-ray pymunk baseline.

The baseline renders the same images the way a straightforward raycaster would: one pymunk
``Space.segment_query_first`` per image column, then that column's wall, floor and ceiling pixels are
textured column by column (NumPy over the rows of one column). Both run in this process, on the same poses.
"""

from __future__ import annotations

import os

import numpy as np
import pymunk

from ptzlab.base.runtime import machine_description
from ptzlab.bench import rate
from ptzlab.world.render import (
    FAR,
    render_views,
    segment_tables,
    shade_atlas,
    shade_level,
    texture_size,
)
from ptzlab.world.rooms import FLOOR_TILE_METRES, TEXTURE_METRES, Layout, get_layout


def render_views_per_ray(layout: Layout, poses, size: int = 64) -> np.ndarray:
    """Reference renderer: one pymunk ray query per column, texturing column by column.

    Same camera, textures and shading as :func:`ptzlab.world.render.render_views`; returns uint8 (N, S, S, 3).
    """
    poses = np.asarray(poses, np.float64)
    ts = texture_size(size)
    atlas = shade_atlas(layout, ts)
    _, _, length, lambert = segment_tables(layout)
    space = pymunk.Space()
    shape_index = {}
    for i, (x0, y0, x1, y1) in enumerate(layout.walls):
        shape = pymunk.Segment(space.static_body, (x0, y0), (x1, y1), 0.0)
        space.add(shape)
        shape_index[shape] = i
    everything = pymunk.ShapeFilter()
    n_tex, f = len(layout.textures), size / 2.0
    H, hc = layout.wall_height, layout.camera_height
    rows = np.arange(size, dtype=np.float64)
    ry = rows + 0.5 - f
    ry[ry == 0] = 1e-3
    below = ry > 0
    flat_depth = np.where(below, hc, H - hc) * f / np.abs(ry)
    flat_level = shade_level(
        np.clip(1.12 - 0.085 * flat_depth, 0.22, 1.0) * np.where(below, 0.9, 1.0)
    )
    flat_tex = np.where(below, n_tex, n_tex + 1)
    out = np.empty((len(poses), size, size, 3), np.uint8)
    for k, (px, py, heading) in enumerate(poses):
        c, s = np.cos(heading), np.sin(heading)
        for col in range(size):
            x = 2 * (col + 0.5) / size - 1
            dx, dy = c + x * s, s - x * c
            hit = space.segment_query_first(
                (px, py), (px + FAR * dx, py + FAR * dy), 0.0, everything
            )
            if hit is None:
                depth, seg, u = FAR, 0, 0.0
            else:
                depth = hit.alpha * FAR
                seg = shape_index[hit.shape]
                x0, y0, x1, y1 = layout.walls[seg]
                u = float(
                    np.clip(
                        ((hit.point.x - x0) * (x1 - x0) + (hit.point.y - y0) * (y1 - y0))
                        / length[seg] ** 2,
                        0,
                        1,
                    )
                )
            texcol = int(u * length[seg] * ts / TEXTURE_METRES) & (ts - 1)
            level = shade_level(
                np.array([lambert[seg] * np.clip(1.12 - 0.085 * depth, 0.22, 1.0)])
            )[0]
            raw = (H - hc + ry * depth / f) * (ts / TEXTURE_METRES)
            wall = (raw >= 0) & (raw < H / TEXTURE_METRES * ts)
            wall_idx = (
                (level * (n_tex + 2) + layout.wall_texture[seg]) * ts
                + (raw.astype(np.int64) & (ts - 1))
            ) * ts + texcol
            scale = ts / FLOOR_TILE_METRES
            fx = ((px + flat_depth * dx) * scale).astype(np.int64) & (ts - 1)
            fy = ((py + flat_depth * dy) * scale).astype(np.int64) & (ts - 1)
            flat_idx = ((flat_level * (n_tex + 2) + flat_tex) * ts + fy) * ts + fx
            out[k, :, col] = atlas[np.where(wall, wall_idx, flat_idx)]
    return out


def run(args) -> list[dict]:
    """Records ``render`` (64x64 frames/s, batched vs per-ray baseline) and ``render/128``."""
    seconds = args.seconds if getattr(args, "seconds", None) else 3.0
    layout = get_layout("train-0")
    poses = layout.sample_free_poses(2048, np.random.default_rng(0))
    records = []
    for size, name in ((64, "render"), (128, "render/128")):
        batch = poses if size == 64 else poses[:512]
        fast = rate(lambda b=batch, s=size: render_views(layout, b, s), len(batch), seconds)
        slow = rate(lambda s=size: render_views_per_ray(layout, poses[:8], s), 8, seconds / 2)
        records.append(
            {
                "name": name,
                "value": fast,
                "unit": "frames/s",
                "baseline": slow,
                "ratio": fast / slow,
                "size": size,
                "batch": len(batch),
                "target": 5000 if size == 64 else None,
                "machine": machine_description(),
                "load_average_1min": os.getloadavg()[0],
                "baseline_method": "one pymunk segment_query_first per column, column-by-column texturing",
            }
        )
    return records
