"""Signed commands taught by the user (seed 003, PRESS; docs/HANDS.md §5): ``sbd signs teach WORD`` records a few
examples of a hand sign from ``hand/<entity>``, a moving sign (a sequence) or a held shape (``--static``); ``sbd
run signs`` recognises them live by dynamic time warping nearest neighbour (``dtaidistance``'s C DTW) with a
reject threshold per word, and publishes ``ui/command`` ``{t, command, source: "sign", confidence}``.

PRESS's sign classifiers were fixed networks trained on thousands of examples the user could not extend; here
every sign is the user's own, a new word or a new example can be added any time (a running recogniser reloads
the file when it changes), and the examples are stored per user (``data/users/<user>/signs.rec``, framed by
common/records.py: a crash loses at most the example being written).

Features of one frame (docs/HANDS.md §5.1): with landmarks (the mediapipe backend) the hand's shape — the 20
landmarks relative to the wrist, over the palm's length (wrist to middle knuckle), so neither where the hand is
nor how far from the camera changes it; for a moving sign also where the hand is relative to the window's mean
(over 10 cm), and whether it is closed. Without landmarks (the marker backend) a moving sign is its path and fist
state alone; a static sign needs landmarks. A sequence is resampled to ``POINTS`` frames in time before the DTW,
so a sign's speed matters only through the windows tried (0.8×, 1×, 1.25× each example's duration).

Reject threshold (our choice, docs/HANDS.md §5.2): an example should be nearer its own word's examples than
anything that is no sign: the threshold is ``threshold_factor`` × the median leave-one-out nearest distance of
the examples to their own word's, pooled per kind of sign (at least ``min_threshold``; ``default_threshold``
before any word has two examples). A window nearest to a word but beyond the threshold is no command; after a command the recogniser waits ``refractory`` s and starts a fresh window,
and a static sign fires again only after the hand has left it.

The vocabulary check uses the one word list, ``words.SPOKEN`` (docs/COMMANDS.md); a sign for another word is allowed (the receivers count and ignore unknown commands) but ``teach`` warns.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from common import records
from common.config import CommonOptions, ConfigError, option
from common.keys import check_id
from common.service import Service
from services.ui_buttons.words import SPOKEN

#: docs/WIRE.md §10's ui/command vocabulary (kept here in one place until the shared word list exists)
MAGIC = b"SBDSIGN1"        # file signature, format version 1
FILE_NAME = "signs.rec"
POINTS = 16                # a sequence is resampled to this many frames (our choice: enough for a 2 s sign)
SCALES = (0.8, 1.0, 1.25)  # windows tried per example duration: the same sign a little faster or slower
POSITION_SCALE = 0.10      # m: a sign's path is measured in 10 cm
POSITION_WEIGHT = 3.0      # the path's 3 numbers against the shape's 60 (our choice)
CLOSED_WEIGHT = 1.0
BAND = 4                   # DTW Sakoe-Chiba band, frames of the 16 (our choice: a quarter of the sign)
_SHAPE = list(range(1, 21))
_EMPTY: tuple[list, list, list, list] = ([], [], [], [])


class SignError(ValueError):
    """A bad example, word or sign file; the message names it."""


# -- examples and features (pure) ------------------------------------------------------------------------
@dataclass
class Example:
    """One taught example: the word, static or moving, the frames' times (s from the first) and frames
    (``{position, closed[, landmarks]}`` as ``hand/<entity>`` carries them)."""

    word: str
    static: bool
    t: list[float]
    frames: list[dict]
    created: float = 0.0

    @property
    def has_landmarks(self) -> bool:
        return all("landmarks" in f for f in self.frames)

    @property
    def duration(self) -> float:
        return self.t[-1] - self.t[0] if self.t else 0.0

    def to_record(self) -> dict:
        return {"type": "example", "word": self.word, "static": self.static, "t": self.t, "frames": self.frames,
                "created": self.created}


def check_example(ex: Example) -> None:
    if not ex.word or not isinstance(ex.word, str):
        raise SignError("word: empty")
    check_id(ex.word, "word")
    if len(ex.frames) < (1 if ex.static else 4) or len(ex.t) != len(ex.frames):
        raise SignError(f"example of {ex.word!r}: {len(ex.frames)} frames is too few (a hand seen for the whole "
                        f"recording is needed)")
    if ex.static and not ex.has_landmarks:
        raise SignError(f"example of {ex.word!r}: a static sign is a hand shape: it needs landmarks "
                        f"(the tracker's --backend mediapipe)")
    if any(b <= a for a, b in zip(ex.t, ex.t[1:])):
        raise SignError(f"example of {ex.word!r}: times must increase")


def shape_features(landmarks: Any) -> np.ndarray:
    """The hand's shape: landmarks 1-20 relative to the wrist, over the palm's length (60 numbers)."""
    lm = np.asarray(landmarks, dtype=np.float64).reshape(21, 3)
    rel = lm[_SHAPE] - lm[0]
    palm = float(np.linalg.norm(lm[9] - lm[0]))
    return (rel / palm if palm > 1e-6 else rel * 0).reshape(-1)


def sequence_features(frames: Sequence[dict], landmarks: bool) -> np.ndarray:
    """(n, d) features of a moving sign's frames: shape (with landmarks), path about its mean, fist."""
    pos = np.array([f["position"] for f in frames], dtype=np.float64)
    path = (pos - pos.mean(axis=0)) / POSITION_SCALE * POSITION_WEIGHT
    closed = np.array([[CLOSED_WEIGHT if f["closed"] else 0.0] for f in frames])
    parts = [path, closed]
    if landmarks:
        parts.insert(0, np.array([shape_features(f["landmarks"]) for f in frames]))
    return np.hstack(parts)


