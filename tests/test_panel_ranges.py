"""The batch panels' two ranges: linspace grids, and bad input named (no browser needed)."""

from __future__ import annotations

import numpy as np
import pytest

from stviz.app.background import two_ranges
from stviz.errors import UserError


def test_two_ranges_are_linspaces_under_their_keys():
    grid = two_ranges("envelope", "disturbances", [("a", (0.0, 1.0, 3.0)), ("b", (2.0, 4.0, 2.0))], str.upper)
    assert list(grid) == ["A", "B"]
    np.testing.assert_array_equal(grid["A"], [0.0, 0.5, 1.0])
    np.testing.assert_array_equal(grid["B"], [2.0, 4.0])


@pytest.mark.parametrize(
    ("picks", "says"),
    [
        ([("g1", (1.0, 2.0, 2.5)), ("g2", (1.0, 2.0, 2.0))], "sweep g1: n must be a whole number"),
        ([("g1", (1.0, 2.0, 31.0)), ("g2", (1.0, 2.0, 2.0))], "sweep g1: n must be"),
        ([("g1", (1.0, 2.0, 2.0)), ("g1", (1.0, 2.0, 2.0))], "sweep: choose two different gains"),
    ],
)
def test_bad_ranges_are_one_line_naming_the_picker(picks, says):
    with pytest.raises(UserError, match=says):
        two_ranges("sweep", "gains", picks)
