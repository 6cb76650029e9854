"""Bad detections fed to the trackers. The policy, applied in one place (the common input check
``stcmot.trackers.base.as_detections``): rows with NaN/inf values or x2 <= x1 / y2 <= y1 are
dropped with an ``InvalidDetectionsWarning`` naming their rows; a wrong shape or missing
embeddings is a ``StcmotError``; boxes outside the image are tracked like any other; 10,000
boxes stay bounded in time and memory."""

from __future__ import annotations

import functools
import time
import tracemalloc
import warnings

import numpy as np
import pytest

from stcmot.detections import Detections
from stcmot.errors import StcmotError
from stcmot.trackers import TRACKERS, InvalidDetectionsWarning

from ._helpers import cli, nothing_left, user_error

# Every registered tracker is tested (TRACKERS.list()), with its defaults unless named here.
# optional: more configurations of a tracker (a new tracker is tested without an entry)
SETTINGS = {
    "bytetrack": {"bytetrack-iou": {"mode": "iou"}, "bytetrack-reid": {"mode": "reid"}},
    "sort": {"sort": {"max_age": 3}},
    "ocsort": {"ocsort": {}, "ocsort-byte": {"use_byte": True}},
}


def _generic(name: str) -> dict:
    """What every tracker is tested with: a track reported from its first detection (these
    tests check which frames report, not a confirmation delay such as SORT's min_hits 3)."""
    import inspect

    params = inspect.signature(TRACKERS.get(name)).parameters
    return {"min_hits": 1} if "min_hits" in params else {}


SPECS = {
    key: {"name": name, **_generic(name), **params}
    for name in TRACKERS.list()
    for key, params in SETTINGS.get(name, {name: {}}).items()
}
DIM = 16


def _tracker(key):
    return TRACKERS.build(dict(SPECS[key]))


@functools.cache
def _needs_embeddings(key) -> bool:
    """Whether the tracker refuses detections without embeddings (bytetrack reid mode)."""
    try:
        _tracker(key).update(np.array([[0.0, 0, 10, 10, 0.9, 0]]))
    except StcmotError:
        return True
    return False


ARRAY_SPECS = [k for k in SPECS if not _needs_embeddings(k)]  # trackers fed plain arrays


def _feed(key, rows, embeddings=None):
    """Detections for ``key``: a tracker that needs embeddings gets one per object slot."""
    rows = np.asarray(rows, np.float64).reshape(-1, 6)
    if not _needs_embeddings(key):
        return rows
    if embeddings is None:
        embeddings = np.eye(DIM, dtype=np.float32)[np.arange(len(rows)) % DIM]
    return Detections.from_array(rows, embeddings)


def _objects(frame: int, n: int = 4) -> np.ndarray:
    """(n, 6) boxes of n objects moving right 2 px a frame, score 0.9, class 0."""
    i = np.arange(n)[:, None]
    x = 20.0 + 60 * i + 2 * frame
    return np.hstack([x, np.full((n, 1), 30.0), x + 30, np.full((n, 1), 90.0), np.full((n, 2), 0)])


def _with_scores(a):
    a = a.copy()
    a[:, 4] = 0.9
    return a


@pytest.fixture(params=list(SPECS))
def key(request):
    return request.param


@pytest.mark.parametrize(
    "empty",
    [[], np.zeros((0, 6)), np.zeros((0, 5)), Detections.empty(), Detections.empty(DIM)],
    ids=["list", "0x6", "0x5", "Detections", "Detections-with-embeddings"],
)
def test_empty_frames(key, empty):
    t = _tracker(key)
    assert len(t.update(empty)) == 0  # a first frame without detections
    for f in range(1, 3):
        t.update(_feed(key, _with_scores(_objects(f))))
    ids = t.update(_feed(key, _with_scores(_objects(3)))).ids.tolist()
    out = t.update(empty)  # tracks age, nothing is reported, nothing breaks
    assert len(out) == 0 and t.frame_id == 5 and t.num_tracks >= len(ids) > 0
    back = t.update(_feed(key, _with_scores(_objects(5))))
    assert back.ids.tolist() == ids  # the objects come back with their ids


@pytest.mark.parametrize(
    ("row", "col", "value"),
    [
        (1, 0, np.nan),
        (1, 3, np.inf),
        (1, 1, -np.inf),
        (1, 4, np.nan),  # score
        (1, 4, np.inf),
        (1, 2, 1e39),  # finite in float64, infinite in the trackers' float32
    ],
    ids=["nan-x1", "inf-y2", "-inf-y1", "nan-score", "inf-score", "float32-overflow"],
)
def test_non_finite_rows_are_dropped_with_a_warning(key, row, col, value):
    t = _tracker(key)
    for f in range(3):
        dets = _with_scores(_objects(f))
        dets[row, col] = value
        with pytest.warns(InvalidDetectionsWarning, match=r"dropped 1 of 4 .*input rows \[1\]"):
            out = t.update(_feed(key, dets))
    assert sorted(out.det_index.tolist()) == [0, 2, 3]  # rows of the input, the bad one gone
    assert np.isfinite(out.as_array()).all()


