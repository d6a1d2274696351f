"""SIGKILL at seeded random moments, then resume: the outputs equal an uninterrupted run's.

A kill counts only when the output folder already held something (mid-work); one in start-up
is retried later, and every round must end with at least one that counted.

A few rounds per command here; `benchmarks/crash_resume.py --rounds 100` runs many.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from crash_util import (
    Command,
    Tally,
    check_after_kill,
    compare,
    crash_rounds,
    make_commands,
    race_rounds,
)

ROUNDS = {"simulate": 1, "prepare": 2, "train": 1, "evaluate": 1, "localize": 1, "demo": 1}


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("crash")


@pytest.fixture(scope="module")
def commands(work) -> dict[str, Command]:
    return make_commands(work)


NAMES = [*list(ROUNDS)[:-1], pytest.param("demo", marks=pytest.mark.slow)]


@pytest.mark.parametrize("name", NAMES)
def test_killed_runs_resume_to_the_same_output(commands, work, name):
    cmd = commands[name]
    tally = crash_rounds(cmd, work, ROUNDS[name], seed=16)
    print(tally.summary(name))
    assert tally.partial == [] and tally.mismatches == [] and tally.leftovers == []
    assert tally.orphans == 0
    # the control: every round had a kill that left output to resume (not one in start-up)
    assert tally.kills >= tally.rounds, tally.summary(name)
    assert tally.resumes == tally.rounds


def test_the_checks_catch_a_partial_file_and_a_leftover(tmp_path):
    """The harness itself can fail: a truncated file under its final name, a file that reads
    but is not the finished one, and a temporary the resume did not clean up are all caught."""
    ref, out = tmp_path / "ref", tmp_path / "out"
    for d in (ref, out):
        d.mkdir()
    np.savez(ref / "a.npz", x=np.arange(1000))
    (out / "a.npz").write_bytes((ref / "a.npz").read_bytes()[:-100])
    (ref / "b.json").write_text('{"n": 2}')
    (out / "b.json").write_text('{"n": 1}')
    (out / ".a.npz.x1.tmp").write_bytes(b"half")  # a temporary by name: not read
    tally, cmd = Tally(), Command("fake", [])
    check_after_kill(out, ref, cmd, tally)
    assert [p.split(": ")[1] for p in tally.partial] == ["a.npz", "b.json"]
    assert not compare(out, ref, cmd, tally)
    assert tally.leftovers == ["fake: .a.npz.x1.tmp"]
    assert tally.mismatches == ["fake: a.npz differs", "fake: b.json differs"]


def test_two_prepare_runs_into_one_folder_both_finish(commands, work):
    """prepare takes no lock: two runs at once both finish, with the uninterrupted result."""
    race = race_rounds(commands["prepare"], work, 2, seed=16)
    print(race.summary("prepare"))
    assert race.problems == [] and race.both_finished == 2
