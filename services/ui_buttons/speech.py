"""Spoken commands, offline: "hey record" → ``ui/command`` (docs/COMMANDS.md §3).

PocketSphinx (PyPI ``pocketsphinx``; its wheel bundles a US-English acoustic model and dictionary) listens with a
grammar of exactly the command phrases of :mod:`services.ui_buttons.words` ("hey" + a word, or "stop"), so no
word outside the vocabulary can be heard as one (PRESS, seed 003, listened with an open vocabulary and needed
homophone hacks). Each utterance is first cleaned of stationary noise (:func:`denoise`, log-MMSE). A grammar
alone forces every utterance into some command, so the command is kept only if

- a second decode, in which each command phrase is one "word" of a unigram language model beside
  :data:`FILLER_WORDS` (common English words, none of them a command word or "hey"), hears that utterance as
  exactly one command phrase and nothing else: speech that is not a command is better explained by filler words
  (a garbage model; ``command_logp``, ``filler_logp`` and ``garbage_lw`` set the balance); the phrase's
  posterior in that decode's lattice gives the confidence;
- optionally (``phone_check``, off by default), against a free phone loop: the grammar's path explains the
  speech nearly as well as the best phone sequence does (the log-likelihood ratio per frame over the command's
  words, ``llr`` ≥ ``min_llr``), the command's words cover the utterance's speech (``cover`` ≥ ``min_cover``)
  and the loop finds not many more sounds over the phrase's span than the phrase has (``phone_ratio`` ≤
  ``max_phone_ratio``): the checks before the garbage model, which now only cost commands;
- the utterance is short (≤ ``max_utterance_s``): a command is a second or so.

Utterances are cut by PocketSphinx's voice-activity endpointer. Audio is 16 kHz mono 16-bit. The thresholds were
chosen on Festival's voices with noise mixed in, on ``sbd bench speech --split tune``, and are reported on its
held-out ``test`` split (docs/COMMANDS.md §4).

Also here: :class:`Voice` says confirmations back through Festival or espeak-ng where one is installed (never an
error when none is), and :func:`synthesise` / :func:`mix_noise` make test and bench audio with Festival.
"""
from __future__ import annotations

import hashlib
import math
import os
import queue
import shutil
import subprocess
import tempfile
import threading
import wave
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Iterator, Sequence

import numpy as np
from scipy.special import exp1  # scipy is a dependency; imported with the module: the first call took 0.3 s

from common.config import check_fields, option
from services.ui_buttons.words import SPOKEN, WAKE, Command, CommandError, parse, phrases

RATE = 16000  # Hz: the bundled acoustic model's rate
FRAMES_PER_S = 100  # PocketSphinx's feature frames (10 ms)
_FILLERS = ("<", "[", "+")  # silence and noise "words" in a segmentation
_PHONE_SILENCE = "SIL"
_PHRASE_PREFIX = "cmd_"  # a command phrase as one word of the garbage model ("cmd_hey_record")
#: The garbage model's words: about 300 of the commonest English words, and words that rhyme with the wake word
#: (so that "they ..." or "say ..." is not heard as "hey ..."). The command words and "hey" are left out of it
#: where they occur (:class:`Recogniser`): only a whole command phrase may explain them.
FILLER_WORDS = tuple("""
the of and to a in is you that it he was for on are as with his they i at be this have from or one had by word
but not what all were we when your can said there use an each which she do how their if will other about out
many then them these so some her would make like him into time has look two more write go see number no way
could people my than first water been call who oil its now find long day did get come made may part over new
sound take only little work know place year live me give most very after thing our just name good sentence man
think say great where help through much before line too mean old any same tell boy follow came want show also
around form three small set put end does another well large must big even such because turn here why ask went
men read need land different home us try kind hand picture again change off air away animal house point page
letter mother answer found study still learn should america world high every near add food between own below
country plant last school father keep tree never start city earth eye light thought head under story saw left
few while along might close something seem hard open example begin life always those both paper together got
group often run important until children side feet car mile night walk white sea began grow took river four
carry state once book hear without second later miss idea enough eat face watch far really almost let above
girl sometimes mountain cut young talk soon list song being leave family please thank yes okay hello hi today
tomorrow yesterday morning evening nice fine they day say way may pay hay
""".split())


class SpeechError(RuntimeError):
    """Speech input cannot run (no pocketsphinx, no microphone, an unreadable WAV); the message says which."""