def path_extent(positions: Any) -> float:
    """How far the hand moves during a sign: the RMS distance (m) of its positions from their mean."""
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    return float(np.sqrt(np.mean(np.sum((p - p.mean(axis=0)) ** 2, axis=1))))


def similar_extent(query: float, example: float) -> bool:
    """A moving sign made half or twice as large is still the sign; a still hand is not a sign that moves (nor
    the other way round). Centring the path removes its size from the features, so this gate puts it back
    (our choice: a factor of 2.5, with 0.5-2 cm for tracking noise)."""
    return example / 2.5 - 0.005 <= query <= example * 2.5 + 0.02


def resample(t: Sequence[float], x: np.ndarray, n: int = POINTS) -> np.ndarray:
    """``x`` (k, d) at times ``t`` linearly resampled to ``n`` evenly spaced times over the same span."""
    t = np.asarray(t, dtype=np.float64)
    grid = np.linspace(t[0], t[-1], n)
    i = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, len(t) - 2) if len(t) > 1 else np.zeros(n, int)
    if len(t) == 1:
        return np.ascontiguousarray(np.repeat(x[:1], n, axis=0))
    w = ((grid - t[i]) / (t[i + 1] - t[i]))[:, None]
    return np.ascontiguousarray(x[i] * (1 - w) + x[i + 1] * w)


def static_features(frames: Sequence[dict]) -> np.ndarray:
    """(1, 60): the mean shape of a held hand."""
    return np.mean([shape_features(f["landmarks"]) for f in frames], axis=0).reshape(1, -1)


def dtw_distances(query: np.ndarray, series: list[np.ndarray]) -> np.ndarray:
    """DTW distance (dtaidistance, C; band ``BAND``) of ``query`` to each of ``series``, per frame of a path
    (divided by √POINTS, so a static shape's distance is its Euclidean distance)."""
    from dtaidistance import dtw_ndim

    if not series:
        return np.zeros(0)
    if len(query) == 1:  # a held shape against held shapes: Euclidean (DTW of single frames)
        return np.array([float(np.linalg.norm(query[0] - s[0])) for s in series])
    block = ((0, 1), (1, 1 + len(series)))
    d = dtw_ndim.distance_matrix_fast([query, *series], block=block, compact=True, window=BAND, parallel=False)
    return np.asarray(d, dtype=np.float64) / math.sqrt(len(query))


