import os

import pytest


def pytest_collection_modifyitems(config, items):
    # The heavy tests first: `pytest -n auto` hands tests out in this order, and one that takes
    # minutes handed out last keeps the run going on one core after the other has finished.
    items.sort(key=lambda item: "heavy" not in item.keywords)  # stable: the rest as collected
    if os.environ.get("ESCP_SLOW") == "1":
        return
    skip = pytest.mark.skip(reason="slow: set ESCP_SLOW=1 to run")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)


def pytest_configure(config):
    # Tiny networks gain nothing from a second thread, and two threads beside any other busy
    # process run many times slower (docs/speed.md, "Threads").
    import torch

    torch.set_num_threads(1)


@pytest.fixture(scope="session")
def reference(tmp_path_factory):
    """An uninterrupted run of test_faults.tiny(): what every interrupted run of test_faults
    and test_endings must end with. One for both modules: they read or copy it, never change
    it."""
    from test_faults import tiny

    import escp

    run = tmp_path_factory.mktemp("reference") / "run"
    escp.train(tiny(), run, progress=False)
    return run
