"""Protocol preprocessing (VisDrone mask, UAVDT containment, MOT distractors), evaluate()'s
bookkeeping, and the real UAVDT training GT."""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from stcmot.errors import DataError, StcmotError
from stcmot.eval import evaluate
from stcmot.eval.protocols import uavdt_ignore_keep, visdrone_ignore_keep
from stcmot.eval.results import Results, write_results


# -- VisDrone dropObjects ----------------------------------------------------------------------
def matlab_round(v):
    return np.sign(v) * np.floor(np.abs(v) + 0.5)


def reference_keep(boxes, ignore, width, height):
    """A literal pixel version of the toolkit's rule (docs/evaluation.md), 1-based."""
    mask = np.zeros((height + 1, width + 1))  # row/column 0 unused (zero)
    for x, y, w, h in np.maximum(matlab_round(np.asarray(ignore, float)), 1).astype(int):
        mask[y : min(height, y + h) + 1, x : min(width, x + w) + 1] = 1
    integral = mask.cumsum(0).cumsum(1)  # S(r, c) = sum of mask[1..r, 1..c]
    keep = []
    for x, y, w, h in np.maximum(matlab_round(np.asarray(boxes, float)), 1).astype(int):
        x, y = min(x, width), min(y, height)
        x2, y2 = min(width, x + w), min(height, y + h)
        v = integral[y, x] + integral[y2, x2] - integral[y, x2] - integral[y2, x]
        keep.append(v / (w * h) < 0.5)
    return np.array(keep)


@pytest.mark.parametrize("seed", range(20))
def test_visdrone_mask_equals_pixel_reference(seed):
    rng = np.random.default_rng(seed)
    width, height = 60, 40
    n_ign = int(rng.integers(1, 4))
    ignore = np.column_stack(
        [rng.uniform(-5, 65, n_ign), rng.uniform(-5, 45, n_ign), rng.uniform(0, 30, (n_ign, 2))]
    )
    boxes = np.column_stack(
        [rng.uniform(-10, 70, 80), rng.uniform(-10, 50, 80), rng.uniform(0, 25, (80, 2))]
    )
    boxes[::7, :2] = np.floor(boxes[::7, :2]) + 0.5  # halves: MATLAB rounds them away from 0
    boxes[::11, 2] = 0  # zero width is clamped to 1
    got = visdrone_ignore_keep(
        np.ones(80, int), boxes, np.ones(n_ign, int), ignore, (width, height)
    )
    np.testing.assert_array_equal(got, reference_keep(boxes, ignore, width, height))


def test_visdrone_mask_is_per_frame_and_unclipped_without_size():
    ignore = np.array([[10, 10, 20, 20]], float)
    boxes = np.array([[12, 12, 5, 5], [12, 12, 5, 5]], float)
    keep = visdrone_ignore_keep(np.array([1, 2]), boxes, np.array([1]), ignore, None)
    assert keep.tolist() == [False, True]


def test_matlab_rounding_of_halves():
    # Ignore box x = 10.5 rounds to 11 (numpy would give 10): mask columns 11..21.
    # The box at x = 10 covers columns 11..20 (x+1..x2): fully inside with 11, fully inside
    # with 10 as well; use w to make the half matter: columns 21..30 of x=20, w=10.
    ignore = np.array([[10.5, 1, 10, 100]], float)  # mask columns 11..21
    box = np.array([[19, 1, 4, 10]], float)  # counted columns 20..23: 2 of 4 inside -> drop
    assert visdrone_ignore_keep([1], box, [1], ignore, (100, 200)).tolist() == [False]
    ignore_even = np.array([[9.5, 1, 10, 100]], float)  # rounds to 10: columns 10..20
    assert visdrone_ignore_keep([1], box, [1], ignore_even, (100, 200)).tolist() == [True]


# -- UAVDT strict containment ------------------------------------------------------------------
def test_uavdt_strict_containment():
    ignore = np.array([[10, 10, 100, 100]], float)
    boxes = np.array(
        [
            [20, 20, 10, 10],  # strictly inside: dropped
            [10, 20, 10, 10],  # touches the left edge: kept
            [20, 20, 90, 10],  # right edge at 110 == 110: kept
            [100, 100, 30, 30],  # partial overlap: kept
            [20, 20, 10, 10],  # inside, but another frame: kept
        ]
    )
    keep = uavdt_ignore_keep(np.array([1, 1, 1, 1, 2]), boxes, np.array([1]), ignore)
    assert keep.tolist() == [False, True, True, True, True]


