import pytest

from fleet.bus.keys import KeyError_, Keys


def test_feature_kinds_have_their_own_key_spaces():
    k = Keys("f")
    assert k.state("r1", "private") == "flexmlfd/f/robot/r1/state/private"
    assert k.state("r1", "calculated") == "flexmlfd/f/robot/r1/state/calculated"
    assert k.shared("r1", "myBeaconID") == "flexmlfd/f/robot/r1/state/shared/myBeaconID"
    assert k.kind_of(k.shared("r1", "x")) == "shared"
    assert k.kind_of(k.state("r1", "private")) == "private"
    assert k.kind_of(k.demonstration("r1")) == "control"
    with pytest.raises(ValueError):
        k.state("r1", "shared")  # shared features are one key per feature


def test_keys_name_the_design_layout():
    k = Keys("f")
    assert k.request("r2") == "flexmlfd/f/lci/r2/request"
    assert k.policy_query("common") == "flexmlfd/f/policy/common/query"
    assert k.policy_model("common") == "flexmlfd/f/policy/common/model"
    assert k.alive("lci", "r1") == "flexmlfd/f/alive/lci/r1"
    assert k.clock() == "flexmlfd/f/clock"
    assert k.robot_of(k.event("r9")) == "r9"


@pytest.mark.parametrize("bad", ["", "a/b", "a*", "x y", "$z"])
def test_bad_names_are_refused_with_the_value(bad):
    with pytest.raises(KeyError_) as e:
        Keys("f").action(bad)
    assert repr(bad) in str(e.value)


def test_parse_rejects_other_fleets():
    with pytest.raises(ValueError, match="not under"):
        Keys("f").parse("flexmlfd/g/robot/r1/pose")
