"""The test run's DDS isolation under pytest-xdist (``make test`` runs two workers)."""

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
