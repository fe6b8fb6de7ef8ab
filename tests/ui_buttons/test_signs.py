"""Signs taught by the user (services/ui_buttons/signs.py): synthetic landmark sequences of a seeded simulated
signer (hand_synthetic's 21 landmarks; each example a little faster or slower, larger or smaller, elsewhere, noisy)
→ words; held-out examples recognised, random movements rejected; a stream with signs between random movements
gives exactly its signs; the per-user file survives a torn write; the service over Zenoh publishes ui/command
(source sign), reloads signs taught while it runs, and counts and ignores malformed hand messages; `sbd signs
teach` records examples from the bus."""
import threading
import time

import numpy as np
import pytest

from services.tracker.hand_synthetic import SIGN_MOVES as MOVES, SIGN_SHAPES as SHAPES, SIGNER_FPS
from services.tracker.hand_synthetic import signed as sign, signer_frames as frames_of, wander
from services.ui_buttons.signs import (FILE_NAME, MAGIC, Example, SignBook, SignClassifier, SignError,
                                       SignRecogniser, SignsOptions, SignsService, main)
from common.config import parse
from support import Collector, put_raw, wait_for, wait_status

FPS = SIGNER_FPS


def example(word, rng):
    t, frames = sign(word, rng)
    return Example(word, word in SHAPES, [v - t[0] for v in t], frames)


def taught(rng, per_word=3):
    return [example(w, rng) for w in list(MOVES) + list(SHAPES) for _ in range(per_word)]


def test_held_out_examples_are_recognised_and_random_movements_rejected():
    rng = np.random.default_rng(3)
    clf = SignClassifier(taught(rng))
    held = [(w, clf.classify_example(example(w, rng))) for w in list(MOVES) + list(SHAPES) for _ in range(6)]
    right = sum(m.word == w for w, m in held)
    wrong = [(w, m) for w, m in held if m.word not in (w, None)]
    noise = []
    for k in range(30):
        t, frames = wander(rng.uniform(0.8, 1.3), rng)
        noise.append(Example("noise", False, [v - t[0] for v in t], frames))
        if k % 3 == 0:  # a hand held still in some shape of no sign
            curl = rng.uniform(0.3, 0.7, 5)
            noise.append(Example("noise", True, [i / FPS for i in range(20)],
                                 frames_of(np.tile([0, 0, -0.6], (20, 1)), np.tile(curl, (20, 1)), False, rng)))
    false = [m for m in map(clf.classify_example, noise) if m.word is not None]
    print(f"signs: {right} of {len(held)} held-out right, {len(wrong)} wrong; {len(false)} of {len(noise)} "
          f"random movements taken for a sign")
    assert right >= 0.95 * len(held) and not wrong
    assert len(false) <= 0.05 * len(noise)


def test_a_stream_gives_exactly_its_signs():
    rng = np.random.default_rng(7)
    rec = SignRecogniser(SignClassifier(taught(rng)))
    script = ["up", "stop", "play", "smaller", "record", "down"]
    t, heard = 0.0, []
    for word in script:
        for part in (wander(1.5, rng, t), sign(word, rng, t + 1.5 + 1 / FPS)):
            for ti, f in zip(*part):
                rec.add(ti, f)
                m = rec.step(ti)
                if m is not None:
                    heard.append(m.word)
            t = part[0][-1]
        t += 1 / FPS
    # and after the last sign, a long random movement says nothing
    for ti, f in zip(*wander(4.0, rng, t + 1 / FPS)):
        rec.add(ti, f)
        if (m := rec.step(ti)) is not None:
            heard.append(m.word)
    assert heard == script, rec.counts


