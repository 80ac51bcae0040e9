import pytest

from fleet.bus.messages import ClockTick, Demonstration, FeatureValues, MessageError, decode, encode


def test_round_trip():
    m = ClockTick(tick=3, time=0.75, episode=1)
    assert decode(encode(m), m.encoding(), ClockTick, "k") == m
    assert m.encoding() == "application/json;flexmlfd.ClockTick"


@pytest.mark.parametrize(
    "payload,enc,why",
    [
        (b"{not json", "application/json;flexmlfd.ClockTick", "ClockTick"),
        (b'{"tick": -1, "time": 0, "episode": 0}', "application/json;flexmlfd.ClockTick", "tick"),
        (b'{"tick": 1, "time": 0, "episode": 0}', "application/json;flexmlfd.Pose", "encoding"),
        (b'{"tick": 1, "time": 0, "episode": 0, "extra": 1}', "application/json;flexmlfd.ClockTick", "extra"),
    ],
)
def test_bad_messages_say_where_and_why(payload, enc, why):
    with pytest.raises(MessageError) as e:
        decode(payload, enc, ClockTick, "flexmlfd/f/clock")
    assert "flexmlfd/f/clock" in str(e.value) and why in str(e.value)


def test_non_finite_features_are_refused():
    with pytest.raises(MessageError, match="finite"):
        decode(b'{"tick": 1, "time": 0, "values": {"a": NaN}}', FeatureValues.encoding(), FeatureValues, "k")


def test_demonstration_needs_an_action():
    with pytest.raises(MessageError, match="action"):
        decode(b"{}", Demonstration.encoding(), Demonstration, "k")
