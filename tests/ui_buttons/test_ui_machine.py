from __future__ import annotations

import pytest
from hypothesis import given, settings, strategies as st

from services.ui_buttons.machine import (
    ButtonEvent, Event, MachineConfig, SetLed, SetMode, TeachingMachine,
)

T0 = 100.0


def started() -> TeachingMachine:
    m = TeachingMachine()
    m.start(T0)
    return m


def events(effects: list) -> list[Event]:
    return [e for e in effects if isinstance(e, Event)]


def modes(effects: list) -> list[str]:
    return [e.mode for e in effects if isinstance(e, SetMode)]


def leds(effects: list, led: str) -> list[tuple[str, float | None]]:
    return [(e.state, e.period_s) for e in effects if isinstance(e, SetLed) and e.led == led]


def tap(m: TeachingMachine, name: str, t: float, hold: float = 0.05) -> list:
    return m.button(name, True, t) + m.button(name, False, t + hold)


def run(m: TeachingMachine, t_from: float, t_to: float, step: float = 0.01) -> list:
    """tick() every ``step`` seconds over [t_from, t_to]."""
    out: list = []
    n = round((t_to - t_from) / step)
    for k in range(n + 1):
        out += m.tick(t_from + k * step)
    return out


def test_start_is_idle_with_every_light_off() -> None:
    m = TeachingMachine()
    effects = m.start(T0)
    assert effects == [SetMode("idle"), SetLed("training", "off"), SetLed("approve", "off"),
                       SetLed("disapprove", "off")]
    assert m.mode == "idle"
    assert m.leds() == effects[1:]


def test_training_toggles_record_and_play_with_the_light() -> None:
    m = started()
    first = m.button("training", True, T0 + 1)
    assert modes(first) == ["record"]
    assert leds(first, "training") == [("blink", 0.5)]
    assert m.button("training", False, T0 + 1.1) == []
    second = tap(m, "training", T0 + 2)
    assert modes(second) == ["play"] and leds(second, "training") == [("off", None)]
    assert modes(tap(m, "training", T0 + 3)) == ["record"]


def test_approve_is_emitted_after_the_chord_window_and_flashes() -> None:
    m = started()
    assert m.button("approve", True, T0) == []  # not yet: it could become an undo
    assert m.button("approve", False, T0 + 0.05) == []
    assert run(m, T0 + 0.06, T0 + 0.14) == []
    effects = m.tick(T0 + 0.15)
    assert effects == [Event("approve"), SetLed("approve", "on")]
    assert run(m, T0 + 0.16, T0 + 0.44) == []
    assert m.tick(T0 + 0.45) == [SetLed("approve", "off")]


def test_a_long_press_is_emitted_on_release() -> None:
    m = started()
    m.button("disapprove", True, T0)
    assert run(m, T0, T0 + 2.0) == []  # still held: an undo chord could still claim it
    assert events(m.button("disapprove", False, T0 + 2.0)) == [Event("disapprove")]


@pytest.mark.parametrize("first, second", [("approve", "disapprove"), ("disapprove", "approve")])
def test_pressing_both_together_is_undo_only(first: str, second: str) -> None:
    m = started()
    m.button(first, True, T0)
    effects = m.button(second, True, T0 + 0.05)
    assert events(effects) == [Event("undo")]
    assert leds(effects, "approve") == [("on", None)] and leds(effects, "disapprove") == [("on", None)]
    rest = m.button(first, False, T0 + 0.2) + m.button(second, False, T0 + 0.25) + run(m, T0 + 0.3, T0 + 1.0)
    assert events(rest) == []


def test_second_press_within_the_window_after_release_is_still_undo() -> None:
    m = started()
    effects = tap(m, "approve", T0, hold=0.03) + tap(m, "disapprove", T0 + 0.1, hold=0.03)
    effects += run(m, T0 + 0.14, T0 + 1.0)
    assert events(effects) == [Event("undo")]


def test_second_press_after_the_window_is_two_events() -> None:
    m = started()
    effects = tap(m, "approve", T0, hold=0.03) + run(m, T0 + 0.04, T0 + 0.2)
    effects += tap(m, "disapprove", T0 + 0.2, hold=0.03) + run(m, T0 + 0.24, T0 + 0.5)
    assert events(effects) == [Event("approve"), Event("disapprove")]


def test_holding_one_and_tapping_the_other_twice_is_two_undos() -> None:
    m = started()
    effects = m.button("approve", True, T0) + tap(m, "disapprove", T0 + 0.5) + tap(m, "disapprove", T0 + 1.0)
    effects += m.button("approve", False, T0 + 1.5) + run(m, T0 + 1.5, T0 + 2.0)
    assert events(effects) == [Event("undo"), Event("undo")]


def test_two_quick_approves_are_two_approves() -> None:
    m = started()
    effects = tap(m, "approve", T0, hold=0.02) + tap(m, "approve", T0 + 0.08, hold=0.02)
    effects += run(m, T0 + 0.1, T0 + 0.5)
    assert events(effects) == [Event("approve"), Event("approve")]


