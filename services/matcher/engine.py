"""The matcher's pure per-tick core: recording, matching, targets, actions, feedback (no Zenoh, time injected).

The service calls, by the mode it follows (docs/WIRE.md §7):

- start-up: ``MatcherEngine(config, store)`` then ``load_from_store(now)`` (recovers crashed recordings);
- entering ``record``: ``start_recording(now)``; every tick: ``record_tick(now, leader, follower, actions)``;
  leaving ``record``: ``commit_recording(now)`` (the new dataset joins the training data);
- entering ``play``: ``start_play(now)``; every tick: ``play_tick(now, leader, follower)`` → target or None,
  then ``pop_actions()`` → actions to publish now; leaving ``play``: ``stop_play()``;
- ``ui/event``: ``approve(now)``, ``disapprove(now)``, ``undo(now)``, ``reset(now)``; ``action`` events while
  recording are passed to ``record_tick`` of the next tick;
- queryables: ``status()``, ``datasets_info()``, ``reset(now)``, ``swap(name)``, ``export(name)``,
  ``import_(data, now)``.

States: planar ``(x, y, theta)``; joints ``{name: [...], position: [...]}``. The follower state while recording is
the teacher's (``--teacher``), while playing the robot's own.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from common.geometry import wrap_angle

from . import algorithms
from .datasets import MIRROR_SUFFIX, Dataset, DatasetError, DatasetStore, DatasetWriter, LoadReport, StoreConfig, \
    export_dataset, mirrored, parse_export, stamp_name, state_vector
from .features import PLANAR_MIRROR, FeatureConfig, FeatureExtractor, Normaliser, batch_features, feature_names
from .search import DataIndex, SearchConfig, WindowedSearch
from .selection import Reinforcement, ReinforcementConfig

Target = dict[str, Any]
_PLANAR_ANGLES = np.array([False, False, True, False, False, True])  # rel and delta: which wrap
_PLANAR_ANGLES.flags.writeable = False


# The live window compared, s, by features. Both seeds used 1 s; on the floor (planar) ours is half that: from the
# 25–65 s demonstrations people give, the robot's motion keeps more of the demonstrated style with a half-second
# window (docs/ALGORITHMS.md §4.3). The spines' dance keeps seed 001's second.
WINDOW_S = {"planar": 0.5, "joints": 1.0}
# Discrete actions are chosen on 1 s (the seeds' window) whatever the window: when to act wants the longer context
# (a half-second window sent them at the wrong moments more often: docs/ALGORITHMS.md §4.3).
ACTION_WINDOW_S = 1.0


class EngineError(ValueError):
    """A call that does not fit the engine's state or data; the message names what is at fault."""


@dataclass
class MatcherConfig:
    features: str = "planar"         # "planar" (seed 000) or "joints" (seed 001)
    rate: float = 40.0               # tick rate, Hz (seeds 000 and 001)
    window_s: float | None = None    # live window compared, s; None: the features' own (WINDOW_S)
    action_window_s: float | None = None  # window discrete actions are chosen on, s; None: ACTION_WINDOW_S
    recompute_s: float = 5.0         # exact refresh of the cost vector, s (docs/ALGORITHMS.md §1.3; ours)
    amortised_refresh: bool = True   # refresh without a blocking recompute (see search.py); ours
    velocity_alpha: float = 0.5      # smoothing of finite-difference velocities; ours ("lightly filtered", 000)
    group_weights: dict[str, float] = field(default_factory=dict)  # group weights, default 1 (docs/ALGORITHMS.md §1.2)
    algorithm: str = "dancer"        # default algorithm (docs/ALGORITHMS.md §1.4)
    algorithm_options: dict[str, Any] = field(default_factory=dict)  # overrides of the algorithm's config
    seed: int | None = 0             # seed of algorithm randomness (random-patches); ours
    leader: str = "leader"           # the leader entity named in planar targets (the service's --leader)
    mirror: bool = True              # planar: also match every recording's left-right mirror image (docs/ALGORITHMS.md §4.3); ours
    gap_reset_s: float = 1.0         # a play tick this long after the previous one restarts the live window; ours
    action_refractory_s: float = 1.0  # an action frame is not emitted again within this, s; ours ("once per pass")
    reinforcement: ReinforcementConfig = field(default_factory=ReinforcementConfig)  # seed 001 constants
    store: StoreConfig = field(default_factory=StoreConfig)  # fsync period of recordings (1 s, docs/DATASETS.md)

    @property
    def window(self) -> int:
        return self._frames(WINDOW_S[self.features] if self.window_s is None else self.window_s)

    @property
    def action_window(self) -> int:
        return self._frames(ACTION_WINDOW_S if self.action_window_s is None else self.action_window_s)

    def _frames(self, seconds: float) -> int:
        return max(1, int(round(seconds * self.rate)))

    def feature_config(self) -> FeatureConfig:
        return FeatureConfig(kind=self.features, rate=self.rate, velocity_alpha=self.velocity_alpha,
                             group_weights=dict(self.group_weights))