@dataclass(frozen=True)
class SpeechConfig:
    # the free phone loop's checks (off: behind the garbage model they rejected commands and no sentence the
    # garbage model let through on the tune split, and they cost a third of the decode; docs/COMMANDS.md §3):
    # grammar path vs free phones, per frame of the command's words, in thousands of the decoder's log units
    phone_check: bool = option(False)
    min_llr: float = option(-46.0, lt=0)  # commands -9 … -50 on the tune split
    min_cover: float = option(0.7, ge=0)  # the command's words / the utterance's speech frames
    max_phone_ratio: float = option(2.05, gt=0)  # phones the free loop finds over the phrase / its own
    max_utterance_s: float = option(3.0, gt=0)  # longer speech is not a command (ours: a command is ~1 s)
    pad_s: float = option(0.25, ge=0)  # audio kept around each utterance the endpointer found (ours)
    vad_mode: int = option(1, ge=0, le=3)  # the endpointer's aggressiveness, 0-3: 2 missed 2 in 100 fast short
    #                                        phrases in noise, 1 none (the tune split, docs/COMMANDS.md §4)
    vad_window_s: float = option(0.3, gt=0)  # the endpointer's decision window (PocketSphinx's default)
    # the garbage model (log10 unigram probabilities; the language weight scales them against the acoustics):
    # chosen on the tune split (docs/COMMANDS.md §4)
    command_logp: float = option(-1.5, lt=0)  # each command phrase (26 of them: at most log10(1/26) = -1.41)
    filler_logp: float = option(-4.5, lt=0)  # each filler word: lower lets fewer sentences win over a command
    garbage_lw: float = option(4.0, gt=0)  # the garbage decode's language weight (PocketSphinx's default 6.5)
    # log-MMSE noise suppression before both decodes (:func:`denoise`): the grammar alone 93 → 97/100 on the
    # tune split (docs/COMMANDS.md §4); 0 turns it off
    denoise_floor: float = option(0.05, ge=0, le=1)  # the least gain of a bin (-26 dB): less distorts the phones
    denoise_over: float = option(1.5, gt=0)  # the noise estimate's over-estimate (1.5: 1 gave 96/100, 2 97/100)

    def __post_init__(self) -> None:
        check_fields(self, ValueError, "SpeechConfig.{}")


@dataclass(frozen=True)
class Heard:
    """One utterance and what was decided about it. ``command`` is None when rejected (``reason`` says why)."""

    text: str  # the grammar's best phrase ("" when it found none)
    command: Command | None
    confidence: float  # 0..1; a command's is 0.5 + half its posterior in the garbage decode
    llr: float  # these three: 0 unless SpeechConfig.phone_check
    cover: float
    start_s: float  # within the stream
    end_s: float
    reason: str = ""
    phone_ratio: float = 0.0  # phones the free loop found over the phrase's span / the phrase's own phones


def _pocketsphinx():
    try:
        import pocketsphinx
    except ImportError as exc:  # pragma: no cover - pocketsphinx is a dependency
        raise SpeechError("speech needs the pocketsphinx package (pip install pocketsphinx)") from exc
    return pocketsphinx