# -- the book of signs (per user, crash-safe) ------------------------------------------------------------
@dataclass
class LoadReport:
    """What ``SignBook.load`` found damaged (``records.Damage``)."""

    dropped_records: int = 0
    dropped_bytes: int = 0
    problems: list[str] = field(default_factory=list)


class SignBook:
    """A user's examples, in ``<dir>/signs.rec``: appended one fsynced record at a time (``forget`` appends a
    record too, so nothing is rewritten in place)."""

    def __init__(self, directory: str | os.PathLike) -> None:
        self.dir = Path(directory)
        self.path = self.dir / FILE_NAME
        self.examples: dict[str, list[Example]] = {}
        self.report = LoadReport()
        self._good_end = 0
        self.load()

    def load(self) -> "SignBook":
        self.examples, self.report = {}, LoadReport()
        if not self.path.exists():
            self._good_end = 0
            return self
        data = self.path.read_bytes()
        recs, self._good_end = records.read_records(data, self.report, MAGIC, "signs")
        for rec in recs:
            if rec["type"] == "example":
                try:
                    ex = Example(rec["word"], bool(rec["static"]), [float(v) for v in rec["t"]],
                                 list(rec["frames"]), float(rec.get("created", 0.0)))
                    check_example(ex)
                except (KeyError, TypeError, ValueError) as exc:
                    self.report.problems.append(f"example skipped: {exc}")
                    continue
                self.examples.setdefault(ex.word, []).append(ex)
            elif rec["type"] == "forget":
                self.examples.pop(rec.get("word"), None)
        return self

    def _append(self, rec: dict) -> None:
        data = records.encode_record(rec)  # encoded first: a record too large writes nothing
        self.dir.mkdir(parents=True, exist_ok=True)
        new = not self.path.exists() or self._good_end == 0
        with open(self.path, "r+b" if not new else "wb") as f:
            if new:
                f.write(MAGIC)
            else:
                f.truncate(self._good_end)  # a torn tail left by a crash is cut before the next record
                f.seek(self._good_end)
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
            self._good_end = f.tell()
        if new:
            records.fsync_dir(self.dir)

    def add(self, example: Example) -> None:
        check_example(example)
        self._append(example.to_record())
        self.examples.setdefault(example.word, []).append(example)

    def forget(self, word: str) -> int:
        """Forget every example of ``word``; returns how many there were."""
        n = len(self.examples.get(word, []))
        if n:
            self._append({"type": "forget", "word": word})
            del self.examples[word]
        return n

    def all(self) -> list[Example]:
        return [ex for exs in self.examples.values() for ex in exs]


def user_dir(user: str, data_dir: str | None = None) -> Path:
    check_id(user, "user")
    return Path(data_dir) if data_dir else Path("data") / "users" / user


# -- the classifier (pure) -------------------------------------------------------------------------------
@dataclass(frozen=True)
class Match:
    word: str | None       # the command, or None (rejected)
    nearest: str | None    # the nearest word, accepted or not
    distance: float
    threshold: float

    @property
    def confidence(self) -> float:
        return max(0.0, min(1.0, 1.0 - self.distance / self.threshold)) if self.word else 0.0


@dataclass(frozen=True)
class ClassifierConfig:
    # our choice, measured on the simulated signer of tests/ui_buttons/test_signs.py (seeds 0-3): 3 × accepted
    # 99-100 % of held-out examples and 0 of 160 random movements; 2.5 × accepted 94-100 %
    threshold_factor: float = 3.0   # × the median leave-one-out distance of the examples to their own word's
    min_threshold: float = 0.3      # never under this (examples nearly identical: tracking noise; our choice)
    default_threshold: float = 1.5  # no word with two examples yet (our choice)


