"""The scheduler's job queue (pure)."""

import pytest

from agv_graph_control.grammar.jobs import JobError, JobQueue, parse_job
from agv_graph_control.grammar.words import WordError


@pytest.mark.parametrize("text, word, reps", [
    ("(x1)(y1)", "(x1)(y1)", 1),
    ("(x1)(y1)*3", "(x1)(y1)", 3),
    ("4*(x1y2)(x2y1)", "(x1y2)(x2y1)", 4),
    ("x1 y1 x2", "(x1)(y1)(x2)", 1),  # 'x2' is a letter, not a count
    ('{"word": "x1, y1", "repetitions": 2}', "(x1)(y1)", 2),
])
def test_parse_job(text, word, reps):
    w, n = parse_job(text)
    assert w.text == word and n == reps


@pytest.mark.parametrize("text, err, words", [
    ("", JobError, "empty job"),
    ("(x1)(y1)*0", JobError, "between 1"),
    ("a*(x1)", JobError, "WORD*N"),
    ('{"repetitions": 2}', JobError, '"word"'),
    ('{"word": "(x1)", "repetitions": 1.5}', JobError, "whole number"),
    ("{not json", JobError, "not valid JSON"),
    # not monotone is fine now (through the fins); a double dock twice is not realizable
    ("(x1y2)(y1)(x1y2)(x3)", WordError, "not realizable"),
    ("(x9)", WordError, "docking stations v1, v2, v3 only"),
])
def test_parse_job_refusals(text, err, words):
    with pytest.raises(err, match=words.replace("*", r"\*").replace("(", r"\(")):
        parse_job(text)


def test_counting_ignores_transients_and_counts_any_phase():
    q = JobQueue()
    q.submit("(x1)(x3)(x2)*2")
    assert q.on_event("(x3)") == [] and q.on_event("(x2)") == []       # phase before the first letter
    assert q.on_event("(x1)") == [] and q.on_event("(y1)") == []       # transient resets the spelling
    assert [q.on_event(s) for s in ("(x1)", "(x3)", "(x2)")] == [[], [], ["repetition"]]
    assert q.on_event("(x1)") == [] and q.on_event("(x3)") == []
    assert q.on_event("(x2)") == ["repetition", "job_done"]
    assert q.idle and q.goal.text == "(x1)(x3)(x2)"  # the last word stays the goal
    assert q.on_event("(x1)") == []


def test_queue_advances_and_keeps_pending_jobs_on_refusal():
    q = JobQueue(default_repetitions=1)
    q.submit("(x1)(y1)")
    q.submit("(x1y2)(x2y1)*2")
    with pytest.raises(WordError):
        q.submit("(x1y2)(y1)(x1y2)(x3)")  # a double dock twice: not realizable
    assert q.refused == 1 and len(q.pending) == 1
    assert q.on_event(0) == [] and q.on_event(6) == ["repetition", "job_done", "next_job"]
    assert q.goal.text == "(x1y2)(x2y1)"
    st = q.status()
    assert st["finished"][0]["done"] == 1 and st["current"]["repetitions"] == 2 and not st["idle"]


def test_submit_after_idle_starts_at_once():
    q = JobQueue()
    q.submit("(x1)(y1)")
    q.on_event("(x1)"), q.on_event("(y1)")
    assert q.idle
    q.submit("(x2)(y2)")
    assert q.goal.text == "(x2)(y2)" and not q.idle


def test_a_word_through_the_fins_is_a_job():
    job = parse_job("(x1)(y2)(y1)(x3)*2")
    assert job[0].letters == (0, 2, 6, 4) and job[0].orientation == 0 and job[1] == 2
