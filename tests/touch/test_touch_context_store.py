"""The context from the recorded evolution, and the per-user example stores (docs/TOUCH.md §2, §5)."""
from __future__ import annotations

import numpy as np
import pytest

from services.motions.touch.context import Recorder
from services.motions.touch.examples import MAGIC, ExampleStore, users
from services.motions.touch.interpreter import Context, Example, Interpreter, TouchError

NAMES = ("a", "b")


def test_evolution_on_the_program_clock() -> None:
    rec = Recorder()
    rec.target("op3", 99.0, "other")
    for k in range(101):                                 # a 2 s program played at half speed: 4 wall s
        t = 100.0 + k * 0.04
        rec.target("op3", t, "jump")
        rec.joints("op3", t + 0.01, ["b", "a", "c"], [k * 0.01, -k * 0.01, 5.0])
        if k % 5 == 0:
            rec.state("op3", t + 0.01, [0.0, 0.1 * k / 100, 0.0], [k / 100, 0.0, 0.0])
    evo = rec.evolution("jump", 3, 2.0, NAMES)
    c = evo.at(1.0)                                      # halfway: k = 50
    assert c.joints == pytest.approx([-0.5, 0.5], abs=0.01)
    assert c.orientation == pytest.approx([0, 0.05, 0], abs=0.003)
    assert c.cog_velocity == pytest.approx([0.5, 0, 0], abs=0.03)
    assert evo.at(-1.0).joints == pytest.approx(evo.at(0.0).joints)   # clamped


def test_evolution_of_the_newest_play_only() -> None:
    rec = Recorder()
    for start, value in ((0.0, 1.0), (10.0, 2.0)):     # two plays of one program
        for k in range(11):
            rec.target("op3", start + k * 0.1, "walk")
            rec.joints("op3", start + k * 0.1, NAMES, [value, value])
    assert rec.evolution("walk", 1, 1.0, NAMES).at(0.5).joints == pytest.approx([2.0, 2.0])
    with pytest.raises(TouchError, match="no play of 'run'"):
        rec.evolution("run", 1, 1.0, NAMES)


def example(k: float) -> Example:
    return Example({"s": 1.0 + k}, Context.of([k, -k], [0, 0, k], [k, 0, 0]), np.array([0.1 * k, 0.2]))


def test_store_round_trip_per_user(tmp_path) -> None:
    alice, bob = ExampleStore(tmp_path, "alice", NAMES), ExampleStore(tmp_path, "bob", NAMES)
    for k in range(3):
        alice.append(example(k), 10.0 + k, program="jump", instant=0.5)
    bob.append(example(7), 20.0)
    got, report = ExampleStore(tmp_path, "alice", NAMES).load()
    assert report.examples == 3 and not report.problems
    assert [e.touch for e in got] == [{"s": 1.0}, {"s": 2.0}, {"s": 3.0}]
    assert np.array_equal(got[2].context.joints, [2.0, -2.0]) and np.array_equal(got[2].modification, [0.2, 0.2])
    assert len(ExampleStore(tmp_path, "bob", NAMES).load()[0]) == 1
    assert users(tmp_path) == ["alice", "bob"]
    # joints stored by name: a body listing them in another order reads them right
    swapped, _ = ExampleStore(tmp_path, "alice", ("b", "a")).load()
    assert np.array_equal(swapped[2].context.joints, [-2.0, 2.0])


def test_store_survives_a_torn_write(tmp_path) -> None:
    store = ExampleStore(tmp_path, "carol", NAMES)
    for k in range(4):
        store.append(example(k), float(k))
    data = store.path.read_bytes()
    store.path.write_bytes(data[:-7])                    # a crash in the middle of the last example
    got, report = ExampleStore(tmp_path, "carol", NAMES).load()
    assert len(got) == 3 and report.dropped_records == 1
    store.append(example(9), 9.0)                        # written after the cut, not after the garbage
    got, report = ExampleStore(tmp_path, "carol", NAMES).load()
    assert len(got) == 4 and not report.problems and got[-1].touch == {"s": 10.0}
    assert store.path.read_bytes().startswith(MAGIC)


def test_store_skips_examples_of_another_body(tmp_path) -> None:
    ExampleStore(tmp_path, "dave", ("x", "y")).append(example(1), 1.0)
    got, report = ExampleStore(tmp_path, "dave", NAMES).load()
    assert got == [] and "names" in report.problems[0]
    with pytest.raises(TouchError, match="user"):
        ExampleStore(tmp_path, "Bad Name", NAMES)


def test_loaded_examples_teach_an_interpreter(tmp_path) -> None:
    store = ExampleStore(tmp_path, "erin", NAMES)
    store.append(example(1), 1.0)
    it = Interpreter(NAMES)
    it.extend(store.load()[0])
    assert it.query({"s": 4.0}, Context.of([0, 0])).modification == pytest.approx([0.2, 0.4])