class SignClassifier:
    """Nearest-neighbour DTW over the examples, per kind (moving with or without landmarks, static)."""

    def __init__(self, examples: Iterable[Example], config: ClassifierConfig | None = None) -> None:
        self.config = config or ClassifierConfig()
        self.examples = list(examples)
        # (static, landmarks) → (words, features, durations, path extents)
        self.groups: dict[tuple[bool, bool], tuple[list[str], list[np.ndarray], list[float], list[float]]] = {}
        for ex in self.examples:
            key = (ex.static, ex.has_landmarks)
            words, feats, durs, extents = self.groups.setdefault(key, ([], [], [], []))
            words.append(ex.word)
            feats.append(self.features(ex.t, ex.frames, ex.static, ex.has_landmarks))
            durs.append(max(ex.duration, 1e-3))
            extents.append(path_extent([f["position"] for f in ex.frames]))
        self.thresholds = self._thresholds()

    @staticmethod
    def features(t: Sequence[float], frames: Sequence[dict], static: bool, landmarks: bool) -> np.ndarray:
        if static:
            return static_features(frames)
        return resample(t, sequence_features(frames, landmarks))

    def _thresholds(self) -> dict[str, float]:
        """One threshold per kind of sign (static; moving with landmarks; moving path alone):
        ``threshold_factor`` × the median leave-one-out nearest distance of its examples to their own word's
        (pooled over the kind's words: three examples of one word say too little alone), at least
        ``min_threshold``; a kind without a word of two examples gets ``default_threshold``."""
        c = self.config
        out: dict[str, float] = {}
        for words, feats, _, _ in self.groups.values():
            loo = []
            for i, (w, f) in enumerate(zip(words, feats)):
                same = [feats[j] for j, v in enumerate(words) if v == w and j != i]
                if same:
                    loo.append(float(dtw_distances(f, same).min()))
            thr = max(c.min_threshold, c.threshold_factor * float(np.median(loo))) if loo else c.default_threshold
            for w in words:
                out[w] = thr
        return out

    @property
    def words(self) -> list[str]:
        return sorted(self.thresholds)

    def durations(self, landmarks: bool) -> list[float]:
        """The moving examples' durations (s) for live frames with (or without) landmarks."""
        return sorted(set(round(d, 2) for d in self.groups.get((False, landmarks), _EMPTY)[2]))

    def classify(self, query: np.ndarray, static: bool, landmarks: bool,
                 duration: float | None = None, extent: float | None = None) -> Match:
        """The nearest example of the kind. For a moving query, ``duration`` (s) keeps the examples it is
        0.8..1.25 × of, ``extent`` (m, ``path_extent``) those of a comparable size (``similar_extent``)."""
        words, feats, durs, extents = self.groups.get((static, landmarks), _EMPTY)
        idx = [i for i, d in enumerate(durs)
               if static or ((duration is None or min(SCALES) <= duration / d <= max(SCALES) + 1e-9)
                             and (extent is None or similar_extent(extent, extents[i])))]
        if not idx:
            return Match(None, None, math.inf, math.inf)
        d = dtw_distances(query, [feats[i] for i in idx])
        k = int(np.argmin(d))
        word, dist = words[idx[k]], float(d[k])
        thr = self.thresholds[word]
        return Match(word if dist < thr else None, word, dist, thr)

    def classify_example(self, ex: Example) -> Match:
        return self.classify(self.features(ex.t, ex.frames, ex.static, ex.has_landmarks), ex.static,
                             ex.has_landmarks, None if ex.static else ex.duration,
                             path_extent([f["position"] for f in ex.frames]))


