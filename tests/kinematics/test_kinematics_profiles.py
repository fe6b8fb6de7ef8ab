from __future__ import annotations

from pathlib import Path

import pytest

from services.kinematics.profiles import (
    DiffDriveProfile,
    ProfileError,
    SpineProfile,
    available_profiles,
    load_diff_drive_profile,
    load_profile,
    load_spine_profile,
    profile_from_dict,
)

CREATE = {
    "kind": "diff_drive",
    "wheel_base": 0.26,
    "max_wheel_speed": 0.5,
    "max_accel": 1.0,
    "kinematics": {"blend_high": 0.7, "horizon_s": 0.5, "allow_reverse": True},
}
BODY_KEYS = ("kind", "name", "wheel_base", "max_wheel_speed", "max_accel", "radius", "wheel_bse")


def create(**patch):
    """CREATE with ``patch``: body facts at the top, the model's settings in its [kinematics] table."""
    body = {**CREATE, **{k: v for k, v in patch.items() if k in BODY_KEYS}}
    body["kinematics"] = {**CREATE["kinematics"], **{k: v for k, v in patch.items() if k not in BODY_KEYS}}
    return body


SPINE = {
    "kind": "spine",
    "kinematics": {"damp_away": 0.8, "amplify_toward": 1.5},
    "joints": [
        {"name": "head_tilt", "lower": -0.8, "upper": 0.8, "max_speed": 4.0},
        {"name": "body_roll", "lower": -0.6, "upper": 0.6, "max_speed": 4.0},
    ],
}


def test_shipped_profiles_load_with_the_seed_values():
    assert {"create", "create2", "spine"} <= set(available_profiles())
    create = load_diff_drive_profile("create")
    assert (create.wheel_base, create.max_wheel_speed, create.blend_high) == (0.26, 0.5, 0.7)
    assert create.allow_reverse is True and create.max_accel == 1.0
    assert (create.horizon_s, create.deadband_m, create.blend, create.look_gain) == (1.0, 1.0, "correction", 2.0)
    assert load_diff_drive_profile("create2").wheel_base == 0.235
    spine = load_spine_profile("spine")
    assert spine.names == ("head_tilt", "body_roll", "body_pan", "body_tilt")
    assert (spine.damp_away, spine.amplify_toward) == (0.8, 1.5)
    assert all(j.lower < 0 < j.upper and j.max_speed > 0 for j in spine.joints)


def test_dataclass_defaults_match_the_create_file():
    assert load_profile("create") == DiffDriveProfile()


def test_profile_from_dict_builds_both_kinds():
    assert isinstance(profile_from_dict(CREATE), DiffDriveProfile)
    spine = profile_from_dict(SPINE)
    assert isinstance(spine, SpineProfile) and spine.joint("body_roll").upper == 0.6


def test_ints_are_accepted_for_floats():
    assert profile_from_dict(create(max_accel=2)).max_accel == 2.0
    assert profile_from_dict(create(look_gain=1)).look_gain == 1.0


@pytest.mark.parametrize(
    "patch, key",
    [
        ({"wheel_bse": 0.26}, "wheel_bse"),
        ({"wheel_base": "wide"}, "wheel_base"),
        ({"allow_reverse": 1}, "allow_reverse"),
        ({"blend_high": True}, "blend_high"),
        ({"blend_high": 1.5}, "blend_high"),
        ({"max_accel": -1.0}, "max_accel"),
        ({"horizon_s": 0}, "horizon_s"),
        ({"blend": "median"}, "blend"),
        ({"blend": 1}, "blend"),
        ({"look_gain": -1.0}, "look_gain"),
        ({"name": 3}, "name"),
        ({"kind": "hovercraft"}, "kind"),
    ],
)
def test_diff_drive_errors_name_the_key(patch, key):
    with pytest.raises(ProfileError, match=key):
        profile_from_dict(create(**patch))


def test_missing_kind_is_named():
    data = dict(CREATE)
    del data["kind"]
    with pytest.raises(ProfileError, match="kind"):
        profile_from_dict(data)