def test_a_held_shape_fires_once_until_it_is_left():
    rng = np.random.default_rng(11)
    rec = SignRecogniser(SignClassifier(taught(rng)))
    heard = []
    moved = sign("up", rng, 3.0)  # the shape held for three seconds, then a sign, then the shape again
    start = np.array(moved[1][0]["position"])
    n = int(3 * FPS)
    held = frames_of(start + rng.normal(0, 0.003, (n, 3)), np.tile(SHAPES["stop"], (n, 1)), False, rng)
    end = np.array(moved[1][-1]["position"])  # the hand stays where the sign left it (a hand does not jump)
    n = int(1.5 * FPS)
    again = frames_of(end + rng.normal(0, 0.003, (n, 3)), np.tile(SHAPES["stop"], (n, 1)), False, rng)
    stream = [(k / FPS, f) for k, f in enumerate(held)] + list(zip(*moved)) + \
        [(moved[0][-1] + (k + 1) / FPS, f) for k, f in enumerate(again)]
    for ti, f in stream:
        rec.add(ti, f)
        if (m := rec.step(ti)) is not None:
            heard.append(m.word)
    assert heard == ["stop", "up", "stop"]


def test_the_same_shape_fires_again_after_the_hand_was_lost():
    rng = np.random.default_rng(12)
    rec = SignRecogniser(SignClassifier(taught(rng)))
    heard, t = [], 0.0
    n = int(1.0 * FPS)
    for _ in range(3):  # "stop" held 1 s, the hand out of view for 2 s, "stop" again: each is a command
        held = frames_of(np.array([0, 0, -0.6]) + rng.normal(0, 0.003, (n, 3)), np.tile(SHAPES["stop"], (n, 1)),
                         False, rng)
        for k, f in enumerate(held):
            rec.add(t + k / FPS, f)
            if (m := rec.step(t + k / FPS)) is not None:
                heard.append(m.word)
        t += n / FPS + 2.0
    assert heard == ["stop"] * 3, rec.counts


def test_the_file_is_per_user_and_survives_a_torn_write(tmp_path):
    rng = np.random.default_rng(5)
    ana, bob = SignBook(tmp_path / "ana"), SignBook(tmp_path / "bob")
    ana.add(example("up", rng))
    ana.add(example("stop", rng))
    bob.add(example("down", rng))
    assert set(SignBook(tmp_path / "ana").examples) == {"up", "stop"}
    assert set(SignBook(tmp_path / "bob").examples) == {"down"}
    path = tmp_path / "ana" / FILE_NAME
    assert path.read_bytes().startswith(MAGIC)
    whole = path.read_bytes()
    path.write_bytes(whole[:-7])  # a crash in the middle of the last record
    book = SignBook(tmp_path / "ana")
    assert set(book.examples) == {"up"} and book.report.dropped_records == 1
    book.add(example("stop", rng))  # the torn tail is cut before the next record
    book = SignBook(tmp_path / "ana")
    assert set(book.examples) == {"up", "stop"} and book.report.dropped_records == 0
    assert book.forget("up") == 1 and book.forget("up") == 0
    assert set(SignBook(tmp_path / "ana").examples) == {"stop"}
    with pytest.raises(SignError, match="landmarks"):
        book.add(Example("stop", True, [0.0, 0.1], [{"position": [0, 0, -1], "closed": False}] * 2))
    with pytest.raises(SignError, match="too few"):
        book.add(Example("up", False, [0.0], [{"position": [0, 0, -1], "closed": False}]))
    with pytest.raises(ValueError, match="word"):
        book.add(Example("Not A Word", False, [0, 1, 2, 3], [{"position": [0, 0, -1], "closed": False}] * 4))


def test_path_only_signs_of_the_marker_backend():
    """Without landmarks a moving sign is its path and fist: still told apart, still rejected when random."""
    rng = np.random.default_rng(9)

    def bare(ex):
        return Example(ex.word, ex.static, ex.t, [{"position": f["position"], "closed": f["closed"]}
                                                  for f in ex.frames])

    clf = SignClassifier([bare(example(w, rng)) for w in ("up", "down", "right", "play") for _ in range(3)])
    held = [(w, clf.classify_example(bare(example(w, rng)))) for w in ("up", "down", "right", "play")
            for _ in range(5)]
    assert sum(m.word == w for w, m in held) >= 18 and all(m.word in (w, None) for w, m in held)
    noise = [wander(rng.uniform(0.8, 1.3), rng) for _ in range(20)]
    false = [m for t, f in noise if (m := clf.classify_example(bare(Example("x", False, [v - t[0] for v in t],
                                                                            f)))).word is not None]
    assert len(false) <= 1