# -- live recognition (pure, time injected) --------------------------------------------------------------
@dataclass(frozen=True)
class RecogniserConfig:
    every: float = 0.1         # s between two looks at the window (our choice)
    refractory: float = 1.0    # s after a command before the next (our choice)
    stale: float = 0.3         # s without a hand: the window starts again
    # s a static shape is held to count: on the simulated signer (seeds 10-13, sbd bench press's sign figures,
    # docs/COMMANDS.md §5) 0.4 s took 9 shapes of 16 min of random movement for a sign, 0.6 s 4, 0.8 s 1, while the
    # live recogniser still got 212 of 216 held-out signs (its shapes are held 0.8-1.2 s)
    hold: float = 0.8
    still: float = 0.02        # m: a held shape moves less than this from its mean (else it is a moving sign)
    span_step: float = 1.15    # windows tried: spans from 0.8 × the shortest example to 1.25 × the longest,
    #                            each this factor longer than the last (our choice)


def window_spans(durations: Sequence[float], step: float) -> list[float]:
    """The window lengths (s) to try for moving examples of ``durations``."""
    if not durations:
        return []
    span, top, out = min(durations) * min(SCALES), max(durations) * max(SCALES), []
    while span < top * step:
        out.append(span)
        span *= step
    return out


class SignRecogniser:
    """Frames in (``add``), commands out (``step``): windows of the last frames against the examples."""

    def __init__(self, classifier: SignClassifier, config: RecogniserConfig | None = None) -> None:
        self.classifier = classifier
        self.config = config or RecogniserConfig()
        c = self.config
        # per frame: time, position, closed, shape (None without landmarks) — shapes computed once, on arrival
        self.frames: deque[tuple[float, np.ndarray, float, np.ndarray | None]] = deque()
        self.spans = {lm: window_spans(classifier.durations(lm), c.span_step) for lm in (True, False)}
        self.keep = max(self.spans[True] + self.spans[False] + [c.hold]) + 0.2
        self.static_words = set(classifier.groups.get((True, True), _EMPTY)[0])
        self.quiet_until = -math.inf
        self.last_look = -math.inf
        self.fired_static: str | None = None  # the static sign that fired and is maybe still held
        self.last_frame: float | None = None  # the time of the latest frame (in a refractory time or not)
        self.counts = {"frames": 0, "looks": 0, "commands": 0, "no_sign": 0}
        self.last: Match | None = None

    def renewed(self, classifier: SignClassifier) -> "SignRecogniser":
        """A recogniser of ``classifier``'s signs that goes on from this one's window and refractory time (signs
        taught while a sign is being made do not lose it)."""
        new = SignRecogniser(classifier, self.config)
        new.frames, new.quiet_until, new.fired_static = deque(self.frames), self.quiet_until, self.fired_static
        new.last_look, new.counts, new.last_frame = self.last_look, dict(self.counts), self.last_frame
        return new

    def add(self, t: float, frame: dict) -> None:
        last, self.last_frame = self.last_frame, t  # every frame, also those of the refractory time
        if last is not None and (t <= last or t - last > self.config.stale):
            self.frames.clear()  # time went back or the hand was lost: a new window
            self.fired_static = None  # a hand that was lost has left the shape that fired: it may fire again
        if t < self.quiet_until:  # the rest of a sign that fired is no new sign: the window starts after it
            return
        shape = shape_features(frame["landmarks"]) if "landmarks" in frame else None
        self.frames.append((t, np.asarray(frame["position"], dtype=np.float64),
                            CLOSED_WEIGHT if frame["closed"] else 0.0, shape))
        self.counts["frames"] += 1
        while self.frames[-1][0] - self.frames[0][0] > self.keep:
            self.frames.popleft()

    def _tail(self, span: float) -> list[tuple[float, np.ndarray, float, np.ndarray | None]] | None:
        if not self.frames or self.frames[-1][0] - self.frames[0][0] < span * 0.95:
            return None
        end = self.frames[-1][0]
        picked = [f for f in self.frames if f[0] >= end - span - 1e-9]
        return picked if len(picked) >= 4 else None

    def _moving(self, tail: list, landmarks: bool) -> np.ndarray:
        """``sequence_features`` of a tail, from the per-frame parts kept on arrival, resampled."""
        pos = np.array([f[1] for f in tail])
        parts = [(pos - pos.mean(axis=0)) / POSITION_SCALE * POSITION_WEIGHT, np.array([[f[2]] for f in tail])]
        if landmarks:
            parts.insert(0, np.array([f[3] for f in tail]))
        return resample([f[0] for f in tail], np.hstack(parts))

    def step(self, now: float) -> Match | None:
        """A recognised command at ``now`` (the frames' clock), or None."""
        c = self.config
        if now - self.last_look < c.every or not self.frames:
            return None
        self.last_look = now
        if now < self.quiet_until or now - self.frames[-1][0] > c.stale:
            return None
        self.counts["looks"] += 1
        landmarks = all(f[3] is not None for f in self.frames)
        found: list[Match] = []
        tail = self._tail(c.hold) if landmarks and self.static_words else None
        if tail is not None:
            pos = np.array([f[1] for f in tail])
            if np.linalg.norm(pos - pos.mean(axis=0), axis=1).max() < c.still:  # held, not moving
                m = self.classifier.classify(np.mean([f[3] for f in tail], axis=0).reshape(1, -1), True, True)
                if self.fired_static is not None and m.word != self.fired_static:
                    self.fired_static = None  # the hand left the shape that fired: it may fire again
                if m.word is not None and m.word == self.fired_static:
                    m = Match(None, m.nearest, m.distance, m.threshold)  # still held: once is enough
                found.append(m)
            else:
                self.fired_static = None
        for span in self.spans[landmarks]:
            tail = self._tail(span)
            if tail is not None:
                found.append(self.classifier.classify(self._moving(tail, landmarks), False, landmarks,
                                                      tail[-1][0] - tail[0][0], path_extent([f[1] for f in tail])))
        if not found:
            return None
        # the accepted match furthest inside its threshold; else the nearest rejected one (for status)
        best = min(found, key=lambda m: (m.word is None, m.distance / m.threshold))
        self.last = best
        if best.word is None:
            self.counts["no_sign"] += 1
            return None
        self.counts["commands"] += 1
        self.quiet_until = now + c.refractory
        self.frames.clear()
        if best.word in self.static_words:
            self.fired_static = best.word
        return best


