"""Grid-coordinate reader: JSON rows, JSON objects, CSV with a header, and what it refuses."""

from __future__ import annotations

import pytest

from app.formats.errors import FormatError
from app.formats.geometry import read_coordinates


@pytest.mark.parametrize("raw", [
    b"[[7, 0.0, 1.5, 0.25], [3, 1, 2, 3]]",
    b'{"7": [0.0, 1.5, 0.25], "3": [1, 2, 3]}',
    b"grid,x,y,z\n7,0.0,1.5,0.25\n3;1;2;3\n",
])
def test_forms_read_the_same(raw):
    ids, xyz = read_coordinates(raw, max_rows=10)
    assert ids.tolist() == [7, 3]
    assert xyz.tolist() == [[0.0, 1.5, 0.25], [1.0, 2.0, 3.0]]


@pytest.mark.parametrize("raw, field, match", [
    (b"", "coordinates", "empty"),
    (b"\xff\xfe", "coordinates", "UTF-8"),
    (b"[[1, 0, 0]]", "coordinates[0]", "grid, x, y, z"),
    (b"[[1.5, 0, 0, 0]]", "coordinates[0]", "integer"),
    (b'[["a", 0, 0, 0]]', "coordinates[0]", "numbers"),
    (b"[[1, 0, Infinity, 0]]", "coordinates[0]", "finite"),
    (b"[[1, 0, 0, 0], [1, 1, 0, 0]]", "coordinates", "twice"),
    (b"[1, 2", "coordinates", "JSON"),
    (b"[[1, 0, 0, 0], [2, 0, 0, 0], [3, 0, 0, 0]]", "coordinates", "limit of 2"),
])
def test_bad_coordinates_name_the_row(raw, field, match):
    with pytest.raises(FormatError, match=match) as err:
        read_coordinates(raw, max_rows=2)
    assert err.value.field == field
