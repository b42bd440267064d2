"""The renderer against the true camera model, and the head's kinematics against the paper."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from server.sim.camera_model import Camera
from server.sim.head import HeadParams, aim_angles, camera, optical_axis_in_stand
from server.sim.render import ImagingParams, Renderer
from server.sim.scene import (
    LABEL_OBJECT_TOP,
    LABEL_STRIPE_A,
    GripperGeometry,
    SceneObject,
    body_solid,
    gripper_solids,
    post_solid,
)

AXES = (100.0, 100.0, 300.0)


def _scene(obj_xyz=(300.0, 0.0, 40.0), grip_xyz=(245.0, 25.0, 55.0), opening=32.0):
    obj = SceneObject(position=np.array(obj_xyz))
    p = np.array(grip_xyz)
    solids = [*post_solid(obj), body_solid(obj, obj.position, True)]
    solids += gripper_solids(p, math.atan2(p[1], p[0]), 0, 0, opening, GripperGeometry())
    return obj, solids


@pytest.mark.parametrize("side", ["left", "right"])
@pytest.mark.parametrize("obj_xyz", [(300.0, 0.0, 40.0), (260.0, -60.0, 20.0), (340.0, 70.0, 90.0)])
def test_top_face_centroid_matches_projection(side: str, obj_xyz) -> None:
    head = HeadParams()
    obj, solids = _scene(obj_xyz)
    pan, tilt = aim_angles(head, side, obj.top_centre + np.array([15.0, -10.0, 0.0]), AXES)
    cam = camera(head, side, pan, tilt, AXES)
    renderer = Renderer(768, 576, ImagingParams(), seed=3)
    _, labels = renderer.render(cam, solids, labels=True)
    assert labels is not None
    ys, xs = np.nonzero(labels == LABEL_OBJECT_TOP)
    assert len(xs) > 200
    u, v = cam.project(obj.top_centre[None])[0]
    assert abs(xs.mean() - u) < 0.5
    assert abs(ys.mean() - v) < 0.5


def test_frames_are_grey_768x576_with_bright_object_and_stripes() -> None:
    head = HeadParams()
    obj, solids = _scene()
    pan, tilt = aim_angles(head, "left", obj.top_centre, AXES)
    cam = camera(head, "left", pan, tilt, AXES)
    img, labels = Renderer(768, 576, ImagingParams(), seed=1).render(cam, solids, labels=True)
    assert img.shape == (576, 768) and img.dtype == np.uint8
    assert labels is not None
    assert img[labels == LABEL_OBJECT_TOP].mean() > 150
    assert img[labels == LABEL_STRIPE_A].mean() > 150
    assert img[labels == 0].mean() < 70
    # Noise: two frames of the same scene differ, as a real sensor's do.
    img2, _ = Renderer(768, 576, ImagingParams(), seed=2).render(cam, solids)
    assert np.count_nonzero(img != img2) > 1000


def test_occlusion_gripper_hides_object() -> None:
    head = HeadParams()
    obj = SceneObject(position=np.array([300.0, 0.0, 40.0]))
    pan, tilt = aim_angles(head, "left", obj.top_centre, AXES)
    cam = camera(head, "left", pan, tilt, AXES)
    solids = [*post_solid(obj), body_solid(obj, obj.position, True)]
    # The gripper body right above the object covers it in the image.
    over = obj.top_centre + np.array([37.0, 0.0, 60.0])
    solids += gripper_solids(over, 0.0, 0.0, 0.0, 10.0, GripperGeometry())
    _, labels = Renderer(768, 576, ImagingParams(), seed=1).render(cam, solids, labels=True)
    assert labels is not None
    assert np.count_nonzero(labels == LABEL_OBJECT_TOP) < 50


def test_paper_equations_1_and_2_hold_exactly() -> None:
    """cos Θ = cos ϑ |sin φ| and tan δ = tan ϑ / cos φ for the simulated pan-tilt units."""
    rng = np.random.default_rng(0)
    for _ in range(200):
        pan = rng.uniform(-1.2, 1.2)
        tilt = rng.uniform(-0.8, 0.5)
        d = optical_axis_in_stand(pan, tilt)
        # Θ: between the optical axis and the baseline, taken toward the other camera.
        toward_other = np.array([0.0, 1.0 if pan > 0 else -1.0, 0.0])
        theta = math.acos(float(np.clip(d @ toward_other, -1, 1)))
        assert math.cos(theta) == pytest.approx(math.cos(tilt) * abs(math.sin(pan)), abs=1e-12)
        # δ: the plane Σ through the baseline (S's y axis) and the axis, against the vertical.
        n = np.cross(np.array([0.0, 1.0, 0.0]), d)  # Σ's normal; horizontal when Σ is vertical
        assert abs(n[1]) < 1e-12
        tan_delta = abs(n[2]) / abs(n[0])
        assert tan_delta == pytest.approx(abs(math.tan(tilt)) / math.cos(pan), rel=1e-9)


def test_mounting_offset_and_roll_change_the_projection() -> None:
    head = HeadParams()
    target = np.array([300.0, 0.0, 50.0])
    point = target + np.array([-40.0, 20.0, 10.0])
    for side in ("left", "right"):
        pan, tilt = aim_angles(head, side, target, AXES)
        real = camera(head, side, pan, tilt, AXES).project(point[None])[0]
        ideal = camera(head, side, pan, tilt, AXES, ideal=True).project(point[None])[0]
        assert np.linalg.norm(real - ideal) > 2.0  # pixels
        # Both have the optical axis pointing the same way (offset/roll do not rotate it).
        cr = camera(head, side, pan, tilt, AXES)
        ci = camera(head, side, pan, tilt, AXES, ideal=True)
        assert np.allclose(cr.pose.optical_axis, ci.pose.optical_axis)


def _weak_perspective(cam: Camera, ref: np.ndarray, points: np.ndarray) -> np.ndarray:
    """The paper's model: orthographic onto the plane Π through ``ref`` (perpendicular to the
    optical axis), scaled by f / depth(Π), with the optical axis at the image centre."""
    k = cam.intrinsics
    z0 = cam.depth(ref[None])[0]
    pc = cam.pose.to_camera(points)
    return np.stack([k.fx * pc[:, 0] / z0 + k.width / 2, k.fy * pc[:, 1] / z0 + k.height / 2], 1)


def test_weak_perspective_error_on_this_renderer_is_measured_and_not_zero(capsys) -> None:
    """How wrong the paper's model is on our cameras: it must be wrong, as on real ones.

    The quantity the estimate uses is the image vector from the gripper point P to the
    object point O; the cameras are verged on O to within a few millimetres.
    """
    head = HeadParams()
    rng = np.random.default_rng(1)
    errors = []
    for _ in range(100):
        obj = np.array([rng.uniform(240, 340), rng.uniform(-80, 80), rng.uniform(20, 100)])
        grip = obj + np.array([rng.uniform(-120, -30), rng.uniform(-60, 60), rng.uniform(0, 60)])
        for side in ("left", "right"):
            pan, tilt = aim_angles(head, side, obj + rng.normal(0, 3, 3), AXES)
            cam = camera(head, side, pan, tilt, AXES)
            full = cam.project(np.stack([grip, obj]))
            weak = _weak_perspective(cam, grip, np.stack([grip, obj]))
            errors.append(float(np.linalg.norm((full[1] - full[0]) - (weak[1] - weak[0]))))
    e = np.array(errors)
    with capsys.disabled():
        print(
            f"\nweak-perspective error of the image vector P->O (Π through P): "
            f"mean {e.mean():.2f} px, p95 {np.percentile(e, 95):.2f} px, max {e.max():.2f} px"
        )
    assert e.mean() > 0.5


def test_render_time_is_printed_not_asserted(capsys) -> None:
    head = HeadParams()
    obj, solids = _scene()
    pan, tilt = aim_angles(head, "left", obj.top_centre, AXES)
    cam = camera(head, "left", pan, tilt, AXES)
    r = Renderer(768, 576, ImagingParams(), seed=1)
    r.render(cam, solids)
    n = 30
    t0 = time.perf_counter()
    for _ in range(n):
        r.render(cam, solids)
    ms = (time.perf_counter() - t0) / n * 1000
    with capsys.disabled():
        print(f"\nrender: {ms:.2f} ms per 768x576 frame (one core)")
    assert ms > 0


def test_frame_noise_is_a_function_of_the_scene_not_of_frames_rendered_before() -> None:
    # A trial at device time 0 renders as many frames as wall time allows: the frame a look
    # takes must not depend on how many came before it.
    from server.sim.rig import SimRig

    a, b = SimRig(seed=3), SimRig(seed=3)
    for _ in range(5):
        a.render("left")  # a still scene: each frame differs (no frozen camera) ...
    still = [a.render("left")[0] for _ in range(2)]
    assert not np.array_equal(*still)
    a.place_object(310.0, 5.0, 40.0)
    b.place_object(310.0, 5.0, 40.0)
    # ... and the first frame of a new scene is the same however many went before.
    assert np.array_equal(a.render("left")[0], b.render("left")[0])
    assert np.array_equal(a.render("left")[0], b.render("left")[0])