# -- the service -----------------------------------------------------------------------------------------
@dataclass
class SignsOptions(CommonOptions):
    entity: str = option("hand", "the hand whose hand/<entity> is watched", id=True)
    user: str = option("default", "whose signs (data/users/<user>/signs.rec)", id=True)
    data_dir: str | None = option(None, "where the user's signs live (default data/users/<user>)")
    robot: str | None = option(None, "the robot the commands are for (ui/command robot)", id=True)
    rate: float = option(20.0, "Hz of the look at the window (a look at most every 0.1 s)", gt=0)
    threshold_factor: float = option(3.0, "reject: × the median leave-one-out distance of the examples",
                                     gt=0)
    min_threshold: float = option(0.3, "reject: the threshold is at least this", gt=0)
    refractory: float = option(1.0, "s after a command before the next", ge=0)


class SignsService(Service):
    """``sbd run signs``: the user's signs on ``hand/<entity>`` → ``ui/command`` (source ``sign``)."""

    name = "signs"
    Options = SignsOptions

    def __init__(self, options: SignsOptions) -> None:
        self.rate_hz = options.rate
        super().__init__(options)
        self.book = SignBook(user_dir(options.user, options.data_dir))
        self._mtime = self._stat()
        self._lock = threading.Lock()
        self.recogniser = self._make_recogniser()
        self.published = 0
        self.reloads = 0
        self._looked_at = 0
        self.hands = 0  # valid hand messages received (malformed ones are the bus's: status rejected)

    def default_id(self) -> str:
        return self.options.user

    def _stat(self) -> float | None:
        try:
            return self.book.path.stat().st_mtime_ns
        except FileNotFoundError:
            return None

    def _classifier(self) -> SignClassifier:
        o = self.options
        return SignClassifier(self.book.all(), ClassifierConfig(o.threshold_factor, o.min_threshold))

    def _make_recogniser(self) -> SignRecogniser:
        return SignRecogniser(self._classifier(), RecogniserConfig(refractory=self.options.refractory))

    def setup(self) -> None:
        self.pub = self.publisher("ui/command")
        self.bus.subscribe("hand", self._on_hand, self.options.entity)
        self.log.info("%d signs of user %s: %s", len(self.book.examples), self.options.user,
                      ", ".join(sorted(self.book.examples)) or "none yet (sbd signs teach WORD)")

    def _on_hand(self, key: str, msg: dict) -> None:
        with self._lock:
            self.hands += 1
            self.recogniser.add(msg["t"], msg)

    def tick(self, now: float) -> None:
        mtime = self._stat()
        if mtime != self._mtime:  # taught (or forgotten) while running: the new signs count at once
            self._mtime = mtime
            self.book.load()
            clf = self._classifier()  # outside the lock: frames keep arriving meanwhile
            with self._lock:
                self.recogniser = self.recogniser.renewed(clf)
            self.reloads += 1
        with self._lock:
            r = self.recogniser
            if r.counts["frames"] == self._looked_at:  # nothing new since the last look
                return
            self._looked_at = r.counts["frames"]
            m = r.step(r.frames[-1][0])  # on the frames' own clock (the tracker's capture times)
        if m is None:
            return
        msg: dict[str, Any] = {"t": now, "command": m.word, "source": "sign", "confidence": m.confidence}
        if self.options.robot:
            msg["robot"] = self.options.robot
        self.pub.put(msg)
        self.published += 1
        self.log.info("sign %s (distance %.3f, threshold %.3f)", m.word, m.distance, m.threshold)

    def status(self) -> dict:
        r = self.recogniser
        return {"entity": self.options.entity, "user": self.options.user, "file": str(self.book.path),
                "words": {w: len(e) for w, e in sorted(self.book.examples.items())},
                "thresholds": {w: round(v, 4) for w, v in r.classifier.thresholds.items()},
                "hands": self.hands, "published": self.published, "reloads": self.reloads, **r.counts,
                "last": None if r.last is None else {"nearest": r.last.nearest, "distance": round(r.last.distance, 4),
                                                     "threshold": round(r.last.threshold, 4)},
                "damaged": self.book.report.problems[-5:]}


