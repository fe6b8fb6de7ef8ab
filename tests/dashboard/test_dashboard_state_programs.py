"""The programs panel's bookkeeping alone: program/<robot> and the live recording from state/<robot>."""
from services.dashboard.state import RECORDING_SENT, DashboardState


def test_a_recording_is_kept_from_its_countdowns_end_to_its_end():
    s = DashboardState()
    s.on_state("arm1", {"t": 1.0, "effector": [9.0, 9.0, 9.0]}, 100.0)   # no recording: not kept
    s.on_program("arm1", {"t": 1.0, "mode": "record", "program": "p", "version": 1, "playing": False,
                          "progress": 0.0, "recording": "rec-1", "starts_in": 0.5}, 100.0)
    s.on_state("arm1", {"t": 1.1, "effector": [8.0, 8.0, 8.0]}, 100.2)   # still counting down
    for k in range(RECORDING_SENT + 100):
        s.on_state("arm1", {"t": 2.0 + k, "effector": [0.0, 0.0, float(k)]}, 100.6 + k * 0.01)
    s.on_state("arm1", {"t": 9.0, "ok": True}, 110.0)                      # a state without effector: ignored
    live = s.live(110.0, "record")
    rec = live["recordings"]["arm1"]
    assert rec["name"] == "rec-1" and rec["n"] == RECORDING_SENT + 100 and len(rec["points"]) == RECORDING_SENT
    assert rec["points"][0] == [0.0, 0.0, 0.0] and rec["points"][-1] == [0.0, 0.0, float(RECORDING_SENT + 99)]
    assert live["programs"]["arm1"]["mode"] == "record" and live["programs"]["arm1"]["recording"] == "rec-1"
    # the same recording republished: kept; another one: starts afresh; none: gone
    s.on_program("arm1", {"mode": "record", "recording": "rec-1", "starts_in": 0.0}, 111.0)
    assert s.live(111.0, "record")["recordings"]["arm1"]["n"] == RECORDING_SENT + 100
    s.on_program("arm1", {"mode": "record", "recording": "rec-2", "starts_in": 0.0}, 112.0)
    assert s.live(112.0, "record")["recordings"]["arm1"]["n"] == 0
    s.on_program("arm1", {"mode": "idle", "recording": None}, 113.0)
    assert s.live(113.0, "idle")["recordings"] == {}
    assert not s.live(113.0, "idle")["programs"]["arm1"]["stale"]
    assert s.live(120.0, "idle")["programs"]["arm1"]["stale"]             # not republished for 7 s
