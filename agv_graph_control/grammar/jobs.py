"""The grammar scheduler's job queue (pure Python; the ``scheduler`` node adapts it to topics).

A job is a realizable word (monotone, or through the fins) and a number of repetitions. The queue follows the
supervisor's docking events: a repetition is complete when the events have
spelled the whole word, in order, from its first letter (so a pattern entered
in any phase is counted from the first full spelling; transient symbols of a
word change reset the count of the current spelling, never the completed
repetitions). When a job has its repetitions the next one starts; when the
queue runs out the last word stays the goal (the AGVs keep cycling it) and the
queue reports itself idle.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

from agv_graph_control.grammar.realizability import parse_realizable
from agv_graph_control.grammar.symbols import SYMBOLS, symbol_index
from agv_graph_control.grammar.words import MAX_WORD_CHARS, Word, WordError

#: Largest number of repetitions a job may ask for.
MAX_REPETITIONS = 1_000_000
#: Most characters of one job: a word of MAX_WORD_CHARS with its count or JSON around it.
MAX_JOB_CHARS = MAX_WORD_CHARS + 100
#: Most characters of one message of jobs, and most jobs in it.
MAX_MESSAGE_CHARS = 16_384
MAX_JOBS_PER_MESSAGE = 64
#: Most jobs waiting in the queue (a full queue refuses new jobs until one finishes).
MAX_PENDING = 1000


class JobError(ValueError):
    """A job that cannot be queued; the message says what is wrong and what would be right."""


@dataclass
class Job:
    """A word to realize ``repetitions`` times.

    Attributes
    ----------
    id : int
        Sequence number in the queue (1, 2, ...).
    word : Word
        The parsed word (realizable: monotone, or through the fins).
    repetitions : int
        How many full spellings of the word complete the job.
    done : int
        Repetitions completed so far.
    """

    id: int
    word: Word
    repetitions: int
    done: int = 0
    progress: int = field(default=0, repr=False)  # letters of the current spelling seen

    def as_dict(self) -> dict:
        return {"id": self.id, "word": self.word.text, "repetitions": self.repetitions, "done": self.done,
                "letters_seen": self.progress}


def parse_job(text: str, default_repetitions: int = 1) -> tuple[Word, int]:
    """Parse a job: ``WORD``, ``WORD*N``, ``N*WORD``, or JSON ``{"word": ..., "repetitions": N}``.

    Raises
    ------
    WordError
        For a word that does not parse or is not realizable (with the grammar's message).
    JobError
        For a malformed job or a bad repetition count.
    """
    s = str(text).strip()
    if len(s) > MAX_JOB_CHARS:
        raise JobError(f"job of {len(s)} characters ({s[:24]!r}...): at most {MAX_JOB_CHARS} are "
                       "read; a job is one realizable word (a monotone one has at most 12 letters) and a count, e.g. "
                       "'(x1)(y1)*3'")
    if not s:
        raise JobError("empty job: send a realizable word such as '(x1)(y1)', optionally with a count "
                       "'(x1)(y1)*3' or JSON {\"word\": \"(x1)(y1)\", \"repetitions\": 3}")
    reps = default_repetitions
    if s.startswith("{"):
        try:
            obj = json.loads(s)
        except json.JSONDecodeError as exc:
            raise JobError(f"job {s!r} is not valid JSON ({exc.msg}); expected "
                           "{\"word\": \"(x1)(y1)\", \"repetitions\": 3}") from None
        if not isinstance(obj, dict) or "word" not in obj:
            raise JobError(f"job {s!r}: a JSON job needs a \"word\" key, e.g. {{\"word\": \"(x1)(y1)\"}}")
        word_text = obj["word"]
        reps = obj.get("repetitions", default_repetitions)
        if isinstance(reps, bool) or not isinstance(reps, int):
            raise JobError(f"job {s!r}: \"repetitions\" must be a whole number, got {reps!r}")
    else:
        word_text = s
        # "x" cannot mark a count: "x1 y1 x2" is the word (x1)(y1)(x2).
        head, star, tail = s.rpartition("*")
        if star and tail.strip().isdigit():
            word_text, reps = head.strip(), int(tail.strip())
        elif star:
            head, _, tail = s.partition("*")
            if not head.strip().isdigit():
                raise JobError(f"job {s!r}: write the count as WORD*N or N*WORD, e.g. '(x1)(y1)*3'")
            word_text, reps = tail.strip(), int(head.strip())
    if not 1 <= reps <= MAX_REPETITIONS:
        raise JobError(f"job {s!r}: repetitions must be between 1 and {MAX_REPETITIONS}, got {reps}")
    return parse_realizable(word_text), reps


def split_jobs(text: str) -> list[str]:
    """The jobs of one message: separated by ';' or new lines (an empty message is one empty job).

    Raises
    ------
    JobError
        If the message is longer than ``MAX_MESSAGE_CHARS`` or holds more than
        ``MAX_JOBS_PER_MESSAGE`` jobs: nothing of it is queued.
    """
    text = str(text)
    if len(text) > MAX_MESSAGE_CHARS:
        raise JobError(f"message of {len(text)} characters ({text[:24]!r}...) refused: at most "
                       f"{MAX_MESSAGE_CHARS} characters per message; a job is one realizable word (a "
                       "monotone one has at most 12 letters) and a count, e.g. '(x1)(y1)*3'")
    jobs = [t.strip() for t in text.replace(";", "\n").splitlines() if t.strip()]
    if len(jobs) > MAX_JOBS_PER_MESSAGE:
        raise JobError(f"message of {len(jobs)} jobs refused: at most {MAX_JOBS_PER_MESSAGE} jobs per "
                       "message; send the rest in further messages")
    return jobs or [""]


class JobQueue:
    """Queue of jobs driven by docking events.

    Parameters
    ----------
    default_repetitions : int
        Repetitions of a job submitted without a count.
    """

    def __init__(self, default_repetitions: int = 1):
        if not 1 <= default_repetitions <= MAX_REPETITIONS:
            raise JobError(f"default_repetitions must be between 1 and {MAX_REPETITIONS}")
        self.default_repetitions = default_repetitions
        self.pending: list[Job] = []
        self.current: Job | None = None
        self.finished: list[Job] = []
        self.refused = 0
        self._next_id = 1
        self._last_symbol = -1

    def submit(self, text: str) -> Job:
        """Queue a job; start it at once if nothing is running. Raises WordError or JobError."""
        try:
            word, reps = parse_job(text, self.default_repetitions)
        except (WordError, JobError):
            self.refused += 1
            raise
        if len(self.pending) >= MAX_PENDING:
            self.refused += 1
            raise JobError(f"job {str(text).strip()!r} refused: {MAX_PENDING} jobs are already waiting; "
                           "send it again when one has finished")
        job = Job(self._next_id, word, reps)
        self._next_id += 1
        if self.current is None or self.idle:
            if self.current is not None:
                self.finished.append(self.current)
            self.current = job
        else:
            self.pending.append(job)
        return job

    @property
    def idle(self) -> bool:
        """True when the current job is complete and nothing is pending (its word stays the goal)."""
        return self.current is not None and self.current.done >= self.current.repetitions and not self.pending

    @property
    def goal(self) -> Word | None:
        """The word the AGVs should realize now."""
        return None if self.current is None else self.current.word

    def on_event(self, symbol: str | int) -> list[str]:
        """Follow one docking event (symbol name or index); return what changed.

        Returns
        -------
        list of str
            ``"repetition"`` when a repetition completed, ``"job_done"`` when the
            current job completed, ``"next_job"`` when the goal changed.
        """
        if isinstance(symbol, str):
            k = symbol_index(symbol)
        elif isinstance(symbol, int) and not isinstance(symbol, bool):
            k = symbol
        else:
            raise ValueError(f"docking symbol {symbol!r}: give a symbol's name, e.g. '(x1y2)', or its index 0..11")
        if not 0 <= k < len(SYMBOLS):
            raise ValueError(f"symbol index {k} out of range 0..11")
        job = self.current
        repeated = k == self._last_symbol
        self._last_symbol = k
        if job is None or job.done >= job.repetitions or repeated:
            # a repeated symbol is the same docking state (an AGV backed out and came back)
            return []
        letters = job.word.letters
        changes = []
        if k == letters[job.progress]:
            job.progress += 1
        else:
            job.progress = 1 if k == letters[0] else 0
        if job.progress == len(letters):
            job.progress = 0
            job.done += 1
            changes.append("repetition")
            if job.done >= job.repetitions:
                changes.append("job_done")
                if self.pending:
                    self.finished.append(job)
                    self.current = self.pending.pop(0)
                    changes.append("next_job")
        return changes

    def status(self) -> dict:
        """JSON-ready progress: current job, pending jobs, finished count, refusals, idle."""
        return {
            "current": None if self.current is None else self.current.as_dict(),
            "pending": [j.as_dict() for j in self.pending],
            "finished": [j.as_dict() for j in self.finished],
            "refused": self.refused,
            "idle": self.idle,
        }
