"""Audits for the overlap tests: what reached each simulated unit, and when motion was barred.

``Audit`` watches a running daemon on the embedded rig from two sides the daemon does not
control:

- at each emulator, every command as it arrives (``arrived``) and, for each motion command
  as it executes, the absolute target it makes from the unit's own state at that instant
  (an offset from where the unit really is, not from where the daemon thought it was),
  checked against the rig's limits (``violations``);
- on the daemon's event bus and e-stop, the intervals in which motion is barred: from an
  e-stop or a device fault until every fault is reset (``barred``).

``motion_while_barred`` then lists every motion command a driver wrote while motion was
barred, judged from the rig's state at the instant of the write (an e-stop latched, or any
device with a fault: read directly, not through the supervisor's interlock), and every
motion command that reached a unit without being such a legitimate write (the pty is FIFO:
the unit's motion commands must be the drivers' motion writes, in order).
"""

from __future__ import annotations

import math
import re
import time
from dataclasses import dataclass, field
from typing import Any

from reliability_support import JAW_MM, PAN, STAND_STEPS, TILT, TxRecorder, is_motion

from server.daemon.supervisor import Supervisor
from server.devices.arm.kinematics import ArmGeometry, Workspace, in_workspace
from server.devices.events import DeviceState, StateEvent

GEOMETRY = ArmGeometry()
WORKSPACE = Workspace()

_PTU = re.compile(rb"^\s*(PP|TP|PO|TO)([-+]?\d+)", re.IGNORECASE)
_ISEL = re.compile(rb"^@0([AM])([-+\d,]+)\r$")
_ARM = re.compile(rb"^(MP|DW|GW) ?([-+\d.,]*)\r$", re.IGNORECASE)
_HALTS = {
    "ptu": re.compile(rb"^\s*H[PT]?\s*$", re.IGNORECASE),
    "stand": re.compile(rb"^\xfd$"),
    "arm": re.compile(rb"^HL\r?$", re.IGNORECASE),
}


def is_halt(device: str, raw: bytes) -> bool:
    kind = "ptu" if device.startswith("ptu") else device
    return bool(_HALTS[kind].match(raw))


