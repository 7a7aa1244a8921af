"""One LIBERO episode per case; see bench/conftest.py for the options."""

import pytest


def test_episode(case, bench_session):
    record = bench_session.run(case)
    assert record.steps > 0 or record.status == "error"
    if record.status != "ok":
        pytest.fail(f"episode ended in an error (recorded in {bench_session.records_path}): {record.error}")