def uavdt_root(tmp_path: Path, gt: str, ignore: str = "", name: str = "M9999") -> Path:
    (tmp_path / "GT").mkdir(parents=True, exist_ok=True)
    (tmp_path / "GT" / f"{name}_gt.txt").write_text(gt)
    (tmp_path / "GT" / f"{name}_gt_ignore.txt").write_text(ignore)
    return tmp_path


def results_dir(tmp_path: Path, files: dict[str, str]) -> Path:
    out = tmp_path / "res"
    out.mkdir(exist_ok=True)
    for name, text in files.items():
        (out / f"{name}.txt").write_text(text)
    return out


def test_uavdt_protocol(tmp_path):
    gt = "1,1,0,0,50,50,1,1,-1\n2,1,0,0,50,50,1,1,-1\n2,2,300,300,20,20,0,1,-1\n"
    ign = "1,1,500,500,100,100,1,-1,-1\n"
    root = uavdt_root(tmp_path / "u", gt, ign)
    res = results_dir(
        tmp_path,
        {
            "M9999": "1,5,0,0,50,50,1,1,-1,-1\n2,5,0,0,50,50,1,1,-1,-1\n"
            "1,6,510,510,20,20,1,1,-1,-1\n"  # inside the ignore box: dropped
            "1,7,495,510,20,20,1,1,-1,-1\n"  # partial overlap: FP
            "3,8,0,0,50,50,1,1,-1,-1\n"  # after the last GT frame: dropped
        },
    )
    with pytest.warns(UserWarning, match="after the last GT frame"):
        r = evaluate(root, res, "uavdt")
    m = r.overall
    assert (m.num_gt, m.tp, m.fp, m.fn, m.idsw) == (2, 2, 1, 0, 0)  # score-0 GT row dropped
    assert list(r.per_class) == ["vehicle"]


def test_uavdt_rejects_duplicates(tmp_path):
    root = uavdt_root(tmp_path / "u", "1,1,0,0,50,50,1,1,-1\n")
    res = results_dir(tmp_path, {"M9999": "1,5,0,0,50,50,1\n1,5,9,9,50,50,1\n"})
    with pytest.raises(DataError, match=r"M9999\.txt:2: id: duplicate box"):
        evaluate(root, res, "uavdt")
    with pytest.raises(StcmotError, match="UAVDT toolkit rejects"):
        evaluate(root, res, "uavdt", duplicates="keep-last")


# -- MOTChallenge ------------------------------------------------------------------------------
def test_mot_distractors_flags_and_classes(tmp_path):
    seq = tmp_path / "gt" / "MOT17-99"
    (seq / "gt").mkdir(parents=True)
    (seq / "seqinfo.ini").write_text("[Sequence]\nname=MOT17-99\nseqLength=2\n")
    (seq / "gt" / "gt.txt").write_text(
        "1,1,0,0,50,100,1,1,1.0\n"  # pedestrian
        "1,2,200,0,50,100,1,7,1.0\n"  # static person: a distractor
        "1,3,400,0,50,100,0,1,1.0\n"  # pedestrian with flag 0: not scored
        "1,4,600,0,100,50,1,3,1.0\n"  # car: not scored, not a distractor
        "2,1,0,0,50,100,1,1,1.0\n"
    )
    res = results_dir(
        tmp_path,
        {
            "MOT17-99": "1,1,0,0,50,100,1,-1,-1,-1\n"
            "1,2,200,0,50,100,1,-1,-1,-1\n"  # on the distractor: removed
            "1,3,400,0,50,100,1,-1,-1,-1\n"  # on the flag-0 GT: an FP
            "1,4,600,0,100,50,1,-1,-1,-1\n"  # on the car: an FP
            "2,1,0,0,50,100,1,-1,-1,-1\n"
            "3,1,0,0,50,100,1,-1,-1,-1\n"  # past seqLength: dropped
        },
    )
    with pytest.warns(UserWarning, match="after the last GT frame"):
        m = evaluate(tmp_path / "gt", res, "mot").overall
    assert (m.num_gt, m.tp, m.fp, m.fn) == (2, 2, 2, 0)


# -- evaluate() bookkeeping --------------------------------------------------------------------
def visdrone_split(tmp_path: Path, seqs: dict[str, str]) -> Path:
    ann = tmp_path / "gt" / "annotations"
    ann.mkdir(parents=True)
    for name, text in seqs.items():
        (ann / f"{name}.txt").write_text(text)
    return tmp_path / "gt"


