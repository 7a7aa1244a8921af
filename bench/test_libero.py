"""One LIBERO episode per case; see bench/conftest.py for the options.

A case passes when its episode was played and recorded: a success, a failure or a refusal (the
benchmark measures success rates; it does not require success). It fails when the episode
ended in an error, which is recorded with its reason while the run goes on.
"""

import pytest


def test_episode(case, bench_session):
    record = bench_session.run(case)
    assert record.case_id == case.id and record.config_hash == bench_session.config_hash
    if record.is_error:
        pytest.fail(f"episode ended in an error (recorded in {bench_session.records_path}): {record.error}")