@pytest.mark.parametrize(
    "joint_patch, key",
    [
        ({"speed": 1.0}, r"joints\[1\]\.speed"),
        ({"max_speed": "fast"}, r"joints\[1\]\.max_speed"),
        ({"lower": None}, r"joints\[1\]\.lower"),
    ],
)
def test_joint_errors_name_the_key(joint_patch, key):
    joints = [dict(SPINE["joints"][0]), {**SPINE["joints"][1], **joint_patch}]
    with pytest.raises(ProfileError, match=key):
        profile_from_dict({**SPINE, "joints": joints})


def test_spine_errors():
    with pytest.raises(ProfileError, match=r"joints\[0\]\.max_speed"):
        profile_from_dict({**SPINE, "joints": [{"name": "a", "lower": 0.0, "upper": 1.0}]})
    with pytest.raises(ProfileError, match="joints"):
        profile_from_dict({**SPINE, "joints": "head"})
    with pytest.raises(ProfileError, match="upper"):
        profile_from_dict({**SPINE, "joints": [{"name": "a", "lower": 1.0, "upper": 0.0, "max_speed": 1.0}]})
    with pytest.raises(ProfileError, match="duplicate"):
        profile_from_dict({**SPINE, "joints": [SPINE["joints"][0], SPINE["joints"][0]]})
    with pytest.raises(ProfileError, match="damp_away"):
        profile_from_dict({**SPINE, "kinematics": {"damp_away": "lots"}})


def test_file_errors_name_the_file_and_key(tmp_path: Path):
    bad = tmp_path / "wobbly.toml"
    facts = 'kind = "diff_drive"\nwheel_base = 0.2\nmax_wheel_speed = 0.5\nmax_accel = 1.0\n'
    bad.write_text(facts + "turbo = true\n")
    with pytest.raises(ProfileError, match=r"'turbo' in wobbly\.toml"):
        load_profile(bad)
    bad.write_text(facts + "[kinematics]\nlook_gain = -1\n")
    with pytest.raises(ProfileError, match=r"'kinematics\.look_gain' in wobbly\.toml: must be >= 0, got -1"):
        load_profile(bad)
    broken = tmp_path / "broken.toml"
    broken.write_text("kind = \n")
    with pytest.raises(ProfileError, match="broken.toml"):
        load_profile(broken)
    with pytest.raises(ProfileError, match="no such body"):
        load_profile("no_such_robot")
    with pytest.raises(ProfileError, match="kind"):
        load_diff_drive_profile("spine")
    assert issubclass(ProfileError, ValueError)


def test_file_name_is_the_default_name(tmp_path: Path):
    p = tmp_path / "roomba.toml"
    p.write_text('kind = "diff_drive"\nwheel_base = 0.23\nmax_wheel_speed = 0.4\nmax_accel = 1.0\n')
    prof = load_profile(p)
    assert prof.name == "roomba" and prof.wheel_base == 0.23 and prof.max_wheel_speed == 0.4
    assert prof.blend == "correction"  # the model's defaults where the body file has no [kinematics] table


def test_the_body_kind_picks_the_model_and_must_fit_the_public_model_name():
    from common.config import parse
    from services.kinematics.diff_drive import DiffDriveModel
    from services.kinematics.service import KinematicsOptions, KinematicsService
    from services.kinematics.spine import SpineModel

    assert isinstance(KinematicsService(parse(KinematicsOptions, ["--profile", "create2"])).model, DiffDriveModel)
    spine = KinematicsService(parse(KinematicsOptions, ["--model", "joints"])).model
    assert isinstance(spine, SpineModel) and spine.profile.name == "spine"
    with pytest.raises(ProfileError, match="'spine' is a spine body, but --model create drives a diff_drive"):
        KinematicsService(parse(KinematicsOptions, ["--profile", "spine"]))
    with pytest.raises(ProfileError, match="must be > 0"):
        parse(KinematicsOptions, ["--stale", "0"])