# -- sbd signs teach | ls | forget -----------------------------------------------------------------------
def record_example(next_frame: Callable[[float], dict | None], seconds: float, clock: Callable[[], float]
                   = time.monotonic) -> tuple[list[float], list[dict]]:
    """Frames for ``seconds`` from ``next_frame(timeout)`` (None when none came); times from the first frame's
    ``t``."""
    ts, frames = [], []
    end = clock() + seconds
    while (left := end - clock()) > 0:
        msg = next_frame(left)
        if msg is None:
            continue
        if ts and msg["t"] <= ts[-1]:
            continue
        ts.append(float(msg["t"]))
        frames.append({k: msg[k] for k in ("position", "closed", "landmarks") if k in msg})
    return [t - ts[0] for t in ts], frames


def teach(book: SignBook, word: str, next_frame: Callable[[float], dict | None], examples: int = 3,
          seconds: float = 1.5, static: bool = False, countdown: float = 2.0,
          say: Callable[[str], None] = print, clock: Callable[[], float] = time.monotonic,
          sleep: Callable[[float], None] = time.sleep) -> list[Example]:
    """Record ``examples`` examples of ``word`` and add them to ``book``; returns them."""
    check_id(word, "word")
    if word not in SPOKEN:
        say(f"note: {word!r} is not a command word ({', '.join(SPOKEN)}); receivers will ignore it")
    added = []
    for k in range(examples):
        say(f"example {k + 1} of {examples} of {word!r}: {'hold the shape' if static else 'make the sign'} "
            f"in {countdown:g} s")
        sleep(countdown)
        say("go")
        t, frames = record_example(next_frame, seconds, clock)
        ex = Example(word, static, t, frames, time.time())
        try:
            book.add(ex)
        except SignError as exc:
            say(f"example {k + 1} not kept: {exc}")
            continue
        added.append(ex)
        say(f"kept: {len(frames)} frames over {ex.duration:.2f} s")
    return added


