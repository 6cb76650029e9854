"""Bulk table parsing and the vectorized validation rules (stcmot/data/io.py, tables)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from stcmot.data.io import (
    check_allowed,
    check_boxes,
    check_frame_range,
    check_unique,
    read_table,
    select_sequences,
)
from stcmot.data.sequence import to_annotations
from stcmot.errors import DataError

COLS = ("frame", "id", "left", "top", "width", "height", "score")
EXPECTED = np.array(
    [[1, 2, 10, 20, 30, 40, 1], [2, 2, 11.5, 21, 30, 40, 0], [2, 5, 0, 0, 8, 9, 1]], np.float64
)


def write(tmp_path, content: bytes | str, name: str = "a.txt"):
    path = tmp_path / name
    path.write_bytes(content.encode() if isinstance(content, str) else content)
    return path


def test_comma_file_values_columns_and_lines(tmp_path):
    path = write(tmp_path, "1,2,10,20,30,40,1\n2,2,11.5,21,30,40,0\n2,5,0,0,8,9,1\n")
    table = read_table(path, COLS)
    np.testing.assert_array_equal(table.values, EXPECTED)
    assert table.lines.tolist() == [1, 2, 3]
    assert table.columns == COLS
    np.testing.assert_array_equal(table.col("left"), [10, 11.5, 0])


@pytest.mark.parametrize(
    ("content", "lines"),
    [
        (b"1,2,10,20,30,40,1\r\n2,2,11.5,21,30,40,0\r\n2,5,0,0,8,9,1\r\n", [1, 2, 3]),
        (b"\xef\xbb\xbf1,2,10,20,30,40,1\n2,2,11.5,21,30,40,0\n2,5,0,0,8,9,1", [1, 2, 3]),
        (b"1, 2, 10, 20, 30, 40, 1\n2 ,2,\t11.5,21,30,40,0\n  2,5,0,0,8,9,1  \n", [1, 2, 3]),
        (b"1,2,10,20,30,40,1,\n2,2,11.5,21,30,40,0,\n2,5,0,0,8,9,1, ,\n", [1, 2, 3]),
        (b"\n1,2,10,20,30,40,1\n\n  \t\n2,2,11.5,21,30,40,0\n2,5,0,0,8,9,1\n\n\n", [2, 5, 6]),
        (b"1 2 10 20 30 40 1\n2\t2 11.5 21 30 40 0\n\n 2 5 0 0 8 9 1 \n", [1, 2, 4]),
        (b"1,2,10,20,30,40,1\r2,2,11.5,21,30,40,0\r\r2,5,0,0,8,9,1\r", [1, 2, 4]),
        (
            b"\xef\xbb\xbf1, 2,10,20,30,40,1,\r\n\r\n2,2,11.5,21,30,40,0\r\n2,5,0,0,8,9,1\r\n",
            [1, 3, 4],
        ),
    ],
    ids=["crlf", "bom", "blanks", "trailing-commas", "blank-lines", "whitespace", "cr", "all"],
)
def test_tolerated_variants_parse_the_same(tmp_path, content, lines):
    table = read_table(write(tmp_path, content), COLS)
    np.testing.assert_array_equal(table.values, EXPECTED)
    assert table.lines.tolist() == lines


@pytest.mark.parametrize("content", [b"", b"\n\n", b" \r\n\t\n", b"\xef\xbb\xbf"])
def test_empty_file_is_an_empty_table(tmp_path, content):
    table = read_table(write(tmp_path, content), COLS)
    assert table.values.shape == (0, len(COLS))
    assert len(table) == 0 and table.lines.shape == (0,)


def test_extra_columns_are_kept_and_named(tmp_path):
    table = read_table(write(tmp_path, "1,2,3,4,5,6,7,8,9\n"), COLS)
    assert table.num_columns == 9
    assert table.columns[-2:] == ("column 8", "column 9")
    assert table.col("column 9").tolist() == [9.0]


@pytest.mark.parametrize(
    ("content", "line", "field", "fragment"),
    [
        ("1,2,10,20,30,40,1\n\n1,2,3\n", 3, "top", "too few columns: expected at least 7"),
        ("1,2,10,20,30,40,1\n1,x,10,20,30,40,1\n", 2, "id", "not a number: 'x'"),
        ("1,2,10,20,30,40,1\n1,2,10,,30,40,1\n", 2, "top", "empty field"),
        ("1,2,10,20,30,40,1\n1,2,10,20,30,40,0x1\n", 2, "score", "not a number"),
        ("1,2,10,20,30,40,1\n1,2,10,20,3_0,40,1\n", 2, "width", "not a number: '3_0'"),
        ("1,2,10,20,30,40,1\n2,2,10,20,30,40,1,5\n", 2, None, "8 columns, but line 1 has 7"),
        ("1,2,10,20,30,40,1\n2 2 10 20 30 40 1\n", 2, "frame", "values separated by blanks"),
        ("1,2,10,20 30,40,1,1\n", 1, "top", "values separated by blanks"),
        ("1,2,10,20,30,40,1\n,,,,,,,\n", 2, "frame", "empty field"),
        ("1 2 10 20 30 40\n", 1, "score", "too few columns"),
        ("1,2,10,20,30,40,1\n1,2,10,20,30,40,1é\n", 2, "score", "not a number"),
    ],
)
def test_malformed_lines_name_line_and_column(tmp_path, content, line, field, fragment):
    path = write(tmp_path, content)
    with pytest.raises(DataError) as info:
        read_table(path, COLS)
    err = info.value
    assert (err.file, err.line, err.field) == (str(path), line, field)
    assert fragment in err.message
    assert str(err).startswith(f"{path}:{line}: ")


def test_error_line_found_in_a_large_file(tmp_path):
    # 60k rows parse through the bulk path; one bad value deep inside is found exactly.
    rng = np.random.default_rng(0)
    n = 60_000
    rows = np.column_stack(
        [
            np.arange(n) // 20 + 1,
            np.arange(n) % 20,
            rng.integers(0, 1000, (n, 2)),
            rng.integers(1, 100, (n, 2)),
            np.ones(n, int),
        ]
    )
    text = "\n".join(",".join(map(str, r)) for r in rows.tolist()) + "\n"
    path = write(tmp_path, text)
    start = time.perf_counter()
    table = read_table(path, COLS)
    elapsed = time.perf_counter() - start
    np.testing.assert_array_equal(table.values, rows)
    assert table.lines[-1] == n
    assert elapsed < 2.0  # about 0.03 s here; the per-line scan would be ~10x slower
    lines = text.split("\n")
    lines[41_233] = lines[41_233].replace(",1", ",1.2.3", 1)
    with pytest.raises(DataError) as info:
        read_table(write(tmp_path, "\n".join(lines), "bad.txt"), COLS)
    assert info.value.line == 41_234


@pytest.mark.parametrize(
    ("row", "field", "fragment"),
    [
        ("2,2,10,20,30,40,nan", "score", "not a finite number"),
        ("2,2,10,20,inf,40,1", "width", "not a finite number"),
        ("2.5,2,10,20,30,40,1", "frame", "not an integer: 2.5"),
        ("2,2.25,10,20,30,40,1", "id", "not an integer: 2.25"),
        ("0,2,10,20,30,40,1", "frame", "frame numbers start at 1, got 0"),
        ("-3,2,10,20,30,40,1", "frame", "frame numbers start at 1, got -3"),
        ("2,2,10,20,0,40,1", "width", "width must be > 0, got 0"),
        ("2,2,10,20,30,-4,1", "height", "height must be > 0, got -4"),
    ],
)
def test_box_rules(tmp_path, row, field, fragment):
    path = write(tmp_path, f"1,1,10,20,30,40,1\n\n{row}\n3,1,10,20,30,40,1\n")
    table = read_table(path, COLS)
    with pytest.raises(DataError) as info:
        check_boxes(table)
    assert (info.value.line, info.value.field) == (3, field)
    assert fragment in info.value.message


def test_duplicate_frame_id_names_both_lines(tmp_path):
    path = write(
        tmp_path, "1,1,0,0,5,5,1\n1,2,0,0,5,5,1\n2,1,0,0,5,5,1\n1,2,9,9,5,5,1\n1,1,0,0,5,5,1\n"
    )
    table = read_table(path, COLS)
    with pytest.raises(DataError) as info:
        check_unique(table)
    # lines 4 and 5 both repeat an earlier row; the earliest repeat is reported
    assert (info.value.line, info.value.field) == (4, "id")
    assert "frame 1, id 2 (first on line 2)" in info.value.message


def test_duplicates_outside_the_mask_are_allowed(tmp_path):
    # VisDrone ignored regions: id 0, repeated within a frame
    path = write(tmp_path, "1,0,0,0,5,5,0\n1,0,9,9,5,5,0\n1,3,0,0,5,5,1\n2,3,0,0,5,5,1\n")
    table = read_table(path, COLS)
    check_unique(table, table.col("id") != 0)
    with pytest.raises(DataError):
        check_unique(table)


def test_unknown_category_and_frame_range(tmp_path):
    path = write(tmp_path, "1,1,0,0,5,5,3\n2,1,0,0,5,5,12\n9,2,0,0,5,5,1\n")
    table = read_table(path, COLS)
    with pytest.raises(DataError) as info:
        check_allowed(table, "score", range(12))
    assert (info.value.line, info.value.field) == (2, "score")
    assert "unknown category 12 (expected 0..11)" in info.value.message
    check_frame_range(table, 9, "seq")
    with pytest.raises(DataError) as info:
        check_frame_range(table, 8, "seq")
    assert info.value.line == 3
    assert "frame 9 is past the end of sequence seq (8 frames)" in info.value.message


def test_to_annotations_sorts_and_casts(tmp_path):
    path = write(tmp_path, "2,7,1.5,2,3,4,0.5\n1,9,0,0,1,1,1\n1,3,5,6,7,8,1\n")
    ann = to_annotations(read_table(path, COLS), score="score", category=4)
    assert ann.frame.tolist() == [1, 1, 2] and ann.frame.dtype == np.int32
    assert ann.track_id.tolist() == [3, 9, 7] and ann.track_id.dtype == np.int64
    np.testing.assert_array_equal(ann.boxes[2], np.float32([1.5, 2, 3, 4]))
    assert ann.score.tolist() == [1.0, 1.0, 0.5]
    assert ann.category.tolist() == [4, 4, 4] and ann.category.dtype == np.int16
    assert ann.truncation.tolist() == [-1, -1, -1] and ann.occlusion.tolist() == [-1, -1, -1]


def test_select_sequences():
    names = ["M0101", "M0201", "M0202"]
    assert select_sequences(names, None, root="r") == names
    assert select_sequences(names, ["M0202", "M0101", "M0202"], root="r") == ["M0101", "M0202"]
    with pytest.raises(DataError) as info:
        select_sequences(names, ["M0101x"], root="r")
    assert "unknown sequence 'M0101x'; did you mean M0101" in info.value.message
    assert info.value.field == "sequences"
