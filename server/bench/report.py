"""The bench's figures as a readable table (stdout) and as JSON."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from server.bench.run import finite
from server.bench.speed import lines as lift_lines
from server.bench.vision import METHODS

LABELS = {
    "ours": "ours: extract() x 2 (whole pipeline)",
    "simpleblob": "OpenCV SimpleBlobDetector x 2",
    "skimage": "threshold + skimage label/regionprops x 2",
    "floor": "floor: cv2.threshold + CCWithStats x 2",
}


def _f(x: float | None, digits: int = 2) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def _counts(rows: list[list[int]]) -> str:
    return " ".join(f"{a}/{b}" for a, b in rows[:6]) + (" ..." if len(rows) > 6 else "")


def _verdict(t: dict[str, Any]) -> str:
    def yn(ok: bool) -> str:
        return "yes" if ok else "no"

    return (
        f"{'MET' if t['met'] else 'NOT MET'} (beside it: within 2x floor: "
        f"{yn(t['within_2x_floor'])}, faster than SimpleBlobDetector: "
        f"{yn(t['faster_than_simpleblob'])}, faster than skimage: {yn(t['faster_than_skimage'])})"
    )


def _seg_rows(add: Callable[[str], None], seg: dict[str, Any], title: str) -> None:
    add(f"  {title}:")
    add(
        f"  {'method':<44} {'median ms':>9} {'p90 ms':>8} {'p99 ms':>8} {'x floor':>8}"
        "  blobs L/R per pair"
    )
    for k in METHODS:
        s = seg["methods"][k]
        add(
            f"  {LABELS[k]:<44} {s['median_ms']:9.2f} {s['p90_ms']:8.2f} {s['p99_ms']:8.2f} "
            f"{s['ratio_to_floor']:8.2f}  {_counts(s['blobs_per_pair'])}"
        )
    found = sum(all(f) for f in seg["features_found"])
    add(f"  gripper and object found in both images: {found} of {len(seg['features_found'])} pairs")
    add(f"  target (issue 17): {seg['target']['text']}: {_verdict(seg['target'])}")


def table(r: dict[str, Any]) -> str:
    m = r["machine"]
    o = r["bench"]["options"]
    lines: list[str] = []
    add = lines.append
    add(f"graspd bench{' (quick)' if o['quick'] else ''}  {r['bench']['started']}")
    add(
        f"machine: {m['cpu']}, {m['cores']} cores ({m['machine']}); Python {m['python']}, "
        f"numpy {m['numpy']}, OpenCV {m['opencv']} "
        f"({m['opencv_threads']} threads), "
        f"scikit-image {m['scikit_image']}"
    )
    sections = m.get("load_by_section", [])
    others = [s["others_cores"] for s in sections if s["others_cores"] is not None]
    add(
        f"load average (1/5/15 min): {m['load_average']} at start, {m['load_average_end']} at end;"
        + (
            f" other processes kept {min(others):.2f}-{max(others):.2f} of the {m['cores']} cores"
            " busy during the sections (see the end)"
            if others
            else ""
        )
    )
    fr = r["frames"]
    add("")
    add(
        f"Segmentation + features per stereo pair: {fr['pairs']} pairs {fr['width']}x"
        f"{fr['height']} (frames {fr['digest']}), gripper + object + distractor in view, "
        f"{r['segmentation']['rounds']} rounds interleaved"
    )
    seg = r["segmentation"]
    _seg_rows(add, seg, f"OpenCV default threads ({seg['opencv_threads']}), as the daemon runs")
    _seg_rows(add, seg["single_thread"], "OpenCV on one thread (less sensitive to load)")
    cfg = seg["config"]["simpleblob"]
    add(
        f"  SimpleBlobDetector: thresholds {cfg['minThreshold']:g}-{cfg['maxThreshold']:g} step "
        f"{cfg['thresholdStep']:g}, area >= {cfg['minArea']:g}; it gives centres and sizes only"
        " (no orientation, length or pixels to pair stripes with): its blob step alone"
    )
    t = seg["target"]
    prof = seg["profile"]
    title = "where extract() spends its time" + (" (target not met)" if not t["met"] else "")
    add(f"  {title}, median ms per image:")
    st = prof["stages"]
    per, share = st["per_image_ms"], st["share_of_extract"]
    add(f"    extract {per['extract']:.2f} = segment {per['segment']:.2f} + features")
    for k, v in share.items():
        add(f"    {k:<32} {per[k]:7.3f}  {v * 100:5.1f} %")
    add("    cProfile, own time per extract() call:")
    for row in prof["functions"][:8]:
        add(
            f"    {row['own_ms_per_extract']:7.3f} ms  {row['calls_per_extract']:6.1f} calls  "
            f"{row['function']}"
        )

    est = r["estimate"]
    add("")
    add(f"Estimate and control step ({est['calls']} calls each), microseconds")
    add(f"  {'':<34} {'median':>8} {'p90':>8}")
    for k, label in (
        ("paper", "DisplacementEstimator paper"),
        ("lsq", "DisplacementEstimator lsq"),
        ("adaptive", "DisplacementEstimator adaptive"),
        ("approach_step", "approach_step"),
    ):
        add(f"  {label:<34} {est[k]['median_us']:8.1f} {est[k]['p90_us']:8.1f}")

    add("")
    add("End to end on the embedded simulated rig (ControlService, a fresh rig per grasp)")
    add(
        f"  {'device time':<22} {'grasps':>6} {'ok':>3} {'reps':>5} {'per grasp s':>11} "
        f"{'per rep s':>9} {'p90':>6} {'loop Hz':>8} {'first rep s':>11} {'compute ms':>10}"
    )
    for key, label in (
        ("time_scale_0", "0 (code's own cost)"),
        ("time_scale_1", "1 (real speeds)"),
    ):
        e = r["end_to_end"][key]
        if e.get("skipped"):
            add(f"  {label:<22} skipped ({e['reason']})")
            continue
        per = e.get("per_repetition")
        firsts = [g["to_first_repetition_s"] for g in e["grasps"] if g["to_first_repetition_s"]]
        comp = e.get("estimate_and_step_ms")
        add(
            f"  {label:<22} {len(e['grasps']):6d} {e['succeeded']:3d} "
            f"{e['repetitions_mean']:5.1f} {e['per_grasp']['median_s']:11.2f} "
            f"{_f(per['median_s'] if per else None, 3):>9} "
            f"{_f(per['p90_s'] if per else None, 3):>6} {_f(e.get('loop_hz'), 1):>8} "
            f"{_f(sorted(firsts)[len(firsts) // 2] if firsts else None):>11} "
            f"{_f(comp['median_ms'] if comp else None, 3):>10}"
        )
    fps = r["end_to_end"]["time_scale_0"]["camera_fps"]
    add(
        "  the paper's loop: 2.5-3 Hz. per rep: between repetition timestamps (move, look, "
        "verge, estimate); first rep: vergence + search + first look;"
    )
    add(
        f"  at device time 0 a look waits for the first frame exposed after the move: the "
        f"cameras' {fps:g} frames/s ({1e3 / fps:.0f} ms) bound the loop, not the code"
    )

    add("")
    lift = r["end_to_end"].get("time_to_lift", {"skipped": True, "reason": "not run"})
    if lift.get("skipped"):
        add(f"Time to lift at real speed: skipped ({lift['reason']})")
    else:
        lines.extend(lift_lines(lift))
    add("")
    add("Growth with image size (same scenes, intrinsics scaled with the image), per pair")
    add(
        f"  {'size':<11} {'Mpx':>5} {'ours ms':>8} {'p90':>7} {'floor ms':>8} {'x floor':>7} "
        f"{'ours ms/Mpx':>11} {'vs 768':>6}  ours blobs L/R, features found"
    )
    for g in r["growth"]["image_size"]:
        found = sum(all(f) for f in g["features_found"])
        add(
            f"  {g['width']}x{g['height']:<6} {g['megapixels_per_pair']:5.2f} "
            f"{g['ours']['median_ms']:8.2f} {g['ours']['p90_ms']:7.2f} "
            f"{g['floor']['median_ms']:8.2f} {g['ratio_to_floor']:7.2f} "
            f"{g['ours_ms_per_megapixel']:11.2f} {g['ours_vs_768x576']:6.2f}  "
            f"{_counts(g['ours_blobs_per_pair'])}, {found}/{len(g['features_found'])}"
        )
    add("")
    add("Experiment wall time (server.experiments.runner.run_jobs, device time 0)")
    add(
        f"  {'trials':>6} {'workers':>7} {'method':<9} {'wall s':>7} {'s/trial':>7} "
        f"{'trials/s':>8} {'speedup':>7} {'ok':>3}"
    )
    for e in r["growth"]["experiments"]:
        add(
            f"  {e['trials']:6d} {e['workers']:7d} {e['method']:<9} {e['wall_s']:7.2f} "
            f"{e['per_trial_s']:7.2f} {e['trials_per_s']:8.2f} "
            f"{_f(e['speedup_vs_1_worker']):>7} {e['succeeded']:3d}"
        )
    add("")
    add("World physics (trial wall time at device time 0, the same trials on each backend;")
    add("  the kinematic world holds nothing, so its grasps fail after the same sequence)")
    add(f"  {'physics':<10} {'trials':>6} {'mean s':>7} {'median s':>8} {'ratio':>6} {'ok':>3}")
    for w in r.get("world_physics", []):
        add(
            f"  {w['physics']:<10} {w['trials']:6d} {w['trial_wall_s_mean']:7.2f} "
            f"{w['trial_wall_s_median']:8.2f} {_f(w['vs_kinematic']):>6} {w['succeeded']:3d}"
        )
    add("")
    add("Machine load by section (cores busy: CPU seconds per wall second, from /proc/stat)")
    add(f"  {'section':<58} {'wall s':>6} {'load 1m':>7} {'ours':>5} {'others':>6}")
    for s_ in sections:
        add(
            f"  {s_['section'][:58]:<58} {s_['wall_s']:6.1f} {s_['load_average_start'][0]:7.2f} "
            f"{s_['own_cores']:5.2f} {_f(s_['others_cores']):>6}"
        )
    add("")
    add(f"bench took {r['bench']['duration_s']:.0f} s")
    return "\n".join(lines)


def write_json(path: Path, result: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(finite(result), indent=2) + "\n", encoding="utf-8")
