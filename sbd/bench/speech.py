"""``sbd bench speech [--json] [--split test|tune] [--snr 20] [--cache DIR]``: spoken-command recognition
against its goals (docs/COMMANDS.md §4).

Every phrase of the vocabulary (25: "hey record" … "stop") is said by Debian's two Festival voices (``slt``, an
HTS voice, and ``kal``, a diphone voice), white noise mixed in at ``--snr`` dB, and streamed through the real
recogniser (endpointer, grammar, rejection): accuracy is the share heard as exactly their own command.
Non-command speech (sentences, some with vocabulary words and "hey" in them) by the same voices and speeds gives
the false commands per minute of speech. Two splits (``SPLITS``), so that the figures reported are not measured
on what the recogniser's thresholds were chosen on: ``tune`` (speeds 0.8 and 1.25, noise seed 1, the sentences
``NON_COMMANDS`` and ``MORE_NON_COMMANDS``) is where they were chosen; ``test`` (the default: speeds 0.9, 1 and
1.1, noise seed 2, the other sentences ``HELD_OUT_SENTENCES``) is held out. Goals: accuracy ≥ 95 %, ≤ 0.5 false
commands per minute; the decode's real-time factor and the load average are printed beside them;
a missed goal prints FAIL and exits 1. Needs Festival and the two voices (apt: festival festvox-us-slt-hts
festvox-kallpc16k); the WAVs are cached in ``--cache``.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from services.ui_buttons.speech import (RATE, Recogniser, SpeechConfig, festival_available, mix_noise, read_wav,
                                        synthesise)
from services.ui_buttons.words import phrases

GOALS = {"accuracy": 0.95, "false_per_min": 0.5}
VOICES = ("slt", "kal")
#: Speech that is not a command: everyday sentences, vocabulary words without the wake word, "hey" without a
#: command word after it. None says "stop" alone: a bare stop is a command by design (PRESS).
NON_COMMANDS = (
    "I would like to record a song for my mother", "let us play outside in the garden today",
    "please move the chair closer to the table", "the weather is nice and the sun is shining",
    "can you hand me that cup of coffee", "we should go back home before dinner",
    "turn left at the next corner and then right", "that one is bigger than the other one",
    "hello there how are you doing", "hey you over there come here", "he said hey and walked away",
    "the robot arm is made of aluminium", "I think we need a faster computer", "my favourite colour is blue",
    "let me edit that document later", "good morning everybody", "the meeting starts at ten o clock",
    "hey what time is it", "could you pass the salt please", "she read the book in one day",
)
#: More tuning sentences of the kinds the held-out ones have ("hey" and a short phrase; vocabulary words in a
#: sentence): the first 20 have two "hey ..." sentences (the held-out 20 have four), too few to choose a
#: rejection on.
MORE_NON_COMMANDS = (
    "hey wait for me", "hey where are you going", "hey nice to see you", "hey is this your bag",
    "hey listen to me", "hey give it to me", "hey what is that", "hey come and look", "hey I found it",
    "hey how was your day", "step back from the edge please", "the lift goes up and down all day",
    "we will play a game later", "move over a little", "I saved the file yesterday", "the next bus is late",
    "roll the dough flat", "turn it up please", "speak a little slower please", "he ran faster than me",
)
#: Held-out non-command speech, of the same kinds, never looked at while the thresholds were chosen.
HELD_OUT_SENTENCES = (
    "I will record the lecture tomorrow morning", "the children play football after school",
    "we need to move the table upstairs", "please wait for me by the shop", "hey can you help me with this",
    "hey that looks great", "the picture is smaller than I thought", "go up the stairs and turn right",
    "the next train leaves at noon", "he wants to save some money", "the box is bigger than the door",
    "turn the music down a little", "she came back from her holiday", "hey are you coming tonight",
    "the cat likes to roll in the grass", "could you undo this knot for me", "my old computer is slower",
    "we read the previous chapter together", "hey look at this", "the pitch was wet after the rain",
)
#: Where the thresholds were chosen (``tune``) and what is reported (``test``, held out): speeds, the noise's
#: seed and the non-command sentences. The 25 command phrases and the two voices are the same in both (they are
#: the vocabulary and all the voices there are).
SPLITS = {
    "tune": {"speeds": (0.8, 1.25), "seed": 1, "sentences": NON_COMMANDS + MORE_NON_COMMANDS},
    "test": {"speeds": (0.9, 1.0, 1.1), "seed": 2, "sentences": HELD_OUT_SENTENCES},
}


def corpus(cache: Path, voices=VOICES, speeds=SPLITS["test"]["speeds"], words=None,
           sentences=HELD_OUT_SENTENCES):
    """``(positives, negatives)``: ``[(path, voice, speed, word)]`` and ``[(path, voice, speed, text)]``."""
    pos_items = [(text, v, s, word) for v in voices for s in speeds for text, word in phrases()
                 if words is None or word in words or text.split()[-1] in words]
    neg_items = [(text, v, s, text) for v in voices for s in speeds for text in sentences]
    paths = synthesise([(t, v, s) for t, v, s, _ in pos_items + neg_items], cache)
    pos = [(p, v, s, w) for p, (_, v, s, w) in zip(paths, pos_items)]
    neg = [(p, v, s, t) for p, (_, v, s, t) in zip(paths[len(pos_items):], neg_items)]
    return pos, neg


def heard_in(rec: Recogniser, pcm: np.ndarray):
    return list(rec.stream(pcm[i:i + 4096] for i in range(0, len(pcm), 4096)))


def run(cache: Path, snr: float, seed: int, config: SpeechConfig, words=None, sentences=HELD_OUT_SENTENCES,
        voices=VOICES, speeds=SPLITS["test"]["speeds"]) -> dict:
    t0 = time.monotonic()
    pos, neg = corpus(cache, voices, speeds, words, sentences)
    t_synth = time.monotonic() - t0
    rec, rng = Recogniser(config), np.random.default_rng(seed)
    right, wrong, per_voice, rows = 0, [], {v: [0, 0] for v in voices}, []
    audio_s, decode_s = 0.0, 0.0  # what went through the recogniser, and its time: the real-time factor

    def heard_timed(pcm: np.ndarray) -> list:
        nonlocal audio_s, decode_s
        t = time.monotonic()
        heard = heard_in(rec, pcm)
        decode_s += time.monotonic() - t
        audio_s += len(pcm) / RATE
        return heard

    for path, voice, speed, word in pos:
        heard = heard_timed(mix_noise(read_wav(path), snr, rng))
        rows.append({"said": word, "voice": voice, "speed": speed,
                     "utterances": [[h.text, round(h.llr, 2), round(h.cover, 3), round(h.phone_ratio, 3), h.reason] for h in heard]})
        got = [h.command.word for h in heard if h.command]
        ok = got == [word]
        right += ok
        per_voice[voice][0] += ok
        per_voice[voice][1] += 1
        if not ok:
            wrong.append({"voice": voice, "speed": speed, "said": word, "heard": got})
    false, speech_s = [], 0.0
    for path, voice, speed, text in neg:
        pcm = read_wav(path)
        speech_s += len(pcm) / RATE
        heard = heard_timed(mix_noise(pcm, snr, rng))
        rows.append({"said": text, "voice": voice, "speed": speed, "negative": True,
                     "utterances": [[h.text, round(h.llr, 2), round(h.cover, 3), round(h.phone_ratio, 3), h.reason] for h in heard]})
        for h in heard:
            if h.command is not None:
                false.append({"voice": voice, "speed": speed, "said": text, "heard": h.command.word})
    minutes = speech_s / 60.0
    return {"accuracy": right / max(1, len(pos)), "phrases": len(pos), "right": right,
            "per_voice": {v: a / max(1, n) for v, (a, n) in per_voice.items()},
            "false_commands": len(false), "false_per_min": len(false) / max(1e-9, minutes),
            "non_command_minutes": minutes, "snr_db": snr, "wrong": wrong, "false": false,
            "synth_s": t_synth, "utterances": rows, "recognise_s": time.monotonic() - t0 - t_synth,
            "audio_s": audio_s, "real_time_factor": decode_s / max(1e-9, audio_s), "load_average": os.getloadavg()[0],
            "config": dataclasses.asdict(config)}


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="sbd bench speech", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--snr", type=float, default=20.0, help="dB of speech over the white noise (default 20)")
    parser.add_argument("--split", choices=tuple(SPLITS), default="test",
                        help="test (default: held out) or tune (where the thresholds were chosen)")
    parser.add_argument("--seed", type=int, help="the noise's seed (default: the split's)")
    parser.add_argument("--cache", default="out/speech-cache", help="where the synthesised WAVs are kept")
    parser.add_argument("--phone-check", action="store_true", help="also the phone loop's checks (docs/COMMANDS.md §3)")
    parser.add_argument("--min-llr", type=float, default=SpeechConfig().min_llr)
    parser.add_argument("--min-cover", type=float, default=SpeechConfig().min_cover)
    parser.add_argument("--max-phone-ratio", type=float, default=SpeechConfig().max_phone_ratio)
    args = parser.parse_args(argv)
    if not festival_available():
        print("sbd bench speech: needs festival, festvox-us-slt-hts and festvox-kallpc16k (apt)", file=sys.stderr)
        return 2
    config = SpeechConfig(phone_check=args.phone_check, min_llr=args.min_llr, min_cover=args.min_cover,
                          max_phone_ratio=args.max_phone_ratio)
    split = SPLITS[args.split]
    seed = split["seed"] if args.seed is None else args.seed
    r = run(Path(args.cache), args.snr, seed, config, sentences=split["sentences"], speeds=split["speeds"])
    r |= {"split": args.split, "seed": seed, "speeds": list(split["speeds"])}
    failed = [k for k, goal in GOALS.items() if (r[k] < goal if k == "accuracy" else r[k] > goal)]
    if args.json:
        print(json.dumps({**r, "goals": GOALS, "failed": failed}))
    else:
        print(f"recognition  {r['right']}/{r['phrases']} = {100 * r['accuracy']:.1f} % (goal ≥ 95 %)  "
              + "  ".join(f"{v} {100 * a:.1f} %" for v, a in r["per_voice"].items()) + f"  at {args.snr:g} dB SNR")
        for w in r["wrong"]:
            print(f"  {w['voice']} ×{w['speed']}: said {w['said']!r}, heard {w['heard']}")
        print(f"false        {r['false_commands']} in {r['non_command_minutes']:.2f} min of non-command speech = "
              f"{r['false_per_min']:.2f} / min (goal ≤ 0.5)")
        for f in r["false"]:
            print(f"  {f['voice']} ×{f['speed']}: {f['said']!r} heard as {f['heard']!r}")
        print(f"time         synthesis {r['synth_s']:.1f} s, recognition {r['recognise_s']:.1f} s for "
              f"{r['audio_s']:.0f} s of audio = {r['real_time_factor']:.2f} × real time "
              f"(load average {r['load_average']:.1f})")
        print("FAIL: " + ", ".join(failed) if failed else "PASS")
    return 1 if failed else 0
