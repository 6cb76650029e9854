"""Bad frames cost seconds: every frame is checked at setup (header and file end), and
``data.bad_frames`` / ``--bad-frames`` either refuse the data set in one line before any work or
leave the bad frames out, counted and listed."""

from __future__ import annotations

import re

import cv2
import numpy as np
import pytest

from stcmot import load_sequences
from stcmot.data.check import PROGRESS_FROM, find_bad_frames
from stcmot.data.datamodule import PairDataModule
from stcmot.data.io import check_image_file
from stcmot.data.sources import Source, image_folder_source, model_sources
from stcmot.errors import DataError, DataWarning
from stcmot.loop import build_tracker, track_source
from stcmot.synth import SynthConfig, synthesize

from ._helpers import TINY_FIT, cli, nothing_left, user_error
from .conftest import SEQ

FIT = ["--recipe", "synthetic", "data.synth=null", *TINY_FIT]


def _frame(root, f: int, seq: str = SEQ):
    return root / "sequences" / seq / f"{f:07d}.jpg"


def _cut(path, keep: float = 0.5) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])


@pytest.fixture
def eight(tmp_path):
    """Two sequences of 8 frames (a fresh copy per test, to break)."""
    root = tmp_path / "data"
    synthesize(root, SynthConfig(sequences=2, frames=8, size=(160, 96), seed=3))
    return root


# -- the check of one file ----------------------------------------------------------------------
def test_check_image_file_names_each_fault(tmp_path):
    image = np.random.default_rng(0).integers(0, 255, (48, 64, 3), dtype=np.uint8)
    jpg, png = tmp_path / "a.jpg", tmp_path / "a.png"
    assert cv2.imwrite(str(jpg), image) and cv2.imwrite(str(png), image)
    assert check_image_file(jpg, (64, 48)) is None and check_image_file(png, (64, 48)) is None
    assert check_image_file(jpg, (64, 48), decode=True) is None
    assert (
        check_image_file(jpg, (80, 48)) == "frame is 64x48 but the sequence's first frame is 80x48"
    )
    assert check_image_file(tmp_path / "none.jpg") == "image file is missing"
    (tmp_path / "empty.jpg").write_bytes(b"")
    assert check_image_file(tmp_path / "empty.jpg") == "image file is empty (0 bytes)"
    cut_jpg, cut_png = tmp_path / "cut.jpg", tmp_path / "cut.png"
    cut_jpg.write_bytes(jpg.read_bytes()[:-300])
    cut_png.write_bytes(png.read_bytes()[:-20])
    assert "truncated or corrupt JPEG" in check_image_file(cut_jpg)
    assert check_image_file(cut_png) == "truncated PNG (no IEND chunk)"
    (tmp_path / "text.jpg").write_bytes(b"not a picture\n" * 30)
    assert check_image_file(tmp_path / "text.jpg") == "not a readable image"


def test_metadata_after_the_end_marker_is_whole(tmp_path):
    # a complete JPEG followed by more than the tail window of trailing data (some cameras
    # append metadata): the full-file fallback finds the end-of-image marker
    image = np.random.default_rng(1).integers(0, 255, (32, 32, 3), dtype=np.uint8)
    ok, enc = cv2.imencode(".jpg", image)
    path = tmp_path / "meta.jpg"
    path.write_bytes(enc.tobytes() + b"\x00" * 10_000)
    assert check_image_file(path) is None
    png = tmp_path / "meta.png"
    ok, enc = cv2.imencode(".png", image)
    png.write_bytes(enc.tobytes() + b"\x00" * 10_000)
    assert check_image_file(png) is None


def test_decode_finds_what_the_header_check_cannot(tmp_path):
    # a whole file (header and end marker) whose scan data is garbage
    image = np.random.default_rng(2).integers(0, 255, (64, 64, 3), dtype=np.uint8)
    ok, enc = cv2.imencode(".jpg", image)
    data = bytearray(enc.tobytes())
    sos = data.find(b"\xff\xda")
    data[sos + 2 : sos + 4] = b"\xff\xff"  # an impossible scan header length
    path = tmp_path / "inside.jpg"
    path.write_bytes(bytes(data))
    assert check_image_file(path) is None  # header and end are fine
    assert check_image_file(path, decode=True) is not None


