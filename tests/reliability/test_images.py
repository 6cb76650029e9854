"""Bad frames: gaps, cut-off, empty or undecodable files, odd colour layouts, mixed sizes, very
short sequences. Tracking stops with one error line naming the file and writes nothing."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stcmot import load_sequences
from stcmot.data.io import read_image
from stcmot.errors import DataError
from stcmot.eval.results import read_results
from stcmot.synth import SynthConfig, synthesize

from ._helpers import cli, nothing_left, user_error
from .conftest import SEQ


def _frame(root, f: int):
    return root / "sequences" / SEQ / f"{f:07d}.jpg"


def _track(capsys, ckpt, source, out):
    return cli(capsys, "track", "--ckpt", ckpt, "--source", source, "--out", out, "--no-progress")


def test_missing_frame_in_the_middle(visdrone, tmp_path, tiny_ckpt, capsys):
    _frame(visdrone, 2).unlink()
    folder = visdrone / "sequences" / SEQ
    with pytest.raises(DataError) as exc:
        load_sequences(visdrone)
    assert exc.value.file == str(folder)
    assert exc.value.message == (
        f"sequence {SEQ}: frame 2 is missing (1 of frames 1..4 missing; to go on without them: "
        "data.bad_frames=skip for fit, --bad-frames skip for track)"
    )
    code, _, err = _track(capsys, tiny_ckpt, visdrone, tmp_path / "out")
    user_error(code, err, f"{folder}: sequence {SEQ}: frame 2 is missing")
    nothing_left(tmp_path, "out")


@pytest.mark.parametrize("keep", [0.5, 0.9])
def test_truncated_jpeg_in_the_middle(visdrone, tmp_path, tiny_ckpt, capsys, keep):
    path = _frame(visdrone, 3)
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])
    (seq,) = load_sequences(visdrone)  # listing reads only the first frame's header
    with pytest.raises(DataError, match="truncated or corrupt JPEG") as exc:
        seq.read_frame(3)
    assert exc.value.file == str(path)
    code, _, err = _track(capsys, tiny_ckpt, visdrone, tmp_path / "out")
    # found by the check before tracking, not when frame 3 comes
    user_error(code, err, f"{path}: sequence {SEQ} frame 3: truncated or corrupt JPEG")
    nothing_left(tmp_path, "out")


def test_first_frame_cut_inside_its_header(visdrone):
    path = _frame(visdrone, 1)
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(DataError, match="truncated or corrupt JPEG") as exc:
        load_sequences(visdrone)
    assert exc.value.file == str(path)


def test_file_that_is_not_an_image(visdrone, tmp_path, tiny_ckpt, capsys):
    path = _frame(visdrone, 2)
    path.write_bytes(b"this is not a picture\n" * 20)
    with pytest.raises(DataError, match="cannot decode image"):
        read_image(path)
    code, _, err = _track(capsys, tiny_ckpt, visdrone, tmp_path / "out")
    user_error(code, err, f"{path}: sequence {SEQ} frame 2: not a readable image")
    nothing_left(tmp_path, "out")


@pytest.mark.parametrize("frame", [1, 3])
def test_zero_byte_frame(visdrone, tmp_path, tiny_ckpt, capsys, frame):
    path = _frame(visdrone, frame)
    path.write_bytes(b"")
    code, _, err = _track(capsys, tiny_ckpt, visdrone, tmp_path / "out")
    user_error(code, err, f"{path}: ", "image file is empty (0 bytes)")
    nothing_left(tmp_path, "out")


def test_grey_scale_frames_are_converted(visdrone, tmp_path, tiny_ckpt, capsys):
    for f in range(1, 5):
        grey = cv2.imread(str(_frame(visdrone, f)), cv2.IMREAD_GRAYSCALE)
        assert cv2.imwrite(str(_frame(visdrone, f)), grey)
    (seq,) = load_sequences(visdrone)
    image = seq.read_frame(2)
    assert image.shape == (96, 160, 3) and image.dtype == np.uint8
    assert np.array_equal(image[..., 0], image[..., 2])  # grey: B = G = R
    code, _, _ = _track(capsys, tiny_ckpt, visdrone, tmp_path / "out")
    assert code == 0 and (tmp_path / "out" / f"{SEQ}.txt").is_file()


def test_rgba_png_frames_drop_alpha(visdrone, tmp_path, tiny_ckpt, capsys):
    originals = []
    for f in range(1, 5):
        jpg = _frame(visdrone, f)
        bgr = cv2.imread(str(jpg))
        originals.append(bgr)
        alpha = np.full(bgr.shape[:2], 7, np.uint8)  # nearly transparent: ignored
        assert cv2.imwrite(str(jpg.with_suffix(".png")), np.dstack([bgr, alpha]))
        jpg.unlink()
    (seq,) = load_sequences(visdrone)
    assert seq.image_size == (160, 96) and seq.frame_paths[0].suffix == ".png"
    assert np.array_equal(seq.read_frame(4), originals[3])
    code, _, _ = _track(capsys, tiny_ckpt, visdrone, tmp_path / "out")
    assert code == 0 and (tmp_path / "out" / f"{SEQ}.txt").is_file()


def test_mixed_frame_sizes(visdrone, tmp_path, tiny_ckpt, capsys):
    path = _frame(visdrone, 3)
    assert cv2.imwrite(str(path), cv2.resize(cv2.imread(str(path)), (200, 120)))
    (seq,) = load_sequences(visdrone)
    with pytest.raises(DataError, match="frame is 200x120 but the sequence's first frame is"):
        seq.read_frame(3)
    code, _, err = _track(capsys, tiny_ckpt, visdrone, tmp_path / "out")
    user_error(code, err, f"{path}: sequence {SEQ} frame 3: frame is 200x120", "160x96")
    nothing_left(tmp_path, "out")


def test_mixed_sizes_in_a_plain_image_folder(visdrone, tmp_path, tiny_ckpt, capsys):
    folder = visdrone / "sequences" / SEQ
    path = _frame(visdrone, 4)
    assert cv2.imwrite(str(path), cv2.resize(cv2.imread(str(path)), (80, 48)))
    code, _, err = _track(capsys, tiny_ckpt, folder, tmp_path / "out")
    user_error(code, err, f"{path}: sequence {SEQ} frame 4: frame is 80x48")
    nothing_left(tmp_path, "out")


def test_plain_image_folder_is_read_in_number_order(tmp_path, tiny_ckpt, capsys):
    # frame2.png must come before frame10.png (a plain sort would put it after)
    folder = tmp_path / "clip"
    folder.mkdir()
    for f in range(1, 12):
        cv2.imwrite(str(folder / f"frame{f}.png"), np.full((64, 96, 3), f * 20, np.uint8))
    from stcmot.data.sources import model_sources

    (src,) = model_sources(folder)
    assert [int(src.frames(f)[0, 0, 0]) for f in range(1, 12)] == [f * 20 for f in range(1, 12)]


def _pair_dataset(root, sampler: dict):
    """The real training pairs of a data set, with the bundled recipe's augmentation."""
    from stcmot.config import load_recipe
    from stcmot.data import SAMPLERS
    from stcmot.data.labels import ClassMap, label_sequences
    from stcmot.data.pairs import FramePairDataset, augment_config

    data = load_recipe("synthetic", ["data.train=unused"], check_trainer=False).data
    labelled, _ = label_sequences(load_sequences(root), ClassMap.from_recipe(data.classes))
    return FramePairDataset(
        labelled,
        num_classes=data.num_classes,
        input_size=(64, 96),
        sampler=SAMPLERS.build(sampler),
        augment=augment_config(data.augment, train=True),
        max_objects=32,
    )


