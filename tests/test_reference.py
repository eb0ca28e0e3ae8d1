"""The cubic reference of eq 53-54 and eq 52's slip."""

from __future__ import annotations

import numpy as np
import pytest

from stviz.presets import load_preset
from stviz.reference import CubicReference


def test_cubic_starts_and_ends_at_rest_and_holds():
    ref = CubicReference.from_lengths((15.0, 10.0), 35.0, altitude=2.0, start=(1.0, -1.0))
    s0 = ref.sample(0.0)
    assert s0.pos == pytest.approx([1.0, -1.0, 2.0])
    assert s0.vel == pytest.approx([0, 0, 0])
    end = ref.sample(35.0)
    assert end.pos == pytest.approx([16.0, 9.0, 2.0])
    assert end.vel == pytest.approx([0, 0, 0], abs=1e-12)
    later = ref.sample(50.0)
    assert later.pos == pytest.approx(end.pos)
    assert np.all(later.vel == 0) and np.all(later.acc == 0) and np.all(later.jerk == 0)


def test_derivatives_match_finite_differences():
    ref = CubicReference.from_lengths((15.0, 10.0), 35.0)
    h = 1e-5
    for t in (3.0, 17.5, 30.0):
        a, b, c = ref.sample(t - h), ref.sample(t), ref.sample(t + h)
        assert (c.pos - a.pos) / (2 * h) == pytest.approx(b.vel, rel=1e-6, abs=1e-9)
        assert (c.vel - a.vel) / (2 * h) == pytest.approx(b.acc, rel=1e-6, abs=1e-9)
        assert (c.acc - a.acc) / (2 * h) == pytest.approx(b.jerk, rel=1e-6, abs=1e-9)


def test_eq52_coefficients_are_tf_60_not_35():
    """The paper's slip: eq 52 is eq 54 with t_f = 60 s."""
    r60 = CubicReference.from_lengths((15.0, 10.0), 60.0)
    assert r60.a2 == pytest.approx((0.0125, 0.00833), rel=1e-3)
    assert r60.a3 == pytest.approx((-0.000138, -0.0000925), rel=1e-2)
    r35 = CubicReference.from_lengths((15.0, 10.0), 35.0)
    assert r35.a2[0] == pytest.approx(0.03673, rel=1e-3)  # what the text's t_f = 35 s implies
    eq52 = load_preset("paper-sim-eq52").build_reference()
    assert eq52.t_end == pytest.approx(60.0, abs=0.5)
    assert eq52.lengths[0] == pytest.approx(15.0, rel=0.02)  # rounded coefficients: 15.19 m
    assert eq52.lengths[1] == pytest.approx(10.0, rel=0.01)
