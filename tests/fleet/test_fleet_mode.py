"""`flexmlfd run`'s Zenoh topology by fleet size (issue 15): peers on loopback for small fleets, clients
of the launcher as router for large ones, unless the config names a mode."""

from fleet.bus.zconfig import CLIENTS_FROM, fleet_mode, rendezvous_mode
from fleet.config import load_config
from tests.conftest import CONFIG


def test_auto_is_peers_for_small_fleets_and_clients_of_a_router_for_large_ones():
    assert fleet_mode("auto", 9) == "peer" and fleet_mode("auto", CLIENTS_FROM - 1) == "peer"
    assert fleet_mode("auto", CLIENTS_FROM) == "client" and fleet_mode("auto", 203) == "client"
    assert rendezvous_mode("client") == "router" and rendezvous_mode("peer") == "peer"


def test_a_named_mode_is_kept_whatever_the_size():
    assert fleet_mode("peer", 203) == "peer" and fleet_mode("client", 5) == "client"


def test_the_default_is_auto():
    assert load_config(str(CONFIG), {}).zenoh.mode == "auto"
