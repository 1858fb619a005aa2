"""Supremal gaps, W_d and the W_d-optimal winding against every table of MATH.md section 7."""

import itertools

import pytest

from agv_graph_control.grammar.gap_angles import analyze_gaps, centre_gaps, supremal_gaps, zone_ends
from agv_graph_control.grammar.words import parse_word


@pytest.mark.parametrize("word, G, wd1, wd0, winding", [
    ("(x1)(x1y2)", 12, 6, 0, "0"),
    ("(x1)(x3y2)", 10, 6, 2, "0"),
    ("(x1)(y2)(x3)", 10, 6, 2, "0"),
    ("(x1)(y1)", 8, 6, 4, "0"),
    ("(x1y2)(x2y1)", 6, 6, 6, "tie"),
    ("(x1)(x3)(x2)", 6, 6, 6, "tie"),
    ("(x1)(y2)(y1)(x2)", 6, 6, 6, "tie"),
    ("(x1y2)(x3y1)(x2y3)", 4, 6, 8, "1"),
    ("(x1)(x3y2)(y1)(x2y3)", 4, 6, 8, "1"),
    ("(x1)(y2)(x3)(y1)(x2)(y3)", 4, 6, 8, "1"),
    ("(x1y2)(x3y2)(x3y1)(x2y1)(x2y3)(x1y3)", 2, 6, 10, "1"),   # all six corners
])
def test_math_md_examples(word, G, wd1, wd0, winding):
    g = analyze_gaps(parse_word(word))
    assert g.largest == G
    assert (g.wd_winding1, g.wd_winding0) == (wd1, wd0)
    if winding == "tie":
        assert g.tie and g.winding == 1
    else:
        assert not g.tie and g.winding == int(winding)


@pytest.mark.parametrize("word, centre, wd0", [
    ("(x1)(y1)", (6, 6), 4),
    ("(x1)(x1y2)(y1)", (1, 5, 6), 4),
    ("(x1)(y2)(x2)", (2, 6, 4), 4),
])
def test_e13_centre_gaps_mispredict(word, centre, wd0):
    letters = parse_word(word)
    assert centre_gaps(letters) == centre
    assert max(centre) <= 6                 # the paper's rule would pick winding +-1
    g = analyze_gaps(letters)
    assert g.wd_winding0 == wd0 < g.wd_winding1 and g.winding == 0


def test_counts_by_length_over_all_2497_support_sets():
    table = {2: (66, 63, 3, 0), 3: (220, 150, 68, 2), 4: (495, 180, 273, 42),
             5: (792, 120, 462, 210), 6: (924, 42, 411, 471)}
    total = 0
    mispredicted = 0
    for n, (sets, w0, tie, w1) in table.items():
        counts = [0, 0, 0]
        subsets = list(itertools.combinations(range(12), n))
        assert len(subsets) == sets
        for letters in subsets:
            g = analyze_gaps(letters)
            counts[0 if g.wd_winding0 < 6 else 1 if g.tie else 2] += 1
            if g.wd_winding0 < 6 and max(centre_gaps(letters)) <= 6:
                mispredicted += 1
        assert tuple(counts) == (w0, tie, w1), n
        total += sets
    assert total == 2497
    assert mispredicted == 183


def test_clockwise_word_has_the_gaps_of_its_time_reverse():
    ccw = parse_word("(x1)(y2)(x3y2)")
    cw = ccw[::-1]
    g_ccw = analyze_gaps(ccw)
    g_cw = analyze_gaps(cw)
    assert g_cw.orientation == -1
    assert sorted(g_cw.gaps) == sorted(g_ccw.gaps)
    assert (g_cw.wd_winding0, g_cw.winding) == (g_ccw.wd_winding0, g_ccw.winding)
    assert g_cw.signed_winding == -g_ccw.signed_winding or g_ccw.winding == 0


def test_zones_and_gap_range():
    assert zone_ends(1) == (1, 1) and zone_ends(0) == (-1, 1) and zone_ends(6) == (5, 7)
    for letters in itertools.permutations(range(12), 3):
        o = 1 if analyze_gaps(letters).orientation > 0 else -1
        for g in supremal_gaps(letters, o):
            assert 0 < g <= 12 and g % 2 == 0
