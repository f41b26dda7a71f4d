"""Where a straight bolt crosses the joints of a block system (ffdem/geometry/crossings.py).

References: the crossing points of a segment with the planes of a box grid,
computed here by hand (the planes are z = k h, x = k h, …), and the blocks a
segment passes through, read off the grid; each refused bolt is one whose
geometry says why (no joint, an end on a joint, a void, an edge).
"""

from __future__ import annotations

import numpy as np
import pytest

import ffdem
from ffdem.geometry.crossings import bolt_path, face_hits
from ffdem.geometry.subset import subset_system


def test_vertical_bolt_through_a_column() -> None:
    """A vertical bolt through three stacked blocks crosses the two joints at z = 0.5, 1.0."""
    s = ffdem.box_grid((1, 1, 3), (2.0, 2.0, 0.5))
    p = bolt_path(s, np.array([1.0, 1.0, 1.4]), np.array([1.0, 1.0, 0.1]))
    assert np.allclose(p.points[:, 2], [1.0, 0.5])
    assert np.allclose(p.points[:, :2], 1.0)
    assert list(p.blocks) == [2, 1, 0]
    assert np.allclose(p.t, [0.4 / 1.3, 0.9 / 1.3])
    for k, c in enumerate(p.contacts):  # each crossing lies on its contact, between its blocks
        assert set(s.contacts.pairs[c]) == {p.blocks[k], p.blocks[k + 1]}
    back = bolt_path(s, np.array([1.0, 1.0, 0.1]), np.array([1.0, 1.0, 1.4]))
    assert list(back.blocks) == [0, 1, 2] and list(back.contacts) == list(p.contacts[::-1])


def test_oblique_bolt_crossings_match_the_planes() -> None:
    """An oblique segment in a 3 × 3 × 3 grid of unit cubes: every crossing with a plane
    x, y or z = 1, 2 inside the grid is found, at the parameter the plane gives."""
    s = ffdem.box_grid((3, 3, 3), 1.0)
    a, b = np.array([0.2, 0.35, 0.15]), np.array([2.7, 2.9, 2.6])
    p = bolt_path(s, a, b)
    d = b - a
    expected = sorted((k - a[i]) / d[i] for i in range(3) for k in (1.0, 2.0))
    assert np.allclose(p.t, expected, atol=1e-12)
    assert np.allclose(p.points, a + p.t[:, None] * d)
    # consecutive blocks are the blocks containing the midpoints between crossings
    ts = np.concatenate([[0.0], p.t, [1.0]])
    mids = a + 0.5 * (ts[:-1] + ts[1:])[:, None] * d
    cells = np.floor(mids).astype(int)
    ids = [np.flatnonzero(np.all(np.floor(s.centroids) == c, axis=1))[0] for c in cells]
    assert list(p.blocks) == ids


def test_segment_ending_on_a_boundary_face_is_accepted() -> None:
    """A bolt head on the model's surface (t = 0 on a boundary face) is not 'leaving'."""
    s = ffdem.box_grid((1, 1, 2), 1.0)
    p = bolt_path(s, np.array([0.5, 0.5, 2.0]), np.array([0.5, 0.5, 0.3]))
    assert list(p.blocks) == [1, 0]


def test_face_hits_inside_and_on_the_edge() -> None:
    """A segment through the corner of a unit face is flagged on the edge; one past it misses."""
    s = ffdem.box_grid((1, 1, 2), 1.0)
    c = s.contacts
    tol = 1e-9
    h = face_hits(c, np.array([1.0, 1.0, 1.5]), np.array([1.0, 1.0, 0.5]), tol)
    assert list(h.faces) == [0] and bool(h.on_edge[0])
    miss = face_hits(c, np.array([1.01, 0.5, 1.5]), np.array([1.01, 0.5, 0.5]), tol)
    assert len(miss.faces) == 0


@pytest.mark.parametrize(
    "start, end, words",
    [
        ((0.5, 0.5, 0.8), (0.5, 0.5, 0.2), "crosses no joint"),
        ((0.5, 0.5, 1.0), (0.5, 0.5, 0.2), "lies on joint"),
        ((0.5, 0.5, 1.5), (0.5, 0.5, 2.5), "leaves the model"),
        ((0.5, 0.5, 0.5), (0.5, 0.5, 0.5), "zero length"),
    ],
)
def test_bad_bolts_are_refused_by_name(start: tuple, end: tuple, words: str) -> None:
    """Each bolt that cannot act is an InputError that says why."""
    s = ffdem.box_grid((1, 1, 2), 1.0)
    with pytest.raises(ffdem.InputError, match=words):
        bolt_path(s, np.array(start, float), np.array(end, float))


def test_bolt_across_a_void_leaves_the_model() -> None:
    """Three blocks in a row with the middle one removed: a bolt from the first to the
    third passes through the exposed faces of the void."""
    s = ffdem.box_grid((3, 1, 1), 1.0)
    keep = np.array([True, False, True])
    sub, _ = subset_system(s, keep)
    with pytest.raises(ffdem.InputError, match="leaves the model"):
        bolt_path(sub, np.array([0.5, 0.5, 0.5]), np.array([2.5, 0.5, 0.5]))


def test_bolt_through_the_edge_between_two_joints_is_ambiguous() -> None:
    """A vertical bolt along the line x = 1, y = 0.5 of a 2 × 1 × 2 grid meets the joints
    z = 1 of both columns at their common edge: which blocks it joins is ambiguous."""
    s = ffdem.box_grid((2, 1, 2), 1.0)
    with pytest.raises(ffdem.InputError, match="edge between contacts"):
        bolt_path(s, np.array([1.0, 0.5, 1.7]), np.array([1.0, 0.5, 0.3]))