ONE_CAR = "1,1,0,0,10,10,1,4,0,0\n2,1,0,0,10,10,1,4,0,0\n"


def test_missing_result_file(tmp_path):
    gt = visdrone_split(tmp_path, {"a": ONE_CAR, "b": ONE_CAR})
    res = results_dir(tmp_path, {"a": "1,1,0,0,10,10,1,4,-1,-1\n2,1,0,0,10,10,1,4,-1,-1\n"})
    with pytest.warns(UserWarning, match="no result file for sequence b"):
        r = evaluate(gt, res)
    assert r.per_sequence["b"].fn == 2 and r.per_sequence["a"].mota == 100.0
    with pytest.raises(DataError, match=r"b\.txt: no result file"):
        evaluate(gt, res, missing="error")


def test_bad_arguments(tmp_path):
    gt = visdrone_split(tmp_path, {"a": ONE_CAR})
    res = results_dir(tmp_path, {})
    with pytest.raises(StcmotError, match="unknown protocol"):
        evaluate(gt, res, "kitti")
    with pytest.raises(StcmotError, match="results folder not found"):
        evaluate(gt, tmp_path / "nope")
    with pytest.raises(DataError, match="unknown sequence 'c'"):
        evaluate(gt, res, sequences=["c"])


@pytest.mark.filterwarnings("ignore:.*empty result file")
def test_extra_result_files_warn(tmp_path):
    gt = visdrone_split(tmp_path, {"a": ONE_CAR})
    res = results_dir(tmp_path, {"a": "", "zzz": ""})
    with pytest.warns(UserWarning, match="match no GT sequence: zzz"):
        evaluate(gt, res)


def test_sequences_filter(tmp_path):
    gt = visdrone_split(tmp_path, {"a": ONE_CAR, "b": ONE_CAR})
    res = results_dir(tmp_path, {"a": "1,1,0,0,10,10,1,4,-1,-1\n"})
    r = evaluate(gt, res, sequences=["a"])
    assert list(r.per_sequence) == ["a"]


def test_overall_is_summed_not_averaged(tmp_path):
    # Sequence a: 2 GT boxes, both found. Sequence b: 8 GT boxes, none found.
    b = "".join(f"{t},1,0,0,10,10,1,4,0,0\n" for t in range(1, 9))
    gt = visdrone_split(tmp_path, {"a": ONE_CAR, "b": b})
    res = results_dir(
        tmp_path, {"a": "1,1,0,0,10,10,1,4,-1,-1\n2,1,0,0,10,10,1,4,-1,-1\n", "b": ""}
    )
    with pytest.warns(UserWarning):
        r = evaluate(gt, res)
    assert r.overall.mota == pytest.approx(20.0)  # 1 - 8/10
    mean = np.mean([m.mota for m in r.per_sequence.values()])
    assert mean == pytest.approx(50.0) != r.overall.mota  # the average is NOT the protocol
    assert r.overall.num_gt == sum(m.num_gt for m in r.per_sequence.values())


def test_per_class_and_per_sequence_tables(tmp_path):
    gt = visdrone_split(
        tmp_path, {"a": ONE_CAR + "1,2,50,50,10,20,1,1,0,0\n", "b": "1,1,0,0,10,10,1,9,0,0\n"}
    )
    res = results_dir(
        tmp_path, {"a": "1,1,0,0,10,10,1,4,-1,-1\n1,1,50,50,10,20,1,1,-1,-1\n", "b": ""}
    )
    with pytest.warns(UserWarning):
        r = evaluate(gt, res)
    assert list(r.per_class) == ["pedestrian", "car", "bus"]
    assert set(r.per_unit) == {("a", "pedestrian"), ("a", "car"), ("b", "bus")}
    assert r.per_class["car"].tp == 1 and r.per_class["car"].fn == 1
    table = r.table()
    assert "per class:" in table and "OVERALL" in table and "pedestrian" in table
    doc = r.to_dict()
    assert set(doc) >= {"overall", "per_sequence", "per_class"}
    assert doc["per_class"]["bus"]["MOTA"] == 0.0