class Recogniser:
    """The command recogniser (see the module docstring). Not thread-safe: one per listening thread."""

    def __init__(self, config: SpeechConfig | None = None) -> None:
        self.config = config or SpeechConfig()
        ps = _pocketsphinx()
        model = Path(ps.get_model_path()) / "en-us"
        self._ps = ps
        self.decoder = ps.Decoder(hmm=str(model / "en-us"), dict=str(model / "cmudict-en-us.dict"), lm=None,
                                  loglevel="FATAL")
        self.phrases = phrases()
        self._phones: dict[str, int] = {}  # phones per word of the grammar
        for text, _ in self.phrases:
            for w in text.split():
                pron = self.decoder.lookup_word(w)
                if pron is None:
                    raise SpeechError(f"speech: the word {w!r} is not in PocketSphinx's dictionary")
                self._phones[w] = len(pron.split())
        alternatives = " | ".join(text for text, _ in self.phrases)
        self.decoder.add_jsgf_string("commands", f"#JSGF V1.0;\ngrammar commands;\npublic <c> = {alternatives};\n")
        self.decoder.add_allphone_file("phones", str(model / "en-us-phone.lm.bin"))
        self._log = self.decoder.logmath
        # its own decoder: the language weight is the decoder's, and the grammar's decode is tuned at the default
        self.garbage = ps.Decoder(hmm=str(model / "en-us"), dict=str(model / "cmudict-en-us.dict"), lm=None,
                                  lw=self.config.garbage_lw, loglevel="FATAL")
        self._phrase_of = _add_garbage_model(self.garbage, [t for t, _ in self.phrases], self.config)
        self.counts = {"utterances": 0, "commands": 0, "rejected": 0}

    # -- one utterance -------------------------------------------------------------------------------------
    def _decode(self, search: str, pcm: bytes) -> tuple[str, list[tuple[str, int, int, float]]]:
        d = self.decoder
        d.activate_search(search)
        d.start_utt()
        d.process_raw(pcm, full_utt=True)
        d.end_utt()
        hyp = d.hyp()
        # the binding gives scores as probabilities; back to the decoder's log units (0 → far below any path)
        segs = [(s.word, s.start_frame, s.end_frame, self._log.log(s.ascore) if s.ascore > 0 else -1e12)
                for s in d.seg()]
        return (hyp.hypstr if hyp is not None else ""), segs

    def _garbage(self, pcm: bytes) -> list[str]:
        """The words the garbage model hears (a command phrase as its ``cmd_`` word), fillers and silence left out."""
        d = self.garbage
        d.start_utt()
        d.process_raw(pcm, full_utt=True)
        d.end_utt()
        return [s.word for s in d.seg() if not s.word.startswith(_FILLERS)]

    def utterance(self, pcm: np.ndarray, start_s: float = 0.0) -> Heard:
        """Decide one utterance (int16 samples at 16 kHz, a little silence around it helps)."""
        c = self.config
        pcm = np.asarray(pcm, dtype=np.int16)
        end_s = start_s + len(pcm) / RATE
        if c.denoise_floor > 0:
            pcm = denoise(pcm, floor=c.denoise_floor, over=c.denoise_over)
        self.counts["utterances"] += 1
        text, segs = self._decode("commands", pcm.tobytes())
        words = [s for s in segs if not s[0].startswith(_FILLERS)]
        if not words:
            return self._reject(text, start_s, end_s, "nothing like a command")
        garbage = self._garbage(pcm.tobytes())
        if len(garbage) != 1 or garbage[0] not in self._phrase_of:
            heard = " ".join(self._phrase_of.get(w, w) for w in garbage) or "nothing"
            return self._reject(text, start_s, end_s, f"other words: {heard!r}")
        hyp = self.garbage.hyp()
        # the phrase's posterior in the garbage decode's lattice: 0.5 when it barely won, 1 when nothing competed
        confidence = 0.5 + 0.5 * min(1.0, max(0.0, hyp.prob if hyp is not None else 0.0))
        llr = cover = phone_ratio = 0.0  # not measured unless phone_check
        if c.phone_check:
            _, phone_segs = self._decode("phones", pcm.tobytes())
            first, last = words[0][1], words[-1][2]
            frames = last - first + 1
            llr = (sum(s[3] for s in words) - _overlap(phone_segs, first, last)) / frames / 1000.0
            speech = sum(b - a + 1 for w, a, b, _ in phone_segs
                         if w != _PHONE_SILENCE and not w.startswith(_FILLERS))
            cover = frames / max(1, speech)
            found = sum(1 for w, a, b, _ in phone_segs if w != _PHONE_SILENCE and not w.startswith(_FILLERS)
                        and a <= last and b >= first)
            phone_ratio = found / max(1, sum(self._phones.get(w[0], 1) for w in words))
            seen = (llr, cover, confidence, phone_ratio)
            if llr < c.min_llr:
                return self._reject(text, start_s, end_s, f"unlike the phrase (llr {llr:.1f} < {c.min_llr:g})",
                                    *seen)
            if cover < c.min_cover:
                return self._reject(text, start_s, end_s, f"more speech than the phrase (cover {cover:.2f})", *seen)
            if phone_ratio > c.max_phone_ratio:
                return self._reject(text, start_s, end_s, f"more sounds than the phrase (×{phone_ratio:.2f})",
                                    *seen)
        seen = (llr, cover, confidence, phone_ratio)
        try:
            command = parse(text)
        except CommandError as exc:  # cannot happen with this grammar; never publish a non-command
            return self._reject(text, start_s, end_s, str(exc), *seen)
        self.counts["commands"] += 1
        return Heard(text, command, confidence, llr, cover, start_s, end_s, "", phone_ratio)

    def _reject(self, text: str, start_s: float, end_s: float, reason: str, llr: float = -math.inf,
                cover: float = 0.0, confidence: float = 0.0, phone_ratio: float = 0.0) -> Heard:
        self.counts["rejected"] += 1
        return Heard(text, None, confidence, llr, cover, start_s, end_s, reason, phone_ratio)

    # -- a stream ------------------------------------------------------------------------------------------
    def stream(self, chunks: Iterable[np.ndarray]) -> Iterator[Heard]:
        """Cut a stream of int16 chunks (any sizes) into utterances and decide each, as they end."""
        c = self.config
        ep = self._ps.Endpointer(window=c.vad_window_s, vad_mode=c.vad_mode, sample_rate=RATE)
        step = ep.frame_bytes // 2
        keep = int((c.max_utterance_s + 2 * c.pad_s + c.vad_window_s + 1.0) * RATE)
        history: deque[np.ndarray] = deque()  # the latest audio, to cut utterances (with their padding) from
        held, consumed = 0, 0  # samples in history; samples before history[0]
        pending = np.zeros(0, dtype=np.int16)
        in_speech, start = False, 0.0
        for chunk in chunks:
            chunk = np.asarray(chunk, dtype=np.int16).reshape(-1)
            history.append(chunk)
            held += len(chunk)
            while held - len(history[0]) > keep:
                consumed += len(history[0])
                held -= len(history.popleft())
            pending = np.concatenate([pending, chunk])
            while len(pending) >= step:
                frame, pending = pending[:step], pending[step:]
                ep.process(frame.tobytes())
                if ep.in_speech and not in_speech:
                    in_speech, start = True, ep.speech_start
                elif in_speech and not ep.in_speech:
                    in_speech = False
                    yield self._cut(history, consumed, start, ep.speech_end)
        if in_speech:
            yield self._cut(history, consumed, start, (consumed + held) / RATE)

    def _cut(self, history: deque[np.ndarray], consumed: int, start: float, end: float) -> Heard:
        c = self.config
        if end - start > c.max_utterance_s:
            self.counts["utterances"] += 1
            return self._reject("", start, end, f"too long for a command ({end - start:.1f} s)")
        audio = np.concatenate(list(history))
        a = max(0, int((start - c.pad_s) * RATE) - consumed)
        b = min(len(audio), int((end + c.pad_s) * RATE) - consumed)
        return self.utterance(audio[a:b], start)

    def wav(self, path: str | os.PathLike) -> list[Heard]:
        """Every utterance of a 16 kHz mono 16-bit WAV file."""
        return list(self.stream(wav_chunks(path)(threading.Event())))