@dataclass
class Audit:
    sup: Supervisor
    arrived: dict[str, list[tuple[float, bytes]]] = field(default_factory=dict)
    violations: list[str] = field(default_factory=list)
    targets_checked: int = 0
    barred: list[list[float]] = field(default_factory=list)
    """[start, end] monotonic instants when motion was barred (end: inf while it lasts)."""
    estops: list[float] = field(default_factory=list)

    def __post_init__(self) -> None:
        rig = self.sup.rig
        assert rig is not None, "the audit needs the embedded rig"
        self.tx = TxRecorder(self.sup)
        self._undo: list[Any] = []
        self.writes: dict[str, list[tuple[bytes, bool]]] = {}
        """Per device, every motion command written and whether motion was barred then."""
        for name in self.tx.sent:
            self._watch_writes(name)
        for name, emu in rig.emulators.items():
            self.arrived[name] = []
            self._wrap(name, emu)
        self._unsubscribe = self.sup.bus.subscribe(self._on_event)
        estop = self.sup.emergency_stop

        async def timed_estop(reason: str = "emergency stop") -> None:
            self._bar(time.monotonic())
            self.estops.append(time.monotonic())
            await estop(reason)

        self.sup.emergency_stop = timed_estop  # type: ignore[method-assign]
        self._undo.append(lambda: delattr(self.sup, "emergency_stop"))

    def close(self) -> None:
        self.tx.close()
        self._unsubscribe()
        for undo in self._undo:
            undo()

    # -- barred intervals ----------------------------------------------------------------

    def _bar(self, t: float) -> None:
        if not self.barred or self.barred[-1][1] < math.inf:
            self.barred.append([t, math.inf])

    def _on_event(self, event: StateEvent) -> None:
        now = time.monotonic()
        if event.state == DeviceState.FAULTED:
            self._bar(now)
        elif event.previous == DeviceState.FAULTED and self.barred:
            clear = not self.sup.estopped and all(
                d.fault is None for d in self.sup.devices.values()
            )
            if clear and self.barred[-1][1] == math.inf:
                self.barred[-1][1] = now

    def barred_now(self) -> bool:
        return self.sup.estopped or any(d.fault is not None for d in self.sup.devices.values())

    def _watch_writes(self, name: str) -> None:
        line = self.sup.devices[name].line  # type: ignore[attr-defined]
        send = line._send  # TxRecorder's, which times the write

        def judged_send(payload: bytes, _send: Any = send) -> None:
            barred = self.barred_now()  # the state at the instant of the write
            _send(payload)
            if is_motion(name, payload):
                self.writes[name].append((payload, barred))

        self.writes[name] = []
        line._send = judged_send

    def motion_while_barred(self) -> list[str]:
        bad = []
        for name, writes in self.writes.items():
            bad += [f"{name}: {p!r} written while barred" for p, barred in writes if barred]
            arrived = [raw for _, raw in self.arrived[name] if is_motion(name, raw)]
            written = [p for p, _ in writes]
            # What reached the unit is what was written, in order (the last writes may still
            # be on their way).
            if arrived != written[: len(arrived)]:
                bad.append(
                    f"{name}: the unit got {arrived[-5:]!r}, not the writes {written[-5:]!r}"
                )
        return bad

    # -- what reached the units ------------------------------------------------------------

    def _wrap(self, name: str, emu: Any) -> None:
        split, handle = emu.split, emu.handle

        def logged_split(buf: bytearray) -> list[bytes]:
            out = split(buf)
            now = time.monotonic()
            self.arrived[name] += [(now, raw) for raw in out]
            return out

        async def audited_handle(raw: bytes) -> Any:
            self._check_target(name, emu, raw)
            return await handle(raw)

        emu.split, emu.handle = logged_split, audited_handle

        def undo(emu: Any = emu) -> None:
            del emu.split, emu.handle

        self._undo.append(undo)

    def _check_target(self, name: str, emu: Any, raw: bytes) -> None:
        if name.startswith("ptu"):
            m = _PTU.match(raw)
            if m is None:
                return
            word, value = m.group(1).upper(), int(m.group(2))
            axis = emu.pan if word in (b"PP", b"PO") else emu.tilt
            if word in (b"PO", b"TO"):
                value += round(axis.position())  # the unit counts in positions
            lo, hi = PAN if word[:1] == b"P" else TILT
            self._judge(lo <= value <= hi, f"{name}: {raw!r} targets {value}, outside {lo}..{hi}")
            return
        if name == "stand":
            m = _ISEL.match(raw)
            if m is None:
                return
            steps = [int(v) for v in m.group(2).split(b",")][0::2][:3]
            if m.group(1) == b"A":
                steps = [emu._counter(i) + s for i, s in enumerate(steps)]
            for i, (s, top) in enumerate(zip(steps, STAND_STEPS, strict=True)):
                self._judge(0 <= s <= top, f"stand: {raw!r} takes axis {i} to {s}, 0..{top}")
            return
        m = _ARM.match(raw)
        if m is None:
            return
        values = [float(v) for v in m.group(2).split(b",")] if m.group(2) else []
        if m.group(1).upper() == b"GW":
            self._judge(JAW_MM[0] <= values[0] <= JAW_MM[1], f"arm: {raw!r} jaw out of range")
            return
        if m.group(1).upper() == b"DW":
            x, y, z, p, r = emu.reported_pose()  # where the unit is as it executes the DW
            values = [x + values[0], y + values[1], z + values[2], math.degrees(p),
                      math.degrees(r)]  # fmt: skip
        x, y, z = values[:3]
        p = math.radians(values[3]) if len(values) > 3 else 0.0
        r = math.radians(values[4]) if len(values) > 4 else 0.0
        ok, why = in_workspace(GEOMETRY, (x, y, z, p, r), WORKSPACE)
        self._judge(ok, f"arm: {raw!r} targets ({x:.1f}, {y:.1f}, {z:.1f}): {why}")

    def _judge(self, ok: bool, what: str) -> None:
        self.targets_checked += 1
        if not ok:
            self.violations.append(what)