def test_image_size_read_from_sequences_folder(tmp_path):
    # Ignore box columns 30..50, result box x = 35, w = 20 (counted columns 36..55). Unclipped,
    # 15 of its 20 columns are in the mask: dropped. With the image (W = 40), the count stops
    # at column 40 (5 of 20, same denominator): kept, an FP.
    gt = visdrone_split(tmp_path, {"a": "1,0,30,1,20,20,0,0,0,0\n1,1,1,30,5,5,1,4,0,0\n"})
    res = results_dir(tmp_path, {"a": "1,9,35,1,20,10,1,4,-1,-1\n"})
    unclipped = evaluate(gt, res, image_sizes={"a": (10_000, 10_000)}).overall
    assert unclipped.fp == 0
    folder = gt / "sequences" / "a"
    folder.mkdir(parents=True)
    assert cv2.imwrite(str(folder / "0000001.jpg"), np.zeros((60, 40, 3), np.uint8))
    clipped = evaluate(gt, res).overall
    assert clipped.fp == 1


# -- real UAVDT training GT ----------------------------------------------------------------------
@pytest.fixture(scope="module")
def uavdt_gt_results(uavdt_root, tmp_path_factory):
    from stcmot.data import load_sequences

    out = tmp_path_factory.mktemp("uavdt_gt_as_results")
    seqs = load_sequences(uavdt_root, "uavdt", require_images=False)
    for s in seqs:
        a = s.annotations
        write_results(out / f"{s.name}.txt", a.frame, a.track_id, a.boxes, format="mot")
    return seqs, out


def strictly_inside_count(seqs) -> int:
    """GT boxes strictly inside an ignore box of their frame, counted by brute force."""
    total = 0
    for s in seqs:
        a, ig = s.annotations, s.ignore
        for f in np.unique(ig.frame):
            g = a.boxes[a.frame == f].astype(float)[:, None]
            i = ig.boxes[ig.frame == f].astype(float)[None]
            inside = (
                (g[..., 0] > i[..., 0])
                & (g[..., 1] > i[..., 1])
                & (g[..., 0] + g[..., 2] < i[..., 0] + i[..., 2])
                & (g[..., 1] + g[..., 3] < i[..., 1] + i[..., 3])
            )
            total += int(inside.any(1).sum())
    return total


@pytest.mark.integration
def test_uavdt_gt_as_results(uavdt_root, uavdt_gt_results):
    seqs, out = uavdt_gt_results
    started = time.perf_counter()
    r = evaluate(uavdt_root, out, "uavdt")
    seconds = time.perf_counter() - started
    n_boxes = sum(len(s.annotations) for s in seqs)
    print(f"\nUAVDT official protocol, 30 sequences, {n_boxes} boxes: {seconds:.2f} s")
    m = r.overall
    # The official rule removes result boxes strictly inside an ignore box, but not GT boxes:
    # the 506 GT boxes of the training set that lie strictly inside one become FN.
    inside = strictly_inside_count(seqs)
    assert inside == 506
    assert (m.num_gt, m.fp, m.idsw, m.fn) == (n_boxes, 0, 0, inside)
    assert (m.idfp, m.idfn) == (0, inside)
    assert m.motp == pytest.approx(100.0)
    # Sequences whose ignore file is empty score exactly 100.
    for name in ("M0207", "M0210", "M0501", "M0901", "M1202"):
        assert r.per_sequence[name].mota == 100.0 and r.per_sequence[name].idf1 == 100.0


@pytest.mark.integration
@pytest.mark.slow  # motmetrics' pandas accumulator: about 15 s for the 30 sequences
@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.filterwarnings("ignore::DeprecationWarning")
def test_uavdt_gt_as_results_without_ignore_is_perfect(uavdt_root, uavdt_gt_results):
    pytest.importorskip("motmetrics")
    _, out = uavdt_gt_results
    m = evaluate(uavdt_root, out, "motmetrics").overall
    assert (m.mota, m.idf1, m.fp, m.fn, m.idsw) == (100.0, 100.0, 0, 0, 0)


@pytest.mark.integration
def test_uavdt_empty_results(uavdt_root, uavdt_gt_results, tmp_path):
    seqs, _ = uavdt_gt_results
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.warns(UserWarning, match="no result file"):
        r = evaluate(uavdt_root, empty, "uavdt")
    m = r.overall
    n_tracks = sum(len(np.unique(s.annotations.track_id)) for s in seqs)
    assert (m.fn, m.tp, m.fp, m.mota, m.ml) == (
        sum(len(s.annotations) for s in seqs),
        0,
        0,
        0.0,
        n_tracks,
    )
    assert len(r.warnings) == 30