def _cli_bus(a: argparse.Namespace):
    from common.bus import Bus, BusConfig

    return Bus(BusConfig(session=a.session, mode=a.mode, connect=list(a.connect or []),
                         listen=list(a.listen or [])))


def main(argv: list[str]) -> int:
    """``sbd signs teach WORD | ls | forget WORD``."""
    p = argparse.ArgumentParser(prog="sbd signs", description="Teach, list and forget your own hand signs "
                                "(docs/HANDS.md §5); `sbd run signs` recognises them.")
    p.add_argument("--user", default="default", help="whose signs (default: default)")
    p.add_argument("--data-dir", help="where the user's signs live (default data/users/<user>)")
    sub = p.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("teach", help="record examples of a sign from hand/<entity>")
    t.add_argument("word")
    t.add_argument("--examples", type=int, default=3, help="how many examples (default 3)")
    t.add_argument("--seconds", type=float, default=1.5, help="length of each example (default 1.5 s)")
    t.add_argument("--static", action="store_true", help="a held hand shape instead of a movement")
    t.add_argument("--countdown", type=float, default=2.0, help="s before each example (default 2)")
    t.add_argument("--entity", default="hand", help="the tracked hand (default hand)")
    t.add_argument("--session", default="default")
    t.add_argument("--mode", default="peer", choices=("peer", "client"))
    t.add_argument("--connect", action="append", metavar="EP")
    t.add_argument("--listen", action="append", metavar="EP")
    sub.add_parser("ls", help="the words and their examples")
    f = sub.add_parser("forget", help="forget every example of a word")
    f.add_argument("word")
    a = p.parse_args(argv)
    try:
        book = SignBook(user_dir(a.user, a.data_dir))
    except ValueError as exc:
        print(f"sbd signs: error: {exc}", file=sys.stderr)
        return 2
    if a.cmd == "ls":
        clf = SignClassifier(book.all())
        for word in sorted(book.examples):
            exs = book.examples[word]
            kinds = {"static" if e.static else ("moving, landmarks" if e.has_landmarks else "moving, path")
                     for e in exs}
            print(f"{word}: {len(exs)} examples ({', '.join(sorted(kinds))}), threshold "
                  f"{clf.thresholds[word]:.3f}")
        for problem in book.report.problems:
            print(f"# {problem}", file=sys.stderr)
        return 0
    if a.cmd == "forget":
        n = book.forget(a.word)
        print(f"forgot {n} examples of {a.word!r}" if n else f"no examples of {a.word!r}")
        return 0 if n else 1
    import queue

    frames: queue.Queue = queue.Queue()
    try:
        bus = _cli_bus(a)
    except (ConfigError, ValueError, ConnectionError) as exc:
        print(f"sbd signs: error: {exc}", file=sys.stderr)
        return 2
    try:
        bus.subscribe("hand", lambda key, msg: frames.put(msg), a.entity)

        def next_frame(timeout: float) -> dict | None:
            try:
                return frames.get(timeout=timeout)
            except queue.Empty:
                return None

        try:
            added = teach(book, a.word, next_frame, a.examples, a.seconds, a.static, a.countdown)
        except ValueError as exc:
            print(f"sbd signs: error: {exc}", file=sys.stderr)
            return 2
    finally:
        bus.close()
    for ex in added:  # each new example against all the others: would it be recognised?
        m = SignClassifier([e for e in book.all() if e is not ex]).classify_example(ex)
        print(f"  an example is nearest to {m.nearest!r} at {m.distance:.3f} (threshold {m.threshold:.3f}): "
              f"{'recognised' if m.word == a.word else 'not recognised'}")
    print(f"{len(added)} of {a.examples} examples of {a.word!r} kept in {book.path}")
    return 0 if added else 1
