from dataclasses import dataclass

import pytest

from common.config import CommonOptions, ConfigError, option, parse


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
