"""GraphClient's service calls: an unanswered parameter request is sent again within its bound,
and a call that gives up says what the graph shows of the server (issue #22: a node that never
answered list_parameters in 120 s while other work ran). A real node process over real DDS,
stopped with SIGSTOP so that it cannot answer."""

from __future__ import annotations

import os
import re
import signal
import time

import pytest

from cdpr_ros.orchestration.graph import RESEND_S, NodeProcess, wait_until

pytestmark = pytest.mark.ros


def test_a_stopped_node_gets_the_request_again_and_the_timeout_says_what_the_graph_shows(
        graph, client):
    node = graph.add(NodeProcess("trajectory_publisher", env=graph.env, log_dir=graph.log_dir))
    wait_until(lambda: bool(client.get_parameters("trajectory_publisher", ["running"],
                                                  timeout=30.0)), 60, "the node up", graph)
    assert node.proc is not None
    os.kill(node.proc.pid, signal.SIGSTOP)
    try:
        timeout = 2.5 * RESEND_S
        start = time.monotonic()
        with pytest.raises(TimeoutError) as error:
            client.get_parameters("trajectory_publisher", ["running"], timeout=timeout)
        took = time.monotonic() - start
    finally:
        os.kill(node.proc.pid, signal.SIGCONT)
    text = str(error.value)
    print(text)
    assert timeout <= took < timeout + 1.0
    sent = int(re.search(r"\((\d+) request\(s\) sent\)", text).group(1))  # type: ignore[union-attr]
    assert sent == 3  # at 0, RESEND_S and 2 RESEND_S
    assert "the service is still listed, node /trajectory_publisher is in the graph" in text
    # running again: it answers (every request it kept; the first answer is taken)
    assert client.get_parameters("trajectory_publisher", ["running"]) == [True]