def _add_garbage_model(decoder, phrase_texts: Sequence[str], config: SpeechConfig) -> dict[str, str]:
    """Add each phrase as one word and a unigram model of them and :data:`FILLER_WORDS` as the ``garbage``
    search (activated); the phrase of each such word."""
    phrase_of = {_PHRASE_PREFIX + t.replace(" ", "_"): t for t in phrase_texts}
    for word, text in phrase_of.items():
        decoder.add_word(word, " ".join(decoder.lookup_word(w) for w in text.split()), True)
    spoken = {*SPOKEN, WAKE}
    fillers = [w for w in dict.fromkeys(FILLER_WORDS) if w not in spoken and decoder.lookup_word(w) is not None]
    lines = ["\\data\\", f"ngram 1={len(fillers) + len(phrase_of) + 2}", "", "\\1-grams:",
             f"{config.filler_logp:.4f} </s>", "-99 <s>"]
    lines += [f"{config.filler_logp:.4f} {w}" for w in fillers]
    lines += [f"{config.command_logp:.4f} {w}" for w in phrase_of] + ["", "\\end\\", ""]
    with tempfile.NamedTemporaryFile("w", suffix=".arpa", delete=False) as f:  # PocketSphinx reads LMs from files
        f.write("\n".join(lines))
    try:
        decoder.add_lm_file("garbage", f.name)
    finally:
        os.unlink(f.name)
    decoder.activate_search("garbage")
    return phrase_of


