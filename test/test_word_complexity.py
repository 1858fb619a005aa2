"""Per-word work is bounded: the longest monotone subsequence is polynomial, long inputs are refused.

The reference below is the exhaustive search the package used before (exponential: 22 letters
took 7 s); the dynamic program must give the same positions on every small word.
"""

from __future__ import annotations

import itertools
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agv_graph_control.cli.word import analyze
from agv_graph_control.grammar.jobs import (MAX_JOBS_PER_MESSAGE, MAX_MESSAGE_CHARS, MAX_PENDING, JobError,
                                            JobQueue, parse_job, split_jobs)
from agv_graph_control.grammar.words import (MAX_LETTERS, MAX_WORD_CHARS, MIN_LETTERS, WordError,
                                             _longest_monotone_subsequence, check_monotone, is_monotone,
                                             parse_word)


def _exhaustive(letters):
    """The old search: the first largest combination of positions whose letters are monotone."""
    n = len(letters)
    for size in range(n, 0, -1):
        for keep in itertools.combinations(range(n), size):
            if size < MIN_LETTERS or is_monotone(tuple(letters[i] for i in keep)):
                return keep
    return ()


@settings(max_examples=400, deadline=None)
@given(st.lists(st.integers(0, 11), max_size=10))
def test_dynamic_program_equals_the_exhaustive_search(letters):
    assert _longest_monotone_subsequence(letters) == _exhaustive(tuple(letters))


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(0, 3), max_size=11))
def test_dynamic_program_equals_the_exhaustive_search_on_few_symbols(letters):
    # few distinct symbols: many repeats and ties between equally long subsequences
    assert _longest_monotone_subsequence(letters) == _exhaustive(tuple(letters))


@settings(max_examples=100, deadline=None)
@given(st.lists(st.integers(0, 11), min_size=1, max_size=MAX_LETTERS))
def test_result_is_monotone_and_increasing_for_long_words(letters):
    keep = _longest_monotone_subsequence(letters)
    assert list(keep) == sorted(set(keep)) and 1 <= len(keep) <= 12
    sub = tuple(letters[i] for i in keep)
    assert len(sub) < MIN_LETTERS or is_monotone(sub)


def test_longest_subsequence_of_a_repeated_circle_is_the_circle():
    assert _longest_monotone_subsequence(tuple(range(12)) * 4) == tuple(range(12))
    assert _longest_monotone_subsequence(tuple(range(11, -1, -1)) * 4) == tuple(range(12))


@pytest.mark.parametrize("word", ["(x1)" * 26, "(x1)(y2)(x3)(x2y1)(y1)" * 9, "(x1)(x3)(y2)(y1)" * 12])
def test_analyze_of_a_long_word_is_fast(word):
    # the exhaustive search took 40 s on 26 letters; the bound is generous for a busy machine
    t = time.monotonic()
    out, code = analyze(word)
    assert time.monotonic() - t < 5.0
    # a non-monotone word is refused (exit 2) unless the fins realize it (exit 0, issue 14)
    assert out["parsed"] and not out["monotone"] and code == (0 if out["realizable"] else 2)


def test_a_word_longer_than_the_bounds_is_refused_with_the_reason():
    with pytest.raises(WordError, match=f"at most {MAX_WORD_CHARS} characters"):
        parse_word("(x1)" * 10_000)
    with pytest.raises(WordError, match=f"at most {MAX_LETTERS} are read"):
        parse_word("x1 " * (MAX_LETTERS + 1))
    with pytest.raises(WordError, match=f"at most {MAX_LETTERS} letters"):
        parse_word([0] * (MAX_LETTERS + 1))
    assert len(parse_word("x1 " * MAX_LETTERS)) == MAX_LETTERS
    assert check_monotone(parse_word("x1 y2 " * (MAX_LETTERS // 2))).monotone is False


def test_a_job_or_message_beyond_the_bounds_is_refused():
    with pytest.raises(JobError, match="at most"):
        parse_job("(x1)" * 10_000)
    with pytest.raises(JobError, match=f"at most {MAX_MESSAGE_CHARS} characters per message"):
        split_jobs("(x1)" * 10_000)
    with pytest.raises(JobError, match=f"at most {MAX_JOBS_PER_MESSAGE} jobs per message"):
        split_jobs(";".join(["(x1)(y1)"] * (MAX_JOBS_PER_MESSAGE + 1)))
    assert split_jobs("(x1)(y1); (x2)(y2)*2\n") == ["(x1)(y1)", "(x2)(y2)*2"]
    assert split_jobs("  ") == [""]


def test_a_full_queue_refuses_new_jobs_and_keeps_the_queued_ones():
    q = JobQueue()
    for _ in range(MAX_PENDING + 1):
        q.submit("(x1)(y1)")
    with pytest.raises(JobError, match="already waiting"):
        q.submit("(x2)(y2)")
    assert len(q.pending) == MAX_PENDING and q.refused == 1
