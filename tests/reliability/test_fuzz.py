"""Property / fuzz tests (hypothesis) of the annotation and result parsers and of the trackers'
``update``: whatever the input, the library returns or raises its own error type
(:class:`~stcmot.errors.StcmotError`), never another exception, and what it returns holds the
documented invariants.

* Parsers: hypothesis writes files of valid rows mixed with junk tokens, NaN/inf, huge numbers,
  negative sizes, blank lines, BOMs, other separators and wrong column counts into a tiny data
  set on disk and calls the real reader (VisDrone, UAVDT, MOTChallenge, result files). A parse
  that returns must give finite boxes with positive sizes, consistent shapes, unique (frame, id)
  and the file's values (no silent overflow or wrap-around when a value is cast to the data
  model's dtype; numpy's RuntimeWarnings are errors here, they signal exactly that). Valid rows
  round-trip through the library's writers.
* Trackers: every registered tracker gets sequences of frames of moving objects plus random
  rows with NaN/inf/huge/negative values and x2 < x1 (and, in reid mode, unit embeddings with
  some NaN, zero and huge rows); per frame the ids are unique and positive, the boxes finite,
  and every track points to a valid row of that frame's input with the same class.

Hypothesis runs derandomized with no example database, so CI sees the same examples every time.
"""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from stcmot.data import mot as mot_format
from stcmot.data import uavdt as uavdt_format
from stcmot.data import visdrone as visdrone_format
from stcmot.data.io import read_table
from stcmot.data.sequence import Annotations
from stcmot.data.writers import write_visdrone
from stcmot.detections import Detections
from stcmot.errors import DataWarning, StcmotError
from stcmot.eval.results import read_results, write_results
from stcmot.trackers import TRACKERS, InvalidDetectionsWarning

from .conftest import SEQ