def _overlap(segs: list[tuple[str, int, int, float]], first: int, last: int) -> float:
    """The score of ``segs`` within frames first..last (a segment cut by the range counts pro rata)."""
    total = 0.0
    for _, a, b, score in segs:
        shared = min(b, last) - max(a, first) + 1
        if shared > 0:
            total += score * shared / (b - a + 1)
    return total


def denoise(pcm: np.ndarray, floor: float = 0.05, over: float = 1.5, alpha: float = 0.98,
            quiet_share: float = 0.1) -> np.ndarray:
    """``pcm`` (int16, 16 kHz) with stationary noise suppressed: the log-spectral-amplitude MMSE estimator
    (Ephraim and Malah 1985) with the decision-directed a-priori SNR (``alpha``), on 32 ms frames at half overlap.
    The noise spectrum is the mean of the quietest ``quiet_share`` of the frames (×``over``), so an utterance
    with a little silence around it (the endpointer's padding) carries its own estimate; each bin keeps at least
    ``floor`` of its amplitude (a deep cut distorts the phones more than the noise does)."""
    n, hop = 512, 256
    x = np.asarray(pcm, dtype=np.float64).reshape(-1)
    if len(x) == 0:
        return np.asarray(pcm, dtype=np.int16)
    window = np.sqrt(np.hanning(n + 1)[:n])  # sqrt-Hann analysis and synthesis: overlap-add sums to 1
    padded = np.concatenate([np.zeros(n), x, np.zeros(n + (-len(x)) % hop)])
    starts = np.arange(0, len(padded) - n + 1, hop)
    spectra = np.fft.rfft(padded[starts[:, None] + np.arange(n)] * window, axis=1)
    power = np.abs(spectra) ** 2
    quiet = np.argsort(power.sum(axis=1))[:max(3, int(quiet_share * len(power)))]
    noise = power[quiet].mean(axis=0) * over + 1e-9
    gain, last_snr = np.ones(power.shape[1]), np.ones(power.shape[1])
    for t in range(len(power)):
        snr = np.minimum(power[t] / noise, 1e4)  # a-posteriori SNR
        prior = np.maximum(alpha * gain ** 2 * last_snr + (1 - alpha) * np.maximum(snr - 1, 0), 1e-3)
        v = np.maximum(prior / (1 + prior) * snr, 1e-8)
        gain = np.clip(prior / (1 + prior) * np.exp(0.5 * exp1(v)), floor, 1.0)
        spectra[t] *= gain
        last_snr = snr
    frames = np.fft.irfft(spectra, n=n, axis=1) * window
    y = np.zeros(len(padded))
    for i, start in enumerate(starts):
        y[start:start + n] += frames[i]
    return np.clip(np.round(y[n:n + len(x)]), -32768, 32767).astype(np.int16)


# -- audio in ----------------------------------------------------------------------------------------------
def read_wav(path: str | os.PathLike) -> np.ndarray:
    """The samples of a 16 kHz mono 16-bit WAV; :class:`SpeechError` naming what differs."""
    try:
        with wave.open(str(path), "rb") as w:
            if w.getnchannels() != 1 or w.getsampwidth() != 2 or w.getframerate() != RATE:
                raise SpeechError(f"{path}: need 16 kHz mono 16-bit PCM, got {w.getframerate()} Hz, "
                                  f"{w.getnchannels()} channel(s), {8 * w.getsampwidth()} bit")
            return np.frombuffer(w.readframes(w.getnframes()), dtype="<i2").astype(np.int16)
    except (OSError, wave.Error, EOFError) as exc:
        raise SpeechError(f"{path}: not a readable WAV file ({exc})") from exc


def write_wav(path: str | os.PathLike, pcm: np.ndarray) -> None:
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(RATE)
        w.writeframes(np.asarray(pcm, dtype="<i2").tobytes())


