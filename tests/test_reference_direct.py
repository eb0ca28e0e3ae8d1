"""The cubic reference of eq 53-54 against values worked out by hand (DESIGN §3).

H = 10 m, t_f = 5 s: a2 = 3H/t_f^2 = 30/25 = 1.2, a3 = -2H/t_f^3 = -20/125 = -0.16.
At t = 2 from r0 = 1:
  r    = 1 + 1.2*4 - 0.16*8     = 1 + 4.8 - 1.28 = 4.52
  r'   = 2*1.2*2 + 3*(-0.16)*4  = 4.8 - 1.92     = 2.88
  r''  = 2*1.2 + 6*(-0.16)*2    = 2.4 - 1.92     = 0.48
  r''' = 6*(-0.16)                               = -0.96
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from stviz.reference import CubicReference, cubic_sample


def test_cubic_coefficients_are_3h_over_tf2_and_minus_2h_over_tf3():
    ref = CubicReference.from_lengths((10.0, -6.0), 5.0)
    assert ref.a2 == pytest.approx((1.2, -0.72))  # 3 * 10 / 25, 3 * -6 / 25
    assert ref.a3 == pytest.approx((-0.16, 0.096))  # -2 * 10 / 125, -2 * -6 / 125
    assert ref.t_end == 5.0


def test_cubic_sample_is_the_polynomial_and_its_derivatives():
    assert cubic_sample(2.0, 1.0, 1.2, -0.16, 5.0) == pytest.approx((4.52, 2.88, 0.48, -0.96))


def test_cubic_sample_at_the_start_accelerates_from_rest():
    # t = 0: r = r0, r' = 0, r'' = 2 a2 = 2.4, r''' = 6 a3 = -0.96 (the right-hand values)
    assert cubic_sample(0.0, 1.0, 1.2, -0.16, 5.0) == pytest.approx((1.0, 0.0, 2.4, -0.96))
    # t = 0.5: r = 1 + 1.2*0.25 - 0.16*0.125 = 1.28; r' = 1.2 - 0.12 = 1.08; r'' = 2.4 - 0.48 = 1.92
    assert cubic_sample(0.5, 1.0, 1.2, -0.16, 5.0) == pytest.approx((1.28, 1.08, 1.92, -0.96))


def test_cubic_sample_before_the_start_waits_at_r0():
    assert cubic_sample(-1.0, 1.0, 1.2, -0.16, 5.0) == (1.0, 0.0, 0.0, 0.0)


def test_cubic_sample_holds_from_tf():
    # r(5) = 1 + 1.2*25 - 0.16*125 = 1 + 30 - 20 = 11, held with every derivative 0
    assert cubic_sample(5.0, 1.0, 1.2, -0.16, 5.0) == pytest.approx((11.0, 0.0, 0.0, 0.0))
    assert cubic_sample(7.0, 1.0, 1.2, -0.16, 5.0) == pytest.approx((11.0, 0.0, 0.0, 0.0))


def test_sample_stacks_x_y_with_start_offsets_altitude_and_yaw():
    ref = CubicReference.from_lengths((10.0, -6.0), 5.0, altitude=3.0, yaw=0.25, start=(1.0, -2.0))
    s = ref.sample(2.0)
    # y: r0 = -2, a2 = -0.72, a3 = 0.096:
    #   r = -2 - 0.72*4 + 0.096*8 = -2 - 2.88 + 0.768 = -4.112;  r' = -2.88 + 1.152 = -1.728
    #   r'' = -1.44 + 6*0.096*2 = -1.44 + 1.152 = -0.288;       r''' = 6*0.096 = 0.576
    assert s.pos == pytest.approx([4.52, -4.112, 3.0])
    assert s.vel == pytest.approx([2.88, -1.728, 0.0])
    assert s.acc == pytest.approx([0.48, -0.288, 0.0])
    assert s.jerk == pytest.approx([-0.96, 0.576, 0.0])
    assert s.yaw == 0.25


def test_sample_after_tf_holds_at_start_plus_length():
    ref = CubicReference.from_lengths((10.0, -6.0), 5.0, altitude=3.0, start=(1.0, -2.0))
    s = ref.sample(9.0)
    assert s.pos == pytest.approx([11.0, -8.0, 3.0])
    assert np.all(s.vel == 0.0) and np.all(s.acc == 0.0) and np.all(s.jerk == 0.0)


def test_lengths_are_the_displacements_to_the_held_point():
    # a2 t^2 + a3 t^3 at t = 5: 30 - 20 = 10 and -18 + 12 = -6
    assert CubicReference.from_lengths((10.0, -6.0), 5.0, start=(4.0, 4.0)).lengths == pytest.approx(
        (10.0, -6.0)
    )


def test_literal_coefficients_hold_from_the_first_stationary_point():
    # stationary where r' = 2 a2 t + 3 a3 t^2 = 0: t = -2 a2 / (3 a3)
    # x: -2.4 / -0.48 = 5; y (a2 = 0.6, a3 = -0.1): -1.2 / -0.3 = 4; the earlier one, 4, holds both
    ref = CubicReference.from_coefficients((1.2, 0.6), (-0.16, -0.1), altitude=1.5, yaw=0.1, start=(1.0, 2.0))
    assert ref.t_end == pytest.approx(4.0)
    assert (ref.a2, ref.a3) == ((1.2, 0.6), (-0.16, -0.1))  # kept as printed
    assert (ref.altitude, ref.yaw, ref.start) == (1.5, 0.1, (1.0, 2.0))
    # an axis with a3 = 0 never turns back and sets no end; none at all: never held
    assert CubicReference.from_coefficients((1.2, 0.5), (-0.16, 0.0)).t_end == pytest.approx(5.0)
    assert math.isinf(CubicReference.from_coefficients((1.2, 0.5), (0.0, 0.0)).t_end)


def test_path_runs_from_t0_to_tf():
    ref = CubicReference.from_lengths((10.0, -6.0), 5.0, altitude=3.0, start=(1.0, -2.0))
    pts = ref.path(3)  # t = 0, 2.5, 5; at t_f / 2 the cubic is half way: r0 + H/2
    assert pts == pytest.approx(np.array([[1.0, -2.0, 3.0], [6.0, -5.0, 3.0], [11.0, -8.0, 3.0]]))
    assert ref.path().shape == (200, 3)
