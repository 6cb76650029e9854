"""The tracker contract, for every registered tracker: inputs, ids, det_index, bad boxes.

The contract tests run for every name in ``TRACKERS.list()``: a new tracker is tested without
an edit here, with its defaults (its defaults must then report a track matched in 3
consecutive frames and drop a track after 40 empty frames). ``SETTINGS`` names the settings a
tracker is checked with instead of its defaults.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import sys

import numpy as np
import pytest

from stcmot.detections import Detections
from stcmot.errors import RegistryError, StcmotError
from stcmot.trackers import TRACKERS, InvalidDetectionsWarning, TrackerOptions, Tracks, build

SETTINGS = {  # name: {test key: parameters}; a tracker not named here: {name: {}}
    "bytetrack": {"bytetrack-iou": {"mode": "iou"}, "bytetrack-reid": {"mode": "reid"}},
    "sort": {"sort": {"max_age": 5, "min_hits": 1}},
}
CONFIGS = {
    key: (name, params)
    for name in TRACKERS.list()
    for key, params in SETTINGS.get(name, {name: {}}).items()
}


def _make(key, **kw):
    name, params = CONFIGS[key]
    return build(name, **{**params, **kw})


@functools.cache
def _needs_embeddings(key) -> bool:
    """Whether the tracker refuses detections without embeddings (bytetrack reid mode)."""
    try:
        _make(key).update(np.array([[0.0, 0, 10, 10, 0.9, 0]]))
    except StcmotError:
        return True
    return False


ARRAY_CONFIGS = [k for k in CONFIGS if not _needs_embeddings(k)]  # trackers fed plain arrays


def _detection_boxes(key) -> dict:
    """``output_box="detection"`` for a tracker that has the option: it then reports the
    matched input boxes (a tracker without it must report those anyway to pass)."""
    params = inspect.signature(TRACKERS.get(CONFIGS[key][0])).parameters
    return {"output_box": "detection"} if "output_box" in params else {}


def _dets(arr, key):
    """Detections with one fixed embedding per object slot (for trackers that need them)."""
    arr = np.asarray(arr, np.float64).reshape(-1, 6)
    emb = np.eye(8, dtype=np.float32)[np.arange(len(arr)) % 8]
    return Detections.from_array(arr, emb) if _needs_embeddings(key) else arr


def _moving(n_frames=6, n=3):
    base = np.array([[10.0 + 100 * i, 20, 50 + 100 * i, 80, 0.9, 0] for i in range(n)])
    return [base + [2 * f, 0, 2 * f, 0, 0, 0] for f in range(n_frames)]


def test_registry_and_build():
    assert {"bytetrack", "sort"} <= set(TRACKERS.list())
    assert TRACKERS.describe("sort").startswith("SORT")
    t = TRACKERS.build({"name": "bytetrack", "mode": "iou"})
    assert type(t).__name__ == "ByteTrack"


def test_configs_cover_every_registered_tracker():
    assert {name for name, _ in CONFIGS.values()} == set(TRACKERS.list())
    assert {"bytetrack-iou", "bytetrack-reid", "sort"} <= set(CONFIGS)
    assert _needs_embeddings("bytetrack-reid") and "sort" in ARRAY_CONFIGS


@pytest.mark.parametrize("name", TRACKERS.list())
def test_signature_lists_every_option_with_its_default(name):
    """The registry checks recipe keys against the signature: base options must be in it."""
    params = inspect.signature(TRACKERS.get(name)).parameters
    for field in dataclasses.fields(TrackerOptions):
        assert params[field.name].default == field.default, field.name
        assert params[field.name].kind is inspect.Parameter.KEYWORD_ONLY
    assert not any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
    own = [k for k in params if k not in {f.name for f in dataclasses.fields(TrackerOptions)}]
    t = build(name, **{k: params[k].default for k in own if params[k].default is not None})
    assert t.options == TrackerOptions()  # the base options at their defaults


@pytest.mark.parametrize("name", TRACKERS.list())
def test_unknown_option_is_refused_with_did_you_mean(name):
    with pytest.raises(RegistryError, match=r"no parameter 'per_clas'; did you mean 'per_class'"):
        TRACKERS.build({"name": name, "per_clas": True})
    with pytest.raises(RegistryError, match=r"did you mean 'min_box_area'"):
        TRACKERS.check({"name": name, "min_box_are": 10})
    cls = TRACKERS.get(name)
    with pytest.raises(TypeError, match="no option 'per_clas'"):  # from Python, too
        cls(per_clas=True)


def test_base_options_reach_the_base_class():
    t = build("sort", per_class=True, min_box_area=50.0, max_aspect_ratio=2.0)
    assert (t.per_class, t.min_box_area, t.max_aspect_ratio) == (True, 50.0, 2.0)
    assert t.options == TrackerOptions(per_class=True, min_box_area=50.0, max_aspect_ratio=2.0)
    with pytest.raises(StcmotError, match="per_class=False"):
        TrackerOptions(per_class=True, class_vote=True)


def test_a_subclass_may_not_redeclare_a_base_option():
    from stcmot.trackers import Tracker

    with pytest.raises(TypeError, match="declares the base option"):

        class Bad(Tracker):
            def __init__(self, per_class: bool = True, **options):
                super().__init__(**options)


def test_no_torch_import():
    import subprocess

    code = (
        "import stcmot.trackers as t, sys; t.build('bytetrack', mode='iou'); t.build('sort'); "
        "[t.TRACKERS.build({'name': n, **p}) for n, p in " + repr(list(CONFIGS.values())) + "]; "
        "print('torch' in sys.modules, 'cv2' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


@pytest.mark.parametrize("key", ARRAY_CONFIGS)
def test_array_and_detections_inputs_agree(key):
    a, b = _make(key), _make(key)
    for arr in _moving():
        ta = a.update(arr)
        tb = b.update(Detections.from_array(arr))
        np.testing.assert_array_equal(ta.as_array(), tb.as_array())
    # (N, 5) means class 0
    c = _make(key)
    for arr in _moving():
        out = c.update(arr[:, :5])
    assert out.classes.tolist() == [0, 0, 0]


@pytest.mark.parametrize("key", list(CONFIGS))
def test_output_layout_and_det_index(key):
    t = _make(key, **_detection_boxes(key))
    rng = np.random.default_rng(0)
    for arr in _moving():
        perm = rng.permutation(len(arr))
        out = t.update(_dets(arr[perm], key))
        assert isinstance(out, Tracks)
        a = out.as_array()
        assert a.shape == (len(out), 8) and a.dtype == np.float64
        assert out.ids.dtype == np.int64 and out.det_index.dtype == np.int64
        np.testing.assert_allclose(out.boxes, arr[perm][out.det_index, :4])
        np.testing.assert_allclose(a[:, 7], out.det_index)
        assert np.all(np.diff(out.ids) > 0)  # sorted by id
    assert len(out) == 3


@pytest.mark.parametrize("key", list(CONFIGS))
@pytest.mark.parametrize("empty", [np.zeros((0, 6)), np.zeros((0, 5)), [], np.zeros(0)])
def test_empty_frames_age_and_remove_tracks(key, empty):
    t = _make(key)
    for arr in _moving(4):
        t.update(_dets(arr, key))
    held = t.num_tracks
    assert held == 3
    out = t.update(empty)
    assert len(out) == 0 and out.as_array().shape == (0, 8)
    for _ in range(40):
        t.update(empty)
    assert t.num_tracks == 0  # all expired (buffer 30 frames / max_age 5)


def test_lost_track_rejoins_within_buffer_only():
    box = np.array([[100.0, 100, 140, 180, 0.9, 0]])
    # last matched at frame 3; expired when frame - 3 > 30; the official bookkeeping still lets
    # it be re-found in the frame after it expired (a gap of 31 empty frames), not later
    for gap, same in [(10, True), (30, True), (31, True), (32, False)]:
        t = build("bytetrack", mode="iou", track_buffer=30)
        for _ in range(3):
            first = t.update(box).ids.tolist()
        for _ in range(gap):
            t.update(np.zeros((0, 6)))
        t.update(box)
        again = t.update(box).ids.tolist()
        assert (again == first) is same, (gap, first, again)


@pytest.mark.parametrize("key", list(CONFIGS))
def test_ids_per_instance_and_reset(key):
    a, b = _make(key), _make(key)
    for arr in _moving(3):
        ia = a.update(_dets(arr, key)).ids.tolist()
    for arr in _moving(3):
        ib = b.update(_dets(arr, key)).ids.tolist()
    assert ia == ib == [1, 2, 3]  # two instances never share a counter
    a.reset()
    assert a.frame_id == 0 and a.num_tracks == 0
    shifted = [x + [500, 0, 500, 0, 0, 0] for x in _moving(3)]
    for arr in shifted:
        ia = a.update(_dets(arr, key)).ids.tolist()
    assert ia == [1, 2, 3]


@pytest.mark.parametrize("key", list(CONFIGS))
def test_per_class_pools_have_unique_ids(key):
    arr = np.array(
        [[10.0, 10, 50, 90, 0.9, 0], [10, 10, 50, 90, 0.9, 1], [200, 10, 240, 90, 0.9, 2]]
    )
    t = _make(key, per_class=True)
    for f in range(5):
        out = t.update(_dets(arr + [f, 0, f, 0, 0, 0], key))
    assert len(out) == 3 and len(set(out.ids.tolist())) == 3
    assert dict(zip(out.ids.tolist(), out.classes.tolist(), strict=True)) == {1: 0, 2: 1, 3: 2}
    # a class-1 detection never continues the class-0 track
    t2 = _make(key, per_class=True)
    for f in range(3):
        t2.update(_dets(arr[:1] + [f, 0, f, 0, 0, 0], key))
    moved = arr[1:2] + [3, 0, 3, 0, 0, 0]
    ids = set()
    for _ in range(3):
        ids |= set(t2.update(_dets(moved, key)).ids.tolist())
    assert 1 not in ids


@pytest.mark.parametrize("key", list(CONFIGS))
def test_invalid_boxes_are_dropped_with_warning(key):
    arr = np.array(
        [
            [10.0, 10, 50, 90, 0.9, 0],
            [np.nan, 10, 50, 90, 0.9, 0],
            [60, 10, 100, 90, np.inf, 0],
            [300, 10, 250, 90, 0.9, 0],
            [400, 10, 440, 10, 0.9, 0],
            [500, 10, 540, 90, 0.9, 0],
        ]
    )
    t = _make(key, **_detection_boxes(key))
    for _ in range(3):
        with pytest.warns(InvalidDetectionsWarning, match="dropped 4 of 6"):
            out = t.update(_dets(arr, key))
    assert sorted(out.det_index.tolist()) == [0, 5]  # indices into the original input
    assert np.isfinite(out.as_array()).all()


def test_bad_shapes_raise():
    t = build("sort")
    with pytest.raises(StcmotError, match="shape"):
        t.update(np.zeros((3, 4)))
    with pytest.raises(StcmotError, match="embeddings"):
        build("bytetrack").update(
            Detections(
                np.zeros((1, 4)) + [0, 0, 1, 1], np.ones(1), np.zeros(1, np.int64), np.zeros((2, 8))
            )
        )


@pytest.mark.parametrize("key", ARRAY_CONFIGS)
def test_ten_thousand_boxes(key):
    rng = np.random.default_rng(0)
    xy = rng.uniform(0, 4000, (10_000, 2))
    arr = np.column_stack(
        [xy, xy + rng.uniform(5, 30, (10_000, 2)), rng.uniform(0.1, 1, 10_000), np.zeros(10_000)]
    )
    t = _make(key)
    for _ in range(2):
        out = t.update(arr + rng.normal(0, 0.5, arr.shape) * [1, 1, 1, 1, 0, 0])
    assert len(out) > 1000


def test_output_filters_are_opt_in():
    arr = np.array([[0.0, 0, 100, 20, 0.9, 0], [200, 0, 205, 5, 0.9, 0]])  # wide car, tiny box
    assert len(build("bytetrack", mode="iou").update(arr)) == 2
    t = build("bytetrack", mode="iou", min_box_area=100, max_aspect_ratio=1.6)
    assert len(t.update(arr)) == 0


@pytest.mark.parametrize("key", list(CONFIGS))
def test_class_vote_reports_the_class_of_largest_score_sum(key):
    # one object: class 3 in frames 0-3 (score 0.9), class 7 in frames 4-5 (0.95), class -1
    # (a value below every other, a new column) in frame 6 (0.9); a second object always class 7
    cls = [3, 3, 3, 3, 7, 7, -1]
    scores = [0.9, 0.9, 0.9, 0.9, 0.95, 0.95, 0.9]
    plain, voted = _make(key), _make(key, class_vote=True)
    seen_plain, seen_voted = [], []
    for f, (c, s) in enumerate(zip(cls, scores, strict=True)):
        arr = np.array([[10.0 + 2 * f, 20, 50 + 2 * f, 80, s, c], [300, 20, 340, 80, 0.9, 7]])
        a, b = plain.update(_dets(arr, key)), voted.update(_dets(arr, key))
        assert a.ids.tolist() == b.ids.tolist()  # the vote changes classes only
        np.testing.assert_array_equal(a.boxes, b.boxes)
        seen_plain.append(dict(zip(a.ids.tolist(), a.classes.tolist(), strict=True)))
        seen_voted.append(dict(zip(b.ids.tolist(), b.classes.tolist(), strict=True)))
    first = min(seen_voted[-1])  # the first object's id
    assert [d.get(first) for d in seen_plain][-3:] == [7, 7, -1]  # the last detection's class
    # votes: only frames where the track is reported count; class 3 keeps the larger sum
    assert [d.get(first) for d in seen_voted][-3:] == [3, 3, 3]
    assert {d[first + 1] for d in seen_voted if first + 1 in d} == {7}
    voted.reset()  # a reset forgets the votes: id 1 is a new object
    arr = np.array([[10.0, 20, 50, 80, 0.9, 5]])
    for _ in range(3):
        out = voted.update(_dets(arr, key))
    assert out.classes.tolist() == [5]


def test_class_vote_needs_one_pool():
    with pytest.raises(StcmotError, match="per_class=False"):
        build("bytetrack", mode="iou", per_class=True, class_vote=True)
