"""Result files: reading (formats, tolerated quirks, file:line errors) and atomic writing."""

from __future__ import annotations

import numpy as np
import pytest

from stcmot.errors import DataError, StcmotError
from stcmot.eval.results import Results, check_no_duplicates, read_results, write_results


def put(tmp_path, text: str, name: str = "seq.txt"):
    path = tmp_path / name
    path.write_bytes(text.encode())
    return path


def test_visdrone_round_trip(tmp_path):
    path = tmp_path / "out" / "seq.txt"
    boxes = np.array([[1.5, 2.25, 30, 40.125], [-3, 0, 10, 10]])
    write_results(path, [1, 2], [7, 8], boxes, [0.9, 0.12345], [4, 1], "visdrone")
    assert path.read_text().splitlines() == [
        "1,7,1.5,2.25,30,40.125,0.9,4,-1,-1",
        "2,8,-3,0,10,10,0.1235,1,-1,-1",
    ]
    res = read_results(path, "visdrone")
    np.testing.assert_array_equal(res.frame, [1, 2])
    np.testing.assert_array_equal(res.track_id, [7, 8])
    np.testing.assert_allclose(res.boxes, boxes)
    np.testing.assert_array_equal(res.category, [4, 1])
    np.testing.assert_array_equal(res.lines, [1, 2])
    assert [p.name for p in path.parent.iterdir()] == ["seq.txt"]  # no temp file left


def test_mot_round_trip_and_defaults(tmp_path):
    path = tmp_path / "seq.txt"
    write_results(path, [3], [1], [[0, 0, 5, 5]], format="mot")
    assert path.read_text() == "3,1,0,0,5,5,1,-1,-1,-1\n"
    res = read_results(path, "mot")
    assert res.category.tolist() == [-1] and res.score.tolist() == [1.0]


def test_write_empty_file(tmp_path):
    path = tmp_path / "seq.txt"
    write_results(path, [], [], np.zeros((0, 4)), classes=[], format="visdrone")
    assert path.read_text() == ""
    assert len(read_results(path)) == 0


def test_write_rejects_bad_input(tmp_path):
    with pytest.raises(StcmotError, match="need classes"):
        write_results(tmp_path / "a.txt", [1], [1], [[0, 0, 1, 1]], format="visdrone")
    with pytest.raises(StcmotError, match="rows"):
        write_results(tmp_path / "a.txt", [1, 2], [1], [[0, 0, 1, 1]] * 2, format="mot")
    with pytest.raises(StcmotError, match=">= 1"):
        write_results(tmp_path / "a.txt", [0], [1], [[0, 0, 1, 1]], format="mot")
    with pytest.raises(StcmotError, match="unknown result format"):
        write_results(tmp_path / "a.txt", [1], [1], [[0, 0, 1, 1]], format="kitti")
    assert not (tmp_path / "a.txt").exists()


def test_tolerated_quirks(tmp_path):
    # STCMOT writes blanks after commas; CRLF, blank lines, trailing commas, a BOM, float ids.
    text = "\ufeff1,3,10,20,30,40,0.9, 4,-1, -1\r\n\r\n2,3.0,11,21,30,40,0.8, 4,-1,-1,\r\n"
    res = read_results(put(tmp_path, text), "visdrone")
    assert res.frame.tolist() == [1, 2]
    assert res.track_id.tolist() == [3, 3]
    assert res.category.tolist() == [4, 4]
    assert res.lines.tolist() == [1, 3]


def test_six_column_mot_file(tmp_path):
    res = read_results(put(tmp_path, "1,1,0,0,10,10\n"), "mot")
    assert res.boxes.tolist() == [[0, 0, 10, 10]]


def test_junk_frames_are_dropped_with_a_warning(tmp_path):
    text = "0,1,0,0,1,1,1,4,-1,-1\n1.5,1,0,0,1,1,1,4,-1,-1\n2,1,0,0,1,1,1,4,-1,-1\n"
    seen = []
    res = read_results(put(tmp_path, text), on_warning=seen.append)
    assert res.frame.tolist() == [2] and res.lines.tolist() == [3]
    assert len(seen) == 1 and "seq.txt:1: 2 row(s)" in seen[0]
    with pytest.warns(UserWarning, match="not a whole number"):
        read_results(put(tmp_path, text))


@pytest.mark.parametrize(
    ("text", "fmt", "where"),
    [
        ("1,1,0,0,1,1,1,4\n1,2,0,x,1,1,1,4\n", "visdrone", r"seq\.txt:2: top: not a number"),
        ("1,1,0,0,1,1,1\n", "visdrone", r"seq\.txt:1: category: too few columns"),
        ("1,1,0,0,1\n", "mot", r"seq\.txt:1: height: too few columns"),
        ("1,1,0,0,1,1,1,4\n1,2,nan,0,1,1,1,4\n", "visdrone", r"seq\.txt:2: left: not a finite"),
        ("1,1,0,0,inf,1,1,4\n", "visdrone", r"seq\.txt:1: width: not a finite"),
        ("1,1,0,0,1,-2,1,4\n", "visdrone", r"seq\.txt:1: height: height must be >= 0"),
        ("1,1.5,0,0,1,1,1,4\n", "visdrone", r"seq\.txt:1: id: track id is not an integer"),
        ("1,1,0,0,1,1,1,-1,-1,-1\n", "visdrone", r"seq\.txt:1: category: unknown VisDrone"),
        ("1,1,0,0,1,1,1,12\n", "visdrone", r"seq\.txt:1: category: unknown VisDrone"),
        ("1,1,0,0,1,1,1,4\n1,1,0,0,1,1,1,4,0\n", "visdrone", r"seq\.txt:2: .*columns"),
    ],
)
def test_malformed_lines_name_file_and_line(tmp_path, text, fmt, where):
    with pytest.raises(DataError, match=where):
        read_results(put(tmp_path, text), fmt)


def test_missing_file_and_unknown_format(tmp_path):
    with pytest.raises(DataError, match="result file not found"):
        read_results(tmp_path / "nope.txt")
    with pytest.raises(StcmotError, match="unknown result format"):
        read_results(put(tmp_path, ""), "csv")


def test_duplicates_name_both_lines(tmp_path):
    text = "1,1,0,0,1,1,1,4\n1,2,0,0,1,1,1,4\n1,1,5,5,1,1,1,4\n1,1,5,5,1,1,1,1\n"
    res = read_results(put(tmp_path, text))
    with pytest.raises(
        DataError, match=r"seq\.txt:3: id: duplicate box for frame 1, id 1 .*line 1"
    ):
        check_no_duplicates(res)
    with pytest.raises(DataError, match=r"seq\.txt:3: .*category 4"):
        check_no_duplicates(res, by_category=True)
    check_no_duplicates(res.take([0, 1, 3]), by_category=True)  # same id, other class: fine


def test_large_file_reads_fast_enough(tmp_path):
    n = 200_000
    rng = np.random.default_rng(0)
    frames = np.repeat(np.arange(1, n // 100 + 1), 100)
    boxes = rng.uniform(0, 500, (n, 4))
    path = tmp_path / "big.txt"
    write_results(path, frames, np.tile(np.arange(100), n // 100), boxes, format="mot")
    res = read_results(path, "mot")
    assert len(res) == n
    np.testing.assert_allclose(res.boxes, boxes, atol=5e-4)
    assert isinstance(res, Results)
