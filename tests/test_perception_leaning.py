"""Leaning and touching blocks: a segment of two colours is two blocks (colour_split), and a
block resting on no face is read in 6 DoF (leaning), on a saved scene rendered with depth
noise, and on synthetic images."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pose_errors import nearest, pose_errors, seen_saved

from qpcastle.perception.colour_split import colour_parts
from qpcastle.perception.types import LEANING

SCENE = Path(__file__).parent / "scenes" / "leaning_two_pairs_of_touching_blocks.yaml"


def _strip(colours: list[tuple[int, int, int]], width: int = 20, height: int = 10):
    """An image of vertical bands of ``colours`` side by side, its pixels (row, col) and
    points 1 mm apart on a plane (one segment)."""
    rgb = np.concatenate(
        [np.broadcast_to(np.array(c, dtype=np.uint8), (height, width, 3)) for c in colours],
        axis=1,
    ).copy()
    rows, cols = np.mgrid[0:height, 0 : width * len(colours)]
    px = np.stack([rows.ravel(), cols.ravel()], axis=1)
    pts = np.column_stack([px[:, 1] * 1e-3, px[:, 0] * 1e-3, np.zeros(len(px))])
    return rgb, px, pts


def test_a_segment_of_two_colours_is_split_where_the_colour_changes():
    rgb, px, pts = _strip([(200, 30, 30), (30, 60, 200)])
    parts = colour_parts(rgb, px, pts, min_points=40)
    assert sorted(len(p) for p in parts) == [200, 200]
    for p in parts:
        assert len(np.unique(px[p, 1] // 20)) == 1  # each part is one band


def test_shading_does_not_split_a_block_and_two_pieces_of_one_colour_stay_one():
    # the same red lit and in shade (R, G, B scaled together), then red again past a blue one
    rgb, px, pts = _strip([(220, 40, 40), (110, 20, 20), (30, 60, 200), (200, 36, 36)])
    parts = colour_parts(rgb, px, pts, min_points=40)
    assert sorted(len(p) for p in parts) == [200, 600]
    red = max(parts, key=len)
    assert set(np.unique(px[red, 1] // 20)) == {0, 1, 3}


@pytest.fixture(scope="module")
def seen(robot):
    return seen_saved(robot, SCENE, 101)


def test_leaning_blocks_and_the_blocks_they_lean_on_are_seen_within_3mm_3deg(seen):
    """Each of the four blocks (two leaning on the other two, touching them): one
    observation, of its class, its box centre within 3 mm and its rotation within 3 degrees
    of the truth; the two leaning ones (tilted 40 degrees and more from every face) read as
    leaning."""
    scene, obs, truth = seen
    assert len(obs) == 4
    for i, b in enumerate(scene.blocks):
        o = nearest(obs, truth[i])
        assert o.class_name == b.class_name, (i, o.class_name)
        pos, rot = pose_errors(b.class_name, o, truth[i])
        assert pos <= 3.0 and rot <= 3.0, (i, pos, rot)
        assert (o.face == LEANING) == (b.posture == "leaning"), (i, o.face)
