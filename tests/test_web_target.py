"""The operator's choice in Chromium: with three objects in view, a click on one in the
left camera's view makes the grasp take that one, by the simulator's truth."""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from test_web_dashboard import CHROMIUM, CHROMIUM_ARGS, TOKEN, Daemon, serve, until

CONFIG = """\
[rig]
simulated = true
time_scale = 0.1
"""
ROW_Y_MM = (-35.0, 35.0)
"""Objects 1 and 2, beside the default object 0 at (300, 0), as tests/target_support.py."""

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not CHROMIUM.exists(), reason="Debian's Chromium is not installed"),
]


@pytest.fixture(scope="module")
def daemon(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Daemon]:
    yield from serve(tmp_path_factory.mktemp("web-target"), CONFIG)


def seen_at(truth: dict[str, Any], index: int, side: str) -> tuple[float, float]:
    """Where the true camera sees object ``index``'s centroid (pinhole and k1: the second
    order term moves a point near the centre by far less than a pixel)."""
    cam = truth["cameras"][side]
    k = cam["intrinsics"]
    p = np.array(truth["objects"][index]["centroid_mm"]) - np.array(cam["centre_mm"])
    x, y, z = p @ np.array(cam["rotation"])
    xn, yn = x / z, y / z
    f = 1.0 + k["k1"] * (xn * xn + yn * yn)
    return k["fx"] * xn * f + k["cx"], k["fy"] * yn * f + k["cy"]


def heads_still(daemon: Daemon) -> bool:
    """The heads have stopped (the vergence loop has centred each on an object)."""
    a = daemon.get("sim/truth")["ptu"]
    time.sleep(0.5)
    return bool(a == daemon.get("sim/truth")["ptu"])


def test_a_click_in_the_left_view_chooses_the_object_the_grasp_takes(
    daemon: Daemon, tmp_path: Any
) -> None:
    sync_api = pytest.importorskip("playwright.sync_api")
    index = 2  # not the one the default rule would take in either view
    for y in ROW_Y_MM:
        daemon.post("sim/objects", {"x": 300.0, "y": y, "z": 40.0})
    until(lambda: heads_still(daemon), 30, "the heads verged", daemon)
    with sync_api.sync_playwright() as p:
        context = p.chromium.launch_persistent_context(
            str(tmp_path / "profile"), executable_path=str(CHROMIUM), args=CHROMIUM_ARGS,
            headless=True, viewport={"width": 1280, "height": 800},
        )  # fmt: skip
        errors: list[str] = []
        try:
            page = context.pages[0] if context.pages else context.new_page()
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.set_default_timeout(15000)
            page.goto(daemon.url + "/")
            page.wait_for_selector("#login[open]")
            page.fill("#login-token", TOKEN)
            page.click("#login-submit")
            page.wait_for_selector("#link.ok")
            until(lambda: page.evaluate("document.querySelector('#cam-left').naturalWidth") > 0,
                  10, "the left camera's first frame")  # fmt: skip
            u, v = seen_at(daemon.get("sim/truth"), index, "left")
            box = page.locator("#cam-left").bounding_box()
            scale = min(box["width"] / 768, box["height"] / 576)
            x = (box["width"] - 768 * scale) / 2 + u * scale
            y = (box["height"] - 576 * scale) / 2 + v * scale
            page.click("#cam-left", position={"x": x, "y": y})
            until(lambda: daemon.get("target")["target"]["left"] is not None, 10, "chosen", daemon)
            chosen = daemon.get("target")["target"]
            # Matched in the right view too: the same object, by the truth.
            truth = daemon.get("sim/truth")
            for side in ("left", "right"):
                seen = [seen_at(truth, i, side) for i in range(3)]
                gaps = [np.hypot(s[0] - chosen[side][0], s[1] - chosen[side][1]) for s in seen]
                assert int(np.argmin(gaps)) == index, (side, chosen, seen)
            # A miss in this crowded row (objects 35 mm apart) happens now and then: the
            # operator starts again, and the choice holds until a grasp has taken it.
            records = []
            for _ in range(2):
                n = len(daemon.get("grasps")["grasps"])
                page.click("#grasp-start")
                until(lambda: len(daemon.get("grasps")["grasps"]) > n, 10, "started", daemon)  # noqa: B023
                gid = daemon.get("grasps")["grasps"][-1]["id"]
                until(lambda: daemon.get(f"grasp/{gid}")["state"] == "done", 60, "done", daemon)  # noqa: B023
                records.append(daemon.get(f"grasp/{gid}"))
                if records[-1]["outcome"] == "succeeded":
                    break
                assert daemon.get("target")["target"]["left"] is not None  # still chosen
                daemon.post("arm/jaw/open", {})
                daemon.post("arm/move_to", {"x_mm": 250.0, "y_mm": 0.0, "z_mm": 200.0})
            assert records[-1]["outcome"] == "succeeded", records
            held = [o["index"] for o in daemon.get("sim/truth")["objects"] if o["state"] == "held"]
            assert held == [index]
            assert not errors, errors
        finally:
            context.close()