@pytest.mark.parametrize("name", ARRAY_SPECS)  # Detections hold integer classes
def test_nan_class_in_an_array_is_dropped_with_a_warning(name):
    t = _tracker(name)
    dets = _with_scores(_objects(0))
    dets[0, 5] = np.nan
    with pytest.warns(InvalidDetectionsWarning, match=r"input rows \[0\]"):
        out = t.update(dets)
    assert sorted(out.det_index.tolist()) == [1, 2, 3]


def test_non_finite_embedding_is_dropped_with_a_warning():
    t = _tracker("bytetrack-reid")
    emb = np.eye(DIM, dtype=np.float32)[:4].copy()
    emb[2, 5] = np.nan
    for f in range(2):
        with pytest.warns(InvalidDetectionsWarning, match=r"input rows \[2\]"):
            out = t.update(_feed("bytetrack-reid", _with_scores(_objects(f)), emb))
    assert sorted(out.det_index.tolist()) == [0, 1, 3]


@pytest.mark.parametrize(
    "box",
    [[50, 30, 40, 90], [20, 90, 50, 30], [20, 30, 20, 90], [20, 30, 50, 30]],
    ids=["x2<x1", "y2<y1", "zero-width", "zero-height"],
)
def test_inverted_or_empty_boxes_are_dropped_with_a_warning(key, box):
    t = _tracker(key)
    for f in range(3):
        dets = _with_scores(_objects(f))
        dets[3, :4] = box
        with pytest.warns(InvalidDetectionsWarning, match="non-positive width/height"):
            out = t.update(_feed(key, dets))
    assert sorted(out.det_index.tolist()) == [0, 1, 2]


def test_boxes_far_outside_the_image_are_tracked_and_do_not_disturb_others(key):
    # a tracker does not know the image: far-away boxes are objects like any other
    far = np.array(
        [[1e6, 1e6, 1e6 + 40, 1e6 + 60, 0.9, 0], [-5e5, -5e5, -5e5 + 20, -5e5 + 9, 0.9, 0]]
    )
    t, plain = _tracker(key), _tracker(key)
    image = np.zeros((120, 320, 3), np.uint8)
    for f in range(6):
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # nothing is dropped
            out = t.update(_feed(key, np.vstack([_with_scores(_objects(f)), far])), image)
        ref = plain.update(_feed(key, _with_scores(_objects(f))), image)
    assert np.isfinite(out.as_array()).all()
    inside = out.det_index < 4
    assert sorted(out.det_index[~inside].tolist()) == [4, 5]  # the far boxes are tracks too
    np.testing.assert_allclose(out.boxes[inside], ref.boxes, rtol=1e-6)
    assert out.det_index[inside].tolist() == ref.det_index.tolist()


def test_wrong_shapes_raise():
    t = _tracker("sort")
    for bad in (np.zeros((3, 4)), np.zeros((2, 7)), np.zeros(6)):
        with pytest.raises(StcmotError, match=r"\(N, 6\) array"):
            t.update(bad)
    with pytest.raises(StcmotError, match="embeddings must be"):
        boxes = np.zeros((2, 4)) + [0, 0, 5, 5]
        bad = Detections(boxes, np.ones(2), np.zeros(2, np.int64), np.zeros((3, DIM)))
        _tracker("bytetrack-reid").update(bad)


def test_missing_embeddings_where_reid_needs_them():
    t = _tracker("bytetrack-reid")
    with pytest.raises(StcmotError, match="needs detection embeddings"):
        t.update(_with_scores(_objects(0)))
    assert len(t.update(np.zeros((0, 6)))) == 0  # an empty frame needs none


def test_embedding_size_may_not_change_within_a_video():
    t = _tracker("bytetrack-reid")
    t.update(_feed("bytetrack-reid", _with_scores(_objects(0))))
    other = Detections.from_array(_with_scores(_objects(1)), np.eye(4, 8, dtype=np.float32))
    with pytest.raises(StcmotError, match="embeddings of size 8, but the tracks hold size 16"):
        t.update(other)
    t.reset()
    assert len(t.update(other)) == 4  # a new video may use another model