# -- readers: holes and annotations past the last image ------------------------------------------
def test_reader_keeps_holes_and_annotated_frames_past_the_end_with_skip(eight):
    seq_dir = eight / "sequences" / SEQ
    _frame(eight, 3).unlink()
    _frame(eight, 8).unlink()  # annotations still reach frame 8
    _frame(eight, 7).unlink()
    with pytest.raises(DataError, match="frame 3 is missing .*data.bad_frames=skip"):
        load_sequences(eight)
    seqs = load_sequences(eight, bad_frames="skip")
    seq = next(s for s in seqs if s.name == SEQ)
    assert seq.num_frames == 8 and len(seq.frame_paths) == 8
    assert seq.frame_paths[2] == seq_dir / "0000003.jpg" and not seq.frame_paths[2].exists()
    bad = find_bad_frames(seqs)
    assert [(b.sequence, b.frame, b.reason) for b in bad] == [
        (SEQ, f, "image file is missing") for f in (3, 7, 8)
    ]
    with pytest.raises(DataError, match="expected 'error' or 'skip'"):
        load_sequences(eight, bad_frames="ignore")


def test_uavdt_and_mot_readers_take_the_policy(tmp_path):
    from stcmot.data.mot import read_mot
    from stcmot.data.uavdt import read_uavdt

    image = np.zeros((48, 64, 3), np.uint8)
    # UAVDT: img000001..img000003 with frame 2 missing, GT up to frame 4
    uav = tmp_path / "uavdt"
    (uav / "GT").mkdir(parents=True)
    imgs = uav / "UAV-benchmark-M" / "M0101"
    imgs.mkdir(parents=True)
    for f in (1, 3):
        cv2.imwrite(str(imgs / f"img{f:06d}.jpg"), image)
    rows = "".join(f"{f},1,1,1,10,10,1,1,-1\n" for f in range(1, 5))
    (uav / "GT" / "M0101_gt.txt").write_text(rows)
    with pytest.raises(DataError, match="frame 2 is missing"):
        read_uavdt(uav)
    (seq,) = read_uavdt(uav, bad_frames="skip")
    assert seq.num_frames == 4 and seq.frame_paths[3].name == "img000004.jpg"
    assert [b.frame for b in find_bad_frames([seq])] == [2, 4]
    # MOTChallenge: seqLength 5, three images
    mot = tmp_path / "mot" / "MOT-01"
    (mot / "img1").mkdir(parents=True)
    (mot / "gt").mkdir()
    for f in (1, 2, 3):
        cv2.imwrite(str(mot / "img1" / f"{f:06d}.jpg"), image)
    (mot / "gt" / "gt.txt").write_text("1,1,1,1,10,10,1,1,1\n")
    (mot / "seqinfo.ini").write_text("[Sequence]\nname=MOT-01\nseqLength=5\nimExt=.jpg\n")
    with pytest.raises(DataError, match="seqLength is 5"):
        read_mot(mot.parent)
    (seq,) = read_mot(mot.parent, bad_frames="skip")
    assert seq.num_frames == 5 and [b.frame for b in find_bad_frames([seq])] == [4, 5]


# -- training --------------------------------------------------------------------------------------
def test_datamodule_refuses_a_bad_frame_at_setup(eight):
    path = _frame(eight, 5)
    _cut(path)
    dm = PairDataModule(train=str(eight), input_size=(64, 96), batch_size=2, num_workers=0)
    with pytest.raises(DataError) as exc:
        dm.setup("fit")  # before the first batch, not when the sampler reaches frame 5
    assert exc.value.file == str(path) and exc.value.field == "data.train"
    assert re.search(
        rf"sequence {SEQ} frame 5: truncated .*data.bad_frames=skip", exc.value.message
    )