def publish_sign(pub, t0, times, frames):
    for t, f in zip(times, frames):
        pub.put({"t": t0 + t, **f})


def test_service_publishes_signed_commands_and_ignores_malformed_hands(serve, buses, tmp_path):
    rng = np.random.default_rng(13)
    book = SignBook(tmp_path / "u")
    for ex in taught(rng, 3):
        if ex.word in ("up", "stop"):
            book.add(ex)
    service = SignsService(parse(SignsOptions, ["--user", "u", "--data-dir", str(tmp_path / "u"), "--robot",
                                                "arm1"]))
    served = serve(service)
    bus = buses([served.endpoint])
    commands = Collector()
    bus.subscribe("ui/command", commands)
    hand = bus.publisher("hand", "hand")
    wait_for(lambda: hand.matched, 5, "the signs service subscribes")
    # hostile input first: bytes that are no MessagePack, a map without 'closed', a wrong type
    key = bus.keys.channel_key("hand", "hand")
    put_raw(bus, key, b"\xc1garbage")
    import msgpack
    put_raw(bus, key, msgpack.packb({"t": 1.0, "position": [0, 0, -0.6]}))
    put_raw(bus, key, msgpack.packb({"t": 1.0, "position": "here", "closed": False}))
    status = wait_for(lambda: (s := wait_status(bus, "signs", "u")) and sum(s["rejected"].values()) >= 3 and s,
                      5, "three rejected")
    assert status["hands"] == 0 and status["published"] == 0
    t0 = time.time()
    times, frames = sign("up", rng)
    sent = len(times)
    publish_sign(hand, t0, times, frames)
    got = commands.wait(1, 5)
    assert got[0]["command"] == "up" and got[0]["source"] == "sign" and got[0]["robot"] == "arm1"
    assert 0 < got[0]["confidence"] <= 1
    # taught while running: a new word counts at once
    for _ in range(3):
        SignBook(tmp_path / "u").add(example("play", rng))
    wait_for(lambda: wait_status(bus, "signs", "u")["words"].get("play") == 3, 5, "the new sign loaded")
    times, frames = sign("play", rng)
    sent += len(times)
    publish_sign(hand, t0 + 5, times, frames)
    got = commands.wait(2, 5)
    assert got[1]["command"] == "play"
    # random movement says nothing
    times, frames = wander(3.0, rng)
    sent += len(times)
    publish_sign(hand, t0 + 10, times, frames)
    status = wait_for(lambda: (s := wait_status(bus, "signs", "u")) and s["hands"] == sent and s, 5,
                      "every hand message")
    assert status["published"] == 2 and len(commands.messages) == 2 and status["reloads"] >= 1


def test_teach_records_examples_from_the_bus(buses, tmp_path, capsys):
    from common.bus import Bus, BusConfig
    from support import free_port

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    host = Bus(BusConfig(listen=[endpoint]))
    try:
        pub = host.publisher("hand", "hand")
        stop = threading.Event()
        rng = np.random.default_rng(17)

        def signer():
            while not stop.is_set():  # "up", again and again, in real time
                _, frames = sign("up", rng)
                for f in frames:
                    if stop.is_set():
                        return
                    pub.put({"t": time.time(), **f})
                    time.sleep(1 / FPS)

        thread = threading.Thread(target=signer, daemon=True)
        thread.start()
        try:
            rc = main(["--user", "me", "--data-dir", str(tmp_path / "me"), "teach", "up", "--examples", "2",
                       "--seconds", "0.5", "--countdown", "0", "--connect", endpoint])
        finally:
            stop.set()
            thread.join(2)
    finally:
        host.close()
    out = capsys.readouterr().out
    assert rc == 0 and "2 of 2 examples of 'up' kept" in out
    book = SignBook(tmp_path / "me")
    assert [len(e.frames) >= 8 for e in book.examples["up"]] == [True, True]
    assert main(["--user", "me", "--data-dir", str(tmp_path / "me"), "ls"]) == 0
    assert "up: 2 examples (moving, landmarks)" in capsys.readouterr().out
    assert main(["--user", "me", "--data-dir", str(tmp_path / "me"), "forget", "up"]) == 0
    assert SignBook(tmp_path / "me").examples == {}
