"""The mediapipe backend without MediaPipe (it is an optional extra, never a test dependency): synthetic landmarks
(services/tracker/hand_synthetic.py) projected as MediaPipe reports them come back in metres within 2 cm in both
depth modes, a fist is told from an open hand, handedness is unmirrored; and the choice between the Tasks API
(--model) and the legacy bundled model is made and said as documented, for module layouts standing in for the
two kinds of wheel (only their attribute layout: no model runs)."""
import math
from types import SimpleNamespace

import numpy as np
import pytest

from services.tracker.hand_detect import DepthModel, Pinhole
from services.tracker.hand_mediapipe import (MediapipeError, _side, find_api, landmarks_closed,
                                             landmarks_to_metres)
from services.tracker.hand_synthetic import hand_landmarks, project_landmarks

SIZE = (640, 480)
CAMERA = Pinhole.from_fov(SIZE, 60.0)


@pytest.mark.parametrize("mode", ["fixed", "estimated"])
def test_landmarks_come_back_in_metres(mode):
    worst = 0.0
    depth = DepthModel(mode, fixed_depth=0.6, hand_size=0.09)
    for x, y, z in [(0.0, 0.0, -0.6), (0.12, -0.05, -0.6), (-0.15, 0.1, -0.6)] + \
            ([(0.05, 0.02, -0.45), (-0.1, 0.0, -0.85)] if mode == "estimated" else []):
        truth = hand_landmarks((x, y, z), curl=0.5, palm=0.09)  # bent fingers: z varies
        norm = project_landmarks(truth, CAMERA, SIZE)
        centre, pts = landmarks_to_metres(norm, SIZE, CAMERA, depth)
        worst = max(worst, math.dist(centre, (x, y, z)), float(np.abs(pts - truth).max()))
    assert worst < 0.02, worst


def test_a_fist_is_closed_and_an_open_hand_is_not():
    for roll in (0.0, 0.6, -1.2):
        for side in ("left", "right"):
            assert not landmarks_closed(project_landmarks(hand_landmarks(curl=0.0, roll=roll, side=side), CAMERA,
                                                          SIZE))
            assert landmarks_closed(project_landmarks(hand_landmarks(curl=1.0, roll=roll, side=side), CAMERA, SIZE))
    pointing = hand_landmarks(curl=[1, 0, 1, 1, 1])  # the index finger out: still three curled
    assert landmarks_closed(pointing) and not landmarks_closed(hand_landmarks(curl=[1, 0, 0, 1, 1]))


def test_handedness_is_unmirrored():
    assert _side("Left") == "right" and _side("Right") == "left" and _side(None) is None


def test_the_api_found_is_said_and_never_downloaded(tmp_path):
    legacy = SimpleNamespace(__version__="0.10.14", solutions=SimpleNamespace(hands=SimpleNamespace(Hands=object)),
                             tasks=SimpleNamespace(vision=object(), BaseOptions=object))
    current = SimpleNamespace(__version__="0.10.21", tasks=SimpleNamespace(vision=object(), BaseOptions=object))
    api = find_api(None, legacy)
    assert api.kind == "legacy" and "0.10.14" in api.describe() and "bundled" in api.describe()
    with pytest.raises(MediapipeError, match="no bundled hand model.*--model"):
        find_api(None, current)
    with pytest.raises(MediapipeError, match="no such file.*never downloaded"):
        find_api(str(tmp_path / "hand_landmarker.task"), current)
    model = tmp_path / "hand_landmarker.task"
    model.write_bytes(b"not a real model")
    api = find_api(str(model), current)
    assert api.kind == "tasks" and "--model" in api.describe() and "0.10.21" in api.describe()
    with pytest.raises(MediapipeError, match="no Tasks API"):
        find_api(str(model), SimpleNamespace(__version__="0.8", solutions=legacy.solutions))
