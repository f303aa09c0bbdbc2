import os

import pytest


def pytest_collection_modifyitems(config, items):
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
