"""Spoken commands through the real recogniser: Festival's voices say the phrases, noise is mixed in, and
PocketSphinx must hear the commands and reject other speech (docs/COMMANDS.md §3). The full vocabulary at
every speed is ``sbd bench speech``; here a representative few, synthesised once per session."""
from __future__ import annotations

import time

import numpy as np
import pytest

from services.ui_buttons.service import UiButtonsOptions, UiButtonsService
from services.ui_buttons.speech import (RATE, Recogniser, SpeechError, Voice, festival_available, mix_noise,
                                        read_wav, synthesise, write_wav)
from support import Collector, wait_for

pytestmark = [pytest.mark.slow,  # runs Festival
              pytest.mark.skipif(not festival_available(), reason="needs festival + festvox-us-slt-hts, -kallpc16k")]

SAID = [("hey record", "slt", 1.0), ("stop", "kal", 1.25), ("hey feedback", "kal", 0.8)]
NOT_COMMANDS = [("I would like to record a song for my mother", "slt", 1.0), ("let us play outside in the garden today", "kal", 1.0)]


@pytest.fixture(scope="session")
def audio(tmp_path_factory):
    cache = tmp_path_factory.mktemp("speech")
    paths = synthesise(SAID + NOT_COMMANDS, cache)
    return cache, {text: read_wav(p) for (text, _, _), p in zip(SAID + NOT_COMMANDS, paths)}


def stream_of(pcms: list[np.ndarray], snr: float = 20.0) -> np.ndarray:
    rng = np.random.default_rng(7)
    return np.concatenate([mix_noise(p, snr, rng, pad_s=0.6) for p in pcms])


def test_commands_heard_and_other_speech_rejected(audio) -> None:
    _, pcm = audio
    order = ["hey record", "I would like to record a song for my mother", "stop",
             "let us play outside in the garden today", "hey feedback"]
    rec = Recogniser()
    stream = stream_of([pcm[t] for t in order])
    heard = list(rec.stream(stream[i:i + 1600] for i in range(0, len(stream), 1600)))
    commands = [h.command.word for h in heard if h.command]
    assert commands == ["record", "stop", "edit"], [(h.text, h.llr, h.cover, h.reason) for h in heard]
    assert all(0.5 <= h.confidence <= 1 for h in heard if h.command)
    assert rec.counts["rejected"] >= 2  # both sentences (the endpointer may cut one in two)
    # the garbage model (docs/COMMANDS.md §3) is what tells a sentence from a command
    assert any(h.reason.startswith("other words") for h in heard if h.command is None), [h.reason for h in heard]


def test_a_bad_wav_is_a_clear_error(tmp_path) -> None:
    path = tmp_path / "stereo.wav"
    import wave
    with wave.open(str(path), "wb") as w:
        w.setnchannels(2), w.setsampwidth(2), w.setframerate(44100), w.writeframes(b"\0" * 400)
    with pytest.raises(SpeechError, match="need 16 kHz mono 16-bit PCM, got 44100 Hz, 2 channel"):
        read_wav(path)
    assert Voice("off").say("record mode") is False  # no voice: skipped, never an error


def test_ui_buttons_speech_from_a_wav(audio, tmp_path, serve) -> None:
    _, pcm = audio
    wav = tmp_path / "session.wav"
    write_wav(wav, stream_of([pcm["hey record"], pcm["I would like to record a song for my mother"], pcm["stop"]]))
    words = Collector()
    served = serve(UiButtonsService(UiButtonsOptions(home="imitate", speech=True, wav=str(wav), voice="off")))
    # the service's own bus delivers its own puts at once: no race with a peer joining while it decodes
    served.bus.subscribe("ui/command", words)
    got = words.wait(2, timeout=30)  # real time is not needed: the WAV is read as fast as it decodes
    assert [(m["command"], m["source"]) for m in got] == [("record", "speech"), ("stop", "speech")]
    wait_for(lambda: served.service.counts["heard_rejected"] >= 1 and served.service.machine.mode == "imitate",
             10, "the sentence rejected, back to imitate")
    assert served.service.counts["unknown_commands"] == 0
    assert len(read_wav(wav)) / RATE > 3


def test_the_bench_reports_on_a_split_held_out_from_the_tuning() -> None:
    from sbd.bench.speech import SPLITS

    tune, test = SPLITS["tune"], SPLITS["test"]
    assert not set(tune["speeds"]) & set(test["speeds"]) and tune["seed"] != test["seed"]
    assert not set(tune["sentences"]) & set(test["sentences"]) and len(test["sentences"]) >= 20
