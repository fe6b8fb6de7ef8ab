from dataclasses import dataclass

import pytest

from common.config import CommonOptions, ConfigError, option, parse
from common.plugins import Registry


@dataclass
class Opts(CommonOptions):
    robot: str = option("robot1", "robot id")
    rate: float = option(40.0, "Hz")
    ids: list[int] = option([1, 2], "servo ids")
    standby: bool = option(False, "standby")


def test_defaults_and_cli():
    o = parse(Opts, [])
    assert (o.session, o.mode, o.connect, o.rate, o.ids, o.standby) == ("default", "peer", [], 40.0, [1, 2], False)
    o = parse(Opts, ["--rate", "20", "--ids", "3,4,5", "--standby", "--connect", "tcp/a:1", "--connect",
                     "tcp/b:2", "--session", "lab"])
    assert (o.rate, o.ids, o.standby, o.connect, o.session) == (20.0, [3, 4, 5], True, ["tcp/a:1", "tcp/b:2"], "lab")


def test_toml_then_cli_overrides(tmp_path):
    f = tmp_path / "m.toml"
    f.write_text('robot = "r9"\nrate = 10\nids = [7]\nconnect = ["tcp/x:1"]\n')
    o = parse(Opts, ["--config", str(f), "--rate", "5"])
    assert (o.robot, o.rate, o.ids, o.connect) == ("r9", 5.0, [7], ["tcp/x:1"])


def test_unknown_toml_key_is_named(tmp_path):
    f = tmp_path / "m.toml"
    f.write_text('robto = "r9"\n')
    with pytest.raises(ConfigError, match="'robto'"):
        parse(Opts, ["--config", str(f)])


@pytest.mark.parametrize("line,key", [('rate = "fast"', "rate"), ("robot = 3", "robot"), ('ids = ["a"]', "ids"),
                                      ("standby = 1", "standby"), ('ids = "x"', "ids")])
def test_wrong_toml_type_is_named(tmp_path, line, key):
    f = tmp_path / "m.toml"
    f.write_text(line + "\n")
    with pytest.raises(ConfigError, match=repr(key)):
        parse(Opts, ["--config", str(f)])


def test_bad_cli_value_is_named():
    with pytest.raises(ConfigError, match="'rate'"):
        parse(Opts, ["--rate", "fast"])
    with pytest.raises(ConfigError, match="'session'"):
        parse(Opts, ["--session", "Bad Session"])


def test_unknown_cli_flag_exits(capsys):
    with pytest.raises(SystemExit):
        parse(Opts, ["--nope", "1"])
    assert "--nope" in capsys.readouterr().err


def test_missing_and_broken_file(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        parse(Opts, ["--config", str(tmp_path / "none.toml")])
    f = tmp_path / "bad.toml"
    f.write_text("rate = = 3")
    with pytest.raises(ConfigError, match="bad.toml"):
        parse(Opts, ["--config", str(f)])


# -- declared constraints and nested tables (body descriptions, profiles) -------------------------------------
from dataclasses import dataclass as _dataclass

from common.plugins import Registry
from common.config import build, check_fields, from_mapping, option


@_dataclass(frozen=True)
class _Joint:
    name: str = option()
    lower: float = option(-1.0, ge=-3.2)
    max_speed: float = option(1.0, gt=0)

    def __post_init__(self) -> None:
        check_fields(self)


@_dataclass(frozen=True)
class _Body:
    kind: str = option("spine", choices=("spine", "diff_drive"))
    joints: tuple[_Joint, ...] = option(())
    gain: float = option(0.5, ge=0, le=1)


def test_from_mapping_builds_nested_tables():
    body = from_mapping(_Body, {"joints": [{"name": "a", "lower": -1}, {"name": "b", "max_speed": 2}]})
    assert body.joints == (_Joint("a", -1.0, 1.0), _Joint("b", -1.0, 2.0))
    assert isinstance(body.joints, tuple) and body.gain == 0.5


@pytest.mark.parametrize("data, message", [
    ({"joints": [{"name": "a", "max_speed": 0}]}, "option 'joints[0].max_speed' in b.toml: must be > 0"),
    ({"joints": [{"lower": -1}]}, "option 'joints[0].name' in b.toml: missing"),
    ({"joints": [{"name": "a", "speed": 1}]}, "unknown option 'joints[0].speed' in b.toml"),
    ({"gain": 2}, "option 'gain' in b.toml: must be <= 1"),
    ({"gain": float("nan")}, "option 'gain' in b.toml: must be finite"),
    ({"gain": True}, "option 'gain' in b.toml: expected a number"),
    ({"kind": "legs"}, "option 'kind' in b.toml: expected one of spine, diff_drive"),
    ({"joints": {"name": "a"}}, "option 'joints' in b.toml: expected a list"),
])
def test_from_mapping_names_the_key_at_fault(data, message):
    with pytest.raises(ConfigError) as err:
        from_mapping(_Body, data, "b.toml")
    assert str(err.value).startswith(message), str(err.value)


def test_constraints_hold_for_objects_made_in_code():
    with pytest.raises(ConfigError, match="option 'max_speed': must be > 0, got -1"):
        _Joint("a", -1.0, -1.0)


def test_declared_constraint_on_a_command_option():
    @_dataclass
    class Rated(CommonOptions):
        rate: float = option(40.0, "loop rate", gt=0)

    assert build(Rated, {"rate": "10"}).rate == 10.0
    with pytest.raises(ConfigError, match="option 'rate': must be > 0, got -1.0"):
        build(Rated, {"rate": "-1"})


def test_choices_of_list_items_and_of_a_registry_are_named_errors():
    names: Registry = Registry("algorithm")
    names.add("dancer", "x:y")

    @_dataclass
    class Chosen(CommonOptions):
        channels: list[str] = option(["pose"], "channels", choices=("pose", "joints"))
        algorithm: str = option("dancer", "matching algorithm", choices=names)
        window: int = option(40, "frames", ge=1)

    assert parse(Chosen, ["--channels", "pose,joints"]).channels == ["pose", "joints"]
    with pytest.raises(ConfigError, match="option 'channels': expected one of pose, joints, got 'points'"):
        parse(Chosen, ["--channels", "pose,points"])
    with pytest.raises(ConfigError, match="option 'algorithm': expected one of dancer, got 'master'"):
        parse(Chosen, ["--algorithm", "master"])
    names.add("master", "x:z")  # a name registered later is a choice at once
    assert parse(Chosen, ["--algorithm", "master"]).algorithm == "master"
    with pytest.raises(ConfigError, match="option 'window': expected an integer, got 1.5"):
        Chosen(window=1.5).validate()


def test_an_id_option_is_checked_where_it_is_declared():
    @_dataclass
    class Ids(CommonOptions):
        robot: str = option("robot1", "robot id", id=True)
        puppets: list[str] = option(["person"], "entities", id=True)
        leader: str | None = option(None, "leader", id=True)

    assert build(Ids, {"robot": "r2", "puppets": "a,b"}).puppets == ["a", "b"]
    for cli, name in (({"robot": "Robot 1"}, "robot"), ({"puppets": "a,B!"}, "puppets"), ({"leader": "-x"}, "leader"),
                      ({"session": "Lab"}, "session")):
        with pytest.raises(ConfigError, match=f"option '{name}': invalid id"):
            build(Ids, cli)