def test_reset_fires_after_a_one_second_hold_with_fast_flashing() -> None:
    m = started()
    m.button("training", True, T0)  # record: training light blinks slowly
    down = m.button("reset", True, T0 + 1)
    assert leds(down, "training") == [("blink", 0.1)]  # confirmation while held
    assert events(run(m, T0 + 1, T0 + 1.99)) == []
    fired = m.tick(T0 + 2.0)
    assert events(fired) == [Event("reset")]
    assert leds(run(m, T0 + 2.0, T0 + 2.99), "training") == []  # still flashing fast for 1 s
    m.button("reset", False, T0 + 2.5)
    assert leds(m.tick(T0 + 3.0), "training") == [("blink", 0.5)]  # back to the record light
    assert m.mode == "record"  # reset does not change the mode


def test_a_short_reset_hold_does_nothing() -> None:
    m = started()
    m.button("reset", True, T0)
    effects = run(m, T0, T0 + 0.9) + m.button("reset", False, T0 + 0.9) + run(m, T0 + 0.9, T0 + 3)
    assert events(effects) == []
    assert leds(effects, "training") == [("off", None)]  # the fast flash ends at release


def test_reset_fires_on_release_when_no_tick_came() -> None:
    m = started()
    m.button("reset", True, T0)
    assert events(m.button("reset", False, T0 + 1.2)) == [Event("reset")]


def test_happy_and_sad_are_actions() -> None:
    m = started()
    assert events(m.button("happy", True, T0)) == [Event("action", "happy")]
    assert events(m.button("sad", True, T0 + 0.1)) == [Event("action", "sad")]
    assert m.button("nosuch", True, T0 + 0.2) == [] and m.ignored == 1


def test_republish_cadence() -> None:
    m = started()
    out = [t for t in (T0 + k * 0.1 for k in range(1, 36)) if m.republish(t)]
    assert out == pytest.approx([T0 + 1.0, T0 + 2.0, T0 + 3.0])
    m.button("training", True, T0 + 3.5)  # a change is a publication: the next republish is 1 s after it
    assert m.republish(T0 + 4.0) == [] and m.republish(T0 + 4.5) == [SetMode("record")]


def test_follow_takes_an_external_mode() -> None:
    m = started()
    effects = m.follow("record", T0)
    assert modes(effects) == [] and leds(effects, "training") == [("blink", 0.5)]
    assert modes(tap(m, "training", T0 + 1)) == ["play"]
    with pytest.raises(ValueError, match="'dance'"):
        m.follow("dance", T0 + 2)


def test_lost_buttons_cancel_holds() -> None:
    m = started()
    m.button("reset", True, T0)
    m.button("approve", True, T0 + 0.1)
    effects = m.lost(T0 + 0.5) + run(m, T0 + 0.5, T0 + 2)
    assert events(effects) == [] and m.held == frozenset()
    assert leds(effects, "training") == [("off", None)]


def test_next_deadline() -> None:
    m = started()
    assert m.next_deadline() == pytest.approx(T0 + 1.0)  # the mode republish
    tap(m, "approve", T0 + 0.2, hold=0.01)
    assert m.next_deadline() == pytest.approx(T0 + 0.35)
    assert events(m.tick(m.next_deadline())) == [Event("approve")]  # a tick at the deadline does it
    assert m.next_deadline() == pytest.approx(T0 + 0.65)  # the light goes off
    assert m.tick(m.next_deadline()) == [SetLed("approve", "off")]
    assert m.next_deadline() == pytest.approx(T0 + 1.0)


def test_handle_takes_button_events() -> None:
    m = started()
    assert modes(m.handle(ButtonEvent("training", True, T0))) == ["record"]


def test_config_is_validated() -> None:
    with pytest.raises(ValueError, match="chord_s"):
        MachineConfig(chord_s=0)
    with pytest.raises(ValueError, match="must differ"):
        MachineConfig(disapprove_button="approve")


NAMES = ["training", "reset", "approve", "disapprove", "happy", "sad"]


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(NAMES), st.booleans(), st.floats(0.0, 2.0)), max_size=40))
def test_random_sequences_keep_invariants(steps: list[tuple[str, bool, float]]) -> None:
    m = started()
    t = T0
    emitted: list = []
    for name, pressed, dt in steps:
        t += dt
        emitted += m.tick(t) + m.button(name, pressed, t)
    for name in list(m.held):
        emitted += m.button(name, False, t)
    emitted += run(m, t, t + 2.5, step=0.05)
    assert all(e.mode in ("idle", "record", "play") for e in emitted if isinstance(e, SetMode))
    # once everything is released and quiet, the lights show the mode only
    state = {e.led: (e.state, e.period_s) for e in m.leds()}
    assert state["approve"] == ("off", None) and state["disapprove"] == ("off", None)
    assert state["training"] == (("blink", 0.5) if m.mode == "record" else ("off", None))
    m.republish(t + 2.5)
    assert m.next_deadline() == pytest.approx(t + 3.5)  # only the next republish remains
    # approve/disapprove presses never emit more events than presses
    presses = sum(1 for n, p, _ in steps if p and n in ("approve", "disapprove"))
    assert len([e for e in emitted if isinstance(e, Event) and e.event in ("approve", "disapprove", "undo")]) <= presses
