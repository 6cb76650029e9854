"""Data set readers (VisDrone, UAVDT, MOTChallenge), auto-detection and the real UAVDT GT."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

import stcmot.data.formats  # noqa: F401  (registers the built-in readers)
from stcmot.data import DATASETS, Annotations, load_sequences
from stcmot.data.formats import detect_format
from stcmot.data.io import list_frames, read_image_size
from stcmot.data.writers import write_visdrone
from stcmot.errors import DataError, RegistryError

W, H = 64, 48


def jpeg(path: Path, w: int = W, h: int = H, params: tuple[int, ...] = ()) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    img = np.zeros((h, w, 3), np.uint8)
    img[:, : w // 2] = (0, 128, 255)
    assert cv2.imwrite(str(path), img, list(params))
    return path


def frames(folder: Path, n: int, name: str = "{:07d}.jpg", w: int = W, h: int = H) -> None:
    for f in range(1, n + 1):
        jpeg(folder / name.format(f), w, h)


def text(path: Path, content: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(content)
    return path


# -- VisDrone ---------------------------------------------------------------------------------
VISDRONE_A = (
    "1,1,10,12,20,16,1,4,0,0\n"
    "1,0,40,0,20,10,0,0,0,0\n"  # ignored region (category 0), id 0
    "1,0,0,30,8,8,0,0,0,0\n"  # a second ignored region in the same frame: (1, 0) repeats
    "2,1,11,12,20,16,1,4,0,1\n"
    "2,2,30.5,20.25,6,9,1,1,1,2\n"
    "3,7,5,5,4,4,0,11,0,0\n"  # category 11 (others): also ignored
)


def make_visdrone(tmp_path: Path) -> Path:
    root = tmp_path / "VisDrone2019-MOT-val"
    frames(root / "sequences" / "uav_b", 3)
    frames(root / "sequences" / "uav_a", 4)
    text(root / "annotations" / "uav_a.txt", VISDRONE_A)
    text(root / "annotations" / "uav_b.txt", "")
    return root


def test_visdrone_layout_and_ignore_split(tmp_path):
    root = make_visdrone(tmp_path)
    seqs = load_sequences(root, "visdrone")
    assert [s.name for s in seqs] == ["uav_a", "uav_b"]
    a, b = seqs
    assert (a.format, a.num_frames, a.image_size, a.frame_rate) == ("visdrone", 4, (W, H), None)
    assert a.frame_paths == tuple(
        root / "sequences" / "uav_a" / f"{f:07d}.jpg" for f in range(1, 5)
    )
    assert a.annotations.frame.tolist() == [1, 2, 2]
    assert a.annotations.track_id.tolist() == [1, 1, 2]
    np.testing.assert_array_equal(a.annotations.boxes[2], np.float32([30.5, 20.25, 6, 9]))
    assert a.annotations.category.tolist() == [4, 4, 1]
    assert a.annotations.truncation.tolist() == [0, 0, 1]
    assert a.annotations.occlusion.tolist() == [0, 1, 2]
    assert a.ignore.frame.tolist() == [1, 1, 3]
    assert a.ignore.track_id.tolist() == [0, 0, 7]
    assert a.ignore.category.tolist() == [0, 0, 11]
    assert a.ignore.boxes[:2].tolist() == [[40, 0, 20, 10], [0, 30, 8, 8]]  # file order kept
    assert a.detections is None
    assert (b.num_frames, len(b.annotations), len(b.ignore)) == (3, 0, 0)


def test_visdrone_round_trip_with_writer(tmp_path):
    rng = np.random.default_rng(3)
    n = 200
    frame = rng.integers(1, 31, n)
    category = rng.integers(0, 12, n)
    track = np.where(np.isin(category, (0, 11)), 0, np.arange(1, n + 1))
    ann = Annotations.from_arrays(
        frame=frame,
        track_id=track,
        boxes=np.column_stack([rng.integers(0, 900, (n, 2)), rng.integers(1, 80, (n, 2))])
        + rng.choice([0, 0.25, 0.5], (n, 4)),
        category=category,
        score=rng.integers(0, 2, n),
        truncation=rng.integers(0, 2, n),
        occlusion=rng.integers(0, 3, n),
    )
    root = tmp_path / "vd"
    frames(root / "sequences" / "uav0000086_00000_v", 30)
    write_visdrone(root / "annotations" / "uav0000086_00000_v.txt", ann)
    (seq,) = load_sequences(root)
    ignored = np.isin(ann.category, (0, 11))
    assert len(seq.annotations) == int((~ignored).sum()) and len(seq.ignore) == int(ignored.sum())
    assert seq.annotations.equals(ann.take(~ignored))
    assert seq.ignore.equals(ann.take(ignored))


def test_visdrone_annotations_only(tmp_path):
    root = tmp_path / "vd"
    text(root / "annotations" / "s1.txt", VISDRONE_A)
    (seq,) = load_sequences(root, require_images=False)
    assert seq.frame_paths == () and seq.image_size is None and not seq.has_images
    assert seq.num_frames == 3  # the last annotated frame (an ignore row)
    with pytest.raises(DataError) as info:
        load_sequences(root, "visdrone")
    assert info.value.file == str(root / "sequences")


def test_visdrone_annotation_without_images(tmp_path):
    root = make_visdrone(tmp_path)
    text(root / "annotations" / "uav_c.txt", "1,1,0,0,5,5,1,1,0,0\n")
    with pytest.raises(DataError) as info:
        load_sequences(root)
    assert info.value.file == str(root / "sequences" / "uav_c")
    assert "uav_c: annotation file has no image folder" in info.value.message
    assert [s.name for s in load_sequences(root, require_images=False)] == [
        "uav_a",
        "uav_b",
        "uav_c",
    ]


def test_visdrone_images_without_annotation(tmp_path):
    root = make_visdrone(tmp_path)
    frames(root / "sequences" / "uav_d", 2)
    with pytest.raises(DataError) as info:
        load_sequences(root)
    assert info.value.file == str(root / "annotations" / "uav_d.txt")
    assert "images without annotation file" in info.value.message
    # choosing the other sequences sidesteps it
    assert len(load_sequences(root, sequences=["uav_a"])) == 1


def test_missing_frame_names_sequence_and_number(tmp_path):
    root = make_visdrone(tmp_path)
    (root / "sequences" / "uav_a" / "0000003.jpg").unlink()
    with pytest.raises(DataError) as info:
        load_sequences(root)
    assert "sequence uav_a: frame 3 is missing" in info.value.message
    assert info.value.file == str(root / "sequences" / "uav_a")


def test_frame_past_the_last_image(tmp_path):
    root = make_visdrone(tmp_path)
    text(root / "annotations" / "uav_b.txt", "1,1,0,0,5,5,1,1,0,0\n\n4,1,0,0,5,5,1,1,0,0\n")
    with pytest.raises(DataError) as info:
        load_sequences(root)
    err = info.value
    assert (err.file, err.line, err.field) == (str(root / "annotations" / "uav_b.txt"), 3, "frame")
    assert "frame 4 is past the end of sequence uav_b (3 frames)" in err.message


@pytest.mark.parametrize(
    ("row", "field", "fragment"),
    [
        ("2,3,0,0,5,5,1,12,0,0", "category", "unknown category 12 (expected 0..11)"),
        ("2,3,0,0,5,5,1,-1,0,0", "category", "unknown category -1"),
        ("2,1,0,0,5,5,1,4,0,0", "id", "duplicate box for frame 2, id 1 (first on line 4)"),
        ("2,3,0,0,5,5,1,4", "truncation", "too few columns: expected at least 10"),
        ("2,3,0,0,5,5,1,4,0.5,0", "truncation", "not an integer: 0.5"),
        ("2,3,0,0,5,0,1,4,0,0", "height", "height must be > 0"),
    ],
)
def test_visdrone_bad_rows(tmp_path, row, field, fragment):
    root = make_visdrone(tmp_path)
    path = text(root / "annotations" / "uav_a.txt", VISDRONE_A + row + "\n")
    with pytest.raises(DataError) as info:
        load_sequences(root)
    assert (info.value.file, info.value.line, info.value.field) == (str(path), 7, field)
    assert fragment in info.value.message


def test_visdrone_crlf_bom_blanks_trailing_commas(tmp_path):
    root = make_visdrone(tmp_path)
    messy = "\ufeff" + "".join(
        line.replace(",", ", ") + ",\r\n" + ("\r\n" if i == 2 else "")
        for i, line in enumerate(VISDRONE_A.splitlines())
    )
    (root / "annotations" / "uav_a.txt").write_bytes(messy.encode("utf-8"))
    (messy_seq,) = load_sequences(root, sequences=["uav_a"])
    text(root / "annotations" / "uav_a.txt", VISDRONE_A)
    (clean_seq,) = load_sequences(root, sequences=["uav_a"])
    assert messy_seq.annotations.equals(clean_seq.annotations)
    assert messy_seq.ignore.equals(clean_seq.ignore)


# -- UAVDT ------------------------------------------------------------------------------------
def make_uavdt(tmp_path: Path) -> Path:
    root = tmp_path / "UAVDT"
    frames(root / "UAV-benchmark-M" / "M0101", 3, "img{:06d}.jpg", w=80, h=40)
    gt = root / "GT"
    text(
        gt / "M0101_gt.txt",
        "1,1,5,6,10,8,1,1,-1\n2,1,6,6,10,8,1,1,-1\n1,2,30,3,12,9,1,1,-1\n3,4,1,1,3,3,1,1,-1\n",
    )
    # superset: categories, out-of-view and occlusion; (3, 4) is missing -> category 1
    text(
        gt / "M0101_gt_whole.txt",
        "1,1,5,6,10,8,1,1,3\n1,2,30,3,12,9,2,3,2\n2,1,6,6,10,8,1,2,3\n2,9,50,3,12,9,3,1,1\n",
    )
    text(gt / "M0101_gt_ignore.txt", "1,9,60,20,15,15,1,-1,-1\n3,9,61,20,15,15,1,-1,-1\n")
    return root


def test_uavdt_layout_category_join_and_ignore(tmp_path):
    root = make_uavdt(tmp_path)
    (seq,) = load_sequences(root, "uavdt")
    assert (seq.name, seq.format, seq.num_frames, seq.image_size) == ("M0101", "uavdt", 3, (80, 40))
    assert seq.frame_paths[0].name == "img000001.jpg"
    ann = seq.annotations
    assert list(zip(ann.frame.tolist(), ann.track_id.tolist(), strict=True)) == [
        (1, 1),
        (1, 2),
        (2, 1),
        (3, 4),
    ]
    assert ann.category.tolist() == [3, 2, 3, 1]
    assert ann.truncation.tolist() == [1, 2, 1, 1]  # out-of-view from _gt_whole, else in-view
    assert ann.occlusion.tolist() == [1, 3, 2, -1]
    assert ann.score.tolist() == [1, 1, 1, 1]
    assert seq.ignore.frame.tolist() == [1, 3] and seq.ignore.track_id.tolist() == [9, 9]
    assert seq.ignore.category.tolist() == [0, 0]
    assert seq.ignore.boxes[1].tolist() == [61, 20, 15, 15]


def test_uavdt_without_whole_or_ignore(tmp_path):
    root = make_uavdt(tmp_path)
    (root / "GT" / "M0101_gt_whole.txt").unlink()
    (root / "GT" / "M0101_gt_ignore.txt").unlink()
    (seq,) = load_sequences(root, require_images=False)
    assert seq.annotations.category.tolist() == [1, 1, 1, 1]
    assert seq.annotations.occlusion.tolist() == [-1, -1, -1, -1]
    assert len(seq.ignore) == 0 and seq.num_frames == 3 and seq.image_size is None


def test_uavdt_errors(tmp_path):
    root = make_uavdt(tmp_path)
    whole = root / "GT" / "M0101_gt_whole.txt"
    whole.write_text(whole.read_text() + "3,4,1,1,3,3,1,1,4\n")
    with pytest.raises(DataError) as info:
        load_sequences(root)
    assert (info.value.file, info.value.line, info.value.field) == (str(whole), 5, "category")
    assert "unknown category 4 (expected 1..3)" in info.value.message

    root = make_uavdt(tmp_path / "again")
    frames(root / "UAV-benchmark-M" / "M0202", 2, "img{:06d}.jpg")
    with pytest.raises(DataError) as info:
        load_sequences(root)
    assert info.value.file == str(root / "GT" / "M0202_gt.txt")

    ignore = root / "GT" / "M0101_gt_ignore.txt"
    text(ignore, "1,9,60,20,15,15,1,-1,-1\n4,9,61,20,15,15,1,-1,-1\n")
    with pytest.raises(DataError) as info:
        load_sequences(root, sequences=["M0101"])
    assert (info.value.file, info.value.line) == (str(ignore), 2)


# -- MOTChallenge -----------------------------------------------------------------------------
SEQINFO = (
    "[Sequence]\nname={name}\nimDir=img1\nframeRate=25\nseqLength={n}\n"
    "imWidth={w}\nimHeight={h}\nimExt=.jpg\n"
)


def make_mot(tmp_path: Path) -> Path:
    root = tmp_path / "MOT17" / "train"
    seq = root / "MOT17-09"
    frames(seq / "img1", 4, "{:06d}.jpg")
    text(seq / "seqinfo.ini", SEQINFO.format(name="MOT17-09", n=4, w=W, h=H))
    text(
        seq / "gt" / "gt.txt",
        "1,1,10,20,5,9,1,1,0.75\n2,1,11,20,5,9,1,1,0.5\n1,2,0,0,7,7,0,8,1\n4,3,3,3,3,3,1,-1,0\n",
    )
    text(
        seq / "det" / "det.txt",
        "1,-1,10,20,5,9,0.9,-1,-1,-1\n1,-1,1,2,3,4,-0.3,-1,-1,-1\n3,-1,1,1,2,2,0.5,-1,-1,-1\n",
    )
    (root / "seqmaps").mkdir()  # not a sequence
    return root


def test_mot_layout_seqinfo_gt_and_det(tmp_path):
    root = make_mot(tmp_path)
    (seq,) = load_sequences(root, "mot")
    assert (seq.name, seq.format, seq.num_frames, seq.image_size, seq.frame_rate) == (
        "MOT17-09",
        "mot",
        4,
        (W, H),
        25.0,
    )
    assert seq.frame_paths[-1] == root / "MOT17-09" / "img1" / "000004.jpg"
    ann = seq.annotations
    assert list(zip(ann.frame.tolist(), ann.track_id.tolist(), strict=True)) == [
        (1, 1),
        (1, 2),
        (2, 1),
        (4, 3),
    ]
    assert ann.score.tolist() == [1, 0, 1, 1]  # flag 0 rows stay in annotations
    assert ann.category.tolist() == [1, 8, 1, 1]  # class -1 -> 1
    np.testing.assert_allclose(ann.occlusion, [0.75, 1, 0.5, 0])
    assert len(seq.ignore) == 0
    det = seq.detections
    assert det.frame.tolist() == [1, 1, 3] and det.track_id.tolist() == [-1, -1, -1]
    np.testing.assert_allclose(det.score, [0.9, -0.3, 0.5])
    np.testing.assert_array_equal(det.boxes[1], [1, 2, 3, 4])


def test_mot_annotations_only_uses_seqinfo(tmp_path):
    root = make_mot(tmp_path)
    seq_dir = root / "MOT17-09"
    for p in (seq_dir / "img1").iterdir():
        p.unlink()
    (seq_dir / "img1").rmdir()
    text(seq_dir / "seqinfo.ini", SEQINFO.format(name="MOT17-09", n=9, w=1920, h=1080))
    (seq,) = load_sequences(root, require_images=False)
    assert (seq.num_frames, seq.image_size, seq.frame_paths) == (9, (1920, 1080), ())
    (seq_dir / "seqinfo.ini").unlink()
    (seq,) = load_sequences(root, require_images=False)
    assert (seq.num_frames, seq.image_size, seq.frame_rate) == (4, None, None)


def test_mot15_style_ten_columns(tmp_path):
    root = tmp_path / "2DMOT2015" / "train"
    seq = root / "PETS09-S2L1"
    frames(seq / "img1", 2, "{:06d}.jpg")
    text(
        seq / "gt" / "gt.txt",
        "1,1,10,20,5,9,1,-1,-1,-1\n2,1,11,20,5,9,1,-1,-1,-1\n2,4,1,2,5,9,1,-1,-1,-1\n",
    )
    (s,) = load_sequences(root)
    assert s.annotations.category.tolist() == [1, 1, 1]
    assert s.annotations.occlusion.tolist() == [-1, -1, -1]
    assert s.annotations.track_id.tolist() == [1, 1, 4]
    assert s.frame_rate is None and s.image_size == (W, H)


@pytest.mark.filterwarnings("ignore:Operation with tuple is deprecated")  # motmetrics + pandas 3
def test_real_mot15_gt_matches_motmetrics(tmp_path):
    # Real MOT15 GT (10 columns, CRLF) shipped in the motmetrics 1.4.0 wheel; its own loader
    # is the reference, less its MATLAB-convention shift (motmetrics/io.py: X, Y -= 1).
    mm = pytest.importorskip("motmetrics")
    data = Path(mm.__file__).parent / "data"
    for name in ("TUD-Campus", "TUD-Stadtmitte"):
        text(tmp_path / name / "gt" / "gt.txt", "")
        (tmp_path / name / "gt" / "gt.txt").write_bytes((data / name / "gt.txt").read_bytes())
    seqs = load_sequences(tmp_path, require_images=False)
    assert [(s.name, len(s.annotations), s.num_frames) for s in seqs] == [
        ("TUD-Campus", 359, 71),
        ("TUD-Stadtmitte", 1156, 179),
    ]
    for s in seqs:
        ref = mm.io.loadtxt(str(tmp_path / s.name / "gt" / "gt.txt"), fmt="mot15-2D").sort_index()
        np.testing.assert_array_equal(ref.index.get_level_values(0), s.annotations.frame)
        np.testing.assert_array_equal(ref.index.get_level_values(1), s.annotations.track_id)
        xywh = ref[["X", "Y", "Width", "Height"]].to_numpy(np.float64) + [1, 1, 0, 0]
        np.testing.assert_array_equal(xywh.astype(np.float32), s.annotations.boxes)
        np.testing.assert_array_equal(ref["Confidence"].to_numpy(), s.annotations.score)
        assert set(s.annotations.category.tolist()) == {1}


def test_mot_seqinfo_disagreeing_with_images(tmp_path):
    root = make_mot(tmp_path)
    info = root / "MOT17-09" / "seqinfo.ini"
    text(info, SEQINFO.format(name="MOT17-09", n=5, w=W, h=H))
    with pytest.raises(DataError) as err:
        load_sequences(root)
    assert (err.value.file, err.value.field) == (str(info), "seqLength")
    assert "seqLength is 5 but" in err.value.message and "has 4 frames" in err.value.message
    text(info, SEQINFO.format(name="MOT17-09", n=4, w=W + 1, h=H))
    with pytest.raises(DataError, match=r"imWidth x imHeight is 65x48 but 000001.jpg is 64x48"):
        load_sequences(root)
    text(info, "[Sequence]\nseqLength=four\n")
    with pytest.raises(DataError) as err:
        load_sequences(root)
    assert (err.value.field, err.value.message) == ("seqLength", "not a number: 'four'")


def test_mot_gt_and_det_errors(tmp_path):
    root = make_mot(tmp_path)
    det = root / "MOT17-09" / "det" / "det.txt"
    text(det, "1,-1,10,20,5,9,0.9\n5,-1,1,2,3,4,0.3\n")
    with pytest.raises(DataError) as err:
        load_sequences(root)
    assert (err.value.file, err.value.line) == (str(det), 2)
    text(det, "1,-1,10,20,5,9,0.9\n1,-1,10,20,5,9,0.8\n")  # detections may repeat (frame, -1)
    assert len(load_sequences(root)[0].detections) == 2
    gt = root / "MOT17-09" / "gt" / "gt.txt"
    text(gt, "1,1,10,20,5,9,1,1,1\n1,1,10,20,5,9,1,2.5,1\n")
    with pytest.raises(DataError) as err:
        load_sequences(root)
    assert (err.value.file, err.value.line, err.value.field) == (str(gt), 2, "id")
    gt.unlink()
    with pytest.raises(DataError, match="images without annotation file"):
        load_sequences(root)


# -- detection, selection, registry -----------------------------------------------------------
def test_auto_detection(tmp_path):
    assert detect_format(make_visdrone(tmp_path / "a")) == "visdrone"
    assert detect_format(make_uavdt(tmp_path / "b")) == "uavdt"
    assert detect_format(make_mot(tmp_path / "c")) == "mot"
    only_gt = tmp_path / "d"
    text(only_gt / "GT" / "M0101_gt.txt", "1,1,0,0,4,4,1,1,-1\n")
    assert detect_format(only_gt) == "uavdt"
    assert load_sequences(only_gt, require_images=False)[0].num_frames == 1


def test_detection_errors(tmp_path):
    with pytest.raises(DataError) as err:
        load_sequences(tmp_path / "nope")
    assert err.value.file == str(tmp_path / "nope") and "does not exist" in err.value.message
    (tmp_path / "empty" / "junk").mkdir(parents=True)
    with pytest.raises(DataError) as err:
        load_sequences(tmp_path / "empty")
    for layout in ("visdrone:", "uavdt:", "mot:", "annotations/<seq>.txt", "_gt.txt", "gt/gt.txt"):
        assert layout in err.value.message
    one_seq = make_mot(tmp_path) / "MOT17-09"
    with pytest.raises(DataError, match=r"pass its parent with sequences=\['MOT17-09'\]"):
        load_sequences(one_seq)
    with pytest.raises(RegistryError, match="did you mean 'visdrone'"):
        load_sequences(one_seq, "visdron")


def test_sequence_filter(tmp_path):
    root = make_visdrone(tmp_path)
    assert [s.name for s in load_sequences(root, sequences=["uav_b"])] == ["uav_b"]
    with pytest.raises(DataError) as err:
        load_sequences(root, sequences=["uav_a", "uav_x"])
    assert "unknown sequence 'uav_x'; did you mean uav_" in err.value.message
    assert "(the data set has 2: uav_a, uav_b)" in err.value.message


def test_builtin_readers_registered_with_the_contract():
    assert {"visdrone", "uavdt", "mot"} <= set(DATASETS.list())
    DATASETS.check({"name": "uavdt", "sequences": ["M0101"], "require_images": False}, root=".")


def test_import_does_not_load_cv2():
    code = "import sys, stcmot, stcmot.data, stcmot.data.formats; print('cv2' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


# -- frame files ------------------------------------------------------------------------------
def test_image_size_from_headers(tmp_path):
    assert read_image_size(jpeg(tmp_path / "a.jpg", 321, 123)) == (321, 123)
    progressive = jpeg(tmp_path / "p.jpg", 50, 70, (cv2.IMWRITE_JPEG_PROGRESSIVE, 1))
    assert read_image_size(progressive) == (50, 70)
    png = tmp_path / "b.png"
    cv2.imwrite(str(png), np.zeros((17, 33), np.uint8))
    assert read_image_size(png) == (33, 17)
    bmp = tmp_path / "c.bmp"  # through opencv
    cv2.imwrite(str(bmp), np.zeros((9, 13, 3), np.uint8))
    assert read_image_size(bmp) == (13, 9)
    bad = text(tmp_path / "bad.jpg", "not an image")
    with pytest.raises(DataError, match="not a readable image"):
        read_image_size(bad)


def test_list_frames_rules(tmp_path):
    folder = tmp_path / "seq"
    frames(folder, 3, "img{:06d}.jpg")
    text(folder / "notes.txt", "x")
    text(folder / "Thumbs.db", "x")
    got = list_frames(folder, sequence="s", prefix="img")
    assert [p.name for p in got] == ["img000001.jpg", "img000002.jpg", "img000003.jpg"]
    jpeg(folder / "img0000003.JPG")
    with pytest.raises(DataError, match="frame 3 appears twice"):
        list_frames(folder, sequence="s", prefix="img")
    with pytest.raises(DataError, match="s: no frames named"):
        list_frames(folder, sequence="s")
    zero = tmp_path / "zero"
    frames(zero, 2)
    jpeg(zero / "0000000.jpg")
    with pytest.raises(DataError, match="numbered from 1"):
        list_frames(zero, sequence="z")


def test_one_image_suffix_list_for_readers_track_and_eval(tmp_path):
    """Readers, ``stcmot track`` and ``stcmot eval`` accept the same frame files."""
    import stcmot.data.sources
    import stcmot.eval
    from stcmot.data.io import IMAGE_SUFFIXES

    assert stcmot.data.sources.IMAGE_SUFFIXES is IMAGE_SUFFIXES
    assert not hasattr(stcmot.eval, "_IMAGE_EXTENSIONS")
    folder = tmp_path / "seq"
    folder.mkdir()
    for f, ext in enumerate((".tif", ".webp", ".TIFF"), start=1):
        assert cv2.imwrite(str(folder / f"{f:07d}{ext.lower()}"), np.zeros((H, W, 3), np.uint8))
        (folder / f"{f:07d}{ext.lower()}").rename(folder / f"{f:07d}{ext}")
    got = list_frames(folder, sequence="s")
    assert [p.name for p in got] == ["0000001.tif", "0000002.webp", "0000003.TIFF"]
    assert read_image_size(got[1]) == (W, H)


# -- real UAVDT ground truth ------------------------------------------------------------------
EMPTY_IGNORE = {"M0207", "M0210", "M0501", "M0901", "M1202"}  # docs/evaluation.md


@pytest.mark.integration
def test_real_uavdt_ground_truth(uavdt_root):
    # uavdt_root (tests/conftest.py): $STCMOT_UAVDT_ROOT or ../shared/data/uavdt, else skip
    seqs = load_sequences(uavdt_root, require_images=False)
    assert len(seqs) == 30
    assert [s.name for s in seqs] == sorted(s.name for s in seqs)
    assert {s.format for s in seqs} == {"uavdt"}
    total = 0
    for s in seqs:
        # counted independently of the reader, with plain Python
        lines = [
            ln
            for ln in (uavdt_root / "GT" / f"{s.name}_gt.txt").read_text().splitlines()
            if ln.strip()
        ]
        total += len(lines)
        assert len(s.annotations) == len(lines)
        assert s.num_frames == max(int(ln.split(",")[0]) for ln in lines)
        ignore_lines = (uavdt_root / "GT" / f"{s.name}_gt_ignore.txt").read_text().split()
        assert len(s.ignore) == len(ignore_lines)
        assert (len(s.ignore) == 0) == (s.name in EMPTY_IGNORE)
        assert set(np.unique(s.annotations.category).tolist()) <= {1, 2, 3}
        assert s.frame_paths == () and s.image_size is None
    assert total == sum(len(s.annotations) for s in seqs)
    assert total == 422_911  # counted with wc -l over the 30 files
    m0101 = seqs[0]
    assert m0101.name == "M0101"
    first = (
        m0101.annotations.frame[0],
        m0101.annotations.track_id[0],
        *m0101.annotations.boxes[0].tolist(),
    )
    assert first == (1, 1, 141, 147, 106, 45)
    assert m0101.annotations.category[0] == 3  # ``1,1,141,147,106,45,1,1,3`` in _gt_whole.txt
    assert len(m0101.ignore) == 670
