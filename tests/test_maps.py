"""ASCII maps, reachability and the committed seed-002 map."""

import numpy as np
import pytest

from jaxqnav.envs.maps import STATIC_20X20, parse_ascii_map, reachable, reachable_cells


def test_parse_ascii_map():
    m = parse_ascii_map("\n  .#.\n  ##.\n")
    assert m.dtype == bool and m.shape == (2, 3)
    assert m.tolist() == [[False, True, False], [True, True, False]]


@pytest.mark.parametrize("text, message", [("", "empty"), (".#\n...", "different lengths")])
def test_parse_ascii_map_errors(text, message):
    with pytest.raises(ValueError, match=message):
        parse_ascii_map(text)


def test_reachability_4_vs_8():
    # a diagonal wall: passable diagonally, not orthogonally
    m = parse_ascii_map("""
    .#
    #.
    """)
    assert not reachable(m, (0, 0), (1, 1), 4)
    assert reachable(m, (0, 0), (1, 1), 8)
    assert reachable_cells(m, (0, 0), 4).sum() == 1


def test_static_map_is_20x20_and_start_goal_free():
    m = parse_ascii_map(STATIC_20X20)
    assert m.shape == (20, 20)
    assert not m[0, 1] and not m[18, 19]
    assert reachable(m, (0, 1), (18, 19), 8) and reachable(m, (0, 1), (18, 19), 4)
    # the walls force detours: the straight diagonal is blocked
    assert any(m[i, i + 1] for i in range(19))


# ------------------------------------------------------------------ text maps
from jaxqnav.envs.maps import TextMap, from_text, read_map, to_text  # noqa: E402

FLOOR = """
    S..#....
    .#.#.o..
    .#...#.G
"""


def test_from_text_reads_every_character():
    m = from_text(FLOOR)
    assert isinstance(m, TextMap) and m.shape == (3, 8)
    assert m.start == (0, 0) and m.goal == (2, 7) and m.obstacles == ((1, 5),)
    assert [tuple(x) for x in np.argwhere(m.obstacle_map)] == [(0, 3), (1, 1), (1, 3), (2, 1), (2, 5)]


def test_to_text_round_trips():
    m = from_text(FLOOR)
    text = to_text(m)
    assert text == "S..#....\n.#.#.o..\n.#...#.G\n"
    again = from_text(text)
    assert again.start == m.start and again.goal == m.goal and again.obstacles == m.obstacles
    np.testing.assert_array_equal(again.obstacle_map, m.obstacle_map)
    # a plain wall array with cells marked
    assert to_text(np.eye(2, dtype=bool), start=(0, 1), goal=(1, 0)) == "#S\nG#\n"


@pytest.mark.parametrize("text, message", [
    ("S..\n.G", r"map: row 1 has 2 columns but row 0 has 3 .*row 1, col 2"),
    ("S.x\n..G", r"map: unknown character 'x' at row 0, col 2"),
    ("...\n..G", r"map: no start cell 'S'"),
    ("S..\n...", r"map: no goal cell 'G'"),
    ("S.S\n..G", r"map: 2 start cells 'S' \(row 0, col 0, row 0, col 2\)"),
    ("SGG\n...", r"map: 2 goal cells 'G' \(row 0, col 1, row 0, col 2\)"),
    ("", r"map: the text map is empty"),
    ("S.\n\n.G", r"map: blank line inside the map"),
    ("SG", r"map: a grid needs at least 2 rows"),
])
def test_bad_text_maps_name_row_and_column(text, message):
    with pytest.raises(ValueError, match=message) as err:
        from_text(text)
    assert "\n" not in str(err.value)


def test_to_text_refuses_marks_on_walls_or_off_the_map():
    with pytest.raises(ValueError, match=r"start 'S' at row 0, col 0 falls on '#'"):
        to_text(np.eye(2, dtype=bool), start=(0, 0))
    with pytest.raises(ValueError, match=r"goal 'G' at row 5, col 0 is off the 2 x 2 map"):
        to_text(np.zeros((2, 2), bool), goal=(5, 0))


def test_read_map_takes_a_file_or_text(tmp_path):
    path = tmp_path / "floor.txt"
    path.write_text(FLOOR)
    assert read_map(str(path)).goal == (2, 7) and read_map(path).goal == (2, 7)
    assert read_map("S.\n.G").goal == (1, 1)
    with pytest.raises(ValueError, match="no such file 'nope.txt'"):
        read_map("nope.txt")
    path.write_text("S.\n.Q\n")
    with pytest.raises(ValueError, match=r"floor.txt: map: unknown character 'Q' at row 1, col 1"):
        read_map(str(path))
