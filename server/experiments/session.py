"""Sessions: several grasps on one daemon, the object put somewhere else between them.

What a session carries from one grasp to the next here is adaptive's learnt model (the
daemon's own); the experimenter moves the object, opens the jaws and puts the arm back
behind the object, as an operator would, and clears the search memory, so that every grasp
starts as the first did. ``warm=False`` makes adaptive forget what it learnt before each
grasp: the same grasps without the warm start.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from server.composition import rig_factory
from server.daemon.control import ControlService
from server.daemon.supervisor import Supervisor
from server.devices import names
from server.devices.arm.base import ArmBase
from server.devices.arm.kinematics import ArmGeometry, in_workspace
from server.devices.errors import LimitError
from server.devices.stand.base import StandBase
from server.experiments.scenario import ProtocolConfig, TrialSpec
from server.experiments.trial import _ready, daemon_config, make_rig, reference_point
from server.sim.truth import Truth


@dataclass
class GraspResult:
    seed: int
    delta_range: tuple[float, float]
    method: str
    warm: bool
    grasp: int
    """1 is the session's first."""
    outcome: str
    success: bool
    error_mm: float | None
    repetitions: int

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def _next_start(obj: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Behind the object (toward the base), off to one side and above, as sample_trial:
    a pose the arm can take."""
    u = obj[:2] / np.linalg.norm(obj[:2])
    geom = ArmGeometry()
    for _ in range(100):
        radial, lateral = rng.uniform(50, 90), rng.uniform(-25, 25)
        start = np.array(
            [obj[0] - radial * u[0] - lateral * u[1], obj[1] - radial * u[1] + lateral * u[0],
             obj[2] + 5.0 + rng.uniform(5, 40)]
        )  # fmt: skip
        if in_workspace(geom, (*(float(c) for c in start), 0.0, 0.0))[0]:
            break
    return start


async def run_session(
    spec: TrialSpec,
    method: str,
    protocol: ProtocolConfig,
    gain: float,
    grasps: int = 5,
    warm: bool = True,
) -> list[GraspResult]:
    rig = make_rig(spec)
    sup = Supervisor(daemon_config(spec.rig.kind, protocol, gain), build=rig_factory(rig))
    ctl = ControlService(sup)
    ctl.install()
    at_loop_end: dict[str, Truth] = {}

    def scorer(kind: str, data: dict[str, Any]) -> None:
        if kind in ("grasp_repetition", "grasp_ballistic"):
            at_loop_end["truth"] = rig.truth()

    ctl.subscribe(scorer)
    rng = np.random.default_rng(spec.seed)
    out: list[GraspResult] = []
    try:
        await sup.start()
        await _ready(sup)
        stand, arm = sup.device(names.STAND, StandBase), sup.device(names.ARM, ArmBase)
        await stand.move_to(*spec.stand_axes_mm)
        rig.initialize()
        obj0 = np.array(spec.object_base_mm)
        await arm.move_to(*spec.gripper_start_mm)
        for g in range(1, grasps + 1):
            if g > 1:  # the operator: jaws open, the object elsewhere, the arm behind it
                await arm.open_jaw()
                a = rng.uniform(0, 2 * math.pi)
                obj = obj0 + np.array([20 * math.cos(a), 20 * math.sin(a), 0.0])
                rig.place_object(float(obj[0]), float(obj[1]), float(obj[2]))
                x, y, z = (float(c) for c in _next_start(obj, rng))
                try:
                    with contextlib.suppress(LimitError):  # over it, where the arm reaches
                        await arm.move_to(x, y, max(z, arm.pose()["z_mm"] or 0.0) + 40.0)
                    await arm.move_to(x, y, z)
                except LimitError:
                    break  # the operator cannot set the next grasp up: the session ends
            # Each grasp from the operator's start pose: the search memory would send the
            # arm to where the last grasp ended, before the old object (now 20 mm off, the
            # gripper then in its way), and the grasps would differ by more than the model.
            ctl.search_memory.forget()
            if not warm:
                ctl.model.forget()
            at_loop_end.clear()
            record = ctl.start_grasp(method)
            await ctl.wait(record.id)
            truth = at_loop_end.get("truth")
            error = None
            if truth is not None:
                ref = reference_point(truth, protocol.d_x_mm)
                error = float(np.linalg.norm(ref - np.array(truth.gripper.position_mm)))
            final = rig.truth().target
            held = final is not None and final.held
            out.append(
                GraspResult(spec.seed, spec.delta_range, method, warm, g, str(record.outcome),
                            held and str(record.outcome) == "succeeded", error,
                            len(record.repetitions))
            )  # fmt: skip
            if sup.snapshot()["ready"] is False:
                break  # a fault latched: the session ends here
    except Exception as e:  # a set-up that breaks ends its session, not the run
        out.append(GraspResult(spec.seed, spec.delta_range, method, warm, len(out) + 1,
                               f"error: {type(e).__name__}: {e}", False, None, 0))  # fmt: skip
    finally:
        await ctl.close()
        await sup.close()
    return out


def run_session_job(
    job: tuple[TrialSpec, str, ProtocolConfig, float, int, bool],
) -> list[GraspResult]:
    from server.experiments.runner import _quiet

    _quiet()
    return asyncio.run(run_session(*job))


def summary(results: list[GraspResult]) -> str:
    """Mean repetitions, error and success by method and grasp number."""
    lines = [f"{'method':14} {'grasp':>5} {'n':>4} {'succ.':>6} {'err. mm':>8} {'rep.':>6}"]
    keys = sorted({(r.method, r.warm) for r in results})
    for method, warm in keys:
        name = method if method != "adaptive" else f"adaptive {'warm' if warm else 'cold'}"
        for g in sorted({r.grasp for r in results}):
            rs = [r for r in results if (r.method, r.warm, r.grasp) == (method, warm, g)]
            if not rs:
                continue
            errs = [r.error_mm for r in rs if r.error_mm is not None]
            err = f"{np.mean(errs):8.2f}" if errs else f"{'-':>8}"
            succ = 100 * np.mean([r.success for r in rs])
            reps = np.mean([r.repetitions for r in rs])
            lines.append(f"{name:14} {g:>5} {len(rs):>4} {succ:5.0f}% {err} {reps:6.2f}")
    return "\n".join(lines)
