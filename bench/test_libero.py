"""One LIBERO episode per case; see bench/conftest.py for the options.

A case passes when its episode was played and recorded: a success, a failure or a refusal (the
benchmark measures success rates; it does not require success). It fails when the episode
ended in an error, which is recorded with its reason while the run goes on. A record that
cannot be stored (a full disk, a folder no longer writable) stops the run: every episode after
it would be lost the same way, and ``--resume`` plays the unrecorded ones once it can write.
"""

import pytest

from bridgelang.core.errors import StoreError

STORE_FAULT = "bridgelang_store_fault"  # conftest.STORE_FAULT: the plugin's controller reads it (xdist sends it)


def test_episode(case, bench_session, request):
    try:
        record = bench_session.run(case)
    except StoreError as exc:
        why = f"{exc}; the run stopped: make room or fix the folder, then continue it with --resume {bench_session.run_id}"
        request.node.user_properties.append((STORE_FAULT, why))
        request.session.shouldstop = why
        pytest.fail(f"episode played but not recorded: {why}", pytrace=False)
    assert record.case_id == case.id and record.config_hash == bench_session.config_hash
    if record.is_error:
        pytest.fail(f"episode ended in an error (recorded in {bench_session.records_path}): {record.error}")