def test_missing_embeddings_at_the_cli(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    dets = tmp_path / "dets"
    dets.mkdir()
    (dets / "seq.txt").write_text("1,-1,10,10,20,20,0.9\n2,-1,11,10,20,20,0.9\n")
    code, _, err = cli(capsys, "track", "--detections", dets, "tracker.mode=reid", "--no-progress")
    user_error(code, err, "bytetrack mode='reid' needs detection embeddings")
    nothing_left(tmp_path, "runs")


def test_non_finite_detection_file_line_at_the_cli(tmp_path, capsys):
    det = tmp_path / "seq.txt"
    det.write_text("1,-1,10,10,20,20,0.9\n2,-1,nan,10,20,20,0.9\n")
    code, _, err = cli(capsys, "track", "--detections", det, "--out", tmp_path / "out")
    user_error(code, err, f"{det}:2: non-finite value")
    nothing_left(tmp_path, "out")


def test_inverted_detection_rows_are_dropped_with_one_warning_line(tmp_path, capsys):
    det = tmp_path / "seq.txt"
    det.write_text("1,-1,10,10,20,20,0.9\n1,-1,50,10,-5,20,0.9\n2,-1,11,10,20,20,0.9\n")
    code, _, err = cli(
        capsys, "track", "--detections", det, "--out", tmp_path / "out", "--no-progress"
    )
    assert code == 0 and (tmp_path / "out" / "seq.txt").is_file()
    warned = [e for e in err if e.startswith("stcmot: warning: dropped 1 of 2 detections")]
    assert len(warned) == 1, err


def _dense(rng, n=10_000, origin=(1000.0, 1000.0)):
    """n heavily overlapping boxes (every pair overlaps): a detector without NMS."""
    xy = rng.uniform(0, 40, (n, 2)) + origin
    wh = rng.uniform(60, 80, (n, 2))
    return np.column_stack([xy, xy + wh, rng.uniform(0.05, 1, n), np.zeros(n)])


def _bounded(fn):
    """Run ``fn``; return its result, seconds and the peak of traced memory in MiB."""
    tracemalloc.start()
    start = time.perf_counter()
    try:
        out = fn()
    finally:
        seconds = time.perf_counter() - start
        peak = tracemalloc.get_traced_memory()[1] / 2**20
        tracemalloc.stop()
    return out, seconds, peak


def test_ten_thousand_boxes_in_one_frame(key):
    rng = np.random.default_rng(0)
    crowd = _dense(rng)
    emb = rng.normal(size=(len(crowd) + 4, DIM)).astype(np.float32)
    emb[:4] = np.eye(DIM, dtype=np.float32)[:4]
    t = _tracker(key)

    def run():
        ids = []
        for f in range(6):
            dets = _with_scores(_objects(f))
            if f == 3:  # one frame with 10,000 more boxes, away from the objects
                dets = np.vstack([dets, crowd])
            ids.append(t.update(_feed(key, dets, emb[: len(dets)])).ids[:4].tolist())
        return ids

    ids, seconds, peak = _bounded(run)
    assert seconds < 30 and peak < 512, (seconds, peak)
    assert ids[2] == ids[3] == ids[5] and len(ids[5]) == 4  # the 4 objects keep their ids


@pytest.mark.parametrize("name", ARRAY_SPECS)
def test_consecutive_frames_of_ten_thousand_overlapping_boxes(name):
    # every track overlaps every box: 10^8 candidate pairs (13.8 GB and 108 s before the
    # candidate cap and the sparse assignment of large components)
    rng = np.random.default_rng(1)
    crowd = _dense(rng)
    t = _tracker(name)

    def run():
        for _ in range(2):
            out = t.update(crowd + rng.normal(0, 0.5, crowd.shape) * [1, 1, 1, 1, 0, 0])
        return out

    out, seconds, peak = _bounded(run)
    assert seconds < 30 and peak < 1024, (seconds, peak)
    assert len(out) > 1000 and len(np.unique(out.ids)) == len(out)
    assert np.isfinite(out.as_array()).all()


@pytest.mark.parametrize(
    ("tracker", "key", "close"),
    [
        ("sort", "per_clas", "per_class"),  # a base option (TrackerOptions)
        ("bytetrack", "min_box_are", "min_box_area"),
        ("sort", "max_ag", "max_age"),  # the tracker's own
    ],
)
def test_unknown_tracker_option_at_the_cli(tmp_path, capsys, tracker, key, close):
    det = tmp_path / "seq.txt"
    det.write_text("1,-1,10,10,20,20,0.9\n")
    code, _, err = cli(
        capsys,
        "track",
        "--detections",
        det,
        "--tracker",
        tracker,
        f"tracker.{key}=1",
        "--out",
        tmp_path / "out",
        "--no-progress",
    )
    user_error(code, err, f"no parameter '{key}'", f"did you mean '{close}'")
    nothing_left(tmp_path, "out")