FUZZ = settings(
    max_examples=100,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
READERS = settings(FUZZ, max_examples=200)  # the parsers are cheap: more examples
FRAMES = 4  # the images of the tiny data sets (the synthetic sequence of conftest.py)

# -- file contents ----------------------------------------------------------------------------
JUNK = [
    "nan", "NaN", "-nan", "inf", "-inf", "Infinity", "1e400", "-1e400", "1e300", "-1e300",
    "3.5e38", "1e39", "9.3e18", "-9.3e18", "1e-50", "-0", "0", "-1", "-7", "300", "40000",
    "2.5", "1_000", "0x1f", "x", "", " ", "+3", "\u0661", "\u00e9", "1e", ".", "-", "1.2.3",
    "9" * 25, "\x00", "#", '"1"', "1;2", "3 4",
]  # fmt: skip
# numbers that parse but do not fit the data model's dtypes (int8/16/32/64, float32) or round
EXTREME = [
    "1e19", "-1e19", "9.3e18", "9223372036854775808", "9e18", "-9e18", "4e18", "-4e18",
    "2147483648", "1e39", "-1e39", "3.5e38", "1e300", "1e-50", "-129", "300", "40000", "-0",
]  # fmt: skip
SEPARATORS = [",", ",", ",", ",", ", ", " ,", ";", "\t", " "]
BOM = b"\xef\xbb\xbf"


def _valid_field(name: str, overrides: dict | None = None) -> st.SearchStrategy[str]:
    """A plausible value for one column (the readers may still reject it: duplicates, ...)."""
    if overrides and name in overrides:
        return overrides[name]
    if name == "frame":
        return st.integers(1, FRAMES + 1).map(str)  # FRAMES + 1: past the end of the images
    if name == "id":
        return st.integers(-1, 6).map(str)
    if name in ("left", "top", "x", "y"):
        return st.one_of(st.integers(-20, 200).map(str), st.floats(-20, 200).map("{:.2f}".format))
    if name in ("width", "height"):
        return st.one_of(st.integers(1, 80).map(str), st.floats(0.5, 80).map("{:.3f}".format))
    if name == "category":
        return st.integers(0, 11).map(str)
    if name in ("class", "in_view", "out_of_view", "truncation", "occlusion"):
        return st.integers(-1, 4).map(str)
    if name == "visibility":
        return st.floats(0, 1).map("{:.2f}".format)
    return st.sampled_from(["0", "1", "0.5", "-1"])  # score, flag, conf, z, unused columns


@st.composite
def _row(draw, columns: tuple[str, ...], index: int, unique_ids: bool, overrides) -> list[str]:
    """One line's fields: valid values, sometimes extreme numbers."""
    fields = [draw(_valid_field(c, overrides)) for c in columns]
    if unique_ids and "id" in columns:
        fields[columns.index("id")] = str(index + 1)
    for _ in range(draw(st.integers(0, 2))):  # none, one or two extreme numbers
        fields[draw(st.integers(0, len(fields) - 1))] = draw(st.sampled_from(EXTREME))
    return fields


@st.composite
def _broken_row(draw, columns: tuple[str, ...]) -> list[str] | str:
    """A line's fields with junk tokens or a wrong number of columns, or a raw junk line."""
    kind = draw(st.integers(0, 3))
    if kind == 0:
        return draw(st.text(st.characters(codec="utf-8", exclude_characters="\r\n"), max_size=20))
    fields = [draw(_valid_field(c)) for c in columns]
    if kind == 1:
        return (fields + ["-1"] * 3)[: draw(st.integers(0, len(columns) + 3))]
    for _ in range(draw(st.integers(1, 3))):
        fields[draw(st.integers(0, len(fields) - 1))] = draw(st.sampled_from(JUNK))
    return fields


@st.composite
def table_files(
    draw, columns: tuple[str, ...], max_rows: int = 10, overrides: dict | None = None
) -> bytes:
    """File bytes: rows of ``columns`` (valid, or with extreme numbers), up to two broken rows,
    blank lines, a BOM, one of several separators (sometimes mixed), CRLF / CR line ends."""
    sep = draw(st.sampled_from(SEPARATORS))
    unique_ids = draw(st.integers(0, 3)) > 0  # else duplicates are likely
    n = draw(st.integers(0, max_rows))
    rows = [draw(_row(columns, k, unique_ids, overrides)) for k in range(n)]
    for _ in range(draw(st.sampled_from([0, 0, 1, 2]))):
        rows.insert(draw(st.integers(0, len(rows))), draw(_broken_row(columns)))
    lines = []
    for row in rows:
        if isinstance(row, str):
            lines.append(row)
            continue
        s = sep if draw(st.integers(0, 23)) else draw(st.sampled_from(SEPARATORS))
        lines.append(s.join(row) + draw(st.sampled_from(["", "", "", "", ",", " ", ",,", "\t"])))
        if draw(st.integers(0, 7)) == 0:
            lines.append(draw(st.sampled_from(["", " ", "\t", " \t "])))
    eol = draw(st.sampled_from(["\n", "\n", "\n", "\r\n", "\r"]))
    data = (eol.join(lines) + draw(st.sampled_from([eol, eol, "", eol + eol]))).encode()
    if draw(st.integers(0, 5)) == 0:
        data = BOM + data
    return data


# -- calling the readers ------------------------------------------------------------------------
def _strict_call(fn, *args, **kwargs):
    """``fn(...)``, or None when it raised a StcmotError (which must be one clean line).

    numpy's RuntimeWarnings (overflow or an invalid value in a cast) are raised: they mean a
    value was silently corrupted. Any other exception fails the test.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DataWarning)  # empty files are read, with a warning
        warnings.simplefilter("ignore", UserWarning)  # result rows with junk frames, dropped
        warnings.simplefilter("error", RuntimeWarning)
        try:
            return fn(*args, **kwargs)
        except StcmotError as exc:
            assert str(exc) and "\n" not in str(exc), repr(exc)
            return None


@pytest.fixture(scope="session")
def jpegs(synth_master) -> list[Path]:
    """The 4 small valid JPEG frames of the synthetic sequence."""
    return sorted((synth_master / "sequences" / SEQ).glob("*.jpg"))


@pytest.fixture(scope="session")
def scratch(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


def _fresh(scratch: Path) -> Path:
    """An empty folder for one example (the previous example's is removed)."""
    root = scratch / "example"
    shutil.rmtree(root, ignore_errors=True)
    root.mkdir()
    return root


def _images(folder: Path, jpegs: list[Path], name: str) -> None:
    folder.mkdir(parents=True)
    for f, src in enumerate(jpegs, 1):
        shutil.copyfile(src, folder / name.format(f))


def _put(path: Path, data: bytes | None) -> None:
    if data is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)


# -- invariants of a parsed sequence ------------------------------------------------------------
def _check_annotations(ann: Annotations, num_frames: int, *, unique: bool) -> None:
    n = len(ann)
    for name, dtype, shape in [
        ("frame", np.int32, (n,)),
        ("track_id", np.int64, (n,)),
        ("boxes", np.float32, (n, 4)),
        ("category", np.int16, (n,)),
        ("score", np.float32, (n,)),
        ("truncation", np.int8, (n,)),
        ("occlusion", np.float32, (n,)),
    ]:
        arr = getattr(ann, name)
        assert arr.dtype == dtype and arr.shape == shape, (name, arr.dtype, arr.shape)
    assert np.isfinite(ann.boxes).all() and (ann.boxes[:, 2:] > 0).all(), ann.boxes
    assert np.isfinite(ann.score).all() and np.isfinite(ann.occlusion).all()
    assert ((ann.frame >= 1) & (ann.frame <= num_frames)).all(), (ann.frame, num_frames)
    key = ann.frame.astype(np.int64), ann.track_id
    order = np.lexsort(key[::-1])
    assert np.array_equal(order, np.arange(n)), "not sorted by frame, id"
    if unique and n > 1:
        same = (np.diff(key[0]) == 0) & (np.diff(key[1]) == 0)
        assert not same.any(), "duplicate (frame, id)"


def _same_values(ann: Annotations, table, pairs) -> None:
    """Each Annotations column holds the file column's values (as multisets): integers exactly,
    floats as their nearest float32 (which must be finite)."""
    for attr, column, j in pairs:
        got = getattr(ann, attr) if j is None else getattr(ann, attr)[:, j]
        want = table.col(column) if isinstance(column, str) else np.asarray(column)
        if got.dtype.kind == "f":
            with np.errstate(over="ignore"):
                want = want.astype(got.dtype)
        assert np.array_equal(np.sort(got.astype(np.float64)), np.sort(want)), (attr, got, want)


BOX_PAIRS = [("frame", "frame", None), ("track_id", "id", None)] + [
    ("boxes", c, j) for j, c in enumerate(("left", "top", "width", "height"))
]


def _fuzz(run, outcomes: list[bool]) -> None:
    """Run a hypothesis property; it must have reached both the reader's returns and errors."""
    run()
    assert any(outcomes) and not all(outcomes), f"{sum(outcomes)} of {len(outcomes)} parsed"


# -- the readers ----------------------------------------------------------------------------------
def test_visdrone_reader_fuzz(scratch, jpegs):
    outcomes: list[bool] = []

    @READERS
    @given(data=table_files(visdrone_format.COLUMNS), with_images=st.booleans())
    def run(data, with_images):
        root = _fresh(scratch)
        _put(root / "annotations" / f"{SEQ}.txt", data)
        if with_images:
            _images(root / "sequences" / SEQ, jpegs, "{:07d}.jpg")
        seqs = _strict_call(visdrone_format.read_visdrone, root, require_images=with_images)
        outcomes.append(seqs is not None)
        if seqs is None:
            return
        (seq,) = seqs
        assert seq.name == SEQ and len(seq.frame_paths) == (FRAMES if with_images else 0)
        _check_annotations(seq.annotations, seq.num_frames, unique=True)
        _check_annotations(seq.ignore, seq.num_frames, unique=False)
        assert set(seq.annotations.category.tolist()) <= set(range(1, 11))
        assert set(seq.ignore.category.tolist()) <= {0, 11}
        table = read_table(root / "annotations" / f"{SEQ}.txt", visdrone_format.COLUMNS)
        both = Annotations.from_arrays(
            **{
                k: np.concatenate([getattr(seq.annotations, k), getattr(seq.ignore, k)])
                for k in ("frame", "track_id", "boxes", "category", "score")
                + ("truncation", "occlusion")
            }
        )
        _same_values(
            both,
            table,
            BOX_PAIRS + [(k, k, None) for k in ("score", "category", "truncation", "occlusion")],
        )

    _fuzz(run, outcomes)


def test_uavdt_reader_fuzz(scratch, jpegs):
    outcomes: list[bool] = []
    name = "M0101"

    @READERS
    @given(
        gt=table_files(uavdt_format.GT_COLUMNS),
        whole=st.none()
        | table_files(
            uavdt_format.WHOLE_COLUMNS, overrides={"category": st.integers(1, 4).map(str)}
        ),
        ignore=st.none() | table_files(uavdt_format.IGNORE_COLUMNS, max_rows=4),
        with_images=st.booleans(),
    )
    def run(gt, whole, ignore, with_images):
        root = _fresh(scratch)
        _put(root / "GT" / f"{name}_gt.txt", gt)
        _put(root / "GT" / f"{name}_gt_whole.txt", whole)
        _put(root / "GT" / f"{name}_gt_ignore.txt", ignore)
        if with_images:
            _images(root / "UAV-benchmark-M" / name, jpegs, "img{:06d}.jpg")
        seqs = _strict_call(uavdt_format.read_uavdt, root, require_images=with_images)
        outcomes.append(seqs is not None)
        if seqs is None:
            return
        (seq,) = seqs
        _check_annotations(seq.annotations, seq.num_frames, unique=True)
        _check_annotations(seq.ignore, seq.num_frames, unique=False)
        assert set(seq.annotations.category.tolist()) <= {1, 2, 3}
        table = read_table(root / "GT" / f"{name}_gt.txt", uavdt_format.GT_COLUMNS, min_columns=6)
        extra = [("score", "score", None)] if table.has("score") else []
        if whole is None:  # the _gt.txt columns are used
            extra += [(a, c, None) for a, c in [("truncation", "in_view"), ("occlusion",) * 2]]
            extra = [p for p in extra if table.has(p[1])]
        _same_values(seq.annotations, table, BOX_PAIRS + extra)
        if whole is not None:  # category from the _gt_whole.txt row of the same (frame, id)
            table = read_table(root / "GT" / f"{name}_gt_whole.txt", uavdt_format.WHOLE_COLUMNS)
            category = {(f, i): c for f, i, c in table.values[:, [0, 1, 8]].tolist()}
            ann = seq.annotations
            keys = zip(ann.frame.tolist(), ann.track_id.tolist(), strict=True)
            assert ann.category.tolist() == [category.get(k, 1) for k in keys]
        if ignore is not None:
            cols = uavdt_format.IGNORE_COLUMNS
            table = read_table(root / "GT" / f"{name}_gt_ignore.txt", cols, min_columns=6)
            _same_values(seq.ignore, table, BOX_PAIRS)

    _fuzz(run, outcomes)


SEQINFO = "[Sequence]\nname=S\nimDir=img1\nframeRate=30\nseqLength={}\nimWidth=160\nimHeight=96\n"


def test_mot_reader_fuzz(scratch, jpegs):
    outcomes: list[bool] = []
    layouts = [mot_format.GT_COLUMNS[:k] for k in range(6, 10)] + [mot_format.MOT15_COLUMNS]

    @READERS
    @given(
        gt=st.sampled_from(layouts).flatmap(table_files),
        det=st.none() | table_files(mot_format.DET_COLUMNS[:7]),
        seq_length=st.none() | st.sampled_from([FRAMES, FRAMES + 2]),
        with_images=st.booleans(),
    )
    def run(gt, det, seq_length, with_images):
        root = _fresh(scratch)
        _put(root / "S" / "gt" / "gt.txt", gt)
        _put(root / "S" / "det" / "det.txt", det)
        if seq_length is not None:
            _put(root / "S" / "seqinfo.ini", SEQINFO.format(seq_length).encode())
        if with_images:
            _images(root / "S" / "img1", jpegs, "{:06d}.jpg")
        seqs = _strict_call(mot_format.read_mot, root, require_images=with_images)
        outcomes.append(seqs is not None)
        if seqs is None:
            return
        (seq,) = seqs
        _check_annotations(seq.annotations, seq.num_frames, unique=True)
        table = read_table(root / "S" / "gt" / "gt.txt", mot_format.GT_COLUMNS, min_columns=6)
        extra = []
        if table.num_columns >= len(mot_format.MOT15_COLUMNS):
            extra = [("score", table.col("flag"), None)]  # MOT15 conf, in column 7
        elif table.has("class"):
            extra = [("category", np.where(table.col("class") == -1, 1, table.col("class")), None)]
        _same_values(seq.annotations, table, BOX_PAIRS + extra)
        assert (seq.detections is None) == (det is None)
        if det is not None:
            _check_annotations(seq.detections, seq.num_frames, unique=False)
            table = read_table(
                root / "S" / "det" / "det.txt", mot_format.DET_COLUMNS, min_columns=6
            )
            _same_values(seq.detections, table, BOX_PAIRS)

    _fuzz(run, outcomes)


RESULT_COLUMNS = {
    "visdrone": ("frame", "id", "left", "top", "width", "height", "score", "category", "x", "y"),
    "mot": ("frame", "id", "left", "top", "width", "height", "score", "x", "y", "z"),
}


def test_result_reader_fuzz(scratch):
    outcomes: list[bool] = []

    @READERS
    @given(fmt=st.sampled_from(sorted(RESULT_COLUMNS)), data=st.data())
    def run(fmt, data):
        cols = RESULT_COLUMNS[fmt]
        path = _fresh(scratch) / f"{SEQ}.txt"
        _put(path, data.draw(table_files(cols[: data.draw(st.sampled_from([6, 7, 8, 10]))])))
        res = _strict_call(read_results, path, fmt)
        outcomes.append(res is not None)
        if res is None:
            return
        n = len(res)
        assert res.frame.shape == res.track_id.shape == res.score.shape == (n,)
        assert res.boxes.shape == (n, 4) and res.category.shape == res.lines.shape == (n,)
        assert np.isfinite(res.boxes).all() and (res.boxes[:, 2:] >= 0).all()
        assert np.isfinite(res.score).all() and (res.frame >= 1).all()
        if fmt == "visdrone":
            assert ((res.category >= 0) & (res.category <= 11)).all()
        if n:  # the kept rows hold the file's values, exactly
            table = read_table(path, cols, min_columns=6)
            rows = np.searchsorted(table.lines, res.lines)
            assert np.array_equal(table.lines[rows], res.lines)
            assert np.array_equal(res.frame.astype(np.float64), table.col("frame")[rows])
            assert np.array_equal(res.track_id.astype(np.float64), table.col("id")[rows])
            assert np.array_equal(res.boxes, table.values[rows, 2:6])

    _fuzz(run, outcomes)


# -- round trips through the writers --------------------------------------------------------------
@FUZZ
@given(
    fmt=st.sampled_from(["visdrone", "mot"]),
    rows=hnp.arrays(
        np.int64,
        st.tuples(st.integers(0, 40), st.just(8)),
        elements=st.integers(-(10**6), 10**6),
    ),
    ids=st.integers(0, 2**53),
)
def test_results_round_trip(tmp_path_factory, fmt, rows, ids):
    """write_results then read_results gives back every row (boxes at 3 decimals, scores 4)."""
    n = len(rows)
    frames = np.abs(rows[:, 0]) + 1
    track_ids = (rows[:, 1] * 7919 + ids) % (2**53) - 2**52  # any integer a float64 holds exactly
    boxes = rows[:, 2:6] / 1000.0
    boxes[:, 2:] = np.abs(boxes[:, 2:])
    scores = np.abs(rows[:, 6]) % 10001 / 10000.0
    classes = np.abs(rows[:, 7]) % 12
    path = tmp_path_factory.mktemp("rt") / f"{SEQ}.txt"
    write_results(path, frames, track_ids, boxes, scores, classes, format=fmt)
    res = _strict_call(read_results, path, fmt)
    assert res is not None and len(res) == n
    np.testing.assert_array_equal(res.frame, frames)
    np.testing.assert_array_equal(res.track_id, track_ids)
    np.testing.assert_array_equal(res.boxes, boxes)
    np.testing.assert_array_equal(res.score, scores)
    np.testing.assert_array_equal(res.category, classes if fmt == "visdrone" else np.full(n, -1))
    np.testing.assert_array_equal(res.lines, np.arange(1, n + 1))


@FUZZ
@given(
    rows=hnp.arrays(
        np.int64, st.tuples(st.integers(0, 30), st.just(9)), elements=st.integers(0, 10**5)
    )
)
def test_visdrone_annotations_round_trip(tmp_path_factory, rows):
    """write_visdrone then read_visdrone gives back the same Annotations (2 decimals)."""
    n = len(rows)
    frame = rows[:, 0] % FRAMES + 1
    category = rows[:, 5] % 12
    ignored = np.isin(category, visdrone_format.IGNORE_CATEGORIES)
    track_id = np.where(ignored, 0, np.arange(n) * 3 + rows[:, 1] % 3)  # unique per frame
    ann = Annotations.from_arrays(
        frame=frame,
        track_id=track_id,
        boxes=np.c_[rows[:, 2:4] - 500, rows[:, 3:5] % 5000 + 1] / 100.0,
        category=category,
        score=rows[:, 6] % 2,
        truncation=rows[:, 7] % 3,
        occlusion=rows[:, 8] % 3,
    )
    ignored = np.isin(ann.category, visdrone_format.IGNORE_CATEGORIES)  # ann is sorted
    root = tmp_path_factory.mktemp("vd")
    write_visdrone(root / "annotations" / f"{SEQ}.txt", ann)
    seqs = _strict_call(visdrone_format.read_visdrone, root, require_images=False)
    assert seqs is not None
    assert seqs[0].annotations.equals(ann.take(np.flatnonzero(~ignored)))
    assert seqs[0].ignore.equals(ann.take(np.flatnonzero(ignored)))
    assert seqs[0].num_frames == (int(frame.max()) if n else 0)


# -- trackers -----------------------------------------------------------------------------------
DIM = 8
BAD_VALUES = [np.nan, np.inf, -np.inf, 1e39, -1e39, 3e38, -3e38, 1e30, 2.0**63, -5.0, 0.0, 1e-30]


def _tracker_specs() -> dict[str, dict]:
    """Every registered tracker (bytetrack once per mode), with its default parameters."""
    specs = {}
    for name in TRACKERS.list():
        if name == "bytetrack":
            for mode in ("iou", "reid"):
                specs[f"bytetrack-{mode}"] = {"name": name, "mode": mode}
        else:
            specs[name] = {"name": name}
    specs["sort-min-hits-1"] = {"name": "sort", "max_age": 3, "min_hits": 1}
    return specs


SPECS = _tracker_specs()


@st.composite
def detection_videos(draw, reid: bool):
    """Frames of (N, 6) rows x1, y1, x2, y2, score, class (N <= 60): up to 50 objects moving
    2 px a frame, random rows (often x2 < x1), cells set to NaN/inf/huge/negative values,
    rows shuffled; in reid mode (N, DIM) embeddings, one unit vector per object, some rows
    NaN, zero or huge."""
    k = draw(st.integers(0, 50))
    base = draw(hnp.arrays(np.float64, (k, 4), elements=st.floats(0, 400, width=32)))
    base[:, 2:] = base[:, :2] + 1 + base[:, 2:] / 5  # x2 > x1, y2 > y1, sizes 1..81
    cls = draw(hnp.arrays(np.int64, k, elements=st.integers(0, 3)))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    emb_obj = rng.normal(size=(k, DIM))
    emb_obj /= np.linalg.norm(emb_obj, axis=1, keepdims=True)
    video = []
    for f in range(draw(st.integers(1, 6))):
        present = draw(hnp.arrays(bool, k))
        obj = np.flatnonzero(present)
        moved = base[obj] + 2.0 * f + rng.normal(0, 1.5, (len(obj), 4))
        score = draw(hnp.arrays(np.float64, len(obj), elements=st.floats(0, 1)))
        rows = np.c_[moved, score, cls[obj]]
        emb = emb_obj[obj] + rng.normal(0, 0.05, (len(obj), DIM))
        n_rand = draw(st.integers(0, min(10, 60 - len(rows))))
        rand = draw(hnp.arrays(np.float64, (n_rand, 4), elements=st.floats(-100, 500)))
        rand_rows = np.c_[
            rand,
            draw(hnp.arrays(np.float64, n_rand, elements=st.floats(-0.5, 1.5))),
            draw(hnp.arrays(np.int64, n_rand, elements=st.integers(-2, 5))),
        ]
        rows = np.concatenate([rows, rand_rows])
        emb = np.concatenate([emb, rng.normal(size=(n_rand, DIM))])
        for _ in range(draw(st.integers(0, 4))) if len(rows) else ():
            i, j = draw(st.integers(0, len(rows) - 1)), draw(st.integers(0, 5))
            rows[i, j] = draw(st.sampled_from(BAD_VALUES))
        if reid and len(rows):
            emb /= np.linalg.norm(emb, axis=1, keepdims=True)
            for _ in range(draw(st.integers(0, 2))):
                i = draw(st.integers(0, len(rows) - 1))
                emb[i] = draw(st.sampled_from([np.nan, 0.0, 1e30, np.inf]))
        order = np.asarray(draw(st.permutations(range(len(rows)))), np.int64)
        video.append((rows[order], emb[order].astype(np.float32)))
    return video


def _usable(rows: np.ndarray, emb: np.ndarray | None) -> np.ndarray:
    """(N,) rows the documented input policy keeps: finite in float32, a class within int64,
    x2 > x1, y2 > y1 (and finite embeddings)."""
    with np.errstate(over="ignore", invalid="ignore"):
        r = rows.astype(np.float32)
        ok = np.isfinite(r).all(1) & (r[:, 2] > r[:, 0]) & (r[:, 3] > r[:, 1])
        ok &= np.abs(rows[:, 5]) < 2.0**63
        if emb is not None:
            ok &= np.isfinite(emb).all(1)
    return ok


@pytest.mark.parametrize("key", list(SPECS))
def test_tracker_update_fuzz(key):
    reid = key == "bytetrack-reid"
    reported = []

    @FUZZ
    @given(
        video=detection_videos(reid),
        per_class=st.booleans(),
        as_detections=st.booleans(),
    )
    def run(video, per_class, as_detections):
        tracker = TRACKERS.build({**SPECS[key], "per_class": per_class})
        done = 0
        for rows, emb in video:
            dets = Detections.from_array(rows, emb) if reid or as_detections else rows
            with warnings.catch_warnings():
                warnings.simplefilter("error")  # any other warning (numpy's RuntimeWarnings) fails
                warnings.simplefilter("ignore", InvalidDetectionsWarning)
                try:
                    out = tracker.update(dets)
                except StcmotError as exc:
                    assert str(exc) and "\n" not in str(exc)
                    continue
            m, n = len(out), len(rows)
            assert out.boxes.shape == (m, 4) and out.boxes.dtype == np.float32
            for arr in (out.ids, out.scores, out.classes, out.det_index):
                assert arr.shape == (m,)
            assert np.isfinite(out.boxes).all(), out.boxes
            assert np.isfinite(out.scores).all(), out.scores
            assert (out.ids > 0).all() and len(np.unique(out.ids)) == m, out.ids
            assert (np.diff(out.ids) > 0).all(), "not sorted by id"
            di = out.det_index
            assert ((di == -1) | ((di >= 0) & (di < n))).all(), (di, n)
            hit = di[di >= 0]
            assert len(np.unique(hit)) == len(hit), "two tracks matched to one detection"
            assert _usable(rows, emb if reid else None)[hit].all(), rows[hit]
            # the detection's class (a fraction is truncated, as by astype(int64))
            assert np.array_equal(out.classes[di >= 0], np.trunc(rows[hit, 5]))
            done += 1
            assert tracker.frame_id == done
            reported.append(m)

    run()
    assert sum(reported) > 0, "no tracker output in any example"


# -- regressions: the bugs the fuzzing found, one plain case each ---------------------------------
def _visdrone_file(tmp_path: Path, text: str) -> Path:
    _put(tmp_path / "annotations" / f"{SEQ}.txt", text.encode())
    return tmp_path


def _raises_at(fn, line: int, field: str, message: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        with pytest.raises(StcmotError) as exc:
            fn()
    assert (exc.value.line, exc.value.field) == (line, field), str(exc.value)
    assert message in exc.value.message, exc.value.message


GOOD = "1,1,10,20,30,40,1,4,0,0\n"


@pytest.mark.parametrize(
    ("row", "field", "message"),
    [
        # a track id beyond int64 was cast to -2**63 (two such ids collided in one frame)
        ("1,1e19,10,20,30,40,1,4,0,0", "id", "out of range: 1e+19 (expected -9223372036854775808"),
        ("1,9223372036854775808,10,20,30,40,1,4,0,0", "id", "out of range"),
        # values beyond float32 became inf in the float32 boxes, scores and occlusion
        ("1,2,1e39,20,30,40,1,4,0,0", "left", "number too large: 1e+39 (beyond float32)"),
        ("1,2,10,20,30,40,1,4,0,-1e39", "occlusion", "number too large: -1e+39"),
        # a width that is > 0 in the file but 0 in float32
        ("1,2,10,20,1e-50,40,1,4,0,0", "width", "width must be > 0, got 1e-50"),
        # the int8 truncation wrapped around: 300 was read as 44
        ("1,2,10,20,30,40,1,4,300,0", "truncation", "out of range: 300 (expected -128..127)"),
    ],
)
def test_visdrone_values_that_do_not_fit_the_data_model(tmp_path, row, field, message):
    root = _visdrone_file(tmp_path, GOOD + row + "\n")
    _raises_at(lambda: visdrone_format.read_visdrone(root, require_images=False), 2, field, message)


def test_mot_class_beyond_int16_is_an_error(tmp_path):
    # the int16 category wrapped around: class 40000 was read as -25536
    _put(tmp_path / "S" / "gt" / "gt.txt", b"1,1,10,20,30,40,1,1,1\n2,1,10,20,30,40,1,40000,1\n")
    _raises_at(
        lambda: mot_format.read_mot(tmp_path, require_images=False),
        2,
        "class",
        "out of range: 40000 (expected -32768..32767)",
    )


@pytest.mark.parametrize(
    ("name", "text", "field"),
    [("M0101_gt.txt", "1,1,5,5,9,9,1,300,-1\n", "in_view"),
     ("M0101_gt_whole.txt", "1,1,5,5,9,9,-129,1,2\n", "out_of_view")],
)  # fmt: skip
def test_uavdt_view_flags_beyond_int8_are_an_error(tmp_path, name, text, field):
    _put(tmp_path / "GT" / "M0101_gt.txt", b"1,1,5,5,9,9,1,1,-1\n")
    _put(tmp_path / "GT" / name, text.encode())
    _raises_at(lambda: uavdt_format.read_uavdt(tmp_path, require_images=False), 1, field, "range")


BIG = 9 * 10**18


@pytest.mark.parametrize(
    ("gt", "whole", "want"),
    [
        # ids below -1: the join key frame * (max id + 2) + (id - min id) was not unique, and
        # (frame 1, id 3) took the category of (frame 2, id -2)
        ([(1, 3), (2, -2), (1, -5)], [(2, -2, 2)], [(1, -5, 1), (1, 3, 1), (2, -2, 2)]),
        # ids far apart: the key's arithmetic wrapped around int64 (ids beyond int64, now an
        # error, raised OverflowError); the rank-based key has no such arithmetic
        ([(1, BIG), (2, -BIG), (2, 7)], [(1, BIG, 3), (2, -BIG, 2)], [(1, BIG, 3), (2, -BIG, 2), (2, 7, 1)]),
    ],
)  # fmt: skip
def test_uavdt_category_join(tmp_path, gt, whole, want):
    text = "".join(f"{f},{i},5,5,9,9,1,1,-1\n" for f, i in gt)
    _put(tmp_path / "GT" / "M0101_gt.txt", text.encode())
    text = "".join(f"{f},{i},5,5,9,9,1,1,{c}\n" for f, i, c in whole)
    _put(tmp_path / "GT" / "M0101_gt_whole.txt", text.encode())
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        (seq,) = uavdt_format.read_uavdt(tmp_path, require_images=False)
    ann = seq.annotations
    got = list(zip(ann.frame.tolist(), ann.track_id.tolist(), ann.category.tolist(), strict=True))
    assert got == want


@pytest.mark.parametrize(
    ("row", "field"), [("1,1e19,0,0,5,5,1,4", "id"), ("1e300,1,0,0,5,5,1,4", "frame")]
)
def test_result_file_numbers_beyond_int64_are_an_error(tmp_path, row, field):
    # frames and ids beyond int64 were cast to -2**63
    path = tmp_path / "seq.txt"
    _put(path, f"1,1,0,0,5,5,1,4\n{row}\n".encode())
    _raises_at(lambda: read_results(path, "visdrone"), 2, field, "number too large")


def test_empty_detections_with_embeddings():
    # Detections.from_array(np.zeros((0, 6)), np.zeros((0, D))) raised a ValueError (reshape)
    dets = Detections.from_array(np.zeros((0, 6)), np.zeros((0, DIM), np.float32))
    assert len(dets) == 0 and dets.embeddings.shape == (0, DIM)
    tracker = TRACKERS.build({"name": "bytetrack", "mode": "reid"})
    assert len(tracker.update(dets)) == 0 and tracker.frame_id == 1


def _two_objects(frame: int, cls: float = 1.0) -> np.ndarray:
    x = 10.0 + 2 * frame
    return np.array([[x, 10, x + 30, 50, 0.9, 1.0], [x + 100, 10, x + 130, 50, 0.9, cls]])


@pytest.mark.parametrize("key", ["bytetrack-iou", "bytetrack-reid", "sort"])
@pytest.mark.parametrize("cls", [3e38, -1e19, np.nan])
def test_class_that_is_not_an_int64_is_dropped(key, cls):
    # a class beyond int64 (in an array or Detections.from_array) became class -2**63 and was
    # tracked; NaN through Detections.from_array the same
    spec = {"name": "bytetrack", "mode": key.split("-")[1]} if "-" in key else {"name": key}
    tracker = TRACKERS.build(spec)
    emb = np.eye(2, DIM, dtype=np.float32)
    for f in range(3):
        rows = _two_objects(f, cls)
        dets = Detections.from_array(rows, emb) if key == "bytetrack-reid" else rows
        with warnings.catch_warnings():
            warnings.simplefilter("error", RuntimeWarning)
            with pytest.warns(InvalidDetectionsWarning, match=r"dropped 1 of 2 .*input rows \[1\]"):
                out = tracker.update(dets)
        assert out.det_index.tolist() == [0] and out.classes.tolist() == [1]


def test_reid_embedding_scale_does_not_matter():
    # the float32 norm of a large embedding overflowed (the embedding became 0, with a warning)
    tracker = TRACKERS.build({"name": "bytetrack", "mode": "reid"})
    emb = np.eye(2, DIM, dtype=np.float32)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        first = tracker.update(Detections.from_array(_two_objects(0), emb))
        for f, scale in enumerate([1.0, 1e30, 1e30, 3e38], 1):
            out = tracker.update(Detections.from_array(_two_objects(f), emb * scale))
    assert first.ids.tolist() == out.ids.tolist() == [1, 2]
    assert out.det_index.tolist() == [0, 1]
