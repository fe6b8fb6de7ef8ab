import pytest

from common.keys import InvalidIdError, InvalidKeyError, Keys, ParsedKey, check_id, parse_key


def test_builders_make_wire_keys():
    k = Keys("lab1")
    assert k.pose("person") == "sbd/lab1/pose/person"
    assert k.joints("cat") == "sbd/lab1/joints/cat"
    assert k.points("demonstrator") == "sbd/lab1/points/demonstrator"
    assert k.mode() == "sbd/lab1/mode"
    assert k.ui_event() == "sbd/lab1/ui/event"
    assert k.target("robot1") == "sbd/lab1/target/robot1"
    assert k.cmd("robot1") == "sbd/lab1/cmd/robot1"
    assert k.action("robot1") == "sbd/lab1/action/robot1"
    assert k.state("robot1") == "sbd/lab1/state/robot1"
    assert k.button("box") == "sbd/lab1/device/box/button"
    assert k.led("box") == "sbd/lab1/device/box/led"
    assert k.srv("matcher", "robot1", "status") == "sbd/lab1/srv/matcher/robot1/status"
    assert k.alive("matcher", "robot1") == "sbd/lab1/alive/matcher/robot1"
    assert Keys().pose("x") == "sbd/default/pose/x"


@pytest.mark.parametrize("good", ["a", "0", "robot-1", "r_2", "a" * 63])
def test_valid_ids(good):
    assert check_id(good) == good


@pytest.mark.parametrize("bad", ["", "A", "-a", "_a", "a b", "a/b", "a*", "é", "a" * 64, 5, None])
def test_invalid_ids_are_clear_errors(bad):
    with pytest.raises(InvalidIdError, match=r"\[a-z0-9\]"):
        check_id(bad, "robot")
    with pytest.raises(InvalidIdError, match="robot"):
        Keys().cmd(bad)


def test_invalid_session():
    with pytest.raises(InvalidIdError, match="session"):
        Keys("Lab")


def test_wildcards_only_when_asked():
    k = Keys()
    assert k.channel_key("pose", "*", wildcards=True) == "sbd/default/pose/*"
    assert k.channel_key("device/led", "*", wildcards=True) == "sbd/default/device/*/led"
    with pytest.raises(InvalidIdError):
        k.channel_key("pose", "*")
    with pytest.raises(InvalidKeyError):
        k.channel_key("pose")
    with pytest.raises(InvalidKeyError):
        k.channel_key("nope", "a")


@pytest.mark.parametrize("key,channel,ids", [
    ("sbd/s/pose/person", "pose", ("person",)),
    ("sbd/s/mode", "mode", ()),
    ("sbd/s/ui/event", "ui/event", ()),
    ("sbd/s/mode/robot2", "mode", ("robot2",)),
    ("sbd/s/ui/event/robot2", "ui/event", ("robot2",)),
    ("sbd/s/device/box/button", "device/button", ("box",)),
    ("sbd/s/srv/matcher/r1/swap", "srv", ("matcher", "r1", "swap")),
    ("sbd/s/alive/kinematics/r1", "alive", ("kinematics", "r1")),
])
def test_parse_round_trip(key, channel, ids):
    parsed = parse_key(key)
    assert (parsed.session, parsed.channel, parsed.ids) == ("s", channel, ids)
    assert Keys("s").channel_key(channel, *ids) == key


@pytest.mark.parametrize("bad", ["sbd", "x/s/pose/a", "sbd/s/pose", "sbd/s/pose/A", "sbd/s/nope/a",
                                 "sbd/S/pose/a", "sbd/s/device/box/other", "sbd/s/mode/r1/extra",
                                 "sbd/s/ui/event/R1", "sbd/s/ui/event/r1/x", "sbd/s/pose/a/b"])
def test_parse_rejects(bad):
    with pytest.raises(InvalidKeyError):
        parse_key(bad)


def test_version_1_1_keys_parse():
    keys = Keys("lab")
    for channel, ids in (("hand", ("hand",)), ("touch", ("op3",)), ("ui/command", ()), ("program", ("arm1",))):
        key = keys.channel_key(channel, *ids)
        assert parse_key(key) == ParsedKey("lab", channel, ids)


def test_mode_and_events_scoped_to_one_robot():
    # docs/WIRE.md §10.1: mode/<robot> and ui/event/<robot>; without a robot, the session-wide keys
    k = Keys("lab")
    assert (k.mode(), k.mode("robot1")) == ("sbd/lab/mode", "sbd/lab/mode/robot1")
    assert (k.ui_event(), k.ui_event("robot1")) == ("sbd/lab/ui/event", "sbd/lab/ui/event/robot1")
    assert k.channel_key("mode", "robot1") == k.mode("robot1")
    assert k.channel_key("ui/event", "robot1") == k.ui_event("robot1")
    assert k.channel_key("mode", "*", wildcards=True) == "sbd/lab/mode/*"
    with pytest.raises(InvalidIdError, match="robot"):
        k.mode("Robot1")
    with pytest.raises(InvalidKeyError, match="0 or 1 id"):
        k.channel_key("ui/event", "a", "b")
    with pytest.raises(InvalidKeyError, match="takes 1 id"):
        k.channel_key("pose", "a", "b")  # only mode and ui/event grow an optional id
