"""Our estimate: least-squares affine (weak-perspective) stereo triangulation.

Each camera is modelled as an affine map M (2 x 3, pixels per mm) from a displacement in the
robot frame to an image displacement. The stripes measure two of its columns directly: the
image of the gripper's axis (g_l pixels per G_l mm along α) and of its lateral axis
(g_w per G_w along β); the arm's own report gives the axis' heading in R. The third column
(the image of z) comes from the paper's head model (pan and tilt), fitted onto the measured
columns. (The weak-perspective metric constraint alone, as in Tomasi–Kanade, also fixes it,
but from a difference of squared lengths that is ill-conditioned when a camera looks nearly
straight down, as in the paper's first δ range.) With both cameras, Δ solves a 4 x 3 least
squares problem.
"""

from __future__ import annotations

import math

import numpy as np

from server.pipeline.paper import CameraView


def predicted_camera_rows(pan: float, tilt: float) -> np.ndarray:
    """Rows of the camera rotation from pan and tilt alone (stand taken as aligned, no roll).

    Only used to pick the sign of the z column, which the stripes cannot tell.
    """
    cp, sp, ct, st = math.cos(pan), math.sin(pan), math.cos(tilt), math.sin(tilt)
    rx = np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])
    ry = np.array([[ct, 0, -st], [0, 1, 0], [st, 0, ct]])  # rot_y(-tilt)
    rest = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]).T
    r = rx @ ry @ rest
    return np.asarray(r[:, :2].T)  # image x and y axes in the robot frame


def affine_camera(
    view: CameraView, G_l: float, G_w: float, yaw: float, pitch: float = 0.0
) -> np.ndarray:
    """M (2 x 3): x and y columns from the stripes' parallelogram, z from pan and tilt.

    The z column is the head model's (pan and tilt, the stand taken as aligned), rotated and
    scaled onto the image by the 2-D Procrustes fit of the model's x and y columns to the
    measured ones, which absorbs the unknown roll and scale.

    ``pitch``: the gripper's axis' elevation as commanded (0 level). The stripes
    then lie along the tilted axis: their image is cos·(horizontal heading) + sin·z, so the
    heading's column is that less the z column's part, fitted with it (a few rounds: the z
    column's fit depends on the x and y columns, so the two are fitted in turn)."""
    u_r = np.array([math.cos(yaw), math.sin(yaw)])
    u_t = np.array([-math.sin(yaw), math.cos(yaw)])
    col_r = view.alpha_dir * view.g_l / G_l  # image of 1 mm along the gripper's axis
    col_t = view.beta_dir * view.g_w / G_w  # image of 1 mm along its lateral axis
    pred = predicted_camera_rows(view.pan, view.tilt)
    c, s = math.cos(pitch), math.sin(pitch)
    col_z = np.zeros(2)
    for _ in range(1 if pitch == 0.0 else 20):  # converges by about sin(pitch) a round
        last = col_z
        col_h = (col_r - s * col_z) / c  # image of 1 mm along the axis' heading, level
        # M[:, :2] @ [u_r u_t] = [col_h col_t]  =>  M[:, :2] = [col_h col_t] @ [u_r u_t]^T
        a = np.column_stack([col_h, col_t]) @ np.vstack([u_r, u_t])
        u, _, vt = np.linalg.svd(a @ pred[:, :2].T)
        rot = u @ np.diag([1.0, float(np.sign(np.linalg.det(u @ vt)))]) @ vt
        scale = float(np.trace(rot.T @ a @ pred[:, :2].T)) / float(np.sum(pred[:, :2] ** 2))
        col_z = scale * rot @ pred[:, 2]
        if float(np.linalg.norm(col_z - last)) < 1e-9 * max(float(np.linalg.norm(col_z)), 1e-9):
            break
    return np.column_stack([a, col_z])


def triangulate(ms: list[np.ndarray], seps: list[np.ndarray]) -> np.ndarray:
    """Δ minimising Σ |M_c Δ − sep_c|² over the cameras."""
    a = np.vstack(ms)
    b = np.concatenate(seps)
    return np.asarray(np.linalg.lstsq(a, b, rcond=None)[0])


def lsq_displacement(
    left: CameraView, right: CameraView, G_l: float, G_w: float, yaw: float, pitch: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Δ from P to O, and the stacked 4 x 3 image Jacobian used for it."""
    ms = [affine_camera(v, G_l, G_w, yaw, pitch) for v in (left, right)]
    seps = [v.o - v.p for v in (left, right)]
    return triangulate(ms, seps), np.vstack(ms)
