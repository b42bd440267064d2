"""Our per-pair vision against two libraries' blob finders and a floor, on the same frames.

- ``ours``: ``features.extract`` on both images (threshold against the local background,
  coarse to fine: full resolution only in boxes round the tiles that can hold a bright
  pixel; components, moments, stripe pairing with sub-pixel lengths, object, its width): the whole
  per-pair pipeline the grasp loop runs.
- ``simpleblob``: OpenCV's ``SimpleBlobDetector`` finding the bright blobs (its own series of
  global thresholds, contours, area limits; no circularity, convexity or inertia filters). It
  gives centres and sizes only: no orientation, length or pixels, so it could not feed the
  stripe pairing; this is its blob step alone.
- ``skimage``: our threshold (``segmentation.binarise``), then scikit-image's ``label`` and
  ``regionprops``, reading what a ``Blob`` holds (area, centroid, orientation, axis lengths,
  bounding box; binary moments, where ours weighs by contrast).
- ``floor``: one ``cv2.threshold`` at a fixed level and one ``cv2.connectedComponentsWithStats``
  per image: the least any component-based blob finder does.

Every method runs on the same pairs, interleaved pair by pair and in a rotating order, so a
change of machine load falls on all of them alike. Each reports the blobs it found (area at
least the segmentation's ``min_area``) on every image.
"""

from __future__ import annotations

import contextlib
import cProfile
import gc
import io
import pstats
import time
from collections.abc import Callable, Iterator
from functools import partial
from typing import Any

import cv2
import numpy as np

from server.bench.frames import Pair
from server.bench.timing import summary, time_calls
from server.devices.camera.frame import CCIR_SIZE
from server.pipeline.features import (
    LEFT,
    FeatureParams,
    GripperFeatures,
    extract,
    find_gripper,
    find_object,
)
from server.pipeline.segmentation import (
    Blob,
    Segmentation,
    SegmentationParams,
    binarise,
    candidate_boxes,
    components,
    contrast_weights,
    extent_along,
    from_mean,
    segment,
    tile_stats,
    upsample,
)

METHODS = ("ours", "simpleblob", "skimage", "floor")
PEERS = ("simpleblob", "skimage")
FLOOR_LEVEL = 128
"""The floor's one global threshold: midway between the dark table (40-60 under our light)
and the stripes and object (170-235)."""
TARGET_MS = 2.0
"""Issue 17: per stereo pair, 5 % of a frame period."""
TARGET = f"our whole per-pair pipeline at most {TARGET_MS:g} ms per pair (median)"

Counts = tuple[int, int]
PairFn = Callable[[np.ndarray, np.ndarray], Counts]


def simple_blob_detector(min_area: int, max_area: float) -> cv2.SimpleBlobDetector:
    p = cv2.SimpleBlobDetector.Params()
    p.filterByColor = True
    p.blobColor = 255
    p.filterByArea = True
    p.minArea = float(min_area)
    p.maxArea = float(max_area)
    p.filterByCircularity = False
    p.filterByConvexity = False
    p.filterByInertia = False
    # Thresholds from just above the brightest table (our contrast level over it) to below
    # the object's sides: 100, 120, ..., 180; a blob must persist over two of them.
    p.minThreshold = 100.0
    p.maxThreshold = 200.0
    p.thresholdStep = 20.0
    p.minRepeatability = 2
    return cv2.SimpleBlobDetector.create(p)


def make_methods(width: int = CCIR_SIZE[0], height: int = CCIR_SIZE[1]) -> dict[str, PairFn]:
    from skimage.measure import label, regionprops

    fp = FeatureParams()
    sp = fp.segmentation
    sbd = simple_blob_detector(sp.min_area, width * height / 4)

    def ours(left: np.ndarray, right: np.ndarray) -> Counts:
        return len(extract(left, fp).blobs), len(extract(right, fp).blobs)

    def simpleblob(left: np.ndarray, right: np.ndarray) -> Counts:
        return len(sbd.detect(left)), len(sbd.detect(right))

    def _skimage(img: np.ndarray) -> int:
        mask, _ = binarise(img, sp)
        n = 0
        for r in regionprops(label(mask, connectivity=2)):
            if r.area < sp.min_area:
                continue
            _ = (r.centroid, r.orientation, r.axis_major_length, r.axis_minor_length, r.bbox)
            n += 1
        return n

    def skimage(left: np.ndarray, right: np.ndarray) -> Counts:
        return _skimage(left), _skimage(right)

    def _floor(img: np.ndarray) -> int:
        _, mask = cv2.threshold(img, FLOOR_LEVEL, 255, cv2.THRESH_BINARY)
        _, _, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
        return int(np.count_nonzero(stats[1:, cv2.CC_STAT_AREA] >= sp.min_area))

    def floor(left: np.ndarray, right: np.ndarray) -> Counts:
        return _floor(left), _floor(right)

    return {"ours": ours, "simpleblob": simpleblob, "skimage": skimage, "floor": floor}