def test_the_skipped_line_counts_sequences_by_folder(tmp_path):
    """Two splits each with a ``synth_0000``: two sequences, not one."""
    from stcmot.data.check import BadFrame, skipped_line

    bad = [
        BadFrame("synth_0000", 2, tmp_path / "train/sequences/synth_0000/0000002.jpg", "missing"),
        BadFrame("synth_0000", 5, tmp_path / "train/sequences/synth_0000/0000005.jpg", "missing"),
        BadFrame("synth_0000", 3, tmp_path / "val/sequences/synth_0000/0000003.jpg", "missing"),
    ]
    assert skipped_line(bad) == "3 bad frames skipped in 2 sequences (3 missing)"


def test_datamodule_skips_bad_frames_as_t_and_t_minus_1(eight, capsys):
    _cut(_frame(eight, 4))
    _frame(eight, 6).unlink()
    dm = PairDataModule(
        train=str(eight),
        input_size=(64, 96),
        batch_size=2,
        num_workers=0,
        bad_frames="skip",
        sampler={"name": "adjacent", "max_gap": 3},
    )
    dm.setup("fit")
    assert "data.train: 2 bad frames skipped in 1 sequence (1 missing, 1 truncated)" in (
        capsys.readouterr().err
    )
    ds = dm.datasets["train"]
    assert len(ds) == 16 - 2
    s = [ls.sequence.name for ls in ds.sequences].index(SEQ)
    pairs = set()
    for item in range(len(ds)):
        for epoch in range(40):
            seq, p, t = ds.pair_frames(item, ds._rng(item, epoch))
            if seq == s:
                pairs.add((p, t))
                assert p not in (4, 6) and t not in (4, 6) and 0 <= t - p <= 3
    assert (5, 7) in pairs and (3, 5) in pairs  # the gap shrinks, never grows
    batch = ds[(0, 0)]  # and items read
    assert batch["cur"]["image"].shape == (3, 64, 96)


def test_a_frame_that_breaks_after_the_check_is_replaced_with_skip(eight):
    dm = PairDataModule(
        train=str(eight), input_size=(64, 96), batch_size=2, num_workers=0, bad_frames="skip"
    )
    dm.setup("fit")
    ds = dm.datasets["train"]
    item = int(np.flatnonzero(ds.index[:, 1] == 2)[0])
    seq = ds.sequences[int(ds.index[item, 0])].sequence
    seq.frame_path(2).write_bytes(b"")  # broken after setup (a flaky network disk)
    with pytest.warns(DataWarning, match="image file is empty .*skipped"):
        out = ds[(item, 0)]
    assert out["meta"]["frame"] != 2
    strict = PairDataModule(train=str(eight), input_size=(64, 96), batch_size=2, num_workers=0)
    seq.frame_path(2).write_bytes(_frame(eight, 1, seq.name).read_bytes())
    strict.setup("fit")
    seq.frame_path(2).write_bytes(b"")
    with pytest.raises(DataError, match="image file is empty"):
        strict.datasets["train"][(item, 0)]


def test_fit_refuses_then_skips_and_lists_the_frames(eight, tmp_path, capsys):
    path = _frame(eight, 5)
    _cut(path)
    args = ["fit", *FIT, f"data.train={eight}", f"data.val={eight}", f"run.root={tmp_path}/runs"]
    code, _, err = cli(capsys, *args)
    user_error(code, err, f"{path}: data.train: sequence {SEQ} frame 5: truncated")
    nothing_left(tmp_path, "runs")
    code, _, err = cli(capsys, *args, "data.bad_frames=skip")
    assert code == 0, err
    run = tmp_path / "runs" / "fit" / "synthetic"
    listed = (run / "bad_frames.txt").read_text().splitlines()
    assert listed == [f"{path}: sequence {SEQ} frame 5: " + check_image_file(path)]
    went = (  # the validation split is the same folder: both say so
        "trained without 1 bad frame in 1 sequence (1 truncated), "
        "validated without 1 bad frame in 1 sequence (1 truncated): listed in"
    )
    assert any(went in line for line in err), err
    assert (run / "checkpoints" / "last.ckpt").is_file()