def microphone(device: str | None, stop: threading.Event, block_s: float = 0.1) -> Iterator[np.ndarray]:
    """Blocks of int16 samples from a microphone through ``sounddevice`` (an optional extra) until ``stop``.
    ``device``: a sounddevice name or index (None: the default input)."""
    try:
        import sounddevice as sd
    except (ImportError, OSError) as exc:  # OSError: PortAudio's library is missing
        raise SpeechError(f"a microphone needs the sounddevice package and PortAudio "
                          f"(pip install 'sbd[mic]'): {exc}") from exc
    blocks: queue.Queue[np.ndarray] = queue.Queue(maxsize=100)
    dev: str | int | None = int(device) if device is not None and device.isdigit() else device

    def callback(indata, frames, time_info, status) -> None:  # PortAudio's thread: hand over, never block
        try:
            blocks.put_nowait(indata[:, 0].copy())
        except queue.Full:
            pass  # the recogniser fell behind: drop audio rather than grow without bound

    try:
        stream = sd.InputStream(samplerate=RATE, channels=1, dtype="int16", device=dev,
                                blocksize=int(RATE * block_s), callback=callback)
    except Exception as exc:  # sounddevice raises PortAudioError / ValueError for a bad device
        raise SpeechError(f"option 'mic': cannot open {device or 'the default input'}: {exc}") from exc
    with stream:
        while not stop.is_set():
            try:
                yield blocks.get(timeout=0.2)
            except queue.Empty:
                continue


# -- voices out ----------------------------------------------------------------------------------------------
class Voice:
    """Says short confirmations through Festival or espeak-ng, whichever is installed (``engine`` "auto"), in
    the background; says nothing, and never fails, when neither is (or ``engine`` is "off")."""

    ENGINES = ("auto", "festival", "espeak-ng", "off")

    def __init__(self, engine: str = "auto") -> None:
        if engine not in self.ENGINES:
            raise ValueError(f"voice {engine!r} is not one of {', '.join(self.ENGINES)}")
        found = [e for e in ("festival", "espeak-ng") if shutil.which(e)]
        self.engine = None if engine == "off" else (found[0] if engine == "auto" and found else
                                                     engine if engine in found else None)
        self._busy: subprocess.Popen | None = None
        self.said = 0
        self.skipped = 0  # confirmations dropped: still speaking the previous one, or no engine

    def say(self, text: str) -> bool:
        """Start saying ``text``; False if it was skipped."""
        if self.engine is None or (self._busy is not None and self._busy.poll() is None):
            self.skipped += 1
            return False
        args = ["festival", "--tts"] if self.engine == "festival" else ["espeak-ng", text]
        try:
            self._busy = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                          stderr=subprocess.DEVNULL)
            if self.engine == "festival":
                self._busy.stdin.write(text.encode() + b"\n")  # type: ignore[union-attr]
            self._busy.stdin.close()  # type: ignore[union-attr]
        except OSError:
            self.skipped += 1
            return False
        self.said += 1
        return True

    def close(self) -> None:
        if self._busy is not None and self._busy.poll() is None:
            self._busy.terminate()
            try:
                self._busy.wait(2)
            except subprocess.TimeoutExpired:
                self._busy.kill()


# -- test and bench audio ---------------------------------------------------------------------------------------
#: Debian's Festival voices (apt: festvox-us-slt-hts, festvox-kallpc16k) by short name → Festival's command.
FESTIVAL_VOICES = {"slt": "voice_cmu_us_slt_arctic_hts", "kal": "voice_kal_diphone"}


def festival_available(voices: Sequence[str] = tuple(FESTIVAL_VOICES)) -> bool:
    """True if Festival and these voices are installed."""
    if not shutil.which("festival"):
        return False
    roots = [Path("/usr/share/festival/voices"), Path("/usr/lib/festival/voices")]
    names = {"slt": "cmu_us_slt_arctic_hts", "kal": "kal_diphone"}
    return all(any(root.glob(f"*/{names[v]}") for root in roots) for v in voices)