def interleaved(
    methods: dict[str, PairFn], pairs: list[Pair], rounds: int
) -> dict[str, list[float]]:
    """Seconds per pair for every method: ``rounds`` passes over the pairs."""
    out: dict[str, list[float]] = {m: [] for m in methods}
    names = list(methods)
    clock = time.perf_counter_ns
    for r in range(rounds):
        order = names[r % len(names) :] + names[: r % len(names)]
        for left, right in pairs:
            for m in order:
                fn = methods[m]
                t0 = clock()
                fn(left, right)
                out[m].append((clock() - t0) * 1e-9)
    return out


@contextlib.contextmanager
def opencv_threads(n: int | None) -> Iterator[int]:
    """OpenCV's thread count for a block (None: leave it); yields the count in force."""
    before = cv2.getNumThreads()
    if n is not None:
        cv2.setNumThreads(n)
    try:
        yield cv2.getNumThreads()
    finally:
        cv2.setNumThreads(before)


def compare(pairs: list[Pair], rounds: int, threads: int | None = None) -> dict[str, Any]:
    """The four methods on the same pairs: per-pair times, ratios to the floor, blobs found.

    ``threads``: OpenCV's thread count for the run (None: its default). Components with
    stats run in parallel in OpenCV; SimpleBlobDetector does not.
    """
    with opencv_threads(threads) as n:
        result = _compare(pairs, rounds)
    result["opencv_threads"] = n
    return result


def _compare(pairs: list[Pair], rounds: int) -> dict[str, Any]:
    methods = make_methods()
    fp = FeatureParams()
    counts = {m: [list(fn(l_, r_)) for l_, r_ in pairs] for m, fn in methods.items()}  # warm-up
    found = []
    for left, right in pairs:
        fl, fr = extract(left, fp), extract(right, fp)
        found.append([f.gripper is not None and f.obj is not None for f in (fl, fr)])
    gc.collect()
    samples = interleaved(methods, pairs, rounds)
    floor_median = float(np.median(samples["floor"]))
    sbd = simple_blob_detector(
        fp.segmentation.min_area, CCIR_SIZE[0] * CCIR_SIZE[1] / 4
    ).getParams()
    config = {
        "min_area": fp.segmentation.min_area,
        "ours_contrast": fp.segmentation.contrast,
        "floor_threshold": FLOOR_LEVEL,
        "simpleblob": {
            k: getattr(sbd, k)
            for k in (
                "minThreshold",
                "maxThreshold",
                "thresholdStep",
                "minRepeatability",
                "minDistBetweenBlobs",
                "filterByColor",
                "blobColor",
                "filterByArea",
                "minArea",
                "maxArea",
                "filterByCircularity",
                "filterByConvexity",
                "filterByInertia",
            )
        },
    }
    result: dict[str, Any] = {
        "rounds": rounds,
        "pairs": len(pairs),
        "config": config,
        "methods": {},
    }
    for m in METHODS:
        s = summary(samples[m], "ms")
        s["ratio_to_floor"] = s["median_ms"] / (floor_median * 1e3)
        s["blobs_per_pair"] = counts[m]
        result["methods"][m] = s
    result["features_found"] = found
    ours = result["methods"]["ours"]["median_ms"]
    peers = {p: result["methods"][p]["median_ms"] for p in PEERS}
    result["target"] = {
        "text": TARGET,
        "within_target": ours <= TARGET_MS,
        # Beside it, as issue 9 asked: against the floor and the two peers.
        "within_2x_floor": ours <= 2.0 * floor_median * 1e3,
        **{f"faster_than_{p}": ours < t for p, t in peers.items()},
        "met": ours <= TARGET_MS,
    }
    return result


# -- where extract() spends its time ----------------------------------------------------------


def _inside(bbox: tuple[int, int, int, int], shape: tuple[int, ...]) -> bool:
    """As ``extract`` keeps blobs: not touching the image border."""
    x, y, w, h = bbox
    return x > 0 and y > 0 and x + w < shape[1] and y + h < shape[0]


