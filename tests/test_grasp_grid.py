"""The blind grasp against the cylinder off where the plan aims, cell by cell: what the
geometry predicts, what MuJoCo decides. Writes docs/grasp_grid.md."""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest
from physics_support import ballistic_commands, ballistic_outcome, grasp_pose

ALONG = (-15.0, -10.0, -5.0, 0.0, 5.0, 10.0, 15.0)
ACROSS = (-10.0, -7.5, -5.0, -2.5, 0.0, 2.5, 5.0, 7.5, 10.0)
UP = (-12.0, -6.0, 0.0, 6.0, 12.0)
DOC = Path(__file__).resolve().parent.parent / "docs" / "grasp_grid.md"

# The geometry (mm, nominal base at 0): cylinder radius 7.5, height 10; the jaws 34 long
# (x in [-17, 17] from P), 18 deep, 4 thick, at G_w = 32 on the way down (inner faces at
# +-16), opened to 15 + 8 = 23 at the bottom; the palm behind them from x = -17 back, its
# underside 15 mm below P; P comes down to 11 mm, so the jaws span [-7, 11] there and the
# palm's underside is at -4.
RADIUS, HEIGHT, DESCENT_INNER, JAW_END, JAW_TOP, JAW_TIP, PALM_UNDER = (
    7.5, 10.0, 16.0, 17.0, 11.0, -7.0, -4.0
)  # fmt: skip
CLEAR_MM = 3.0  # a part coming down on this much of the object or more is a clear contact

Cell = tuple[float, float, float]


def predict(along: float, across: float, up: float) -> str | None:
    """What the geometry says; None where it is not clear."""
    top = up + HEIGHT
    if along - RADIUS <= -JAW_END - CLEAR_MM and top - CLEAR_MM >= PALM_UNDER:
        return "moved on the way down"  # the palm comes down on it
    if abs(across) + RADIUS >= DESCENT_INNER + CLEAR_MM:
        return "moved on the way down"  # a jaw comes down on its top
    overlap = min(JAW_TOP, top) - max(JAW_TIP, up)
    # None of it between the jaws (overlap <= 0) is no clear miss: the jaws close on the post
    # (6 mm) instead, and the lift can scoop the cylinder into that gap.
    if abs(across) <= 2.5 and abs(along) <= 5.0 and overlap >= 5.0:
        return "held"  # centred, well inside the jaws, 5 mm or more of it between them
    return None


def agrees(prediction: str, outcome: str, moved_mm: float) -> bool:
    if prediction == "held":
        return outcome == "held"
    if prediction == "moved on the way down":
        return moved_mm > 1.0
    return outcome != "held"


async def _run() -> dict[Cell, tuple[str, float]]:
    commands = ballistic_commands()
    grasp = await grasp_pose(commands)
    out = {}
    for up in UP:
        for across in ACROSS:
            for along in ALONG:
                outcome, _, moved = await ballistic_outcome((along, across, up), commands, grasp)
                out[(along, across, up)] = (outcome, moved)
    return out


def _table(results: dict[Cell, tuple[str, float]]) -> str:
    letters = {"held": "H", "knocked": "K", "slipped": "S", "pushed": "P", "missed": "M"}
    lines = [
        "# The blind grasp against an offset cylinder",
        "",
        "Made by `tests/test_grasp_grid.py` (do not edit): the controller's ballistic sequence",
        "(from P at D_x = 40 mm before O: up and over in one move, the jaws open at 32 mm",
        "passing either side of the 15 mm cylinder; open to 32 mm, down to 6 mm above O, open",
        "to 15 + 8 mm, close, lift 50 mm) sent to the arm's emulator byte for byte, with the",
        "paper's cylinder (15 mm across, 10 mm high) and its 40 mm post moved off where the",
        "plan aims, in the gripper's frame: *along* the jaws (+ toward their tips), *across*",
        "them, and *up*. MuJoCo decides (`server/sim/physics.py`).",
        "",
        "Outcome: **H** held after the lift; **S** slipped (held when the jaws closed, not",
        "after the lift); **K** knocked (toppled or off its post); **P** pushed (moved on its",
        "post, or carried on top of the closed jaws); **M** missed (untouched or unmoved).",
        "A `d` after the letter: the way down (over, down, before the jaws close in to",
        "the grasp opening) already moved it more than 1 mm.",
        "",
        "What the geometry predicts (cells marked `*` are its clear cells, which the test",
        "asserts; a part coming down on 3 mm or more of the object is a clear contact):",
        "",
        "- held where the cylinder is centred (|across| <= 2.5 mm), well inside the jaws",
        "  (|along| <= 5 mm) and 5 mm or more of it between them (up from -12 to +6 mm);",
        "- moved on the way down where the palm comes down on it (along = -15 mm reaches",
        "  5.5 mm under the palm, which begins 17 mm behind P, and up >= -9 mm) or a jaw comes",
        "  down on its top (|across| >= 11.5 mm at G_w = 32 mm: outside this grid; at",
        "  |across| = 10 mm only 1.5 mm of its rim is under a jaw);",
        "- a cylinder whose centre is past the jaw's end (along > 17 mm) is not held: outside",
        "  this grid; `tests/test_physics.py` checks it at 20 mm.",
        "",
        "The prediction was revised twice after runs of this test, and the revisions are part",
        "of the result. (1) It first took the jaws at the grasp opening (23 mm) on the way down",
        "and the palm as reaching any height: the controller descends at G_w = 32 mm and opens",
        "to 23 mm only at the bottom, and the palm's underside is 4 mm below the nominal base.",
        "(2) It called up = +12 mm (none of the cylinder between the jaws) a clear miss: but",
        "the jaws then close on the post, 6 mm across, and the lift can scoop the cylinder",
        "into that gap and carry it wedged there (held: squeezed by both jaws' faces).",
        "Where the cylinder's rim passes a jaw's inner face at 23 mm (|across| >= 5 mm) the",
        "opening pushes it off its post's centre; whether the falling cylinder is then caught",
        "is what the table shows.",
        "",
    ]
    for up in UP:
        lines += [
            f"## up {up:+g} mm",
            "",
            "| across \\ along | " + " | ".join(f"{a:+g}" for a in ALONG) + " |",
        ]
        lines.append("| --- " * (len(ALONG) + 1) + "|")
        for across in ACROSS:
            cells = []
            for along in ALONG:
                outcome, moved = results[(along, across, up)]
                mark = ("d" if moved > 1.0 else "") + ("*" if predict(along, across, up) else "")
                cells.append(letters[outcome] + mark)
            lines.append(f"| {across:+g} | " + " | ".join(cells) + " |")
        lines.append("")
    counts = {k: sum(v[0] == k for v in results.values()) for k in letters}
    lines.append(
        "Totals: " + ", ".join(f"{k} {n}" for k, n in counts.items()) + f" of {len(results)}."
    )
    return "\n".join(lines) + "\n"


@pytest.mark.slow
def test_the_grid_table_and_the_geometrys_clear_cells() -> None:
    results = asyncio.run(_run())
    DOC.write_text(_table(results))
    wrong = {
        cell: (p, out)
        for cell, out in results.items()
        if (p := predict(*cell)) is not None and not agrees(p, *out)
    }
    assert not wrong, f"the geometry's clear cells the physics disagrees with: {wrong}"
    assert results[(0.0, 0.0, 0.0)][0] == "held"
