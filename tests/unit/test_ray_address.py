"""The Ray executor refuses an address nothing listens on in one line, within seconds."""

import pytest


def test_a_ray_address_nothing_listens_on_is_refused_quickly():
    import socket
    import time

    from mtirl.errors import MtirlError
    from mtirl.matrix import reachable

    with socket.socket() as probe:  # a port that was free a moment ago: nothing listens
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    start = time.perf_counter()
    with pytest.raises(MtirlError, match="could not reach the Ray cluster"):
        reachable(f"127.0.0.1:{port}")
    assert time.perf_counter() - start < 6
    with pytest.raises(MtirlError, match="expected host:port"):
        reachable("nonsense")
    reachable("auto")  # left to Ray