def stages(images: list[np.ndarray], rounds: int) -> dict[str, Any]:
    """Median ms per image of each step of ``extract``, timed one by one on the same images.

    The steps follow ``segmentation.segment`` (coarse to fine) and ``features.extract``: every
    8 x 8 tile's mean and brightest pixel, the candidate boxes (the tiles that can hold a
    bright pixel, grouped; the background estimate included), the work in the boxes (the
    full-resolution background there, threshold, components, moments), then the features.
    The rest of segment is what it costs beyond the steps timed, by difference of medians
    (near 0: within the timing noise).
    """
    fp = FeatureParams()
    sp: SegmentationParams = fp.segmentation
    s = sp.background_scale
    stats_key, boxes_key, in_key = (
        "tile means and maxima",
        "background and candidate boxes",
        "in boxes: threshold, components",
    )
    acc: dict[str, list[float]] = {
        k: []
        for k in (
            "extract",
            "segment",
            stats_key,
            boxes_key,
            in_key,
            "find_gripper",
            "find_object + width",
        )
    }

    def obj(whole: list[Blob], g: GripperFeatures | None, seg: Segmentation) -> None:
        o = find_object(whole, g, fp)
        if o is not None:
            extent_along(seg, o.blob, g.lateral_dir if g is not None else LEFT)

    def boxes(tops: np.ndarray, mean: np.ndarray) -> list[tuple[int, int, int, int]]:
        return candidate_boxes(tops, from_mean(mean), sp)

    def in_boxes(img: np.ndarray, small: np.ndarray, found: list[tuple[int, ...]]) -> None:
        for tx0, ty0, tx1, ty1 in found:
            x0, y0, x1, y1 = tx0 * s, ty0 * s, tx1 * s, ty1 * s
            bg = upsample(small, s, x0, y0, x1, y1)
            components(contrast_weights(img[y0:y1, x0:x1], bg, sp), sp, x0, y0)

    def once(key: str, fn: Callable[..., object], *args: Any) -> None:
        acc[key] += time_calls(partial(fn, *args), 1)

    for _ in range(rounds):
        for img in images:
            once("extract", extract, img, fp)
            once("segment", segment, img, sp)
            once(stats_key, tile_stats, img, s)
            mean, tops = tile_stats(img, s)
            once(boxes_key, boxes, tops, mean)
            small = from_mean(mean)
            found = candidate_boxes(tops, small, sp)
            once(in_key, in_boxes, img, small, found)
            seg = segment(img, sp)
            whole = [b for b in seg.blobs if _inside(b.bbox, img.shape)]
            once("find_gripper", find_gripper, whole, fp, seg)
            once("find_object + width", obj, whole, find_gripper(whole, fp, seg), seg)
    med = {k: float(np.median(v)) * 1e3 for k, v in acc.items()}
    seg_parts = (stats_key, boxes_key, in_key)
    rest = "rest of segment (by difference)"
    med[rest] = max(0.0, med["segment"] - sum(med[k] for k in seg_parts))
    total = med["extract"]
    order = [*seg_parts, rest, "find_gripper", "find_object + width"]
    return {
        "per_image_ms": {k: med[k] for k in ["extract", "segment", *order]},
        "share_of_extract": {k: med[k] / total for k in order},
    }


def profile(images: list[np.ndarray], calls: int, top: int = 12) -> list[dict[str, Any]]:
    """cProfile of ``extract`` over ``calls`` images: the functions with most own time."""
    fp = FeatureParams()
    prof = cProfile.Profile()
    prof.enable()
    for i in range(calls):
        extract(images[i % len(images)], fp)
    prof.disable()
    st = pstats.Stats(prof, stream=io.StringIO())
    rows = []
    for (file, line, fn), (_cc, nc, tt, ct, _callers) in st.stats.items():  # type: ignore[attr-defined]
        where = fn if file == "~" else f"{file.rsplit('/', 1)[-1]}:{line}({fn})"
        rows.append(
            {
                "function": where,
                "calls_per_extract": nc / calls,
                "own_ms_per_extract": tt / calls * 1e3,
                "cumulative_ms_per_extract": ct / calls * 1e3,
            }
        )
    rows.sort(key=lambda r: -r["own_ms_per_extract"])
    return rows[:top]


# -- growth with image size ---------------------------------------------------------------------


def by_size(sized: dict[tuple[int, int], list[Pair]], rounds: int) -> list[dict[str, Any]]:
    """Ours and the floor per pair at each image size (same scenes, intrinsics scaled)."""
    rows = []
    for (w, h), pairs in sized.items():
        methods = make_methods(w, h)
        pick = {m: methods[m] for m in ("ours", "floor")}
        counts = [list(pick["ours"](a, b)) for a, b in pairs]
        fp = FeatureParams()
        found = [
            [f.gripper is not None and f.obj is not None for f in (extract(a, fp), extract(b, fp))]
            for a, b in pairs
        ]
        gc.collect()
        samples = interleaved(pick, pairs, rounds)
        ours, floor = summary(samples["ours"], "ms"), summary(samples["floor"], "ms")
        mpx = 2 * w * h / 1e6  # both images
        rows.append(
            {
                "width": w,
                "height": h,
                "megapixels_per_pair": mpx,
                "ours": ours,
                "floor": floor,
                "ours_ms_per_megapixel": ours["median_ms"] / mpx,
                "floor_ms_per_megapixel": floor["median_ms"] / mpx,
                "ratio_to_floor": ours["median_ms"] / floor["median_ms"],
                "ours_blobs_per_pair": counts,
                "features_found": found,
            }
        )
    ref = next((r for r in rows if (r["width"], r["height"]) == CCIR_SIZE), rows[0])
    for r in rows:
        r["ours_vs_768x576"] = r["ours"]["median_ms"] / ref["ours"]["median_ms"]
    return rows
