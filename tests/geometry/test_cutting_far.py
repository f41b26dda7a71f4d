"""Joint-set cutting far from the coordinate origin (georeferenced and large regions).

Found by a hostile test run: ``cut_blocks`` of a 10 m box at UTM coordinates
(5.1e5, 4.2e6, 800) with a set of spacing 0.5, and of a 100 m cube with three
sets of spacing 2.0, raised ``RuntimeError: contact … lies on no face of block
… (internal error)``. The face normals used to tag contacts came from Newell's
rule on absolute coordinates: for a small face far from the origin the cross
products cancel (a 3e-10 m² face at 100 m had its normal 8e-4 rad off), so the
contact matched no face. The cut itself ran in absolute coordinates too, where
``n·x − d`` loses 1e-9 m at 4e6 m, a hundred times the on-plane tolerance.
"""

from __future__ import annotations

import numpy as np
import pytest

import ffdem

UTM = np.array([5.1e5, 4.2e6, 800.0])

#: The three sets (dip, dip direction, spacing, origin) of the 100 m cube that failed.
CUBE_SETS = [
    (
        62.22033317499671,
        64.28587614277389,
        2.0,
        (39.62561622169864, 0.5824595107980945, 26.24947127501015),
    ),
    (
        37.906993280605974,
        38.131645214636805,
        2.0,
        (63.31599460365578, 38.04242698865323, 72.52939380762389),
    ),
    (
        58.847940996155494,
        155.24162955986623,
        2.0,
        (86.73205056421992, 63.21351175001671, 81.0274352106299),
    ),
]


def _valid(system: ffdem.BlockSystem, lower, upper) -> None:
    """The blocks tile the box (volume to 1e-9) and every contact has positive area."""
    volume = float(np.prod(np.asarray(upper, float) - np.asarray(lower, float)))
    assert abs(system.volumes.sum() - volume) <= 1e-9 * volume
    assert np.all(system.volumes > 0)
    assert system.contacts.n_contacts > 0 and np.all(system.contacts.areas > 0)
    tags = system.contact_data["joint_set"]
    assert tags.shape == (system.contacts.n_contacts,) and tags.min() >= -1


@pytest.mark.parametrize(
    "sets",
    [
        [(30, 45, 0.5)],  # the hostile scene: one set, its origin at (0, 0, 0)
        [(30, 45, 1.0), (70, 160, 1.0), (85, 280, 1.0)],
    ],
    ids=["one-set", "three-sets"],
)
def test_utm_box_cuts_like_the_same_box_at_the_origin(sets) -> None:
    """Would fail before the fix: the one-set scene raised 'contact 31 lies on no face of
    block 31 (internal error)'. Now both scenes cut, and into the blocks (count, volumes,
    joint-set tags) of the same scene moved to the origin."""
    far = ffdem.cut_blocks((UTM, UTM + 10.0), [ffdem.JointSet(*s) for s in sets])
    near = ffdem.cut_blocks(
        ((0.0, 0.0, 0.0), (10.0, 10.0, 10.0)),
        [ffdem.JointSet(*s, origin=tuple(-UTM)) for s in sets],
    )
    _valid(far, UTM, UTM + 10.0)
    assert (far.n_blocks, far.contacts.n_contacts) == (near.n_blocks, near.contacts.n_contacts)
    np.testing.assert_allclose(np.sort(far.volumes), np.sort(near.volumes), rtol=1e-6, atol=1e-12)
    np.testing.assert_array_equal(
        np.bincount(far.contact_data["joint_set"] + 1),
        np.bincount(near.contact_data["joint_set"] + 1),
    )
    for k in range(len(sets)):
        np.testing.assert_array_equal(
            np.sort(far.cell_data[f"slab_{k}"]), np.sort(near.cell_data[f"slab_{k}"])
        )


def test_piece_of_the_100_m_cube_with_a_tiny_face_far_from_the_origin() -> None:
    """Would fail before the fix: an 8 x 10 x 10 m piece of the 100 m cube (the same
    planes) raised 'contact 87 lies on no face of block 27 (internal error)': its
    smallest contact (4e-11 m², at x = 0, y ≈ 83 m) got a Newell normal from absolute
    coordinates that matched no face of its block."""
    lower, upper = (0.0, 78.0, 42.0), (8.0, 88.0, 52.0)
    s = ffdem.cut_blocks((lower, upper), [ffdem.JointSet(*js) for js in CUBE_SETS])
    _valid(s, lower, upper)
    assert s.contacts.areas.min() < 1e-9  # the sliver contact that was lost is there
    assert set(np.unique(s.contact_data["joint_set"])) == {0, 1, 2}  # every contact on a joint


@pytest.mark.slow
def test_the_whole_100_m_cube_with_three_sets_of_spacing_2_cuts() -> None:
    """Would fail before the fix: the whole cube raised 'contact 41582 lies on no face of
    block 13775 (internal error)'. About 40 000 blocks: a minute or more, so slow."""
    lower, upper = (0.0, 0.0, 0.0), (100.0, 100.0, 100.0)
    s = ffdem.cut_blocks((lower, upper), [ffdem.JointSet(*js) for js in CUBE_SETS])
    _valid(s, lower, upper)