def p1_tracker(a) -> Results:
    """Evaluation.md §5.2's deterministic perturbed-GT tracker P1."""
    f, i = a.frame.astype(np.int64), a.track_id.astype(np.int64)
    b = a.boxes.astype(np.float64)
    keep = ((f + 3 * i) % 11 != 0) & ((f + i) % 97 >= 4)
    f, i, b = f[keep], i[keep], b[keep].copy()
    new_id = np.where(i % 5 == 0, i + 1000 * (f // 150), i)
    b[:, 0] += (7 * f + 3 * i) % 5 - 2
    b[:, 1] += (3 * f + 7 * i) % 5 - 2
    fp_frames = np.arange(4, int(a.frame.max()) + 1, 4)
    fp = np.column_stack(
        [
            37 * fp_frames % 960,
            53 * fp_frames % 500,
            np.full(len(fp_frames), 40),
            np.full(len(fp_frames), 30),
        ]
    )
    return Results.from_arrays(
        np.concatenate([f, fp_frames]),
        np.concatenate([new_id, 900000 + fp_frames // 40]),
        np.concatenate([b, fp]),
    )


@pytest.mark.integration
def test_uavdt_p1_against_trackeval(uavdt_root):
    """P1 on the real GT: TrackEval on the same streams agrees on every count except IDSW
    (TrackEval also counts switches across GT gaps, S1) and Frag (TrackEval does not break a
    track on frames where the tracker has no box at all)."""
    pytest.importorskip("trackeval")
    import contextlib
    import io

    with contextlib.redirect_stdout(io.StringIO()):
        from trackeval.metrics import CLEAR, Identity

    from stcmot.data import load_sequences
    from stcmot.eval import score_stream
    from stcmot.eval.hota import trackeval_data
    from stcmot.eval.protocols import uavdt_streams

    diffs = []
    for seq in load_sequences(uavdt_root, "uavdt", require_images=False):
        stream = uavdt_streams(seq, p1_tracker(seq.annotations), warn=lambda _: None)[0]
        m = score_stream(stream)
        data = trackeval_data(stream)
        c = CLEAR({"PRINT_CONFIG": False}).eval_sequence(data)
        i = Identity({"PRINT_CONFIG": False}).eval_sequence(data)
        assert (m.tp, m.fn, m.fp) == (c["CLR_TP"], c["CLR_FN"], c["CLR_FP"]), seq.name
        assert (m.mt, m.pt, m.ml) == (c["MT"], c["PT"], c["ML"]), seq.name
        assert (m.idtp, m.idfp, m.idfn) == (i["IDTP"], i["IDFP"], i["IDFN"]), seq.name
        assert m.idsw <= c["IDSW"] and m.fm >= c["Frag"], seq.name
        if (m.idsw, m.fm) != (c["IDSW"], c["Frag"]):
            diffs.append(seq.name)
    assert 0 < len(diffs) < 10  # the divergences are real but rare


# -- VisDrone layout end to end (generated data) -------------------------------------------------
def test_visdrone_gt_as_results_on_synthetic_split(tmp_path):
    """docs/evaluation.md on generated VisDrone data with ignored regions: the GT
    copied as results (category 0 rows, with their repeated id 0, included) scores 100 in
    every class, because boxes in the ignore mask are removed from both sides."""
    from stcmot.data import load_sequences
    from stcmot.synth import SynthConfig, synthesize

    root = tmp_path / "split"
    synthesize(
        root, SynthConfig(sequences=2, frames=30, size=(320, 192), seed=3, ignored_regions=2)
    )
    res = tmp_path / "res"
    res.mkdir()
    for ann in (root / "annotations").glob("*.txt"):
        (res / ann.name).write_text(ann.read_text())
    seqs = load_sequences(root, "visdrone")
    masked = 0
    for s in seqs:
        a = s.annotations
        masked += int(
            (
                ~visdrone_ignore_keep(
                    a.frame, a.boxes, s.ignore.frame, s.ignore.boxes, s.image_size
                )
            ).sum()
        )
    assert masked > 0  # the mask does remove GT here
    r = evaluate(root, res, "visdrone")
    assert not r.warnings
    assert len(r.per_class) >= 3
    for m in [*r.per_class.values(), r.overall]:
        assert (m.mota, m.idf1, m.fp, m.fn, m.idsw) == (100.0, 100.0, 0, 0, 0)
    evaluated = sum(int(np.isin(s.annotations.category, [1, 4, 5, 6, 9]).sum()) for s in seqs)
    assert r.overall.num_gt < evaluated
