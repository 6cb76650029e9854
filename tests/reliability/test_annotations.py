"""Bad annotation files: a ``DataError`` naming file, line and column, one CLI error line, no
output; where the toolkits accept a file (empty, BOM), the same with a warning or silently."""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path

import pytest

from stcmot import load_sequences
from stcmot.errors import DataError, DataWarning

from ._helpers import cli, nothing_left, user_error
from .conftest import SEQ

GOOD = "1,1,10,20,30,40,1,4,0,0\n"  # frame,id,left,top,width,height,score,category,trunc,occl


def _eval(capsys, root: Path, tmp_path: Path, *extra: str):
    """``stcmot eval`` on ``root`` with an empty results folder (scored as empty: ``--missing
    empty``, since a missing result file is an error by default) and ``--json``."""
    results = tmp_path / "results"
    results.mkdir(exist_ok=True)
    code, out, err = cli(
        capsys,
        "eval",
        "--gt",
        root,
        "--results",
        results,
        "--json",
        tmp_path / "m.json",
        "--missing",
        "empty",
        *extra,
    )
    return code, out, err


CASES = {
    # id: (file content, line, column, message)
    "too-few-columns": ("1,2,3,4,5\n", 1, "height", "too few columns: expected at least 10"),
    "ragged": (GOOD + "1,2,10,20,30,40,1,4,0\n", 2, "occlusion", "too few columns"),
    "non-numeric": (GOOD + "2,x,10,20,30,40,1,4,0,0\n", 2, "id", "not a number: 'x'"),
    "empty-field": (GOOD + "2,1,,20,30,40,1,4,0,0\n", 2, "left", "empty field"),
    "nan": (GOOD + "2,1,nan,20,30,40,1,4,0,0\n", 2, "left", "not a finite number: nan"),
    "inf": (GOOD + "2,1,10,inf,30,40,1,4,0,0\n", 2, "top", "not a finite number: inf"),
    "-inf": (GOOD + "2,1,10,20,-inf,40,1,4,0,0\n", 2, "width", "not a finite number: -inf"),
    "negative-width": (GOOD + "2,1,10,20,-4,40,1,4,0,0\n", 2, "width", "width must be > 0, got -4"),
    "zero-height": (GOOD + "2,1,10,20,30,0,1,4,0,0\n", 2, "height", "height must be > 0, got 0"),
    "frame-0": ("0,1,10,20,30,40,1,4,0,0\n", 1, "frame", "frame numbers start at 1, got 0"),
    "frame-negative": (
        GOOD + "-3,1,10,20,30,40,1,4,0,0\n",
        2,
        "frame",
        "frame numbers start at 1, got -3",
    ),
    "frame-fraction": (GOOD + "2.5,1,10,20,30,40,1,4,0,0\n", 2, "frame", "not an integer: 2.5"),
    "id-fraction": (GOOD + "2,1.5,10,20,30,40,1,4,0,0\n", 2, "id", "not an integer: 1.5"),
    "duplicate": (
        GOOD + "2,1,10,20,30,40,1,4,0,0\n" + GOOD,
        3,
        "id",
        "duplicate box for frame 1, id 1 (first on line 1)",
    ),
    "unknown-category": (
        GOOD + "2,1,10,20,30,40,1,12,0,0\n",
        2,
        "category",
        "unknown category 12 (expected 0..11)",
    ),
    "mixed-separators": (
        GOOD + "2 1 10 20 30 40 1 4 0 0\n",
        2,
        "frame",
        "values separated by blanks",
    ),
    "mixed-separators-in-a-line": (
        GOOD + "2,1,10 20,30,40,1,4,0,0\n",
        2,
        "left",
        "values separated by blanks ('10 20') in a comma-separated file",
    ),
    "semicolons": ("1;1;10;20;30;40;1;4;0;0\n", 1, "frame", "not a number: '1;1;10"),
    "not-utf8": (GOOD + "2,1,10,20,30,40,1,4,0,\xe9\n", 2, "occlusion", "not a number"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_bad_visdrone_line(visdrone, tmp_path, capsys, case):
    text, line, column, message = CASES[case]
    ann = visdrone / "annotations" / f"{SEQ}.txt"
    ann.write_bytes(text.encode("latin-1"))
    with pytest.raises(DataError) as exc:
        load_sequences(visdrone)
    e = exc.value
    assert (Path(e.file), e.line, e.field) == (ann, line, column), e.one_line()
    assert message in e.message
    code, _, err = _eval(capsys, visdrone, tmp_path)
    user_error(code, err, f"{ann}:{line}: {column}: {message}")
    nothing_left(tmp_path, "m.json")


def _uavdt(root: Path, text: str) -> Path:
    gt = root / "GT" / "M0101_gt.txt"
    gt.parent.mkdir(parents=True)
    gt.write_text(text)
    return gt


def _mot(root: Path, text: str) -> Path:
    gt = root / "MOT17-02" / "gt" / "gt.txt"
    gt.parent.mkdir(parents=True)
    gt.write_text(text)
    return gt


@pytest.mark.parametrize(
    ("layout", "protocol", "text", "line", "column", "message"),
    [
        (_uavdt, "uavdt", "1,1,5,5,9,9,1,1,-1\n1,2,5,5,nan,9,1,1,-1\n", 2, "width", "finite"),
        (_uavdt, "uavdt", "1,1,5,5,9,9,1,1,-1\n1,1,6,6,9,9,1,1,-1\n", 2, "id", "duplicate box"),
        (_mot, "mot", "1,1,5,5,9,9,1,1,1\n1,1.5,5,5,9,9,1,1,1\n", 2, "id", "not an integer"),
        (_mot, "mot", "1,1,5,5,9,9,1,1,1\n0,2,5,5,9,9,1,1,1\n", 2, "frame", "start at 1"),
    ],
    ids=["uavdt-nan", "uavdt-duplicate", "mot-id", "mot-frame-0"],
)
def test_bad_line_in_other_formats(tmp_path, capsys, layout, protocol, text, line, column, message):
    gt = layout(tmp_path / "gt", text)
    code, _, err = _eval(capsys, tmp_path / "gt", tmp_path, "--protocol", protocol)
    user_error(code, err, f"{gt}:{line}: {column}: ", message)
    nothing_left(tmp_path, "m.json")


def test_unknown_uavdt_category(tmp_path, capsys):
    gt = _uavdt(tmp_path / "gt", "1,1,5,5,9,9,1,1,-1\n")
    whole = gt.with_name("M0101_gt_whole.txt")
    whole.write_text("1,1,5,5,9,9,1,1,7\n")
    with pytest.raises(DataError) as info:
        load_sequences(tmp_path / "gt", "uavdt", require_images=False)
    assert str(info.value) == f"{whole}:1: category: unknown category 7 (expected 1..3)"
    # the UAVDT MOT protocol scores _gt.txt against _gt_ignore.txt only: it never reads the
    # DET file, so a bad category there does not stop an evaluation
    code, _, err = _eval(
        capsys, tmp_path / "gt", tmp_path, "--protocol", "uavdt", "--missing", "empty"
    )
    assert code == 0, err
    assert (tmp_path / "m.json").is_file()


def test_empty_file_is_a_sequence_without_objects_with_a_warning(visdrone, tmp_path, capsys):
    # the toolkits read an empty GT file as a sequence without objects; so do we, but say so
    ann = visdrone / "annotations" / f"{SEQ}.txt"
    ann.write_bytes(b"")
    with pytest.warns(DataWarning, match=f"{ann}: empty annotation file: sequence {SEQ}"):
        (seq,) = load_sequences(visdrone)
    assert len(seq.annotations) == 0 and len(seq.ignore) == 0 and seq.num_frames == 4
    code, _, err = _eval(capsys, visdrone, tmp_path)
    assert code == 0
    assert any(
        e.startswith("stcmot eval: warning: ") and "empty annotation file" in e for e in err
    ), err
    assert (tmp_path / "m.json").is_file()


def test_blank_lines_only_is_empty_too(visdrone):
    (visdrone / "annotations" / f"{SEQ}.txt").write_bytes(b"\n  \r\n\n")
    with pytest.warns(DataWarning, match="empty annotation file"):
        (seq,) = load_sequences(visdrone)
    assert len(seq.annotations) == 0


@pytest.mark.parametrize("line_end", [b"\n", b"\r\n"])
def test_byte_order_mark_is_accepted(visdrone, synth_master, line_end):
    ann = visdrone / "annotations" / f"{SEQ}.txt"
    text = ann.read_bytes().replace(b"\n", line_end)
    ann.write_bytes(b"\xef\xbb\xbf" + text)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # accepted silently
        (seq,) = load_sequences(visdrone)
    (ref,) = load_sequences(synth_master)
    assert len(ref.annotations) > 0 and seq.annotations.equals(ref.annotations)
    assert seq.ignore.equals(ref.ignore)


def test_bom_then_a_bad_line_still_counts_lines(visdrone):
    ann = visdrone / "annotations" / f"{SEQ}.txt"
    ann.write_bytes(b"\xef\xbb\xbf" + GOOD.encode() + b"1,x,10,20,30,40,1,4,0,0\n")
    with pytest.raises(DataError) as exc:
        load_sequences(visdrone)
    assert (exc.value.line, exc.value.field) == (2, "id")


def test_annotation_file_without_images(visdrone, tmp_path, tiny_ckpt, capsys):
    shutil.copy(visdrone / "annotations" / f"{SEQ}.txt", visdrone / "annotations" / "extra.txt")
    with pytest.raises(DataError, match="sequence extra: annotation file has no image folder"):
        load_sequences(visdrone)
    code, _, err = cli(
        capsys, "track", "--ckpt", tiny_ckpt, "--source", visdrone, "--out", tmp_path / "out"
    )
    user_error(code, err, f"{visdrone / 'sequences' / 'extra'}: sequence extra: annotation file")
    nothing_left(tmp_path, "out")
    # annotations only (evaluation) do not need the images
    seqs = load_sequences(visdrone, require_images=False)
    assert [s.name for s in seqs] == ["extra", SEQ]


def test_images_without_annotation_file(visdrone, tmp_path, tiny_ckpt, capsys, monkeypatch):
    shutil.copytree(visdrone / "sequences" / SEQ, visdrone / "sequences" / "extra")
    with pytest.raises(DataError, match="sequence extra: images without annotation file"):
        load_sequences(visdrone)
    monkeypatch.chdir(tmp_path)  # no --out: a run folder would appear under runs/
    code, _, err = cli(capsys, "track", "--ckpt", tiny_ckpt, "--source", visdrone)
    user_error(code, err, f"{visdrone / 'annotations' / 'extra.txt'}: sequence extra: images")
    nothing_left(tmp_path, "runs")
