"""Every equation of the paper against hand-worked values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from server.pipeline.paper import (
    CameraView,
    camera_terms,
    contributions_h,
    contributions_o,
    contributions_v,
    control_step,
    decompose,
    delta_angle,
    scale_factors,
    segment_o,
    theta_angle,
)

PAN, TILT = math.radians(30.0), math.radians(20.0)


def test_eq1_theta() -> None:
    # cos Θ = cos 20° · sin 30° = 0.939693 · 0.5 = 0.469846 → Θ = 61.9757°
    assert math.degrees(theta_angle(PAN, TILT)) == pytest.approx(61.9757, abs=1e-3)
    # Θ depends on |sin φ|: the left camera (negative pan) gives the same angle.
    assert theta_angle(-PAN, TILT) == pytest.approx(theta_angle(PAN, TILT))


def test_eq2_delta() -> None:
    # tan δ = tan 20° / cos 30° = 0.363970 / 0.866025 = 0.420276 → δ = 22.7959°
    assert math.degrees(delta_angle(PAN, TILT)) == pytest.approx(22.7959, abs=1e-3)
    assert delta_angle(PAN, 0.0) == 0.0


def test_eq3_scale_factors() -> None:
    # λ_l = 32/64 · cos 20° = 0.469846; λ_w = 32/80 · sin Θ = 0.4 · 0.882748 = 0.353099
    lam_l, lam_w = scale_factors(64.0, 80.0, 32.0, 32.0, PAN, TILT)
    assert lam_l == pytest.approx(0.469846, abs=1e-6)
    assert lam_w == pytest.approx(0.353099, abs=1e-6)


def test_eq4_segment_o() -> None:
    # ν = 180° − 70° − 75° = 35°; o = (5 − 3 cos 35°) / sin 35°
    #   = (5 − 2.457456) / 0.573576 = 4.432790
    o = segment_o(3.0, 5.0, math.radians(70.0), math.radians(75.0))
    assert o == pytest.approx(4.432790, abs=1e-6)


def test_eq5_o_contributions() -> None:
    # Δx_o = o sin Θ sin δ = 10 · 0.882748 · 0.387453 = 3.420201 (= 10 sin ϑ)
    # Δy_o = o cos Θ = 4.698463; Δz_o = −o sin Θ cos δ = −8.137977 (= −10 cos ϑ cos φ)
    c = contributions_o(10.0, PAN, TILT)
    assert c == pytest.approx([3.420201, 4.698463, -8.137977], abs=1e-6)
    # The direction is exactly the optical axis d = (sin ϑ, cos ϑ sin φ, −cos ϑ cos φ).
    d = np.array([math.sin(TILT), math.cos(TILT) * math.sin(PAN), -math.cos(TILT) * math.cos(PAN)])
    assert c / 10.0 == pytest.approx(d, abs=1e-12)


def test_eq6_h_contributions() -> None:
    # Δx_h = h cos Θ sin δ, Δy_h = h sin Θ, Δz_h = h cos Θ cos δ, h = 10:
    # 10 · 0.469846 · 0.387453 = 1.820416; 8.827482; 10 · 0.469846 · 0.921877 = 4.331471
    c = contributions_h(10.0, PAN, TILT)
    assert np.abs(c) == pytest.approx([1.820416, 8.827482, 4.331471], abs=1e-6)
    # Unit length and perpendicular to the optical axis: h lies on the plane Π.
    assert np.linalg.norm(c) == pytest.approx(10.0)
    assert c @ contributions_o(1.0, PAN, TILT) == pytest.approx(0.0, abs=1e-12)


def test_eq7_v_contributions() -> None:
    # Δx_v = v cos ϑ = 9.396926; Δy_v = v cos γ sin Θ (γ = 80°: 10 · 0.173648 · 0.882748
    # = 1.532876); Δz_v = v sin ϑ cos φ = 10 · 0.342020 · 0.866025 = 2.961981
    c = contributions_v(10.0, math.radians(80.0), PAN, TILT)
    assert c == pytest.approx([9.396926, 1.532876, 2.961981], abs=1e-6)


def test_segments_v_and_h_from_the_image() -> None:
    # A parallelogram: α along image up, β 80° from it; the separation is 2α + 3β.
    alpha = np.array([0.0, -1.0])
    beta = np.array([-math.sin(math.radians(80.0)), -math.cos(math.radians(80.0))])
    sep = 2 * alpha + 3 * beta
    assert decompose(sep, alpha, beta) == pytest.approx((2.0, 3.0))
    view = CameraView(PAN, TILT, np.zeros(2), sep, 64.0, 80.0, alpha, beta)
    t = camera_terms(view, 32.0, 32.0)
    assert t.v == pytest.approx(2 * 0.469846, abs=1e-5)  # s_α λ_l
    assert t.h == pytest.approx(3 * 0.353099, abs=1e-5)  # s_β λ_w
    assert math.degrees(t.gamma) == pytest.approx(80.0)
    assert t.p == pytest.approx(t.h + t.v * math.cos(t.gamma))


def test_eq8_control_rule() -> None:
    # Δx = K_x(Δx_o + Δx_h + Δx_v − D_x) with D_x along the gripper's axis (here +x).
    delta = np.array([100.0, -20.0, 10.0])
    cmd = control_step(delta, (0.5, 0.6, 0.7), 40.0, np.array([1.0, 0.0, 0.0]))
    assert cmd == pytest.approx([30.0, -12.0, 7.0])
    # A radial axis at 90°: D_x comes off y instead.
    cmd = control_step(delta, (0.5, 0.5, 0.5), 40.0, np.array([0.0, 1.0, 0.0]))
    assert cmd == pytest.approx([50.0, -30.0, 5.0])