class _Recording:
    def __init__(self, name: str, created: float, writer: DatasetWriter | None) -> None:
        self.name = name
        self.created = created
        self.writer = writer
        self.t: list[float] = []
        self.leader: list[list[float]] = []
        self.follower: list[list[float]] = []
        self.actions: dict[int, list[str]] = {}
        self.leader_names: list[str] | None = None
        self.follower_names: list[str] | None = None


class _ActionChoice:
    """Where the actions window differs from the motion's: a second exact search over the same frames with that
    window, and a second instance of the algorithm choosing on it. Only the actions of the frames it chooses are
    played (the robot moves by the main choice). Kept only while the training data has actions."""

    def __init__(self, window: int, config: MatcherConfig) -> None:
        self.search = WindowedSearch(SearchConfig(window=window, recompute_s=config.recompute_s,
                                                  amortised_refresh=config.amortised_refresh))
        self.algorithm = algorithms.create(config.algorithm, config.algorithm_options, config.seed)
        self.prev: int | None = None

    def reset(self) -> None:
        self.search.reset_live()
        self.algorithm.reset()
        self.prev = None


class MatcherEngine:
    """Recording, matching and feedback for one robot."""

    def __init__(self, config: MatcherConfig | None = None, store: DatasetStore | None = None) -> None:
        self.config = config or MatcherConfig()
        cfg = self.config
        cfg.feature_config().check()  # the rate too
        self.store = store
        self.W = cfg.window
        self.W_actions = cfg.action_window
        self._actions_by: _ActionChoice | None = None  # built by _build when needed
        self.search = WindowedSearch(SearchConfig(window=self.W, recompute_s=cfg.recompute_s,
                                                  amortised_refresh=cfg.amortised_refresh))
        self.reinforcement = Reinforcement(cfg.reinforcement)
        self.algorithm = algorithms.create(cfg.algorithm, cfg.algorithm_options, cfg.seed)
        self._datasets: list[Dataset] = []
        self._features: dict[str, np.ndarray] = {}
        self.leader_names: list[str] | None = None
        self.follower_names: list[str] | None = None
        self._recording: _Recording | None = None
        self.load_reports: list[LoadReport] = []
        self.problems: list[str] = []    # the latest things that went wrong without an exception (status)
        self._build()
        self._reset_play_state()
        self.play_ticks = 0
        self.patch_switches = 0
        self.holds = 0
        self.playing = False

    # -- training data ----------------------------------------------------------------------------------------
    def load_from_store(self, now: float) -> list[LoadReport]:
        """Recover crashed recordings, then load every dataset of the store (skipping, and reporting, one that
        does not fit this matcher's features)."""
        if self.store is None:
            return []
        reports = self.store.recover(now, exclude=[self.recording] if self.recording else [])
        datasets, loaded = self.store.load_all()
        reports += loaded
        fitting = []
        for ds in datasets:
            try:
                self._check_fits(ds, fitting)
            except EngineError as exc:
                ds.report.problems.append(f"skipped: {exc}")
                self._problem(str(exc))
                continue
            fitting.append(ds)
        self.set_datasets(fitting)
        self.load_reports = reports
        return reports

    def _check_fits(self, ds: Dataset, others: Sequence[Dataset]) -> None:
        if ds.kind != self.config.features:
            raise EngineError(f"dataset {ds.name}: features {ds.kind!r}, this matcher uses "
                              f"{self.config.features!r}")
        if ds.kind == "joints" and others:
            ref = others[0]
            if ds.leader_names != ref.leader_names or ds.follower_names != ref.follower_names:
                raise EngineError(f"dataset {ds.name}: joint names differ from dataset {ref.name}")

    def set_datasets(self, datasets: Sequence[Dataset]) -> None:
        """Replace the training data (all of one features kind; joints datasets with the same joint names)."""
        checked: list[Dataset] = []
        names = set()
        for ds in datasets:
            self._check_fits(ds, checked)
            if ds.name in names:
                raise EngineError(f"dataset {ds.name}: given twice")
            names.add(ds.name)
            checked.append(ds)
        self._datasets = checked
        self._build()

    @property
    def datasets(self) -> list[Dataset]:
        return list(self._datasets)

    def _raw_features(self, ds: Dataset) -> np.ndarray:
        got = self._features.get(ds.name)
        if got is None or got.shape[0] != len(ds):
            got = batch_features(ds.kind, ds.t, ds.leader, ds.follower, self.config.feature_config())
            self._features[ds.name] = got
        return got

    def _searched(self) -> list[Dataset]:
        """The recordings the search covers: the datasets, then (``mirror``, planar) their mirror images."""
        if not (self.config.mirror and self.config.features == "planar"):
            return list(self._datasets)
        return self._datasets + [mirrored(d) for d in self._datasets]

    def _build(self) -> None:
        """(Re)build everything that depends on the datasets or the normalisation."""
        cfg = self.config
        dss = self._searched()
        self._features = {k: v for k, v in self._features.items() if any(d.name == k for d in self._datasets)}
        if dss and cfg.features == "joints":
            self.leader_names, self.follower_names = dss[0].leader_names, dss[0].follower_names
        elif cfg.features == "joints":
            self.leader_names = self.follower_names = None
        _, groups = feature_names(cfg.features, self.leader_names or (), self.follower_names or ())
        # a mirror image's features are its original's with the signs of PLANAR_MIRROR (the same numbers, and
        # exactly so: the search then compares each live frame with the originals only, twice)
        mirror = PLANAR_MIRROR if len(dss) > len(self._datasets) else None
        raws = [self._raw_features(d) for d in self._datasets]
        if mirror is not None:
            raws += [r * mirror for r in raws]
        self.normaliser = Normaliser.fit(raws, groups, cfg.group_weights)
        if mirror is not None:
            self.normaliser.mean[mirror < 0] = 0.0  # a feature that changes sign has mean 0 over both halves
        F = len(groups)
        X = np.concatenate([self.normaliser.apply(r) for r in raws], axis=0) if raws else np.zeros((0, F))
        self.index = DataIndex([d.name for d in dss], [len(d) for d in dss])
        self._t = np.concatenate([d.t for d in dss]) if dss else np.zeros(0)
        self._leader = np.concatenate([d.leader for d in dss]) if dss else np.zeros((0, 3))
        self._follower = np.concatenate([d.follower for d in dss]) if dss else np.zeros((0, 3))
        frames, lists = [], []
        for k, d in enumerate(dss):
            for local in sorted(d.actions):
                frames.append(int(self.index.starts[k]) + local)
                lists.append(list(d.actions[local]))
        self._action_frames = np.array(frames, dtype=np.int64)
        self._action_lists = lists
        self._last_emit: dict[int, float] = {}
        self._recorded = sum(len(d) for d in self._datasets)  # frames past this are mirror images, same order
        if hasattr(self, "_raw_live") and self._raw_live and len(self._raw_live[0]) == X.shape[1]:
            live = self.normaliser.apply(np.array(self._raw_live))
        else:
            live = np.zeros((0, X.shape[1]))
            self._raw_live = self._new_raw_live()
        self.search.set_data(X, self.index, live=live, mirror=mirror)  # each search keeps its own window of live
        self.reinforcement.set_data(self.index, {d.name: d.weights for d in dss if d.weights is not None})
        self._hand_data(self.algorithm)
        self._prev = None
        if self._action_frames.size and self.W_actions != self.W:
            if self._actions_by is None:
                self._actions_by = _ActionChoice(self.W_actions, cfg)
            self._actions_by.search.set_data(X, self.index, live=live, mirror=mirror)
            self._hand_data(self._actions_by.algorithm)
            self._actions_by.prev = None
        else:
            self._actions_by = None
        ex = getattr(self, "_extractor", None)  # kept across data changes: its velocities stay continuous
        if ex is None or (cfg.features == "joints" and self.leader_names is not None and
                          (ex.leader_joints, ex.follower_joints) != (self.leader_names, self.follower_names)):
            self._extractor = FeatureExtractor(cfg.feature_config(), self.leader_names, self.follower_names)

    def set_group_weights(self, weights: Mapping[str, float]) -> None:
        """New feature group weights: renormalise and recompute the costs exactly."""
        cfg = FeatureConfig(kind=self.config.features, group_weights=dict(weights))
        cfg.check()
        self.config.group_weights = dict(weights)
        self._build()

    # -- recording --------------------------------------------------------------------------------------------
    @property
    def recording(self) -> str | None:
        return self._recording.name if self._recording else None

    def start_recording(self, now: float, meta: Mapping[str, Any] | None = None) -> str:
        """A new dataset starts (a recording in progress is committed first). Returns its name."""
        if self._recording is not None:
            self.commit_recording(now)
        self.stop_play()
        writer = None
        if self.store is not None:
            writer = self.store.create(now, self.config.features, self.config.rate,
                                       {"window": self.W, **dict(meta or {})})
            name = writer.name
        else:
            base = stamp_name(now)
            name, k = base, 2
            while any(d.name == name for d in self._datasets):
                name, k = f"{base}-{k}", k + 1
        self._recording = _Recording(name, now, writer)
        return name

    def record_tick(self, now: float, leader_state: Any, follower_state: Any,
                    actions: Iterable[str] = ()) -> None:
        """Append one tick to the recording (``actions``: discrete actions pressed since the last tick).
        Raises ``DatasetError`` for a bad state (nothing is appended)."""
        rec = self._recording
        if rec is None:
            raise EngineError("record_tick: no recording started (call start_recording)")
        kind = self.config.features
        want_l = rec.leader_names or (self.leader_names if kind == "joints" else None)
        want_f = rec.follower_names or (self.follower_names if kind == "joints" else None)
        lv, ln = state_vector(kind, "leader", leader_state, want_l)
        fv, fn = state_vector(kind, "follower", follower_state, want_f)
        acts = [a for a in actions]
        if any(not isinstance(a, str) or not a for a in acts):
            raise DatasetError("actions: expected non-empty strings")
        if rec.t and not now > rec.t[-1]:
            raise DatasetError(f"t: {now} is not after the previous tick {rec.t[-1]}")
        if rec.writer is not None:
            if kind == "joints":
                rec.writer.append(now, {"name": ln, "position": lv}, {"name": fn, "position": fv}, acts)
            else:
                rec.writer.append(now, lv, fv, acts)
            rec.writer.maybe_flush(now)
        if kind == "joints" and not rec.t:
            rec.leader_names, rec.follower_names = ln, fn
        if acts:
            rec.actions[len(rec.t)] = acts
        rec.t.append(float(now))
        rec.leader.append(lv)
        rec.follower.append(fv)

    def commit_recording(self, now: float | None = None) -> str | None:
        """End the recording; the dataset joins the training data. Returns its name (None when it had no
        frame)."""
        rec = self._recording
        if rec is None:
            return None
        self._recording = None
        end = now if now is not None else (rec.t[-1] if rec.t else rec.created)
        if rec.writer is not None:
            name = rec.writer.commit(end)
        else:
            name = rec.name if rec.t else None
        if name is None:
            return None
        n = len(rec.t)
        dl = 3 if self.config.features == "planar" else len(rec.leader_names or ())
        df = 3 if self.config.features == "planar" else len(rec.follower_names or ())
        ds = Dataset(name=name, kind=self.config.features, rate=self.config.rate, created=rec.created,
                     t=np.array(rec.t), leader=np.array(rec.leader, dtype=np.float64).reshape(n, dl),
                     follower=np.array(rec.follower, dtype=np.float64).reshape(n, df), actions=rec.actions,
                     leader_names=rec.leader_names, follower_names=rec.follower_names, meta={"window": self.W})
        try:
            self.set_datasets(self._datasets + [ds])
        except EngineError as exc:  # does not fit (joint names changed): kept on disk, not searched
            self._problem(f"recording {name} not used for matching: {exc}")
        return name

    def _problem(self, text: str) -> None:
        self.problems.append(text)
        del self.problems[:-20]

    def flush(self) -> None:
        """fsync the recording now (e.g. before shutdown)."""
        if self._recording is not None and self._recording.writer is not None:
            self._recording.writer.flush()

    # -- play -------------------------------------------------------------------------------------------------
    def _reset_play_state(self) -> None:
        self._prev: int | None = None
        self._patch_t0 = 0.0
        self._last_play: float | None = None
        self._pending_actions: list[str] = []
        self._raw_live = self._new_raw_live()
        self._last_target: dict | None = None
        self._last_cost = math.nan
        self.search.reset_live()
        self.algorithm.reset()
        if self._actions_by is not None:
            self._actions_by.reset()
        self._extractor = FeatureExtractor(self.config.feature_config(), self.leader_names, self.follower_names)

    def _new_raw_live(self) -> deque:
        """The live raw features both windows need (to renormalise them when the data changes)."""
        return deque(maxlen=max(self.W, self.W_actions))

    def start_play(self, now: float) -> None:
        """Entering play: the live window starts empty."""
        self._reset_play_state()
        self.reinforcement.forget_used()
        self.playing = True

    def stop_play(self) -> None:
        self.playing = False
        self._last_play = None

    def play_tick(self, now: float, leader_state: Any, follower_state: Any) -> Target | None:
        """One tick of generation: the target of docs/WIRE.md §4.1 (with ``t = now``), or None when there is
        no training data or no frame can be matched yet. Afterwards ``pop_actions()`` gives the actions due.
        Raises ``FeatureError`` (a ``ValueError``) for a bad state; the tick is then not used."""
        if self._last_play is not None and not 0 <= now - self._last_play <= self.config.gap_reset_s:
            self._reset_play_state()  # a long gap (or the clock went back): window and velocities restart
        raw = self._extractor.update(now, leader_state, follower_state)
        self._last_play = now
        self.playing = True
        self.play_ticks += 1
        self._raw_live.append(raw)
        if self.index.n == 0:
            return None
        q = self.normaliser.apply(raw)
        costs = self.search.step(q, now)
        i = self.algorithm.choose(now, costs, self.reinforcement.inv_weights)
        by = self._actions_by
        if by is not None:  # the actions' own choice, every tick (its window must not miss a frame)
            j = by.algorithm.choose(now, by.search.step(q, now), self.reinforcement.inv_weights)
            if j is not None:
                self._emit_actions(now, by.prev, j)
            by.prev = j
        if i is None:
            return None
        prev = self._prev
        jumped = prev is None or i != prev + 1
        if prev is None:
            self._patch_t0 = now
        elif i == prev:
            self.holds += 1  # the same frame again: the generation waits on it, the patch goes on
        elif jumped:
            self.patch_switches += 1
            self._patch_t0 = now
        self.reinforcement.note_used(now, i)
        if by is None:
            self._emit_actions(now, prev, i)
        self._prev = i
        cost = costs.at(i)
        self._last_cost = max(0.0, cost) if math.isfinite(cost) else cost  # rounding can give -1e-15
        return self._target(now, i, self._last_cost, jumped)

    def _emit_actions(self, now: float, prev: int | None, i: int) -> None:
        if self._action_frames.size == 0:
            return
        lo = i + 1
        if prev is not None and self.index.same_dataset(prev, i) and prev < i <= prev + self.W_actions:
            lo = prev + 2  # frames passed over by a short forward jump count as passed
        a = int(np.searchsorted(self._action_frames, lo, side="left"))
        b = int(np.searchsorted(self._action_frames, i + 1, side="right"))
        for k in range(a, b):
            j = int(self._action_frames[k])
            j = j - self._recorded if j >= self._recorded else j  # a frame and its image: one action
            last = self._last_emit.get(j)
            if last is not None and now - last < self.config.action_refractory_s:
                continue
            self._last_emit[j] = now
            self._pending_actions.extend(self._action_lists[k])

    def pop_actions(self) -> list[str]:
        """Discrete actions due since the last call (publish each on ``action/<robot>``)."""
        out, self._pending_actions = self._pending_actions, []
        return out

    def _target(self, now: float, i: int, cost: float, jumped: bool) -> Target:
        k, local = self.index.locate(i)
        dt = float(self._t[i + 1] - self._t[i])
        if not dt > 0:
            dt = 1.0 / self.config.rate
        name = self.index.names[k]
        mirror = name.endswith(MIRROR_SUFFIX)
        name = name[:-len(MIRROR_SUFFIX)] if mirror else name
        if self.config.features == "planar":
            # plain floats: arithmetic on NumPy scalars costs more than the numbers it computes
            f0, f1 = self._follower[i].tolist(), self._follower[i + 1].tolist()
            lead = self._leader[i].tolist()
            c, s = math.cos(lead[2]), math.sin(lead[2])
            dx, dy = f0[0] - lead[0], f0[1] - lead[1]
            rel = [c * dx + s * dy, -s * dx + c * dy, float(wrap_angle(f0[2] - lead[2]))]
            c, s = math.cos(f0[2]), math.sin(f0[2])
            dx, dy = f1[0] - f0[0], f1[1] - f0[1]
            delta = [c * dx + s * dy, -s * dx + c * dy, float(wrap_angle(f1[2] - f0[2]))]
            values = np.asarray(self.algorithm.output(now, np.array(rel + delta), _PLANAR_ANGLES, jumped)).tolist()
            target = {"t": now, "kind": "planar", "leader": self.config.leader,
                      "rel": values[:3], "delta": values[3:], "dt": dt, "dataset": name, "frame": local}
        else:
            f0, f1 = self._follower[i], self._follower[i + 1]
            J = f0.shape[0]
            values = np.concatenate([f0, f1 - f0])
            values = self.algorithm.output(now, values, np.zeros(2 * J, dtype=bool), jumped)
            target = {"t": now, "kind": "joints", "name": list(self.follower_names or ()),
                      "position": [float(v) for v in values[:J]], "delta": [float(v) for v in values[J:]],
                      "dt": dt, "dataset": name, "frame": local}
        if mirror:  # the frame of ``dataset`` seen in a mirror (docs/WIRE.md §4.1)
            target["mirrored"] = True
        if math.isfinite(cost):  # absent: no match cost (random-patches, a live window still too short)
            target["cost"] = cost
        self._last_target = target
        return target

    # -- feedback ---------------------------------------------------------------------------------------------
    def _save_weights(self, names: Sequence[str]) -> None:
        for name in names:
            if name.endswith(MIRROR_SUFFIX):
                continue  # a mirror image is not stored: its weights last until the data changes
            w = self.reinforcement.weights_of(name)
            for ds in self._datasets:
                if ds.name == name:
                    ds.weights = w
            if self.store is not None:
                self.store.save_weights(name, w)

    def approve(self, now: float) -> list[str]:
        """``approve``: frames used in the last second weigh more (saved at once). Returns changed datasets."""
        names = self.reinforcement.approve(now)
        self._save_weights(names)
        return names

    def disapprove(self, now: float) -> list[str]:
        names = self.reinforcement.disapprove(now)
        self._save_weights(names)
        return names

    def undo(self, now: float) -> list[str]:
        """Take back the last approve/disapprove (weights restored exactly)."""
        names = self.reinforcement.undo()
        self._save_weights(names)
        return names

    # -- algorithms -------------------------------------------------------------------------------------------
    def _hand_data(self, algorithm: algorithms.MatcherAlgorithm) -> None:
        """The new frame numbering, and the training data itself to an algorithm whose options read it (built
        only then: it is a copy of every feature)."""
        algorithm.set_data(self.index)
        if algorithm.wants_training:
            from .confidence import from_engine

            algorithm.set_training(from_engine(self))

    def swap(self, name: str, options: Mapping[str, Any] | None = None) -> None:
        """Change algorithm between two ticks; datasets, live window, costs and weights are kept."""
        new = algorithms.create(name, options, self.config.seed)
        self._hand_data(new)
        self.algorithm = new
        self.config.algorithm = name
        self.config.algorithm_options = dict(options or {})
        if self._actions_by is not None:
            self._actions_by.algorithm = algorithms.create(name, options, self.config.seed)
            self._hand_data(self._actions_by.algorithm)

    # -- the store --------------------------------------------------------------------------------------------
    def reset(self, now: float) -> str | None:
        """Forget all training (``reset``, docs/WIRE.md §5.4): datasets are moved to the trash, never deleted.
        Returns the trash folder (None without a store or without datasets)."""
        if self._recording is not None:
            self.commit_recording(now)
        folder = self.store.reset(now) if self.store is not None else None
        self.set_datasets([])
        return folder

    def restore(self, name: str, folder: str | None = None) -> None:
        """Bring a dataset back from the trash into the training data."""
        if self.store is None:
            raise EngineError("restore: no dataset store")
        self.store.restore(name, folder)
        ds = self.store.load(name)
        self.set_datasets(self._datasets + [ds])

    def remove(self, name: str, now: float) -> str | None:
        """Take a dataset out of the training data (moved to the trash when there is a store)."""
        if not any(d.name == name for d in self._datasets):
            raise EngineError(f"dataset: unknown {name!r}")
        folder = self.store.remove(name, now) if self.store is not None else None
        self.set_datasets([d for d in self._datasets if d.name != name])
        return folder

    def export(self, name: str) -> dict:
        for ds in self._datasets:
            if ds.name == name:
                return export_dataset(ds)
        if self.store is not None:
            return self.store.export(name)
        raise EngineError(f"dataset: unknown {name!r}")

    def import_(self, data: Mapping[str, Any], now: float) -> str:
        """Validate an exported dataset, store it under a new name and add it to the training data."""
        ds = parse_export(data)
        if ds.kind != self.config.features:
            raise DatasetError(f"features: {ds.kind!r} does not fit this matcher ({self.config.features!r})")
        if self.store is not None:
            name = self.store.import_(data, now)
            ds = self.store.load(name)
        else:
            base = stamp_name(now)
            name, k = base, 2
            while any(d.name == name for d in self._datasets):
                name, k = f"{base}-{k}", k + 1
            ds.name = name
        self.set_datasets(self._datasets + [ds])
        return name

    # -- status -----------------------------------------------------------------------------------------------
    def datasets_info(self) -> list[dict]:
        return [{"name": d.name, "features": d.kind, "frames": len(d), "seconds": round(d.seconds, 3),
                 "created": d.created, "actions": sum(len(v) for v in d.actions.values()),
                 "weighted": d.weights is not None and bool(np.any(d.weights != 1.0))} for d in self._datasets]

    def status(self, now: float | None = None) -> dict:
        match = None
        if self._prev is not None and self._last_target is not None:
            k, local = self.index.locate(self._prev)
            match = {"dataset": self.index.names[k], "frame": local,
                     "cost": self._last_cost if math.isfinite(self._last_cost) else None,
                     "patch_age_s": round((now if now is not None else self._last_play or 0.0) - self._patch_t0, 3)}
        rec = None
        if self._recording is not None:
            rec = {"name": self._recording.name, "frames": len(self._recording.t)}
        return {
            "features": self.config.features, "algorithm": self.config.algorithm,
            "algorithms": algorithms.names(),
            "datasets": len(self._datasets), "frames": sum(len(d) for d in self._datasets),
            "seconds": round(sum(d.seconds for d in self._datasets), 3),
            "recording": rec, "playing": self.playing, "play_ticks": self.play_ticks,
            "live_frames": self.search.n_live, "window": self.W, "match": match,
            "action_window": self.W_actions if self._actions_by is not None else self.W,
            "patch_switches": self.patch_switches, "holds": self.holds, "refreshes": self.search.refreshes,
            "reinforcement": dict(self.reinforcement.presses, undo_available=self.reinforcement.undo_available),
            "algorithm_status": self.algorithm.status(), "problems": list(self.problems),
        }