# -- tracking --------------------------------------------------------------------------------------
def test_track_refuses_before_any_work_then_tracks_through(visdrone, tmp_path, tiny_ckpt, capsys):
    path = _frame(visdrone, 3)
    _cut(path)
    base = ["track", "--ckpt", tiny_ckpt, "--source", visdrone, "--no-progress"]
    code, _, err = cli(capsys, *base, "--out", tmp_path / "out")
    user_error(code, err, f"{path}: sequence {SEQ} frame 3: truncated", "--bad-frames skip")
    nothing_left(tmp_path, "out")
    code, _, err = cli(capsys, *base, "--out", tmp_path / "out", "--bad-frames", "skip", "--video")
    assert code == 0, err
    assert any(f"{SEQ}: 4 frames, 1 bad frame skipped" in line for line in err), err
    assert (tmp_path / "out" / f"{SEQ}.mp4").is_file()
    code, _, err = cli(capsys, *base, "--out", tmp_path / "o2", "--bad-frames", "maybe")
    assert code == 2 and "invalid choice: 'maybe'" in err[-1]


def test_tracker_steps_through_a_bad_frame_without_detections(tmp_path):
    # one object moving right; frame 3 of the folder is cut off: the track survives the gap
    folder = tmp_path / "clip"
    folder.mkdir()
    dets = {}
    for f in range(1, 7):
        cv2.imwrite(str(folder / f"{f:03d}.jpg"), np.full((64, 96, 3), 90, np.uint8))
        x = 10 + 4 * f
        dets[f] = np.array([[x, 20, x + 12, 32, 0.9, 0]], np.float64)
    _cut(folder / "003.jpg")
    with pytest.raises(DataError, match="truncated"):
        model_sources(folder)
    (src,) = model_sources(folder, bad_frames="skip")
    assert src.skip == frozenset({3})
    src.detections = dets
    res = track_source(src, build_tracker({"name": "sort", "min_hits": 1}), progress=False)
    assert res.skipped == (3,) and res.num_frames == 6
    assert 3 not in set(res.frames.tolist()) and set(res.frames.tolist()) >= {1, 2, 4, 5, 6}
    assert len(np.unique(res.ids)) == 1  # one identity across the skipped frame
    # a frame the check did not catch (broken after it) is skipped when it is read
    late = image_folder_source(folder, bad_frames="skip")
    late.skip, late.detections = frozenset({3}), dets
    (folder / "005.jpg").write_bytes(b"")
    res = track_source(late, build_tracker({"name": "sort", "min_hits": 1}), progress=False)
    assert res.skipped == (3, 5)


def test_large_sets_show_a_progress_line(tmp_path, capsys):
    folder = tmp_path / "many"
    folder.mkdir()
    ok, enc = cv2.imencode(".png", np.zeros((8, 8, 3), np.uint8))
    for f in range(1, PROGRESS_FROM + 2):
        (folder / f"{f:05d}.png").write_bytes(enc.tobytes())
    (folder / "00007.png").write_bytes(enc.tobytes()[:30])
    src = Source("many", PROGRESS_FROM + 1, frame_paths=tuple(sorted(folder.iterdir())))
    bad = find_bad_frames([src])
    assert [(b.frame, b.kind) for b in bad] == [(7, "truncated")]
    assert "checking frames" in capsys.readouterr().err


def test_validation_tracking_skips_bad_frames(eight, tmp_path):
    import shutil

    from stcmot.config import load_recipe
    from stcmot.models import build_model
    from stcmot.track import track_and_evaluate

    from .conftest import TINY

    intact = tmp_path / "intact"
    shutil.copytree(eight, intact)
    _cut(_frame(eight, 2))
    net = build_model(load_recipe("synthetic", TINY)).eval()
    spec, cats = {"name": "bytetrack"}, list(range(1, 11))
    with pytest.raises(DataError, match="truncated"):
        track_and_evaluate(net, eight, spec, "visdrone", categories=cats)
    skipped = track_and_evaluate(net, eight, spec, "visdrone", categories=cats, bad_frames="skip")
    whole = track_and_evaluate(net, intact, spec, "visdrone", categories=cats)
    # the skipped frame's GT is still scored (as misses), the other frames as before
    assert skipped.overall.num_gt == whole.overall.num_gt > 0
    assert skipped.overall.fn >= whole.overall.fn