@pytest.mark.parametrize(
    "sampler",
    [{"name": "adjacent", "max_gap": 3}, {"name": "official", "max_gap": 5}, {"name": "fixed"}],
    ids=["adjacent", "official", "fixed"],
)
@pytest.mark.parametrize("frames", [1, 2], ids=["one-frame", "shorter-than-max-gap"])
def test_short_sequences_still_give_pairs(tmp_path, sampler, frames):
    root = tmp_path / "short"
    synthesize(root, SynthConfig(sequences=1, frames=frames, size=(160, 96), seed=3))
    ds = _pair_dataset(root, sampler)
    assert len(ds) == frames
    for item in range(frames):
        for _ in range(4):  # several draws of the gap
            meta = ds[item]["meta"]
            assert 1 <= meta["prev_frame"] <= meta["frame"] == item + 1
            if meta["frame"] == 1:
                assert meta["prev_frame"] == 1  # frame 1 is paired with itself
        assert ds[item]["cur"]["image"].shape == (3, 64, 96)


def test_one_frame_sequence_tracks(tmp_path, tiny_ckpt, capsys):
    root = tmp_path / "one"
    synthesize(root, SynthConfig(sequences=1, frames=1, size=(160, 96), seed=3))
    code, _, err = _track(capsys, tiny_ckpt, root, tmp_path / "out")
    assert code == 0, err
    res = read_results(tmp_path / "out" / f"{SEQ}.txt", "visdrone")
    assert set(res.frame.tolist()) <= {1}
