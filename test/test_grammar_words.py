"""Words of the docking grammar: parsing, canonical form, monotonicity, nearest monotone words."""

import itertools

import pytest

from agv_graph_control.grammar.symbols import SYMBOLS
from agv_graph_control.grammar.words import (WordError, canonical, check_monotone, format_word, is_monotone,
                                             nearest_monotone, orientation, parse_monotone, parse_word)


@pytest.mark.parametrize("text", ["(x1)(y2)(x3y2)", "x1 y2 x3y2", "x1,y2,x3y2", "(x1) (y2) (x3 y2)",
                                  "X1 Y2 (Y2X3)", " (x1),(y2);(x3, y2) "])
def test_spellings_parse_to_one_canonical_word(text):
    assert parse_word(text) == (0, 2, 3)
    assert canonical(text) == "(x1)(y2)(x3y2)"


def test_canonical_round_trip_of_every_symbol():
    assert parse_word("".join(SYMBOLS)) == tuple(range(12))
    for k, name in enumerate(SYMBOLS):
        assert parse_word(name + SYMBOLS[(k + 1) % 12]) == (k, (k + 1) % 12)
    assert format_word((11, 0)) == "(x1y3)(x1)"


@pytest.mark.parametrize("text, fragment", [
    ("(x1y1)", "cannot share a dock"),
    ("(x4)(y1)", "v1, v2, v3 only"),
    ("(x1)(z2)", "cannot read the letter"),
    ("(x1)(y2", "never closed"),
    ("x1)(y2)", "no matching '('"),
    ("(x1x2)(y1)", "names AGV x twice"),
    ("(x1)", "at least 2 letters"),
    ("", "at least 2 letters"),
])
def test_bad_words_say_what_is_wrong(text, fragment):
    with pytest.raises(WordError) as info:
        parse_word(text)
    assert fragment in str(info.value)


def test_pairs_and_triples_of_distinct_letters_are_monotone():
    for n in (2, 3):
        for letters in itertools.permutations(range(12), n):
            assert is_monotone(letters)


def test_monotone_means_cyclic_order_in_one_orientation():
    assert orientation((0, 2, 4, 6)) == 1
    assert orientation((4, 6, 0, 2)) == 1          # a rotation
    assert orientation((6, 4, 2, 0)) == -1         # clockwise
    assert orientation((0, 4, 2, 6)) == 0
    assert orientation((0, 2, 0)) == 0             # repeated letter
    assert orientation(tuple(range(12))) == 1


def test_monotone_count_over_all_four_letter_words():
    # a set of 4 distinct letters has 3! cyclic orders; exactly 2 of them (ccw and cw) are monotone
    words = list(itertools.permutations(range(12), 4))
    assert sum(is_monotone(w) for w in words) == len(words) // 3


def test_non_monotone_word_names_the_letter_out_of_order_and_offers_close_monotone_words():
    rep = check_monotone(parse_word("(x1)(y2)(y1)(x3)"))
    assert not rep.monotone and rep.orientation == 0
    assert rep.out_of_order == (SYMBOLS.index("(x3)"),)
    assert "(x3)" in rep.reason and "out of the cyclic order" in rep.reason
    assert rep.suggestions
    for s in rep.suggestions:
        assert is_monotone(parse_word(s))
    assert "(x1)(y2)(x3)(y1)" in rep.suggestions  # (x3) moved back between (y2) and (y1)


def test_suggestions_are_one_edit_away_and_distinct_as_cycles():
    word = parse_word("(x1)(x3)(y2)(y1)(x2)")
    cands = nearest_monotone(word)
    assert cands
    keys = set()
    for c in cands:
        assert is_monotone(c)
        assert len(c) in (len(word), len(word) - 1)
        assert set(c) <= set(word)
        keys.add(min(c[i:] + c[:i] for i in range(len(c))))
    assert len(keys) == len(cands)


def test_repeated_letter_is_reported():
    rep = check_monotone(parse_word("(x1)(x2)(x1)"))
    assert not rep.monotone
    assert "more than once" in rep.reason
    assert "(x1)(x2)" in rep.suggestions


def test_parse_monotone_refuses_with_the_grammar_message():
    with pytest.raises(WordError) as info:
        parse_monotone("x1 y2 y1 x3")
    err = info.value
    assert err.canonical == "(x1)(y2)(y1)(x3)"
    assert err.suggestions and "not monotone" in str(err)
    w = parse_monotone("(x3y2)(y2)(x1)")
    assert w.orientation == -1 and w.text == "(x3y2)(y2)(x1)"


def test_of_two_agvs_in_one_fin_near_its_dock_the_outer_one_is_docked():
    # docs/grammar.md: the (y1) zone takes in the fin's free edge; both within the tolerance
    # used to read as the non-symbol 'x1y1' and so as no docking at all.
    from agv_graph_control.grammar.symbols import docked_symbol, symbol_index

    got = docked_symbol([1, 1, 2, 1], [0.9991, 1.0, 1.0, 0.5], [1, 1, 2, 1], [1.0, 0.9995, 0.9993, 0.9])
    assert got.tolist() == [symbol_index("(y1)"), symbol_index("(x1)"), symbol_index("(x2)"), -1]