def synthesise(items: Sequence[tuple[str, str, float]], cache_dir: str | os.PathLike,
               timeout: float = 600.0) -> list[Path]:
    """Say each ``(text, voice, speed)`` with Festival as a 16 kHz WAV under ``cache_dir`` (named by a hash of
    the three, so a phrase is synthesised once), the missing ones in one Festival run (its start-up dominates a
    single phrase). ``speed`` 1 is the voice's own; 1.25 is a quarter faster."""
    out = Path(cache_dir)
    out.mkdir(parents=True, exist_ok=True)
    lines = ["(define (sbd-say text file) (let ((u (utt.synth (eval (list 'Utterance 'Text text)))))"
             " (utt.wave.resample u 16000) (utt.save.wave u file 'riff)))"]
    paths: list[Path] = []
    current, todo = None, []
    for text, voice, speed in items:
        if voice not in FESTIVAL_VOICES:
            raise ValueError(f"voice {voice!r} is not one of {', '.join(FESTIVAL_VOICES)}")
        if not (speed > 0 and math.isfinite(speed)):
            raise ValueError(f"speed {speed!r} must be a positive number")
        if any(ch in text for ch in '"\\'):
            raise ValueError(f"text {text!r}: no quotes or backslashes")
        path = out / (hashlib.sha1(f"{voice}|{speed:.4f}|{text}".encode()).hexdigest()[:16] + ".wav")
        paths.append(path)
        if path.exists() or path in todo:
            continue
        todo.append(path)
        if voice != current:
            lines.append(f"({FESTIVAL_VOICES[voice]})")
            if voice == "slt":
                lines.append("(define sbd-hts-params hts_engine_params)")
            current = voice
        if voice == "slt":  # an HTS voice: the engine's own speaking rate
            lines.append(f'(set! hts_engine_params (append sbd-hts-params (list (list "-r" {speed}))))')
        else:  # a diphone voice: Festival's duration stretch
            lines.append(f"(Parameter.set 'Duration_Stretch {1.0 / speed:.4f})")
        lines.append(f'(sbd-say "{text}" "{path}.part")')
    if not todo:
        return paths
    with tempfile.NamedTemporaryFile("w", suffix=".scm", delete=False) as script:
        script.write("\n".join(lines) + "\n")
    try:
        done = subprocess.run(["festival", "-b", script.name], capture_output=True, text=True, timeout=timeout)
    finally:
        os.unlink(script.name)
    for path in todo:  # complete files only: a killed run leaves no half WAV in the cache
        part = Path(f"{path}.part")
        if part.exists():
            part.replace(path)
    missing = [p for p in todo if not p.exists()]
    if done.returncode != 0 or missing:
        raise SpeechError(f"festival failed ({done.returncode}): {done.stderr.strip()[-300:]}")
    return paths


def mix_noise(pcm: np.ndarray, snr_db: float, rng: np.random.Generator, pad_s: float = 0.5) -> np.ndarray:
    """``pcm`` with ``pad_s`` of silence each side and white noise at ``snr_db`` below the speech's power."""
    x = np.asarray(pcm, dtype=np.float64)
    power = float(np.mean(x ** 2)) if len(x) else 0.0
    pad = np.zeros(int(pad_s * RATE))
    y = np.concatenate([pad, x, pad])
    y = y + rng.normal(0.0, math.sqrt(power / 10 ** (snr_db / 10)), len(y))
    return np.clip(np.round(y), -32768, 32767).astype(np.int16)


class Listener:
    """Runs a :class:`Recogniser` over ``chunks`` on its own thread and calls ``on_heard`` for each utterance
    (a command or a reject); ``on_end`` once the source ends or fails (``None`` or the error)."""

    def __init__(self, chunks: Callable[[threading.Event], Iterable[np.ndarray]], on_heard: Callable[[Heard], None],
                 on_end: Callable[[Exception | None], None], config: SpeechConfig | None = None) -> None:
        self.recogniser = Recogniser(config)
        self._chunks = chunks
        self._on_heard, self._on_end = on_heard, on_end
        self.stop_event = threading.Event()
        self.thread = threading.Thread(target=self._run, name="speech", daemon=True)

    def start(self) -> None:
        self.thread.start()

    def _run(self) -> None:
        error: Exception | None = None
        try:
            for heard in self.recogniser.stream(self._chunks(self.stop_event)):
                self._on_heard(heard)
                if self.stop_event.is_set():
                    break
        except Exception as exc:  # reported to the owner, who logs it; the service keeps running
            error = exc
        self._on_end(error)

    def stop(self, timeout: float = 5.0) -> None:
        self.stop_event.set()
        self.thread.join(timeout)


def wav_chunks(path: str | os.PathLike, block: int = 4096) -> Callable[[threading.Event], Iterator[np.ndarray]]:
    """A :class:`Listener` source: the WAV's samples in blocks (read at once, so a bad file fails at start)."""
    pcm = read_wav(path)

    def chunks(stop: threading.Event) -> Iterator[np.ndarray]:
        for i in range(0, len(pcm), block):
            if stop.is_set():
                return
            yield pcm[i:i + block]
        yield np.zeros(int(0.5 * RATE), dtype=np.int16)  # trailing silence: the last utterance ends

    return chunks
