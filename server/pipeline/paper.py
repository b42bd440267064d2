"""The paper's estimate, literally (sections 4 and 5, equations 1 to 8).

Per camera: Θ and δ from pan φ and tilt ϑ (eqs 1, 2); the scale factors λ_l, λ_w from the
stripes (eq 3); the image separation P_i → O_i decomposed along the images of the robot's
x axis (the stripes, orientation α) and y axis (across the jaws, orientation β) into the
segments v and h on the object plane Π; γ is the image angle between those two directions.
The segment o along the optical axis comes from both cameras' projections p of the
separation onto the line Σ ∩ Π (eq 4). Eqs 5–7 give the x, y, z contributions.

The paper gives the contributions as magnitudes ("the sign of a particular segment depends
on the mutual positions of points P and O"); the signs here follow the head's geometry
(docs/rig.md: d = (sin ϑ, cos ϑ sin φ, −cos ϑ cos φ) in the stand frame, image up = +x,
image left = +y); p is measured toward the other camera (as Θ is), and o positive away
from the camera. The stand frame is taken as the robot frame, as the paper does ("the
baseline LR is nearly parallel to the y axis").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def theta_angle(pan: float, tilt: float) -> float:
    """Θ, the angle between the optical axis and the baseline: cos Θ = cos ϑ |sin φ| (eq 1)."""
    return math.acos(min(1.0, math.cos(tilt) * abs(math.sin(pan))))


def delta_angle(pan: float, tilt: float) -> float:
    """δ, the inclination of the plane Σ from the vertical: tan δ = tan ϑ / cos φ (eq 2)."""
    return math.atan(math.tan(tilt) / math.cos(pan))


def scale_factors(
    g_l: float, g_w: float, G_l: float, G_w: float, pan: float, tilt: float
) -> tuple[float, float]:
    """λ_l = (G_l / g_l) cos ϑ, λ_w = (G_w / g_w) sin Θ (eq 3), in mm per pixel."""
    return G_l / g_l * math.cos(tilt), G_w / g_w * math.sin(theta_angle(pan, tilt))


def decompose(sep: np.ndarray, alpha_dir: np.ndarray, beta_dir: np.ndarray) -> tuple[float, float]:
    """Image separation as s_α·α + s_β·β along the parallelogram's sides (Fig. 5), pixels."""
    basis = np.column_stack([alpha_dir, beta_dir])
    s = np.linalg.solve(basis, sep)
    return float(s[0]), float(s[1])


def segment_o(p_left: float, p_right: float, theta_l: float, theta_r: float) -> float:
    """o = (p_R − p_L cos ν) / sin ν, ν = π − Θ_L − Θ_R (eq 4)."""
    nu = math.pi - theta_l - theta_r
    return (p_right - p_left * math.cos(nu)) / math.sin(nu)


def contributions_o(o: float, pan: float, tilt: float) -> np.ndarray:
    """Δx_o = o sin Θ sin δ, Δy_o = o cos Θ, Δz_o = o sin Θ cos δ (eq 5), signed."""
    th, de = theta_angle(pan, tilt), delta_angle(pan, tilt)
    return o * np.array(
        [
            math.sin(th) * math.sin(de),
            math.copysign(math.cos(th), pan),
            -math.sin(th) * math.cos(de),
        ]
    )


def contributions_h(h: float, pan: float, tilt: float) -> np.ndarray:
    """Δx_h = h cos Θ sin δ, Δy_h = h sin Θ, Δz_h = h cos Θ cos δ (eq 6), signed."""
    th, de = theta_angle(pan, tilt), delta_angle(pan, tilt)
    s = math.copysign(1.0, pan)
    return h * np.array(
        [-s * math.cos(th) * math.sin(de), math.sin(th), s * math.cos(th) * math.cos(de)]
    )


def contributions_v(v: float, gamma: float, pan: float, tilt: float) -> np.ndarray:
    """Δx_v = v cos ϑ, Δy_v = v cos γ sin Θ, Δz_v = v sin ϑ cos φ (eq 7)."""
    th = theta_angle(pan, tilt)
    return v * np.array(
        [math.cos(tilt), math.cos(gamma) * math.sin(th), math.sin(tilt) * math.cos(pan)]
    )


@dataclass(frozen=True)
class CameraView:
    """What one camera contributes: its angles and its image features."""

    pan: float
    """φ, radians (PTU position × resolution)."""
    tilt: float
    """ϑ, radians."""
    p: np.ndarray
    """P_i, the gripper point (u, v)."""
    o: np.ndarray
    """O_i, the object point (u, v)."""
    g_l: float
    g_w: float
    alpha_dir: np.ndarray
    """Image direction of the stripes (robot x), unit."""
    beta_dir: np.ndarray
    """Image direction across the jaws (robot y), unit."""


@dataclass(frozen=True)
class PaperTerms:
    """Every intermediate of the paper's computation for one camera, for telemetry."""

    theta: float
    delta: float
    lambda_l: float
    lambda_w: float
    v: float
    h: float
    gamma: float
    p: float


def camera_terms(view: CameraView, G_l: float, G_w: float) -> PaperTerms:
    lam_l, lam_w = scale_factors(view.g_l, view.g_w, G_l, G_w, view.pan, view.tilt)
    s_a, s_b = decompose(view.o - view.p, view.alpha_dir, view.beta_dir)
    v, h = s_a * lam_l, s_b * lam_w
    gamma = math.acos(float(np.clip(view.alpha_dir @ view.beta_dir, -1.0, 1.0)))
    # p: the separation's component along Σ ∩ Π, the line of h (section 5.2, with γ).
    p = h + v * math.cos(gamma)
    return PaperTerms(
        theta_angle(view.pan, view.tilt), delta_angle(view.pan, view.tilt), lam_l, lam_w,
        v, h, gamma, p,
    )  # fmt: skip


def paper_displacement(
    left: CameraView, right: CameraView, G_l: float, G_w: float
) -> tuple[np.ndarray, tuple[PaperTerms, PaperTerms]]:
    """Δ = (Δx, Δy, Δz) from P to O by eqs 1–7, averaged over both planes Π.

    The paper uses one plane Π for v and h and the other only for o, and notes that
    "calculations for both Π planes ... can be used to smooth the errors": we do both.
    """
    tl, tr = camera_terms(left, G_l, G_w), camera_terms(right, G_l, G_w)
    out = []
    for view, own, other in ((left, tl, tr), (right, tr, tl)):
        # Eq 4 with this camera as "L": p measured toward the other camera (as Θ is) in
        # both planes makes o the distance from this camera's Π to O, away from the camera.
        s = math.copysign(1.0, view.pan)
        o = segment_o(s * own.p, s * other.p, own.theta, other.theta)
        d = (
            contributions_o(o, view.pan, view.tilt)
            + contributions_h(own.h, view.pan, view.tilt)
            + contributions_v(own.v, own.gamma, view.pan, view.tilt)
        )
        out.append(d)
    return (out[0] + out[1]) / 2, (tl, tr)


def control_step(
    displacement: np.ndarray, gains: tuple[float, float, float], d_x: float, radial: np.ndarray
) -> np.ndarray:
    """Eq 8: Δx = K_x(Δx_o + Δx_h + Δx_v − D_x), Δy = K_y(...), Δz = K_z(...).

    D_x is taken toward the base along the gripper's axis (docs/rig.md), ``radial`` its unit
    horizontal direction.
    """
    return np.asarray(gains) * (displacement - d_x * radial)
