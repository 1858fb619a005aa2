"""Words whose W_d-optimal winding is +-1 (and ties, where the controller uses winding 1)."""

import pytest

from test_pattern_words import check_word

WORDS = [
    pytest.param("(x1y2)(x2y1)", 1, 50.0, marks=pytest.mark.extended),      # tie
    ("(x1)(y2)(y1)(x2)", 1, 55.0),                    # tie, length 4
    pytest.param("(x1y2)(x3y1)(x2y3)", 1, 60.0, marks=pytest.mark.extended),
    pytest.param("(x1)(x3y2)(y1)(x2y3)", 1, 60.0, marks=pytest.mark.extended),
    ("(x1y2)(x3)(x2y1)(y3)(x1y3)", 1, 70.0),
    pytest.param("(x1)(y2)(x3)(y1)(x2)(y3)", 1, 60.0, marks=pytest.mark.extended),
]


@pytest.mark.slow
@pytest.mark.parametrize("word, winding, duration", WORDS)
def test_winding_one_words(word, winding, duration):
    check_word(word, winding, duration)


@pytest.mark.slow
@pytest.mark.parametrize("word, winding, duration", [
    ("(x1y2)(x3y1)(x2y3)", 0, 70.0),                  # winding 0 forced: W_d = 12 - G = 8
    ("(x1)(x1y2)", 1, 45.0),                          # winding 1 forced: W_d = 6
])
def test_forced_winding(word, winding, duration):
    check_word(word, winding, duration, starts=2, forced=True)
