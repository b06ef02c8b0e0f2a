"""The test run's DDS isolation under pytest-xdist (``make test`` runs two workers), and what of
a node's output the tests count as the node's."""

from __future__ import annotations

import uuid

import pytest
from conftest import _domain_id


@pytest.mark.parametrize("workers", [1, 2, 4])
def test_workers_of_one_run_get_distinct_domains_in_range(workers):
    for _ in range(500):
        run = uuid.uuid4().hex
        domains = [_domain_id({"PYTEST_XDIST_TESTRUNUID": run,
                               "PYTEST_XDIST_WORKER_COUNT": str(workers),
                               "PYTEST_XDIST_WORKER": f"gw{i}"}) for i in range(workers)]
        assert len(set(domains)) == workers, domains
        assert all(1 <= d <= 100 for d in domains), domains


def test_a_plain_run_draws_a_domain_in_range():
    assert all(1 <= _domain_id({}) <= 100 for _ in range(200))


def test_only_fast_dds_locked_port_line_is_dropped_from_node_output():
    from _dds_log import node_lines

    locked = ("\x1b[37;1m2026-12-22 09:34:35.755 \x1b[31;1m[\x1b[37;1mRTPS_TRANSPORT_SHM\x1b[31;1m"
              " Error] \x1b[37mFailed init_port fastrtps_port7413: open_and_lock_file failed -> "
              "Function open_port_internal\x1b[m")
    ours = "[bag_recorder] error: nothing to record"
    other = "2026-12-22 09:34:35.755 [RTPS_TRANSPORT_SHM Error] Failed to create segment"
    assert node_lines(f"{locked}\n{ours}\n\n") == [ours]
    assert node_lines(f"{other}\n{ours}\n") == [other, ours]  # any other DDS error still counts
